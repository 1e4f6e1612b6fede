"""The report of the resilience grid: which aggregator holds against which adversary kind, at what
cost in reward when nobody attacks, and how fast and how wrongly the agents' detection suspects."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from experiments import measures as m
from experiments.data import Group, Results
from experiments.figures import figure_curves
from experiments.markdown import HOW_TO_READ, NA, Table, cell, diff, figure, fmt_diff, markdown_table, verdict
from experiments.paper_report import _manifest_line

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


def resilience_table(view: ResilienceView, topology: str) -> Table:
    o = view.others(topology)
    header = ["Kind", "Aggregator", "Seeds", "Cooperative agents' reward", "Δ vs no attack (same aggregator)", "holds?",
              "Δ vs metropolis (same kind)", "final distance", "disagreement (critic)", "distance to Agent 1 (critic)",
              "detection: first episode", "false positives"]
    rows = []
    for mode in view.modes:
        for agg in view.aggregators:
            g = view.group(mode, agg, topology)
            if g is None:
                continue
            bad = mode != "cooperative"
            base, metro = view.group("cooperative", agg, topology), view.group(mode, "metropolis", topology)
            attack = diff(base, g, m.reward(o)) if bad else None
            detected = sum(1 for r in g.runs if np.isfinite(m.detection_delay(r)))
            delay = cell(g, m.detection_delay, 1) if detected else "never"
            rows.append([mode, agg, str(len(g.runs)), cell(g, m.reward(o), 1), fmt_diff(attack, 1) if bad else "—",
                         verdict(attack, "fails", "holds (higher)").replace("within noise", "holds") if bad else "—",
                         fmt_diff(diff(metro, g, m.reward(o)), 1) if agg != "metropolis" else "—",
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
                d = diff(view.group("cooperative", agg, topology), view.group(kind, agg, topology), m.reward(o))
                if d is None or d.low is None:
                    continue
                (failed if d.sign < 0 else held).append(f"{agg} ({fmt_diff(d, 1)})")
            if held or failed:
                lines.append(f"- {topology}, **{kind}**: the cooperative agents' reward is not lower than without an attack "
                             f"under {', '.join(held) or 'no aggregator'}; it is lower under {', '.join(failed) or 'none'}.")
        costs = []
        for agg in view.aggregators:
            if agg == "metropolis":
                continue
            d = diff(view.group("cooperative", "metropolis", topology), view.group("cooperative", agg, topology), m.reward(o))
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
    budgets = sorted({(r.config.episodes, r.config.steps) for r in results.runs})
    parts = [
        "# Resilient consensus: which aggregator holds against which adversary",
        "",
        _manifest_line(d),
        f"{len(results.runs)} runs of {len(results.groups())} configurations; "
        + "; ".join(f"{e} episodes of {t} steps" for e, t in budgets)
        + "; episode schedule, Manhattan reward, fixed episodes; the malicious agent is Agent 1 (id 0); detection on.",
        "",
        HOW_TO_READ,
        "*Holds*: the cooperative agents' reward under the attack is not lower, beyond noise, than without an attack "
        "under the same aggregator. *Detection*: the first episode in which a cooperative agent suspected the malicious "
        "agent; *false positives*: agents never malicious that a cooperative agent suspected.",
        "",
        "## Findings",
        "",
        *findings(view),
        "",
    ]
    for topology in view.topologies:
        parts += [f"## {topology}", "", markdown_table(resilience_table(view, topology)), "",
                  figure(figures, f"resilience_{topology}", f"Cooperative agents' reward per episode, {topology}", d)]
    parts += results.missing_section()
    if results.notes:
        parts += ["## Runs not used", "", *[f"- {note}" for note in results.notes], ""]
    return "\n".join(parts)

