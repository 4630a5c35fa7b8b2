"""Registry of the models a scene can name.

Each model has an adapter module ``comparison.scene_<model>`` that defines

- ``SCHEMA``: a :class:`comparison.scene.Schema` (sections, keys, ranges, effects), and
- ``run(config: dict, *, seed: int, progress: Progress) -> RunResult``: runs a validated
  configuration (as returned by :func:`comparison.scene.validate`).

Later models (the discrete hopper, the social-force crowd) add one adapter and one line here.
"""
from __future__ import annotations

import importlib
from types import ModuleType

from comparison.scene import Schema

__all__ = ["MODELS", "schemas", "adapter"]

# model name -> adapter module
MODELS: dict[str, str] = {
    "continuum": "comparison.scene_continuum",
    "shell": "comparison.scene_shell",
}


def adapter(model: str) -> ModuleType:
    """The adapter module of ``model``."""
    return importlib.import_module(MODELS[model])


def schemas() -> dict[str, Schema]:
    """Schemas of every registered model whose adapter imports."""
    out = {}
    for name in MODELS:
        try:
            out[name] = adapter(name).SCHEMA
        except ModuleNotFoundError:
            # An adapter not yet written must not break the other models.
            continue
    return out
