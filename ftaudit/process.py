"""Process-wide memory and exit settings, each applied only where it pays.

- **Ordinary pages** (:func:`small_pages`) and **freed memory kept** (:func:`keep_freed_memory`):
  on a virtual machine whose balloon reports free pages to the host (virtio feature
  ``VIRTIO_BALLOON_F_REPORTING``), every page the process gets anew costs a host fault, a huge
  page many; an analysis frees and makes again arrays of the log's length in every stage.
  Where no such balloon is found (:func:`free_page_reporting`), numpy's and glibc's defaults
  stand.
- **Freed memory handed back** (:func:`release_freed`): between the stages of an analysis in
  time blocks, where a bounded peak matters more than the pages' cost.
- **No interpreter teardown after analyze** (:func:`exit_at_once`): the teardown frees the
  analysis's arrays one by one, which costs the same on any machine; the outputs are committed
  and closed by then.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import importlib
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

VIRTIO_DEVICES = Path("/sys/bus/virtio/devices")
BALLOON_DEVICE = "0x0005"  # virtio device id of a memory balloon
REPORTING_BIT = 5  # VIRTIO_BALLOON_F_REPORTING: free page reporting
MMAP_THRESHOLD = 64 << 20  # bytes: blocks this large are handed back when freed


def free_page_reporting(devices: Path = VIRTIO_DEVICES) -> bool:
    """Whether a virtio balloon with free page reporting is bound: its ``features`` file (one
    character per feature bit, bit 0 first) has bit REPORTING_BIT set."""
    try:
        for dev in devices.iterdir():
            if (dev / "device").read_text().strip() != BALLOON_DEVICE:
                continue
            bits = (dev / "features").read_text().strip()
            if len(bits) > REPORTING_BIT and bits[REPORTING_BIT] == "1":
                return True
    except OSError:
        return False
    return False


@functools.cache
def _reporting() -> bool:
    return free_page_reporting()


@contextlib.contextmanager
def small_pages() -> Iterator[None]:
    """numpy's arrays on ordinary pages while the block runs, where free pages are reported
    (numpy's setting is put back). numpy asks for transparent huge pages
    (``madvise(MADV_HUGEPAGE)``) for every array of 4 MiB or more; the setting is numpy's one
    for the whole process, so the block should not run beside other numpy work."""
    multiarray = importlib.import_module("numpy._core.multiarray")
    setter: Callable[[bool], bool] | None = getattr(multiarray, "_set_madvise_hugepage", None)
    if setter is None or not _reporting():
        yield
        return
    before = setter(False)
    try:
        yield
    finally:
        setter(before)


def keep_freed_memory() -> None:
    """Where free pages are reported and glibc is the allocator: memory the process frees stays
    in it for reuse (one arena, no trimming), except blocks of MMAP_THRESHOLD or more, which are
    mapped on their own and handed back when freed (kept, the largest fragment the heap)."""
    if not _reporting():
        return
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return
    mallopt = getattr(libc, "mallopt", None)
    if mallopt is None:
        return
    M_TRIM_THRESHOLD, M_MMAP_THRESHOLD, M_ARENA_MAX = -1, -3, -8
    mallopt(M_ARENA_MAX, 1)
    mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)  # fixed: glibc's own threshold would grow
    mallopt(M_TRIM_THRESHOLD, 2**31 - 1)


def release_freed() -> None:
    """Hand the memory the process has freed back to the system (glibc's ``malloc_trim``):
    between the stages of an analysis in time blocks, whose blocks' arrays are freed by the
    thousand, so that what one stage freed does not stay in the process's peak beside the
    next stage's. Elsewhere (another allocator) nothing."""
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return
    trim = getattr(libc, "malloc_trim", None)
    if trim is not None:
        trim(0)


def exit_at_once(code: object) -> None:
    """End the process now with ``code`` (an int, None for 0, else printed and 1), without the
    interpreter's teardown; stdout and stderr flushed first."""
    if code is not None and not isinstance(code, int):
        print(code, file=sys.stderr)
        code = 1
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code or 0)
