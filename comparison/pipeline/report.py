"""The report that ``egress reproduce`` writes: sections contributed by studies.

A study returns a :class:`ReportSection`; :func:`write_report` joins them into
``report.md`` (figures linked relative to the output directory) and ``summary.json``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

__all__ = ["ReportSection", "markdown_table"]


@dataclass
class ReportSection:
    """One part of the report.

    title : section heading.
    markdown : body text (Markdown); refer to files by paths relative to the output directory.
    summary : JSON-serialisable numbers for ``summary.json`` (under the key ``key``).
    files : files written (relative to the output directory), e.g. figures and CSV tables.
    key : short identifier used in ``summary.json``.
    claims : the section's headline numbers (:class:`comparison.pipeline.claims.Claim`), each with
        its interval, seeds, verdict and the command that re-derives it; ``egress reproduce`` writes
        them to ``claims.json`` and renders them at the top of ``report.md``.
    """

    title: str
    markdown: str
    key: str
    summary: dict[str, Any] = field(default_factory=dict)
    files: list[str] = field(default_factory=list)
    claims: list = field(default_factory=list)


def markdown_table(df, floatfmt: str = ".3g") -> str:
    """Render a DataFrame as a GitHub Markdown table (no tabulate dependency)."""
    cols = list(df.columns)

    def cell(v: Any) -> str:
        if isinstance(v, float):
            return format(v, floatfmt)
        return str(v)

    lines = ["| " + " | ".join(map(str, cols)) + " |", "|" + "---|" * len(cols)]
    for row in df.itertuples(index=False):
        lines.append("| " + " | ".join(cell(v) for v in row) + " |")
    return "\n".join(lines) + "\n"
