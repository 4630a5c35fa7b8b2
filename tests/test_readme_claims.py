"""README's results are generated (issue 26 item 4): the block between the claims markers is exactly
what :func:`comparison.pipeline.claims.readme_block` renders from the committed docs/claims.json, every
section of ``egress reproduce`` has its quick-scale claims there, every claim carries the command
that re-derives it, and the prose around the block types no result (no percentages, no seconds)."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from comparison.commands.reproduce import STUDIES, cost_claims
from comparison.pipeline.claims import BEGIN, END, SECTION_ORDER, read_claims, readme_block

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
CLAIMS = ROOT / "docs" / "claims.json"


def _block(text: str) -> str:
    head, rest = text.split(BEGIN, 1)
    body, _ = rest.split(END, 1)
    return BEGIN + body + END


def test_readme_block_is_rendered_from_the_committed_claims():
    text = README.read_text(encoding="utf-8")
    assert text.count(BEGIN) == 1 and text.count(END) == 1
    want = readme_block(read_claims(CLAIMS), sections=SECTION_ORDER)
    assert _block(text) == want, ("README's claims block differs from docs/claims.json; re-render it with "
                                  "`python3 -m comparison.pipeline.claims update` (never edit it by hand)")


def test_every_section_has_quick_claims_with_a_command():
    claims = read_claims(CLAIMS)
    quick = {c.id.split(".")[0] for c in claims if c.scale == "quick"}
    missing = [s for s in STUDIES if s not in quick]
    assert not missing, f"sections without a quick-scale claim in docs/claims.json: {missing}"
    assert "reproduce" in quick, "the main job's cost (claims reproduce.*) is missing"
    for c in claims:
        assert c.command.startswith(("egress ", "python3 ")), f"{c.id}: command {c.command!r}"
        assert c.value is not None or c.reason or "{value}" not in c.text, c.id


def test_the_prose_around_the_block_types_no_result():
    text = README.read_text(encoding="utf-8")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    prose = re.sub(r"```.*?```", "", head + tail, flags=re.S)  # commands may carry numbers (--seed 7)
    prose = re.sub(r"`[^`]*`", "", prose)
    typed = re.findall(r"[-+−]?\d+(?:[.,]\d+)?\s*(?:%|CPU-s\b|s wall|minutes?\b|min\b)", prose)
    assert not typed, f"README types results outside the generated block: {typed}"


def _summary(wall, cpu, compile_cpu=(10.0, 0.0)):
    return {"scale": "quick", "wall_time_s": wall, "cpu_time_s": cpu, "machine": {"cpus": 2},
            "study_cost": {"continuum": {"wall_s": wall * 0.2, "compile_cpu_s": compile_cpu[0], "kernels_compiled": 3},
                           "hopper": {"wall_s": wall * 0.8, "compile_cpu_s": compile_cpu[1], "kernels_compiled": 0}}}


@pytest.mark.parametrize("wall, cpu, verdicts", [(250.0, 400.0, ("within", "within")),
                                                 (1000.0, 1400.0, ("over", "over")),
                                                 (250.0, 700.0, ("within", "over"))])
def test_the_main_jobs_cost_is_a_claim_against_its_budget(wall, cpu, verdicts):
    from comparison.commands.reproduce import CPU_BUDGET_S, WALL_BUDGET_S

    w, c = cost_claims(_summary(wall, cpu))
    assert (w.id, c.id) == ("reproduce.wall_s", "reproduce.cpu_s")
    assert w.value == wall and c.value == cpu
    assert w.verdict.startswith(verdicts[0]) and f"{WALL_BUDGET_S['quick']:g} s" in w.verdict
    assert c.verdict.startswith(verdicts[1]) and f"{CPU_BUDGET_S['quick']:g} s" in c.verdict
    assert "10 s (3 compilations" in c.text and "hopper" in w.text.split("slowest sections:")[1].split(",")[0]
