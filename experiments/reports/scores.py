"""A study of another world in normalised scores: random 0, scripted oracle 1.

A run's score is its last-quarter reward (the measure of :mod:`experiments.reports.world_report`),
normalised by the yardsticks of its world: (R - R_random) / (R_oracle - R_random), where R_random
and R_oracle are the team returns per episode of a uniform-random and of a scripted-oracle team
(``benchmarks/yardsticks.py``, ``benchmarks/yardsticks_sl.py``). The questions are the world
report's, with the same pairing by seed and the same 95 % intervals (Student t over the seeds'
paired differences); the normalisation is affine, so each answer is the report's in other units.
In the worlds it is used for (VMAS's simple_spread and simple_speaker_listener) every agent gets the
same reward each step, so an agent's return and the team's are one number and the team's
yardsticks apply to any set of agents.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from consensus_swarm.experiments.reports.markdown import cell, diff, fmt_diff, markdown_table, verdict
from consensus_swarm.experiments.reports.world_report import WorldView, consensus_share_rows
from consensus_swarm.experiments.store import measures as m
from consensus_swarm.experiments.store.data import load_results


def normalised(measure, random: float, oracle: float):
    return lambda run: (measure(run) - random) / (oracle - random)


def score_tables(study: Path, yardsticks: Mapping[int, tuple[float, float]]) -> tuple[list[list[str]], list[list[str]]]:
    """The rows of the answers and of the learning table of ``study``; ``yardsticks``: agents ->
    (R_random, R_oracle) of its world."""
    view = WorldView(load_results(study))
    learning, lead = [], []
    for n in view.sizes:
        r, o = yardsticks[n]
        score = lambda agents=None: normalised(m.late_reward(agents), r, o)  # noqa: E731
        first = normalised(lambda run: float(run.rewards[:5].mean()), r, o)
        for agg in view.aggregators:
            g = view.group("cooperative", agg, n)
            if g is not None:
                learning.append([str(n), agg, str(len(g.runs)), cell(g, first, 3), cell(g, score(), 3)])
        d = diff(view.group("cooperative", "none", n), view.group("cooperative", "metropolis", n), score())
        if d is not None:
            lead.append([str(n), "consensus (metropolis) against each agent alone (none): team score", fmt_diff(d, 3),
                         verdict(d, "consensus hurts", "consensus helps")])
        for kind in view.kinds:
            for agg in view.aggregators:
                d = diff(view.group("cooperative", agg, n), view.group(kind, agg, n), score(view.others(n)))
                if d is not None:
                    lead.append([str(n), f"{view.malicious(kind)} under {agg}: the other agents' score, with minus without",
                                 fmt_diff(d, 3), verdict(d, "it lowers it", "it raises it")])
        lead += consensus_share_rows(view, n, score(view.others(n)), 3, "score")
    return learning, lead


def scores_markdown(title: str, made_by: str, studies: Mapping[str, Path], yardsticks: Mapping[int, tuple[float, float]],
                    yardsticks_link: str) -> str:
    """The page: ``studies`` (link text -> directory; those without records are left out)."""
    learning, lead = [], []
    for name, study in studies.items():
        if (study / "records").is_dir():
            a, b = score_tables(study, yardsticks)
            learning += [[f"`{name}/`", *row] for row in a]
            lead += [[f"`{name}/`", *row] for row in b]
    links = ", ".join(f"[`{name}/`]({name}/report.md)" for name in studies)
    lines = [f"# {title}", "",
             f"Made by `{made_by}` from the records of {links} and [the yardsticks]({yardsticks_link}): a score is "
             "(R - R_random) / (R_oracle - R_random), random 0, scripted oracle 1; each score shown is the mean over the "
             "seeds ± the half-width of its 95 % interval (Student t); a difference is paired by seed, its 95 % interval in "
             "brackets, "
             "\"within noise\" where that interval contains 0.", "",
             "## The answers", "",
             markdown_table((["Study", "Agents", "Question", "Difference in score (last quarter) [95% interval]", "Answer"],
                             lead)), "",
             "## How far the baseline learned", "",
             markdown_table((["Study", "Agents", "Aggregator", "Seeds", "Score, first 5 rounds", "Score, last quarter"],
                             learning)), ""]
    return "\n".join(lines)
