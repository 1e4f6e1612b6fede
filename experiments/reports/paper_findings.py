"""The paper report's statements, generated from the numbers: a difference is stated only where its
95% interval over seeds excludes 0; everything else is said to be within noise."""

from __future__ import annotations

from itertools import combinations

import numpy as np

from consensus_swarm.experiments.reports.markdown import NA, diff, fmt_diff, stat
from consensus_swarm.experiments.reports.paper_tables import PaperView, paper_agents_direction, reward_label
from consensus_swarm.experiments.store import measures as m
from consensus_swarm.experiments.store.paper import PAPER_REWARDS, PaperResults


def _sign(d) -> int | None:
    """A difference's sign (-1, +1; 0 within noise, or no difference to take), None where it has no
    interval (one seed)."""
    if d is None:
        return 0
    return None if d.low is None else d.sign


def _count(signs: list[int | None]) -> str:
    lower, higher, noise, bare = signs.count(-1), signs.count(1), signs.count(0), signs.count(None)
    text = f"lower under {lower}, higher under {higher}, within noise under {noise}"
    return text + (f", without an interval (one seed) under {bare}" if bare else "")


def identical(view: PaperView, a: str, b: str, mode: str, end: str | None = None) -> bool | None:
    """Whether two rewards' runs are the same run, episode by episode, for every common seed."""
    ga, gb = view.group(a, mode, end), view.group(b, mode, end)
    if ga is None or gb is None:
        return None
    runs_b = {r.seed: r for r in gb.runs}
    pairs = [(r, runs_b[r.seed]) for r in ga.runs if r.seed in runs_b]
    if not pairs:
        return None
    return all(np.array_equal(x.rewards, y.rewards) and np.array_equal(x.steps, y.steps) for x, y in pairs)


def distinct_keys(view: PaperView, ends: tuple[str | None, ...] = (None,)) -> list[str]:
    """The rewards, with combined left out where its runs are chebyshev's (counted once), in every
    mode and every episode end of ``ends`` (None: the view's default end)."""
    same = all(identical(view, "chebyshev", "combined", mode, end) for mode in view.modes for end in ends)
    return [k for k in view.keys if not (same and k == "combined" and "chebyshev" in view.keys)]


def malicious_findings(view: PaperView, paper: PaperResults) -> list[str]:
    """Per kind: does the team, do Agents 2-5, does Agent 1 gain or lose with the malicious agent?"""
    others, bad = view.others(), view.malicious_agents() or [0]
    keys = distinct_keys(view)
    merged = (
        " (Chebyshev and combined counted once: their runs are identical)"
        if "combined" not in keys and "combined" in view.keys
        else ""
    )
    lines = []
    for kind in view.kinds:
        team, rest, one = [], [], []
        for key in keys:
            a, b = view.group(key, "cooperative"), view.group(key, kind)
            if a is None or b is None:
                continue
            team.append(_sign(diff(a, b, m.reward())))
            rest.append(_sign(diff(a, b, m.reward(others))))
            one.append(_sign(diff(a, b, m.reward(bad))))
        if not team:
            continue
        lines.append(f"- **{kind}** malicious agent, over {len(team)} rewards{merged}: the team reward is {_count(team)}; "
                     f"Agents 2-5's reward is {_count(rest)}; Agent 1's own reward is {_count(one)}.")
    paper_rows = [paper_agents_direction(paper, k) for k in PAPER_REWARDS]
    paper_rows = [r for r in paper_rows if r]
    team_falls = sum(1 for k in PAPER_REWARDS
                     if (a := paper.cell(malicious=False, normalized=False, reward=k, column="team"))
                     and (b := paper.cell(malicious=True, normalized=False, reward=k, column="team")) and b.value < a.value)
    lines.append(f"- The paper (Tables I/II, one run per cell, no spread): the team reward falls under {team_falls} of its 5 "
                 f"rewards, Agent 1 gains under {sum(g for g, _ in paper_rows)} of 5, and of Agents 2-5, "
                 f"{sum(lose for _, lose in paper_rows)} of {4 * len(paper_rows)} agent-reward cells lose.")
    return lines or [f"- {NA}: no reward was run both without and with a malicious agent."]


def claim_findings(view: PaperView) -> list[str]:
    """The paper's central claim: a malicious agent lowers the others' and the team's reward."""
    others = view.others()
    keys = distinct_keys(view)
    holds, fails = [], []
    for kind in view.kinds:
        diffs = [(diff(view.group(k, "cooperative"), view.group(k, kind), m.reward()),
                  diff(view.group(k, "cooperative"), view.group(k, kind), m.reward(others))) for k in keys]
        pairs = [(_sign(t), _sign(o)) for t, o in diffs if t is not None and o is not None]
        tested = [p for p in pairs if None not in p]
        lowered, bare = sum(p == (-1, -1) for p in tested), len(pairs) - len(tested)
        if not pairs:
            continue
        if tested and lowered == len(tested) and not bare:
            holds.append(kind)
        else:
            fails.append((kind, lowered, len(tested), bare))
    lines = []
    if holds:
        lines.append(f"- The paper's claim that a malicious agent lowers the other agents' and the team's reward **holds** "
                     f"for the {', '.join(holds)} kind under every reward run (each difference's interval excludes 0).")
    for kind, n, total, bare in fails:
        untested = f" ({bare} more with one seed: no interval, not tested)" if bare else ""
        if not total:
            lines.append(f"- The paper's claim is not tested for the {kind} kind: its {bare} rewards have one seed, so no "
                         "interval.")
            continue
        others_text = (": under the others the team's or Agents 2-5's difference is within noise or goes the other way"
                       if n < total else "")
        lines.append(f"- The paper's claim holds for the {kind} kind under {n} of {total} rewards{untested}{others_text} "
                     "(section 3).")
    return lines


def chebyshev_combined_findings(view: PaperView, paper: PaperResults) -> list[str]:
    same = [identical(view, "chebyshev", "combined", mode, end) for mode in view.modes for end in view.ends]
    known = [s for s in same if s is not None]
    p = [[paper.cell(malicious=x, normalized=False, reward=k, column="team") for k in ("chebyshev", "combined")]
         for x in (False, True)]
    lines = [
        "- Eq. (11) as printed is `max(-|dx|, -|dy|) = -min(|dx|, |dy|)`, 0 anywhere on the consensus cell's row or "
        "column, and the largest of (8)-(11) at every point, so eq. (12) equals (11) at every step."
    ]
    if known:
        lines.append(f"- Our Chebyshev and combined runs with the same seed are identical, episode by episode, in "
                     f"{sum(known)} of {len(known)} configurations; they are one result, counted once in every count above.")
    cheb = view.group("chebyshev", "cooperative")
    s = stat(cheb, m.reward())
    if s is not None and s.std is not None and None not in p[0]:
        gap = abs(p[0][0].value - p[0][1].value)
        spread = [run_value for run_value in cheb.by_seed(m.reward()).values()]
        largest = max(spread) - min(spread)
        lines.append(
            f"- The paper's Chebyshev and combined team rewards differ (Table I: {p[0][0].value:.2f} vs {p[0][1].value:.2f}, "
            f"a gap of {gap:.2f}). The printed equations give identical runs only for the same seed; the paper reports one "
            f"run per cell without seeds, and separate runs with other seeds differ: our Chebyshev team reward varies by "
            f"{largest:.2f} between our {s.n} seeds (sample standard deviation {s.std:.2f}), so a gap like the paper's "
            + ("is within what seeds alone produce at our spread." if gap <= largest else
               "is larger than what seeds alone produce at our spread; it may come from a setting the paper does not state.")
        )
    return lines


def early_ending_findings(view: PaperView, paper: PaperResults) -> list[str]:
    lines = []
    if set(view.ends) == {"fixed", "consensus"}:
        ratios = []
        keys = distinct_keys(view, ("fixed", "consensus"))
        once = " (Chebyshev and combined counted once)" if "combined" in view.keys and "combined" not in keys else ""
        for key in keys:
            for mode in view.modes:
                a, b = view.group(key, mode, "fixed"), view.group(key, mode, "consensus")
                if a is None or b is None:
                    continue
                va, vb = a.by_seed(m.reward()), b.by_seed(m.reward())
                ratios += [va[s] / vb[s] for s in va if s in vb and vb[s] != 0]
        if ratios:
            lines.append(f"- Measured, same seeds: the team's cumulative reward with the paper's fixed episodes is "
                         f"{np.min(ratios):.1f}x to {np.max(ratios):.1f}x its value with episodes that end at consensus "
                         f"(median {np.median(ratios):.1f}x over {len(ratios)} runs of every reward and mode{once}; above 1x "
                         f"ending early makes it smaller in magnitude); the ratio per configuration, with its interval, "
                         f"is in the table above.")
    ours = stat(view.group("manhattan", "cooperative", "fixed"), m.reward())
    theirs = paper.cell(malicious=False, normalized=False, reward="manhattan", column="team")
    if ours is not None and theirs is not None:
        lines.append(f"- With fixed 1000-step episodes our Manhattan team reward without a malicious agent is "
                     f"{ours.text(2)}; the paper's is {theirs.value:.2f}, {abs(theirs.value / ours.mean):.1f}x ours in "
                     f"magnitude. Our agents spend more of each episode on the consensus cell than the paper's "
                     f"numbers allow; we do not know which of the paper's unstated settings makes the difference.")
    return lines


def ordering_findings(view: PaperView, paper: PaperResults) -> list[str]:
    """Pairs of the paper's rewards: ordered as the paper's Table I/II, reversed, or within noise."""
    lines = []
    keys = [k for k in distinct_keys(view) if k in PAPER_REWARDS]
    for mode in ["cooperative"] + view.kinds[:1]:
        malicious = mode != "cooperative"
        agree = reverse = noise = 0
        for a, b in combinations(keys, 2):
            d = diff(view.group(a, mode), view.group(b, mode), m.reward())
            pa = paper.cell(malicious=malicious, normalized=False, reward=a, column="team")
            pb = paper.cell(malicious=malicious, normalized=False, reward=b, column="team")
            if d is None or pa is None or pb is None:
                continue
            if d.sign == 0:
                noise += 1
            elif (d.sign > 0) == (pb.value > pa.value):
                agree += 1
            else:
                reverse += 1
        total = agree + reverse + noise
        if total:
            what = "without a malicious agent (Table I)" if not malicious else f"with the {mode} malicious agent (Table II)"
            lines.append(f"- Team reward {what}, {total} pairs of rewards: {agree} ordered as in the paper, {reverse} the "
                         f"other way, {noise} within noise. Rewards closer to 0 at the same distance give higher sums "
                         f"whatever the agents do, so these orderings compare scales more than behaviour.")
    return lines


def behaviour_findings(view: PaperView) -> list[str]:
    """Do the rewards change behaviour? Final distance of each reward against Manhattan's."""
    lines = []
    for mode in view.modes:
        base = view.group("manhattan", mode)
        called = []
        total = 0
        for key in distinct_keys(view):
            if key == "manhattan":
                continue
            d = diff(base, view.group(key, mode), m.final_distance())
            if d is None:
                continue
            total += 1
            if d.sign:
                called.append(f"{reward_label(key)} {fmt_diff(d, 2)}")
        if total:
            who = "without a malicious agent" if mode == "cooperative" else f"with the {mode} malicious agent"
            lines.append(f"- {who.capitalize()}: the team's final distance to the consensus cell (last quarter) differs "
                         f"from Manhattan's beyond noise for {len(called)} of {total} rewards"
                         + (f" ({'; '.join(called)} cells)." if called else "."))
    return lines


def timing_findings(view: PaperView, paper: PaperResults) -> list[str]:
    base = stat(view.group("manhattan", "cooperative"), m.wall_time)
    parts = []
    for key in PAPER_REWARDS[1:]:
        s = stat(view.group(key, "cooperative"), m.wall_time)
        ratio = paper.time_ratio.get((key, False))
        if s is not None and base is not None and base.mean > 0 and ratio is not None:
            parts.append(f"{reward_label(key)} {s.mean / base.mean:.2f}x (paper {ratio.value:.2f}x)")
    text = "; ".join(parts) + "." if parts else f"{NA}."
    return [f"- Wall time relative to Manhattan, without a malicious agent: {text} An immediate reward costs "
            f"microseconds beside the networks' training, so our times follow the training work, not the reward; "
            f"they depend on the machine and on `--jobs`."]


def scale_note(view: PaperView) -> list[str]:
    d = diff(view.group("manhattan", "cooperative"), view.group("chebyshev", "cooperative"), m.reward())
    return [f"- Scales differ: at the same positions Chebyshev as printed is never below Manhattan, so its sums are "
            f"higher whatever the agents do (our Chebyshev − Manhattan team reward, no malicious agent: {fmt_diff(d, 1)}); "
            f"the reward-independent measures compare behaviour."] if d else []


def summary_lines(view: PaperView, paper: PaperResults) -> list[str]:
    return [*claim_findings(view), *malicious_findings(view, paper), *early_ending_findings(view, paper)]
