"""Table exports (CSV or Parquet; the format follows the suffix).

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

from collections.abc import Collection, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ftaudit.errors import InputError
from ftaudit.ingest.columns import JOINT_STATE, WRENCH_STAMPED
from ftaudit.ingest.formats import Span, cannot_read, describe, make_index
from ftaudit.records import JointStream, Log, LogFormat, LogIndex, WrenchStream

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

    try:
        if fmt is LogFormat.CSV:
            return pd.read_csv(path)
        return pd.read_parquet(path)
    except PermissionError as err:
        raise cannot_read(path, "permission denied") from err
    except pd.errors.EmptyDataError as err:
        raise cannot_read(path, "the table is empty (no header row)") from err
    except (OSError, ValueError, pd.errors.ParserError, ImportError) as err:
        kind = "CSV" if fmt is LogFormat.CSV else "Parquet"
        raise cannot_read(path, f"not a readable {kind} table ({describe(err)})") from err


def _time_ns(path: Path, df: pd.DataFrame) -> np.ndarray:
    import pandas as pd

    for name in TIME_COLUMNS:
        if name in df.columns:
            col = df[name]
            try:
                if name == "t_ns":
                    if not pd.api.types.is_integer_dtype(col):
                        raise ValueError(f"dtype {col.dtype}")
                    return np.asarray(col.to_numpy(dtype=np.int64))
                seconds = col.to_numpy(dtype=np.float64)
            except (ValueError, TypeError) as err:
                raise cannot_read(
                    path, f"time column {name!r} is not numeric ({describe(err)})"
                ) from err
            if np.isnan(seconds).any():
                raise cannot_read(path, f"time column {name!r} has empty cells")
            return np.asarray(np.round(seconds * 1e9).astype(np.int64))
    raise cannot_read(
        path,
        f"no time column: expected 't_ns' (int64 ns) or 'time'/'t' (s); "
        f"columns found: {list(map(str, df.columns))}",
    )


def _joint_columns(df: pd.DataFrame) -> dict[str, list[str | None]]:
    joints: dict[str, list[str | None]] = {}
    for col in map(str, df.columns):
        prefix, sep, suffix = col.rpartition("_")
        if sep and prefix and suffix in _SUFFIXES:
            joints.setdefault(prefix, [None, None, None])[_SUFFIXES[suffix]] = col
    return joints


def _parse(
    path: Path, df: pd.DataFrame
) -> tuple[np.ndarray, JointStream | None, WrenchStream | None]:
    t = _time_ns(path, df)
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
    return t, js, ws


def _index(path: Path, fmt: LogFormat, t: np.ndarray, js: object, ws: object) -> LogIndex:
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
    return make_index(path, fmt, spans)


def inspect_table(path: Path, fmt: LogFormat) -> LogIndex:
    """Index of a table: its synthesized topics, row counts and time span."""
    t, js, ws = _parse(path, _read(path, fmt))
    return _index(path, fmt, t, js, ws)


def load_table(path: Path, fmt: LogFormat, topics: Collection[str] | None) -> Log:
    """The table as a Log with ``/joint_states`` and ``/base_wrench``."""
    t, js, ws = _parse(path, _read(path, fmt))
    index = _index(path, fmt, t, js, ws)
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
