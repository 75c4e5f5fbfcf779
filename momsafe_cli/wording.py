"""Counts in words: ``1 strategy``, ``2 strategies``, ``1,200 cells`` (every count message)."""

from __future__ import annotations


def plural(noun: str) -> str:
    """The English plural of a regular noun: strategy -> strategies, pass -> passes."""
    if noun.endswith("y") and noun[-2:-1] not in tuple("aeiou"):
        return noun[:-1] + "ies"
    if noun.endswith(("s", "x", "ch", "sh")):
        return noun + "es"
    return noun + "s"


def counted(n: int, noun: str, many: str | None = None) -> str:
    """``n`` and ``noun``, singular for exactly one (``many``: an irregular plural)."""
    return f"{n:,} {noun if n == 1 else (many or plural(noun))}"
