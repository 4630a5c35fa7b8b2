"""Discrete microsimulations and the extraction they share.

- :mod:`discrete.hopper`: a pymunk 2D hopper of frictionless disks (units d = g = 1).
- :mod:`discrete.social_force`: the social-force evacuation simulator of Helbing, Farkas &
  Vicsek, Nature 407, 487 (2000) (SI units).
- :mod:`discrete.extraction`: escape events, shell occupancies and shell transitions from
  positions by particle id at sample times, the one implementation that the simulators and the
  real trajectories (:mod:`comparison.records.datasets`) go through.

Both simulators plug into the scene machinery through adapters in :mod:`comparison.models` and
emit tables with the columns of :mod:`comparison.columns` (documented in ``docs/tables.md``).
"""
