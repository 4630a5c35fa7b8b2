"""The one argument check shared by the models and the scene schemas."""
from __future__ import annotations

import numpy as np
import pytest

import continuum
from continuum.validate import allowed_range, check_number, check_positive
from continuum.shell_model import run


def test_allowed_range_text():
    assert allowed_range(1, 1000, integer=True) == "an integer in [1, 1000]"
    assert allowed_range(0, None, lo_open=True) == "a number in (0, inf]"
    assert allowed_range(None, None) == "a number"


@pytest.mark.parametrize("value, needle", [
    ("3", "expected an integer in [1, 10]"), (True, "expected an integer"), (2.5, "expected an integer"),
    (0, "0 is out of range; allowed: an integer in [1, 10]"), (np.int64(11), "11 is out of range"),
])
def test_check_number_refusals(value, needle):
    with pytest.raises(ValueError) as err:
        check_number("n", value, lo=1, hi=10, integer=True)
    assert str(err.value).startswith("n: ") and needle in str(err.value)


def test_check_number_accepts_integral_float_and_numpy():
    assert check_number("n", 4.0, lo=1, integer=True) == 4
    assert check_number("x", np.float32(0.5), lo=0, hi=1) == 0.5
    with pytest.raises(ValueError, match="expected a finite number"):
        check_number("x", float("inf"))


@pytest.mark.parametrize("bad", ["abc", None, True, 0, -1.0, float("nan")])
def test_positive_parameters_named_in_every_layer(bad):
    with pytest.raises(ValueError, match="v0 must be a finite number in \\(0, inf\\)"):
        check_positive("v0", bad)
    with pytest.raises(ValueError, match="v0 must be a finite number"):
        continuum.r_crit(1.0, v0=bad)


def test_shell_and_continuum_share_the_message_shape():
    with pytest.raises(ValueError, match=r"^r0_over_dr: -1.0 is out of range; allowed: a number in \(0, "):
        run(r0_over_dr=-1, steps=10, seed=0)
    with pytest.raises(ValueError, match=r"^f: 2.0 is out of range; allowed: a number in \(0, 1\]"):
        continuum.r_crit(1.0, f=2)
