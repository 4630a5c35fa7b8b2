"""The report that ``egress reproduce`` writes: sections contributed by studies.

A study returns a :class:`ReportSection`; :func:`write_report` joins them into
``report.md`` (figures linked relative to the output directory) and ``summary.json``.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any, Mapping

__all__ = ["ReportSection", "markdown_table", "raw_missing", "MISSING", "section_start"]

#: What a table cell says for a value that is not there (NaN, None, NA), unless the table names it.
MISSING = "not available"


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


def _is_missing(v: Any) -> bool:
    if v is None:
        return True
    if isinstance(v, float):
        return math.isnan(v)
    try:  # pandas' NA / NaT, numpy floats
        import pandas as pd

        return bool(pd.isna(v)) if not isinstance(v, (str, bytes, list, tuple, dict)) else False
    except (ImportError, TypeError, ValueError):
        return False


def markdown_table(df, floatfmt: str = ".3g", missing: str | Mapping[str, str] = MISSING) -> str:
    """Render a DataFrame as a GitHub Markdown table (no tabulate dependency).

    A missing value (NaN, None, NA) is written as ``missing`` -- one phrase for the table, or per
    column (``{"t_clog": "no clog: the hopper never stopped"}``, others :data:`MISSING`) -- never
    as a raw ``nan`` / ``None``.
    """
    cols = list(df.columns)
    say = {c: (missing.get(c, MISSING) if isinstance(missing, Mapping) else missing) for c in cols}

    def cell(c: str, v: Any) -> str:
        if _is_missing(v):
            return say[c]
        if isinstance(v, float):
            return format(v, floatfmt)
        return str(v)

    lines = ["| " + " | ".join(map(str, cols)) + " |", "|" + "---|" * len(cols)]
    for row in df.itertuples(index=False):
        lines.append("| " + " | ".join(cell(c, v) for c, v in zip(cols, row)) + " |")
    return "\n".join(lines) + "\n"


# "None of the runs stopped" is English, "t_clog = None" is a raw value
_RAW = re.compile(r"(?<![\w.-])(nan|NaN|<NA>|NaT|None(?! (?:of|were|was|is|are|has|have|had|did)\b))(?![\w-])")
_CODE = re.compile(r"`[^`]*`")


def raw_missing(markdown: str) -> list[str]:
    """The lines of ``markdown`` that show a raw ``nan`` / ``None`` / ``<NA>`` / ``NaT`` (outside code
    spans and fenced blocks): a report says in words what is missing and why."""
    out, fenced = [], False
    for line in markdown.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        if not fenced and _RAW.search(_CODE.sub("", line)):
            out.append(line)
    return out


def section_start(out_dir, *, scale: str, scales: Mapping[str, Any], progress=None):
    """What every study's ``reproduce`` begins with: ``(settings, progress, out)`` -- the settings of
    ``scale`` (an unknown scale is one ValueError line naming the allowed ones), the progress
    (silent when None) and the output directory (made, as a Path)."""
    from pathlib import Path

    from comparison.pipeline.progress import silent

    if scale not in scales:
        raise ValueError(f"scale: {scale!r}; allowed: one of {', '.join(map(repr, scales))}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return scales[scale], progress or silent(), out
