"""The shell model's argument choices and limits (:mod:`continuum.shell_model` re-exports them).

Kept apart from the model so that a scene's schema (``egress describe``, validation) reads them
without compiling or importing the kernels (issue 28)."""
from __future__ import annotations

__all__ = ["VARIANTS", "P_SHELLS", "BINOMIAL_N", "INFLOW_RULES", "INITIAL", "STOP_THRESHOLD", "R0_MAX",
           "N_SHELLS_MAX", "STEPS_MAX"]

VARIANTS = ("paper", "particles")
P_SHELLS = ("sending", "receiving")
BINOMIAL_N = ("round", "stochastic")
INFLOW_RULES = ("free_space", "eq_min")
INITIAL = ("jammed", "empty")

# A step with stopped outflow: at most half a particle left (outflow <= 0.5, the convention of
# comparison.stats.avalanches: "<= threshold" is a stop). For integer outflows (``particles``) this is
# exactly "zero outflow"; for continuous outflows (``paper``) it is an outflow that rounds to
# zero particles.
STOP_THRESHOLD = 0.5

R0_MAX = 1.0e4
N_SHELLS_MAX = 1_000_000
STEPS_MAX = 2_000_000_000
