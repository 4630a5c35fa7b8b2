"""The social-force model's effects and keys with their defaults and ranges, without the model
(issue 28: ``egress describe`` reads them without pandas or the compiled kernels);
:mod:`discrete.social_force` re-exports every name."""
from __future__ import annotations

from typing import Any

from comparison.columns import PARTICLE, TIME

__all__ = ["EFFECTS", "DEFAULT_EFFECTS", "TRAJECTORY_COLUMNS", "N_MAX", "DURATION_MAX", "DEFAULTS"]

EFFECTS = ("repulsion", "body_force", "friction", "walls", "fluctuations", "anisotropy", "elliptical", "geodesic",
           "turning")
DEFAULT_EFFECTS = ("repulsion", "body_force", "friction", "walls")
TRAJECTORY_COLUMNS = (PARTICLE, "frame", TIME, "x", "y")
N_MAX = 200_000
DURATION_MAX = 1e5

# name -> (default, lo, hi, lo_open, doc); SI units
DEFAULTS: dict[str, tuple[Any, float | None, float | None, bool, str]] = {
    "mass": (80.0, 0.0, 1e4, True, "body mass m (kg)"),
    "tau": (0.5, 0.0, 100.0, True, "relaxation time tau of the driving term (s)"),
    "A": (2000.0, 0.0, 1e6, False, "repulsion strength A (N)"),
    "B": (0.08, 0.0, 10.0, True, "repulsion range B (m)"),
    "A_wall": (None, 0.0, 1e6, False, "wall repulsion strength (N); default A (the paper uses one A for people and walls)"),
    "B_wall": (None, 0.0, 10.0, True, "wall repulsion range (m); default B"),
    "k": (1.2e5, 0.0, 1e8, False, "body-force constant k (kg/s^2)"),
    "kappa": (2.4e5, 0.0, 1e8, False, "sliding-friction constant kappa (kg/(m s))"),
    "diameter_min": (0.5, 0.0, 2.0, True, "smallest body diameter 2 r (m); diameters uniform in [min, max]"),
    "diameter_max": (0.7, 0.0, 2.0, True, "largest body diameter 2 r (m)"),
    "noise": (20.0, 0.0, 1e5, False, "fluctuation strength (N s^1/2): velocity variance per axis noise^2 tau/(2 m^2)"),
    "lambda_aniso": (1.0, 0.0, 1.0, False, "anisotropy lambda of the psychological force: weight of a person straight "
                     "behind (1 = isotropic; Helbing & Molnar 1995)"),
    "dt_ellipse": (0.5, 0.0, 10.0, False, "look-ahead time Delta t of the elliptical specification II (s): the ellipse "
                   "of j's repulsion stretches along (v_j - v_i) Delta t (Johansson, Helbing & Shukla 2007)"),
    "depth_ratio": (0.6, 0.1, 1.0, False, "turning: body depth / shoulder breadth (chest depth ~0.25-0.28 m against "
                    "bideltoid breadths 0.40-0.47 m, Pheasant & Haslegrave 2006 [unverified: recalled])"),
    "turn_force": (200.0, 0.0, 1e6, True, "turning: lateral contact squeeze (N, the smaller push of the two sides) "
                   "at which the torso turns fully sideways"),
    "turn_tau": (0.4, 0.0, 10.0, True, "turning: relaxation time of the torso's turn angle (s)"),
    "turn_social": (1.0, 0.0, 1.0, False, "turning: 1 = the psychological repulsion also sees the ellipses, 0 = it "
                    "keeps the discs of the shoulders (only contacts see the body's shape)"),
    "cutoff": (2.0, 0.0, 20.0, True, "neighbour and wall cut-off distance (m)"),
    "dt_max": (0.02, 0.0, 1.0, True, "largest time step (s)"),
    "dt_safety": (0.5, 0.0, 2.0, True, "fraction of the stability limit of the step (< 1 stable)"),
    "max_displacement": (0.03, 0.0, 10.0, True, "largest distance a person moves in one step (m)"),
    "dt_fixed": (None, 0.0, 1.0, True, "a fixed time step (s) instead of the control (accuracy studies)"),
    "removal_distance": (0.5, 0.0, 100.0, False, "distance past the exit line at which a person is removed (m)"),
    "door_lookahead": (0.5, 0.0, 100.0, False, "aim point this far beyond the door line (m)"),
    "room_width": (15.0, 1.0, 1000.0, False, "default room: wall length along the door wall (m)"),
    "room_depth": (15.0, 1.0, 1000.0, False, "default room: distance from the back wall to the door wall (m)"),
    "corridor_length": (0.0, 0.0, 100.0, False, "default room: corridor behind the door (m); 0 = free space"),
    "wall_clearance": (0.05, 0.0, 10.0, False, "random starts: gap between a body and a wall (m)"),
    "entry_gap": (0.0, 0.0, 1.0, False, "an entry (t_enter > 0) waits until this far from every body present (m)"),
    "shell_dr": (0.6, 0.0, 100.0, True, "shell thickness dr (m), about one body diameter"),
    "shell_dt": (None, 0.0, 1e4, True, "time between shell samples (s); default shell_dr / desired_speed"),
    "sample_dt": (0.1, 0.0, 1e4, True, "time between trajectory samples (s)"),
    "route_spacing": (0.05, 0.0, 10.0, True, "geodesic: grid spacing of the route field (m)"),
    "step_budget": (None, 1.0, 1e12, False, "most time steps a run may take; a run that needs more stops there and "
                    "reports step_budget_exhausted (a stiffness the step control cannot afford: not a result)"),
    "route_clearance": (None, 0.0, 5.0, False, "geodesic: the route field's distance from the walls (m); default the "
                        "median body radius rounded down to the grid, at most half the door width minus 1.5 cells"),
}
