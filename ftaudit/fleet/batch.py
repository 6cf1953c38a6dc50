"""Fleet batch: one analysis per log, in parallel on local processes or a Ray cluster, resumable.

Every log goes through the same path as ``ftaudit analyze`` (``pipeline.analysis_of``, which
takes a long log in time blocks; ``summary.summary`` and ``write_analysis``, which the analyze
command calls too) into a folder named by the sha256 of its input::

    fleet-dir/
      logs/<sha256>/           one folder per input
        summary.json           what ``ftaudit analyze`` writes (report.html unless --no-report)
        residuals.parquet
        report.html
        batch.json             the log's path, cell id and cell file (schema ftaudit.batch-log/1)
        .ftaudit-outputs.json  the manifest (names, sha256) of the files above
        error.json             when the log's last analysis failed: message and exit code
      fleet.parquet, fleet.html   the fleet table and report (``ftaudit.fleet``)

The key of a file is the sha256 of its bytes (summary.json's ``inputs[0].sha256``); that of a
rosbag2 folder is the sha256 of the lines ``<relative path> <sha256>`` of its files, sorted. A
log is done when its folder's manifest lists every output the run asks for and its summary.json
holds the configuration the run resolves for it (a changed cell file redoes its logs) and is one
the fleet table can read (``summary_problem``: this schema, every section it reads); a rerun
skips done logs and retries failed ones. Outputs are written all or nothing (OutputSet),
so a run that is interrupted or killed leaves every finished log finished and the others absent;
a failing log is recorded in its error.json and the others go on.

Workers hash, check and analyse a log themselves, so the driver reads no log: on a Ray cluster
the logs and the fleet folder must be on a file system every node sees, with ftaudit installed
on every node.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import fcntl
import hashlib
import json
import logging
import multiprocessing as mp
import os
import socket
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ftaudit import __version__, safe_read
from ftaudit.errors import ConfigError, FtauditError, InputError, ReportError
from ftaudit.records import SCANNED_SUFFIXES

if TYPE_CHECKING:
    from ftaudit.config import CellConfig

LOG_SCHEMA = "ftaudit.batch-log/1"
ERROR_SCHEMA = "ftaudit.batch-error/1"
CELL_FILE = "cell.toml"  # the cell file beside a log, used when --cell is not given
RAY_HINT = "pip install 'ftaudit[ray]'"


class Status(enum.Enum):
    """What became of one log in a batch run."""

    ANALYSED = "analysed"
    SKIPPED = "skipped"  # done by an earlier run with the same configuration
    FAILED = "failed"


@dataclass(frozen=True)
class Job:
    """One log to analyse: its path (as given), cell id, cell file and the run's options."""

    path: str
    cell: str
    config: str | None  # the cell file (--cell, or cell.toml beside the log); None: defaults
    robot: str | None  # --robot override
    fleet_dir: str
    report: bool  # also write report.html


@dataclass(frozen=True)
class Outcome:
    """The result of one job: status, key, error message and exit code when it failed."""

    path: str
    cell: str
    status: Status
    sha256: str | None = None
    error: str | None = None
    exit_code: int | None = None
    seconds: float = 0.0
    warnings: tuple[str, ...] = ()  # about the log's folder (OutputSet.warnings)

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON data (``--json``)."""
        return {**dataclasses.asdict(self), "status": self.status.value}


def log_key(path: Path) -> str:
    """The sha256 key of a log: of its bytes, or for a folder of the lines
    ``<relative path> <sha256>`` of its files sorted by path."""
    try:
        if not path.is_dir():
            return safe_read.sha256_file(path)
        lines = [
            f"{f.relative_to(path).as_posix()} {safe_read.sha256_file(f)}\n"
            for f in sorted(p for p in path.rglob("*") if p.is_file())
        ]
    except OSError as err:
        raise InputError(f"cannot read '{path}': {err.strerror or err}") from err
    return hashlib.sha256("".join(lines).encode("utf-8")).hexdigest()


def log_folder(fleet_dir: Path, sha256: str) -> Path:
    """Where the outputs of the log with key ``sha256`` live; ReportError when that place is
    not inside the fleet folder (a symlink there leading out)."""
    from ftaudit.outputs import confined

    folder = confined(fleet_dir, f"logs/{sha256}")
    if folder is None:
        raise ReportError(
            f"'{fleet_dir / 'logs' / sha256}' is not inside the fleet folder '{fleet_dir}' (a "
            "symlink there leading out); not writing there: remove it or choose another -o"
        )
    return folder


def analyze_command(job: Job, folder: Path) -> list[str]:
    """The ``ftaudit analyze`` command line that gives the same summary.json as the job."""
    argv = ["ftaudit", "analyze", job.path]
    argv += ["--config", job.config] if job.config else []
    argv += ["--robot", job.robot] if job.robot else []
    return [*argv, "--out", str(folder)]


def _config(job: Job) -> CellConfig:
    from ftaudit.config import load_config, with_overrides

    cfg = load_config(Path(job.config) if job.config else None)
    return with_overrides(cfg, robot=job.robot)


def _config_data(cfg: CellConfig) -> Any:
    """The configuration as summary.json holds it (JSON round trip)."""
    return json.loads(json.dumps(cfg.as_dict()))


def _is_done(folder: Path, names: list[str], cfg: CellConfig) -> bool:
    """The folder holds every output ``names`` of an analysis with configuration ``cfg``, in a
    summary.json the fleet can read (``outputs.summary_problem``)."""
    from ftaudit.outputs import MANIFEST, summary_problem

    try:
        manifest = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
        files = manifest.get("files", {})
        if not all(n in files and (folder / n).is_file() for n in [*names, "batch.json"]):
            return False
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError, AttributeError):
        return False
    if not isinstance(summary, dict) or summary_problem(summary) is not None:
        return False
    return bool(summary.get("config") == _config_data(cfg))


@contextlib.contextmanager
def _locked(folder: Path) -> Iterator[bool]:
    """An exclusive lock on the folder (False when another worker holds it: the same bytes at
    another path); the kernel releases it when a worker dies."""
    fd = os.open(folder / ".lock", os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            yield False
            return
        yield True
    finally:
        os.close(fd)


def _record_error(
    folder: Path, job: Job, sha: str, message: str, code: int, tb: str | None
) -> None:
    from ftaudit.outputs import atomic_write, write_text

    info = {
        "schema": ERROR_SCHEMA,
        "log": job.path,
        "sha256": sha,
        "cell": job.cell,
        "config": job.config,
        "error": message,
        "exit_code": code,
        "traceback": tb,
        "ftaudit_version": __version__,
        "time_ns": time.time_ns(),
    }
    atomic_write(folder / "error.json", lambda p: write_text(p, json.dumps(info, indent=2) + "\n"))


def run_job(job: Job) -> Outcome:
    """Hash, check and analyse one log into its folder; never raises for a failing log (its
    error goes to error.json and into the outcome)."""
    from ftaudit.outputs import analysis_outputs, write_analysis

    t = time.perf_counter()

    def outcome(
        status: Status,
        sha: str | None,
        err: str | None = None,
        code: int | None = None,
        warnings: Sequence[str] = (),
    ) -> Outcome:
        seconds = time.perf_counter() - t
        return Outcome(job.path, job.cell, status, sha, err, code, seconds, tuple(warnings))

    try:
        sha = log_key(Path(job.path))
    except FtauditError as err:
        return outcome(Status.FAILED, None, str(err), err.exit_code)
    try:
        folder = log_folder(Path(job.fleet_dir), sha)
    except FtauditError as err:
        return outcome(Status.FAILED, sha, str(err), err.exit_code)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        return outcome(Status.FAILED, sha, f"cannot write into '{folder}': {err.strerror}", 6)
    with _locked(folder) as mine:
        if not mine:
            return outcome(Status.SKIPPED, sha)
        try:
            cfg = _config(job)
            names = analysis_outputs(report=job.report)
            if _is_done(folder, names, cfg):
                (folder / "error.json").unlink(missing_ok=True)
                return outcome(Status.SKIPPED, sha)
            for stale in folder.glob(".*.tmp"):  # staged by a worker that was killed
                stale.unlink(missing_ok=True)
            from ftaudit import pipeline  # after the check: skipping stays light
            from ftaudit import summary as summaries
            from ftaudit.outputs import OutputSet

            log = Path(job.path)
            notes: list[str] = []  # a long log the blocks do not take: analysed whole
            outputs = OutputSet(folder, force=True)  # the folder is the batch's own
            with pipeline.analysis_of(log, cfg, pipeline.wants_blocks(log),
                                      warn=notes.append) as result:  # fmt: skip
                summary = summaries.summary(result, argv=analyze_command(job, folder))
                info = {
                    "schema": LOG_SCHEMA,
                    "log": job.path,
                    "sha256": sha,
                    "cell": job.cell,
                    "config": job.config,
                }
                write_analysis(
                    outputs,
                    result,
                    summary,
                    report_html=job.report,
                    extra={"batch.json": json.dumps(info, indent=2) + "\n"},
                )
            (folder / "error.json").unlink(missing_ok=True)
            return outcome(Status.ANALYSED, sha, warnings=notes + outputs.warnings)
        except FtauditError as err:
            _record_error(folder, job, sha, str(err), err.exit_code, None)
            return outcome(Status.FAILED, sha, str(err), err.exit_code)
        except Exception as err:  # a bug: recorded with its traceback, and the others go on
            message = f"{type(err).__name__}: {err}"
            _record_error(folder, job, sha, message, 1, traceback.format_exc())
            return outcome(Status.FAILED, sha, message, 1)


def find_logs(paths: Sequence[Path], exclude: Path | None = None) -> list[Path]:
    """The logs named by ``paths``: a file is a log; a rosbag2 folder (metadata.yaml) is a log;
    another folder is searched for .bag and .mcap files and rosbag2 folders (hidden entries and
    ``exclude`` left out). The same file named twice counts once."""
    seen: set[Path] = set()
    out: list[Path] = []
    skip = exclude.resolve() if exclude is not None else None

    def add(p: Path) -> None:
        key = p.resolve()
        if key not in seen:
            seen.add(key)
            out.append(p)

    def scan(folder: Path) -> None:
        for entry in sorted(folder.iterdir()):
            if entry.name.startswith(".") or entry.resolve() == skip:
                continue
            if entry.is_dir():
                if (entry / "metadata.yaml").is_file():
                    add(entry)
                else:
                    scan(entry)
            elif entry.suffix.lower() in SCANNED_SUFFIXES and entry.is_file():
                add(entry)

    for p in paths:
        if p.is_dir() and not (p / "metadata.yaml").is_file():
            scan(p)
        else:
            add(p)  # a missing path fails as its own job, with the reader's message
    return out


def cell_of(log: Path, cell_id: str | None = None) -> str:
    """The cell id of a log: its cell file's ``[cell] id``, else the name of its folder as the
    path is given (a symlink's own folder, not its target's: the user's organisation)."""
    return cell_id or _as_given(log).parent.name or "-"


def _as_given(path: Path) -> Path:
    """``path`` absolute and without ``..``, symlinks not followed."""
    return Path(os.path.abspath(path))


def _cell_file_beside(log: Path) -> Path | None:
    """cell.toml in the log's folder as given, else in its symlink target's folder."""
    for folder in (_as_given(log).parent, log.resolve().parent):
        if (folder / CELL_FILE).is_file():
            return folder / CELL_FILE
    return None


def make_jobs(
    logs: Sequence[Path], fleet_dir: Path, cell_file: Path | None, robot: str | None, report: bool
) -> list[Job]:
    """One job per log; the cell file is ``cell_file``, else cell.toml beside the log if any
    (each read here for its ``[cell] id``; a bad one beside a log fails that log's job)."""
    from ftaudit.config import load_config

    ids: dict[Path, str | None] = {}
    jobs = []
    for log in logs:
        config = cell_file if cell_file is not None else _cell_file_beside(log)
        if config is not None and config not in ids:
            try:
                ids[config] = load_config(config).cell_id
            except ConfigError:  # the job reports it, in the analysis's words
                ids[config] = None
        jobs.append(
            Job(
                path=str(log),
                cell=cell_of(log, ids.get(config) if config is not None else None),
                config=str(config) if config is not None else None,
                robot=robot,
                fleet_dir=str(fleet_dir),
                report=report,
            )
        )
    return jobs


OnOutcome = Callable[[Outcome], None]


def run_local(jobs: Sequence[Job], workers: int, on_outcome: OnOutcome) -> None:
    """Run the jobs on ``workers`` local processes (spawned; ``workers=1``: here, in order).

    At most ``workers`` jobs are in flight. A worker that dies (killed, out of memory) breaks
    the pool: the jobs in flight are recorded as failed (which one died cannot be told; a rerun
    retries them) and a new pool takes the rest. On an interrupt the workers are terminated;
    what they had staged is discarded by the next run."""
    if workers <= 1:
        for job in jobs:
            on_outcome(run_job(job))
        return
    queue = list(reversed(jobs))
    while queue:
        pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"))
        pending: dict[Future[Outcome], Job] = {}
        broken = False
        try:
            while queue or pending:
                while queue and len(pending) < workers and not broken:
                    job = queue.pop()
                    pending[pool.submit(run_job, job)] = job
                if not pending:
                    break
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    job = pending.pop(fut)
                    try:
                        on_outcome(fut.result())
                    except BrokenProcessPool:
                        broken = True
                        on_outcome(
                            Outcome(
                                job.path,
                                job.cell,
                                Status.FAILED,
                                error="the worker process died (killed, or out of memory) while "
                                "this log or one beside it was analysed; rerun to retry",
                                exit_code=1,
                            )
                        )
                if broken and not pending:
                    break
        except BaseException:
            for proc in list(getattr(pool, "_processes", {}).values()):
                proc.terminate()
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=True)


def run_ray(jobs: Sequence[Job], address: str, workers: int | None, on_outcome: OnOutcome) -> None:
    """Run the jobs as Ray tasks (one CPU each): on the cluster at ``address`` ('auto': the one
    this machine belongs to), on a new local instance with ``address='local'`` (``workers``
    CPUs), or on the instance this process already started (``ray.init`` before)."""
    try:
        import ray
    except ImportError as err:
        raise ConfigError(f"--ray needs Ray, which is not installed: {RAY_HINT}") from err
    started = False
    if not ray.is_initialized():
        options: dict[str, Any] = {
            "log_to_driver": False,
            "logging_level": logging.WARNING,
            "include_dashboard": False,
        }
        try:
            if address == "local":
                ray.init(num_cpus=workers, **options)
            else:
                ray.init(address=address, **options)
        except (ConnectionError, RuntimeError, ValueError) as err:
            raise ConfigError(
                f"--ray {address}: cannot connect to a Ray cluster ({err}); start one with "
                "'ray start --head', or pass --ray local for a local instance"
            ) from err
        started = True
    try:
        task = ray.remote(num_cpus=1)(run_job)
        slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
        queue = list(reversed(jobs))
        pending: dict[Any, Job] = {}
        while queue or pending:
            while queue and len(pending) < 2 * slots:
                job = queue.pop()
                pending[task.remote(job)] = job
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                job = pending.pop(ref)
                try:
                    on_outcome(ray.get(ref))
                except ray.exceptions.RayError as err:  # the task's worker or node was lost
                    on_outcome(
                        Outcome(job.path, job.cell, Status.FAILED, error=f"Ray: {err}", exit_code=1)
                    )
    finally:
        if started:
            ray.shutdown()


def default_workers() -> int:
    """The CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


@dataclass(frozen=True)
class BatchResult:
    """A batch run: the outcome of every log, and the fleet outputs written at its end."""

    fleet_dir: Path
    outcomes: tuple[Outcome, ...]
    written: tuple[Path, ...]  # fleet.parquet, fleet.html
    logs_in_table: int
    flags: tuple[Any, ...]  # fleet.Flag
    warnings: tuple[str, ...] = ()  # about the fleet folder and the logs' folders

    def count(self, status: Status) -> int:
        """How many logs of this run ended in ``status``."""
        return sum(o.status is status for o in self.outcomes)


RAY_CONNECT_S = 5.0  # how long an explicit --ray HOST:PORT may take to answer


def ray_endpoint(address: str) -> tuple[str, int] | None:
    """The host and port of an explicit cluster address (``HOST:PORT``, ``ray://HOST:PORT``,
    ``[IPv6]:PORT``); None for ``auto``, ``local`` and other forms Ray resolves itself."""
    rest = address.removeprefix("ray://")
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit() or not host:
        return None
    return host.removeprefix("[").removesuffix("]"), int(port)


def require_ray(address: str = "auto") -> None:
    """ConfigError (exit 2) naming the extra when Ray is not importable, and naming the address
    when nothing answers at an explicit ``HOST:PORT`` within RAY_CONNECT_S (``ray.init`` would
    retry it for minutes)."""
    try:
        import ray  # noqa: F401
    except ImportError as err:
        raise ConfigError(f"--ray needs Ray, which is not installed: {RAY_HINT}") from err
    endpoint = ray_endpoint(address)
    if endpoint is None:
        return
    try:
        socket.create_connection(endpoint, timeout=RAY_CONNECT_S).close()
    except OSError as err:
        raise ConfigError(
            f"--ray {address}: nothing answers at {endpoint[0]} port {endpoint[1]} "
            f"({err.strerror or err}); start a cluster there with 'ray start --head', or pass "
            "--ray local for a local instance"
        ) from err


def run_batch(
    paths: Sequence[Path],
    fleet_dir: Path,
    *,
    cell_file: Path | None = None,
    robot: str | None = None,
    workers: int | None = None,
    ray_address: str | None = None,
    report: bool = True,
    force: bool = False,
    progress: Callable[[str], None] | None = None,
) -> BatchResult:
    """Analyse every log of ``paths`` into ``fleet_dir`` (skipping those done before), then
    write the fleet table and report over every log the folder holds."""
    from ftaudit.config import load_config
    from ftaudit.fleet.page import write_fleet
    from ftaudit.fleet.table import OUTPUTS, load_fleet
    from ftaudit.outputs import OutputSet, refuse_inside_logs

    say = progress or (lambda _s: None)
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be at least 1, found {workers}")
    if ray_address is not None:
        require_ray(ray_address)  # before any work
    if cell_file is not None:
        load_config(cell_file)  # a bad --cell fails here, before any work
    logs = find_logs(paths, exclude=fleet_dir)
    if not logs:
        raise InputError(
            f"no logs in {[str(p) for p in paths]}: a folder is searched for .bag and .mcap "
            "files and rosbag2 folders; name .csv/.parquet tables one by one"
        )
    refuse_inside_logs(fleet_dir, logs)
    outputs = OutputSet(fleet_dir, force)
    outputs.check(list(OUTPUTS))
    jobs = make_jobs(logs, fleet_dir, cell_file, robot, report)
    outcomes: list[Outcome] = []
    say(f"analysing {len(jobs)} logs")

    def on_outcome(o: Outcome) -> None:
        outcomes.append(o)
        say(f"{len(outcomes)}/{len(jobs)} {o.status.value} {Path(o.path).name}")

    if ray_address is not None:
        run_ray(jobs, ray_address, workers, on_outcome)
    else:
        run_local(jobs, min(workers or default_workers(), len(jobs)), on_outcome)
    order = {job.path: i for i, job in enumerate(jobs)}
    outcomes.sort(key=lambda o: order[o.path])  # in the order of the inputs, not of completion
    say("fleet table and report")
    fl = load_fleet(fleet_dir)
    written = write_fleet(outputs, fl)
    warnings = [f"{o.path}: {w}" for o in outcomes for w in o.warnings] + outputs.warnings
    return BatchResult(
        fleet_dir, tuple(outcomes), tuple(written), len(fl.table), fl.flags, tuple(warnings)
    )
