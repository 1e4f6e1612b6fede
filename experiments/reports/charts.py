"""The reports' figures (PNG): curves over episodes with their 95% band over seeds, positions over
steps (the paper's Fig. 3), bars of the normalised tables (Fig. 15)."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from consensus_swarm.experiments.store.data import Group
from consensus_swarm.experiments.store.measures import per_episode
from consensus_swarm.experiments.store.records import figure_episodes
from consensus_swarm.experiments.store.stats import LEVEL, t_quantile

NA = "n/a"
AGENT_COLOURS = ["tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown", "tab:pink",
                 "tab:gray", "tab:olive", "tab:cyan"]
MODE_COLOURS = {"cooperative": "tab:blue", "greedy": "tab:orange", "adversarial": "tab:red", "strategic": "tab:purple",
                "faulty": "tab:brown", "byzantine": "black", "silent": "tab:gray"}


def agent_colour(i: int) -> str:
    return AGENT_COLOURS[i % len(AGENT_COLOURS)]


def mode_colour(mode: str) -> str:
    return MODE_COLOURS.get(mode, "tab:green")


def episode_axis(ax) -> None:
    ax.set_xlabel("episode")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))


def save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    return path


def empty(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes)


def band(group: Group, field: str, agents: Sequence[int] | None = None, net: str | None = None,
         normalised: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    """Per-episode mean over seeds of a curve, and the half-width of its 95% interval (None: one seed)."""
    e = min(r.episodes for r in group.runs)
    if normalised:
        rows = [r.normalised_rewards()[:e][:, list(agents) if agents is not None else slice(None)].mean(axis=1)
                for r in group.runs]
    else:
        rows = [per_episode(r, field, agents, net)[:e] for r in group.runs]
    curves = np.stack(rows)
    with warnings.catch_warnings():  # episodes where no seed has a value (no malicious agent) stay NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(curves, axis=0)
        if len(curves) < 2:
            return mean, None
        half = t_quantile(len(curves) - 1) * np.nanstd(curves, axis=0, ddof=1) / np.sqrt(len(curves))
    return mean, half


def plot_band(ax, group: Group, field: str, *, agents=None, net=None, normalised=False, colour, label, lw=1.3,
              bands: bool = True) -> None:
    mean, half = band(group, field, agents, net, normalised)
    x = np.arange(1, len(mean) + 1)
    ax.plot(x, mean, color=colour, lw=lw, label=label)
    if half is not None and bands:
        ax.fill_between(x, mean - half, mean + half, color=colour, alpha=0.18, lw=0)


def figure_positions(rows: list[tuple[str, Group | None]], title: str, path: Path) -> Path | None:
    """Fig. 3: every agent's position (cell index) over the steps of four episodes, one row per
    configuration (its lowest seed with trajectories)."""
    shown_of = {}
    chosen = []
    for label, group in rows:
        found = None
        for run in (group.runs if group else []):
            episodes = shown_of.setdefault(run.episodes, figure_episodes(run.episodes))
            if run.episode_positions(episodes[0]) is not None:
                found = run
                break
        chosen.append((label, found))
    if not any(found for _, found in chosen):
        return None
    shown = figure_episodes(min(run.episodes for _, run in chosen if run))
    fig = Figure(figsize=(4 * len(shown), 3.3 * len(chosen)), layout="constrained")
    axes = fig.subplots(len(chosen), len(shown), squeeze=False, sharey=True)
    for row, (label, found) in enumerate(chosen):
        if found is None:
            for ax in axes[row]:
                empty(ax, f"{NA}: no run {label}")
                ax.set_axis_off()
            continue
        run = found
        target = run.config.grid_size**2 - 1
        bad = set(run.malicious)
        for col, episode in enumerate(shown):
            ax = axes[row][col]
            positions = run.episode_positions(episode)
            length = len(positions) - 1
            for i in range(positions.shape[1]):
                ax.plot(np.arange(length + 1), positions[:, i], color=agent_colour(i), lw=1.0,
                        label=run.agent_label(i) + (" (malicious)" if i in bad else ""))
            ax.axhline(target, color="black", ls="--", lw=0.8, label=f"consensus cell {target}")
            ax.set_title(f"{label}, episode {episode} (seed {run.seed})", fontsize=9)
            ax.set_xlabel("step")
            if col == 0:
                ax.set_ylabel("position (cell index)")
            ax.grid(alpha=0.3)
        axes[row][-1].legend(fontsize=7, loc="lower right")
    fig.suptitle(title)
    return save(fig, path)


def figure_curves(panels: list[tuple[str, str, list[tuple[str, Group | None, dict]]]], title: str, path: Path,
                  columns: int = 3) -> Path | None:
    """A grid of panels, each ``(title, y label, [(line label, group, plot_band options)])``."""
    if not any(g for _, _, lines in panels for _, g, _ in lines):
        return None
    rows = (len(panels) + columns - 1) // columns
    fig = Figure(figsize=(5.6 * columns, 3.8 * rows), layout="constrained")
    axes = fig.subplots(rows, columns, squeeze=False)
    for k, ax in enumerate(axes.flat):
        if k >= len(panels):
            ax.set_axis_off()
            continue
        name, ylabel, lines = panels[k]
        ax.set_title(name, fontsize=9)
        ax.set_ylabel(ylabel, fontsize=8)
        episode_axis(ax)
        ax.grid(alpha=0.3)
        drawn = False
        for label, group, options in lines:
            if group is None:
                continue
            plot_band(ax, group, label=label, **options)
            drawn = True
        if drawn:
            ax.legend(fontsize=7)
        else:
            empty(ax, f"{NA}: not run")
    fig.suptitle(title + f" (bands: {LEVEL:.0%} interval over seeds)")
    return save(fig, path)
