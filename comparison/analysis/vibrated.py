"""The vibrated silo's arrest-time analysis (issue 26): arrests only, against the unvibrated silo.

Numbers from the exit times of runs (no simulation here); :mod:`comparison.studies.vibrated` runs
the silo and calls these.

- :func:`split_runs` -- one run's exit times -> its lapses that ended (an exit closed them) and the
  open lapse at the end (censored: still stopped when the run ended).
- :func:`reference_table` -- the same silo with vibration_amplitude = 0: per (friction, D) how many
  stops ended by themselves and how long they were, how many runs ended inside a stop (a clog
  permanent within the run) and how long those were. ``longest_ended`` is the longest stop the
  unvibrated silo ended by itself: a vibrated lapse longer than it is a stop that, in these runs,
  only vibration ended.
- :func:`case_t_clog` -- the clog threshold of a vibrated case: the larger of the data's own gap
  (:func:`comparison.stats.avalanches.choose_t_clog`) and just above ``longest_ended``, so what
  counts as an arrest never ended by itself without vibration in the reference runs; the overlap
  at the data's threshold is kept beside it.
- :func:`tail_table` -- :func:`comparison.stats.arrests.arrest_tail` per case at that threshold
  (t_min >= t_clog by KS, re-chosen in the bootstrap, CSN goodness of fit, likelihood ratios),
  with the fit repeated at the data's threshold and at twice the used one.
- :func:`censored_alpha` -- the tail's alpha with the arrests still open at a run's end as
  right-censored values: the bias of leaving them out.
- :func:`critical_width` -- D_c(Gamma) from the verdicts: bracketed between the widest clogged
  width and the narrowest width from which every wider one flows, a point estimate where alpha(D)
  crosses 2 and an interval where the bootstrap limits cross 2; otherwise "D_c >= X or undecided".
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import pandas as pd

__all__ = ["split_runs", "reference_table", "case_t_clog", "tail_table", "critical_width", "censored_alpha", "runs_to_decide", "above",
           "CLOGGED", "THRESHOLD_KEYS", "SENSITIVITY"]

#: Verdicts that count as alpha <= 2 for D_c.
CLOGGED = ("clogged", "clogged (no tail fit)")


def above(t: float) -> float:
    """The smallest number with 2 decimals strictly above ``t`` (a threshold just past a longest stop)."""
    return math.floor(float(t) * 100.0 + 1.0) / 100.0


def split_runs(runs: Sequence[tuple[np.ndarray, float]], *, t_start: float) -> tuple[np.ndarray, np.ndarray]:
    """``runs``: (exit times, end time) per run. Returns (ended lapses pooled, open lapse per run).

    A run's lapses are the gaps between consecutive exits after ``t_start``; its open lapse is the
    time from its last exit (or ``t_start``) to its end: a stop the run did not see end.
    """
    ended, open_ = [], []
    for t, t_end in runs:
        t = np.sort(np.asarray(t, float))
        t = t[t >= t_start]
        if t.size >= 2:
            ended.append(np.diff(t))
        open_.append(float(t_end) - (float(t[-1]) if t.size else float(t_start)))
    return (np.concatenate(ended) if ended else np.zeros(0)), np.asarray(open_, float)


def reference_table(ref_runs: dict, *, t_start: float, t_stop: float) -> tuple[pd.DataFrame, dict]:
    """The unvibrated silo's stops per (friction, D).

    ``ref_runs``: (friction, D) -> list of (exit times, end time); ``t_stop``: a lapse >= it is a
    stop (the scene's t_clog). Returns ``(table, lapses)``; ``lapses`` (friction, D) -> ended lapses.
    Columns: ``friction``, ``D``, ``runs``, ``exits``, ``n_ended`` (stops >= t_stop that ended by
    themselves), ``ended_median``, ``ended_max`` (of those), ``longest_ended`` (longest ended
    lapse of any length), ``n_open`` (runs that ended inside a stop >= t_stop), ``open_min``,
    ``open_median`` (their lengths so far), ``permanent_fraction`` (n_open / (n_open + n_ended):
    of the stops seen, the share that did not end within the run), ``t_perm`` (:func:`above`
    ``longest_ended``).
    """
    rows, lapses = [], {}
    for (mu, D), runs in sorted(ref_runs.items()):
        lap, op = split_runs(runs, t_start=t_start)
        lapses[(mu, D)] = lap
        st = lap[lap >= t_stop]
        oo = op[op >= t_stop]
        longest = float(lap.max()) if lap.size else math.nan
        rows.append(dict(friction=mu, D=D, runs=len(runs), exits=int(sum(np.count_nonzero(np.asarray(t) >= t_start)
                                                                          for t, _ in runs)),
                         n_ended=int(st.size), ended_median=float(np.median(st)) if st.size else math.nan,
                         ended_max=float(st.max()) if st.size else math.nan, longest_ended=longest,
                         n_open=int(oo.size), open_min=float(oo.min()) if oo.size else math.nan,
                         open_median=float(np.median(oo)) if oo.size else math.nan,
                         permanent_fraction=float(oo.size / (oo.size + st.size)) if (oo.size + st.size) else math.nan,
                         t_perm=above(longest) if lap.size else 0.0))
    return pd.DataFrame(rows), lapses


def case_t_clog(lapses: np.ndarray, ref_lapses: np.ndarray | None, *, default: float, floor: float = 0.0) -> dict:
    """The clog threshold of one vibrated case and its overlap with the unvibrated silo.

    ``t_clog`` = max(``floor``, ``t_perm``): ``floor`` the silo's own stop threshold, ``t_perm``
    :func:`above` the reference's longest self-ended lapse (0 without a reference or a lapse in
    it), so no stop the unvibrated silo ended by itself counts as an arrest; ``rule`` names the
    larger. ``t_data``: the gap in the case's own lapses
    (:func:`~comparison.stats.avalanches.choose_t_clog`; ``default`` with fewer than 10), kept as
    a sensitivity threshold only (in a heavy tail its widest gap can lie among the last few
    arrests). ``ref_over_floor`` / ``ref_over_data``: self-ended reference lapses >= floor / >=
    t_data (the overlap those thresholds would leave); ``ref_over``: the same at t_clog (0 by
    construction); ``n_between``: vibrated lapses in [floor, t_clog) (arrests the rule drops).
    """
    from comparison.stats.avalanches import choose_t_clog

    x = np.asarray(lapses, float)
    try:
        ch = choose_t_clog(x)
        t_data, method, gap = ch.t_clog, ch.method, bool(ch.clear_gap)
    except ValueError:
        t_data, method, gap = float(default), "default (too few lapses)", False
    ref = np.zeros(0) if ref_lapses is None else np.asarray(ref_lapses, float)
    t_perm = above(ref.max()) if ref.size else 0.0
    floor = float(floor)
    t_clog = max(floor, t_perm)
    if not t_clog > 0:
        raise ValueError(f"floor: {floor:g} and no reference lapse; need a positive clog threshold")
    return dict(t_data=float(t_data), t_data_method=method, clear_gap=gap, t_floor=floor, t_perm=float(t_perm),
                t_clog=float(t_clog), rule="unvibrated longest self-ended stop" if t_perm > floor else "floor",
                ref_over_floor=int(np.count_nonzero(ref >= floor)), ref_over_data=int(np.count_nonzero(ref >= t_data)),
                ref_over=int(np.count_nonzero(ref >= t_clog)),
                n_between=int(np.count_nonzero((x >= floor) & (x < t_clog))))


#: Keys of :func:`case_t_clog` that :func:`tail_table` copies into its rows.
THRESHOLD_KEYS = ("t_data", "t_floor", "t_perm", "t_clog", "rule", "ref_over_floor", "ref_over_data", "n_between")
#: Sensitivity thresholds of :func:`tail_table`: column suffix -> how it is found from the case's thresholds.
SENSITIVITY = {"data": lambda th: th["t_data"], "floor": lambda th: th["t_floor"], "2x": lambda th: 2.0 * th["t_clog"]}


def tail_table(cases: pd.DataFrame, lapses: dict, thresholds: dict, *, min_tail: int, n_bootstrap: int,
               n_gof: int = 0, seed: int = 0, progress=None) -> pd.DataFrame:
    """The arrest tail of every case, on arrests only.

    ``cases``: rows with ``friction``, ``gamma``, ``D``, ``n_open``, ``stopped_fraction``,
    ``resolved``; ``lapses``: (friction, gamma, D) -> ended lapses; ``thresholds``: the same key ->
    :func:`case_t_clog`. Each case: :func:`~comparison.stats.arrests.arrest_tail` at ``t_clog``
    (``n_bootstrap`` replicates re-choosing t_min, ``n_gof`` CSN replicates, likelihood ratios),
    repeated (bootstrap included) at the sensitivity thresholds :data:`SENSITIVITY`: the data's gap
    ``t_data``, the floor and twice t_clog (columns ``alpha_<s>``, ``ci_lo_<s>``, ``ci_hi_<s>``,
    ``verdict_<s>``, ``n_arrests_<s>``). A case with too few arrests: "clogged (no tail fit)" if it
    was stopped most of the time with a stop open at the end, else "too few arrests (n)"; an
    unresolved case: "unresolved" (no result).
    """
    from comparison.stats.arrests import arrest_tail, no_fit_row

    rows = []
    n = len(cases)
    for j, c in enumerate(cases.itertuples()):
        key = (c.friction, c.gamma, c.D)
        x = np.asarray(lapses[key], float)
        th = thresholds[key]
        tc = float(th["t_clog"])
        base = dict(friction=c.friction, gamma=c.gamma, D=c.D, **{k: th[k] for k in THRESHOLD_KEYS if k != "t_clog"})
        sens_t = {k: float(f(th)) for k, f in SENSITIVITY.items()}
        sens: dict = {}
        for k, v in sens_t.items():
            sens.update({f"alpha_{k}": math.nan, f"ci_lo_{k}": math.nan, f"ci_hi_{k}": math.nan,
                         f"verdict_{k}": "", f"n_arrests_{k}": int(np.count_nonzero(x >= v))})
        if not getattr(c, "resolved", True):
            rows.append(dict(base, **no_fit_row(x, tc, "unresolved"), **sens))
            continue
        extra = sorted({v for v in sens_t.values() if v > 0} - {tc})
        try:
            te = arrest_tail(x, t_clog=tc, min_tail=min_tail, n_bootstrap=n_bootstrap, n_gof=n_gof, compare=True,
                             t_clog_values=[tc] + extra, seed=np.random.SeedSequence(int(seed), spawn_key=(j,)))
            row = te.row()
            by_t = {s.t_clog: s for s in te.sensitivity}
            for k, v in sens_t.items():
                s = by_t.get(v)
                if s is None:
                    continue
                sens.update({f"alpha_{k}": s.alpha, f"ci_lo_{k}": s.ci[0], f"ci_hi_{k}": s.ci[1],
                             f"verdict_{k}": s.verdict})
        except ValueError:
            stuck = c.n_open > 0 and c.stopped_fraction > 0.5
            n_arr = int(np.count_nonzero(x >= tc))
            row = no_fit_row(x, tc, "clogged (no tail fit)" if stuck else f"too few arrests ({n_arr})")
        rows.append(dict(base, **row, **sens))
        if progress is not None:
            progress((j + 1) / n, f"arrest tails: {j + 1}/{n} cases")
    return pd.DataFrame(rows)


def censored_alpha(ended: np.ndarray, open_: np.ndarray, t_min: float) -> tuple[float, int, int]:
    """alpha of the tail t >= ``t_min`` with the open arrests (runs that ended inside one) as
    right-censored values: the continuous power-law MLE with censoring, alpha = 1 + n_ended /
    (sum over ended and open lapses >= t_min of log(t / t_min)). The tail fit leaves the open
    arrests out, and those are the longest where the silo stops for good, which raises alpha;
    this is the size of that bias at the fit's own t_min. Returns (alpha, n_ended, n_open) in the
    tail (alpha NaN without t_min or ended lapses)."""
    if not (math.isfinite(t_min) and t_min > 0):
        return math.nan, 0, 0
    x = np.asarray(ended, float)
    o = np.asarray(open_, float)
    x, o = x[x >= t_min], o[o >= t_min]
    s = float(np.log(x / t_min).sum() + np.log(o / t_min).sum())
    return (1.0 + x.size / s if x.size and s > 0 else math.nan), int(x.size), int(o.size)


def _crossing(D: np.ndarray, y: np.ndarray, level: float = 2.0) -> float:
    """Width where the piecewise-linear y(D) rises through ``level`` for the last time (above it, y
    stays > level). NaN if y ends at or below ``level``; -inf if y > level at the smallest D."""
    ok = np.isfinite(y)
    D, y = D[ok], y[ok]
    if D.size == 0 or y[-1] <= level:
        return math.nan
    below = np.flatnonzero(y <= level)
    if below.size == 0:
        return -math.inf
    i = int(below[-1])
    return float(D[i] + (level - y[i]) * (D[i + 1] - D[i]) / (y[i + 1] - y[i]))


def runs_to_decide(alpha: float, lo: float, hi: float, runs: int) -> float:
    """Runs an undecided width would need for its interval to exclude 2 if alpha stayed where it is
    and the interval's half-width on the side of 2 shrank as 1/sqrt(runs): ``runs`` x (half-width /
    |alpha - 2|)^2 (inf when alpha is at 2 to within 0.01)."""
    gap = abs(alpha - 2.0)
    if not (math.isfinite(alpha) and math.isfinite(lo) and math.isfinite(hi)) or gap < 0.01:
        return math.inf
    half = (hi - alpha) if alpha < 2.0 else (alpha - lo)
    return float(runs) * (half / gap) ** 2


def _to_decide(grp: pd.DataFrame) -> str:
    """Per undecided width: alpha, interval, tail size and :func:`runs_to_decide` (needs ``runs``)."""
    out = []
    for r in grp[grp.verdict == "undecided"].itertuples():
        n_runs = getattr(r, "runs", math.nan)
        need = runs_to_decide(r.alpha, r.ci_lo, r.ci_hi, n_runs) if math.isfinite(n_runs) else math.nan
        need_txt = ("alpha at 2: no number of runs decides" if math.isinf(need) else
                    f"~{math.ceil(need - 1e-9)} runs (has {int(n_runs)})" if math.isfinite(need) else "runs unknown")
        out.append(f"D = {r.D:g}: {r.alpha:.2f} [{r.ci_lo:.2f}, {r.ci_hi:.2f}] on {int(r.n_tail)} tail arrests, {need_txt}")
    return "; ".join(out)


def critical_width(tails: pd.DataFrame) -> pd.DataFrame:
    """D_c per (friction, gamma) from the arrest tails' verdicts and intervals.

    ``tails``: rows with ``friction``, ``gamma``, ``D``, ``alpha``, ``ci_lo``, ``ci_hi``,
    ``verdict``, ``n_arrests``, ``n_tail``. Widths without a verdict (too few arrests, unresolved)
    take no part. ``bracket_lo``: the widest width whose verdict is clogged (a width too clogged to
    fit, "clogged (no tail fit)", counts); ``bracket_hi``: the narrowest width above it from which
    every judged width flows. ``bracketed`` when both exist: then ``D_c`` is where alpha(D) rises
    through 2 for the last time (linear interpolation; a "clogged (no tail fit)" width counts as
    alpha = 1) and ``D_c_lo``/``D_c_hi`` where the upper / lower bootstrap limits do (a side that
    does not cross inside the scan takes the bracket's end). Otherwise D_c is NaN and
    ``statement`` says what the scan shows: "D_c >= X or undecided", "D_c <= X", "undecided".
    ``to_decide``: per undecided width its alpha, interval and :func:`runs_to_decide` (``tails``
    with a ``runs`` column; else "runs unknown").
    """
    rows = []
    for (mu, g), grp in tails.groupby(["friction", "gamma"], sort=True):
        grp = grp.sort_values("D")
        D = grp.D.to_numpy(float)
        v = grp.verdict.astype(str).to_numpy()
        stuck = v == "clogged (no tail fit)"
        judged = np.isin(v, CLOGGED + ("flowing", "undecided"))
        a, lo, hi = (np.where(stuck, 1.0, grp[c].to_numpy(float)) for c in ("alpha", "ci_lo", "ci_hi"))
        for arr in (a, lo, hi):
            arr[~judged] = np.nan
        clogged = np.isin(v, CLOGGED)
        flowing = v == "flowing"
        b_lo = float(D[clogged].max()) if clogged.any() else math.nan
        b_hi = math.nan
        for i in range(D.size):
            if flowing[i] and (not math.isfinite(b_lo) or D[i] > b_lo) and np.all(flowing[i:][judged[i:]]):
                b_hi = float(D[i])
                break
        bracketed = math.isfinite(b_lo) and math.isfinite(b_hi)
        dc = dlo = dhi = math.nan
        if bracketed:
            dc = _crossing(D, a)
            dlo = _crossing(D, hi)
            dhi = _crossing(D, lo)
            dlo = b_lo if not math.isfinite(dlo) or dlo < b_lo else dlo
            dhi = b_hi if not math.isfinite(dhi) or dhi > b_hi else dhi
            if not math.isfinite(dc) or not (b_lo <= dc <= b_hi):
                dc = min(max(dc, b_lo), b_hi) if math.isfinite(dc) else 0.5 * (b_lo + b_hi)
            statement = f"{b_lo:g} <= D_c <= {b_hi:g} d"
        elif math.isfinite(b_lo):
            statement = f"D_c >= {b_lo:g} d or undecided (no width above {b_lo:g} d flows at every wider width)"
        elif math.isfinite(b_hi):
            statement = f"D_c <= {b_hi:g} d (no judged width is clogged)"
        else:
            statement = "undecided (no width clogged or flowing)"
        undecided = D[v == "undecided"]
        rows.append(dict(friction=mu, gamma=g, D_c=dc, D_c_lo=dlo, D_c_hi=dhi, bracket_lo=b_lo, bracket_hi=b_hi,
                         bracketed=bracketed, statement=statement, to_decide=_to_decide(grp),
                         undecided_widths=", ".join(f"{x:g}" for x in undecided),
                         widths=f"{D.min():g}-{D.max():g}", n_arrests_total=int(grp.n_arrests.fillna(0).sum()),
                         n_tail_total=int(grp.n_tail.fillna(0).sum())))
    return pd.DataFrame(rows)
