"""Episodes as pictures, for worlds whose agents move in a plane (MPE: ``(x, y)`` positions): every
agent's path over an episode with the landmarks, and an animated GIF of one episode. (The grid's
picture is the paper's Fig. 3, cells over steps: :func:`experiments.reports.charts.figure_positions`.)"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from consensus_swarm.experiments.reports.charts import NA, agent_colour, empty, save
from consensus_swarm.experiments.store.data import Group, RunData
from consensus_swarm.experiments.store.records import figure_episodes


def _first_with_positions(group: Group | None) -> RunData | None:
    for run in group.runs if group else []:
        if run.episode_positions(figure_episodes(run.episodes)[0]) is not None:
            return run
    return None


def _draw(ax, run: RunData, episode: int, upto: int | None = None) -> None:
    positions = run.episode_positions(episode)  # (T+1, N, 2)
    draw_paths(ax, positions, run.episode_scenery(episode), [run.agent_label(i) for i in range(positions.shape[1])],
               set(run.malicious), upto)


def draw_paths(ax, positions: np.ndarray, scenery: np.ndarray | None, labels: list[str], bad: set[int],
               upto: int | None = None, bounds: tuple[float, float] | None = None) -> None:
    """Every agent's path of one episode (``positions`` (T+1, N, 2)) up to step ``upto`` (circle:
    start, square: where it is; crosses: ``scenery``, the landmarks); ``bounds``: each axis's
    range (default: a square about 0 holding every position)."""
    shown = positions if upto is None else positions[: upto + 1]
    if scenery is not None:
        ax.scatter(scenery[:, 0], scenery[:, 1], marker="x", s=80, color="black", label="landmarks", zorder=3)
    for i in range(positions.shape[1]):
        c = agent_colour(i)
        ax.plot(shown[:, i, 0], shown[:, i, 1], color=c, lw=1.0, alpha=0.8,
                label=labels[i] + (" (malicious)" if i in bad else ""))
        ax.scatter(shown[0, i, 0], shown[0, i, 1], color=c, marker="o", s=18, zorder=4)
        ax.scatter(shown[-1, i, 0], shown[-1, i, 1], color=c, marker="s", s=30, zorder=4, edgecolor="black")
    lim = max(1.2, float(np.nanmax(np.abs(positions))) * 1.05)
    low, high = bounds or (-lim, lim)
    ax.set_xlim(low, high)
    ax.set_ylim(low, high)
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
    run = _first_with_positions(group)
    if run is None:
        return None
    episode = figure_episodes(run.episodes)[-1]
    positions = run.episode_positions(episode)
    labels = [run.agent_label(i) for i in range(positions.shape[1])]
    return gif_paths(positions, run.episode_scenery(episode), labels, set(run.malicious),
                     lambda t: f"{title}\nepisode {episode} (seed {run.seed}), step {t}", path, fps)


def gif_paths(positions: np.ndarray, scenery: np.ndarray | None, labels: list[str], bad: set[int], title, path: Path,
              fps: int = 6, bounds: tuple[float, float] | None = None, frames: list[int] | None = None) -> Path:
    """An animated GIF of one episode's paths (:func:`draw_paths`) growing step by step, a frame
    per step of ``frames`` (default: every step); ``title(t)`` is the frame's title."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    fig = Figure(figsize=(4.2, 4.2), layout="constrained")
    ax = fig.subplots()

    def frame(t: int):
        ax.clear()
        draw_paths(ax, positions, scenery, labels, bad, upto=t, bounds=bounds)
        ax.set_title(title(t), fontsize=8)
        return []

    path.parent.mkdir(parents=True, exist_ok=True)
    shown = list(range(len(positions))) if frames is None else frames
    FuncAnimation(fig, frame, frames=shown, blit=False).save(path, writer=PillowWriter(fps=fps))
    return path
