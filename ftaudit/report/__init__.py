"""The report: an SVG plotting module of its own (``svg``, with ``axes``, ``marks``, ``paths``
and ``scale``), long series decimated (``decimate``), the figures drawn (``drawing``: time
series; ``studies``), the figures of an analysis (``analysis_figures``), and the HTML and PDF
pages (``page``)."""

from ftaudit.report.analysis_figures import figures
from ftaudit.report.decimate import decimate_columns, decimate_minmax
from ftaudit.report.drawing import detection_figure, filter_figures, nis_series
from ftaudit.report.page import (
    OTHER_TOPICS_LISTED,
    environment,
    render_html,
    render_pdf,
    write_identify_report,
    write_pdf,
    write_report,
)
from ftaudit.report.studies import fit_check_figure, heldout_figure
from ftaudit.report.svg import Figure

__all__ = [
    "OTHER_TOPICS_LISTED",
    "Figure",
    "decimate_columns",
    "decimate_minmax",
    "detection_figure",
    "environment",
    "figures",
    "filter_figures",
    "fit_check_figure",
    "heldout_figure",
    "nis_series",
    "render_html",
    "render_pdf",
    "write_identify_report",
    "write_pdf",
    "write_report",
]
