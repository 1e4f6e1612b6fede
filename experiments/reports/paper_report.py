"""The report of the paper grid (or of any directory of runs): ``report.md`` and its figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from consensus_swarm.experiments.reports import paper_findings as f
from consensus_swarm.experiments.reports.charts import agent_colour, figure_curves, figure_positions, mode_colour, save
from consensus_swarm.experiments.reports.markdown import NA, NO_PAPER, figure, markdown_table, stat
from consensus_swarm.experiments.reports.paper_tables import (
    END_LABELS,
    PaperView,
    behaviour_with_without_table,
    consensus_table,
    episode_end_table,
    measures_table,
    paper_table,
    percent_table,
    reward_label,
    timing_table,
    with_without_table,
)
from consensus_swarm.experiments.reports.report_parts import report_head
from consensus_swarm.experiments.store import measures as m
from consensus_swarm.experiments.store.data import Results
from consensus_swarm.experiments.store.paper import PaperResults

PAPER_FIGURES: dict[str, tuple[int, int]] = {
    "manhattan": (5, 10), "euclidean": (6, 11), "5-norm": (7, 12), "chebyshev": (8, 13), "combined": (9, 14),
}


def _mode_name(mode: str) -> str:
    return "no malicious agent" if mode == "cooperative" else f"{mode} malicious agent"


def figure_normalised_averages(view: PaperView, paper: PaperResults, out: Path) -> Path | None:
    """Fig. 15: bars of Tables III/IV, ours (error bars: the 95% interval over seeds) with the paper's as markers."""
    keys = [k for k in view.keys if any(view.group(k, x) for x in view.modes)]
    if not keys:
        return None
    n = view.results.agents
    columns = [f"Agent {i + 1}" for i in range(n)] + ["Team"]
    width = 0.8 / len(columns)
    fig = Figure(figsize=(max(10.0, 2.0 * len(keys)), 4.2 * len(view.modes)), layout="constrained")
    axes = fig.subplots(len(view.modes), 1, sharey=True, squeeze=False)[:, 0]
    for ax, mode in zip(axes, view.modes, strict=True):
        malicious = mode != "cooperative"
        x = np.arange(len(keys))
        for c, column in enumerate(columns):
            measure = m.normalised_reward(None if column == "Team" else [c])
            stats = [stat(view.group(k, mode), measure) for k in keys]
            means = [s.mean if s else np.nan for s in stats]
            errs = [s.half_width or 0.0 if s else 0.0 for s in stats]
            offset = (c - (len(columns) - 1) / 2) * width
            ax.bar(
                x + offset,
                means,
                width,
                yerr=errs if any(errs) else None,
                color="black" if column == "Team" else agent_colour(c),
                alpha=0.75,
                label=column,
                capsize=2,
            )
            theirs = [cell.value if (cell := paper.cell(malicious=malicious, normalized=True, reward=k,
                                                        column="team" if column == "Team" else f"agent{c + 1}")) else np.nan
                      for k in keys]
            ax.scatter(x + offset, theirs, marker="x", color="black", s=25, zorder=3,
                       label=f"paper (Table {'IV' if malicious else 'III'})" if c == 0 else None)
        ax.set_xticks(x, [reward_label(k) for k in keys])
        ax.set_title(_mode_name(mode), fontsize=10)
        ax.set_ylabel("normalised average (eq. 35)")
        ax.axhline(0, color="black", lw=0.6)
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.suptitle("Normalised average cumulative reward of each agent and the team (cf. paper Fig. 15); "
                 "bars: ours, error bars: 95% interval over seeds; x: the paper's")
    return save(fig, out / "normalised_averages.png")


def write_figures(view: PaperView, paper: PaperResults, out: Path) -> dict[str, Path | None]:
    others = view.others()
    figures: dict[str, Path | None] = {"normalised_averages": figure_normalised_averages(view, paper, out)}
    for key in view.keys:
        label = reward_label(key)
        rows = [(_mode_name(mode), view.group(key, mode)) for mode in view.modes]
        cf = " (cf. paper Fig. 3)" if key == "manhattan" else ""
        figures[f"positions_{key}"] = figure_positions(rows, f"{label} reward: positions over the steps{cf}",
                                                       out / f"positions_{key}.png")
        for normalised in (False, True):
            paper_fig = PAPER_FIGURES.get(key)
            cf = f" (cf. paper Fig. {paper_fig[int(normalised)]})" if paper_fig else ""
            what = "normalised cumulative reward (eq. 35)" if normalised else "cumulative reward"
            panels = []
            for mode in view.modes:
                g = view.group(key, mode)
                panels.append((f"each agent, {_mode_name(mode)}", what, [
                    (f"Agent {i + 1}" + (" (malicious)" if mode != "cooperative" and i in view.malicious_agents() else ""),
                     g, {"field": "rewards", "agents": [i], "normalised": normalised, "colour": agent_colour(i), "lw": 1.0,
                         "bands": False})
                    for i in range(view.results.agents)]))
            panels.append(("team (mean over agents)", what, [
                (_mode_name(mode), view.group(key, mode), {"field": "rewards", "normalised": normalised,
                                                            "colour": mode_colour(mode)}) for mode in view.modes]))
            name = f"rewards{'_normalised' if normalised else ''}_{key}"
            figures[name] = figure_curves(panels, f"{label} reward: {what} per episode{cf}", out / f"{name}.png",
                                          columns=min(len(panels), 4))
        panels = []
        for net in ("critic", "reward"):
            panels.append((f"Agent 1: distance of its {net} from the cooperative agents' mean", "L2 distance", [
                (_mode_name(mode), view.group(key, mode), {"field": "disagreement", "agents": view.malicious_agents() or [0],
                                                            "net": net, "colour": mode_colour(mode)}) for mode in view.modes]))
            panels.append((f"Agents 2-5: distance to Agent 1's published {net}", "L2 distance", [
                (_mode_name(mode), view.group(key, mode), {"field": "to_malicious", "agents": others, "net": net,
                                                            "colour": mode_colour(mode)}) for mode in view.kinds]))
        figures[f"consensus_{key}"] = figure_curves(panels, f"{label} reward: consensus measures per episode",
                                                    out / f"consensus_{key}.png", columns=2)
        if any(np.isfinite(r.training).any() for mode in view.modes if (g := view.group(key, mode)) for r in g.runs):
            panels = [(f"Agents 2-5: {what}", what, [
                (_mode_name(mode), view.group(key, mode), {"field": "training", "agents": others, "net": measure,
                                                            "colour": mode_colour(mode)}) for mode in view.modes])
                for measure, what in (("reward_loss", "reward-network loss"), ("critic_loss", "critic loss"),
                                      ("actor_loss", "actor loss"), ("entropy", "policy entropy"))]
            figures[f"training_{key}"] = figure_curves(panels, f"{label} reward: training diagnostics per episode (training.csv)",
                                                       out / f"training_{key}.png", columns=4)
    for mode in view.modes:
        panels = []
        for field, what in (("final_distance", "final distance to the consensus cell (cells)"),
                            ("time_on_target", "fraction of steps on the consensus cell")):
            for end in view.ends:
                panels.append((f"team, {_mode_name(mode)}, episodes {END_LABELS[end]}", what, [
                    (reward_label(key), view.group(key, mode, end), {"field": field, "colour": f"C{k}"})
                    for k, key in enumerate(f.distinct_keys(view))]))
        figures[f"reward_independent_{mode}"] = figure_curves(panels, f"Reward-independent measures, {_mode_name(mode)}",
                                                              out / f"reward_independent_{mode}.png", columns=len(view.ends))
    return figures


def build(results: Results, paper: PaperResults, figures: dict[str, Path | None]) -> str:
    view = PaperView(results)
    d = results.directory
    parts = [
        *report_head("Consensus with and without a malicious agent, under five immediate rewards: our runs beside the paper's",
                     results, "{} episodes of {} steps",
                     f"; {results.agents} agents; the malicious agent is Agent 1 (id 0); episodes "
                     + " and ".join(END_LABELS[e] for e in view.ends) + ".", sep=", "),
        f"`{NA}`: not run; `{NO_PAPER}`: the paper has no such value. The n-norm reward is eq. (10) with n = 5; "
        "Chebyshev is eq. (11) as printed; true Chebyshev is `-max(|dx|, |dy|)`, ours. *Agents 2-5* are the agents "
        "that are never malicious.",
        "",
        "## Findings",
        "",
        *f.summary_lines(view, paper),
        "",
        "## 1. Behaviour, whatever the reward's scale",
        "",
        markdown_table(measures_table(view)),
        "",
        "Team means over agents (Agent 1 included). Final distance: Manhattan distance to the consensus cell at episode "
        "end; time on target: fraction of the steps on the cell; both over the last quarter of the episodes. First "
        "episode all on target: the first (1-based) episode in which every agent stood on the cell at the same step.",
        "",
        *f.behaviour_findings(view),
        "",
        "## 2. Consensus",
        "",
        markdown_table(consensus_table(view)),
        "",
        "After each episode's last consensus round (`consensus.csv`), over the last quarter of the episodes: the L2 "
        "distance of an agent's critic or reward-network parameters from the mean of the cooperative agents' "
        "(*disagreement*; 0 on the complete graph, where cooperative agents average the same parameters), and from the "
        "parameters the malicious agent published.",
        "",
    ]
    parts += ["## 3. Without vs with the malicious agent", ""]
    for kind in view.kinds:
        parts += [
            f"### The {kind} malicious agent",
            "",
            markdown_table(with_without_table(view, paper, kind)),
            "",
            markdown_table(behaviour_with_without_table(view, kind)),
            "",
        ]
    if set(view.ends) == {"fixed", "consensus"}:
        parts += ["## 4. What ending episodes at consensus does", "", markdown_table(episode_end_table(view)), "",
                  "The same seeds with the paper's fixed 1000-step episodes and with episodes that end once every agent "
                  "is on the consensus cell; the ratio is per seed, then over seeds.", "",
                  *f.early_ending_findings(view, paper), ""]
    parts += ["## 5. The paper's Tables I-IV beside ours", ""]
    for normalized in (False, True):
        for mode in view.modes:
            what = "after normalisation (eq. 35)" if normalized else "average cumulative reward"
            parts += [f"### {what}, {_mode_name(mode)}", "",
                      markdown_table(paper_table(view, paper, mode=mode, normalized=normalized)), ""]
    parts += [
        "Normalisation: eq. (35) on each agent's vector of per-episode cumulative rewards, averaged over the episodes; "
        "the team value is the mean of the agents' (this reproduces the paper's Table III team column from its agent "
        "columns). The paper's Table II/IV column is set beside every malicious kind.",
        "",
        "## 6. Execution time (Table V) and percent increases (section IV-E)",
        "",
        markdown_table(timing_table(view, paper)),
        "",
        markdown_table(percent_table(view, paper, view.kinds[0] if view.kinds else None)),
        "",
        *f.timing_findings(view, paper),
        "",
        "## 7. Figures",
        "",
    ]
    for key in view.keys:
        paper_fig = PAPER_FIGURES.get(key)
        parts += [f"### {reward_label(key)} reward", "",
                  figure(figures, f"positions_{key}", "Positions over the steps of four episodes", d),
                  figure(figures, f"rewards_{key}", "Cumulative reward per "
                                                    f"episode{f' (cf. paper Fig. {paper_fig[0]})' if paper_fig else ''}", d),
                  figure(figures, f"rewards_normalised_{key}", "Normalised cumulative reward per episode", d),
                  figure(figures, f"consensus_{key}", "Consensus measures per episode", d)]
        if figures.get(f"training_{key}"):
            parts.append(figure(figures, f"training_{key}", "Training diagnostics per episode", d))
    parts += ["### All rewards", "",
              figure(figures, "normalised_averages", "Normalised average cumulative rewards (cf. paper Fig. 15)", d)]
    parts += [figure(figures, f"reward_independent_{mode}", f"Final distance and time on target, {_mode_name(mode)}", d)
              for mode in view.modes]
    parts += [
        "## 8. Where we agree with the paper, where we differ, and why",
        "",
        *f.claim_findings(view),
        *f.ordering_findings(view, paper),
        *f.chebyshev_combined_findings(view, paper),
        *f.scale_note(view),
        "- Normalisation: eq. (35) maps each agent's per-episode vector into [-1, 0] with its own minimum and maximum, "
        "so Tables III/IV describe the shape of the learning curves, not their level.",
        "- Spread: the paper gives one number per cell without seeds; ours carry their 95% intervals, and a difference "
        "inside its interval is not a finding.",
        "",
    ]
    parts += results.closing_sections()
    return "\n".join(parts)
