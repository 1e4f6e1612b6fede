"""docs/benchmarks.md's tables that are rebuilt from committed records are what their scripts print:
``benchmarks/probes/side_by_side.py`` on docs/benchmarks/mpe2-2m/ and ``benchmarks/probes/sl_seeds.py``
on docs/benchmarks/sl-mpe2/: every line the script prints is in the page."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import probe

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("ours", ["ours", "ours-t"])
def test_the_side_by_side_tables_are_the_records_own(ours, capsys):
    side_by_side = probe("side_by_side")
    side_by_side.main(["--dir", str(ROOT / "docs/benchmarks/mpe2-2m"), "--ours", ours])
    _in_the_page(capsys.readouterr().out, f"benchmarks/probes/side_by_side.py --ours {ours}")


def _in_the_page(printed: str, script: str) -> None:
    page = (ROOT / "docs/benchmarks.md").read_text()
    lines = [line for line in printed.splitlines() if line.strip()]
    assert len(lines) >= 5
    missing = [line for line in lines if line not in page]
    assert not missing, f"docs/benchmarks.md lacks these lines of {script}: {missing}"


def test_a_directory_without_records_is_one_line(tmp_path):
    side_by_side = probe("side_by_side")
    with pytest.raises(SystemExit, match="no seed with both"):
        side_by_side.main(["--dir", str(tmp_path)])


def test_the_speaker_listener_baseline_table_is_the_records_own(capsys):
    sl_seeds = probe("sl_seeds")
    sl_seeds.main(["--dir", str(ROOT / "docs/benchmarks/sl-mpe2"),
                   "--yardsticks", str(ROOT / "docs/speaker-listener/yardsticks-mpe.json")])
    _in_the_page(capsys.readouterr().out, "benchmarks/probes/sl_seeds.py")
