"""Message definitions: which types of a log ftaudit can decode, and the decoder for each.

Definitions come from the log itself (rosbag1 connection headers, rosbag2 type descriptions,
MCAP schemas), else from rosbags' default typestores (ROS 2 latest for CDR, Noetic for ROS 1)
with the vendors' state messages added: Franka's (``ftaudit.ingest.franka_msgs``), Kinova's
(``kortex_msgs``) and iiwa_stack's (``iiwa_msgs``). The last two are ROS 1 drivers' types; they
are in the ROS 2 store too, for their logs converted to rosbag2 without definitions.
Each distinct definition text gets its own typestore, so a log may carry types whose definitions
clash with the defaults or with each other.
"""

from __future__ import annotations

import struct
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg
from rosbags.typesys import get_typestore as _get_typestore
from rosbags.typesys.msg import normalize_msgtype
from rosbags.typesys.store import Typestore

from ftaudit.ingest import franka_msgs, iiwa_msgs, joint_parts, joint_sources, kortex_msgs
from ftaudit.ingest.bulk import BULK_TYPES, standard_definition
from ftaudit.ingest.columns import Undecodable

CDR = "cdr"
ROS1 = "ros1"
_IDL_SEP = "=" * 80 + "\n"


def normalize_type(name: str) -> str:
    """ROS 2 style type name: ``sensor_msgs/JointState`` -> ``sensor_msgs/msg/JointState``."""
    if name.count("/") != 1:
        return name
    return normalize_msgtype(name)


# what rosbags' deserializers raise on bytes that do not hold the message: a length prefix past
# the end (SerdeError, struct.error, ValueError from numpy), one so large that it cannot be
# allocated, a string that is not UTF-8
DECODE_ERRORS = (
    SerdeError, struct.error, IndexError, ValueError, UnicodeDecodeError, MemoryError,
    OverflowError,
)  # fmt: skip


Deserialize = Callable[[bytes | memoryview], Any]


def _guarded(deserialize: Deserialize) -> Deserialize:
    """``deserialize`` that gives an Undecodable (with the reason) instead of raising on bytes
    that do not decode, so that one corrupt message does not end the whole log's reading."""

    def guarded(raw: bytes | memoryview) -> Any:
        try:
            return deserialize(raw)
        except DECODE_ERRORS as err:
            why = str(err).splitlines()[0].rstrip(".") if str(err) else ""
            return Undecodable(why or type(err).__name__)

    return guarded


_XYZ = ("x", "y", "z")
_STAMP = ("header.stamp.sec", "header.stamp.nanosec")
# the fields ftaudit.ingest.columns reads of each type it decodes
READ_FIELDS: dict[str, tuple[str, ...]] = {
    "sensor_msgs/msg/JointState": (*_STAMP, "name", "position", "velocity", "effort"),
    "geometry_msgs/msg/WrenchStamped": (
        *_STAMP,
        "header.frame_id",
        *(f"wrench.{v}.{a}" for v in ("force", "torque") for a in _XYZ),
    ),
    "geometry_msgs/msg/Wrench": tuple(f"{v}.{a}" for v in ("force", "torque") for a in _XYZ),
    "std_msgs/msg/String": ("data",),
}


def missing_fields(store: Typestore, msgtype: str) -> list[str]:
    """The fields of READ_FIELDS[msgtype] that the store's definition of msgtype lacks (a log
    may carry its own, damaged or different, definition of a standard type)."""
    missing = []
    for path in READ_FIELDS.get(msgtype, ()):
        typ: str | None = msgtype
        for name in path.split("."):
            fields = dict(store.fielddefs[typ][1]) if typ in store.fielddefs else {}
            desc = fields.get(name)
            if desc is None:
                missing.append(path)
                break
            typ = desc[1] if isinstance(desc[1], str) else None  # a nested message, or a value
    if msgtype in store.fielddefs:
        names = [n for n, _ in store.fielddefs[msgtype][1]]
        missing += joint_sources.lacking(names, msgtype) + joint_parts.lacking(names, msgtype)
    return missing


@dataclass(frozen=True)
class Decoder:
    """How to turn one connection's raw bytes into a message object (or why it cannot)."""

    msgtype: str
    deserialize: Deserialize | None
    reason: str = ""
    bulk: bool = False  # the definition is the standard one, so ftaudit.ingest.bulk may decode it

    @property
    def decodable(self) -> bool:
        return self.deserialize is not None


# the types decoded in bulk and the types inside them, as rosbags' default stores define them
# (ROS 1's Header has its seq): a log's own definitions are compared with these, so that a log
# that carries its definitions never loads a whole default store (0.1 s)
_STANDARD_MSGS = {
    "sensor_msgs/msg/JointState": (
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
        "float64[] effort\n"
    ),
    "std_msgs/msg/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "builtin_interfaces/msg/Time": "int32 sec\nuint32 nanosec\n",
    "geometry_msgs/msg/WrenchStamped": "std_msgs/Header header\ngeometry_msgs/Wrench wrench\n",
    "geometry_msgs/msg/Wrench": "geometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque\n",
    "geometry_msgs/msg/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
}
_ROS1_HEADER = "uint32 seq\nbuiltin_interfaces/Time stamp\nstring frame_id\n"


@dataclass(frozen=True)
class StandardTypes:
    """The field definitions of the types decoded in bulk (``fielddefs``, as a typestore's)."""

    fielddefs: dict[str, Any]


def standard_types(encoding: str) -> StandardTypes:
    """The default definitions of the types decoded in bulk and those inside them, for
    ``encoding``'s store (ROS 1 Noetic for "ros1", else ROS 2 latest)."""
    with _LOCK:
        if encoding not in _STANDARD:
            defs: dict[str, Any] = {}
            for name, text in _STANDARD_MSGS.items():
                if encoding == ROS1 and name == "std_msgs/msg/Header":
                    text = _ROS1_HEADER
                defs.update(get_types_from_msg(text, name))
            _STANDARD[encoding] = StandardTypes(defs)
        return _STANDARD[encoding]


_LOCK = threading.Lock()
_STANDARD: dict[str, StandardTypes] = {}  # per encoding
_DEFAULTS: dict[tuple[str, bool], Typestore] = {}  # (encoding, with the vendors' types)
_DEFINED: dict[tuple[str, str, str], Typestore | str] = {}  # (msgtype, fmt, text)


def default_store(encoding: str, vendors: bool = True) -> Typestore:
    """rosbags' default typestore of ``encoding`` (ROS 1 Noetic for "ros1", else ROS 2 latest),
    with the vendors' state messages when ``vendors``; made once per process and shared (only
    read after: decoders, and the comparison of a log's definitions with the standard ones).
    Writers take a fresh one (:func:`ros1_store`, :func:`ros2_store`)."""
    key = (encoding, vendors)
    with _LOCK:
        if key not in _DEFAULTS:
            ros1 = encoding == ROS1
            base = _get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.LATEST)
            _DEFAULTS[key] = _vendors(franka_msgs.register(base, ros1=ros1)) if vendors else base
        return _DEFAULTS[key]


def _defined(msgtype: str, fmt: str, text: str) -> Typestore | str:
    """The typestore of one definition text carried by a log (made once per process per text),
    or why it does not parse."""
    key = (msgtype, fmt, text)
    with _LOCK:
        if key in _DEFINED:
            return _DEFINED[key]
    try:
        if fmt == "idl":
            typs: dict[str, Any] = {}
            if text.startswith(f"{_IDL_SEP}IDL: "):
                for part in text.split(_IDL_SEP)[1:]:
                    typs.update(get_types_from_idl(part.split("\n", 1)[1]))
            else:
                typs.update(get_types_from_idl(text))
        else:
            typs = dict(get_types_from_msg(text, msgtype))
        made = _get_typestore(Stores.EMPTY)
        made.register(typs)
        store: Typestore | str = made
    except (TypesysError, ValueError, IndexError, KeyError, AssertionError) as err:
        detail = str(err).splitlines()[0] if str(err) else type(err).__name__
        store = f"its {fmt} definition in the log does not parse: {detail}"
    with _LOCK:
        return _DEFINED.setdefault(key, store)


class TypeResolver:
    """Makes a Decoder per connection, from the log's own definitions or the defaults (both
    made once per process: :func:`default_store`, :func:`_defined`)."""

    def _default(self, encoding: str, msgtype: str | None = None) -> Typestore:
        """The default store; the vendors' types are added only for a type the plain one
        lacks (their definitions are parsed on first use)."""
        base = default_store(encoding, vendors=False)
        if msgtype is None or msgtype in base.types:
            return base
        return default_store(encoding)

    def decoder(self, msgtype: str, encoding: str, fmt: str = "", text: str = "") -> Decoder:
        """Decoder for ``msgtype`` serialized as ``encoding`` ("cdr" or "ros1").

        ``fmt`` is "msg" or "idl" when the log carries the definition ``text``, else "".
        """
        if encoding not in (CDR, ROS1):
            return Decoder(msgtype, None, f"message encoding {encoding!r} is not cdr or ros1")
        store: Typestore | str
        if fmt and text.strip():
            store = _defined(msgtype, fmt, text)
        else:
            store = self._default(encoding, msgtype)
            if msgtype not in store.types:
                origin = "ROS 1 Noetic" if encoding == ROS1 else "ROS 2 latest"
                return Decoder(
                    msgtype,
                    None,
                    f"no definition of {msgtype!r} in the log and none in rosbags' "
                    f"{origin} typestore",
                )
        if isinstance(store, str):
            # An unparsable definition of a standard type: trust rosbags' default definition.
            if msgtype in self._default(encoding, msgtype).types:
                store = self._default(encoding, msgtype)
            else:
                return Decoder(msgtype, None, store)
        if msgtype not in store.types:
            return Decoder(msgtype, None, f"the log's definition does not define {msgtype!r}")
        lacking = missing_fields(store, msgtype)
        if lacking:
            return Decoder(
                msgtype, None, f"the log's definition of {msgtype!r} lacks {', '.join(lacking)}"
            )
        ts = store
        bulk = msgtype in BULK_TYPES and standard_definition(ts, standard_types(encoding), msgtype)
        if encoding == ROS1:
            return Decoder(
                msgtype, _guarded(lambda raw: ts.deserialize_ros1(raw, msgtype)), bulk=bulk
            )
        return Decoder(msgtype, _guarded(lambda raw: ts.deserialize_cdr(raw, msgtype)), bulk=bulk)


def _vendors(store: Typestore) -> Typestore:
    return iiwa_msgs.register(kortex_msgs.register(store))


def ros1_store() -> Typestore:
    """A fresh ROS 1 Noetic typestore with the vendors' ROS 1 types (for reading and writing)."""
    return _vendors(franka_msgs.register(_get_typestore(Stores.ROS1_NOETIC), ros1=True))


def ros2_store() -> Typestore:
    """A fresh ROS 2 typestore, latest distribution, with the vendors' types, Franka's of ROS 2
    (for reading and writing)."""
    return _vendors(franka_msgs.register(_get_typestore(Stores.LATEST), ros1=False))
