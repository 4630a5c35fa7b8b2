"""Evacuation runs analysed: evacuation times and flows per run, their seed summaries and the
faster-is-slower verdict, intermittency (lapses, bursts, tail), passages against a recorded
experiment (N(t), gaps, flows), the fit objective, and the accuracy-versus-cost tables of the
social-force model's step and cut-off controls. The evacuation section
(:mod:`comparison.studies.evacuation`) runs the crowd and hands these its events."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import pandas as pd
from scipy import stats as sstats

from comparison.columns import PARTICLE, RUN, TIME
from comparison.records.replay import measured_passages

#: the paper's door (m) of the evacuation room (Helbing et al. 2000)
ROOM_DOOR = 1.0


def control_defaults() -> dict:
    """The social-force model's defaults of the accuracy study's controls."""
    from discrete.social_force import DEFAULTS

    return {k: float(DEFAULTS[k][0]) for k in ("dt_safety", "dt_max", "cutoff")}


#: Model defaults of the controls in the accuracy study (the study says whether they hold).
CONTROL_DEFAULTS = control_defaults()


#: Columns of :func:`evacuation_table`.
EVAC_COLUMNS = ("v0", "member", "seed", "n", "n_exited", "evac_time_s", "censored", "flow_per_s",
                "mean_lapse_s", "wall_s")


def evacuation_table(results: Sequence[dict], keys: Sequence[dict], *, n: int, duration: float) -> pd.DataFrame:
    """One row per run: columns :data:`EVAC_COLUMNS`.

    ``evac_time_s`` is the time of the last exit when all ``n`` left (``censored`` False), else
    ``duration`` (a lower bound, ``censored`` True). ``flow_per_s`` = (N-1)/(t_last - t_first)
    over the exits (as in the experiments), ``mean_lapse_s`` the mean time between passages.
    """
    rows = []
    for res, key in zip(results, keys):
        t = np.sort(np.asarray(res["t"], float))
        done = t.size >= n
        flow = (t.size - 1) / (t[-1] - t[0]) if t.size >= 2 and t[-1] > t[0] else float("nan")
        rows.append({"v0": float(key["v0"]), "member": int(key["member"]), "seed": int(key["seed"]),
                     "n": int(n), "n_exited": int(t.size),
                     "evac_time_s": float(t[-1]) if done else float(duration), "censored": not done,
                     "flow_per_s": float(flow),
                     "mean_lapse_s": float(np.diff(t).mean()) if t.size >= 2 else float("nan"),
                     "wall_s": float(res["wall_s"])})
    return pd.DataFrame(rows, columns=list(EVAC_COLUMNS))


def seed_summary(table: pd.DataFrame, *, level: float = 0.95, value: str = "evac_time_s",
                 by: str = "v0") -> pd.DataFrame:
    """Mean over seeds with a Student-t interval: columns ``by``, ``members``, ``mean``, ``sd``,
    ``ci_lo``, ``ci_hi``, ``censored`` (runs that did not finish), ``flow_mean``, ``flow_sd``.

    With one member the interval is NaN (no spread to estimate).
    """
    rows = []
    for v, g in table.groupby(by, sort=True):
        x = g[value].to_numpy(float)
        m, k = float(x.mean()), x.size
        sd = float(x.std(ddof=1)) if k > 1 else float("nan")
        h = float(sstats.t.ppf(0.5 + level / 2, k - 1) * sd / math.sqrt(k)) if k > 1 else float("nan")
        f = g["flow_per_s"].to_numpy(float)
        rows.append({by: v, "members": k, "mean": m, "sd": sd, "ci_lo": m - h, "ci_hi": m + h,
                     "censored": int(g["censored"].sum()) if "censored" in g else 0,
                     "flow_mean": float(np.nanmean(f)),
                     "flow_sd": float(np.nanstd(f, ddof=1)) if k > 1 else float("nan")})
    return pd.DataFrame(rows)


@dataclass(frozen=True)
class MinimumVerdict:
    """Where the mean evacuation time T(v0) is smallest, and whether that is an interior minimum.

    v0_star : grid speed with the smallest mean T; t_star, t_star_ci : its mean and t-interval.
    interior : v0_star is neither end of the grid **and** T rises significantly towards both
        ends: when every speed has the same members (the same seeds, so the same crowds) the
        paired t-intervals of T(end) - T(v0_star) lie above 0, otherwise the interval at v0_star
        lies below the intervals at both ends.
    rises_at_high : the same test towards the largest v0 alone.
    boot_interior : fraction of bootstrap resamples (seeds resampled within each v0) whose
        argmin is interior; boot_v0_range : 2.5 % and 97.5 % quantiles of the resampled argmin.
    ratio_high : T(v_max) / T(v0_star).
    """

    v0_star: float
    t_star: float
    t_star_ci: tuple[float, float]
    interior: bool
    rises_at_high: bool
    boot_interior: float
    boot_v0_range: tuple[float, float]
    ratio_high: float
    text: str


def minimum_verdict(table: pd.DataFrame, *, level: float = 0.95, n_boot: int = 2000, seed=0) -> MinimumVerdict:
    """Verdict on the faster-is-slower minimum from :func:`evacuation_table` rows (>= 3 speeds)."""
    s = seed_summary(table, level=level)
    if len(s) < 3:
        raise ValueError(f"table: need at least 3 desired speeds for a minimum, got {len(s)}")
    v = s["v0"].to_numpy(float)
    m = s["mean"].to_numpy(float)
    lo, hi = s["ci_lo"].to_numpy(float), s["ci_hi"].to_numpy(float)
    j = int(np.argmin(m))
    have_ci = np.all(np.isfinite(lo))
    paired = _paired_rise(table, v, j, level)
    if paired is not None:  # same crowds at every speed: paired differences T(end) - T(v0*)
        (dl, dl_lo, dl_hi), (dh, dh_lo, dh_hi) = paired
        sep_low, sep_high = bool(j > 0 and dl_lo > 0), bool(j < v.size - 1 and dh_lo > 0)
    else:
        sep_low = bool(have_ci and j > 0 and hi[j] < lo[0])
        sep_high = bool(have_ci and j < v.size - 1 and hi[j] < lo[-1])
    interior = 0 < j < v.size - 1 and sep_low and sep_high
    rng = np.random.default_rng(seed)
    groups = [g["evac_time_s"].to_numpy(float) for _, g in table.groupby("v0", sort=True)]
    arg = np.empty(n_boot, dtype=np.int64)
    for b in range(n_boot):  # seeds resampled within each speed
        arg[b] = int(np.argmin([rng.choice(x, x.size).mean() for x in groups]))
    boot_int = float(np.mean((arg > 0) & (arg < v.size - 1)))
    qv = (float(v[int(np.quantile(arg, 0.025, method="lower"))]),
          float(v[int(np.quantile(arg, 0.975, method="higher"))]))
    ratio = float(m[-1] / m[j])
    rise = ""
    if paired is not None:
        rise = (f"; paired rises over the same crowds ({level:.0%} t-intervals): T({v[0]:g}) - T({v[j]:g}) = "
                f"{dl:.1f} s [{dl_lo:.1f}, {dl_hi:.1f}], T({v[-1]:g}) - T({v[j]:g}) = {dh:.1f} s [{dh_lo:.1f}, {dh_hi:.1f}]")
    if interior:
        text = (f"interior minimum: T = {m[j]:.1f} s [{lo[j]:.1f}, {hi[j]:.1f}] at v0 = {v[j]:g} m/s, "
                f"below T({v[0]:g}) = {m[0]:.1f} s [{lo[0]:.1f}, {hi[0]:.1f}] and T({v[-1]:g}) = "
                f"{m[-1]:.1f} s [{lo[-1]:.1f}, {hi[-1]:.1f}]{rise} "
                f"(bootstrap argmin in [{qv[0]:g}, {qv[1]:g}] m/s, interior in {boot_int:.0%})")
    else:
        why = ("the smallest mean is at an end of the grid" if j in (0, v.size - 1)
               else "a rise towards an end is within the seed scatter" if (have_ci or paired is not None)
               else "one seed per speed gives no interval")
        text = (f"no established interior minimum ({why}): smallest mean T = {m[j]:.1f} s at v0 = {v[j]:g} m/s; "
                f"T({v[0]:g}) = {m[0]:.1f} s, T({v[-1]:g}) = {m[-1]:.1f} s{rise} "
                f"(bootstrap argmin interior in {boot_int:.0%})")
    return MinimumVerdict(v0_star=float(v[j]), t_star=float(m[j]), t_star_ci=(float(lo[j]), float(hi[j])),
                          interior=bool(interior), rises_at_high=sep_high, boot_interior=boot_int,
                          boot_v0_range=qv, ratio_high=ratio, text=text)


def _paired_rise(table: pd.DataFrame, v: np.ndarray, j: int, level: float):
    """Paired t-intervals of T(v_first) - T(v_j) and T(v_last) - T(v_j) over the members, when
    every speed has the same members (same seeds, so the same crowd) and at least 2; else None."""
    piv = table.pivot_table(index="member", columns="v0", values="evac_time_s")
    if piv.isna().any().any() or len(piv) < 2 or not (piv.index.size == table.groupby("v0").size()).all():
        return None
    out = []
    for end in (v[0], v[-1]):
        d = (piv[end] - piv[v[j]]).to_numpy(float)
        k = d.size
        h = float(sstats.t.ppf(0.5 + level / 2, k - 1) * d.std(ddof=1) / math.sqrt(k))
        out.append((float(d.mean()), float(d.mean() - h), float(d.mean() + h)))
    return tuple(out)


def intermittency(events: pd.DataFrame, *, t_clog: float, n_bootstrap: int = 0, n_gof: int = 0,
                  n_resamples: int = 499, seed=0, min_tail: int = 10) -> dict:
    """Time lapses and bursts of the runs in ``events`` (columns ``run``, ``particle``, ``t``).

    Lapses are taken within each run and pooled; :func:`comparison.stats.arrests.arrest_tail` fits the
    power-law tail of the arrests (lapses >= ``t_clog``; t_min >= t_clog by KS); bursts are passages
    between lapses > ``t_clog`` per run
    (censored first/last bursts dropped, :func:`comparison.stats.avalanches.avalanches_by_run`) with
    the geometric fit :func:`comparison.stats.exponential_gof` (needs >= 2 bursts).

    Returns a dict: ``lapses`` (array), ``tail`` (ArrestTail or None if too few arrests),
    ``sizes`` (array of burst sizes), ``bursts`` (GeometricFit or None), ``row`` (scalars for the
    table: n_lapses, mean/median/max lapse, alpha and interval, verdict, n_bursts, mean size and
    interval, gof p).
    """
    from comparison.stats.avalanches import avalanches_by_run, time_lapses
    from comparison.stats import arrest_tail, exponential_gof

    ss = np.random.SeedSequence(int(seed)) if not isinstance(seed, np.random.SeedSequence) else seed
    s_tail, s_gof = ss.spawn(2)
    lapses = np.concatenate([time_lapses(g[TIME].to_numpy()) for _, g in events.groupby(RUN) if len(g) >= 2]
                            or [np.zeros(0)])
    row: dict = {"n_lapses": int(lapses.size), "lapse_mean_s": float(lapses.mean()) if lapses.size else float("nan"),
                 "lapse_median_s": float(np.median(lapses)) if lapses.size else float("nan"),
                 "lapse_max_s": float(lapses.max()) if lapses.size else float("nan")}
    tail = None
    n_arrests = int(np.count_nonzero(lapses >= t_clog))
    if n_arrests >= min_tail:
        tail = arrest_tail(lapses, t_clog=t_clog, min_tail=min_tail, n_bootstrap=n_bootstrap, n_gof=n_gof,
                           seed=s_tail, t_clog_values=())
        row.update(alpha=tail.alpha, alpha_lo=tail.ci[0], alpha_hi=tail.ci[1], t_min_s=tail.t_min, n_tail=tail.n_tail,
                   n_arrests=n_arrests, p_flowing=tail.p_flowing, tail_gof_p=tail.gof_p_value, verdict=tail.verdict)
    else:
        row.update(alpha=float("nan"), alpha_lo=float("nan"), alpha_hi=float("nan"), t_min_s=float("nan"),
                   n_tail=0, n_arrests=n_arrests, p_flowing=float("nan"), tail_gof_p=float("nan"),
                   verdict=f"too few arrests ({n_arrests} lapses >= t_clog)")
    av = avalanches_by_run(events, t_clog=t_clog)
    sizes = av["size"].to_numpy(np.int64) if len(av) else np.zeros(0, np.int64)
    fit = None
    row.update(t_clog_s=float(t_clog), n_bursts=int(sizes.size))
    if sizes.size >= 2:
        fit = exponential_gof(sizes, n_resamples=n_resamples, seed=s_gof)
        row.update(burst_mean=fit.mean, burst_lo=fit.ci[0], burst_hi=fit.ci[1], burst_gof_p=fit.p_value)
    else:
        row.update(burst_mean=float("nan"), burst_lo=float("nan"), burst_hi=float("nan"),
                   burst_gof_p=float("nan"))
    return {"lapses": lapses, "tail": tail, "sizes": sizes, "bursts": fit, "row": row}


def flow_of(times) -> float:
    """Flow J = (N-1)/(t_last - t_first) of passage times (the data README's definition)."""
    t = np.sort(np.asarray(times, float))
    return float((t.size - 1) / (t[-1] - t[0])) if t.size >= 2 and t[-1] > t[0] else float("nan")


#: A run counts as finished when at most this fraction of the people has not passed (a person
#: pushed through a wall, or one stuck at a wall, is not a clog of the bottleneck).
FINISHED_FRACTION = 0.97


def flow_censored(times, *, n: int, t_end: float, finished: float = FINISHED_FRACTION) -> float:
    """Flow that a clog cannot hide: (N_pass - 1)/(t_last - t_first) when the run finished (at
    least ``finished * n`` of the ``n`` people passed), else (N_pass - 1)/(t_end - t_first) (the
    run ended at ``t_end`` with people still waiting to pass).

    Equal to :func:`flow_of` for a run that finished; a run that clogged for good after a few
    passages gets the low flow it had over the whole run, not the flow of the few.
    """
    t = np.sort(np.asarray(times, float))
    if t.size < 2:
        return 0.0
    last = t[-1] if t.size >= math.ceil(finished * n - 1e-9) else max(float(t_end), t[-1])
    return float((t.size - 1) / (last - t[0])) if last > t[0] else float("nan")


def n_of_t(times, grid) -> np.ndarray:
    """Cumulative passages N(t) on ``grid`` (passages at t' <= t)."""
    return np.searchsorted(np.sort(np.asarray(times, float)), np.asarray(grid, float), side="right")


def gap_frames(times, fps: float) -> np.ndarray:
    """Time gaps between consecutive passages in whole frames (passage times lie on frames)."""
    f = np.rint(np.sort(np.asarray(times, float)) * fps).astype(np.int64)
    return np.diff(f)


def compare_with_experiment(sim_runs: Sequence[np.ndarray], exp_times, *, fps: float, width: float,
                            seed=0, n_resamples: int = 1999, level: float = 0.95) -> dict:
    """Simulated passages (one array per run) against the measured ones.

    Returns scalars: ``J_exp``, ``J_sim`` (mean over runs), ``J_sim_sd``, ``Js_exp``, ``Js_sim``
    (specific flows J / width, 1/(m s)), ``flow_rel_err`` = J_sim / J_exp - 1, ``J_half_exp``,
    ``J_half_sim`` (the flow over the first half of each record's passages: the bottleneck's
    capacity while the crowd in front of it is dense, before the supply runs out), ``n_exp``,
    ``n_sim`` (mean passages), the time-gap comparison of :func:`comparison.stats.two_sample`
    on gaps in frames (runs pooled, zero gaps kept: ``s_min=0``): ``gap_ratio`` = mean gap sim /
    exp with ``gap_ratio_lo/hi``, ``gap_mean_p`` (geometric LRT), ``gap_shape_p`` (Cramer-von
    Mises permutation p), and ``nt_max_dev`` = max over t of |N_sim(t) - N_exp(t)| (first run).
    """
    from comparison.stats import two_sample

    exp_t = np.sort(np.asarray(exp_times, float))
    flows = np.array([flow_of(t) for t in sim_runs])
    j_exp = flow_of(exp_t)
    gs = np.concatenate([gap_frames(t, fps) for t in sim_runs if len(t) >= 2] or [np.zeros(0, np.int64)])
    ge = gap_frames(exp_t, fps)
    row = {"n_exp": int(exp_t.size), "n_sim": float(np.mean([len(t) for t in sim_runs])),
           "J_exp": j_exp, "J_sim": float(np.nanmean(flows)),
           "J_sim_sd": float(np.nanstd(flows, ddof=1)) if flows.size > 1 else float("nan"),
           "Js_exp": j_exp / width, "Js_sim": float(np.nanmean(flows)) / width,
           "flow_rel_err": float(np.nanmean(flows)) / j_exp - 1.0,
           "J_half_exp": flow_of(exp_t[: exp_t.size // 2]),
           "J_half_sim": float(np.nanmean([flow_of(np.sort(np.asarray(t, float))[: len(t) // 2]) for t in sim_runs]))}
    if gs.size >= 2 and ge.size >= 2:
        ts = two_sample(gs, ge, s_min=0, seed=seed, n_resamples=n_resamples, confidence_level=level)
        row.update(gap_ratio=ts.ratio, gap_ratio_lo=ts.ratio_ci[0], gap_ratio_hi=ts.ratio_ci[1],
                   gap_mean_p=ts.p_value, gap_shape_p=ts.shape_p_value)
    else:
        row.update(gap_ratio=float("nan"), gap_ratio_lo=float("nan"), gap_ratio_hi=float("nan"),
                   gap_mean_p=float("nan"), gap_shape_p=float("nan"))
    if len(sim_runs) and len(sim_runs[0]):
        grid = np.union1d(exp_t, np.sort(np.asarray(sim_runs[0], float)))
        row["nt_max_dev"] = int(np.max(np.abs(n_of_t(sim_runs[0], grid) - n_of_t(exp_t, grid))))
    else:
        row["nt_max_dev"] = int(exp_t.size)
    return row


def fit_objective(flows_sim: dict[str, float], flows_exp: dict[str, float]) -> float:
    """Sum over experiments of the squared relative flow error ((J_sim - J_exp) / J_exp)^2."""
    return float(sum(((flows_sim[k] - flows_exp[k]) / flows_exp[k]) ** 2 for k in flows_exp))


def events_of(results: Sequence[dict], meta: Sequence[dict], *, where: Callable[[dict], bool]) -> pd.DataFrame:
    """Escape events (``run``, ``particle``, ``t``) of the selected runs, ``run`` = member."""
    parts = [pd.DataFrame({RUN: m["member"], PARTICLE: r["particle"], TIME: r["t"]})
             for r, m in zip(results, meta) if where(m)]
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame({RUN: [], PARTICLE: [], TIME: []})


#: Columns of :func:`accuracy_table`.
ACC_COLUMNS = ("control", "value", "default", "members", "failed", "evac_time_s", "flow_per_s", "evac_err",
               "evac_err_se", "flow_err", "flow_err_se", "wall_s", "wall_ratio", "steps", "dt_mean_s")


def accuracy_table(results: Sequence[dict], meta: Sequence[dict], *, n: int, duration: float) -> pd.DataFrame:
    """Accuracy versus cost: per (control, value) the mean evacuation time and flow, their paired
    relative differences (same seeds) from the most accurate setting of that control (smallest
    ``dt_safety``/``dt_max``, largest ``cutoff``) with standard errors over seeds, the mean wall
    time per run and its ratio to the model's default setting. Columns :data:`ACC_COLUMNS`."""
    rows = []
    df = pd.DataFrame([dict(m, T=(np.max(r["t"]) if len(r["t"]) >= n else np.nan), J=flow_of(r["t"]),
                            wall=r["wall_s"], failed=bool(r.get("failed", False)),
                            steps=r["diagnostics"].get("steps", np.nan), dt=r["diagnostics"].get("dt_mean_s", np.nan))
                       for r, m in zip(results, meta)])
    for ctrl, g in df.groupby("control", sort=False):
        ref_val = g["value"].max() if ctrl == "cutoff" else g["value"].min()
        ref = g[g["value"] == ref_val].set_index("member")
        wall_def = g[g["value"] == CONTROL_DEFAULTS.get(ctrl, np.nan)]["wall"].mean()
        for val, h in g.groupby("value", sort=True):
            h = h.set_index("member")
            eT = (h["T"] / ref["T"] - 1.0).dropna()
            eJ = (h["J"] / ref["J"] - 1.0).dropna()
            k = len(h)
            rows.append({"control": ctrl, "value": float(val), "default": bool(val == CONTROL_DEFAULTS.get(ctrl)),
                         "members": k, "failed": int(h["T"].isna().sum()),  # blew up or did not finish
                         "evac_time_s": float(h["T"].mean()), "flow_per_s": float(h["J"].mean()),
                         "evac_err": float(eT.mean()) if eT.size else float("nan"),
                         "evac_err_se": float(eT.std(ddof=1) / math.sqrt(eT.size)) if eT.size > 1 else float("nan"),
                         "flow_err": float(eJ.mean()) if eJ.size else float("nan"),
                         "flow_err_se": float(eJ.std(ddof=1) / math.sqrt(eJ.size)) if eJ.size > 1 else float("nan"),
                         "wall_s": float(h["wall"].mean()), "wall_ratio": float(h["wall"].mean() / wall_def),
                         "steps": float(h["steps"].mean()), "dt_mean_s": float(h["dt"].mean())})
    return pd.DataFrame(rows, columns=list(ACC_COLUMNS))


def experiment_comparison(results: Sequence[dict], meta: Sequence[dict], setups: dict, *, seed: int,
                          n_resamples: int) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """Per (parameter set, experiment): :func:`compare_with_experiment` plus the clog-aware flow.

    Returns ``(table, nt, gaps)``: table columns ``source``, ``experiment``, ``width_m``,
    ``J_censored`` (mean :func:`flow_censored`), ``flow_censored_err`` and the keys of
    :func:`compare_with_experiment`, ``wall_crossings`` (summed over runs), ``wall_s``; ``nt``
    (``experiment``, ``source``, ``member``, ``t``, ``N``) and ``gaps`` (``experiment``,
    ``source``, ``gap_s``) for :func:`figures.evacuation.draw_experiments`, the measured
    record under source ``measured``.
    """
    rows, nt, gaps = [], [], []
    for name, setup in setups.items():
        t = np.sort(setup.exp_times)
        nt.append(pd.DataFrame({"experiment": name, "source": "measured", "member": 0, "t": t,
                                "N": np.arange(1, t.size + 1)}))
        gaps.append(pd.DataFrame({"experiment": name, "source": "measured", "gap_s": np.diff(t)}))
    keys = list(dict.fromkeys((m["source"], m["experiment"]) for m in meta))
    for c, (src, name) in enumerate(keys):
        setup = setups[name]
        sel = [(r, m) for r, m in zip(results, meta) if m["source"] == src and m["experiment"] == name]
        runs = [measured_passages(r, setup) for r, _ in sel]
        row = {"source": src, "experiment": name, "width_m": setup.width_m}
        jc = np.array([flow_censored(x, n=setup.ids.size, t_end=setup.duration) for x in runs])
        row["J_censored"] = float(jc.mean())
        row.update(compare_with_experiment(runs, setup.exp_times, fps=setup.fps, width=setup.width_m,
                                           seed=np.random.SeedSequence(seed, spawn_key=(3, c)),
                                           n_resamples=n_resamples))
        row["flow_censored_err"] = row["J_censored"] / row["J_exp"] - 1.0
        row["wall_crossings"] = int(sum(r["diagnostics"].get("wall_crossings", 0) for r, _ in sel))
        row["wall_s"] = float(np.mean([r["wall_s"] for r, _ in sel]))
        rows.append(row)
        for (r, m), x in zip(sel, runs):
            x = np.sort(x)
            nt.append(pd.DataFrame({"experiment": name, "source": src, "member": m["member"], "t": x,
                                    "N": np.arange(1, x.size + 1)}))
            gaps.append(pd.DataFrame({"experiment": name, "source": src, "gap_s": np.diff(x)}))
    return pd.DataFrame(rows), pd.concat(nt, ignore_index=True), pd.concat(gaps, ignore_index=True)


#: Accuracy target of the cost study: a setting is good enough when the seed-mean evacuation time
#: and flow differ from the most accurate setting by at most this fraction.
ACC_TOL = 0.05


def recommend(acc: pd.DataFrame, *, tol: float = ACC_TOL) -> pd.DataFrame:
    """Per control: the cheapest setting within ``tol`` of the most accurate one (|evac_err| and
    |flow_err| <= tol, no failed run), whether the model's default is itself within ``tol``, and
    the resolution of the comparison (twice the largest standard error over seeds: differences
    below it are seed noise, and a ``tol`` below it cannot be certified)."""
    rows = []
    for ctrl, g in acc.groupby("control", sort=False):
        ok = g[(g["evac_err"].abs() <= tol) & (g["flow_err"].abs() <= tol) & (g["failed"] == 0)]
        best = ok.loc[ok["wall_s"].idxmin()] if len(ok) else None
        d = g[g["default"]]
        se = np.nanmax(np.r_[g["evac_err_se"].to_numpy(float), g["flow_err_se"].to_numpy(float), np.nan])
        rows.append({"control": ctrl, "default": CONTROL_DEFAULTS.get(ctrl),
                     "default_ok": bool(len(d) and d.index[0] in ok.index),
                     "resolution": float(2 * se) if np.isfinite(se) else float("nan"),
                     "cheapest_ok": float(best["value"]) if best is not None else float("nan"),
                     "cheapest_ok_wall_ratio": float(best["wall_ratio"]) if best is not None else float("nan")})
    return pd.DataFrame(rows)


def lone_stop_distance(v0: float, *, radius: float, door_width: float = ROOM_DOOR, A: float = 2000.0,
                       B: float = 0.08, mass: float = 80.0, tau: float = 0.5) -> float:
    """Where a lone person at rest on the door's axis cannot move on: the largest distance (m)
    before the door line at which the jambs' repulsion (the wall term of
    :func:`discrete.social_force.interaction_forces`) outweighs the driving force m v0 / tau, or
    NaN if it never does (the person walks through). Only the repulsion acts at rest
    (no friction, no overlap on the axis for a body narrower than the door)."""
    from discrete import social_force as sf

    h = door_width / 2
    walls = [((0.0, -50.0), (0.0, -h)), ((0.0, h), (0.0, 50.0))]  # the door wall, x = 0
    x = -np.linspace(0.0, 1.5, 301)[::-1]
    pos = np.column_stack([x, np.zeros_like(x)])
    F = np.array([sf.interaction_forces(p[None, :], np.zeros((1, 2)), [radius], walls=walls, A=A, B=B)[0, 0]
                  for p in pos])
    stuck = x[F + mass * v0 / tau < 0.0]
    return float(-stuck.min()) if stuck.size else float("nan")
