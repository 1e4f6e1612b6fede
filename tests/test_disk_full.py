"""A full disk ends a run with one ``error:`` line naming the file, exit 1 and (where the line
still fits) a ``failed`` event: never a traceback. On a small tmpfs; skipped where this process may
not mount one (it needs CAP_SYS_ADMIN, as root in a container has)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from swarmtools import run


@pytest.fixture
def tiny(clean):
    """A directory on a tmpfs of 300 KiB (unmounted afterwards)."""
    where = clean / "tiny"
    where.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=300k", "tmpfs", str(where)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip()[:80]})")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True)


def assert_one_error_line(r: subprocess.CompletedProcess, *needles: str) -> str:
    assert r.returncode == 1, (r.returncode, r.stderr[-2000:])
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


@pytest.mark.long
def test_the_in_process_runner_on_a_full_disk(tiny):
    # fill most of it first, so the run's own files do not fit
    (tiny / "filler").write_bytes(b"\0" * 250 * 1024)
    r = run("run", "--out", str(tiny / "run"), "--agents", "3", "--episodes", "200", "--steps", "100",
            "--transport", "inproc", "--no-progress")
    assert_one_error_line(r, "cannot write", "No space left on device")


def test_a_swarm_run_on_a_full_disk(tiny):
    r = run("run", "--out", str(tiny / "run"), "--agents", "3", "--episodes", "200", "--steps", "100", "--no-progress")
    line = assert_one_error_line(r)
    assert "disk full" in line or "No space left on device" in line, line
    log = [json.loads(x) for x in Path(tiny / "run" / "events.jsonl").read_text().splitlines() if x.strip()]
    assert log[-1]["event"] == "failed", log[-1]
