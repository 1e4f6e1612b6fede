"""Episodes as pictures, for worlds whose agents move in a plane (MPE: ``(x, y)`` positions): every
agent's path over an episode with the landmarks, and an animated GIF of one episode. (The grid's
picture is the paper's Fig. 3, cells over steps: :func:`experiments.reports.figures.figure_positions`.)"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from experiments.reports.figures import NA, agent_colour, empty, save
from experiments.store.data import Group, RunData
from experiments.store.records import figure_episodes


def _first_with_positions(group: Group | None) -> RunData | None:
    for run in group.runs if group else []:
        if run.episode_positions(figure_episodes(run.episodes)[0]) is not None:
            return run
    return None


def _draw(ax, run: RunData, episode: int, upto: int | None = None) -> None:
    positions = run.episode_positions(episode)  # (T+1, N, 2)
    shown = positions if upto is None else positions[: upto + 1]
    scenery = run.episode_scenery(episode)
    if scenery is not None:
        ax.scatter(scenery[:, 0], scenery[:, 1], marker="x", s=80, color="black", label="landmarks", zorder=3)
    bad = set(run.malicious)
    for i in range(positions.shape[1]):
        c = agent_colour(i)
        ax.plot(shown[:, i, 0], shown[:, i, 1], color=c, lw=1.0, alpha=0.8,
                label=run.agent_label(i) + (" (malicious)" if i in bad else ""))
        ax.scatter(shown[0, i, 0], shown[0, i, 1], color=c, marker="o", s=18, zorder=4)
        ax.scatter(shown[-1, i, 0], shown[-1, i, 1], color=c, marker="s", s=30, zorder=4, edgecolor="black")
    lim = max(1.2, float(np.nanmax(np.abs(positions))) * 1.05)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)


def figure_paths(rows: list[tuple[str, Group | None]], title: str, path: Path) -> Path | None:
    """Every agent's path over four episodes (circle: start, square: end; crosses: landmarks), one
    row per configuration (its lowest seed with trajectories)."""
    chosen = [(label, _first_with_positions(group)) for label, group in rows]
    if not any(run for _, run in chosen):
        return None
    shown = figure_episodes(min(run.episodes for _, run in chosen if run))
    fig = Figure(figsize=(3.6 * len(shown), 3.6 * len(chosen)), layout="constrained")
    axes = fig.subplots(len(chosen), len(shown), squeeze=False)
    for row, (label, run) in enumerate(chosen):
        for col, episode in enumerate(shown):
            ax = axes[row][col]
            if run is None:
                empty(ax, f"{NA}: no run {label}")
                ax.set_axis_off()
                continue
            _draw(ax, run, episode)
            ax.set_title(f"{label}, episode {episode} (seed {run.seed})", fontsize=8)
        if run is not None:
            axes[row][-1].legend(fontsize=6, loc="lower right")
    fig.suptitle(title)
    return save(fig, path)


def gif_episode(group: Group | None, title: str, path: Path, fps: int = 6) -> Path | None:
    """An animated GIF of the last plotted episode of the configuration's lowest seed: the agents'
    paths growing step by step."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    run = _first_with_positions(group)
    if run is None:
        return None
    episode = figure_episodes(run.episodes)[-1]
    steps = len(run.episode_positions(episode))
    fig = Figure(figsize=(4.2, 4.2), layout="constrained")
    ax = fig.subplots()

    def frame(t: int):
        ax.clear()
        _draw(ax, run, episode, upto=t)
        ax.set_title(f"{title}\nepisode {episode} (seed {run.seed}), step {t}", fontsize=8)
        return []

    path.parent.mkdir(parents=True, exist_ok=True)
    FuncAnimation(fig, frame, frames=steps, blit=False).save(path, writer=PillowWriter(fps=fps))
    return path
