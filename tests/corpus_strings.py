"""Hostile corpus cases. Hostile strings: names that must reach the figures, the terminal, the HTML
and file names harmlessly.
"""

from __future__ import annotations

from .corpus import Case


def cases() -> list[Case]:
    """This class's cases, in a fixed order."""
    return []
