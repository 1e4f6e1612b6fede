"""The report of the resilience grid: which aggregator holds against which adversary kind once the
agents have learned (the last quarter of the episodes, past the baseline's plateau), at what cost
in reward when nobody attacks, and how fast and how wrongly the agents' detection suspects."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from consensus_swarm.experiments.reports.charts import figure_curves
from consensus_swarm.experiments.reports.markdown import (
    NA,
    PLATEAU_NOTE,
    Table,
    cell,
    diff,
    figure,
    fmt_diff,
    outcome,
    section,
    verdict,
)
from consensus_swarm.experiments.reports.report_parts import learning_table as learning_rows
from consensus_swarm.experiments.reports.report_parts import report_head
from consensus_swarm.experiments.store import measures as m
from consensus_swarm.experiments.store.data import Group, Results

AGGREGATOR_COLOURS = ["tab:blue", "tab:red", "tab:green", "tab:orange", "tab:purple", "tab:brown"]


class ResilienceView:
    def __init__(self, results: Results) -> None:
        self.results = results
        self.modes = results.values("mode")
        self.kinds = [x for x in self.modes if x != "cooperative"]
        present = results.values("aggregator")
        self.aggregators = (["metropolis"] if "metropolis" in present else []) + [a for a in present if a != "metropolis"]
        self.topologies = results.values("topology")
        bad = {i for r in results.runs for i in r.malicious}
        self.bad = sorted(bad)

    def group(self, mode: str, aggregator: str, topology: str) -> Group | None:
        return self.results.find(mode=mode, aggregator=aggregator, topology=topology)

    def others(self, topology: str) -> list[int]:
        n = max((r.config.agents for r in self.results.runs if r.setting.topology == topology), default=0)
        return [i for i in range(n) if i not in self.bad]


def lead_table(view: ResilienceView) -> Table:
    """The study's answer: per kind and graph, what each aggregator lets the attack do to the
    cooperative agents' reward after learning (with minus without the attack, same aggregator)."""
    header = ["Kind", "Graph", *view.aggregators]
    rows = []
    for kind in view.kinds:
        for topology in view.topologies:
            o = view.others(topology)
            rows.append([kind, topology, *(outcome(diff(view.group("cooperative", agg, topology), view.group(kind, agg, topology),
                                                         m.late_reward(o)), 1) for agg in view.aggregators)])
    return header, rows


def learning_table(view: ResilienceView) -> Table:
    return learning_rows(("Graph", "Aggregator"), ((t, agg, view.group("cooperative", agg, t))
                                                   for t in view.topologies for agg in view.aggregators))


def cost_table(view: ResilienceView) -> Table:
    """What each defence costs when nobody attacks, after learning: its cooperative reward minus metropolis's."""
    header = ["Graph", "Aggregator", "Cooperative reward (last quarter)", "Δ vs metropolis", ""]
    rows = []
    for topology in view.topologies:
        base = view.group("cooperative", "metropolis", topology)
        for agg in view.aggregators:
            g = view.group("cooperative", agg, topology)
            if g is None:
                continue
            d = diff(base, g, m.late_reward()) if agg != "metropolis" else None
            rows.append([topology, agg, cell(g, m.late_reward(), 1), fmt_diff(d, 1) if d else "—",
                         verdict(d, "costs reward", "gains reward") if d else "—"])
    return header, rows


def detection_table(view: ResilienceView) -> Table:
    """Over every seed and aggregator: in how many runs the malicious agent was suspected, from
    which episode, and how many honest agents were suspected."""
    header = ["Graph", "Kind", "Runs", "Malicious agent suspected", "first episode (mean, range)", "Honest agents suspected",
              "Runs with a false suspicion"]
    rows = []
    for topology in view.topologies:
        for mode in view.modes:
            runs = [r for agg in view.aggregators if (g := view.group(mode, agg, topology)) for r in g.runs]
            if not runs:
                continue
            delays = [m.detection_delay(r) for r in runs]
            seen = [x for x in delays if np.isfinite(x)]
            false = [m.false_positives(r) for r in runs]
            rows.append(
                [
                    topology,
                    mode,
                    str(len(runs)),
                    "—" if mode == "cooperative" else f"{len(seen)} of {len(runs)}",
                    f"{np.mean(seen):.1f} ({min(seen):.0f}-{max(seen):.0f})"
                    if seen
                    else ("—" if mode == "cooperative" else "never"),
                    f"{int(sum(false))}",
                    f"{sum(1 for x in false if x)} of {len(runs)}",
                ]
            )
    return header, rows


def resilience_table(view: ResilienceView, topology: str) -> Table:
    o = view.others(topology)
    header = [
        "Kind",
        "Aggregator",
        "Seeds",
        "Cooperative agents' reward (last quarter)",
        "Δ vs no attack (same aggregator)",
        "holds?",
        "Δ vs metropolis (same kind)",
        "final distance",
        "disagreement (critic)",
        "distance to Agent 1 (critic)",
        "detection: first episode",
        "false positives",
    ]
    rows = []
    for mode in view.modes:
        for agg in view.aggregators:
            g = view.group(mode, agg, topology)
            if g is None:
                continue
            bad = mode != "cooperative"
            base, metro = view.group("cooperative", agg, topology), view.group(mode, "metropolis", topology)
            attack = diff(base, g, m.late_reward(o)) if bad else None
            detected = sum(1 for r in g.runs if np.isfinite(m.detection_delay(r)))
            delay = cell(g, m.detection_delay, 1) if detected else "never"
            rows.append([mode, agg, str(len(g.runs)), cell(g, m.late_reward(o), 1), fmt_diff(attack, 1) if bad else "—",
                         verdict(attack, "fails", "holds (higher)").replace("within noise", "holds") if bad else "—",
                         fmt_diff(diff(metro, g, m.late_reward(o)), 1) if agg != "metropolis" else "—",
                         cell(g, m.final_distance(o), 2), cell(g, m.disagreement("critic", o), 3),
                         cell(g, m.distance_to_malicious("critic", o), 2) if bad else "—",
                         (delay + ("" if detected == len(g.runs) else f" ({detected}/{len(g.runs)} seeds)")) if bad else "—",
                         cell(g, m.false_positives, 1)])
    return header, rows


def findings(view: ResilienceView) -> list[str]:
    lines = []
    for topology in view.topologies:
        o = view.others(topology)
        for kind in view.kinds:
            held, failed = [], []
            for agg in view.aggregators:
                d = diff(view.group("cooperative", agg, topology), view.group(kind, agg, topology), m.late_reward(o))
                if d is None or d.low is None:
                    continue
                (failed if d.sign < 0 else held).append(f"{agg} ({fmt_diff(d, 1)})")
            if held or failed:
                lower = f"it is lower under {', '.join(failed)}" if failed else "it is lower beyond noise under no aggregator"
                lines.append(f"- {topology}, **{kind}**: the cooperative agents' reward is not lower than without an attack "
                             f"under {', '.join(held) or 'no aggregator'}; {lower}.")
        costs = []
        for agg in view.aggregators:
            if agg == "metropolis":
                continue
            d = diff(
                view.group("cooperative", "metropolis", topology), view.group("cooperative", agg, topology), m.late_reward(o)
            )
            if d is not None:
                costs.append(f"{agg} {fmt_diff(d, 1)}")
        if costs:
            lines.append(f"- {topology}, nobody attacking: the cooperative agents' reward with each aggregator minus with "
                         f"metropolis: {'; '.join(costs)}.")
        fp = [int(m.false_positives(r)) for agg in view.aggregators if (g := view.group("cooperative", agg, topology))
              for r in g.runs]
        if fp:
            lines.append(f"- {topology}: false positives without an attack: {sum(fp)} suspected agents over {len(fp)} runs.")
        for kind in view.kinds:
            delays = [m.detection_delay(r) for agg in view.aggregators if (g := view.group(kind, agg, topology)) for r in g.runs]
            seen = [d for d in delays if np.isfinite(d)]
            if delays:
                what = (f"suspected in {len(seen)} of {len(delays)} runs, first in episode {np.mean(seen):.1f} on average"
                        if seen else f"never suspected in {len(delays)} runs")
                lines.append(f"- {topology}, {kind}: {what}.")
    return lines or [f"- {NA}: no adversary kind was run beside the cooperative baseline with two seeds or more."]


def write_figures(view: ResilienceView, out: Path) -> dict[str, Path | None]:
    figures: dict[str, Path | None] = {}
    for topology in view.topologies:
        o = view.others(topology)
        panels = [(f"{topology}: {mode}", "cooperative agents' reward", [
            (agg, view.group(mode, agg, topology), {"field": "rewards", "agents": o,
                                                     "colour": AGGREGATOR_COLOURS[k % len(AGGREGATOR_COLOURS)]})
            for k, agg in enumerate(view.aggregators)]) for mode in view.modes]
        figures[f"resilience_{topology}"] = figure_curves(panels, f"Cooperative agents' reward per episode, {topology}, per "
                                                          "aggregator (cf. RPBCAC's figures)", out / f"resilience_{topology}.png",
                                                          columns=4)
    return figures


def build(results: Results, figures: dict[str, Path | None]) -> str:
    view = ResilienceView(results)
    d = results.directory
    parts = [
        *report_head("Resilient consensus: which aggregator holds against which adversary", results, "{} episodes of {} steps",
                     "; episode schedule, Manhattan reward, fixed episodes; the malicious agent is Agent 1 (id 0); "
                     "detection on."),
        "*Holds*: the cooperative agents' reward under the attack is not lower, beyond noise, than without an attack "
        "under the same aggregator. Rewards are per episode over the last quarter of the episodes, once the agents "
        "have learned (see *Learning*). *Detection*: the first episode in which a cooperative agent suspected the "
        "malicious agent; *false positives*: agents never malicious that a cooperative agent suspected.",
        "",
        *section("Which defence holds against which attack, after learning", lead_table(view),
                 "Each cell: the cooperative agents' reward per episode with the attack minus without it, same aggregator "
                 "and seeds, last quarter of the episodes; **hurts** where the 95% interval is below 0."),
        "## Findings",
        "",
        *findings(view),
        "",
        *section("Learning: the cooperative baseline's plateau", learning_table(view), PLATEAU_NOTE),
        *section("What a defence costs when nobody attacks", cost_table(view)),
        *section("Detection", detection_table(view)),
    ]
    for topology in view.topologies:
        parts += [*section(topology, resilience_table(view, topology)),
                  figure(figures, f"resilience_{topology}", f"Cooperative agents' reward per episode, {topology}", d)]
    parts += results.closing_sections()
    return "\n".join(parts)

