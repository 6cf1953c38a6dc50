"""The benchmarks' long log: a simulated 1 kHz 7-DOF arm (the LWA 4D) with joint torques and a
base F/T sensor, generated one piece (PIECE_S) at a time so that memory stays bounded whatever
the length (``bench_hour.py``: an hour as one MCAP file; ``make_long_log.py``: 8 hours as a
split rosbag2 bag).

JointState with position, velocity and effort + the base WrenchStamped, 1 kHz each. The motion
is the simulator's (``ftaudit.simulate``: one sinusoid per joint, evaluated at each piece's
times, so the pieces join smoothly), 20 s at rest at the start (a static segment for the noise
study), the realistic sensor noise of bench_analyze.py (bias, random-walk drift carried across
pieces, white noise, quantisation), an F/T clock 2 ms ahead, a receive latency per message, and
a contact every five minutes (alternately a 0.3 s bump on the EE and a 2 s clamp on a middle
link). Messages are encoded in bulk from a rosbags-serialized template (checked against
rosbags byte for byte).

The latencies are one draw for the whole log per topic (the joints', then the base's) from one
seeded generator; a piece draws its own part of that stream from the generator state saved at
its first sample (a normal draw of n samples is the draws of its parts in order), so the pieces
are made in any order without holding the log's times, and the log is the same whatever the
piece size.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

RATE_HZ = 1000.0
PERIOD_NS = 1_000_000
T0_NS = 1_700_000_000 * 10**9
PIECE_S = 60.0
REST_S = 20.0
CLOCK_OFFSET_NS = 2_000_000
LATENCY_S = 0.0003
CONTACT_EVERY_S = 300.0
JOINT_TOPIC = "/joint_states"
BASE_TOPIC = "/ft_base/wrench"
BASE_FRAME = "ft_base"
DESCRIPTION_TOPIC = "/robot_description"


class JointStateEncoder:
    """CDR JointState with fixed names: the stamp and three float64 blocks (position, velocity,
    effort) are the only bytes that change; found by serializing a message with sentinels."""

    def __init__(self, store: Any, names: tuple[str, ...]) -> None:
        from ftaudit.ingest.columns import JOINT_STATE

        self.store, self.names, self.msgtype = store, names, JOINT_STATE
        n = len(names)
        self.n = n
        sentinels = [-np.pi * (1.0 + np.arange(n) + 10 * i) / 7.0 for i in range(3)]
        sec, nsec = 0x5A3C1E0F, 0x2B4D6F81
        raw = self.serialize(sec, nsec, *sentinels)
        self.template = np.frombuffer(raw, dtype=np.uint8)
        self.blocks = [self._find(raw, s.astype("<f8").tobytes()) for s in sentinels]
        self.stamp = self._find(
            raw, np.array([sec], "<i4").tobytes() + np.array([nsec], "<u4").tobytes()
        )

    @staticmethod
    def _find(raw: bytes, pattern: bytes) -> int:
        at = raw.find(pattern)
        assert at >= 0 and raw.rfind(pattern) == at, "sentinel not unique in the template"
        return at

    def serialize(self, sec: int, nsec: int, q: np.ndarray, v: np.ndarray, e: np.ndarray) -> bytes:
        """One message through rosbags (the reference for the bulk path)."""
        t = self.store.types
        msg = t[self.msgtype](
            header=t["std_msgs/msg/Header"](t["builtin_interfaces/msg/Time"](sec, nsec), ""),
            name=list(self.names),
            position=np.asarray(q, dtype=np.float64),
            velocity=np.asarray(v, dtype=np.float64),
            effort=np.asarray(e, dtype=np.float64),
        )
        return bytes(self.store.serialize_cdr(msg, self.msgtype))

    def bulk(self, t_ns: np.ndarray, q: np.ndarray, v: np.ndarray, e: np.ndarray) -> list[bytes]:
        """Serialized messages of every sample, filled into copies of the template with numpy."""
        n, size = t_ns.size, self.template.size
        out = np.empty((n, size), dtype=np.uint8)
        out[:] = self.template
        for at, values in zip(self.blocks, (q, v, e), strict=True):
            blk = np.ascontiguousarray(values, dtype="<f8").view(np.uint8).reshape(n, 8 * self.n)
            out[:, at : at + 8 * self.n] = blk
        s = self.stamp
        out[:, s : s + 4] = (t_ns // 10**9).astype("<i4").view(np.uint8).reshape(n, 4)
        out[:, s + 4 : s + 8] = (t_ns % 10**9).astype("<u4").view(np.uint8).reshape(n, 4)
        blob = out.tobytes()
        return [blob[i : i + size] for i in range(0, n * size, size)]


class Pieces:
    """The log's samples, simulated one piece (PIECE_S) at a time and encoded; each piece is
    dropped once both topics have taken its messages."""

    def __init__(self, minutes: float, seed: int) -> None:
        from ftaudit import model
        from ftaudit import simulate as sim
        from ftaudit.ingest.typestores import ros2_store
        from ftaudit.outputs.results_encoding import wrench_encoder

        self.sim = sim
        self.robot = model.load_robot(model.RobotSpec(name="lwa4d"))
        self.seed = seed
        self.n = round(minutes * 60 * RATE_HZ)
        self.piece = round(PIECE_S * RATE_HZ)
        self.count = -(-self.n // self.piece)
        assert PIECE_S > REST_S + sim.REST_BLEND_S, "the rest phase must fit in the first piece"
        self.lo, self.hi = model.position_limits(self.robot)
        self.vmax = model.velocity_limits(self.robot)
        self.store = ros2_store()
        self.js = JointStateEncoder(self.store, self.robot.joint_names)
        self.ws = wrench_encoder(self.store, BASE_FRAME)
        rng = np.random.default_rng([seed, 0])
        self.states: dict[str, list[dict[str, Any]]] = {"joints": [], "base": []}
        for stream in self.states.values():  # the joints' latencies, then the base's
            for i in range(self.count):
                stream.append(rng.bit_generator.state)
                self._latency(rng, len(self.rows(i)))
        self.noise = {
            "joints": (sim.REALISTIC_JOINT_NOISE, 7),
            "force": (sim.REALISTIC_FORCE_NOISE, 3),
            "moment": (sim.REALISTIC_MOMENT_NOISE, 3),
        }
        self.offset = {  # slow sensor error: constant bias, then the drift carried along
            k: rng.normal(0.0, noise.bias_std, m) for k, (noise, m) in self.noise.items()
        }
        ee, mid = self.robot.ee_frame, model.middle_link_frame(self.robot)
        self.contacts = []
        duration = self.n / RATE_HZ
        for i, start in enumerate(np.arange(CONTACT_EVERY_S / 2, duration - 5, CONTACT_EVERY_S)):
            if i % 2 == 0:
                c = sim.Contact(ee, float(start), 0.3, (0.0, 25.0, -30.0))
            else:
                c = sim.Contact(mid, float(start), 2.0, (40.0, 0.0, 0.0), profile=sim.Profile.CLAMP)
            self.contacts.append(c)
        self.cache: dict[int, dict[str, list[bytes]]] = {}
        self.checked = False

    def rows(self, i: int) -> range:
        """The samples of piece i."""
        return range(i * self.piece, min(self.n, (i + 1) * self.piece))

    @staticmethod
    def _latency(rng: np.random.Generator, n: int) -> np.ndarray:
        d = rng.normal(LATENCY_S, LATENCY_S / 4, n) * 1e9
        return np.clip(d, 0, 0.9 * PERIOD_NS).astype(np.int64)

    def _drawn(self, stream: str, i: int) -> np.ndarray:
        rng = np.random.default_rng()
        rng.bit_generator.state = self.states[stream][i]
        return self._latency(rng, len(self.rows(i)))

    def times(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Piece i's sample times, joint log times, base header and log times (int64 ns)."""
        rows = self.rows(i)
        t_ns = T0_NS + np.arange(rows.start, rows.stop, dtype=np.int64) * PERIOD_NS
        base_header = t_ns + CLOCK_OFFSET_NS
        return (
            t_ns,
            t_ns + self._drawn("joints", i),
            base_header,
            base_header + self._drawn("base", i),
        )

    def log_times(self, pieces: Iterable[int]) -> tuple[np.ndarray, np.ndarray]:
        """The joint and base log times of ``pieces``, in order."""
        times = [self.times(i) for i in pieces]
        return np.concatenate([t[1] for t in times]), np.concatenate([t[3] for t in times])

    def _sensor(self, key: str, clean: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        noise, _ = self.noise[key]
        steps = rng.normal(0.0, noise.drift * np.sqrt(1.0 / RATE_HZ), clean.shape)
        drift = self.offset[key] + np.cumsum(steps, axis=0)
        self.offset[key] = drift[-1]
        y = clean + drift + rng.normal(0.0, noise.white, clean.shape)
        y = np.round(y / noise.quantum) * noise.quantum
        return np.clip(y, -noise.range, noise.range)

    def simulate(self, i: int) -> dict[str, list[bytes]]:
        """Piece i's messages, by topic (pieces in order: the sensor drift is carried along)."""
        from ftaudit import dynamics

        sim, robot = self.sim, self.robot
        t_ns, _, header, _ = self.times(i)
        t = (t_ns - T0_NS) * 1e-9
        # the same seed draws the same sinusoids: each piece is the motion at its own times
        q, v, acc = sim._trajectory(
            np.random.default_rng(self.seed), t, self.lo, self.hi, self.vmax
        )
        if i == 0:
            q, v, acc = sim._start_at_rest(t, q, v, acc, REST_S)
        free = dynamics.expected_wrenches(robot, q, v, acc)
        tau, base = free.tau, free.base
        loads = []
        active = np.zeros(t.size, dtype=bool)
        for c in self.contacts:
            g = sim._profile(c, t)
            if g.any():
                loads.append((c.frame, np.asarray(c.point), np.outer(g, np.r_[c.force, c.moment])))
                active |= g != 0
        if active.any():
            k = np.flatnonzero(active)
            loaded = dynamics.rnea_with_contacts(
                robot, q[k], v[k], acc[k], [(f, p, F[k]) for f, p, F in loads]
            )
            tau[k], base[k] = loaded.tau, loaded.base
        rng = np.random.default_rng([self.seed, 1, i])
        effort = self._sensor("joints", tau, rng)
        wrench = np.hstack(
            [self._sensor("force", base[:, :3], rng), self._sensor("moment", base[:, 3:], rng)]
        )
        joints = self.js.bulk(t_ns, q, v, effort)
        base_msgs = list(self.ws.bulk(header, wrench))
        if not self.checked:  # the bulk bytes are rosbags' bytes
            for k in (0, 1, t.size - 1):
                sec, nsec = int(t_ns[k] // 10**9), int(t_ns[k] % 10**9)
                assert joints[k] == self.js.serialize(sec, nsec, q[k], v[k], effort[k])
                assert base_msgs[k] == next(self.ws.reference(header[k : k + 1], wrench[k : k + 1]))
            self.checked = True
        return {"joints": joints, "base": base_msgs}

    def messages(self, topic: str, pieces: Iterable[int] | None = None) -> Iterator[bytes]:
        """The messages of ``topic`` ("joints" or "base") of ``pieces`` (all by default)."""
        for i in range(self.count) if pieces is None else pieces:
            if i not in self.cache:
                self.cache[i] = self.simulate(i)
            yield from self.cache[i][topic]
            del self.cache[i][topic]
            if not self.cache[i]:
                del self.cache[i]

    def series(self, pieces: range) -> list[Any]:
        """``write.Encoded`` series of the robot description (with the first piece only), the
        joint states and the base wrench of ``pieces``."""
        from ftaudit.ingest.columns import STRING, WRENCH_STAMPED
        from ftaudit.ingest.write import Encoded

        joint_log, base_log = self.log_times(pieces)
        store = self.store
        urdf = [bytes(store.serialize_cdr(store.types[STRING](data=self.robot.urdf), STRING))]
        first = pieces.start == 0
        return [
            Encoded(DESCRIPTION_TOPIC, STRING, joint_log[:1] if first else joint_log[:0],
                    urdf if first else []),
            Encoded(JOINT_TOPIC, self.js.msgtype, joint_log, self.messages("joints", pieces)),
            Encoded(BASE_TOPIC, WRENCH_STAMPED, base_log, self.messages("base", pieces)),
        ]  # fmt: skip


def generate_log(path: Path, minutes: float, seed: int = 1) -> None:
    """Write the log (module docstring) to ``path``: a bare ROS 2 .mcap file (LZ4 chunks)."""
    from ftaudit.ingest.write import write_mcap

    p = Pieces(minutes, seed)
    tmp = path.with_name(path.name + ".partial")
    tmp.unlink(missing_ok=True)
    write_mcap(tmp, p.series(range(p.count)), p.store)
    tmp.rename(path)


def generate_split_log(
    folder: Path, minutes: float, storage: str, split_minutes: float, seed: int = 1
) -> list[Path]:
    """Write the log as a rosbag2 bag in ``folder`` (new): one storage file (``storage``: mcap
    or sqlite3, rosbags' writers) per ``split_minutes`` of log, a metadata.yaml listing them;
    the same messages as ``generate_log``'s. Returns the storage files."""
    from rosbags.rosbag2 import StoragePlugin

    from ftaudit.ingest.splitbag import SplitWriter

    p = Pieces(minutes, seed)
    per_split = round(split_minutes * 60 / PIECE_S)
    assert per_split >= 1 and abs(per_split * PIECE_S - split_minutes * 60) < 1e-9, (
        f"a split is a whole number of {PIECE_S:g} s pieces"
    )
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with SplitWriter(folder, plugin, p.store) as writer:
        return [
            writer.write_split(p.series(range(a, min(p.count, a + per_split))))
            for a in range(0, p.count, per_split)
        ]
