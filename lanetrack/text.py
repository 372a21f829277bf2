"""Words for people: a count with its noun in the right number (`1 frame`, `2 frames`)."""

from __future__ import annotations


def counted(count: int, noun: str, plural: str | None = None) -> str:
    """`count` and `noun`, the noun in the plural (`plural`, or noun + "s") unless count is 1."""
    return f"{count} {noun if count == 1 else plural or noun + 's'}"
