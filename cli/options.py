"""Comma-list option values shared by several commands (``--k 4,5``, ``--models a,b``)."""

from __future__ import annotations

from vtdata.errors import VtError


def parse_ints(text: str, option: str, *, positive: bool = False) -> tuple[int, ...]:
    """``"4,5"`` -> ``(4, 5)``; anything else (with ``positive``: a value below 1) is a one-line
    error naming the option."""
    kind = "positive integers" if positive else "integers"
    try:
        values = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise VtError(f"{option} {text!r}: expected {kind} separated by commas") from None
    if not values:
        raise VtError(f"{option} is empty: expected {kind} separated by commas")
    if positive and min(values) < 1:
        raise VtError(f"{option} {text!r}: expected {kind} separated by commas, e.g. 1,2,5")
    return values


def parse_names(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


def parse_optional_names(text: str | None) -> tuple[str, ...] | None:
    """:func:`parse_names`, None staying None (the option's default applies)."""
    return None if text is None else parse_names(text)
