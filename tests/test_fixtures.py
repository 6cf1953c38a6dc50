"""ftaudit.ingest against logs written by other projects (../shared/fixtures).

Expected message counts come from sources independent of the code under test: the MCAP
conformance suite's .json record listings, ``SELECT COUNT(*)`` on rosbag2 sqlite3 storages, the
``message_count`` in rosbag2 metadata.yaml, and rosbags' raw readers for ROS 1 bags and bare MCAP
storage files (ingest reads those from the bag index and with the mcap library).
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest

from ftaudit.errors import InputError
from ftaudit.ingest import inspect_log, load_log

FIXTURES = Path(__file__).parents[1].parent / "shared" / "fixtures"
if not FIXTURES.is_dir():
    pytest.skip(f"fixtures not found at {FIXTURES}", allow_module_level=True)

pytestmark = pytest.mark.fixtures


def _rel(path: Path) -> str:
    return str(path.relative_to(FIXTURES))


def _conformance() -> list[Path]:
    return sorted(FIXTURES.glob("mcap_conformance/*/*.mcap"))


def _bags() -> list[Path]:
    rb = FIXTURES / "rosbags_fixtures"
    items = sorted(rb.glob("ros1/*.bag"))
    items += sorted(rb.glob("ros2_sqlite3/*"))
    items += sorted(rb.glob("ros2_mcap/*"))
    items += sorted(p.parent for p in FIXTURES.glob("rosbag2_resources/**/metadata.yaml"))
    items += sorted(FIXTURES.glob("rosbag2_resources/**/bags/*.mcap"))
    return items


def _sqlite_count(path: Path) -> int:
    with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as db:
        return int(db.execute("SELECT COUNT(*) FROM messages").fetchone()[0])


def _metadata_count(folder: Path) -> int:
    from ruamel.yaml import YAML

    info = YAML(typ="safe").load((folder / "metadata.yaml").read_text())
    return int(info["rosbag2_bagfile_information"]["message_count"])


def _raw_count(path: Path) -> int:
    """Messages counted by iterating rosbags' raw reader (no decoding)."""
    if path.suffix == ".bag":
        from rosbags.rosbag1 import Reader
    else:
        from rosbags.rosbag2 import Reader
    with Reader(path) as reader:
        return sum(1 for _ in reader.messages())


def expected_count(path: Path) -> int:
    """Message count from a source independent of ftaudit.ingest."""
    if path.suffix == ".db3":
        return _sqlite_count(path)
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            count = _metadata_count(path)
            db3 = sorted(path.glob("*.db3"))
            if db3:
                assert sum(_sqlite_count(p) for p in db3) == count
            return count
        return sum(_raw_count(p) for p in sorted(path.glob("*.mcap")))
    return _raw_count(path)


def _conformance_messages(path: Path) -> list[dict]:
    """The Message records of a conformance file, from its upstream .json listing."""
    records = json.loads(path.with_suffix(".json").read_text())["records"]
    return [r for r in records if r["type"] == "Message"]


@pytest.mark.parametrize("path", _conformance(), ids=_rel)
def test_mcap_conformance(path: Path) -> None:
    """Every conformance file is read and every Message record of its .json is counted."""
    messages = _conformance_messages(path)
    index = inspect_log(path)
    assert index.message_count == len(messages)
    if messages:
        times = [int(dict(r["fields"])["log_time"]) for r in messages]
        assert (index.t0_ns, index.t1_ns) == (min(times), max(times))
    for info in index.topics.values():
        # The conformance schemas are not ROS ones: counted, flagged, and load skips them.
        assert not info.decodable and info.reason
    log = load_log(path)
    assert (log.joints, log.wrenches) == ({}, {})


@pytest.mark.parametrize("path", _bags(), ids=_rel)
def test_bag_fixture(path: Path) -> None:
    """inspect and load succeed; counts match; types without a definition say why."""
    index = inspect_log(path)
    assert index.message_count == expected_count(path)
    for info in index.topics.values():
        assert info.decodable or info.reason, info
        assert info.rate_hz is None or (info.count >= 2 and info.rate_hz > 0)
    load_log(path)


def test_undecodable_types_are_flagged() -> None:
    """test_msgs types are neither in the bag nor in rosbags' typestores."""
    folder = FIXTURES / "rosbag2_resources/rosbag2_py/test/resources/sqlite3/convert_a"
    if not folder.is_dir():
        pytest.skip("convert_a fixture absent")
    topics = inspect_log(folder).topics
    info = topics["b_basictypes"]
    assert (info.type, info.decodable) == ("test_msgs/msg/BasicTypes", False)
    assert "no definition of 'test_msgs/msg/BasicTypes'" in info.reason


def test_file_compressed_zstd() -> None:
    """rosbags 0.11 reads file-level zstd compression; if it ever cannot, InputError says so."""
    folder = FIXTURES / "rosbags_fixtures/ros2_sqlite3/roundtrip_file_zstd"
    if not folder.is_dir():
        pytest.skip("roundtrip_file_zstd fixture absent")
    try:
        index = inspect_log(folder)
    except InputError as err:
        assert "zstd" in str(err) or "compress" in str(err)
    else:
        assert index.message_count == _metadata_count(folder)
        assert index.message_count > 0


@pytest.mark.parametrize("path", [*_conformance(), *_bags()], ids=_rel)
def test_inspect_command_on_fixture(path: Path) -> None:
    """`ftaudit inspect --json` lists every fixture with the right total, never a traceback."""
    from typer.testing import CliRunner

    from ftaudit.cli import app

    result = CliRunner().invoke(app, ["inspect", str(path), "--json"])
    assert result.exception is None or isinstance(result.exception, SystemExit), result.output
    assert result.exit_code == 0, result.stderr
    info = json.loads(result.stdout)
    if path.is_relative_to(FIXTURES / "mcap_conformance"):
        expected = len(_conformance_messages(path))
    else:
        expected = expected_count(path)
    assert sum(t["count"] for t in info["topics"].values()) == expected
    for topic, reason in info["undecodable"].items():
        assert topic in info["topics"] and reason
