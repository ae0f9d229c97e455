"""`deepga train --log csv|tensorboard|wandb`: the per-generation metrics of log.jsonl, step = game frames."""

from __future__ import annotations

import csv
import json
import time

import pytest
from click.testing import CliRunner

from deepga_cli.cli.main import cli
from deepga_cli.engine import provenance
from deepga_cli.genome import cpus
from deepga_cli.engine.loggers import scalars
from helpers import assert_one_error_line

TINY = ["--preset", "hard-maze", "--population", "8", "--truncation", "3", "--noise-length", str(1 << 22),
        "--workers", "1", "--test-episodes", "0"]


def _train(tmp_path, cache, *extra, generations=2, out="run"):
    r = CliRunner().invoke(cli, ["train", *TINY, "--generations", str(generations), "-o", str(tmp_path / out),
                                 "--cache-dir", str(cache), *extra])
    assert r.exit_code == 0, r.output
    return tmp_path / out


def _log(folder):
    return [json.loads(line) for line in (folder / "log.jsonl").read_text().splitlines()]


def test_csv_holds_the_log_and_survives_a_resume(tmp_path, noise_cache):
    folder = _train(tmp_path, noise_cache, "--log", "csv")
    r = CliRunner().invoke(cli, ["resume", str(folder), "--generations", "3", "--workers", "1", "--log", "csv",
                                 "--cache-dir", str(noise_cache)])
    assert r.exit_code == 0, r.output
    rows = list(csv.DictReader((folder / "log.csv").open()))
    log = _log(folder)
    assert [int(r["generation"]) for r in rows] == [1, 2, 3]
    for row, rec in zip(rows, log):
        for k, v in rec.items():
            if not isinstance(v, (list, dict)):
                assert row[k] == str(v), k


def test_tensorboard_scalars_are_the_log_fields_at_game_frames(tmp_path, noise_cache):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    folder = _train(tmp_path, noise_cache, "--log", "tensorboard", "--log", "csv")
    acc = EventAccumulator(str(folder / "tensorboard"))
    acc.Reload()
    log = _log(folder)
    assert set(acc.Tags()["scalars"]) == set(scalars(log[0])) - {"frames"}
    events = acc.Scalars("elite_score")
    assert [e.step for e in events] == [r["frames"] for r in log]
    assert [e.value for e in events] == pytest.approx([r["elite_score"] for r in log])


def _wandb_records(path) -> tuple[list[dict], dict, bool]:
    """The history rows and the run's config of an offline W&B run file (a LevelDB-style log of protobuf
    Records in 32 KiB blocks; wandb >= 0.20 ships no Python reader)."""
    import struct

    from wandb.proto import wandb_internal_pb2 as pb

    data, pos, part, rows, config, ended = path.read_bytes(), 7, b"", [], {}, False  # 7: magic and version
    while pos + 7 <= len(data):
        left = 32768 - pos % 32768
        if left < 7:  # a block's tail too short for a record header is padding
            pos += left
            continue
        _, n, kind = struct.unpack("<IHB", data[pos:pos + 7])
        part, pos = part + data[pos + 7:pos + 7 + n], pos + 7 + n
        if kind in (1, 4):  # a whole record, or the last piece of one
            rec = pb.Record()
            rec.ParseFromString(part)
            part = b""
            kind = rec.WhichOneof("record_type")
            if kind == "history":
                row = {(i.key or "/".join(i.nested_key)): json.loads(i.value_json) for i in rec.history.item}
                rows.append(dict(row, _step=rec.history.step.num))
            elif kind == "run":
                config = {u.key: json.loads(u.value_json) for u in rec.run.config.update}
            ended = ended or kind == "exit"
    return rows, config, ended


def test_wandb_offline_run_gets_the_metrics_at_game_frames(tmp_path, noise_cache, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    folder = _train(tmp_path, noise_cache, "--log", "wandb")
    (run_file,) = (folder / "wandb").glob("offline-run-*/*.wandb")
    for _ in range(100):  # wandb's service process may still be writing the file when finish() returns
        rows, config, ended = _wandb_records(run_file)
        if ended:
            break
        time.sleep(0.1)
    log = _log(folder)
    assert "config" in config, (run_file, sorted(config))
    assert config["config"] == json.loads((folder / "config.json").read_text())["config"]
    assert [r["_step"] for r in rows] == [r["frames"] for r in log]
    for row, rec in zip(rows, log):
        assert {k: row[k] for k in scalars(rec)} == pytest.approx(scalars(rec))


def test_an_unknown_logger_is_a_usage_error(tmp_path, noise_cache):
    r = CliRunner().invoke(cli, ["train", *TINY, "--log", "mlflow", "-o", str(tmp_path / "x")])
    assert_one_error_line(r, "--log", "csv", "tensorboard", "wandb")


def test_config_json_records_command_versions_and_platform(tmp_path, noise_cache):
    folder = _train(tmp_path, noise_cache, generations=1)
    p = json.loads((folder / "config.json").read_text())["provenance"]
    assert set(p["versions"]) == set(provenance.LIBRARIES) and p["versions"]["torch"] and p["versions"]["numpy"]
    assert p["deepga"] and p["platform"] and p["python"]
    assert p["cpu"] == cpus.cpu_model() and p["cpu"]  # a CPU forward's last bits are its kind's
    assert "command" in p


def test_a_wandb_that_cannot_start_is_one_line_and_leaves_no_folder(tmp_path, noise_cache, monkeypatch):
    wandb = pytest.importorskip("wandb")

    def refuse(**kw):
        raise wandb.errors.UsageError("api_key not configured (no-tty)")

    monkeypatch.setattr(wandb, "init", refuse)
    r = CliRunner().invoke(cli, ["train", *TINY, "--generations", "1", "-o", str(tmp_path / "r"),
                                 "--cache-dir", str(noise_cache), "--log", "wandb"])
    assert_one_error_line(r, "wandb login", "WANDB_MODE=offline")
    assert not (tmp_path / "r").exists()
