"""Table exports (CSV or Parquet; Parquet known by its magic bytes, CSV by the .csv suffix).

Column convention, one row per sample:

- time: ``t_ns`` (int64 ns), else ``time`` or ``t`` (float seconds, rounded to ns). The table has
  one clock: it is both the log time and the header time of every synthesized message.
- joints: ``<joint>_pos``, ``<joint>_vel``, ``<joint>_eff`` (any subset per joint; a missing one
  is NaN). Joint names are the prefixes, in order of first appearance among the columns.
- base wrench: ``base_fx, base_fy, base_fz, base_mx, base_my, base_mz`` (all six or none), N and
  N m.
- other columns are ignored.

Topics are synthesized: ``/joint_states`` (JointStream) and ``/base_wrench`` (WrenchStream,
``frame_id`` ""). Empty cells are NaN. ``write_table`` writes floats with 17 significant digits
so that a CSV round trip is exact.
"""

from __future__ import annotations

import io
from collections.abc import Collection, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ftaudit.errors import InputError
from ftaudit.ingest.columns import INT64_MAX, JOINT_STATE, WRENCH_STAMPED
from ftaudit.ingest.formats import Span, cannot_read, describe, make_index
from ftaudit.records import Finding, JointStream, Log, LogFormat, LogIndex, Severity, WrenchStream
from ftaudit.safe_read import clip, read_bytes

if TYPE_CHECKING:
    import pandas as pd
# pandas is imported where a table is read or written: it costs 0.3 s and 76 MB to import, which
# the analysis of a bag or MCAP file does not need

JOINT_TOPIC = "/joint_states"
WRENCH_TOPIC = "/base_wrench"
TIME_COLUMNS = ("t_ns", "time", "t")
WRENCH_COLUMNS = ("base_fx", "base_fy", "base_fz", "base_mx", "base_my", "base_mz")
_SUFFIXES = {"pos": 0, "vel": 1, "eff": 2}


def _read(path: Path, fmt: LogFormat) -> pd.DataFrame:
    import pandas as pd

    # the bytes the file has when it is opened, and no more (a file that grows is not followed)
    data = io.BytesIO(read_bytes(path, "table"))
    try:
        if fmt is LogFormat.CSV:
            return pd.read_csv(data)
        return pd.read_parquet(data)
    except PermissionError as err:
        raise cannot_read(path, "permission denied") from err
    except pd.errors.EmptyDataError as err:
        raise cannot_read(path, "the table is empty (no header row)") from err
    except (OSError, ValueError, pd.errors.ParserError, ImportError) as err:
        kind = "CSV" if fmt is LogFormat.CSV else "Parquet"
        raise cannot_read(path, f"not a readable {kind} table ({describe(err)})") from err


def _time_ns(path: Path, df: pd.DataFrame) -> tuple[str, np.ndarray, np.ndarray]:
    """The time column's name, its values as int64 ns, and where they are usable: (N,) bool,
    False for an empty cell, inf, or a time outside 0 to 2^63 ns (no int64 holds it)."""
    import pandas as pd

    for name in TIME_COLUMNS:
        if name not in df.columns:
            continue
        col = df[name]
        try:
            if name == "t_ns":
                if not pd.api.types.is_integer_dtype(col):
                    raise ValueError(f"dtype {col.dtype}")
                raw = col.to_numpy()
                ok = (raw >= 0) & (raw <= INT64_MAX)
                return name, np.where(ok, raw, 0).astype(np.int64), ok
            seconds = col.to_numpy(dtype=np.float64)
        except (ValueError, TypeError, OverflowError) as err:
            raise cannot_read(
                path, f"time column {name!r} is not numeric ({describe(err)})"
            ) from err
        with np.errstate(over="ignore", invalid="ignore"):
            ns = seconds * 1e9
            ok = np.isfinite(ns) & (ns >= 0) & (ns < 2.0**63)
        return name, np.round(np.where(ok, ns, 0.0)).astype(np.int64), ok
    raise cannot_read(
        path,
        f"no time column: expected 't_ns' (int64 ns) or 'time'/'t' (s); "
        f"columns found: {clip(str(list(map(str, df.columns))))}",
    )


def _usable_rows(path: Path, df: pd.DataFrame) -> tuple[pd.DataFrame, np.ndarray, list[Finding]]:
    """The rows whose time is usable, their times (int64 ns), and a finding for the rows left
    out (``ingest.time_out_of_range``); InputError when no row is left."""
    name, t, ok = _time_ns(path, df)
    if bool(ok.all()):
        return df, t, []
    bad = np.flatnonzero(~ok)
    first = clip(str(df[name].iloc[int(bad[0])]), 40)
    what = (
        f"time column {name!r}: {bad.size} of {ok.size} row(s) with an empty cell, inf or a "
        f"time outside 0 to 2^63 ns (the first at data row {int(bad[0]) + 1}: {first})"
    )
    if bad.size == ok.size:
        raise cannot_read(path, f"{what}; no row has a usable time: fix the time column")
    finding = Finding("ingest.time_out_of_range", Severity.WARNING, f"{what} dropped")
    return df.loc[ok], t[ok], [finding]


def _joint_columns(df: pd.DataFrame) -> dict[str, list[str | None]]:
    joints: dict[str, list[str | None]] = {}
    for col in map(str, df.columns):
        prefix, sep, suffix = col.rpartition("_")
        if sep and prefix and suffix in _SUFFIXES:
            joints.setdefault(prefix, [None, None, None])[_SUFFIXES[suffix]] = col
    return joints


def _parse(
    path: Path, df: pd.DataFrame
) -> tuple[np.ndarray, JointStream | None, WrenchStream | None, list[Finding]]:
    df, t, findings = _usable_rows(path, df)
    joints = _joint_columns(df)
    present = [c for c in WRENCH_COLUMNS if c in df.columns]
    if present and len(present) != len(WRENCH_COLUMNS):
        missing = [c for c in WRENCH_COLUMNS if c not in df.columns]
        raise cannot_read(path, f"base wrench columns must be all six or none; missing {missing}")
    js = ws = None
    if joints:
        fields = []
        for k in range(3):
            cols = [x[k] for x in joints.values()]
            arr = np.full((len(df), len(cols)), np.nan)
            for j, col in enumerate(cols):
                if col is not None:
                    arr[:, j] = df[col].to_numpy(dtype=np.float64)
            fields.append(arr)
        js = JointStream(JOINT_TOPIC, tuple(joints), t, t.copy(), *fields)
    if present:
        wrench = df[list(WRENCH_COLUMNS)].to_numpy(dtype=np.float64)
        ws = WrenchStream(WRENCH_TOPIC, "", t.copy(), t.copy(), wrench)
    return t, js, ws, findings


def _index(
    path: Path, fmt: LogFormat, t: np.ndarray, js: object, ws: object, findings: list[Finding]
) -> LogIndex:
    first = int(t.min()) if t.size else None
    last = int(t.max()) if t.size else None
    spans: dict[str, Span] = {}
    for topic, msgtype, stream in (
        (JOINT_TOPIC, JOINT_STATE, js),
        (WRENCH_TOPIC, WRENCH_STAMPED, ws),
    ):
        if stream is not None:
            spans[topic] = Span(msgtype)
            spans[topic].add(int(t.size), first, last)
    return make_index(path, fmt, spans, findings)


def inspect_table(path: Path, fmt: LogFormat) -> LogIndex:
    """Index of a table: its synthesized topics, row counts and time span."""
    return _index(path, fmt, *_parse(path, _read(path, fmt)))


def load_table(path: Path, fmt: LogFormat, topics: Collection[str] | None) -> Log:
    """The table as a Log with ``/joint_states`` and ``/base_wrench``."""
    t, js, ws, findings = _parse(path, _read(path, fmt))
    index = _index(path, fmt, t, js, ws, findings)
    joints = (
        {JOINT_TOPIC: js} if js is not None and (topics is None or JOINT_TOPIC in topics) else {}
    )
    wrenches = (
        {WRENCH_TOPIC: ws} if ws is not None and (topics is None or WRENCH_TOPIC in topics) else {}
    )
    return Log(index, joints, wrenches)


def write_table(
    path: Path,
    fmt: LogFormat,
    joints: Sequence[JointStream],
    wrenches: Sequence[WrenchStream],
) -> None:
    """Write one JointStream and at most one WrenchStream that share log times as a table."""
    if len(joints) > 1 or len(wrenches) > 1:
        raise InputError(
            f"cannot write {str(path)!r}: a table holds one joint stream and at most one wrench "
            f"stream; got {len(joints)} and {len(wrenches)}; write a bag or MCAP instead"
        )
    streams: list[JointStream | WrenchStream] = [*joints, *wrenches]
    if not streams:
        raise InputError(f"cannot write {str(path)!r}: no joint or wrench stream to write")
    t = streams[0].log_ns
    for s in streams:
        if s.log_ns.shape != t.shape or not np.array_equal(s.log_ns, t):
            raise InputError(
                f"cannot write {str(path)!r}: a table has one time column, but the joint and "
                f"wrench streams have different log times; resample them first or write a bag"
            )
        if not np.array_equal(s.header_ns, s.log_ns):
            raise InputError(
                f"cannot write {str(path)!r}: a table has one clock, but topic {s.topic!r} has "
                f"header stamps that differ from its log times; write a bag or MCAP instead"
            )
    columns: dict[str, np.ndarray] = {"t_ns": np.asarray(t, dtype=np.int64)}
    for js in joints:
        for j, name in enumerate(js.names):
            columns[f"{name}_pos"] = js.position[:, j]
            columns[f"{name}_vel"] = js.velocity[:, j]
            columns[f"{name}_eff"] = js.effort[:, j]
    for ws in wrenches:
        for k, name in enumerate(WRENCH_COLUMNS):
            columns[name] = ws.wrench[:, k]
    import pandas as pd

    df = pd.DataFrame(columns)
    try:
        if fmt is LogFormat.CSV:
            df.to_csv(path, index=False, float_format="%.17g")
        else:
            df.to_parquet(path, index=False)
    except OSError as err:
        raise InputError(f"cannot write {str(path)!r}: {describe(err)}") from err
