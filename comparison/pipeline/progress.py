"""Progress reporting for long work: a callable ``progress(fraction, message)``.

Models and studies take ``progress: Progress | None`` and call it with the fraction done in
[0, 1] between chunks of work; :meth:`Progress.sub` maps a part of the work onto a sub-range, so
nested studies report one overall fraction. The root decides how it is shown:

- on a terminal (stderr is a TTY) a ``tqdm`` bar: done/total, rate, elapsed and ETA, and the last
  message;
- otherwise (a log file, CI) plain lines, at most one every ``min_interval`` seconds plus the
  final one: ``[  12.3 s] sweep: 12/40 runs (30.0 %), 1.21 runs/s, ETA 23 s: message``;
- ``enabled=False`` (``--quiet``) prints nothing.

A root made with ``total`` (e.g. the number of runs of a sweep) counts units; without it, percent.
"""
from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from typing import TextIO

__all__ = ["Progress", "silent", "Cost", "CostMeter", "format_duration", "ETA_FROM"]

#: Fraction done from which a plain progress line shows an ETA.
ETA_FROM = 0.01


def format_duration(seconds: float) -> str:
    """``"12 s"``, ``"2 min 05 s"``, ``"1 h 03 min"``."""
    return _duration(seconds)


def _duration(seconds: float) -> str:
    # round to whole seconds first, so 119.6 s reads "2 min 00 s", not "1 min 60 s"
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


class Progress:
    """Report the fraction done of a task on a stream (stderr by default).

    Parameters
    ----------
    label : shown in front of every line (``"sweep"``, a scene name).
    total, unit : with ``total``, progress is shown as ``done/total unit`` with a rate in unit/s.
    stream : where to write (default: ``sys.stderr`` at the time of the first report).
    min_interval : seconds between two plain lines (non-TTY); the last line (fraction 1) always shows.
    enabled : False prints nothing.
    tty : force the bar (True) or plain lines (False); default: ``stream.isatty()``.
    """

    def __init__(self, label: str = "", *, total: int | None = None, unit: str = "", stream: TextIO | None = None,
                 min_interval: float = 2.0, enabled: bool = True, tty: bool | None = None,
                 _root: "Progress | None" = None, _lo: float = 0.0, _hi: float = 1.0):
        self.label = label
        self.total = total
        self.unit = unit
        self._stream = stream
        self.min_interval = min_interval
        self.enabled = enabled
        self._tty = tty
        self._root = _root or self
        self._lo, self._hi = _lo, _hi
        self._last = -1e9
        self._frac = 0.0
        self._bar = None
        self._closed = False
        self._t0 = time.perf_counter()

    @property
    def stream(self) -> TextIO:
        return self._stream if self._stream is not None else sys.stderr

    def __call__(self, fraction: float, message: str = "") -> None:
        root = self._root
        if not root.enabled or root._closed:
            return
        try:
            f = min(max(float(fraction), 0.0), 1.0)
        except (TypeError, ValueError):
            f = 0.0
        root._report(self._lo + (self._hi - self._lo) * f, message)

    def note(self, message: str) -> None:
        """Show ``message`` now at the current fraction (a plain line is not held back by ``min_interval``)."""
        root = self._root
        if not root.enabled or root._closed:
            return
        root._last = -1e9
        root._report(root._frac, message)

    def sub(self, lo: float, hi: float) -> "Progress":
        """A progress whose [0, 1] maps onto [lo, hi] of this one."""
        span = self._hi - self._lo
        return Progress(_root=self._root, _lo=self._lo + span * lo, _hi=self._lo + span * hi)

    # -- the root's output ---------------------------------------------------------------------
    def _is_tty(self) -> bool:
        if self._tty is not None:
            return self._tty
        try:
            return bool(self.stream.isatty())
        except (AttributeError, ValueError):
            return False

    def _report(self, frac: float, message: str) -> None:
        frac = max(frac, self._frac)  # never moves backwards
        self._frac = frac
        if self._is_tty():
            self._report_bar(frac, message)
        else:
            self._report_line(frac, message)
        if frac >= 1.0:
            self.close()

    def _report_bar(self, frac: float, message: str) -> None:
        if self._bar is None:
            from tqdm import tqdm

            if self.total is not None:
                self._bar = tqdm(total=self.total, desc=self.label or None, unit=f" {self.unit}" if self.unit else "it",
                                 file=self.stream, mininterval=0.2, dynamic_ncols=True, leave=True)
            else:
                self._bar = tqdm(total=100.0, desc=self.label or None, file=self.stream, mininterval=0.2,
                                 dynamic_ncols=True, leave=True,
                                 bar_format="{desc}: {percentage:5.1f}%|{bar}| [{elapsed}<{remaining}]{postfix}")
        bar = self._bar
        target = frac * (self.total if self.total is not None else 100.0)
        if self.total is not None:
            target = int(round(target))
        if message:
            bar.set_postfix_str(message, refresh=False)
        if target > bar.n:
            bar.update(target - bar.n)
        elif message:
            bar.refresh()

    def _report_line(self, frac: float, message: str) -> None:
        now = time.perf_counter()
        if frac < 1.0 and now - self._last < self.min_interval:
            return
        self._last = now
        el = now - self._t0
        label = f"{self.label}: " if self.label else ""
        if self.total is not None:
            done = int(round(frac * self.total))
            unit = f" {self.unit}" if self.unit else ""
            head = f"{done}/{self.total}{unit} ({100 * frac:.1f} %)"
            if el > 0 and done:
                head += f", {done / el:.3g}{unit}/s"
        else:
            head = f"{100 * frac:5.1f} %"
        if ETA_FROM <= frac < 1:  # below, the first chunk (often kernels compiling) says little about the rest
            head += f", ETA {_duration(el * (1 - frac) / frac)}"
        msg = f": {message}" if message else ""
        print(f"[{el:7.1f} s] {label}{head}{msg}", file=self.stream, flush=True)

    def close(self) -> None:
        """End the output (closes the bar); later reports are ignored."""
        root = self._root
        if root._bar is not None:
            root._bar.close()
            root._bar = None
        root._closed = True

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __getstate__(self) -> dict:
        # A progress sent to another process (a sweep worker) reports nothing there.
        return {"label": self.label, "total": self.total, "unit": self.unit, "min_interval": self.min_interval}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["label"], total=state["total"], unit=state["unit"],
                      min_interval=state["min_interval"], enabled=False)


def silent() -> Progress:
    """A progress that prints nothing."""
    return Progress(enabled=False)


#: pids of running children whose CPU is not the current piece of work's (the job's side processes:
#: the kernel precompiler, the sections run beside the main ones); they count once reaped
UNMETERED_CHILDREN: set[int] = set()


def _live_children_cpu() -> float:
    """CPU seconds of this process's running children (and of the children they reaped), Linux only:
    a worker pool kept between calls is not reaped, so ``RUSAGE_CHILDREN`` does not see it yet.
    Children in :data:`UNMETERED_CHILDREN` are left out while they run."""
    me = os.getpid()
    tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    total = 0
    try:
        entries = os.listdir("/proc")
    except OSError:
        return 0.0
    for pid in entries:
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/stat", "rb") as fh:
                stat = fh.read()
        except OSError:  # gone, or not readable
            continue
        fields = stat[stat.rfind(b")") + 2:].split()  # after "pid (comm) "
        if len(fields) > 14 and int(fields[1]) == me and int(pid) not in UNMETERED_CHILDREN:  # ppid
            total += sum(int(f) for f in fields[11:15])  # utime, stime, cutime, cstime
    return total / tick


def _cpu_seconds() -> float:
    """User + system CPU seconds of this process, of its reaped children and of its running ones."""
    try:
        import resource
    except ImportError:  # not POSIX: this process only
        return time.process_time()
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime + _live_children_cpu()


@dataclass
class Cost:
    """What a piece of work cost: wall seconds and CPU seconds (this process + its children)."""

    wall_s: float = 0.0
    cpu_s: float = 0.0

    def as_dict(self) -> dict[str, float]:
        return {"wall_s": self.wall_s, "cpu_s": self.cpu_s}


class CostMeter:
    """``with CostMeter() as cost: ...`` fills ``cost`` (a :class:`Cost`) when the block ends.

    CPU of worker processes counts whether they are still running (a kept pool) or were reaped;
    a worker that ends between the two readings without being reaped is missed (none here do).
    """

    def __enter__(self) -> Cost:
        self.cost = Cost()
        self._w0, self._c0 = time.perf_counter(), _cpu_seconds()
        return self.cost

    def __exit__(self, *exc) -> None:
        self.cost.wall_s = time.perf_counter() - self._w0
        self.cost.cpu_s = _cpu_seconds() - self._c0
