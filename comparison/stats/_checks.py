"""Input checks shared by :mod:`comparison.stats.avalanches` and :mod:`comparison.stats`.

Every check raises :class:`ValueError` naming the argument and the allowed range, before any work.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["as_1d_finite", "as_sizes", "as_positive_float", "as_probability", "as_count", "as_rng"]


def as_1d_finite(x: Any, name: str, *, min_len: int = 0) -> np.ndarray:
    """Return ``x`` as a 1-D float array; reject NaN/inf, wrong shape and too few values."""
    if x is None:
        raise ValueError(f"{name} is required (a 1-D array of finite numbers)")
    a = np.asarray(x)
    if a.dtype == object or not (np.issubdtype(a.dtype, np.number) or a.dtype == bool):
        raise ValueError(f"{name} must be a 1-D array of numbers, got dtype {a.dtype}")
    if a.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {a.shape}")
    a = a.astype(np.float64, copy=False) if not np.issubdtype(a.dtype, np.integer) else a
    if a.size < min_len:
        raise ValueError(f"{name} needs at least {min_len} values, got {a.size}")
    if np.issubdtype(a.dtype, np.floating) and not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return a


def as_sizes(x: Any, name: str, *, min_len: int = 1) -> np.ndarray:
    """Avalanche sizes: non-negative integer values (floats equal to integers are accepted).

    Returns an int64 array.
    """
    a = as_1d_finite(x, name, min_len=min_len)
    if np.any(a < 0):
        raise ValueError(f"{name} must be >= 0 (avalanche sizes), got minimum {a.min()}")
    if np.issubdtype(a.dtype, np.floating):
        r = np.rint(a)
        # 1e-9 relative: sums of integer-valued float outflows are exact up to ~2**53.
        if np.any(np.abs(a - r) > 1e-9 * np.maximum(1.0, np.abs(a))):
            raise ValueError(
                f"{name} must be integer-valued (a geometric law lives on integers); round a "
                "continuous outflow first (np.rint) or count avalanche sizes in steps")
        a = r
    return a.astype(np.int64)


def as_positive_float(x: Any, name: str, *, allow_zero: bool = False) -> float:
    """A finite float > 0 (or >= 0 with ``allow_zero``)."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {x!r}") from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        rng = "[0, inf)" if allow_zero else "(0, inf)"
        raise ValueError(f"{name} must be finite and in {rng}, got {x!r}")
    return v


def as_probability(x: Any, name: str) -> float:
    """A level in the open interval (0, 1), e.g. a confidence level."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number in (0, 1), got {x!r}") from None
    if not (0.0 < v < 1.0):
        raise ValueError(f"{name} must be in (0, 1), got {x!r}")
    return v


def as_count(x: Any, name: str, *, lo: int = 1) -> int:
    """An integer >= ``lo``."""
    if isinstance(x, bool) or not isinstance(x, (int, np.integer)):
        raise ValueError(f"{name} must be an integer >= {lo}, got {x!r}")
    if x < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {x!r}")
    return int(x)


def as_rng(seed: Any, name: str = "seed") -> np.random.Generator:
    """``None`` / int / ``SeedSequence`` / ``Generator`` -> a ``Generator`` (PCG64)."""
    if seed is None or isinstance(seed, (np.random.SeedSequence, np.random.Generator)):
        return np.random.default_rng(seed)
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0:
        return np.random.default_rng(np.random.SeedSequence(int(seed)))
    raise ValueError(f"{name} must be None, an int >= 0, a SeedSequence or a Generator, got {seed!r}")
