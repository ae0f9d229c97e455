"""log.jsonl read by one reader (`genome/runlog.py`): a cut last line left out, damage named in one line by
report and plot, read up to by `deepga runs`, and dropped by `deepga resume`, which rewrites the log."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from deepga_cli.cli.main import cli
from deepga_cli.errors import RunFolderError
from deepga_cli.genome import runlog
from deepga_cli.reporting import listing
from helpers import assert_one_error_line

GOOD = [{"generation": g, "frames": 100 * g, "elite_score": float(g)} for g in (1, 2, 3)]
NOT_RECORDS = ['[1]', '"text"', '{"generation": "2", "frames": 200}', '{"generation": true, "frames": 1}',
               '{"frames": 5}', '{"generation": 2, "frames": 2.5}', '[' * 50_000]


def _log(tmp_path, extra_lines=(), at=None):
    lines = [json.dumps(r) for r in GOOD]
    lines[at if at is not None else len(lines):at if at is not None else len(lines)] = list(extra_lines)
    path = tmp_path / "log.jsonl"
    path.write_text("".join(line + "\n" for line in lines))
    return path


def test_records_blank_lines_and_a_cut_last_line():
    assert runlog.parse(json.dumps(GOOD[0])) == GOOD[0]
    assert all(runlog.parse(line) is None for line in NOT_RECORDS + ['{"generation": 1, "fr'])


def test_strict_and_tolerant_reads(tmp_path):
    assert [r for _, r in runlog.read(_log(tmp_path, ['{"generation": 4, "fr']))] == GOOD  # cut short by a kill
    assert [r for _, r in runlog.read(_log(tmp_path, ["", "  "], at=1))] == GOOD
    assert runlog.read(tmp_path / "none.jsonl") == []
    with pytest.raises(RunFolderError, match=r"log.jsonl line 2 is not JSON and complete records follow it"):
        runlog.read(_log(tmp_path, ['{"generation": 4, "fr'], at=1))
    for bad in NOT_RECORDS:
        path = _log(tmp_path, [bad], at=2)
        with pytest.raises(RunFolderError, match=r"line 3 is not (a generation record|JSON)"):
            runlog.read(path)
        assert [r for _, r in runlog.read(path, strict=False)] == GOOD[:2]  # what precedes the damage


def test_runs_and_report_on_damaged_logs(tmp_path):
    folder = tmp_path / "runs" / "a"
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps({"config": {"env": "Frostbite", "algo": "ga", "seed": 0,
                                                               "frames": 10**6}, "env": {"id": "ALE/Frostbite"}}))
    _log(folder, ['{"generation": "x", "frames": 1}'], at=2)  # a string where a whole number belongs
    status = listing.run_status(folder)
    assert status.generation == 2 and status.frames == 200
    shown = CliRunner().invoke(cli, ["runs", str(tmp_path / "runs")])
    assert shown.exit_code == 0 and "Traceback" not in shown.output, shown.output
    assert_one_error_line(CliRunner().invoke(cli, ["report", str(folder)]), "log.jsonl line 3",
                          "not a generation record", "deepga resume")


def test_resume_drops_a_line_that_is_not_a_record(tmp_path, noise_cache):
    run = tmp_path / "run"
    args = ["--env", "Frostbite", "--arch", "conv-tiny", "--population", "2", "--truncation", "1",
            "--elite-candidates", "1", "--elite-episodes", "1", "--max-episode-frames", "60",
            "--noise-length", str(1 << 22), "--workers", "1", "--slots", "2", "--test-episodes", "0", "--quiet"]
    first = CliRunner().invoke(cli, ["train", *args, "--generations", "1", "--cache-dir", str(noise_cache),
                                     "--out", str(run)])
    assert first.exit_code == 0, first.output
    with open(run / "log.jsonl", "a") as f:
        f.write("[1]\n")  # valid JSON, not a record: resume used to fail on it with a traceback
    more = CliRunner().invoke(cli, ["resume", str(run), "--generations", "2", "--cache-dir", str(noise_cache),
                                    "--quiet"])
    assert more.exit_code == 0, more.output
    records = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert [r["generation"] for r in records] == [1, 2]
