"""Helpers of the tests that read reports: sections, tables, figures."""

from __future__ import annotations

import re
from pathlib import Path

from PIL import Image

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
INTERVAL = r"[+-]\d+\.\d+ \[[+-]\d+\.\d+, [+-]\d+\.\d+\](, within noise)?"


def section(report: str, title: str) -> str:
    """The text under the heading that starts with ``title``, up to the next heading of any level."""
    match = re.search(rf"^#+ {re.escape(title)}.*?$(.*?)(?=^#|\Z)", report, re.S | re.M)
    assert match, f"no section {title!r} in the report"
    return match.group(1)


def table_rows(text: str) -> list[list[str]]:
    """The body rows of the first markdown table in ``text``, as lists of cells."""
    lines = []
    for line in text.splitlines():
        if line.startswith("|"):
            lines.append(line)
        elif lines:
            break
    assert len(lines) >= 3, f"no table in {text[:200]!r}"
    return [[c.strip() for c in l.strip("|").split("|")] for l in lines[2:]]


def check_figures(directory: Path, report: str) -> list[str]:
    names = sorted(p.name for p in (directory / "figures").iterdir())
    for name in names:
        path = directory / "figures" / name
        assert path.read_bytes()[:8] == PNG_SIGNATURE
        with Image.open(path) as image:
            image.verify()
        with Image.open(path) as image:
            assert min(image.size) > 300, (name, image.size)
        assert f"](figures/{name})" in report
    return names
