"""Outputs lose nothing: all-or-nothing writes, the previous report intact after an error, a full
disk or SIGTERM, no overwriting of files ftaudit did not write, and nothing written, renamed or
removed outside the output folder (a hostile manifest, -o inside the input log)."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from ftaudit import simulate as sim
from ftaudit.cli import app
from ftaudit.errors import ReportError
from ftaudit.outputs import MANIFEST, OutputSet, _folder_lock, confined, write_text
from ftaudit.records import LogFormat

from .conftest import noisy_config

runner = CliRunner()


@pytest.fixture(scope="module")
def log(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("outputs") / "log.mcap"
    cfg = noisy_config(duration_s=3.0)
    sim.write_simulation(sim.simulate(cfg), path, LogFormat.ROS2_MCAP, cfg)
    return path


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_refuses_to_overwrite_a_file_it_did_not_write(log, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.html").write_text("my notes")
    r = runner.invoke(app, ["analyze", str(log), "-o", str(out), "-q"])
    assert r.exit_code == 6
    assert "not written by ftaudit" in r.stderr and "--force" in r.stderr
    assert _snapshot(out) == {"report.html": b"my notes"}  # nothing else written either
    r = runner.invoke(app, ["analyze", str(log), "-o", str(out), "-q", "--force"])
    assert r.exit_code == 0, r.output
    assert b"<!DOCTYPE html>" in (out / "report.html").read_bytes()


def test_rerun_overwrites_its_own_outputs_but_not_edited_ones(log, tmp_path):
    out = tmp_path / "out"
    assert runner.invoke(app, ["analyze", str(log), "-o", str(out), "-q"]).exit_code == 0
    manifest = json.loads((out / MANIFEST).read_text())
    assert set(manifest["files"]) == {"residuals.parquet", "summary.json", "report.html"}
    assert runner.invoke(app, ["analyze", str(log), "-o", str(out), "-q"]).exit_code == 0
    (out / "summary.json").write_text("{}")  # the user edited it
    r = runner.invoke(app, ["analyze", str(log), "-o", str(out), "-q"])
    assert r.exit_code == 6 and "summary.json" in r.stderr


def test_stale_outputs_of_an_earlier_run_are_removed(log, tmp_path):
    out = tmp_path / "out"
    args = ["analyze", str(log), "-o", str(out), "-q"]
    assert runner.invoke(app, [*args, "--pdf"]).exit_code == 0
    assert (out / "report.pdf").exists()
    assert runner.invoke(app, args).exit_code == 0
    assert not (out / "report.pdf").exists()  # it would describe the earlier run


def test_a_full_disk_leaves_the_previous_outputs(log, tmp_path, monkeypatch):
    out = tmp_path / "out"
    assert runner.invoke(app, ["analyze", str(log), "-o", str(out), "-q"]).exit_code == 0
    before = _snapshot(out)
    from ftaudit import report

    def full(*_a, **_k):
        raise ReportError(f"cannot write '{out}/report.html': {os.strerror(errno.ENOSPC)}")

    monkeypatch.setattr(report, "write_report", full)
    r = runner.invoke(app, ["analyze", str(log), "-o", str(out), "-q"])
    assert r.exit_code == 6 and "No space left" in r.stderr
    assert _snapshot(out) == before  # no temporary file, no half-new set


def test_output_folder_that_is_a_file(log, tmp_path):
    f = tmp_path / "taken"
    f.write_text("x")
    r = runner.invoke(app, ["analyze", str(log), "-o", str(f), "-q"])
    assert r.exit_code == 6 and "is a file" in r.stderr


def test_sigterm_leaves_the_previous_outputs(log, tmp_path):
    """A real process killed with SIGTERM mid-run (after its outputs check, during the work):
    exit code 130, one line, and the folder exactly as before."""
    out = tmp_path / "out"
    assert runner.invoke(app, ["analyze", str(log), "-o", str(out), "-q"]).exit_code == 0
    before = _snapshot(out)
    proc = subprocess.Popen(
        [sys.executable, "-c", "from ftaudit.cli import main; main()", "analyze", str(log),
         "-o", str(out), "--pdf"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    time.sleep(4.0)  # imports, reading and analysis take longer than this; the PDF even more
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    if proc.returncode == 0:
        pytest.skip("the run finished before the signal (machine faster than assumed)")
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert _snapshot(out) == before


def test_the_entry_point_ends_at_once_after_analyze(log, tmp_path):
    """``main`` ends the process without the interpreter's teardown after a successful analyze:
    exit 0, every output committed, the --json summary written out whole; a failed one exits
    with its class's code as before."""
    out = tmp_path / "out"
    entry = [sys.executable, "-c", "from ftaudit.cli import main; main()"]
    proc = subprocess.run(
        [*entry, "analyze", str(log), "-o", str(out), "--json"], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert (
        json.loads(proc.stdout)["schema"]
        == json.loads((out / "summary.json").read_text())["schema"]
    )
    manifest = json.loads((out / ".ftaudit-outputs.json").read_text())
    assert {"summary.json", "residuals.parquet", "report.html"} <= set(manifest["files"])
    missing = subprocess.run(
        [*entry, "analyze", str(tmp_path / "absent.mcap"), "-o", str(out)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert missing.returncode not in (0, 1) and "absent.mcap" in missing.stderr


def test_same_input_same_summary(log, tmp_path):
    """Determinism: two runs give byte-identical summary.json once the run's own facts (the
    command line with its output folder, the stage timings) are set aside."""
    texts = []
    for name in ("a", "b"):
        out = tmp_path / name
        assert runner.invoke(app, ["analyze", str(log), "-o", str(out), "-q"]).exit_code == 0
        s = json.loads((out / "summary.json").read_text())
        s.pop("command")
        s.pop("stage_seconds")
        texts.append(json.dumps(s, indent=2))
    assert texts[0] == texts[1]
    assert (tmp_path / "a" / "residuals.parquet").read_bytes() == (
        tmp_path / "b" / "residuals.parquet"
    ).read_bytes()


def _sha(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def hostile_manifest(out: Path, outside: Path) -> dict[str, Path]:
    """A manifest in ``out`` naming files outside it, each with its true sha256 (so that an
    unconfined commit would take them for stale outputs of its own and delete them): a ``..``
    path, an absolute path, and a path through a symlink inside ``out`` leading out; plus a name
    with a NUL. Returns name -> victim."""
    outside.mkdir(exist_ok=True)
    victims = {}
    for stem in ("dotdot", "absolute", "linked"):
        v = outside / f"{stem}.txt"
        v.write_text(f"precious {stem}\n")
        victims[stem] = v
    out.mkdir(parents=True, exist_ok=True)
    (out / "sub").symlink_to(outside, target_is_directory=True)
    names = {
        os.path.relpath(victims["dotdot"], out): victims["dotdot"],
        str(victims["absolute"]): victims["absolute"],
        "sub/linked.txt": victims["linked"],
    }
    files = {name: _sha(v) for name, v in names.items()} | {"a\x00b": "0" * 64}
    (out / MANIFEST).write_text(json.dumps({"tool": "ftaudit", "files": files}))
    return names


def test_a_hostile_manifest_deletes_nothing_outside_the_folder(log, tmp_path):
    """analyze -o out, whose manifest names files outside out (``..``, absolute, through a
    symlink leading out, a NUL): exit 0, every victim intact, one warning per name on stderr,
    and the new manifest lists only what this run wrote."""
    out = tmp_path / "out"
    names = hostile_manifest(out, tmp_path / "outside")
    before = {v: v.read_bytes() for v in names.values()}
    r = runner.invoke(app, ["analyze", str(log), "-o", str(out), "-q", "--no-report"])
    assert r.exit_code == 0, r.output
    assert {v: v.read_bytes() for v in names.values()} == before
    warnings = [ln for ln in r.stderr.splitlines() if ln.startswith("ftaudit: warning: ")]
    assert len(warnings) == 4, r.stderr
    for name in [*names, "a\x00b"]:
        assert sum(repr(name) in ln and "ignored it" in ln for ln in warnings) == 1, name
    manifest = json.loads((out / MANIFEST).read_text())
    assert set(manifest["files"]) == {"residuals.parquet", "summary.json"}


@pytest.mark.parametrize(
    "name",
    ["", "/etc/passwd", "..", "../x", "a/../../x", "a/../b", "./a", "a//b", "a/", ".", "a\x00b",
     "sub/x", "loop/x", "sub"],
)  # fmt: skip
def test_confined_refuses_names_that_leave_the_folder(tmp_path, name):
    out = tmp_path / "out"
    out.mkdir()
    (out / "sub").symlink_to(tmp_path, target_is_directory=True)  # leads out
    (out / "loop").symlink_to(out / "loop")
    assert confined(out, name) is None


@pytest.mark.parametrize("name", ["a", "a/b", "x..y", ".hidden", "..x", "inner/x", "inner"])
def test_confined_accepts_plain_names_inside(tmp_path, name):
    out = tmp_path / "out"
    (out / "real").mkdir(parents=True)
    (out / "inner").symlink_to(out / "real", target_is_directory=True)  # stays inside
    assert confined(out, name) == out / name


def test_an_output_name_that_leaves_the_folder_is_refused(tmp_path):
    """A name to write that is not inside the folder (a symlink in the way leading out) is a
    ReportError at check and at stage, even with force, and nothing is written outside."""
    outside = tmp_path / "outside"
    outside.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").symlink_to(outside / "summary.json")
    outputs = OutputSet(out, force=True)
    with pytest.raises(ReportError, match="would not be inside"):
        outputs.check(["summary.json"])
    for name in ("summary.json", "../x.json", str(outside / "y.json")):
        with pytest.raises(ReportError, match="would not be inside"):
            outputs.stage(name, lambda p: write_text(p, "{}"))
    assert list(outside.iterdir()) == []


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    """A rosbag2 folder (sqlite3 storage)."""
    path = tmp_path_factory.mktemp("bag") / "bag"
    cfg = noisy_config(duration_s=1.0)
    sim.write_simulation(sim.simulate(cfg), path, LogFormat.ROS2_SQLITE3, cfg)
    return path


def _tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


@pytest.mark.parametrize("where", [".", "out", "out/deeper"])
def test_output_inside_a_rosbag2_log_is_refused(bag, where):
    """-o equal to or under the input rosbag2 folder (the folder named, or a storage file in
    it): exit 2, one error line, and nothing written into the log."""
    before = _tree(bag)
    storage = next(bag.glob("*.db3"))
    for log in (bag, storage):
        r = runner.invoke(app, ["analyze", str(log), "-o", str(bag / where), "-q"])
        assert r.exit_code == 2, r.output
        assert r.stderr.count("\n") == 1 and "inside the input log" in r.stderr
        assert _tree(bag) == before


def test_a_commit_waits_for_another_in_the_same_folder(tmp_path):
    """While one run holds the folder's lock (its commit), another's commit waits; once the
    lock is released it lands whole."""
    import threading

    folder = tmp_path / "out"
    done = threading.Event()
    outputs = OutputSet(folder)
    outputs.stage("a.txt", lambda p: write_text(p, "second run\n"))

    def commit() -> None:
        outputs.commit()
        done.set()

    with _folder_lock(folder):
        worker = threading.Thread(target=commit)
        worker.start()
        assert not done.wait(0.5)  # blocked behind the held lock
        assert not (folder / "a.txt").exists()
    worker.join(10)
    assert done.is_set() and (folder / "a.txt").read_text() == "second run\n"


def test_two_runs_into_one_folder_at_once(log, tmp_path):
    """Two processes analysing into one -o at the same time: both succeed and the folder holds
    one run's files whole, each with the sha256 its manifest records."""
    import hashlib

    out = tmp_path / "out"
    cmd = [sys.executable, "-c", "from ftaudit.cli import main; main()", "analyze", str(log),
           "-o", str(out), "-q", "--no-report"]  # fmt: skip
    procs = [subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    errs = [p.communicate(timeout=600)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], errs
    manifest = json.loads((out / MANIFEST).read_text())["files"]
    assert {"summary.json", "residuals.parquet"} <= set(manifest)
    for name, digest in manifest.items():
        assert hashlib.sha256((out / name).read_bytes()).hexdigest() == digest, name
