"""A one-line progress indicator on stderr: runs done, runs per second, time left."""

from __future__ import annotations

import sys
import time


def _duration(s: float) -> str:
    if s != s or s == float("inf"):
        return "?"
    s = round(s)
    if s >= 3600:
        return f"{s // 3600} h {s % 3600 // 60:02d} min"
    if s >= 60:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s} s"


class Progress:
    """``update`` redraws the line at most every ``interval`` seconds; the rate counts only
    the runs of this session (not the chunks found done when resuming)."""

    def __init__(self, total: int, already: int = 0, enabled: bool = False, stream=None, interval: float = 0.2):
        self.total, self.already, self.enabled = total, already, enabled
        self.stream = stream or sys.stderr
        self.interval = interval
        self.done, self.failed = 0, 0
        self.started = time.perf_counter()
        self._last = 0.0
        self._shown = False

    def add(self, runs: int, failed: int = 0) -> None:
        self.done += runs
        self.failed += failed
        self.update()

    @property
    def rate(self) -> float:
        dt = time.perf_counter() - self.started
        return self.done / dt if dt > 0 else 0.0

    def line(self) -> str:
        n = self.already + self.done
        rate = self.rate
        left = (self.total - n) / rate if rate > 0 else float("nan")
        text = f"  {n}/{self.total} runs ({100.0 * n / max(self.total, 1):.0f} %), {rate:.0f} runs/s, " \
               f"{_duration(left)} left"
        return text + (f", {self.failed} failed" if self.failed else "")

    def update(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if force or now - self._last >= self.interval:
            self._last = now
            self.stream.write("\r" + self.line().ljust(72))
            self.stream.flush()
            self._shown = True

    def close(self) -> None:
        if self.enabled and self._shown:
            self.update(force=True)
            self.stream.write("\n")
            self.stream.flush()
