"""One-line descriptions of exceptions, for the one-line errors every failure ends with."""

from __future__ import annotations


def first_line(exc: BaseException, limit: int = 200, default: str = "") -> str:
    """The first line of ``exc``'s message, at most ``limit`` characters (``default`` if it has none)."""
    return (str(exc).splitlines() or [default])[0][:limit]
