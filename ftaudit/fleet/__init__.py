"""Fleets of logs: the batch that analyses each log (``batch``), the fleet table with its flagged
health metrics (``table``, ``flags``) and the fleet page (``page``)."""

from ftaudit.fleet.flags import ROBUST_Z, Change, Flag, FlagKind, change_point, outliers, robust_z
from ftaudit.fleet.page import figures, render_html, trend_figure, write_fleet
from ftaudit.fleet.table import (
    OUTPUTS,
    RERUN_HINT,
    Fleet,
    Metric,
    RowStatus,
    cell_verdicts,
    fleet_rows,
    load_fleet,
    summary_row,
    write_table,
)

__all__ = [
    "OUTPUTS",
    "RERUN_HINT",
    "ROBUST_Z",
    "Change",
    "Flag",
    "FlagKind",
    "Fleet",
    "Metric",
    "RowStatus",
    "cell_verdicts",
    "change_point",
    "figures",
    "fleet_rows",
    "load_fleet",
    "outliers",
    "render_html",
    "robust_z",
    "summary_row",
    "trend_figure",
    "write_fleet",
    "write_table",
]
