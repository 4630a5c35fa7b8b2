"""The same system on both sides (issue 23, item 2): the shell model run on a record's own cells,
with the record's own boundary conditions.

A record (a hopper run, a crowd, a real room) is recorded as shells around its exit: occupancies
``n`` and areas ``area`` every sampling interval dt (:mod:`discrete.extraction`), and passages
through the exit line. The shell model (:func:`continuum.shell_model.run_cells`) is run on

- the record's cells: cell j has the record's mean area A_j of shell j (the accessible or Voronoi
  area, as measured) and capacity C_j = max(1, round(rho_max A_j)) real particles, so one model
  particle is one real particle and no conversion is needed anywhere else (:class:`RecordCells`);
- the record's initial occupancies (clipped to the capacities; the clipped number is reported);
- the record's inflow: the arrivals into the recorded region per interval, N(t + dt) - N(t) + the
  passages in (t, t + dt], N the particles in the cells (:func:`arrivals`);
- eq. ``eleven`` at its physical rate: a particle in the exit cell leaves in dt with probability
  kappa = 2 r0 v_exit dt / A_0 (v_exit the measured exit speed), kappa / lam per substep when the model's
  free speed is lam times the record's (:mod:`comparison.calibrate.units_fit`).

Windows (:func:`passage_window`): the comparison starts at the first passage and ends at the last
(or the record's end); a record drains when its cells hold (almost) nobody at the end (decided
from the data, :func:`drains`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from comparison.calibrate.crossval import passage_times
from comparison.columns import TIME

__all__ = ["check_step", "STEP_TOLERANCE", "RecordCells", "record_cells", "passage_times", "arrivals", "occupancy_at", "passage_window",
           "drains", "law_tables", "simulate", "DRAINED_FRACTION"]

#: a record drains when its cells hold at most this fraction of their largest content at the end
DRAINED_FRACTION = 0.05

#: how far the model's step at the measured units, dr / v_exit, may exceed the sampling interval (the
#: pilot's measurement error of a hopper sampled at its measured dr / v_exit: 10 %, as
#: ``pipeline.DT_MATCH_REL``)
STEP_TOLERANCE = 0.10


def check_step(name: str, *, dt: float, dr: float, v_exit: float) -> None:
    """The shell model runs lam >= 1 substeps of dr / (lam v_exit) per sampling interval, so at the
    measured units (lam = 1) its step dr / v_exit must not exceed the record's sampling interval dt
    (beyond :data:`STEP_TOLERANCE`): a particle would have to move less than one shell per step at
    the free speed the record measured, which the model cannot express. ValueError naming the units."""
    step = dr / v_exit
    if step > dt * (1.0 + STEP_TOLERANCE):
        raise ValueError(f"units: {name}: the model's step dr / v_exit = {dr:.3g} / {v_exit:.3g} = {step:.3g} exceeds "
                         f"the sampling interval dt = {dt:.3g} by {100 * (step / dt - 1):.0f} %; allowed: dr / v_exit <= "
                         f"{1 + STEP_TOLERANCE:g} dt (sample the record every dr / v_exit or more, e.g. a hopper scene "
                         "with --sampling-dt measured)")


@dataclass(frozen=True)
class RecordCells:
    """A record's shells as the shell model's cells.

    ``radius`` r per cell (data units; cell 0 = r0, cell j the inner radius of shell j), ``area`` the
    record's mean area of each shell, ``capacity`` = max(1, round(rho_max area)), ``r0``, ``dr``,
    ``rho_max`` the model's jam density (data units), ``kappa`` the exit cell's leaving probability per
    sampling interval (eq. ``eleven`` at the measured exit speed), ``dt`` the sampling interval."""

    radius: np.ndarray
    area: np.ndarray
    capacity: np.ndarray
    r0: float
    dr: float
    rho_max: float
    kappa: float
    dt: float
    notes: tuple = field(default_factory=tuple)

    @property
    def n_cells(self) -> int:
        return int(self.capacity.size)

    def with_rho_max(self, rho_max: float) -> "RecordCells":
        """The same cells with another jam density (capacities rescaled)."""
        cap = np.maximum(1, np.round(rho_max * self.area)).astype(np.int64)
        return RecordCells(radius=self.radius, area=self.area, capacity=cap, r0=self.r0, dr=self.dr,
                           rho_max=float(rho_max), kappa=self.kappa, dt=self.dt, notes=self.notes)

    def to_dict(self) -> dict:
        return {"radius": self.radius.tolist(), "area": self.area.tolist(), "capacity": self.capacity.tolist(),
                "r0": self.r0, "dr": self.dr, "rho_max": self.rho_max, "kappa": self.kappa, "dt": self.dt,
                "notes": list(self.notes)}


def record_cells(shells: pd.DataFrame, *, r0: float, dr: float, rho_max: float, v_exit: float, dt: float,
                 n_cells: int | None = None) -> RecordCells:
    """The cells of a record's shells table (t, shell, r, n, area): the first ``n_cells`` shells (all
    recorded ones by default), each with its mean area over the samples it was occupied in (every
    sample when never occupied). kappa = 2 r0 v_exit dt / A_0 (eq. ``eleven``: 2 r0 rho_0 v_exit dt of
    the N_0 = rho_0 A_0 particles leave per interval), capped at 1 with a note."""
    for k, v in (("r0", r0), ("dr", dr), ("rho_max", rho_max), ("v_exit", v_exit), ("dt", dt)):
        if not (isinstance(v, (int, float, np.integer, np.floating)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{k}: {v!r}; allowed: a finite number > 0")
    sh = shells
    if "run" in sh.columns:
        sh = sh.drop(columns="run")
    if sh.empty:
        raise ValueError("shells: empty table; need the record's shell occupancies")
    k_all = np.sort(sh["shell"].unique()).astype(int)
    if n_cells is None:
        n_cells = int(k_all.max()) + 1
    if not (isinstance(n_cells, (int, np.integer)) and 2 <= n_cells <= k_all.max() + 1):
        raise ValueError(f"n_cells: {n_cells!r}; allowed: an integer in [2, {int(k_all.max()) + 1}] (recorded shells + 1)")
    sh = sh[sh["shell"] < n_cells]
    occ = sh[sh["n"] > 0]
    a_occ = occ.groupby("shell")["area"].mean()
    a_all = sh.groupby("shell")["area"].mean()
    area = a_occ.reindex(range(n_cells)).fillna(a_all.reindex(range(n_cells))).to_numpy(float)
    radius = sh.groupby("shell")["r"].first().reindex(range(n_cells)).to_numpy(float)
    if not np.all(np.isfinite(area) & (area > 0)):
        raise ValueError("shells: a cell without a positive area; the shells table must hold every shell 0..n_cells-1")
    cap = np.maximum(1, np.round(rho_max * area)).astype(np.int64)
    kappa = 2.0 * r0 * v_exit * dt / area[0]
    notes = []
    if kappa > 1:
        notes.append(f"eq. eleven's exit fraction per interval 2 r0 v_exit dt / A0 = {kappa:.3g} > 1: the exit cell "
                     "empties within one interval (capped at 1 per substep)")
    return RecordCells(radius=radius, area=area, capacity=cap, r0=float(r0), dr=float(dr), rho_max=float(rho_max),
                       kappa=float(kappa), dt=float(dt), notes=tuple(notes))


def _totals(shells: pd.DataFrame, n_cells: int) -> pd.Series:
    s = shells[shells["shell"] < n_cells]
    return s.groupby(TIME)["n"].sum().sort_index()


def arrivals(shells: pd.DataFrame, passages: np.ndarray, *, n_cells: int) -> tuple[np.ndarray, np.ndarray, int]:
    """The record's inflow into its first ``n_cells`` cells per sampling interval: arrivals_i =
    N(t_{i+1}) - N(t_i) + the passages in (t_i, t_{i+1}] (N the particles in the cells). Returns
    (sample times t_0..t_m, arrivals per interval (m), how many negative values were set to 0: particles
    leaving the region upstream, which the model does not have)."""
    tot = _totals(shells, n_cells)
    t = tot.index.to_numpy(float)
    if t.size < 2:
        raise ValueError(f"shells: {t.size} sample times; the inflow needs at least 2")
    e = np.sort(np.asarray(passages, float))
    out = np.searchsorted(e, t[1:], side="right") - np.searchsorted(e, t[:-1], side="right")
    a = np.diff(tot.to_numpy(float)) + out
    neg = int((a < 0).sum())
    return t, np.maximum(a, 0).astype(np.int64), neg


def occupancy_at(shells: pd.DataFrame, t: float, *, n_cells: int) -> np.ndarray:
    """Occupancy of cells 0..n_cells-1 at the sample time nearest to ``t``."""
    ts = np.unique(shells[TIME].to_numpy(float))
    tt = ts[np.argmin(np.abs(ts - t))]
    s = shells[(shells[TIME] == tt) & (shells["shell"] < n_cells)].groupby("shell")["n"].sum()
    return s.reindex(range(n_cells), fill_value=0).to_numpy(float)


def passage_window(passages: np.ndarray, sample_times: np.ndarray, *, t_start: float | None = None) -> tuple[float, float]:
    """The comparison window on the record's sample clock: from the last sample at or before the first
    passage (after ``t_start``) to the first sample at or after the last passage, or the record's end.
    ValueError naming the window when it holds no passage."""
    ts = np.sort(np.asarray(sample_times, float))
    e = np.sort(np.asarray(passages, float))
    if t_start is not None:
        e = e[e >= t_start]
    e = e[(e > ts[0]) & (e <= ts[-1])]
    if e.size == 0:
        raise ValueError(f"window: no passage between the record's first and last sample ({ts[0]:g} .. {ts[-1]:g}); "
                         "nothing to compare")
    a = ts[max(0, np.searchsorted(ts, e[0], side="left") - 1)]
    b = ts[min(ts.size - 1, np.searchsorted(ts, e[-1], side="left"))]
    return float(a), float(b)


def drains(shells: pd.DataFrame, *, n_cells: int, fraction: float = DRAINED_FRACTION) -> bool:
    """Whether the record drains: its cells hold at most ``fraction`` of their largest content at the end."""
    tot = _totals(shells, n_cells)
    return bool(tot.iloc[-1] <= fraction * max(tot.max(), 1))


class LawUndefinedError(ValueError):
    """A fitted law gives no probability at a record's cell (e.g. the paper's eq. ``p`` with
    gamma < dr / r at a radius smaller than any the law was fitted on: a negative jam term)."""


def law_tables(cells: RecordCells, p_of) -> list[np.ndarray]:
    """p per cell at every occupancy 0..C_j for :func:`continuum.shell_model.run_cells`: ``p_of(fill,
    r_over_dr, r_over_r0)`` (a fitted law, e.g. :meth:`comparison.calibrate.units_fit.UnitsFit.p`) at
    fill = N / C_j and the cell's radius. :class:`LawUndefinedError` where the law gives NaN."""
    out = []
    for j, c in enumerate(cells.capacity):
        fill = np.arange(c + 1) / c
        with np.errstate(invalid="ignore", divide="ignore"):
            p = np.asarray(p_of(fill, cells.radius[j] / cells.dr, cells.radius[j] / cells.r0), float) * np.ones(c + 1)
        if not np.all(np.isfinite(p) | (p == np.inf)) or np.any(np.isnan(p)):
            raise LawUndefinedError(f"the law gives no probability at cell {j} (r/dr = {cells.radius[j] / cells.dr:.3g}, "
                                    f"{int(np.isnan(p).sum())} of {c + 1} occupancies): outside the radii it was "
                                    "fitted on")
        out.append(np.clip(p, 0.0, 1.0))
    return out


def simulate(cells: RecordCells, p_of, *, lam: float, steps: int, members: int, seed, initial_occupancy=None,
             arrivals=None, record_transitions: bool = False):
    """``members`` runs of the shell model on ``cells`` (:func:`continuum.shell_model.run_cells`), ``lam``
    substeps per interval, exits at kappa / lam per substep; returns (runs, clipped particles of the
    initial occupancy)."""
    from continuum.shell_model import run_cells

    x0 = None
    clipped = 0
    if initial_occupancy is not None:
        raw = np.round(np.asarray(initial_occupancy, float)).astype(np.int64)
        x0 = np.minimum(raw, cells.capacity)
        clipped = int((raw - x0).sum())
    tabs = law_tables(cells, p_of)
    ef = min(1.0, cells.kappa / lam)
    runs = [run_cells(capacity=cells.capacity, p_table=tabs, exit_fraction_per_substep=ef, substeps=lam, steps=steps,
                      seed=np.random.SeedSequence(seed, spawn_key=(i,)), initial_occupancy=x0, arrivals=arrivals,
                      record_transitions=record_transitions)
            for i in range(members)]
    return runs, clipped


# ---------------------------------------------------------------------------------------------
# a record prepared for the cells' shell model: one place where a Record becomes cells and BCs
# ---------------------------------------------------------------------------------------------

@dataclass
class CellsRecord:
    """A record on its sampling clock, ready for the shell model on its own cells.

    ``name`` (e.g. ``hopper D=6 seed 1``), ``group`` (what a leave-one-out holds out together: a
    width, a room), ``kind`` (``grains``/``pedestrians``); ``transitions`` (the extraction's columns
    plus ``rho_meas``, ``r0``, ``dr``: :func:`comparison.calibrate.units_fit.units_table`),
    ``shells`` (t, shell, r, n, area), ``passages`` (exit-line crossing times), the units ``dt``
    (sampling interval), ``dr``, ``r0``, ``rho_max`` (measured), ``v_exit`` (measured exit speed,
    eq. ``eleven``), ``time_unit`` (``s`` or ``sqrt(d/g)``), ``n_cells`` (the cells the model gets:
    shell 0 to the outermost shell below the free surface, :func:`dense_cells`), ``window`` (t_a, t_b)
    on the sample clock (:func:`passage_window`), ``drains`` (decided from the data)."""

    name: str
    group: str
    kind: str
    transitions: pd.DataFrame
    shells: pd.DataFrame
    passages: np.ndarray
    dt: float
    dr: float
    r0: float
    rho_max: float
    v_exit: float
    n_cells: int
    window: tuple
    drains: bool
    time_unit: str = "s"
    notes: list = field(default_factory=list)

    def cells(self, rho_fac: float = 1.0) -> RecordCells:
        """The model's cells with rho_max = rho_fac x the measured one."""
        sh = self.shells[(self.shells[TIME] >= self.window[0]) & (self.shells[TIME] <= self.window[1])]
        return record_cells(sh, r0=self.r0, dr=self.dr, rho_max=self.rho_max * rho_fac, v_exit=self.v_exit,
                            dt=self.dt, n_cells=self.n_cells)

    def boundary(self) -> tuple[np.ndarray, np.ndarray, int]:
        """(initial occupancy at the window's start, arrivals per interval in the window, negative
        arrivals set to 0)."""
        sh = self.shells[(self.shells[TIME] >= self.window[0] - 1e-9) & (self.shells[TIME] <= self.window[1] + 1e-9)]
        t, arr, neg = arrivals(sh, self.passages, n_cells=self.n_cells)
        return occupancy_at(sh, t[0], n_cells=self.n_cells), arr, neg

    def observed(self) -> np.ndarray:
        """Passages per interval over the window (the record on the model's clock)."""
        ts = np.unique(self.shells[TIME].to_numpy(float))
        ts = ts[(ts >= self.window[0] - 1e-9) & (ts <= self.window[1] + 1e-9)]
        e = np.sort(self.passages)
        return (np.searchsorted(e, ts[1:], side="right") - np.searchsorted(e, ts[:-1], side="right")).astype(float)

    def table(self) -> pd.DataFrame:
        """The transitions of the window's cells (shells 1 .. n_cells - 1) with the units columns."""
        tr = self.transitions
        tr = tr[(tr[TIME] >= self.window[0] - 1e-9) & (tr[TIME] < self.window[1] - 1e-9) & (tr["shell"] < self.n_cells)]
        return tr.assign(record=self.name, group=self.group)


def dense_cells(shells: pd.DataFrame, rho_max: float, *, fill: float = 0.9, min_cells: int = 3) -> int:
    """Cells of a silo below its free surface: shell 0 up to (not including) the first shell >= 2 whose
    time-mean density is below ``fill`` rho_max (the pile's top; above it grains fall freely and the
    shells are cut by the side walls), at least ``min_cells``; all recorded shells when none is."""
    g = shells.groupby("shell").agg(n=("n", "sum"), a=("area", "sum"))
    m = (g["n"] / g["a"]) / rho_max
    low = [int(k) for k in m.index if k >= 2 and m[k] < fill]
    n = min(low) if low else int(m.index.max()) + 1
    return max(min_cells, n)


def from_hopper(run: dict, *, name: str, group: str, transient: float | None = None) -> CellsRecord:
    """A hopper run (:func:`comparison.calibrate.pipeline.hopper_record_run`'s dict: params, events,
    shells, transitions, flow_rate, diagnostics) as a :class:`CellsRecord`: dt = its sampling
    interval, dr = d, rho_max = the pile's bulk Voronoi density (else the densest shell, noted),
    v_exit = W / (D rho_0) (eq. ``eleven``'s exit flow), passages at the orifice line, after the
    transient."""
    from comparison.calibrate.measure import hopper_bulk, hopper_units

    p = run["params"]
    D, dr, dt = float(p["orifice_width"]), float(p["dr"]), float(p["dt_s"])
    t0 = float(p["transient"] if transient is None else transient)
    sh = run["shells"][run["shells"][TIME] >= t0 - 1e-9]
    tr = run["transitions"][run["transitions"][TIME] >= t0 - 1e-9]
    u, info = hopper_units(sh, flow_rate=float(run["flow_rate"]), orifice_width=D, dr=dr, dt_s=dt,
                           bulk=hopper_bulk([run]))
    notes = [f"{name}: rho_max {u.rho_max:.4g} ({u.method['rho_max']}), v_exit {u.v_free:.4g} = W/(D rho_0)"]
    if not (math.isfinite(u.v_free) and u.v_free > 0):
        raise ValueError(f"{name}: no outflow after the transient (W = {run['flow_rate']:g}); v_exit cannot be measured")
    check_step(name, dt=dt, dr=dr, v_exit=float(u.v_free))
    pas = passage_times(run["events"])
    pas = pas[pas >= t0]
    nc = dense_cells(sh, u.rho_max)
    ts = np.unique(sh[TIME].to_numpy(float))
    win = passage_window(pas, ts)
    from comparison.calibrate.units_fit import units_table

    return CellsRecord(name=name, group=group, kind="grains", transitions=units_table(tr, rho_max=u.rho_max, r0=D / 2,
                                                                                        dr=dr),
                       shells=sh, passages=pas, dt=dt, dr=dr, r0=D / 2, rho_max=float(u.rho_max), v_exit=float(u.v_free),
                       n_cells=nc, window=win, drains=drains(sh, n_cells=nc), time_unit="sqrt(d/g)", notes=notes)


def from_positions_record(record, *, name: str | None = None, group: str | None = None, units=None,
                          use_domain: bool = True) -> CellsRecord:
    """A position :class:`comparison.records.record.Record` (a crowd, a real room, a user's file) as a
    :class:`CellsRecord` (:func:`from_positions`, with the Record's geometry)."""
    g = record.geometry
    if record.positions is None or len(record.positions) == 0:
        raise ValueError(f"{record.source}: no positions; a position record is needed here")
    return from_positions(name or record.source, record.positions, record.events, center=g.center, inward=g.inward,
                          r0=g.r0, domain=g.domain if use_domain else None, units=units, group=group,
                          kind=record.kind, r_extent=record.extent())


def from_positions(name: str, pos: pd.DataFrame, ev: pd.DataFrame, *, center, inward, r0: float, domain=None,
                   units=None, group: str | None = None, kind: str = "pedestrians",
                   r_extent: float | None = None) -> CellsRecord:
    """Positions (t, particle, x, y) and exit-line passages (particle, t) of one record as a
    :class:`CellsRecord`: units measured (body size dr, free speed v_exit past the exit line, rho_max
    from interior Voronoi cells, dt = dr / v_exit: :func:`comparison.calibrate.pipeline.measure_crowd_units`)
    unless given; shells out to the crowd's extent, cut by ``domain``; positions sampled every dt.
    ValueError naming what is missing: too few samples, or a window without a passage."""
    from comparison.calibrate.measure import measure_crowd_units, sampling
    from comparison.calibrate.units_fit import units_table
    from comparison.records.record import CROWD_DENSITY, crowd_extent, shell_geometry
    from discrete.extraction import shell_occupancies, shell_transitions

    if r_extent is None:
        r_extent = crowd_extent(pos, center=center, inward=inward)
    if units is None:
        units = measure_crowd_units(pos, center=center, inward=inward, r0=r0, r_extent=r_extent, domain=domain)
    geo = shell_geometry(center, inward, r0, units.dr, r_extent=r_extent, domain=domain, density=CROWD_DENSITY)
    times, dt_eff = sampling(pos, units.dt)
    check_step(name, dt=float(dt_eff), dr=float(units.dr), v_exit=float(units.v_free))
    if times.size < 3:
        raise ValueError(f"inflow: {name}: {times.size} samples at dt = {units.dt:.3g}; the arrivals through the "
                         "outermost shell need at least 3")
    tr = shell_transitions(pos, geo, events=ev, dt_sample=units.dt)
    sh = shell_occupancies(pos[pos[TIME].isin(times)], geo)
    pas = ev[TIME].to_numpy(float)
    win = passage_window(pas, times)
    nc = geo.n_shells + 1
    return CellsRecord(name=name, group=group or name, kind=kind,
                       transitions=units_table(tr, rho_max=units.rho_max, r0=r0, dr=units.dr), shells=sh, passages=pas,
                       dt=float(dt_eff), dr=float(units.dr), r0=float(r0), rho_max=float(units.rho_max),
                       v_exit=float(units.v_free), n_cells=nc, window=win, drains=drains(sh, n_cells=nc),
                       time_unit="s" if kind == "pedestrians" else "time unit",
                       notes=[f"{name}: dr {units.dr:.3g}, dt {dt_eff:.3g}, v_exit {units.v_free:.3g}, rho_max "
                              f"{units.rho_max:.3g} ({units.method.get('rho_max', '')})"])
