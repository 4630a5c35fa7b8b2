"""Progress reporting for long work: a callable ``progress(fraction, message)``.

Models and studies take ``progress: Progress | None``; they call it with the fraction done in
[0, 1]. :meth:`Progress.sub` maps a part of the work onto a sub-range so nested studies report
one overall fraction. Output goes to stderr, at most a few lines per second, so logs stay short.
"""
from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["Progress", "silent"]


class Progress:
    """Report fraction done of a task on a stream (stderr by default)."""

    def __init__(self, label: str = "", *, stream: TextIO | None = None, min_interval: float = 2.0,
                 enabled: bool = True, _root: "Progress | None" = None, _lo: float = 0.0, _hi: float = 1.0):
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.min_interval = min_interval
        self.enabled = enabled
        self._root = _root or self
        self._lo, self._hi = _lo, _hi
        self._last = -1e9
        self._t0 = time.perf_counter()

    def __call__(self, fraction: float, message: str = "") -> None:
        root = self._root
        if not root.enabled:
            return
        frac = self._lo + (self._hi - self._lo) * min(max(float(fraction), 0.0), 1.0)
        now = time.perf_counter()
        if frac < 1.0 and now - root._last < root.min_interval:
            return
        root._last = now
        el = now - root._t0
        label = f"{root.label}: " if root.label else ""
        msg = f" {message}" if message else ""
        print(f"[{el:7.1f} s] {label}{100 * frac:5.1f} %{msg}", file=root.stream, flush=True)

    def sub(self, lo: float, hi: float) -> "Progress":
        """A progress whose [0, 1] maps onto [lo, hi] of this one."""
        span = self._hi - self._lo
        return Progress(_root=self._root, _lo=self._lo + span * lo, _hi=self._lo + span * hi)


def silent() -> Progress:
    """A progress that prints nothing."""
    return Progress(enabled=False)
