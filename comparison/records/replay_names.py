"""The built-in replay scenes and the shipped experiments they replay (light: no pandas, for the
``social_force`` scene schema; :mod:`comparison.records.replay` re-exports it)."""
from __future__ import annotations

__all__ = ["REPLAYS"]

#: Replay scene name -> shipped experiment.
REPLAYS = {"wuppertal_040": "wuppertal2018_040_c_56_h-", "wuppertal_030": "wuppertal2018_030_c_56_h0",
           "ao_300": "ao_300"}
