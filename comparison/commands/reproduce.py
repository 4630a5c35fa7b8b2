"""``egress reproduce``: the paper's figures, the accuracy-versus-cost studies and the report.

Each study is a module with ``reproduce(out_dir, *, scale, seed, progress) -> ReportSection``.
Studies write into a staging directory next to the output directory; only when every study has
succeeded are the files moved into place (``os.replace``, one by one) and ``report.md`` and
``summary.json`` written last. A failed or interrupted (Ctrl-C) study leaves the previous output
untouched; an interrupt during the move leaves no ``summary.json``.

Seeds: study ``i`` gets ``SeedSequence(seed, spawn_key=(i,))`` reduced to an integer, so a
study's numbers do not depend on which other studies run (``--only``).
"""
from __future__ import annotations

import importlib
import os
import platform
import shutil
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Sequence

import numpy as np

from comparison.pipeline.claims import Claim, claims_to_json, render_markdown
from comparison.pipeline.progress import CostMeter, Progress, format_duration, silent
from comparison.pipeline.report import ReportSection, raw_missing

__all__ = ["STUDIES", "reproduce", "study_seed", "add_subparser", "run_command"]

# study name -> module; the order is the report's order and fixes each study's seed index.
STUDIES: dict[str, str] = {
    "continuum": "comparison.studies.continuum",
    "shell": "comparison.studies.shell",
    "experiments": "comparison.studies.experiments",
    "hopper": "comparison.studies.hopper",
    "evacuation": "comparison.studies.evacuation",
    "calibration": "comparison.studies.calibration",
    "peers": "comparison.studies.peers",
    "vibrated": "comparison.studies.vibrated",  # new studies go last: the others keep their seed index
    "capacity": "comparison.studies.capacity",
    "gap": "comparison.studies.gap",
}


#: The quick scale's budget: wall seconds of each study on an otherwise idle 2-core machine with the
#: kernels compiling (a fresh install), 300 s in all with the start-up and the report (issue 28).
#: It shares the progress bar between the studies (an equal share each said "4 min 40 s left" at
#: 67 %) and is printed beside the measured cost at the end of a run. Unlisted: 30 s.
STUDY_COST_S: dict[str, dict[str, float]] = {
    # (measured on an idle 2-core machine, kernels compiling, the later ones in the side process of
    # comparison.commands.precompile; 285 s for the main studies; vibrated and gap run beside them,
    # their wall time overlapping the others', so not in the sum)
    "quick": {"continuum": 30, "shell": 60, "experiments": 5, "hopper": 65, "evacuation": 55, "calibration": 30,
              "peers": 25, "vibrated": 60, "capacity": 15, "gap": 130},
    # full: rough (the hopper's 1778 s measured, the others scaled from their quick share)
    "full": {"continuum": 60, "shell": 2400, "experiments": 5, "hopper": 1800, "evacuation": 900,
             "calibration": 900},
}


#: Studies run beside the others, in a second process started after the first study (``BESIDE_NICE``
#: niceness: it takes the cores the main studies leave idle, e.g. while one fits on one core). Each
#: runs on one core or little more, so beside the others they fill the job's idle time instead of
#: adding their wall time to it (issue 28). ``EGRESS_BESIDE=0``: every study in the main process.
BESIDE: tuple[str, ...] = ("vibrated", "gap")
#: The order the main process runs the studies in (the report keeps :data:`STUDIES`' order, the seeds
#: do not depend on it): the ones that leave a core idle part of the time (the calibration's fits, the
#: peers' engines, the capacity runs) while the studies beside still run to fill it, the ones that
#: keep both cores busy (hopper, evacuation) last. Unlisted studies run after these, in STUDIES' order.
EXECUTION_ORDER: tuple[str, ...] = ("continuum", "shell", "calibration", "peers", "capacity", "experiments",
                                    "hopper", "evacuation")
BESIDE_NICE = 10
#: the file the beside process leaves its sections in (in the staging directory; removed with it)
_BESIDE_FILE = ".beside-sections.pkl"
_BESIDE_ERR = ".beside-stderr.txt"

#: The whole quick run's CPU budget (issue 28: <= 10 CPU-minutes with the kernels compiling).
CPU_BUDGET_S: dict[str, float] = {"quick": 600.0}
#: The whole quick run's wall budget, start-up and report included (issue 28: <= 5 minutes on an idle
#: 2-core machine with the kernels compiling).
WALL_BUDGET_S: dict[str, float] = {"quick": 300.0}


#: one-line help of each command this module registers (``egress --help`` lists it without importing more)
HELP = {
    "reproduce": "reproduce the paper's figures, the accuracy-cost studies and the report",
}


def budget_rows(summary: dict) -> list[dict]:
    """One row per study of a reproduce summary: measured wall/CPU/compile seconds and the budget."""
    budget = STUDY_COST_S.get(summary["scale"], {})
    rows = []
    for name, c in summary["study_cost"].items():
        b = budget.get(name)
        rows.append({"study": name, "wall_s": c["wall_s"], "cpu_s": c["cpu_s"], "compile_cpu_s": c["compile_cpu_s"],
                     "kernels_compiled": c["kernels_compiled"], "budget_wall_s": b})
    return rows


def budget_lines(summary: dict) -> list[str]:
    """The cost budget as a markdown table (also readable as plain text)."""
    rows = budget_rows(summary)
    beside = set(summary.get("beside_studies", ()))
    lines = ["| study | wall s | CPU s | compiling CPU s (kernels) | budget wall s |", "|---|---:|---:|---:|---:|"]
    for r in rows:
        b = "not budgeted" if r["budget_wall_s"] is None else f"{r['budget_wall_s']:.0f}"
        name = f"{r['study']} (beside the others)" if r["study"] in beside else r["study"]
        lines.append(f"| {name} | {r['wall_s']:.1f} | {r['cpu_s']:.1f} | "
                     f"{r['compile_cpu_s']:.1f} ({r['kernels_compiled']}) | {b} |")
    total_b = f"{sum(r['budget_wall_s'] or 0.0 for r in rows if r['study'] not in beside):.0f}"
    if summary["scale"] in CPU_BUDGET_S and set(summary["study_cost"]) == set(STUDIES):
        total_b = (f"{total_b} of the studies{' in turn' if beside else ''}, {WALL_BUDGET_S[summary['scale']]:.0f} in all "
                   f"(and {CPU_BUDGET_S[summary['scale']]:.0f} CPU-s)")
    lines.append(f"| all (incl. start-up and report) | {summary['wall_time_s']:.1f} | {summary['cpu_time_s']:.1f} | "
                 f"{sum(r['compile_cpu_s'] for r in rows):.1f} ({sum(r['kernels_compiled'] for r in rows)}) | "
                 f"{total_b} |")
    return lines


def _progress_shares(names: Sequence[str], scale: str,
                     measured: dict[str, float] | None = None) -> list[tuple[float, float]]:
    """(lo, hi) of the overall progress for each study, proportional to its expected cost: the wall
    seconds ``measured`` by the previous run into the same directory where there are some, else the
    budget :data:`STUDY_COST_S` (unlisted: 30 s). The ETA then follows from the time taken so far."""
    measured = measured or {}
    budget = STUDY_COST_S.get(scale, {})
    cost = [max(float(measured.get(n, budget.get(n, 30.0))), 0.1) for n in names]
    total = sum(cost) or 1.0
    edges = [0.0]
    for c in cost:
        edges.append(edges[-1] + c / total)
    edges[-1] = 1.0
    return list(zip(edges[:-1], edges[1:]))


def _measured_costs(out: Path, scale: str) -> dict[str, float]:
    """Wall seconds per study of the previous run at this scale in ``out`` (its summary.json), if any."""
    import json

    try:
        prev = json.loads((out / "summary.json").read_text())
        if prev.get("scale") != scale:
            return {}
        return {k: float(v["wall_s"]) for k, v in prev.get("study_cost", {}).items()}
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        return {}


class KernelCompiles:
    """Numba compilations (cache misses) in this process while active: seconds, count, by kernel.

    Each compilation that starts outside another one is shown as a progress note, so a first run
    (kernels compiling, as after an install) says so instead of sitting at one percentage.
    Cache hits do not count (numba fires ``numba:compile`` only when it compiles).
    """

    def __init__(self, progress: Progress | None = None):
        self.progress = progress
        self.seconds = 0.0
        self.cpu_seconds = 0.0
        self.count = 0
        self.by_kernel: dict[str, float] = {}
        self._depth = 0
        self._t0 = 0.0
        self._ev = None
        self._listener = None

    def __enter__(self) -> "KernelCompiles":
        try:
            from numba.core import event as ev
        except ImportError:  # no numba: nothing compiles
            return self
        watch = self

        class _Listener(ev.Listener):
            def on_start(self, event):
                watch._start(event)

            def on_end(self, event):
                watch._end(event)

        self._ev, self._listener = ev, _Listener()
        ev.register("numba:compile", self._listener)
        return self

    def __exit__(self, *exc) -> None:
        if self._ev is not None:
            self._ev.unregister("numba:compile", self._listener)
            self._ev = None

    @staticmethod
    def _name(event) -> str:
        disp = (event.data or {}).get("dispatcher")
        py = getattr(disp, "py_func", None)
        return f"{getattr(py, '__module__', '?')}.{getattr(py, '__qualname__', '?')}"

    def _start(self, event) -> None:
        self._depth += 1
        if self._depth == 1:
            self._t0, self._c0 = time.perf_counter(), time.process_time()
            self._top = self._name(event)
            if self.progress is not None:
                self.progress.note(f"compiling kernels (first run after an install; cached afterwards): "
                                   f"{self.count + 1}: {self._top.rsplit('.', 1)[-1]}")

    def _end(self, event) -> None:
        self._depth -= 1
        if self._depth == 0:
            dt = time.perf_counter() - self._t0
            self.seconds += dt
            self.cpu_seconds += time.process_time() - self._c0
            self.count += 1
            self.by_kernel[self._top] = self.by_kernel.get(self._top, 0.0) + dt


def study_seed(root: int, name: str) -> int:
    """Integer seed of a study: independent of which other studies run."""
    index = list(STUDIES).index(name)
    return int(np.random.SeedSequence(root, spawn_key=(index,)).generate_state(1, np.uint64)[0] >> 1)


def _move_tree(src: Path, dst: Path) -> None:
    for path in sorted(src.rglob("*")):
        if path.is_file():
            target = dst / path.relative_to(src)
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(path, target)


def run_study(module_name: str, staging: Path, *, scale: str, seed: int,
              progress: Progress) -> tuple[ReportSection, dict]:
    """One study (its module's ``reproduce`` at the study's own ``seed``) into ``staging``: its section
    and its cost (wall_s, cpu_s of this process and its workers, compile_s, compile_cpu_s,
    kernels_compiled: numba compilations in this process)."""
    with CostMeter() as cost, KernelCompiles(progress) as compiles:
        module = importlib.import_module(module_name)
        section = module.reproduce(staging, scale=scale, seed=seed, progress=progress)
    return section, {**cost.as_dict(), "compile_s": compiles.seconds, "compile_cpu_s": compiles.cpu_seconds,
                     "kernels_compiled": compiles.count}


def _check_raw(section: ReportSection, raw: dict, progress: Progress) -> None:
    # a raw nan/None in the report is a bug of the section that wrote it (say in words what is missing)
    if lines := raw_missing(section.markdown):
        raw[section.key] = {"lines": len(lines), "first": lines[0][:200]}
        progress.note(f"warning: section {section.key} shows a raw nan/None on {len(lines)} line(s), "
                      f"e.g. {lines[0][:120]!r}")


def execution_order(names: Sequence[str]) -> list[str]:
    """``names`` in the order the job runs them (:data:`EXECUTION_ORDER`, then the rest in STUDIES' order)."""
    rank = {n: i for i, n in enumerate(EXECUTION_ORDER)}
    index = {n: i for i, n in enumerate(STUDIES)}
    return sorted(names, key=lambda n: (rank.get(n, len(rank)), index.get(n, len(index))))


def beside_studies(names: Sequence[str]) -> list[str]:
    """The studies of ``names`` that run beside the others (:data:`BESIDE`); none when they would be
    alone (nothing to run beside) or with ``EGRESS_BESIDE=0``."""
    beside = [n for n in names if n in BESIDE]
    if os.environ.get("EGRESS_BESIDE", "1") == "0" or len(beside) == len(names):
        return []
    return beside


def _start_beside(names: Sequence[str], staging: Path, *, scale: str, seed: int):
    """``python -m comparison.commands.reproduce --beside STAGING ...``: the studies ``names`` in a
    second process (niceness :data:`BESIDE_NICE`), their sections left in ``STAGING/`` + _BESIDE_FILE."""
    import subprocess
    import sys

    from comparison.pipeline.progress import UNMETERED_CHILDREN

    err = open(staging / _BESIDE_ERR, "wb")
    try:
        jobs = [f"{n}={STUDIES[n]}:{study_seed(seed, n)}" for n in names]
        proc = subprocess.Popen([sys.executable, "-m", "comparison.commands.reproduce", "--beside", str(staging),
                                 "--scale", scale, *jobs],
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err)
    finally:
        err.close()
    UNMETERED_CHILDREN.add(proc.pid)  # its sections report their own cost
    return proc


def _finish_beside(proc, staging: Path, progress: Progress) -> list[tuple[str, ReportSection, dict]]:
    """Wait for the beside process (noting what is still running) and return its sections."""
    import pickle
    import subprocess

    from comparison.pipeline.progress import UNMETERED_CHILDREN

    try:
        proc.wait(timeout=1.0)
    except subprocess.TimeoutExpired:
        progress.note("waiting for the studies run beside the others")
        proc.wait()
    UNMETERED_CHILDREN.discard(proc.pid)
    if proc.returncode != 0:
        tail = (staging / _BESIDE_ERR).read_text(errors="replace").strip().splitlines()[-12:]
        raise RuntimeError("a study run beside the others failed:\n" + "\n".join(tail))
    with open(staging / _BESIDE_FILE, "rb") as fh:  # written by our own child in this job's staging
        result = pickle.load(fh)
    (staging / _BESIDE_FILE).unlink()
    (staging / _BESIDE_ERR).unlink(missing_ok=True)
    return result


def _beside_main(argv: Sequence[str]) -> int:
    """The beside process: ``--beside STAGING --scale S NAME=MODULE:SEED...`` (each study's module and
    its own seed, as the main process computed them)."""
    import argparse
    import pickle

    ap = argparse.ArgumentParser(prog="python -m comparison.commands.reproduce")
    ap.add_argument("--beside", type=Path, required=True)
    ap.add_argument("--scale", required=True)
    ap.add_argument("studies", nargs="+", metavar="NAME=MODULE:SEED")
    a = ap.parse_args(argv)
    try:
        os.nice(BESIDE_NICE)
    except OSError:
        pass
    result = []
    for job in a.studies:
        name, rest = job.split("=", 1)
        module_name, seed = rest.rsplit(":", 1)
        result.append((name, *run_study(module_name, a.beside, scale=a.scale, seed=int(seed), progress=silent())))
    tmp = a.beside / (_BESIDE_FILE + ".tmp")
    with open(tmp, "wb") as fh:
        pickle.dump(result, fh)
    os.replace(tmp, a.beside / _BESIDE_FILE)
    return 0


def reproduce(out_dir: str | Path, *, scale: str = "quick", seed: int = 2006,
              only: Sequence[str] | None = None, progress: Progress | None = None) -> dict:
    """Run the studies and write figures, tables, ``report.md`` and ``summary.json``.

    Returns the summary dictionary (also written to ``summary.json``).
    """
    if scale not in ("quick", "full"):
        raise ValueError(f"scale: {scale!r}; allowed: 'quick' or 'full'")
    names = list(STUDIES) if not only else [n for n in STUDIES if n in only]
    unknown = set(only or ()) - set(STUDIES)
    if unknown:
        raise ValueError(f"only: unknown studies {sorted(unknown)}; allowed: {', '.join(STUDIES)}")
    from comparison.pipeline.store import package_version, write_json

    progress = progress or silent()
    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.staging-", dir=out.parent))
    whole = CostMeter()
    total = whole.__enter__()
    sections: list[ReportSection] = []
    timings: dict[str, float] = {}
    costs: dict[str, dict[str, float]] = {}
    raw: dict[str, dict] = {}
    from comparison.commands import precompile

    # the later studies' kernels compile in a side process while the first study runs (a fresh
    # install's numba compilation off the critical path; results do not depend on it)
    order = execution_order(names)
    side = precompile.start(order)
    beside = beside_studies(names)
    main = [n for n in order if n not in beside]
    lane = None
    try:
        shares = _progress_shares(main, scale, _measured_costs(out, scale))
        done: dict[str, ReportSection] = {}
        for i, name in enumerate(main):
            if i == 1 and beside:  # after the first study: its kernels compile on both cores
                lane = _start_beside(beside, staging, scale=scale, seed=seed)
            sub = progress.sub(*shares[i])
            sub(0.0, f"study {name}")
            section, costs[name] = run_study(STUDIES[name], staging, scale=scale, seed=study_seed(seed, name),
                                             progress=sub)
            _check_raw(section, raw, sub)
            sub(1.0, f"study {name} done in {format_duration(costs[name]['wall_s'])} "
                     f"({costs[name]['cpu_s']:.0f} CPU-s)")
            done[name] = section
        if beside:
            lane = lane or _start_beside(beside, staging, scale=scale, seed=seed)
            for name, section, cost in _finish_beside(lane, staging, progress):
                costs[name] = cost
                _check_raw(section, raw, progress)
                progress.note(f"study {name} (beside) done in {format_duration(cost['wall_s'])} "
                              f"({cost['cpu_s']:.0f} CPU-s)")
                done[name] = section
        sections = [done[n] for n in names]  # the report's order
        costs = {n: costs[n] for n in names}
        timings = {n: costs[n]["wall_s"] for n in names}
        out.mkdir(parents=True, exist_ok=True)
        # The old record goes first: a move interrupted halfway leaves no summary.json/report.md
        # that would describe a mix of old and new files.
        for name in ("summary.json", "report.md", "claims.json"):
            (out / name).unlink(missing_ok=True)
        _move_tree(staging, out)
    finally:
        precompile.stop(lane)  # the same ending for both side processes
        precompile.stop(side)
        shutil.rmtree(staging, ignore_errors=True)

    whole.__exit__(None, None, None)
    summary = {
        "egress_version": package_version(),
        "command": f"egress reproduce --scale {scale} --seed {seed}" + "".join(f" --only {n}" for n in only or ()),
        "scale": scale,
        "seed": seed,
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "machine": {"python": platform.python_version(), "platform": platform.platform(),
                    "cpus": os.cpu_count()},
        "wall_time_s": total.wall_s,
        "study_wall_time_s": timings,
        # studies run in a second process beside the others (their wall time overlaps the others')
        "beside_studies": beside,
        # per study: wall_s, cpu_s (this process + reaped workers), compile_s, compile_cpu_s,
        # kernels_compiled (numba compilations in this process; 0 with a warm cache)
        "study_cost": costs,
        "cpu_time_s": total.cpu_s,
        "raw_missing_values": raw,  # section key -> lines with a raw nan/None, the first of them
        "studies": {s.key: s.summary for s in sections},
        "files": sorted({f for s in sections for f in s.files}),
    }
    claims = _section_claims(sections, scale, seed)
    if not only:
        claims += cost_claims(summary)
    write_json(out / "claims.json", claims_to_json(claims))
    _write_report(out, sections, summary, claims)
    write_json(out / "summary.json", summary)
    return summary


def _section_claims(sections: list[ReportSection], scale: str, seed: int = 2006) -> list[Claim]:
    """Every section's claims, checked: ids under the section's key, the scale that made them.

    A section's own claims come first; :func:`comparison.reports.headlines.headline_claims` adds the
    headline numbers read off its summary under ids it has not used.
    """
    from comparison.reports.headlines import headline_claims

    out = []
    for s in sections:
        own = list(s.claims)
        extra = headline_claims(s.key, s.summary, scale=scale, seed=seed, taken={c.id for c in own})
        for c in own + extra:
            if not isinstance(c, Claim):
                raise TypeError(f"section {s.key}: claims must be Claim objects, got {type(c).__name__}")
            if c.id.split(".")[0] != s.key:
                raise ValueError(f"section {s.key}: claim id {c.id!r} must start with '{s.key}.'")
            if c.scale != scale:
                raise ValueError(f"section {s.key}: claim {c.id} says scale {c.scale!r}, run at {scale!r}")
            out.append(c)
    return out


def cost_claims(summary: dict) -> list[Claim]:
    """The whole run's cost as claims (section ``reproduce``): wall and CPU seconds, the seconds the
    kernels compiled, against the budget (:data:`WALL_BUDGET_S`, :data:`CPU_BUDGET_S`). Made only by
    a run of every section (``--only`` runs are not the main job)."""
    scale = summary["scale"]
    cmd = "egress reproduce" + ("" if scale == "quick" else f" --scale {scale}")
    costs = summary.get("study_cost", {})
    cpus = (summary.get("machine") or {}).get("cpus")
    compile_cpu = float(sum(float(c.get("compile_cpu_s") or 0.0) for c in costs.values()))
    n_kernels = int(sum(int(c.get("kernels_compiled") or 0) for c in costs.values()))
    wall_budget = WALL_BUDGET_S.get(scale)
    cpu_budget = CPU_BUDGET_S.get(scale)
    # the studies beside the others overlap them: the slowest of the ones run in turn
    beside = set(summary.get("beside_studies", ()))
    slowest = sorted(((k, v) for k, v in costs.items() if k not in beside),
                     key=lambda kv: -float(kv[1].get("wall_s") or 0.0))[:3]
    slow_txt = ", ".join(f"{k} {float(v.get('wall_s') or 0.0):.0f} s" for k, v in slowest)
    if beside:
        slow_txt += f"; {', '.join(sorted(beside))} beside them"

    def verdict(x, b):
        return None if b is None else (f"within the {b:g} s budget" if x <= b else f"over the {b:g} s budget")

    wall, cpu = float(summary["wall_time_s"]), float(summary["cpu_time_s"])
    return [
        Claim(id="reproduce.wall_s", text=f"the whole {scale} run took {{value}} wall on {cpus} CPUs "
                                          f"(slowest sections: {slow_txt}; per section: the cost budget in report.md)",
              value=wall, unit="s", digits=3, method="time.perf_counter around the run", verdict=verdict(wall, wall_budget),
              command=cmd, scale=scale),
        Claim(id="reproduce.cpu_s", text=f"its CPU time (this process and its worker pools) {{value}}, of which the "
                                         f"kernels compiling in the studies' own processes {compile_cpu:.0f} s ({n_kernels} "
                                         "compilations; 0 with a warm numba cache)",
              value=cpu, unit="s", digits=3, method="resource.getrusage (self + children)",
              verdict=verdict(cpu, cpu_budget), command=cmd, scale=scale),
    ]


def _write_report(out: Path, sections: list[ReportSection], summary: dict, claims: list[Claim] = ()) -> None:
    from comparison.pipeline.store import atomic_path

    lines = [
        "# egress report",
        "",
        "Reproduction of Helbing, Johansson, Mathiesen, Jensen & Hansen, *Analytical approach to "
        "continuous and intermittent bottleneck flows*, PRL 97, 168001 (2006), with measured "
        "accuracy-versus-cost studies.",
        "",
        f"- command: `{summary['command']}`",
        f"- egress {summary['egress_version']}, Python {summary['machine']['python']}, "
        f"{summary['machine']['cpus']} CPUs, {summary['created_utc']}",
        f"- cost: {format_duration(summary['wall_time_s'])} wall, {summary['cpu_time_s']:.0f} CPU-s "
        "(per study: the cost budget at the end)",
        "- numbers behind every figure are in the CSV files next to it; `summary.json` holds the "
        "headline numbers; `claims.json` the headline claims below, each with its interval and the "
        "command that re-derives it.",
        "",
    ]
    if claims:
        lines += ["## Headline claims", "", render_markdown(claims, sections=[s.key for s in sections],
                                                            titles={s.key: s.title for s in sections}), ""]
    for s in sections:
        lines += [f"## {s.title}", "", s.markdown.strip(), ""]
    lines += ["## Cost budget", "",
              "Measured by this run: wall seconds, CPU seconds (this process and its worker processes) and "
              "the CPU seconds numba spent compiling kernels in this process (0 once they are cached, i.e. "
              f"from the second run after an install). Budget: {summary['scale']} scale on an idle 2-core "
              "machine with the kernels compiling.", "", *budget_lines(summary), ""]
    with atomic_path(out / "report.md") as tmp:
        tmp.write_text("\n".join(lines) + "\n")


def add_subparser(sub) -> None:
    from comparison.commands.options import seed_arg

    rp = sub.add_parser("reproduce", help=HELP["reproduce"])
    rp.add_argument("--out", default="egress-out", help="output directory (default: egress-out)")
    rp.add_argument("--scale", choices=("quick", "full"), default="quick",
                    help="quick (default, a few minutes) or full (publication statistics, long)")
    rp.add_argument("--seed", type=seed_arg, default=2006, help="root seed (default 2006)")
    rp.add_argument("--only", action="append", default=None, metavar="STUDY",
                    help="run only this study (repeatable); one of: " + ", ".join(STUDIES))
    rp.add_argument("--quiet", action="store_true", help="no progress output")


def run_command(args) -> int:
    import json

    from comparison.commands.options import check_out_dir, progress_for
    from comparison.pipeline.scene import SceneError

    only = args.only
    if only:
        for s in only:
            if s not in STUDIES:
                raise SceneError(f"--only {s!r}: unknown study; allowed: one of {', '.join(STUDIES)}")
    out = check_out_dir(args.out, command="reproduce")
    with progress_for(args, "reproduce") as progress:
        summary = reproduce(out, scale=args.scale, seed=args.seed, only=only, progress=progress)
    if not args.quiet:
        import sys

        print("cost budget (also at the end of report.md):", *budget_lines(summary), sep="\n", file=sys.stderr)
        for key, r in summary["raw_missing_values"].items():
            print(f"egress: warning: report section {key} shows a raw nan/None on {r['lines']} line(s)", file=sys.stderr)
    print(json.dumps({"out": str(out), "report": str(out / "report.md"),
                      "wall_time_s": summary["wall_time_s"]}, indent=2))
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(_beside_main(sys.argv[1:]))
