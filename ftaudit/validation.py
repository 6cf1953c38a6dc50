"""Typed checks of parsed TOML against a declarative schema (cell files, DH tables).

A schema is a ``Table`` of fields; ``check`` walks the data and the schema together and returns
plain converted values (only the keys the data gives; the caller's dataclass defaults fill the
rest), or raises the caller's error with one line naming the dotted key, what was expected and
what came. Nothing is coerced across TOML types: a boolean must be a TOML boolean, a number a
TOML integer or float (never a string), and every number must be finite.
"""

from __future__ import annotations

import enum
import math
import reprlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

__all__ = [
    "Choice",
    "Flag",
    "Invalid",
    "Map",
    "Number",
    "Numbers",
    "Rows",
    "Sign",
    "Table",
    "Text",
    "Vector",
    "check",
    "shown",
]

MAX_SHOWN = 60  # characters of a value shown in a message
_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxdict = 2, 4, 3
_REPR.maxstring = _REPR.maxother = 40


class Invalid(Exception):
    """A value does not fit its field; the argument says what would."""


class Field(Protocol):
    """One key's rule: ``expected`` in words, ``convert`` a TOML value or raise Invalid."""

    @property
    def expected(self) -> str: ...

    def convert(self, value: Any) -> Any: ...


def shown(value: Any) -> str:
    """A bounded repr of a value (at most MAX_SHOWN characters, nesting cut) and its TOML type."""
    text = _REPR.repr(value)
    if len(text) > MAX_SHOWN:
        text = text[: MAX_SHOWN - 3] + "..."
    return f"{text} ({_toml_type(value)})"


def _toml_type(value: Any) -> str:
    for kind, name in ((bool, "a boolean"), (int, "an integer"), (float, "a float")):
        if isinstance(value, kind):
            return name
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, Mapping):
        return "a table"
    return f"a {type(value).__name__}"


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


@dataclass(frozen=True)
class Number:
    """A finite number, optionally whole, within bounds (``gt``/``ge``/``lt``/``le``)."""

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    integer: bool = False
    unit: str = ""

    @property
    def expected(self) -> str:
        bounds = [
            f"{op} {bound:g}"
            for op, bound in ((">", self.gt), (">=", self.ge), ("<", self.lt), ("<=", self.le))
            if bound is not None
        ]
        words = "a whole number" if self.integer else "a finite number"
        if bounds:
            words += " " + " and ".join(bounds)
        return words + (f" ({self.unit})" if self.unit else "")

    def convert(self, value: Any) -> Any:
        if not _is_number(value) or abs(value) > 1e300 or not math.isfinite(value):
            raise Invalid(self.expected)
        if self.integer and not float(value).is_integer():
            raise Invalid(self.expected)
        if (
            (self.gt is not None and not value > self.gt)
            or (self.ge is not None and not value >= self.ge)
            or (self.lt is not None and not value < self.lt)
            or (self.le is not None and not value <= self.le)
        ):
            raise Invalid(self.expected)
        return int(value) if self.integer else float(value)


@dataclass(frozen=True)
class Sign:
    """The integer 1 or -1 (a channel's sign); a float."""

    @property
    def expected(self) -> str:
        return "1 or -1"

    def convert(self, value: Any) -> Any:
        if not _is_number(value) or value not in (1, -1):
            raise Invalid(self.expected)
        return float(value)


@dataclass(frozen=True)
class Text:
    """A non-empty string of at most ``most`` characters; ``rule`` (``rule_says`` in words) may
    refuse more."""

    rule: Callable[[str], bool] | None = None
    rule_says: str = ""
    most: int = 1024

    @property
    def expected(self) -> str:
        words = f"a non-empty string of at most {self.most} characters"
        return words + (f" {self.rule_says}" if self.rule_says else "")

    def convert(self, value: Any) -> Any:
        if not isinstance(value, str) or not 0 < len(value) <= self.most:
            raise Invalid(self.expected)
        if self.rule is not None and not self.rule(value):
            raise Invalid(self.expected)
        return value


@dataclass(frozen=True)
class Flag:
    """A TOML boolean (``true``/``false``; no string or number stands for one)."""

    @property
    def expected(self) -> str:
        return "true or false (a TOML boolean, unquoted)"

    def convert(self, value: Any) -> Any:
        if not isinstance(value, bool):
            raise Invalid(self.expected)
        return value


@dataclass(frozen=True)
class Choice:
    """One of a few strings; with ``enum_type``, converted to its member of that value."""

    values: tuple[str, ...]
    enum_type: type[enum.Enum] | None = None

    @property
    def expected(self) -> str:
        return " or ".join(f"'{v}'" for v in self.values)

    def convert(self, value: Any) -> Any:
        if not isinstance(value, str) or value not in self.values:
            raise Invalid(self.expected)
        return self.enum_type(value) if self.enum_type is not None else value


@dataclass(frozen=True)
class Vector:
    """A list of exactly ``n`` numbers, each fitting ``item``; a tuple of floats."""

    n: int
    item: Number = Number()

    @property
    def expected(self) -> str:
        what = "numbers" if self.item == Number() else f"numbers, each {self.item.expected}"
        return f"a list of {self.n} {what}"

    def convert(self, value: Any) -> Any:
        if not isinstance(value, list) or len(value) != self.n:
            raise Invalid(self.expected)
        try:
            return tuple(self.item.convert(x) for x in value)
        except Invalid:
            raise Invalid(self.expected) from None


@dataclass(frozen=True)
class Numbers:
    """One number or a list of 1..``most`` numbers, each fitting ``item``; a tuple of floats."""

    item: Number | Sign = Number(gt=0)
    most: int = 64

    @property
    def expected(self) -> str:
        return f"a number or a list of 1..{self.most} numbers, each {self.item.expected}"

    def convert(self, value: Any) -> Any:
        items = value if isinstance(value, list) else [value]
        if not 1 <= len(items) <= self.most:
            raise Invalid(self.expected)
        try:
            return tuple(self.item.convert(x) for x in items)
        except Invalid:
            raise Invalid(self.expected) from None


@dataclass(frozen=True)
class Map:
    """A table of at most ``most`` names, each -> a value fitting ``item``; a dict."""

    item: Any  # a Field
    most: int = 256

    @property
    def expected(self) -> str:
        return f"a table of at most {self.most} names"


@dataclass(frozen=True)
class Table:
    """A TOML table: key -> Field, Table or Rows; ``required`` keys must be present."""

    keys: Mapping[str, Any]
    required: frozenset[str] = field(default_factory=frozenset)


@dataclass(frozen=True)
class Rows:
    """An array of 1..``most`` tables (``[[name]]``), each checked against ``table``."""

    table: Table
    most: int = 512


def check(data: Any, schema: Table, bad: Callable[[str], Exception], where: str = "") -> Any:
    """``data`` checked against ``schema``: a dict of converted values (nested for sub-tables,
    lists of dicts for Rows), or ``bad(message)`` raised for the first key that does not fit."""
    if not isinstance(data, Mapping):
        raise bad(f"[{where}] must be a table, found {shown(data)}")
    unknown = sorted(str(k) for k in data if k not in schema.keys)
    if unknown:
        listed = [shown(k).rsplit(" (", 1)[0] for k in unknown[:5]]
        more = f" and {len(unknown) - 5} more" if len(unknown) > 5 else ""
        raise bad(
            f"unknown key(s) [{', '.join(listed)}]{more} in [{where or 'top level'}]; "
            f"allowed: {sorted(schema.keys)}"
        )
    out: dict[str, Any] = {}
    for key, rule in schema.keys.items():
        dotted = f"{where}.{key}" if where else key
        if key not in data:
            if key in schema.required:
                raise bad(f"{dotted} is required: {_expected(rule, key)}")
            continue
        value = data[key]
        if isinstance(rule, Table):
            out[key] = check(value, rule, bad, dotted)
        elif isinstance(rule, Map):
            if not isinstance(value, Mapping) or len(value) > rule.most:
                raise bad(f"{dotted} must be {rule.expected}, found {shown(value)}")
            out[key] = {
                str(k): _value(v, rule.item, f"{dotted}.{_name(k)}", bad) for k, v in value.items()
            }
        elif isinstance(rule, Rows):
            if not isinstance(value, list) or not 1 <= len(value) <= rule.most:
                raise bad(f"{dotted} must be 1..{rule.most} [[{key}]] tables, found {shown(value)}")
            out[key] = [check(v, rule.table, bad, f"{dotted}[{i}]") for i, v in enumerate(value, 1)]
        else:
            out[key] = _value(value, rule, dotted, bad)
    return out


def _value(value: Any, rule: Any, dotted: str, bad: Callable[[str], Exception]) -> Any:
    try:
        return rule.convert(value)
    except Invalid as err:
        raise bad(f"{dotted} must be {err}, found {shown(value)}") from None


def _name(key: Any) -> str:
    text = str(key)
    return text if len(text) <= 40 and text.isprintable() else _REPR.repr(text)


def _expected(rule: Any, key: str) -> str:
    if isinstance(rule, Table):
        return "a table"
    if isinstance(rule, Rows):
        return f"1..{rule.most} [[{key}]] tables"
    return str(rule.expected)
