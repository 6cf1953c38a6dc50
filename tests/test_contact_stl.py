"""The STL reader (``ftaudit.contact.stl``) against trimesh's, on the built-in robots'
collision meshes and on files written here, binary and ASCII."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from ftaudit.contact.stl import read_stl, winding_consistent
from ftaudit.model import _erd_robots_dir


def _meshes() -> list[Path]:
    d = _erd_robots_dir()
    return sorted((d / "panda_description/meshes/collision").glob("*.stl")) + sorted(
        (d / "ur_description/meshes/ur5/collision").glob("*.stl")
    )


@pytest.mark.parametrize("path", _meshes(), ids=lambda p: p.name)
def test_the_collision_meshes_read_as_trimesh_reads_them(path: Path) -> None:
    v, f = read_stl(path)
    m = trimesh.load(str(path), force="mesh")
    assert len(v) == len(m.vertices) and len(f) == len(m.faces)
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    assert area.sum() == pytest.approx(m.area, rel=1e-9)
    np.testing.assert_allclose(np.sort(v, axis=0), np.sort(np.asarray(m.vertices), axis=0))
    assert winding_consistent(f) == bool(m.is_winding_consistent)


def test_binary_and_ascii_files_of_one_mesh_read_alike(tmp_path: Path) -> None:
    """A box written by trimesh as binary and as ASCII STL reads to the same triangles; a face
    turned the other way makes the winding inconsistent; a file that is neither is refused."""
    box = trimesh.creation.box(extents=(0.1, 0.2, 0.3))
    (tmp_path / "b.stl").write_bytes(box.export(file_type="stl"))
    (tmp_path / "a.stl").write_text(box.export(file_type="stl_ascii"))
    vb, fb = read_stl(tmp_path / "b.stl")
    va, fa = read_stl(tmp_path / "a.stl")
    np.testing.assert_allclose(va[fa], vb[fb], atol=1e-6)  # the ASCII file rounds the floats
    assert len(fb) == 12 and winding_consistent(fb)
    flipped = fb.copy()
    flipped[0] = flipped[0, ::-1]
    assert not winding_consistent(flipped)
    (tmp_path / "bad.stl").write_bytes(b"\0" * 90)
    with pytest.raises(ValueError, match="neither a binary STL"):
        read_stl(tmp_path / "bad.stl")
    (tmp_path / "short.stl").write_text("solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\n")
    with pytest.raises(ValueError, match="whole triangles"):
        read_stl(tmp_path / "short.stl")
