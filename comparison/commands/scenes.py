"""``egress scenes``, ``egress describe [MODEL]``, ``egress validate SCENE``: the built-in scenes,
every scene key with its default and range, and one scene checked and resolved (nothing run)."""
from __future__ import annotations

import json

from comparison import models
from comparison.runs.runner import builtin_scenes, check_output_size, load_scene
from comparison.pipeline.scene import SceneError, describe, describe_top_level, load_toml

__all__ = ["add_subparser", "run_validate", "run_describe", "run_scenes"]


#: one-line help of each command this module registers (``egress --help`` lists it without importing more)
HELP = {
    "validate": "validate a scene and print the resolved configuration",
    "describe": "print the scene keys of a model (or all models)",
    "scenes": "list the built-in scenes with their model and description",
}


def add_subparser(sub) -> None:
    """Register ``validate``, ``describe`` and ``scenes`` (in the order of ``egress --help``)."""
    v = sub.add_parser("validate", help=HELP["validate"])
    v.add_argument("scene", help="scene TOML file or built-in scene name")
    v.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a scene value (TOML syntax); repeatable")

    d = sub.add_parser("describe", help=HELP["describe"])
    d.add_argument("model", nargs="?", default=None,
                   help="a model name (continuum, shell, hopper, social_force) or a built-in scene name "
                        "(its model); default: every model")

    sub.add_parser("scenes", help=HELP["scenes"])


def run_validate(args) -> int:
    config = load_scene(args.scene, args.overrides)
    check_output_size(config)
    # keys of effects that are off mean nothing in this run: show them apart, not as if they acted
    inactive = models.schemas()[config["model"]].inactive_keys(config["effects"])
    shown = {k: (dict(v) if isinstance(v, dict) else v) for k, v in config.items()}
    for name in inactive:
        sec, key = name.split(".", 1)
        shown.get(sec, {}).pop(key, None)
    if inactive:
        shown["inactive_keys"] = {name: f"effect {models.schemas()[config['model']].effect_keys[name]!r} is off"
                                  for name in inactive}
    print(json.dumps(shown, indent=2))
    return 0


def run_describe(args) -> int:
    schemas = models.schemas()
    model = args.model
    if model is not None and model not in schemas:
        scenes = builtin_scenes()
        if model not in scenes:
            raise SceneError(f"model {model!r}: unknown; allowed: a model ({', '.join(schemas)}) or a built-in "
                             f"scene ({', '.join(sorted(scenes))})")
        model = str(load_toml(scenes[model]).get("model"))
    print(describe_top_level())
    for name, schema in schemas.items():
        if model in (None, name):
            print(describe(schema))
    return 0


def run_scenes(args) -> int:
    for name, path in sorted(builtin_scenes().items()):
        raw = load_toml(path)
        desc = " ".join(str(raw.get("description", "")).split())
        print(f"{name:14s} {str(raw.get('model', '?')):13s} {desc}")
    return 0
