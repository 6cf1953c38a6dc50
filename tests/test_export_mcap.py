"""results.mcap: the analysis as ROS 2 topics, read back with mcap + mcap_ros2 and with rosbags.

The log is simulated (noisy sensors, 2 ms F/T clock offset, two contacts) with a 50 ms hole in
the joint stream and a 100 ms hole in the F/T stream, so that both layouts have invalid samples
that must not be published.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from ftaudit import dynamics, ingest, pipeline
from ftaudit import simulate as sim
from ftaudit import summary as summaries
from ftaudit.analysis import Analysis
from ftaudit.config import CellConfig
from ftaudit.contact.arrows import ARROW_M_PER_N, ARROW_MAX_M
from ftaudit.contact.surfaces import link_surfaces
from ftaudit.errors import ReportError
from ftaudit.ingest.typestores import ros2_store
from ftaudit.outputs import results_encoding as results_mod
from ftaudit.outputs import results_record, write_results_mcap
from ftaudit.outputs.results_encoding import (
    array_encoder,
    joint_state_encoder,
    results_series,
    wrench_encoder,
    write_results,
)
from ftaudit.records import LogFormat

from .conftest import noisy_config

QUANTITIES = ("expected", "residual", "external", "bias")
TYPES = {
    **{f"/ftaudit/joints/{q}": "sensor_msgs/msg/JointState" for q in QUANTITIES},
    **{f"/ftaudit/base/{q}": "geometry_msgs/msg/WrenchStamped" for q in QUANTITIES},
    "/ftaudit/mdf": "std_msgs/msg/Float64MultiArray",
    "/ftaudit/events": "std_msgs/msg/String",
    "/ftaudit/in_event": "std_msgs/msg/Bool",
    "/ftaudit/contacts": "visualization_msgs/msg/MarkerArray",
}
SPHERE, ARROW, TEXT = 2, 0, 9  # visualization_msgs/Marker types


def _cut(stream: Any, t0_s: float, t1_s: float) -> Any:
    """The stream (joint or wrench) without its samples stamped in [t0_s, t1_s) after its first."""
    t = (stream.header_ns - stream.header_ns[0]) * 1e-9
    keep = (t < t0_s) | (t >= t1_s)
    columns = {f.name: getattr(stream, f.name) for f in fields(stream)}
    return replace(stream, **{k: v[keep] for k, v in columns.items() if isinstance(v, np.ndarray)})


@dataclass(frozen=True)
class Exported:
    a: Analysis
    summary: dict[str, Any]
    path: Path


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> Exported:
    folder = tmp_path_factory.mktemp("export_mcap")
    cfg = noisy_config(duration_s=4.0)
    res = sim.simulate(cfg)
    assert res.base is not None
    log = folder / "log.mcap"
    ingest.write_log(
        log,
        LogFormat.ROS2_MCAP,
        joints=[_cut(res.joints, 0.60, 0.65)],
        wrenches=[_cut(res.base, 2.20, 2.30)],
        robot_description=res.robot_description,
    )
    a = pipeline.analyze(log, CellConfig())
    path = folder / "out" / "results.mcap"
    write_results_mcap(a, path)
    return Exported(a, json.loads(json.dumps(summaries.summary(a))), path)


@dataclass(frozen=True)
class Msg:
    """One message read back: log and publish time (ns), header stamp (ns or None), content."""

    log_ns: int
    publish_ns: int | None
    stamp_ns: int | None
    values: Any
    frame: str | None = None
    label: str | None = None


def _content(msgtype: str, m: Any, log_ns: int, publish_ns: int | None) -> Msg:
    """The same normalised record from an mcap_ros2 or a rosbags message object."""
    stamp = frame = label = None
    if hasattr(m, "header"):
        stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        frame = m.header.frame_id
    if msgtype == "sensor_msgs/msg/JointState":
        assert len(m.position) == 0 and len(m.velocity) == 0
        values: Any = (tuple(m.name), np.asarray(m.effort, dtype=float))
    elif msgtype == "geometry_msgs/msg/WrenchStamped":
        f, t = m.wrench.force, m.wrench.torque
        values = np.array([f.x, f.y, f.z, t.x, t.y, t.z])
    elif msgtype == "std_msgs/msg/Float64MultiArray":
        assert len(m.layout.dim) == 1 and m.layout.data_offset == 0
        label = m.layout.dim[0].label
        values = np.asarray(m.data, dtype=float)
    elif msgtype == "visualization_msgs/msg/MarkerArray":
        values = tuple(_marker(k) for k in m.markers)
    else:
        values = m.data
    return Msg(log_ns, publish_ns, stamp, values, frame, label)


@dataclass(frozen=True)
class Marker:
    frame: str
    stamp_ns: int
    type: int
    id: int
    position: tuple[float, ...]
    points: tuple[tuple[float, ...], ...]
    lifetime_ns: int
    frame_locked: bool
    text: str


def _marker(k: Any) -> Marker:
    return Marker(
        k.header.frame_id,
        k.header.stamp.sec * 1_000_000_000 + k.header.stamp.nanosec,
        k.type,
        k.id,
        (k.pose.position.x, k.pose.position.y, k.pose.position.z),
        tuple((p.x, p.y, p.z) for p in k.points),
        k.lifetime.sec * 1_000_000_000 + k.lifetime.nanosec,
        bool(k.frame_locked),
        k.text,
    )


def _read_mcap(path: Path) -> tuple[dict[str, str], dict[str, list[Msg]], dict[str, Any]]:
    types: dict[str, str] = {}
    out: dict[str, list[Msg]] = {}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None
        for ch in summary.channels.values():
            schema = summary.schemas[ch.schema_id]
            assert ch.message_encoding == "cdr" and schema.encoding == "ros2msg"
            assert schema.data  # the full definition, so viewers need no ROS install
            types[ch.topic] = schema.name
            out[ch.topic] = []
        for schema, ch, msg, m in reader.iter_decoded_messages(log_time_order=False):
            out[ch.topic].append(_content(schema.name, m, msg.log_time, msg.publish_time))
        metadata = {rec.name: dict(rec.metadata) for rec in reader.iter_metadata()}
    return types, out, metadata


def _read_rosbags(path: Path) -> tuple[dict[str, str], dict[str, list[Msg]]]:
    with AnyReader([path]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        out: dict[str, list[Msg]] = {c.topic: [] for c in reader.connections}
        for conn, t, raw in reader.messages():
            m = reader.deserialize(raw, conn.msgtype)
            out[conn.topic].append(_content(conn.msgtype, m, t, None))
    return types, out


def _check_contents(e: Exported, types: dict[str, str], topics: dict[str, list[Msg]]) -> None:
    a = e.a
    t_ns = a.grid.t_ns
    assert types == TYPES
    for layout, lay in (("joints", a.residuals.joints), ("base", a.residuals.base)):
        assert lay is not None
        out = a.events.filters[layout].run.outputs(("e", "b"))
        arrays = {"expected": lay.pred, "residual": lay.res, "external": out["e"], "bias": out["b"]}
        valid = lay.valid
        assert 0 < valid.sum() < valid.size  # the holes made invalid samples
        for q in QUANTITIES:
            msgs = topics[f"/ftaudit/{layout}/{q}"]
            assert len(msgs) == int(valid.sum())
            stamps = np.array([m.stamp_ns for m in msgs])
            np.testing.assert_array_equal(stamps, t_ns[valid])
            np.testing.assert_array_equal([m.log_ns for m in msgs], t_ns[valid])
            if msgs[0].publish_ns is not None:
                np.testing.assert_array_equal([m.publish_ns for m in msgs], t_ns[valid])
            if layout == "joints":
                assert {m.values[0] for m in msgs} == {a.robot.joint_names}
                assert {m.frame for m in msgs} == {""}
                got = np.vstack([m.values[1] for m in msgs])
            else:
                assert {m.frame for m in msgs} == {a.base_frame} == {sim.BASE_FRAME}
                got = np.vstack([m.values for m in msgs])
            np.testing.assert_array_equal(got, arrays[q][valid])  # float64, bit for bit

    det = a.detectability
    posed = a.grid.valid[det.idx]
    assert 0 < posed.sum() < posed.size
    msgs = topics["/ftaudit/mdf"]
    assert {m.label for m in msgs} == {"joints,base"} and tuple(det.mdf) == ("joints", "base")
    np.testing.assert_array_equal([m.log_ns for m in msgs], t_ns[det.idx[posed]])
    got = np.vstack([m.values for m in msgs])
    np.testing.assert_array_equal(got[:, 0], det.mdf["joints"][posed])
    np.testing.assert_array_equal(got[:, 1], det.mdf["base"][posed])

    events = topics["/ftaudit/events"]
    assert len(a.events.events) >= 2 and len(events) == len(e.summary["events"])
    for msg, ev, expected in zip(events, a.events.events, e.summary["events"], strict=True):
        payload = json.loads(msg.values)
        assert msg.log_ns == payload.pop("t_start_ns") == t_ns[ev.start]
        assert payload.pop("t_end_ns") == t_ns[ev.end]
        assert payload == expected

    _check_contacts(a, topics["/ftaudit/contacts"])

    mask = a.events.mask
    flips = topics["/ftaudit/in_event"]
    assert flips[0].log_ns == t_ns[0] and flips[0].values is bool(mask[0])
    assert len(flips) == 1 + int(np.count_nonzero(mask[1:] != mask[:-1])) >= 5
    at = np.searchsorted(t_ns, [m.log_ns for m in flips])
    np.testing.assert_array_equal(t_ns[at], [m.log_ns for m in flips])
    rebuilt = np.repeat([m.values for m in flips], np.diff(np.append(at, t_ns.size)))
    np.testing.assert_array_equal(rebuilt, mask)


def _check_contacts(a: Analysis, msgs: list[Msg]) -> None:
    """One MarkerArray per event whose contact has a point, at that estimate's strongest
    sample: per placed layout a sphere at the point in the link's frame, the force as an arrow
    into it (its direction, rotated to F_0 by pinocchio's placement of the frame, the force's),
    a text; each as long-lived as its event."""
    t_ns = a.grid.t_ns
    surfaces = link_surfaces(a.robot)
    placed = [(n, ev) for n, ev in enumerate(a.events.events, 1)
              if any(c.best is not None and c.best.point_link_m is not None
                     for c in ev.contact.values())]  # fmt: skip
    assert len(placed) >= 1 and len(msgs) == len(placed)
    for msg, (n, ev) in zip(msgs, placed, strict=True):
        layouts = {k: c for k, c in ev.contact.items() if c.best and c.best.point_link_m}
        first = next(iter(layouts.values()))
        assert first.strongest is not None
        assert msg.log_ns == t_ns[ev.start + first.strongest]
        assert t_ns[ev.start] <= msg.log_ns <= t_ns[ev.end]
        markers = msg.values
        assert len({m.id for m in markers}) == len(markers)
        assert {m.lifetime_ns for m in markers} == {int(t_ns[ev.end] - t_ns[ev.start])}
        assert all(m.frame_locked and m.stamp_ns == msg.log_ns for m in markers)
        spheres = [m for m in markers if m.type == SPHERE]
        arrows = [m for m in markers if m.type == ARROW]
        texts = [m for m in markers if m.type == TEXT]
        assert len(spheres) == len(texts) == len(layouts)
        for (name, c), sphere, text in zip(layouts.items(), spheres, texts, strict=True):
            b = c.best
            assert b is not None and b.point_link_m is not None
            frame = surfaces.of(b.link).frame
            assert sphere.frame == frame and f"event {n} ({name}): {b.link}" in text.text
            np.testing.assert_allclose(sphere.position, b.point_link_m, atol=1e-12)
            if b.force_world_N is None:
                continue
            arrow = next(m for m in arrows if m.id == sphere.id + 1)
            tail, tip = np.array(arrow.points)
            np.testing.assert_allclose(tip, b.point_link_m, atol=1e-12)
            R = dynamics.frame_motion(a.robot, np.array([c.q_rad]), frame)[0][0]
            F = np.asarray(b.force_world_N)
            size = np.linalg.norm(F)
            expected = min(ARROW_M_PER_N * size, ARROW_MAX_M) * F / size
            np.testing.assert_allclose(R @ (tip - tail), expected, atol=1e-9)


def test_results_read_back_with_mcap_ros2(exported):
    types, topics, metadata = _read_mcap(exported.path)
    _check_contents(exported, types, topics)
    meta = metadata["ftaudit"]
    assert meta["joint_topic"] == sim.JOINT_TOPIC and meta["base_topic"] == sim.BASE_TOPIC
    assert exported.a.inputs[0].sha256 in meta["input_0"]


def test_results_read_back_with_rosbags(exported):
    types, topics = _read_rosbags(exported.path)
    _check_contents(exported, types, topics)


def test_results_are_in_log_time_order(exported):
    with exported.path.open("rb") as f:
        times = [m.log_time for _, _, m in make_reader(f).iter_messages(log_time_order=False)]
    assert times == sorted(times)


def test_bulk_encoding_equals_rosbags_per_message(exported, tmp_path):
    """The numpy fast path gives the bytes rosbags' serialize_cdr gives, message for message."""
    record = results_record(exported.a)
    store = ros2_store()
    bulk = results_series(store, record)
    reference = results_series(store, record, reference=True)
    assert [s.topic for s in bulk] == [s.topic for s in reference] == list(TYPES)
    for b, r in zip(bulk, reference, strict=True):
        fast, plain = list(b.payloads), list(r.payloads)
        assert len(fast) == len(plain) == b.log_ns.size, b.topic
        assert fast == plain, b.topic
    ref_path = tmp_path / "reference.mcap"
    write_results(ref_path, record, reference=True)
    assert ref_path.read_bytes() == exported.path.read_bytes()


@pytest.mark.parametrize("frame_len", range(9))
def test_bulk_encoders_over_alignments_and_special_values(frame_len):
    """Every string padding (frame id 0..8 characters, names 1..5) and values that must survive
    bit for bit: +-inf, -0.0, subnormals, huge; stamps before the epoch and at a second's edge."""
    rng = np.random.default_rng(frame_len)
    store = ros2_store()
    n = 3 * 4096 + 17  # more than one block
    t_ns = np.sort(rng.integers(-3 * 10**9, 2**31 * 10**9 - 1, n)).astype(np.int64)
    t_ns[:3] = (-1, 0, 999_999_999)
    keep = rng.random(n) > 0.2
    names = tuple("j" * (1 + (frame_len + k) % 5) for k in range(1 + frame_len % 7))
    encoders = [
        joint_state_encoder(store, names),
        wrench_encoder(store, "f" * frame_len),
        array_encoder(store, tuple(names)),
    ]
    for enc in encoders:
        v = rng.normal(scale=100.0, size=(n, enc.width))
        v[:5].flat[:5] = (np.inf, -np.inf, -0.0, 5e-324, 1.7e308)
        assert list(enc.bulk(t_ns, v, keep)) == list(enc.reference(t_ns, v, keep)), enc.msgtype
        assert len(list(enc.bulk(t_ns, v))) == n


def test_export_leaves_no_temp_file_when_the_rename_fails(exported, tmp_path):
    target = tmp_path / "out" / "results.mcap"
    target.mkdir(parents=True)  # a folder where the file should go: the rename fails
    with pytest.raises(ReportError, match=r"results\.mcap"):
        write_results_mcap(exported.a, target)
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["results.mcap"]
    assert target.is_dir()


def test_export_leaves_no_temp_file_when_writing_fails(exported, tmp_path, monkeypatch):
    def full_disk(path: Path, *args: Any, **kwargs: Any) -> None:
        path.write_bytes(b"\x89MCAP0\r\npartial")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(results_mod, "write_mcap", full_disk)
    target = tmp_path / "out" / "results.mcap"
    with pytest.raises(ReportError, match="No space left on device"):
        write_results_mcap(exported.a, target)
    assert list((tmp_path / "out").iterdir()) == []


def test_export_into_a_path_below_a_file(exported, tmp_path):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("x")
    with pytest.raises(ReportError, match="not_a_folder"):
        write_results_mcap(exported.a, blocker / "results.mcap")
    assert [p.name for p in tmp_path.iterdir()] == ["not_a_folder"]


def test_arrays_that_do_not_fit_together(exported, tmp_path):
    record = results_record(exported.a)
    assert record.joints is not None
    bad = replace(record, joints=replace(record.joints, residual=record.joints.residual[:-1]))
    with pytest.raises(ReportError, match=r"joints\.residual has shape"):
        write_results(tmp_path / "bad.mcap", bad)
    assert not (tmp_path / "bad.mcap").exists()
