"""Moving fronts in shell records: the gap's centroid and when it crosses radii (its speed), the
jam front's reversals with hysteresis, their rates and amplitudes with bootstrap intervals (the
gap-propagation regime, docs/gap_regime.md). The gap section (:mod:`comparison.studies.gap`) runs
the models and the crowd, finds the fronts and hands these the records."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

#: Front analysis: density threshold (fraction of rho_max), hysteresis (dr) and smoothing (dr/v0).
FRONT_THRESHOLD = 0.5
FRONT_HYSTERESIS = 2.0
FRONT_SMOOTH = 3.0
FRONT_R0 = 4.0  # the intermittent regime


def gap_centroid(gap_content: np.ndarray, r_mid: np.ndarray) -> np.ndarray:
    return (gap_content * r_mid).sum(axis=1) / gap_content.sum(axis=1)


def centroid_crossings(t: np.ndarray, R: np.ndarray, bins) -> np.ndarray:
    """First time the centroid R(t) reaches each bin edge (NaN if never)."""
    out = np.full(len(bins), np.nan)
    for i, b in enumerate(bins):
        k = np.flatnonzero(R >= b)
        if k.size:
            j = k[0]
            if j == 0:
                out[i] = t[0]
            else:  # linear interpolation between the samples around the crossing
                out[i] = t[j - 1] + (b - R[j - 1]) * (t[j] - t[j - 1]) / (R[j] - R[j - 1])
    return out


def front_reversals(t: np.ndarray, R: np.ndarray, hysteresis: float) -> dict:
    """Turning points of R(t) with a hysteresis: a reversal is counted when R has moved back by at least
    ``hysteresis`` from its last extreme (zig-zag filter; moves smaller than that are noise).

    Returns reversals (count of turning points), duration, rate (reversals per unit time), amplitudes
    (|R| swings between successive turning points, array), extremes (times of the turning points).
    """
    t = np.asarray(t, float)
    R = np.asarray(R, float)
    if t.size < 2:
        return dict(reversals=0, duration=0.0, rate=math.nan, amplitudes=np.zeros(0), extremes=np.zeros(0))
    direction = 0
    hi_v = lo_v = R[0]
    hi_i = lo_i = 0
    ext = []
    for i in range(1, R.size):
        x = R[i]
        if direction == 0:
            if x > hi_v:
                hi_v, hi_i = x, i
            if x < lo_v:
                lo_v, lo_i = x, i
            if x - lo_v >= hysteresis:
                direction, ext = 1, [lo_i]
                hi_v, hi_i = x, i
            elif hi_v - x >= hysteresis:
                direction, ext = -1, [hi_i]
                lo_v, lo_i = x, i
        elif direction == 1:
            if x > hi_v:
                hi_v, hi_i = x, i
            elif hi_v - x >= hysteresis:
                ext.append(hi_i)
                direction, lo_v, lo_i = -1, x, i
        else:
            if x < lo_v:
                lo_v, lo_i = x, i
            elif x - lo_v >= hysteresis:
                ext.append(lo_i)
                direction, hi_v, hi_i = 1, x, i
    ext = np.array(ext, dtype=int)
    n_rev = max(0, ext.size - 1)  # ext[0] is where the first move began, not a turning point
    turns = ext[1:]
    amps = np.abs(np.diff(R[turns])) if turns.size > 1 else np.zeros(0)
    dur = float(t[-1] - t[0])
    return dict(reversals=n_rev, duration=dur, rate=n_rev / dur if dur > 0 else math.nan, amplitudes=amps,
                extremes=t[turns] if turns.size else np.zeros(0))


def reversal_stats(fronts: list[pd.DataFrame], *, hysteresis: float, n_boot: int = 499, seed: int = 0,
                   n_blocks: int = 8) -> dict:
    """Rate and mean amplitude of front reversals over records (DataFrames t, R) with 95 % intervals:
    percentile bootstrap over records (>= 5 records), else over about ``n_blocks`` contiguous time
    blocks cut from the records (turning points found on the whole record, each counted in its block).
    Returns rate, rate_lo, rate_hi, amplitude, amplitude_lo, amplitude_hi, reversals, duration,
    records, method."""
    rng = np.random.default_rng(seed)
    whole = [front_reversals(fr["t"].to_numpy(), fr["R"].to_numpy(), hysteresis) for fr in fronts]
    n, d, a_sum, a_n = [], [], [], []
    if len(fronts) >= 5:
        method = f"bootstrap over {len(fronts)} records"
        for u in whole:
            n.append(u["reversals"])
            d.append(u["duration"])
            a_sum.append(u["amplitudes"].sum())
            a_n.append(u["amplitudes"].size)
    else:
        # fewer records have too few distinct resamples: contiguous time blocks of each record, each
        # turning point (found on the whole record) counted in the block of its time, each swing in the
        # block of the turning point that ends it, so the blocks add up to the records
        per = max(2, int(math.ceil(n_blocks / len(fronts))))
        method = f"bootstrap over {per * len(fronts)} time blocks ({len(fronts)} record(s))"
        for fr, u in zip(fronts, whole):
            t = fr["t"].to_numpy(float)
            edges = np.linspace(t[0], t[-1], per + 1)
            blk = np.clip(np.searchsorted(edges, u["extremes"], side="right") - 1, 0, per - 1)
            ablk = blk[1:]
            for b in range(per):
                n.append(int(np.sum(blk == b)))
                d.append(edges[b + 1] - edges[b])
                a_sum.append(float(u["amplitudes"][ablk == b].sum()))
                a_n.append(int(np.sum(ablk == b)))
    n, d, a_sum, a_n = (np.asarray(x, float) for x in (n, d, a_sum, a_n))

    def stat(i):
        rate = n[i].sum() / d[i].sum() if d[i].sum() > 0 else math.nan
        amp = a_sum[i].sum() / a_n[i].sum() if a_n[i].sum() > 0 else math.nan
        return rate, amp

    rate, amp = stat(np.arange(n.size))
    d_all = float(d.sum())
    bs = np.array([stat(rng.integers(0, n.size, n.size)) for _ in range(n_boot)])
    with np.errstate(all="ignore"):
        r_lo, r_hi = np.nanquantile(bs[:, 0], [0.025, 0.975]) if np.isfinite(bs[:, 0]).any() else (math.nan,) * 2
        a_lo, a_hi = np.nanquantile(bs[:, 1], [0.025, 0.975]) if np.isfinite(bs[:, 1]).any() else (math.nan,) * 2
    return dict(rate=rate, rate_lo=float(r_lo), rate_hi=float(r_hi), amplitude=amp, amplitude_lo=float(a_lo),
                amplitude_hi=float(a_hi), reversals=int(sum(u["reversals"] for u in whole)), duration=float(d_all),
                records=len(fronts), method=method)


def data_threshold(shells: pd.DataFrame) -> float:
    """rho_max/2 with rho_max estimated as the 95th percentile of the densities of shells 1-3."""
    s = shells[(shells["shell"] >= 1) & (shells["shell"] <= 3)]
    return 0.5 * float(np.quantile(s["n"] / s["area"], 0.95))


def reversal_table(fronts: dict[str, tuple[list, float, float]], *, n_boot: int, seed: int) -> pd.DataFrame:
    """One row per system: fronts[name] = (records, dr, v0). Hysteresis FRONT_HYSTERESIS dr. Columns:
    system, records, duration, reversals, rate (per unit time of the record), rate_lo, rate_hi,
    rate_per_shell_time (rate dr/v0), amplitude_over_dr, amplitude_lo, amplitude_hi, mean_R_over_dr, method."""
    rows = []
    for name, (recs, dr, v0) in fronts.items():
        st = reversal_stats(recs, hysteresis=FRONT_HYSTERESIS * dr, n_boot=n_boot, seed=seed)
        mean_R = float(np.mean([fr["R"].mean() for fr in recs]))
        rows.append(dict(system=name, records=st["records"], duration=st["duration"], reversals=st["reversals"],
                         rate=st["rate"], rate_lo=st["rate_lo"], rate_hi=st["rate_hi"],
                         rate_per_shell_time=st["rate"] * dr / v0, rate_per_shell_time_lo=st["rate_lo"] * dr / v0,
                         rate_per_shell_time_hi=st["rate_hi"] * dr / v0, amplitude_over_dr=st["amplitude"] / dr,
                         amplitude_lo=st["amplitude_lo"] / dr, amplitude_hi=st["amplitude_hi"] / dr,
                         mean_R_over_dr=mean_R / dr, method=st["method"]))
    return pd.DataFrame(rows)
