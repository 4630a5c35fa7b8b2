"""Property test: no TOML-shaped tree makes scene loading raise anything but SceneError.

The trees are what ``tomllib`` can return (tables, arrays, strings, integers, floats, booleans,
dates and times, nested anyhow). Half of the generated keys are the real keys of the registered
schemas, so the values reach every field check and the models' cross-field checks, not only the
"unknown key" branch.
"""
from __future__ import annotations

import copy
import datetime as dt
import subprocess
import sys

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from comparison import models
from comparison.commands import main as cli
from comparison.runs.runner import builtin_scenes
from comparison.pipeline.scene import SceneError, apply_overrides, load_toml, validate

SCHEMAS = models.schemas()

_scalars = st.one_of(
    st.text(max_size=12),
    st.integers(min_value=-2**64, max_value=2**64) | st.sampled_from([0, 1, 2, 3, 10, 2**63, -1]),
    st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from([0.0, 0.5, 1.0, 2.0, 5.0, 1e300]),
    st.booleans(),
    st.datetimes(),
    st.dates(),
    st.times(),
    st.datetimes(timezones=st.just(dt.timezone.utc)),
)
_trees = st.recursive(_scalars, lambda inner: st.lists(inner, max_size=4)
                      | st.dictionaries(st.text(max_size=8), inner, max_size=4), max_leaves=12)


def _field_value(field):
    """A value that is often of the field's own type (and in range), often not."""
    own = {
        int: st.integers(min_value=-5, max_value=10**7) | st.integers(0, 50) | st.floats(-5, 1e7),
        float: st.floats(-1, 100) | st.floats(0, 20) | st.floats(allow_nan=True, allow_infinity=True),
        bool: st.booleans(),
        str: st.sampled_from(field.choices) if field.choices else st.text(max_size=8),
        list: st.lists(st.floats(-1, 100) | st.integers(-1, 100) | _scalars, max_size=4),
    }[field.kind]
    return _mostly(own)


def _mostly(good):
    """``good`` nine times in ten, any TOML tree otherwise."""
    return st.integers(0, 9).flatmap(lambda i: _trees if i == 0 else good)


_TOP = {
    "name": st.text(max_size=8), "description": st.text(max_size=8),
    "seed": st.integers(0, 2**63) | st.floats(0, 1e6), "max_output_gb": st.floats(0.001, 100),
}


@st.composite
def scenes(draw):
    name = draw(st.sampled_from(sorted(SCHEMAS)))
    schema = SCHEMAS[name]
    raw = {"model": draw(_mostly(st.just(name)))}
    for key, good in _TOP.items():
        if draw(st.booleans()):
            raw[key] = draw(_mostly(good))
    if draw(st.booleans()):
        raw["effects"] = draw(_mostly(st.lists(st.sampled_from(sorted(schema.effects)), max_size=3)))
    for sec, fields in schema.sections.items():
        if draw(st.booleans()):
            if draw(st.integers(0, 19)) == 0:
                raw[sec] = draw(_trees)  # a section that is not a table
                continue
            keys = draw(st.lists(st.sampled_from(sorted(fields)), max_size=len(fields), unique=True))
            raw[sec] = {k: draw(_field_value(fields[k])) for k in keys}
            if draw(st.integers(0, 19)) == 0:
                raw[sec][draw(st.text(max_size=6))] = draw(_trees)
    if draw(st.integers(0, 19)) == 0:
        raw[draw(st.text(max_size=6))] = draw(_trees)
    return raw


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes())
def test_schema_shaped_trees_raise_only_scene_error(raw):
    try:
        validate(raw, SCHEMAS)
    except SceneError as exc:
        msg = str(exc)
        assert msg and "\n" not in msg


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(st.text(max_size=8), _trees, max_size=5) | _trees)
def test_arbitrary_trees_raise_only_scene_error(raw):
    try:
        validate(raw, SCHEMAS)
    except SceneError as exc:
        assert "\n" not in str(exc)


@settings(max_examples=150, deadline=None)
@given(scenes(), st.lists(st.text(max_size=16), max_size=3))
def test_overrides_raise_only_scene_error(raw, overrides):
    try:
        validate(apply_overrides(raw, overrides), SCHEMAS)
    except SceneError:
        pass


@pytest.mark.parametrize("text, needle", [
    ('model = ["shell"]\n', "model: expected a string"),
    ('[model]\nname = "shell"\n', "model: expected a string"),
    ('model = "shell"\neffects = {a = 1}\n', "effects: expected a list"),
    ('model = "shell"\nshell = [1, 2]\n', "shell: expected a [shell] section"),
    ('model = "shell"\n[[shell]]\nsteps = 3\n', "shell: expected a [shell] section"),
    ('model = "shell"\nseed = 1.5\n', "seed: expected an integer"),
    ('model = "shell"\nseed = "7"\n', "seed: expected an integer"),
    ('model = "shell"\nseed = true\n', "seed: expected an integer"),
    ('model = "shell"\nname = {a = 1}\n', "name: expected a string"),
    ('model = "shell"\ndescription = 3\n', "description: expected a string"),
    ('model = "shell"\n[shell]\nsteps = 1979-05-27\n', "shell.steps: expected an integer"),
    ('model = "shell"\n[shell]\nsteps = {a = 1}\n', "shell.steps: expected an integer"),
    ('model = "shell"\n[shell]\nvariant = ["paper"]\n', "shell.variant: expected one of"),
    ('model = "shell"\n[shell]\nq_in = 1' + "0" * 400 + '\n', "shell.q_in:"),
    ('model = "continuum"\n[output]\nprofile_times = [1, "a"]\n', "output.profile_times[1]: expected"),
    ('model = "continuum"\n[output]\nprofile_times = [[1]]\n', "output.profile_times[0]: expected"),
    ('model = "shell"\nmax_output_gb = "big"\n', "max_output_gb: expected a number"),
    ('model = "shell"\nmax_output_gb = 0\n', "max_output_gb: 0.0 is out of range"),
])
def test_wrong_toml_types_exit_2_one_line_nothing_written(tmp_path, capsys, text, needle):
    scene = tmp_path / "s.toml"
    scene.write_text(text)
    out = tmp_path / "out"
    assert cli.main(["run", str(scene), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_console_script_list_model_exit_2(tmp_path):
    scene = tmp_path / "s.toml"
    scene.write_text('model = ["shell"]\n')
    proc = subprocess.run([sys.executable, "-m", "comparison.commands.main", "sweep", str(scene), "--out",
                           str(tmp_path / "o"), "--vary", "shell.steps=10,20"], capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.count("\n") == 1 and "model: expected a string" in proc.stderr
    assert not (tmp_path / "o").exists()


_BUILTIN = {name: load_toml(path) for name, path in sorted(builtin_scenes().items())}


@st.composite
def mutated_builtin_scenes(draw):
    """A shipped scene with one to three keys replaced: reaches the models' cross-field checks."""
    raw = copy.deepcopy(_BUILTIN[draw(st.sampled_from(sorted(_BUILTIN)))])
    schema = SCHEMAS[raw["model"]]
    for _ in range(draw(st.integers(1, 3))):
        sec = draw(st.sampled_from(sorted(schema.sections)))
        key = draw(st.sampled_from(sorted(schema.sections[sec])))
        raw.setdefault(sec, {})[key] = draw(_field_value(schema.sections[sec][key]))
    return raw


@settings(max_examples=250, deadline=None)
@given(mutated_builtin_scenes())
def test_mutated_builtin_scenes_raise_only_scene_error(raw):
    try:
        validate(raw, SCHEMAS)
    except SceneError as exc:
        assert "\n" not in str(exc)


def test_check_crash_names_the_key():
    # Found by the property test: a denormal rho_max divided by zero inside the Weidmann tables.
    # The range now refuses it; the smallest allowed value runs the cross-field check cleanly.
    raw = {"model": "continuum", "fundamental": {"relation": "weidmann", "rho_max": 5e-324}}
    with pytest.raises(SceneError, match=r"fundamental\.rho_max: 5e-324 is out of range"):
        validate(raw, SCHEMAS)
    raw["fundamental"]["rho_max"] = 1e-9
    try:
        validate(raw, SCHEMAS)
    except SceneError as exc:
        assert "fundamental" in str(exc) or "initial" in str(exc) or "flow" in str(exc)


def test_a_crash_in_a_cross_field_check_names_the_culprit_key():
    from comparison.pipeline.scene import Field, Schema

    def check(cfg, given):
        return [] if cfg["s"]["a"] > 0 else [str(1 / cfg["s"]["a"])]  # ZeroDivisionError at a = 0

    schema = Schema(model="m", sections={"s": {"a": Field(float, 1.0, lo=0.0), "b": Field(float, 2.0)}},
                    effects={}, check=check)
    with pytest.raises(SceneError, match=r"^s\.a: the model cannot use this value \(ZeroDivisionError"):
        validate({"model": "m", "s": {"a": 0.0, "b": 3.0}}, {"m": schema})
