"""Fuzzing validation at the door with hypothesis: cell files whose keys get random values (the
right kind, a wrong type, nan/inf, huge integers, nested arrays and tables, unknown keys) load
as a CellConfig with only finite numbers or raise a ConfigError; URDFs whose links get random
masses and inertias (non-finite, negative, not positive definite, unparseable) load as a model
whose RNEA is finite or raise a ModelError. Never another exception, never a crash.

Each fuzzer is bounded (80 examples, no deadline) and takes a few seconds;
``FTAUDIT_FUZZ_EXAMPLES=2000`` runs more by hand.
"""

from __future__ import annotations

import json
import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from ftaudit.config import SCHEMA, CellConfig, load_config
from ftaudit.errors import ConfigError, ModelError
from ftaudit.model import RobotSpec, load_robot, lwa4d_urdf_path
from ftaudit.validation import Choice, Flag, Map, Number, Numbers, Table, Text, Vector

FUZZ = settings(
    max_examples=int(os.environ.get("FTAUDIT_FUZZ_EXAMPLES", "80")),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


# --- cell files ------------------------------------------------------------------------------


def _toml(value: Any) -> str:
    """A value as an inline TOML value (strings as JSON strings, which TOML reads the same)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml(v)}" for k, v in value.items()) + "}"


_SCALARS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.sampled_from([0, 1, 2, 3, 4, 6, 7, 0.0, 0.05, 0.5, 0.99, 1.0, 3.5, 1e300, -1.0]),
    st.booleans(),
    st.sampled_from(["false", "no", "51 ms", "header", "log", "", " x", "a/b", "lwa4d", "4"]),
    st.text(max_size=12),
)
_VALUES = st.recursive(
    _SCALARS,
    lambda inner: st.one_of(
        st.lists(inner, max_size=7),
        st.dictionaries(st.text(min_size=1, max_size=8), inner, max_size=3),
    ),
    max_leaves=6,
)


def _right_kind(rule: Any) -> st.SearchStrategy[Any]:
    """Values of the kind a rule takes (in range or near it), so that valid files come too."""
    small = st.floats(min_value=0.001, max_value=10.0)
    if isinstance(rule, Number):
        return st.integers(1, 7) if rule.integer else st.one_of(small, st.sampled_from([0.5, 3.0]))
    if isinstance(rule, Flag):
        return st.booleans()
    if isinstance(rule, Choice):
        return st.sampled_from(rule.values)
    if isinstance(rule, Text):
        return st.sampled_from(["lwa4d", "/ft", "cell-1", "arm.urdf"])
    if isinstance(rule, Vector):
        return st.lists(small, min_size=rule.n, max_size=rule.n)
    if isinstance(rule, Numbers):
        return st.one_of(small, st.lists(small, min_size=1, max_size=6))
    if isinstance(rule, Map):
        return st.dictionaries(st.sampled_from(["j1", "j2"]), _right_kind(rule.item), max_size=2)
    return _VALUES


@st.composite
def _table(draw: st.DrawFn, schema: Table) -> dict[str, Any]:
    """Some of a table's keys (and now and then an unknown one) with random values."""
    out: dict[str, Any] = {}
    for key in draw(st.lists(st.sampled_from(sorted(schema.keys)), max_size=4, unique=True)):
        rule = schema.keys[key]
        if isinstance(rule, Table) and draw(st.booleans()):
            out[key] = draw(_table(rule))
        else:
            out[key] = draw(st.one_of(_right_kind(rule), _VALUES))
    if draw(st.integers(0, 9)) == 0:
        out[draw(st.text(min_size=1, max_size=6))] = draw(_VALUES)
    return out


def _write_cell(path: Path, data: dict[str, Any]) -> None:
    lines = []
    for section, body in data.items():
        if isinstance(body, dict):
            lines.append(f"[{json.dumps(section)}]")
            lines += [f"{json.dumps(k)} = {_toml(v)}" for k, v in body.items()]
        else:
            lines.insert(0, f"{json.dumps(section)} = {_toml(body)}")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _numbers(obj: Any) -> list[float]:
    if isinstance(obj, dict):
        return [x for v in obj.values() for x in _numbers(v)]
    if isinstance(obj, list):
        return [x for v in obj for x in _numbers(v)]
    return [obj] if isinstance(obj, float) else []


@FUZZ
@given(data=_table(SCHEMA))
def test_cell_files_load_or_raise_a_config_error(tmp_path: Path, data: dict[str, Any]) -> None:
    path = tmp_path / "cell.toml"
    _write_cell(path, data)
    try:
        cfg = load_config(path)
    except ConfigError as err:
        event("ConfigError")
        msg = str(err)
        assert "\n" not in msg and len(msg) < 600 + len(str(path)), msg
        return
    event("a CellConfig")
    assert isinstance(cfg, CellConfig)
    assert all(math.isfinite(x) for x in _numbers(cfg.as_dict()))


# --- URDF inertials ----------------------------------------------------------------------------

_NUMBER_TEXT = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(min_value=-2.0, max_value=5.0).map(repr),
    st.sampled_from(["0", "1", "-1", "1e-12", "1e300", "nan", "inf", "-inf", "", "x", "1 2"]),
)


@st.composite
def _inertial(draw: st.DrawFn) -> tuple[str, tuple[str, ...]]:
    """A mass and six inertia entries (ixx iyy izz ixy ixz iyz), as the URDF's text."""
    if draw(st.booleans()):  # a plausible body: PD or nearly, sometimes not
        m = draw(st.floats(min_value=-1.0, max_value=20.0))
        d = draw(st.lists(st.floats(min_value=-0.01, max_value=0.2), min_size=3, max_size=3))
        o = draw(st.lists(st.floats(min_value=-0.05, max_value=0.05), min_size=3, max_size=3))
        return repr(m), tuple(repr(x) for x in [*d, *o])
    return draw(_NUMBER_TEXT), tuple(draw(_NUMBER_TEXT) for _ in range(6))


@FUZZ
@given(
    bodies=st.lists(st.tuples(st.integers(0, 8), _inertial()), min_size=1, max_size=3),
    seed=st.integers(0, 2**16),
)
def test_urdf_inertials_load_with_finite_rnea_or_raise_a_model_error(
    bodies: list[tuple[int, tuple[str, tuple[str, ...]]]], seed: int
) -> None:
    root = ET.fromstring(lwa4d_urdf_path().read_text())
    links = [x for x in root.findall("link") if x.find("inertial") is not None]
    for k, (mass, inertia) in bodies:
        inertial = links[k % len(links)].find("inertial")
        assert inertial is not None
        mass_el, inertia_el = inertial.find("mass"), inertial.find("inertia")
        assert mass_el is not None and inertia_el is not None
        mass_el.set("value", mass)
        for key, value in zip(("ixx", "iyy", "izz", "ixy", "ixz", "iyz"), inertia, strict=True):
            inertia_el.set(key, value)
    try:
        robot = load_robot(RobotSpec(urdf_text=ET.tostring(root, encoding="unicode")))
    except ModelError as err:
        event("ModelError")
        assert "\n" not in str(err)
        return
    event("a model")
    m = robot.pin_model
    rng = np.random.default_rng(seed)
    for _ in range(3):
        q, v, a = rng.uniform(-3, 3, (3, robot.dof))
        assert np.all(np.isfinite(pin.rnea(m, m.createData(), q, v, a)))
