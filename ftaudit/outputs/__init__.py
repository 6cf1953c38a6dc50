"""What ftaudit writes: the output set (a folder's files all or nothing, ``outputset``),
summary.json (``summary_file``), residuals.parquet (``table``), results.mcap (``results_mcap``,
encoded by ``results_encoding``), and one analysis's outputs together (``analysis``)."""

from ftaudit.atomic import atomic_write, write_text
from ftaudit.outputs.analysis import analysis_outputs, write_analysis
from ftaudit.outputs.outputset import (
    LOCK,
    MANIFEST,
    OutputSet,
    _folder_lock,
    confined,
    refuse_inside_logs,
)
from ftaudit.outputs.results_mcap import results_record, write_results_mcap
from ftaudit.outputs.summary_file import (
    FLEET_SECTIONS,
    JSON_TYPES,
    summary_problem,
    summary_schema,
    summary_schema_id,
    write_summary,
)
from ftaudit.outputs.table import (
    PLAIN_SUFFIXES,
    ROW_GROUP,
    STATISTICS_COLUMNS,
    _FollowingDigest,
    arrow_column,
    column_compression,
    pandas_schema,
    residuals_table,
    write_residuals,
)

__all__ = [
    "FLEET_SECTIONS",
    "JSON_TYPES",
    "LOCK",
    "MANIFEST",
    "PLAIN_SUFFIXES",
    "ROW_GROUP",
    "STATISTICS_COLUMNS",
    "OutputSet",
    "_FollowingDigest",
    "_folder_lock",
    "analysis_outputs",
    "arrow_column",
    "atomic_write",
    "column_compression",
    "confined",
    "pandas_schema",
    "refuse_inside_logs",
    "residuals_table",
    "results_record",
    "summary_problem",
    "summary_schema",
    "summary_schema_id",
    "write_analysis",
    "write_residuals",
    "write_results_mcap",
    "write_summary",
    "write_text",
]
