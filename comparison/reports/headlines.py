"""The headline claims of the sections that do not build their own, read off their summaries.

Each section's ``reproduce`` returns a :class:`~comparison.pipeline.report.ReportSection` whose
``summary`` holds its numbers; :func:`headline_claims` turns the ones a reader quotes (the paper's
claims and their verdicts) into :class:`~comparison.pipeline.claims.Claim` objects with their
interval, seeds and the command that re-derives them. A section that attaches claims itself keeps
them; a claim here is added only under an id the section has not used.

A number a summary does not have (a part not run at this scale, a fit with too few events) becomes
a claim with ``reason`` instead of a value, so the claims block says why a number is missing.
"""
from __future__ import annotations

import math
from typing import Any, Callable

from comparison.pipeline.claims import Claim

__all__ = ["headline_claims", "BUILDERS"]

_MISSING = object()


def _get(d: Any, *path, default=_MISSING):
    for p in path:
        if not isinstance(d, dict) or p not in d:
            return None if default is _MISSING else default
        d = d[p]
    return d


def _num(x) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _fmt(x, spec: str) -> str:
    """``x`` formatted with ``spec``, or "n/a" when the summary has no finite number."""
    v = _num(x)
    return "n/a" if v is None else format(v, spec)


def _ci(x) -> tuple[float | None, float | None] | None:
    if x is None:
        return None
    if isinstance(x, dict):  # bootstrap ci of several parameters: not one interval
        return None
    try:
        lo, hi = x
    except (TypeError, ValueError):
        return None
    lo, hi = _num(lo), _num(hi)
    if lo is None and hi is None:
        return None
    return (lo, hi)


class _Maker:
    """Claims of one section: ids under its key, its scale, seed and command."""

    def __init__(self, key: str, scale: str, seed: int):
        self.key, self.scale, self.seed = key, scale, seed
        self.command = f"egress reproduce --only {key} --scale {scale} --seed {seed}"
        self.out: list[Claim] = []

    def add(self, name: str, text: str, value, *, interval=None, method: str = "", unit: str = "", digits: int = 3,
            verdict: str | None = None, spread: dict | None = None, missing: str = "not computed in this run") -> None:
        v = value if isinstance(value, str) else _num(value)
        self.out.append(Claim(id=f"{self.key}.{name}", text=text, value=v, command=self.command,
                              interval=_ci(interval) if v is not None else None, method=method, unit=unit,
                              digits=digits, seeds=(self.seed,), spread=spread, verdict=verdict, scale=self.scale,
                              reason=None if v is not None else missing))


def _continuum(s: dict, m: _Maker) -> None:
    m.add("fig1b_shock_error", "Fig. 1(b): the Godunov solver's largest shock-position error over the run is "
          "{value} cells of the theory's shock law", s.get("fig1b_shock_error_max_over_dr"), digits=2,
          method="deterministic (finite volumes against the analytic shock law)",
          verdict="reproduced" if (_num(s.get("fig1b_shock_error_max_over_dr")) or math.inf) <= 1.0 else "not reproduced")
    m.add("fig1b_final_radius", "Fig. 1(b): final shock radius {value} (theory "
          f"{_fmt(s.get('fig1b_R8_theory'), '.4g')})", s.get("fig1b_R8_numerical"), digits=4,
          method="deterministic")
    m.add("fig1a_mass_balance", "Fig. 1(a): mass balance error of the steady state {value}",
          s.get("fig1a_mass_balance"), digits=2, method="deterministic")
    # observed orders of convergence per scheme: the smallest over the cases, every case in the text
    by_scheme: dict[str, dict[str, float]] = {}
    for key, v in (s.get("orders") or {}).items():
        scheme, _, case = key.partition("/")
        if _num(v) is not None:
            by_scheme.setdefault(scheme, {})[case] = float(v)
    for scheme, cases in sorted(by_scheme.items()):
        per_case = ", ".join(f"{c} {cases[c]:.2f}" for c in sorted(cases))
        m.add(f"order_{scheme.replace('-', '_')}", f"Observed order of convergence of the {scheme} scheme, the smallest "
              f"over the cases {{value}} ({per_case}; L1 error against the analytic or finest solution over the "
              "grid sizes of the accuracy table)", min(cases.values()), digits=3,
              method="least-squares slope of log error against log N (continuum.observed_orders)")


def _shell(s: dict, m: _Maker) -> None:
    p = _num(s.get("fig2a_paper_p_value"))
    m.add("fig2a_mean_avalanche", "Fig. 2(a): the paper's shell model, mean avalanche size {value} {interval}, "
          f"{int(s.get('fig2a_paper_n') or 0)} avalanches; the geometric (exponential) law is "
          + ("not rejected" if p is not None and p > 0.05 else "rejected" if p is not None else "untested")
          + (f" (parametric-bootstrap KS p = {p:.2g})" if p is not None else ""),
          s.get("fig2a_paper_mean"), interval=s.get("fig2a_paper_ci"), method="exact interval of the geometric mean",
          verdict=None if p is None else ("exponential: reproduced" if p > 0.05 else "exponential: not reproduced"))
    m.add("free_flow_from", "Shell model: free flow (no stopped step) from r0/dr = {value} (paper parameters)",
          s.get("free_flow_from_r0_over_dr_paper"), digits=3, method="scan of r0/dr")
    m.add("continuum_limit_order", "Shell model to continuum: observed order of convergence {value}",
          s.get("continuum_limit_order"), digits=2, method="least squares over refinements")


def _hopper(s: dict, m: _Maker) -> None:
    ci = _get(s, "beverloo_ci", "a")
    a = _num(s.get("beverloo_a"))
    if ci is None and a is not None and _num(_get(s, "beverloo_se", "a")) is not None:
        se = float(_get(s, "beverloo_se", "a"))
        ci = (a - 1.96 * se, a + 1.96 * se)
    m.add("beverloo_exponent", "Hopper: Beverloo exponent a = {value} {interval} (2D theory 3/2)", a, interval=ci,
          method="bootstrap over blocks", verdict=None if s.get("a_consistent_with_3_2") is None else
          ("3/2 inside the interval" if s["a_consistent_with_3_2"] else "3/2 outside the interval"))
    pexp = _num(s.get("clog_exponential_p"))
    m.add("avalanche_mean_size", f"Hopper at D = {_fmt(s.get('clog_D'), 'g')} d: mean avalanche size "
          "{value}" + (f", {s.get('clog_n_avalanches')} avalanches; geometric law KS p = {pexp:.2g}" if pexp is not None else ""),
          s.get("clog_mean_size"), method="parametric bootstrap KS",
          verdict=None if pexp is None else ("exponential: not rejected" if pexp > 0.05 else "exponential: rejected"),
          missing="too few avalanches at this scale")
    m.add("friction_shift", "Hopper: friction mu shifts the clogging width D* by {value} d (95 % half-width "
          f"{_fmt(s.get('D_star_shift_95'), '.2f')} d)", s.get("D_star_shift"), digits=2,
          interval=None if _num(s.get("D_star_shift")) is None else
          (s["D_star_shift"] - (s.get("D_star_shift_95") or math.nan), s["D_star_shift"] + (s.get("D_star_shift_95") or math.nan)),
          method="fits ln<s> = b + c D^2, intervals in quadrature", missing="not enough avalanches on both sides")


def _evacuation(s: dict, m: _Maker) -> None:
    f = s.get("faster_is_slower") or {}
    m.add("faster_is_slower", "Evacuation: smallest mean evacuation time {value} at v0 = "
          f"{_fmt(f.get('v0_star'), 'g')} m/s" + ("; T(v_max)/T(v0*) = "
          f"{_fmt(f.get('ratio_high'), '.2f')}"), f.get("t_star_s"), unit="s", interval=f.get("t_star_ci"),
          method="Student t over seeds",
          verdict=None if "interior" not in f else ("interior minimum (faster is slower)" if f["interior"]
                                                      else "no established interior minimum"))
    h = s.get("high_speed") or {}
    m.add("arrest_tail_alpha", f"Evacuation at v0 = {_fmt(h.get('v0'), 'g')} m/s: arrest-time tail "
          "alpha = {value} {interval}", h.get("alpha"), interval=h.get("alpha_ci"), digits=3,
          method="arrest_tail (bootstrap re-choosing t_min)", verdict=h.get("verdict"), missing="too few arrests")
    for k, v in sorted((s.get("experiments") or {}).items()):
        src, room = k.split("/", 1)
        if src != "fitted":
            continue
        name = "flow_error_" + "".join(ch if ch.isalnum() else "_" for ch in room.lower())
        m.add(name, f"Evacuation's fitted set in {room}: flow {_fmt(v.get('J_censored'), '.2f')}/s against "
              f"{_fmt(v.get('J_exp'), '.2f')}/s measured, relative error {{value}}",
              v.get("rel_err"), digits=2, method="mean over the section's seeds")


def _experiments(s: dict, m: _Maker) -> None:
    for room, v in sorted(s.items()):
        if not isinstance(v, dict):
            continue
        name = "alpha_" + "".join(ch if ch.isalnum() else "_" for ch in room.lower())
        m.add(name, f"{room}: {v.get('passages')} passages, {_fmt(v.get('flow_per_s'), '.2f')}/s; "
              "time-lapse tail alpha = {value} {interval}", v.get("alpha"),
              interval=(v.get("alpha_lo"), v.get("alpha_hi")) if "alpha_lo" in v else None,
              method="arrest_tail", verdict=v.get("verdict"), missing="too few arrests")


def _peers(s: dict, m: _Maker) -> None:
    g = s.get("granular") or {}
    m.add("granular_flow_difference", "Peers: largest relative difference of the hopper flow W between pymunk and "
          "LAMMPS at D >= 4 d {value}", g.get("rel_diff_max_D_ge_4"), digits=2, method="mean flow per engine",
          verdict=g.get("goal_verdict"), missing=(s.get("skipped") or {}).get("lammps") or "granular part not run")


def _gap(s: dict, m: _Maker) -> None:
    for r in s.get("front_reversals") or []:
        if not isinstance(r, dict) or "system" not in r:
            continue
        name = "front_reversals_" + "".join(ch if ch.isalnum() else "_" for ch in str(r["system"]).lower()).strip("_")
        m.add(name[:60], f"Alternating jam front, {r['system']}: reversals per shell and time {{value}} {{interval}}",
              r.get("rate_per_shell_time"), interval=(r.get("rate_per_shell_time_lo"), r.get("rate_per_shell_time_hi")),
              digits=2, method="Poisson interval of the reversal count", missing="no front in this record")


#: section key -> builder(summary, maker)
BUILDERS: dict[str, Callable[[dict, _Maker], None]] = {
    "continuum": _continuum, "shell": _shell, "hopper": _hopper, "evacuation": _evacuation,
    "experiments": _experiments, "peers": _peers, "gap": _gap,
}


def headline_claims(key: str, summary: dict, *, scale: str, seed: int, taken: set[str] = frozenset()) -> list[Claim]:
    """The claims :data:`BUILDERS` reads off section ``key``'s ``summary``, minus ids in ``taken``."""
    build = BUILDERS.get(key)
    if build is None or not isinstance(summary, dict):
        return []
    m = _Maker(key, scale, seed)
    build(summary, m)
    return [c for c in m.out if c.id not in taken]
