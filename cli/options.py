"""Comma-list option values shared by several commands (``--k 4,5``, ``--models a,b``)."""

from __future__ import annotations

from vtdata.errors import VtError


def parse_ints(text: str, option: str) -> tuple[int, ...]:
    """``"4,5"`` -> ``(4, 5)``; anything else is a one-line error naming the option."""
    try:
        values = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise VtError(f"{option} {text!r}: expected integers separated by commas") from None
    if not values:
        raise VtError(f"{option} is empty: expected integers separated by commas")
    return values


def parse_names(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())
