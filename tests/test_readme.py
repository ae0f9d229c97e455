"""The README's commands, as written: the short ones run, every other `deepga` line parses against the CLI.

A ```bash block right after a ``<!-- readme-test: run -->`` line runs, line by
line and in README order, in one temporary folder (the tour on the sensor
Hard Maze trains in seconds). Every `deepga` command line of every other
block is parsed by click exactly as the shell would pass it (options,
choices, value types, required arguments), without running it; input files
it names need not exist. Scripts it names (`python examples/...`) must exist
and accept the options the line gives them, and the set-up commands must be
the ones `.ci/run` runs.
"""

from __future__ import annotations

import contextlib
import os
import re
import shlex
import warnings
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from deepga_cli.cli.main import cli

ROOT = Path(__file__).parents[1]
README = ROOT / "README.md"
RUN_MARK = "<!-- readme-test: run -->"
SHELL_STOPS = {">", ">>", "|", "2>", "&>"}  # what follows them is the shell's, not the command's


def bash_blocks(text: str) -> list[tuple[bool, list[str]]]:
    """Each ```bash block of `text` as (marked to run, its lines)."""
    blocks, lines = [], text.splitlines()
    for i, line in enumerate(lines):
        if line.strip() == "```bash":
            body = []
            for line2 in lines[i + 1:]:
                if line2.strip() == "```":
                    break
                body.append(line2)
            marked = i > 0 and lines[i - 1].strip() == RUN_MARK
            blocks.append((marked, [b for b in body if b.strip()]))
    return blocks


def commands(line: str) -> list[list[str]]:
    """The simple commands of a shell line: split on `&&`, comments and redirections dropped."""
    out, current = [], []
    for token in shlex.split(line, comments=True):
        if token == "&&":
            out.append(current)
            current = []
        else:
            current.append(token)
    out.append(current)
    cut = []
    for cmd in out:
        stop = next((i for i, t in enumerate(cmd) if t in SHELL_STOPS), len(cmd))
        if cmd[:stop]:
            cut.append(cmd[:stop])
    return cut


README_TEXT = README.read_text(encoding="utf-8")
BLOCKS = bash_blocks(README_TEXT)
# The results table's commands: inline code in a table row.
INLINE = [c for row in README_TEXT.splitlines() if row.startswith("|")
          for c in re.findall(r"`((?:deepga|python|bash) [^`]+)`", row)]
ALL_COMMANDS = [cmd for _, lines in BLOCKS for line in lines for cmd in commands(line)]
ALL_COMMANDS += [cmd for line in INLINE for cmd in commands(line)]
DEEPGA_LINES = [cmd[1:] for cmd in ALL_COMMANDS if cmd[0] == "deepga"]


@contextlib.contextmanager
def paths_need_not_exist(command: click.Command):
    """Let `command`'s click.Path parameters accept files that do not exist (restored on exit)."""
    relaxed = [p.type for p in command.params if isinstance(p.type, click.Path) and p.type.exists]
    for t in relaxed:
        t.exists = False
    try:
        yield
    finally:
        for t in relaxed:
            t.exists = True


def unparsed(ctx: click.Context) -> list[str]:
    """What a group left for its subcommand (click 8 splits it in two, click 9 keeps it in `args`)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return [*getattr(ctx, "protected_args", ()), *ctx.args]


def parse(args: list[str]) -> click.Context:
    """Parse `deepga ARGS` down to the leaf command's context, as click would before running it."""
    ctx = cli.make_context("deepga", list(args))
    group = cli
    while True:
        name, command, rest = group.resolve_command(ctx, unparsed(ctx))
        with paths_need_not_exist(command):
            ctx = command.make_context(name, rest, parent=ctx)
        if not isinstance(command, click.Group):
            return ctx
        group = command


def test_the_readme_has_blocks_to_run_and_lines_to_check():
    assert sum(marked for marked, _ in BLOCKS) >= 3
    assert len(DEEPGA_LINES) >= 20


@pytest.mark.parametrize("args", DEEPGA_LINES, ids=[" ".join(a)[:60] for a in DEEPGA_LINES])
def test_every_deepga_line_parses(args):
    ctx = parse(args)
    assert ctx.command.callback is not None


def test_parse_catches_what_it_should():
    """The check above can fail: a wrong option, a bad choice and a missing argument are refused."""
    for args in (["train", "--populaton", "5"], ["train", "--algo", "es"], ["eval"], ["nosuchcommand"]):
        with pytest.raises(click.UsageError):
            parse(args)


def test_scripts_exist_and_take_the_options_given():
    scripts = [cmd for cmd in ALL_COMMANDS if cmd[0] in ("python", "bash") and cmd[1] != "-m"]
    assert scripts
    for cmd in scripts:
        path = ROOT / cmd[1]
        assert path.is_file(), f"README runs {cmd[1]}, which is not in the repository"
        source = path.read_text(encoding="utf-8")
        for option in (t.split("=")[0] for t in cmd[2:] if t.startswith("--")):
            assert f'"{option}"' in source or f"'{option}'" in source, f"{cmd[1]} takes no {option}"


def test_set_up_is_two_commands_and_ci_runs_the_test_one():
    pip_lines = [line for _, lines in BLOCKS for line in lines if line.startswith("pip install")]
    assert len(pip_lines) == 2 and all("-c constraints.txt" in line for line in pip_lines)
    test_line = next(line for line in pip_lines if "pytest" in line)
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert test_line in ci.splitlines(), ".ci/run must run the README's test command exactly"
    pins = dict(re.findall(r"^([A-Za-z0-9_.-]+)==(\S+)", (ROOT / "constraints.txt").read_text(), re.M))
    assert pins["torch"] == "2.13.0"


def test_the_run_blocks_run_as_written(tmp_path, noise_cache, monkeypatch):
    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    ran = 0
    for marked, lines in BLOCKS:
        if not marked:
            continue
        for line in lines:
            for cmd in commands(line):
                assert cmd[0] == "deepga", f"a run block may hold only deepga commands: {line}"
                result = runner.invoke(cli, cmd[1:], env={"DEEPGA_CACHE_DIR": str(noise_cache)})
                assert result.exit_code == 0, f"{line}\n{result.output}\n{result.exception!r}"
                ran += 1
    assert ran >= 10
    assert (tmp_path / "runs" / "tour" / "best.dga").is_file() and (tmp_path / "tour-maze.png").is_file()


OUTSIDE = re.compile("|".join([r"/work/", r"\.\./shared/", r"shared/reference/", r"\bDESIGN" + r"\.md"]))
TEXT_SUFFIXES = {".py", ".md", ".sh", ".toml", ".txt", ".json", ".cfg", ".yml", ".yaml", ""}


def test_nothing_refers_to_a_file_outside_the_repository():
    """Comments, docs and tests cite docs/ and tests/data/, never a design note or reference kept elsewhere."""
    skip = {".git", "__pycache__", "runs", ".pytest_cache", ".hypothesis", "build", "dist"}  # tool caches hold absolute paths
    found = []
    for folder, dirs, files in os.walk(ROOT):
        dirs[:] = [d for d in dirs if d not in skip and not d.endswith(".egg-info")]  # build output
        for name in files:
            path = Path(folder) / name
            if name in skip or path == Path(__file__) or path.suffix not in TEXT_SUFFIXES or path.stat().st_size > 1_000_000:
                continue  # this file's own patterns; binaries and large data
            try:
                text = path.read_text(encoding="utf-8")
            except UnicodeDecodeError:
                continue
            found += [f"{path.relative_to(ROOT)}:{n}: {line.strip()}"
                      for n, line in enumerate(text.splitlines(), 1) if OUTSIDE.search(line)]
    assert not found, "\n".join(found)
