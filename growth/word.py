"""The word an L-system rewrites and a turtle reads: a sequence of parametric modules."""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["Module", "format_word"]


class Module(NamedTuple):
    """One module of a word: a symbol with zero or more numeric parameters.

    Attributes:
        symbol: the module's name (one character such as ``F``, ``+``, ``[``; or a longer name).
        params: its actual parameters, as floats (SI units where they are lengths or widths;
            angles in degrees, as in the rule text, converted by the turtle).
    """

    symbol: str
    params: tuple[float, ...] = ()


def format_word(word, *, limit: int | None = None) -> str:
    """Render a word in ABOP notation, e.g. ``F(1)[+A(0.5,2)]``; ``limit`` cuts long words."""
    parts = []
    for i, m in enumerate(word):
        if limit is not None and i >= limit:
            parts.append("...")
            break
        if m.params:
            parts.append(m.symbol + "(" + ",".join(f"{p:g}" for p in m.params) + ")")
        else:
            parts.append(m.symbol)
    return "".join(parts)
