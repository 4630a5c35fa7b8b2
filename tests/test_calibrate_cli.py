"""``egress calibrate``: argument errors before any work, and the --data path end to end."""
from __future__ import annotations

import json
import math
import re

import pytest

from comparison.commands.main import main


@pytest.mark.parametrize("argv, match", [
    (["calibrate", "--out", "X"], "nothing to calibrate: give a SCENE"),
    (["calibrate", "fig2", "--data", "ao_300", "--out", "X"], "either SCENE or --data"),
    (["calibrate", "fig2", "--out", "X"], "allowed: one of hopper, social_force"),
    (["calibrate", "--data", "nope", "--out", "X"], "unknown; allowed"),
])
def test_calibrate_refuses_bad_arguments(argv, match, tmp_path, capsys):
    argv = [a if a != "X" else str(tmp_path / "out") for a in argv]
    assert main(argv) == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / "out" / "calibration.json").exists()


def test_calibrate_data_writes_documented_outputs(tmp_path, capsys):
    out = tmp_path / "cal"
    assert main(["calibrate", "--data", "wuppertal2018_030_c_56_h0", "--out", str(out), "--members", "3",
                 "--bootstrap", "0", "--no-sensitivity", "--quiet"]) == 0
    j = json.loads((out / "calibration.json").read_text())
    assert j["schema_version"] == 1 and j["source"] == "experiment:wuppertal2018_030_c_56_h0"
    for k in ("units", "fit", "parameters", "shell_model", "comparison", "sensitivity", "caveats"):
        assert k in j
    for f in ("p_check.csv", "crossval.csv", "p_check.png", "avalanches.png", "report.md"):
        assert (out / f).exists()
    printed = json.loads(capsys.readouterr().out)
    # the escape laws (issue 14 §2): every law scored, the used one's parameters kept
    assert set(j["laws"]) == {"paper", "logistic", "table"}
    for v in j["laws"].values():
        lo, hi = v["heldout_ci"]
        assert lo <= v["heldout_loglik_per_row"] <= hi and math.isfinite(v["aic"])
        assert all("identified" in p for p in v["parameters"].values())
    assert j["law"] in j["laws"] and j["law_selected"] in (None, j["law"])
    assert set(j["parameters"]) == set(j["laws"][j["law"]]["parameters"])
    # the shell model runs the specification chosen for the record's own cells (issue 23); stdout names it
    rp = j["record_prediction"]
    assert printed["law"] == rp["used"] and set(printed["parameters"]) == set(rp["fit"]["parameters"])
    assert printed["status"] == j["calibration_status"]
    from test_calibrate_outside import assert_no_calibrated_beside_an_unidentified_law

    assert_no_calibrated_beside_an_unidentified_law(printed, j, (out / "report.md").read_text())
    q = {r["quantity"] for r in j["comparison"]}
    assert {"mean outflow per step", "mean outflow per s", "cells' content"} <= q
    assert set(j["fit_paper"]["mle"]) == {"beta", "gamma", "epsilon"}  # the paper's fit is kept
    assert j["fit"]["law"] == j["law"]  # fit is the used law's (issue 25)
    assert "statistic" in j["markov"] and j["shell_model"]["law"] == j["law"]


def test_calibrate_law_and_observation_options(tmp_path, capsys):
    out = tmp_path / "cal"
    assert main(["calibrate", "--data", "wuppertal2018_030_c_56_h0", "--out", str(out), "--members", "2",
                 "--bootstrap", "0", "--no-sensitivity", "--quiet", "--law", "paper", "--observation", "direct"]) == 0
    j = json.loads((out / "calibration.json").read_text())
    assert j["law"] == "paper" and set(j["parameters"]) == {"beta", "gamma", "epsilon"}
    assert j["fit"]["observation"] == "direct" and j["fit_paper"]["observation"] == "direct"
    # one wording (issue 23/25): the status in report.md, calibration.json and stdout is the same sentence,
    # about the law whose table follows it; no number printed with a float's repr
    printed = json.loads(capsys.readouterr().out)
    report = (out / "report.md").read_text()
    assert report.splitlines()[2] == j["calibration_status"] == printed["status"]
    from test_calibrate_outside import assert_no_calibrated_beside_an_unidentified_law

    assert_no_calibrated_beside_an_unidentified_law(printed, j, report)
    # the headline speaks about the specification that ran the shell model on the record's cells, the
    # measured-units law (here --law paper) has its own sentence beside its own table
    assert j["record_prediction"]["used"] in j["calibration_status"]
    assert "The measured-units law (paper, observation model direct" in report
    assert not re.search(r"\d\.\d{9,}", report)  # e.g. odds ratios were printed with 16 digits
    with pytest.raises(SystemExit) as e:  # argparse: the allowed choices named, before any work
        main(["calibrate", "--data", "wuppertal2018_030_c_56_h0", "--out", str(tmp_path / "x"), "--law", "cubic"])
    assert e.value.code == 2 and "--law" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_calibrate_hopper_scene_samples_at_the_measured_dt_and_resumes(tmp_path, capsys):
    out = tmp_path / "cal"
    argv = ["calibrate", "hopper", "--out", str(out), "--members", "2", "--bootstrap", "0", "--quiet",
            "--set", "hopper.n_particles=400", "--set", "hopper.width=20", "--set", "hopper.duration=30"]
    assert main(argv) == 0
    j = json.loads((out / "calibration.json").read_text())
    pilot = j["extra"]["dt_pilot"]
    readout = 0.01 * 2  # solver.dt x check_every of the measured-dt runs
    # the shell step is the pilot's dr/v0 rounded to whole read-outs, and it is the records' interval
    assert abs(pilot["dt_s"] - pilot["dt_pilot"]) <= readout / 2 + 1e-12
    assert j["units"]["dt"] == pytest.approx(pilot["dt_s"])
    dts = {r["change"]: r["dt"] for r in j["sensitivity"]}
    lo, hi = [v for k, v in dts.items() if k.startswith("dt x")]
    assert lo < pilot["dt_s"] < hi  # the dt rows are re-sampled records, not relabelled ones
    # the hopper path too: never "Calibrated" beside the unidentified (here rejected) measured-units law
    from test_calibrate_outside import assert_no_calibrated_beside_an_unidentified_law

    assert_no_calibrated_beside_an_unidentified_law(json.loads(capsys.readouterr().out), j,
                                                    (out / "report.md").read_text())
    assert main(argv) == 0  # a rerun resumes from the sweep store
    j2 = json.loads((out / "calibration.json").read_text())
    assert j2["extra"]["sweep"]["cached"] == j2["extra"]["sweep"]["runs"] == 1
    assert j2["fit"] == j["fit"]


def test_a_fit_on_its_bounds_is_not_called_a_calibration():
    from types import SimpleNamespace

    from comparison.commands.calibrate import calibration_status

    loose = SimpleNamespace(law="paper", observation="gap", identified={"beta": False, "gamma": False, "epsilon": True},
                            corner="beta at its lower bound", parameters={"beta": 0.01, "gamma": 1e4, "epsilon": 1e-3},
                            ci={}, bound={"at_bound": ["beta"], "rejected": False})
    ok, text = calibration_status(loose)
    assert not ok and text.startswith("**Not a calibration:**") and "on a bound of the box: beta" in text
    assert "open or over-wide interval: gamma" in text
    # a table at p = 1 whose data move 6x what p = 1 allows: the observation model is rejected (it used
    # to be "identified", selected, and reported as "Calibrated")
    at_one = SimpleNamespace(law="table", observation="gap", identified={"p[0,0]": False, "p[0,1]": False},
                             corner=None, parameters={"p[0,0]": 1.0, "p[0,1]": 1.0},
                             ci={"p[0,0]": (0.996, 1.0), "p[0,1]": (0.99, 1.0)},
                             bound={"at_bound": ["p[0,0]", "p[0,1]"], "rejected": True, "ratio_to_bound": 6.1,
                                    "ratio_ci": [5.5, 6.7], "saturated_share": 0.93})
    ok, text = calibration_status(at_one)
    assert not ok and "observation model is rejected" in text and "6.1 [5.5, 6.7]" in text and "93%" in text
    inner = SimpleNamespace(law="logistic", observation="gap", identified={"a": True, "c": True}, corner=None,
                            parameters={"a": 0.3, "c": 1.1}, ci={"a": (0.2, 0.4), "c": (1.0, 1.2)}, bound={})
    ok, text = calibration_status(inner)
    assert ok and text.startswith("Calibrated: every parameter of the logistic law")
