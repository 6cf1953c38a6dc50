"""The report's first figures, rendered while the analysis goes on.

The figures of the motion and the residuals need nothing after the residuals stage; the filter
and study stages that follow leave a core idle part of the time. ``EarlyFigures`` renders those
figures there, in a process at idle priority, instead of beside the other figures and the tables
at the end. This module imports neither matplotlib nor the report (0.4 s): the thread that hands
the figures over imports the report while the filter stage runs, and the worker imports what
it draws.
"""

from __future__ import annotations

import multiprocessing as mp
import threading
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from typing import TYPE_CHECKING, Any

from ftaudit.report.jobs import forking, idle_priority

if TYPE_CHECKING:
    from ftaudit.align import JointGrid
    from ftaudit.model import RobotModel
    from ftaudit.report.jobs import FigureJob, Rendered
    from ftaudit.residuals import Residuals


def _serve(conn: Connection) -> None:
    """The worker: waits for the jobs, renders every one, then sends each job's key and figure
    (or the exception it raised) back, all at the end: sent as each was done, a figure larger
    than the pipe's buffer would hold the worker until the parent reads, after the analysis."""
    idle_priority()
    try:
        jobs: list[FigureJob] | None = conn.recv()
    except EOFError:
        return
    done: list[tuple[str, Rendered | None, Exception | None]] = []
    for key, render in jobs or []:
        try:
            done.append((key, render(), None))
        except Exception as err:  # the parent raises it
            done.append((key, None, err))
    for item in done:
        conn.send(item)
    conn.close()


class EarlyFigures:
    """The figures of the motion and the residuals (``jobs.spine_jobs``), rendered at idle
    priority while the analysis goes on.

    Entering the context forks the worker, while the process is small: forked later, from a
    process holding the log's arrays, every page the analysis then wrote was copied (an hour:
    the filter stage 4.8 -> 6.0 s with a worker that did nothing). ``start`` (the hook
    ``pipeline.analyze(on_residuals=...)`` calls) decimates the series on a thread of this
    process (the compiled decimation releases the GIL) and sends them; ``jobs.figures(a,
    early=...)`` takes the figures (waiting for what is left) and renders the rest. Nothing
    forks with one CPU or without fork. Leaving the context ends the worker (killed if it is
    still at work: the run failed or was interrupted)."""

    def __init__(self, workers: int | None = None) -> None:
        self._enabled = forking(workers, 2) > 0
        self._proc: BaseProcess | None = None
        self._conn: Connection | None = None
        self._thread: threading.Thread | None = None
        self._failed: list[BaseException] = []
        self._keys: list[str] = []
        self._done: dict[str, Any] = {}

    def __enter__(self) -> EarlyFigures:
        if self._enabled and self._proc is None:
            ctx = mp.get_context("fork")
            self._conn, child = ctx.Pipe()
            self._proc = ctx.Process(target=_serve, args=(child,), daemon=True)
            self._proc.start()
            child.close()
        return self

    def start(self, grid: JointGrid, robot: RobotModel, res: Residuals) -> None:
        """Decimate the spine's series and hand them to the worker, on a thread (once; no-op
        outside the context or when not enabled)."""
        if self._conn is None or self._thread is not None:
            return
        conn = self._conn

        def send() -> None:
            try:
                from ftaudit.report.jobs import spine_jobs  # here, beside the filter stage

                jobs = spine_jobs(grid, robot.joint_names, res, decimated=True)
                self._keys = [key for key, _ in jobs]
                conn.send(jobs)
            except BaseException as err:  # raised by result()
                self._failed.append(err)

        self._thread = threading.Thread(target=send, name="early figures", daemon=True)
        self._thread.start()

    def keys(self) -> set[str]:
        """The jobs handed to the worker (once the thread has handed them)."""
        if self._thread is not None:
            self._thread.join()
        return set(self._keys)

    def result(self, key: str) -> Rendered:
        """The rendered figure of job ``key`` (waiting for it)."""
        assert self._conn is not None and self._thread is not None
        self._thread.join()
        if self._failed:
            raise self._failed[0]
        assert key in self._keys
        while key not in self._done:
            try:
                got, rendered, err = self._conn.recv()
            except EOFError as eof:
                raise RuntimeError(f"the early figure worker ended before figure {key!r}") from eof
            if err is not None:
                raise err
            self._done[got] = rendered
        rendered_figure: Rendered = self._done[key]
        return rendered_figure

    def __exit__(self, *exc: object) -> None:
        if self._proc is not None:
            if len(self._done) < len(self._keys) or not self._keys:
                self._proc.kill()
            self._proc.join()
            self._proc = None
        if self._thread is not None:
            self._thread.join()  # a send to the killed worker fails at once
        if self._conn is not None:
            self._conn.close()
            self._conn = None
