"""A progress bar with rate and ETA on a terminal; silent when the output is piped."""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping
from typing import Any, TextIO

#: Redraw at most this often (s).
REDRAW = 0.1

WIDTH = 28


class Progress:
    """Counts finished cases and draws ``label [####....] 120/200 60% 380 cases/s ETA 0:02``.

    Parameters
    ----------
    total
        Cases in the study.
    skipped
        Cases already stored before this run (counted as done, not in the rate).
    stream
        Where to draw (default stderr); nothing is drawn unless it is a terminal or
        ``enabled`` is True.
    """

    def __init__(self, total: int, skipped: int = 0, label: str = "", stream: TextIO | None = None,
                 enabled: bool | None = None):
        self.total, self.skipped, self.label = total, skipped, label
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.solved = 0
        self.not_optimal = 0
        self._t0 = time.perf_counter()
        self._drawn = 0.0

    def start(self, skipped: int) -> None:
        """Begin timing (``skipped`` cases were stored before)."""
        self.skipped = skipped
        self._t0 = time.perf_counter()
        self._draw(force=True)

    def update(self, row: Mapping[str, Any]) -> None:
        """One more case finished."""
        self.solved += 1
        if row.get("status") != "optimal":
            self.not_optimal += 1
        self._draw()

    @property
    def rate(self) -> float:
        """Cases per second in this run."""
        elapsed = time.perf_counter() - self._t0
        return self.solved / elapsed if elapsed > 0 else 0.0

    def text(self) -> str:
        """The current bar."""
        done = self.skipped + self.solved
        frac = done / self.total if self.total else 1.0
        bar = "#" * int(WIDTH * frac) + "." * (WIDTH - int(WIDTH * frac))
        rate = self.rate
        left = self.total - done
        eta = _clock(left / rate) if rate > 0 else "--:--"
        extra = f", {self.not_optimal} not optimal" if self.not_optimal else ""
        resumed = f" ({self.skipped} stored before)" if self.skipped else ""
        return (f"{self.label} [{bar}] {done}/{self.total} {100 * frac:3.0f}% {rate:6.1f} cases/s "
                f"ETA {eta}{extra}{resumed}")

    def _draw(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if force or now - self._drawn >= REDRAW or self.skipped + self.solved >= self.total:
            self._drawn = now
            self.stream.write("\r" + self.text() + "\033[K")
            self.stream.flush()

    def finish(self) -> None:
        """End the bar's line."""
        if self.enabled:
            self._draw(force=True)
            self.stream.write("\n")
            self.stream.flush()


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"
