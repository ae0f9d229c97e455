"""Atari training throughput against the machine's limits: emulator, forward passes, end to end, naive baseline.

Measured side by side in one run, on the paper's 4M-parameter `atari-large`
net and Frostbite, with W processes (default: one per core):

(a) the emulator limit: random actions with refills, preprocessing included
    (max-pool, 84x84 resize, 4-frame stack): ale-py's C++ vector env
    (`AtariSlots`, W threads) and deepga's snapshot-reset slots
    (`SnapshotSlots`, one process per core); the faster is the limit;
(b) the forward limit: `BatchedPolicy` alone in W processes of one torch
    thread, as many individuals with distinct weights as a deepga worker
    keeps in play (`play_rows`: measured once per machine, see
    `deepga_cli/engine/calibrate.py`), one observation each (M = 1), and
    with 1 (or, where 1 was chosen, 2): b is the faster, as game frames/s
    (4 frames per forward), since the loop's choice need not be the fastest
    forward alone and a ceiling must not fall with it; and, for information, with 16
    individuals and with G episodes of each individual sharing its forward
    (G = what `BatchedPolicy.shared_rows` allows here, up to 8: the shape of
    elite re-evaluation and `deepga eval`);
(c) deepga end to end: `deepga train`'s engine (start + train), a population
    of --population + 1 with elite re-evaluation (--candidates x
    --elite-episodes extra episodes; by default N = 200, the paper's T = 20
    and its 30 episodes per candidate, 2 candidates for its ratio of 300 to
    1,000: a smaller population makes the waits at a phase's end, for the
    other worker's last episode, a larger share than a real run's, 4% of the
    time at N = 40 with 2 x 6 against 1-2% here), so decode from cached parents, selection, re-evaluation, the
    log and the atomic checkpoints are all in the time; game frames/s over
    generations 2.. (generation 1 includes starting the workers), the share
    of that time the workers computed (their CPU time over W x the wall
    time; the rest they waited at a phase's end for another worker's last
    episodes), and the private memory (RssAnon: the memory-mapped noise table is not in it) of
    each worker, sampled every 0.2 s;
(d) the naive baseline: gymnasium's `ALE/Frostbite-v5` with its
    `AtariPreprocessing` and `FrameStackObservation` wrappers, one episode at a
    time per process, one torch module per individual built from its flat
    weights, one forward per step; W processes;
(e) the interleaved limit: W processes each running the bare loop a worker
    runs, with nothing else (no decode, queues or bookkeeping): the forward
    of its individuals in play, then the emulator step of their slots, ended
    episodes refilled. Below the ceiling by what alternating the two costs on
    one core (each evicts the caches the other warmed); (c) / (e) is what
    deepga itself loses: its bookkeeping and its waits at phase ends.

Printed first: the settings chosen on this machine (individuals in play per
worker and the calibration's CPU time per individual step, forward and env
step, for each candidate,
episodes per shared forward, the CPU kernels' ISA). Then (c) per core,
efficiency = (c) / ceiling with ceiling = 1 / (1/a + 1/b), speedup (c) / (d),
(c) per core against the paper's ~360 game frames/s per core (720 CPUs, 1B
frames in ~1 h; 48 cores, ~16 h), memory per worker, with the targets of
issues 4 and 25 beside them, and the ceilings (a) and (b) set on this machine (an
evaluator must emulate every frame and forward every step, so per core and
over (d) nothing exceeds 1 / (1/a + 1/b) on CPUs, min(a, b) with a GPU). The load average is printed
before and after, and each part's CPU steal (/proc/stat: time the hypervisor
gave other guests): on a shared machine they distort every wall-clock figure.
(b) and (d) also print their rates per CPU second of their processes (`time.process_time`),
which a neighbour's load distorts less; the ceiling and the ratios use wall-clock rates, as (c) is one.

    python benchmarks/throughput.py [--workers 2] [--seconds 20] [--repeats 3] [--population 200] [--generations 3]

On a GPU machine, ``--device cuda --workers 16``: (b) is then one process
forwarding all workers' slots on the GPU, (c) a run with ``--device cuda``
(each worker's two lanes take turns on the GPU), and the summary adds (c) / (a),
the share of the emulator-only rate reached (target >= 0.85).

(a), (b), (d) and (e) are measured in --repeats rounds (3), taken in turns, and
each is its best round: on a shared VM a neighbour's busy minute then costs
one round, not one part's figure (every round is printed). (c) runs once,
after them, and after each of its generations, while its workers wait, one
more round of (a), (b), (d) and (e) is measured (on a CPU). The summary gives
(c)'s ratios against the best rounds and, paired, the median over generations
2.. of each generation's rate over the limit measured on both sides of it
(the geometric mean of the rounds after the generation before it and after
it): the speed of a shared VM drifts over minutes, by up to a third inside
one run on the VMs measured, and a paired ratio moves with it.

The default run takes about 25 minutes on 2 cores (~8 of them (c)); it uses
the paper's 1 GB noise table from the cache (built on first use, ~1 min).
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import os
import platform
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

try:
    import deepga_cli  # noqa: F401
except ImportError:  # run from a checkout without the package installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from deepga_cli.engine import run as run_mod  # noqa: E402
from deepga_cli.engine.config import RunOptions, TrainConfig  # noqa: E402
from deepga_cli.engine.worker import one_torch_thread, play_rows  # noqa: E402
from deepga_cli.envs import env_info, make_slots, resolve_env  # noqa: E402
from deepga_cli.engine import calibrate  # noqa: E402
from deepga_cli.policies import hugepages  # noqa: E402
from deepga_cli.policies.registry import atari_large  # noqa: E402
from deepga_cli.policies.torch_net import BatchedPolicy, module_from_flat  # noqa: E402

PAPER_PER_CORE = 360.0  # game frames/s per core of the paper's CPU-only desktop (48 cores, 1B frames in ~16 h)
FRAMES_PER_STEP = 4  # frame skip of the paper's preprocessing
SLOTS = 16  # episodes per worker, deepga's default


def _machine() -> str:
    model = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")),
                 platform.processor())
    gpu = f", GPU {torch.cuda.get_device_name(0)}" if torch.cuda.is_available() else ""
    return f"{os.cpu_count()} logical CPUs ({model}){gpu}, torch {torch.__version__}, Python {platform.python_version()}"


def _cpu_times() -> tuple[int, int]:
    """(all, steal) CPU ticks since boot from /proc/stat; (0, 0) where there is none."""
    try:
        fields = [int(v) for v in open("/proc/stat").readline().split()[1:]]
    except (OSError, ValueError):
        return 0, 0
    return sum(fields[:8]), fields[7] if len(fields) > 7 else 0  # user .. steal (guest time is inside user)


def _steal_since(before: tuple[int, int]) -> str:
    """The share of CPU time the hypervisor gave to other guests since `before` (a shared VM's noise)."""
    total, steal = (now - then for now, then in zip(_cpu_times(), before))
    return f"steal {100 * steal / total:.0f}%" if total > 0 else "steal n/a"


def _parallel(fn, args_list):
    """Run fn(*args) in len(args_list) spawned processes at once; their results in order."""
    with mp.get_context("spawn").Pool(len(args_list)) as pool:
        return pool.starmap(fn, args_list)


# (a) the emulator limit ----------------------------------------------------------------------------------------

def _random_play(slots, seconds: float, seed: int) -> tuple[int, float]:
    """Random actions in every slot, refilled at once: (game frames, seconds)."""
    rng = np.random.default_rng(seed)
    seeds = iter(range(seed * 10**6, 10**9))
    slots.reset_slots(np.arange(slots.n_slots), np.array([next(seeds) for _ in range(slots.n_slots)]))
    frames, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, done, used = slots.step(rng.integers(0, slots.n_actions, slots.n_slots))
        frames += int(used.sum())
        if done.any():
            ended = np.flatnonzero(done)
            slots.reset_slots(ended, np.array([next(seeds) for _ in ended]))
    return frames, time.perf_counter() - t0


def _snapshot_worker(game: str, seconds: float, seed: int) -> tuple[int, float]:
    from deepga_cli.envs.atari.snapshot import SnapshotSlots

    slots = SnapshotSlots(resolve_env(game), SLOTS)
    try:
        return _random_play(slots, seconds, seed)
    finally:
        slots.close()


def emulator_limit(game: str, workers: int, seconds: float) -> dict:
    from deepga_cli.envs.atari import AtariSlots

    snap = _parallel(_snapshot_worker, [(game, seconds, i + 1) for i in range(workers)])
    vec = AtariSlots(resolve_env(game), SLOTS * workers, num_threads=workers)
    try:
        vec_frames, vec_s = _random_play(vec, seconds, 0)
    finally:
        vec.close()
    return {"snapshot": sum(f / s for f, s in snap), "vector": vec_frames / vec_s}


# (b) the forward limit -----------------------------------------------------------------------------------------

def _forward_worker(n_outputs: int, rows: int, m: int, seconds: float, seed: int,
                    device: str = "cpu") -> tuple[int, float, float]:
    """(observations, wall s, CPU s) of `rows` individuals x `m` observations each, distinct weights, one torch thread."""
    torch.set_num_threads(1)
    policy = BatchedPolicy(atari_large(n_outputs=n_outputs), device)
    gen = torch.Generator().manual_seed(seed)
    weights = torch.from_numpy(hugepages.zeros((rows, policy.n_params)))  # as a worker's lane keeps them
    weights = weights.normal_(0.0, 0.01, generator=gen).to(device)
    obs = torch.randint(0, 256, (rows, m, 84, 84, 4), generator=gen, dtype=torch.uint8)
    with torch.inference_mode():  # uint8 frames go in as the worker passes them (the net scales its patches)
        vector = m == 1  # a genome's only episode: the matrix-vector kernel; several: one matrix product
        policy.act(weights, obs.to(device), vector=vector).cpu()  # warm-up
        n, t0, cpu0 = 0, time.perf_counter(), time.process_time()
        while time.perf_counter() - t0 < seconds:
            policy.act(weights, obs.to(device), vector=vector).cpu()  # input upload and action download included
            n += rows * m
    return n, time.perf_counter() - t0, time.process_time() - cpu0


def forward_limit(n_outputs: int, workers: int, seconds: float, rows: int, m: int,
                  device: str = "cpu") -> tuple[float, float]:
    """Observations forwarded per wall second and per CPU second, over all workers (on a GPU: one process,
    all workers' rows at once)."""
    if device != "cpu":
        n, s, cpu = _forward_worker(n_outputs, workers * rows, m, seconds, 0, device)
        return n / s, n / cpu
    out = _parallel(_forward_worker, [(n_outputs, rows, m, seconds, i) for i in range(workers)])
    return sum(n / s for n, s, _ in out), sum(n / cpu for n, _, cpu in out)


# (e) the interleaved limit --------------------------------------------------------------------------------------

def _interleaved_worker(game: str, rows: int, seconds: float, seed: int) -> tuple[int, float]:
    """(game frames, seconds) of the bare loop a worker runs: `rows` individuals' forward, then their env step."""
    torch.set_num_threads(1)
    spec = resolve_env(game)
    slots = make_slots(spec, SLOTS)
    policy = BatchedPolicy(atari_large(n_outputs=slots.n_actions))
    gen = torch.Generator().manual_seed(seed)
    weights = torch.from_numpy(hugepages.zeros((rows, policy.n_params))).normal_(0.0, 0.05, generator=gen)
    try:
        _, frames, _, wall = calibrate.play_loop(policy, slots, weights, rows, seconds, iter(range(seed * 10**6, 10**9)))
        return frames, wall
    finally:
        slots.close()


def interleaved_limit(game: str, workers: int, seconds: float, rows: int) -> float:
    """Game frames/s of W processes each alternating the forward of `rows` individuals and their emulator step,
    with nothing else: what (a) and (b) give together on one core once each evicts the other's caches."""
    return sum(f / s for f, s in _parallel(_interleaved_worker, [(game, rows, seconds, i + 1) for i in range(workers)]))


# (c) deepga end to end -----------------------------------------------------------------------------------------

def _children() -> list[int]:
    pids = []
    for task in Path("/proc/self/task").iterdir():
        try:
            pids += [int(p) for p in (task / "children").read_text().split()]
        except OSError:
            pass
    return pids


def _cpu_seconds(pids: list[int]) -> float:
    """User + system CPU seconds the processes `pids` have used (/proc/PID/stat; 0 for one that is gone)."""
    total, tick = 0, os.sysconf("SC_CLK_TCK")
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            total += int(fields[11]) + int(fields[12])
        except (OSError, IndexError, ValueError):
            pass
    return total / tick


def _rss_anon_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("RssAnon:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


class MemorySampler(threading.Thread):
    """The largest private memory (RssAnon, MB) of any child process, sampled until stopped (not while `paused`
    is set: the limits measured between generations run in child processes of their own)."""

    def __init__(self, every: float = 0.2):
        super().__init__(daemon=True)
        self.every, self.peak, self._halt, self.paused = every, 0.0, threading.Event(), threading.Event()

    def run(self) -> None:
        while not self._halt.wait(self.every):
            if not self.paused.is_set():
                self.peak = max([self.peak] + [_rss_anon_mb(p) for p in _children()])

    def stop(self) -> float:
        self._halt.set()
        self.join()
        return self.peak


def end_to_end(args, between=None) -> dict:
    """(c): a training run; `between()`, if given, is called after each generation while the run waits (its
    workers idle), and its time is in no generation's."""
    config = TrainConfig(env=args.game, arch="atari-large", population=args.population, truncation=args.truncation,
                         sigma=0.002, elite_candidates=args.candidates, elite_episodes=args.elite_episodes,
                         frames=10**12, generations=args.generations, seed=args.seed,
                         **({"noise_length": args.noise_length} if args.noise_length else {}))
    options = RunOptions(workers=args.workers, slots=SLOTS, group=args.group, device=args.device)
    sampler = MemorySampler()
    with tempfile.TemporaryDirectory() as tmp:
        run = run_mod.start(Path(tmp) / "run", config, options, cache_dir=args.cache_dir)
        sampler.start()
        gen_s, frames, cpu_s, workers = [], [], [], None
        start, cpu0 = time.perf_counter(), 0.0
        for record in run_mod.train(run):
            gen_s.append(time.perf_counter() - start)
            frames.append(record["generation_frames"])
            workers = workers or _children()  # the run's workers (and the resource tracker, ~0 CPU)
            cpu_s.append(_cpu_seconds(workers) - cpu0)
            if between is not None:
                sampler.paused.set()
                between()
                sampler.paused.clear()
            start, cpu0 = time.perf_counter(), _cpu_seconds(workers)
        peak = sampler.stop()
    later = slice(1, None)  # generations 2..: generation 1 includes starting the workers
    steady = sum(frames[later]) / sum(gen_s[later]) if len(frames) > 1 else float("nan")
    # The share of the wall time the workers computed; the rest they waited, at the end of a phase
    # (population, elite re-evaluation), for the other workers' last episodes.
    busy = sum(cpu_s[later]) / (args.workers * sum(gen_s[later])) if len(frames) > 1 else float("nan")
    return {"steady": steady, "overall": sum(frames) / sum(gen_s), "frames": frames,
            "gen_s": np.round(gen_s, 1).tolist(), "rates": [f / s for f, s in zip(frames, gen_s)],
            "worker_mb": peak, "busy": busy}


# (d) the naive baseline ----------------------------------------------------------------------------------------

def _naive_worker(game: str, seconds: float, seed: int) -> tuple[int, float, float]:
    """Gymnasium single env with its own wrappers; a fresh torch module per individual, one forward per step."""
    import ale_py
    import gymnasium as gym
    from gymnasium.wrappers import AtariPreprocessing, FrameStackObservation

    torch.set_num_threads(1)
    gym.register_envs(ale_py)
    env = gym.make(f"ALE/{game}-v5", frameskip=1, repeat_action_probability=0.0, full_action_space=False)
    env = FrameStackObservation(AtariPreprocessing(env, noop_max=30, frame_skip=4, screen_size=84), 4)
    arch = atari_large(n_outputs=int(env.action_space.n))
    rng = np.random.default_rng(seed)
    frames, t0, cpu0, episode = 0, time.perf_counter(), time.process_time(), 0
    while time.perf_counter() - t0 < seconds:
        net = module_from_flat(arch, (rng.standard_normal(arch.n_params, dtype=np.float32) * 0.05))
        obs, info = env.reset(seed=seed * 10**6 + episode)
        episode += 1
        done = False
        while not done and time.perf_counter() - t0 < seconds:
            with torch.inference_mode():
                x = torch.from_numpy(np.ascontiguousarray(obs.transpose(1, 2, 0))[None]).float().div_(255.0)
                action = int(net(x).argmax())
            obs, _, term, trunc, info = env.step(action)
            done = term or trunc
        frames += int(info["episode_frame_number"])
    env.close()
    return frames, time.perf_counter() - t0, time.process_time() - cpu0


def naive(game: str, workers: int, seconds: float) -> tuple[float, float]:
    """Game frames per wall second and per CPU second, over all processes."""
    out = _parallel(_naive_worker, [(game, seconds, i + 1) for i in range(workers)])
    return sum(f / s for f, s, _ in out), sum(f / cpu for f, _, cpu in out)


def limits_round(game: str, workers: int, seconds: float, n_outputs: int, rows: int, other: int,
                 with_e: bool) -> dict:
    """One round of the CPU limits: a, b (the faster of `rows` and `other` individuals in play), their ceiling,
    d and, if `with_e`, e; game frames/s."""
    a = max(emulator_limit(game, workers, seconds).values())
    b = max(forward_limit(n_outputs, workers, seconds, k, 1)[0] for k in (rows, other)) * FRAMES_PER_STEP
    out = {"a": a, "b": b, "ceiling": 1 / (1 / a + 1 / b), "d": naive(game, workers, seconds)[0]}
    if with_e:
        out["e"] = interleaved_limit(game, workers, seconds, rows)
    return out


def paired(rates: list[float], rounds: list[dict], key: str) -> list[float]:
    """Each generation from the 2nd on over `key` measured on both sides of it (the rounds after the generation
    before it and after it; their geometric mean): a ratio that follows the VM's drift."""
    return [rates[g] / math.sqrt(rounds[g - 1][key] * rounds[g][key]) for g in range(1, min(len(rates), len(rounds)))]


def _median_of(ratios: list[float], unit: str = "") -> str:
    """'1.15x (generations 2..4: 1.12/1.15/1.18)'."""
    return (f"{statistics.median(ratios):.2f}{unit} (generations 2..{len(ratios) + 1}: "
            + "/".join(f"{r:.2f}" for r in ratios) + ")")


# ----------------------------------------------------------------------------------------------------------------

def main() -> None:
    default_workers = len(os.sched_getaffinity(0))
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--game", default="Frostbite")
    parser.add_argument("--workers", type=int, default=default_workers, help="processes (cores) [one per core]")
    parser.add_argument("--seconds", type=float, default=20.0, help="duration of each limit measurement")
    parser.add_argument("--repeats", type=int, default=3,
                        help="rounds of (a), (b), (d), (e) before (c); each limit is its best round")
    parser.add_argument("--population", type=int, default=200)
    parser.add_argument("--truncation", type=int, default=20)
    parser.add_argument("--candidates", type=int, default=2, help="elite candidates re-evaluated each generation")
    parser.add_argument("--elite-episodes", type=int, default=30)
    parser.add_argument("--generations", type=int, default=3)
    parser.add_argument("--group", type=int, default=8, help="episodes of one genome per forward in (c) (1: off)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu", choices=["cpu", "cuda"], help="where (b) and (c) run forwards")
    parser.add_argument("--cache-dir", type=Path, default=None, help="noise table cache [~/.cache/deepga]")
    parser.add_argument("--noise-length", type=int, default=None, help="a prefix of the paper's table (smoke tests)")
    parser.add_argument("--skip", default="", help="comma list of parts not to run: a,b,c,d,e")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error(f"--repeats must be at least 1, got {args.repeats}")
    skip = set(filter(None, args.skip.split(",")))
    w = args.workers
    n_outputs = env_info(resolve_env(args.game)).n_outputs
    print(f"machine: {_machine()}; {w} worker processes; load average before {os.getloadavg()[0]:.2f}")
    print(f"net: atari-large ({atari_large(n_outputs=n_outputs).n_params:,} parameters), {args.game}, {SLOTS} slots per worker")
    a = b = c = d = None
    arch = atari_large(n_outputs=n_outputs)
    spec = resolve_env(args.game)
    rows = play_rows(arch, args.device, SLOTS, spec, args.cache_dir)  # as the workers: the calibration in --cache-dir
    other = 1 if rows > 1 else 2  # the forward limit is also taken with this many in play
    with one_torch_thread():  # as the workers decide it
        shared_m = BatchedPolicy(arch, args.device).shared_rows(max(1, args.group))
    print(f"settings chosen on this machine: {_settings(arch, spec, rows, shared_m, args.device, args.cache_dir)}")
    runs: dict[str, list[tuple[float, float]]] = {k: [] for k in ("snapshot", "vector", "fwd", "other", "wide", "shared",
                                                                   "naive", "inter")}
    steal = {}
    for _ in range(args.repeats):  # the limits in turns, so a noisy minute hits one round, not one part
        if "a" not in skip:
            t0 = _cpu_times()
            for kind, rate in emulator_limit(args.game, w, args.seconds).items():
                runs[kind].append((rate, rate))
            steal.setdefault("a", []).append(_steal_since(t0))
        if "b" not in skip:
            t0 = _cpu_times()
            runs["fwd"].append(forward_limit(n_outputs, w, args.seconds, rows, 1, args.device))
            if args.device == "cpu":  # the ceiling takes the faster forward, whichever K the loop calibration chose
                runs["other"].append(forward_limit(n_outputs, w, args.seconds, other, 1, args.device))
            if rows != SLOTS:
                runs["wide"].append(forward_limit(n_outputs, w, args.seconds, SLOTS, 1, args.device))
            if shared_m > 1:
                runs["shared"].append(forward_limit(n_outputs, w, args.seconds, rows, shared_m, args.device))
            steal.setdefault("b", []).append(_steal_since(t0))
        if "d" not in skip:
            t0 = _cpu_times()
            runs["naive"].append(naive(args.game, w, args.seconds))
            steal.setdefault("d", []).append(_steal_since(t0))
        if "e" not in skip and args.device == "cpu":
            t0 = _cpu_times()
            rate = interleaved_limit(args.game, w, args.seconds, rows)
            runs["inter"].append((rate, rate))
            steal.setdefault("e", []).append(_steal_since(t0))

    def best(key: str, cpu: bool = False) -> float:
        return max(r[cpu] for r in runs[key])

    def each(key: str) -> str:
        return "/".join(f"{v:,.0f}" for v, _ in runs[key])

    if "a" not in skip:
        a = max(best("snapshot"), best("vector"))
        print(f"(a) emulator limit, random actions with refills: SnapshotSlots x {w} processes {best('snapshot'):,.0f}"
              f" game frames/s; ale-py vector env ({w} threads) {best('vector'):,.0f}; a = {a:,.0f}"
              f" (rounds {each('snapshot')} and {each('vector')}; {', '.join(steal['a'])})")
    if "b" not in skip:
        fwd = best("fwd")
        b = max(fwd, best("other") if runs["other"] else 0.0) * FRAMES_PER_STEP
        where = f"{w} processes x 1 thread" if args.device == "cpu" else args.device
        line = (f"(b) forward limit, {where}, {rows} individual{'s' if rows > 1 else ''} in play per worker"
                f" (`play_rows`) x M=1: {fwd:,.0f} forwards/s"
                f" ({best('fwd', cpu=True):,.0f} per CPU second; rounds {each('fwd')}; {', '.join(steal['b'])})")
        if runs["other"]:
            line += (f"; {other} in play {best('other'):,.0f}/s (rounds {each('other')}), {_relative(best('other'), fwd)}"
                     f" than the chosen {rows}")
        line += f"; b = the faster x {FRAMES_PER_STEP} frames = {b:,.0f} game frames/s"
        if runs["wide"]:
            wide = best("wide")
            line += (f"; {SLOTS} individuals per worker {wide:,.0f}/s, {_relative(wide, fwd)} than the chosen"
                     f" {rows}")
        if runs["shared"]:
            shared = best("shared")
            line += (f"; {shared_m} episodes per individual sharing its forward {shared:,.0f} observations/s"
                     f" ({shared / fwd:.2f}x)")
        print(line)
    combined = 1 / (1 / a + 1 / b) if a and b else None
    if combined:
        print(f"    ceiling (combined limit) 1 / (1/a + 1/b) = {combined:,.0f} game frames/s")
    if "d" not in skip:
        d = best("naive")
        print(f"(d) naive baseline, gymnasium env + one torch module forward per step, {w} processes: {d:,.0f} game frames/s"
              f" ({best('naive', cpu=True):,.0f} per CPU second; rounds {each('naive')}; {', '.join(steal['d'])})")
    e = best("inter") if runs["inter"] else None
    if e:
        print(f"(e) interleaved limit, {w} processes each alternating the forward of its {rows} individual"
              f"{'s' if rows > 1 else ''} in play and their emulator step, nothing else: {e:,.0f} game frames/s"
              + (f" = {e / combined:.2f} of the ceiling (each evicts the other's caches)" if combined else "")
              + f" (rounds {each('inter')}; {', '.join(steal['e'])})")
    rounds: list[dict] = []  # the limits, one round after each generation of (c), its workers idle
    if "c" not in skip:
        pair = args.device == "cpu" and not {"a", "b", "d"} & skip
        between = (lambda: rounds.append(limits_round(args.game, w, args.seconds, n_outputs, rows, other,
                                                      e is not None))) if pair else None
        t0 = _cpu_times()
        r = end_to_end(args, between)
        c = r["steady"]
        print(f"(c) deepga end to end, N = {args.population} + 1, T = {args.truncation}, {args.candidates} candidates x"
              f" {args.elite_episodes} episodes, group {args.group}: {c:,.0f} game frames/s over generations 2..{len(r['frames'])}"
              f" ({r['overall']:,.0f} including start-up); generations {r['frames']} frames in {r['gen_s']} s"
              f" ({'/'.join(f'{v:,.0f}' for v in r['rates'])} game frames/s);"
              f" workers busy {r['busy']:.2f} of the time; worker private memory peak {r['worker_mb']:,.0f} MB"
              f" ({_steal_since(t0)})")
        for i, got in enumerate(rounds):
            print(f"    after generation {i + 1}, one round: a = {got['a']:,.0f}, b = {got['b']:,.0f}, ceiling"
                  f" {got['ceiling']:,.0f}, d = {got['d']:,.0f}" + (f", e = {got['e']:,.0f}" if "e" in got else "")
                  + " game frames/s")
    # Paired: each generation against the limits measured right before and right after it. The VM's speed
    # drifts over minutes (by a third on the shared VMs measured), more than the best rounds taken before (c)
    # can bracket; a paired ratio moves with it.
    pairs = len(rounds) > 1
    print(f"load average after {os.getloadavg()[0]:.2f}")
    print("summary (targets in brackets: issue 25's ratios, issue 4's per-core and memory figures):")
    if c:
        if d:
            print(f"  (c) / (d), over the naive baseline: {c / d:.2f}x [>= 1.2x; issue 4 asked 4x]"
                  + (f"; paired with (d) on both sides of each generation: {_median_of(paired(r['rates'], rounds, 'd'), 'x')}"
                     if pairs else ""))
        if combined:
            print(f"  (c) / ceiling, efficiency: {c / combined:.2f} [>= 0.9] = workers busy {r['busy']:.2f}"
                  f" x {c / combined / r['busy']:.2f} of the ceiling while busy"
                  + (f"; paired: {_median_of(paired(r['rates'], rounds, 'ceiling'))}" if pairs else ""))
        if e:
            print(f"  (c) / (e), against the bare interleaved loop: {c / e:.2f} (deepga's own cost: bookkeeping,"
                  f" decode, queues, and the workers' waits at phase ends)"
                  + (f"; paired: {_median_of(paired(r['rates'], rounds, 'e'))}" if pairs and "e" in rounds[0] else ""))
    if e and d:  # deepga's loop with nothing around it, against the naive loop: what (c) / (d) can reach here
        print(f"  (e) / (d), the bare interleaved loop over the naive baseline: {e / d:.2f}x (the most (c) / (d) reaches"
              f" without a faster loop: no bookkeeping, no waits)"
              + ("; in the rounds between generations: " + "/".join(f"{x['e'] / x['d']:.2f}" for x in rounds)
                 if rounds and "e" in rounds[0] else ""))
    if c:
        print(f"  end to end per core: {c / w:,.0f} game frames/s = {c / w / PAPER_PER_CORE:.2f}x the paper's ~360 [>= 4x]")
        print(f"  memory per worker beyond the shared noise table: {r['worker_mb'] / 1024:.2f} GB [<= 1.5 GB]")
        if a and args.device != "cpu":
            print(f"  GPU: end to end / emulator-only rate: {c / a:.2f} [>= 0.85]")
    if combined:  # what no evaluator here can beat: it emulates every frame and forwards every step
        limit = combined if args.device == "cpu" else min(a, b)  # a GPU forwards while the CPUs emulate
        print(f"  ceilings here, from (a) and (b): per core {limit / w:,.0f} = {limit / w / PAPER_PER_CORE:.2f}x the paper"
              + (f"; over the naive baseline {limit / d:.2f}x (the emulator alone: {a / d:.2f}x)" if d else ""))


def _relative(rate: float, base: float) -> str:
    """'1.16x faster' or '1.16x slower': the ratio always >= 1, the word saying which way."""
    return f"{rate / base:.2f}x faster" if rate >= base else f"{base / rate:.2f}x slower"


def _settings(arch, spec, rows: int, shared_m: int, device: str, cache_dir) -> str:
    """The speed settings deepga picked here, and what the calibration measured."""
    if device != "cpu":
        return f"{device}: every slot in play; up to {shared_m} episodes per shared forward"
    found = calibrate.entry(arch, spec, cache_dir)
    measured = ""
    if found is not None:
        per = ", ".join(f"K={k} {1e3 * s:.2f}" for k, s in sorted(found["seconds"].items(), key=lambda kv: int(kv[0])))
        measured = (f" (calibrated {found['measured']} in {found['workers']} processes, CPU ms per individual step,"
                    f" forward and env step: {per}; `deepga train --recalibrate` measures again)")
    return (f"{rows} individual{'s' if rows > 1 else ''} in play per worker{measured}; up to {shared_m} episode{'s' if shared_m > 1 else ''}"
            f" of one individual per forward (`shared_rows`); 1 torch thread per worker;"
            f" CPU kernels {torch.backends.cpu.get_cpu_capability()}")

if __name__ == "__main__":
    main()
