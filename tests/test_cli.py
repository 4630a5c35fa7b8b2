"""The command line: exit status 2 and no output on bad input; complete runs otherwise."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from comparison import models
from comparison.commands import main as cli
from comparison.runs import runner
from comparison.pipeline.store import read_run


def _toml(tmp_path, text):
    p = tmp_path / "scene.toml"
    p.write_text(text)
    return p


def test_run_writes_record_and_tables(dummy_model, tmp_path, capsys):
    scene = _toml(tmp_path, 'model = "dummy"\nname = "t"\nseed = 4\n[grid]\nn = 3\n')
    out = tmp_path / "out"
    assert cli.main(["run", str(scene), "--out", str(out), "--quiet", "--set", "grid.n=5"]) == 0
    rec, tables = read_run(out)
    assert rec["seed"] == 4 and rec["config"]["grid"]["n"] == 5 and len(tables["cells"]) == 5
    assert json.loads(capsys.readouterr().out)["seed"] == 4


def test_cli_seed_overrides_scene_seed(dummy_model, tmp_path):
    scene = _toml(tmp_path, 'model = "dummy"\nseed = 4\n')
    assert cli.main(["run", str(scene), "--out", str(tmp_path / "o"), "--quiet", "--seed", "9"]) == 0
    assert dummy_model.calls[-1]["seed"] == 9


def test_missing_seed_defaults_to_zero_and_is_recorded(dummy_model, tmp_path):
    scene = _toml(tmp_path, 'model = "dummy"\n')
    assert cli.main(["run", str(scene), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    assert cli.main(["run", str(scene), "--out", str(tmp_path / "p"), "--quiet"]) == 0
    (a, _), (b, _) = read_run(tmp_path / "o"), read_run(tmp_path / "p")
    assert a["seed"] == b["seed"] == dummy_model.calls[-1]["seed"] == runner.DEFAULT_SEED
    assert a["key"] == b["key"]  # same command, same run key


@pytest.mark.parametrize("text, extra, needle", [
    ('model = "dummy"\n[grid]\nn = 0\n', [], "grid.n: 0 is out of range"),
    ('model = "dummy"\n[grid]\nq = 1\n', [], "grid.q: unknown key"),
    ('model = "dummy"\n', ["--set", "grid.x=2"], "grid.x: 2.0 is out of range"),
    ('model = "dummy"\n[grid\n', [], "not valid TOML"),
    ('model = "dummy"\n', ["--seed", "-3"], "--seed"),
])
def test_bad_input_exit_2_no_output(dummy_model, tmp_path, capsys, text, extra, needle):
    scene = _toml(tmp_path, text)
    out = tmp_path / "out"
    if "--seed" in extra:  # argparse refuses it: SystemExit(2)
        with pytest.raises(SystemExit) as exc:
            cli.main(["run", str(scene), "--out", str(out), "--quiet", *extra])
        assert exc.value.code == 2
    else:
        assert cli.main(["run", str(scene), "--out", str(out), "--quiet", *extra]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err
    assert not out.exists()
    assert dummy_model.calls == []


def test_failing_model_writes_nothing(dummy_model, tmp_path):
    scene = _toml(tmp_path, 'model = "dummy"\n[grid]\nscheme = "b"\n')
    with pytest.raises(RuntimeError):
        cli.main(["run", str(scene), "--out", str(tmp_path / "o"), "--quiet"])
    assert not (tmp_path / "o").exists()


def test_unknown_scene_name(capsys):
    assert cli.main(["validate", "no_such_scene"]) == 2
    assert "no such file and no built-in scene" in capsys.readouterr().err


def test_describe_lists_keys(dummy_model, capsys):
    assert cli.main(["describe", "dummy"]) == 0
    out = capsys.readouterr().out
    assert "`n`" in out and "an integer in [1, 1000]" in out and "`noise`" in out
    assert cli.main(["describe", "nope"]) == 2


@pytest.mark.parametrize("name", ["fig1a", "fig1b", "fig2"])
def test_builtin_scenes_validate(name):
    assert name in runner.builtin_scenes()
    cfg = runner.load_scene(name)
    assert cfg["model"] in models.schemas()


def test_every_builtin_scene_validates():
    scenes = runner.builtin_scenes()
    assert {"fig1a", "fig1b", "fig2", "channel"} <= set(scenes)
    for name in scenes:
        assert runner.load_scene(name)["model"] in models.schemas()


def test_scene_keys_doc_is_current(capsys):
    """docs/scene-keys.md is the output of `egress describe`; regenerate it with
    `egress describe > docs/scene-keys.md` when a schema changes."""
    from pathlib import Path

    assert cli.main(["describe"]) == 0
    doc = Path(__file__).resolve().parents[1] / "docs" / "scene-keys.md"
    assert doc.read_text() == capsys.readouterr().out


def test_console_script_bad_key_exit_status(tmp_path):
    scene = _toml(tmp_path, 'model = "continuum"\n[no_such_section]\nx = 1\n')
    proc = subprocess.run([sys.executable, "-m", "comparison.commands.main", "run", str(scene), "--out",
                           str(tmp_path / "o")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "no_such_section: unknown key" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("out, needle", [
    ("", "--out: empty"),
    ("afile/sub", "cannot be created"),
    ("afile", "exists and is not a directory"),
])
def test_bad_out_dir_refused_before_work(dummy_model, tmp_path, monkeypatch, capsys, out, needle):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    scene = _toml(tmp_path, 'model = "dummy"\n')
    assert cli.main(["run", str(scene), "--out", out, "--quiet"]) == 2
    assert needle in capsys.readouterr().err
    assert dummy_model.calls == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "scene.toml"]


@pytest.mark.parametrize("args, needle", [
    (["--workers", "2000"], "2000 is out of range; allowed: an integer in [1, 1024]"),
    (["--replicates", "100000000000"], "out of range; allowed: an integer in [1, 1000000]"),
    (["--replicates", "1000000", "--vary", "grid.n=1,2"], "2000000 runs"),
    (["--vary", "grid.n=1", "--vary", "grid.n=2"], "given twice"),
])
def test_sweep_limits(dummy_model, tmp_path, capsys, args, needle):
    scene = _toml(tmp_path, 'model = "dummy"\n')
    assert _exit_code(["sweep", str(scene), "--out", str(tmp_path / "o"), "--quiet", *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "o").exists() and dummy_model.calls == []


def _exit_code(argv) -> int:
    """Exit status of ``egress argv``, whether argparse (SystemExit) or main refuses it."""
    try:
        return cli.main(argv)
    except SystemExit as exc:
        return exc.code


def test_argparse_errors_are_one_line(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["run", "fig2", "--out", "o", "--seed", "-1"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "-1 is out of range" in err and err.count("--seed") == 1


def test_undecodable_scene_names_the_file(tmp_path, capsys):
    bad = tmp_path / "bin.toml"
    bad.write_bytes(b"\xff\xfe\x00model")
    assert cli.main(["validate", str(bad)]) == 2
    assert "bin.toml: not a UTF-8 text file" in capsys.readouterr().err


def test_broken_pipe_is_quiet(tmp_path):
    proc = subprocess.run(f"{sys.executable} -m comparison.commands.main describe | head -1", shell=True,
                          capture_output=True, text=True)
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr
