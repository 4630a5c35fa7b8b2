"""Discrete microsimulations (later issues): a pymunk hopper of frictionless disks and a
social-force pedestrian simulator (Helbing, Farkas & Vicsek, Nature 407, 487, 2000).

They plug into the same machinery as the continuum models: an adapter
``comparison/scene_<model>.py`` with a ``SCHEMA`` (sections, keys, ranges, effects such as
``friction``, ``restitution``, ``wall_friction``) and ``run(config, *, seed, progress)`` returning
tables with the columns of :mod:`comparison.columns`: escape events (``run``, ``particle``, ``t``)
and shell occupancies (``t``, ``shell``, ``r``, ``n``, ``area``), which the avalanche statistics
(:mod:`comparison.avalanches`) and the p(rho, r) calibration consume unchanged.
"""
