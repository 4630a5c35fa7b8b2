"""Scenes: declarative, validated run configurations.

A scene is a TOML file (see ``docs/scenes.md``)::

    model = "continuum"            # which model runs it
    name = "fig1a"
    description = "..."
    seed = 1                       # optional; --seed overrides
    effects = ["geometric_source", "inflow"]   # what is simulated; the rest is not computed

    [section]
    key = value

Each model declares a :class:`Schema`: its sections, their keys (:class:`Field`: type, default,
allowed range) and the effects it knows. :func:`validate` checks a raw mapping against it
*before any work starts* and returns the resolved configuration with every default filled in;
any problem raises :class:`SceneError` whose message names the key and the allowed range.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from continuum.validate import allowed_range, check_number

__all__ = [
    "REQUIRED",
    "Field",
    "Schema",
    "SceneError",
    "load_toml",
    "apply_overrides",
    "validate",
]

# a label and its prose are copied into every record and progress line: bound them (a 50 MB name
# once produced 516 MB of output that the size guard did not see)
NAME_MAX = 200
DESCRIPTION_MAX = 10_000
TOP_LEVEL_KEYS = ("model", "name", "description", "seed", "effects", "max_output_gb")
SEED_MAX = 2**63 - 1
# Default limit on a run's tables (decimal GB) before the run is refused up front.
MAX_OUTPUT_GB = 4.0


def _short(value: Any, limit: int = 60) -> str:
    """repr of a user value, cut so an error message stays one short line."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _name(key: Any, limit: int = 60) -> str:
    """A key as written in the scene, cut to a short line."""
    text = str(key)
    if not text.isprintable() or not text:
        text = repr(text)  # a quoted TOML key with control characters (or empty): show it escaped
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _kind(value: Any) -> str:
    """TOML name of a value's type, for messages ("a table", "an array", ...)."""
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, (list, tuple)):
        return "an array"
    if isinstance(value, bool):
        return "a boolean"
    return {int: "an integer", float: "a float", str: "a string"}.get(type(value), f"a {type(value).__name__}")


class SceneError(ValueError):
    """A scene is malformed: unknown key, wrong type or value out of range."""


class UnresolvedRunError(RuntimeError):
    """A run finished but its diagnostics show it was not physically resolved (disks outside the
    walls, deep penetrations, steps through walls): its numbers must not be stored as a result."""


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED = _Required()


@dataclass(frozen=True)
class Field:
    """One scene key.

    Parameters
    ----------
    kind : ``int``, ``float``, ``str``, ``bool`` or ``list`` (a list of numbers).
    default : value used when the key is absent; ``REQUIRED`` makes it mandatory; ``None``
        means "absent" (the model decides).
    lo, hi : inclusive bounds for numbers (list elements too); ``lo_open``/``hi_open`` make them
        exclusive.
    choices : allowed values for strings.
    doc : one line for ``docs/scenes.md`` and ``egress describe``.
    """

    kind: type
    default: Any = REQUIRED
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] | None = None
    doc: str = ""
    max_len: int | None = None

    def allowed(self) -> str:
        """Human-readable allowed range."""
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind is str and self.max_len is not None:
            return f"a string of at most {self.max_len} characters"
        if self.kind in (int, float, list):
            text = allowed_range(self.lo, self.hi, lo_open=self.lo_open, hi_open=self.hi_open,
                                 integer=self.kind is int)
            return "a list of numbers" + text[len("a number"):] if self.kind is list else text
        return {str: "a string", bool: "true or false"}[self.kind]

    def check(self, where: str, value: Any) -> Any:
        """Return ``value`` coerced to the field type, or raise :class:`SceneError`."""
        if value is None and self.default is None:
            return None
        if self.kind is list:
            if not isinstance(value, (list, tuple)):
                raise SceneError(f"{where}: expected {self.allowed()}, got {_short(value)}")
            return [self._number(f"{where}[{i}]", v, float) for i, v in enumerate(value)]
        if self.kind is bool:
            if not isinstance(value, bool):
                raise SceneError(f"{where}: expected true or false, got {_short(value)}")
            return value
        if self.kind is str:
            if not isinstance(value, str):
                raise SceneError(f"{where}: expected {self.allowed()}, got {_short(value)}")
            if self.choices is not None and value not in self.choices:
                raise SceneError(f"{where}: expected {self.allowed()}, got {_short(value)}")
            if self.max_len is not None and len(value) > self.max_len:
                raise SceneError(f"{where}: {len(value)} characters; allowed: {self.allowed()}")
            return value
        return self._number(where, value, self.kind)

    def _number(self, where: str, value: Any, kind: type) -> float | int:
        if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 2**1023:
            # float(value) would overflow inside the range check; no scene number is this large
            raise SceneError(f"{where}: {_short(value)} is out of range; allowed: {self.allowed()}")
        if isinstance(value, (dict, list, tuple, str)):
            raise SceneError(f"{where}: expected {self.allowed()}, got {_kind(value)} ({_short(value)})")
        return check_number(where, value, lo=self.lo, hi=self.hi, lo_open=self.lo_open,
                            hi_open=self.hi_open, integer=kind is int, allowed=self.allowed(),
                            error=SceneError)


@dataclass(frozen=True)
class Schema:
    """What a model accepts.

    ``sections`` maps section name -> key -> :class:`Field`. ``effects`` maps effect name -> one
    line of documentation; ``default_effects`` are used when a scene names none. ``effect_keys``
    maps ``"section.key"`` to the effect it belongs to: one rule for every model, a scene that
    writes such a key with its effect off is refused (the key would silently do nothing). ``check`` is an
    optional cross-field check ``check(cfg, given)`` on the resolved configuration and the set of
    ``"section.key"`` names the scene wrote itself (defaults are not in it), returning a list of messages
    (each naming its keys).
    """

    model: str
    sections: Mapping[str, Mapping[str, Field]]
    effects: Mapping[str, str]
    default_effects: Sequence[str] = ()
    check: Callable[[dict, frozenset[str]], list[str]] | None = None
    doc: str = ""
    effect_keys: Mapping[str, str] | None = None

    def inactive_keys(self, effects: Sequence[str]) -> list[str]:
        """``"section.key"`` names that mean nothing with these effects (their effect is off)."""
        return sorted(k for k, e in (self.effect_keys or {}).items() if e not in effects)


def load_toml(path: str | Path) -> dict:
    """Read a scene file. Raises :class:`SceneError` (not a traceback) on any I/O or syntax error."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise SceneError(f"{p}: no such scene file") from None
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{p}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise SceneError(f"{p}: not a UTF-8 text file ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise SceneError(f"{p}: cannot read: {exc}") from None
    except (RecursionError, MemoryError):
        # tomllib parses nested arrays and inline tables recursively (~500 levels exhaust the stack)
        raise SceneError(f"{p}: {NESTING_ERROR}") from None


# No scene value nests deeper than a section holding a list of numbers.
NESTING_ERROR = "arrays or inline tables nested too deeply; allowed: a [section] of keys whose values are numbers, " \
                "strings, booleans or a flat array of numbers"


def _parse_value(text: str, option: str = "--set") -> Any:
    """Parse one ``--set`` value as a TOML value; bare words are strings."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
    except (RecursionError, MemoryError):
        raise SceneError(f"{option} value {_short(text)}: {NESTING_ERROR}") from None


def apply_overrides(raw: dict, overrides: Sequence[str], *, option: str = "--set") -> dict:
    """Apply ``--set section.key=value`` (or ``key=value`` for top-level keys) to a raw scene.

    Values are parsed as TOML (``3``, ``0.5``, ``true``, ``"free"``, ``[1, 2]``); a bare word
    is taken as a string. Unknown keys are caught later by :func:`validate`. ``option``: the
    option the items came from, named in the errors (``--vary`` for a sweep's grid values).
    """
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in raw.items()}
    for item in overrides:
        if "=" not in item:
            raise SceneError(f"{option} {item!r}: expected section.key=value")
        path, text = item.split("=", 1)
        parts = path.strip().split(".")
        if len(parts) == 1:
            out[parts[0]] = _parse_value(text.strip(), option)
        elif len(parts) == 2:
            sec = out.setdefault(parts[0], {})
            if not isinstance(sec, dict):
                raise SceneError(f"{option} {item!r}: {parts[0]!r} is not a section")
            sec[parts[1]] = _parse_value(text.strip(), option)
        else:
            raise SceneError(f"{option} {item!r}: expected section.key=value")
    return out


def _top_level_fields() -> dict[str, Field]:
    return {
        "name": Field(str, "", doc="a label (not part of the run key)", max_len=NAME_MAX),
        "description": Field(str, "", doc="prose (not part of the run key)", max_len=DESCRIPTION_MAX),
        "seed": Field(int, None, lo=0, hi=SEED_MAX, doc="root seed; `--seed` overrides; unset: 0"),
        "max_output_gb": Field(float, MAX_OUTPUT_GB, lo=0.0, lo_open=True, hi=1e6,
                               doc="a run whose tables are estimated above this many GB (1e9 bytes) is "
                                   "refused before it starts"),
    }


def validate(raw: Mapping[str, Any], schemas: Mapping[str, Schema]) -> dict:
    """Validate a raw scene mapping and return the resolved configuration.

    The result has the top-level keys ``model``, ``name``, ``description``, ``seed`` (int or
    None), ``effects`` (sorted list), ``max_output_gb`` and one dict per schema section with every
    key present. Any wrong type anywhere raises :class:`SceneError` naming the key.
    """
    allowed_models = f"one of {', '.join(map(repr, schemas))}"
    if not isinstance(raw, Mapping):
        raise SceneError(f"scene: expected a table of keys, got {_kind(raw)}")
    if "model" not in raw:
        raise SceneError(f"model: missing; allowed: {allowed_models}")
    model = raw["model"]
    if not isinstance(model, str):
        raise SceneError(f"model: expected a string ({allowed_models}), got {_kind(model)} ({_short(model)})")
    if model not in schemas:
        raise SceneError(f"model: {_short(model)} is unknown; allowed: {allowed_models}")
    schema = schemas[model]
    cfg: dict[str, Any] = {"model": model}
    for key, f in _top_level_fields().items():
        cfg[key] = f.check(key, raw[key]) if key in raw else f.default

    effects = raw.get("effects", list(schema.default_effects))
    if not isinstance(effects, (list, tuple)) or not all(isinstance(e, str) for e in effects):
        raise SceneError(f"effects: expected a list of effect names from {sorted(schema.effects)}, "
                         f"got {_kind(effects)} ({_short(effects)})")
    for e in effects:
        if e not in schema.effects:
            raise SceneError(f"effects: {_short(e)} is unknown for model {model!r}; "
                             f"allowed: {', '.join(sorted(schema.effects))}")
    if len(set(effects)) != len(effects):
        raise SceneError(f"effects: {_short(list(effects))} names an effect twice")
    cfg["effects"] = sorted(effects)

    for key, value in raw.items():
        if key in TOP_LEVEL_KEYS:
            continue
        if key not in schema.sections:
            known = ", ".join(list(TOP_LEVEL_KEYS) + [f"[{s}]" for s in schema.sections])
            raise SceneError(f"{_name(key)}: unknown key for model {model!r}; allowed: {known}")
        if not isinstance(value, Mapping):
            raise SceneError(f"{key}: expected a [{key}] section (a table), got {_kind(value)} ({_short(value)})")

    for sec, fields in schema.sections.items():
        given = raw.get(sec, {})
        for key in given:
            if key not in fields:
                raise SceneError(f"{sec}.{_name(key)}: unknown key; allowed in [{sec}]: {', '.join(fields)}")
        out = {}
        for key, f in fields.items():
            where = f"{sec}.{key}"
            if key in given:
                out[key] = f.check(where, given[key])
            elif f.default is REQUIRED:
                raise SceneError(f"{where}: missing; expected {f.allowed()}")
            else:
                out[key] = f.default
        cfg[sec] = out

    given_keys = frozenset(f"{sec}.{key}" for sec in schema.sections for key in raw.get(sec, {}))
    off = [k for k in sorted(given_keys) if k in schema.inactive_keys(cfg["effects"])]
    if off:
        raise SceneError("; ".join(f"{k}: applies only with the effect {schema.effect_keys[k]!r}, which this "
                                   f"scene does not list (effects: {cfg['effects']})" for k in off))
    if schema.check is not None:
        problems = _run_check(schema, cfg, given_keys)
        if problems:
            raise SceneError("; ".join(problems))
    return cfg


#: the section ``egress replay`` adds to a run's stored configuration: the record it replayed (file, sha256,
#: clock, exit line, walkable area as WKT; comparison.commands.replay._record_config), not a scene key
REPLAYED_RECORD = "record"


def _check_replayed_record(where: str, value: Any) -> None:
    """A replay's record section: a table whose walkable area, read by ``egress export``, is one valid
    polygon and whose exit opening is four numbers."""
    if not isinstance(value, Mapping):
        raise SceneError(f"{where}: expected a table, got {_kind(value)} ({_short(value)})")
    wkt = value.get("walkable_area")
    if wkt is not None:
        import shapely

        try:
            geom = shapely.from_wkt(wkt) if isinstance(wkt, str) else None
        except Exception:  # noqa: BLE001 -- shapely's parse errors: one line below
            geom = None
        if geom is None or geom.geom_type != "Polygon" or not geom.is_valid or geom.area <= 0:
            raise SceneError(f"{where}.walkable_area: {_short(wkt)}; allowed: one valid polygon as WKT")
    door = value.get("exit_opening")
    if door is not None and not (isinstance(door, list) and len(door) == 4 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in door)):
        raise SceneError(f"{where}.exit_opening: {_short(door)}; allowed: four finite numbers x1, y1, x2, y2")


def check_stored(config: Any, schemas: Mapping[str, Schema], *, where: str = "config") -> None:
    """Check a configuration read back from a run's record (``run.json``): the resolved form that
    :func:`validate` returned (every key present, keys of effects that are off included), each value
    of the type and range its :class:`Field` allows, every key of every section there (plus a replay's
    :data:`REPLAYED_RECORD` section). A record edited or damaged after it was written raises
    :class:`SceneError` naming the key, rather than a TypeError or KeyError deep in whatever reads it."""
    if not isinstance(config, Mapping):
        raise SceneError(f"{where}: expected a table of keys, got {_kind(config)}")
    model = config.get("model")
    if not isinstance(model, str) or model not in schemas:
        raise SceneError(f"{where}.model: {_short(model)} is not a model; allowed: one of {', '.join(map(repr, schemas))}")
    schema = schemas[model]
    for key, f in _top_level_fields().items():
        if key in config and config[key] is not None:
            f.check(f"{where}.{key}", config[key])
    effects = config.get("effects", [])
    if not isinstance(effects, list) or not all(isinstance(e, str) and e in schema.effects for e in effects):
        raise SceneError(f"{where}.effects: {_short(effects)}; allowed: a list of {', '.join(sorted(schema.effects))}")
    for key, value in config.items():
        if key in TOP_LEVEL_KEYS:
            continue
        if key == REPLAYED_RECORD:
            _check_replayed_record(f"{where}.{key}", value)
            continue
        if key not in schema.sections:
            raise SceneError(f"{where}.{_name(key)}: unknown key for model {model!r}")
        if not isinstance(value, Mapping):
            raise SceneError(f"{where}.{key}: expected a table, got {_kind(value)} ({_short(value)})")
        fields = schema.sections[key]
        for k, v in value.items():
            if k not in fields:
                raise SceneError(f"{where}.{key}.{_name(k)}: unknown key; allowed in [{key}]: {', '.join(fields)}")
            f = fields[k]
            if v is None and f.default in (None, REQUIRED):
                continue
            f.check(f"{where}.{key}.{k}", v)
    # the resolved form has every key: a missing one would be a KeyError (or a silent default) in the reader
    for key, fields in schema.sections.items():
        value = config.get(key)
        missing = [k for k in fields if not isinstance(value, Mapping) or k not in value]
        if missing:
            what = f"[{key}] is missing" if not isinstance(value, Mapping) else \
                f"{key}.{', '.join(missing[:4])}{' ...' if len(missing) > 4 else ''} missing"
            raise SceneError(f"{where}: {what}; allowed: the complete configuration egress wrote (every key "
                             f"of [{key}]: {', '.join(fields)})")


def _run_check(schema: Schema, cfg: dict, given: frozenset[str]) -> list[str]:
    """The model's cross-field check; a crash inside it (an extreme but in-range value such as a
    denormal) becomes a :class:`SceneError` naming the key(s) whose default makes it pass."""
    try:
        return list(schema.check(cfg, given))
    except SceneError:
        raise
    except Exception as exc:  # noqa: BLE001 -- any crash must end as one line naming a key
        culprits = []
        for name in sorted(given):
            sec, key = name.split(".", 1)
            trial = {k: (dict(v) if isinstance(v, dict) else v) for k, v in cfg.items()}
            trial[sec][key] = schema.sections[sec][key].default
            try:
                schema.check(trial, given - {name})
                culprits.append(name)
            except Exception:  # noqa: BLE001
                continue
        keys = ", ".join(culprits) if culprits else ", ".join(sorted(given)) or "the defaults"
        raise SceneError(f"{keys}: the model cannot use this value ({type(exc).__name__}: "
                         f"{_short(str(exc), 80)}); choose a less extreme value") from None


def describe_top_level() -> str:
    """Markdown table of the keys every scene has (printed first by ``egress describe``)."""
    lines = ["### top-level keys (every model)", "", "| key | default | allowed | meaning |", "|---|---|---|---|",
             "| `model` | required | a registered model name | which model runs the scene |"]
    for key, f in _top_level_fields().items():
        d = "unset" if f.default is None else repr(f.default)
        lines.append(f"| `{key}` | {d} | {f.allowed()} | {f.doc} |")
    lines.append("| `effects` | the model's defaults | an array of the model's effect names | "
                 "what is simulated; the rest is not computed |")
    return "\n".join(lines) + "\n"


def describe(schema: Schema) -> str:
    """Markdown table of a schema (used by ``egress describe`` and ``docs/scenes.md``)."""
    lines = [f"### model `{schema.model}`", "", schema.doc, "", "Effects:", ""]
    for e, d in schema.effects.items():
        star = " (default)" if e in schema.default_effects else ""
        lines.append(f"- `{e}`{star}: {d}")
    for sec, fields in schema.sections.items():
        lines += ["", f"`[{sec}]`", "", "| key | default | allowed | meaning |", "|---|---|---|---|"]
        for key, f in fields.items():
            d = "required" if f.default is REQUIRED else ("unset" if f.default is None else repr(f.default))
            lines.append(f"| `{key}` | {d} | {f.allowed()} | {f.doc} |")
    return "\n".join(lines) + "\n"


@dataclass
class RunResult:
    """What a model's scene runner returns: summary numbers and named tables.

    ``summary`` holds JSON-serialisable scalars; ``tables`` maps a table name (written as
    ``<name>.parquet``) to a DataFrame with documented columns.
    """

    summary: dict[str, Any] = field(default_factory=dict)
    tables: dict[str, Any] = field(default_factory=dict)


__all__ += ["RunResult", "describe", "describe_top_level", "MAX_OUTPUT_GB", "check_stored"]
