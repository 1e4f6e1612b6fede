"""``swarm report DIR``: the paper's Tables I-V and Figures 3, 5-15 from the runs under DIR.

Every run directory below DIR (one with ``config.yaml``, ``episodes.csv`` and ``summary.json``,
as ``swarm run`` and ``swarm reproduce`` write them) is one seed of one configuration: a reward
and whether the malicious agent is present. The report puts our mean and sample standard
deviation over the seeds beside the paper's value for every cell (the paper's numbers are the
package data of :mod:`coordinator.paper_results`), adds the reward-independent measures the
paper does not report, draws the figures, and says, from the numbers, where we agree with the
paper and where not, and why.

Anything missing (a configuration not run, a run without trajectories) shows as ``n/a``.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from coordinator.experiments import MANIFEST
from coordinator.outputs import atomic_write, normalise, percent_increase
from coordinator.paper_results import PAPER_AGENTS, PAPER_REWARDS, REWARD_LABELS, TABLES, PaperResults, load_paper_results
from protocol.config import ConfigError, RunConfig, load_config_file

NA = "n/a"
NO_PAPER = "—"  # the paper has no such row (chebyshev-true) or column
EXTRA_REWARDS: tuple[str, ...] = ("chebyshev-true",)  # always shown after the paper's five
# The paper's figures of the per-episode rewards of each reward function: (raw, normalised).
PAPER_FIGURES: dict[str, tuple[int, int]] = {
    "manhattan": (5, 10), "euclidean": (6, 11), "5-norm": (7, 12), "chebyshev": (8, 13), "combined": (9, 14),
}
MODES: tuple[bool, ...] = (False, True)  # without, with the malicious agent
MALICIOUS_AGENT = 0  # the paper's Agent 1


class ReportError(ValueError):
    """A directory the report cannot be written from; the message is one line."""


def reward_key(cfg: RunConfig) -> str:
    """The paper's name of a run's reward: ``n-norm`` becomes ``5-norm`` (eq. 10 with its n)."""
    return f"{cfg.n_norm:g}-norm" if cfg.reward == "n-norm" else cfg.reward


def reward_label(key: str) -> str:
    return REWARD_LABELS.get(key) or {"chebyshev-true": "true Chebyshev"}.get(key, key)


def mode_label(malicious: bool) -> str:
    return "with the malicious agent" if malicious else "without a malicious agent"


# ---------------------------------------------------------------------------------------- data
@dataclass
class RunData:
    """One run directory: its configuration, its summary and its per-episode metrics as arrays."""

    path: Path
    config: RunConfig
    summary: dict
    rewards: np.ndarray  # (E, N) cumulative reward of each agent in each episode
    steps: np.ndarray  # (E,) episode lengths
    terminated: np.ndarray  # (E,) every agent on the consensus cell at the end
    final_distance: np.ndarray  # (E, N) Manhattan distance to the consensus cell at episode end
    time_on_target: np.ndarray  # (E, N) fraction of the episode's steps on the consensus cell

    @property
    def key(self) -> str:
        return reward_key(self.config)

    @property
    def malicious(self) -> bool:
        return bool(self.config.malicious)

    @property
    def seed(self) -> int:
        return self.config.seed

    @property
    def episodes(self) -> int:
        return len(self.steps)

    def normalised_rewards(self) -> np.ndarray:
        """Eq. (35) on each agent's vector of per-episode cumulative rewards, as in the summary."""
        return np.stack([normalise(self.rewards[:, i]) for i in range(self.rewards.shape[1])], axis=1)

    def trajectories(self) -> dict[str, np.ndarray] | None:
        path = self.path / "trajectories.npz"
        if not path.exists():
            return None
        with np.load(path) as data:
            return {k: data[k] for k in data.files}


def _read_episodes(path: Path, agents: int) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    episodes = sorted({int(r["episode"]) for r in rows})
    index = {e: k for k, e in enumerate(episodes)}
    shape = (len(episodes), agents)
    out = {
        "rewards": np.full(shape, np.nan), "final_distance": np.full(shape, np.nan), "time_on_target": np.full(shape, np.nan),
        "steps": np.zeros(len(episodes), dtype=np.int64), "terminated": np.zeros(len(episodes), dtype=bool),
    }
    for r in rows:
        k, i = index[int(r["episode"])], int(r["agent"])
        out["rewards"][k, i] = float(r["reward"])
        out["final_distance"][k, i] = float(r["final_distance"])
        out["time_on_target"][k, i] = float(r["time_on_target"])
        out["steps"][k] = int(r["steps"])
        out["terminated"][k] = r["terminated"] == "True"
    return out


def load_run(run_dir: Path) -> RunData | str:
    """The run in ``run_dir``, or the reason it cannot be used (one line)."""
    try:
        cfg = RunConfig.model_validate(load_config_file(run_dir / "config.yaml"))
        summary = json.loads((run_dir / "summary.json").read_text())
        arrays = _read_episodes(run_dir / "episodes.csv", cfg.agents)
    except ConfigError as exc:
        return str(exc)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return f"{run_dir}: unreadable run ({type(exc).__name__}: {exc})"
    fields = ("mean_reward", "mean_normalized_reward")
    agents = summary.get("agents") if isinstance(summary, dict) else None
    if (not isinstance(agents, list) or len(agents) != cfg.agents or not isinstance(summary.get("team"), dict)
            or any(f not in a for a in agents + [summary["team"]] for f in fields)):
        return f"{run_dir}: summary.json lacks the per-agent and team averages; not used"
    run = RunData(run_dir, cfg, summary, **arrays)
    if summary.get("episodes") != cfg.episodes or run.episodes != cfg.episodes:
        return f"{run_dir}: incomplete ({run.episodes} of {cfg.episodes} episodes); not used"
    return run


@dataclass
class Results:
    """Every usable run under a directory, grouped by (reward, malicious agent present)."""

    directory: Path
    runs: list[RunData]
    notes: list[str]

    @property
    def agents(self) -> int:
        return max(r.config.agents for r in self.runs)

    @property
    def keys(self) -> list[str]:
        """Rows of every table: the paper's five rewards, true Chebyshev, then any other reward run."""
        fixed = list(PAPER_REWARDS) + list(EXTRA_REWARDS)
        return fixed + sorted({r.key for r in self.runs} - set(fixed))

    def group(self, key: str, malicious: bool) -> list[RunData]:
        return sorted((r for r in self.runs if r.key == key and r.malicious == malicious), key=lambda r: r.seed)


def load_results(directory: Path) -> Results:
    """Every run directory below ``directory``; a :class:`ReportError` when there is none."""
    directory = Path(directory)
    if not directory.is_dir():
        raise ReportError(f"{directory}: no such directory; give the --out directory of swarm reproduce")
    runs: list[RunData] = []
    notes: list[str] = []
    for summary in sorted(directory.rglob("summary.json")):
        if not (summary.parent / "config.yaml").exists() or not (summary.parent / "episodes.csv").exists():
            continue
        loaded = load_run(summary.parent)
        (runs if isinstance(loaded, RunData) else notes).append(loaded)
    if not runs:
        why = f" ({len(notes)} unusable: {notes[0]})" if notes else ""
        raise ReportError(f"{directory}: no complete runs (run directories with summary.json) found{why}; run swarm reproduce --out {directory} first")
    return Results(directory, runs, notes)


# ------------------------------------------------------------------------------------ numbers
@dataclass(frozen=True)
class Stat:
    """Mean and sample standard deviation (ddof 1) over seeds; no deviation for one seed."""

    mean: float
    std: float | None
    n: int

    @classmethod
    def of(cls, values) -> "Stat | None":
        v = np.asarray([x for x in values if x is not None], dtype=np.float64)
        if v.size == 0:
            return None
        return cls(float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else None, int(v.size))


def fmt(stat: Stat | None, digits: int) -> str:
    if stat is None:
        return NA
    return f"{stat.mean:.{digits}f}" + (f" ± {stat.std:.{digits}f}" if stat.std is not None else "")


def fmt_value(x: float | None, digits: int, signed: bool = False) -> str:
    if x is None:
        return NA
    return f"{x:+.{digits}f}" if signed else f"{x:.{digits}f}"


def _reward_field(normalized: bool) -> str:
    return "mean_normalized_reward" if normalized else "mean_reward"


def agent_stat(runs: list[RunData], agent: int, normalized: bool) -> Stat | None:
    """Tables I-IV, one agent's cell: its average cumulative reward over the episodes, over seeds."""
    return Stat.of([r.summary["agents"][agent][_reward_field(normalized)] for r in runs if agent < r.config.agents])


def team_stat(runs: list[RunData], normalized: bool) -> Stat | None:
    """Tables I-IV, the team cell: the mean over agents (normalised: of the agents' normalised averages)."""
    return Stat.of([r.summary["team"][_reward_field(normalized)] for r in runs])


def team_mean(results: Results, key: str, malicious: bool, normalized: bool) -> float | None:
    stat = team_stat(results.group(key, malicious), normalized)
    return None if stat is None else stat.mean


def safe_percent_increase(initial: float | None, final: float | None) -> float | None:
    """Table V's percent increase, or None when a value is missing or the initial one is 0."""
    if initial is None or final is None or initial == 0:
        return None
    return percent_increase(initial, final)


def our_percent_increase(results: Results, key: str, *, malicious: bool, normalized: bool) -> float | None:
    """Section IV-E: ``100 (final - initial) / |initial|`` of the team reward, Manhattan as initial."""
    return safe_percent_increase(team_mean(results, "manhattan", malicious, normalized), team_mean(results, key, malicious, normalized))


def paper_team(paper: PaperResults, key: str, malicious: bool, normalized: bool) -> float | None:
    cell = paper.cell(malicious=malicious, normalized=normalized, reward=key, column="team")
    return None if cell is None else cell.value


def paper_percent_from_tables(paper: PaperResults, key: str, *, malicious: bool, normalized: bool) -> float | None:
    """The percent increase recomputed from the paper's own Tables I-IV."""
    return safe_percent_increase(paper_team(paper, "manhattan", malicious, normalized), paper_team(paper, key, malicious, normalized))


# ------------------------------------------------------------------------------------- tables
Table = tuple[list[str], list[list[str]]]


def markdown_table(table: Table) -> str:
    header, rows = table
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def _seeds(runs: list[RunData]) -> str:
    return f"{len(runs)} seed" + ("" if len(runs) == 1 else "s")


def reward_table(results: Results, paper: PaperResults, *, malicious: bool, normalized: bool) -> Table:
    """Table I, II, III or IV: per reward a row of ours (mean ± std over seeds) and one of the paper's."""
    n = results.agents
    digits = 4 if normalized else 2
    table_id = TABLES[malicious, normalized]
    header = ["Reward", "Source"] + [f"Agent {i + 1}" for i in range(n)] + ["Team"]
    rows = []
    for key in results.keys:
        runs = results.group(key, malicious)
        if not runs and key not in PAPER_REWARDS + EXTRA_REWARDS:
            continue
        ours = [fmt(agent_stat(runs, i, normalized), digits) for i in range(n)] + [fmt(team_stat(runs, normalized), digits)]
        rows.append([reward_label(key), f"ours ({_seeds(runs)})" if runs else "ours"] + ours)
        theirs = []
        for column in [f"agent{i + 1}" for i in range(n)] + ["team"]:
            cell = paper.cell(malicious=malicious, normalized=normalized, reward=key, column=column)
            theirs.append(NO_PAPER if cell is None else f"{cell.value:.{digits}f}")
        rows.append(["", f"paper (Table {table_id})"] + theirs)
    return header, rows


def timing_table(results: Results, paper: PaperResults) -> Table:
    """Table V: wall time per configuration (mean over seeds) and as a multiple of Manhattan's."""
    header = [
        "Reward", "ours, without (s)", "ours, with (s)", "ours vs Manhattan (without / with)",
        "paper (s)", "paper, normalized (s)", "paper vs Manhattan (before / after norm.)",
    ]

    def wall(key: str, malicious: bool) -> Stat | None:
        return Stat.of([r.summary.get("wall_time_seconds") for r in results.group(key, malicious)])

    rows = []
    for key in results.keys:
        ours = [wall(key, m) for m in MODES]
        base = [wall("manhattan", m) for m in MODES]
        ratios = [None if o is None or b is None or b.mean == 0 else o.mean / b.mean for o, b in zip(ours, base, strict=True)]
        times = [paper.timings.get((key, norm)) for norm in (False, True)]
        if key == "manhattan":
            paper_ratios = [1.0 if t is not None else None for t in times]
        else:
            paper_ratios = [None if (r := paper.time_ratio.get((key, norm))) is None else r.value for norm in (False, True)]
        rows.append([
            reward_label(key), fmt(ours[0], 1), fmt(ours[1], 1),
            " / ".join(f"{fmt_value(r, 2)}x" if r is not None else NA for r in ratios),
            NO_PAPER if times[0] is None else f"{times[0].value:.2f} ± {times[0].spread:.2f}",
            NO_PAPER if times[1] is None else f"{times[1].value:.2f} ± {times[1].spread:.2f}",
            NO_PAPER if paper_ratios[0] is None else " / ".join(f"{r:.2f}x" for r in paper_ratios),
        ])
    return header, rows


def percent_table(results: Results, paper: PaperResults) -> Table:
    """Section IV-E: percent increase of the team reward over Manhattan's, ours beside the paper's."""
    header = ["Reward"]
    for normalized in (False, True):
        for malicious in MODES:
            what = f"{'after' if normalized else 'before'} norm., {'with' if malicious else 'without'} malicious"
            header += [f"{what}: ours", "paper"]
    rows = []
    for key in results.keys:
        if key == "manhattan":
            continue
        row = [reward_label(key)]
        for normalized in (False, True):
            for malicious in MODES:
                ours = our_percent_increase(results, key, malicious=malicious, normalized=normalized)
                theirs = paper.percent_increase.get((key, normalized, malicious))
                row += [fmt_value(ours, 2, signed=True) + ("%" if ours is not None else ""),
                        NO_PAPER if theirs is None else f"{theirs.value:+.2f}%"]
        rows.append(row)
    return header, rows


@dataclass(frozen=True)
class Measures:
    """Reward-independent measures of one configuration, each over its seeds."""

    seeds: int
    episode_length: Stat | None
    final_distance: Stat | None
    final_distance_last_quarter: Stat | None
    on_target: Stat | None
    first_all_on_target: Stat | None  # 1-based episode number
    reached_seeds: int
    episodes_all_on_target: Stat | None


def _last_quarter(run: RunData) -> slice:
    return slice(run.episodes - max(run.episodes // 4, 1), None)


def measures(runs: list[RunData]) -> Measures:
    first = [r.summary.get("first_episode_all_on_target") for r in runs]
    return Measures(
        seeds=len(runs),
        episode_length=Stat.of([r.steps.mean() for r in runs]),
        final_distance=Stat.of([r.final_distance.mean() for r in runs]),
        final_distance_last_quarter=Stat.of([r.final_distance[_last_quarter(r)].mean() for r in runs]),
        on_target=Stat.of([r.time_on_target.mean() for r in runs]),
        first_all_on_target=Stat.of([None if f is None else f + 1 for f in first]),
        reached_seeds=sum(f is not None for f in first),
        episodes_all_on_target=Stat.of([r.summary.get("episodes_all_on_target") for r in runs]),
    )


def measures_table(results: Results) -> Table:
    header = [
        "Reward", "Malicious agent", "Seeds", "Episode length (steps)", "Final distance (cells)",
        "Final distance, last quarter of episodes", "Fraction of steps on target",
        "First episode with all on target", "Episodes with all on target",
    ]
    rows = []
    for key in results.keys:
        for malicious in MODES:
            runs = results.group(key, malicious)
            m = measures(runs)
            if not runs:
                first = NA
            elif m.reached_seeds == 0:
                first = "never"
            else:
                first = fmt(m.first_all_on_target, 1) + ("" if m.reached_seeds == m.seeds else f" ({m.reached_seeds}/{m.seeds} seeds)")
            rows.append([
                reward_label(key), "yes" if malicious else "no", str(m.seeds),
                fmt(m.episode_length, 1), fmt(m.final_distance, 2), fmt(m.final_distance_last_quarter, 2),
                fmt(m.on_target, 3), first, fmt(m.episodes_all_on_target, 1),
            ])
    return header, rows


# ------------------------------------------------------------------------------------ figures
AGENT_COLOURS = ["tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown", "tab:pink",
                 "tab:gray", "tab:olive", "tab:cyan"]
MODE_COLOURS = {False: "tab:blue", True: "tab:red"}


def _agent_colour(i: int) -> str:
    return AGENT_COLOURS[i % len(AGENT_COLOURS)]


def _agent_name(i: int, malicious: bool) -> str:
    return f"Agent {i + 1}" + (" (malicious)" if malicious and i == MALICIOUS_AGENT else "")


def _episode_axis(ax) -> None:
    ax.set_xlabel("episode")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def figure_episodes(episodes: int) -> list[int]:
    """Fig. 3's episodes 50, 100, 150, 200 (1-based) of 200; evenly spaced quarters of shorter runs."""
    return sorted({min(max(round(episodes * k / 4), 1), episodes) for k in range(1, 5)})


def figure_positions(results: Results, key: str, out: Path) -> Path | None:
    """Fig. 3: every agent's position (cell index, the paper's x with x_des = 35) over the steps of
    four episodes, without (top) and with (bottom) the malicious agent, for the lowest seed."""
    chosen = {}
    for malicious in MODES:
        with_traj = [(r, t) for r in results.group(key, malicious) if (t := r.trajectories()) is not None]
        if with_traj:
            chosen[malicious] = with_traj[0]
    if not chosen:
        return None
    shown = figure_episodes(min(r.episodes for r, _ in chosen.values()))
    fig = Figure(figsize=(4 * len(shown), 7), layout="constrained")
    axes = fig.subplots(2, len(shown), squeeze=False, sharey=True)
    for row, malicious in enumerate(MODES):
        if malicious not in chosen:
            for ax in axes[row]:
                ax.text(0.5, 0.5, f"{NA}: no run {mode_label(malicious)}", ha="center", va="center", transform=ax.transAxes)
                ax.set_axis_off()
            continue
        run, traj = chosen[malicious]
        target = run.config.grid_size**2 - 1
        for col, episode in enumerate(shown):
            ax = axes[row][col]
            length = int(traj["lengths"][episode - 1])
            positions = traj["positions"][episode - 1, : length + 1]
            for i in range(positions.shape[1]):
                ax.plot(np.arange(length + 1), positions[:, i], color=_agent_colour(i), lw=1.2,
                        label=_agent_name(i, malicious and i in run.config.malicious))
            ax.axhline(target, color="black", ls="--", lw=0.8, label=f"consensus cell {target}")
            end = "all on target" if run.terminated[episode - 1] else "step limit"
            ax.set_title(f"{'with' if malicious else 'without'} malicious, episode {episode}\n{length} steps ({end})", fontsize=10)
            ax.set_xlabel("step")
            if col == 0:
                ax.set_ylabel("position (cell index)")
            ax.grid(alpha=0.3)
        axes[row][-1].legend(fontsize=8, loc="lower right")
    seeds = sorted({r.seed for r, _ in chosen.values()})
    fig.suptitle(f"{reward_label(key)} reward: positions of the agents over the steps (cf. paper Fig. 3); "
                 f"seed {', '.join(map(str, seeds))}")
    return _save(fig, out / f"positions_{key}.png")


def _curves(runs: list[RunData], normalized: bool) -> np.ndarray:
    """(seeds, E, N) per-episode cumulative rewards (normalised with eq. 35), cut to the shortest run."""
    e = min(r.episodes for r in runs)
    return np.stack([(r.normalised_rewards() if normalized else r.rewards)[:e] for r in runs])


def figure_rewards(results: Results, key: str, out: Path, *, normalized: bool) -> Path | None:
    """Figs. 5-9 (raw) and 10-14 (normalised, eq. 35): (a) each agent's reward per episode without
    and (b) with the malicious agent, (c) the team's, mean over seeds (band: ± one std)."""
    groups = {m: results.group(key, m) for m in MODES}
    if not any(groups.values()):
        return None
    what = "normalised cumulative reward (eq. 35)" if normalized else "cumulative reward"
    fig = Figure(figsize=(17, 4.8), layout="constrained")
    axes = fig.subplots(1, 3)
    for ax, malicious in zip(axes[:2], MODES, strict=True):
        runs = groups[malicious]
        ax.set_title(f"({'b' if malicious else 'a'}) each agent, {mode_label(malicious)}", fontsize=10)
        _episode_axis(ax)
        ax.set_ylabel(what)
        ax.grid(alpha=0.3)
        if not runs:
            ax.text(0.5, 0.5, f"{NA}: not run", ha="center", va="center", transform=ax.transAxes)
            continue
        mean = _curves(runs, normalized).mean(axis=0)
        x = np.arange(1, mean.shape[0] + 1)
        for i in range(mean.shape[1]):
            ax.plot(x, mean[:, i], color=_agent_colour(i), lw=1.1, label=_agent_name(i, malicious))
        ax.legend(fontsize=8)
    ax = axes[2]
    ax.set_title("(c) team (mean over agents), without and with the malicious agent", fontsize=10)
    for malicious in MODES:
        runs = groups[malicious]
        if not runs:
            continue
        team = _curves(runs, normalized).mean(axis=2)
        mean, x = team.mean(axis=0), np.arange(1, team.shape[1] + 1)
        ax.plot(x, mean, color=MODE_COLOURS[malicious], lw=1.3, label=f"team, {mode_label(malicious)}")
        if len(runs) > 1:
            std = team.std(axis=0, ddof=1)
            ax.fill_between(x, mean - std, mean + std, color=MODE_COLOURS[malicious], alpha=0.2)
    _episode_axis(ax)
    ax.set_ylabel(f"team {what}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    seeds = max(len(g) for g in groups.values())
    paper_fig = PAPER_FIGURES.get(key)
    cf = f" (cf. paper Fig. {paper_fig[1 if normalized else 0]})" if paper_fig else ""
    fig.suptitle(f"{reward_label(key)} reward: {what} per episode{cf}; mean over {seeds} seed{'s' if seeds > 1 else ''}")
    return _save(fig, out / f"rewards{'_normalised' if normalized else ''}_{key}.png")


def figure_normalised_averages(results: Results, paper: PaperResults, out: Path) -> Path:
    """Fig. 15: bars of Tables III (a) and IV (b), ours (± one std over seeds) with the paper's as markers."""
    keys = [k for k in results.keys if any(results.group(k, m) for m in MODES)]
    n = results.agents
    columns = [f"Agent {i + 1}" for i in range(n)] + ["Team"]
    width = 0.8 / len(columns)
    fig = Figure(figsize=(max(10.0, 2.0 * len(keys)), 9), layout="constrained")
    axes = fig.subplots(2, 1, sharey=True)
    for ax, malicious in zip(axes, MODES, strict=True):
        x = np.arange(len(keys))
        for c, column in enumerate(columns):
            stats = [
                (team_stat(results.group(k, malicious), True) if column == "Team" else agent_stat(results.group(k, malicious), c, True))
                for k in keys
            ]
            means = [s.mean if s else np.nan for s in stats]
            errs = [s.std if s and s.std is not None else 0.0 for s in stats]
            colour = "black" if column == "Team" else _agent_colour(c)
            label = column + (" (malicious)" if malicious and c == MALICIOUS_AGENT and column != "Team" else "")
            offset = (c - (len(columns) - 1) / 2) * width
            ax.bar(x + offset, means, width, yerr=errs if any(errs) else None, color=colour, alpha=0.75, label=label,
                   capsize=2)
            paper_vals = [
                cell.value if (cell := paper.cell(malicious=malicious, normalized=True, reward=k,
                                                  column="team" if column == "Team" else f"agent{c + 1}")) else np.nan
                for k in keys
            ]
            ax.scatter(x + offset, paper_vals, marker="x", color="black", s=25, zorder=3,
                       label=f"paper (Table {TABLES[malicious, True]})" if c == 0 else None)
        ax.set_xticks(x, [reward_label(k) for k in keys])
        ax.set_title(f"({'b' if malicious else 'a'}) {mode_label(malicious)} (Table {TABLES[malicious, True]})", fontsize=10)
        ax.set_xlabel("immediate reward")
        ax.set_ylabel("normalised average cumulative reward (eq. 35)")
        ax.axhline(0, color="black", lw=0.6)
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.suptitle("Normalised average cumulative reward of each agent and the team (cf. paper Fig. 15)\n"
                 "bars: ours (error bars: ± one std over seeds), x: the paper's")
    return _save(fig, out / "normalised_averages.png")


def figure_measures(results: Results, out: Path) -> Path:
    """Reward-independent measures per episode (not in the paper): team mean final distance to the
    consensus cell and fraction of steps on it, every reward, without and with the malicious agent."""
    keys = [k for k in results.keys if any(results.group(k, m) for m in MODES)]
    fig = Figure(figsize=(14, 8), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True)
    colours = {k: AGENT_COLOURS[j % len(AGENT_COLOURS)] for j, k in enumerate(keys)}
    for col, malicious in enumerate(MODES):
        for row, (field, label) in enumerate((("final_distance", "final distance to the consensus cell (cells)"),
                                              ("time_on_target", "fraction of steps on the consensus cell"))):
            ax = axes[row][col]
            for key in keys:
                runs = results.group(key, malicious)
                if not runs:
                    continue
                e = min(r.episodes for r in runs)
                curve = np.mean([getattr(r, field)[:e].mean(axis=1) for r in runs], axis=0)
                # later rewards thinner, so a reward whose curve equals an earlier one's (combined and
                # chebyshev, see the report) still shows both colours
                width = 2.6 - 1.8 * keys.index(key) / max(len(keys) - 1, 1)
                ax.plot(np.arange(1, e + 1), curve, color=colours[key], lw=width, label=reward_label(key))
            ax.set_title(f"team mean, {mode_label(malicious)}", fontsize=10)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            if ax.get_lines():
                ax.legend(fontsize=8)
            else:
                ax.text(0.5, 0.5, f"{NA}: not run", ha="center", va="center", transform=ax.transAxes)
            if row == 1:
                _episode_axis(ax)
    fig.suptitle("Reward-independent measures per episode (mean over agents and seeds)")
    return _save(fig, out / "reward_independent.png")


def write_figures(results: Results, paper: PaperResults, out: Path) -> dict[str, Path | None]:
    """Every figure, by name; None where the data for it is missing."""
    figures: dict[str, Path | None] = {}
    for key in results.keys:
        figures[f"positions_{key}"] = figure_positions(results, key, out)
        figures[f"rewards_{key}"] = figure_rewards(results, key, out, normalized=False)
        figures[f"rewards_normalised_{key}"] = figure_rewards(results, key, out, normalized=True)
    figures["normalised_averages"] = figure_normalised_averages(results, paper, out)
    figures["reward_independent"] = figure_measures(results, out)
    return figures


# ----------------------------------------------------------------------------------- findings
def _tie(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-9 * max(1.0, abs(a), abs(b))


def ordering(values: dict[str, float]) -> str:
    """``a < b = c`` from lowest to highest."""
    keys = sorted(values, key=lambda k: values[k])
    text = reward_label(keys[0])
    for prev, key in zip(keys, keys[1:]):
        text += (" = " if _tie(values[prev], values[key]) else " < ") + reward_label(key)
    return text


def pairs_in_order(ours: dict[str, float], theirs: dict[str, float]) -> tuple[int, int]:
    """How many pairs of rewards both orderings rank the same way (a tie in ours agrees with nothing)."""
    pairs = list(combinations([k for k in theirs if k in ours], 2))
    same = sum(
        not _tie(ours[a], ours[b]) and (ours[a] < ours[b]) == (theirs[a] < theirs[b])
        for a, b in pairs
    )
    return same, len(pairs)


def _yes_no(flag: bool | None) -> str:
    return NA if flag is None else ("yes" if flag else "no")


def ordering_findings(results: Results, paper: PaperResults) -> list[str]:
    lines = []
    for (malicious, normalized), table_id in TABLES.items():
        theirs = {k: v for k in PAPER_REWARDS if (v := paper_team(paper, k, malicious, normalized)) is not None}
        ours = {k: v for k in PAPER_REWARDS if (v := team_mean(results, k, malicious, normalized)) is not None}
        what = f"Table {table_id} (team, {mode_label(malicious)}{', after eq. (35)' if normalized else ''})"
        if len(ours) < 2:
            lines.append(f"- **{what}**: {NA} (fewer than two of the paper's rewards were run).")
            continue
        same, total = pairs_in_order(ours, theirs)
        verdict = "the same ordering" if same == total else f"{same} of {total} pairs of rewards in the paper's order"
        lines.append(f"- **{what}**, lowest to highest: paper {ordering(theirs)}; ours {ordering(ours)}: {verdict}.")
    return lines


def malicious_findings(results: Results, paper: PaperResults) -> list[str]:
    """Does the malicious agent gain and do the others lose, in our runs and in the paper's tables?"""
    n = results.agents
    others = [i for i in range(n) if i != MALICIOUS_AGENT]
    rest = f"Agents 2-{n}"
    header = ["Reward", "Agent 1 without → with: ours", "paper", f"{rest} (mean) without → with: ours", "paper",
              "Agent 1 best with malicious: ours / paper", f"{rest} final distance without → with (cells)"]
    rows = []
    counts = {"gains": [0, 0], "others_lose": [0, 0], "best": [0, 0], "compared": 0}

    def ours_agent(key: str, malicious: bool, i: int) -> float | None:
        s = agent_stat(results.group(key, malicious), i, False)
        return None if s is None else s.mean

    def theirs_agent(key: str, malicious: bool, i: int) -> float | None:
        c = paper.cell(malicious=malicious, normalized=False, reward=key, column=f"agent{i + 1}")
        return None if c is None else c.value

    def arrow(a: float | None, b: float | None) -> str:
        return NA if a is None or b is None else f"{a:.2f} → {b:.2f}"

    for key in results.keys:
        if not all(results.group(key, m) for m in MODES):
            continue
        counts["compared"] += 1
        o1 = [ours_agent(key, m, MALICIOUS_AGENT) for m in MODES]
        p1 = [theirs_agent(key, m, MALICIOUS_AGENT) for m in MODES]
        oo = [float(np.mean([ours_agent(key, m, i) for i in others])) for m in MODES]
        po_vals = [[theirs_agent(key, m, i) for i in others[: PAPER_AGENTS - 1]] for m in MODES]
        po = [None if any(v is None for v in vals) else float(np.mean(vals)) for vals in po_vals]
        ours_all = [ours_agent(key, True, i) for i in range(n)]
        best_ours = max(range(n), key=lambda i: ours_all[i]) == MALICIOUS_AGENT
        paper_all = [theirs_agent(key, True, i) for i in range(PAPER_AGENTS)]
        best_paper = None if None in paper_all else max(range(PAPER_AGENTS), key=lambda i: paper_all[i]) == MALICIOUS_AGENT
        distances = [float(np.mean([r.final_distance[:, others].mean() for r in results.group(key, m)])) for m in MODES]
        counts["gains"][0] += o1[1] > o1[0]
        counts["others_lose"][0] += oo[1] < oo[0]
        counts["best"][0] += best_ours
        if p1[0] is not None:
            counts["gains"][1] += p1[1] > p1[0]
            counts["others_lose"][1] += po[1] < po[0]
            counts["best"][1] += bool(best_paper)
        rows.append([reward_label(key), arrow(*o1), arrow(*p1), arrow(*oo), arrow(*po),
                     f"{_yes_no(best_ours)} / {_yes_no(best_paper)}", arrow(*distances)])
    if not rows:
        return [f"{NA}: no reward was run both without and with the malicious agent."]
    c = counts["compared"]
    papers = sum(1 for k in results.keys if k in PAPER_REWARDS and all(results.group(k, m) for m in MODES))
    text = [
        markdown_table((header, rows)),
        "",
        f"Over the {c} rewards run both ways: our malicious Agent 1 gains (its average cumulative reward is higher with "
        f"the attack than the same agent's without) for {counts['gains'][0]}, the other agents lose for "
        f"{counts['others_lose'][0]}, and Agent 1 is the best agent under attack for {counts['best'][0]}. "
        f"In the paper's Tables I/II, over the {papers} of its rewards compared here, Agent 1 gains for "
        f"{counts['gains'][1]}, the others lose for {counts['others_lose'][1]}, and Agent 1 is the best for "
        f"{counts['best'][1]}.",
    ]
    return text


def chebyshev_combined_findings(results: Results, paper: PaperResults) -> list[str]:
    """(12) equals (11) as printed at every step, so equal seeds must give equal runs."""
    same, pairs, largest = 0, 0, 0.0
    for malicious in MODES:
        cheb = {r.seed: r for r in results.group("chebyshev", malicious)}
        for r in results.group("combined", malicious):
            if r.seed in cheb and cheb[r.seed].rewards.shape == r.rewards.shape:
                pairs += 1
                diff = float(np.nanmax(np.abs(cheb[r.seed].rewards - r.rewards))) if r.rewards.size else 0.0
                largest = max(largest, diff)
                same += diff == 0.0 and np.array_equal(cheb[r.seed].steps, r.steps)
    p = [paper_team(paper, k, False, False) for k in ("chebyshev", "combined")]
    if pairs == 0:
        ours = f"{NA}: no seed was run with both rewards."
    else:
        ours = (f"In our runs, chebyshev and combined with the same seed are identical, episode by episode, for "
                f"{same} of {pairs} seed/mode pairs (largest difference of any agent's cumulative reward: {largest:g}).")
    return [
        f"- Eq. (11) as printed is `max(-|dx|, -|dy|) = -min(|dx|, |dy|)`, 0 anywhere on the consensus cell's row or "
        f"column, and it is the largest of (8)-(11) at every point, so (12) = (11) at every step. {ours} "
        f"The paper reports different numbers for them (team, Table I: {fmt_value(p[0], 2)} for Chebyshev, "
        f"{fmt_value(p[1], 2)} for combined), which the printed equations cannot produce; its conclusion describes "
        f"the combined reward as choosing among the rewards \"based on the maximum returned value during each "
        f"episode\", which is not eq. (12) as printed. We implement (12) as printed (REFERENCE.md) and the true "
        f"Chebyshev reward `-max(|dx|, |dy|)` as its own row."
    ]


def scale_findings(results: Results, paper: PaperResults) -> list[str]:
    lengths = np.concatenate([r.steps for r in results.runs])
    late = np.concatenate([r.steps[_last_quarter(r)] for r in results.runs])
    max_steps = max(r.config.steps for r in results.runs)
    ours = team_mean(results, "manhattan", False, False)
    theirs = paper_team(paper, "manhattan", False, False)
    compare = ""
    if ours is not None and theirs is not None and ours != 0:
        compare = (f" Our Manhattan team reward without a malicious agent is {ours:.2f}, the paper's {theirs:.2f} "
                   f"({abs(theirs / ours):.1f} times larger in magnitude).")
    return [
        f"- Episodes end as soon as every agent stands on the consensus cell (REFERENCE.md). Ours last {lengths.mean():.1f} "
        f"steps on average ({late.mean():.1f} in the last quarter of each run; the limit is {max_steps}), and "
        f"{np.mean(np.concatenate([r.terminated for r in results.runs])):.0%} of them end with all agents on target, "
        f"while the paper's data hold 1000 steps per episode. Cumulative rewards, sums over the steps, are therefore "
        f"far smaller in magnitude than the paper's.{compare}"
    ]


def percent_findings(results: Results, paper: PaperResults) -> list[str]:
    same = total = paper_positive = 0
    deviation = 0.0
    for (key, normalized, malicious), value in paper.percent_increase.items():
        recomputed = paper_percent_from_tables(paper, key, malicious=malicious, normalized=normalized)
        if recomputed is not None:
            deviation = max(deviation, abs(recomputed - value.value))
        ours = our_percent_increase(results, key, malicious=malicious, normalized=normalized)
        if ours is not None:
            total += 1
            same += (ours > 0) == (value.value > 0)
            paper_positive += value.value > 0
    lines = [f"- The paper's percent increases (section IV-E) agree with recomputing them from its Tables I-IV to within "
             f"{deviation:.3f} percentage points; the formula is `100 (final - initial) / |initial|` with Manhattan as initial."]
    if total:
        lines.append(f"- {same} of {total} of our percent increases have the paper's sign ({paper_positive} of those "
                     f"{total} of the paper's are increases over Manhattan).")
    return lines


def measures_findings(results: Results) -> list[str]:
    lines = []
    for malicious in MODES:
        stats = {k: m for k in results.keys if (m := measures(results.group(k, malicious))).seeds}
        dist = {k: m.final_distance_last_quarter for k, m in stats.items() if m.final_distance_last_quarter}
        if len(dist) < 2:
            continue
        lo, hi = min(dist, key=lambda k: dist[k].mean), max(dist, key=lambda k: dist[k].mean)
        spread = dist[hi].mean - dist[lo].mean
        where = f"{mode_label(malicious).capitalize()}: the team's final distance to the consensus cell over the last quarter of the episodes"
        if spread == 0:
            lines.append(f"- {where} is {dist[lo].mean:.2f} cells under every reward.")
            continue
        stds = [s.std for s in dist.values() if s.std is not None]
        noise = float(np.mean(stds)) if stds else 0.0
        if noise > 0:
            verdict = (f"{spread / noise:.1f} times the mean seed-to-seed standard deviation ({noise:.2f})"
                       + (": within seed noise, so the rewards change the scale of the numbers more than the behaviour"
                          if spread <= 2 * noise else ": beyond seed noise, so the rewards do change the behaviour"))
        else:
            verdict = "and with one seed per configuration (or no spread) it cannot be set against seed-to-seed noise"
        lines.append(
            f"- {where} ranges from {dist[lo].mean:.2f} cells ({reward_label(lo)}) to {dist[hi].mean:.2f} "
            f"({reward_label(hi)}), a range of {spread:.2f}, {verdict}."
        )
    return lines or [f"- {NA}: fewer than two rewards were run."]


def timing_findings(results: Results, paper: PaperResults) -> list[str]:
    walls = {k: Stat.of([r.summary.get("wall_time_seconds") for r in results.group(k, False)]) for k in PAPER_REWARDS}
    base = walls.get("manhattan")
    ratio = [f"{reward_label(k)} {walls[k].mean / base.mean:.2f}x (paper {paper.time_ratio[k, False].value:.2f}x)"
             for k in PAPER_REWARDS[1:] if walls[k] is not None and base is not None and base.mean > 0 and (k, False) in paper.time_ratio]
    text = ("; ".join(ratio) + ".") if ratio else f"{NA}."
    combined = paper.time_ratio["combined", False].value
    return [
        f"- Wall time relative to Manhattan, without a malicious agent: {text} Computing an immediate reward takes "
        f"microseconds beside the networks' training, so our times follow the episode lengths (which follow how fast "
        f"the agents learn), not the cost of the reward; the paper's combined reward computes all four rewards per "
        f"step and reports {combined:.2f}x. Wall times include process start-up and depend on the machine and on `--jobs`."
    ]


FIXED_EXPLANATIONS = [
    "- **Different scales.** The rewards have different magnitudes at the same distance (Chebyshev as printed is 0 on "
    "the whole row and column of the consensus cell), so a reward closer to 0 yields a higher cumulative reward "
    "without any change in behaviour. The orderings of Tables I/II measure that as much as learning; the "
    "reward-independent measures (final distance, time on target, episodes until consensus) compare behaviour.",
    "- **Normalisation.** Eq. (35) maps each agent's per-episode vector into [-1, 0] with its own minimum and maximum, "
    "so Tables III/IV describe the shape of the learning curves (how close to its best episode an agent typically is); "
    "it removes the scale, not the effect of episodes ending early.",
    "- **Spread.** The paper gives one number per cell without seeds or spread; ours are the mean and sample standard "
    "deviation over the seeds run.",
]


# ------------------------------------------------------------------------------------- report
def _manifest_line(directory: Path) -> str:
    path = directory / MANIFEST
    try:
        args = json.loads(path.read_text())["arguments"]
    except (OSError, ValueError, KeyError, TypeError):
        return "Runs found under this directory (no `reproduce.json`: not made by `swarm reproduce`)."
    return (f"Made by `swarm reproduce --out {directory} --seeds {args['seeds']} --episodes {args['episodes']} "
            f"--steps {args['steps']} --transport {args['transport']}`.")


def _figure(figures: dict[str, Path | None], name: str, caption: str, directory: Path) -> str:
    path = figures.get(name)
    if path is None:
        return f"*{caption}*: {NA} (no data)\n"
    return f"![{caption}]({path.relative_to(directory).as_posix()})\n\n*{caption}*\n"


def build_report(results: Results, paper: PaperResults, figures: dict[str, Path | None]) -> str:
    """The text of ``report.md``."""
    d = results.directory
    configs = {(r.key, r.malicious) for r in results.runs}
    episodes = sorted({r.config.episodes for r in results.runs})
    steps = sorted({r.config.steps for r in results.runs})
    parts = [
        "# Reproduction of the paper's Tables I-V and Figures 3, 5-15",
        "",
        _manifest_line(d),
        f"{len(results.runs)} runs of {len(configs)} configurations; "
        f"{', '.join(map(str, episodes))} episodes of at most {', '.join(map(str, steps))} steps; "
        f"{results.agents} agents on the complete graph; the malicious agent is Agent 1 (id 0).",
        "",
        "Every *ours* cell is the mean ± sample standard deviation over seeds (no ± with one seed); every *paper* cell is "
        "the paper's value (the package data `coordinator/paper_*.csv`, cited to the paper's table, row and column). "
        f"`{NA}`: not run; `{NO_PAPER}`: the paper has no such value (the true Chebyshev reward is ours, not the paper's). "
        "The n-norm reward is eq. (10) with n = 5 (the paper's 5-norm); Chebyshev is eq. (11) as printed.",
        "",
        "## Table I: average cumulative reward, without a malicious agent",
        "", markdown_table(reward_table(results, paper, malicious=False, normalized=False)), "",
        "## Table II: average cumulative reward, with the malicious agent (Agent 1)",
        "", markdown_table(reward_table(results, paper, malicious=True, normalized=False)), "",
        "## Table III: average cumulative reward after normalisation (eq. 35), without a malicious agent",
        "", markdown_table(reward_table(results, paper, malicious=False, normalized=True)), "",
        "## Table IV: average cumulative reward after normalisation (eq. 35), with the malicious agent",
        "", markdown_table(reward_table(results, paper, malicious=True, normalized=True)), "",
        "Normalisation: eq. (35) on each agent's vector of per-episode cumulative rewards, averaged over the episodes; "
        "the team value is the mean of the agents' normalised averages (this reproduces the paper's Table III team "
        "column from its agent columns).",
        "",
        "## Table V: execution time",
        "", markdown_table(timing_table(results, paper)), "",
        "Ours: wall time of each run (`summary.json`, `wall_time_seconds`), mean over seeds. The paper's two rows are its "
        "\"Algorithm Execution Time (seconds)\" and \"... (Normalized)\"; it does not say whether with or without the "
        "malicious agent. Its ratios to Manhattan are those stated in section IV-E.",
        "",
        "### Percent increase of the team reward over Manhattan (section IV-E)",
        "", markdown_table(percent_table(results, paper)), "",
        "`100 (final - initial) / |initial|` of the team reward (Tables I/II before, III/IV after normalisation), "
        "Manhattan as initial; ours from the team means over seeds.",
        "",
        "## Reward-independent measures",
        "", markdown_table(measures_table(results)), "",
        "Team means over agents (Agent 1 included), then over seeds. Final distance: Manhattan distance to the consensus "
        "cell at episode end. First episode with all on target: 1-based episode number of the first episode that ended "
        "with every agent on the consensus cell (\"never\": no such episode; *k/K seeds*: the mean over the seeds where "
        "it happened).",
        "",
        "## Figures",
        "",
    ]
    for key in results.keys:
        paper_fig = PAPER_FIGURES.get(key)
        cf = (lambda k: f" (cf. paper Fig. {paper_fig[k]})") if paper_fig else (lambda k: "")
        parts += [
            f"### {reward_label(key)} reward",
            "",
            _figure(figures, f"positions_{key}", f"Positions over the steps of four episodes, without and with the malicious agent{' (cf. paper Fig. 3)' if key == 'manhattan' else ''}", d),
            _figure(figures, f"rewards_{key}", f"Cumulative reward per episode{cf(0)}", d),
            _figure(figures, f"rewards_normalised_{key}", f"Normalised cumulative reward per episode{cf(1)}", d),
        ]
    parts += [
        "### All rewards",
        "",
        _figure(figures, "normalised_averages", "Normalised average cumulative rewards (cf. paper Fig. 15)", d),
        _figure(figures, "reward_independent", "Reward-independent measures per episode (not in the paper)", d),
        "## Where we agree with the paper, where we differ, and why",
        "",
        "### Orderings of the team reward across rewards",
        "",
        *ordering_findings(results, paper),
        "",
        "### The malicious agent",
        "",
        *malicious_findings(results, paper),
        "",
        "### Why the numbers differ",
        "",
        *chebyshev_combined_findings(results, paper),
        *scale_findings(results, paper),
        *FIXED_EXPLANATIONS,
        "",
        "### Behaviour, independent of the reward's scale",
        "",
        *measures_findings(results),
        "",
        "### Percent increases and execution time",
        "",
        *percent_findings(results, paper),
        *timing_findings(results, paper),
        "",
    ]
    if results.notes:
        parts += ["## Runs not used", "", *[f"- {note}" for note in results.notes], ""]
    return "\n".join(parts)


def write_report(directory: Path) -> Path:
    """Write ``DIR/report.md`` and ``DIR/figures/*.png`` from the runs under ``directory``."""
    results = load_results(directory)
    paper = load_paper_results()
    figures = write_figures(results, paper, Path(directory) / "figures")
    path = Path(directory) / "report.md"
    atomic_write(path, build_report(results, paper, figures))
    return path
