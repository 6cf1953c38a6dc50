"""The outputs of one analysis, written all or nothing: the write path of ``ftaudit analyze``
and of each log of ``ftaudit batch``."""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any

from ftaudit.atomic import write_text
from ftaudit.outputs.outputset import OutputSet

if TYPE_CHECKING:
    from ftaudit.analysis import Analysis


def analysis_outputs(
    report: bool = True, pdf: bool = False, export_mcap: bool = False
) -> list[str]:
    """The names of the files one analysis writes, in the order they are staged."""
    names = ["residuals.parquet", "summary.json"] + ["report.html"] * report
    return names + ["report.pdf"] * pdf + ["results.mcap"] * export_mcap


def write_analysis(
    outputs: OutputSet,
    result: Analysis,
    summary: dict[str, Any],
    *,
    report_html: bool = True,
    pdf: bool = False,
    export_mcap: bool = False,
    extra: dict[str, str] | None = None,
) -> None:
    """Write one analysis's outputs (``analysis_outputs``) all or nothing into ``outputs``: the
    write path of ``ftaudit analyze``; ``extra`` adds text files (name -> content) to the set."""
    from ftaudit import report
    from ftaudit import summary as summaries
    from ftaudit.outputs.results_mcap import write_results_mcap
    from ftaudit.outputs.summary_file import write_summary
    from ftaudit.outputs.table import write_residuals

    # all or nothing: the previous outputs stay until every file is ready; numpy's default
    # (huge) pages here: the analysis's ordinary pages (process.small_pages) made the tables
    # and figures slower and less steady
    with outputs:
        outputs.stage(
            "residuals.parquet",
            lambda p: write_residuals(
                p, result.residuals, result.events, summaries.sample_columns(result)
            ),
        )
        figures = report.figures(result) if report_html or pdf else {}
        outputs.stage("summary.json", lambda p: write_summary(p, summary))
        if report_html:
            outputs.stage("report.html", lambda p: report.write_report(p, summary, figures))
        if pdf:
            outputs.stage("report.pdf", lambda p: report.write_pdf(p, summary, figures))
        if export_mcap:
            outputs.stage("results.mcap", lambda p: write_results_mcap(result, p))
        for name, text in (extra or {}).items():
            outputs.stage(name, functools.partial(write_text, text=text))
        outputs.commit()
