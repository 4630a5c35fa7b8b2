"""Calibration study, part 4: the social-force crowd (a draining room) through the same extraction.

Called by :func:`comparison.studies.calibration.reproduce`; returns (markdown, summary, widths).
"""
from __future__ import annotations

import time
from pathlib import Path

from comparison.pipeline.report import markdown_table
from comparison.studies.calibration import _comp_md, _fit_md, _summ, _write_cal, widths_vs_time

__all__ = ["crowd_part"]


def crowd_part(out: Path, cfg: dict, seed: int, files: list[str]):
    from comparison.calibrate.pipeline import calibrate_positions

    try:
        from discrete import social_force as sf
    except ImportError as exc:  # pragma: no cover
        return f"**Crowd.** not available ({exc}).\n", {"available": False}, None
    t0 = time.perf_counter()
    room = cfg["crowd_room"]
    res = sf.run(n_pedestrians=cfg["crowd_n"], door_width=1.0, desired_speed=2.0, duration=300.0, seed=seed,
                 trajectories=True, room_width=room, room_depth=room)
    wall = time.perf_counter() - t0
    (x1, y1), (x2, y2) = res.params["door"]
    center = (0.5 * (x1 + x2), 0.5 * (y1 + y2))
    cal = calibrate_positions("crowd", res.trajectories, res.events, center=center, inward=tuple(res.params["outward"]),
                              r0=0.5, seed=seed, members=cfg["exp_members"], n_bootstrap=cfg["n_boot"])
    _write_cal(out, "crowd", cal, files)
    md = (f"**Crowd (social force, {cfg['crowd_n']} people, {room:g} m room, 1 m door, v0 = 2 m/s).** Units "
          f"measured from its trajectories like the experiment's: dr = {cal.units.dr:.3g} m, v0 = "
          f"{cal.units.v_free:.3g} m/s, dt = {cal.units.dt:.3g} s, rho_max = {cal.units.rho_max:.3g} /m^2. "
          f"Over-dispersion chi2/df = {cal.fit.dispersion:.2f}.\n\n" + _fit_md(cal)
          + "\nCross-validation:\n\n" + _comp_md(cal) + "\nSensitivity (+-20 %):\n\n" + markdown_table(cal.sensitivity)
          + "\nCaveats: " + "; ".join(cal.caveats) + ".\n\n"
          "![p check](calibration_crowd_p.png) ![avalanches](calibration_crowd_avalanches.png)\n")
    t_end = float(res.events["t"].max()) if len(res.events) else 1.0
    widths = widths_vs_time("crowd", cal.transitions, dr=cal.units.dr, rho_max=cal.units.rho_max,
                            fractions=(0.25, 0.5, 1.0), wall_per_time=wall / max(t_end, 1e-9))
    return md, _summ(cal), widths
