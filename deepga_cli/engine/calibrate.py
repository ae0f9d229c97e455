"""How many individuals a CPU worker keeps in play: measured once per machine, net and env, cached beside the noise table.

A CPU worker plays its episode slots in lockstep: one batched forward of the
individuals in play, then one env step of their slots
(`deepga_cli.engine.worker.play_rows`). For a big net the dense layer's
weight stream is the wall (16 MB a step for `atari-large`), and how many
individuals' weights are best streamed at once depends on the machine: on
the 2-core Xeon of development 2 individuals of `atari-large` per worker beat
16, on a 2-core AMD EPYC 16 beat 2 (issue 25). It also depends on what runs
between two forwards: the emulator's step evicts the caches the forward
warmed, and the forward evicts the emulator's, so a forward timed in a tight
loop ranks the candidates differently from the loop a worker runs (on the
development Xeon, 2 beat 1 by 12% alone and lost by 10% between emulator
steps, every core busy: docs/experiments/throughput.md). So the answer is
measured in that loop: `measure` starts one process per core
(``python -m deepga_cli.engine.calibrate``, so no caller's ``__main__`` is
imported), all at once, each playing random weights of K = 1, 2, 4, 8, 16
individuals in the env's own slots (the forward a genome's only episode
takes, then the env step of the K slots, ended episodes refilled), the
candidates in turns; the K with the least CPU time per individual step wins
(within `TIE` of the best, the larger K: fuller slots step more episodes per
call).

Results never depend on the answer: an observation's outputs are the same
bits whatever else is in the forward (`BatchedPolicy.forward`: one
individual alone is checked against a batch), so this changes only the
speed (tests/test_worker.py plays the same episodes with K = 1, 2 and 8 and
compares every score and frame count).

The measurements live in ``<cache folder>/calibration.json``, keyed by the
machine (CPU model, usable cores, torch version and its CPU kernels' ISA),
the net and the env (id and profile); `forget` (``deepga train
--recalibrate``) drops this machine's entries so the next run measures
again. Nets below `BIG_NET_BYTES` are not measured: their forward costs
little next to the per-call work, and every slot is in play.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import threading
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from deepga_cli.engine.lifetime import watch_parent
from deepga_cli.envs import EnvSpec, make_slots
from deepga_cli.errors import DeepgaError
from deepga_cli.genome.arch import Architecture
from deepga_cli.genome.atomic import write_atomic
from deepga_cli.genome.cpus import available_cpus, cpu_model
from deepga_cli.genome.noise import default_cache_dir
from deepga_cli.policies import hugepages
from deepga_cli.policies.torch_net import BatchedPolicy, obs_to_input

VERSION = 4  # of calibration.json's layout; 3: timed in a worker's loop (forward, then the env step), keyed by env too;
# 4: timed with the vector kernel's nonzero sums (torch_net.nonzero_sums), which changed the ranking
FILENAME = "calibration.json"
BIG_NET_BYTES = 1 << 20  # nets with at least this many bytes of weights are measured (nature-dqn 6.8 MB, mlp 0.7 MB)
CANDIDATES = (1, 2, 4, 8, 16)  # individuals in play per worker that are timed
SECONDS = 0.3  # timing per candidate per round (K = 16 steps ~10 times on the development Xeon)
ROUNDS = 3  # rounds taken in turns, each candidate's best round kept (a shared machine's noise)
MIN_STEPS = 3  # steps per candidate per round, however slow
TIE = 0.03  # within 3% of the least time per individual, the larger K wins
MAX_BYTES = 2 << 30  # weights allocated at once while measuring, over all processes
MAX_WORKERS = 8  # timing processes (one per core, up to this many)
TIMEOUT_S = 600.0  # a timing process still running after this is killed (~12 s on the development VM)

_MEMO: dict[str, dict] = {}  # key -> entry, for this process


class CalibrationError(DeepgaError):
    """A timing process failed; the message carries its last line of error output."""


def machine() -> dict:
    """What the answer depends on besides the net: the CPU, its usable cores, torch and its kernels' ISA."""
    env = {k: os.environ[k] for k in ("MKL_ENABLE_INSTRUCTIONS", "ONEDNN_MAX_CPU_ISA", "MKL_CBWR") if k in os.environ}
    return {"cpu": cpu_model(), "cores": available_cpus(), "torch": torch.__version__,
            "isa": torch.backends.cpu.get_cpu_capability(), "env": env}


def _key(arch: Architecture, spec: EnvSpec) -> str:
    net = {"input_shape": list(arch.input_shape), "layers": arch.to_json()["layers"], "n_params": arch.n_params}
    blob = json.dumps({"machine": machine(), "net": net, "env": [spec.id, spec.profile]}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def path(cache_dir=None) -> Path:
    """The calibration file: ``calibration.json`` in the cache folder (``$DEEPGA_CACHE_DIR``, ...)."""
    return Path(cache_dir or default_cache_dir()) / FILENAME


def cache_dir_of(noise_path) -> Path | None:
    """The cache folder a noise table lies in (``<folder>/noise/<table>``: `<folder>`), so the calibration is kept
    beside the table a run plays with (``--cache-dir``); None (the default cache folder) for a table elsewhere
    (``--noise-file``) or none."""
    if noise_path is None:
        return None
    parent = Path(noise_path).parent
    return parent.parent if parent.name == "noise" else None


def _read(cache_dir=None) -> dict:
    try:
        doc = json.loads(path(cache_dir).read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(doc, dict) or doc.get("version") != VERSION or not isinstance(doc.get("entries"), dict):
        return {}
    return doc["entries"]


def _save(entries: dict, cache_dir=None) -> None:
    """Replace the file's entries, atomically; best effort (a read-only cache: measured again by the next
    process, never wrong)."""
    try:
        path(cache_dir).parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path(cache_dir), json.dumps({"version": VERSION, "entries": entries}, indent=1).encode())
    except OSError:
        pass


def _write(key: str, entry: dict, cache_dir=None) -> None:
    """Add one entry (re-reading the file first: another process may have added its own)."""
    _save({**_read(cache_dir), key: entry}, cache_dir)


def forget(cache_dir=None) -> int:
    """Drop this machine's entries (every net) so the next run measures again; returns how many were dropped."""
    here = machine()
    entries = _read(cache_dir)
    kept = {k: e for k, e in entries.items() if e.get("machine") != here}
    _MEMO.clear()
    if len(kept) != len(entries):
        _save(kept, cache_dir)
    return len(entries) - len(kept)


def entry(arch: Architecture, spec: EnvSpec, cache_dir=None) -> dict | None:
    """This machine's measurement for `arch` playing `spec` (measured now if there is none), or None for a small net.

    The entry holds ``seconds`` (CPU seconds per individual step, forward and
    env step, by K, as strings), ``rows`` (the chosen K when every candidate
    fits) and how it was measured (``machine``, ``env``, ``workers``,
    ``measured`` UTC time)."""
    if arch.n_params * 4 < BIG_NET_BYTES:
        return None
    key = _key(arch, spec)
    found = _known(key, cache_dir)
    if found is None:
        found = measure(arch, spec)
        _write(key, found, cache_dir)
    _MEMO[key] = found
    return found


def _known(key: str, cache_dir=None) -> dict | None:
    """The entry under `key` this process or the file already has, or None."""
    return _MEMO.get(key) or _read(cache_dir).get(key)


def needed(arch: Architecture, spec: EnvSpec, cache_dir=None) -> bool:
    """Whether `entry` would measure now: a big net with no measurement for this machine and `spec` yet."""
    return arch.n_params * 4 >= BIG_NET_BYTES and _known(_key(arch, spec), cache_dir) is None


def individuals_in_play(arch: Architecture, spec: EnvSpec, n_slots: int, cache_dir=None) -> int:
    """How many individuals a CPU worker with `n_slots` slots keeps in play: the fastest measured K <= n_slots."""
    found = entry(arch, spec, cache_dir)
    if found is None:
        return n_slots
    return best_rows({int(k): v for k, v in found["seconds"].items()}, n_slots)


def best_rows(seconds: dict[int, float], n_slots: int) -> int:
    """The K with the least time per individual among those <= n_slots; within TIE of it, the largest."""
    fits = {k: s for k, s in seconds.items() if k <= n_slots}
    if not fits:
        return max(1, min(n_slots, min(seconds, default=1)))
    least = min(fits.values())
    return max(k for k, s in fits.items() if s <= least * (1 + TIE))


def measure(arch: Architecture, spec: EnvSpec, candidates=CANDIDATES, workers: int | None = None,
            seconds: float = SECONDS, rounds: int = ROUNDS) -> dict:
    """Time a worker's loop with K individuals in play, K in `candidates`, in `workers` processes at once.

    Each process (``python -m deepga_cli.engine.calibrate``) builds the env's
    slots and distinct random weights, waits until every process is ready,
    then times each K in turns for `rounds` rounds (`play_loop`). Per K: the
    best round of each process (a shared machine's busy moment costs one
    round), the median over processes."""
    workers = workers or min(available_cpus(), MAX_WORKERS)
    nbytes = 4 * arch.n_params
    candidates = [int(k) for k in candidates if k * nbytes * workers <= MAX_BYTES] or [1]
    job = {"arch": arch.to_json(), "env": asdict(spec), "candidates": candidates, "seconds": seconds, "rounds": rounds}
    procs = [subprocess.Popen([sys.executable, "-m", "deepga_cli.engine.calibrate"], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(workers)]
    watchdog = threading.Timer(TIMEOUT_S, lambda: [p.kill() for p in procs])  # a hung process fails, never hangs us
    watchdog.daemon = True
    watchdog.start()
    try:
        for i, proc in enumerate(procs):
            proc.stdin.write(json.dumps(dict(job, seed=i)) + "\n")
            proc.stdin.flush()
        for proc in procs:  # all built: start timing together, as the workers of a run play together
            if not any(line.strip() == "ready" for line in iter(proc.stdout.readline, "")):  # a library may print too
                _fail(proc, proc.communicate()[1])
        for proc in procs:
            proc.stdin.write("go\n")
            proc.stdin.flush()
        found = []
        for proc in procs:
            out, err = proc.communicate()
            if proc.returncode != 0:
                _fail(proc, err)
            found.append(json.loads(out.strip().splitlines()[-1]))
    finally:
        watchdog.cancel()
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    best = {k: sorted(f[str(k)] for f in found)[len(found) // 2] for k in candidates}
    return {"machine": machine(), "env": [spec.id, spec.profile], "workers": workers,
            "seconds": {str(k): s for k, s in best.items()}, "rows": best_rows(best, max(candidates)),
            "measured": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def _fail(proc: subprocess.Popen, err: str):
    proc.wait()
    err = (err or "").strip().splitlines()
    raise CalibrationError(f"the calibration of individuals in play failed (exit code {proc.returncode}):"
                           f" {err[-1] if err else 'no output'}; `deepga train --recalibrate` measures again")


def play_loop(policy: BatchedPolicy, slots, weights: torch.Tensor, k: int, seconds: float, seeds) -> tuple[int, int, float, float]:
    """The bare loop of a worker with K individuals in play: their forward, then their slots' env step, ended
    episodes refilled from `seeds`, for at least `seconds` (and `MIN_STEPS` steps); (steps, game frames, CPU s, wall s).

    Slots ``[0, k)`` play; `slots` must have no other episode in progress (a step emulates every active slot).

    Nothing else runs (no decode, queues or bookkeeping): the calibration's measure of K, and
    benchmarks/throughput.py's interleaved limit (e)."""
    live = np.arange(k)
    obs = slots.reset_slots(live, np.array([next(seeds) for _ in live], dtype=np.int64))
    if policy.arch.output == "argmax":
        actions = np.zeros(slots.n_slots, dtype=np.int64)
    else:
        actions = np.zeros((slots.n_slots, policy.n_outputs), dtype=np.float32)
    images = policy.takes_images and obs.dtype == np.uint8  # uint8 frames go in as a worker passes them
    steps, frames, cpu0, wall0 = 0, 0, time.process_time(), time.perf_counter()
    with torch.inference_mode():
        while steps < MIN_STEPS or time.perf_counter() - wall0 < seconds:
            x = torch.from_numpy(np.ascontiguousarray(obs[live])) if images else obs_to_input(obs[live])
            actions[live] = policy.act(weights[:k], x[:, None], vector=True)[:, 0].numpy()
            obs, _, done, used = slots.step(actions)
            frames += int(used.sum())
            ended = np.flatnonzero(done)
            if len(ended):
                obs[ended] = slots.reset_slots(ended, np.array([next(seeds) for _ in ended], dtype=np.int64))
            steps += 1
    return steps, frames, time.process_time() - cpu0, time.perf_counter() - wall0


def _per_step(policy: BatchedPolicy, slots, weights: torch.Tensor, k: int, seconds: float, seeds) -> float:
    """CPU seconds per individual step of `play_loop` with K in play."""
    steps, _, cpu, _ = play_loop(policy, slots, weights, k, seconds, seeds)
    return cpu / (steps * k)


def _child() -> None:
    """One timing process: a job (JSON line) in, "ready", wait for "go", the seconds per K (JSON) out."""
    watch_parent(os.getppid())  # a killed run leaves no timing process behind
    job = json.loads(sys.stdin.readline())
    torch.set_num_threads(1)  # as the workers run
    arch, spec = Architecture.from_json(job["arch"]), EnvSpec(**job["env"])
    ks = job["candidates"]
    policy = BatchedPolicy(arch)
    slots = {k: make_slots(spec, k, 10**6) for k in ks}  # K slots for K: every slot a step emulates is one in play
    weights = torch.from_numpy(hugepages.zeros((max(ks), arch.n_params)))  # distinct rows, as a worker's lane keeps them
    weights.normal_(0.0, 0.05, generator=torch.Generator().manual_seed(job["seed"]))
    seeds = iter(range(job["seed"] * 10**6, 2**31))
    for k in ks:  # warm: first-call allocations, the one-individual check
        _per_step(policy, slots[k], weights, k, 0.0, seeds)
    print("ready", flush=True)
    sys.stdin.readline()
    best = {k: float("inf") for k in ks}
    for _ in range(job["rounds"]):  # candidates in turns, so a busy moment costs one round, not one candidate
        for k in ks:
            best[k] = min(best[k], _per_step(policy, slots[k], weights, k, job["seconds"], seeds))
    for env in slots.values():
        env.close()
    print(json.dumps({str(k): s for k, s in best.items()}), flush=True)


if __name__ == "__main__":
    _child()
