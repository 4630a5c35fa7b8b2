"""Scene validation: every bad input is refused with a message naming the key and the range."""
from __future__ import annotations

import pytest

from comparison import models
from comparison.pipeline.scene import Field, SceneError, apply_overrides, validate


def _v(raw):
    return validate(raw, models.schemas())


def test_defaults_are_filled(dummy_model):
    cfg = _v({"model": "dummy"})
    assert cfg["grid"] == {"n": 10, "n_min": 1, "x": 0.5, "scheme": "a", "flag": False,
                           "times": [1.0], "opt": None}
    assert cfg["effects"] == ["inflow"]
    assert cfg["seed"] is None


@pytest.mark.parametrize("raw, needle", [
    ({}, "model: missing"),
    ({"model": "nope"}, "model: 'nope' is unknown"),
    ({"model": "dummy", "bogus": 1}, "bogus: unknown key"),
    ({"model": "dummy", "grid": {"m": 1}}, "grid.m: unknown key"),
    ({"model": "dummy", "grid": {"n": 0}}, "grid.n: 0 is out of range; allowed: an integer in [1, 1000]"),
    ({"model": "dummy", "grid": {"n": 2.5}}, "grid.n: expected an integer"),
    ({"model": "dummy", "grid": {"n": "ten"}}, "grid.n: expected an integer"),
    ({"model": "dummy", "grid": {"n": True}}, "grid.n: expected an integer"),
    ({"model": "dummy", "grid": {"x": 1.0}}, "grid.x: 1.0 is out of range; allowed: a number in [0, 1)"),
    ({"model": "dummy", "grid": {"x": float("nan")}}, "grid.x: expected a finite number"),
    ({"model": "dummy", "grid": {"scheme": "c"}}, "grid.scheme: expected one of 'a', 'b'"),
    ({"model": "dummy", "grid": {"flag": 1}}, "grid.flag: expected true or false"),
    ({"model": "dummy", "grid": {"times": [1.0, -1.0]}}, "grid.times[1]: -1.0 is out of range"),
    ({"model": "dummy", "grid": 3}, "grid: expected a [grid] section"),
    ({"model": "dummy", "effects": ["warp"]}, "effects: 'warp' is unknown"),
    ({"model": "dummy", "effects": ["noise", "noise"]}, "names an effect twice"),
    ({"model": "dummy", "effects": "noise"}, "effects: expected a list"),
    ({"model": "dummy", "seed": -1}, "seed: -1 is out of range"),
    ({"model": "dummy", "grid": {"n": 2, "n_min": 5}}, "grid.n (2) must be >= grid.n_min (5)"),
])
def test_bad_scenes_are_refused_with_key_and_range(dummy_model, raw, needle):
    with pytest.raises(SceneError) as err:
        _v(raw)
    assert needle in str(err.value)


def test_integral_float_accepted_for_int(dummy_model):
    assert _v({"model": "dummy", "grid": {"n": 4.0}})["grid"]["n"] == 4


def test_overrides_parse_toml_values(dummy_model):
    raw = apply_overrides({"model": "dummy"}, ["grid.n=7", "grid.x=0.25", "grid.flag=true",
                                               "grid.scheme=b", 'grid.times=[2, 3]', "seed=5",
                                               'effects=["noise"]'])
    cfg = _v(raw)
    assert cfg["grid"]["n"] == 7 and cfg["grid"]["x"] == 0.25 and cfg["grid"]["flag"] is True
    assert cfg["grid"]["scheme"] == "b" and cfg["grid"]["times"] == [2.0, 3.0]
    assert cfg["seed"] == 5 and cfg["effects"] == ["noise"]


@pytest.mark.parametrize("item", ["gridn", "a.b.c=1", "=3"])
def test_malformed_overrides(dummy_model, item):
    with pytest.raises(SceneError):
        _v(apply_overrides({"model": "dummy"}, [item]))


def test_override_does_not_mutate_input(dummy_model):
    raw = {"model": "dummy", "grid": {"n": 3}}
    apply_overrides(raw, ["grid.n=4"])
    assert raw["grid"]["n"] == 3


def test_field_allowed_text():
    assert Field(float, 1.0, lo=0, lo_open=True).allowed() == "a number in (0, inf]"
    assert Field(int, 1, hi=5).allowed() == "an integer in [-inf, 5]"
