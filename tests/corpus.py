"""A corpus of damaged and hostile logs, made from short simulated logs with the real writers.

Each ``Case`` writes one input into a folder and declares what ``ftaudit analyze`` must do with
it: ``Analysis(findings)`` (exit 0, summary.json holds findings with those ids) or
``Error(code)`` (that exit code, one error line, no output written). ``truncations`` gives the
reader-level sweep: one container cut at many offsets, where every message before the damage
must be read.

Run as ``python tests/corpus.py OUTDIR`` to write every case and print the table.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from functools import cache
from pathlib import Path

import numpy as np

from ftaudit import ingest
from ftaudit import simulate as sim
from ftaudit.records import JointStream, LogFormat, WrenchStream

SEED = 11
DURATION_S = 3.0
RATE_HZ = 200.0
CHUNK = 16 * 1024  # bytes: small chunks, so that a cut falls inside one of many


@dataclass(frozen=True)
class Analysis:
    """exit 0; summary.json's findings include these ids."""

    findings: tuple[str, ...] = ()


@dataclass(frozen=True)
class Error:
    """This exit code, one ``ftaudit: error:`` line, nothing written to the output folder."""

    code: int
    match: str = ""


Outcome = Analysis | Error


@dataclass(frozen=True)
class Case:
    """One corpus input: ``make(folder)`` writes it and returns the path to analyse."""

    name: str
    make: Callable[[Path], Path]
    outcome: Outcome
    args: tuple[str, ...] = ()  # "@cell", "@gripper-cell": those cell files; "@NAME": folder/NAME
    skip: str = ""  # why this case cannot run here (empty: it runs)


# --- the source logs -------------------------------------------------------------------------


def config() -> sim.SimConfig:
    """A short noisy lwa4d log, both layouts, no contacts."""
    return sim.SimConfig(
        robot="lwa4d",
        duration_s=DURATION_S,
        rate_hz=RATE_HZ,
        seed=SEED,
        joint_noise=sim.REALISTIC_JOINT_NOISE,
        base_force_noise=sim.REALISTIC_FORCE_NOISE,
        base_moment_noise=sim.REALISTIC_MOMENT_NOISE,
        clock_offset_s=0.002,
    )


@cache
def simulated() -> sim.SimResult:
    return sim.simulate(config())


def write(
    path: Path,
    fmt: LogFormat,
    joints: JointStream | None = None,
    base: WrenchStream | None = None,
) -> Path:
    """The simulated log (or the given streams) in ``fmt`` with its URDF."""
    res = simulated()
    js = joints if joints is not None else res.joints
    ws = base if base is not None else res.base
    if fmt.is_table:
        js = replace(js, log_ns=js.header_ns)
        assert ws is not None
        ws = replace(ws, log_ns=js.header_ns, header_ns=js.header_ns)
    ingest.write_log(
        path,
        fmt,
        joints=[js],
        wrenches=[ws] if ws is not None else [],
        robot_description=None if fmt.is_table else res.robot_description,
    )
    return path


def rechunk(src: Path, dst: Path, compression: str = "lz4", chunk_size: int = CHUNK) -> Path:
    """``src`` (an MCAP file) written again by the mcap writer with small chunks."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType
    from mcap.writer import Writer as McapWriter

    kinds = {"lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD, "": CompressionType.NONE}
    with src.open("rb") as f, dst.open("wb") as out:
        reader = make_reader(f)
        header = reader.get_header()
        writer = McapWriter(out, chunk_size=chunk_size, compression=kinds[compression])
        writer.start(profile=header.profile, library="ftaudit-corpus")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(
                    schema.name, schema.encoding, schema.data
                )
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic,
                    channel.message_encoding,
                    schemas.get(channel.schema_id, 0),
                    channel.metadata,
                )
            writer.add_message(
                channels[channel.id],
                message.log_time,
                message.data,
                message.publish_time,
                message.sequence,
            )
        writer.finish()
    return dst


def mcap_log(folder: Path, compression: str = "lz4", ros1: bool = False) -> Path:
    """The simulated log as a plain MCAP file with small chunks."""
    tmp = folder / "plain.tmp.mcap"
    write(tmp, LogFormat.MCAP_ROS1 if ros1 else LogFormat.ROS2_MCAP)
    name = f"log-{'ros1' if ros1 else 'cdr'}-{compression or 'none'}.mcap"
    out = rechunk(tmp, folder / name, compression)
    tmp.unlink()
    return out


def bag_log(folder: Path, compression: str = "none") -> Path:
    """The simulated log as a ROS 1 bag with small chunks (rosbags' writer)."""
    from rosbags.rosbag1 import Reader as Reader1
    from rosbags.rosbag1 import Writer as Writer1

    tmp = folder / "plain.tmp.bag"
    write(tmp, LogFormat.ROS1_BAG)
    out = folder / f"log-{compression}.bag"
    writer = Writer1(out)
    writer.chunk_threshold = CHUNK
    if compression != "none":
        writer.set_compression(Writer1.CompressionFormat[compression.upper()])
    with Reader1(tmp) as reader, writer:
        conns = {}
        for c in reader.connections:
            conns[c.id] = writer.add_connection(
                c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest
            )
        for c, t, raw in reader.messages():
            writer.write(conns[c.id], t, raw)
    tmp.unlink()
    return out


def truth_messages(path: Path) -> int:
    """Messages in an intact log, by the libraries' own readers (independent of ingest)."""
    if path.suffix == ".bag":
        from rosbags.rosbag1 import Reader as Reader1

        with Reader1(path) as reader:
            return reader.message_count
    from mcap.reader import make_reader

    with path.open("rb") as f:
        stats = make_reader(f).get_summary()
        assert stats is not None and stats.statistics is not None
        return int(stats.statistics.message_count)


# --- damage ----------------------------------------------------------------------------------


def cut(path: Path, at: int, name: str | None = None) -> Path:
    """A copy of ``path`` cut to its first ``at`` bytes."""
    out = path.with_name(name or f"{path.stem}-cut{at}{path.suffix}")
    out.write_bytes(path.read_bytes()[:at])
    return out


def mcap_chunks(path: Path) -> list[tuple[int, int]]:
    """(offset, length) of each chunk record, from the summary (mcap library)."""
    from mcap.reader import make_reader

    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return [(c.chunk_start_offset, c.chunk_length) for c in summary.chunk_indexes]


def mcap_data_end(path: Path) -> int:
    """Offset of the DataEnd record (where the summary section begins)."""
    from mcap.reader import make_reader

    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        f.seek(-8 - 20 - 9, os.SEEK_END)  # footer: opcode, length, 20 bytes; magic
        footer = f.read(9 + 20)
    summary_start = struct.unpack_from("<Q", footer, 9)[0]
    return int(summary_start) - (1 + 8 + 4)  # the DataEnd record (opcode, length, crc)


def bag_chunks(path: Path) -> list[int]:
    """Offsets of the chunk records of a ROS 1 bag (rosbags' reader)."""
    from rosbags.rosbag1 import Reader as Reader1

    with Reader1(path) as reader:
        return [c.pos for c in reader.chunk_infos]


def chunk_ends(path: Path) -> list[tuple[int, int]]:
    """(byte where each chunk record ends, log time of its last message), from the libraries'
    readers of the intact file."""
    if path.suffix == ".mcap":
        from mcap.reader import make_reader

        with path.open("rb") as f:
            summary = make_reader(f).get_summary()
        assert summary is not None
        return [
            (c.chunk_start_offset + c.chunk_length, c.message_end_time)
            for c in summary.chunk_indexes
        ]
    from rosbags.rosbag1 import Reader as Reader1

    with Reader1(path) as reader:
        pos = [*[c.pos for c in reader.chunk_infos][1:], bag_index_pos(path)]
        return [(p, c.end_time - 1) for p, c in zip(pos, reader.chunk_infos, strict=True)]


def bag_index_pos(path: Path) -> int:
    from rosbags.rosbag1.reader import Header

    with path.open("rb") as f:
        f.readline()
        return Header.read(f).get_uint64("index_pos")


def flip(path: Path, at: int, name: str) -> Path:
    """A copy of ``path`` with the byte at ``at`` inverted."""
    data = bytearray(path.read_bytes())
    data[at] ^= 0xFF
    out = path.with_name(name)
    out.write_bytes(bytes(data))
    return out


def mcap_chunk_field(path: Path, k: int, field: str) -> int:
    """File offset of a field of the k-th chunk record: 'crc', 'size' or 'data'."""
    start, _ = mcap_chunks(path)[k]
    body = start + 9
    if field == "size":
        return body + 16
    if field == "crc":
        return body + 24
    data = path.read_bytes()
    (name_len,) = struct.unpack_from("<I", data, body + 28)
    return body + 32 + name_len + 8


# --- the cases -------------------------------------------------------------------------------


def _mid_chunk(path: Path, k: int) -> int:
    start, length = mcap_chunks(path)[k]
    return start + length // 2


def _trunc_mcap(compression: str, ros1: bool = False) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        src = mcap_log(folder, compression, ros1)
        n = len(mcap_chunks(src))
        return cut(src, _mid_chunk(src, (2 * n) // 3), "truncated.mcap")

    return make


def _trunc_mcap_summary(folder: Path) -> Path:
    src = mcap_log(folder)
    return cut(src, mcap_data_end(src) + 20, "no-summary.mcap")


def _trunc_bag(compression: str) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        src = bag_log(folder, compression)
        chunks = bag_chunks(src)
        k = (2 * len(chunks)) // 3
        return cut(src, (chunks[k] + chunks[k + 1]) // 2, "truncated.bag")

    return make


def _bag_no_index(folder: Path) -> Path:
    """What a killed recorder leaves: the chunks, no index, index_pos 0 in the header."""
    src = bag_log(folder)
    data = bytearray(src.read_bytes()[: bag_index_pos(src)])
    at = data.index(b"index_pos=") + len(b"index_pos=")
    data[at : at + 8] = bytes(8)
    out = folder / "no-index.bag"
    out.write_bytes(bytes(data))
    return out


def _crc(folder: Path) -> Path:
    src = mcap_log(folder)
    return flip(src, mcap_chunk_field(src, 1, "crc"), "bad-crc.mcap")


def _compressed(folder: Path) -> Path:
    src = mcap_log(folder)
    return flip(src, mcap_chunk_field(src, 1, "data") + 40, "bad-lz4.mcap")


def _bomb(folder: Path) -> Path:
    """A chunk that claims 2^40 bytes uncompressed."""
    src = mcap_log(folder, "zstd")
    data = bytearray(src.read_bytes())
    at = mcap_chunk_field(src, 0, "size")
    data[at : at + 8] = struct.pack("<Q", 1 << 40)
    out = folder / "bomb.mcap"
    out.write_bytes(bytes(data))
    return out


def _bag_corrupt(folder: Path) -> Path:
    """The lz4 frame magic of the second chunk broken: the chunk does not decompress. (A ROS 1
    bag has no checksum: a flipped byte inside compressed literals would go unnoticed.)"""
    from rosbags.rosbag1 import Reader as Reader1

    src = bag_log(folder, "lz4")
    with Reader1(src) as reader:
        datapos = reader.chunks[reader.chunk_infos[1].pos].datapos
    return flip(src, datapos, "bad-chunk.bag")


def _bag_bomb(folder: Path) -> Path:
    src = bag_log(folder, "lz4")
    data = bytearray(src.read_bytes())
    at = data.index(b"size=", bag_chunks(src)[0]) + len(b"size=")
    data[at : at + 4] = struct.pack("<I", 0xFFFFFFFF)
    out = folder / "bomb.bag"
    out.write_bytes(bytes(data))
    return out


def _ros2_folder(folder: Path, fmt: LogFormat, name: str) -> Path:
    out = folder / name
    write(out, fmt)
    return out


def _no_metadata(folder: Path) -> Path:
    out = _ros2_folder(folder, LogFormat.ROS2_SQLITE3, "no-meta")
    (out / "metadata.yaml").unlink()
    return out


def _missing_split(folder: Path) -> Path:
    """A rosbag2 mcap bag whose metadata.yaml lists a second split file that is gone."""
    from ruamel.yaml import YAML

    out = _ros2_folder(folder, LogFormat.ROS2_MCAP, "split")
    meta = out / "metadata.yaml"
    yaml = YAML(typ="safe")
    data = yaml.load(meta.read_text())
    data["rosbag2_bagfile_information"]["relative_file_paths"].append("split_1.mcap")
    with meta.open("w") as f:
        yaml.dump(data, f)
    return out


def _trunc_ros2_mcap(folder: Path) -> Path:
    out = _ros2_folder(folder, LogFormat.ROS2_MCAP, "cut-storage")
    storage = next(p for p in out.iterdir() if p.suffix == ".mcap")
    data = storage.read_bytes()
    storage.write_bytes(data[: len(data) * 2 // 3])
    return out


def _trunc_sqlite(folder: Path) -> Path:
    out = _ros2_folder(folder, LogFormat.ROS2_SQLITE3, "cut-db")
    storage = next(p for p in out.iterdir() if p.suffix == ".db3")
    data = storage.read_bytes()
    storage.write_bytes(data[: len(data) // 2])
    return out


def _trunc_table(fmt: LogFormat, name: str) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        src = write(folder / f"full-{name}", fmt)
        data = src.read_bytes()
        return cut(src, len(data) * 2 // 3 + 7, name)

    return make


def _streams() -> tuple[JointStream, WrenchStream]:
    res = simulated()
    assert res.base is not None
    return res.joints, res.base


def _with_joints(name: str, fmt: LogFormat, edit: Callable[[JointStream], JointStream]):
    def make(folder: Path) -> Path:
        js, ws = _streams()
        return write(folder / name, fmt, edit(js), ws)

    return make


def _with_base(name: str, fmt: LogFormat, edit: Callable[[WrenchStream], WrenchStream]):
    def make(folder: Path) -> Path:
        js, ws = _streams()
        return write(folder / name, fmt, js, edit(ws))

    return make


def _duplicates(js: JointStream) -> JointStream:
    h = js.header_ns.copy()
    h[100:110] = h[99]  # ten repeats of one stamp
    return replace(js, header_ns=h)


def _out_of_order(js: JointStream) -> JointStream:
    h = js.header_ns.copy()
    h[200], h[201] = h[201], h[200]
    h[300], h[301] = h[301], h[300]
    return replace(js, header_ns=h)


def _jump(seconds: float) -> Callable[[JointStream], JointStream]:
    def edit(js: JointStream) -> JointStream:
        h = js.header_ns.copy()
        h[js.header_ns.size // 2 :] += int(seconds * 1e9)
        return replace(js, header_ns=h)

    return edit


def _nan(value: float) -> Callable[[JointStream], JointStream]:
    def edit(js: JointStream) -> JointStream:
        eff = js.effort.copy()
        eff[150:155, 2] = value
        return replace(js, effort=eff)

    return edit


def _saturate(ws: WrenchStream) -> WrenchStream:
    return replace(ws, wrench=np.clip(ws.wrench, -40.0, 40.0))


def _saturation_cell(folder: Path) -> str:
    cell = folder / "cell.toml"
    cell.write_text("[sensors.base]\nrange = [40.0, 40.0, 40.0, 40.0, 40.0, 40.0]\n")
    return str(cell)


def _messages(
    folder: Path, name: str, extra: Callable[..., Iterator[tuple[str, str, int, object]]]
):
    """The simulated log plus hand-made messages (topic, type, log time, message object) written
    with rosbags' ROS 2 typestore into a plain MCAP file (cdr)."""
    from mcap.writer import Writer as McapWriter
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.LATEST)
    tmp = folder / "plain.tmp.mcap"
    write(tmp, LogFormat.ROS2_MCAP)
    from mcap.reader import make_reader

    out = folder / name
    with tmp.open("rb") as f, out.open("wb") as o:
        reader = make_reader(f)
        writer = McapWriter(o, chunk_size=CHUNK)
        writer.start(profile="ros2", library="ftaudit-corpus")
        schemas: dict[str, int] = {}
        channels: dict[int | str, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert schema is not None
            if schema.name not in schemas:
                schemas[schema.name] = writer.register_schema(
                    schema.name, schema.encoding, schema.data
                )
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic, "cdr", schemas[schema.name]
                )
            writer.add_message(
                channels[channel.id], message.log_time, message.data, message.log_time
            )
        for topic, msgtype, t, payload in extra(store):
            if topic not in channels:
                if msgtype not in schemas:
                    if isinstance(payload, bytes):
                        text = "int32 a\n"
                    else:
                        text, _ = store.generate_msgdef(msgtype, ros_version=2)
                    schemas[msgtype] = writer.register_schema(msgtype, "ros2msg", text.encode())
                channels[topic] = writer.register_channel(topic, "cdr", schemas[msgtype])
            raw = (
                payload
                if isinstance(payload, bytes)
                else bytes(store.serialize_cdr(payload, msgtype))
            )
            writer.add_message(channels[topic], t, raw, t)
        writer.finish()
    tmp.unlink()
    return out


def _t0() -> int:
    return int(simulated().joints.log_ns[0])


def _unknown_type(folder: Path) -> Path:
    def extra(store):  # a type no typestore knows, with its own (non-ROS) definition
        for i in range(20):
            yield (
                "/vendor/status",
                "acme_msgs/msg/Status",
                _t0() + i * 10**8,
                b"\x00\x01\x00\x00\x07\x00\x00\x00",
            )

    return _messages(folder, "unknown-type.mcap", extra)


def _huge_string(folder: Path) -> Path:
    def extra(store):
        text = "x" * (4 << 20)  # a 4 MiB std_msgs/String
        msg = store.types["std_msgs/msg/String"](data=text)
        yield "/diagnostics_text", "std_msgs/msg/String", _t0() + 10**8, msg

    return _messages(folder, "huge-string.mcap", extra)


def _joint_extra(folder: Path, name: str, edit: Callable[[object, int], object]) -> Path:
    """The simulated log with ten of its JointState messages replaced by ``edit(msg, i)``."""
    res = simulated()
    js = res.joints

    def extra(store):
        js_t = store.types["sensor_msgs/msg/JointState"]
        head = store.types["std_msgs/msg/Header"]
        stamp = store.types["builtin_interfaces/msg/Time"]
        for i in range(10):
            t = int(js.header_ns[-1]) + (i + 1) * 5_000_000
            sec, nsec = divmod(t, 10**9)
            msg = js_t(
                header=head(stamp=stamp(sec=sec, nanosec=nsec), frame_id=""),
                name=list(js.names),
                position=js.position[-1].copy(),
                velocity=js.velocity[-1].copy(),
                effort=js.effort[-1].copy(),
            )
            yield "/joint_states", "sensor_msgs/msg/JointState", t, edit(msg, i)

    return _messages(folder, name, extra)


def _mismatched(folder: Path) -> Path:
    def edit(msg, i):
        msg.effort = msg.effort[:3]
        return msg

    return _joint_extra(folder, "mismatched.mcap", edit)


def _empty_arrays(folder: Path) -> Path:
    def edit(js: JointStream) -> JointStream:
        return replace(js, velocity=np.full_like(js.velocity, np.nan))  # written as []

    return _with_joints("empty-velocity.mcap", LogFormat.ROS2_MCAP, edit)(folder)


def _renamed(folder: Path) -> Path:
    """Joint names that do not match the model (a firmware renamed them)."""

    def edit(js: JointStream) -> JointStream:
        return replace(js, names=tuple(f"axis_{k}" for k in range(len(js.names))))

    return _with_joints("renamed.bag", LogFormat.ROS1_BAG, edit)(folder)


def _absurd_length(folder: Path) -> Path:
    """One JointState whose name array claims 2^31 elements."""

    def extra(store):
        res = simulated()
        js_t = store.types["sensor_msgs/msg/JointState"]
        head = store.types["std_msgs/msg/Header"]
        stamp = store.types["builtin_interfaces/msg/Time"]
        msg = js_t(
            header=head(stamp=stamp(sec=1, nanosec=0), frame_id=""),
            name=["a"],
            position=np.zeros(1),
            velocity=np.zeros(1),
            effort=np.zeros(1),
        )
        raw = bytearray(store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
        at = 4 + 8 + 4 + 4  # cdr header, stamp, frame_id length 1 + "\0" padded to 4
        raw[at : at + 4] = struct.pack("<I", 1 << 31)
        yield (
            "/joint_states",
            "sensor_msgs/msg/JointState",
            int(res.joints.log_ns[-1]) + 1,
            bytes(raw),
        )

    return _messages(folder, "absurd-length.mcap", extra)


def _empty(name: str) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        out = folder / name
        out.write_bytes(b"")
        return out

    return make


def _directory(folder: Path) -> Path:
    out = folder / "not-a-bag"
    out.mkdir()
    (out / "notes.txt").write_text("nothing to see")
    return out


def _unreadable(folder: Path) -> Path:
    out = write(folder / "locked.mcap", LogFormat.ROS2_MCAP)
    out.chmod(0)
    return out


def _root() -> bool:
    return hasattr(os, "geteuid") and os.geteuid() == 0


def cases() -> list[Case]:
    """Every corpus case, in a fixed order."""
    T = "ingest.truncated"
    D = "ingest.damaged_chunk"
    S = "align.stamps"
    root = "running as root, which reads any file whatever its permissions" if _root() else ""
    return [
        # cut short
        Case("mcap-lz4-cut-mid-chunk", _trunc_mcap("lz4"), Analysis((T,))),
        Case("mcap-zstd-cut-mid-chunk", _trunc_mcap("zstd"), Analysis((T,))),
        Case("mcap-none-cut-mid-chunk", _trunc_mcap(""), Analysis((T,))),
        Case("mcap-ros1-cut-mid-chunk", _trunc_mcap("lz4", ros1=True), Analysis((T,))),
        Case("mcap-cut-in-summary", _trunc_mcap_summary, Analysis(("ingest.no_summary",))),
        Case("bag-cut-mid-chunk", _trunc_bag("none"), Analysis((T,))),
        Case("bag-lz4-cut-mid-chunk", _trunc_bag("lz4"), Analysis((T,))),
        Case("bag-without-index", _bag_no_index, Analysis(("ingest.no_index",))),
        Case("rosbag2-mcap-storage-cut", _trunc_ros2_mcap, Analysis((T,))),
        Case("rosbag2-sqlite3-cut", _trunc_sqlite, Error(3, "sqlite3")),
        Case(
            "csv-cut-mid-row",
            _trunc_table(LogFormat.CSV, "cut.csv"),
            Analysis((S,)),
            ("--robot", "lwa4d"),
        ),
        Case(
            "parquet-cut",
            _trunc_table(LogFormat.PARQUET, "cut.parquet"),
            Error(3),
            ("--robot", "lwa4d"),
        ),
        # corrupt chunks
        Case("mcap-chunk-crc", _crc, Analysis((D,))),
        Case("mcap-chunk-lz4-data", _compressed, Analysis((D,))),
        Case("bag-chunk-lz4-data", _bag_corrupt, Analysis((D,))),
        Case("mcap-decompression-bomb", _bomb, Error(3, "limit")),
        Case("bag-decompression-bomb", _bag_bomb, Error(3, "limit")),
        # rosbag2 folders
        Case("rosbag2-without-metadata", _no_metadata, Analysis()),
        Case("rosbag2-missing-split-file", _missing_split, Error(3, "split_1.mcap")),
        # stamps and values
        Case(
            "duplicate-stamps",
            _with_joints("dup.mcap", LogFormat.ROS2_MCAP, _duplicates),
            Analysis((S,)),
        ),
        Case(
            "out-of-order-stamps",
            _with_joints("ooo.bag", LogFormat.ROS1_BAG, _out_of_order),
            Analysis((S,)),
        ),
        Case(
            "clock-jump-back",
            _with_joints("back", LogFormat.ROS2_SQLITE3, _jump(-0.5)),
            Analysis((S,)),
        ),
        Case(
            "clock-jump-forward",
            _with_joints("fwd.mcap", LogFormat.MCAP_ROS1, _jump(0.5)),
            Analysis((S, "align.gaps")),
        ),
        Case(
            "nan-efforts",
            _with_joints("nan.mcap", LogFormat.ROS2_MCAP, _nan(np.nan)),
            Analysis((S,)),
        ),
        Case(
            "inf-efforts",
            _with_joints("inf.parquet", LogFormat.PARQUET, _nan(np.inf)),
            Analysis((S,)),
            ("--robot", "lwa4d"),
        ),
        Case(
            "saturated-wrench",
            _with_base("sat.bag", LogFormat.ROS1_BAG, _saturate),
            Analysis(("noise.base.saturated", "sensors.base.saturated")),
            ("-c", "@cell"),
        ),
        # message content
        Case("jointstate-length-mismatch", _mismatched, Analysis(("ingest.length_mismatch",))),
        Case(
            "jointstate-empty-velocity", _empty_arrays, Analysis(("align.velocity_from_position",))
        ),
        Case("renamed-joints", _renamed, Error(4, "axis_0")),
        Case("unknown-message-type", _unknown_type, Analysis()),
        Case("huge-string", _huge_string, Analysis()),
        Case("absurd-array-length", _absurd_length, Analysis(("ingest.undecodable_message",))),
        # not logs
        Case("empty-mcap", _empty("empty.mcap"), Error(3, "empty")),
        Case("empty-bag", _empty("empty.bag"), Error(3, "empty")),
        Case("directory", _directory, Error(3, "neither a metadata.yaml")),
        Case("unreadable-file", _unreadable, Error(3, "permission denied"), skip=root),
        *hostile_cases(),
    ]


def hostile_cases() -> list[Case]:
    """The hostile inputs, one module per class (each builds on the logs above)."""
    from . import corpus_reads, corpus_sanity, corpus_short, corpus_strings, corpus_validation

    return [
        *corpus_reads.cases(),
        *corpus_validation.cases(),
        *corpus_strings.cases(),
        *corpus_sanity.cases(),
        *corpus_short.cases(),
    ]


def truncation_sources(folder: Path) -> list[Path]:
    """Intact logs of every cuttable container, for the reader-level truncation sweep."""
    return [
        mcap_log(folder, "lz4"),
        mcap_log(folder, "zstd"),
        mcap_log(folder, ""),
        mcap_log(folder, "lz4", ros1=True),
        bag_log(folder, "none"),
        bag_log(folder, "lz4"),
        bag_log(folder, "bz2"),
    ]


def offsets(path: Path) -> list[int]:
    """Cut points: inside a record header, mid-chunk, at a chunk boundary, before the index or
    summary, and at fractions of the file."""
    size = path.stat().st_size
    out = {int(size * f) for f in (0.05, 0.2, 0.35, 0.5, 0.65, 0.8, 0.95)}
    if path.suffix == ".mcap":
        chunks = mcap_chunks(path)
        for start, length in chunks[1:3]:
            out |= {start, start + 5, start + 40, start + length // 2, start + length - 1}
        out.add(mcap_data_end(path))
    else:
        chunks = bag_chunks(path)
        for pos in chunks[1:3]:
            out |= {pos, pos + 3, pos + 100}
        out.add(bag_index_pos(path))
    return sorted(x for x in out if 16 < x < size)


def make_case(case: Case, root: Path) -> tuple[Path, list[str]]:
    """Write one case into ``root/<name>``; returns the log path and the analyze arguments."""
    folder = root / case.name
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    path = case.make(folder)
    from .corpus_sanity import _gripper_cell

    cells = {"@cell": _saturation_cell, "@gripper-cell": _gripper_cell}
    args = [
        cells[a](folder) if a in cells else str(folder / a[1:]) if a[:1] == "@" else a
        for a in case.args
    ]
    return path, args


def describe(outcome: Outcome) -> str:
    if isinstance(outcome, Error):
        return f"error {outcome.code}"
    return "analysis" + (f" {list(outcome.findings)}" if outcome.findings else "")


def main(argv: list[str]) -> int:
    """Write the corpus to OUTDIR and print one line per case."""
    if len(argv) != 1:
        print("usage: python tests/corpus.py OUTDIR", file=sys.stderr)
        return 2
    root = Path(argv[0])
    root.mkdir(parents=True, exist_ok=True)
    counts: dict[str, int] = {}
    for case in cases():
        if case.skip:
            print(f"{case.name:32} skipped: {case.skip}")
            counts["skipped"] = counts.get("skipped", 0) + 1
            continue
        path, args = make_case(case, root)
        kind = "error" if isinstance(case.outcome, Error) else "analysis"
        counts[kind] = counts.get(kind, 0) + 1
        print(f"{case.name:32} {describe(case.outcome):48} {path} {' '.join(args)}")
    print(json.dumps(counts))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from tests import corpus as _corpus  # the package's module, which the class modules import

    raise SystemExit(_corpus.main(sys.argv[1:]))
