"""Machine-readable outputs: summary.json and residuals.parquet, written atomically.

``residuals.parquet`` columns: ``t_ns`` (int64, joint clock, ns), then per channel
``<ch>_meas``, ``<ch>_pred``, ``<ch>_res`` (float64; N m for joints named by the model's joint
names, N / N m for ``base_fx .. base_mz`` in the sensor frame, robot-on-mount convention), and the
validity masks ``valid_joints`` / ``valid_base`` (bool; False in gaps, near NaN, outside a
stream); from the residual filter (ftaudit.kalman, ftaudit.events) ``<ch>_ext`` (the filtered
external effect: the contact's torque or wrench, 0 outside events) and ``<ch>_bias`` (the
estimated sensor bias, including drift), and ``event`` (bool; inside a collision event, with the
margin over which the bias is frozen); from ftaudit.observability, spread from the sampled poses
to every sample (the nearest one): ``mdf_joints_N`` / ``mdf_base_N`` (minimum detectable EE force,
worst direction, N; inf where a direction is blind) and ``sigma_min_joints`` (smallest singular
value of the EE's joint-side map J_v^T, m).
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ftaudit.errors import ReportError
from ftaudit.events import EventAnalysis
from ftaudit.residuals import Residuals, residual_columns


def atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Write through a temporary file in the same folder, then rename it into place."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.close(fd)
    except OSError as err:
        raise ReportError(f"cannot write into '{path.parent}': {err.strerror}") from err
    tmp_path = Path(tmp)
    try:
        write(tmp_path)
        os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; outputs are ordinary files
        os.replace(tmp_path, path)
    except OSError as err:
        tmp_path.unlink(missing_ok=True)
        raise ReportError(f"cannot write '{path}': {err.strerror or err}") from err
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(path: Path, text: str) -> None:
    """Write UTF-8 text (for atomic_write)."""
    path.write_text(text, encoding="utf-8")


def write_summary(path: Path, summary: dict[str, Any]) -> None:
    """summary.json, UTF-8, NaN-free (None where a number is undefined)."""
    text = json.dumps(summary, indent=2, allow_nan=False) + "\n"
    atomic_write(path, lambda p: write_text(p, text))


def write_residuals(
    path: Path, res: Residuals, ev: EventAnalysis, extra: dict[str, np.ndarray] | None = None
) -> None:
    """residuals.parquet (columns in the module docstring)."""
    cols = residual_columns(res)
    for f in ev.filters.values():
        for k, ch in enumerate(f.layout.channels):
            cols[f"{ch}_ext"] = f.run.e[:, k]
            cols[f"{ch}_bias"] = f.run.b[:, k]
    cols["event"] = ev.mask
    cols.update(extra or {})
    frame = pd.DataFrame(cols)
    atomic_write(path, lambda p: frame.to_parquet(p, index=False))
