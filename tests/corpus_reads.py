"""Hostile corpus cases. Bounded reads and the format by content: FIFOs, devices, sockets, YAML
bombs, wrong suffixes, times out of range.
"""

from __future__ import annotations

from .corpus import Case


def cases() -> list[Case]:
    """This class's cases, in a fixed order."""
    return []
