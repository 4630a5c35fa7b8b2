"""Running one scene: resolve a scene name, load and validate it, run its model, store the result.

This sits below the CLI and is used by it, by sweeps (:mod:`comparison.runs.sweep`) and by
studies; it never imports the CLI.
"""
from __future__ import annotations

import math
import time
from importlib import resources
from pathlib import Path
from typing import Sequence

from comparison import models
from comparison.pipeline.progress import Progress
from comparison.pipeline.scene import MAX_OUTPUT_GB, SceneError, apply_overrides, load_toml, validate

__all__ = ["DEFAULT_SEED", "builtin_scenes", "resolve_scene", "load_scene", "resolve_seed", "run_scene",
           "estimate_output_bytes", "check_output_size"]

# The seed of a run whose scene and command name none: fixed, so a repeated command repeats its numbers.
DEFAULT_SEED = 0


def builtin_scenes() -> dict[str, Path]:
    """Built-in scene name -> path (the TOML files shipped in the ``scenes`` package)."""
    root = resources.files("scenes")
    return {p.name[:-5]: Path(str(p)) for p in root.iterdir() if p.name.endswith(".toml")}


def resolve_scene(scene: str) -> Path:
    """A scene argument as a path: an existing file, else a built-in scene name."""
    p = Path(scene)
    if p.exists() or p.suffix == ".toml":
        return p
    builtin = builtin_scenes()
    if scene in builtin:
        return builtin[scene]
    raise SceneError(f"scene {scene!r}: no such file and no built-in scene of that name; "
                     f"built-in: {', '.join(sorted(builtin))}")


def load_scene(scene: str, overrides: Sequence[str] = ()) -> dict:
    """Read, override and validate a scene; returns the resolved configuration."""
    raw = load_toml(resolve_scene(scene))
    raw = apply_overrides(raw, overrides)
    return validate(raw, models.schemas())


def resolve_seed(cli_seed: int | None, config: dict) -> int:
    """The run's root seed: the command's, else the scene's, else :data:`DEFAULT_SEED`."""
    if cli_seed is not None:
        return cli_seed
    if config.get("seed") is not None:
        return int(config["seed"])
    # No seed anywhere: a fixed default, so repeating a command repeats its numbers (and run key).
    return DEFAULT_SEED


def estimate_output_bytes(config: dict) -> int | None:
    """The adapter's estimate of the bytes its tables take (None: the adapter gives none).

    Protocol: an adapter module may define ``estimate_output_bytes(config) -> int``, taking the
    validated configuration, doing no simulation (milliseconds), and returning an upper estimate
    of the uncompressed size of all tables ``run`` would return (rows x columns x 8 bytes).
    """
    fn = getattr(models.adapter(config["model"]), "estimate_output_bytes", None)
    return None if fn is None else int(fn(config))


def check_output_size(config: dict) -> int | None:
    """Refuse a run whose tables are estimated above ``max_output_gb``, before any work."""
    est = estimate_output_bytes(config)
    limit_gb = float(config.get("max_output_gb") or MAX_OUTPUT_GB)
    if est is not None and est > limit_gb * 1e9:
        name = config.get("name") or config["model"]
        raise SceneError(f"max_output_gb: the tables of this run ({name}) are estimated at {est / 1e9:.3g} GB, "
                         f"above the limit of {limit_gb:g} GB; make the run smaller or raise the limit "
                         f"(--set max_output_gb={max(2 * limit_gb, math.ceil(est / 1e9) + 1):g})")
    return est


def check_resolved(config: dict, summary: dict) -> None:
    """Refuse to store a run that the model did not resolve physically.

    Protocol: an adapter may define ``unresolved(config, summary) -> list[str]``, the problems its
    diagnostics show (each naming the diagnostic, its value, the limit and the setting to change).
    Any problem raises :class:`~comparison.pipeline.scene.UnresolvedRunError`; nothing is written.
    """
    from comparison.pipeline.scene import UnresolvedRunError

    fn = getattr(models.adapter(config["model"]), "unresolved", None)
    problems = [] if fn is None else list(fn(config, summary))
    if problems:
        name = config.get("name") or config["model"]
        raise UnresolvedRunError(f"{name}: the run is not physically resolved, nothing was written: "
                                 + "; ".join(problems))


def run_scene(config: dict, out_dir: str | Path, *, seed: int, progress: Progress | None = None) -> dict:
    """Run a validated configuration and write its results; returns the run record.

    The output-size limit is checked before the model starts; the record (``run.json``) is
    written only after the model has returned, so an interrupted run leaves none.
    """
    from comparison.pipeline.store import write_run

    adapter = models.adapter(config["model"])
    check_output_size(config)
    progress = progress or Progress(config.get("name") or config["model"])
    t0 = time.perf_counter()
    result = adapter.run(config, seed=seed, progress=progress)
    wall = time.perf_counter() - t0
    check_resolved(config, result.summary)
    progress(1.0, "done")
    return write_run(out_dir, config=config, seed=seed, summary=result.summary,
                     tables=result.tables, wall_time_s=wall)


