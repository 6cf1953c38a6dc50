"""The fleet table: one row per analysed log, health metrics flagged (``flags``), and the ISO/TS
15066 verdict per cell.

``fleet.parquet`` has one row per log folder of the fleet (``ftaudit.fleet.batch``): ``sha256``,
``log``, ``cell``, ``robot``, ``status`` (RowStatus: "ok" | "failed" | "unreadable", the last
for a summary.json of another schema or lacking a section the table reads), ``error``,
``exit_code``, ``t_start`` (UTC) and ``t0_ns`` (log start, ns), ``duration_s``, ``events``,
``warnings``, ``ftaudit_version``, ``config_sha256``; per layout L (joints, base)
``L_mdf_median_N``, ``L_mdf_p95_N`` (minimum detectable EE force, worst direction) and
``L_iso_share`` (share of the motion with it below the lowest ISO/TS 15066 quasi-static limit;
null when the layout is not assessable) and ``L_status`` (summary.json's ``verdicts.L.status``:
"assessed" | "not_assessable", null before that); ``iso_limit_N``, ``iso_verdict`` (the better
assessed layout's, "not assessable" when none is); per channel C (the model's joint names,
base_fx .. base_mz) ``C_noise_std`` (static segments; null without one), ``C_sigma`` (the filter's
long-run noise), ``C_bias``, ``C_drift_per_h``, ``C_fit_rms``; and ``flags`` (the health
metrics flagged at that log, as ``change:<column>`` or ``outlier:<column>``).
"""

from __future__ import annotations

import enum
import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ftaudit.fleet.flags import Flag, FlagKind, change_point, outliers
from ftaudit.outputs import summary_problem
from ftaudit.verdicts import NOT_ASSESSABLE, Status

OUTPUTS = ("fleet.parquet", "fleet.html")


SCHEMA = "ftaudit.fleet/1"


CHANNEL_METRICS = ("noise_std", "sigma", "bias", "drift_per_h", "fit_rms")


LAYOUTS = ("joints", "base")


@dataclass(frozen=True)
class Metric:
    """A health-metric column of the table: its layout, channel (None: the layout's), unit."""

    column: str
    layout: str
    channel: str | None
    kind: str  # one of CHANNEL_METRICS, or "mdf_p95_N"
    unit: str


@dataclass(frozen=True)
class Fleet:
    """The fleet table (one row per log), its health-metric columns and the flags."""

    table: pd.DataFrame
    metrics: tuple[Metric, ...]
    flags: tuple[Flag, ...]
    fleet_dir: Path


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


class RowStatus(enum.Enum):
    """What a row of the fleet table stands for."""

    OK = "ok"  # an analysis the fleet read
    FAILED = "failed"  # the log's last analysis failed (error.json)
    UNREADABLE = "unreadable"  # its summary.json is of another version, or damaged


RERUN_HINT = "rerun the batch with this log among its inputs to analyse it again"


def _iso(summary: dict[str, Any]) -> tuple[float | None, dict[str, float | None]]:
    """The lowest ISO/TS 15066 quasi-static limit and each layout's share of the motion with
    the minimum detectable force below it."""
    rows = [
        r
        for r in _list(summary["detectability"].get("iso_ts_15066"))
        if isinstance(r, dict)
        and r.get("kind") == "quasi-static"
        and np.isfinite(_num(r.get("limit_N")))
    ]
    if not rows:
        return None, {}
    low = min(_num(r["limit_N"]) for r in rows)
    return low, {
        str(r.get("layout")): r.get("share_met") for r in rows if _num(r["limit_N"]) == low
    }


def _verdict(share: float | None) -> str:
    if share is None:
        return "no layout"
    if share >= 1.0:
        return "met throughout"
    if share <= 0.0:
        return "never met"
    return f"met in {np.floor(1000 * share) / 10:.1f} % of the motion"


def _num(x: Any) -> float:
    return float(x) if isinstance(x, int | float) and not isinstance(x, bool) else np.nan


def _str(x: Any) -> str | None:
    return x if isinstance(x, str) else None


def _int64(x: Any) -> int | None:
    """An integer that fits an int64 column (a stamp in ns, an exit code), else None."""
    ok = isinstance(x, int) and not isinstance(x, bool) and -(2**63) < x < 2**63
    return x if ok else None


def _dict(x: Any) -> dict[str, Any]:
    return x if isinstance(x, dict) else {}


def _list(x: Any) -> list[Any]:
    return x if isinstance(x, list) else []


def summary_row(
    summary: dict[str, Any], batch: dict[str, Any], units: dict[str, Metric], sha256: str = ""
) -> dict[str, Any]:
    """One row of the fleet table from a log's summary.json (``summary_problem`` None) and
    batch.json; registers its health-metric columns in ``units``. Values of another type than
    summary.json's are read as missing (null)."""
    s = summary
    t0 = _int64(s["log"].get("t0_ns"))
    config = json.dumps(s.get("config"), sort_keys=True).encode("utf-8")
    row: dict[str, Any] = {
        "sha256": sha256 or _str(batch.get("sha256")),
        "log": _str(batch.get("log")),
        "cell": _str(batch.get("cell")) or "-",
        "robot": _str(s["robot"].get("name")),
        "status": RowStatus.OK.value,
        "error": None,
        "exit_code": None,
        "t_start": pd.Timestamp(t0, unit="ns", tz="UTC") if t0 is not None else pd.NaT,
        "t0_ns": t0,
        "duration_s": _num(s["log"].get("duration_s")),
        "events": len(s["events"]),
        "warnings": sum(_dict(f).get("severity") == "warning" for f in s["findings"]),
        "ftaudit_version": _str(s.get("ftaudit_version")),
        "config_sha256": hashlib.sha256(config).hexdigest(),
    }
    low, shares = _iso(s)
    verdicts = _dict(s.get("verdicts"))
    for layout in LAYOUTS:
        status = _str(_dict(verdicts.get(layout)).get("status"))
        row[f"{layout}_status"] = status
        if status == Status.NOT_ASSESSABLE.value:  # its share is no conclusion: in no verdict
            shares.pop(layout, None)
        f = _dict(s["filter"].get(layout)) or None
        mdf = _dict(_dict(s["detectability"].get(layout)).get("mdf_N"))
        row[f"{layout}_mdf_median_N"] = _num(mdf.get("median"))
        row[f"{layout}_mdf_p95_N"] = _num(mdf.get("p95"))
        row[f"{layout}_iso_share"] = _num(shares.get(layout))
        if f is not None:
            _channel_columns(row, units, layout, f, s)
    best = max((v for v in map(_num, shares.values()) if np.isfinite(v)), default=None)
    row["iso_limit_N"] = _num(low)
    statuses = [row[f"{x}_status"] for x in LAYOUTS]
    withheld = best is None and Status.NOT_ASSESSABLE.value in statuses
    row["iso_verdict"] = NOT_ASSESSABLE if withheld else _verdict(best)
    return row


def _channel_columns(
    row: dict[str, Any], units: dict[str, Metric], layout: str, f: dict[str, Any],
    s: dict[str, Any],
) -> None:  # fmt: skip
    """The health metrics of one layout's channels (filter ``f`` of summary ``s``) into row."""
    col = f"{layout}_mdf_p95_N"
    units.setdefault(col, Metric(col, layout, None, "mdf_p95_N", "N"))
    noise = _dict(_dict(s.get("noise")).get(layout))
    fit = _dict(s["model_fit"].get(layout))
    values = {
        "noise_std": noise.get("std"),
        "sigma": f.get("noise_std"),
        "bias": f.get("bias"),
        "drift_per_h": f.get("drift_per_hour"),
        "fit_rms": fit.get("rms"),
    }
    for k, (ch, unit) in enumerate(
        zip(_list(f.get("channels")), _list(f.get("units")), strict=True)
    ):
        if not (isinstance(ch, str) and isinstance(unit, str)):
            continue
        for metric in CHANNEL_METRICS:
            vals = _list(values[metric])
            col = f"{ch}_{metric}"
            row[col] = _num(vals[k]) if k < len(vals) else np.nan
            u = f"{unit}/h" if metric == "drift_per_h" else unit
            units.setdefault(col, Metric(col, layout, ch, metric, u))


def error_row(err: dict[str, Any], folder: Path) -> dict[str, Any]:
    """The row of a log whose last analysis failed (error.json)."""
    return {
        "sha256": folder.name,
        "log": _str(err.get("log")),
        "cell": _str(err.get("cell")) or "-",
        "robot": None,
        "status": RowStatus.FAILED.value,
        "error": _str(err.get("error")),
        "exit_code": _int64(err.get("exit_code")),
        "t_start": pd.NaT,
        "t0_ns": None,
    }


def unreadable_row(problem: str, batch: dict[str, Any] | None, folder: Path) -> dict[str, Any]:
    """The row of a log whose summary.json (or batch.json) the fleet cannot read."""
    b = batch or {}
    return {
        "sha256": folder.name,
        "log": _str(b.get("log")),
        "cell": _str(b.get("cell")) or "-",
        "robot": None,
        "status": RowStatus.UNREADABLE.value,
        "error": f"{problem}; {RERUN_HINT}",
        "exit_code": None,
        "t_start": pd.NaT,
        "t0_ns": None,
    }


def folder_row(folder: Path, units: dict[str, Metric]) -> dict[str, Any] | None:
    """The row of one log folder: its analysis, its error, or why it cannot be read; None for
    a folder with neither a summary.json nor an error.json (left by a killed run)."""
    err = _read_json(folder / "error.json")
    if err is not None:
        return error_row(err, folder)
    if not (folder / "summary.json").exists():
        return None
    summary = _read_json(folder / "summary.json")
    batch = _read_json(folder / "batch.json")
    if summary is None:
        return unreadable_row("summary.json is not a JSON object", batch, folder)
    if batch is None:
        return unreadable_row("batch.json is missing or not a JSON object", None, folder)
    problem = summary_problem(summary)
    if problem is not None:
        return unreadable_row(problem, batch, folder)
    try:
        return summary_row(summary, batch, units, folder.name)
    except (KeyError, TypeError, ValueError, AttributeError, IndexError, OverflowError) as e:
        return unreadable_row(f"summary.json is damaged ({type(e).__name__}: {e})", batch, folder)


def fleet_rows(fleet_dir: Path) -> tuple[list[dict[str, Any]], dict[str, Metric]]:
    """Rows of every log folder under ``fleet_dir/logs`` (``folder_row``)."""
    rows: list[dict[str, Any]] = []
    units: dict[str, Metric] = {}
    root = fleet_dir / "logs"
    for folder in sorted(root.iterdir()) if root.is_dir() else []:
        row = folder_row(folder, units) if folder.is_dir() else None
        if row is not None:
            rows.append(row)
    return rows, units


def flag_series(
    cell: str, frame: pd.DataFrame, metrics: Sequence[Metric]
) -> tuple[list[Flag], dict[int, list[str]]]:
    """The flags of one cell (``frame``: its ok rows in time order) and, per row position, the
    flagged ``kind:column`` names."""
    flags: list[Flag] = []
    at: dict[int, list[str]] = {}

    def add(pos: int, m: Metric, kind: FlagKind, value: float, ref: float, score: float,
            threshold: float) -> None:  # fmt: skip
        r = frame.iloc[pos]
        t0 = int(r["t0_ns"]) if pd.notna(r["t0_ns"]) else 0
        flags.append(
            Flag(cell, r["sha256"], r["log"], t0, m.column, kind, value, ref, score, threshold)
        )
        at.setdefault(pos, []).append(f"{kind.value}:{m.column}")

    for m in metrics:
        if m.column not in frame:
            continue
        x = frame[m.column].to_numpy(dtype=float)
        pos = np.flatnonzero(np.isfinite(x))
        x = x[pos]
        cp = change_point(x)
        stretches = [(0, x.size)]
        if cp is not None:
            add(int(pos[cp.index]), m, FlagKind.CHANGE, float(x[cp.index]), cp.before, cp.t,
                cp.threshold)  # fmt: skip
            stretches = [(0, cp.index), (cp.index, x.size)]
        for a, b in stretches:
            seg = x[a:b]
            mask, t, threshold = outliers(seg)
            for i in np.flatnonzero(mask):
                add(int(pos[a + i]), m, FlagKind.OUTLIER, float(seg[i]), float(np.median(seg)),
                    float(t[i]), threshold)  # fmt: skip
    return flags, at


def load_fleet(fleet_dir: Path) -> Fleet:
    """The fleet table of every log in ``fleet_dir`` and its flags."""
    rows, units = fleet_rows(fleet_dir)
    table = pd.DataFrame(rows)
    if table.empty:
        table = pd.DataFrame(columns=["sha256", "log", "cell", "status", "t_start", "t0_ns"])
    for col in ("t0_ns", "exit_code", "events", "warnings"):  # ns stamps do not fit a float
        if col in table:
            table[col] = pd.array([r.get(col) for r in rows], dtype="Int64")
    table = table.sort_values(["cell", "t0_ns", "log"], na_position="last", kind="stable")
    table = table.reset_index(drop=True)
    metrics = tuple(units[c] for c in sorted(units, key=_metric_order(units)))
    flags: list[Flag] = []
    names: list[list[str]] = [[] for _ in range(len(table))]
    ok = table[table["status"] == "ok"]
    for cell, frame in ok.groupby("cell", sort=True):
        found, at = flag_series(str(cell), frame, metrics)
        flags += found
        for pos, what in at.items():
            names[int(frame.index[pos])] += what
    table["flags"] = names
    return Fleet(table, metrics, tuple(flags), fleet_dir)


def _metric_order(units: dict[str, Metric]) -> Any:
    kinds = [*CHANNEL_METRICS, "mdf_p95_N"]
    return lambda c: (LAYOUTS.index(units[c].layout), kinds.index(units[c].kind), c)


def cell_verdicts(fl: Fleet) -> list[dict[str, Any]]:
    """Per cell: logs, span, failures, flags, and the ISO/TS 15066 verdict of each layout over
    its logs (the worst log's share of the motion below the lowest quasi-static limit)."""
    out = []
    t = fl.table
    for cell, frame in t.groupby("cell", sort=True):
        ok = frame[frame["status"] == "ok"]
        row: dict[str, Any] = {
            "cell": cell,
            "robots": sorted({str(r) for r in ok["robot"].dropna()}),
            "logs": len(frame),
            "failed": int((frame["status"] != RowStatus.OK.value).sum()),  # or unreadable
            "first": ok["t_start"].min() if len(ok) else None,
            "last": ok["t_start"].max() if len(ok) else None,
            "flags": sum(f.cell == cell for f in fl.flags),
            "limit_N": float(ok["iso_limit_N"].min()) if "iso_limit_N" in ok else None,
            "layouts": {},
        }
        for layout in LAYOUTS:
            share = ok.get(f"{layout}_iso_share")
            if share is None or not np.isfinite(share.to_numpy(dtype=float)).any():
                continue
            worst = float(np.nanmin(share.to_numpy(dtype=float)))
            p95 = ok[f"{layout}_mdf_p95_N"].to_numpy(dtype=float)
            row["layouts"][layout] = {
                "worst_share": worst,
                "verdict": _verdict(worst),
                "mdf_p95_max_N": float(np.nanmax(p95)) if np.isfinite(p95).any() else None,
                "mdf_p95_last_N": float(p95[-1]) if np.isfinite(p95[-1]) else None,
            }
        best = max((v["worst_share"] for v in row["layouts"].values()), default=None)
        row["verdict"] = _verdict(best) + (" in every log" if best is not None else "")
        verdict = ok["iso_verdict"] if "iso_verdict" in ok else pd.Series(dtype=object)
        row["not_assessable"] = int((verdict == NOT_ASSESSABLE).sum())
        if best is None and row["not_assessable"]:
            row["verdict"] = f"{NOT_ASSESSABLE} (no log supports a verdict)"
        out.append(row)
    return out


def write_table(path: Path, table: pd.DataFrame) -> None:
    """fleet.parquet (pyarrow)."""
    table.to_parquet(path, index=False, engine="pyarrow")
