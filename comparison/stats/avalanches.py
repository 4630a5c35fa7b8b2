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

from typing import Final, Literal

import numpy as np
import pandas as pd

from ._checks import as_1d_finite, as_positive_float
from comparison.columns import ESCAPE_EVENT_COLUMNS, RUN, TIME, require_columns

__all__ = ["avalanche_sizes", "avalanches_by_run", "time_lapses", "stopped_fraction", "outflow_variation",
           "t_clog_scan"]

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
    t = np.sort(as_1d_finite(event_times, "event_times", min_len=2).astype(np.float64))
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
    for run, grp in events.groupby(RUN, sort=True):  # one vectorised split per run
        df = avalanche_sizes(event_times=grp[TIME].to_numpy(), t_clog=t_clog, censored=censored)
        df.insert(0, RUN, run)
        parts.append(df)
    if not parts:
        return pd.DataFrame({c: [] for c in (RUN, *EVENT_COLUMNS)})
    return pd.concat(parts, ignore_index=True)


def _from_outflow(outflow, *, threshold: float, count: str) -> pd.DataFrame:
    q = as_1d_finite(outflow, "outflow", min_len=1)
    if np.any(q < 0):
        raise ValueError(f"outflow must be >= 0 (particles per step), got minimum {q.min()}")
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
    steps = (stop - start).astype(np.int64)
    cens = np.zeros(start.size, dtype=bool)
    if start.size:
        cens[0] |= start[0] == 0
        cens[-1] |= stop[-1] == q.size
    return pd.DataFrame({
        SIZE: particles if count == "particles" else steps,
        PARTICLES: particles,
        STEPS: steps,
        START: start.astype(np.int64),
        STOP: stop.astype(np.int64),
        CENSORED: cens,
    })


def _from_events(event_times, *, t_clog: float, t_start, t_end) -> pd.DataFrame:
    t = np.sort(as_1d_finite(event_times, "event_times", min_len=1).astype(np.float64))
    lapses = np.diff(t)
    is_clog = lapses > t_clog
    first = np.concatenate(([0], np.flatnonzero(is_clog) + 1))
    last = np.concatenate((np.flatnonzero(is_clog), [t.size - 1]))
    size = (last - first + 1).astype(np.int64)
    clog_before = np.concatenate(([np.nan], lapses[is_clog]))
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
    return pd.DataFrame({
        SIZE: size,
        START: t[first],
        STOP: t[last],
        DURATION: t[last] - t[first],
        FIRST_EVENT: first.astype(np.int64),
        CLOG_BEFORE: clog_before,
        CENSORED: cens,
    })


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
    lapses = time_lapses(event_times)
    values = as_1d_finite(t_clog_values, "t_clog_values", min_len=1).astype(np.float64)
    if np.any(values <= 0):
        raise ValueError(f"t_clog_values must all be in (0, inf), got minimum {values.min()}")
    span = lapses.sum()
    rows = []
    for tc in values:  # a handful of thresholds; each split is vectorised
        df = avalanche_sizes(event_times=event_times, t_clog=tc, censored="flag",
                             t_start=t_start, t_end=t_end)
        ok = ~df[CENSORED].to_numpy()
        clog = lapses > tc
        rows.append((tc, int(ok.sum()), int((~ok).sum()),
                     float(df[SIZE].to_numpy()[ok].mean()) if ok.any() else float("nan"),
                     int(clog.sum()), float(lapses[clog].sum() / span) if span > 0 else 0.0))
    return pd.DataFrame(rows, columns=list(SCAN_COLUMNS))
