"""Continuum model of bottleneck flows (Helbing et al., PRL 97, 168001, 2006).

Closed forms (:mod:`continuum.analytic`), velocity-density relations
(:mod:`continuum.fundamental`), grids (:mod:`continuum.grid`), compiled kernels
(:mod:`continuum.kernels`) and the controller :func:`solve` (:mod:`continuum.solver`).
See ``docs/continuum.md``.
"""
from continuum.analytic import (q_max, r_crit, q_out, rho_stationary, shock_position,
                                stationary_cell_averages, riemann_planar,
                                stationary_width_profile, shock_position_general)
from continuum.fundamental import FundamentalDiagram, greenshields, weidmann, from_callable
from continuum.grid import Grid, polar_faces
from continuum.solver import (InflowDensity, InflowRate, ClosedInlet, FreeExit, ZeroGradientExit,
                              CapacityExit, ClosedExit, Scheme, Diagnostics, Solution, solve,
                              time_step, residual, warmup)

__all__ = [
    "q_max", "r_crit", "q_out", "rho_stationary", "shock_position", "stationary_cell_averages",
    "riemann_planar", "stationary_width_profile", "shock_position_general", "FundamentalDiagram", "greenshields", "weidmann", "from_callable", "Grid",
    "polar_faces", "InflowDensity", "InflowRate", "ClosedInlet", "FreeExit", "ZeroGradientExit",
    "CapacityExit", "ClosedExit", "Scheme", "Diagnostics", "Solution", "solve", "time_step",
    "residual", "warmup",
]
