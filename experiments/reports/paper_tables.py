"""The paper report's tables: behaviour and consensus measures, the with/without comparisons, the
fixed vs consensus comparison, the paper's Tables I-V beside ours."""

from __future__ import annotations

from dataclasses import dataclass

from consensus_swarm.experiments.reports.markdown import (
    NO_PAPER,
    Table,
    cell,
    diff,
    fmt,
    fmt_diff,
    fmt_value,
    seeds_text,
    stat,
    verdict,
)
from consensus_swarm.experiments.store import measures as m
from consensus_swarm.experiments.store.data import Group, Results
from consensus_swarm.experiments.store.paper import PAPER_AGENTS, PAPER_REWARDS, REWARD_LABELS, TABLES, PaperResults
from consensus_swarm.experiments.store.stats import Stat

EXTRA_REWARDS: tuple[str, ...] = ("chebyshev-true",)
END_LABELS = {"fixed": "fixed (paper)", "consensus": "ends at consensus"}


def reward_label(key: str) -> str:
    return REWARD_LABELS.get(key) or {"chebyshev-true": "true Chebyshev"}.get(key, key)


@dataclass
class PaperView:
    """The paper grid's configurations in ``results``: rewards x modes x episode ends."""

    results: Results

    @property
    def keys(self) -> list[str]:
        present = set(self.results.values("reward"))
        fixed = [k for k in (*PAPER_REWARDS, *EXTRA_REWARDS) if k in present]
        return fixed + sorted(present - set(fixed))

    @property
    def modes(self) -> list[str]:
        return self.results.values("mode")

    @property
    def kinds(self) -> list[str]:
        return [x for x in self.modes if x != "cooperative"]

    @property
    def ends(self) -> list[str]:
        present = self.results.values("episode_end")
        return [e for e in ("fixed", "consensus") if e in present]

    @property
    def main_end(self) -> str:
        return self.ends[0]

    def group(self, key: str, mode: str, end: str | None = None) -> Group | None:
        return self.results.find(reward=key, mode=mode, episode_end=end or self.main_end)

    def others(self) -> list[int]:
        """The agents that are never malicious in any run (Agents 2-5 of the paper's grid)."""
        bad = {i for r in self.results.runs for i in r.malicious}
        return [i for i in range(self.results.agents) if i not in bad]

    def malicious_agents(self) -> list[int]:
        return sorted({i for r in self.results.runs for i in r.malicious})


def measures_table(view: PaperView) -> Table:
    header = ["Reward", "Malicious agent", "Episodes end", "Seeds", "Episode length (steps)",
              "Final distance, last quarter (cells)", "Time on target, last quarter",
              "First episode all on target", "Episodes with all on target"]
    rows = []
    for key in view.keys:
        for end in view.ends:
            for mode in view.modes:
                g = view.group(key, mode, end)
                if g is None:
                    continue
                first = stat(g, m.first_all_on_target)
                reached = sum(1 for r in g.runs if m.episodes_all_on_target(r) > 0)
                first_text = (
                    "never"
                    if first is None
                    else fmt(first, 1) + ("" if reached == len(g.runs) else f" ({reached}/{len(g.runs)} seeds)")
                )
                rows.append([reward_label(key), "none" if mode == "cooperative" else mode, END_LABELS[end], seeds_text(g),
                             cell(g, m.episode_length, 1), cell(g, m.final_distance(), 2), cell(g, m.time_on_target(), 3),
                             first_text, cell(g, m.episodes_all_on_target, 1)])
    return header, rows


def consensus_table(view: PaperView) -> Table:
    others = view.others()
    header = ["Reward", "Malicious agent", "Seeds", "Agents 2-5: disagreement, critic", "disagreement, reward net",
              "distance to Agent 1's published critic", "to its published reward net",
              "Agent 1's own distance from the cooperative mean (critic)"]
    rows = []
    for key in view.keys:
        for mode in view.modes:
            g = view.group(key, mode)
            if g is None:
                continue
            bad = mode != "cooperative"
            rows.append([reward_label(key), "none" if not bad else mode, seeds_text(g),
                         cell(g, m.disagreement("critic", others), 4), cell(g, m.disagreement("reward", others), 4),
                         cell(g, m.distance_to_malicious("critic", others), 3) if bad else NO_PAPER,
                         cell(g, m.distance_to_malicious("reward", others), 3) if bad else NO_PAPER,
                         cell(g, m.disagreement("critic", view.malicious_agents()), 3) if bad else NO_PAPER])
    return header, rows


def with_without_table(view: PaperView, paper: PaperResults, kind: str) -> Table:
    """The team reward without vs with a malicious agent of ``kind``, with the difference's interval."""
    others = view.others()
    header = ["Reward", "Team without", "Team with", "Difference (with − without)", "Team", "Agents 2-5: difference",
              "Agent 1: difference", "Paper: team without → with"]
    rows = []
    for key in view.keys:
        a, b = view.group(key, "cooperative"), view.group(key, kind)
        if a is None and b is None:
            continue
        team = diff(a, b, m.reward())
        p = [paper.cell(malicious=x, normalized=False, reward=key, column="team") for x in (False, True)]
        rows.append([reward_label(key), cell(a, m.reward(), 1), cell(b, m.reward(), 1), fmt_diff(team, 1),
                     verdict(team), fmt_diff(diff(a, b, m.reward(others)), 1),
                     fmt_diff(diff(a, b, m.reward(view.malicious_agents() or [0])), 1),
                     NO_PAPER if None in p else f"{p[0].value:.2f} → {p[1].value:.2f}"])
    return header, rows


def behaviour_with_without_table(view: PaperView, kind: str) -> Table:
    others = view.others()
    header = ["Reward", "Agents 2-5: final distance without", "with", "difference", "time on target: difference",
              "Agents 2-5: disagreement (critic), with"]
    rows = []
    for key in view.keys:
        a, b = view.group(key, "cooperative"), view.group(key, kind)
        if a is None or b is None:
            continue
        rows.append([reward_label(key), cell(a, m.final_distance(others), 2), cell(b, m.final_distance(others), 2),
                     fmt_diff(diff(a, b, m.final_distance(others)), 2), fmt_diff(diff(a, b, m.time_on_target(others)), 3),
                     cell(b, m.disagreement("critic", others), 4)])
    return header, rows


def _ratio(fixed: float, consensus: float) -> float:
    return fixed / consensus if consensus else float("nan")


def episode_end_table(view: PaperView) -> Table:
    """Fixed 1000-step episodes against episodes that end at consensus, same seeds."""
    header = ["Reward", "Malicious agent", "Team reward, fixed", "ends at consensus", "ratio fixed / consensus",
              "episode length at consensus", "final distance: consensus − fixed", "time on target: consensus − fixed"]
    rows = []
    for key in view.keys:
        for mode in view.modes:
            a, b = view.group(key, mode, "fixed"), view.group(key, mode, "consensus")
            if a is None or b is None:
                continue
            ratios = [_ratio(a.by_seed(m.reward())[s], b.by_seed(m.reward())[s]) for s in a.seeds if s in b.seeds]
            rows.append([reward_label(key), "none" if mode == "cooperative" else mode, cell(a, m.reward(), 1),
                         cell(b, m.reward(), 1), fmt(Stat.of(ratios), 2), cell(b, m.episode_length, 1),
                         fmt_diff(diff(a, b, m.final_distance()), 2), fmt_diff(diff(a, b, m.time_on_target()), 3)])
    return header, rows


def paper_table(view: PaperView, paper: PaperResults, *, mode: str, normalized: bool) -> Table:
    """Table I, II (or III, IV): per reward a row of ours (mean ± CI) and one of the paper's."""
    n = view.results.agents
    digits = 4 if normalized else 2
    malicious = mode != "cooperative"
    table_id = TABLES[malicious, normalized]
    header = ["Reward", "Source"] + [f"Agent {i + 1}" for i in range(n)] + ["Team"]
    measure = m.normalised_reward if normalized else m.reward
    rows = []
    for key in view.keys:
        g = view.group(key, mode)
        ours = [cell(g, measure([i]), digits) for i in range(n)] + [cell(g, measure(), digits)]
        rows.append([reward_label(key), f"ours ({seeds_text(g)} seeds)"] + ours)
        theirs = []
        for column in [f"agent{i + 1}" for i in range(n)] + ["team"]:
            c = paper.cell(malicious=malicious, normalized=normalized, reward=key, column=column)
            theirs.append(NO_PAPER if c is None else f"{c.value:.{digits}f}")
        rows.append(["", f"paper (Table {table_id})"] + theirs)
    return header, rows


def timing_table(view: PaperView, paper: PaperResults) -> Table:
    """Table V: wall time per configuration and as a multiple of Manhattan's."""
    header = ["Reward"] + [f"ours, {'no malicious' if x == 'cooperative' else x} (s)" for x in view.modes] + \
             ["ours vs Manhattan (no malicious)", "paper (s)", "paper vs Manhattan"]
    rows = []
    base = stat(view.group("manhattan", "cooperative"), m.wall_time)
    for key in view.keys:
        walls = [stat(view.group(key, x), m.wall_time) for x in view.modes]
        own = walls[0] if view.modes and view.modes[0] == "cooperative" else None
        ratio = None if own is None or base is None or base.mean == 0 else own.mean / base.mean
        t = paper.timings.get((key, False))
        paper_ratio = 1.0 if key == "manhattan" and t is not None else (
            None if (r := paper.time_ratio.get((key, False))) is None else r.value)
        rows.append([reward_label(key), *[fmt(w, 1) for w in walls], fmt_value(ratio, 2) + ("x" if ratio else ""),
                     NO_PAPER if t is None else f"{t.value:.2f} ± {t.spread:.2f}",
                     NO_PAPER if paper_ratio is None else f"{paper_ratio:.2f}x"])
    return header, rows


def percent_table(view: PaperView, paper: PaperResults, kind: str | None) -> Table:
    """Section IV-E: percent increase of the team reward over Manhattan's, ours beside the paper's."""
    modes = [("cooperative", False)] + ([(kind, True)] if kind else [])
    header = ["Reward"]
    for normalized in (False, True):
        for mode, malicious in modes:
            what = f"{'after' if normalized else 'before'} norm., {'with ' + mode if malicious else 'no malicious'}"
            header += [f"{what}: ours", "paper"]
    rows = []
    for key in view.keys:
        if key == "manhattan":
            continue
        row = [reward_label(key)]
        for normalized in (False, True):
            measure = m.normalised_reward() if normalized else m.reward()
            for mode, malicious in modes:
                base, this = stat(view.group("manhattan", mode), measure), stat(view.group(key, mode), measure)
                ours = None if base is None or this is None or base.mean == 0 else 100 * (this.mean - base.mean) / abs(base.mean)
                theirs = paper.percent_increase.get((key, normalized, malicious))
                row += [fmt_value(ours, 2, signed=True) + ("%" if ours is not None else ""),
                        NO_PAPER if theirs is None else f"{theirs.value:+.2f}%"]
        rows.append(row)
    return header, rows


def paper_agents_direction(paper: PaperResults, key: str) -> tuple[int, int] | None:
    """From the paper's Tables I/II: (+1 if Agent 1 gains, count of Agents 2-5 that lose)."""
    cells = [[paper.cell(malicious=x, normalized=False, reward=key, column=f"agent{i + 1}") for i in range(PAPER_AGENTS)]
             for x in (False, True)]
    if any(c is None for row in cells for c in row):
        return None
    gains = int(cells[1][0].value > cells[0][0].value)
    lose = sum(cells[1][i].value < cells[0][i].value for i in range(1, PAPER_AGENTS))
    return gains, lose
