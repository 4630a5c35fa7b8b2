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

Shell occupancies (one row per time and shell), emitted by the shell model and measured in the
discrete models by counting particles in half-annuli around the exit:

==========  =========  =============================================================
``t``       float      time
``shell``   int        shell index, 0 = the exit half-disc of radius r0 (eq. ``eleven``)
``r``       float      shell radius (inner edge for k >= 1)
``n``       float      particles in the shell (integer-valued for particle models)
``area``    float      shell area A(r) = f pi r dr (A0 = pi r0^2 / 2 for shell 0)
==========  =========  =============================================================

Density profiles (continuum solver): ``t``, ``r``, ``rho``.
"""
from __future__ import annotations

from typing import Final

import pandas as pd

RUN: Final = "run"
PARTICLE: Final = "particle"
TIME: Final = "t"
SHELL: Final = "shell"
RADIUS: Final = "r"
COUNT: Final = "n"
AREA: Final = "area"
DENSITY: Final = "rho"

ESCAPE_EVENT_COLUMNS: Final = (RUN, PARTICLE, TIME)
SHELL_OCCUPANCY_COLUMNS: Final = (TIME, SHELL, RADIUS, COUNT, AREA)
PROFILE_COLUMNS: Final = (TIME, RADIUS, DENSITY)


def require_columns(df: pd.DataFrame, columns: tuple[str, ...], what: str) -> None:
    """Raise ValueError naming the missing columns of a table."""
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise ValueError(f"{what}: missing columns {missing}; expected at least {list(columns)}")
