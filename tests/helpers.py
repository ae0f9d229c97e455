"""Helpers several test modules share: comparing two run folders, and checking a one-line CLI error."""

from __future__ import annotations

import json
from pathlib import Path

from deepga_cli.engine import run as run_mod
from deepga_cli.genome import dga


def timing_free(folder: Path) -> list[dict]:
    """The run's log records without the fields that measure wall-clock time."""
    recs = [json.loads(line) for line in (Path(folder) / "log.jsonl").read_text().splitlines()]
    return [{k: v for k, v in r.items() if k not in run_mod.TIMING_KEYS} for r in recs]


def files(folder: Path) -> dict:
    """The elites' exact bytes, and the checkpoint's genomes and state less its wall-clock fields."""
    folder = Path(folder)
    out = {f: (folder / f).read_bytes() for f in ("elite.dga", "best.dga")}
    pop = dga.read(folder / "checkpoint.dga")
    state = dict(pop.state, wall_s=None)
    state["last_record"] = {k: v for k, v in state["last_record"].items() if k not in run_mod.TIMING_KEYS}
    out["checkpoint"] = (pop.genomes, state)
    return out


def assert_one_error_line(result, *fragments):
    """A click result that failed with exactly one `deepga: error:` line naming `fragments`, and no traceback."""
    assert result.exit_code != 0, result.output
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("deepga: error: "), lines[0]
    assert "Traceback" not in result.output and "Traceback" not in result.stderr
    assert isinstance(result.exception, SystemExit)
    for f in fragments:
        assert f in lines[0], (f, lines[0])
