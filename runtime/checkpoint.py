"""Checkpoint files at episode boundaries, written atomically (a crash never leaves a torn file).

Every process keeps its own: ``RUN/checkpoints/<role>/e<episode>.<ext>`` holds its state at the
start of that episode. The last two are kept, so that a run can always go back to an episode
boundary every process has reached.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

from consensus_swarm.runtime.errors import first_line
from consensus_swarm.runtime.files import atomic_write
from consensus_swarm.runtime.roles import file_name

KEEP = 2


class CheckpointError(ValueError):
    """A checkpoint file that cannot be read back."""


class CheckpointWriteError(OSError):
    """A checkpoint that cannot be written (a full disk, a directory gone); the message is one line."""


def role_dir(run_dir: Path, role: str) -> Path:
    return Path(run_dir) / "checkpoints" / file_name(role)


def path_for(run_dir: Path, role: str, episode: int, ext: str) -> Path:
    return role_dir(run_dir, role) / f"e{episode:06d}.{ext}"


def save(run_dir: Path, role: str, episode: int, ext: str, write: Callable[[Path], None]) -> Path:
    """Write a checkpoint with ``write(tmp_path)``, atomically (fsynced, renamed), prune old ones."""
    final = path_for(run_dir, role, episode, ext)
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(final, write)
    except (OSError, RuntimeError) as exc:  # torch.save reports a full disk as a RuntimeError
        why = getattr(exc, "strerror", None) or first_line(exc, 120, type(exc).__name__)
        raise CheckpointWriteError(f"{final}: cannot write the checkpoint ({why}); is the disk full?") from None
    for old in episodes(run_dir, role, ext)[:-KEEP]:
        path_for(run_dir, role, old, ext).unlink(missing_ok=True)
    return final


def episodes(run_dir: Path, role: str, ext: str) -> list[int]:
    """Episodes this role has checkpoints for, ascending."""
    d = role_dir(run_dir, role)
    pattern = re.compile(rf"e(\d+)\.{re.escape(ext)}$")
    return sorted(int(m.group(1)) for p in d.glob(f"e*.{ext}") if (m := pattern.match(p.name))) if d.exists() else []


def require(run_dir: Path, role: str, episode: int, ext: str) -> Path:
    path = path_for(run_dir, role, episode, ext)
    if not path.exists():
        have = episodes(run_dir, role, ext)
        raise FileNotFoundError(f"{role}: no checkpoint for episode {episode} in {path.parent} (have {have})")
    return path
