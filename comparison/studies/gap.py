"""Gap-propagation study (issue 19): the paper's second continuum regime and the alternating jam front.

Data functions (DataFrames with documented columns; drawing in :mod:`figures.gap`):

- :func:`gap_speed` -- the upstream speed of a small gap released next to the exit of a packed queue
  (clogged exit r0 = 2 dr, so no further gaps enter), per radial bin, from the centroid of the gap
  content: stochastic shell model (ensemble, bootstrap over members), the mean-field shell model and the
  switched solver, against the paper's V-hat = v0 eps (gamma - dr/r).
- :func:`regime_comparison` -- mean outflow and the time-mean density profile near the exit in the
  jammed, intermittent and free regimes of Fig. 2: stochastic ensemble mean against the mean-field
  shell model and the switched solver ("lwr" and "mean_field" particle fluxes).
- :func:`convergence_table` -- mean-field shell model against the switched solver as dr -> 0
  (physical units fixed: exit half-width r0 = 1, a draining jam).
- :func:`channel_check` -- the width-varying switching condition on scenes/channel.toml.
- :func:`front_reversals`, :func:`reversal_table` -- sign changes of dR/dt of the queue front
  (:func:`comparison.calibrate.queue.queue_front`) with a hysteresis, their rate and amplitude with
  bootstrap intervals, for the stochastic shell model, the mean-field model, the switched solver, the
  crowd fed above capacity and the Wuppertal records.
- :func:`reproduce` -- the report section.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pandas as pd

from comparison.pipeline.progress import Progress, silent
from comparison.pipeline.report import ReportSection, section_start
from continuum import gap as G
from continuum import mean_field as MF
from continuum import shell_model as S
from continuum.grid import Grid
from comparison.reports.gap import gap_section
from comparison.analysis.fronts import (FRONT_R0, FRONT_SMOOTH, FRONT_THRESHOLD, centroid_crossings,
                                        data_threshold, gap_centroid,
                                        reversal_table)

__all__ = ["SCALES", "gap_speed", "regime_comparison", "convergence_table", "channel_check", "model_fronts",
           "crowd_fronts", "wuppertal_fronts", "reproduce"]

SCALES = {
    "quick": dict(speed_members=16, speed_steps=12_000, regime_members=6, regime_steps=6_000,
                  front_members=4, front_steps=6_000, crowd_runs=2, conv_k=[3, 6, 12, 24, 48], n_boot=499),
    "full": dict(speed_members=64, speed_steps=14_000, regime_members=24, regime_steps=40_000,
                 front_members=24, front_steps=40_000, crowd_runs=6, conv_k=[3, 6, 12, 24, 48, 96], n_boot=1999),
}

#: Fig. 2 regimes (r0/dr): no outflow below 1/gamma = 2.5, intermittent, smooth for large outlets.
REGIMES = {"jammed": 2.0, "intermittent": 4.0, "free": 12.0}
#: Bins (r/dr) of the gap-speed measurement; the gap starts in the shell at r = 2 dr.
SPEED_BINS = [3.0, 4.0, 6.0, 9.0, 14.0, 20.0, 28.0]


# --- gap speed ---------------------------------------------------------------------------------
def _gap_start(r0: float, n_shells: int, gap: float) -> np.ndarray:
    geo = S.shell_geometry(r0, n_shells)
    x0 = geo["area"].to_numpy().copy()
    x0[0] = 0.0  # the exit half-disc empty: its outflow is then zero, the queue stays packed
    x0[1] *= 1.0 - gap
    return x0


def gap_speed(*, members: int = 16, steps: int = 12_000, seed: int = 0, r0: float = 2.0, n_shells: int = 60,
              gap: float = 0.02, bins=SPEED_BINS, every: int = 10, n_boot: int = 499,
              progress: Progress | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Upstream speed of a gap released next to the exit of a packed queue (shell units).

    Set-up: every shell full, the exit half-disc empty, shell 1 (r = r0 = 2 dr) short of ``gap`` of its
    capacity; r0 < 1/gamma clogs the exit (p = 0 there), so this one gap is all there is and it is
    conserved. No inflow. The gap content G_k = A_k - N_k moves upstream; its centroid
    R_g = sum (r_k + dr/2) G_k / sum G_k is followed (every ``every`` steps) and the speed in each
    bin [a, b) is (b - a) / (t_b - t_a) from the centroid's first crossings.
    Stochastic: per-member crossing times, speed = (b - a)/mean(t_b - t_a), percentile bootstrap over
    members. Mean-field shell model and switched solver (mean_field particle flux; h = step = dr): one
    deterministic run each.

    Returns (table, curves). table columns: r_lo, r_hi, V_paper (the paper's V-hat averaged
    harmonically over the bin: (b - a)/int_a^b dr/V-hat), V_p_max (the same for p(rho_max, r + dr),
    the exact mean jump rate of a gap in a packed queue: p of the full sending shell whose inner radius
    is the gap shell's outer one), V_stochastic, lo, hi, V_mean_field, V_switched, ratio (stochastic /
    paper), ratio_lo, ratio_hi, members. curves columns: model, t, R (centroid; stochastic: mean).
    """
    progress = progress or silent()
    x0 = _gap_start(r0, n_shells, gap)
    geo = S.shell_geometry(r0, n_shells)
    area = geo["area"].to_numpy()
    r_mid = geo["r"].to_numpy()[1:] + 0.5
    t_rec = np.arange(1, steps // every + 1) * every
    cross, curves = [], []
    for i in range(members):
        run = S.run(r0_over_dr=r0, steps=steps, seed=S.member_seed(seed, r0, i), n_shells=n_shells, burn_in=0,
                    inflow=False, initial_occupancy=x0, record_occupancy=True)
        occ = run.occupancy[every - 1::every]
        R = gap_centroid(area[None, 1:] - occ[:, 1:], r_mid)
        cross.append(centroid_crossings(t_rec, R, bins))
        curves.append(R)
        progress((i + 1) / (members + 2), f"gap speed: member {i + 1} of {members}")
    cross = np.array(cross)
    mf = MF.run(r0_over_dr=r0, steps=steps, n_shells=n_shells, burn_in=0, inflow=False, initial_occupancy=x0,
                record_every=every)
    R_mf = gap_centroid(area[None, 1:] - mf.occupancy[:, 1:], r_mid)
    g = Grid.polar(r0, r0 + n_shells, n_shells)
    rho0 = x0[1:] / area[1:]
    sol = G.solve_switched(g, rho0, t_rec.astype(float), step=1.0, particle="mean_field", exit="eleven",
                           rho_exit0=0.0)
    R_sw = gap_centroid(g.areas[None, :] * (1.0 - sol.rho), g.centres)
    c_mf = centroid_crossings(t_rec, R_mf, bins)
    c_sw = centroid_crossings(t_rec.astype(float), R_sw, bins)
    rng = np.random.default_rng(seed)
    rows = []
    law = G.GapLaw()
    for k in range(len(bins) - 1):
        a, b = bins[k], bins[k + 1]
        rr = np.linspace(a, b, 2001)
        v_paper = (b - a) / np.trapezoid(1.0 / G.gap_speed_queue(rr), rr)
        v_pmax = (b - a) / np.trapezoid(1.0 / law(np.ones_like(rr), rr + 0.5), rr)
        dt = cross[:, k + 1] - cross[:, k]
        ok = np.isfinite(dt)
        v_st = (b - a) / dt[ok].mean() if ok.any() else math.nan
        boots = []
        d = dt[ok]
        for _ in range(n_boot if d.size > 1 else 0):
            boots.append((b - a) / d[rng.integers(0, d.size, d.size)].mean())
        lo, hi = (np.quantile(boots, [0.025, 0.975]) if boots else (math.nan, math.nan))
        rows.append(dict(r_lo=a, r_hi=b, V_paper=v_paper, V_p_max=v_pmax, V_stochastic=v_st, lo=float(lo),
                         hi=float(hi), V_mean_field=(b - a) / (c_mf[k + 1] - c_mf[k]),
                         V_switched=(b - a) / (c_sw[k + 1] - c_sw[k]), ratio=v_st / v_paper,
                         ratio_lo=float(lo) / v_paper, ratio_hi=float(hi) / v_paper, members=int(ok.sum())))
    progress(1.0, "gap speed done")
    cur = pd.concat([pd.DataFrame({"model": "stochastic shell model (mean)", "t": t_rec, "R": np.mean(curves, axis=0)}),
                     pd.DataFrame({"model": "mean-field shell model", "t": t_rec, "R": R_mf}),
                     pd.DataFrame({"model": "switched solver", "t": t_rec, "R": R_sw})], ignore_index=True)
    return pd.DataFrame(rows), cur


# --- regimes of Fig. 2 -------------------------------------------------------------------------
def _solver_run(r0: float, n: int, burn: int, steps: int, particle: str, every: int = 10):
    g = Grid.polar(r0, r0 + n, n)
    times = np.arange(burn, burn + steps + 1, every, dtype=float)
    sol = G.solve_switched(g, np.zeros(n), times, step=1.0, particle=particle, Q_in=4.0, exit="eleven")
    h = sol.history
    out = (h["outflow"].iloc[-1] - h["outflow"].iloc[0]) / steps
    return sol, float(out)


def regime_comparison(*, members: int = 6, steps: int = 8_000, seed: int = 0, n_profile: int = 40,
                      n_boot: int = 499, progress: Progress | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Stochastic shell model (ensemble) against its deterministic counterparts in Fig. 2's regimes.

    r0/dr from :data:`REGIMES`, Q_in = 4 per step, open-system depth and burn-in of the shell model,
    empty start. Models: "stochastic" (``members`` runs in the intermittent regime, 2 in the others,
    bootstrap over members), "mean-field shell"
    (xi -> p), "switched mean_field" and "switched lwr" (:func:`continuum.gap.solve_switched`, h = step = dr,
    exit half-disc, the same inflow rule). Returns (table, profiles). table columns: regime, r0_over_dr,
    model, mean_outflow, lo, hi, outflow_ratio (model / stochastic), profile_L1 (mean |rho - rho_stoch|
    over shells 1..n_profile of the time-mean density), gap_share (switched solver: share of face
    evaluations in the gap regime). profiles columns: regime, model, shell, r, rho.
    """
    progress = progress or silent()
    rows, prof = [], []
    rng = np.random.default_rng(seed)
    for ir, (name, r0) in enumerate(REGIMES.items()):
        n = S.default_n_shells(r0)
        burn = S.default_burn_in(n, r0)
        outs, rhos = [], []
        geo = S.shell_geometry(r0, n)
        area = geo["area"].to_numpy()
        # the jammed and free regimes hardly fluctuate (no outflow / the inflow): two members suffice
        for i in range(members if name == "intermittent" else min(members, 2)):
            res = S.run(r0_over_dr=r0, steps=steps, seed=S.member_seed(seed, r0, i), record_occupancy=True)
            outs.append(res.mean_outflow)
            rhos.append((res.occupancy / area).mean(axis=0))
        outs = np.array(outs)
        rho_st = np.mean(rhos, axis=0)
        boots = [outs[rng.integers(0, outs.size, outs.size)].mean() for _ in range(n_boot)]
        lo, hi = np.quantile(boots, [0.025, 0.975])
        m_st = float(outs.mean())
        sl = slice(1, n_profile + 1)
        rows.append(dict(regime=name, r0_over_dr=r0, model="stochastic", mean_outflow=m_st, lo=float(lo), hi=float(hi),
                         outflow_ratio=1.0, profile_L1=0.0, gap_share=math.nan))
        prof.append(pd.DataFrame({"regime": name, "model": "stochastic", "shell": geo["shell"], "r": geo["r"],
                                  "rho": rho_st}))
        mf = MF.run(r0_over_dr=r0, steps=steps, record_every=10)
        rho_mf = mf.occupancy.mean(axis=0) / area
        rows.append(dict(regime=name, r0_over_dr=r0, model="mean-field shell", mean_outflow=mf.mean_outflow,
                         lo=math.nan, hi=math.nan, outflow_ratio=mf.mean_outflow / m_st if m_st > 0 else math.nan,
                         profile_L1=float(np.abs(rho_mf[sl] - rho_st[sl]).mean()), gap_share=math.nan))
        prof.append(pd.DataFrame({"regime": name, "model": "mean-field shell", "shell": geo["shell"], "r": geo["r"],
                                  "rho": rho_mf}))
        for particle in ("mean_field", "lwr"):
            sol, out = _solver_run(r0, n, burn, steps, particle)
            rho_sw = np.concatenate(([sol.rho_exit.mean()], sol.rho.mean(axis=0)))
            lab = f"switched {particle}"
            rows.append(dict(regime=name, r0_over_dr=r0, model=lab, mean_outflow=out, lo=math.nan, hi=math.nan,
                             outflow_ratio=out / m_st if m_st > 0 else math.nan,
                             profile_L1=float(np.abs(rho_sw[sl] - rho_st[sl]).mean()), gap_share=sol.gap_face_share))
            prof.append(pd.DataFrame({"regime": name, "model": lab, "shell": geo["shell"], "r": geo["r"],
                                      "rho": rho_sw}))
        progress((ir + 1) / len(REGIMES), f"regimes: {name} done")
    return pd.DataFrame(rows), pd.concat(prof, ignore_index=True)


# --- convergence dr -> 0 -----------------------------------------------------------------------
def convergence_table(ks=(3, 6, 12, 24), *, L: float = 3.0, jam: float = 1.5, T: float = 4.0,
                      refine=(1, 4, 16)) -> pd.DataFrame:
    """Mean-field shell model against the switched solver as dr -> 0, physical units fixed.

    Scene: v0 = rho_max = 1, exit half-width r0 = 1 (door 2), shells of thickness dr = r0/k on
    [r0, r0 + L], a packed jam on [r0, r0 + jam] draining through the exit half-disc (eq. ``eleven``), no
    inflow, until time T. Shell model: r0/dr = k, k L shells, T k steps (N in units of rho_max dr^2).
    Switched solver: step = dr, particle "mean_field", grids h = dr/m for m in ``refine`` (m = 1: the
    shell model's own resolution; large m: the grid limit of the switched equations at this step).
    Columns: k, dr, out_shell (particles that left by T, physical units), seconds_shell and per m:
    out_h{m}, rel_diff_h{m} (out_shell/out_h{m} - 1), profile_L1_h{m} (mean |rho_shell - rho_switched|
    at T over the shells, the solver's densities averaged over each shell), seconds_h{m}.
    """
    rows = []
    for k in ks:
        dr = 1.0 / k
        n = int(round(L * k))
        geo = S.shell_geometry(float(k), n)
        area = geo["area"].to_numpy()
        x0 = np.where(geo["r"].to_numpy() < k + jam * k - 1e-9, area, 0.0)
        x0[0] = area[0]
        steps = int(round(T * k))
        t0 = time.perf_counter()
        mf = MF.run(r0_over_dr=float(k), steps=steps, n_shells=n, burn_in=0, inflow=False, initial_occupancy=x0,
                    record_every=steps)
        t_mf = time.perf_counter() - t0
        out_mf = float(mf.outflow.sum()) * dr * dr  # N in units of rho_max dr^2
        rho_mf = mf.final_occupancy[1:] / area[1:]
        row = dict(k=k, dr=dr, out_shell=out_mf, seconds_shell=t_mf)
        for ref in refine:
            m = n * ref
            g = Grid.polar(1.0, 1.0 + L, m)
            rho0 = np.where(g.centres < 1.0 + jam, 1.0, 0.0)
            t0 = time.perf_counter()
            sol = G.solve_switched(g, rho0, [T], step=dr, particle="mean_field", exit="eleven", rho_exit0=1.0)
            t_sw = time.perf_counter() - t0
            out_sw = float(sol.history["outflow"].iloc[-1])
            rho_sw = (g.areas * sol.rho[-1]).reshape(n, ref).sum(axis=1) / g.areas.reshape(n, ref).sum(axis=1)
            row.update({f"out_h{ref}": out_sw, f"rel_diff_h{ref}": out_mf / out_sw - 1.0,
                        f"profile_L1_h{ref}": float(np.abs(rho_mf - rho_sw).mean()), f"seconds_h{ref}": t_sw})
        rows.append(row)
    return pd.DataFrame(rows)


# --- channel: width-varying switching condition -------------------------------------------------
def channel_check(step: float | None = None) -> dict:
    """The switched solver on scenes/channel.toml (Weidmann, linear taper 1.2 -> 8 m over 20 m, queue).

    step defaults to 1/sqrt(rho_max) (0.43 m, the mean spacing of a packed crowd, the paper's "mean free
    path"). Returns: the regime map's agreement with the paper's condition w(x) rho > [w(x) + dx dw/dx]
    rho_max evaluated independently from the scene's width law (x along the flow, dw/dx = -dw/dr; a
    face whose upstream cell satisfies it is a gap face; the door is a free exit), the number of
    samples where the printed form rho-hat < -rho_max dx dw/dx (without 1/w) would decide differently,
    the number of gap samples, the queue's largest density over rho_max and the threshold density
    there, the largest |rho_switched - rho_godunov| against the existing solver (scene inflow: differs
    by the Weidmann table's inflow round-off; closed inlet: equal to round-off where no face switches),
    and the mass balance.
    """
    import continuum as C
    import comparison.models.continuum as SC
    from comparison.runs.runner import builtin_scenes
    from comparison.pipeline.scene import load_toml, validate

    cfg = validate(load_toml(builtin_scenes()["channel"]), {"continuum": SC.SCHEMA})
    b = SC.build(cfg)
    g, fd = b["grid"], b["fd"]
    step = 1.0 / math.sqrt(fd.rho_max) if step is None else float(step)
    times = np.linspace(0.0, float(cfg["output"]["t_end"]), 31)
    sol = G.solve_switched(g, b["rho0"], times, step=step, fd=fd, particle="lwr", Q_in=float(b["Q_in"]), exit="free")
    ref = C.solve(g, fd, b["rho0"], times, inlet=b["inlet"], exit=b["exit"], scheme=C.Scheme("godunov"))
    rho_ref = ref.profiles["rho"].to_numpy().reshape(times.size, g.n_cells)
    sol_c = G.solve_switched(g, b["rho0"], times, step=step, fd=fd, particle="lwr", Q_in=None, exit="free")
    ref_c = C.solve(g, fd, b["rho0"], times, inlet=C.ClosedInlet(), exit=b["exit"], scheme=C.Scheme("godunov"))
    rho_ref_c = ref_c.profiles["rho"].to_numpy().reshape(times.size, g.n_cells)
    wfun = SC.width_function(cfg)
    x = g.faces[:-1]
    w = wfun(x)
    dwdx = -(wfun(x + 1e-6) - wfun(x - 1e-6)) / 2e-6  # along the flow
    rho_u = sol.rho  # the sending cell of face i is cell i
    paper = w[None, :] * rho_u > (w + step * dwdx)[None, :] * fd.rho_max
    paper[:, 0] = False  # the door: free exit, particles leave into uncongested space
    printed = (fd.rho_max - rho_u) < (-fd.rho_max * step * dwdx)[None, :]
    printed[:, 0] = False
    reg = sol.regime.astype(bool)
    thr = (1.0 + step * dwdx / w) * fd.rho_max
    k = np.unravel_index(np.argmax(rho_u[:, 1:]), rho_u[:, 1:].shape)
    return dict(step=step, faces=int(reg.size), gap_faces=int(reg.sum()), agree=int((reg == paper).sum()),
                disagree=int((reg != paper).sum()), printed_form_differs=int((printed != paper).sum()),
                max_fill=float(rho_u.max() / fd.rho_max), threshold_fill_there=float(thr[1:][k[1]] / fd.rho_max),
                max_diff_godunov=float(np.max(np.abs(sol.rho - rho_ref))),
                max_diff_godunov_closed=float(np.max(np.abs(sol_c.rho - rho_ref_c))),
                gap_faces_closed=int(sol_c.regime.sum()), mass_balance=sol.mass_balance,
                outflow=float(sol.history["flux_out"].iloc[-1]), outflow_godunov=float(ref.diagnostics.flux_out))


# --- alternating jam front ------------------------------------------------------------------------
def model_fronts(*, members: int, steps: int, seed: int, r0: float = FRONT_R0,
                 progress: Progress | None = None) -> dict[str, list[pd.DataFrame]]:
    """R(t) (shell units, t in dr/v0, every step) of the stochastic shell model (``members`` runs), the
    mean-field shell model and the switched solver (mean_field and lwr particle fluxes, h = step = dr)
    at r0/dr = ``r0``, Q_in = 4, after the open-system burn-in; threshold rho_max/2, one sparse shell
    bridged, counts smoothed over FRONT_SMOOTH steps."""
    progress = progress or silent()
    sm = int(round(FRONT_SMOOTH))
    out: dict[str, list[pd.DataFrame]] = {"stochastic shell model": []}
    geo = S.shell_geometry(r0, S.default_n_shells(r0))
    area, r_in = geo["area"].to_numpy()[1:], geo["r"].to_numpy()[1:]
    for i in range(members):
        res = S.run(r0_over_dr=r0, steps=steps, seed=S.member_seed(seed + 1, r0, i), record_occupancy=True)
        t = res.params["burn_in"] + np.arange(1, steps + 1)
        out["stochastic shell model"].append(front_from_counts(t, res.occupancy[:, 1:], area, r_in,
                                                               threshold=FRONT_THRESHOLD, smooth=sm))
        progress((i + 1) / (members + 3), f"fronts: shell model member {i + 1}")
    mf = MF.run(r0_over_dr=r0, steps=steps, record_every=1)
    out["mean-field shell model"] = [front_from_counts(mf.times, mf.occupancy[:, 1:], area, r_in,
                                                       threshold=FRONT_THRESHOLD, smooth=sm)]
    n = S.default_n_shells(r0)
    burn = S.default_burn_in(n, r0)
    for particle in ("mean_field", "lwr"):
        g = Grid.polar(r0, r0 + n, n)
        sol = G.solve_switched(g, np.zeros(n), np.arange(burn, burn + steps + 1, 1.0), step=1.0,
                               particle=particle, Q_in=4.0)
        out[f"switched solver ({particle})"] = [front_from_counts(sol.times, sol.rho * g.areas, g.areas, g.faces[:-1],
                                                                  threshold=FRONT_THRESHOLD, smooth=sm)]
    progress(1.0, "fronts: models done")
    return out


def crowd_fronts(*, runs: int, seed: int, dr: float = 0.6, progress: Progress | None = None) -> tuple[list, dict]:
    """R(t) of the social-force crowd fed above its door's capacity (the calibration study's set-up,
    :data:`comparison.calibrate.part_crowd.QUEUE`), t in s, R in m, over the inflow period."""
    from comparison.calibrate.part_crowd import QUEUE, queue_starts
    from discrete import social_force as sf

    progress = progress or silent()
    q = QUEUE["quick"]
    out, dens = [], []
    for i, ss in enumerate(np.random.SeedSequence(seed).spawn(runs)):
        rng = np.random.default_rng(ss)
        st = queue_starts(rate=q["rate"], t_in=q["t_in"], width=q["width"], x_entry=q["x_entry"], rng=rng)
        res = sf.run(n_pedestrians=None, starts=st, desired_speed=q["v0"], duration=q["t_in"], seed=int(rng.integers(2**62)),
                     room_width=q["width"], room_depth=q["depth"], door_width=1.0, shell_dr=dr, stop_when_empty=False)
        sh = res.shells
        dt_sh = float(np.median(np.diff(np.unique(sh["t"]))))
        thr = data_threshold(sh)
        dens.append(2 * thr)
        out.append(front_of_shells(sh, thr, int(round(FRONT_SMOOTH * dr / q["v0"] / dt_sh))))
        progress((i + 1) / runs, f"fronts: crowd run {i + 1} of {runs}")
    return out, dict(v0=q["v0"], dr=dr, rho_max=float(np.mean(dens)))


WUPPERTAL = ("wuppertal2018_040_c_56_h-", "wuppertal2018_030_c_56_h0")


def wuppertal_fronts(*, dr: float = 0.5, v0: float = 1.3) -> tuple[list, dict]:
    """R(t) of the Wuppertal 2018 entrance records (a crowd waiting at a 0.5 m bottleneck), t in s, R in m."""
    from comparison.records.record import from_dataset
    from discrete.extraction import shell_occupancies

    out = []
    for name in WUPPERTAL:
        rec = from_dataset(name)
        sh = shell_occupancies(rec.positions, rec.geometry.shells(dr, n_shells=12, particle_radius=0.0))
        dt_sh = float(np.median(np.diff(np.unique(sh["t"]))))
        out.append(front_of_shells(sh, data_threshold(sh), int(round(FRONT_SMOOTH * dr / v0 / dt_sh))))
    return out, dict(v0=v0, dr=dr)


# --- the report section ----------------------------------------------------------------------------
def reproduce(out_dir: Path, *, scale: str = "quick", seed: int = 0, progress: Progress | None = None) -> ReportSection:
    """Gap propagation (issue 19): gap speed, Fig. 2 regimes, dr -> 0, channel switch, front reversals."""
    from figures.gap import draw_gap

    cfg, progress, out = section_start(out_dir, scale=scale, scales=SCALES, progress=progress)
    t_all = time.perf_counter()
    cpu_all = time.process_time()
    walls = {}
    t0 = time.perf_counter()
    speed, curves = gap_speed(members=cfg["speed_members"], steps=cfg["speed_steps"], seed=seed, n_boot=cfg["n_boot"],
                              progress=progress.sub(0.0, 0.15))
    walls["gap_speed"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    reg, prof = regime_comparison(members=cfg["regime_members"], steps=cfg["regime_steps"], seed=seed,
                                  n_boot=cfg["n_boot"], progress=progress.sub(0.15, 0.45))
    walls["regimes"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    conv = convergence_table(cfg["conv_k"])
    ch = channel_check()
    walls["convergence_channel"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    mfronts = model_fronts(members=cfg["front_members"], steps=cfg["front_steps"], seed=seed,
                           progress=progress.sub(0.5, 0.75))
    cf, cinfo = crowd_fronts(runs=cfg["crowd_runs"], seed=seed, progress=progress.sub(0.75, 0.95))
    wf, winfo = wuppertal_fronts()
    fronts = {k: (v, 1.0, 1.0) for k, v in mfronts.items()}
    fronts["crowd fed above capacity"] = (cf, cinfo["dr"], cinfo["v0"])
    fronts["Wuppertal 2018 records"] = (wf, winfo["dr"], winfo["v0"])
    rev = reversal_table(fronts, n_boot=cfg["n_boot"], seed=seed)
    walls["fronts"] = time.perf_counter() - t0

    speed.to_csv(out / "gap_speed.csv", index=False)
    curves.to_csv(out / "gap_speed_curves.csv", index=False)
    reg.to_csv(out / "gap_regimes.csv", index=False)
    prof.to_csv(out / "gap_regime_profiles.csv", index=False)
    conv.to_csv(out / "gap_convergence.csv", index=False)
    rev.to_csv(out / "gap_front_reversals.csv", index=False)
    fr_rows = []
    for name, (recs, dr, v0) in fronts.items():
        recs0 = recs[:1] if len(recs) else []
        for fr in recs0:
            fr_rows.append(pd.DataFrame({"system": name, "t": fr["t"] - fr["t"].iloc[0], "R": fr["R"], "dr": dr, "v0": v0}))
    fr_tab = pd.concat(fr_rows, ignore_index=True)
    fr_tab.to_csv(out / "gap_fronts.csv", index=False)
    draw_gap(speed, curves, reg, fr_tab, rev, out / "gap.png")
    files = ["gap_speed.csv", "gap_speed_curves.csv", "gap_regimes.csv", "gap_regime_profiles.csv",
             "gap_convergence.csv", "gap_front_reversals.csv", "gap_fronts.csv", "gap.png"]
    wall = time.perf_counter() - t_all
    cpu = time.process_time() - cpu_all

    return gap_section(cfg=cfg, ch=ch, conv=conv, cpu=cpu, files=files, reg=reg, rev=rev, speed=speed, wall=wall, walls=walls)


def front_of_shells(shells: pd.DataFrame, threshold: float, smooth: int) -> pd.DataFrame:
    from comparison.calibrate.queue import queue_front
    return queue_front(shells, rho_threshold=threshold, max_gap=1, smooth=max(1, smooth))


def front_from_counts(t: np.ndarray, counts: np.ndarray, area: np.ndarray, r_in: np.ndarray, *, threshold: float,
                      max_gap: int = 1, smooth: int = 1) -> pd.DataFrame:
    """:func:`comparison.calibrate.queue.queue_front` on arrays (same definition, tested equal; no long
    table): counts (T, K) of shells 1..K, their areas and inner radii (uniform spacing), times t."""
    n = np.asarray(counts, float)
    if smooth > 1:
        n = pd.DataFrame(n).rolling(smooth, center=True, min_periods=1).mean().to_numpy()
    from comparison.calibrate.queue import front_radius
    dr = float(r_in[1] - r_in[0]) if r_in.size > 1 else 1.0
    return pd.DataFrame({"t": np.asarray(t, float), "R": front_radius(n / area[None, :] >= threshold, r_in, dr, max_gap)})
