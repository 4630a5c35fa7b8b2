"""The command line starts without the heavy libraries: ``egress --help``, ``scenes``, ``describe``
(every model's schema) and ``validate`` of a continuum scene import none of numba, scipy, pymunk, pandas (each costs tenths
of a second to seconds; a user waits for them on every command)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("numba", "scipy", "pymunk", "pandas", "matplotlib", "pyarrow", "shapely")

_PROBE = """
import json, sys
from comparison.commands import main
try:
    rc = main.main({argv!r})
except SystemExit as exc:  # argparse's --help
    rc = exc.code
print(json.dumps({{"rc": rc, "heavy": sorted({{m.split('.')[0] for m in sys.modules}} & set({heavy!r}))}}))
"""


def _probe(argv: list[str]) -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    res = subprocess.run([sys.executable, "-c", _PROBE.format(argv=argv, heavy=HEAVY)], env=env,
                         capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("argv", [["--help"], [], ["scenes"], ["validate", "fig1a"], ["validate", "fig1b"],
                                  ["run", "--help"], ["reproduce", "--help"], ["sweep", "--help"],
                                  ["describe"], ["describe", "hopper"], ["describe", "social_force"]])
def test_start_up_imports_no_heavy_library(argv):
    got = _probe(argv)
    assert got["rc"] in (0, 2), got
    assert got["heavy"] == [], f"egress {' '.join(argv)} imported {got['heavy']}"


def test_the_lazy_help_lists_every_command_of_the_full_parser():
    from comparison.commands import main

    def choices(p):
        return {n: a.help for a in p._subparsers._group_actions for n, a in
                zip(a.choices, a._choices_actions)}

    assert choices(main._parser("")) == choices(main._parser())
    # a command's own parser is the full one
    full = main._parser()
    assert main._parser("calibrate").parse_args(["calibrate", "--out", "x", "--data", "ao_300"]) == \
        full.parse_args(["calibrate", "--out", "x", "--data", "ao_300"])


def test_continuum_names_load_on_first_use():
    import continuum

    assert set(continuum.__all__) == set(continuum._WHERE)
    for name in continuum.__all__:
        assert getattr(continuum, name) is getattr(__import__(f"continuum.{continuum._WHERE[name]}",
                                                              fromlist=[name]), name)
    with pytest.raises(AttributeError):
        continuum.no_such_name  # noqa: B018
