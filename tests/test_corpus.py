"""Every case of the bad-input corpus (``tests/corpus.py``) through ``ftaudit analyze``, and the
truncation sweep through the readers: a cut log yields every message before the damage."""

from __future__ import annotations

import json
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ftaudit.cli import app
from ftaudit.errors import InputError
from ftaudit.ingest import load_log

from . import corpus

CASE_SECONDS = 600.0  # against a hang, not a speed target (a loaded machine is slow)
_OUTCOMES: Counter[str] = Counter()


@pytest.fixture(scope="module", autouse=True)
def _print_counts(request: pytest.FixtureRequest):
    yield
    capman = request.config.pluginmanager.getplugin("capturemanager")
    cases = {k: v for k, v in _OUTCOMES.items() if k in ("analysis", "skipped") or k[:5] == "error"}
    lines = [f"corpus: {sum(cases.values())} cases by outcome"]
    lines += [f"  {k}: {v}" for k, v in sorted(cases.items())]
    lines += [f"  ({k}: {v})" for k, v in sorted(_OUTCOMES.items()) if k not in cases]
    with capman.global_and_fixture_disabled():
        print("\n" + "\n".join(lines))


@pytest.mark.parametrize("case", corpus.cases(), ids=lambda c: c.name)
def test_case(case: corpus.Case, tmp_path: Path) -> None:
    if case.skip:
        _OUTCOMES["skipped"] += 1
        pytest.skip(case.skip)
    path, args = corpus.make_case(case, tmp_path)
    out = tmp_path / "out"
    t = time.perf_counter()
    result = CliRunner().invoke(
        app, ["analyze", str(path), "-o", str(out), "-q", "--no-report", *args]
    )
    assert time.perf_counter() - t < CASE_SECONDS
    assert result.exception is None or isinstance(result.exception, SystemExit), result.output
    assert "Traceback" not in result.output
    if isinstance(case.outcome, corpus.Error):
        assert result.exit_code == case.outcome.code, result.output
        lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("ftaudit: error: "), result.stderr
        assert case.outcome.match in lines[0]
        assert not out.exists() or not any(out.iterdir())
        _OUTCOMES[f"error {case.outcome.code}"] += 1
        return
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "summary.json").read_text())
    ids = [f["id"] for f in summary["findings"]]
    for want in case.outcome.findings:
        assert want in ids, ids
    assert len(ids) == len(set((f["id"], f["message"]) for f in summary["findings"]))
    _OUTCOMES["analysis"] += 1
    if "ingest.truncated" in case.outcome.findings or "ingest.damaged_chunk" in ids:
        _OUTCOMES["of the analyses, with a damaged part skipped"] += 1


def _topic_times(path: Path) -> dict[str, np.ndarray]:
    log = load_log(path)
    out = {t: s.log_ns for t, s in log.joints.items()}
    out |= {t: s.log_ns for t, s in log.wrenches.items()}
    return out


@pytest.fixture(scope="module")
def sources(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    return corpus.truncation_sources(tmp_path_factory.mktemp("sources"))


def test_truncation_sweep(sources: list[Path], tmp_path: Path) -> None:
    """Each container cut at many offsets: the reader returns a prefix of the intact log's
    messages (per topic, in order), at least every message of the chunks that end before the
    cut, and a finding that says the file is cut short; never an exception."""
    cuts = 0
    for src in sources:
        full = _topic_times(src)
        ends = corpus.chunk_ends(src)
        all_times = np.sort(np.concatenate(list(full.values())))
        for at in corpus.offsets(src):
            cut = corpus.cut(src, at)
            log = load_log(cut)
            ref = load_log(cut, fast=False)
            assert log.findings == ref.findings and log.index == ref.index
            ids = {f.id for f in log.index.findings}
            assert ids & {"ingest.truncated", "ingest.no_summary"}, (cut.name, ids)
            got = {t: s.log_ns for t, s in (log.joints | log.wrenches).items()}
            n_read = sum(v.size for v in got.values())
            for topic, times in got.items():
                np.testing.assert_array_equal(times, full[topic][: times.size])
            done = [t for end, t in ends if end <= at]
            if done:  # every message of the chunks that end before the cut
                assert n_read >= np.count_nonzero(all_times <= max(done)), (cut.name, n_read)
            if at >= ends[-1][0]:
                assert n_read == all_times.size
            cut.unlink()
            cuts += 1
    assert cuts >= 7 * 10
    _OUTCOMES[f"truncation sweep (readers): {cuts} cuts"] += 1


def test_truncated_error_names_mcap(tmp_path: Path) -> None:
    """A bare .mcap cut inside its first record is an MCAP error (not a 'rosbag2 bag' one)."""
    src = corpus.mcap_log(tmp_path)
    cut = corpus.cut(src, 8)  # the magic and nothing else
    try:
        log = load_log(cut)
    except InputError as err:
        assert "rosbag2" not in str(err)
    else:
        assert log.index.message_count == 0
