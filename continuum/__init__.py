"""Continuum model of bottleneck flows (Helbing et al., PRL 97, 168001, 2006).

Closed forms (:mod:`continuum.analytic`), velocity-density relations
(:mod:`continuum.fundamental`), grids (:mod:`continuum.grid`), compiled kernels
(:mod:`continuum.kernels`) and the controller :func:`solve` (:mod:`continuum.solver`).
See ``docs/continuum.md``.
"""
import importlib

# name -> submodule; loaded on first use (PEP 562), so ``continuum.validate`` (imported by the scene
# machinery) and the command line's start-up do not pay for scipy and numba.
_WHERE = {
    **dict.fromkeys(("q_max", "r_crit", "q_out", "rho_stationary", "shock_position", "stationary_cell_averages",
                     "riemann_planar", "stationary_width_profile", "shock_position_general"), "analytic"),
    **dict.fromkeys(("FundamentalDiagram", "greenshields", "weidmann", "from_callable"), "fundamental"),
    **dict.fromkeys(("Grid", "polar_faces"), "grid"),
    **dict.fromkeys(("InflowDensity", "InflowRate", "ClosedInlet", "FreeExit", "ZeroGradientExit", "CapacityExit",
                     "ClosedExit", "Scheme", "Diagnostics", "Solution", "solve", "time_step", "residual", "warmup"),
                    "solver"),
}


def __getattr__(name: str):
    where = _WHERE.get(name)
    if where is None:
        raise AttributeError(f"module 'continuum' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"continuum.{where}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))


__all__ = [
    "q_max", "r_crit", "q_out", "rho_stationary", "shock_position", "stationary_cell_averages",
    "riemann_planar", "stationary_width_profile", "shock_position_general", "FundamentalDiagram", "greenshields", "weidmann", "from_callable", "Grid",
    "polar_faces", "InflowDensity", "InflowRate", "ClosedInlet", "FreeExit", "ZeroGradientExit",
    "CapacityExit", "ClosedExit", "Scheme", "Diagnostics", "Solution", "solve", "time_step",
    "residual", "warmup",
]
