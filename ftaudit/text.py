"""Strings from logs and cell files (topic, joint, link, frame and cell names, type names) made
harmless where they are shown: the terminal, the figures and the HTML and PDF reports.

A log can name a topic ``/a\\x1b]0;title\\x07`` (a terminal escape that sets the window title) or a
joint ``</svg><script>``. In the HTML and PDF reports jinja2's autoescaping covers markup, and in
the figures the SVG writer's escaping; a bidi override would still reverse the rest of a line,
and XML cannot hold most control characters, so they are shown escaped everywhere.
"""

from __future__ import annotations

import unicodedata
from typing import Any

# Unicode categories that move the cursor, change the terminal's state or reorder text instead of
# showing a glyph: C0/C1 controls and DEL (Cc), format characters such as the bidi overrides
# U+202A-U+202E and U+2066-U+2069 (Cf), line and paragraph separators (Zl, Zp), and the
# unassigned and surrogate code points (Cn, Cs) whose effect a terminal cannot be relied on for.
_HIDDEN = frozenset({"Cc", "Cf", "Zl", "Zp", "Cn", "Cs"})


def _escaped(c: str) -> str:
    n = ord(c)
    if n < 0x100:
        return f"\\x{n:02x}"
    return f"\\u{n:04x}" if n < 0x10000 else f"\\U{n:08x}"


def printable(s: str, keep: str = "") -> str:
    """``s`` with every control, format or separator character (but those in ``keep``) written
    as its escape (``\\x1b``, ``\\u202e``); other characters, backslashes included, as they are."""
    if s.isprintable():  # the common case: nothing hidden (space is printable, tab is not)
        return s
    return "".join(
        _escaped(c) if unicodedata.category(c) in _HIDDEN and c not in keep else c for c in s
    )


def figure_text(s: str) -> str:
    """``s`` as a figure's text (title, label, legend, tick label, annotation): printable, as
    written otherwise (a ``$`` is a dollar sign; the SVG writer escapes the markup)."""
    return printable(s)


def shown(value: Any) -> Any:
    """A template expression's value before autoescaping (jinja2's ``finalize``): a string's
    control characters escaped, newlines and tabs kept; markup the template made (``|safe``)
    and other values as they are."""
    if isinstance(value, str) and not hasattr(value, "__html__"):
        return printable(value, keep="\n\t")
    return value
