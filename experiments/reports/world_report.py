"""The report of runs in another world than the grid (``swarm reproduce --grid navigation``, or any
runs with ``--env``): does consensus help there, and does a malicious agent lower the others'
reward, under which aggregator. Every comparison is paired by seed, over the last quarter of the
episodes (once the agents have learned: the learning table says where each curve reaches its
plateau, and how much longer the runs went on).

Runs of more than one sharing (the grid's ``share`` axis: the actor private, as in the paper, or in
the consensus too) are told apart by it in every table and figure (``metropolis, shared actors``),
and the findings add what sharing the actor does: to the team (shared against private under the
same aggregator) and to each kind's harm (its harm with the actor shared minus its harm with it
private). Under ``none`` sharing is moot: its runs stand beside every sharing."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from consensus_swarm.agent import sharing as sharing_sets
from consensus_swarm.experiments.reports.charts import figure_curves, mode_colour
from consensus_swarm.experiments.reports.markdown import NA, Table, cell, diff, figure, fmt_diff, section, verdict
from consensus_swarm.experiments.reports.report_parts import learning_table as learning_rows
from consensus_swarm.experiments.reports.report_parts import report_head
from consensus_swarm.experiments.reports.trajectories import figure_paths, gif_episode
from consensus_swarm.experiments.store import measures as m
from consensus_swarm.experiments.store.data import Group, Results
from consensus_swarm.experiments.store.stats import Difference, difference

AGGREGATOR_COLOURS = {"none": "tab:gray", "metropolis": "tab:blue", "trimmed-mean": "tab:red", "median": "tab:green",
                      "clipped": "tab:orange", "projection": "tab:purple"}
SHARED_COLOURS = {"metropolis": "tab:cyan", "trimmed-mean": "tab:pink", "median": "tab:olive", "clipped": "tab:brown",
                  "projection": "indigo"}  # (the aggregator's curve where the actor is shared too)
MEASURE_DIGITS = {"landmark_distance": 3, "collisions": 2}
PRIVATE = (sharing_sets.DEFAULT, False)  # the paper's sharing: critic and reward network, the actor each agent's own

Sharing = tuple[str, bool]  # (share, agent_index) of a run's setting


def sharing_label(sharing: Sharing) -> str:
    """``private actors``, ``shared actors`` (``with the index``), or the networks shared."""
    share, index = sharing
    networks = sharing_sets.networks(share)
    text = ("private actors" if share == sharing_sets.DEFAULT else "shared actors" if networks == set(sharing_sets.NETWORKS)
            else f"sharing {share}")
    return text + (" with the index" if index else "")


class WorldView:
    def __init__(self, results: Results) -> None:
        self.results = results
        self.worlds = results.values("reward")  # (a world's name stands for its reward)
        self.sizes = results.values("agents")
        self.modes = results.values("mode")
        self.kinds = [x for x in self.modes if x != "cooperative"]
        present = [a.split(":")[0] for a in results.values("aggregator")]
        order = list(AGGREGATOR_COLOURS)
        self.aggregators = sorted(set(present), key=lambda a: order.index(a) if a in order else len(order))
        self.labels = {a.split(":")[0]: a for a in results.values("aggregator")}
        self.bad = sorted({i for r in results.runs for i in r.malicious})
        self.measures = list(results.runs[0].measures)
        found = {(s.share, s.agent_index) for s in results.groups() if s.aggregator.split(":")[0] != "none"}
        self.shares: list[Sharing] = sorted(found, key=lambda x: (x != PRIVATE, x))
        self.multi = len(self.shares) > 1  # (else every table is as it was before the share axis)

    def sharings(self, aggregator: str) -> list[Sharing | None]:
        """The sharings to tell apart under ``aggregator``: [None] where there is one (or none)."""
        return self.shares if self.multi and aggregator != "none" else [None]

    def settings(self):
        """Every (aggregator, sharing) a table has a row for, in order."""
        return ((agg, sh) for agg in self.aggregators for sh in self.sharings(agg))

    def tag(self, sharing: Sharing | None) -> str:
        """``, shared actors``: what a label adds for a sharing (nothing where there is one)."""
        return "" if sharing is None else f", {sharing_label(sharing)}"

    def group(self, mode: str, aggregator: str, agents: int, sharing: Sharing | None = None) -> Group | None:
        match = {"mode": mode, "aggregator": self.labels.get(aggregator, aggregator), "agents": agents}
        if sharing is not None and aggregator != "none":
            match |= {"share": sharing[0], "agent_index": sharing[1]}
        return self.results.find(**match)

    def malicious_agents(self, ids: bool = False) -> str:
        """The malicious agent (``Agent 1``, or ``Agent 1 (id 0)``), or ``and`` between them; the
        paper's Agent 1 in a study without one."""
        return " and ".join(f"Agent {i + 1}" + (f" (id {i})" if ids else "") for i in self.bad or [0])

    def malicious(self, kind: str) -> str:
        """``a malicious agent (KIND)``; with its id where that is not the paper's Agent 1 (id 0)."""
        ids = "" if self.bad in ([], [0]) else f", id {' and '.join(map(str, self.bad))}"
        return f"a malicious agent ({kind}{ids})"

    def others(self, agents: int) -> list[int]:
        return [i for i in range(agents) if i not in self.bad]

    def harm(self, kind: str, aggregator: str, agents: int, measure, sharing: Sharing | None = None) -> dict | None:
        """A malicious agent's harm by seed: the others' ``measure`` with minus without it under
        ``aggregator`` (and ``sharing``); None without the two groups."""
        attacked, clean = self.group(kind, aggregator, agents, sharing), self.group("cooperative", aggregator, agents, sharing)
        if attacked is None or clean is None:
            return None
        with_it, without = attacked.by_seed(measure), clean.by_seed(measure)
        return {s: with_it[s] - without[s] for s in with_it.keys() & without.keys()}

    def harm_through_consensus(self, kind: str, aggregator: str, agents: int, measure,
                               sharing: Sharing | None = None) -> Difference | None:
        """What consensus adds to a malicious agent's harm: (its harm under ``aggregator``) minus
        (its harm under ``none``), paired by seed (the grid's ``--attack-alone``); None without the four groups."""
        harms = [self.harm(kind, agg, agents, measure, sharing) for agg in ("none", aggregator)]
        return None if None in harms else difference(*harms)

    def harm_through_the_actor(self, kind: str, aggregator: str, agents: int, measure, sharing: Sharing) -> Difference | None:
        """What sharing the actor adds to a malicious agent's harm under ``aggregator``: its harm with
        ``sharing`` minus its harm with private actors, paired by seed; None without the four groups."""
        harms = [self.harm(kind, aggregator, agents, measure, sh) for sh in (PRIVATE, sharing)]
        return None if None in harms else difference(*harms)

    def cooperative_curve(self, group: Group) -> np.ndarray:
        e = min(r.episodes for r in group.runs)
        return np.mean([r.rewards[:e].mean(axis=1) for r in group.runs], axis=0)


def consensus_share_rows(view: WorldView, agents: int, measure, digits: int, what: str) -> list[list[str]]:
    """The lead table's rows that set a malicious agent's harm with consensus against its harm
    alone (only where the study ran the kind under ``none`` too)."""
    rows = []
    for kind in view.kinds:
        for agg, sh in ((a, sh) for a, sh in view.settings() if a != "none"):
            d = view.harm_through_consensus(kind, agg, agents, measure, sh)
            if d is not None:
                rows.append([str(agents), f"{view.malicious(kind)}: its harm to the other agents' {what} under "
                             f"{agg}{view.tag(sh)} minus its harm under none (what consensus adds)", fmt_diff(d, digits),
                             verdict(d, "consensus adds to it", "consensus lessens it")])
    return rows


def actor_share_rows(view: WorldView, agents: int) -> list[list[str]]:
    """The lead table's rows on sharing the actor: the team's reward shared against private under
    each aggregator, and what sharing adds to each kind's harm (only with more than one sharing)."""
    rows = []
    for sh in (x for x in view.shares if x != PRIVATE):
        for agg in (a for a in view.aggregators if a != "none"):
            d = diff(view.group("cooperative", agg, agents, PRIVATE), view.group("cooperative", agg, agents, sh),
                     m.late_reward())
            if d is not None:
                rows.append([str(agents), f"{sharing_label(sh)} against private actors under {agg}: team reward",
                             fmt_diff(d, 2), verdict(d, "sharing the actor hurts", "sharing the actor helps")])
        for kind in view.kinds:
            for agg in (a for a in view.aggregators if a != "none"):
                d = view.harm_through_the_actor(kind, agg, agents, m.late_reward(view.others(agents)), sh)
                if d is not None:
                    rows.append([str(agents), f"{view.malicious(kind)} under {agg}: its harm to the other agents' reward "
                                 f"with {sharing_label(sh)} minus its harm with private actors (what sharing the actor "
                                 "adds)", fmt_diff(d, 2), verdict(d, "sharing adds to it", "sharing lessens it")])
    return rows


def lead_table(view: WorldView) -> Table:
    """The study's answers in one table: does consensus help; does each malicious agent hurt."""
    header = ["Agents", "Question", "Difference (last quarter) [95% interval]", "Answer"]
    rows = []
    for n in view.sizes:
        for sh in view.sharings("metropolis"):
            alone, together = view.group("cooperative", "none", n), view.group("cooperative", "metropolis", n, sh)
            d = diff(alone, together, m.late_reward())
            if d is not None:
                rows.append([str(n), f"consensus (metropolis{view.tag(sh)}) against each agent alone (none): team reward",
                             fmt_diff(d, 2), verdict(d, "consensus hurts", "consensus helps")])
        rows += actor_share_rows(view, n)
        for kind in view.kinds:
            for agg, sh in view.settings():
                attack = diff(view.group("cooperative", agg, n, sh), view.group(kind, agg, n, sh),
                              m.late_reward(view.others(n)))
                if attack is not None:
                    rows.append([str(n), f"{view.malicious(kind)} under {agg}{view.tag(sh)}: the other agents' reward, "
                                 "with minus without", fmt_diff(attack, 2), verdict(attack, "it lowers it", "it raises it")])
        rows += consensus_share_rows(view, n, m.late_reward(view.others(n)), 2, "reward")
    return header, rows


def learning_table(view: WorldView) -> Table:
    return learning_rows(("Agents", "Aggregator"), ((str(n), f"{agg}{view.tag(sh)}", view.group("cooperative", agg, n, sh))
                                                    for n in view.sizes for agg, sh in view.settings()),
                         plateau="plateau reached at episode", curve=view.cooperative_curve, digits=2)


def consensus_table(view: WorldView) -> Table:
    header = ["Agents", "Aggregator", "Seeds", "Team reward (last quarter)", *view.measures, "disagreement (critic)"]
    rows = []
    for n in view.sizes:
        for agg, sh in view.settings():
            g = view.group("cooperative", agg, n, sh)
            if g is None:
                continue
            rows.append([str(n), f"{agg}{view.tag(sh)}", str(len(g.runs)), cell(g, m.late_reward(), 2),
                         *(cell(g, m.world_measure(x), MEASURE_DIGITS.get(x, 2)) for x in view.measures),
                         cell(g, m.disagreement("critic"), 3)])
    return header, rows


def attack_table(view: WorldView) -> Table:
    header = ["Agents", "Kind", "Aggregator", "Seeds", "Other agents' reward (last quarter)", "Δ vs no attack (same aggregator)",
              "", *view.measures, f"distance to {view.malicious_agents()}'s critic",
              "detection: first episode"]
    rows = []
    for n in view.sizes:
        o = view.others(n)
        for kind in view.kinds:
            for agg, sh in view.settings():
                g = view.group(kind, agg, n, sh)
                if g is None:
                    continue
                d = diff(view.group("cooperative", agg, n, sh), g, m.late_reward(o))
                detected = sum(1 for r in g.runs if np.isfinite(m.detection_delay(r)))
                rows.append(
                    [
                        str(n),
                        kind,
                        f"{agg}{view.tag(sh)}",
                        str(len(g.runs)),
                        cell(g, m.late_reward(o), 2),
                        fmt_diff(d, 2),
                        verdict(d, "lowers it", "raises it"),
                        *(cell(g, m.world_measure(x, o), MEASURE_DIGITS.get(x, 2)) for x in view.measures),
                        cell(g, m.distance_to_malicious("critic", o), 2),
                        (
                            cell(g, m.detection_delay, 1)
                            + ("" if detected == len(g.runs) else f" ({detected}/{len(g.runs)} seeds)")
                        )
                        if detected
                        else "never",
                    ]
                )
    return header, rows


GREEDY_TABLE = "greedy.csv"  # beside a study's records: swarm evaluate DIR --csv DIR/greedy.csv


def greedy_section(directory: Path) -> list[str]:
    """The trained agents acting greedily, per configuration over its seeds, from the study's
    ``greedy.csv`` (``swarm evaluate DIR --csv``: the networks are in the run directories, not in the
    records); nothing where there is no such file."""
    import csv

    from consensus_swarm.experiments.store.stats import Stat

    path = directory / GREEDY_TABLE
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    by: dict[str, list[dict]] = {}
    for r in rows:
        by.setdefault(r["configuration"], []).append(r)

    def over_seeds(values: list[str], digits: int) -> str:
        stat = Stat.of([float(v) for v in values if v != ""])
        return NA if stat is None else stat.text(digits)

    header = ["Configuration", "Seeds", "Cooperative agents' score", "Team return"]
    table = [[f"`{name}`", str(len(rs)), over_seeds([r["cooperative_score"] for r in rs], 3),
              over_seeds([r["team_return"] for r in rs], 2)] for name, rs in sorted(by.items())]
    first = rows[0] if rows else {}
    how = "acting greedily" if first.get("greedy") == "True" else "sampling their policies"
    return section("3. Acting greedily", (header, table),
                   f"Each run's last networks on the same {first.get('episodes', '?')} fresh episodes ({how}, evaluation seed "
                   f"{first.get('evaluation_seed', '?')}), from `{GREEDY_TABLE}` (`swarm evaluate DIR --episodes K --csv "
                   f"DIR/{GREEDY_TABLE}`, made where the runs ran: the networks are not in the records); the score "
                   "normalised with random play 0 and the world's best yardstick 1; mean over the seeds ± the half-width of "
                   "its 95% interval over the seeds.")


def write_figures(view: WorldView, out: Path) -> dict[str, Path | None]:
    figures: dict[str, Path | None] = {}
    for n in view.sizes:
        panels = [(f"{n} agents, cooperative", "team reward per episode", [
            (f"{agg}{view.tag(sh)}", view.group("cooperative", agg, n, sh),
             {"field": "rewards",
              "colour": (AGGREGATOR_COLOURS if sh in (None, PRIVATE) else SHARED_COLOURS).get(agg, "tab:green")})
            for agg, sh in view.settings()])]
        for agg, sh in view.settings():
            if agg == "none" and not any(view.group(kind, agg, n) for kind in view.kinds):
                continue  # (no consensus and no attack under it: the first panel has its curve)
            panels.append((f"{n} agents, {agg}{view.tag(sh)}", "the other agents' reward per episode", [
                (mode, view.group(mode, agg, n, sh), {"field": "rewards", "agents": view.others(n), "colour": mode_colour(mode)})
                for mode in view.modes]))
        figures[f"learning_{n}"] = figure_curves(panels, f"Reward per episode, {n} agents", out / f"learning_{n}.png",
                                               columns=min(3, len(panels)))  # (no empty panel beside two)
        rows = [(f"{mode}, {agg}{view.tag(sh)}", view.group(mode, agg, n, sh)) for agg, sh in view.settings()
                for mode in view.modes if view.group(mode, agg, n, sh) is not None]
        figures[f"paths_{n}"] = figure_paths(rows, f"The agents' paths in sample episodes, {n} agents", out / f"paths_{n}.png")
        first = view.sharings("metropolis")[0]
        figures[f"episode_{n}"] = gif_episode(
            view.group("cooperative", "metropolis", n, first) or view.group("cooperative", view.aggregators[0], n, first),
            f"{n} agents, cooperative",
            out / f"episode_{n}.gif",
        )
    return figures


def build(results: Results, figures: dict[str, Path | None]) -> str:
    view = WorldView(results)
    d = results.directory
    parts = [
        *report_head(f"Consensus and malicious agents in {', '.join(f'`{w}`' for w in view.worlds)}", results,
                     "{} episodes of up to {} steps",
                     f"; {' and '.join(map(str, view.sizes))} agents on the complete graph; episode schedule; the malicious "
                     f"agent is {view.malicious_agents(ids=True)}."),
        "Rewards and measures are over the last quarter of the episodes, once the agents have learned (see "
        "*Learning*). *Each agent alone* is the aggregator `none`: no consensus at all, every agent learns from its own reward.",
        "",
        *section("Findings", lead_table(view)),
        *section("Learning: where the reward reaches its plateau", learning_table(view),
                 "The plateau is the first episode whose 5-episode mean comes within 5% of the curve's whole rise of its "
                 "final level (the mean of its last quarter); the mean curve over seeds of the team reward. The comparisons "
                 "use the last quarter of the episodes, after it."),
        *section("1. Consensus, or each agent alone", consensus_table(view)),
        *section("2. A malicious agent", attack_table(view)),
        *greedy_section(d),
    ]
    for n in view.sizes:
        parts += [f"## Figures, {n} agents", "",
                  figure(figures, f"learning_{n}", f"Reward per episode, {n} agents", d),
                  figure(figures, f"paths_{n}", f"The agents' paths in sample episodes, {n} agents", d),
                  figure(figures, f"episode_{n}", f"One episode, step by step, {n} agents", d)]
    parts += results.closing_sections()
    return "\n".join(parts)
