"""Command line: parses arguments, calls the pipeline, turns FtauditError into one line + exit code.

Exit codes: 0 success; 1 other ftaudit error; 2 bad usage or cell file; 3 unreadable, empty or
unsuitable log (missing topic); 4 robot model problem (unknown robot, joint names that do not
match); 5 the data cannot support the analysis; 6 an output cannot be written (or would overwrite
a file ftaudit did not write); 130 interrupted (SIGINT, SIGTERM).
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import functools
import json
import math
import shutil
import signal
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from ftaudit import __version__
from ftaudit.errors import ConfigError, FtauditError
from ftaudit.text import printable

app = typer.Typer(
    name="ftaudit",
    help="Audit force/torque collision detection of a cobot from its logs "
    "(ROS 1 bags, ROS 2 bags, MCAP, CSV/Parquet).",
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help as written: "[ray]", "[Hz]" are text, not rich markup
)

F = TypeVar("F", bound=Callable[..., Any])
INTERRUPTED = 130  # exit code after SIGINT or SIGTERM (128 + SIGINT)

ConfigOption = Annotated[Path | None, typer.Option("--config", "-c", help="Cell file (TOML)")]
RobotOption = Annotated[
    str | None,
    typer.Option(help="Built-in robot name, a URDF file, a DH table (.toml), or 'log'"),
]


def _echo(line: str, err: bool = False) -> None:
    """Print one line of text (not JSON) with the control characters of names from a log or a
    cell file (a topic named with a terminal escape) shown escaped, never sent raw."""
    typer.echo(printable(line), err=err)


def _guard(fn: F) -> F:
    """Known errors become one line on stderr and the error class's exit code."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except FtauditError as err:
            _echo(f"ftaudit: error: {err}", err=True)
            raise typer.Exit(err.exit_code) from None
        except KeyboardInterrupt:
            _echo("ftaudit: interrupted; earlier outputs are left as they were", err=True)
            raise typer.Exit(INTERRUPTED) from None

    return wrapper  # type: ignore[return-value]


@contextlib.contextmanager
def _progress(quiet: bool, steps: int) -> Iterator[Callable[..., None]]:
    """A progress bar on stderr over ``steps`` stages, each call starting the next one (with
    ``advance=False``, a step within the stage, named in its place); it steps aside (a no-op)
    with --quiet, --json or when stderr is not a terminal."""
    if quiet or not _stderr_is_terminal():
        yield lambda _msg, advance=True: None
        return
    from rich.console import Console
    from rich.markup import escape
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(
        TextColumn("ftaudit: {task.description:<44}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(),
        console=Console(stderr=True),
        transient=True,
    )
    task = bar.add_task("starting", total=steps)
    started = False

    def say(msg: str, advance: bool = True) -> None:
        nonlocal started
        if started and advance:
            bar.advance(task)
        started = True
        bar.update(task, description=escape(printable(msg)[:44]))  # a name's "[red]" as text

    with bar:
        yield say


def _stderr_is_terminal() -> bool:
    return sys.stderr.isatty()


def _announce_compiling(quiet: bool) -> None:
    """One line on stderr before the first analysis of an install compiles the kernels (numba's
    on-disk cache is empty or stale), which takes a while without a word otherwise; like the
    progress bar, only when stderr is a terminal (an error stays the only line of a pipe)."""
    from ftaudit import kernels, pipeline  # noqa: F401  (pipeline imports the stages' kernels)

    if not quiet and _stderr_is_terminal() and kernels.cache_is_cold():
        _echo(f"ftaudit: {COMPILING}", err=True)


COMPILING = "compiling kernels (first run only, about half a minute)"


@app.command()
@_guard
def inspect(
    log: Annotated[
        Path, typer.Argument(help="Log: .bag, .mcap, .db3, rosbag2 folder, .csv, .parquet")
    ],
    as_json: Annotated[bool, typer.Option("--json", help="Print a JSON object")] = False,
    quiet: Annotated[
        bool, typer.Option("--quiet", "-q", help="Print nothing; the exit code says if it reads")
    ] = False,
) -> None:
    """List the topics of a log: types, counts, rates, time span, the fields of the joint and
    wrench topics, the robot in /robot_description, and the topics and model analyze would use.

    The rate is 1 / the median period of the log-time stamps (a topic in bursts: its count over
    the log's duration, marked ~). Only the first messages of each decoded topic are read.

    \b
    Example: ftaudit inspect datasets/demo.mcap --json
    """
    from ftaudit import overview

    out, _, _ = overview.overview(log)
    if as_json:
        typer.echo(json.dumps(out, indent=2))
        return
    if quiet:
        return
    for line in overview.lines(out):
        _echo(line)


@app.command()
@_guard
def init(
    log: Annotated[Path, typer.Argument(help="Log to write the cell file for")],
    robot: Annotated[
        str | None,
        typer.Option(
            help="Built-in robot name, a URDF file or a DH table (.toml); default: the log's "
            "/robot_description, else the built-in with the log's joint names"
        ),
    ] = None,
    out: Annotated[Path, typer.Option("--out", "-o", help="Cell file to write")] = Path(
        "cell.toml"
    ),
    force: Annotated[bool, typer.Option("--force", help="Overwrite the cell file")] = False,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print the choices and the path as JSON")
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print nothing on success")] = False,
) -> None:
    """Write a complete, commented cell file (TOML) from what the log holds: its topics and
    rates, the joint and wrench topics, the robot model with the joint names matched against
    it (unpublished joints beyond the published ones locked), the frame ids, the sensor pose to
    fill in, and every other key with its default. Refuses an existing file without --force
    (exit 6).

    \b
    Example: ftaudit init datasets/demo.mcap -o cell.toml --force
    """
    from ftaudit import cellfile, choices

    made = cellfile.write_cell_file(log, out, robot=robot, force=force)
    c = made.choices
    if as_json:
        info = {"path": str(out), "log": str(log), "robot_from": made.picked,
                **choices.choices_dict(c)}  # fmt: skip
        typer.echo(json.dumps(info, indent=2))
        return
    if quiet:
        return
    _echo(f"wrote {out}: robot {c.robot.name} ({made.picked}), joints {c.joints.topic}, "
          f"base {c.base.topic or '-'}")  # fmt: skip
    if c.robot.match.locked:
        _echo(f"  locked (not in the log): {list(c.robot.match.locked)}")
    if c.robot.match.missing_in_log:
        _echo(f"  model joints the log lacks: {list(c.robot.match.missing_in_log)}")
    if c.base.topic is not None:
        _echo("  fill in [sensors.base] xyz and rpy: the sensor's pose")
    _echo(f"next: edit {out}, then: ftaudit analyze {log} -c {out}")


class BlocksMode(enum.StrEnum):
    """Whether ``analyze`` reads a log in time blocks."""

    AUTO = "auto"
    ON = "on"
    OFF = "off"


# over 80 lines: 50 of them are the command's options (typer reads them from the signature)
@app.command()
@_guard
def analyze(
    log: Annotated[Path, typer.Argument(help="Log to analyse")],
    config: ConfigOption = None,
    robot: RobotOption = None,
    joint_topic: Annotated[
        str | None,
        typer.Option(help="JointState topic (or a vendor state topic: Franka, Kinova, iiwa_stack)"),
    ] = None,
    base_topic: Annotated[str | None, typer.Option(help="Base F/T wrench topic")] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            "-o",
            help="Output folder (default: reports/NAME, NAME the log's file name "
            "up to its first dot, under the current folder)",
        ),
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print nothing on success")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON")] = False,
    pdf: Annotated[bool, typer.Option("--pdf", help="Also write report.pdf (A4, paged)")] = False,
    export_mcap: Annotated[
        bool,
        typer.Option(
            "--export-mcap", help="Also write results.mcap (ROS 2 topics for Foxglove/PlotJuggler)"
        ),
    ] = False,
    force: Annotated[
        bool, typer.Option("--force", help="Overwrite output files ftaudit did not write")
    ] = False,
    model_dir: Annotated[
        Path | None,
        typer.Option(
            "--model", help="Folder written by 'ftaudit identify' (model.toml or payload.toml)"
        ),
    ] = None,
    no_report: Annotated[
        bool, typer.Option("--no-report", help="Write no report.html (faster)")
    ] = False,
    start: Annotated[
        float | None,
        typer.Option(
            help="Analyse from START s after the log's first message (log time); the outputs' "
            "times then count from START"
        ),
    ] = None,
    end: Annotated[
        float | None,
        typer.Option(help="Analyse up to END s after the log's first message (log time)"),
    ] = None,
    blocks: Annotated[
        BlocksMode,
        typer.Option(
            "--blocks",
            help="Time blocks: 'auto' analyses a log of more than 3.6 M joint-state and wrench "
            "messages (half an hour at 1 kHz) in blocks (memory bounded, the same results; "
            "scratch files on disk), 'on' always, 'off' never",
        ),
    ] = BlocksMode.AUTO,
    block_s: Annotated[
        float, typer.Option("--block-s", help="Length of a time block (s)", min=1.0)
    ] = 60.0,
    scratch: Annotated[
        Path | None,
        typer.Option(
            help="Folder for the time blocks' scratch files, up to 2.5 GB per hour of a 1 kHz log "
            "(default: the system's temporary folder)"
        ),
    ] = None,
) -> None:
    """Expected torques and base wrench, residuals (docs/method.md §4), summary.json,
    residuals.parquet and report.html.

    \b
    Example: ftaudit analyze datasets/demo.mcap -o reports/demo
    Example: ftaudit analyze datasets/demo.mcap --start 4 --end 9 -o reports/demo-4-9
    Example: ftaudit analyze datasets/demo.mcap --blocks on --scratch /tmp -o reports/demo
    """
    from ftaudit import pipeline
    from ftaudit import summary as summaries
    from ftaudit.config import load_config, with_overrides
    from ftaudit.outputs import OutputSet, analysis_outputs, refuse_inside_logs, write_analysis

    out_dir = out if out is not None else Path("reports") / _stem(log)
    refuse_inside_logs(out_dir, [log])
    cfg = with_overrides(
        load_config(config), robot=robot, joint_topic=joint_topic, base_topic=base_topic
    )
    if model_dir is not None:
        cfg = _with_identified(cfg, model_dir)
    outputs = OutputSet(out_dir, force)
    report = not no_report
    names = analysis_outputs(report=report, pdf=pdf, export_mcap=export_mcap)
    in_blocks = _in_blocks(log, blocks, (start, end), export_mcap)
    outputs.check(names)  # before the work
    _announce_compiling(quiet)
    steps = pipeline.BLOCK_STEPS if in_blocks else pipeline.ANALYZE_STEPS
    with _progress(quiet or as_json, steps) as say:
        made: contextlib.AbstractContextManager[Any]
        if in_blocks:
            made = pipeline.analysis_of(log, cfg, True, fall_back=blocks is BlocksMode.AUTO,
                                        scratch=scratch, block_s=block_s, progress=say,
                                        warn=lambda line: _warn([line]),
                                        detail=lambda m: say(m, advance=False))  # fmt: skip
        else:
            made = contextlib.nullcontext(
                pipeline.analyze(log, cfg, progress=say, span_s=(start, end))
            )
        with made as result:
            summary = summaries.summary(result, argv=["ftaudit", *sys.argv[1:]])
            if model_dir is not None:
                summary["identified_model"] = _identified_summary(model_dir)
            write_analysis(outputs, result, summary, report_html=report, pdf=pdf,
                           export_mcap=export_mcap)  # fmt: skip
    _warn(outputs.warnings)
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
    elif not quiet:
        _print_result(summary, out_dir, names)
    _Exit.at_once = True


def _in_blocks(
    log: Path, mode: BlocksMode, span: tuple[float | None, float | None], export_mcap: bool
) -> bool:
    """Whether to analyse ``log`` in time blocks: ``on``; ``auto`` for a log of more than
    ``pipeline.BLOCKS_ABOVE_MESSAGES`` messages it decodes, without --start/--end.
    ConfigError for the options blocks do not take."""
    from ftaudit import pipeline

    spanned = span != (None, None)
    if mode is BlocksMode.OFF or (mode is BlocksMode.AUTO and spanned):
        return False
    if mode is BlocksMode.AUTO and not pipeline.wants_blocks(log):
        return False
    if spanned:
        raise ConfigError(
            "--start/--end are not taken in time blocks; give --blocks off (the span is held "
            "whole) or analyse the whole log in blocks"
        )
    if export_mcap:
        raise ConfigError(
            f"{log}: results.mcap is not written for a log analysed in time blocks (it would "
            "hold the whole log); give --blocks off to analyse it whole, or leave out "
            "--export-mcap"
        )
    return True


@app.command()
@_guard
def batch(
    paths: Annotated[
        list[Path], typer.Argument(help="Logs, or folders to search for .bag/.mcap/rosbag2 logs")
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Fleet folder")],
    cell: Annotated[
        Path | None,
        typer.Option(help="Cell file (TOML) for every log; default: cell.toml beside each log"),
    ] = None,
    robot: RobotOption = None,
    workers: Annotated[
        int | None, typer.Option(help="Local worker processes (default: the CPUs)")
    ] = None,
    ray: Annotated[
        str | None,
        typer.Option(
            "--ray",
            help="Run on Ray: 'auto' (this machine's cluster), 'local' (a new local instance) "
            "or a cluster address; needs pip install 'ftaudit[ray]'",
        ),
    ] = None,
    no_report: Annotated[
        bool, typer.Option("--no-report", help="Write no report.html per log (faster)")
    ] = False,
    force: Annotated[
        bool, typer.Option("--force", help="Overwrite fleet files ftaudit did not write")
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print nothing on success")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print the run's result as JSON")] = False,
) -> None:
    """Analyse many logs in parallel (local processes, or Ray with --ray) into a fleet folder
    keyed by each input's sha256 (a rerun skips finished logs), then write fleet.parquet (one
    row per log) and fleet.html (trends per cell and sensor, outliers, ISO/TS 15066 verdicts).
    Exit 1 when a log failed (the others are analysed; its error is in logs/<sha256>/error.json).

    \b
    Example: ftaudit batch datasets/ -o fleet/ --workers 2
    """
    from ftaudit.fleet import batch as fleet_batch

    steps = len(fleet_batch.find_logs(paths, exclude=out)) + 1  # the logs, then the fleet
    _announce_compiling(quiet)
    with _progress(quiet or as_json, steps) as say:
        result = fleet_batch.run_batch(
            paths,
            out,
            cell_file=cell,
            robot=robot,
            workers=workers,
            ray_address=ray,
            report=not no_report,
            force=force,
            progress=say,
        )
    _warn(result.warnings)
    failed = [o for o in result.outcomes if o.status is fleet_batch.Status.FAILED]
    if as_json:
        info = {
            "fleet_dir": str(out),
            "logs": len(result.outcomes),
            **{s.value: result.count(s) for s in fleet_batch.Status},
            "outcomes": [o.as_dict() for o in result.outcomes],
            "table_rows": result.logs_in_table,
            "flags": [f.as_dict() for f in result.flags],
            "written": [str(p) for p in result.written],
            "warnings": list(result.warnings),
        }
        typer.echo(json.dumps(info, indent=2))
    else:
        for o in failed:
            _echo(f"ftaudit: {o.path}: error: {o.error} (exit {o.exit_code})", err=True)
    if not (quiet or as_json):
        _echo(
            f"{len(result.outcomes)} log(s): {result.count(fleet_batch.Status.ANALYSED)} analysed, "
            f"{result.count(fleet_batch.Status.SKIPPED)} done before, {len(failed)} failed; "
            f"{len(result.flags)} flag(s) over {result.logs_in_table} log(s) in the fleet"
        )
        _echo(f"wrote {out / 'fleet.html'}, fleet.parquet")
    if failed:
        raise typer.Exit(1)


IDENTIFIED_KEYS = ("mode", "method", "inputs", "samples", "segments_s", "folds",
                   "cross_validation")  # fmt: skip


def _identified_summary(model_dir: Path) -> dict[str, Any] | None:
    """summary.json's ``identified_model``: the folder and, from its identify.json, how the
    model was identified and its held-out fit before/after (None without an identify.json,
    e.g. a payload.toml written by hand)."""
    path = model_dir / "identify.json"
    if not path.is_file():
        return None
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        info = None
        reason = str(e)
    if not isinstance(info, dict):
        _echo(f"warning: {path} unreadable ({reason if info is None else 'not an object'}); "
              "the report shows no identification fit", err=True)  # fmt: skip
        return None
    return {"dir": str(model_dir), **{k: info.get(k) for k in IDENTIFIED_KEYS}}


def _with_identified(cfg: Any, model_dir: Path) -> Any:
    """The configuration with what 'ftaudit identify' wrote into model_dir: the identified
    URDF (model.toml), else the payload (payload.toml)."""
    from ftaudit.config import load_config
    from ftaudit.identify import robot_from_fragment

    whole = model_dir / "model.toml"
    if whole.is_file():
        robot = robot_from_fragment(cfg.robot, load_config(whole).robot, whole)
        return dataclasses.replace(cfg, robot=robot)
    fragment = model_dir / "payload.toml"
    if not fragment.is_file():
        raise ConfigError(
            f"--model {model_dir}: no model.toml or payload.toml there; run 'ftaudit identify "
            f"LOG -o {model_dir}' (or with --payload) first"
        )
    payload = load_config(fragment).robot.payload
    return dataclasses.replace(cfg, robot=dataclasses.replace(cfg.robot, payload=payload))


# over 80 lines: 37 of them are the command's options (typer reads them from the signature)
@app.command()
@_guard
def identify(
    logs: Annotated[list[Path], typer.Argument(help="Logs of the same robot and load")],
    payload: Annotated[
        bool, typer.Option("--payload", help="Identify the 10 parameters of an EE load")
    ] = False,
    friction: Annotated[
        bool,
        typer.Option(
            "--friction", help="Joint friction terms (not identifiable from output-side sensors)"
        ),
    ] = False,
    config: ConfigOption = None,
    robot: RobotOption = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            "-o",
            help="Output folder (default: reports/NAME-identify, NAME the first "
            "log's file name up to its first dot, under the current folder)",
        ),
    ] = None,
    layout: Annotated[str, typer.Option(help="Sensors to use: both | joints | base")] = "both",
    segment: Annotated[
        list[str] | None,
        typer.Option(
            "--segment",
            help="Contact-free time range START:END in s from each log's start (repeatable); "
            "default: the samples outside the filter's events",
        ),
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Overwrite output files ftaudit did not write")
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print nothing on success")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print the estimate as JSON")] = False,
) -> None:
    """Identify the arm's inertial parameters (or with --payload only an EE load) and the sensor
    offsets from the contact-free samples of one or more logs.

    Without --payload: the identifiable (base) parameter combinations of every link, and a
    physically consistent model with them: model.urdf (the given URDF with the link inertials
    replaced), model.toml (a cell-file fragment pointing at it) and identify.json (base
    parameters, standard errors, excitation, held-out residuals before/after, warnings). With
    --payload: payload.toml ([robot.payload]) and identify.json. 'analyze --model DIR' uses either.

    \b
    Example: ftaudit simulate arm.mcap --duration 20 --perturb-mass 0.2 --payload 1.5 --seed 3
    Example: ftaudit identify arm.mcap -o model/
    Example: ftaudit identify arm.mcap --payload -o payload/
    Example: ftaudit identify arm.mcap --segment 2:14 --segment 15:19 -o model-segments/
    """
    from ftaudit import identify as ident
    from ftaudit import pipeline
    from ftaudit.config import load_config, with_overrides
    from ftaudit.identify import passes
    from ftaudit.outputs import OutputSet, refuse_inside_logs

    if friction:
        raise ConfigError(
            "identify --friction: joint friction is not identifiable from these sensors; joint "
            "torque sensors sit between the gearbox output and the link (the drive's friction "
            "acts before them) and a base sensor sees no internal torque; friction needs motor "
            "currents or input-side torques, which ftaudit does not read"
        )
    if layout not in ("both", "joints", "base"):
        raise ConfigError(f"--layout must be both, joints or base, found '{layout}'")
    try:
        segments = tuple(ident.parse_segment(s) for s in segment) if segment else None
    except ValueError as e:
        raise ConfigError(f"--segment: {e}") from None
    cfg = with_overrides(load_config(config), robot=robot)
    out_dir = out if out is not None else Path("reports") / f"{_stem(logs[0])}-identify"
    refuse_inside_logs(out_dir, logs)
    _announce_compiling(quiet)
    if not payload:
        _identify_model(logs, cfg, layout, segments, out_dir, force, quiet, as_json)
        return
    outputs = OutputSet(out_dir, force)
    outputs.check(["payload.toml", "identify.json", "report.html"])
    with _progress(quiet or as_json, 2 * pipeline.ANALYZE_STEPS * len(logs) + 2) as say:
        layouts = None if layout == "both" else (layout,)
        est = passes.identify_payload(logs, cfg, layouts, progress=say, segments=segments)
    info = _identify_info(ident.estimate_dict(est), logs)
    _write_identified(outputs, {"payload.toml": ident.cell_fragment(est)}, info, est)
    headline = (
        f"payload {est.mass:.4g} kg ± {est.mass_std:.2g}, COM "
        f"[{', '.join(f'{c * 1e3:.1f}' for c in est.com)}] mm (EE frame), "
        f"{est.method}, {est.samples} {_samples_from(segments, 'valid samples')}, condition "
        f"{est.condition:.3g}"
    )
    wrote = f"wrote {out_dir / 'payload.toml'}, identify.json, report.html"
    _print_identified(est, info, headline, wrote, quiet, as_json)


def _identify_model(
    logs: list[Path], cfg: Any, layout: str, segments: tuple[tuple[float, float], ...] | None,
    out_dir: Path,
    force: bool, quiet: bool, as_json: bool,
) -> None:  # fmt: skip
    """identify without --payload: the whole arm (model.urdf, model.toml, identify.json)."""
    from ftaudit import identify as ident
    from ftaudit import model, pipeline
    from ftaudit.identify import passes
    from ftaudit.outputs import OutputSet

    outputs = OutputSet(out_dir, force)
    outputs.check(["model.urdf", "model.toml", "identify.json", "report.html"])
    with _progress(quiet or as_json, 2 * pipeline.ANALYZE_STEPS * len(logs) + 2) as say:
        layouts = None if layout == "both" else (layout,)
        est, nominal = passes.identify_model(logs, cfg, layouts, progress=say, segments=segments)
    urdf = model.urdf_with_inertias(nominal, est.pi, ident.model_note(est, [p.name for p in logs]))
    info = _identify_info(ident.model_dict(est), logs)
    info["urdf"] = "model.urdf"
    fragment = ident.model_fragment(est, "model.urdf", nominal.ee_frame)
    _write_identified(outputs, {"model.urdf": urdf, "model.toml": fragment}, info, est)
    headline = (
        f"{len(est.base)} identifiable parameter combinations of {nominal.dof} links "
        f"({len(est.base) - len(est.not_excited)} excited), {est.method}, {est.samples} "
        f"{_samples_from(segments)}, condition {est.condition:.3g}"
    )
    wrote = f"wrote {out_dir / 'model.urdf'}, model.toml, identify.json, report.html"
    _print_identified(est, info, headline, wrote, quiet, as_json)


def _print_identified(
    est: Any, info: dict[str, Any], headline: str, wrote: str, quiet: bool, as_json: bool
) -> None:
    """identify's output: the JSON, or the warnings, the headline and the held-out checks."""
    if as_json:
        typer.echo(json.dumps(info, indent=2))
        return
    for w in est.warnings:
        _echo(f"warning: {w}", err=True)
    if quiet:
        return
    _echo(headline)
    for c in est.checks:
        _echo(
            f"  {c.channel:<14} held-out RMS {c.before:9.4g} -> {c.after:9.4g} {c.unit} "
            f"(noise {c.noise:.3g})"
        )
    _echo(wrote)


def _identify_info(info: dict[str, Any], logs: list[Path]) -> dict[str, Any]:
    """identify.json: the estimate, its inputs and how it was made."""
    return {**info, "inputs": [str(p) for p in logs], "ftaudit_version": __version__,
            "command": ["ftaudit", *sys.argv[1:]]}  # fmt: skip


def _write_identified(outputs: Any, texts: dict[str, str], info: dict[str, Any], est: Any) -> None:
    """identify's outputs, all or nothing: ``texts`` (name -> content), identify.json and
    report.html."""
    from ftaudit import report
    from ftaudit.outputs import write_summary, write_text

    with outputs:
        for name, text in texts.items():
            outputs.stage(name, lambda p, text=text: write_text(p, text))
        outputs.stage("identify.json", lambda p: write_summary(p, info))
        outputs.stage(
            "report.html",
            lambda p: report.write_identify_report(p, info, est.checks, est.heldout, est.offsets),
        )
        outputs.commit()


def _samples_from(
    segments: tuple[tuple[float, float], ...] | None, default: str = "contact-free samples"
) -> str:
    if not segments:
        return default
    return "samples in " + ", ".join(f"{a:g}-{b:g} s" for a, b in segments)


def _warn(lines: Sequence[str]) -> None:
    """Warnings about the output folder, one line each on stderr."""
    for line in lines:
        _echo(f"ftaudit: warning: {line}", err=True)


def _stem(log: Path) -> str:
    return log.name.split(".")[0] or "log"


MAX_EVENT_LINES = 20  # events listed on the terminal; the rest are in summary.json


def _event_lines(events: list[dict[str, Any]]) -> list[str]:
    """One line per event, in time order; past MAX_EVENT_LINES only the largest by peak force
    are listed, and a last line says how many more there are and where they are."""
    peaks = [e["peak_force_N"] or 0.0 for e in events]
    largest = set(sorted(range(len(events)), key=peaks.__getitem__, reverse=True)[:MAX_EVENT_LINES])
    shown = [e for k, e in enumerate(events) if k in largest]
    lines = []
    for e in shown:
        force = "-" if e["peak_force_N"] is None else f"{e['peak_force_N']:.2f} N"
        u = e.get("t_start_uncertainty_s")
        onset = f" (onset +- {u * 1e3:.1f} ms)" if u is not None else ""
        lines.append(
            f"event {e['t_start_s']:8.3f} .. {e['t_end_s']:8.3f} s{onset}  {force:>10}  "
            f"{'+'.join(e['layouts']):<12} link {e['link_hint'] or '-'}"
        )
    if len(shown) < len(events):
        lines.insert(0, f"{len(events)} events; the {len(shown)} largest by peak force:")
        lines.append(f"... and {len(events) - len(shown)} more (see summary.json 'events')")
    return lines


def _print_result(s: dict[str, Any], out_dir: Path, written: Sequence[str]) -> None:
    span = s["log"].get("range_s")
    within = f" ({span[0]:g} .. {span[1]:g} s of it; times from {span[0]:g} s)" if span else ""
    _echo(
        f"robot {s['robot']['name']} ({s['robot']['dof']} DOF, {s['robot']['source']}); "
        f"{s['log']['duration_s']:.2f} s of log{within}, "
        f"{s['alignment']['grid']['samples']} samples"
    )
    fit = s["model_fit"]
    if fit["joints"]:
        rms = ", ".join(f"{x:.3g}" for x in fit["joints"]["rms"] if x is not None)
        _echo(f"joint torque residual RMS [N m]: {rms}")
    if fit["base"]:
        rms = ", ".join(f"{x:.3g}" for x in fit["base"]["rms"] if x is not None)
        _echo(f"base wrench residual RMS [N, N, N, N m, N m, N m]: {rms}")
        off = s["alignment"]["clock_offset_s"]
        _echo(f"F/T clock offset: {off * 1e3:+.3f} ms")
    for line in _event_lines(s["events"]):
        _echo(line)
    for f in s["findings"]:
        _echo(f"{f['severity']}: {f['message']}")
    for layout, v in s.get("verdicts", {}).items():
        if v["status"] == "assessed":
            _echo(f"verdicts {layout}: assessed")
        else:
            why = ", ".join(r["id"] for r in v["reasons"])
            _echo(f"verdicts {layout}: not assessable ({why}); next: {v['next']}")
    _echo(f"wrote {_written(out_dir, written)}")


def _written(folder: Path, names: Sequence[str]) -> str:
    """The files an output set wrote, the report first: ``folder/report.html, summary.json``."""
    order = ("report.html", "report.pdf", "summary.json", "residuals.parquet", "results.mcap")
    ranked = sorted(names, key=lambda n: order.index(n) if n in order else len(order))
    return ", ".join([str(folder / ranked[0]), *ranked[1:]]) if ranked else str(folder)


@app.command()
@_guard
def noise(
    log: Annotated[Path, typer.Argument(help="Log with static segments (or a static recording)")],
    config: ConfigOption = None,
    robot: RobotOption = None,
    static: Annotated[bool, typer.Option("--static", help="The whole log is at rest")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print a JSON object")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print nothing on success")] = False,
) -> None:
    """Sensor noise per channel: std, white-noise density, bias instability, random walk
    (Allan deviation fits on static segments), quantisation, saturation, model error in motion.

    \b
    Example: ftaudit noise datasets/demo.mcap
    Example: ftaudit simulate rest.mcap --static --duration 60 && ftaudit noise rest.mcap --static
    """
    from ftaudit import pipeline
    from ftaudit import summary as summaries
    from ftaudit.config import load_config, with_overrides

    cfg = with_overrides(load_config(config), robot=robot)
    if static:
        cfg = dataclasses.replace(cfg, noise=dataclasses.replace(cfg.noise, static=True))
    _announce_compiling(quiet)
    with _progress(quiet or as_json, pipeline.ANALYZE_STEPS) as say:
        result = pipeline.analyze(log, cfg, progress=say)
    summary = summaries.summary(result, argv=["ftaudit", *sys.argv[1:]])
    if as_json:
        typer.echo(
            json.dumps({"noise": summary["noise"], "findings": summary["findings"]}, indent=2)
        )
        return
    if quiet:
        return
    for name, s in summary["noise"].items():
        _echo(f"{name}: {s['static_segments_s']:.1f} s static")
        _echo(
            f"  {'channel':<16} {'std':>10} {'white /rtHz':>12} {'bias inst.':>11} "
            f"{'rand. walk /rts':>15} {'quantum':>9} {'model err':>10}"
        )
        keys = ("std", "white_density", "bias_instability", "random_walk", "quantum", "model_error")
        widths = (10, 12, 11, 15, 9, 10)
        for k, ch in enumerate(s["channels"]):
            cells = ["-" if s[key][k] is None else f"{s[key][k]:.3g}" for key in keys]
            if s["random_walk_resolved"][k] is False and s["random_walk_upper"][k] is not None:
                cells[3] = f"<{s['random_walk_upper'][k]:.3g}"  # not resolved: the bound
            row = " ".join(f"{c:>{w}}" for c, w in zip(cells, widths, strict=True))
            _echo(f"  {ch:<16} {row}  {s['units'][k]}")


# over 80 lines: 71 of them are the command's options (typer reads them from the signature)
@app.command()
@_guard
def simulate(
    out: Annotated[
        Path, typer.Argument(help="Output log path (.mcap, .bag, folder, .csv, .parquet)")
    ],
    fmt: Annotated[
        str | None,
        typer.Option(
            "--format", help="ros1 | ros2-sqlite3 | ros2-mcap | mcap-ros1 | csv | parquet"
        ),
    ] = None,
    robot: Annotated[str, typer.Option(help="Built-in robot")] = "lwa4d",
    duration: Annotated[float, typer.Option(help="Duration [s]")] = 10.0,
    rate: Annotated[float, typer.Option(help="Joint (and F/T) sample rate [Hz]")] = 1000.0,
    base_rate: Annotated[float | None, typer.Option(help="F/T sample rate [Hz]")] = None,
    seed: Annotated[int, typer.Option(help="Random seed")] = 0,
    noise: Annotated[str, typer.Option(help="Sensor model: realistic | none")] = "realistic",
    contact: Annotated[
        list[str] | None,
        typer.Option(
            help="FRAME:START_S:DURATION_S:FX,FY,FZ[:half-sine|clamp|step] (repeatable; "
            "FRAME 'ee' = end effector)"
        ),
    ] = None,
    contacts: Annotated[
        bool,
        typer.Option(
            "--contacts/--no-contacts",
            help="Contact events (the --contact ones, else an EE push and a clamp)",
        ),
    ] = True,
    ee_wrench: Annotated[
        str | None, typer.Option(help="Report's sinusoidal EE wrench amplitudes 'F_N,M_Nm'")
    ] = None,
    layout: Annotated[str, typer.Option(help="Sensors: both | joints | base")] = "both",
    clock_offset_ms: Annotated[float, typer.Option(help="F/T clock offset [ms]")] = 2.0,
    velocity: Annotated[
        bool,
        typer.Option("--velocity/--no-velocity", help="Log velocities (else positions only)"),
    ] = True,
    static: Annotated[
        bool, typer.Option("--static", help="Hold the start pose (a static recording)")
    ] = False,
    rest: Annotated[
        float, typer.Option(help="Hold the start pose this long [s] before moving")
    ] = 0.0,
    perturb_mass: Annotated[
        float,
        typer.Option(help="Simulate each link's mass off by +- this fraction (e.g. 0.2)"),
    ] = 0.0,
    perturb_com: Annotated[
        float, typer.Option(help="Simulate each link's COM moved this far [m] (e.g. 0.02)")
    ] = 0.0,
    perturb_inertia: Annotated[
        float, typer.Option(help="Simulate each link's inertia off by +- this fraction")
    ] = 0.0,
    perturb_seed: Annotated[
        int | None,
        typer.Option(help="Seed of the perturbations (default --seed; one robot, several logs)"),
    ] = None,
    payload: Annotated[
        str | None,
        typer.Option(
            help="Unknown EE load 'MASS_KG[:CX,CY,CZ]' (COM in m, EE frame; a 5 cm solid sphere)"
        ),
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Overwrite the log and its truth files if they exist")
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print a JSON object")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print nothing on success")] = False,
) -> None:
    """Write a synthetic log with ground truth (<out>.truth.npz/.json/.urdf).

    The simulated robot can differ from the URDF the log records (the one analyses use):
    --perturb-mass/--perturb-com/--perturb-inertia per link, --payload on the EE.

    \b
    Example: ftaudit simulate sim.mcap --duration 10 --seed 1
    Example: ftaudit simulate run.mcap --perturb-mass 0.2 --perturb-com 0.02 --payload 1.5 --seed 3
    """
    from ftaudit import model
    from ftaudit import simulate as sim
    from ftaudit.records import LogFormat

    fmt_value = _format_for(out, fmt)
    if noise not in ("realistic", "none"):
        raise ConfigError(f"--noise must be 'realistic' or 'none', found '{noise}'")
    if layout not in ("both", "joints", "base"):
        raise ConfigError(f"--layout must be both, joints or base, found '{layout}'")
    real = noise == "realistic"
    amp = (0.0, 0.0)
    if ee_wrench:
        try:
            fa, ma = (float(x) for x in ee_wrench.split(","))
        except ValueError as err:
            raise ConfigError(f"--ee-wrench expects 'F,M' (N, N m), found '{ee_wrench}'") from err
        amp = (fa, ma)
    cfg = sim.SimConfig(
        robot=robot,
        duration_s=duration,
        rate_hz=rate,
        base_rate_hz=base_rate,
        seed=seed,
        joints_present=layout in ("both", "joints"),
        base_present=layout in ("both", "base"),
        velocity_logged=velocity,
        ee_wrench=amp,
        joint_noise=sim.REALISTIC_JOINT_NOISE if real else sim.SensorNoise(),
        base_force_noise=sim.REALISTIC_FORCE_NOISE if real else sim.SensorNoise(),
        base_moment_noise=sim.REALISTIC_MOMENT_NOISE if real else sim.SensorNoise(),
        clock_offset_s=clock_offset_ms * 1e-3,
        static=static,
        rest_s=rest,
        perturb_mass=perturb_mass,
        perturb_com=perturb_com,
        perturb_inertia=perturb_inertia,
        perturb_seed=perturb_seed,
        payload=sim.parse_payload(payload) if payload else None,
    )
    if not contacts:
        chosen: tuple[sim.Contact, ...] = ()
    elif contact:
        chosen = sim.resolve_frames(cfg, [sim.parse_contact(c) for c in contact])
    else:
        r = model.load_robot(model.RobotSpec(name=robot))
        chosen = sim.default_contacts(cfg, r.ee_frame, model.middle_link_frame(r))
    cfg = dataclasses.replace(cfg, contacts=chosen)
    with _progress(quiet or as_json, 2) as say:
        say("simulating motion, contacts and sensors")
        result = sim.simulate(cfg)  # checks the options first (a bad one outranks a file there)
        say(f"writing {out.name}")
        _clear(_simulation_paths_in_the_way(out, force), out)
        truth = sim.write_simulation(result, out, LogFormat(fmt_value), cfg)
    n = len(result.joints) + (len(result.base) if result.base is not None else 0)
    if as_json:
        info = {
            "path": str(out),
            "format": fmt_value,
            "messages": n,
            "duration_s": duration,
            "truth": str(truth),
            "contacts": [_plain(dataclasses.asdict(c)) for c in chosen],
        }
        typer.echo(json.dumps(info, indent=2))
    elif not quiet:
        _echo(f"wrote {out} ({fmt_value}, {n} messages, {duration:g} s) and {truth}")


def _plain(value: Any) -> Any:
    """``value`` as JSON shows it to a reader: an Enum as its value, a float rounded to 1e-9
    (a start of 1.05 s, not the 1.0499999999999998 the arithmetic made), containers item by
    item."""
    if isinstance(value, enum.Enum):
        return _plain(value.value)
    if isinstance(value, float):
        return round(value, 9) if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def _simulation_paths_in_the_way(out: Path, force: bool) -> list[Path]:
    """simulate's log and truth files that exist already: refused (exit 6) unless ``force``,
    and a folder that is not a rosbag2 log even then."""
    from ftaudit import simulate as sim
    from ftaudit.errors import ReportError

    truth = sim.truth_path_for(out)
    paths = [out, truth, truth.with_suffix(".json"), out.with_name(out.name + ".truth.urdf")]
    there = [p for p in paths if p.exists() or p.is_symlink()]
    if there and not force:
        raise ReportError(
            f"simulate: {there[0]} exists already; pass --force to overwrite it (and its "
            "truth files), or give another path"
        )
    for p in there:
        if p.is_dir() and not p.is_symlink() and not (p / "metadata.yaml").is_file():
            raise ReportError(
                f"simulate: {p} is a folder that is not a rosbag2 log; not removing it, even "
                "with --force; give another path"
            )
    return there


def _clear(paths: list[Path], out: Path) -> None:
    """Remove ``paths`` (checked by _simulation_paths_in_the_way) and make the log's folder."""
    from ftaudit.errors import ReportError

    try:
        for p in paths:
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ReportError(f"simulate: cannot make way for {out}: {err}") from None


def _format_for(out: Path, fmt: str | None) -> str:
    from ftaudit.records import SUFFIX_FORMATS, LogFormat

    valid = [f.value for f in LogFormat]
    if fmt is not None:
        if fmt not in valid:
            raise ConfigError(f"--format must be one of {valid}, found '{fmt}'")
        return fmt
    if out.suffix in SUFFIX_FORMATS:
        return SUFFIX_FORMATS[out.suffix].value
    if out.suffix == "":
        return "ros2-sqlite3"
    raise ConfigError(f"cannot tell the format of '{out}' from its suffix; pass --format ({valid})")


@app.command()
@_guard
def robots(
    as_json: Annotated[
        bool, typer.Option("--json", help="Print a JSON list, one object per robot")
    ] = False,
    quiet: Annotated[
        bool, typer.Option("--quiet", "-q", help="Print nothing; the exit code says if all load")
    ] = False,
) -> None:
    """List the built-in robot models: name, DOF, EE frame, joints, and whether the link
    inertias are approximate.

    \b
    Example: ftaudit robots --json
    """
    from ftaudit import model

    rows: list[dict[str, Any]] = []
    for name in model.builtin_robots():
        r = model.load_robot(model.RobotSpec(name=name))
        rows.append({"name": name, "dof": r.dof, "ee_frame": r.ee_frame,
                     "joints": list(r.joint_names),
                     "approximate_inertia": r.approximate_inertia})  # fmt: skip
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    if quiet:
        return
    inertias = {True: "approximate", False: "from the URDF"}
    cols = [(r["name"], str(r["dof"]), r["ee_frame"], _joints_text(r["joints"]),
             inertias[r["approximate_inertia"]]) for r in rows]  # fmt: skip
    head = ("robot", "DOF", "EE frame", "joints", "inertias")
    widths = [max(len(c[k]) for c in [head, *cols]) for k in range(len(head) - 1)]
    for c in [head, *cols]:
        _echo("  ".join([*(f"{x:<{w}}" for x, w in zip(c, widths, strict=False)), c[-1]]))


def _joints_text(names: Sequence[str]) -> str:
    """Joint names in short: all of up to three, else the first and the last."""
    return ", ".join(names) if len(names) <= 3 else f"{names[0]} .. {names[-1]}"


def _version(value: bool) -> None:
    if value:
        _echo(f"ftaudit {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Show the version")
    ] = False,
) -> None:
    """ftaudit: force/torque collision-detection audit."""


def _terminate(signum: int, frame: object) -> None:
    raise KeyboardInterrupt  # SIGTERM unwinds like Ctrl-C: staged outputs are discarded


class _Exit:
    """Whether the process may end at once when the command is done (``main``): set by
    commands whose work is all written and closed and that start nothing that cleans up at
    exit (``analyze``; not ``batch``, whose Ray instance shuts down then)."""

    at_once = False


def main() -> None:
    """Console-script entry point. After ``analyze`` the process ends without the interpreter's
    teardown (``process.exit_at_once``); its outputs are committed and closed by then, its
    workers joined."""
    from ftaudit import process

    signal.signal(signal.SIGTERM, _terminate)
    process.keep_freed_memory()
    try:
        app()
    except SystemExit as done:
        if not _Exit.at_once:
            raise
        process.exit_at_once(done.code)
