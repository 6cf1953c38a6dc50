"""ftaudit batch: a simulated fleet of 20 short logs from three cells (one with a base F/T sensor
whose force noise doubles halfway through its series), analysed on local processes and on a
local Ray instance; the per-log summaries equal sequential analyses; the change is flagged; a
killed batch resumes without redoing finished logs; a failing log is recorded and does not stop
the others."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from ftaudit import fleet, model, pipeline
from ftaudit import simulate as sim
from ftaudit import summary as summaries
from ftaudit.cli import app
from ftaudit.config import load_config
from ftaudit.errors import ConfigError
from ftaudit.fleet import batch
from ftaudit.records import LogFormat

runner = CliRunner()

# cell -> (robot, logs); the cells' logs are a day apart, in log time
CELLS = {"cell-a": ("lwa4d", 6), "cell-b": ("lwa4d", 8), "cell-c": ("ur5", 6)}
NOISY_CELL = "cell-b"  # its base force noise doubles from log NOISY_FROM on
NOISY_FROM = 4
WHITE_FORCE = sim.REALISTIC_FORCE_NOISE.white
DAY_NS = 86_400 * 10**9
VOLATILE = ("command", "stage_seconds")  # run-specific fields of summary.json


def _sim_config(robot: str, seed: int, white_force: float) -> sim.SimConfig:
    """A short log: 1.5 s at rest (the noise study's static segment), then motion with one EE
    contact; realistic sensor noise."""
    cfg = sim.SimConfig(
        robot=robot,
        duration_s=3.5,
        rest_s=1.5,
        seed=seed,
        joint_noise=sim.REALISTIC_JOINT_NOISE,
        base_force_noise=replace(sim.REALISTIC_FORCE_NOISE, white=white_force),
        base_moment_noise=sim.REALISTIC_MOMENT_NOISE,
        clock_offset_s=0.002,
    )
    ee = model.load_robot(model.RobotSpec(name=robot)).ee_frame
    return replace(cfg, contacts=(sim.Contact(ee, 2.6, 0.2, (0.0, 25.0, -30.0)),))


def _shifted(res: sim.SimResult, dt_ns: int) -> sim.SimResult:
    """The same log recorded dt_ns later (every stamp moved)."""
    joints = replace(
        res.joints, log_ns=res.joints.log_ns + dt_ns, header_ns=res.joints.header_ns + dt_ns
    )
    base = res.base
    if base is not None:
        base = replace(base, log_ns=base.log_ns + dt_ns, header_ns=base.header_ns + dt_ns)
    return replace(res, joints=joints, base=base)


@pytest.fixture(scope="module")
def fleet_logs(tmp_path_factory) -> dict[str, list[Path]]:
    """cell -> its logs in time order, under one folder per cell; cell-c has a cell.toml and
    cell-a also a file that is not a log."""
    root = tmp_path_factory.mktemp("fleet") / "logs"
    out: dict[str, list[Path]] = {}
    for k, (cell, (robot, n)) in enumerate(CELLS.items()):
        (root / cell).mkdir(parents=True)
        for i in range(n):
            noisy = cell == NOISY_CELL and i >= NOISY_FROM
            cfg = _sim_config(robot, 100 * k + i, 2 * WHITE_FORCE if noisy else WHITE_FORCE)
            res = _shifted(sim.simulate(cfg), i * DAY_NS + k * 3600 * 10**9)
            path = root / cell / f"run-{i:02d}.mcap"
            sim.write_simulation(res, path, LogFormat.ROS2_MCAP, cfg)
            out.setdefault(cell, []).append(path)
    (root / "cell-c" / "cell.toml").write_text("[detection]\nfalse_alarms_per_hour = 2.0\n")
    (root / "cell-a" / "broken.mcap").write_bytes(b"not an mcap file at all")
    return out


def _comparable(summary: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in summary.items() if k not in VOLATILE}


@pytest.fixture(scope="module")
def sequential(fleet_logs) -> dict[str, dict[str, Any]]:
    """Every log analysed one after another, as 'ftaudit analyze' does (pipeline.analyze and
    summary.summary with the cell file beside the log)."""
    out = {}
    for logs in fleet_logs.values():
        for log in logs:
            cell_file = log.parent / "cell.toml"
            cfg = load_config(cell_file if cell_file.is_file() else None)
            out[str(log)] = _comparable(summaries.summary(pipeline.analyze(log, cfg)))
    return out


def _batch(args: list[str]) -> dict[str, Any]:
    r = runner.invoke(app, ["batch", *args, "--json"])
    assert r.exit_code in (0, 1), r.output
    info: dict[str, Any] = json.loads(r.stdout)
    assert (r.exit_code == 1) == (info["failed"] > 0)
    return info


def _summaries(fleet_dir: Path) -> dict[str, dict[str, Any]]:
    """Log path -> its summary.json (comparable fields) in a fleet folder."""
    out = {}
    for folder in (fleet_dir / "logs").iterdir():
        if (folder / "summary.json").is_file():
            b = json.loads((folder / "batch.json").read_text())
            out[b["log"]] = _comparable(json.loads((folder / "summary.json").read_text()))
    return out


@pytest.fixture(scope="module")
def local_fleet(fleet_logs, tmp_path_factory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("local") / "fleet"
    root = fleet_logs["cell-a"][0].parents[1]
    info = _batch([str(root), "-o", str(out), "--workers", "2", "--no-report"])
    return out, info


@pytest.mark.slow
def test_local_batch_equals_sequential_analyze(fleet_logs, sequential, local_fleet, tmp_path):
    out, info = local_fleet
    n = sum(len(v) for v in fleet_logs.values())
    assert (info["analysed"], info["skipped"], info["failed"]) == (n, 0, 1)
    got = _summaries(out)
    assert set(got) == set(sequential)
    for log, s in sequential.items():
        assert got[log] == s, log
    # one log through the analyze command itself: the same summary.json and residuals bytes
    log = fleet_logs["cell-c"][2]
    r = runner.invoke(app, ["analyze", str(log), "-c", str(log.parent / "cell.toml"), "-o",
                            str(tmp_path / "one"), "-q"])  # fmt: skip
    assert r.exit_code == 0, r.output
    one = json.loads((tmp_path / "one" / "summary.json").read_text())
    folder = batch.log_folder(out, one["inputs"][0]["sha256"])
    assert _comparable(one) == _comparable(json.loads((folder / "summary.json").read_text()))
    assert (tmp_path / "one" / "residuals.parquet").read_bytes() == (
        folder / "residuals.parquet"
    ).read_bytes()
    # its recorded command is the analyze command that reproduces it
    recorded = json.loads((folder / "summary.json").read_text())["command"]
    assert recorded[:3] == ["ftaudit", "analyze", str(log)]


@pytest.mark.slow
def test_failed_log_is_recorded(local_fleet, fleet_logs):
    out, info = local_fleet
    broken = str(fleet_logs["cell-a"][0].parent / "broken.mcap")
    (o,) = [o for o in info["outcomes"] if o["status"] == "failed"]
    assert o["path"] == broken and o["exit_code"] == 3 and "not an MCAP file" in o["error"]
    err = json.loads((batch.log_folder(out, o["sha256"]) / "error.json").read_text())
    assert err["exit_code"] == 3 and err["error"] == o["error"] and err["log"] == broken
    table = pd.read_parquet(out / "fleet.parquet")
    row = table[table["log"] == broken].iloc[0]
    assert row["status"] == "failed" and row["exit_code"] == 3 and row["cell"] == "cell-a"


@pytest.mark.slow
def test_fleet_table(local_fleet, fleet_logs, sequential):
    out, _ = local_fleet
    table = pd.read_parquet(out / "fleet.parquet")
    ok = table[table["status"] == "ok"]
    assert len(table) == 21 and len(ok) == 20
    assert dict(ok["cell"].value_counts()) == {c: n for c, (_, n) in CELLS.items()}
    for cell, logs in fleet_logs.items():
        rows = ok[ok["cell"] == cell]
        assert list(rows["log"]) == [str(p) for p in logs]  # in time order
        step = np.diff(rows["t0_ns"].to_numpy(dtype=np.int64))  # log time: recorder latency
        assert np.all(np.abs(step - DAY_NS) < 10**6)
        assert set(rows["robot"]) == {CELLS[cell][0]}
    for r in ok.to_dict("records"):
        s = sequential[r["log"]]
        assert r["t0_ns"] == s["log"]["t0_ns"]
        assert r["events"] == len(s["events"])
        assert r["base_mdf_p95_N"] == s["detectability"]["base"]["mdf_N"]["p95"]
        assert r["base_fz_noise_std"] == s["noise"]["base"]["std"][2]
        assert r["base_mz_bias"] == s["filter"]["base"]["bias"][5]
        joint = s["robot"]["joints"][1]
        assert r[f"{joint}_fit_rms"] == s["model_fit"]["joints"]["rms"][1]
        assert r["iso_verdict"] == "met throughout"  # these simulated cells detect 65 N
    html = (out / "fleet.html").read_text()
    assert html.count("data:image/svg+xml;base64,") >= 2 * len(CELLS)
    assert "Content-Security-Policy" in html and "<script" not in html


@pytest.mark.slow
def test_noise_doubling_is_flagged(local_fleet, fleet_logs):
    """The base force channels of the noisy cell change at its NOISY_FROM-th log, by a factor
    of about 2; no noise metric of the other cells, nor the noisy cell's moments, is flagged."""
    out, info = local_fleet
    flags = info["flags"]
    noise = [f for f in flags if f["metric"].endswith("_noise_std")]
    changed = {f["metric"]: f for f in noise if f["cell"] == NOISY_CELL and f["kind"] == "change"}
    assert set(changed) == {"base_fx_noise_std", "base_fy_noise_std", "base_fz_noise_std"}
    first_noisy = str(fleet_logs[NOISY_CELL][NOISY_FROM])
    for f in changed.values():
        assert f["log"] == first_noisy
        assert 1.8 < f["value"] / f["reference"] < 2.2
        assert f["score"] > f["threshold"]
    assert [f for f in noise if f["cell"] != NOISY_CELL or f["kind"] != "change"] == []
    table = pd.read_parquet(out / "fleet.parquet")
    row = table[table["log"] == first_noisy].iloc[0]
    assert "change:base_fx_noise_std" in list(row["flags"])
    assert f"cell {NOISY_CELL}" in (out / "fleet.html").read_text()


@pytest.mark.slow
def test_rerun_skips_finished_logs(local_fleet, fleet_logs):
    out, _ = local_fleet
    before = {p: p.stat().st_mtime_ns for p in out.glob("logs/*/summary.json")}
    root = fleet_logs["cell-a"][0].parents[1]
    info = _batch([str(root), "-o", str(out), "--workers", "2", "--no-report"])
    assert (info["analysed"], info["skipped"], info["failed"]) == (0, 20, 1)
    assert {p: p.stat().st_mtime_ns for p in out.glob("logs/*/summary.json")} == before
    # another cell file for one cell redoes that cell's logs, and only those
    cell_file = root / "cell-c" / "cell.toml"
    text = cell_file.read_text()
    try:
        cell_file.write_text("[detection]\nfalse_alarms_per_hour = 3.0\n")
        info = _batch([str(root / "cell-c"), "-o", str(out), "--workers", "2", "--no-report"])
    finally:
        cell_file.write_text(text)
    assert (info["analysed"], info["skipped"]) == (CELLS["cell-c"][1], 0)


@pytest.mark.slow
def test_ray_batch_equals_sequential_analyze(fleet_logs, sequential, tmp_path):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        root = fleet_logs["cell-a"][0].parents[1]
        out = tmp_path / "fleet"
        info = _batch([str(root), "-o", str(out), "--ray", "auto", "--no-report"])
    finally:
        ray.shutdown()
    assert (info["analysed"], info["skipped"], info["failed"]) == (20, 0, 1)
    got = _summaries(out)
    assert set(got) == set(sequential)
    for log, s in sequential.items():
        _assert_same(got[log], s, log)
    changed = {f["metric"] for f in info["flags"] if f["kind"] == "change"}
    assert {"base_fx_noise_std", "base_fy_noise_std", "base_fz_noise_std"} <= changed


def _assert_same(a: Any, b: Any, where: str) -> None:
    """Equal, floats to 1e-10 relative: Ray runs a task with OMP_NUM_THREADS=1, and the BLAS
    splits its sums by thread (a sequential run with OMP_NUM_THREADS=1 gives Ray's bits)."""
    if isinstance(a, float) and isinstance(b, float):
        assert a == pytest.approx(b, rel=1e-10, abs=1e-12), where
    elif isinstance(a, dict) and isinstance(b, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            _assert_same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list) and isinstance(b, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{where}[{i}]")
    else:
        assert a == b, where


def _group_alive(pgid: int) -> bool:
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            return True
    return False


def _done(out: Path) -> dict[Path, int]:
    return {p: p.stat().st_mtime_ns for p in out.glob("logs/*/.ftaudit-outputs.json")}


def _start(args: list[str]) -> subprocess.Popen[bytes]:
    code = "import sys; from ftaudit.cli import main; sys.argv[0] = 'ftaudit'; main()"
    return subprocess.Popen(
        [sys.executable, "-c", code, "batch", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,  # its own process group: the workers can be found and killed
    )


def _wait_for(out: Path, n: int, proc: subprocess.Popen[bytes], timeout: float = 120) -> None:
    end = time.monotonic() + timeout
    while len(_done(out)) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, "batch too slow"
        time.sleep(0.1)


@pytest.mark.slow
def test_killed_batch_resumes_without_redoing(fleet_logs, tmp_path):
    """SIGTERM (exit 130, workers gone) after 2 logs, SIGKILL of the whole process group after
    2 more, then a run to the end: no finished log is analysed again."""
    logs = [str(p) for p in fleet_logs["cell-a"] + fleet_logs["cell-c"][:2]]
    out = tmp_path / "fleet"
    args = [*logs, "-o", str(out), "--workers", "2", "--no-report", "-q"]
    proc = _start(args)
    _wait_for(out, 2, proc)
    proc.send_signal(signal.SIGTERM)  # the driver only
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    end = time.monotonic() + 10
    while _group_alive(proc.pid) and time.monotonic() < end:
        time.sleep(0.1)
    assert not _group_alive(proc.pid), "worker processes outlived the interrupted batch"
    first = _done(out)
    assert 2 <= len(first) < len(logs)

    proc = _start(args)
    _wait_for(out, len(first) + 2, proc)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    second = _done(out)
    assert first.items() <= second.items()  # nothing finished was written again
    assert len(second) < len(logs)

    proc = _start([*args[:-1], "--json"])
    stdout, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    info = json.loads(stdout)
    assert (info["analysed"], info["skipped"]) == (len(logs) - len(second), len(second))
    final = _done(out)
    assert second.items() <= final.items() and len(final) == len(logs)
    assert list(out.glob("logs/*/.*.tmp")) == []  # a killed worker's staged files are gone


def test_ray_missing_is_one_clear_line(tmp_path):
    """Without Ray installed (its import blocked), --ray is exit 2 naming the extra."""
    log = tmp_path / "x.mcap"
    log.write_bytes(b"x")
    code = (
        "import sys; sys.modules['ray'] = None; from ftaudit.cli import main; "
        "sys.argv[0] = 'ftaudit'; main()"
    )
    r = subprocess.run(
        [sys.executable, "-c", code, "batch", str(log), "-o", str(tmp_path / "f"), "--ray", "auto"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines() == [
        "ftaudit: error: --ray needs Ray, which is not installed: pip install 'ftaudit[ray]'"
    ]
    assert not (tmp_path / "f").exists()


def test_cell_id_from_the_cell_file_else_the_folder(tmp_path):
    """A cell file's [cell] id names the cell of the logs it serves (a fleet kept in folders
    by day); without one, or with a cell file that does not load (its log's job fails on its
    own), the cell is the log's folder."""
    logs = []
    for folder, text in (("day-1", '[cell]\nid = "cell-07"\n'), ("day-2", "[cell\n"),
                         ("cell-x", None)):  # fmt: skip
        (tmp_path / folder).mkdir()
        if text is not None:
            (tmp_path / folder / "cell.toml").write_text(text)
        logs.append(tmp_path / folder / "run.mcap")
    jobs = batch.make_jobs(logs, tmp_path / "fleet", None, None, False)
    assert [j.cell for j in jobs] == ["cell-07", "day-2", "cell-x"]
    assert jobs[1].config == str(tmp_path / "day-2" / "cell.toml")
    given = tmp_path / "all.toml"
    given.write_text('[cell]\nid = "line-3"\n')
    assert {j.cell for j in batch.make_jobs(logs, tmp_path / "f", given, None, False)} == {"line-3"}


@pytest.mark.parametrize("bad", ['id = ""', 'id = "a/b"', 'id = " x"', "id = 7", 'name = "x"'])
def test_bad_cell_id_is_refused(tmp_path, bad):
    cell = tmp_path / "cell.toml"
    cell.write_text(f"[cell]\n{bad}\n")
    with pytest.raises(ConfigError, match=r"cell file .*cell"):
        load_config(cell)


def test_ray_address_forms():
    assert batch.ray_endpoint("auto") is None and batch.ray_endpoint("local") is None
    assert batch.ray_endpoint("10.0.0.5:6379") == ("10.0.0.5", 6379)
    assert batch.ray_endpoint("ray://head.cell:10001") == ("head.cell", 10001)
    assert batch.ray_endpoint("[::1]:6379") == ("::1", 6379)
    assert batch.ray_endpoint("head.cell") is None and batch.ray_endpoint(":6379") is None


def test_unreachable_ray_address_is_one_clear_line(tmp_path):
    """--ray HOST:PORT where nothing listens: exit 2 at once naming the address (ray.init would
    retry it for minutes), before any output is made."""
    pytest.importorskip("ray")
    import socket

    with socket.socket() as s:  # a port nothing listens on once closed
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    log = tmp_path / "x.mcap"
    log.write_bytes(b"x")
    code = "import sys; from ftaudit.cli import main; sys.argv[0] = 'ftaudit'; main()"
    address = f"127.0.0.1:{port}"
    out = str(tmp_path / "f")
    r = subprocess.run(
        [sys.executable, "-c", code, "batch", str(log), "-o", out, "--ray", address],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"ftaudit: error: --ray {address}: nothing answers at 127.0.0.1")
    assert "ray start --head" in lines[0]
    assert not (tmp_path / "f").exists()


def test_failures_do_not_stop_the_batch(tmp_path):
    """Unreadable and missing logs are failures with the reader's message and exit code; the
    fleet outputs are written; exit 1."""
    (tmp_path / "c1").mkdir()
    (tmp_path / "c1" / "a.mcap").write_bytes(b"junk")
    (tmp_path / "c1" / "empty.bag").write_bytes(b"")
    out = tmp_path / "fleet"
    r = runner.invoke(app, ["batch", str(tmp_path / "c1"), str(tmp_path / "nope.mcap"), "-o",
                            str(out), "--workers", "1"])  # fmt: skip
    assert r.exit_code == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 3 and all(ln.startswith("ftaudit: ") for ln in lines)
    assert any("nope.mcap" in ln and "(exit 3)" in ln for ln in lines)
    table = pd.read_parquet(out / "fleet.parquet")
    assert sorted(table["status"]) == ["failed", "failed"]  # the missing one has no key
    assert set(table["exit_code"]) == {3}
    assert "a.mcap" in (out / "fleet.html").read_text()


def test_fleet_folder_not_ours_is_refused(tmp_path):
    (tmp_path / "fleet").mkdir()
    (tmp_path / "fleet" / "fleet.html").write_text("mine")
    (tmp_path / "a.mcap").write_bytes(b"junk")
    r = runner.invoke(app, ["batch", str(tmp_path / "a.mcap"), "-o", str(tmp_path / "fleet")])
    assert r.exit_code == 6 and "--force" in r.stderr
    assert (tmp_path / "fleet" / "fleet.html").read_text() == "mine"


def test_change_point_finds_a_step():
    rng = np.random.default_rng(1)
    x = np.r_[rng.normal(1.0, 0.05, 7), rng.normal(2.0, 0.05, 5)]
    cp = fleet.change_point(x)
    assert cp is not None and cp.index == 7
    assert abs(cp.before - 1.0) < 0.05 and abs(cp.after - 2.0) < 0.05
    assert fleet.change_point(x[:7]) is None
    assert fleet.change_point(np.ones(10)) is None
    assert fleet.change_point(np.r_[np.ones(4), 2 * np.ones(4)]).index == 4  # no scatter


def test_change_point_false_alarms_within_alpha():
    """On Gaussian series of 6..40 logs, at most CHANGE_ALPHA false changes per series: the
    count over 3000 series stays within the binomial bound (P(X > 10) < 1e-4 at 3 expected)."""
    rng = np.random.default_rng(2)
    n_series = 3000
    false = sum(
        fleet.change_point(rng.normal(0, 1, int(n))) is not None
        for n in rng.integers(6, 41, n_series)
    )
    assert false <= 10, false


def test_outlier_flags_a_spike():
    rng = np.random.default_rng(3)
    x = rng.normal(5.0, 0.1, 12)
    x[8] = 7.0  # 20 sigma: at 12 logs the test needs 6.4 studentized deviations
    mask, t, threshold = fleet.outliers(x)
    assert np.flatnonzero(mask).tolist() == [8] and t[8] > threshold
    assert np.abs(fleet.robust_z(x))[8] > fleet.ROBUST_Z
    assert fleet.change_point(x) is None  # a spike is not a step
    assert not fleet.outliers(x[:4])[0].any()  # too short a stretch


def test_outlier_false_alarms_within_alpha():
    """On Gaussian series of 5..40 logs, at most OUTLIER_ALPHA false outlier series: the count
    over 3000 series stays within the binomial bound (P(X > 10) < 1e-4 at 3 expected)."""
    rng = np.random.default_rng(4)
    false = sum(
        bool(fleet.outliers(rng.normal(0, 1, int(n)))[0].any()) for n in rng.integers(5, 41, 3000)
    )
    assert false <= 10, false


@pytest.fixture(scope="module")
def one_log(tmp_path_factory) -> Path:
    """One short log in a cell folder."""
    path = tmp_path_factory.mktemp("one") / "cell-x" / "run.mcap"
    path.parent.mkdir()
    cfg = _sim_config("lwa4d", 7, WHITE_FORCE)
    sim.write_simulation(sim.simulate(cfg), path, LogFormat.ROS2_MCAP, cfg)
    return path


def test_hostile_manifests_delete_nothing_outside_the_fleet(one_log, tmp_path):
    """The fleet folder's manifest and the log folder's manifest name files outside the fleet
    (``..``, absolute, through a symlink leading out, a NUL): the batch completes (exit 0),
    every victim is intact, and each ignored name is a warning line on stderr."""
    from .test_outputs import hostile_manifest

    out = tmp_path / "fleet"
    names = hostile_manifest(out, tmp_path / "outside")
    folder = out / "logs" / batch.log_key(one_log)
    names |= hostile_manifest(folder, tmp_path / "outside-2")
    before = {v: v.read_bytes() for v in names.values()}
    r = runner.invoke(app, ["batch", str(one_log), "-o", str(out), "--workers", "1", "--no-report"])
    assert r.exit_code == 0, r.output
    assert {v: v.read_bytes() for v in names.values()} == before
    warnings = [ln for ln in r.stderr.splitlines() if ln.startswith("ftaudit: warning: ")]
    assert len(warnings) == 8, r.stderr
    assert sum(ln.startswith(f"ftaudit: warning: {one_log}: ") for ln in warnings) == 4
    assert (folder / "summary.json").is_file() and (out / "fleet.parquet").is_file()
    assert set(json.loads((out / ".ftaudit-outputs.json").read_text())["files"]) == set(
        fleet.OUTPUTS
    )


def test_a_log_folder_leading_out_of_the_fleet_is_refused(tmp_path):
    """logs/<sha256> a symlink to a folder outside the fleet: that log fails (exit 6 in its
    outcome, the batch exit 1) and nothing is written outside."""
    log = tmp_path / "a.mcap"
    log.write_bytes(b"junk")
    outside = tmp_path / "outside"
    outside.mkdir()
    out = tmp_path / "fleet"
    (out / "logs").mkdir(parents=True)
    (out / "logs" / batch.log_key(log)).symlink_to(outside, target_is_directory=True)
    info = _batch([str(log), "-o", str(out), "--workers", "1"])
    (o,) = info["outcomes"]
    assert o["status"] == "failed" and o["exit_code"] == 6
    assert "not inside the fleet folder" in o["error"]
    assert list(outside.iterdir()) == []


def test_fleet_folder_inside_an_input_log_is_refused(tmp_path):
    """-o under a rosbag2 folder among the inputs (named, or found in a folder searched):
    exit 2, one line, before any work; nothing written into the log."""
    bag = tmp_path / "logs" / "bag"
    cfg = _sim_config("lwa4d", 8, WHITE_FORCE)
    sim.write_simulation(sim.simulate(replace(cfg, duration_s=1.0)), bag, LogFormat.ROS2_MCAP, cfg)
    before = sorted(p.name for p in bag.iterdir())
    for inputs in ([bag], [tmp_path / "logs"]):
        r = runner.invoke(app, ["batch", *map(str, inputs), "-o", str(bag / "fleet")])
        assert r.exit_code == 2, r.output
        assert r.stderr.count("\n") == 1 and "inside the input log" in r.stderr
        assert sorted(p.name for p in bag.iterdir()) == before


def test_cells_of_symlinked_logs_are_the_folders_the_user_made(tmp_path):
    """Logs kept in one data folder and linked into cell folders (a file link, a relative link,
    a linked folder) are in the cells of the links' folders, not all in 'data'; a cell.toml
    beside a link serves it."""
    data = tmp_path / "data"
    data.mkdir()
    for seed, name in enumerate(("a.mcap", "b.mcap", "c.mcap")):
        cfg = replace(_sim_config("lwa4d", seed, 0.3), duration_s=3.0)
        sim.write_simulation(sim.simulate(cfg), data / name, LogFormat.ROS2_MCAP, cfg)
    other = tmp_path / "elsewhere" / "data"
    other.mkdir(parents=True)
    os.replace(data / "c.mcap", other / "c.mcap")
    cells = tmp_path / "cells"
    (cells / "cell-A").mkdir(parents=True)
    (cells / "cell-B").mkdir()
    (cells / "cell-A" / "a.mcap").symlink_to(data / "a.mcap")
    (cells / "cell-B" / "b.mcap").symlink_to(Path("..") / ".." / "data" / "b.mcap")
    (cells / "cell-B" / "cell.toml").write_text('[robot]\nname = "lwa4d"\n')
    (cells / "cell-C").symlink_to(other, target_is_directory=True)
    jobs = batch.make_jobs(batch.find_logs([cells]), tmp_path / "f", None, None, False)
    assert sorted(j.cell for j in jobs) == ["cell-A", "cell-B", "cell-C"]
    assert {j.cell: j.config for j in jobs}["cell-B"] == str(cells / "cell-B" / "cell.toml")
    out = tmp_path / "fleet"
    r = CliRunner().invoke(app, ["batch", str(cells), "-o", str(out), "--workers", "1",
                                 "--no-report", "-q"])  # fmt: skip
    assert r.exit_code == 0, r.output
    table = pd.read_parquet(out / "fleet.parquet")
    assert sorted(table["cell"]) == ["cell-A", "cell-B", "cell-C"]
