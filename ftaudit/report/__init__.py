"""The report: figures drawn (``drawing``), the figure jobs and their workers (``jobs``), the
figures started during the analysis (``early``), and the HTML and PDF pages (``page``)."""

from ftaudit.report.drawing import (
    decimate_columns,
    decimate_minmax,
    detection_figure,
    filter_figures,
    fit_check_figure,
    heldout_figure,
    nis_series,
    png,
)
from ftaudit.report.jobs import FigureJob, Rendered, figures, spine_jobs
from ftaudit.report.page import (
    OTHER_TOPICS_LISTED,
    environment,
    render_html,
    render_pdf,
    write_identify_report,
    write_pdf,
    write_report,
)

__all__ = [
    "OTHER_TOPICS_LISTED",
    "FigureJob",
    "Rendered",
    "decimate_columns",
    "decimate_minmax",
    "detection_figure",
    "environment",
    "figures",
    "filter_figures",
    "fit_check_figure",
    "heldout_figure",
    "nis_series",
    "png",
    "render_html",
    "render_pdf",
    "spine_jobs",
    "write_identify_report",
    "write_pdf",
    "write_report",
]
