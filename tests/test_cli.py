"""The command line: exit status 2 and no output on bad input; complete runs otherwise."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from comparison import cli, models
from comparison.store import read_run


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


def test_missing_seed_is_drawn_and_recorded(dummy_model, tmp_path):
    scene = _toml(tmp_path, 'model = "dummy"\n')
    assert cli.main(["run", str(scene), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    rec, _ = read_run(tmp_path / "o")
    assert rec["seed"] == dummy_model.calls[-1]["seed"]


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
    assert name in cli.builtin_scenes()
    cfg = cli.load_scene(name)
    assert cfg["model"] in models.schemas()


def test_every_builtin_scene_validates():
    for name in cli.builtin_scenes():
        cli.load_scene(name)


def test_scene_keys_doc_is_current(capsys):
    """docs/scene-keys.md is the output of `egress describe`; regenerate it with
    `egress describe > docs/scene-keys.md` when a schema changes."""
    from pathlib import Path

    assert cli.main(["describe"]) == 0
    doc = Path(__file__).resolve().parents[1] / "docs" / "scene-keys.md"
    assert doc.read_text() == capsys.readouterr().out


def test_console_script_bad_key_exit_status(tmp_path):
    scene = _toml(tmp_path, 'model = "continuum"\n[no_such_section]\nx = 1\n')
    proc = subprocess.run([sys.executable, "-m", "comparison.cli", "run", str(scene), "--out",
                           str(tmp_path / "o")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "no_such_section: unknown key" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "o").exists()
