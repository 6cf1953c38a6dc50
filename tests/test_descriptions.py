"""The choice among a log's robot descriptions (ftaudit.descriptions)."""

from __future__ import annotations

import pytest

from ftaudit import descriptions
from ftaudit.errors import ConfigError, ModelError


def _urdf(name: str, joints: list[str]) -> str:
    links = "".join(f'<link name="l{i}"/>' for i in range(len(joints) + 1))
    body = "".join(
        f'<joint name="{j}" type="revolute"><parent link="l{i}"/><child link="l{i + 1}"/></joint>'
        for i, j in enumerate(joints)
    )
    return f'<robot name="{name}">{links}{body}<joint name="weld" type="fixed"/></robot>'


ARM = _urdf("arm", ["j1", "j2", "j3"])
GRIPPER = _urdf("gripper", ["finger"])
LOG = ("j1", "j2", "j3")


def test_movable_joints() -> None:
    assert descriptions.movable_joints(ARM) == {"j1", "j2", "j3"}
    assert descriptions.movable_joints("not xml <") is None
    assert descriptions.movable_joints("<sdf/>") is None


def test_one_or_none() -> None:
    assert descriptions.choose({}, None, LOG, {}) == (None, [])
    assert descriptions.choose({"/arm/robot_description": ARM}, None, LOG, {}) == (
        "/arm/robot_description",
        [],
    )


def test_the_arm_by_its_joints() -> None:
    """Neither on the default topic: the one whose joints cover the log's, with a warning."""
    d = {"/arm/robot_description": ARM, "/gripper/robot_description": GRIPPER}
    topic, found = descriptions.choose(d, None, LOG, {})
    assert topic == "/arm/robot_description"
    assert [f.id for f in found] == ["model.several_descriptions"]
    assert "/gripper/robot_description" in found[0].message


def test_joint_map_applies() -> None:
    d = {"/a/robot_description": ARM, "/b/robot_description": GRIPPER}
    topic, _ = descriptions.choose(d, None, ("arm/1", "arm/2", "arm/3"), {
        "arm/1": "j1", "arm/2": "j2", "arm/3": "j3"
    })  # fmt: skip
    assert topic == "/a/robot_description"


def test_default_topic_breaks_ties() -> None:
    d = {"/robot_description": ARM, "/twin/robot_description": ARM}
    topic, found = descriptions.choose(d, None, LOG, {})
    assert topic == "/robot_description" and len(found) == 1


def test_ambiguous_is_an_error() -> None:
    d = {"/a/robot_description": ARM, "/b/robot_description": ARM}
    with pytest.raises(ModelError, match="description_topic"):
        descriptions.choose(d, None, LOG, {})


def test_cell_file_names_it() -> None:
    d = {"/robot_description": ARM, "/gripper/robot_description": GRIPPER}
    topic, found = descriptions.choose(d, "/gripper/robot_description", LOG, {})
    assert topic == "/gripper/robot_description" and len(found) == 1
    with pytest.raises(ConfigError, match="not in the log"):
        descriptions.choose(d, "/nope", LOG, {})
