"""Which of a log's robot descriptions (URDFs on ``*robot_description`` topics) is the arm's.

A cell may record several: the arm's on ``/robot_description`` and a gripper's or a second
robot's on ``/gripper/robot_description``. The rule, in order:

1. ``[robot] description_topic`` in the cell file names it;
2. otherwise the candidates are the descriptions whose movable joints include every joint of the
   JointState stream (log names mapped by ``[robot] joint_map``); when none does, all of them
   (the model stage then says which names do not match);
3. of the candidates, the only one, else the one on ``/robot_description``; else the log is
   ambiguous and the user names one.

Whenever the log has more than one, a warning finding names the one used and the others.
"""

from __future__ import annotations

from collections.abc import Mapping

from ftaudit import urdf_check
from ftaudit.errors import ConfigError, ModelError
from ftaudit.records import DESCRIPTION_TOPIC, Finding, Severity


def movable_joints(urdf: str) -> frozenset[str] | None:
    """The names of a URDF's non-fixed joints (None when the text is not a URDF ftaudit reads:
    not XML, not a robot, too large, or with a DTD; the model stage says why if it is used)."""
    try:
        root = urdf_check.parse_urdf(urdf, "robot description")
    except ModelError:
        return None
    return frozenset(
        str(j.get("name"))
        for j in root.iter("joint")
        if j.get("name") and j.get("type") not in (None, "fixed")
    )


def choose(
    descriptions: Mapping[str, str],
    wanted: str | None,
    log_joints: tuple[str, ...],
    joint_map: Mapping[str, str],
) -> tuple[str | None, list[Finding]]:
    """The topic of the description to use (None when the log has none) and the findings."""
    topics = sorted(descriptions)
    if wanted is not None:
        if wanted not in descriptions:
            raise ConfigError(
                f"[robot] description_topic '{wanted}' is not in the log; robot descriptions "
                f"there: {topics}"
            )
        return wanted, _several(topics, wanted, "named by [robot] description_topic")
    if len(topics) <= 1:
        return (topics[0] if topics else None), []
    names = {joint_map.get(n, n) for n in log_joints}
    covering = [t for t in topics if names <= (movable_joints(descriptions[t]) or frozenset())]
    candidates = covering or topics
    if len(candidates) == 1:
        return candidates[0], _several(topics, candidates[0], "the only one with the log's joints")
    if DESCRIPTION_TOPIC in candidates:
        why = f"the default topic; {len(candidates)} have the log's joints" if covering else (
            "the default topic; none has all of the log's joints"
        )  # fmt: skip
        return DESCRIPTION_TOPIC, _several(topics, DESCRIPTION_TOPIC, why)
    raise ModelError(
        f"the log has {len(topics)} robot descriptions {topics} and no rule picks one "
        f"({len(covering)} have the log's joints); name the arm's with [robot] description_topic"
    )


def _several(topics: list[str], used: str, why: str) -> list[Finding]:
    if len(topics) < 2:
        return []
    others = [t for t in topics if t != used]
    return [
        Finding(
            "model.several_descriptions",
            Severity.WARNING,
            f"the log has {len(topics)} robot descriptions; the model is the one on {used} "
            f"({why}), not {others}; set [robot] description_topic to choose another",
        )
    ]
