"""``egress avalanches``: the study's numbers on the same record, the automatic t_clog finds the gap
of a record with known bursts, sizes mode, and bad input refused (one line, exit 2, nothing written)."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from comparison.commands.main import main

FAST = ["--resamples", "99", "--bootstrap", "10"]
N_BURSTS = 60


def bursty(seed=5, n_bursts=N_BURSTS, mean_size=8, flow_lapse=0.3, clog=3.0):
    """Exit times: bursts of geometric sizes (mean ``mean_size``) with exponential lapses (mean
    ``flow_lapse``) inside, separated by clogs ``clog (1 + Pareto(1))`` >= clog: a lapse tail with
    alpha = 2 and a gap between flow lapses (< ~2 s) and clogs (>= 3 s)."""
    rng = np.random.default_rng(seed)
    t, cur = [], 0.0
    for _ in range(n_bursts):
        for _ in range(rng.geometric(1 / mean_size)):
            cur += rng.exponential(flow_lapse)
            t.append(cur)
        cur += clog * (1 + rng.pareto(1.0))
    return np.asarray(t)


def _run(tmp_path, argv):
    out = tmp_path / "out"
    assert main(["avalanches", *argv, "--out", str(out)]) == 0
    return json.loads((out / "avalanches.json").read_text()), out


def test_same_numbers_as_the_study(tmp_path, capsys):
    """Two runs of exit times: alpha with its bootstrap interval and the burst fit equal the
    evacuation study's intermittency() with the same seed, and the likelihood ratios the hopper
    study's exponential_vs calls."""
    from comparison.stats import exponential_vs
    from comparison.analysis.evacuation import intermittency

    ev = pd.concat([pd.DataFrame({"run": r, "particle": np.arange(len(t)), "t": t})
                    for r, t in enumerate((bursty(5), bursty(6)))], ignore_index=True)
    ev[["run", "t"]].to_csv(tmp_path / "ev.csv", index=False)
    j, out = _run(tmp_path, [str(tmp_path / "ev.csv"), "--column", "t", "--t-clog", "2.0", "--seed", "7", *FAST])
    study = intermittency(ev, t_clog=2.0, n_bootstrap=10, n_resamples=99, seed=7)
    row = study["row"]
    assert j["runs"] == 2 and j["n_events"] == len(ev)
    assert j["tail"]["alpha"] == row["alpha"]
    assert j["tail"]["ci"] == [row["alpha_lo"], row["alpha_hi"]]
    assert j["tail"]["verdict"] == row["verdict"]
    assert j["sizes"]["n"] == row["n_bursts"]
    assert j["geometric"]["mean"] == row["burst_mean"]
    assert j["geometric"]["ci"] == [row["burst_lo"], row["burst_hi"]]
    assert j["geometric"]["p_value"] == row["burst_gof_p"]
    for lr in j["likelihood_ratios"]:
        assert lr["log_likelihood_ratio"] == exponential_vs(study["sizes"], lr["alternative"]).log_likelihood_ratio
    for f in ("report.md", "sizes.csv", "t_clog_scan.csv", "avalanche_sizes.png", "lapse_ccdf.png", "t_clog_scan.png"):
        assert (out / f).exists()
    scan = pd.read_csv(out / "t_clog_scan.csv")
    assert list(scan["t_clog"]) == pytest.approx([0.5, 1.0, 2.0, 4.0, 8.0])
    assert int(scan.loc[scan["t_clog"] == 2.0, "n_avalanches"].iloc[0]) == row["n_bursts"]


def test_auto_t_clog_finds_the_gap_and_recovers_the_bursts(tmp_path, capsys):
    from comparison.stats.avalanches import choose_t_clog, time_lapses

    t = bursty(5)
    pd.DataFrame({"exit_s": t}).to_csv(tmp_path / "t.csv", index=False)
    j, _ = _run(tmp_path, [str(tmp_path / "t.csv"), "--column", "exit_s", *FAST])
    lap = time_lapses(t)
    assert j["t_clog"]["chosen"] == "auto" and j["t_clog"]["value"] == choose_t_clog(lap).t_clog
    assert j["t_clog"]["clear_gap"]
    # every clog (>= 3 s) is a clog and no flow lapse is: all bursts but the censored two
    assert lap[lap < 3.0].max() < j["t_clog"]["value"] < 3.0
    assert j["sizes"]["n"] == N_BURSTS - 2
    # the bursts are geometric with mean 8 and the lapse tail has alpha = 2
    lo, hi = j["geometric"]["ci"]
    assert lo < 8 < hi and j["geometric"]["p_value"] > 0.01
    a_lo, a_hi = j["tail"]["ci_exact"]  # 10 bootstrap replicates (FAST) are too few for that interval
    assert a_lo < 2.0 < a_hi


def test_sizes_mode(tmp_path, capsys):
    rng = np.random.default_rng(2)
    s = rng.geometric(1 / 5, size=400)
    (tmp_path / "s.txt").write_text("\n".join(map(str, s)) + "\n")
    j, out = _run(tmp_path, [str(tmp_path / "s.txt"), "--sizes", *FAST])
    assert j["mode"] == "sizes" and j["sizes"]["n"] == 400
    lo, hi = j["geometric"]["ci"]
    assert lo < 5 < hi
    assert not (out / "lapse_ccdf.png").exists()


def _bad():
    t = bursty(5)
    unsorted = t.copy()
    unsorted[[10, 11]] = unsorted[[11, 10]]
    return {
        "unsorted times": ("t.csv", "t\n" + "\n".join(map(str, unsorted)), ["--column", "t"], "not sorted"),
        "NaN": ("t.csv", "t\n" + "\n".join(map(str, t[:30])) + "\nnan\n", ["--column", "t"], "NaN"),
        "non-numeric": ("t.csv", "t\n1\n2\nx\n", ["--column", "t"], "is not a number"),
        "missing column": ("t.csv", "a,b\n1,2\n", ["--column", "t"], "not in"),
        "too few times": ("t.csv", "t\n" + "\n".join(map(str, t[:15])), ["--column", "t"], "need at least 20"),
        "too few avalanches": ("t.csv", "t\n" + "\n".join(map(str, t)), ["--column", "t", "--t-clog", "1e6"],
                               "uncensored avalanche"),
        "negative sizes": ("s.txt", "3\n-1\n4\n", ["--sizes"], "negative"),
        "fractional sizes": ("s.txt", "3\n1.5\n4\n", ["--sizes"], "not a whole number"),
        "too few sizes": ("s.txt", "3\n", ["--sizes"], "need at least 2"),
        "empty file": ("t.csv", "", ["--column", "t"], "empty file"),
        "bad t_clog": ("t.csv", "t\n1\n2\n", ["--column", "t", "--t-clog", "-2"], "--t-clog"),
        "t_clog with sizes": ("s.txt", "3\n4\n", ["--sizes", "--t-clog", "2"], "exit times only"),
    }


BAD = _bad()


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_one_line_exit_2_nothing_written(case, tmp_path, capsys):
    name, text, extra, match = BAD[case]
    (tmp_path / name).write_text(text)
    assert main(["avalanches", str(tmp_path / name), "--out", str(tmp_path / "out"), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and "\n" not in err and "Traceback" not in err, err
    assert not (tmp_path / "out").exists()


def test_run_directory_and_parquet_give_the_same(tmp_path, capsys):
    """A run directory (its verified events table) and its events.parquet are the same record."""
    from comparison.pipeline.store import write_run

    t = bursty(7)
    write_run(tmp_path / "run", config={"model": "hopper"}, seed=0, summary={},
              tables={"events": pd.DataFrame({"run": 0, "particle": np.arange(t.size), "t": t})})
    a, _ = _run(tmp_path / "a", [str(tmp_path / "run"), *FAST])
    b, _ = _run(tmp_path / "b", [str(tmp_path / "run" / "events.parquet"), "--column", "t", *FAST])
    assert a["n_events"] == t.size and a["tail"] == b["tail"] and a["geometric"] == b["geometric"]
