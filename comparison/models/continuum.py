"""Scene adapter for the continuum model: ``SCHEMA`` and ``run(config, *, seed, progress)``.

Tables returned by :func:`run`:

- ``profile``: columns ``t``, ``r``, ``rho`` (cell centres; one block per profile time);
- ``stationary``: ``r``, ``rho_free`` (rho_-(r, Q_in)), ``rho_jammed`` (rho_+(r, Q_out)) on 401
  radii (NaN where no stationary state exists) -- the asymptotic curves of Fig. 1;
- ``history``: ``t``, ``mass``, ``inflow``, ``outflow``, ``flux_in``, ``flux_out``,
  ``mass_balance`` per output time;
- ``shock`` (initial.profile = "step" only): ``t``, ``R_numerical``, ``R_theory`` (shock
  equation dR/dt = -(Q_in - Q_out) / (w(R) [rho_-(R, Q_in) - rho_+(R, Q_out)]) with the
  diagram's stationary branches: closed form for polar Greenshields, numerical otherwise; w = 1
  when planar; NaN once R leaves (r0, r_in)), ``error_over_dr``.

Summary: the solver diagnostics, ``n_cells``, ``dr_min``, ``dr_max``, ``Q_in``, ``Q_out``, ``rho_in``;
always ``L1_error_free`` / ``Linf_error_free`` (final profile against exact width-weighted cell
averages of rho_-(x, Q_in); None when no free stationary state exists on all of [r0, r_in]: no
Q_in, or r0 < r_crit(Q_in)); for profile = "step" also ``shock_error_max_over_dr``,
``R_final_numerical``, ``R_final_theory``.

Cross-field check (``SCHEMA.check``): a key that only applies under another geometry kind, relation
or scheme (``ONLY_IN``) is refused when the scene sets it; keys of the switches flow.given,
initial.profile and of the effects may stay, and are range-checked whenever set.

Geometry (``[geometry] kind``): "polar" -- the hopper of eq. ``cont``, width f pi r; "channel" --
the width-varying form of the paper's closing section, d rho/dt + d(rho V)/dx =
-(rho V / w) dw/dx, on x in [r0, r_in] (x = distance upstream from the exit) with w(x) from
``width_law``: "linear" w = w_exit + (w_in - w_exit) s, "exponential" w = w_exit (w_in/w_exit)^s,
s = (x - r0)/(r_in - r0). With the effect geometric_source off either kind runs planar 1D LWR.

The model is deterministic: ``seed`` is accepted and ignored.
"""
from __future__ import annotations


from typing import TYPE_CHECKING

import numpy as np

import continuum as C
from comparison.pipeline.scene import Field, RunResult, Schema

if TYPE_CHECKING:  # pandas loads when the model runs, not when a scene is validated
    import pandas as pd

__all__ = ["SCHEMA", "run", "estimate_output_bytes", "build", "shock_location", "shock_theory", "width_function"]

EFFECTS = {
    "geometric_source": "the merging term of eq. cont, -rho V / r (geometry.kind = polar: hopper of opening "
                        "f pi r), or -(rho V / w) dw/dx (kind = channel); off: planar 1D LWR on [r0, r_in] "
                        "(a kernel path without widths; flows per unit width)",
    "inflow": "inflow at r_in (flow.Q_in or flow.rho_in, ghost cell entering through its demand); off: closed "
              "inlet, no inflow computed",
    "capacity_exit": "capacity-limited exit F_0 = min(w_0 D(rho_0), Q_out) with exit.Q_out; off: the exit of "
                     "exit.floating (free, zero_gradient or closed)",
}

SECTIONS = {
    "geometry": {
        "kind": Field(str, "polar", choices=("polar", "channel"),
                      doc="polar: hopper, width f pi r (eq. cont); channel: width w(x) from width_law "
                          "(closing section of the paper)"),
        "r0": Field(float, 2.0, lo=0.0, hi=1e6,
                    doc="polar: exit radius r0 (half exit width); channel: coordinate x of the exit"),
        "r_in": Field(float, 12.0, lo=0.0, hi=1e6, lo_open=True,
                      doc="inlet radius (polar) or inlet coordinate x (channel), > r0"),
        "f": Field(float, 1.0, lo=0.0, hi=1.0, lo_open=True, doc="opening factor f (f = 1: half circle); kind = polar only"),
        "width_law": Field(str, "linear", choices=("linear", "exponential"),
                           doc="channel width between w_exit at r0 and w_in at r_in: linear, or exponential "
                               "(constant relative taper (dw/dx)/w); kind = channel only"),
        "w_exit": Field(float, None, lo=0.0, lo_open=True, hi=1e6, doc="channel width at the exit x = r0; kind = channel only (required there)"),
        "w_in": Field(float, None, lo=0.0, lo_open=True, hi=1e6, doc="channel width at the inlet x = r_in; kind = channel only (required there)"),
    },
    "fundamental": {
        "relation": Field(str, "greenshields", choices=("greenshields", "weidmann"),
                          doc="velocity-density relation: eq. velocity, or Weidmann (1993)"),
        # lower bounds 1e-9, not 0: a denormal v0, rho_max or gamma overflows the Weidmann closed form
        "v0": Field(float, None, lo=1e-9, hi=1e6,
                    doc="free speed; unset: 1 (greenshields) or 1.34 (weidmann)"),
        "rho_max": Field(float, None, lo=1e-9, hi=1e6,
                         doc="jam density; unset: 1 (greenshields) or 5.4 (weidmann)"),
        "gamma": Field(float, 1.913, lo=1e-9, hi=1e6, doc="Weidmann gamma (density units); relation = weidmann only"),
    },
    "grid": {
        "n_cells": Field(int, 400, lo=3, hi=10_000_000, doc="number of cells on [r0, r_in]"),
        "stretch": Field(float, 1.0, lo=0.5, hi=2.0,
                         doc="ratio of successive cell sizes (1: uniform; > 1: fine cells at the exit)"),
    },
    "flow": {
        "given": Field(str, "Q_in", choices=("Q_in", "rho_in"),
                       doc="which key sets the inflow: Q_in (then rho_in = rho_-(r_in, Q_in)) or rho_in"),
        "Q_in": Field(float, None, lo=0.0, hi=1e6, doc="overall inflow Q_in (per unit width if planar)"),
        "rho_in": Field(float, None, lo=0.0, hi=1e6, doc="inflow density at r_in, <= rho_max"),
    },
    "exit": {
        "floating": Field(str, "free", choices=("free", "zero_gradient", "closed"),
                          doc="exit without capacity_exit: free F0 = w0 D(rho0), zero-gradient ghost, or closed"),
        "Q_out": Field(float, None, lo=0.0, hi=1e6,
                       doc="capacity of the exit (capacity_exit); unset: min(2 r0 q_max, f pi r0 q_max)"),
    },
    "initial": {
        "profile": Field(str, "stationary_free", choices=("stationary_free", "hump", "step", "uniform"),
                         doc="initial data: rho_-(r, Q_in); rho_- plus a Gaussian hump; step rho_+(Q_out) "
                             "below step_R0 and rho_-(Q_in) above; or a constant"),
        "rho": Field(float, 0.0, lo=0.0, hi=1e6, doc="density of the uniform profile, <= rho_max"),
        "hump_amplitude": Field(float, 0.2, lo=0.0, hi=1e6, doc="hump height (result clipped to [0, rho_max])"),
        "hump_centre": Field(float, None, lo=0.0, hi=1e6, doc="hump centre radius; unset: (r0 + r_in)/2"),
        "hump_width": Field(float, 0.8, lo=0.0, hi=1e6, lo_open=True, doc="hump standard deviation (length)"),
        "step_R0": Field(float, None, lo=0.0, hi=1e6, doc="initial shock position R0 in (r0, r_in), required for profile = step (checked whenever set)"),
    },
    "solver": {
        "scheme": Field(str, "godunov", choices=("godunov", "muscl", "wb", "wb2"),
                        doc="first-order Godunov, second-order MUSCL + SSP-RK, well-balanced first order, or "
                            "well-balanced second order"),
        "limiter": Field(str, "mc", choices=("minmod", "mc", "vanleer"), doc="slope limiter; scheme = muscl or wb2 only"),
        "rk": Field(int, 2, lo=2, hi=3, doc="SSP Runge-Kutta order; scheme = muscl or wb2 only"),
        "cfl": Field(float, None, lo=0.0, lo_open=True, hi=1.0,
                     doc="CFL number of the area-aware step; <= 0.5 for muscl, wb2; unset: 0.9 (0.45)"),
    },
    "output": {
        "t_end": Field(float, 40.0, lo=0.0, lo_open=True, hi=1e7, doc="final time"),
        "profile_times": Field(list, None, lo=0.0, hi=1e7,
                               doc="times of the profile table (<= t_end); unset: n_profiles equally spaced"),
        "n_profiles": Field(int, 6, lo=2, hi=1000, doc="number of equally spaced profile times incl. 0, t_end"),
        "n_shock_times": Field(int, 81, lo=2, hi=100_000, doc="times of the shock table (profile = step)"),
    },
}


def _fd(cfg) -> C.FundamentalDiagram:
    fsec = cfg["fundamental"]
    if fsec["relation"] == "greenshields":
        return C.greenshields(v0=fsec["v0"] or 1.0, rho_max=fsec["rho_max"] or 1.0)
    return C.weidmann(v0=fsec["v0"] or 1.34, gamma=fsec["gamma"], rho_max=fsec["rho_max"] or 5.4)


def _polar(cfg) -> bool:
    """Geometric source on (polar hopper or channel)."""
    return "geometric_source" in cfg["effects"]


def _geometry(cfg) -> str:
    """'polar', 'channel' or 'planar' (geometric source off)."""
    return cfg["geometry"]["kind"] if _polar(cfg) else "planar"


def width_function(cfg):
    """w(x) of the scene as a vectorised callable (f pi r; the channel law; 1 when planar)."""
    g = cfg["geometry"]
    geo = _geometry(cfg)
    if geo == "polar":
        f = g["f"]
        return lambda x: f * np.pi * np.asarray(x, dtype=float)
    if geo == "planar":
        return lambda x: np.ones_like(np.asarray(x, dtype=float))
    r0, L, we, wi = g["r0"], g["r_in"] - g["r0"], g["w_exit"], g["w_in"]
    if g["width_law"] == "linear":
        return lambda x: we + (wi - we) * (np.asarray(x, dtype=float) - r0) / L
    return lambda x: we * (wi / we) ** ((np.asarray(x, dtype=float) - r0) / L)


def _width(cfg, r: float) -> float:
    return float(width_function(cfg)(np.array([float(r)]))[0])


def _branch(cfg, fd, x, Q, branch: str) -> np.ndarray:
    """Stationary branch w(x) q(rho) = Q (NaN where Q / w(x) > q_max)."""
    return C.stationary_width_profile(x, Q, branch, fd, width_function(cfg))


def _q_in(cfg, fd) -> float | None:
    """Overall inflow (per unit width if planar) from flow.Q_in or flow.rho_in.

    With rho_in given, the inlet ghost state sends its demand, so Q_in = w(r_in) D(rho_in)
    (= w q(rho_in) for rho_in <= rho_c; a jammed rho_in sends q_max, the Godunov boundary flux)."""
    fl = cfg["flow"]
    if fl["given"] == "Q_in":
        return fl["Q_in"]
    if fl["rho_in"] is not None:
        return _width(cfg, cfg["geometry"]["r_in"]) * float(fd.demand(fl["rho_in"]))
    return None


def _q_out(cfg, fd) -> float:
    """Largest outflow the exit allows (used for rho_+ and the shock law)."""
    r0 = cfg["geometry"]["r0"]
    if "capacity_exit" in cfg["effects"]:
        q = cfg["exit"]["Q_out"]
        if q is None:
            # polar: the paper's min(2 r0 q_max, f pi r0 q_max); channel: w_exit q_max; planar: q_max
            q = _width(cfg, r0) * fd.q_max
            if _geometry(cfg) == "polar":
                q = min(2 * r0 * fd.q_max, q)
        return q
    if cfg["exit"]["floating"] == "closed":
        return 0.0
    return _width(cfg, r0) * fd.q_max


# Keys that only mean something for one value of a mode key: (section, key, mode section, mode key,
# modes where it applies). Setting one under another mode is refused (it would be silently ignored).
# flow.given, initial.profile and the effects are switches, not listed here: scenes carry the keys
# of the alternatives so that one --set switches (fig1a.toml ships rho_in for given = "rho_in";
# channel.toml's step_R0 stays when a run switches to profile = "uniform"); those keys are
# range-checked whenever they are set.
ONLY_IN = (
    ("geometry", "f", "geometry", "kind", ("polar",)),
    ("geometry", "width_law", "geometry", "kind", ("channel",)),
    ("geometry", "w_exit", "geometry", "kind", ("channel",)),
    ("geometry", "w_in", "geometry", "kind", ("channel",)),
    ("fundamental", "gamma", "fundamental", "relation", ("weidmann",)),
    ("solver", "limiter", "solver", "scheme", ("muscl", "wb2")),
    ("solver", "rk", "solver", "scheme", ("muscl", "wb2")),
)


def _mode_problems(cfg, given: frozenset[str]) -> list[str]:
    out = []
    for sec, key, msec, mkey, modes in ONLY_IN:
        mode = cfg[msec][mkey]
        if mode not in modes and f"{sec}.{key}" in given:
            where = " or ".join(repr(m) for m in modes)
            out.append(f"{sec}.{key} applies only when {msec}.{mkey} = {where} (this scene: {mode!r}); "
                       f"remove {sec}.{key} or set {msec}.{mkey}")
    return out


def _check(cfg, given: frozenset[str] = frozenset()) -> list[str]:
    out = _mode_problems(cfg, given)
    g, fl, ini, so = cfg["geometry"], cfg["flow"], cfg["initial"], cfg["solver"]
    if g["r_in"] <= g["r0"]:
        out.append(f"geometry.r_in ({g['r_in']:g}) must be > geometry.r0 ({g['r0']:g})")
        return out
    if g["kind"] == "channel":
        missing = [k for k in ("w_exit", "w_in") if g[k] is None]
        if missing:
            return out + [f"geometry.{k} is required for geometry.kind = 'channel' (a width in (0, 1e6])"
                          for k in missing]
    try:
        fd = _fd(cfg)
    except ValueError as exc:
        return out + [f"fundamental: {exc}"]
    if fl["rho_in"] is not None and fl["rho_in"] > fd.rho_max:
        out.append(f"flow.rho_in ({fl['rho_in']:g}) must be in [0, rho_max={fd.rho_max:g}]")
    needs_q = "inflow" in cfg["effects"] or ini["profile"] in ("stationary_free", "hump", "step")
    key = fl["given"]
    if needs_q and fl[key] is None:
        out.append(f"flow.{key} is required (flow.given = {key!r}; needed by effect inflow or initial.profile "
                   f"{ini['profile']!r})")
    if fl["Q_in"] is not None:  # whenever set, also if flow.given = "rho_in" (a switch)
        cap = _width(cfg, g["r_in"]) * fd.q_max
        if fl["Q_in"] > cap:
            out.append(f"flow.Q_in ({fl['Q_in']:g}) must be in [0, {cap:g}] (= w(r_in) q_max: no free-flow state "
                       "at r_in above it; r_in must be >= r_crit(Q_in))")
    if ini["rho"] > fd.rho_max:
        out.append(f"initial.rho ({ini['rho']:g}) must be in [0, rho_max={fd.rho_max:g}]")
    R0 = ini["step_R0"]
    if R0 is not None and not g["r0"] < R0 < g["r_in"]:
        # whenever set, also for another profile (initial.profile is a switch)
        out.append(f"initial.step_R0 ({R0:g}) must be in (geometry.r0={g['r0']:g}, geometry.r_in={g['r_in']:g})")
    elif ini["profile"] == "step":
        if R0 is None:
            out.append(f"initial.step_R0 is required for initial.profile = 'step' (a radius in "
                       f"(geometry.r0={g['r0']:g}, geometry.r_in={g['r_in']:g}))")
        elif not out:
            qo = _q_out(cfg, fd)
            x = np.linspace(g["r0"], R0, 257)
            w_min = float(np.min(width_function(cfg)(x)))
            if qo > w_min * fd.q_max * (1 + 1e-12):
                out.append(f"exit.Q_out ({qo:g}): rho_+(x, Q_out) does not exist everywhere on [geometry.r0, "
                           f"initial.step_R0] (narrowest width {w_min:g}); Q_out must be in [0, "
                           f"{w_min * fd.q_max:g}] for profile 'step'")
    if ini["hump_centre"] is not None and not g["r0"] <= ini["hump_centre"] <= g["r_in"]:
        out.append(f"initial.hump_centre ({ini['hump_centre']:g}) must be in [geometry.r0, geometry.r_in]")
    if so["cfl"] is not None and so["scheme"] in ("muscl", "wb2") and so["cfl"] > 0.5:
        out.append(f"solver.cfl ({so['cfl']:g}) must be in (0, 0.5] for scheme {so['scheme']!r}")
    pt = cfg["output"]["profile_times"]
    if pt is not None and (len(pt) == 0 or max(pt) > cfg["output"]["t_end"]):
        out.append(f"output.profile_times must be a non-empty list of times in [0, output.t_end="
                   f"{cfg['output']['t_end']:g}]")
    return out


SCHEMA = Schema(
    model="continuum",
    sections=SECTIONS,
    effects=EFFECTS,
    default_effects=("geometric_source", "inflow"),
    check=_check,
    doc="Finite-volume solution of the polar continuity equation (eq. cont) with a velocity-density relation "
        "(eq. velocity or Weidmann); see docs/continuum.md.",
)


def _initial(cfg, fd, grid, Q_in, Q_out) -> np.ndarray:
    ini = cfg["initial"]
    r = grid.centres

    def free():
        rho = _branch(cfg, fd, r, Q_in, "free")
        # below r_crit(Q_in) there is no free state: use rho_c (the capacity state) there
        return np.where(np.isnan(rho), fd.rho_c, rho)

    if ini["profile"] == "uniform":
        return np.full(r.size, ini["rho"])
    if ini["profile"] == "stationary_free":
        return free()
    if ini["profile"] == "hump":
        c = ini["hump_centre"] if ini["hump_centre"] is not None else 0.5 * (grid.r0 + grid.r_in)
        rho = free() + ini["hump_amplitude"] * np.exp(-0.5 * ((r - c) / ini["hump_width"]) ** 2)
        return np.clip(rho, 0.0, fd.rho_max)
    # step: rho_+(r, Q_out) below R0, rho_-(r, Q_in) above
    jam = _branch(cfg, fd, r, Q_out, "jammed")
    jam = np.where(np.isnan(jam), fd.rho_c, jam)
    R0 = ini["step_R0"]
    rho = np.where(r < R0, jam, free())
    # the cell cut by R0 gets the length-weighted mix, so the initial shock sits exactly at R0
    k = int(np.searchsorted(grid.faces, R0)) - 1
    if 0 <= k < grid.n_cells:
        phi = (R0 - grid.faces[k]) / grid.dr[k]
        rho[k] = phi * jam[k] + (1.0 - phi) * free()[k]
    return rho


def build(cfg) -> dict:
    """Objects of a validated configuration: grid, fd, rho0, inlet, exit, scheme, Q_in, Q_out."""
    fd = _fd(cfg)
    g = cfg["geometry"]
    geo = _geometry(cfg)
    if geo == "polar":
        grid = C.Grid.polar(g["r0"], g["r_in"], cfg["grid"]["n_cells"], f=g["f"], stretch=cfg["grid"]["stretch"])
    elif geo == "channel":
        faces = C.polar_faces(g["r0"], g["r_in"], cfg["grid"]["n_cells"], stretch=cfg["grid"]["stretch"])
        grid = C.Grid.channel(faces, width_function(cfg))
    else:
        grid = C.Grid.planar(g["r0"], g["r_in"], cfg["grid"]["n_cells"], stretch=cfg["grid"]["stretch"])
    Q_in = _q_in(cfg, fd)
    Q_out = _q_out(cfg, fd)
    if "inflow" in cfg["effects"]:
        fl = cfg["flow"]
        inlet = C.InflowRate(fl["Q_in"]) if fl["given"] == "Q_in" else C.InflowDensity(fl["rho_in"])
    else:
        inlet = C.ClosedInlet()
    if "capacity_exit" in cfg["effects"]:
        exit_ = C.CapacityExit(Q_out)
    else:
        exit_ = {"free": C.FreeExit(), "zero_gradient": C.ZeroGradientExit(),
                 "closed": C.ClosedExit()}[cfg["exit"]["floating"]]
    so = cfg["solver"]
    scheme = C.Scheme(so["scheme"], limiter=so["limiter"], rk=so["rk"], cfl=so["cfl"])
    rho0 = _initial(cfg, fd, grid, Q_in, Q_out)
    return dict(grid=grid, fd=fd, rho0=rho0, inlet=inlet, exit=exit_, scheme=scheme, Q_in=Q_in, Q_out=Q_out)


def shock_location(grid: C.Grid, rho: np.ndarray, rho_free: np.ndarray, rho_jam: np.ndarray,
                   window: int = 8) -> float:
    """Sub-cell shock position from a profile (volume-of-fluid estimate).

    The jammed fraction phi_i = clip((rho_i - rho_free_i)/(rho_jam_i - rho_free_i), 0, 1) is
    summed over +-``window`` cells around the upstream-most cell with phi >= 1/2:
    R = r_{lo-1/2} + sum phi_i dr_i. For a sharp shock this is exact; smearing by the scheme
    conserves the jammed length, so the estimate is insensitive to it. NaN if no cell is jammed.
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        phi = np.clip((rho - rho_free) / (rho_jam - rho_free), 0.0, 1.0)
    phi = np.where(np.isfinite(phi), phi, 0.0)
    jam = np.nonzero(phi >= 0.5)[0]
    if jam.size == 0:
        return float("nan")
    k = int(jam[-1])
    lo, hi = max(k - window, 0), min(k + window + 1, rho.size)
    return float(grid.faces[lo] + np.sum(phi[lo:hi] * grid.dr[lo:hi]))


def shock_theory(cfg, fd, t: np.ndarray, Q_in: float, Q_out: float) -> np.ndarray:
    """R(t) of the shock equation for the scene (NaN after R leaves the range where both
    stationary branches exist): :func:`continuum.shock_position` for polar Greenshields (closed-form
    rho_+-), :func:`continuum.shock_position_general` with the scene's w(x) otherwise."""
    R0 = cfg["initial"]["step_R0"]
    g = cfg["geometry"]

    def law(tt):
        if _geometry(cfg) == "polar" and fd.name == "greenshields":
            return C.shock_position(tt, R0, Q_in, Q_out, v0=fd.v0, rho_max=fd.rho_max, f=g["f"])
        return C.shock_position_general(tt, R0, Q_in, Q_out, fd=fd, width=width_function(cfg))

    t = np.asarray(t, dtype=float)
    out = np.full(t.size, np.nan)
    try:
        return law(t)
    except ValueError:
        pass
    # the shock reaches a radius without both branches: keep the longest valid prefix (bisection)
    lo, hi = 0, t.size  # law(t[:lo]) works, law(t[:hi]) fails
    while hi - lo > 1:
        mid = (lo + hi) // 2
        try:
            law(t[:mid])
            lo = mid
        except ValueError:
            hi = mid
    if lo:
        out[:lo] = law(t[:lo])
    return out


def _stationary_table(cfg, fd, Q_in, Q_out) -> pd.DataFrame:
    g = cfg["geometry"]
    r = np.linspace(g["r0"], g["r_in"], 401)
    free = _branch(cfg, fd, r, Q_in, "free") if Q_in is not None else np.full(r.size, np.nan)
    jam = _branch(cfg, fd, r, Q_out, "jammed")
    import pandas as pd

    return pd.DataFrame({"r": r, "rho_free": free, "rho_jammed": jam})


def _free_cell_averages(cfg, fd, grid, Q_in) -> np.ndarray:
    """Exact width-weighted cell averages int w rho dx / int w dx of rho_-(x, Q_in) (w(x) q = Q_in;
    Gauss-Legendre, 8 nodes per cell; rho_- is analytic away from r_crit)."""
    x, w = np.polynomial.legendre.leggauss(8)
    a, b = grid.faces[:-1, None], grid.faces[1:, None]
    r = 0.5 * (a + b) + 0.5 * (b - a) * x[None, :]
    rho = _branch(cfg, fd, r, Q_in, "free")
    wr = width_function(cfg)(r)
    return np.sum(w * wr * rho, axis=1) / np.sum(w * wr, axis=1)


def _output_times(out: dict, step: bool) -> tuple[np.ndarray, np.ndarray]:
    """(profile times, all output times) of a validated ``[output]`` section (as :func:`run` builds them)."""
    t_end = out["t_end"]
    pt = out["profile_times"]
    profile_times = np.unique(np.asarray(pt if pt is not None else np.linspace(0.0, t_end, out["n_profiles"])))
    shock_times = np.linspace(0.0, t_end, out["n_shock_times"]) if step else np.array([])
    return profile_times, np.unique(np.concatenate([profile_times, shock_times, [t_end]]))


def estimate_output_bytes(config: dict) -> int:
    """Upper estimate of the bytes of the tables :func:`run` returns (8 bytes a value, no
    simulation): profile (t, r, rho) x n_cells x profile times, history (7 columns) and shock (4)
    per output time, stationary 401 x 3."""
    out = config["output"]
    step = config["initial"]["profile"] == "step"
    profile_times, times = _output_times(out, step)
    n_cells = config["grid"]["n_cells"]
    values = 3 * n_cells * profile_times.size + 7 * times.size + 3 * 401
    if step:
        values += 4 * out["n_shock_times"]
    return 8 * int(values)


def run(config: dict, *, seed: int, progress) -> RunResult:
    """Run a validated continuum scene (deterministic; ``seed`` is ignored)."""
    b = build(config)
    grid, fd = b["grid"], b["fd"]
    out = config["output"]
    t_end = out["t_end"]
    pt = out["profile_times"]
    profile_times = np.unique(np.asarray(pt if pt is not None else np.linspace(0.0, t_end, out["n_profiles"])))
    step = config["initial"]["profile"] == "step"
    shock_times = np.linspace(0.0, t_end, out["n_shock_times"]) if step else np.array([])
    times = np.unique(np.concatenate([profile_times, shock_times, [t_end]]))
    sol = C.solve(grid, fd, b["rho0"], times, inlet=b["inlet"], exit=b["exit"], scheme=b["scheme"],
                  progress=progress)
    prof = sol.profiles
    d = sol.diagnostics
    summary = {k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in d.as_dict().items()}
    summary.update(n_cells=grid.n_cells, dr_min=float(grid.dr.min()), dr_max=float(grid.dr.max()),
                   Q_in=b["Q_in"], Q_out=b["Q_out"], rho_in=None)
    if isinstance(b["inlet"], C.InflowDensity):
        summary["rho_in"] = float(b["inlet"].rho_in)
    elif b["Q_in"] is not None:
        summary["rho_in"] = float(fd.rho_of_q(b["Q_in"] / _width(config, grid.r_in), "free"))
    Q_in = b["Q_in"]
    tables = {"profile": prof[np.isin(prof["t"].to_numpy(), profile_times)].reset_index(drop=True),
              "stationary": _stationary_table(config, fd, Q_in, b["Q_out"]),
              "history": d.history}
    # always present; None when there is no free stationary state on all of [r0, r_in] (no Q_in, or
    # r0 < r_crit(Q_in)); for a queue (step) it measures how far the final profile is from free flow
    summary["L1_error_free"] = summary["Linf_error_free"] = None
    if Q_in is not None:
        ex = _free_cell_averages(config, fd, grid, Q_in)
        if np.all(np.isfinite(ex)):
            err = np.abs(sol.rho - ex)
            summary["L1_error_free"] = float(np.sum(err * grid.dr) / (grid.r_in - grid.r0))
            summary["Linf_error_free"] = float(np.max(err))
    if step:
        r = grid.centres
        free = _branch(config, fd, r, Q_in, "free")
        jam = _branch(config, fd, r, b["Q_out"], "jammed")
        # below r_crit(Q_in) there is no free state; the initial data use rho_c there (see _initial)
        free = np.where(np.isnan(free), fd.rho_c, free)
        R_num = np.array([shock_location(grid, prof.loc[prof["t"] == t, "rho"].to_numpy(), free, jam)
                          for t in shock_times])
        R_th = shock_theory(config, fd, shock_times, Q_in, b["Q_out"])
        # outside (r0, r_in) the law no longer applies (the shock left, or the queue throttles the inflow)
        R_th = np.where((R_th > grid.r0) & (R_th < grid.r_in), R_th, np.nan)
        dr_loc = np.interp(np.nan_to_num(R_num, nan=grid.r0), r, grid.dr)
        import pandas as pd

        shock = pd.DataFrame({"t": shock_times, "R_numerical": R_num, "R_theory": R_th,
                              "error_over_dr": np.abs(R_num - R_th) / dr_loc})
        tables["shock"] = shock
        e = shock["error_over_dr"].to_numpy()
        summary["shock_error_max_over_dr"] = float(np.nanmax(e)) if np.any(np.isfinite(e)) else None
        summary["R_final_numerical"] = float(R_num[-1])
        summary["R_final_theory"] = float(R_th[-1]) if np.isfinite(R_th[-1]) else None
    return RunResult(summary=summary, tables=tables)
