"""The report of the attacks grid: what each adversary kind does to the cooperative agents, under
both training schedules, on the complete graph and on the ring."""

from __future__ import annotations

from pathlib import Path

from consensus_swarm.experiments.reports.charts import figure_curves, figure_positions, mode_colour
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
    stat,
    verdict,
)
from consensus_swarm.experiments.reports.report_parts import learning_table as learning_rows
from consensus_swarm.experiments.reports.report_parts import report_head
from consensus_swarm.experiments.store import measures as m
from consensus_swarm.experiments.store.data import Group, Results

SCHEDULE_LABELS = {"episode": "episode schedule (reference code: batch updates, 2 rounds per episode)",
                   "step": "step schedule (the paper's eqs. 1-6: one consensus round per step)"}


class AttackView:
    def __init__(self, results: Results) -> None:
        self.results = results
        self.modes = results.values("mode")
        self.kinds = [x for x in self.modes if x != "cooperative"]
        self.schedules = [s for s in ("episode", "step") if s in results.values("schedule")]
        self.topologies = results.values("topology")
        bad = {i for r in results.runs for i in r.malicious}
        self.others = [i for i in range(results.agents) if i not in bad]

    def group(self, mode: str, schedule: str, topology: str) -> Group | None:
        return self.results.find(mode=mode, schedule=schedule, topology=topology)


def lead_table(view: AttackView) -> Table:
    """The study's answer: per kind, what it does to Agents 2-5's reward after learning, under each
    schedule and graph (with minus without the malicious agent)."""
    header = ["Kind", *(f"{s} schedule, {t}" for s in view.schedules for t in view.topologies)]
    rows = [[kind, *(outcome(diff(view.group("cooperative", s, t), view.group(kind, s, t), m.late_reward(view.others)), 0)
                     for s in view.schedules for t in view.topologies)] for kind in view.kinds]
    return header, rows


def learning_table(view: AttackView) -> Table:
    return learning_rows(("Schedule", "Graph"), ((s, t, view.group("cooperative", s, t))
                                                 for s in view.schedules for t in view.topologies))


def attack_table(view: AttackView, schedule: str) -> Table:
    o = view.others
    header = ["Kind", "Graph", "Seeds", "Team reward", "Δ team vs cooperative", "Agents 2-5: Δ reward", "verdict",
              "Agents 2-5: final distance", "Δ final distance", "disagreement (critic)", "distance to Agent 1's critic"]
    rows = []
    for topology in view.topologies:
        base = view.group("cooperative", schedule, topology)
        for mode in view.modes:
            g = view.group(mode, schedule, topology)
            if g is None:
                continue
            bad = mode != "cooperative"
            team, rest = diff(base, g, m.reward()), diff(base, g, m.reward(o))
            rows.append([mode, topology, str(len(g.runs)), cell(g, m.reward(), 1),
                         fmt_diff(team, 1) if bad else "—", fmt_diff(rest, 1) if bad else "—",
                         verdict(rest, "hurts", "helps") if bad else "—",
                         cell(g, m.final_distance(o), 2), fmt_diff(diff(base, g, m.final_distance(o)), 2) if bad else "—",
                         cell(g, m.disagreement("critic", o), 4),
                         cell(g, m.distance_to_malicious("critic", o), 3) if bad else "—"])
    return header, rows


def attack_findings(view: AttackView) -> list[str]:
    """Which kinds hurt the cooperative agents, by how much, under which schedule and graph."""
    lines = []
    o = view.others
    for kind in view.kinds:
        hurt, noise, helped = [], [], []
        for schedule in view.schedules:
            for topology in view.topologies:
                base, g = view.group("cooperative", schedule, topology), view.group(kind, schedule, topology)
                d = diff(base, g, m.reward(o))
                if d is None or d.low is None:
                    continue
                before, after = stat(base, m.reward(o)), stat(g, m.reward(o))
                text = f"{schedule} schedule on {topology}: {fmt_diff(d, 1)} (from {before.mean:.1f} to {after.mean:.1f})"
                (hurt if d.sign < 0 else helped if d.sign > 0 else noise).append(text)
        parts = []
        if hurt:
            parts.append("**hurts** the cooperative agents (Agents 2-5's reward per episode, with − without) under the "
                         + "; ".join(hurt))
        if helped:
            parts.append("raises their reward under the " + "; ".join(helped))
        if noise:
            parts.append("changes it within noise under the " + "; ".join(noise))
        if parts:
            lines.append(f"- **{kind}**: " + "; it ".join(parts) + ".")
    return lines or [f"- {NA}: no kind was run beside the cooperative baseline with two seeds or more."]


def write_figures(view: AttackView, out: Path) -> dict[str, Path | None]:
    figures: dict[str, Path | None] = {}
    o = view.others
    for schedule in view.schedules:
        panels = []
        for topology in view.topologies:
            for field, what, net in (("rewards", "Agents 2-5: cumulative reward", None),
                                     ("final_distance", "Agents 2-5: final distance (cells)", None),
                                     ("disagreement", "Agents 2-5: disagreement, critic", "critic"),
                                     ("to_malicious", "Agents 2-5: distance to Agent 1's published critic", "critic")):
                modes = view.kinds if field == "to_malicious" else view.modes
                panels.append((f"{topology}: {what}", what.split(": ")[1], [
                    (mode, view.group(mode, schedule, topology),
                     {"field": field, "agents": o, "net": net, "colour": mode_colour(mode)}) for mode in modes]))
        figures[f"attacks_{schedule}"] = figure_curves(panels, f"Adversary kinds, {SCHEDULE_LABELS[schedule]}",
                                                       out / f"attacks_{schedule}.png", columns=4)
        topology = view.topologies[0] if view.topologies else None
        if topology:
            rows = [(f"{mode}, {topology}", view.group(mode, schedule, topology)) for mode in view.modes]
            figures[f"positions_{schedule}"] = figure_positions(rows, f"Positions over the steps, {SCHEDULE_LABELS[schedule]}",
                                                                out / f"positions_{schedule}.png")
    return figures


def build(results: Results, figures: dict[str, Path | None]) -> str:
    view = AttackView(results)
    d = results.directory
    parts = [
        *report_head("What each adversary kind does to consensus", results, "{} schedule: {} episodes of {} steps",
                     f"; {results.agents} agents, Manhattan reward, fixed episodes; the malicious agent is Agent 1 (id 0).",
                     key=lambda c: (c.learning.schedule, c.episodes, c.steps)),
        "Every Δ is the configuration minus the cooperative baseline on the same graph and schedule, same seeds. "
        "*Agents 2-5*: the agents that are never malicious; *disagreement*: the L2 distance of their critic from "
        "the cooperative agents' mean; last quarter of the episodes for distances.",
        "",
        *section("What each kind does, after learning", lead_table(view),
                 "Each cell: Agents 2-5's reward per episode with the malicious agent minus without it, same schedule, "
                 "graph and seeds, over the last quarter of the episodes; **hurts** where the 95% interval is below 0. The "
                 "findings and tables below average over every episode, as the paper's tables do."),
        *section("Learning: the cooperative baseline's plateau", learning_table(view), PLATEAU_NOTE),
        "## Findings",
        "",
        *attack_findings(view),
        "",
    ]
    for schedule in view.schedules:
        parts += [*section(SCHEDULE_LABELS[schedule].capitalize(), attack_table(view, schedule)),
                  figure(figures, f"attacks_{schedule}", f"Per episode, {schedule} schedule", d),
                  figure(figures, f"positions_{schedule}", f"Positions over the steps, {schedule} schedule", d)]
    parts += results.closing_sections()
    return "\n".join(parts)
