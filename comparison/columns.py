"""Column names of the tables that move between layers (PedPy-style constants, no magic strings).

Escape events (one row per particle leaving through the bottleneck), emitted by the discrete models
and by loaders of experimental trajectories:

==========  =========  =============================================================
column      dtype      meaning
==========  =========  =============================================================
``run``     int        run index within a sweep (0 for a single run)
``particle`` int       particle / pedestrian id
``t``       float      time of passage through the exit line (model time units or s)
==========  =========  =============================================================

The hopper's events add ``t_orifice`` (:data:`ORIFICE_TIME`): the time the disk's centre crossed the
orifice line y = 0, while its ``t`` is the crossing of the exit depth y = -exit_depth below it
(where the disk is removed); exits are counted at the orifice line (issue 23).

Shell occupancies (one row per time and shell), emitted by the shell model and measured in the
discrete models by counting particles in half-annuli around the exit:

==========  =========  =============================================================
``t``       float      time
``shell``   int        shell index, 0 = the exit half-disc of radius r0 (eq. ``eleven``)
``r``       float      shell radius (inner edge for k >= 1)
``n``       float      particles in the shell (integer-valued for particle models)
``area``    float      shell area A(r) = f pi r dr (A0 = pi r0^2 / 2 for shell 0)
==========  =========  =============================================================

Shell transitions (one row per sample interval and shell with ``n >= 1``), made by
:mod:`discrete.extraction` from positions (hopper, crowd, real trajectories) and by the shell model
(its binomial draws), consumed by the fit of p(rho, r) (:mod:`comparison.calibrate`):

=================  =====  ====================================================================
``t``              float  start of the interval (the earlier sample)
``dt``             float  length of the interval
``shell``          int    shell index j at the start (0 = exit half-disc)
``r``              float  shell radius (r0 for shell 0, inner edge r0 + (j-1) dr for j >= 1)
``area``           float  shell area (inside the accessible domain)
``n``              int    particles in shell j at ``t``
``moved``          int    of those, how many were further in, past the exit line or exited at t + dt
``density``        float  n / area (number density of shell j at ``t``)
``n_inner``        int    particles in the receiving shell j - 1 at ``t`` (0 for shell 0)
``density_inner``  float  n_inner / area of shell j - 1 (0 for shell 0)
=================  =====  ====================================================================

Density profiles (continuum solver): ``t``, ``r``, ``rho``.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Final

if TYPE_CHECKING:  # annotations only: reading the column names costs no pandas import
    import pandas as pd

RUN: Final = "run"
PARTICLE: Final = "particle"
TIME: Final = "t"
SHELL: Final = "shell"
RADIUS: Final = "r"
COUNT: Final = "n"
AREA: Final = "area"
DENSITY: Final = "rho"
DT: Final = "dt"
MOVED: Final = "moved"
SHELL_DENSITY: Final = "density"
COUNT_INNER: Final = "n_inner"
DENSITY_INNER: Final = "density_inner"

ORIFICE_TIME: Final = "t_orifice"

ESCAPE_EVENT_COLUMNS: Final = (RUN, PARTICLE, TIME)
SHELL_OCCUPANCY_COLUMNS: Final = (TIME, SHELL, RADIUS, COUNT, AREA)
PROFILE_COLUMNS: Final = (TIME, RADIUS, DENSITY)
TRANSITION_COLUMNS: Final = (TIME, DT, SHELL, RADIUS, AREA, COUNT, MOVED, SHELL_DENSITY, COUNT_INNER, DENSITY_INNER)
CLOG_COLUMNS: Final = ("start", "duration", "attempts")


def require_columns(df: pd.DataFrame, columns: tuple[str, ...], what: str) -> None:
    """Raise ValueError naming the missing columns of a table."""
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise ValueError(f"{what}: missing columns {missing}; expected at least {list(columns)}")
