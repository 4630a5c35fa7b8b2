"""``egress avalanches FILE --out DIR``: the avalanche statistics of a record the suite did not make.

::

    egress avalanches FILE --out DIR --column NAME [--t-clog T|auto] [--seed N]   # exit times
    egress avalanches FILE --out DIR --sizes [--column NAME]                        # avalanche sizes
    egress avalanches TRAJECTORIES --exit-line X1,Y1,X2,Y2 --out DIR [--format F] [--fps F]   # passages

FILE is a CSV or whitespace table with a header (``#`` comments), a one-column file of numbers,
a Parquet table (e.g. a run's ``events.parquet``) or a run directory (its ``events``, column ``t``);
with ``--exit-line`` FILE is a trajectory file in any format of :mod:`comparison.records.loaders`
(``--format`` forces one) and the exit times are the first crossings of that line (PedPy's rule,
:func:`comparison.records.record.from_file`). With exit times (``--column NAME``) the lapses
between consecutive exits give the arrest-time tail exponent alpha, fitted on the arrests (lapses
``>= t_clog``) only (:func:`comparison.stats.arrests.arrest_tail`: t_min by KS re-chosen in every
bootstrap replicate, the Clauset-Shalizi-Newman goodness of fit, likelihood ratios; Zuriguel et al.,
Sci. Rep. 4, 7324 (2014): alpha <= 2 clogged, else flowing) and, split at lapses ``> t_clog``, the
avalanche sizes (censored first and last avalanche dropped); a ``run`` column
splits the record into independent runs (lapses and avalanches within each run, pooled).
``--t-clog auto`` takes the gap in the lapse distribution (:func:`comparison.stats.avalanches.choose_t_clog`).
The sizes are tested against the geometric (discrete exponential) law with a parametric-bootstrap
KS p-value (:func:`comparison.stats.exponential_gof`) and compared by likelihood ratios with a power
law, a lognormal and a stretched exponential (:func:`comparison.stats.exponential_vs`), the same
functions and seed streams as the studies (:func:`comparison.studies.evacuation.intermittency`).

Writes ``avalanches.json``, ``report.md``, ``sizes.csv``, ``t_clog_scan.csv`` and the figures
``avalanche_sizes.png``, ``lapse_ccdf.png`` (times), ``t_clog_scan.png`` (times). Bad input
(unsorted times, NaN, times beyond 1e12, negative, fractional or huge sizes, too few values) is one
line, exit status 2, nothing written.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

from comparison.commands import options

if TYPE_CHECKING:  # numpy and pandas load when a command runs, not for --help
    import numpy as np
    import pandas as pd


__all__ = ["MIN_LAPSES", "MIN_TAIL", "SCAN_FACTORS", "SIZE_MAX", "MODEL_TIME_UNIT", "record_time_unit", "read_column",
           "read_trajectory_exits", "analyse_times", "analyse_sizes",
           "write_outputs", "add_subparser", "run_command"]

#: fewest lapses in the power-law tail (as the evacuation study's intermittency)
MIN_TAIL = 10
#: fewest positive lapses for the tail fit (the study fits only with >= 2 min_tail)
MIN_LAPSES = 2 * MIN_TAIL
#: thresholds of the sensitivity scan, relative to the chosen t_clog
SCAN_FACTORS = (0.25, 0.5, 1.0, 2.0, 4.0)
#: largest avalanche size taken (the size histogram has one row per size up to the largest)
SIZE_MAX = 10_000_000
#: largest run id (ids are whole numbers stored as 64-bit integers; 2**53 is the last exact float)
RUN_ID_MAX = 2.0 ** 53
#: the time unit of a run's events by the model that made them (the hopper's is sqrt(d/g))
MODEL_TIME_UNIT = {"hopper": "sqrt(d/g)", "social_force": "s", "shell": "dt"}
SCHEMA_VERSION = 1


#: one-line help of each command this module registers (``egress --help`` lists it without importing more)
HELP = {
    "avalanches": "avalanche and lapse statistics of your own record (exit times or sizes)",
}


def _err(path, msg: str) -> ValueError:
    return ValueError(f"{path}: {msg}")


def read_column(path: str | Path, column: str | None) -> pd.DataFrame:
    """The record as a DataFrame: the chosen column as ``value`` (float, file order), plus ``run``
    if the file has a ``run`` column. A one-column file needs no ``--column``."""
    import pandas as pd

    p = Path(path)
    if p.is_dir():  # a run directory of egress run: its escape events (verified against run.json)
        from comparison.pipeline.store import StoreError, read_run

        try:
            _, tables = read_run(p)
        except StoreError as exc:
            raise _err(p, str(exc)) from None
        if "events" not in tables:
            raise _err(p, "the run has no events table")
        df = tables["events"]
        column = column or "t"
        if column not in df.columns:
            raise ValueError(f"--column {column!r}: not in {p}/events; allowed: one of {', '.join(df.columns)}")
        return _numeric(p, df, column)
    if not p.is_file():
        raise _err(p, "no such file")
    if p.stat().st_size == 0:
        raise _err(p, "empty file")
    if p.suffix.lower() == ".parquet":
        try:
            import pyarrow.parquet as pq

            names = pq.read_schema(p).names
            # only the columns used (a long record's other columns would double the memory)
            want = [c for c in names if c in (column, "run")] if column in names else None
            df = pd.read_parquet(p, columns=want)
            import pyarrow as pa

            pa.default_memory_pool().release_unused()  # the decoder's buffers: ~1.5x the column, kept otherwise
        except Exception as exc:
            raise _err(p, f"not a readable Parquet file ({exc})") from None
    else:
        first = None
        with p.open(encoding="utf-8-sig", errors="replace") as fh:
            for line in fh:
                if line.strip() and not line.lstrip().startswith("#"):
                    first = line
                    break
        if first is None:
            raise _err(p, "empty file (only comments or blank lines)")
        sep = "," if "," in first else r"\s+"
        tok = first.replace(",", " ").split()
        header = 0
        try:
            float(tok[0])
            header = None  # numbers from the first line: no header
        except ValueError:
            pass
        try:  # all numbers (the common, large case): parsed as floats directly
            df = pd.read_csv(p, sep=sep, comment="#", header=header, dtype="float64", keep_default_na=False,
                             na_values=["nan", "NaN", ""], skipinitialspace=True)
        except Exception:  # anything else as text, so that the first bad entry can be named
            try:
                df = pd.read_csv(p, sep=sep, comment="#", header=header, dtype=str, keep_default_na=False,
                                 skipinitialspace=True)
            except Exception as exc:
                raise _err(p, f"not a readable table ({' '.join(str(exc).split())})") from None
        if header is None:
            df.columns = [f"column {k + 1}" for k in range(df.shape[1])]
    df.columns = [str(c).strip() for c in df.columns]
    return _numeric(p, df, column)


def read_trajectory_exits(path: str | Path, exit_line: str, *, fmt: str = "auto", fps: float | None = None
                          ) -> pd.DataFrame:
    """The first crossings of ``exit_line`` (``"X1,Y1,X2,Y2"``, the file's length unit) in a
    trajectory file, in time order, as ``value`` (s). The length unit does not change a crossing:
    a file that does not state it is read as metres, and so is the line."""
    import numpy as np
    import pandas as pd

    from comparison.calibrate.own_data import parse_exit_line
    from comparison.records.loaders import FORMATS, LOADERS, detect_format
    from comparison.records.record import from_file

    x1, y1, x2, y2 = parse_exit_line(exit_line)
    if (x1, y1) == (x2, y2):
        raise ValueError(f"--exit-line {exit_line}: the two end points must differ")
    if fmt not in FORMATS:
        raise ValueError(f"--format: {fmt!r}; allowed: one of {', '.join(FORMATS)}")
    fmt_read = detect_format(path) if fmt == "auto" else fmt
    unit = None if LOADERS[fmt_read].states_unit(Path(path)) else "m"
    rec = from_file(path, ((x1, y1), (x2, y2)), fmt=fmt, fps=fps, unit=unit)
    t = np.sort(rec.events["t"].to_numpy(float))
    out = pd.DataFrame({"value": t})
    out.attrs["column"] = f"first crossings of {exit_line}"
    return out


def record_time_unit(path: str | Path) -> str:
    """The time unit of a record's exit times: by the model of an egress run (its directory or a table
    with the store's metadata, :data:`MODEL_TIME_UNIT`), else seconds."""
    import json

    p = Path(path)
    model = None
    try:
        if p.is_dir():
            from comparison.pipeline.store import read_record

            model = (read_record(p).get("config") or {}).get("model")
        elif p.suffix.lower() == ".parquet":
            import pyarrow.parquet as pq

            meta = pq.read_schema(p).metadata or {}
            if b"egress" in meta:
                model = (json.loads(meta[b"egress"]).get("config") or {}).get("model")
    except Exception:  # noqa: BLE001 -- an unreadable record is reported by read_column, with its name
        return "s"
    return MODEL_TIME_UNIT.get(model, "s") if isinstance(model, str) else "s"


def _numeric(p: Path, df: pd.DataFrame, column: str | None) -> pd.DataFrame:
    import numpy as np
    import pandas as pd

    if column is None:
        if df.shape[1] != 1:
            raise ValueError(f"--column: required, {p} has {df.shape[1]} columns ({', '.join(df.columns)})")
        column = df.columns[0]
    if column not in df.columns:
        raise ValueError(f"--column {column!r}: not in {p}; allowed: one of {', '.join(df.columns)}")
    if _is_number_column(df[column]):  # no text to parse (a Parquet table, a CSV of numbers)
        v = df[column].to_numpy(float)
    else:
        text = df[column].astype(str).str.strip()
        num = pd.to_numeric(text, errors="coerce")
        bad = num.isna() & ~text.str.lower().isin(("nan", ""))
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            raise _err(p, f"column {column!r}: {text.iloc[i]!r} in row {i + 1} is not a number")
        v = num.to_numpy(float)
    if not np.all(np.isfinite(v)):
        i = int(np.flatnonzero(~np.isfinite(v))[0])
        raise _err(p, f"column {column!r}: NaN, empty or infinite value in row {i + 1}")
    out = pd.DataFrame({"value": v})
    if "run" in df.columns and column != "run":
        r = df["run"] if _is_number_column(df["run"]) else pd.to_numeric(df["run"].astype(str).str.strip(),
                                                                         errors="coerce")
        if r.isna().any():
            raise _err(p, "column 'run': not a number in every row")
        rv = r.to_numpy(float)
        bad = (rv != np.floor(rv)) | (np.abs(rv) > RUN_ID_MAX)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise _err(p, f"column 'run': {rv[i]:g} in row {i + 1}; allowed: whole numbers of at most "
                          f"{RUN_ID_MAX:.0e} (a larger one would wrap and merge or split runs)")
        out["run"] = rv.astype(np.int64)
    out.attrs["column"] = column
    return out


def _is_number_column(col) -> bool:
    import pandas as pd

    return pd.api.types.is_numeric_dtype(col) and not pd.api.types.is_bool_dtype(col)


def _t_clog_value(text) -> float | None:
    if text is None or str(text).strip().lower() == "auto":
        return None
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"--t-clog: {text!r}; allowed: a number > 0 (the record's time unit) or 'auto'")
    return v


#: longest --unit label (it is printed after every time in the report and on the figures' axes)
UNIT_MAX = 24


def _unit_label(text) -> str | None:
    """--unit: a short label on one line (an empty or multi-line one breaks the report's sentences and tables)."""
    if text is None:
        return None
    if not (0 < len(text.strip()) and len(text) <= UNIT_MAX and text.isprintable()):
        raise ValueError(f"--unit: {text!r}; allowed: a label of 1 to {UNIT_MAX} printable characters on one line "
                         "(e.g. s, ms, 'sqrt(d/g)')")
    return text


def _tclog_choice(lapses: np.ndarray):
    from comparison.stats.avalanches import choose_t_clog

    c = choose_t_clog(lapses)
    return c.t_clog, {"chosen": "auto", "method": c.method, "clear_gap": c.clear_gap, "gap": list(c.gap),
                      "valley_ratio": c.valley_ratio, "quantile": c.quantile, "n_above": c.n_above}


def _size_fit(sizes: np.ndarray, *, n_resamples: int, seed_gof) -> dict:
    """Geometric fit, its KS bootstrap p and the likelihood ratios (hopper study: same calls)."""
    import numpy as np
    import pandas as pd
    from comparison.stats import ALTERNATIVES, exponential_gof, exponential_vs

    g = exponential_gof(sizes, n_resamples=n_resamples, seed=seed_gof)
    lr = []
    for alt in ALTERNATIVES:
        try:
            r = exponential_vs(sizes, alt)
            lr.append({"alternative": alt, "log_likelihood_ratio": r.log_likelihood_ratio,
                       "normalized_ratio": r.normalized_ratio, "p_value": r.p_value, "nested": r.nested,
                       "favoured": r.favoured(), "alternative_params": dict(r.alternative_params)})
        except ValueError as exc:
            lr.append({"alternative": alt, "error": str(exc)})
    k = np.arange(1, int(sizes.max()) + 1)
    counts = np.bincount(sizes, minlength=int(sizes.max()) + 1)[1:]
    lo, hi = g.pmf_band(k)
    hist = pd.DataFrame({"size": k, "count": counts, "expected": g.n * g.pmf(k), "band_lo": g.n * lo,
                         "band_hi": g.n * hi})
    geo = {"n": g.n, "s_min": g.s_min, "mean": g.mean, "ci": list(g.ci), "p": g.p, "p_ci": list(g.p_ci),
           "lam": g.lam, "lam_ci": list(g.lam_ci), "ks": g.statistic, "p_value": g.p_value,
           "n_resamples": g.n_resamples, "confidence_level": g.confidence_level,
           "verdict": ("no test" if not math.isfinite(g.p_value) else
                       "consistent with the geometric law" if g.p_value >= 0.05 else
                       "geometric law rejected (p < 0.05)")}
    return {"geometric": geo, "likelihood_ratios": lr, "hist": hist}


def _summary(sizes: np.ndarray) -> dict:
    import numpy as np

    return {"n": int(sizes.size), "mean": float(sizes.mean()), "median": float(np.median(sizes)),
            "sd": float(sizes.std(ddof=1)) if sizes.size > 1 else math.nan, "min": int(sizes.min()),
            "max": int(sizes.max())}


def analyse_times(rec: pd.DataFrame, *, t_clog=None, seed: int = 0, n_resamples: int = 999,
                  n_bootstrap: int = 200, n_gof: int = 200, source: str = "", progress=None) -> dict:
    """Statistics of exit times (``rec``: ``value`` = exit time, optional ``run``); see the module
    docstring. Seeds as :func:`comparison.studies.evacuation.intermittency`: SeedSequence(seed)
    spawns (tail fit, size bootstrap)."""
    import numpy as np
    import pandas as pd
    from comparison.stats.arrests import arrest_tail
    from comparison.stats.avalanches import avalanches_by_run, t_clog_scan, time_lapses

    from comparison.records.loaders import TIME_MAX

    one = "run" not in rec.columns  # one run: no per-run copies of a long record
    runs = np.zeros(len(rec), np.int8) if one else rec["run"].to_numpy()
    t = rec["value"].to_numpy(float)
    far = np.abs(t) > TIME_MAX
    if far.any():
        # as a trajectory file's times: beyond, a 1e300 lapse overflowed the figures and 1e17 s rounded the
        # lapses to multiples of 16
        i = int(np.flatnonzero(far)[0])
        raise ValueError(f"{source}: exit time {t[i]:g} in entry {i + 1} is out of range; allowed: |t| <= "
                         f"{TIME_MAX:.0e} (subtract the record's start)")
    for r in np.unique(runs):
        tr = t if one else t[runs == r]
        back = np.flatnonzero(np.diff(tr) < 0)
        if back.size:
            i = int(back[0])
            where = f" of run {r}" if "run" in rec.columns else ""
            raise ValueError(f"{source}: exit times are not sorted: {tr[i]:g} then {tr[i + 1]:g} (entries {i + 1} "
                             f"and {i + 2}{where}); give the times in the order of the exits")
    events = pd.DataFrame({"run": runs, "t": t}, copy=False)
    groups = ([t] if t.size >= 2 else []) if one else \
        [g["t"].to_numpy() for _, g in events.groupby("run") if len(g) >= 2]
    lapses = np.concatenate([time_lapses(g) for g in groups]) if groups else np.zeros(0)
    n_pos = int(np.count_nonzero(lapses > 0))
    if n_pos < MIN_LAPSES:
        raise ValueError(f"{source}: {t.size} exit times give {n_pos} positive lapses; need at least {MIN_LAPSES} "
                         f"(the tail fit takes >= {MIN_TAIL} of them)")
    given = _t_clog_value(t_clog)
    if given is None:
        tc, tc_info = _tclog_choice(lapses)
    else:
        tc, tc_info = given, {"chosen": "given"}
    ss = np.random.SeedSequence(int(seed))
    s_tail, s_gof = ss.spawn(2)
    av = avalanches_by_run(events, t_clog=tc, censored="flag")
    n_censored = int(av["censored"].sum()) if len(av) else 0
    av = av[~av["censored"].to_numpy(bool)] if len(av) else av
    sizes = av["size"].to_numpy(np.int64) if len(av) else np.zeros(0, np.int64)
    from comparison.stats import MIN_SIZES

    if sizes.size < MIN_SIZES:
        raise ValueError(f"--t-clog {tc:.4g}: gives {sizes.size} uncensored avalanche(s); need at least {MIN_SIZES} "
                         "(a smaller t_clog splits the record into more avalanches)")
    n_arrests = int(np.count_nonzero(lapses >= tc))
    if progress is not None:
        progress(0.1, f"arrest tail of {n_arrests} arrests ({n_bootstrap} bootstrap replicates, {n_gof} GoF sets)")
    try:
        tail = arrest_tail(lapses, t_clog=tc, min_tail=MIN_TAIL, n_bootstrap=n_bootstrap, n_gof=n_gof, seed=s_tail,
                           progress=progress.sub(0.1, 0.7) if hasattr(progress, "sub") else None)
        tail_info = dict(tail.to_dict(), fitted=True)
    except ValueError as exc:  # too few arrests for a tail: no alpha, and no claim either way
        tail = None
        tail_info = {"fitted": False, "reason": str(exc), "t_clog": tc, "n_arrests": n_arrests,
                     "verdict": "no tail fit"}
    tail_info["criterion"] = ("Zuriguel et al. 2014: alpha <= 2 (diverging mean lapse) is clogged, alpha > 2 flowing; "
                              "fitted on the arrests (lapses >= t_clog) only; the verdict needs the whole interval "
                              "on one side")
    if progress is not None:
        progress(0.7, f"{sizes.size} avalanche sizes ({n_resamples} resamples)")
    fit = _size_fit(sizes, n_resamples=n_resamples, seed_gof=s_gof)
    scans = [t_clog_scan(g, t_clog_values=[tc * f for f in SCAN_FACTORS]) for g in groups]
    sc = pd.concat(scans, ignore_index=True)
    sc["size_sum"] = sc["mean_size"].fillna(0) * sc["n_avalanches"]
    scan = sc.groupby("t_clog", as_index=False).agg(n_avalanches=("n_avalanches", "sum"),
                                                    n_censored=("n_censored", "sum"), size_sum=("size_sum", "sum"),
                                                    n_clogs=("n_clogs", "sum"),
                                                    clogged_fraction=("clogged_fraction", "mean"))
    scan["mean_size"] = np.where(scan["n_avalanches"] > 0, scan["size_sum"] / scan["n_avalanches"].clip(lower=1),
                                 np.nan)
    scan = scan[["t_clog", "n_avalanches", "n_censored", "mean_size", "n_clogs", "clogged_fraction"]]
    return {
        "mode": "times", "runs": int(len(np.unique(runs))), "n_events": int(t.size),
        "t_clog": dict(value=tc, **tc_info),
        "sizes": dict(_summary(sizes), censored_dropped=n_censored),
        "geometric": fit["geometric"], "likelihood_ratios": fit["likelihood_ratios"],
        "lapses": {"n": int(lapses.size), "positive": n_pos, "mean": float(lapses.mean()),
                   "median": float(np.median(lapses)), "max": float(lapses.max())},
        "tail": tail_info,
        "t_clog_scan": scan.replace({np.nan: None}).to_dict("records"),
        "seed": int(seed), "n_resamples": int(n_resamples), "n_bootstrap": int(n_bootstrap), "n_gof": int(n_gof),
        "_sizes": sizes, "_hist": fit["hist"], "_lapses": lapses, "_tail": tail, "_scan": scan,
    }


def analyse_sizes(rec: pd.DataFrame, *, seed: int = 0, n_resamples: int = 999, source: str = "",
                  progress=None) -> dict:
    """Statistics of given avalanche sizes (``value``: whole numbers >= 1)."""
    import numpy as np
    from comparison.stats import MIN_SIZES

    v = rec["value"].to_numpy(float)
    if np.any(v < 0):
        i = int(np.flatnonzero(v < 0)[0])
        raise ValueError(f"{source}: negative avalanche size {v[i]:g} in row {i + 1}; allowed: whole numbers >= 1")
    if np.any(v != np.floor(v)):
        i = int(np.flatnonzero(v != np.floor(v))[0])
        raise ValueError(f"{source}: avalanche size {v[i]:g} in row {i + 1} is not a whole number")
    if np.any(v > SIZE_MAX):
        i = int(np.flatnonzero(v > SIZE_MAX)[0])
        raise ValueError(f"{source}: avalanche size {v[i]:g} in row {i + 1} is out of range; allowed: whole numbers "
                         f"from 1 to {SIZE_MAX}")
    sizes = v.astype(np.int64)
    if np.count_nonzero(sizes >= 1) < MIN_SIZES:
        raise ValueError(f"{source}: {np.count_nonzero(sizes >= 1)} avalanche size(s) >= 1; need at least {MIN_SIZES}")
    _, s_gof = np.random.SeedSequence(int(seed)).spawn(2)
    if progress is not None:
        progress(0.1, f"{np.count_nonzero(sizes >= 1)} avalanche sizes ({n_resamples} resamples)")
    fit = _size_fit(sizes[sizes >= 1], n_resamples=n_resamples, seed_gof=s_gof)
    return {"mode": "sizes", "n_values": int(sizes.size), "sizes": _summary(sizes[sizes >= 1]),
            "zeros_left_out": int(np.count_nonzero(sizes == 0)),
            "geometric": fit["geometric"], "likelihood_ratios": fit["likelihood_ratios"], "seed": int(seed),
            "n_resamples": int(n_resamples), "_sizes": sizes[sizes >= 1], "_hist": fit["hist"]}


def _tail_text(tail: dict, unit: str) -> str:
    """The report's paragraph on the arrest-time tail (``tail``: the JSON block)."""
    if not tail["fitted"]:
        return (f"**Arrest-time tail** (Zuriguel et al. 2014): no fit, {tail['n_arrests']} arrest(s) (lapses >= "
                f"t_clog = {tail['t_clog']:.4g} {unit}); at least {MIN_TAIL} are needed. No verdict.")
    lr = "; ".join(f"{c['alternative'].replace('_', ' ')}: R = {c['log_likelihood_ratio']:.3g}, p = {c['p_value']:.2g} "
                   f"({c['favoured'].replace('_', ' ')}{', its fit on a bound of its box' if c['at_bound'] else ''})"
                   for c in tail["comparisons"])
    gof = (f"Clauset-Shalizi-Newman goodness of fit p = {tail['gof_p_value']:.3g} ({tail['n_gof']} synthetic sets; "
           "p <= 0.1 rules the power law out)" if tail["n_gof"] else "no goodness-of-fit test (--gof 0)")
    sens = ", ".join(f"{r['t_clog']:.3g}: {r['alpha']:.3g} [{r['ci'][0]:.3g}, {r['ci'][1]:.3g}] ({r['n_arrests']})"
                     if r["n_tail"] else f"{r['t_clog']:.3g}: {r['verdict']} ({r['n_arrests']})"
                     for r in tail["sensitivity"])
    return (f"**Arrest-time tail** (Zuriguel et al. 2014, fitted on the {tail['n_arrests']} arrests, lapses >= "
            f"t_clog = {tail['t_clog']:.4g} {unit}): alpha = {tail['alpha']:.3g} [{tail['ci'][0]:.3g}, "
            f"{tail['ci'][1]:.3g}] ({tail['ci_kind']} 95 % interval, t_min re-chosen in each of "
            f"{tail['n_bootstrap']} replicates) above t_min = {tail['t_min']:.4g} {unit} ({tail['n_tail']} arrests): "
            f"**{tail['verdict']}** ({_verdict_reason(tail)}). {gof}. Likelihood ratios on the tail (R > 0 "
            f"favours the power law): {lr}. alpha [interval] (arrests) at other t_clog: {sens}.")


def _verdict_reason(tail: dict) -> str:
    """Why the verdict is what it is, in terms of the one interval it uses."""
    lo, hi = tail["ci"]
    kind = tail["ci_kind"]
    if tail["verdict"] == "clogged":
        return f"the whole {kind} interval lies at or below 2: the mean lapse diverges"
    if tail["verdict"] == "flowing":
        return f"the whole {kind} interval lies above 2: the mean lapse is finite"
    return f"the {kind} interval [{lo:.3g}, {hi:.3g}] contains 2: the record does not decide; alpha <= 2 is clogged"


def _md_table(rows: list[dict], cols: list[str]) -> str:
    def fmt(v):
        if v is None or (isinstance(v, float) and not math.isfinite(v)):
            return "–"  # no value (e.g. no uncensored avalanche at this t_clog)
        return f"{v:.4g}" if isinstance(v, float) else str(v)
    return "\n".join(["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
                     + ["| " + " | ".join(fmt(r.get(c, "")) for c in cols) + " |" for r in rows])


def write_outputs(res: dict, out: Path, *, source: str, unit: str = "s") -> list[str]:
    """avalanches.json, report.md, the CSVs and figures into ``out`` as one set
    (:func:`comparison.pipeline.store.staged_set`: interrupted or failed, the previous set stays
    whole; a --sizes rerun leaves no lapse figure of an earlier times run beside its own)."""
    from comparison.pipeline.store import staged_set

    with staged_set(out, command="avalanches") as stage:
        files = _write_files(res, stage, source=source, unit=unit)
    return files


def _write_files(res: dict, out: Path, *, source: str, unit: str) -> list[str]:
    from comparison.pipeline.store import atomic_path, write_json
    from figures.avalanches import draw_size_histogram, draw_t_clog_scan
    from figures.lapses import draw_lapse_ccdf

    out.mkdir(parents=True, exist_ok=True)
    public = {k: v for k, v in res.items() if not k.startswith("_")}
    public = {"schema_version": SCHEMA_VERSION, "source": source, **public}
    files = ["avalanches.json", "report.md", "sizes.csv", "avalanche_sizes.png"]
    g = res["geometric"]
    with atomic_path(out / "sizes.csv") as tmp:
        res["_hist"].to_csv(tmp, index=False)
    with atomic_path(out / "avalanche_sizes.png") as tmp:
        draw_size_histogram(res["_hist"], tmp.with_suffix(".png"), title=f"{source}: avalanche sizes",
                            fit_label=f"geometric, <s> = {g['mean']:.3g} [{g['ci'][0]:.3g}, {g['ci'][1]:.3g}]")
        tmp.with_suffix(".png").replace(tmp)
    md = [f"# Avalanche statistics: {source}", ""]
    if res["mode"] == "times":
        tc = res["t_clog"]
        tail = res["tail"]
        files += ["t_clog_scan.csv", "lapse_ccdf.png", "t_clog_scan.png"]
        with atomic_path(out / "t_clog_scan.csv") as tmp:
            res["_scan"].to_csv(tmp, index=False)
        with atomic_path(out / "lapse_ccdf.png") as tmp:
            fits = {source: res["_tail"]} if res["_tail"] is not None else {}
            draw_lapse_ccdf({source: res["_lapses"]}, fits, tmp.with_suffix(".png"), unit=unit)
            tmp.with_suffix(".png").replace(tmp)
        with atomic_path(out / "t_clog_scan.png") as tmp:
            draw_t_clog_scan(res["_scan"], tmp.with_suffix(".png"), t_clog=tc["value"], unit=unit,
                             title=f"{source}: sensitivity to t_clog")
            tmp.with_suffix(".png").replace(tmp)
        how = (f"chosen from the gap in the lapse distribution ({tc['method']}, clear gap: {tc['clear_gap']})"
               if tc["chosen"] == "auto" else "given")
        md += [f"{res['n_events']} exit times in {res['runs']} run(s); {res['lapses']['positive']} positive lapses "
               f"(mean {res['lapses']['mean']:.4g} {unit}, max {res['lapses']['max']:.4g} {unit}).", "",
               _tail_text(tail, unit), "",
               f"**Avalanches**: split at lapses > t_clog = {tc['value']:.4g} {unit} ({how}); censored first and "
               f"last avalanche of each run dropped.", ""]
    md += [f"{res['sizes']['n']} avalanches, mean size {res['sizes']['mean']:.4g}, max {res['sizes']['max']}.", "",
           f"**Geometric (exponential) law**: <s> = {g['mean']:.4g} [{g['ci'][0]:.4g}, {g['ci'][1]:.4g}], "
           f"KS = {g['ks']:.3g}, parametric-bootstrap p = {g['p_value']:.3g} ({g['n_resamples']} resamples): "
           f"{g['verdict']}.", "",
           "Likelihood ratios (R > 0 favours the exponential; Vuong p for power law and lognormal, nested LR "
           "test for the stretched exponential):", "",
           _md_table(res["likelihood_ratios"], ["alternative", "log_likelihood_ratio", "p_value", "favoured"]), ""]
    if res["mode"] == "times":
        md += ["Sensitivity to t_clog (`t_clog_scan.csv`; – : no uncensored avalanche at that threshold, so no "
               "mean size):", "",
               _md_table(res["t_clog_scan"], ["t_clog", "n_avalanches", "mean_size", "n_clogs", "clogged_fraction"]),
               "", "![sizes](avalanche_sizes.png) ![lapses](lapse_ccdf.png) ![t_clog](t_clog_scan.png)", ""]
    else:
        md += ["![sizes](avalanche_sizes.png)", ""]
    with atomic_path(out / "report.md") as tmp:
        tmp.write_text("\n".join(md))
    write_json(out / "avalanches.json", public)  # last: its presence means the rest is complete
    return files


AVALANCHES_EPILOG = """writes (into --out, as one set):
  avalanches.json   every number: sizes, geometric fit and KS p, likelihood ratios; with exit times also
                    the arrest tail (alpha, its interval, the verdict, goodness of fit, likelihood
                    ratios, alpha at other t_clog), t_clog and its scan
  report.md         the same in words, with the figures
  sizes.csv         observed and fitted counts per size
  avalanche_sizes.png
  t_clog_scan.csv, lapse_ccdf.png, t_clog_scan.png   (exit times only)

examples:
  egress run hopper_clog --out runs/clog
  egress avalanches runs/clog --out runs/aval            # a run directory: its events, t in sqrt(d/g)
  egress avalanches exits.csv --column t --out aval --t-clog 2.0
  egress avalanches sizes.txt --sizes --out aval-sizes
  egress avalanches traj.txt --exit-line=0.4,0,-0.4,0 --out aval-traj   # a trajectory file's passages"""


def add_subparser(sub) -> None:
    """Register ``egress avalanches`` (called by comparison.commands.main)."""
    from comparison.commands.options import int_range, seed_arg

    a = sub.add_parser("avalanches", help=HELP["avalanches"],
                       formatter_class=options.HelpFormatter,
                       description="Test the avalanche sizes of a record against the geometric (exponential) law "
                                   "of the paper's Fig. 2a and, from exit times, the arrest-time tail (lapses >= "
                                   "t_clog) against Zuriguel et al.'s alpha <= 2 (clogged), with t_clog from the gap "
                                   "in the lapses and its "
                                   "sensitivity scan. Everything is computed before the first file is written; "
                                   "the files are written as one set.",
                       epilog=AVALANCHES_EPILOG)
    a.add_argument("file", help="CSV / whitespace table with a header, a one-column file, Parquet (events.parquet), "
                               "a run directory of 'egress run' (its events), or with --exit-line a trajectory file")
    a.add_argument("--out", required=True, help="output directory")
    a.add_argument("--column", default=None, metavar="NAME",
                   help="the column of exit times (one per row, in order of the exits), or of sizes with --sizes; "
                        "not needed for a one-column file")
    a.add_argument("--sizes", action="store_true", help="the column holds avalanche sizes (whole numbers >= 1)")
    a.add_argument("--t-clog", default="auto", metavar="T|auto",
                   help="a lapse > T is a clog (the times' unit); auto (default): the gap in the lapse distribution")
    a.add_argument("--unit", default=None, metavar="UNIT",
                   help="time unit shown in the report and figures (default: by the record: sqrt(d/g) for a hopper "
                        "run's events, dt for the shell model's, s otherwise)")
    a.add_argument("--seed", type=seed_arg, default=0, help="root seed of the bootstraps (default 0)")
    a.add_argument("--resamples", type=int_range("resamples", 0, 100_000), default=999,
                   help="bootstrap replicates of the geometric KS test (default 999)")
    a.add_argument("--bootstrap", type=int_range("bootstrap", 0, 100_000), default=200,
                   help="bootstrap replicates of the tail exponent's interval, t_min re-chosen in each (default 200)")
    a.add_argument("--gof", type=int_range("gof", 0, 100_000), default=200,
                   help="synthetic sets of the arrest tail's goodness-of-fit test (default 200; 0 skips it)")
    a.add_argument("--quiet", action="store_true", help="no progress output")
    from comparison.records.loaders import FORMATS

    t = a.add_argument_group("passages from trajectories (docs/own-data.md)")
    t.add_argument("--exit-line", default=None, metavar="X1,Y1,X2,Y2",
                   help="FILE is a trajectory file: the exit times are the first crossings of this line (the "
                        "file's length unit; write --exit-line=-1,0,1,0 when X1 is negative)")
    t.add_argument("--format", choices=FORMATS, default="auto", dest="traj_format",
                   help="trajectory format with --exit-line (default auto: by content)")
    t.add_argument("--fps", type=float, default=None, help="frame rate with --exit-line, when the file has none")


def run_command(args) -> int:
    """``egress avalanches``: everything computed before the first file is written."""
    import json

    from comparison.commands.options import check_out_dir, progress_for

    if args.sizes and args.t_clog != "auto":
        raise ValueError("--t-clog: applies to exit times only (not with --sizes)")
    trajectories = getattr(args, "exit_line", None) is not None
    if trajectories and (args.sizes or args.column is not None):
        raise ValueError(f"--{'sizes' if args.sizes else 'column'}: not with --exit-line (the exit times are the "
                         "line's crossings)")
    if not trajectories and (getattr(args, "traj_format", "auto") != "auto" or getattr(args, "fps", None) is not None):
        raise ValueError(f"--{'format' if args.traj_format != 'auto' else 'fps'}: applies only with --exit-line "
                         "(a trajectory file)")
    _t_clog_value(args.t_clog)
    _unit_label(args.unit)
    out = check_out_dir(args.out, command="avalanches")
    if trajectories:
        unit = args.unit if args.unit is not None else "s"
        rec = read_trajectory_exits(args.file, args.exit_line, fmt=args.traj_format, fps=args.fps)
    else:
        unit = args.unit if args.unit is not None else record_time_unit(args.file)
        rec = read_column(args.file, args.column)
    source = Path(args.file).name
    # the analyses report progress only once their input checks have passed (bad input: one line)
    with progress_for(args, "avalanches") as progress:
        if args.sizes:
            res = analyse_sizes(rec, seed=args.seed, n_resamples=args.resamples, source=source, progress=progress)
        else:
            res = analyse_times(rec, t_clog=args.t_clog, seed=args.seed, n_resamples=args.resamples,
                                n_bootstrap=args.bootstrap, n_gof=args.gof, source=source, progress=progress)
        progress(0.9, "writing")
        files = write_outputs(res, out, source=source, unit=unit)
        progress(1.0, "done")
    g = res["geometric"]
    printed = {"out": str(out), "files": files, "avalanches": res["sizes"]["n"], "mean_size": g["mean"],
               "geometric_p": g["p_value"]}
    if res["mode"] == "times":
        printed.update(t_clog=res["t_clog"]["value"], alpha=res["tail"].get("alpha"), alpha_ci=res["tail"].get("ci"),
                       verdict=res["tail"]["verdict"])
    print(json.dumps(printed, indent=2))
    return 0
