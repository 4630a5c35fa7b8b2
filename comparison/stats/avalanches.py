"""Avalanches and time lapses in an escape record.

Two kinds of record are analysed:

* **per-step outflow** (the shell model, Eq. ``eleven``: particles leaving the last area per
  time step Delta t). A step is a *stop* when its outflow is at or below ``threshold``; an
  *avalanche* is a maximal run of consecutive flowing steps between two stops (paper, Fig. 2a:
  "avalanche sizes"; Fig. 2c: "time steps with a stopped outflow").
* **exit event times** (a discrete model, a real experiment). Following Zuriguel et al.,
  Sci. Rep. 4, 7324 (2014), a *clog* is a time lapse between consecutive passages longer than
  ``t_clog``; an avalanche (burst) is the group of passages between two clogs.

An avalanche that touches an end of the record is **censored**: the first one did not start after
an observed stop (the record began while it was flowing) and the last one was not ended by a stop
(the record ended while it was flowing). Their sizes are lower bounds, which biases the geometric
fit toward small means, so by default they are dropped.

All functions are pure: arrays in, :class:`pandas.DataFrame` out; arguments after the record are
keyword-only.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Final, Literal

import numpy as np
import pandas as pd

from ._checks import as_1d_finite, as_positive_float
from comparison.columns import ESCAPE_EVENT_COLUMNS, RUN, TIME, require_columns

__all__ = ["avalanche_sizes", "avalanche_particles", "outflow_runs", "avalanches_by_run", "time_lapses", "stopped_fraction", "outflow_variation",
           "t_clog_scan", "choose_t_clog", "TClogChoice"]

# Column names of avalanche tables (PedPy-style constants).
SIZE: Final = "size"
PARTICLES: Final = "particles"
STEPS: Final = "steps"
START: Final = "start"
STOP: Final = "stop"
DURATION: Final = "duration"
FIRST_EVENT: Final = "first_event"
CLOG_BEFORE: Final = "clog_before"
CENSORED: Final = "censored"

#: Columns of :func:`avalanche_sizes` for an outflow record.
OUTFLOW_COLUMNS: Final = (SIZE, PARTICLES, STEPS, START, STOP, CENSORED)
#: Columns of :func:`avalanche_sizes` for an event-time record.
EVENT_COLUMNS: Final = (SIZE, START, STOP, DURATION, FIRST_EVENT, CLOG_BEFORE, CENSORED)


def _sorted(t: np.ndarray) -> np.ndarray:
    """``t`` sorted ascending; a record that is already in order (the usual case) is not re-sorted."""
    return t if t.size < 2 or bool(np.all(t[1:] >= t[:-1])) else np.sort(t)


def time_lapses(event_times) -> np.ndarray:
    """Time lapses between consecutive passages.

    Parameters
    ----------
    event_times : 1-D array of finite exit times (any order; they are sorted first).

    Returns
    -------
    numpy.ndarray of ``len(event_times) - 1`` non-negative floats, ``t[i+1] - t[i]`` of the sorted
    times. Simultaneous exits (ties) give lapses of exactly 0.
    """
    t = _sorted(as_1d_finite(event_times, "event_times", min_len=2).astype(np.float64, copy=False))
    return np.diff(t)


def stopped_fraction(outflow, *, threshold: float = 0.0) -> float:
    """Fraction of time steps with a stopped outflow (outflow <= ``threshold``), paper Fig. 2c."""
    q = as_1d_finite(outflow, "outflow", min_len=1)
    threshold = _check_threshold(threshold)
    return float(np.mean(q <= threshold))


def outflow_variation(outflow) -> float:
    """Standard deviation of the per-step outflow divided by its mean, paper Fig. 2b.

    0 for a perfectly smooth outflow; NaN when nothing flowed (mean 0). Population SD (ddof=0).
    """
    q = as_1d_finite(outflow, "outflow", min_len=2).astype(np.float64)
    m = q.mean()
    return float(q.std() / m) if m > 0 else float("nan")


def _check_threshold(threshold) -> float:
    try:
        v = float(threshold)
    except (TypeError, ValueError):
        raise ValueError(f"threshold must be a finite number >= 0, got {threshold!r}") from None
    if not np.isfinite(v) or v < 0:
        raise ValueError(f"threshold must be a finite number >= 0, got {threshold!r}")
    return v


def avalanche_sizes(
    outflow=None,
    *,
    event_times=None,
    threshold: float = 0.0,
    t_clog: float | None = None,
    censored: Literal["drop", "flag"] = "drop",
    count: Literal["particles", "steps"] = "particles",
    t_start: float | None = None,
    t_end: float | None = None,
) -> pd.DataFrame:
    """Split an escape record into avalanches.

    Give exactly one of ``outflow`` (per-step outflow) or ``event_times`` (exit times).

    Parameters
    ----------
    outflow : 1-D array, outflow (particles) in each time step Delta t; integer or continuous.
    event_times : 1-D array of exit times (any order).
    threshold : outflow record only. A step with ``outflow <= threshold`` is a stop (>= 0; 0 means
        "no particle left"; for a continuous outflow, which rarely is exactly 0, pick a small
        positive value such as half a particle per step).
    t_clog : event record only, required. A lapse ``> t_clog`` between consecutive exits is a clog.
    censored : ``"drop"`` (default) removes the censored first/last avalanche; ``"flag"`` keeps them
        and marks them ``censored=True``. The column is present in both cases.
    count : outflow record only. ``"particles"`` (default): ``size`` is the number of particles
        that left during the avalanche (the sum of the outflow over its flowing steps; a float for
        a continuous outflow), as in the experiments (grains between jams). ``"steps"``: ``size``
        is the number of flowing steps (the avalanche duration in units of Delta t).
    t_start, t_end : event record only, optional start and end of the observation window. If
        ``t_start`` is given and the first exit came more than ``t_clog`` after it, the first
        avalanche followed an observed clog and is not censored; likewise the last avalanche is
        not censored when the record runs on for more than ``t_clog`` after the last exit. Without
        them the first and last avalanches are censored.

    Returns
    -------
    pandas.DataFrame, one row per avalanche in time order.

    Outflow record (columns :data:`OUTFLOW_COLUMNS`):
      ``size`` (per ``count``), ``particles`` (sum of outflow over the avalanche; dtype of
      ``outflow``), ``steps`` (int, number of flowing steps), ``start`` (int, index of the first
      flowing step), ``stop`` (int, index one past the last flowing step, i.e. the stop step that
      ended it or ``len(outflow)``; steps ``start <= i < stop``), ``censored`` (bool).
      Outflow in stop steps (at or below a positive threshold) belongs to no avalanche.

    Event record (columns :data:`EVENT_COLUMNS`):
      ``size`` (int, passages in the avalanche), ``start``/``stop`` (times of its first and last
      passage), ``duration`` (``stop - start``), ``first_event`` (int, index of its first passage
      in the sorted times), ``clog_before`` (length of the clog lapse that preceded it; NaN for the
      first avalanche), ``censored`` (bool).
    """
    if censored not in ("drop", "flag"):
        raise ValueError(f"censored must be 'drop' or 'flag', got {censored!r}")
    if count not in ("particles", "steps"):
        raise ValueError(f"count must be 'particles' or 'steps', got {count!r}")
    if (outflow is None) == (event_times is None):
        raise ValueError("give exactly one of outflow (per-step outflow) or event_times (exit times)")
    if outflow is not None:
        if t_clog is not None or t_start is not None or t_end is not None:
            raise ValueError("t_clog, t_start and t_end apply to event_times only; with outflow use threshold")
        df = _from_outflow(outflow, threshold=_check_threshold(threshold), count=count)
    else:
        if float(threshold) != 0.0:
            raise ValueError("threshold applies to outflow only; with event_times use t_clog")
        if count != "particles":
            raise ValueError("count='steps' applies to outflow only; event avalanches count passages")
        if t_clog is None:
            raise ValueError("t_clog is required with event_times (a lapse > t_clog is a clog), in (0, inf)")
        df = _from_events(event_times, t_clog=as_positive_float(t_clog, "t_clog"),
                          t_start=t_start, t_end=t_end)
    if censored == "drop":
        df = df.loc[~df[CENSORED].to_numpy()].reset_index(drop=True)
    return df


def avalanches_by_run(events: pd.DataFrame, *, t_clog: float,
                      censored: Literal["drop", "flag"] = "drop") -> pd.DataFrame:
    """Avalanches of every run of an escape-event table (columns ``run``, ``particle``, ``t``,
    :data:`comparison.columns.ESCAPE_EVENT_COLUMNS`).

    Each run is split on its own (a clog never spans two runs; each run's first and last
    avalanche are censored). Returns the :data:`EVENT_COLUMNS` table with a leading ``run``
    column, runs in ascending order; a run with a single exit gives one censored avalanche.
    """
    if not isinstance(events, pd.DataFrame):
        raise ValueError(f"events must be a pandas DataFrame with columns {list(ESCAPE_EVENT_COLUMNS)}")
    require_columns(events, (RUN, TIME), "events")
    parts = []
    groups = [(events[RUN].iloc[0], events)] if len(events) and events[RUN].nunique() == 1 else \
        events.groupby(RUN, sort=True)  # one run (a long record): no group copies
    for run, grp in groups:  # one vectorised split per run
        df = avalanche_sizes(event_times=grp[TIME].to_numpy(), t_clog=t_clog, censored=censored)
        df.insert(0, RUN, run)
        parts.append(df)
    if not parts:
        return pd.DataFrame({c: [] for c in (RUN, *EVENT_COLUMNS)})
    return pd.concat(parts, ignore_index=True)


def outflow_runs(q: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(particles, start, stop, censored) of the flowing runs of a checked outflow array ``q``: the
    arrays behind :func:`avalanche_sizes` for an outflow record, without its table (a caller that
    splits thousands of short records, e.g. the shell model's batch statistics, pays no DataFrame
    per record)."""
    flowing = q > threshold
    # Run boundaries: +1 where a flowing run begins, -1 one past where it ends.
    edges = np.diff(np.concatenate(([0], flowing.astype(np.int8), [0])))
    start = np.flatnonzero(edges == 1)
    stop = np.flatnonzero(edges == -1)
    if start.size:
        # reduceat over [start_i, start_{i+1}) of the masked outflow sums exactly the flowing steps.
        particles = np.add.reduceat(np.where(flowing, q, 0), start)
    else:
        particles = np.zeros(0, dtype=q.dtype)
    cens = np.zeros(start.size, dtype=bool)
    if start.size:
        cens[0] |= start[0] == 0
        cens[-1] |= stop[-1] == q.size
    return particles, start, stop, cens


def _checked_outflow(outflow) -> np.ndarray:
    q = as_1d_finite(outflow, "outflow", min_len=1)
    if np.any(q < 0):
        raise ValueError(f"outflow must be >= 0 (particles per step), got minimum {q.min()}")
    return q


def avalanche_particles(outflow, *, threshold: float = 0.0) -> np.ndarray:
    """The ``particles`` column of :func:`avalanche_sizes` for an outflow record (censored ends
    dropped), as a plain array: the same checks, no table (for callers that split many short records)."""
    particles, _, _, cens = outflow_runs(_checked_outflow(outflow), _check_threshold(threshold))
    return particles[~cens]


def _from_outflow(outflow, *, threshold: float, count: str) -> pd.DataFrame:
    q = _checked_outflow(outflow)
    particles, start, stop, cens = outflow_runs(q, threshold)
    steps = (stop - start).astype(np.int64)
    return pd.DataFrame({
        SIZE: particles if count == "particles" else steps,
        PARTICLES: particles,
        STEPS: steps,
        START: start.astype(np.int64),
        STOP: stop.astype(np.int64),
        CENSORED: cens,
    })


def _from_events(event_times, *, t_clog: float, t_start, t_end) -> pd.DataFrame:
    t = _sorted(as_1d_finite(event_times, "event_times", min_len=1).astype(np.float64, copy=False))
    return _split_events(t, np.diff(t), t_clog=t_clog, t_start=t_start, t_end=t_end)


def _split_events(t: np.ndarray, lapses: np.ndarray, *, t_clog: float, t_start, t_end) -> pd.DataFrame:
    """The :data:`EVENT_COLUMNS` table of sorted times ``t`` with their ``lapses`` (np.diff(t))."""
    first, last, cens = _split_index(t, lapses, t_clog=t_clog, t_start=t_start, t_end=t_end)
    return pd.DataFrame({
        SIZE: (last - first + 1).astype(np.int64),
        START: t[first],
        STOP: t[last],
        DURATION: t[last] - t[first],
        FIRST_EVENT: first.astype(np.int64),
        CLOG_BEFORE: np.concatenate(([np.nan], lapses[first[1:] - 1])),
        CENSORED: cens,
    })


def _split_index(t: np.ndarray, lapses: np.ndarray, *, t_clog: float, t_start, t_end):
    """(first, last, censored): index of the first and last passage of every avalanche of sorted
    times ``t`` split at lapses > ``t_clog``, and whether it touches an unobserved end."""
    clogs = np.flatnonzero(lapses > t_clog)
    first = np.concatenate(([0], clogs + 1))
    last = np.concatenate((clogs, [t.size - 1]))
    cens = np.zeros(first.size, dtype=bool)
    if t_start is not None:
        t0 = float(t_start)
        if not np.isfinite(t0) or t0 > t[0]:
            raise ValueError(f"t_start must be finite and <= the first event time {t[0]}, got {t_start!r}")
        cens[0] |= not (t[0] - t0 > t_clog)
    else:
        cens[0] = True
    if t_end is not None:
        t1 = float(t_end)
        if not np.isfinite(t1) or t1 < t[-1]:
            raise ValueError(f"t_end must be finite and >= the last event time {t[-1]}, got {t_end!r}")
        cens[-1] |= not (t1 - t[-1] > t_clog)
    else:
        cens[-1] = True
    return first, last, cens


#: Columns of :func:`t_clog_scan`.
SCAN_COLUMNS = ("t_clog", "n_avalanches", "n_censored", "mean_size", "n_clogs", "clogged_fraction")


def t_clog_scan(event_times, *, t_clog_values, t_start: float | None = None,
                t_end: float | None = None) -> pd.DataFrame:
    """Sensitivity of the burst statistics to the clog threshold ``t_clog``.

    The detection threshold changes avalanche statistics (Laurson et al. 2009; Villegas et al.
    2019), so results quoted for one ``t_clog`` should come with this table.

    Parameters
    ----------
    event_times : exit times (any order, at least 2).
    t_clog_values : 1-D array of thresholds, each in (0, inf).
    t_start, t_end : observation window, as in :func:`avalanche_sizes`.

    Returns
    -------
    pandas.DataFrame with one row per threshold (columns :data:`SCAN_COLUMNS`): ``t_clog``,
    ``n_avalanches`` (uncensored), ``n_censored``, ``mean_size`` (of the uncensored avalanches;
    NaN if none), ``n_clogs`` (lapses > t_clog), ``clogged_fraction`` (time in those lapses over
    the span from the first to the last exit).
    """
    t = _sorted(as_1d_finite(event_times, "event_times", min_len=2).astype(np.float64, copy=False))
    lapses = np.diff(t)  # once for every threshold (a long record's lapses are its size again)
    values = as_1d_finite(t_clog_values, "t_clog_values", min_len=1).astype(np.float64)
    if np.any(values <= 0):
        raise ValueError(f"t_clog_values must all be in (0, inf), got minimum {values.min()}")
    span = lapses.sum()
    rows = []
    for tc in values:  # a handful of thresholds; each split is vectorised
        first, last, cens = _split_index(t, lapses, t_clog=float(tc), t_start=t_start, t_end=t_end)
        ok = ~cens
        clog = lapses > tc
        rows.append((tc, int(ok.sum()), int((~ok).sum()),
                     float((last[ok] - first[ok] + 1).mean()) if ok.any() else float("nan"),
                     int(clog.sum()), float(lapses[clog].sum() / span) if span > 0 else 0.0))
    return pd.DataFrame(rows, columns=list(SCAN_COLUMNS))


@dataclass(frozen=True)
class TClogChoice:
    """The clog threshold chosen from a lapse record by :func:`choose_t_clog`.

    Attributes
    ----------
    t_clog : the chosen threshold (same unit as the lapses); a lapse ``> t_clog`` is a clog.
    method : ``"gap"`` (the widest empty interval of log lapses between the flowing mode and the
        arrest mode; ``t_clog`` its geometric centre) or ``"poisson_bound"`` (no second mode: the
        largest lapse expected among ``n`` exponential lapses of the flowing mean,
        ``median / ln 2 * ln n``).
    clear_gap : True if the lapse density (log scale) has a valley between two modes whose depth
        ratio is at most ``max_valley_ratio`` with at least ``min_arrests`` lapses above it.
    gap : ``(lo, hi)``, the largest observed lapse ``<= t_clog`` and the smallest ``> t_clog``
        (``hi`` is inf if none is above).
    valley_ratio : smoothed log-lapse density at ``t_clog`` over the smaller of the two flanking
        modes' peak densities (NaN without a second mode); small = a clean separation.
    quantile : fraction of the (positive) lapses ``<= t_clog``.
    quantiles : ``((level, lapse), ...)`` at levels ``quantile -+ 0.01, -+ 0.001`` (clipped to
        [0, 1]): how far the nearby order statistics are from the threshold.
    n_lapses : positive lapses used (zero lapses, i.e. ties, are flowing and never a clog).
    n_above : lapses ``> t_clog`` (the clogs this threshold gives).
    t_max : the cap given (e.g. the protocol's own stop detector), or None.
    capped : True if the data's choice exceeded ``t_max`` and ``t_clog = t_max``.
    """

    t_clog: float
    method: str
    clear_gap: bool
    gap: tuple[float, float]
    valley_ratio: float
    quantile: float
    quantiles: tuple[tuple[float, float], ...]
    n_lapses: int
    n_above: int
    t_max: float | None
    capped: bool


def _log_density(x: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian kernel density of ``x`` (log10 lapses) with bandwidth ``h`` on a grid of step h/8
    (binned: a histogram convolved with the kernel, O(n + grid))."""
    step = h / 8.0
    lo, hi = x.min() - 4 * h, x.max() + 4 * h
    n_bins = int(np.ceil((hi - lo) / step)) + 1
    # np.histogram bins uniform edges block by block: no index array the size of x
    counts, _ = np.histogram(x, bins=n_bins, range=(lo, lo + n_bins * step))
    k = np.arange(-32, 33) * step
    kern = np.exp(-0.5 * (k / h) ** 2)
    dens = np.convolve(counts.astype(np.float64), kern / kern.sum(), mode="same") / (x.size * step)
    return lo + step * (np.arange(n_bins) + 0.5), dens


def _sorted_quantile(x: np.ndarray, q: float) -> float:
    """np.quantile(x, q) (linear interpolation) of an already sorted ``x``, without its copy."""
    pos = q * (x.size - 1)
    i = int(np.floor(pos))
    j = min(i + 1, x.size - 1)
    return float(x[i] + (pos - i) * (x[j] - x[i]))


def choose_t_clog(lapses, *, t_max: float | None = None, bandwidth: float = 0.1, min_arrests: int = 5,
                  max_valley_ratio: float = 0.5) -> TClogChoice:
    """Choose the clog threshold from the data: the gap between flowing lapses and arrests.

    Experiments separate clogs from the lapses of a flowing outlet by a gap in the lapse
    distribution (Zuriguel et al., Sci. Rep. 4, 7324 (2014); Janda et al., PRL 101, 248001 (2008)).
    The lapse density on a log scale (Gaussian kernel of ``bandwidth`` decades) has its main mode at
    the flowing lapses; a second mode to its right is the arrests. Between the two modes the widest
    empty interval of the sorted log lapses is the gap, and ``t_clog`` is its geometric centre. The
    gap is *clear* when the density there is at most ``max_valley_ratio`` times the smaller mode's
    peak and at least ``min_arrests`` lapses lie above. Without a second mode (a flow whose lapse
    tail decays smoothly) the threshold falls back to the largest lapse a flow of exponential lapses
    would show, ``median / ln 2 * ln n`` (method ``"poisson_bound"``, ``clear_gap=False``).

    Parameters
    ----------
    lapses : 1-D array of lapses between consecutive exits (>= 0; zeros are ties and ignored), at
        least 10 positive ones.
    t_max : optional cap, e.g. the stop detector of a protocol that acts on stops longer than
        ``t_max`` (lapses above it are lengthened by the protocol): the choice is ``min(gap, t_max)``.
    bandwidth : kernel width in decades of lapse, in (0, 1].
    min_arrests : lapses above a valley needed for it to count as a second mode (>= 1).
    max_valley_ratio : depth criterion of a clear gap, in (0, 1).

    Returns
    -------
    :class:`TClogChoice`.
    """
    x = as_1d_finite(lapses, "lapses", min_len=1).astype(np.float64, copy=False)
    if np.any(x < 0):
        raise ValueError(f"lapses must be >= 0, got minimum {x.min()}")
    x = x[x > 0]  # a copy, sorted in place
    x.sort()
    if x.size < 10:
        raise ValueError(f"lapses needs at least 10 positive values, got {x.size}")
    h = as_positive_float(bandwidth, "bandwidth")
    if h > 1:
        raise ValueError(f"bandwidth must be in (0, 1] decades, got {bandwidth!r}")
    if isinstance(min_arrests, bool) or not isinstance(min_arrests, (int, np.integer)) or min_arrests < 1:
        raise ValueError(f"min_arrests must be a whole number >= 1, got {min_arrests!r}")
    r_max = float(max_valley_ratio)
    if not 0 < r_max < 1:
        raise ValueError(f"max_valley_ratio must be in (0, 1), got {max_valley_ratio!r}")
    cap = None if t_max is None else as_positive_float(t_max, "t_max")
    lx = np.log10(x)
    grid, dens = _log_density(lx, h)
    i_main = int(np.argmax(dens))
    best = None  # (ratio, valley index, right-peak index)
    interior = np.flatnonzero((dens[1:-1] < dens[:-2]) & (dens[1:-1] <= dens[2:])) + 1
    for v in interior[interior > i_main]:
        n_above = x.size - int(np.searchsorted(lx, grid[v], side="right"))
        if n_above < min_arrests:
            continue
        j = v + int(np.argmax(dens[v:]))
        ratio = float(dens[v] / min(dens[i_main], dens[j]))
        if best is None or ratio < best[0]:
            best = (ratio, v, j)
    if best is not None:
        ratio, v, j = best
        # widest empty log interval between consecutive lapses inside (main mode, arrest mode)
        a = int(np.searchsorted(lx, grid[i_main]))
        b = int(np.searchsorted(lx, grid[j], side="right"))
        seg = lx[max(a - 1, 0):min(b + 1, lx.size)]
        k = int(np.argmax(np.diff(seg)))
        t = float(10 ** (0.5 * (seg[k] + seg[k + 1])))
        ratio = float(np.interp(np.log10(t), grid, dens) / min(dens[i_main], dens[j]))
        method, clear = "gap", ratio <= r_max
    else:
        t = float(np.median(x) / np.log(2.0) * np.log(x.size))
        ratio, method, clear = float("nan"), "poisson_bound", False
    capped = cap is not None and t > cap
    if capped:
        t = cap
    n_le = int(np.searchsorted(x, t, side="right"))
    q = n_le / x.size
    levels = sorted({float(np.clip(q + d, 0.0, 1.0)) for d in (-0.01, -0.001, 0.001, 0.01)})
    quant = tuple((lv, _sorted_quantile(x, lv)) for lv in levels)
    gap = (float(x[n_le - 1]) if n_le > 0 else 0.0, float(x[n_le]) if n_le < x.size else float("inf"))
    return TClogChoice(t_clog=t, method=method, clear_gap=bool(clear), gap=gap, valley_ratio=ratio, quantile=q,
                       quantiles=quant, n_lapses=int(x.size), n_above=int(x.size - n_le), t_max=cap,
                       capped=bool(capped))
