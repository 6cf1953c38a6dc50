"""Hostile corpus cases. Sensor sanity: constant, stuck or saturated channels and several robot
descriptions.
"""

from __future__ import annotations

from .corpus import Case


def cases() -> list[Case]:
    """This class's cases, in a fixed order."""
    return []
