"""The README's commands (its shell blocks, the examples of its command table) and the commands'
help examples name only files that exist in the repository or that an earlier command of the
same block makes; the fast ones (inspect, init, robots, simulate) are run as written."""

from __future__ import annotations

import re
import shlex
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import typer.main
from typer.testing import CliRunner

from ftaudit.cli import app

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
INPUTS = ("log", "logs", "paths", "config", "cell", "model_dir")  # parameters naming a file read
FAST = ("inspect", "init", "robots", "simulate")  # commands quick enough to run here


def shell_blocks() -> list[list[str]]:
    """The README's ```sh blocks, as lists of lines."""
    return [b.splitlines() for b in re.findall(r"```sh\n(.*?)```", README, flags=re.S)]


def table_examples() -> list[list[str]]:
    """The example column of the README's command table, each one a block of its own."""
    rows = [ln for ln in README.splitlines() if ln.startswith("| `ftaudit ")]
    return [[re.findall(r"`([^`]*)`", row.rsplit(" | ", 1)[1])[0]] for row in rows]


def help_examples() -> list[list[str]]:
    """Each command's 'Example:' lines from its --help, one block per command."""
    group: Any = typer.main.get_command(app)
    blocks = []
    for name in group.commands:
        text = CliRunner().invoke(app, [name, "--help"], terminal_width=400).stdout
        blocks.append(re.findall(r"Example: (ftaudit .*)", text))
    return blocks


def commands(lines: list[str]) -> Iterator[list[str]]:
    """The commands of a block's lines (comments dropped, ``&&`` chains split), as tokens."""
    for line in lines:
        tokens = shlex.split(line, comments=True)
        command: list[str] = []
        for t in [*tokens, "&&"]:
            if t == "&&":
                if command:
                    yield command
                command = []
            else:
                command.append(t)


def named(args: list[str]) -> tuple[list[Path], list[Path]]:
    """The files an ftaudit command line reads and the ones it writes (its -o or OUT)."""
    group: Any = typer.main.get_command(app)
    command = group.commands[args[0]]
    params = command.make_context(args[0], args[1:], resilient_parsing=True).params
    reads: list[Path] = []
    for key in INPUTS:
        value = params.get(key)
        reads += [Path(v) for v in value] if isinstance(value, list | tuple) else []
        reads += [value] if isinstance(value, Path) else []
    robot = params.get("robot")
    if isinstance(robot, str) and robot.endswith((".urdf", ".toml")):
        reads.append(Path(robot))
    out = params.get("out")
    writes = [out] if isinstance(out, Path) else []
    if args[0] == "simulate" and writes:
        writes += [
            out.with_name(out.name + s) for s in (".truth.npz", ".truth.json", ".truth.urdf")
        ]
    return reads, writes


def _missing(block: list[str]) -> list[str]:
    """What the block's commands name that neither is in the repository nor was made before."""
    made: list[Path] = []
    missing = []
    for tokens in commands(block):
        if Path(tokens[0]).name != "ftaudit":
            for t in tokens[1:]:  # e.g. pip's -c .ci/constraints.txt
                if "/" in t and not t.startswith(("-", ".venv")) and not (ROOT / t).exists():
                    missing.append(f"{t} in {' '.join(tokens)}")
            continue
        reads, writes = named(tokens[1:])
        for p in reads:
            there = (ROOT / p).exists() or any(p == m or m in p.parents for m in made)
            if not there:
                missing.append(f"{p} in {' '.join(tokens)}")
        made += writes
    return missing


def test_the_readme_has_the_commands_this_test_reads():
    assert len(shell_blocks()) >= 4 and len(table_examples()) == 8
    assert all(commands(b) for b in help_examples())


@pytest.mark.parametrize("source", ["shell blocks", "command table", "help examples"])
def test_every_file_a_command_names_exists_or_is_made_before(source):
    blocks = {"shell blocks": shell_blocks, "command table": table_examples,
              "help examples": help_examples}[source]()  # fmt: skip
    missing = [m for b in blocks for m in _missing(b)]
    assert not missing, missing


def test_the_fast_commands_run_as_written(tmp_path, monkeypatch):
    """inspect, init, robots and simulate lines of the README, run in a fresh folder that has the
    repository's datasets/ (lines naming a path outside it are left out)."""
    (tmp_path / "datasets").symlink_to(ROOT / "datasets", target_is_directory=True)
    monkeypatch.chdir(tmp_path)
    ran = 0
    for block in [*shell_blocks(), *table_examples()]:
        for tokens in commands(block):
            args = tokens[1:]
            if Path(tokens[0]).name != "ftaudit" or args[0] not in FAST:
                continue
            reads, writes = named(args)
            if any(p.is_absolute() for p in reads + writes):
                continue
            r = CliRunner().invoke(app, args)
            assert r.exit_code == 0, (tokens, r.output)
            ran += 1
    assert ran >= 5


@pytest.mark.parametrize("doc", ["README.md", "docs/reference.md"])
def test_the_cell_file_examples_load(doc, tmp_path):
    """Every ```toml block of the README and the reference is a cell file the loader takes."""
    from ftaudit.config import load_config

    blocks = re.findall(r"```toml\n(.*?)```", (ROOT / doc).read_text(encoding="utf-8"), re.S)
    assert blocks
    for i, text in enumerate(blocks):
        path = tmp_path / f"cell{i}.toml"
        path.write_text(text, encoding="utf-8")
        assert load_config(path).robot.name == "panda"
