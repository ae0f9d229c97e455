"""How many individuals a CPU worker keeps in play: measured once per machine, cached beside the noise table.

A CPU worker plays its episode slots in lockstep, one batched forward per
step over the individuals in play (`deepga_cli.engine.worker.play_rows`).
For a big net the dense layer's weight stream is the wall (16 MB a step for
`atari-large`), and whether K individuals' weights stay in the caches, with
every core doing the same, depends on the machine: on the 2-core Xeon of
development 2 individuals of `atari-large` per worker beat 16, on a 2-core
AMD EPYC 16 beat 2 (issue 25). So the answer is measured, not a constant:
`individuals_in_play` times the forward of K = 1, 2, 4, 8, 16 individuals
(distinct weights, one observation each) in one thread per core at once, as
the workers run, and keeps the K with the least CPU time per individual
(within `TIE` of the best, the larger K: fuller slots step more episodes per
call).

It times the forward a genome's only episode takes (the population's:
`vector=True`, one matrix-vector product per observation). Results never
depend on the answer: an observation's outputs are the same bits whatever
else is in the forward (`BatchedPolicy.forward`: one individual alone is
checked against a batch), so this changes only the speed
(tests/test_worker.py plays the same episodes with K = 1, 2 and 8 and
compares every score and frame count).

The measurements live in ``<cache folder>/calibration.json``, keyed by the
machine (CPU model, usable cores, torch version and its CPU kernels' ISA) and
the net; `forget` (``deepga train --recalibrate``) drops this machine's
entries so the next run measures again. Nets below `BIG_NET_BYTES` are not
measured: their forward costs little next to the per-call work, and every
slot is in play.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import threading
import time
from pathlib import Path

import torch

from deepga_cli.genome.arch import Architecture
from deepga_cli.genome.atomic import write_atomic
from deepga_cli.genome.cpus import available_cpus
from deepga_cli.genome.noise import default_cache_dir
from deepga_cli.policies.torch_net import BatchedPolicy

VERSION = 2  # of calibration.json's layout; 2: timed with the matrix-vector kernel a genome's only episode takes
FILENAME = "calibration.json"
BIG_NET_BYTES = 1 << 20  # nets with at least this many bytes of weights are measured (nature-dqn 6.8 MB, mlp 0.7 MB)
CANDIDATES = (1, 2, 4, 8, 16)  # individuals in play per worker that are timed
SECONDS = 0.15  # timing per candidate per round
ROUNDS = 3  # rounds taken in turns, each candidate's best round kept (a shared machine's noise)
TIE = 0.03  # within 3% of the least time per individual, the larger K wins
MAX_BYTES = 2 << 30  # weights allocated at once while measuring, over all threads
MAX_THREADS = 8  # timing threads (one per core, up to this many)

_MEMO: dict[str, dict] = {}  # key -> entry, for this process


def machine() -> dict:
    """What the answer depends on besides the net: the CPU, its usable cores, torch and its kernels' ISA."""
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            model = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), model)
    except OSError:
        pass
    env = {k: os.environ[k] for k in ("MKL_ENABLE_INSTRUCTIONS", "ONEDNN_MAX_CPU_ISA", "MKL_CBWR") if k in os.environ}
    return {"cpu": model, "cores": available_cpus(), "torch": torch.__version__,
            "isa": torch.backends.cpu.get_cpu_capability(), "env": env}


def _key(arch: Architecture) -> str:
    net = {"input_shape": list(arch.input_shape), "layers": arch.to_json()["layers"], "n_params": arch.n_params}
    blob = json.dumps({"machine": machine(), "net": net}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def path(cache_dir=None) -> Path:
    """The calibration file: ``calibration.json`` in the cache folder (``$DEEPGA_CACHE_DIR``, ...)."""
    return Path(cache_dir or default_cache_dir()) / FILENAME


def _read(cache_dir=None) -> dict:
    try:
        doc = json.loads(path(cache_dir).read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(doc, dict) or doc.get("version") != VERSION or not isinstance(doc.get("entries"), dict):
        return {}
    return doc["entries"]


def _write(key: str, entry: dict, cache_dir=None) -> None:
    """Add one entry (re-reading the file first: another process may have added its own); best effort."""
    entries = _read(cache_dir)
    entries[key] = entry
    try:
        path(cache_dir).parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path(cache_dir), json.dumps({"version": VERSION, "entries": entries}, indent=1).encode())
    except OSError:
        pass  # a read-only cache: measured again by the next process, never wrong


def forget(cache_dir=None) -> int:
    """Drop this machine's entries (every net) so the next run measures again; returns how many were dropped."""
    here = machine()
    entries = _read(cache_dir)
    kept = {k: e for k, e in entries.items() if e.get("machine") != here}
    _MEMO.clear()
    if len(kept) != len(entries):
        try:
            write_atomic(path(cache_dir), json.dumps({"version": VERSION, "entries": kept}, indent=1).encode())
        except OSError:
            pass
    return len(entries) - len(kept)


def entry(arch: Architecture, cache_dir=None) -> dict | None:
    """This machine's measurement for `arch` (measured now if there is none), or None for a small net.

    The entry holds ``seconds`` (CPU seconds per individual forward, by K, as
    strings), ``rows`` (the chosen K when every candidate fits) and how it was
    measured (``machine``, ``threads``, ``measured`` UTC time)."""
    if arch.n_params * 4 < BIG_NET_BYTES:
        return None
    key = _key(arch)
    found = _MEMO.get(key) or _read(cache_dir).get(key)
    if found is None:
        found = measure(arch)
        _write(key, found, cache_dir)
    _MEMO[key] = found
    return found


def individuals_in_play(arch: Architecture, n_slots: int, cache_dir=None) -> int:
    """How many individuals a CPU worker with `n_slots` slots keeps in play: the fastest measured K <= n_slots."""
    found = entry(arch, cache_dir)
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


def measure(arch: Architecture, candidates=CANDIDATES, threads: int | None = None, seconds: float = SECONDS,
            rounds: int = ROUNDS) -> dict:
    """Time K individuals' forwards (one observation each) in `threads` threads at once, K in `candidates`.

    Each thread plays a worker: one torch thread, its own K distinct weight
    vectors read every call. Its CPU time (``time.thread_time``) per
    individual is taken, so other programs' load on a shared machine counts
    as little as it can; the median over threads, the best over `rounds`."""
    threads = threads or min(available_cpus(), MAX_THREADS)
    nbytes = 4 * arch.n_params
    candidates = [k for k in candidates if k * nbytes * threads <= MAX_BYTES] or [1]
    policy = BatchedPolicy(arch)
    before = torch.get_num_threads()
    best = {k: float("inf") for k in candidates}
    try:
        for _ in range(rounds):  # candidates in turns, so a busy moment costs one round, not one candidate
            for k in candidates:
                best[k] = min(best[k], _time_k(policy, k, threads, seconds))
    finally:
        torch.set_num_threads(before)
    return {"machine": machine(), "threads": threads, "seconds": {str(k): s for k, s in best.items()},
            "rows": best_rows(best, max(candidates)), "measured": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def _time_k(policy: BatchedPolicy, k: int, threads: int, seconds: float) -> float:
    """Median over `threads` threads of CPU seconds per individual forward with K = k in play."""
    shape = (k, 1) + tuple(policy.arch.input_shape)
    per = [float("inf")] * threads

    def play(i: int) -> None:
        torch.set_num_threads(1)  # OpenMP's thread count is per calling thread: set it in each
        w = torch.full((k, policy.n_params), 0.01)  # distinct memory per thread; values do not change the time
        gen = torch.Generator().manual_seed(i)
        x = torch.randint(0, 256, shape, generator=gen, dtype=torch.uint8) if policy.takes_images else \
            torch.rand(shape, generator=gen)
        with torch.inference_mode():
            policy.act(w, x, vector=True)  # warm: first-call allocations, the one-individual check
            n, cpu0, wall0 = 0, time.thread_time(), time.perf_counter()
            while n < 2 or time.perf_counter() - wall0 < seconds:
                policy.act(w, x, vector=True)
                n += 1
            per[i] = (time.thread_time() - cpu0) / (n * k)

    workers = [threading.Thread(target=play, args=(i,), daemon=True) for i in range(threads)]
    for t in workers:
        t.start()
    for t in workers:
        t.join()
    return sorted(per)[len(per) // 2]
