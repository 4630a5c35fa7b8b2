"""The examples of docs/own-data.md and docs/python.md run as written (slow: they calibrate)."""
from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from comparison.commands.main import main

DOCS = Path(__file__).resolve().parents[1] / "docs"
# the documented commands with shorter statistics, so the examples run in minutes
FAST = {"calibrate": ["--members", "3", "--bootstrap", "0", "--no-sensitivity", "--quiet"],
        "avalanches": ["--resamples", "99", "--bootstrap", "10"], "run": ["--quiet"], "export": [], "replay": ["--quiet"]}


def blocks(doc: str) -> list[tuple[str, str]]:
    return re.findall(r"```(python|sh)\n(.*?)```", (DOCS / doc).read_text(), re.S)


def test_the_docs_have_examples():
    assert sum(lang == "sh" for lang, _ in blocks("own-data.md")) >= 3
    assert sum(lang == "python" for lang, _ in blocks("python.md")) >= 6


@pytest.mark.slow
@pytest.mark.parametrize("doc", ["own-data.md", "python.md"])
def test_examples_run(doc, tmp_path, monkeypatch, capsys):
    pytest.importorskip("pedpy")
    if doc == "own-data.md":
        pytest.importorskip("jupedsim")
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    for lang, code in blocks(doc):
        if lang == "python":
            exec(compile(code, str(DOCS / doc), "exec"), ns)
            continue
        for line in code.splitlines():
            if line.startswith("egress "):
                argv = shlex.split(line)[1:]
                assert main(argv + FAST[argv[0]]) == 0, line
