"""Write ftaudit's results as ROS 2 topics into one MCAP file, to open beside the analysed log.

Messages are cdr-encoded with ros2msg schemas. Every message's log time (and publish time, and
``header.stamp`` where the type has one) is the analysis grid's time: the joint stream's header
clock in int64 ns, the clock on which the base sensor's offset is already compensated. The topics
therefore line up with the log's joint states stamp for stamp; in a viewer that orders by log time
they sit at the joint states' header stamps, which the log's own receive times trail by the
recorder latency.

Per layout present (``joints``: joint torque sensors, ``base``: the base F/T sensor), one message
per valid sample of the layout (invalid samples, in gaps or outside a stream, are not published):

=============================  ==================================================================
``/ftaudit/<layout>/expected``  the model's prediction at zero external load
``/ftaudit/<layout>/residual``  measured minus expected
``/ftaudit/<layout>/external``  the residual filter's external effect (0 outside events)
``/ftaudit/<layout>/bias``      the residual filter's sensor bias (including drift)
=============================  ==================================================================

``joints`` topics are ``sensor_msgs/msg/JointState`` (``name`` = the model's joint names,
``effort`` in N m, ``position`` and ``velocity`` empty, ``header.frame_id`` empty); ``base`` topics
are ``geometry_msgs/msg/WrenchStamped`` (``header.frame_id`` = the base sensor's frame, force N,
torque N m, robot-on-mount convention).

Then:

- ``/ftaudit/mdf``, ``std_msgs/msg/Float64MultiArray``: the minimum detectable EE force (worst
  direction, N; inf where a direction is blind), ``data[k]`` for the k-th layout named in
  ``layout.dim[0].label`` (comma-separated, e.g. ``joints,base``). Published at the poses the
  analysis evaluated (at most ``observability.MAX_POSES``, evenly spaced, so decimated on long
  logs), valid ones only.
- ``/ftaudit/events``, ``std_msgs/msg/String``: one JSON object per collision event at its start
  (the event as in summary.json, plus ``t_start_ns`` / ``t_end_ns`` on the grid clock).
- ``/ftaudit/in_event``, ``std_msgs/msg/Bool``: the event mask, at the first sample and at each
  change.
- ``/ftaudit/contacts``, ``visualization_msgs/msg/MarkerArray``: where each event touched the
  robot (``contact_markers``), one array per event with a placed point, at the strongest sample
  of its contact estimate.

The per-sample topics differ between messages only in the stamp and the values, so they are
encoded in bulk: rosbags serializes one message with sentinel stamp and values, which gives the
byte template and (by finding the sentinels in it) the offsets of both; numpy then fills blocks
of copies. ``write_results(..., reference=True)`` serializes every message with rosbags instead;
the tests check that both give the same bytes. ``write_results`` writes ``path`` in place;
``ftaudit.outputs.write_results_mcap`` writes through a temporary file and renames it.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.typesys.store import Typestore

from ftaudit.errors import ReportError
from ftaudit.ingest.columns import JOINT_STATE, STRING, WRENCH_STAMPED
from ftaudit.ingest.formats import LIBRARY_ERRORS, describe
from ftaudit.ingest.typestores import ros2_store
from ftaudit.ingest.write import Encoded, split_stamps, write_mcap
from ftaudit.outputs.contact_markers import MARKER_ARRAY, ContactMarker, marker_array

FLOAT64_ARRAY = "std_msgs/msg/Float64MultiArray"
BOOL = "std_msgs/msg/Bool"
PREFIX = "/ftaudit"
QUANTITIES = ("expected", "residual", "external", "bias")
_BLOCK = 4096  # messages encoded per numpy block
_SENTINEL_STAMP = (0x5A3C1E0F, 0x2B4D6F81)  # (sec, nanosec) with bytes unlike a name or frame
_SEC_RANGE = (-(2**31), 2**31 - 1)  # builtin_interfaces/Time.sec is int32

Build = Callable[[int, int, np.ndarray], Any]


@dataclass(frozen=True)
class LayoutResults:
    """One layout's results on the grid: (M, m) float64 in channel units (N m; N and N m for the
    base); ``external``/``bias`` None when the layout was not filtered; ``valid`` (M,) bool."""

    names: tuple[str, ...]
    expected: np.ndarray
    residual: np.ndarray
    external: np.ndarray | None
    bias: np.ndarray | None
    valid: np.ndarray


@dataclass(frozen=True)
class Results:
    """What ``write_results`` writes (topics in the module docstring).

    t_ns: (M,) int64 grid times (joint header clock, ns) = log time = header stamp.
    joints / base: the layouts present (``base.names`` the six channels ``fx .. mz``).
    base_frame: the base sensor's frame id. mdf_layouts: (L,) names of the columns of mdf_N;
    mdf_t_ns: (P,) int64 ns and mdf_N: (P, L) N, the poses to publish. event_t_ns: (E,) int64 ns
    (each event's start) and event_json: E JSON texts. in_event: (M,) bool event mask.
    metadata: written as the MCAP metadata record ``ftaudit``. contact_t_ns: (C,) int64 ns and
    contacts: C events' markers, one MarkerArray each.
    """

    t_ns: np.ndarray
    joints: LayoutResults | None
    base: LayoutResults | None
    base_frame: str
    mdf_layouts: tuple[str, ...]
    mdf_t_ns: np.ndarray
    mdf_N: np.ndarray
    event_t_ns: np.ndarray
    event_json: tuple[str, ...]
    in_event: np.ndarray
    metadata: Mapping[str, str] = field(default_factory=dict)
    contact_t_ns: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int64))
    contacts: tuple[tuple[ContactMarker, ...], ...] = ()


def _find(raw: bytes, pattern: bytes, what: str, msgtype: str) -> int:
    at = raw.find(pattern)
    if at < 0 or raw.rfind(pattern) != at:
        raise RuntimeError(f"cannot locate the {what} in a serialized {msgtype} template")
    return at


class FixedEncoder:
    """CDR encoder of a message type whose bytes vary only in the stamp and ``width`` float64
    values (fixed names, frame id and array lengths): bulk with numpy, or per message."""

    def __init__(
        self, store: Typestore, msgtype: str, build: Build, width: int, stamped: bool
    ) -> None:
        self.msgtype = msgtype
        self.width = width
        self._build = build
        self._serialize = store.serialize_cdr
        sentinel = -np.pi * (1.0 + np.arange(width)) / 7.0
        sec, nsec = _SENTINEL_STAMP
        raw = bytes(self._serialize(build(sec, nsec, sentinel), msgtype))
        self.template = np.frombuffer(raw, dtype=np.uint8)
        self.values_at = _find(raw, sentinel.astype("<f8").tobytes(), "values", msgtype)
        self.stamp_at = (
            _find(raw, struct.pack("<iI", sec, nsec), "stamp", msgtype) if stamped else None
        )

    def bulk(
        self, t_ns: np.ndarray, values: np.ndarray, keep: np.ndarray | None = None
    ) -> Iterator[bytes]:
        """Serialized messages of the samples ``keep`` (all when None): stamp ``t_ns`` (M,) ns,
        values (M, width), encoded ``_BLOCK`` at a time."""
        size = self.template.size
        v0, v1 = self.values_at, self.values_at + 8 * self.width
        for b in range(0, t_ns.shape[0], _BLOCK):
            rows = slice(b, b + _BLOCK)
            v = np.asarray(values[rows], dtype="<f8")
            t = t_ns[rows]
            if keep is not None:
                v, t = v[keep[rows]], t[keep[rows]]
            n = t.shape[0]
            out = np.empty((n, size), dtype=np.uint8)
            out[:] = self.template
            out[:, v0:v1] = np.ascontiguousarray(v).view(np.uint8).reshape(n, v1 - v0)
            if self.stamp_at is not None:
                s = self.stamp_at
                sec, nsec = split_stamps(t)
                out[:, s : s + 4] = sec.astype("<i4").view(np.uint8).reshape(n, 4)
                out[:, s + 4 : s + 8] = nsec.astype("<u4").view(np.uint8).reshape(n, 4)
            blob = out.tobytes()
            for i in range(0, n * size, size):
                yield blob[i : i + size]

    def reference(
        self, t_ns: np.ndarray, values: np.ndarray, keep: np.ndarray | None = None
    ) -> Iterator[bytes]:
        """The same messages, each built as a message object and serialized by rosbags."""
        rows = np.arange(t_ns.shape[0]) if keep is None else np.flatnonzero(keep)
        sec, nsec = split_stamps(t_ns[rows])
        v = np.ascontiguousarray(np.asarray(values, dtype=np.float64)[rows])
        for s, ns, row in zip(sec.tolist(), nsec.tolist(), v, strict=True):
            yield bytes(self._serialize(self._build(s, ns, row), self.msgtype))


def joint_state_encoder(store: Typestore, names: tuple[str, ...]) -> FixedEncoder:
    """JointState with ``name`` = names, effort = the values, position/velocity empty."""
    js_t = store.types[JOINT_STATE]
    header_t = store.types["std_msgs/msg/Header"]
    time_t = store.types["builtin_interfaces/msg/Time"]
    empty = np.empty(0, dtype=np.float64)

    def build(sec: int, nsec: int, v: np.ndarray) -> Any:
        return js_t(header_t(time_t(sec, nsec), ""), list(names), empty, empty, v)

    return FixedEncoder(store, JOINT_STATE, build, len(names), stamped=True)


def wrench_encoder(store: Typestore, frame_id: str) -> FixedEncoder:
    """WrenchStamped in ``frame_id``; values [fx, fy, fz, mx, my, mz]."""
    stamped_t = store.types[WRENCH_STAMPED]
    wrench_t = store.types["geometry_msgs/msg/Wrench"]
    vec_t = store.types["geometry_msgs/msg/Vector3"]
    header_t = store.types["std_msgs/msg/Header"]
    time_t = store.types["builtin_interfaces/msg/Time"]

    def build(sec: int, nsec: int, v: np.ndarray) -> Any:
        f, m = v[:3].tolist(), v[3:].tolist()
        return stamped_t(
            header_t(time_t(sec, nsec), frame_id), wrench_t(force=vec_t(*f), torque=vec_t(*m))
        )

    return FixedEncoder(store, WRENCH_STAMPED, build, 6, stamped=True)


def array_encoder(store: Typestore, labels: tuple[str, ...]) -> FixedEncoder:
    """Float64MultiArray of len(labels) values, one dimension labelled ``"a,b,..."``."""
    array_t = store.types[FLOAT64_ARRAY]
    layout_t = store.types["std_msgs/msg/MultiArrayLayout"]
    dim_t = store.types["std_msgs/msg/MultiArrayDimension"]
    n = len(labels)
    layout = layout_t(dim=[dim_t(label=",".join(labels), size=n, stride=n)], data_offset=0)

    def build(sec: int, nsec: int, v: np.ndarray) -> Any:
        return array_t(layout=layout, data=v)

    return FixedEncoder(store, FLOAT64_ARRAY, build, n, stamped=False)


def _check(path: Path, r: Results) -> None:
    M = r.t_ns.shape[0]
    shapes: dict[str, tuple[np.ndarray, tuple[int, ...]]] = {
        "in_event": (r.in_event, (M,)),
        "mdf_N": (r.mdf_N, (r.mdf_t_ns.shape[0], len(r.mdf_layouts))),
    }
    for name, lay in (("joints", r.joints), ("base", r.base)):
        if lay is None:
            continue
        shapes[f"{name}.valid"] = (lay.valid, (M,))
        for q in QUANTITIES:
            values = getattr(lay, q)
            if values is not None:
                shapes[f"{name}.{q}"] = (values, (M, len(lay.names)))
    if r.base is not None and len(r.base.names) != 6:
        shapes["base.names"] = (np.asarray(r.base.names), (6,))
    problems = [
        f"{name} has shape {a.shape}, expected {shape}"
        for name, (a, shape) in shapes.items()
        if a.shape != shape
    ]
    if r.t_ns.ndim != 1 or r.t_ns.dtype != np.int64:
        problems.append(f"t_ns must be a 1-D int64 array, got {r.t_ns.dtype} {r.t_ns.shape}")
    if len(r.event_json) != r.event_t_ns.shape[0]:
        problems.append(f"{len(r.event_json)} event texts for {r.event_t_ns.shape[0]} times")
    if len(r.contacts) != r.contact_t_ns.shape[0]:
        problems.append(f"{len(r.contacts)} contact markers for {r.contact_t_ns.shape[0]} times")
    times = [t for t in (r.t_ns, r.mdf_t_ns, r.event_t_ns, r.contact_t_ns) if t.size]
    if times:
        sec, _ = split_stamps(np.concatenate(times))
        if sec.min() < _SEC_RANGE[0] or sec.max() > _SEC_RANGE[1]:
            problems.append("times outside the int32 seconds of builtin_interfaces/Time")
    if problems:
        raise ReportError(f"cannot write {str(path)!r}: " + "; ".join(problems))


def _layout_series(
    layout: str, lay: LayoutResults, enc: FixedEncoder, t_ns: np.ndarray, reference: bool
) -> list[Encoded]:
    out = []
    log_ns = t_ns[lay.valid]
    for q in QUANTITIES:
        values = getattr(lay, q)
        if values is None:
            continue
        encode = enc.reference if reference else enc.bulk
        payloads = encode(t_ns, values, lay.valid)
        out.append(Encoded(f"{PREFIX}/{layout}/{q}", enc.msgtype, log_ns, payloads))
    return out


def _single(store: Typestore, msgtype: str, objects: list[Any]) -> Iterator[bytes]:
    for msg in objects:
        yield bytes(store.serialize_cdr(msg, msgtype))


def results_series(store: Typestore, r: Results, reference: bool = False) -> list[Encoded]:
    """The topics of ``r`` as serialized messages (bulk-encoded unless ``reference``)."""
    series = []
    if r.joints is not None:
        enc = joint_state_encoder(store, r.joints.names)
        series += _layout_series("joints", r.joints, enc, r.t_ns, reference)
    if r.base is not None:
        enc = wrench_encoder(store, r.base_frame)
        series += _layout_series("base", r.base, enc, r.t_ns, reference)
    if r.mdf_layouts and r.mdf_t_ns.size:
        enc = array_encoder(store, r.mdf_layouts)
        encode = enc.reference if reference else enc.bulk
        payloads = encode(r.mdf_t_ns, r.mdf_N)
        series.append(Encoded(f"{PREFIX}/mdf", FLOAT64_ARRAY, r.mdf_t_ns, payloads))
    string_t = store.types[STRING]
    events = [string_t(data=text) for text in r.event_json]
    series.append(Encoded(f"{PREFIX}/events", STRING, r.event_t_ns, _single(store, STRING, events)))
    mask = np.asarray(r.in_event, dtype=bool)
    changes = np.flatnonzero(mask[1:] != mask[:-1]) + 1
    at = np.concatenate([[0], changes]) if mask.size else np.empty(0, dtype=np.int64)
    bool_t = store.types[BOOL]
    states = [bool_t(data=bool(x)) for x in mask[at].tolist()]
    series.append(Encoded(f"{PREFIX}/in_event", BOOL, r.t_ns[at], _single(store, BOOL, states)))
    if r.contacts:
        sec, nsec = split_stamps(r.contact_t_ns)
        stamped = zip(sec.tolist(), nsec.tolist(), r.contacts, strict=True)
        arrays = [marker_array(store, s, ns, markers) for s, ns, markers in stamped]
        payloads = _single(store, MARKER_ARRAY, arrays)
        series.append(Encoded(f"{PREFIX}/contacts", MARKER_ARRAY, r.contact_t_ns, payloads))
    return series


def write_results(path: Path, r: Results, *, reference: bool = False) -> None:
    """Write ``r`` to the MCAP file ``path`` (overwritten; topics in the module docstring).

    ``reference`` serializes every message with rosbags instead of the bulk encoder (same bytes,
    slower). Raises ReportError when the arrays do not fit together or the file cannot be written.
    """
    path = Path(path)
    _check(path, r)
    store = ros2_store()
    series = results_series(store, r, reference)
    metadata = {"ftaudit": dict(r.metadata)} if r.metadata else None
    try:
        write_mcap(path, series, store, metadata=metadata)
    except LIBRARY_ERRORS as err:
        raise ReportError(f"cannot write {str(path)!r}: {describe(err)}") from err
