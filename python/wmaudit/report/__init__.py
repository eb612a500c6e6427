"""The audit report: ``report.md`` plus ``figures/*.png`` and ``figures/*.svg`` from
``wmaudit-results/1`` results (:class:`wmaudit.results.Results`; ``docs/results-format.md``).

``write_report(results, out_dir)`` reads the results into their records (checking them),
renders everything into a staging directory beside ``out_dir``, scans the text for wording the
protocol's claim guardrails rule out, and only then moves the staging directory into place; an
existing report at ``out_dir`` is replaced only after the new one is complete, and is left
untouched when anything fails.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wmaudit._files import staged_directory
from wmaudit.errors import WmauditError
from wmaudit.report.figures import FIGURES, render_figures
from wmaudit.report.markdown import render_markdown
from wmaudit.report.wording import FORBIDDEN_PHRASES, conclusions, find_forbidden
from wmaudit.results import FORMAT, Results, ResultsError, check_results, read_results

REPORT_FILE = "report.md"
FIGURE_DIR = "figures"


class ReportError(WmauditError, RuntimeError):
    """The report could not be written (the existing one, if any, is unchanged)."""


@dataclass(frozen=True)
class ReportPaths:
    """Where :func:`write_report` put the report: ``markdown`` is ``out_dir/report.md``,
    ``figures`` the PNG and SVG files under ``out_dir/figures`` in figure order."""

    markdown: Path
    figures: list[Path] = field(default_factory=list)


def load_results(path: str | os.PathLike[str]) -> Results:
    """Read ``results.json`` into its records (:func:`wmaudit.results.read_results`)."""
    return read_results(path)


def _is_replaceable(out: Path) -> bool:
    """Only an earlier report (or an empty directory) is ever replaced, never an arbitrary one."""
    return out.is_dir() and not out.is_symlink() and ((out / REPORT_FILE).is_file() or not any(out.iterdir()))


def write_report(results: Results | Mapping[str, Any], out_dir: str | os.PathLike[str]) -> ReportPaths:
    """Write ``out_dir/report.md`` and ``out_dir/figures/{forest,heterogeneity,regret_latency,
    price_sensitivity}.{png,svg}`` for ``results``.

    ``results`` are the records or the mapping ``infer`` writes (read with
    :func:`~wmaudit.results.check_results`). The same ``results`` give byte-identical files. Raises
    :class:`ResultsError` for input that does not follow ``wmaudit-results/1``, and :class:`ReportError` when the text would contain a
    phrase from :data:`FORBIDDEN_PHRASES` (for instance through a policy label) or ``out_dir``
    exists and is not a report directory. Nothing at ``out_dir`` changes unless the whole new
    report was rendered.
    """
    records = results if isinstance(results, Results) else check_results(results)
    out = Path(out_dir)
    if out.exists() or out.is_symlink():
        if not _is_replaceable(out):
            raise ReportError(f"{out}: exists and is not a report directory (no {REPORT_FILE}); refusing to replace it")
    with staged_directory(out) as staging:
        text = render_markdown(records, FIGURES)
        bad = find_forbidden(text)
        if bad:
            raise ReportError(f"{out}: the report text would contain {', '.join(repr(b) for b in bad)}, which the "
                              f"claim guardrails rule out; check the labels and descriptions in the results")
        written = render_figures(records, staging / FIGURE_DIR)
        (staging / REPORT_FILE).write_text(text, encoding="utf-8")
    return ReportPaths(markdown=out / REPORT_FILE, figures=[out / FIGURE_DIR / p.name for p in written])


__all__ = [
    "FIGURES",
    "FORBIDDEN_PHRASES",
    "FORMAT",
    "ReportError",
    "ReportPaths",
    "Results",
    "ResultsError",
    "check_results",
    "conclusions",
    "find_forbidden",
    "load_results",
    "render_markdown",
    "write_report",
]
