"""A tiny dependency-free progress bar on stderr, for long logs.

It stays silent for short jobs: nothing is drawn until ``delay`` seconds have passed, and it
redraws at most every ``interval`` seconds. On a terminal it redraws one line (``\\r``);
elsewhere (a pipe, CI) it prints a plain line every 10 %.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """``update(done)`` as work advances (``done`` out of ``total``), ``close()`` at the end."""

    def __init__(self, total: float, label: str = "", stream: TextIO | None = None,
                 delay: float = 0.5, interval: float = 0.1, width: int = 30) -> None:
        self.total = max(float(total), 1e-12)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.delay, self.interval, self.width = delay, interval, width
        self.start = time.monotonic()
        self._last_draw = 0.0
        self._last_decile = -1
        self.drawn = False
        self.done = 0.0
        isatty = getattr(self.stream, "isatty", None)
        self.tty = bool(isatty()) if callable(isatty) else False

    def update(self, done: float, label: str | None = None) -> None:
        self.done = min(float(done), self.total)
        if label is not None:
            self.label = label
        now = time.monotonic()
        if now - self.start < self.delay or now - self._last_draw < self.interval:
            return
        self._draw(now)

    def _draw(self, now: float) -> None:
        frac = self.done / self.total
        if not self.tty:
            decile = int(frac * 10)
            if decile == self._last_decile:
                return
            self._last_decile = decile
        self._last_draw = now
        filled = round(frac * self.width)
        bar = "#" * filled + "-" * (self.width - filled)
        text = f"{self.label} [{bar}] {100 * frac:5.1f}% {now - self.start:6.1f} s"
        self.stream.write(("\r" + text) if self.tty else (text + "\n"))
        self.stream.flush()
        self.drawn = True

    def close(self) -> None:
        """Draw 100 % (only if the bar was shown) and end the line."""
        if self.drawn:
            self.done = self.total
            self._last_decile = -1
            self._draw(time.monotonic())
            if self.tty:
                self.stream.write("\n")
                self.stream.flush()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
