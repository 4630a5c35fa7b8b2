"""Continuum study: Fig. 1a/1b and what accuracy costs in time for each scheme.

- :func:`accuracy_table` -- for each scheme and grid size: the L1 error of the Fig. 1a steady
  state against exact cell averages of rho_-(r, Q_in) (numerics §1.5), the maximum shock
  position error of Fig. 1b against :func:`continuum.shock_position`, and (``transient``) the
  L1 error of the smooth Fig. 1a hump at t = 2 against a reference on an 8x finer grid (wb2,
  SSP-RK3; a self-convergence measure, the only case without a closed form), with the wall time
  of the run (numba warmed up first; the minimum over repeats for runs shorter than 50 ms).
- :func:`observed_orders` -- slope of log error against log N per scheme and case.
- :func:`cheapest` -- for target errors, the scheme reaching them in the least time
  (log-log interpolation of the measured error-time curve; power-law extrapolation beyond it,
  flagged).
- :func:`reproduce` -- the report section (figures, CSV and Markdown tables).

Columns of the accuracy table: ``scheme``, ``case`` ("steady"/"shock"/"transient"), ``n_cells``, ``dr``,
``seconds``, ``steps``, ``error``, ``error_over_dr`` (shock only), ``mass_balance``.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd

import continuum as C
import comparison.models.continuum as SC
from comparison.pipeline.progress import Progress, silent
from comparison.pipeline.report import ReportSection, markdown_table
from comparison.runs.runner import builtin_scenes
from comparison.pipeline.scene import apply_overrides, load_toml, validate
from comparison.analysis.accuracy import cheapest, observed_orders
from comparison.reports.continuum import continuum_section

__all__ = ["SCHEME_SET", "accuracy_table", "observed_orders", "cheapest", "run_scene", "reproduce"]


# label -> Scheme; MUSCL with the MC limiter and SSP-RK2 is the second-order default
SCHEME_SET = {
    "godunov": C.Scheme("godunov"),
    "wb": C.Scheme("wb"),
    "muscl-mc-rk2": C.Scheme("muscl", limiter="mc", rk=2),
    "muscl-minmod-rk2": C.Scheme("muscl", limiter="minmod", rk=2),
    "wb2-mc-rk2": C.Scheme("wb2", limiter="mc", rk=2),
}

SIZES = {
    "quick": [50, 100, 200, 400, 800],  # 1600 and up: the full scale (issue 28's budget)
    "full": [50, 100, 200, 400, 800, 1600, 3200, 6400, 12800],
}

Q_1A = np.pi / 4
T_STEADY = 60.0  # ~5 transits of [2, 12]: converged to round-off at every N used


def run_scene(name: str, *sets: str) -> tuple[dict, object]:
    """Validate scenes/<name>.toml with overrides and run it; returns (config, RunResult)."""
    raw = apply_overrides(load_toml(builtin_scenes()[name]), list(sets))
    cfg = validate(raw, {"continuum": SC.SCHEMA})
    return cfg, SC.run(cfg, seed=0, progress=silent())


def _timed(fn, min_total: float = 0.05, max_repeat: int = 20):
    """Run fn() until min_total seconds have passed; return (result, min wall time of one run)."""
    best, total, k, out = np.inf, 0.0, 0, None
    while k < max_repeat and (total < min_total or k == 0):
        t0 = time.perf_counter()
        out = fn()
        dt = time.perf_counter() - t0
        best, total, k = min(best, dt), total + dt, k + 1
    return out, best


def _steady(n: int, scheme: C.Scheme) -> dict:
    g = C.Grid.polar(2.0, 12.0, n)
    rho_in = float(C.rho_stationary(12.0, Q_1A, "free"))
    rho0 = np.full(n, rho_in)
    sol, sec = _timed(lambda: C.solve(g, C.greenshields(), rho0, [T_STEADY], inlet=C.InflowRate(Q_1A),
                                      exit=C.FreeExit(), scheme=scheme))
    ex = C.stationary_cell_averages(g.faces, Q_1A, "free")
    err = float(np.sum(np.abs(sol.rho - ex) * g.dr) / (g.r_in - g.r0))
    return dict(case="steady", n_cells=n, dr=float(g.dr[0]), seconds=sec, steps=sol.diagnostics.steps,
                error=err, error_over_dr=np.nan, mass_balance=sol.diagnostics.mass_balance)


def _shock(n: int, scheme: C.Scheme) -> dict:
    raw = apply_overrides(load_toml(builtin_scenes()["fig1b"]), [f"grid.n_cells={n}"])
    cfg = validate(raw, {"continuum": SC.SCHEMA})
    b = SC.build(cfg)
    g, fd = b["grid"], b["fd"]
    t = np.linspace(0.0, 8.0, 17)
    sol, sec = _timed(lambda: C.solve(g, fd, b["rho0"], t, inlet=b["inlet"], exit=b["exit"], scheme=scheme))
    r = g.centres
    free = np.where(np.isnan(fd.rho_stationary(r, b["Q_in"], "free")), fd.rho_c,
                    fd.rho_stationary(r, b["Q_in"], "free"))
    jam = fd.rho_stationary(r, b["Q_out"], "jammed")
    p = sol.profiles
    R = np.array([SC.shock_location(g, p.loc[p["t"] == tk, "rho"].to_numpy(), free, jam) for tk in t])
    R_th = C.shock_position(t, cfg["initial"]["step_R0"], b["Q_in"], b["Q_out"])
    err = float(np.max(np.abs(R - R_th)))
    return dict(case="shock", n_cells=n, dr=float(g.dr[0]), seconds=sec, steps=sol.diagnostics.steps,
                error=err, error_over_dr=err / float(g.dr[0]), mass_balance=sol.diagnostics.mass_balance)


T_TRANSIENT = 2.0  # the Fig. 1a hump is still smooth (it steepens into a shock at t ~ 3.3)
REF_FACTOR = 8     # reference grid = REF_FACTOR x the finest grid of the transient case


def _hump_setup(n: int):
    raw = apply_overrides(load_toml(builtin_scenes()["fig1a"]), [f"grid.n_cells={n}"])
    b = SC.build(validate(raw, {"continuum": SC.SCHEMA}))
    return b


def transient_reference(n_ref: int) -> np.ndarray:
    """Fig. 1a hump at t = 2 on a fine grid with wb2 (MC, SSP-RK3): the self-convergence reference."""
    b = _hump_setup(n_ref)
    sol = C.solve(b["grid"], b["fd"], b["rho0"], [T_TRANSIENT], inlet=b["inlet"], exit=b["exit"],
                  scheme=C.Scheme("wb2", limiter="mc", rk=3))
    return sol.rho


def _transient(n: int, scheme: C.Scheme, ref: np.ndarray) -> dict:
    b = _hump_setup(n)
    g = b["grid"]
    sol, sec = _timed(lambda: C.solve(g, b["fd"], b["rho0"], [T_TRANSIENT], inlet=b["inlet"], exit=b["exit"],
                                      scheme=scheme))
    k = ref.size // n
    fine = C.Grid.polar(g.r0, g.r_in, ref.size)
    # exact area-weighted averages of the reference over each coarse cell (nested uniform grids)
    avg = np.sum((fine.areas * ref).reshape(n, k), axis=1) / np.sum(fine.areas.reshape(n, k), axis=1)
    err = float(np.sum(np.abs(sol.rho - avg) * g.dr) / (g.r_in - g.r0))
    return dict(case="transient", n_cells=n, dr=float(g.dr[0]), seconds=sec, steps=sol.diagnostics.steps,
                error=err, error_over_dr=np.nan, mass_balance=sol.diagnostics.mass_balance)


def accuracy_table(scale: str = "quick", *, progress: Progress | None = None,
                   schemes: dict[str, C.Scheme] | None = None, sizes: list[int] | None = None,
                   transient: bool = True) -> pd.DataFrame:
    """Error and wall time per scheme, case and grid size (see module docstring for columns)."""
    if scale not in SIZES:
        raise ValueError(f"scale must be one of {tuple(SIZES)}, got {scale!r}")
    progress = progress or silent()
    schemes = schemes or SCHEME_SET
    sizes = sizes or SIZES[scale]
    C.warmup()
    rows = []
    n_ref = REF_FACTOR * max(sizes)
    ref = transient_reference(n_ref) if transient else None
    cases = ("steady", "shock", "transient") if transient else ("steady", "shock")
    jobs = [(lab, sc, n, case) for lab, sc in schemes.items() for n in sizes for case in cases]
    for k, (lab, sc, n, case) in enumerate(jobs):
        if case == "steady":
            row = _steady(n, sc)
        elif case == "shock":
            row = _shock(n, sc)
        else:
            row = _transient(n, sc, ref)
        rows.append(dict(scheme=lab, **row))
        progress((k + 1) / len(jobs), f"{lab} {case} N={n}")
    return pd.DataFrame(rows)


def reproduce(out_dir: Path, *, scale: str = "quick", seed: int = 0,
              progress: Progress | None = None) -> ReportSection:
    """Fig. 1a/1b, their agreement with rho_-, rho_+ and the shock law, and the accuracy study."""
    from figures.accuracy_continuum import draw_accuracy
    from figures.fig1 import draw_fig1, draw_fig1a, draw_fig1b

    if scale not in SIZES:
        raise ValueError(f"scale must be one of {tuple(SIZES)}, got {scale!r}")
    progress = progress or silent()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    n_fig = 400 if scale == "quick" else 1600
    progress(0.0, "Fig. 1")
    cfg_a, res_a = run_scene("fig1a", f"grid.n_cells={n_fig}")
    cfg_b, res_b = run_scene("fig1b", f"grid.n_cells={n_fig}")
    files = []
    draw_fig1(res_a.tables["profile"], res_a.tables["stationary"], res_b.tables["profile"],
              res_b.tables["stationary"], res_b.tables["shock"], out_dir / "fig1_continuum.png")
    draw_fig1a(res_a.tables["profile"], res_a.tables["stationary"], out_dir / "fig1a_continuum.png")
    draw_fig1b(res_b.tables["profile"], res_b.tables["stationary"], res_b.tables["shock"],
               out_dir / "fig1b_continuum.png")
    res_b.tables["shock"].to_csv(out_dir / "fig1b_shock.csv", index=False)
    files += ["fig1_continuum.png", "fig1a_continuum.png", "fig1b_continuum.png", "fig1b_shock.csv"]
    # the width-varying form (paper's closing section): converging corridor, Weidmann diagram
    from figures.fig1 import draw_channel
    cfg_c, res_c = run_scene("channel", f"grid.n_cells={n_fig}")
    draw_channel(res_c.tables["profile"], res_c.tables["stationary"], res_c.tables["shock"],
                 out_dir / "channel_continuum.png")
    res_c.tables["shock"].to_csv(out_dir / "channel_shock.csv", index=False)
    files += ["channel_continuum.png", "channel_shock.csv"]

    table = accuracy_table(scale, progress=progress.sub(0.1, 0.95))
    orders = observed_orders(table)
    targets_steady = [1e-4, 1e-5, 1e-6]
    targets_shock = [3e-3, 1e-3, 3e-4]
    cheap = pd.concat([cheapest(table, "steady", targets_steady), cheapest(table, "shock", targets_shock),
                       cheapest(table, "transient", [1e-4, 1e-5, 1e-6])], ignore_index=True)
    table.to_csv(out_dir / "accuracy_continuum.csv", index=False)
    orders.to_csv(out_dir / "accuracy_orders_continuum.csv", index=False)
    cheap.to_csv(out_dir / "accuracy_cheapest_continuum.csv", index=False)
    (out_dir / "accuracy_continuum.md").write_text(markdown_table(table) + "\n" + markdown_table(orders))
    draw_accuracy(table, out_dir / "accuracy_continuum.png")
    files += ["accuracy_continuum.csv", "accuracy_orders_continuum.csv", "accuracy_cheapest_continuum.csv",
              "accuracy_continuum.md", "accuracy_continuum.png"]

    section = continuum_section(cheap=cheap, files=files, n_fig=n_fig, orders=orders, res_a=res_a, res_b=res_b,
                                res_c=res_c, scale=scale, table=table, sizes=SIZES[scale], ref_factor=REF_FACTOR)
    progress(1.0, "continuum done")
    return section
