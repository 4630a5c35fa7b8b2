"""The shared extraction (discrete/extraction.py): shells, occupancies, transitions, crossings.

Checked against closed forms (half-annulus areas, areas cut by a rectangle), hand-built
trajectories whose transitions are known, particle bookkeeping, and PedPy's classic density on
the real Wuppertal trajectories."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from comparison.records import datasets as E
from comparison.records.record import from_dataset
from comparison.columns import SHELL_OCCUPANCY_COLUMNS, TRANSITION_COLUMNS
from discrete.extraction import (DOWNSTREAM, ShellGeometry, ShellRecorder, exit_crossings, sample_times,
                                 shell_occupancies, shell_transitions)


def _geo(**kw):
    args = dict(center=(0.0, 0.0), inward=(0.0, -1.0), r0=1.0, dr=1.0, n_shells=6)
    args.update(kw)
    return ShellGeometry(**args)


def test_areas_are_half_annuli():
    g = _geo(r0=1.5, dr=0.5, n_shells=4)
    assert g.areas[0] == pytest.approx(math.pi * 1.5**2 / 2, rel=1e-14)
    r_in = 1.5 + 0.5 * np.arange(4)
    assert g.areas[1:] == pytest.approx(math.pi / 2 * ((r_in + 0.5) ** 2 - r_in**2), rel=1e-14)
    assert g.radii.tolist() == [1.5, 1.5, 2.0, 2.5, 3.0]


def _clipped_area(r_in, r_out, half_width):
    """Area of {y >= 0, |x| < w, r_in <= r < r_out} (closed form)."""
    def segment(r):  # int_0^min(w, r) sqrt(r^2 - x^2) dx
        a = min(half_width, r)
        return 0.5 * (a * math.sqrt(r * r - a * a) + r * r * math.asin(a / r)) if r > 0 else 0.0
    return 2 * (segment(r_out) - segment(r_in))


def test_areas_cut_by_silo_walls_match_closed_form():
    w = 3.0
    g = _geo(domain=[(-w, 0), (w, 0), (w, 30), (-w, 30)], n_shells=6)
    edges = np.concatenate(([0.0], g.edges))
    want = [_clipped_area(edges[k], edges[k + 1], w) for k in range(7)]
    # midpoint quadrature on 200 x 200 equal-area cells: the boundary error is ~1/200 of a cell row
    assert g.areas == pytest.approx(want, rel=2e-3)
    assert g.areas[-1] < 0.6 * math.pi / 2 * (7**2 - 6**2)  # the walls really cut the outer shells


def test_classify():
    g = _geo()
    pts = np.array([[0, 0.5], [0.99, 0.0], [0, 1.0], [0, 1.99], [0, 2.0], [0, -0.01], [3, 4], [0, 8]])
    assert g.classify(pts).tolist() == [0, 0, 1, 1, 2, DOWNSTREAM, 5, 7]


def test_geometry_errors_name_the_field():
    with pytest.raises(ValueError, match="r0"):
        _geo(r0=0)
    with pytest.raises(ValueError, match="n_shells"):
        _geo(n_shells=0)
    with pytest.raises(ValueError, match="inward"):
        _geo(inward=(0, 0))
    with pytest.raises(ValueError, match="domain"):
        _geo(domain=[(0, 0), (1, 1)])


def _march(ids, r_start, speed, times):
    """Particles on the symmetry axis moving radially inward at ``speed``; positions table."""
    rows = []
    for t in times:
        for i, r in zip(ids, r_start):
            rows.append((t, i, 0.0, r - speed * t))
    return pd.DataFrame(rows, columns=["t", "particle", "x", "y"])


def test_one_shell_per_sample_moves_everybody():
    g = _geo(n_shells=8)
    pos = _march([1, 2, 3], [8.5, 6.5, 4.5], speed=1.0, times=np.arange(4.0))
    tr = shell_transitions(pos, g)
    assert list(tr.columns) == list(TRANSITION_COLUMNS)
    assert (tr["moved"] == tr["n"]).all() and tr["n"].sum() == 9
    assert tr["dt"].tolist() == [1.0] * len(tr)


def test_resting_particles_never_move_and_density_is_n_over_area():
    g = _geo(n_shells=8)
    pos = _march([1, 2, 3, 4], [2.5, 2.6, 5.5, 0.5], speed=0.0, times=np.arange(5.0))
    tr = shell_transitions(pos, g)
    assert tr["moved"].sum() == 0
    assert tr["n"].sum() == 4 * 4
    row = tr[(tr["t"] == 0) & (tr["shell"] == 2)].iloc[0]
    assert row["n"] == 2 and row["density"] == pytest.approx(2 / g.areas[2])
    assert row["n_inner"] == 0 and row["density_inner"] == 0.0
    assert tr[tr["shell"] == 0]["density_inner"].eq(0).all()


def test_exit_events_and_reinjection_count_as_moved_and_absent_are_censored():
    g = _geo(n_shells=8)
    rec = ShellRecorder(g)
    rec.add(0.0, [1, 2, 3], [[0, 0.5], [0, 3.5], [0, 5.5]])
    # 1 exited and was re-injected far up; 2 stayed; 3 vanished without an event (censored)
    rec.add(1.0, [1, 2], [[0, 20.0], [0, 3.5]], exited=[1])
    tr = rec.transitions()
    assert tr.set_index("shell")["moved"].to_dict() == {0: 1, 3: 0}
    assert tr["n"].sum() == 2 and rec.n_censored == 1


def test_shells_table_counts_every_particle_in_a_shell():
    g = _geo(n_shells=4)
    rng = np.random.default_rng(1)
    xy = rng.uniform(-6, 6, size=(500, 2))
    rec = ShellRecorder(g)
    rec.add(0.0, np.arange(500), xy)
    sh = rec.shells()
    assert list(sh.columns) == list(SHELL_OCCUPANCY_COLUMNS)
    k = g.classify(xy)
    assert sh["n"].sum() == int(((k >= 0) & (k <= 4)).sum())
    assert sh["n"].tolist() == [int((k == j).sum()) for j in range(5)]


def test_recorder_rejects_bad_samples():
    rec = ShellRecorder(_geo())
    rec.add(1.0, [1], [[0, 1]])
    with pytest.raises(ValueError, match="increasing"):
        rec.add(1.0, [1], [[0, 1]])
    with pytest.raises(ValueError, match="xy"):
        rec.add(2.0, [1, 2], [[0, 1]])
    with pytest.raises(ValueError, match="ids"):
        rec.add(3.0, [0.5], [[0, 1]])


def test_sample_times_spacing():
    t = np.arange(0, 2.0001, 0.04)
    s = sample_times(t, 0.4)
    assert np.allclose(np.diff(s), 0.4) and s[0] == 0.0
    assert sample_times(t).size == t.size


def test_exit_crossings_first_passage():
    pos = pd.DataFrame({"particle": [1, 1, 1, 2, 2], "frame": [0, 1, 2, 0, 1], "t": [0, .1, .2, 0, .1],
                        "x": [0, 0, 0, 5, 5], "y": [1, -1, 1, 1, -1]})
    ev = exit_crossings(pos, ((-1, 0), (1, 0)))
    assert ev["particle"].tolist() == [1] and ev["frame"].tolist() == [1]


def test_real_trajectories_through_the_same_extraction():
    name = "wuppertal2018_040_c_56_h-"
    rec = from_dataset(name)
    geo = rec.geometry.shells(0.5, n_shells=8, particle_radius=0.0)
    tr = shell_transitions(rec.positions, geo, events=None, dt_sample=0.4)
    assert list(tr.columns) == list(TRANSITION_COLUMNS)
    assert (tr["moved"] <= tr["n"]).all() and (tr["n"] >= 1).all()
    # everybody who passes the bottleneck leaves a shell once: total moves out of shell 0 and
    # across the exit line from further out add up to the 75 crossings, none more
    assert tr[tr["shell"] == 0]["moved"].sum() <= 75
    sh = shell_occupancies(rec.positions, geo, dt_sample=0.4)
    assert sh["area"].iloc[:9].tolist() == pytest.approx(geo.areas.tolist())


def test_occupancy_matches_pedpy_classic_density():
    pedpy = pytest.importorskip("pedpy")
    import shapely

    name = "wuppertal2018_040_c_56_h-"
    rec = from_dataset(name)
    geo = rec.geometry.shells(0.5, n_shells=6, particle_radius=0.0)
    traj = rec.positions
    k = 3  # shell 3: r in [1.25, 1.75) m, entirely inside the corridor
    data = pedpy.TrajectoryData(data=traj.rename(columns={"particle": "id"})[["id", "frame", "x", "y"]],
                                frame_rate=traj.attrs["fps"])

    def count_in_half_disc(radius):
        # PedPy wants convex areas: shell k = half-disc(edge k) minus half-disc(edge k-1)
        th = np.linspace(0, math.pi, 721)
        area = pedpy.MeasurementArea([(radius * math.cos(a), radius * math.sin(a)) for a in th])
        dens = pedpy.compute_classic_density(traj_data=data, measurement_area=area)
        return dens["density"] * shapely.area(area.polygon)

    outer, inner = count_in_half_disc(geo.edges[k]), count_in_half_disc(geo.edges[k - 1])
    ours = shell_occupancies(traj, geo)
    ours = ours[ours["shell"] == k].reset_index(drop=True)
    frames = np.rint(ours["t"].to_numpy() * traj.attrs["fps"]).astype(int)
    theirs = (outer - inner).reindex(frames).fillna(0.0).to_numpy()
    # PedPy counts points inside 720-gons of the half-discs: identical counts
    # except for people within ~1e-5 m of an edge
    assert np.mean(np.isclose(ours["n"].to_numpy(), theirs, atol=1e-6)) > 0.999


def test_voronoi_cells_match_pedpy_individual_polygons():
    """Our clipped Voronoi cells (the hopper's shell areas, issue 14) against PedPy's individual
    Voronoi polygons clipped by the walkable area, on real frames: equal to round-off."""
    pedpy = pytest.importorskip("pedpy")
    import shapely

    from discrete.extraction import voronoi_cell_areas

    name = "wuppertal2018_040_c_56_h-"
    traj = E.load_trajectories(E.data_path(name))
    dom = E.DATASETS[name].domain
    poly = shapely.Polygon(dom)
    fr = traj[traj["frame"].isin([500, 800])]
    fr = fr[shapely.contains_xy(poly, fr["x"].to_numpy(), fr["y"].to_numpy())]
    data = pedpy.TrajectoryData(data=fr.rename(columns={"particle": "id"})[["id", "frame", "x", "y"]],
                                frame_rate=traj.attrs["fps"])
    ind = pedpy.compute_individual_voronoi_polygons(traj_data=data, walkable_area=pedpy.WalkableArea(dom))
    for f, g in fr.groupby("frame"):
        ours = voronoi_cell_areas(g[["x", "y"]].to_numpy(), poly)
        theirs = shapely.area(ind[ind["frame"] == f].set_index("id").loc[g["particle"].to_numpy(), "polygon"].to_numpy())
        assert ours == pytest.approx(theirs, rel=1e-9)


def test_accessible_area_of_the_real_waiting_area_and_old_default():
    name = "wuppertal2018_040_c_56_h-"
    geometry = from_dataset(name).geometry
    old = geometry.shells(0.5, n_shells=8, particle_radius=0.0)
    acc = geometry.shells(0.5, n_shells=8, particle_radius=0.15)
    # shell 3 (r in [1.25, 1.75) m) touches only the bottleneck wall y = 0: it loses two strips
    # 0.15 m high along it, 2 x 0.15 x 0.5 m^2 to within the strips' curvature
    assert old.areas[3] - acc.areas[3] == pytest.approx(2 * 0.15 * 0.5, rel=0.02)
    assert np.all(acc.areas <= old.areas * (1 + 2e-3))


def test_recorder_bulk_density_of_a_static_lattice():
    # a triangular lattice in a silo: every bulk sample reads rho_b; off by default
    h = math.sqrt(3) / 2
    pts = np.array([(x + 0.5 * (j % 2), 0.5 + j * h) for j in range(25) for x in np.arange(-14.5, 14.6, 1.0)])
    dom = [(-15.5, 40), (-15.5, 0), (-3, 0), (3, 0), (15.5, 0), (15.5, 40)]
    g = ShellGeometry(center=(0.0, 0.0), inward=(0.0, -1.0), r0=3.0, dr=1.0, n_shells=6, domain=dom,
                      particle_radius=0.5, density="voronoi")
    rec = ShellRecorder(g, bulk_every=2)
    ids = np.arange(len(pts))
    for t in range(5):
        rec.add(float(t), ids, pts)
    b = rec.bulk()
    assert b["t"].tolist() == [0.0, 2.0, 4.0]
    assert b["density"].to_numpy() == pytest.approx(2 / math.sqrt(3), rel=1e-9)
    s = rec.bulk_summary()
    assert s["rho_bulk"] == pytest.approx(2 / math.sqrt(3)) and s["rho_bulk_frames"] == 3
    assert ShellRecorder(g).bulk().empty and math.isnan(ShellRecorder(g).bulk_summary()["rho_bulk"])
    assert list(rec.shells().columns) == list(SHELL_OCCUPANCY_COLUMNS)
    with pytest.raises(ValueError, match="bulk_every"):
        ShellRecorder(g, bulk_every=-1)
