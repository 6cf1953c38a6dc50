"""results.mcap's markers of where each event touched the robot
(``visualization_msgs/msg/MarkerArray`` on ``/ftaudit/contacts``, one array per event at its
strongest sample): per layout that places a point, a sphere at the point in the touched link's
frame (``frame_locked``: it moves with the link in a viewer that has the log's TF), the force on
the robot as an arrow into the point, and a text naming the event, the link and the force; each
lives as long as its event."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from rosbags.typesys.store import Typestore

from ftaudit.contact.arrows import arrow_tail

MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
NAMESPACE = "ftaudit/contacts"
SPHERE_M = 0.02  # the point's sphere, diameter
ADD, ARROW, SPHERE, TEXT = 0, 0, 2, 9  # visualization_msgs/Marker's action and types
COLOURS = {  # RGBA per layout, as the report draws them
    "joints": (0.12, 0.47, 0.71, 1.0),
    "base": (1.0, 0.50, 0.05, 1.0),
    "fused": (0.84, 0.15, 0.16, 1.0),
}


@dataclass(frozen=True)
class ContactMarker:
    """One layout's contact of one event: the event's number (from 1), the layout, the touched
    link's frame, the point in it (m), the force on the robot in it (N; None: not drawn), how
    long the marker lives (ns: the event's length) and its text."""

    event: int
    layout: str
    frame: str
    point_m: tuple[float, float, float]
    force_N: tuple[float, float, float] | None
    lifetime_ns: int
    text: str


def marker_array(store: Typestore, sec: int, nsec: int, markers: Sequence[ContactMarker]) -> Any:
    """One event's MarkerArray at the stamp (sec, nsec): per marker a sphere, an arrow where it
    has a force and a text, ids counting from the event's number times 100."""
    t = store.types
    header_t, time_t = t["std_msgs/msg/Header"], t["builtin_interfaces/msg/Time"]
    marker_t, point_t = t["visualization_msgs/msg/Marker"], t["geometry_msgs/msg/Point"]
    pose_t, quat_t = t["geometry_msgs/msg/Pose"], t["geometry_msgs/msg/Quaternion"]
    vec_t, colour_t = t["geometry_msgs/msg/Vector3"], t["std_msgs/msg/ColorRGBA"]
    duration_t = t["builtin_interfaces/msg/Duration"]
    image_t, mesh_t = t["sensor_msgs/msg/CompressedImage"], t["visualization_msgs/msg/MeshFile"]
    empty = np.empty(0, dtype=np.uint8)
    out = []

    def marker(m: ContactMarker, k: int, kind: int, at: Any, scale: Any, points: list[Any],
               text: str = "") -> Any:  # fmt: skip
        life = duration_t(sec=m.lifetime_ns // 1_000_000_000, nanosec=m.lifetime_ns % 1_000_000_000)
        return marker_t(
            header=header_t(time_t(sec, nsec), m.frame), ns=NAMESPACE, id=100 * m.event + k,
            type=kind, action=ADD, pose=pose_t(at, quat_t(0.0, 0.0, 0.0, 1.0)),
            scale=scale, color=colour_t(*COLOURS.get(m.layout, (0.5, 0.5, 0.5, 1.0))),
            lifetime=life, frame_locked=True, points=points, colors=[], texture_resource="",
            texture=image_t(header_t(time_t(0, 0), ""), "", empty), uv_coordinates=[],
            text=text, mesh_resource="", mesh_file=mesh_t("", empty),
            mesh_use_embedded_materials=False,
        )  # fmt: skip

    origin = point_t(0.0, 0.0, 0.0)
    for i, m in enumerate(markers):
        at = point_t(*m.point_m)
        size = vec_t(SPHERE_M, SPHERE_M, SPHERE_M)
        out.append(marker(m, 3 * i, SPHERE, at, size, []))
        if m.force_N is not None:
            tail = point_t(*arrow_tail(m.point_m, m.force_N).tolist())
            shaft = vec_t(0.008, 0.016, 0.03)  # shaft and head diameters, head length (m)
            out.append(marker(m, 3 * i + 1, ARROW, origin, shaft, [tail, at]))
        above = point_t(m.point_m[0], m.point_m[1], m.point_m[2] + 0.05)
        out.append(marker(m, 3 * i + 2, TEXT, above,
                          vec_t(0.0, 0.0, 0.03), [], m.text))  # fmt: skip
    return t[MARKER_ARRAY](markers=out)
