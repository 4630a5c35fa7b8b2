"""Registry of the models a scene can name.

Each model has an adapter module ``comparison.models.<model>`` that defines

- ``SCHEMA``: a :class:`comparison.pipeline.scene.Schema` (sections, keys, ranges, effects), and
- ``run(config: dict, *, seed: int, progress: Progress) -> RunResult``: runs a validated
  configuration (as returned by :func:`comparison.pipeline.scene.validate`).

A model whose adapter cannot be imported is an error that names the missing module, never a
silently shorter list: only a model registered with an ``optional`` requirement (an extra that a
plain install does not bring) is left out when exactly that requirement is missing.
"""
from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from types import ModuleType

from comparison.pipeline.scene import Schema

__all__ = ["MODELS", "ModelSpec", "ModelUnavailable", "schemas", "adapter", "available"]


@dataclass(frozen=True)
class ModelSpec:
    """An adapter module and, for a model absent by design, the optional package it needs."""

    module: str
    optional: str | None = None


# model name -> adapter; the order is the order of ``egress describe``.
MODELS: dict[str, ModelSpec] = {
    "continuum": ModelSpec("comparison.models.continuum"),
    "shell": ModelSpec("comparison.models.shell"),
    "social_force": ModelSpec("comparison.models.social_force"),
    "hopper": ModelSpec("comparison.models.hopper"),
}


class ModelUnavailable(ImportError):
    """A registered model's adapter cannot be imported (a dependency is missing or broken)."""


def _import(name: str) -> ModuleType:
    spec = MODELS[name]
    try:
        return importlib.import_module(spec.module)
    except ImportError as exc:
        missing = getattr(exc, "name", None) or str(exc)
        hint = (f"install the optional extra that provides {spec.optional!r}" if spec.optional
                else "reinstall egress with its dependencies: python3 -m pip install -e .")
        raise ModelUnavailable(f"model {name!r}: its adapter {spec.module} cannot be imported "
                               f"({type(exc).__name__}: {exc}); missing: {missing}; {hint}") from exc


def adapter(model: str) -> ModuleType:
    """The adapter module of ``model`` (:class:`ModelUnavailable` names what is missing)."""
    if model not in MODELS:
        raise KeyError(f"model {model!r}: unknown; allowed: one of {', '.join(MODELS)}")
    return _import(model)


def available(name: str) -> bool:
    """Whether ``name`` can run here; False only for an optional model whose extra is absent."""
    try:
        _import(name)
        return True
    except ModelUnavailable as exc:
        spec = MODELS[name]
        cause = exc.__cause__
        if spec.optional and isinstance(cause, ModuleNotFoundError) and (cause.name or "").split(".")[0] == spec.optional:
            return False
        raise


class _Schemas(Mapping):
    """Schemas by model name; a model's adapter is imported when its schema is first read, so
    validating a continuum scene does not load the hopper's physics engine. The names are the
    registered models, less an ``optional`` one whose own requirement is not installed."""

    def __init__(self) -> None:
        self._names = [n for n in MODELS if MODELS[n].optional is None or available(n)]

    def __getitem__(self, name: str) -> Schema:
        if name not in self._names:
            raise KeyError(name)
        return adapter(name).SCHEMA

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)


def schemas() -> Mapping[str, Schema]:
    """Schemas of every registered model (a read-only mapping, each adapter imported on first read).

    Reading the schema of a model whose adapter cannot be imported raises :class:`ModelUnavailable`;
    only an ``optional`` model whose own optional requirement is not installed is left out.
    """
    return _Schemas()
