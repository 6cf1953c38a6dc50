"""Machine-readable outputs: summary.json and residuals.parquet, written atomically.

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

``results.mcap`` (``write_results_mcap``, written by ``ftaudit.ingest.results``) carries the
results as ROS 2 topics to open beside the log in Foxglove or PlotJuggler; header stamp = log
time = the grid time (joint header clock, ns; the F/T clock offset is compensated):

- ``/ftaudit/joints/{expected,residual,external,bias}``: ``sensor_msgs/msg/JointState``, ``name``
  the model's joint names, ``effort`` in N m (position and velocity empty);
- ``/ftaudit/base/{expected,residual,external,bias}``: ``geometry_msgs/msg/WrenchStamped`` in
  the base sensor's frame (``header.frame_id``), N and N m;
- ``/ftaudit/mdf``: ``std_msgs/msg/Float64MultiArray``, minimum detectable EE force (N, worst
  direction, inf where blind) per layout named in ``layout.dim[0].label``, at the evaluated poses
  (at most 2000 along the log);
- ``/ftaudit/events``: ``std_msgs/msg/String``, the summary's event as JSON (plus ``t_start_ns``,
  ``t_end_ns``), published at the event's start;
- ``/ftaudit/in_event``: ``std_msgs/msg/Bool``, the event mask at the first sample and at each
  change.

The per-sample topics have one message per valid sample (``valid_joints`` / ``valid_base``);
invalid samples are not published.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import tempfile
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ftaudit import __version__, kernels
from ftaudit.detect import EventAnalysis
from ftaudit.errors import ConfigError, ReportError
from ftaudit.ingest.results import LayoutResults, Results, write_results
from ftaudit.residuals import Layout, Residuals

if TYPE_CHECKING:
    from ftaudit.pipeline import Analysis


def _temp_beside(folder: Path, name: str) -> Path:
    """A new hidden temporary file ``.<name>.*.tmp`` in folder (created if need be)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=folder)
        os.close(fd)
    except OSError as err:
        raise ReportError(f"cannot write into '{folder}': {err.strerror}") from err
    return Path(tmp)


def atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Write through a temporary file in the same folder, then rename it into place."""
    tmp_path = _temp_beside(path.parent, path.name)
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


MANIFEST = ".ftaudit-outputs.json"  # in each output folder: the files ftaudit wrote there


def confined(folder: Path, name: str) -> Path | None:
    """``folder / name`` when ``name`` is a plain relative path (no absolute path, no ``..``,
    ``.`` or empty component, no NUL) whose resolved place, every symlink followed, is inside
    the resolved folder; else None."""
    if not isinstance(name, str) or not name or "\x00" in name or name.startswith("/"):
        return None
    if any(part in ("", ".", "..") for part in name.split("/")):
        return None
    path = folder / name
    try:
        root, place = folder.resolve(), path.resolve()
    except (OSError, RuntimeError, ValueError):  # a symlink loop, an unreadable component
        return None
    return path if place != root and place.is_relative_to(root) else None


def _log_folder(log: Path) -> Path | None:
    """The folder that is (part of) a log: a folder log itself, or the rosbag2 folder a storage
    file is in; None for a file log in an ordinary folder."""
    if log.is_dir():
        return log.resolve()
    parent = log.resolve().parent
    return parent if (parent / "metadata.yaml").is_file() else None


def refuse_inside_logs(out: Path, logs: Sequence[Path]) -> None:
    """ConfigError (before any work) when the output folder is an input log's folder or lies
    inside one: ftaudit writes nothing into a log."""
    for log in logs:
        try:
            place, folder = out.resolve(), _log_folder(log)
        except (OSError, RuntimeError, ValueError):  # a loop: the reader or writer says so
            continue
        if folder is not None and place.is_relative_to(folder):
            raise ConfigError(
                f"output folder '{out}' is inside the input log '{log}' (its folder "
                f"'{folder}'); ftaudit writes nothing into a log: choose an -o outside it"
            )


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class OutputSet:
    """The files of one run in one folder, written all or nothing.

    Each output is staged to a hidden temporary file beside its place (``stage``); ``commit``
    renames them all into place and records them, with their sha256, in the folder's manifest
    (MANIFEST). Until then the previous outputs stay as they were: an error, an interrupt
    (SIGINT, SIGTERM) or a full disk discards the staged files and changes nothing. A file in
    the way that ftaudit did not write (not in the manifest, or changed since) is refused unless
    ``force``; files of an earlier run that this run does not write again (a report.pdf from an
    earlier ``--pdf``) are removed at commit, so the folder never mixes two runs. Every name
    written, renamed or removed is ``confined`` to the folder: a manifest entry that is not is
    ignored, with a line in ``warnings`` (for the command to show).
    """

    def __init__(self, folder: Path, force: bool = False) -> None:
        self.folder = folder
        self.force = force
        self.warnings: list[str] = []
        self._staged: dict[str, Path] = {}
        self._digests: dict[str, str] = {}  # sha256 that a writer took of what it wrote

    def _manifest(self) -> dict[str, str]:
        """The manifest's names (confined to the folder) and digests; {} when unreadable."""
        path = self.folder / MANIFEST
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return {}
        files = data.get("files", {}) if isinstance(data, dict) else {}
        ours: dict[str, str] = {}
        for name, digest in files.items() if isinstance(files, dict) else ():
            if name != MANIFEST and confined(self.folder, name) is not None:
                ours[name] = str(digest)
                continue
            warning = (
                f"'{path}' lists {name!r}, which is not a file inside '{self.folder}' "
                "(an absolute path, '..', or through a symlink leading out); ignored it"
            )
            if name != MANIFEST and warning not in self.warnings:
                self.warnings.append(warning)
        return ours

    def _place(self, name: str) -> Path:
        """Where output ``name`` goes; ReportError when that is not inside the folder."""
        path = confined(self.folder, name)
        if path is None:
            raise ReportError(
                f"output {name!r} would not be inside '{self.folder}' (an absolute path, '..', "
                "or a symlink there leading out); not writing it: remove the symlink or "
                "choose another -o"
            )
        return path

    def check(self, names: list[str]) -> None:
        """Refuse (ReportError) before any work when a file in the way is not ftaudit's own, or
        an output's place is not inside the folder."""
        if self.folder.exists() and not self.folder.is_dir():
            raise ReportError(f"output folder '{self.folder}' is a file; choose another -o")
        places = {name: self._place(name) for name in names}
        ours = self._manifest()
        if self.force:
            return
        for name, path in places.items():
            if not path.exists():
                continue
            if path.is_dir() or name not in ours or _sha256(path) != ours[name]:
                raise ReportError(
                    f"'{path}' exists and was not written by ftaudit (or was changed since); "
                    "not overwriting it: pass --force or choose another -o"
                )

    def stage(self, name: str, write: Callable[[Path], str | None]) -> None:
        """Write one output to its temporary file (``write(path)``; a writer may return the
        sha256 hex digest of the bytes it wrote, so that commit need not read them again)."""
        self._place(name)
        tmp = _temp_beside(self.folder, name)
        self._staged[name] = tmp
        digest = write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        if isinstance(digest, str):
            self._digests[name] = digest

    def discard(self) -> None:
        """Remove every staged file; the folder is as it was."""
        for tmp in self._staged.values():
            tmp.unlink(missing_ok=True)
        self._staged.clear()
        self._digests.clear()

    def commit(self) -> list[Path]:
        """Rename the staged files into place, drop stale outputs, record the manifest; under
        the folder's lock, so that two runs committing into one folder at once do not mix."""
        with _folder_lock(self.folder):
            return self._commit()

    def _commit(self) -> list[Path]:
        old = self._manifest()
        files = {
            name: self._digests.get(name) or _sha256(tmp) for name, tmp in self._staged.items()
        }
        manifest = json.dumps({"tool": "ftaudit", "files": files}, indent=2) + "\n"
        self.stage(MANIFEST, lambda p: write_text(p, manifest))
        try:
            places = {name: self._place(name) for name in self._staged}  # before any rename
            for name, tmp in self._staged.items():
                os.replace(tmp, places[name])
        except OSError as err:
            self.discard()
            raise ReportError(f"cannot write into '{self.folder}': {err.strerror}") from err
        except ReportError:
            self.discard()
            raise
        written = [self.folder / n for n in self._staged if n != MANIFEST]
        self._staged.clear()
        self._digests.clear()
        for name, digest in old.items():
            stale = confined(self.folder, name)  # again: the folder may have changed since
            if stale is None or name in files or not stale.is_file():
                continue
            if _sha256(stale) == digest:
                stale.unlink()
        return written

    def __enter__(self) -> OutputSet:
        return self

    def __exit__(self, kind: object, err: object, tb: object) -> None:
        if kind is not None:
            self.discard()


LOCK = ".ftaudit-outputs.lock"  # held while a run commits into the folder


@contextlib.contextmanager
def _folder_lock(folder: Path) -> Iterator[None]:
    """An exclusive flock on ``folder/LOCK`` (never through a symlink) while the block runs."""
    try:
        fd = os.open(folder / LOCK, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o666)
    except OSError as err:
        raise ReportError(f"cannot lock '{folder / LOCK}': {err.strerror or err}") from err
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(path: Path, text: str) -> None:
    """Write UTF-8 text (for atomic_write)."""
    path.write_text(text, encoding="utf-8")


def summary_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of summary.json, shipped in the package."""
    text = resources.files("ftaudit").joinpath("schemas/summary.schema.json").read_text("utf-8")
    schema: dict[str, Any] = json.loads(text)
    return schema


def write_summary(path: Path, summary: dict[str, Any]) -> None:
    """summary.json, UTF-8, NaN-free (None where a number is undefined)."""
    text = json.dumps(summary, indent=2, allow_nan=False) + "\n"
    atomic_write(path, lambda p: write_text(p, text))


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


ROW_GROUP = 1 << 17  # rows of residuals.parquet made and written at a time (an hour: 28 groups)


def residuals_table(
    res: Residuals,
    ev: EventAnalysis,
    extra: dict[str, np.ndarray] | None = None,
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
    path: Path, res: Residuals, ev: EventAnalysis, extra: dict[str, np.ndarray] | None = None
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


def _layout_results(lay: Layout | None, ev: EventAnalysis, name: str) -> LayoutResults | None:
    if lay is None:
        return None
    f = ev.filters.get(name)
    out = f.run.outputs(("e", "b")) if f is not None else None
    return LayoutResults(
        names=lay.channels,
        expected=lay.pred,
        residual=lay.res,
        external=out["e"] if out is not None else None,
        bias=out["b"] if out is not None else None,
        valid=lay.valid,
    )


def results_record(a: Analysis) -> Results:
    """The arrays of results.mcap from one analysis (grid clock, channel units)."""
    from ftaudit.summary import event_dict  # at call time: the summary imports the pipeline

    t_ns = a.grid.t_ns
    ev = a.events
    det = a.detectability
    layouts = tuple(det.mdf)
    mdf = np.column_stack([det.mdf[k] for k in layouts]) if layouts else np.empty((0, 0))
    posed = a.grid.valid[det.idx] if layouts else np.zeros(0, dtype=bool)
    texts = tuple(
        json.dumps(
            {**event_dict(e), "t_start_ns": int(t_ns[e.start]), "t_end_ns": int(t_ns[e.end])},
            allow_nan=False,
        )
        for e in ev.events
    )
    inputs = {f"input_{k}": f"{i.path} sha256:{i.sha256}" for k, i in enumerate(a.inputs)}
    return Results(
        t_ns=t_ns,
        joints=_layout_results(a.residuals.joints, ev, "joints"),
        base=_layout_results(a.residuals.base, ev, "base"),
        base_frame=a.base_frame or "",
        mdf_layouts=layouts,
        mdf_t_ns=t_ns[det.idx[posed]] if layouts else np.empty(0, dtype=np.int64),
        mdf_N=mdf[posed],
        event_t_ns=np.array([t_ns[e.start] for e in ev.events], dtype=np.int64),
        event_json=texts,
        in_event=ev.mask,
        metadata={
            "ftaudit_version": __version__,
            **inputs,
            "joint_topic": a.joint_topic,
            "base_topic": a.base_topic or "",
            "clock": "header stamp = log time = grid time (joint header clock, ns)",
        },
    )


def write_results_mcap(a: Analysis, path: Path) -> None:
    """results.mcap: the analysis as ROS 2 topics (module docstring), written atomically."""
    results = results_record(a)
    atomic_write(path, lambda p: write_results(p, results))
