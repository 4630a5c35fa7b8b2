"""Argument checks shared by every layer (continuum models, shell model, scene schemas).

One place formats the allowed range and decides what counts as a number, so a bad value gets
the same kind of message whether it came from the Python API or from a scene file:
``"<name>: <value> is out of range; allowed: a number in (0, 1]"``.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["allowed_range", "check_number", "check_positive"]


def _fmt(x: float, integer: bool) -> str:
    return str(int(x)) if integer else f"{x:g}"


def allowed_range(lo: float | None, hi: float | None, *, lo_open: bool = False, hi_open: bool = False,
                  integer: bool = False) -> str:
    """Human-readable range, e.g. ``"an integer in [1, 1000]"`` or ``"a number in (0, inf]"``."""
    name = "an integer" if integer else "a number"
    if lo is None and hi is None:
        return name
    left = "(" if lo_open else "["
    right = ")" if hi_open else "]"
    lo_s = "-inf" if lo is None else _fmt(lo, integer)
    hi_s = "inf" if hi is None else _fmt(hi, integer)
    return f"{name} in {left}{lo_s}, {hi_s}{right}"


def check_number(name: str, value: Any, *, lo: float | None = None, hi: float | None = None,
                 lo_open: bool = False, hi_open: bool = False, integer: bool = False,
                 allowed: str | None = None, error: type[Exception] = ValueError) -> float | int:
    """Return ``value`` as int/float if it is a number in the range, else raise ``error``.

    Integers accept integral floats (TOML writes ``1e3`` as a float); booleans are not numbers;
    floats must be finite. ``allowed`` overrides the range text of the message.
    """
    text = allowed or allowed_range(lo, hi, lo_open=lo_open, hi_open=hi_open, integer=integer)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise error(f"{name}: expected {text}, got {value!r}")
    if integer:
        if isinstance(value, (float, np.floating)) and not float(value).is_integer():
            raise error(f"{name}: expected {text}, got {value!r}")
        value = int(value)
    else:
        value = float(value)
        if not math.isfinite(value):
            raise error(f"{name}: expected a finite number ({text}), got {value!r}")
    bad = False
    if lo is not None:
        bad |= value <= lo if lo_open else value < lo
    if hi is not None:
        bad |= value >= hi if hi_open else value > hi
    if bad:
        raise error(f"{name}: {value!r} is out of range; allowed: {text}")
    return value


def check_positive(name: str, value: Any) -> float:
    """A finite number > 0 (parameters such as v0, rho_max, Q0, r)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if isinstance(value, (bool, np.bool_)) or not math.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be a finite number in (0, inf), got {value!r}")
    return v
