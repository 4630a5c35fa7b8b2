"""``egress export RUN_DIR --format pedpy --out FILE``: PedPy's own analyses run unchanged on the
exported trajectories and walkable area, and give the run's numbers."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from comparison.commands.main import main
from comparison.pipeline.store import read_run, write_run

pedpy = pytest.importorskip("pedpy")
shapely = pytest.importorskip("shapely")

FPS = 25.0


@pytest.fixture(scope="module")
def exported(crowd_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("exp") / "sf.txt"
    assert main(["export", str(crowd_run), "--format", "pedpy", "--out", str(out)]) == 0
    return out


def test_exact_frame_rate_and_files(exported, capsys):
    lines = exported.read_text().splitlines()
    assert "# framerate: 25" in lines  # not 25.000000000004974
    traj = pedpy.load_trajectory_from_txt(trajectory_file=exported)
    assert traj.frame_rate == FPS
    assert exported.with_suffix(".wkt").exists() and (exported.parent / "sf_geo.xml").exists()


def test_pedpy_methods_run_on_the_export(crowd_run, exported):
    record, tables = read_run(crowd_run)
    traj = pedpy.load_trajectory_from_txt(trajectory_file=exported)
    area = pedpy.WalkableArea(exported.with_suffix(".wkt").read_text())
    assert pedpy.is_trajectory_valid(traj_data=traj, walkable_area=area)
    # the room 4 m x 4 m is inside the walkable area, plus the strip past the door
    assert area.polygon.contains(shapely.box(0.01, 0.01, 3.99, 3.99))
    # N(t) at the door: PedPy finds the model's exits, each within one frame after the model's time
    door = pedpy.MeasurementLine([(4.0, 1.5), (4.0, 2.5)])
    _, crossing = pedpy.compute_n_t(traj_data=traj, measurement_line=door)
    ev = tables["events"].set_index("particle")["t"]
    got = crossing.set_index("id")["frame"] / FPS
    assert len(ev) >= 3 and set(got.index) <= set(ev.index) and len(got) >= len(ev) - 1
    lag = (got - ev.loc[got.index]) * FPS
    assert lag.min() >= -1e-6 and lag.max() <= 1 + 1e-6
    # classic density in the room's back half equals our own count per frame
    box = shapely.box(0.0, 0.0, 2.0, 4.0)
    dens = pedpy.compute_classic_density(traj_data=traj, measurement_area=pedpy.MeasurementArea(box))
    tr = tables["trajectories"]
    inside = tr[(tr["x"] > 0) & (tr["x"] < 2)].groupby("frame").size()
    ours = inside.reindex(dens.index, fill_value=0) / box.area
    np.testing.assert_allclose(dens["density"].to_numpy(), ours.to_numpy(), rtol=1e-12)
    # Voronoi cells partition the walkable area in every frame (no cut-off)
    some = traj.data[traj.data["frame"].isin([0, 100])]
    vor = pedpy.compute_individual_voronoi_polygons(traj_data=pedpy.TrajectoryData(data=some, frame_rate=FPS),
                                                    walkable_area=area)
    for _, g in vor.groupby("frame"):
        assert shapely.area(g["polygon"].to_numpy()).sum() == pytest.approx(area.area, rel=1e-9)
    vd, _ = pedpy.compute_voronoi_density(individual_voronoi_data=vor, measurement_area=pedpy.MeasurementArea(box))
    vd = vd.reset_index() if "frame" not in vd.columns else vd
    assert (vd[vd["frame"].isin([0, 100])]["density"] > 0).all()


def test_geometry_xml_reads_back(exported):
    from discrete.geometry import read_geometry_xml

    xg = read_geometry_xml(exported.parent / "sf_geo.xml")
    wkt = shapely.from_wkt(exported.with_suffix(".wkt").read_text())
    assert len(xg.subrooms) == 1
    assert shapely.Polygon(xg.subrooms[0]).area == pytest.approx(wkt.area, rel=1e-12)


def _stored(scene: str) -> dict:
    """A scene's configuration as egress stores it (export checks that it is complete)."""
    from comparison.pipeline.store import _clean
    from comparison.runs.runner import load_scene

    return json.loads(json.dumps(_clean(load_scene(scene))))


def test_run_without_positions_is_refused(tmp_path, capsys):
    hop = tmp_path / "hop"
    write_run(hop, config=_stored("hopper"), seed=0, summary={},
              tables={"events": pd.DataFrame({"run": [0], "particle": [1], "t": [0.5]})})
    sf = tmp_path / "sf"
    write_run(sf, config=_stored("evacuation"), seed=0, summary={},
              tables={"events": pd.DataFrame({"run": [0], "particle": [1], "t": [0.5]})})
    for run, match in ((hop, "stores no positions"), (sf, "output.trajectories=true"),
                       (tmp_path / "none", "run.json missing")):
        assert main(["export", str(run), "--out", str(tmp_path / "x.txt")]) == 2
        err = capsys.readouterr().err
        assert match in err
    assert not (tmp_path / "x.txt").exists()
    assert main(["export", str(hop), "--out", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err


def test_printed_paths(crowd_run, tmp_path, capsys):
    out = tmp_path / "a" / "r.txt"
    assert main(["export", str(crowd_run), "--out", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == {"trajectories": str(out), "wkt": str(out.with_suffix(".wkt")),
                       "xml": str(out.parent / "r_geo.xml")}
