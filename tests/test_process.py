"""Process-wide settings: applied only where a virtio balloon reports free pages."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ftaudit import process


def _device(root: Path, name: str, device: str, features: str) -> None:
    d = root / name
    d.mkdir(parents=True)
    (d / "device").write_text(device + "\n")
    (d / "features").write_text(features + "\n")


def test_free_page_reporting_reads_the_balloons_feature_bit(tmp_path: Path) -> None:
    bits = "0" * 64
    with_reporting = bits[:5] + "1" + bits[6:]
    _device(tmp_path / "a", "virtio0", "0x0005", with_reporting)
    _device(tmp_path / "a", "virtio1", "0x0002", bits)
    assert process.free_page_reporting(tmp_path / "a")
    _device(tmp_path / "b", "virtio0", "0x0005", bits[:3] + "1" + bits[4:])  # free page hint only
    assert not process.free_page_reporting(tmp_path / "b")
    _device(tmp_path / "c", "virtio0", "0x0002", with_reporting)  # bit 5 of a block device
    assert not process.free_page_reporting(tmp_path / "c")
    assert not process.free_page_reporting(tmp_path / "absent")


def test_small_pages_puts_numpys_setting_back() -> None:
    from numpy._core import multiarray

    before = multiarray._set_madvise_hugepage(True)
    try:
        with process.small_pages():
            inside = multiarray._set_madvise_hugepage(True)
            multiarray._set_madvise_hugepage(inside)
        after = multiarray._set_madvise_hugepage(True)
        # off inside exactly when this machine reports free pages; on again after the block
        assert inside is (not process.free_page_reporting())
        assert after is True
        assert np.ones(4).sum() == 4.0
    finally:
        multiarray._set_madvise_hugepage(before)
