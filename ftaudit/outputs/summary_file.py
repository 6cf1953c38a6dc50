"""summary.json on disk: its schema, writing it, and whether a fleet can read one."""

from __future__ import annotations

import functools
import json
from importlib import resources
from pathlib import Path
from typing import Any

from ftaudit.atomic import atomic_write, write_text


def summary_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of summary.json, shipped in the package."""
    text = resources.files("ftaudit").joinpath("schemas/summary.schema.json").read_text("utf-8")
    schema: dict[str, Any] = json.loads(text)
    return schema


def write_summary(path: Path, summary: dict[str, Any]) -> None:
    """summary.json, UTF-8, NaN-free (None where a number is undefined)."""
    text = json.dumps(summary, indent=2, allow_nan=False) + "\n"
    atomic_write(path, lambda p: write_text(p, text))


# the sections of summary.json that the fleet table reads (ftaudit.fleet), and their JSON types
FLEET_SECTIONS: dict[str, type] = {
    "log": dict,
    "robot": dict,
    "events": list,
    "findings": list,
    "filter": dict,
    "detectability": dict,
    "model_fit": dict,
    "noise": dict,
}
JSON_TYPES = {dict: "object", list: "array", str: "string", bool: "boolean", int: "number",
              float: "number", type(None): "null"}  # fmt: skip


@functools.cache
def summary_schema_id() -> str:
    """The summary.json schema this version writes and reads (the shipped schema's const)."""
    text = resources.files("ftaudit").joinpath("schemas/summary.schema.json").read_text("utf-8")
    return str(json.loads(text)["properties"]["schema"]["const"])


def summary_problem(summary: dict[str, Any]) -> str | None:
    """Why the fleet cannot read a summary.json (another schema version, a section it needs
    missing or of another type), or None when it can."""
    found, expected = summary.get("schema"), summary_schema_id()
    if found != expected:
        return f"summary.json has schema {found!r}, expected {expected!r} (another ftaudit version)"
    for key, kind in FLEET_SECTIONS.items():
        if not isinstance(summary.get(key), kind):
            what = "missing" if key not in summary else f"a JSON {JSON_TYPES[type(summary[key])]}"
            return f"summary.json section '{key}' is {what}, expected a JSON {JSON_TYPES[kind]}"
    return None
