"""Hostile corpus cases. Bounded reads and the format by content: FIFOs, devices, sockets, YAML
bombs, wrong suffixes, times out of range.
"""

from __future__ import annotations

import os
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ftaudit.records import LogFormat

from .corpus import Analysis, Case, Error, bag_log, mcap_log, simulated, write

T63 = 2**63  # ns: past it no int64 holds a log time (the year 2262)
RANGE = "ingest.time_out_of_range"


def guarded_fifo(path: Path, seconds: float = 120.0) -> threading.Event:
    """Make a FIFO at ``path`` that cannot hang a test: should a reader open it (which blocks
    until a writer comes), a writer opens it and closes it at once, so the reader sees an empty
    file. The event is set when that happened (nothing should open it)."""
    os.mkfifo(path)
    opened = threading.Event()

    def guard() -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:  # succeeds only while a reader has it open
                fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)
            except OSError:
                time.sleep(0.05)
                continue
            opened.set()
            os.close(fd)
            return

    threading.Thread(target=guard, name="fifo-guard", daemon=True).start()
    return opened


def _fifo(folder: Path) -> Path:
    """A FIFO named like an MCAP file: reading it would block until a writer came."""
    path = folder / "log.mcap"
    guarded_fifo(path)
    return path


def _dev_zero(folder: Path) -> Path:
    """A ``.csv`` symlinked to ``/dev/zero``, which never ends."""
    path = folder / "log.csv"
    path.symlink_to("/dev/zero")
    return path


def socket_file(folder: Path, name: str = "log.bag") -> Path:
    """A Unix socket named like a log (bound by a relative name: socket paths are short)."""
    here = Path.cwd()
    sock = socket.socket(socket.AF_UNIX)
    try:
        os.chdir(folder)
        sock.bind(name)
    finally:
        os.chdir(here)
        sock.close()
    return folder / name


def _socket(folder: Path) -> Path:
    return socket_file(folder)


def _rosbag2(folder: Path) -> Path:
    """The simulated log as a rosbag2 folder with MCAP storage and its metadata.yaml."""
    return write(folder / "bag", LogFormat.ROS2_MCAP)


def _alias_bomb(folder: Path) -> Path:
    """A metadata.yaml that opens with nine levels of nine aliases each (9^9 strings)."""
    bag = _rosbag2(folder)
    meta = bag / "metadata.yaml"
    bomb = 'a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]\n'
    for prev, name in zip("abcdefgh", "bcdefghi", strict=True):
        bomb += f"{name}: &{name} [{', '.join([f'*{prev}'] * 9)}]\n"
    meta.write_text(bomb + meta.read_text())
    return bag


def _oversize_metadata(folder: Path) -> Path:
    """A metadata.yaml padded with a 2 MiB comment."""
    bag = _rosbag2(folder)
    meta = bag / "metadata.yaml"
    meta.write_text(meta.read_text() + "#" + "x" * (2 << 20) + "\n")
    return bag


def _fifo_split(folder: Path) -> Path:
    """A rosbag2 folder whose storage file (listed in metadata.yaml) is a FIFO."""
    bag = _rosbag2(folder)
    (storage,) = bag.glob("*.mcap")
    storage.unlink()
    guarded_fifo(storage)
    return bag


def _renamed(make: Callable[[Path], Path], name: str) -> Callable[[Path], Path]:
    def run(folder: Path) -> Path:
        return make(folder).rename(folder / name)

    return run


def _shifted(name: str, after_s: float) -> Callable[[Path], Path]:
    """The MCAP log with 2^63 ns added to the log times of the messages recorded more than
    ``after_s`` into it (0: all of them)."""

    def run(folder: Path) -> Path:
        from mcap.reader import make_reader
        from mcap.writer import CompressionType, Writer

        src = mcap_log(folder)
        t0 = int(simulated().joints.log_ns[0])
        cut = t0 + int(after_s * 1e9) if after_s else 0
        out = folder / name
        with src.open("rb") as f, out.open("wb") as sink:
            reader = make_reader(f)
            writer = Writer(sink, chunk_size=16 * 1024, compression=CompressionType.LZ4)
            writer.start(profile=reader.get_header().profile, library="ftaudit-corpus")
            schemas: dict[int, int] = {}
            channels: dict[int, int] = {}
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                if schema is not None and schema.id not in schemas:
                    schemas[schema.id] = writer.register_schema(
                        schema.name, schema.encoding, schema.data
                    )
                if channel.id not in channels:
                    channels[channel.id] = writer.register_channel(
                        channel.topic, channel.message_encoding, schemas.get(channel.schema_id, 0)
                    )
                t = message.log_time + (T63 if message.log_time >= cut else 0)
                writer.add_message(channels[channel.id], t, message.data, t, message.sequence)
            writer.finish()
        src.unlink()
        return out

    return run


def _csv_time(values: Callable[[np.ndarray], np.ndarray]) -> Callable[[Path], Path]:
    """The simulated log as a CSV table whose time column (seconds) is ``values(seconds)``."""

    def run(folder: Path) -> Path:
        import pandas as pd

        path = write(folder / "log.csv", LogFormat.CSV)
        df = pd.read_csv(path)
        seconds = df.pop("t_ns").to_numpy() * 1e-9
        df.insert(0, "time", values(seconds))
        df.to_csv(path, index=False, float_format="%.17g")
        return path

    return run


def _some_inf(seconds: np.ndarray) -> np.ndarray:
    out = seconds.copy()
    out[[5, 50]] = np.inf
    out[7] = np.nan
    out[9] = 1e300  # seconds: past 2^63 ns
    return out


def cases() -> list[Case]:
    """This class's cases, in a fixed order."""
    robot = ("--robot", "lwa4d")
    return [
        # not regular files: refused before anything opens them
        Case("fifo-named-mcap", _fifo, Error(3, "FIFO")),
        Case("csv-symlink-to-dev-zero", _dev_zero, Error(3, "character device")),
        Case("socket-named-bag", _socket, Error(3, "socket")),
        Case("rosbag2-fifo-storage-file", _fifo_split, Error(3, "FIFO")),
        # rosbag2 metadata.yaml: aliases refused, size bounded
        Case("rosbag2-metadata-alias-bomb", _alias_bomb, Error(3, "aliases")),
        Case("rosbag2-metadata-oversize", _oversize_metadata, Error(3, "move it aside")),
        # the format by content, not by name
        Case("mcap-named-bag", _renamed(mcap_log, "log.bag"), Analysis()),
        Case("bag-named-mcap", _renamed(bag_log, "log.mcap"), Analysis()),
        # log times out of range
        Case("mcap-log-times-past-int64", _shifted("late.mcap", 0.0), Error(3, "2^63")),
        Case("mcap-some-log-times-past-int64", _shifted("late.mcap", 2.5), Analysis((RANGE,))),
        Case("csv-inf-in-time-column", _csv_time(_some_inf), Analysis((RANGE,)), robot),
        Case(
            "csv-time-column-all-inf",
            _csv_time(lambda s: np.full_like(s, np.inf)),
            Error(3, "no row has a usable time"),
            robot,
        ),
    ]
