"""Granular hopper (pymunk): Beverloo flow rate, clogging statistics, accuracy versus cost.

Validation of the discrete hopper (:mod:`discrete.hopper`, units d = g = 1, time sqrt(d/g))
against published laws, never against itself:

- :func:`flow_rate_data` / :func:`beverloo_fit` -- flow rate W(D) over D = 3...10 d fitted by the
  2D Beverloo law W = C (D - k d)^a with the exponent a free (a = 3/2 expected: Beverloo et al.
  1961; Mankoc et al., Granular Matter 9, 407 (2007)). Errors from block means of each run's
  exit record (blocks of :data:`BLOCK` time units, longer than the flow's correlation time) and a
  bootstrap over those blocks.
- :func:`silo_size_data` -- W against silo width L and fill height H at one D (Mankoc et al.: W
  stops depending on L for L > 2.5 D and on H above ~1.2 L).
- :func:`clogging_data` / :func:`avalanche_table` / :func:`mean_size_fit` -- avalanche sizes
  (exits between clogs) at the clogging widths, the exponential law (`comparison.stats`), ln<s>
  against D^2 (Thomas & Durian, PRL 114, 178001 (2015): no sharp critical D), the tail of the
  time lapses between exits (Zuriguel et al., Sci. Rep. 4, 7324 (2014): alpha <= 2 = clogging), and
  the same with friction mu (:func:`clogging_width`: where <s> reaches :data:`S_STAR`).
- :func:`accuracy_data` -- W and <s> against time step, iterations and collision slop relative to
  a fine reference, with wall time.
- :func:`reproduce` -- the report section (figures, CSV tables, Markdown).

Runs are independent tasks on ``workers`` processes; run i of a group gets the integer seed
:func:`task_seed` ``(seed, group, i)`` from a spawned SeedSequence, so results do not depend on the
number of workers.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import pandas as pd
from scipy import optimize
from scipy import stats as sstats

from comparison.runs.tasks import map_tasks
from comparison.pipeline.progress import Progress, silent
from comparison.pipeline.report import ReportSection, markdown_table

__all__ = ["SCALES", "BLOCK", "S_STAR", "task_seed", "run_tasks", "validate_tasks", "n_for_fill", "block_rates",
           "block_se", "t_clog_table", "acceptable_settings", "BeverlooFit", "beverloo_fit",
           "MeanSizeFit", "mean_size_fit", "clogging_width", "flow_rate_data", "silo_size_data",
           "clogging_data", "avalanche_table", "lapse_table", "accuracy_data", "reproduce", "choose_case_t_clog",
           "t_clog_sensitivity", "with_sensitivity", "T_CLOG_CHOICE_COLUMNS"]

#: Block length (time units sqrt(d/g)) of the flow-rate block means.
BLOCK = 5.0
#: Mean avalanche size that defines the clogging width D* (with and without friction).
S_STAR = 10.0


# --------------------------------------------------------------------------------------------
# Running many hopper runs
# --------------------------------------------------------------------------------------------

def task_seed(seed: int, group: int, i: int) -> int:
    """Integer seed of run ``i`` of task group ``group`` (a spawned SeedSequence stream)."""
    return int(np.random.SeedSequence(int(seed), spawn_key=(int(group), int(i))).generate_state(1, np.uint64)[0] >> 1)


def _one_run(kwargs: dict) -> dict:
    """Worker: one :func:`discrete.hopper.run`, reduced to what the study needs (picklable)."""
    from discrete import hopper

    t0, c0 = time.perf_counter(), time.process_time()
    res = hopper.run(**kwargs)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    params = dict(getattr(res, "params", {}) or {})
    diag = getattr(res, "diagnostics", {}) or {}
    if not isinstance(diag, dict):
        diag = {k: getattr(diag, k) for k in dir(diag) if not k.startswith("_")}
    diag = {k: float(v) for k, v in diag.items() if isinstance(v, (int, float, np.integer, np.floating))
            and not isinstance(v, bool)}
    return dict(exit_times=np.asarray(res.exit_times, float), clogs=pd.DataFrame(res.clogs).copy(),
                params={k: v for k, v in params.items() if isinstance(v, (int, float, str, bool, type(None)))},
                diagnostics=diag, wall_s=wall, cpu_s=cpu)


def run_tasks(tasks: Sequence[dict], *, workers: int | None = None, progress: Progress | None = None,
              label: str = "hopper runs", runner: Callable[[dict], dict] | None = None) -> list[dict]:
    """Run ``tasks`` (keyword dicts for :func:`discrete.hopper.run`) on ``workers`` processes.

    Returns the reduced results in task order (``exit_times``, ``clogs``, ``params``,
    ``diagnostics``, ``wall_s``, ``cpu_s``: the run's CPU seconds, less sensitive to a shared machine's load). ``workers=1`` runs in this process; ``runner`` replaces the
    worker function (tests). Ctrl-C cancels the pending runs.
    """
    if runner is None:
        validate_tasks(tasks)
    # fork: cheap workers and no __main__ guard needed in scripts (the children run only pymunk/numpy)
    return map_tasks(runner or _one_run, tasks, workers=workers, progress=progress, label=label,
                     start_method="fork")


# --------------------------------------------------------------------------------------------
# Flow rate and the Beverloo law
# --------------------------------------------------------------------------------------------

def block_rates(exit_times, *, t_start: float, t_end: float, block: float = BLOCK) -> np.ndarray:
    """Flow rates (exits per time unit) in consecutive blocks of length ``block`` in [t_start, t_end)."""
    t = np.asarray(exit_times, float)
    nb = int(math.floor((t_end - t_start) / block + 1e-9))
    if nb < 1:
        raise ValueError(f"t_end - t_start = {t_end - t_start:g} is shorter than one block ({block:g})")
    edges = t_start + block * np.arange(nb + 1)
    return np.histogram(t, bins=edges)[0] / block


def block_se(b: np.ndarray) -> float:
    """Standard error of the mean of block rates: sd / sqrt(n_blocks), the sd floored at half an exit
    per block (the counts' resolution), so equal block counts or a single block give no zero error."""
    b = np.asarray(b, float)
    sd = float(b.std(ddof=1)) if b.size > 1 else 0.0
    return max(sd, 0.5 / BLOCK) / math.sqrt(b.size)


@dataclass(frozen=True)
class BeverlooFit:
    """2D Beverloo law W = C (D - k)^a (lengths in d, W in grains per sqrt(d/g)) fitted by weighted
    nonlinear least squares.

    C, k, a : estimates; se : their standard errors from the covariance (scaled by sqrt(chi2/dof)
    when that exceeds 1, i.e. when the law misfits beyond the statistical errors); ci : 95 %
    percentile bootstrap intervals (blocks resampled within each D, refit), ``None`` without
    bootstrap; chi2, dof, p_value : goodness of fit with the block-mean errors; rms : rms residual;
    a_fixed : the exponent held fixed (``None`` if free); n_boot : bootstrap refits that converged.
    """

    C: float
    k: float
    a: float
    se: dict
    ci: dict | None
    chi2: float
    dof: int
    p_value: float
    rms: float
    a_fixed: float | None
    n_boot: int

    def __call__(self, D) -> np.ndarray:
        return self.C * np.clip(np.asarray(D, float) - self.k, 0.0, None) ** self.a


def _fit_once(D, W, sig, a_fixed, p0):
    if a_fixed is None:
        f = lambda x, C, k, a: C * np.clip(x - k, 1e-9, None) ** a  # noqa: E731
        lo, hi = [0.0, -5.0, 0.3], [np.inf, float(D.min()) - 1e-3, 4.0]
        start = p0
    else:
        f = lambda x, C, k: C * np.clip(x - k, 1e-9, None) ** a_fixed  # noqa: E731
        lo, hi = [0.0, -5.0], [np.inf, float(D.min()) - 1e-3]
        start = p0[:2]
    popt, pcov = optimize.curve_fit(f, D, W, p0=start, sigma=sig, absolute_sigma=True, bounds=(lo, hi),
                                    maxfev=20000)
    return popt, pcov, f


def beverloo_fit(D, W, W_se, *, a_fixed: float | None = None, blocks: Sequence[np.ndarray] | None = None,
                 n_boot: int = 0, seed=None) -> BeverlooFit:
    """Fit W = C (D - k)^a to flow rates ``W`` (+- ``W_se``) at orifice widths ``D``.

    ``blocks`` (one array of block rates per D, as from :func:`block_rates`) enable a bootstrap of
    ``n_boot`` refits, each from block means resampled with replacement within every D.
    """
    D = np.asarray(D, float)
    W = np.asarray(W, float)
    sig = np.asarray(W_se, float)
    npar = 3 if a_fixed is None else 2
    if D.size != W.size or D.size != sig.size or D.size < npar + 1:
        raise ValueError(f"D, W, W_se: need equal lengths >= {npar + 1}, got {D.size}, {W.size}, {sig.size}")
    if np.any(~np.isfinite(sig)) or np.any(sig <= 0):
        raise ValueError("W_se: every standard error must be finite and > 0")
    # start: a = 3/2, linear fit of W^(2/3) against D
    slope, icpt = np.polyfit(D, np.clip(W, 1e-12, None) ** (2 / 3), 1)
    p0 = [max(slope, 1e-3) ** 1.5, float(np.clip(-icpt / slope, -4.0, D.min() - 0.1)), 1.5]
    popt, pcov, f = _fit_once(D, W, sig, a_fixed, p0)
    res = W - f(D, *popt)
    chi2 = float(np.sum((res / sig) ** 2))
    dof = D.size - npar
    scale = math.sqrt(max(chi2 / dof, 1.0))
    perr = np.sqrt(np.diag(pcov)) * scale
    names = ["C", "k", "a"][:npar]
    ci = None
    nb_ok = 0
    if blocks is not None and n_boot > 0:
        rng = np.random.default_rng(seed)
        boots = []
        for _ in range(n_boot):
            Wb = np.array([rng.choice(b, b.size).mean() for b in blocks])
            try:
                pb_, _, _ = _fit_once(D, Wb, sig, a_fixed, popt if npar == 3 else list(popt) + [a_fixed])
                boots.append(pb_)
            except (RuntimeError, ValueError):
                continue
        if boots:
            arr = np.array(boots)
            nb_ok = len(arr)
            ci = {nm: (float(np.quantile(arr[:, j], 0.025)), float(np.quantile(arr[:, j], 0.975)))
                  for j, nm in enumerate(names)}
    a = float(popt[2]) if npar == 3 else float(a_fixed)
    return BeverlooFit(C=float(popt[0]), k=float(popt[1]), a=a, se=dict(zip(names, map(float, perr))), ci=ci,
                       chi2=chi2, dof=dof, p_value=float(sstats.chi2.sf(chi2, dof)),
                       rms=float(np.sqrt(np.mean(res ** 2))), a_fixed=a_fixed, n_boot=nb_ok)


def _flow_summary(runs: pd.DataFrame, blocks: dict) -> pd.DataFrame:
    """Per group: W (mean of all block rates), W_se (sd of block means / sqrt(n_blocks), the sd floored
    at half an exit per block), runs, blocks."""
    rows = []
    for key, g in runs.groupby("group", sort=False):
        b = blocks[key]
        rows.append(dict(group=key, W=float(b.mean()), W_se=block_se(b),
                         replicate_sd=float(g.W.std(ddof=1)) if len(g) > 1 else math.nan,
                         runs=len(g), blocks=int(b.size), exits=int(g.exits.sum()),
                         wall_s=float(g.wall_s.sum())))
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------------
# Clogging: avalanches, ln<s> against D^2, time lapses
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class MeanSizeFit:
    """ln<s> = b + c D^2 (Thomas & Durian 2015, 2D) by weighted least squares.

    b, c : intercept and slope; se_b, se_c, cov_bc : their (co)variance from the errors of
    ln<s> (scaled by sqrt(chi2/dof) when that exceeds 1); ci_c : 95 % interval of c (t with dof
    degrees of freedom if scaled, else normal); chi2, dof, p_value : goodness of the straight line
    in D^2 (dof 0: no test); n_points.
    """

    b: float
    c: float
    se_b: float
    se_c: float
    cov_bc: float
    ci_c: tuple[float, float]
    chi2: float
    dof: int
    p_value: float
    n_points: int

    def __call__(self, D) -> np.ndarray:
        return np.exp(self.b + self.c * np.asarray(D, float) ** 2)


def mean_size_fit(D, mean_size, se_log) -> MeanSizeFit:
    """Weighted straight-line fit of ln<s> against D^2; ``se_log`` = standard error of ln<s>
    (for n avalanches of standard deviation sd: sd / (<s> sqrt(n)))."""
    D = np.asarray(D, float)
    y = np.log(np.asarray(mean_size, float))
    s = np.asarray(se_log, float)
    if D.size < 2 or D.size != y.size or D.size != s.size:
        raise ValueError(f"D, mean_size, se_log: need equal lengths >= 2, got {D.size}, {y.size}, {s.size}")
    if np.any(~np.isfinite(s)) or np.any(s <= 0) or np.any(~np.isfinite(y)):
        raise ValueError("mean_size must be > 0 and se_log finite and > 0")
    X = np.column_stack([np.ones_like(D), D ** 2])
    w = 1.0 / s ** 2
    A = X.T @ (X * w[:, None])
    cov = np.linalg.inv(A)
    beta = cov @ (X.T @ (w * y))
    res = y - X @ beta
    chi2 = float(np.sum(w * res ** 2))
    dof = D.size - 2
    scaled = dof > 0 and chi2 / dof > 1
    if scaled:
        cov = cov * chi2 / dof
    se_c = math.sqrt(cov[1, 1])
    q = sstats.t.ppf(0.975, dof) if scaled else sstats.norm.ppf(0.975)
    return MeanSizeFit(b=float(beta[0]), c=float(beta[1]), se_b=math.sqrt(cov[0, 0]), se_c=se_c,
                       cov_bc=float(cov[0, 1]), ci_c=(float(beta[1] - q * se_c), float(beta[1] + q * se_c)),
                       chi2=chi2, dof=dof, p_value=float(sstats.chi2.sf(chi2, dof)) if dof > 0 else math.nan,
                       n_points=int(D.size))


def clogging_width(fit: MeanSizeFit, s_star: float = S_STAR, *, n_draws: int = 4000, seed=0):
    """Width D* where the fitted <s>(D) reaches ``s_star``: sqrt((ln s* - b)/c).

    Returns ``(D*, (lo, hi))`` with a 95 % interval from normal draws of (b, c) with the fit's
    covariance; NaN when c <= 0 (no growth of <s> with D)."""
    if not fit.c > 0:
        return math.nan, (math.nan, math.nan)
    d0 = math.sqrt(max((math.log(s_star) - fit.b) / fit.c, 0.0))
    rng = np.random.default_rng(seed)
    draws = rng.multivariate_normal([fit.b, fit.c], [[fit.se_b ** 2, fit.cov_bc], [fit.cov_bc, fit.se_c ** 2]],
                                    n_draws)
    ok = draws[:, 1] > 0
    v = (math.log(s_star) - draws[ok, 0]) / draws[ok, 1]
    dd = np.sqrt(np.clip(v, 0.0, None))
    return d0, (float(np.quantile(dd, 0.025)), float(np.quantile(dd, 0.975)))


def _run_avalanches(exit_times: np.ndarray, *, t_clog: float, t_start: float, t_end: float) -> np.ndarray:
    """Uncensored avalanche sizes of one run (exits between two lapses > t_clog)."""
    from comparison.stats.avalanches import avalanche_sizes

    if exit_times.size < 2:
        return np.zeros(0, np.int64)
    av = avalanche_sizes(event_times=exit_times, t_clog=t_clog, t_start=t_start, t_end=t_end)
    return av["size"].to_numpy(np.int64)


def avalanche_table(sizes: pd.DataFrame) -> pd.DataFrame:
    """Per (friction, D): avalanches, <s> with its standard error and se of ln<s>.

    ``sizes`` has columns ``friction``, ``D``, ``run``, ``size``. Output columns: ``friction``,
    ``D``, ``n_avalanches``, ``mean_size``, ``sd_size``, ``se_mean``, ``se_log``, ``max_size``.
    """
    rows = []
    for (mu, D), g in sizes.groupby(["friction", "D"], sort=True):
        s = g["size"].to_numpy(float)
        n = s.size
        m = float(s.mean()) if n else math.nan
        sd = float(s.std(ddof=1)) if n > 1 else math.nan
        rows.append(dict(friction=mu, D=D, n_avalanches=n, mean_size=m, sd_size=sd,
                         se_mean=sd / math.sqrt(n) if n > 1 else math.nan,
                         se_log=sd / (m * math.sqrt(n)) if n > 1 and m > 0 else math.nan,
                         max_size=int(s.max()) if n else 0))
    return pd.DataFrame(rows)


def lapse_table(lapses: dict, *, t_clog: dict | None = None, min_tail: int = 20, n_bootstrap: int = 0,
                seed=None) -> pd.DataFrame:
    """Power-law tail of the arrests among the exit time lapses per case
    (``comparison.stats.arrests.arrest_tail``: lapses >= t_clog only, t_min >= t_clog by KS).

    ``lapses``: name -> 1-D array; ``t_clog``: name -> clog threshold (a case not in it takes
    ``choose_t_clog`` of its own lapses). Columns: ``case``, ``n`` (positive lapses), ``t_clog``,
    ``n_arrests``, ``t_min``, ``n_tail``, ``alpha``, ``ci_lo``, ``ci_hi`` (bootstrap if
    ``n_bootstrap``, else exact), ``p_flowing``, ``verdict``, ``mean_lapse``, ``max_lapse``.
    """
    from comparison.stats.arrests import arrest_tail
    from comparison.stats.avalanches import choose_t_clog

    rows = []
    for j, (name, x) in enumerate(lapses.items()):
        x = np.asarray(x, float)
        tc = (t_clog or {}).get(name)
        base = dict(case=name, n=int((x > 0).sum()), mean_lapse=float(x.mean()) if x.size else math.nan,
                    max_lapse=float(x.max()) if x.size else math.nan)
        try:
            tc = float(tc) if tc is not None and math.isfinite(tc) else choose_t_clog(x).t_clog
            te = arrest_tail(x, t_clog=tc, min_tail=min_tail, n_bootstrap=n_bootstrap, compare=False,
                             t_clog_values=(), seed=np.random.SeedSequence(0 if seed is None else seed, spawn_key=(j,)))
            rows.append(dict(base, t_clog=tc, n_arrests=te.n_arrests, t_min=te.t_min, n_tail=te.n_tail,
                             alpha=te.alpha, ci_lo=te.ci[0], ci_hi=te.ci[1], p_flowing=te.p_flowing,
                             verdict=te.verdict))
        except ValueError as e:
            rows.append(dict(base, t_clog=tc if tc is not None else math.nan,
                             n_arrests=int((x >= tc).sum()) if tc is not None else 0, t_min=math.nan, n_tail=0,
                             alpha=math.nan, ci_lo=math.nan, ci_hi=math.nan, p_flowing=math.nan,
                             verdict=f"no fit ({e})"))
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------------
# Data: one function per part of the study
# --------------------------------------------------------------------------------------------

#: Bulk number density of the settled pile (d^-2, notes/granular.md: packing fraction ~0.84); a
#: nominal fill height H of a silo of width L means N = round(N_BULK L H) disks.
N_BULK = 1.07
#: Keys every study run sets: the study needs no shell tables.
STUDY_KEYS = dict(record_shells=False)


def n_for_fill(width: float, fill_height: float) -> int:
    """Disks that fill a flat silo of ``width`` to the nominal height ``fill_height`` (N_BULK L H)."""
    return int(round(N_BULK * float(width) * float(fill_height)))


def _tasks(seed: int, group: int, cases: Sequence[dict], replicates: int, duration: float,
           transient: float | None = None) -> list[dict]:
    """Run keyword dicts for :func:`discrete.hopper.run`: every case ``replicates`` times (ordered case by
    case), seeds spawned per (group, case, replicate). A case may give ``fill_height`` instead of
    ``n_particles`` (see :func:`n_for_fill`)."""
    out = []
    for c, case in enumerate(cases):
        case = dict(STUDY_KEYS, **case)
        if "fill_height" in case:
            case["n_particles"] = n_for_fill(case.get("width", 40.0), case.pop("fill_height"))
        if transient is not None:
            case.setdefault("transient", float(transient))
        for r in range(replicates):
            out.append(dict(case, duration=float(duration), seed=task_seed(seed, group, c * 10_000 + r)))
    return out


def validate_tasks(tasks: Sequence[dict]) -> None:
    """Check every run's arguments with the model's own validation before any run starts
    (:class:`discrete.hopper.HopperError` names the key and the allowed range)."""
    from discrete import hopper

    for kw in tasks:
        kw = dict(kw)
        hopper.validate_params(kw.pop("orifice_width"), kw.pop("duration"), kw.pop("seed"),
                               kw.pop("effects", None), kw)


def _flow_runs(tasks: list[dict], results: list[dict], *, transient: float, group_of) -> tuple[pd.DataFrame, dict]:
    """One row per run (``group``, ``W`` of the run, ``exits``, ``wall_s``, diagnostics) and the pooled
    block rates per group."""
    rows, blocks = [], {}
    for kw, res in zip(tasks, results):
        g = group_of(kw)
        t = res["exit_times"]
        b = block_rates(t, t_start=transient, t_end=kw["duration"])
        blocks.setdefault(g, []).append(b)
        res["lapses"] = np.diff(np.sort(t[t >= transient]))
        rows.append(dict(group=g, seed=kw["seed"], W=float(b.mean()), exits=int(b.sum() * BLOCK),
                         clogs=int(len(res["clogs"])), wall_s=res["wall_s"],
                         **{f"diag_{k}": v for k, v in res["diagnostics"].items()}))
    return pd.DataFrame(rows), {g: np.concatenate(v) for g, v in blocks.items()}


def flow_rate_data(*, seed: int, D_list, replicates: int, duration: float, transient: float,
                   keys: dict | None = None, workers: int | None = None, progress: Progress | None = None,
                   group: int = 1):
    """W(D): ``replicates`` runs per D of ``duration`` time units, the first ``transient`` discarded.

    Returns ``(runs, summary, blocks, lapses)``: ``runs`` one row per run (``D``, ``seed``, ``W``, ``exits``,
    ``clogs``, ``wall_s``, ``diag_*``); ``summary`` one row per D (``D``, ``W``, ``W_se`` from the block
    means, ``replicate_sd``, ``runs``, ``blocks``, ``exits``, ``wall_s``); ``blocks`` D -> block rates;
    ``lapses`` D -> pooled time lapses between consecutive exits after the transient.
    """
    cases = [dict(keys or {}, orifice_width=float(D)) for D in D_list]
    tasks = _tasks(seed, group, cases, replicates, duration, transient)
    res = run_tasks(tasks, workers=workers, progress=progress, label="W(D)")
    runs, blocks = _flow_runs(tasks, res, transient=transient, group_of=lambda kw: kw["orifice_width"])
    summ = _flow_summary(runs, blocks).rename(columns={"group": "D"})
    lapses: dict = {}
    for kw, r in zip(tasks, res):
        lapses.setdefault(kw["orifice_width"], []).append(r["lapses"])
    return runs.rename(columns={"group": "D"}), summ, blocks, {D: np.concatenate(v) for D, v in lapses.items()}


def silo_size_data(*, seed: int, D: float, widths, heights, base_width: float, base_height: float,
                   replicates: int, duration: float, transient: float, keys: dict | None = None,
                   workers: int | None = None, progress: Progress | None = None, group: int = 2) -> pd.DataFrame:
    """W at one D against silo width (nominal fill height ``base_height``) and fill height (width
    ``base_width``); N from :func:`n_for_fill`.

    Columns: ``vary`` ('width'/'height'), ``width``, ``fill_height``, ``n_particles``, ``L_over_D``,
    ``H_over_L``, ``W``, ``W_se``, ``runs``, ``exits``, ``wall_s``.
    """
    geo = [("width", float(L), float(base_height)) for L in widths] + \
          [("height", float(base_width), float(H)) for H in heights]
    cases = [dict(keys or {}, orifice_width=float(D), width=L, fill_height=H) for _, L, H in geo]
    tasks = _tasks(seed, group, cases, replicates, duration, transient)
    res = run_tasks(tasks, workers=workers, progress=progress, label="silo size")
    for i, kw in enumerate(tasks):
        kw["_case"] = i // replicates
    runs, blocks = _flow_runs(tasks, res, transient=transient, group_of=lambda kw: kw["_case"])
    summ = _flow_summary(runs, blocks)
    summ.insert(0, "vary", [geo[g][0] for g in summ.group])
    summ.insert(1, "width", [geo[g][1] for g in summ.group])
    summ.insert(2, "fill_height", [geo[g][2] for g in summ.group])
    summ.insert(3, "n_particles", [n_for_fill(geo[g][1], geo[g][2]) for g in summ.group])
    summ.insert(4, "L_over_D", summ.width / D)
    summ.insert(5, "H_over_L", summ.fill_height / summ.width)
    return summ.drop(columns=["group", "replicate_sd", "blocks"])


def choose_case_t_clog(runs: Sequence[tuple]):
    """Data-chosen clog threshold of one case: :func:`comparison.stats.avalanches.choose_t_clog` on the
    pooled lapses of its runs (``runs``: (exit times after the transient, protocol t_clog, t_end)),
    capped at the protocol's own stop detector (lapses above it are lengthened by the kicks). Returns
    a :class:`~comparison.stats.avalanches.TClogChoice`, or None when fewer than 10 positive lapses
    exist (then the protocol's t_clog is used)."""
    from comparison.stats.avalanches import choose_t_clog

    lap = np.concatenate([np.diff(t) for t, _, _ in runs]) if runs else np.zeros(0)
    if np.count_nonzero(lap > 0) < 10:
        return None
    return choose_t_clog(lap, t_max=float(runs[0][1]))


#: Columns of the t_clog choice table of :func:`clogging_data`.
T_CLOG_CHOICE_COLUMNS = ("friction", "D", "t_clog", "method", "clear_gap", "gap_lo", "gap_hi", "valley_ratio",
                         "quantile", "n_lapses", "n_above", "protocol_t_clog", "capped")


def _choice_row(key, ch, protocol: float) -> dict:
    mu, D = key
    if ch is None:
        return dict(friction=mu, D=D, t_clog=protocol, method="protocol (too few lapses)", clear_gap=False,
                    gap_lo=math.nan, gap_hi=math.nan, valley_ratio=math.nan, quantile=math.nan, n_lapses=0,
                    n_above=0, protocol_t_clog=protocol, capped=False)
    return dict(friction=mu, D=D, t_clog=ch.t_clog, method=ch.method, clear_gap=ch.clear_gap, gap_lo=ch.gap[0],
                gap_hi=ch.gap[1], valley_ratio=ch.valley_ratio, quantile=ch.quantile, n_lapses=ch.n_lapses,
                n_above=ch.n_above, protocol_t_clog=protocol, capped=ch.capped)


def clogging_data(*, seed: int, cases: Sequence[dict], replicates: int, duration: float, transient: float,
                  keys: dict | None = None, workers: int | None = None, progress: Progress | None = None,
                  group: int = 3):
    """Avalanches and time lapses for each case (dict with ``orifice_width`` and optionally ``friction``).

    Avalanches are split at the **data-chosen** t_clog of each case (:func:`choose_case_t_clog`: the
    gap in the pooled lapse distribution, capped at the protocol's t_clog), not at the protocol's stop
    detector. Returns ``(sizes, lapses, runs, times, choices)``: ``sizes`` (``friction``, ``D``,
    ``run``, ``size``: uncensored avalanches), ``lapses`` dict (friction, D) -> pooled lapses between
    consecutive exits after the transient, ``runs`` one row per run (``friction``, ``D``, ``seed``,
    ``exits``, ``avalanches``, ``clogs``, ``t_clog`` (the protocol's), ``stopped_time``,
    ``mean_attempts``, ``wall_s``), ``times`` (friction, D) -> list of (exit times after the
    transient, protocol t_clog, t_end) per run, ``choices`` one row per case
    (:data:`T_CLOG_CHOICE_COLUMNS`).
    """
    full = [dict(keys or {}, **c) for c in cases]
    tasks = _tasks(seed, group, full, replicates, duration, transient)
    res = run_tasks(tasks, workers=workers, progress=progress, label="clogging")
    meta, lapses, times = [], {}, {}
    for j, (kw, r) in enumerate(zip(tasks, res)):
        mu = float(kw.get("friction", 0.0)) if "friction" in (kw.get("effects") or ()) else 0.0
        D = float(kw["orifice_width"])
        t = np.sort(r["exit_times"])
        t = t[t >= transient]
        t_clog = float(r["params"].get("t_clog", kw.get("t_clog", math.nan)))
        lapses.setdefault((mu, D), []).append(np.diff(t))
        times.setdefault((mu, D), []).append((t, t_clog, kw["duration"]))
        meta.append((j, kw, r, mu, D, t, t_clog))
    choice = {k: choose_case_t_clog(v) for k, v in times.items()}
    chosen = {k: (c.t_clog if c is not None else times[k][0][1]) for k, c in choice.items()}
    rows, sizes = [], []
    for j, kw, r, mu, D, t, t_clog in meta:
        s = _run_avalanches(t, t_clog=chosen[(mu, D)], t_start=transient, t_end=kw["duration"])
        sizes.append(pd.DataFrame({"friction": mu, "D": D, "run": j, "size": s}))
        cl = r["clogs"]
        rows.append(dict(friction=mu, D=D, seed=kw["seed"], exits=int(t.size), avalanches=int(s.size),
                         clogs=int(len(cl)), t_clog=t_clog,
                         stopped_time=float(cl["duration"].sum()) if len(cl) and "duration" in cl else 0.0,
                         mean_attempts=float(cl["attempts"].mean()) if len(cl) and "attempts" in cl else math.nan,
                         wall_s=r["wall_s"]))
    choices = pd.DataFrame([_choice_row(k, choice[k], times[k][0][1]) for k in times],
                           columns=list(T_CLOG_CHOICE_COLUMNS))
    return (pd.concat(sizes, ignore_index=True), {k: np.concatenate(v) for k, v in lapses.items()},
            pd.DataFrame(rows), times, choices)


#: Factors of the data-chosen t_clog in the sensitivity columns beside every avalanche result.
T_CLOG_FACTORS = (0.5, 2.0)


def t_clog_sensitivity(times: dict, choices: pd.DataFrame, *, t_start: float,
                       factors: Sequence[float] = T_CLOG_FACTORS) -> pd.DataFrame:
    """Mean avalanche size of every case at the chosen t_clog, at ``factors`` x it, and at the
    protocol's t_clog. Columns: ``friction``, ``D``, ``rule`` ('chosen', 'x0.5', 'x2', 'protocol'),
    ``t_clog``, ``n_avalanches``, ``mean_size``."""
    rows = []
    for c in choices.itertuples():
        runs = times[(c.friction, c.D)]
        rules = [("chosen", c.t_clog)] + [(f"x{f:g}", c.t_clog * f) for f in factors] + \
                [("protocol", c.protocol_t_clog)]
        for rule, tc in rules:
            sz = np.concatenate([_run_avalanches(t, t_clog=float(tc), t_start=t_start, t_end=t_end)
                                 for t, _, t_end in runs])
            rows.append(dict(friction=c.friction, D=c.D, rule=rule, t_clog=float(tc), n_avalanches=int(sz.size),
                             mean_size=float(sz.mean()) if sz.size else math.nan))
    return pd.DataFrame(rows, columns=["friction", "D", "rule", "t_clog", "n_avalanches", "mean_size"])


def with_sensitivity(avt: pd.DataFrame, sens: pd.DataFrame) -> pd.DataFrame:
    """The avalanche table with its t_clog sensitivity beside it: ``t_clog`` (chosen) and
    ``mean_size_<rule>`` for every other rule of :func:`t_clog_sensitivity`."""
    wide = sens.pivot_table(index=["friction", "D"], columns="rule", values="mean_size", aggfunc="first")
    tc = sens[sens.rule == "chosen"].set_index(["friction", "D"]).t_clog.rename("t_clog")
    wide = wide.drop(columns=["chosen"], errors="ignore")
    wide.columns = [f"mean_size_{c}" for c in wide.columns]
    out = avt.set_index(["friction", "D"]).join(tc).join(wide).reset_index()
    return out


def t_clog_table(runs: Sequence[tuple], t_clog_values, *, t_start: float) -> pd.DataFrame:
    """Avalanche statistics of the same runs split at other clog thresholds (the choice of t_clog
    changes them; Laurson et al. 2009). ``runs``: (exit_times, model t_clog, t_end) per run.

    Columns: ``t_clog``, ``n_avalanches`` (uncensored), ``mean_size``, ``model_t_clog``.
    """
    rows = []
    for tc in t_clog_values:
        s = np.concatenate([_run_avalanches(t, t_clog=float(tc), t_start=t_start, t_end=t_end)
                            for t, _, t_end in runs]) if runs else np.zeros(0)
        rows.append(dict(t_clog=float(tc), n_avalanches=int(s.size), mean_size=float(s.mean()) if s.size else math.nan,
                         model_t_clog=float(runs[0][1]) if runs else math.nan))
    return pd.DataFrame(rows)


#: Solver knobs of the accuracy study and the scene keys they set.
KNOBS = ("dt", "iterations", "collision_slop")


def accuracy_data(*, seed: int, reference: dict, default: dict, variations: dict, D_flow: float,
                  D_clog: float, replicates_flow: int, replicates_clog: int, duration_flow: float,
                  duration_clog: float, transient: float, keys: dict | None = None, clog_keys: dict | None = None,
                  workers: int | None = None, progress: Progress | None = None, group: int = 4) -> pd.DataFrame:
    """W at ``D_flow`` and <s> at ``D_clog`` for the reference, the default and one-knob variations.

    ``reference``/``default``: solver settings (keys of :data:`KNOBS`); ``variations``: knob -> values
    (each run with the other knobs at the default). Columns: ``setting`` ('reference', 'default',
    'dt=...'), ``dt``, ``iterations``, ``collision_slop``, ``W``, ``W_se``, ``W_rel_err``,
    ``W_rel_err_se``, ``mean_size``, ``se_mean``, ``n_avalanches`` (split at one t_clog chosen from the
    reference's lapses, ``t_clog``; ``mean_size_protocol`` at the protocol's), ``s_rel_err``, ``s_rel_err_se``,
    ``wall_per_time``, ``cpu_per_time`` (wall and CPU seconds per simulated time unit, flow runs),
    ``cost_ratio`` (CPU time per time unit relative to the default),
    plus diagnostics averaged over the flow runs (``diag_*``).
    """
    settings = [("reference", dict(reference)), ("default", dict(default))]
    for knob, vals in variations.items():
        for v in vals:
            s = dict(default, **{knob: v})
            if s != default and s != reference:
                settings.append((f"{knob}={v:g}", s))
    from discrete.hopper import HopperError

    fcases = [dict(keys or {}, orifice_width=float(D_flow), effects=ACC_FLOW_EFFECTS, **s) for _, s in settings]
    ccases = [dict(clog_keys or keys or {}, orifice_width=float(D_clog), effects=FLOW_EFFECTS, **s)
              for _, s in settings]
    ft = _tasks(seed, group, fcases, replicates_flow, duration_flow, transient)
    ct, refused = [], {}
    if replicates_clog > 0:
        ct = _tasks(seed, group + 100, ccases, replicates_clog, duration_clog, transient)
        for c in range(len(settings)):  # a setting the model refuses here (dt vs kick speed) is skipped
            try:
                validate_tasks(ct[c * replicates_clog:c * replicates_clog + 1])
            except HopperError as e:
                refused[c] = str(e).split(";")[0]
    keep = [kw for i, kw in enumerate(ct) if i // replicates_clog not in refused]
    progress = progress or silent()
    res = run_tasks(ft + keep, workers=workers, progress=progress, label="accuracy")
    fres, kres = res[:len(ft)], iter(res[len(ft):])
    cres = [None if i // replicates_clog in refused else next(kres) for i in range(len(ct))]
    rows = []
    tc_common = math.nan
    if ct and 0 not in refused:
        # one data-chosen t_clog for every setting (from the reference's lapses), so <s> differs only by the solver
        ref_runs = []
        for kw, r in zip(ct[:replicates_clog], cres[:replicates_clog]):
            t = np.sort(r["exit_times"])
            ref_runs.append((t[t >= transient], float(r["params"].get("t_clog", kw.get("t_clog", math.nan))),
                             kw["duration"]))
        ch = choose_case_t_clog(ref_runs)
        tc_common = ch.t_clog if ch is not None else ref_runs[0][1]
    for c, (name, s) in enumerate(settings):
        sl = slice(c * replicates_flow, (c + 1) * replicates_flow)  # tasks are ordered case by case
        fr = list(zip(ft[sl], fres[sl]))
        b = np.concatenate([block_rates(r["exit_times"], t_start=transient, t_end=kw["duration"]) for kw, r in fr])
        row = dict(setting=name, **{k: s[k] for k in KNOBS}, W=float(b.mean()),
                   W_se=block_se(b),
                   wall_per_time=float(np.mean([r["wall_s"] / kw["duration"] for kw, r in fr])),
                   cpu_per_time=float(np.mean([r.get("cpu_s", r["wall_s"]) / kw["duration"] for kw, r in fr])))
        diags = pd.DataFrame([r["diagnostics"] for _, r in fr])
        for k in diags.columns:
            row[f"diag_{k}"] = float(diags[k].max() if "max" in k else diags[k].mean())
        if ct and c in refused:
            row.update(n_avalanches=0, mean_size=math.nan, se_mean=math.nan, clog_note=f"refused: {refused[c]}")
        elif ct:
            cr = list(zip(ct[c * replicates_clog:(c + 1) * replicates_clog], cres[c * replicates_clog:(c + 1) * replicates_clog]))
            ss, sp = [], []
            for kw, r in cr:
                t = np.sort(r["exit_times"])
                t = t[t >= transient]
                tc = float(r["params"].get("t_clog", kw.get("t_clog", math.nan)))
                use = tc_common if math.isfinite(tc_common) else tc
                ss.append(_run_avalanches(t, t_clog=use, t_start=transient, t_end=kw["duration"]))
                sp.append(_run_avalanches(t, t_clog=tc, t_start=transient, t_end=kw["duration"]))
            ss = np.concatenate(ss) if ss else np.zeros(0)
            sp = np.concatenate(sp) if sp else np.zeros(0)
            row.update(n_avalanches=int(ss.size), mean_size=float(ss.mean()) if ss.size else math.nan,
                       se_mean=float(ss.std(ddof=1) / math.sqrt(ss.size)) if ss.size > 1 else math.nan,
                       t_clog=use, mean_size_protocol=float(sp.mean()) if sp.size else math.nan)
        rows.append(row)
    df = pd.DataFrame(rows)
    ref = df.iloc[0]
    df["W_rel_err"] = df.W / ref.W - 1.0
    df["W_rel_err_se"] = np.sqrt((df.W_se / ref.W) ** 2 + (df.W * ref.W_se / ref.W ** 2) ** 2)
    df.loc[0, "W_rel_err_se"] = float(ref.W_se / ref.W)
    if ct:
        df["s_rel_err"] = df.mean_size / ref.mean_size - 1.0
        df["s_rel_err_se"] = np.sqrt((df.se_mean / ref.mean_size) ** 2
                                     + (df.mean_size * ref.se_mean / ref.mean_size ** 2) ** 2)
    dflt = df.loc[df.setting == "default", "cpu_per_time"].iloc[0]
    df["cost_ratio"] = df.cpu_per_time / dflt
    return df


# --------------------------------------------------------------------------------------------
# Scales and the report section
# --------------------------------------------------------------------------------------------

#: Solver settings: the model's starting defaults and the fine reference of the accuracy study.
DEFAULT_SOLVER = dict(dt=0.01, iterations=10, collision_slop=0.01)
REFERENCE_SOLVER = dict(dt=0.0025, iterations=40, collision_slop=0.0025)
#: The quick scale's cheaper reference (about 6x the default's cost instead of 15x).
QUICK_REFERENCE_SOLVER = dict(dt=0.0025, iterations=20, collision_slop=0.0025)

#: Effects of the runs: the model's defaults (polydisperse, restitution 0.5, re-injection,
#: unclogging), + friction for the friction cases; the accuracy study's flow runs (D = 5, no clogs)
#: leave unclogging off, whose escalating kicks would forbid dt = 0.02 (tunnelling bound).
FLOW_EFFECTS = ("polydispersity", "restitution", "reinjection", "unclogging")
FRICTION_EFFECTS = FLOW_EFFECTS + ("friction",)
ACC_FLOW_EFFECTS = ("polydispersity", "restitution", "reinjection")

SCALES: dict[str, dict[str, Any]] = {
    "quick": dict(
        D_list=[3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0], replicates=2, duration=40.0, transient=10.0,
        flow_keys=dict(width=25.0, fill_height=30.0),
        silo_D=5.0, widths=[10.0, 15.0, 25.0], heights=[10.0, 20.0, 30.0], silo_base_width=25.0,
        silo_base_height=30.0, silo_replicates=1, silo_duration=35.0, n_boot=200,
        clog_keys=dict(width=10.0, fill_height=12.0, t_clog=2.0),
        clog_D=[1.5, 1.75, 2.0, 2.25], clog_main_D=1.75, clog_replicates=2, clog_duration=400.0,
        friction=0.5, friction_D=[2.0, 2.5, 3.0], friction_duration=300.0, friction_replicates=2,
        flow_lapse_D=3.0, t_clog_scan=[0.5, 1.0, 2.0, 3.0, 5.0],
        n_resamples=199,
        acc_keys=dict(width=15.0, fill_height=16.0), acc_reference=QUICK_REFERENCE_SOLVER,
        acc_variations=dict(dt=[0.02, 0.005], iterations=[5, 20], collision_slop=[0.05, 0.0025]),
        acc_D_flow=5.0, acc_D_clog=1.75, acc_replicates_flow=2, acc_replicates_clog=0,
        acc_duration_flow=40.0, acc_duration_clog=200.0,
    ),
    "full": dict(
        D_list=[3.0, 3.5, 4.0, 4.5, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0], replicates=6, duration=210.0, transient=10.0,
        flow_keys=dict(width=25.0, fill_height=30.0),
        silo_D=5.0, widths=[8.0, 10.0, 12.5, 15.0, 20.0, 25.0, 40.0], heights=[5.0, 10.0, 20.0, 30.0, 50.0],
        silo_base_width=25.0, silo_base_height=30.0, silo_replicates=3, silo_duration=110.0, n_boot=999,
        clog_keys=dict(width=10.0, fill_height=12.0, t_clog=2.0),
        clog_D=[1.5, 1.75, 2.0, 2.25, 2.5], clog_main_D=1.75, clog_replicates=8, clog_duration=2000.0,
        friction=0.5, friction_D=[2.0, 2.5, 3.0, 3.5, 4.0], friction_duration=2000.0, friction_replicates=4,
        flow_lapse_D=3.0, t_clog_scan=[0.5, 1.0, 2.0, 3.0, 5.0],
        n_resamples=999,
        acc_keys=dict(width=15.0, fill_height=16.0), acc_reference=REFERENCE_SOLVER,
        acc_variations=dict(dt=[0.02, 0.005], iterations=[5, 20], collision_slop=[0.05, 0.02, 0.005]),
        acc_D_flow=5.0, acc_D_clog=1.75, acc_replicates_flow=4, acc_replicates_clog=4,
        acc_duration_flow=110.0, acc_duration_clog=1000.0,
    ),
}


def scale_work(cfg: dict) -> dict:
    """Particle-steps (N x duration / dt summed over the runs) of each part of a scale, without running;
    with the CPU time measured at one scale it estimates the others' (iterations not weighted)."""
    def n_of(keys):
        return n_for_fill(keys["width"], keys["fill_height"])
    dt0 = DEFAULT_SOLVER["dt"]
    flow = len(cfg["D_list"]) * cfg["replicates"] * cfg["duration"] * n_of(cfg["flow_keys"]) / dt0
    flow += sum(cfg["silo_replicates"] * cfg["silo_duration"] * n_for_fill(L, H) / dt0
                for L, H in [(L, cfg["silo_base_height"]) for L in cfg["widths"]]
                + [(cfg["silo_base_width"], H) for H in cfg["heights"]])
    nc = n_of(cfg["clog_keys"])
    clog = (len(cfg["clog_D"]) * cfg["clog_replicates"] * cfg["clog_duration"]
            + len(cfg["friction_D"]) * cfg["friction_replicates"] * cfg["friction_duration"]) * nc / dt0
    dts = [cfg["acc_reference"]["dt"], dt0] + [v if k == "dt" else dt0 for k, vals in cfg["acc_variations"].items()
                                               for v in vals]
    acc = sum(cfg["acc_replicates_flow"] * cfg["acc_duration_flow"] * n_of(cfg["acc_keys"]) / d
              + cfg["acc_replicates_clog"] * cfg["acc_duration_clog"] * nc / d for d in dts)
    return {"flow": flow, "clogging": clog, "accuracy": acc}


def _silo_txt(keys: dict) -> str:
    extra = "".join(f", {k} = {v:g}" for k, v in keys.items() if k not in ("width", "fill_height"))
    return (f"width {keys['width']:g} d, nominal fill height {keys['fill_height']:g} d, "
            f"N = {n_for_fill(keys['width'], keys['fill_height'])}{extra}")


def _fmt_ci(ci) -> str:
    return f"[{ci[0]:.3g}, {ci[1]:.3g}]"


def _size_hist(case: str, s: np.ndarray, fit) -> pd.DataFrame:
    k = np.arange(1, int(s.max()) + 1)
    counts = np.bincount(s, minlength=int(s.max()) + 1)[1:]
    lo, hi = fit.pmf_band(k)
    return pd.DataFrame({"case": case, "size": k, "count": counts, "expected": fit.n * fit.pmf(k),
                         "band_lo": fit.n * lo, "band_hi": fit.n * hi})


def _ccdf(case: str, x: np.ndarray, n_points: int = 200) -> pd.DataFrame:
    x = np.sort(x[x > 0])
    if x.size == 0:
        return pd.DataFrame({"case": [], "lapse": [], "ccdf": []})
    idx = np.unique(np.geomspace(1, x.size, min(n_points, x.size)).astype(int) - 1)
    return pd.DataFrame({"case": case, "lapse": x[idx], "ccdf": 1.0 - idx / x.size})


def _saturation(df: pd.DataFrame, col: str) -> float:
    """Smallest value of ``col`` from which every W agrees with the largest-``col`` W within 2 combined
    standard errors (NaN if none but the last)."""
    d = df.sort_values(col)
    ref = d.iloc[-1]
    ok = (d.W - ref.W).abs() <= 2 * np.sqrt(d.W_se ** 2 + ref.W_se ** 2)
    ok = ok.to_numpy()
    for i in range(len(d)):
        if ok[i:].all():
            return float(d[col].iloc[i])
    return math.nan


def reproduce(out_dir: Path, *, scale: str = "quick", seed: int = 2006, progress: Progress | None = None,
              workers: int | None = None) -> ReportSection:
    """Write the hopper figures and CSV tables; return the report section "Granular hopper (pymunk)"."""
    from comparison.stats import exponential_gof, exponential_vs
    from figures.hopper import draw_accuracy, draw_beverloo, draw_clogging

    if scale not in SCALES:
        raise ValueError(f"scale: {scale!r}; allowed: one of {', '.join(map(repr, SCALES))}")
    cfg = SCALES[scale]
    progress = progress or silent()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: list[str] = []
    walls: dict[str, float] = {}
    cpus: dict[str, float] = {}
    t_all = time.perf_counter()

    def cpu_now() -> float:
        # CPU seconds of this process and its joined worker processes: on a shared machine the wall
        # time grows with the load, the CPU time much less
        c = os.times()
        return c.user + c.system + c.children_user + c.children_system

    cpu0 = cpu_now()

    # 1. W(D) and the Beverloo fit ------------------------------------------------------------
    t0 = time.perf_counter()
    runs, wsum, blocks, flow_lapses = flow_rate_data(seed=seed, D_list=cfg["D_list"], replicates=cfg["replicates"],
                                        duration=cfg["duration"], transient=cfg["transient"],
                                        keys=cfg["flow_keys"], workers=workers, progress=progress.sub(0.0, 0.3))
    bl = [blocks[D] for D in wsum.D]
    fit = beverloo_fit(wsum.D, wsum.W, wsum.W_se, blocks=bl, n_boot=cfg["n_boot"],
                       seed=np.random.SeedSequence(seed, spawn_key=(11,)))
    fit32 = beverloo_fit(wsum.D, wsum.W, wsum.W_se, a_fixed=1.5, blocks=bl, n_boot=cfg["n_boot"],
                         seed=np.random.SeedSequence(seed, spawn_key=(12,)))
    wsum = wsum.assign(fit_free=fit(wsum.D), fit_a32=fit32(wsum.D))
    silo = silo_size_data(seed=seed, D=cfg["silo_D"], widths=cfg["widths"], heights=cfg["heights"],
                          base_width=cfg["silo_base_width"], base_height=cfg["silo_base_height"],
                          replicates=cfg["silo_replicates"], duration=cfg["silo_duration"],
                          transient=cfg["transient"], keys={k: v for k, v in cfg["flow_keys"].items()
                                                            if k not in ("width", "fill_height")},
                          workers=workers, progress=progress.sub(0.3, 0.4))
    walls["flow"] = time.perf_counter() - t0
    cpus["flow"] = cpu_now() - cpu0 - sum(cpus.values())
    fit_tab = pd.DataFrame([dict(fit="free a" if f.a_fixed is None else "a = 3/2", parameter=p,
                                 estimate=getattr(f, p), se=f.se.get(p, 0.0),
                                 ci_lo=f.ci[p][0] if f.ci and p in f.ci else math.nan,
                                 ci_hi=f.ci[p][1] if f.ci and p in f.ci else math.nan,
                                 chi2=f.chi2, dof=f.dof, p_value=f.p_value, rms=f.rms)
                            for f in (fit, fit32) for p in ("C", "k", "a")])
    for name, df in (("hopper_flow_runs.csv", runs), ("hopper_beverloo.csv", wsum),
                     ("hopper_beverloo_fit.csv", fit_tab), ("hopper_silo_size.csv", silo)):
        df.to_csv(out / name, index=False)
        files.append(name)
    draw_beverloo(wsum, fit, fit32, out / "hopper_beverloo.png")
    files.append("hopper_beverloo.png")

    # 2. clogging ------------------------------------------------------------------------------
    t0 = time.perf_counter()
    mu = float(cfg["friction"])
    ccases = [dict(orifice_width=float(D), effects=FLOW_EFFECTS) for D in cfg["clog_D"]]
    fcases = [dict(orifice_width=float(D), friction=mu, effects=FRICTION_EFFECTS) for D in cfg["friction_D"]]
    sizes, lapses, crun, ctimes, choices = clogging_data(seed=seed, cases=ccases, replicates=cfg["clog_replicates"],
                                        duration=cfg["clog_duration"], transient=cfg["transient"],
                                        keys=cfg["clog_keys"], workers=workers, progress=progress.sub(0.4, 0.65))
    fsizes, flapses, frun, ftimes, fchoices = clogging_data(seed=seed, cases=fcases,
                                          replicates=cfg["friction_replicates"], duration=cfg["friction_duration"],
                                          transient=cfg["transient"], keys=cfg["clog_keys"], workers=workers,
                                          progress=progress.sub(0.65, 0.8), group=5)
    walls["clogging"] = time.perf_counter() - t0
    cpus["clogging"] = cpu_now() - cpu0 - sum(cpus.values())
    sizes = pd.concat([sizes, fsizes], ignore_index=True)
    crun = pd.concat([crun, frun], ignore_index=True)
    lapses.update(flapses)
    ctimes = {**ctimes, **ftimes}
    choices = pd.concat([choices, fchoices], ignore_index=True)
    sens = t_clog_sensitivity(ctimes, choices, t_start=cfg["transient"])
    avt = with_sensitivity(avalanche_table(sizes), sens)
    # the same sizes split at the protocol's stop detector, for the sensitivity of the D* fits
    psizes = pd.concat([pd.DataFrame({"friction": k[0], "D": k[1], "run": i, "size": _run_avalanches(
        t, t_clog=tc, t_start=cfg["transient"], t_end=te)}) for k, v in ctimes.items() for i, (t, tc, te) in enumerate(v)],
        ignore_index=True)
    avt_p = avalanche_table(psizes)
    mean_fits_p = {}
    for m, g in avt_p.groupby("friction"):
        g = g[(g.n_avalanches >= 5) & np.isfinite(g.se_log) & (g.se_log > 0)]
        if len(g) >= 2:
            mean_fits_p[m] = mean_size_fit(g.D, g.mean_size, g.se_log)
    mean_fits = {}
    for m, g in avt.groupby("friction"):
        g = g[(g.n_avalanches >= 5) & np.isfinite(g.se_log) & (g.se_log > 0)]
        if len(g) >= 2:
            mean_fits[m] = mean_size_fit(g.D, g.mean_size, g.se_log)
    dstar = {m: clogging_width(f, S_STAR) for m, f in mean_fits.items()}
    # exponential law at the main clogging D (frictionless), full range and tail s >= 3
    main = sizes[(sizes.friction == 0.0) & (sizes.D == cfg["clog_main_D"])]["size"].to_numpy()
    main_p = psizes[(psizes.friction == 0.0) & (psizes.D == cfg["clog_main_D"])]["size"].to_numpy()
    ch_main = choices[(choices.friction == 0.0) & (choices.D == cfg["clog_main_D"])]
    tc_main = float(ch_main.t_clog.iloc[0]) if len(ch_main) else math.nan
    tc_prot = float(ch_main.protocol_t_clog.iloc[0]) if len(ch_main) else math.nan
    gof_rows, lrt_rows, hist = [], [], []
    for s_min, rule, arr in ((1, "chosen", main), (3, "chosen", main), (1, "protocol", main_p)):
        try:
            g = exponential_gof(arr, s_min=s_min, n_resamples=cfg["n_resamples"],
                                seed=np.random.SeedSequence(seed, spawn_key=(21, s_min)))
        except ValueError:
            continue
        gof_rows.append(dict(D=cfg["clog_main_D"], t_clog_rule=rule,
                             t_clog=tc_main if rule == "chosen" else tc_prot, s_min=s_min, n=g.n, mean=g.mean,
                             ci_lo=g.ci[0], ci_hi=g.ci[1], lam=g.lam, ks=g.statistic, p_value=g.p_value))
        if rule == "protocol":
            continue
        if s_min == 1:
            hist.append(_size_hist(f"D = {cfg['clog_main_D']:g}, mu = 0", main, g))
        for alt in ("power_law", "lognormal", "stretched_exponential"):
            try:
                r = exponential_vs(main, alt, s_min=s_min)
            except ValueError:
                continue
            lrt_rows.append(dict(D=cfg["clog_main_D"], s_min=s_min, n=r.n, alternative=alt,
                                 log_likelihood_ratio=r.log_likelihood_ratio, p_value=r.p_value,
                                 favoured=r.favoured()))
    gof = pd.DataFrame(gof_rows)
    lrt = pd.DataFrame(lrt_rows)
    # exponential fits of the other D's for the histogram panel (one more case)
    lap_cases = {f"D = {cfg['clog_main_D']:g}, mu = 0": lapses.get((0.0, float(cfg["clog_main_D"])), np.zeros(0)),
                 f"D = {cfg['flow_lapse_D']:g}, mu = 0 (flowing, W(D) runs)": flow_lapses.get(float(cfg["flow_lapse_D"]),
                                                                                         np.zeros(0))}
    if cfg["friction_D"]:
        lap_cases[f"D = {cfg['friction_D'][0]:g}, mu = {mu:g}"] = lapses.get((mu, float(cfg["friction_D"][0])),
                                                                             np.zeros(0))
    lap = lapse_table(lap_cases, min_tail=20, t_clog={next(iter(lap_cases)): tc_main})
    ccdf = pd.concat([_ccdf(k, v) for k, v in lap_cases.items()], ignore_index=True)
    hist = pd.concat(hist, ignore_index=True) if hist else pd.DataFrame(
        columns=["case", "size", "count", "expected", "band_lo", "band_hi"])
    scan_vals = sorted(set(cfg["t_clog_scan"]) | ({tc_main} if math.isfinite(tc_main) else set()))
    tcl = t_clog_table(ctimes.get((0.0, float(cfg["clog_main_D"])), []), scan_vals, t_start=cfg["transient"])
    tcl = tcl.assign(chosen=np.isclose(tcl.t_clog, tc_main))
    dstar_p = {m: clogging_width(f, S_STAR) for m, f in mean_fits_p.items()}
    mf_tab = pd.DataFrame([dict(t_clog_rule=rule, friction=m, b=f.b, c=f.c, se_c=f.se_c, ci_c_lo=f.ci_c[0],
                                ci_c_hi=f.ci_c[1], chi2=f.chi2, dof=f.dof, p_value=f.p_value, D_star=ds[m][0],
                                D_star_lo=ds[m][1][0], D_star_hi=ds[m][1][1])
                           for rule, fits, ds in (("chosen", mean_fits, dstar), ("protocol", mean_fits_p, dstar_p))
                           for m, f in fits.items()])
    for name, df in (("hopper_clog_runs.csv", crun), ("hopper_avalanches.csv", sizes),
                     ("hopper_mean_size.csv", avt), ("hopper_mean_size_fit.csv", mf_tab),
                     ("hopper_exponential_gof.csv", gof), ("hopper_exponential_lrt.csv", lrt),
                     ("hopper_size_hist.csv", hist), ("hopper_lapse_tail.csv", lap), ("hopper_lapse_ccdf.csv", ccdf),
                     ("hopper_t_clog_scan.csv", tcl), ("hopper_t_clog_choice.csv", choices),
                     ("hopper_t_clog_sensitivity.csv", sens)):
        df.to_csv(out / name, index=False)
        files.append(name)
    draw_clogging(hist, avt, mean_fits, ccdf, lap, out / "hopper_clogging.png", s_star=S_STAR)
    files.append("hopper_clogging.png")

    # 3. accuracy versus cost ------------------------------------------------------------------
    t0 = time.perf_counter()
    acc = accuracy_data(seed=seed, reference=cfg["acc_reference"], default=DEFAULT_SOLVER,
                        variations=cfg["acc_variations"], D_flow=cfg["acc_D_flow"], D_clog=cfg["acc_D_clog"],
                        replicates_flow=cfg["acc_replicates_flow"], replicates_clog=cfg["acc_replicates_clog"],
                        duration_flow=cfg["acc_duration_flow"], duration_clog=cfg["acc_duration_clog"],
                        transient=cfg["transient"], keys=cfg["acc_keys"], clog_keys=cfg["clog_keys"],
                        workers=workers, progress=progress.sub(0.8, 0.98))
    walls["accuracy"] = time.perf_counter() - t0
    cpus["accuracy"] = cpu_now() - cpu0 - sum(cpus.values())
    acc.to_csv(out / "hopper_accuracy.csv", index=False)
    draw_accuracy(acc, out / "hopper_accuracy.png")
    files += ["hopper_accuracy.csv", "hopper_accuracy.png"]
    wall = time.perf_counter() - t_all
    walls["cpu_s"] = cpu_now() - cpu0
    progress(1.0, "hopper study done")

    walls.update({f"cpu_{k}_s": v for k, v in cpus.items()})
    md, summary = _markdown(cfg=cfg, scale=scale, seed=seed, wall=wall, walls=walls, wsum=wsum, fit=fit, fit32=fit32,
                            fit_tab=fit_tab, silo=silo, avt=avt, mean_fits=mean_fits, dstar=dstar, gof=gof, lrt=lrt,
                            lap=lap, crun=crun, acc=acc, mu=mu, runs=runs, tcl=tcl, choices=choices,
                            dstar_p=dstar_p)
    return ReportSection(title="Granular hopper (pymunk)", markdown=md, key="hopper", summary=summary, files=files)


#: Accuracy targets of the recommendation, relative to the fine reference: a setting is *shown
#: accurate* when |error| + 2 standard errors <= W_TOL for W (and <= S_TOL for <s> if measured),
#: i.e. the data exclude errors larger than the target; noise alone never makes a setting pass.
#: The largest contact penetration must also stay below P_TOL (a tenth of a diameter).
W_TOL = 0.05
S_TOL = 0.25
P_TOL = 0.1


def acceptable_settings(acc: pd.DataFrame) -> pd.Series:
    """Which rows of :func:`accuracy_data` are shown accurate (:data:`W_TOL`, :data:`S_TOL`, :data:`P_TOL`)."""
    ok = acc.W_rel_err.abs() + 2 * acc.W_rel_err_se <= W_TOL
    if "diag_max_penetration" in acc.columns:
        ok &= acc.diag_max_penetration.fillna(0.0) <= P_TOL
    if "s_rel_err" in acc.columns:
        ok &= (acc.s_rel_err.abs() + 2 * acc.s_rel_err_se <= S_TOL) | acc.s_rel_err.isna()
    return ok


def _markdown(*, cfg, scale, seed, wall, walls, wsum, fit, fit32, fit_tab, silo, avt, mean_fits, dstar, gof, lrt, lap,
              crun, acc, mu, runs, tcl, choices=None, dstar_p=None):
    summary: dict[str, Any] = {"scale": scale, "wall_time_s": wall, "part_wall_time_s": walls}
    # --- Beverloo verdict
    a_ci = fit.ci["a"] if fit.ci else (fit.a - 1.96 * fit.se["a"], fit.a + 1.96 * fit.se["a"])
    inside = a_ci[0] <= 1.5 <= a_ci[1]
    z = (fit.a - 1.5) / fit.se["a"] if fit.se["a"] > 0 else math.inf
    a_txt = (f"The free exponent is a = {fit.a:.3f} +- {fit.se['a']:.3f} (bootstrap 95 % CI {_fmt_ci(a_ci)}): "
             + ("**consistent with the 2D Beverloo exponent 3/2**" if inside else
                f"**3/2 lies outside the interval** ({z:+.1f} standard errors)") + ".")
    chi_txt = (f"The free fit has chi2/dof = {fit.chi2:.1f}/{fit.dof} (p = {fit.p_value:.2g}), the a = 3/2 fit "
               f"{fit32.chi2:.1f}/{fit32.dof} (p = {fit32.p_value:.2g}) with the block-mean errors; ")
    if fit32.p_value < 0.01 and fit.p_value >= 0.01:
        chi_txt += "the data resolve a departure from 3/2 that a free exponent absorbs."
    elif fit.p_value < 0.01:
        chi_txt += ("even the free law misfits beyond the statistical errors: W = C (D - k)^a holds only "
                    "approximately over D = 3...10 (Mankoc et al. 2007: the (D - kd) correction holds over a limited "
                    "range; their law adds a factor (1 - e^{-b(D/d-1)}/2)).")
    else:
        chi_txt += "both describe the data within their errors."
    summary.update(beverloo_C=fit.C, beverloo_k=fit.k, beverloo_a=fit.a, beverloo_se=fit.se, beverloo_ci=fit.ci,
                   beverloo_chi2=fit.chi2, beverloo_dof=fit.dof, beverloo_a32_C=fit32.C, beverloo_a32_k=fit32.k,
                   beverloo_a32_p=fit32.p_value, a_consistent_with_3_2=bool(inside))
    sw = silo[silo.vary == "width"]
    sh = silo[silo.vary == "height"]
    L_sat = _saturation(sw, "width") if len(sw) > 1 else math.nan
    H_sat = _saturation(sh, "fill_height") if len(sh) > 1 else math.nan
    D_s = cfg["silo_D"]
    def sat_txt(x_sat, d, col, what, unit_txt):
        xs = sorted(d[col])
        if not math.isfinite(x_sat) or x_sat >= xs[-1]:
            lo, hi = d.sort_values(col).W.iloc[[0, -1]]
            return (f"W does **not** saturate in {what} on the tested grid ({col} {xs[0]:g}...{xs[-1]:g} d: "
                    f"W = {lo:.2f} ... {hi:.2f})")
        return f"W agrees (within 2 standard errors) with the largest {what}'s from {col} = {x_sat:g} d ({unit_txt(x_sat)})"
    silo_txt = (f"At D = {D_s:g}: " + sat_txt(L_sat, sw, "width", "width", lambda x: f"L/D = {x / D_s:.1f}")
                + "; Mankoc et al.: L > 2.5 D. " + sat_txt(H_sat, sh, "fill_height", "fill height",
                                                            lambda x: f"H/L = {x / cfg['silo_base_width']:.2f}")
                + "; Mankoc et al.: H > ~1.2 L (Janssen screening by wall friction; these walls and disks are "
                  "frictionless, so the pressure at the orifice keeps growing with the fill, as in a liquid). "
                  "Widths and heights are nominal (N = 1.07 L H) and resolved only to the tested grid.")
    summary.update(silo_width_saturation=L_sat, fill_height_saturation=H_sat)

    # --- clogging verdicts
    gsel = gof[(gof.s_min == 1) & (gof.t_clog_rule == "chosen")] if len(gof) else gof
    g1 = gsel.iloc[0] if len(gsel) else None
    gp = gof[gof.t_clog_rule == "protocol"] if len(gof) else gof
    if g1 is not None:
        fav = lrt[lrt.s_min == 1].set_index("alternative").favoured.to_dict() if len(lrt) else {}
        exp_txt = (f"At D = {cfg['clog_main_D']:g} (frictionless) {int(g1.n)} avalanches, <s> = {g1['mean']:.2f} "
                   f"(exact 95 % CI {_fmt_ci((g1.ci_lo, g1.ci_hi))}), KS distance {g1.ks:.3f}: the exponential "
                   f"(geometric) law is **{'not rejected' if g1.p_value > 0.05 else 'rejected'}** (parametric-bootstrap "
                   f"p = {g1.p_value:.3g}, {cfg['n_resamples']} resamples). Likelihood ratios (s >= 1): "
                   + ", ".join(f"vs {k.replace('_', ' ')}: {v}" for k, v in fav.items()) + ".")
        exp_txt = exp_txt.replace(f"At D = {cfg['clog_main_D']:g} (frictionless) ",
                                  f"At D = {cfg['clog_main_D']:g} (frictionless, t_clog = {g1.t_clog:.3g} chosen from "
                                  "the lapses) ", 1)
        if len(gp):
            r = gp.iloc[0]
            exp_txt += (f" Split at the protocol's t_clog = {r.t_clog:g} instead: {int(r.n)} avalanches, <s> = "
                        f"{r['mean']:.2f} {_fmt_ci((r.ci_lo, r.ci_hi))}, geometric law "
                        f"{'not rejected' if r.p_value > 0.05 else 'rejected'} (p = {r.p_value:.3g}).")
        if int(g1.n) < 1000:
            exp_txt += f" ({int(g1.n)} < 10^3 avalanches at this scale: a weak test; `--scale full` for more.)"
        summary.update(clog_D=cfg["clog_main_D"], clog_n_avalanches=int(g1.n), clog_mean_size=float(g1["mean"]),
                       clog_exponential_p=float(g1.p_value), clog_lrt=fav)
    else:
        exp_txt = f"Too few avalanches at D = {cfg['clog_main_D']:g} for the exponential test."
    f0 = mean_fits.get(0.0)
    if f0 is not None:
        line_ok = not (f0.dof > 0 and f0.p_value < 0.05)
        g0 = avt[(avt.friction == 0.0) & (avt.n_avalanches >= 5)].sort_values("D")
        last_res = float(np.log(g0.mean_size.iloc[-1]) - (f0.b + f0.c * g0.D.iloc[-1] ** 2))
        ms_txt = (f"Frictionless: ln<s> = {f0.b:.2f} + c D^2 with c = {f0.c:.3f} +- {f0.se_c:.3f} "
                  f"(95 % CI {_fmt_ci(f0.ci_c)}) over D = {avt[avt.friction == 0].D.min():g}...{cfg['clog_D'][-1]:g}"
                  + (f", chi2/dof = {f0.chi2:.1f}/{f0.dof} (p = {f0.p_value:.2g}): " if f0.dof > 0 else ": ")
                  + ("a straight line in D^2 describes <s>(D), as Thomas & Durian's exp(c D^2) without a sharp critical "
                     "width." if line_ok else
                     "**not** a straight line in D^2 within these errors: at the largest D, <s> lies "
                     + ("above the line (a growth steeper than exp(c D^2), as a divergence at a finite D_c would give)"
                        if last_res > 0 else "below the line (a growth slower than exp(c D^2))")
                     + f", with {int(g0.n_avalanches.iloc[-1])} avalanches there."))
        summary.update(ln_s_slope_c=f0.c, ln_s_slope_ci=list(f0.ci_c), ln_s_line_p=f0.p_value)
    else:
        ms_txt = "Too few clogging widths with avalanches for the ln<s> vs D^2 fit."
    fm = mean_fits.get(mu)
    d0, dm = dstar.get(0.0, (math.nan, (math.nan, math.nan))), dstar.get(mu, (math.nan, (math.nan, math.nan)))
    if fm is not None and math.isfinite(d0[0]) and math.isfinite(dm[0]):
        shift = dm[0] - d0[0]
        half = math.hypot((d0[1][1] - d0[1][0]) / 2, (dm[1][1] - dm[1][0]) / 2)
        fr_txt = (f"With friction mu = {mu:g}: ln<s> = {fm.b:.2f} + {fm.c:.3f} D^2 (slope 95 % CI {_fmt_ci(fm.ci_c)}). "
                  f"The width where <s> reaches {S_STAR:g} grains moves from D* = {d0[0]:.2f} d "
                  f"{_fmt_ci(d0[1])} without friction to D* = {dm[0]:.2f} d {_fmt_ci(dm[1])} with friction: "
                  f"**a shift of {shift:+.2f} +- {half:.2f} d** (95 %, intervals combined in quadrature).")
        for m, f in ((0.0, f0), (mu, fm)):
            Dm = avt[avt.friction == m].D
            if f is not None and not (Dm.min() <= dstar[m][0] <= Dm.max()):
                fr_txt += f" (mu = {m:g}: D* is extrapolated outside the measured D = {Dm.min():g}...{Dm.max():g}.)"
        summary.update(D_star_frictionless=d0[0], D_star_friction=dm[0], D_star_shift=shift, D_star_shift_95=half)
        # the slopes differ, so the shift depends on the criterion: the same at 10x the threshold
        e0, em = clogging_width(f0, 10 * S_STAR), clogging_width(fm, 10 * S_STAR)
        if math.isfinite(e0[0]) and math.isfinite(em[0]):
            fr_txt += (f" The slopes differ (friction: {fm.c / f0.c:.2f}x the frictionless slope), so the shift grows "
                       f"with the criterion: at <s> = {10 * S_STAR:g}, D* = {e0[0]:.2f} {_fmt_ci(e0[1])} vs "
                       f"{em[0]:.2f} {_fmt_ci(em[1])}, a shift of {em[0] - e0[0]:+.2f} d"
                       + (" (extrapolated beyond the measured widths)" if em[0] > avt[avt.friction == mu].D.max()
                          or e0[0] > avt[avt.friction == 0].D.max() else "") + ".")
            summary.update(D_star10_frictionless=e0[0], D_star10_friction=em[0])
    else:
        fr_txt = f"Friction mu = {mu:g}: not enough avalanches on both sides for D* (table above)."
    if dstar_p:
        fr_txt += (" t_clog sensitivity: split at the protocol's t_clog instead, D* = "
                   + ", ".join(f"{v[0]:.2f} {_fmt_ci(v[1])} (mu = {m:g})" for m, v in dstar_p.items()
                               if math.isfinite(v[0])) + " (`hopper_mean_size_fit.csv`, rule 'protocol').")
        summary.update(D_star_protocol_t_clog={float(m): v[0] for m, v in dstar_p.items()})
    ch_txt = ""
    if choices is not None and len(choices):
        ch_txt = ("**t_clog from the data** (`hopper_t_clog_choice.csv`; `comparison.stats.avalanches.choose_t_clog`: "
                  "the widest empty interval of log lapses between the flowing mode and the arrests, capped at the "
                  "protocol's stop detector): "
                  + "; ".join(f"mu = {r.friction:g}, D = {r.D:g}: t_clog = {r.t_clog:.3g} ({r.method}"
                              + (f", gap {_fmt_ci((r.gap_lo, r.gap_hi))}, valley ratio {r.valley_ratio:.2g}"
                                 if r.method == "gap" else "")
                              + (", clear" if r.clear_gap else ", **no clear gap**")
                              + (", capped at the protocol's" if r.capped else "") + ")"
                              for r in choices.itertuples())
                  + ". The table above gives <s> at that t_clog and, beside it, at half and twice it and at the "
                  "protocol's t_clog (`hopper_t_clog_sensitivity.csv`).")
        summary.update(t_clog_chosen={f"mu={r.friction:g},D={r.D:g}": r.t_clog for r in choices.itertuples()},
                       t_clog_clear={f"mu={r.friction:g},D={r.D:g}": bool(r.clear_gap) for r in choices.itertuples()})
    tc_txt = (f"Split at other thresholds (D = {cfg['clog_main_D']:g}, same runs, `hopper_t_clog_scan.csv`): "
              + ", ".join(f"t_clog = {r.t_clog:g}: {r.n_avalanches} avalanches, <s> = {r.mean_size:.2f}"
                          for r in tcl.itertuples()) + f" (the model kicks after t_clog = {tcl.model_t_clog.iloc[0]:g}, "
              "so thresholds above it see lapses lengthened by the protocol; below it, slow flow splits into "
              "more, smaller avalanches).") if len(tcl) else ""
    lap_txt = "; ".join((f"{r.case}: alpha = {r.alpha:.2f} {_fmt_ci((r.ci_lo, r.ci_hi))}, t_min = {r.t_min:.3g}, "
                         f"{r.n_tail} of {r.n_arrests} arrests (lapses >= {r.t_clog:.3g}) in the tail, longest {r.max_lapse:.3g}, "
                         f"verdict **{r.verdict}**")
                        if math.isfinite(r.alpha) else f"{r.case}: {r.n} lapses, {r.verdict}"
                        for r in lap.itertuples())
    summary.update(lapse_alpha={r.case: r.alpha for r in lap.itertuples()},
                   lapse_verdict={r.case: r.verdict for r in lap.itertuples()})

    # --- accuracy verdict
    ok = acceptable_settings(acc)
    acc = acc.assign(acceptable=ok)
    dflt = acc[acc.setting == "default"].iloc[0]
    cand = acc[ok & (acc.setting != "reference")].sort_values("cost_ratio")
    rec = cand.iloc[0] if len(cand) else None
    acc_txt = (f"Default (dt = {dflt['dt']:g}, iterations = {int(dflt.iterations)}, slop = {dflt.collision_slop:g}): "
               f"W error {100 * dflt.W_rel_err:+.2f} +- {196 * dflt.W_rel_err_se:.2f} % (95 %) against the reference "
               f"(dt = {cfg['acc_reference']['dt']:g}, iterations = {cfg['acc_reference']['iterations']}, slop = "
               f"{cfg['acc_reference']['collision_slop']:g}), which costs {acc.cost_ratio.iloc[0]:.1f}x the default.")
    if "s_rel_err" in acc.columns and math.isfinite(dflt.get("s_rel_err", math.nan)):
        acc_txt += f" <s> error at D = {cfg['acc_D_clog']:g}: {100 * dflt.s_rel_err:+.1f} +- {196 * dflt.s_rel_err_se:.1f} %."
    target = (f"|W error| + 2 SE <= {100 * W_TOL:g} %, max penetration <= {P_TOL:g} d"
              + (f" and |<s> error| + 2 SE <= {100 * S_TOL:g} %" if "s_rel_err" in acc.columns else ""))
    resolution = float(2 * acc.W_rel_err_se.median())
    if rec is not None:
        acc_txt += (f" The cheapest setting shown accurate ({target}) is **{rec.setting}** (dt = {rec['dt']:g}, "
                    f"iterations = {int(rec.iterations)}, slop = {rec.collision_slop:g}) at {rec.cost_ratio:.2f}x the "
                    f"default's CPU time per simulated time unit.")
        if rec.setting != "default" and bool(ok[acc.setting == "default"].iloc[0]):
            acc_txt += " The default is shown accurate too."
        summary.update(recommended_setting=rec.setting, recommended_solver=dict(dt=float(rec["dt"]),
                       iterations=int(rec.iterations), collision_slop=float(rec.collision_slop)))
    else:
        acc_txt += (f" No setting is shown accurate ({target}): the statistical resolution at this scale is "
                    f"about +-{100 * resolution:.1f} % (2 SE of W), so the table bounds the solver errors only at "
                    f"that level; `--scale full` resolves them better.")
        summary.update(recommended_setting=None)
    bad = acc[~ok].setting.tolist()
    if bad and rec is not None:
        acc_txt += " Not shown accurate: " + ", ".join(bad) + "."
    pen = [c for c in acc.columns if c == "diag_max_penetration"]
    if pen:
        acc_txt += (" Largest contact penetration: " + ", ".join(f"{r.setting} {getattr(r, pen[0]):.3f} d"
                                                           for r in acc.itertuples()) + ".")
    summary.update(default_W_rel_err=float(dflt.W_rel_err), default_W_rel_err_se=float(dflt.W_rel_err_se),
                   accuracy=acc[["setting", "W_rel_err", "W_rel_err_se", "cost_ratio"]].to_dict("records"))

    other = "full" if scale != "full" else "quick"
    est_txt = ""
    if other in SCALES and all(f"cpu_{k}_s" in walls for k in ("flow", "clogging", "accuracy")):
        w_here, w_other = scale_work(cfg), scale_work(SCALES[other])
        est = sum(walls[f"cpu_{k}_s"] * w_other[k] / w_here[k] for k in w_here)
        est_txt = (f"Expected cost of `--scale {other}`: about {est / 3600:.1f} CPU hours ({est / 7200:.1f} h on two "
                   f"idle cores), scaled from this run's CPU time per particle-step of each part.")
        summary[f"expected_{other}_cpu_hours"] = est / 3600
    show_acc = acc[[c for c in ("setting", "dt", "iterations", "collision_slop", "W", "W_rel_err", "W_rel_err_se",
                                "mean_size", "t_clog", "mean_size_protocol", "s_rel_err", "s_rel_err_se", "cpu_per_time",
                                "cost_ratio", "acceptable")
                    if c in acc.columns] + [c for c in acc.columns if c.startswith("diag_") and "penetration" in c]]
    md = f"""
Flat-bottom silo of frictionless, slightly polydisperse disks (`discrete.hopper`, pymunk; units d = g = 1,
time sqrt(d/g)); exits re-injected above the pile, so runs are stationary. Flow rates from block means of
{BLOCK:g} time units after a {cfg['transient']:g}-unit transient; avalanches = exits between two lapses
longer than a t_clog chosen from each case's lapse distribution, at most the protocol's stop detector
(censored ends dropped). Scale `{scale}`, seed {seed}, {wall:.0f} s wall
(flow {walls['flow']:.0f} s, clogging {walls['clogging']:.0f} s, accuracy {walls['accuracy']:.0f} s;
{walls['cpu_s']:.0f} CPU seconds in all processes, i.e. about {walls['cpu_s'] / 2:.0f} s on two idle cores).
{est_txt}

![Beverloo](hopper_beverloo.png)

**Flow rate and the 2D Beverloo law** (D = {', '.join(f'{d:g}' for d in cfg['D_list'])};
{cfg['replicates']} runs x {cfg['duration'] - cfg['transient']:g} time units per D; silo
{_silo_txt(cfg['flow_keys'])}; `hopper_beverloo.csv`, `hopper_beverloo_fit.csv`):

{markdown_table(fit_tab)}
{a_txt} {chi_txt} With a = 3/2 fixed: C = {fit32.C:.3f} +- {fit32.se['C']:.3f}, k = {fit32.k:.2f} +- {fit32.se['k']:.2f}
(an earlier 100-unit pymunk run of the notes gave C = 1.23, k = 0.83: a consistency check, not a validation).
k is well below the 1.5-2.5 d quoted for frictional disks, plausible for frictionless disks.

**Silo width and fill height** (D = {D_s:g}; `hopper_silo_size.csv`):

{markdown_table(silo)}
{silo_txt}

![clogging](hopper_clogging.png)

**Clogging** (silo {_silo_txt(cfg['clog_keys'])}; {cfg['clog_replicates']} runs x {cfg['clog_duration'] - cfg['transient']:g}
time units per frictionless D, {cfg['friction_replicates']} x {cfg['friction_duration'] - cfg['transient']:g} with
friction; `hopper_mean_size.csv`, `hopper_avalanches.csv`, `hopper_clog_runs.csv`):

{markdown_table(avt)}
{ch_txt}

{exp_txt}

{markdown_table(gof) if len(gof) else ''}
{markdown_table(lrt) if len(lrt) else ''}
{tc_txt}

{ms_txt}

{fr_txt}

**Time lapses between exits** (`hopper_lapse_tail.csv`; power-law tail of the arrests, lapses >= the
case's t_clog, by `comparison.stats.arrest_tail`, t_min >= t_clog chosen by KS): {lap_txt}. Zuriguel et al. (2014) call a system clogging when alpha <= 2 (the mean lapse
diverges). Here every clog is broken by the model's unclogging protocol (kicks from `t_clog` on, arch
removal after the failed kicks), which caps the lapses near t_clog + max_kicks x kick_interval plus the
removal: the tail of a clogging D measures this protocol, not a spontaneous unclogging (frictionless
pymunk arches do not break by themselves), so alpha near 2 there is no evidence either way; the flowing
D shows the light tail (alpha well above 2) of a continuous flow.

![accuracy](hopper_accuracy.png)

**What accuracy costs** (W at D = {cfg['acc_D_flow']:g}, {cfg['acc_replicates_flow']} x
{cfg['acc_duration_flow'] - cfg['transient']:g} time units per setting{'' if not cfg['acc_replicates_clog'] else f"; <s> at D = {cfg['acc_D_clog']:g}, {cfg['acc_replicates_clog']} x {cfg['acc_duration_clog'] - cfg['transient']:g} time units"};
one knob varied at a time from the default; cost = CPU seconds per simulated time unit (the machine was
shared with other jobs, which inflates wall times more than CPU times); `hopper_accuracy.csv`):

{markdown_table(show_acc)}
{acc_txt}
"""
    return md, summary
