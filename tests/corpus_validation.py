"""Hostile corpus cases. Validation at the door: cell files and URDF inertials that must be refused
with one line.
"""

from __future__ import annotations

from .corpus import Case


def cases() -> list[Case]:
    """This class's cases, in a fixed order."""
    return []
