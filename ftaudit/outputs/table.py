"""residuals.parquet, written in row groups.

``residuals.parquet`` columns: ``t_ns`` (int64, joint clock, ns), then per channel
``<ch>_meas``, ``<ch>_pred``, ``<ch>_res`` (float64; N m for joints named by the model's joint
names, N / N m for ``base_fx .. base_mz`` in the sensor frame, robot-on-mount convention), and the
validity masks ``valid_joints`` / ``valid_base`` (bool; False in gaps, near NaN, outside a
stream); from the residual filter (ftaudit.kalman, ftaudit.detect) ``<ch>_ext`` (the filtered
external effect: the contact's torque or wrench, 0 outside events) and ``<ch>_bias`` (the
estimated sensor bias, including drift), and ``event`` (bool; inside a collision event, with the
margin over which the bias is frozen); from ftaudit.observability, spread from the sampled poses
to every sample (the nearest one): ``mdf_joints_N`` / ``mdf_base_N`` (minimum detectable EE force,
worst direction, N; inf where a direction is blind) and ``sigma_min_joints`` (smallest singular
value of the EE's joint-side map J_v^T, m).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import threading
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from ftaudit import kernels
from ftaudit.atomic import atomic_write
from ftaudit.detect import EventAnalysis
from ftaudit.residuals import Residuals

if TYPE_CHECKING:
    pass


# the columns whose row groups carry min/max statistics: the clock and the event flag, which a
# reader selects rows by; those of the 70 noisy float columns cost a tenth of the encoding
STATISTICS_COLUMNS = ["t_ns", "event"]
# columns stored without compression: full-precision model outputs and estimates, in which
# snappy finds nothing to save (an hour: 1.00 of their size) for a tenth of the encoding time;
# the others are compressed: the clock (76 %), the masks, the readings (quantised joint
# torques: 36-55 %), the external effects (0 outside events: 5 %), the per-sample studies
# (piecewise constant: 5 %)
PLAIN_SUFFIXES = ("_pred", "_res", "_bias")


def column_compression(names: list[str]) -> dict[str, str]:
    """The codec of each column of residuals.parquet: "none" for PLAIN_SUFFIXES, else snappy."""
    return {n: "none" if n.endswith(PLAIN_SUFFIXES) else "snappy" for n in names}


class Column(Protocol):
    """A per-sample column of the table, sliced a row group at a time (an array, or one made
    for the rows asked for)."""

    def __getitem__(self, rows: slice) -> np.ndarray: ...


ROW_GROUP = 1 << 17  # rows of residuals.parquet made and written at a time (an hour: 28 groups)


def residuals_table(
    res: Residuals,
    ev: EventAnalysis,
    extra: Mapping[str, Column] | None = None,
    start: int = 0,
    stop: int | None = None,
) -> dict[str, np.ndarray]:
    """The columns of residuals.parquet (module docstring) for samples start..stop-1, each a
    contiguous array: ``residual_columns``' columns (in its order), then the filter's (its
    outputs recomputed for these samples), the event mask and ``extra``."""
    stop = res.t_ns.size if stop is None else stop
    rows = slice(start, stop)
    cols: dict[str, np.ndarray] = {"t_ns": res.t_ns[rows]}
    for name, layout in (("joints", res.joints), ("base", res.base)):
        if layout is None:
            continue
        # (n, m) -> (m, n) once, so that every column is contiguous
        meas, pred, resid = (np.empty((len(layout.channels), stop - start)) for _ in range(3))
        m_rows = np.ascontiguousarray(layout.meas[rows], dtype=np.float64)
        r_rows = np.ascontiguousarray(layout.res[rows], dtype=np.float64)
        kernels.columns(m_rows, meas)
        kernels.columns(r_rows, resid)
        kernels.difference_columns(m_rows, r_rows, pred)  # meas - res (residuals.Layout)
        for k, ch in enumerate(layout.channels):
            cols[f"{ch}_meas"], cols[f"{ch}_pred"], cols[f"{ch}_res"] = meas[k], pred[k], resid[k]
        cols[f"valid_{name}"] = layout.valid[rows]
    for f in ev.filters.values():
        out = f.run.outputs(("e", "b"), start, stop)
        e, b = (np.empty((len(f.layout.channels), stop - start)) for _ in range(2))
        kernels.columns(out["e"], e)
        kernels.columns(out["b"], b)
        for k, ch in enumerate(f.layout.channels):
            cols[f"{ch}_ext"] = e[k]
            cols[f"{ch}_bias"] = b[k]
    cols["event"] = ev.mask[rows]
    cols.update({name: col[rows] for name, col in (extra or {}).items()})
    return cols


def arrow_column(x: np.ndarray) -> Any:
    """``pa.array(x, mask=np.isnan(x))`` for float columns, ``pa.array(x)`` for bool and integer
    ones, made from the array's buffers: pa.array imports pandas on its first call (0.6 s on
    this machine, which an analysis does not otherwise need). Zero-copy for the numbers; bools
    and the validity of NaN values are packed to bits, as arrow keeps them."""
    import pyarrow as pa

    if x.dtype.kind not in "bif" or x.ndim != 1:
        raise TypeError(f"no arrow column here for a {x.ndim}-D {x.dtype} array")
    x = np.ascontiguousarray(x)
    n, validity, nulls = x.size, None, 0
    if x.dtype.kind == "f":
        nan = np.isnan(x)
        nulls = int(np.count_nonzero(nan))
        if nulls:
            validity = pa.py_buffer(np.packbits(~nan, bitorder="little"))
    if x.dtype.kind == "b":
        return pa.Array.from_buffers(
            pa.bool_(), n, [None, pa.py_buffer(np.packbits(x, bitorder="little"))]
        )
    return pa.Array.from_buffers(
        pa.from_numpy_dtype(x.dtype), n, [validity, pa.py_buffer(x)], null_count=nulls
    )


class _FollowingDigest:
    """The sha256 of a file that a writer is appending to, taken on a thread from the bytes as
    they reach the file (read back from the page cache; hashlib releases the GIL), so that the
    hashing runs beside the writer instead of inside its writes (an hour's table: 0.9 s for
    1.3 GB). ``finish()``, once the writer has closed the file, reads the rest and gives the
    hex digest."""

    POLL_S = 0.005  # the wait when the thread has caught up with the writer

    def __init__(self, path: Path) -> None:
        self._fd = os.open(path, os.O_RDONLY)
        self._closed = threading.Event()
        self._digest = hashlib.sha256()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._follow, name="sha256", daemon=True)
        self._thread.start()

    def _follow(self) -> None:
        try:
            while True:
                last = self._closed.is_set()  # before the reads: then they reach the end
                while chunk := os.read(self._fd, 1 << 20):
                    self._digest.update(chunk)
                if last:
                    return
                self._closed.wait(self.POLL_S)
        except BaseException as err:  # raised by finish()
            self._error = err

    def finish(self) -> str:
        """The digest of the whole file (call once the writer has closed it)."""
        self._closed.set()
        self._thread.join()
        os.close(self._fd)
        if self._error is not None:
            raise self._error
        return self._digest.hexdigest()


def pandas_schema(cols: dict[str, np.ndarray]) -> Any:
    """The arrow schema ``pa.Schema.from_pandas(pd.DataFrame(cols), preserve_index=False)``
    gives for columns of numpy bool, integer and float dtypes, pandas' metadata included, made
    without importing pandas (0.3 s and 76 MB, which an analysis does not otherwise need)."""
    import importlib.metadata

    import pyarrow as pa

    described = []
    for name, x in cols.items():
        if x.dtype.kind not in "bif":
            raise TypeError(f"column {name!r}: dtype {x.dtype} has no pandas type here")
        kind = "bool" if x.dtype.kind == "b" else str(x.dtype)
        described.append(
            {"name": name, "field_name": name, "pandas_type": kind, "numpy_type": str(x.dtype),
             "metadata": None}
        )  # fmt: skip
    meta = {
        "index_columns": [],
        "column_indexes": [],
        "columns": described,
        "attributes": {},
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": importlib.metadata.version("pandas"),
    }
    fields = [pa.field(name, pa.from_numpy_dtype(x.dtype)) for name, x in cols.items()]
    return pa.schema(fields, metadata={b"pandas": json.dumps(meta).encode()})


def write_residuals(
    path: Path, res: Residuals, ev: EventAnalysis, extra: Mapping[str, Column] | None = None
) -> str:
    """residuals.parquet (columns in the module docstring).

    Written ROW_GROUP rows at a time with pyarrow (snappy, but for the columns of
    PLAIN_SUFFIXES; pandas' schema metadata and NaN as null, as
    ``DataFrame.to_parquet(index=False)`` writes it): no frame of the whole table is
    built, and the filter's outputs are recomputed per row group. No column is
    dictionary-encoded: the float columns do not repeat values, and on the measured ones
    (quantised readings) the dictionary saved 8 % of the file for a fifth of the write (an hour:
    1.3 s). Returns the sha256 hex digest of the file, taken as it is written (an hour's table
    is over a gigabyte).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    M = res.t_ns.size
    head = residuals_table(res, ev, extra, 0, 0)
    schema = pandas_schema(head)

    digests: list[str] = []

    def group(a: int) -> Any:
        cols = residuals_table(res, ev, extra, a, min(a + ROW_GROUP, M))
        return pa.Table.from_arrays([arrow_column(cols[f.name]) for f in schema], schema=schema)

    def write(p: Path) -> None:
        # arrow's own file: the pages go to the file from C++, no bytes object made per page
        with pa.OSFile(str(p), "wb") as sink, ThreadPoolExecutor(1) as pool:
            digest = _FollowingDigest(p)
            try:
                with pq.ParquetWriter(
                    sink,
                    schema,
                    compression=column_compression(schema.names),
                    use_dictionary=False,
                    write_statistics=STATISTICS_COLUMNS,
                ) as writer:
                    # the next row group is made (the filter's outputs recomputed, the
                    # columns transposed: compiled, without the GIL) on a thread while arrow
                    # encodes and writes this one
                    starts = range(0, max(M, 1), ROW_GROUP)
                    upcoming = pool.submit(group, starts[0])
                    for k in range(len(starts)):
                        table = upcoming.result()
                        if k + 1 < len(starts):
                            upcoming = pool.submit(group, starts[k + 1])
                        writer.write_table(table)
                        del table
            except BaseException:
                with contextlib.suppress(OSError):  # the writer's error is the one to report
                    digest.finish()
                raise
        digests.append(digest.finish())

    atomic_write(path, write)
    return digests[-1]
