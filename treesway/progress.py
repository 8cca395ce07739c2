"""A small text progress bar (frames done, rate, ETA) for long runs, drawn on a terminal only."""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["ProgressBar", "format_duration"]


def format_duration(seconds: float) -> str:
    """``75.2`` -> ``"1:15"``; ``3725`` -> ``"1:02:05"``; unknown -> ``"--:--"``."""
    if not (seconds >= 0) or seconds == float("inf"):
        return "--:--"
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class ProgressBar:
    """Progress of a run of ``total`` units (frames), redrawn in place on one line.

    Call the bar with the number of units done (or ``(done, total)``) as often as you like; it
    redraws at most every ``interval`` seconds. It draws nothing when disabled, which is the default
    when ``stream`` is not a terminal (piped output stays clean).

    Args:
        total: number of units in the run (> 0).
        label: word before the bar, e.g. ``"simulating"``.
        unit: name of a unit, e.g. ``"frames"``.
        stream: where to draw (standard error by default).
        enabled: force on/off; ``None`` = on only when ``stream`` is a terminal.
        width: bar width in characters.
        interval: least time between redraws [s].
        clock: time source [s] (for tests).
    """

    def __init__(
        self,
        total: int,
        *,
        label: str = "simulating",
        unit: str = "frames",
        stream: TextIO | None = None,
        enabled: bool | None = None,
        width: int = 28,
        interval: float = 0.1,
        clock=time.monotonic,
    ) -> None:
        if int(total) != total or total < 1:
            raise ValueError(f"ProgressBar total must be an integer >= 1, got {total!r}")
        self.total = int(total)
        self.label = label
        self.unit = unit
        self.stream = sys.stderr if stream is None else stream
        if enabled is None:
            isatty = getattr(self.stream, "isatty", None)
            enabled = bool(isatty and isatty())
        self.enabled = enabled
        self.width = int(width)
        self.interval = float(interval)
        self._clock = clock
        self._start = clock()
        self._last_draw = -float("inf")
        self.done = 0
        self._drawn = False

    def __call__(self, done: int, total: int | None = None) -> None:
        """Record ``done`` units finished (optionally with a new ``total``) and redraw if due."""
        if total is not None and total >= 1:
            self.total = int(total)
        self.done = max(0, min(int(done), self.total))
        if not self.enabled:
            return
        now = self._clock()
        if self.done < self.total and now - self._last_draw < self.interval:
            return
        self._last_draw = now
        self.stream.write("\r" + self.render(now))
        self.stream.flush()
        self._drawn = True

    def render(self, now: float | None = None) -> str:
        """The bar's text, e.g. ``simulating [#######.......]  48/96 frames  12.0/s  ETA 0:04``."""
        now = self._clock() if now is None else now
        elapsed = max(now - self._start, 0.0)
        frac = self.done / self.total
        filled = int(frac * self.width)
        bar = "#" * filled + "." * (self.width - filled)
        rate = self.done / elapsed if elapsed > 0 else 0.0
        if self.done >= self.total:
            tail = f"done in {format_duration(elapsed)}"
        elif rate > 0:
            tail = f"ETA {format_duration((self.total - self.done) / rate)}"
        else:
            tail = "ETA --:--"
        digits = len(str(self.total))
        return (
            f"{self.label} [{bar}] {self.done:>{digits}}/{self.total} {self.unit}"
            f"  {rate:5.1f}/s  {tail}"
        )

    def close(self) -> None:
        """End the line (if anything was drawn)."""
        if self.enabled and self._drawn:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = False

    def __enter__(self) -> "ProgressBar":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
