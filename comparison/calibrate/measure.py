"""Delta r, Delta t and rho_max of a discrete model or an experiment, measured from its positions.

The shell model has three scales the paper takes as given (text before eq. ``min``): the shell
thickness Delta r ("for example, the particle diameter"), the step Delta t = Delta r / v0 (v0 the
free speed) and the maximum density rho_max. For a discrete record they are measured:

- **Delta r = body size**: the median nearest-neighbour distance between particles upstream of the
  exit, within ``r_near`` of it, over the sampled frames whose local density is in the top
  ``dense_quantile`` (contacts, so a centre-to-centre distance of about one diameter). For the
  hopper the disks' mean diameter is known by construction (d = 1); the measurement is a check.
- **rho_max** (issue 14): :func:`rho_max_bulk_voronoi`, the bulk density of the packing from the
  Voronoi cells of the particles at least ``margin`` (3 body sizes) from every wall and from the
  packing's free edges, so that no layer at a wall and no counting peak of a thin shell can set
  it; with its spread over frames. Hopper: every frame of the static/slowly moving pile
  (``top = 1``); crowd and real data: the densest ``top`` = 10 % of the frames (the jam). The
  former measurements remain as fallbacks when too few interior cells exist:
  :func:`rho_max_from_shells` (a high percentile of shell densities) and
  :func:`rho_max_static_pile` (the largest time-averaged shell density, which picks a layer: on
  a static triangular packing a thin shell reads up to 5-8 % above the bulk, docs/tables.md).
- **v0 = free exit speed**: the median speed of particles just downstream of the exit line (0 <
  distance past the line < ``exit_window``), from finite differences of consecutive frames; there
  the flow is no longer hindered (pedestrians walk at their free speed, disks fall freely).
- **Delta t = Delta r / v0**.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

__all__ = ["hopper_dt_measured", "hopper_bulk", "hopper_units", "crowd_rho_max", "measure_crowd_units", "sampling",
           "Units", "BulkDensity", "body_size", "free_speed", "rho_max_from_shells", "rho_max_static_pile",
           "rho_max_bulk_voronoi", "bulk_from_frames", "measure_units"]


@dataclass(frozen=True)
class Units:
    """Measured scales (data units): ``dr`` (body size), ``v_free``, ``dt`` = dr / v_free, ``rho_max``
    and the numbers behind them (``n_pairs`` NN distances, ``n_speeds``, ``n_shell_rows``)."""

    dr: float
    v_free: float
    dt: float
    rho_max: float
    n_pairs: int
    n_speeds: int
    n_shell_rows: int
    method: dict

    def to_dict(self) -> dict:
        return asdict(self)

    def scaled(self, *, dr: float = 1.0, dt: float = 1.0, rho_max: float = 1.0) -> "Units":
        """The same units with dr, dt, rho_max multiplied by the factors (sensitivity tables)."""
        return Units(self.dr * dr, self.dr * dr / (self.dt * dt), self.dt * dt, self.rho_max * rho_max,
                     self.n_pairs, self.n_speeds, self.n_shell_rows, dict(self.method))


def _upstream(df: pd.DataFrame, center, inward):
    dx = df["x"].to_numpy() - center[0]
    dy = df["y"].to_numpy() - center[1]
    along = dx * inward[0] + dy * inward[1]
    return along, np.hypot(dx, dy)


def body_size(positions: pd.DataFrame, *, center, inward, r_near: float, dense_quantile: float = 0.25,
              max_frames: int = 400) -> tuple[float, int]:
    """Median nearest-neighbour distance upstream within ``r_near`` of the exit, over the densest
    ``dense_quantile`` of the sampled frames (frames with >= 3 such particles); (value, pairs)."""
    along, r = _upstream(positions, center, inward)
    sel = positions[(along <= 0) & (r < r_near)]
    if sel.empty:
        raise ValueError("positions: no particle upstream within r_near of the exit; cannot measure the body size")
    frames = np.unique(sel["t"].to_numpy())
    if frames.size > max_frames:
        frames = frames[np.linspace(0, frames.size - 1, max_frames).astype(int)]
    counts, nn = [], []
    for t, g in sel[sel["t"].isin(frames)].groupby("t", sort=True):
        if len(g) < 3:
            continue
        xy = g[["x", "y"]].to_numpy()
        d, _ = cKDTree(xy).query(xy, k=2)
        counts.append(len(g))
        nn.append(d[:, 1])
    if not nn:
        raise ValueError("positions: no frame with >= 3 particles near the exit; cannot measure the body size")
    counts = np.asarray(counts)
    cut = np.quantile(counts, 1.0 - dense_quantile)
    dist = np.concatenate([v for v, c in zip(nn, counts) if c >= cut])
    return float(np.median(dist)), int(dist.size)


def free_speed(positions: pd.DataFrame, *, center, inward, exit_window: float) -> tuple[float, int]:
    """Median speed just past the exit line (0 < distance past it < ``exit_window``); (value, n)."""
    df = positions.sort_values(["particle", "t"], kind="stable")
    pid = df["particle"].to_numpy()
    t = df["t"].to_numpy()
    x, y = df["x"].to_numpy(), df["y"].to_numpy()
    same = (pid[1:] == pid[:-1]) & (np.diff(t) > 0)
    v = np.hypot(np.diff(x), np.diff(y)) / np.where(same, np.diff(t), 1.0)
    along = (0.5 * (x[1:] + x[:-1]) - center[0]) * inward[0] + (0.5 * (y[1:] + y[:-1]) - center[1]) * inward[1]
    ok = same & (along > 0) & (along < exit_window)
    if ok.sum() < 5:
        raise ValueError(f"positions: only {int(ok.sum())} movements within exit_window = {exit_window:g} past "
                         "the exit line; cannot measure the free exit speed")
    return float(np.median(v[ok])), int(ok.sum())


def rho_max_from_shells(shells: pd.DataFrame, *, percentile: float = 95.0, min_count: int = 2) -> tuple[float, int]:
    """The ``percentile`` of n/area over shell rows with shell >= 1 and n >= ``min_count``; (value, rows)."""
    if not 50.0 <= percentile <= 100.0:
        raise ValueError(f"percentile: {percentile!r}; allowed: a number in [50, 100]")
    s = shells[(shells["shell"] >= 1) & (shells["n"] >= min_count)]
    if s.empty:
        raise ValueError(f"shells: no shell >= 1 with n >= {min_count}; cannot measure rho_max")
    rho = s["n"].to_numpy(float) / s["area"].to_numpy(float)
    return float(np.percentile(rho, percentile)), int(rho.size)


def rho_max_static_pile(shells: pd.DataFrame, *, min_shell: int = 1) -> tuple[float, int]:
    """Packing density of the pile: the largest time-averaged shell density (sum n / sum area over
    the samples) among shells >= ``min_shell``; (value, shell).

    Near the orifice the pile dilates (it flows), near its free surface the shells are partly
    empty; in between the time-averaged density has a plateau, the packing of the (nearly static)
    pile far from the orifice. Its maximum is that plateau (measured on the D = 6 silo: shells 6-12
    within 1 % of each other, docs/calibration.md).
    """
    s = shells[shells["shell"] >= min_shell]
    if s.empty or s["n"].sum() == 0:
        raise ValueError(f"shells: no particle in shells >= {min_shell}; no pile to measure")
    g = s.groupby("shell").agg(n=("n", "sum"), area=("area", "sum"))
    rho = g["n"] / g["area"]
    return float(rho.max()), int(rho.idxmax())


@dataclass(frozen=True)
class BulkDensity:
    """rho_max from interior Voronoi cells: ``value`` (mean over the kept frames of cells / area),
    ``spread`` (their standard deviation), ``n`` (interior cells, summed over the kept frames),
    ``interval`` (2.5 and 97.5 % quantiles over the kept frames), ``n_frames`` kept, ``method``.
    Unpacks as (value, spread, n)."""

    value: float
    spread: float
    n: int
    interval: tuple[float, float]
    n_frames: int
    method: str

    def __iter__(self):
        return iter((self.value, self.spread, self.n))

    def to_dict(self) -> dict:
        return asdict(self)


def bulk_from_frames(cells, areas, *, top: float = 1.0, method: str = "") -> BulkDensity:
    """Combine per-frame interior cells and areas: the densest ``top`` fraction of the frames,
    their mean density, standard deviation and 95 % range."""
    if not 0.0 < top <= 1.0:
        raise ValueError(f"top: {top!r}; allowed: a fraction in (0, 1]")
    c = np.asarray(cells, dtype=float)
    a = np.asarray(areas, dtype=float)
    ok = (c > 0) & (a > 0)
    if not ok.any():
        raise ValueError("bulk: no frame with interior cells; cannot measure rho_max from Voronoi cells")
    rho = np.sort(c[ok] / a[ok])[::-1]
    k = max(1, int(math.ceil(top * rho.size)))
    keep = rho[:k]
    idx = np.argsort(c[ok] / a[ok])[::-1][:k]
    return BulkDensity(value=float(keep.mean()), spread=float(keep.std(ddof=1)) if k > 1 else 0.0,
                       n=int(c[ok][idx].sum()),
                       interval=(float(np.quantile(keep, 0.025)), float(np.quantile(keep, 0.975))), n_frames=int(k),
                       method=method)


def rho_max_bulk_voronoi(positions: pd.DataFrame, *, domain=None, walls=None, margin: float = 3.0,
                         top: float = 1.0, min_cells: int = 20, max_frames: int = 60,
                         edge_factor: float = 2.0) -> BulkDensity:
    """rho_max = the bulk density of the packing from Voronoi cells away from walls and free edges.

    ``positions`` (``t, x, y``); per frame (at most ``max_frames``, evenly spread) the points
    inside ``domain`` (a polygon, if given) are tessellated, and the cells of the points at least
    ``margin`` from every wall (``walls`` segments; default: every edge of ``domain``, the exit
    included) and from every free-edge point (a cell above ``edge_factor`` x the median) give the
    frame's density cells / area (:func:`discrete.extraction.bulk_frame_density`). Frames with
    fewer than ``min_cells`` interior cells are skipped; the densest ``top`` fraction of the rest
    is averaged (:func:`bulk_from_frames`). A ValueError when no frame has enough interior cells
    (the caller falls back to the shell measurements and says so).
    """
    import shapely

    from discrete.extraction import bulk_frame_density

    for c in ("t", "x", "y"):
        if c not in positions.columns:
            raise ValueError(f"positions: missing column {c!r}; expected at least ['t', 'x', 'y']")
    if not (isinstance(min_cells, (int, np.integer)) and min_cells >= 1):
        raise ValueError(f"min_cells: {min_cells!r}; allowed: an integer >= 1")
    if walls is None and domain is not None:
        walls = shapely.LinearRing(np.asarray(domain, dtype=float))
    poly = shapely.Polygon(np.asarray(domain, dtype=float)) if domain is not None else None
    frames = np.unique(positions["t"].to_numpy())
    if frames.size > max_frames:
        frames = frames[np.linspace(0, frames.size - 1, max_frames).astype(int)]
    sel = positions[positions["t"].isin(frames)]
    cells, areas = [], []
    for _, g in sel.groupby("t", sort=True):
        xy = g[["x", "y"]].to_numpy(float)
        if poly is not None:
            xy = xy[shapely.contains_xy(poly, xy[:, 0], xy[:, 1])]
        if len(xy) < 4:
            continue
        nc, a = bulk_frame_density(xy, walls=walls, margin=margin, edge_factor=edge_factor)
        if nc >= min_cells:
            cells.append(nc)
            areas.append(a)
    if not cells:
        raise ValueError(f"positions: no frame with >= {min_cells} Voronoi cells {margin:g} from every wall and "
                         "free edge; cannot measure the bulk density")
    return bulk_from_frames(cells, areas, top=top,
                            method=f"interior Voronoi cells >= {margin:g} from walls and free edges, densest "
                                   f"{top:.0%} of {len(cells)} frames")


def measure_units(positions: pd.DataFrame, shells: pd.DataFrame, *, center, inward, r_near: float,
                  exit_window: float, percentile: float = 95.0, dr: float | None = None,
                  rho_max: float | None = None) -> Units:
    """Measure Delta r, v0, Delta t = Delta r / v0 and rho_max (module docstring).

    ``dr`` or ``rho_max`` given: used instead of the measurement (e.g. a hopper's known mean
    diameter, or the static-pile density), recorded in ``method``.
    """
    method = {}
    if dr is None:
        dr, n_pairs = body_size(positions, center=center, inward=inward, r_near=r_near)
        method["dr"] = "median nearest-neighbour distance near the exit, densest quarter of frames"
    else:
        n_pairs = 0
        method["dr"] = "given"
    v, n_v = free_speed(positions, center=center, inward=inward, exit_window=exit_window)
    method["v_free"] = f"median speed within {exit_window:g} past the exit line"
    if rho_max is None:
        rho_max, n_s = rho_max_from_shells(shells, percentile=percentile)
        method["rho_max"] = f"{percentile:g}th percentile of shell densities (shells >= 1, n >= 2)"
    else:
        n_s = 0
        method["rho_max"] = "given"
    if not (math.isfinite(dr) and dr > 0 and math.isfinite(v) and v > 0 and rho_max > 0):
        raise ValueError(f"measure_units: non-positive scale (dr={dr}, v_free={v}, rho_max={rho_max})")
    return Units(dr=float(dr), v_free=float(v), dt=float(dr / v), rho_max=float(rho_max), n_pairs=n_pairs,
                 n_speeds=n_v, n_shell_rows=n_s, method=method)


# ---------------------------------------------------------------------------------------------
# units of a record (moved from pipeline.py: the cells data path needs them below the pipelines)
# ---------------------------------------------------------------------------------------------

def hopper_dt_measured(shells: pd.DataFrame, *, flow_rate: float, orifice_width: float, dr: float) -> tuple[float, float]:
    """Measured Delta t = dr / v0 of a hopper record and rho_0: v0 = W / (D rho_0) from eq. ``eleven``'s
    exit flow Q = 2 r0 rho_0 v0, rho_0 the time-mean density of the exit half-disc (shell 0)."""
    s0 = shells[shells["shell"] == 0]
    rho0 = float(s0["n"].sum() / s0["area"].sum()) if len(s0) and s0["area"].sum() > 0 else 0.0
    v0 = flow_rate / (orifice_width * rho0) if rho0 > 0 else math.nan
    return (float(dr / v0) if v0 > 0 else math.nan), rho0




def hopper_bulk(records: list[dict]):
    """The pile's bulk density pooled over hopper records (their diagnostics ``rho_bulk*``, interior
    Voronoi cells >= 3 d from every wall, :meth:`discrete.extraction.ShellRecorder.bulk_summary`):
    :class:`comparison.calibrate.measure.BulkDensity`, or None when no record measured one."""
    rows = [r["diagnostics"] for r in records if r.get("diagnostics", {}).get("rho_bulk_frames", 0) > 0
            and math.isfinite(r["diagnostics"].get("rho_bulk", math.nan))]
    if not rows:
        return None
    f = np.array([d["rho_bulk_frames"] for d in rows], float)
    m = np.array([d["rho_bulk"] for d in rows], float)
    sd = np.array([d["rho_bulk_sd"] if math.isfinite(d.get("rho_bulk_sd", math.nan)) else 0.0 for d in rows])
    mean = float(np.average(m, weights=f))
    # pooled spread over every measured frame: within-record variance plus the records' scatter
    var = float(np.sum((f - 1) * sd ** 2 + f * (m - mean) ** 2) / max(f.sum() - 1, 1))
    half = 1.96 * math.sqrt(var)
    return BulkDensity(value=mean, spread=math.sqrt(var), n=int(sum(d["rho_bulk_cells"] for d in rows)),
                       interval=(mean - half, mean + half), n_frames=int(f.sum()),
                       method="interior Voronoi cells >= 3 d from walls and the free surface, every 8th sample")




def hopper_units(shells: pd.DataFrame, *, flow_rate: float, orifice_width: float, dr: float, dt_s: float,
                 bulk=None) -> tuple[Units, dict]:
    """Units of a hopper record: dr = the shells' thickness (the disks' mean diameter, d = 1 by
    construction), rho_max = the pile's bulk density from interior Voronoi cells (``bulk``, from
    :func:`hopper_bulk`; issue 14: a layer at a wall or a thin shell's counting peak cannot set it),
    else, with a note, the densest time-averaged shell (:func:`rho_max_static_pile`); the free
    exit speed from eq. ``eleven``'s outflow Q = 2 r0 rho_0 v0, v0 = W / (D rho_0) with rho_0 the
    time-mean density of the exit half-disc, and Delta t = the sampling interval ``dt_s`` of the
    transitions (the shell model's step must be the interval the moves were counted over;
    :func:`hopper_records_at_measured_dt` makes ``dt_s`` the measured dr / v0); the measured dr / v0
    is returned in the dict to compare with it."""
    rho_pile, shell_at = rho_max_static_pile(shells)
    if bulk is not None and math.isfinite(bulk.value) and bulk.value > 0:
        rho_max = float(bulk.value)
        how = (f"bulk density of the pile: interior Voronoi cells >= 3 d from every wall ({bulk.n_frames} frames, "
               f"{bulk.n} cells, sd {bulk.spread:.2g})")
    else:
        rho_max = rho_pile
        how = (f"densest time-averaged shell ({shell_at}): fallback, no interior Voronoi cells measured "
               "(record_shells off or a pile thinner than 6 d)")
    dt_meas, rho0 = hopper_dt_measured(shells, flow_rate=flow_rate, orifice_width=orifice_width, dr=dr)
    v0 = dr / dt_meas if dt_meas > 0 else math.nan
    s0 = shells[shells["shell"] == 0]
    u = Units(dr=float(dr), v_free=float(v0), dt=float(dt_s), rho_max=rho_max, n_pairs=0, n_speeds=int(len(s0)),
              n_shell_rows=int(len(shells)),
              method={"dr": "shell thickness = mean disk diameter (construction)",
                      "v_free": "W / (D rho_0), eq. eleven's exit flow", "rho_max": how,
                      "dt": "sampling interval dt_s of the transitions"})
    info = {"dt_measured": dt_meas, "rho_0": rho0, "pile_shell": shell_at, "rho_max_densest_shell": rho_pile}
    if bulk is not None:
        info.update(rho_max_bulk=bulk.value, rho_max_bulk_sd=bulk.spread, rho_max_bulk_interval=list(bulk.interval),
                    rho_max_bulk_frames=bulk.n_frames)
    return u, info




def crowd_rho_max(pos: pd.DataFrame, *, dr: float, domain=None):
    """rho_max of a crowd or real record: the densest 10 % of the frames' interior Voronoi density,
    cells 2 dr from walls and the crowd's border (:func:`comparison.calibrate.measure.rho_max_bulk_voronoi`);
    None when too few interior cells exist (the caller falls back to the shell percentile)."""
    try:
        return rho_max_bulk_voronoi(pos, domain=domain, margin=2.0 * dr, top=0.1, min_cells=10, max_frames=100)
    except ValueError:
        return None




def measure_crowd_units(pos: pd.DataFrame, *, center, inward, r0: float, r_extent: float, r_near: float = 2.0,
                        exit_window: float = 1.0, domain=None) -> Units:
    """Units of a crowd record: Delta r first (body size), then rho_max on shells of that thickness
    (the shells the fit uses), v0 and Delta t (:func:`comparison.calibrate.measure.measure_units`)."""
    from discrete.extraction import shell_occupancies

    dr, _ = body_size(pos, center=center, inward=inward, r_near=r_near)
    bulk = crowd_rho_max(pos, dr=dr, domain=domain)
    if bulk is not None:
        u = measure_units(pos, pd.DataFrame(), center=center, inward=inward, r_near=r_near, exit_window=exit_window,
                          rho_max=bulk.value)
        u.method["rho_max"] = (f"densest 10 % of the frames ({bulk.n_frames}) by interior Voronoi density (cells >= "
                               f"2 dr from walls and the crowd's border): sd {bulk.spread:.3g}, 95 % range "
                               f"[{bulk.interval[0]:.3g}, {bulk.interval[1]:.3g}], {bulk.n} cells")
        return u
    from comparison.records.record import CROWD_DENSITY, shell_geometry

    probe = shell_geometry(center, inward, r0, dr, r_extent=r_extent, domain=domain, density=CROWD_DENSITY)
    u = measure_units(pos, shell_occupancies(pos, probe), center=center, inward=inward, r_near=r_near,
                      exit_window=exit_window)
    u.method["rho_max"] += " (fallback: fewer than 10 interior Voronoi cells 2 dr from walls in every frame)"
    return u




def sampling(pos: pd.DataFrame, dt: float) -> tuple[np.ndarray, float]:
    """Sample times of a positions table with spacing >= ``dt`` (:func:`discrete.extraction.sample_times`)
    and the effective step, their median spacing (``dt`` with a single sample)."""
    from discrete.extraction import sample_times

    times = sample_times(pos["t"].to_numpy(), dt)
    return times, (float(np.median(np.diff(times))) if times.size > 1 else dt)
