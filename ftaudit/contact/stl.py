"""STL meshes read with numpy: a robot's collision meshes are STL files, and a mesh library
takes most of a second to import, more than an analysis spends on its links' surfaces."""

from __future__ import annotations

from pathlib import Path

import numpy as np

_RECORD = np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])  # 50 bytes


def read_stl(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The vertices (V, 3) and triangles (F, 3) of a binary or ASCII STL file, the triangles'
    corners merged where they are the same point; a ValueError says what is wrong."""
    data = path.read_bytes()
    corners = _binary(data)
    if corners is None:
        corners = _ascii(data)
    if corners.shape[0] == 0:
        raise ValueError("no triangles in it")
    flat = corners.reshape(-1, 3)
    vertices, index = np.unique(flat, axis=0, return_inverse=True)
    return vertices, index.reshape(-1, 3).astype(np.int64)


def winding_consistent(faces: np.ndarray) -> bool:
    """Whether every edge shared by two triangles runs one way in one and the other way in
    the other (no directed edge appears twice)."""
    edges = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    return bool(np.unique(edges, axis=0).shape[0] == edges.shape[0])


def _binary(data: bytes) -> np.ndarray | None:
    """The corners (F, 3, 3) of a binary STL, or None when the bytes are not one: an 80-byte
    header, a triangle count and 50 bytes per triangle, exactly."""
    if len(data) < 84:
        return None
    count = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
    if len(data) != 84 + 50 * count:
        return None
    records = np.frombuffer(data, dtype=_RECORD, count=count, offset=84)
    return records["v"].astype(np.float64)


def _ascii(data: bytes) -> np.ndarray:
    """The corners (F, 3, 3) of an ASCII STL: every ``vertex x y z`` line, three a facet."""
    text = data.decode("ascii", errors="replace")
    if not text.lstrip().lower().startswith("solid"):
        raise ValueError(
            "neither a binary STL (its size does not match its count) nor an ASCII one"
        )
    values = [line.split()[1:4] for line in text.splitlines() if line.strip().startswith("vertex")]
    try:
        corners = np.array(values, dtype=np.float64)
    except ValueError as err:
        raise ValueError(f"an ASCII STL vertex that is not three numbers ({err})") from err
    if corners.ndim != 2 or corners.shape[1] != 3 or corners.shape[0] % 3:
        raise ValueError("an ASCII STL whose vertices do not make whole triangles")
    if not np.isfinite(corners).all():
        raise ValueError("an ASCII STL with a vertex that is not finite")
    return corners.reshape(-1, 3, 3)
