"""The report of runs in another world than the grid (``swarm reproduce --grid navigation``, or any
runs with ``--env``): does consensus help there, and does a malicious agent lower the others'
reward, under which aggregator. Every comparison is paired by seed, over the last quarter of the
episodes (once the agents have learned: the learning table says where each curve reaches its
plateau, and how much longer the runs went on)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from consensus_swarm.experiments.reports.charts import figure_curves, mode_colour
from consensus_swarm.experiments.reports.markdown import Table, cell, diff, figure, fmt_diff, section, verdict
from consensus_swarm.experiments.reports.report_parts import learning_table as learning_rows
from consensus_swarm.experiments.reports.report_parts import report_head
from consensus_swarm.experiments.reports.trajectories import figure_paths, gif_episode
from consensus_swarm.experiments.store import measures as m
from consensus_swarm.experiments.store.data import Group, Results
from consensus_swarm.experiments.store.stats import Difference, difference

AGGREGATOR_COLOURS = {"none": "tab:gray", "metropolis": "tab:blue", "trimmed-mean": "tab:red", "median": "tab:green",
                      "clipped": "tab:orange", "projection": "tab:purple"}
MEASURE_DIGITS = {"landmark_distance": 3, "collisions": 2}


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

    def group(self, mode: str, aggregator: str, agents: int) -> Group | None:
        return self.results.find(mode=mode, aggregator=self.labels.get(aggregator, aggregator), agents=agents)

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

    def harm_through_consensus(self, kind: str, aggregator: str, agents: int, measure) -> Difference | None:
        """What consensus adds to a malicious agent's harm: (its harm under ``aggregator``) minus
        (its harm under ``none``), each harm the others' ``measure`` with minus without it under
        that aggregator, paired by seed (the grid's ``--attack-alone``); None without the four groups."""
        harms = []
        for agg in ("none", aggregator):
            attacked, clean = self.group(kind, agg, agents), self.group("cooperative", agg, agents)
            if attacked is None or clean is None:
                return None
            with_it, without = attacked.by_seed(measure), clean.by_seed(measure)
            harms.append({s: with_it[s] - without[s] for s in with_it.keys() & without.keys()})
        return difference(*harms)

    def cooperative_curve(self, group: Group) -> np.ndarray:
        e = min(r.episodes for r in group.runs)
        return np.mean([r.rewards[:e].mean(axis=1) for r in group.runs], axis=0)


def consensus_share_rows(view: WorldView, agents: int, measure, digits: int, what: str) -> list[list[str]]:
    """The lead table's rows that set a malicious agent's harm with consensus against its harm
    alone (only where the study ran the kind under ``none`` too)."""
    rows = []
    for kind in view.kinds:
        for agg in (a for a in view.aggregators if a != "none"):
            d = view.harm_through_consensus(kind, agg, agents, measure)
            if d is not None:
                rows.append([str(agents), f"{view.malicious(kind)}: its harm to the other agents' {what} under {agg} minus "
                             "its harm under none (what consensus adds)", fmt_diff(d, digits),
                             verdict(d, "consensus adds to it", "consensus lessens it")])
    return rows


def lead_table(view: WorldView) -> Table:
    """The study's answers in one table: does consensus help; does each malicious agent hurt."""
    header = ["Agents", "Question", "Difference (last quarter) [95% interval]", "Answer"]
    rows = []
    for n in view.sizes:
        alone, together = view.group("cooperative", "none", n), view.group("cooperative", "metropolis", n)
        d = diff(alone, together, m.late_reward())
        if d is not None:
            rows.append([str(n), "consensus (metropolis) against each agent alone (none): team reward",
                         fmt_diff(d, 2), verdict(d, "consensus hurts", "consensus helps")])
        for kind in view.kinds:
            for agg in view.aggregators:
                attack = diff(view.group("cooperative", agg, n), view.group(kind, agg, n), m.late_reward(view.others(n)))
                if attack is not None:
                    rows.append([str(n), f"{view.malicious(kind)} under {agg}: the other agents' reward, with minus without",
                                 fmt_diff(attack, 2), verdict(attack, "it lowers it", "it raises it")])
        rows += consensus_share_rows(view, n, m.late_reward(view.others(n)), 2, "reward")
    return header, rows


def learning_table(view: WorldView) -> Table:
    return learning_rows(("Agents", "Aggregator"), ((str(n), agg, view.group("cooperative", agg, n))
                                                    for n in view.sizes for agg in view.aggregators),
                         plateau="plateau reached at episode", curve=view.cooperative_curve, digits=2)


def consensus_table(view: WorldView) -> Table:
    header = ["Agents", "Aggregator", "Seeds", "Team reward (last quarter)", *view.measures, "disagreement (critic)"]
    rows = []
    for n in view.sizes:
        for agg in view.aggregators:
            g = view.group("cooperative", agg, n)
            if g is None:
                continue
            rows.append([str(n), agg, str(len(g.runs)), cell(g, m.late_reward(), 2),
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
            for agg in view.aggregators:
                g = view.group(kind, agg, n)
                if g is None:
                    continue
                d = diff(view.group("cooperative", agg, n), g, m.late_reward(o))
                detected = sum(1 for r in g.runs if np.isfinite(m.detection_delay(r)))
                rows.append(
                    [
                        str(n),
                        kind,
                        agg,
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


def write_figures(view: WorldView, out: Path) -> dict[str, Path | None]:
    figures: dict[str, Path | None] = {}
    for n in view.sizes:
        panels = [(f"{n} agents, cooperative", "team reward per episode", [
            (agg, view.group("cooperative", agg, n), {"field": "rewards", "colour": AGGREGATOR_COLOURS.get(agg, "tab:green")})
            for agg in view.aggregators])]
        for agg in view.aggregators:
            if agg == "none" and not any(view.group(kind, agg, n) for kind in view.kinds):
                continue  # (no consensus and no attack under it: the first panel has its curve)
            panels.append((f"{n} agents, {agg}", "the other agents' reward per episode", [
                (mode, view.group(mode, agg, n), {"field": "rewards", "agents": view.others(n), "colour": mode_colour(mode)})
                for mode in view.modes]))
        figures[f"learning_{n}"] = figure_curves(panels, f"Reward per episode, {n} agents", out / f"learning_{n}.png",
                                               columns=min(3, len(panels)))  # (no empty panel beside two)
        rows = [(f"{mode}, {agg}", view.group(mode, agg, n)) for agg in view.aggregators for mode in view.modes
                if view.group(mode, agg, n) is not None]
        figures[f"paths_{n}"] = figure_paths(rows, f"The agents' paths in sample episodes, {n} agents", out / f"paths_{n}.png")
        figures[f"episode_{n}"] = gif_episode(
            view.group("cooperative", "metropolis", n) or view.group("cooperative", view.aggregators[0], n),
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
    ]
    for n in view.sizes:
        parts += [f"## Figures, {n} agents", "",
                  figure(figures, f"learning_{n}", f"Reward per episode, {n} agents", d),
                  figure(figures, f"paths_{n}", f"The agents' paths in sample episodes, {n} agents", d),
                  figure(figures, f"episode_{n}", f"One episode, step by step, {n} agents", d)]
    parts += results.closing_sections()
    return "\n".join(parts)
