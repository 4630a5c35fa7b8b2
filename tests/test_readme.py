"""README.md and docs/*.md render as written: every code fence closes, every heading is a heading,
every relative link and image points at a file that exists (and an anchor at a heading), and every
``egress`` command shown in README's code blocks is accepted by the command line's parser."""
from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

markdown_it = pytest.importorskip("markdown_it", reason="markdown-it-py (test extra) parses the README as CommonMark")

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
_CLOSING_FENCE = re.compile(r"^ {0,3}(`{3,}|~{3,})\s*$")


def _tokens(path: Path):
    md = markdown_it.MarkdownIt("commonmark").enable("table")
    return md.parse(path.read_text(encoding="utf-8"))


def _walk(tokens):
    for t in tokens:
        yield t
        if t.children:
            yield from _walk(t.children)


def _slug(text: str) -> str:
    # GitHub's heading anchors: lower case, punctuation dropped, spaces to '-'
    text = re.sub(r"[^\w\- ]", "", text.strip().lower())
    return text.replace(" ", "-")


def _ids(path):
    return path.relative_to(ROOT).as_posix()


@pytest.mark.parametrize("path", DOCS, ids=_ids)
def test_every_code_fence_is_closed(path):
    lines = path.read_text(encoding="utf-8").splitlines()
    for t in _tokens(path):
        if t.type == "fence":
            start, end = t.map
            last = lines[end - 1] if end - 1 < len(lines) else ""
            assert end - 1 > start and _CLOSING_FENCE.match(last) and last.strip()[0] == t.markup[0], \
                f"{_ids(path)}:{start + 1}: the fence opened here never closes (the rest of the file renders as code)"


@pytest.mark.parametrize("path", DOCS, ids=_ids)
def test_every_heading_line_renders_as_a_heading(path):
    rendered = [t.map[0] for t in _tokens(path) if t.type == "heading_open"]
    lines = path.read_text(encoding="utf-8").splitlines()
    fenced = set()
    for t in _tokens(path):
        if t.type in ("fence", "code_block"):
            fenced.update(range(*t.map))
    written = [i for i, ln in enumerate(lines) if re.match(r"^#{1,6} ", ln) and i not in fenced]
    assert written == rendered
    if path.name == "README.md":
        # the sections a new user looks for are headings, not code
        titles = {lines[i].lstrip("#").strip() for i in rendered}
        assert {"Using it", "Data"} <= titles


@pytest.mark.parametrize("path", DOCS, ids=_ids)
def test_every_relative_link_and_image_exists(path):
    tokens = _tokens(path)
    anchors = {_slug(tokens[i + 1].content) for i, t in enumerate(tokens) if t.type == "heading_open"}
    problems = []
    for t in _walk(tokens):
        target = t.attrGet("href") if t.type == "link_open" else t.attrGet("src") if t.type == "image" else None
        if not target or re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I):
            continue  # absolute URL (https:, mailto:, doi:)
        file_part, _, anchor = target.partition("#")
        dest = (path.parent / file_part).resolve() if file_part else path
        if not dest.exists():
            problems.append(f"{target}: no such file")
        elif anchor and dest == path and anchor not in anchors:
            problems.append(f"{target}: no heading with this anchor")
    assert not problems, f"{_ids(path)}: " + "; ".join(problems)


def _readme_commands():
    for t in _tokens(ROOT / "README.md"):
        if t.type != "fence":
            continue
        for k, line in enumerate(t.content.splitlines()):
            words = shlex.split(line, comments=True)
            if words[:1] == ["egress"]:
                yield pytest.param(words[1:], id=f"line{t.map[0] + 2 + k}")


@pytest.mark.parametrize("argv", list(_readme_commands()))
def test_every_command_in_the_readme_parses(argv):
    from comparison.commands import main as cli

    try:
        cli._parser().parse_args(argv)
    except SystemExit as exc:  # argparse's way of refusing (status 2); --help would be 0
        pytest.fail(f"egress {shlex.join(argv)}: refused by the parser (exit {exc.code})")


def test_readmes_observed_orders_are_the_ones_the_continuum_study_computes():
    # the orders in README's generated block (claims continuum.order_*), recomputed (errors are deterministic)
    from comparison.pipeline.claims import read_claims
    from comparison.studies import continuum as S

    orders = S.observed_orders(S.accuracy_table("quick")).set_index(["scheme", "case"])["order"]
    claims = {c.id: c for c in read_claims(ROOT / "docs" / "claims.json")}
    text = " ".join((ROOT / "README.md").read_text(encoding="utf-8").split())
    for scheme in sorted(set(orders.index.get_level_values(0))):
        c = claims.get(f"continuum.order_{scheme.replace('-', '_')}")
        assert c is not None, f"docs/claims.json has no observed order of {scheme}"
        o = orders[scheme]
        assert abs(c.value - o.min()) < 5e-4, f"{scheme}: claim {c.value} against the study's {o.min():.3f}"
        for case, v in o.items():
            v = round(float(v), 3)  # as the study's summary keeps it
            assert f"{case} {v:.2f}" in c.text, f"{scheme}/{case}: {v:.2f} missing from the claim"
        assert f"the {scheme} scheme" in text


def test_readmes_images_were_made_by_the_script_that_says_how():
    from PIL import Image

    for name in ("fig1.png", "fig2.png"):
        with Image.open(ROOT / "docs" / "img" / name) as im:
            assert im.text.get("Source", "").startswith("docs/make_images.py:"), f"{name}: not from docs/make_images.py"
    assert (ROOT / "docs" / "make_images.py").is_file()
