"""The paper's Hard Maze finding, measured: GA-NS reaches the goal, the reward-only GA is trapped.

Trains `--runs` seeds of each algorithm with one budget through the real CLI
(`deepga train --preset PRESET`), then counts the runs whose best individual
ended within the goal radius (distance < 10; every generation's elite is its
highest-reward, i.e. closest, individual, so a run reaches the goal iff its
best_score > -10) and prints the final distances. For runs that never reach
the goal it also says how far along the one way round any offspring got
(`REGIONS`, from `behaviors/`): on the Image Hard Maze at a small scale that,
not the elite's distance, is where GA-NS and the GA differ.

    python examples/hard_maze_ns_vs_ga.py --runs 10 --generations 250 --out runs/hard-maze

The Image Hard Maze at a 2-core scale (`image-hard-maze-small`: conv-tiny, see
the README), GA-NS and the GA side by side, one worker each:

    python examples/hard_maze_ns_vs_ga.py --preset image-hard-maze-small --runs 2 --jobs 2 --slots 128 --out runs/image-maze-small

Extra options go to `deepga train` unchanged (e.g. `--sigma 0.02`).
`--extend` continues runs already in `--out` (`deepga resume RUN --generations
G`) instead of training them anew, so a budget can grow without replaying what
was played; `--seeds 2,3` picks seeds (default 0 .. runs-1).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from deepga_cli.envs.maze import GOAL_RADIUS
from deepga_cli.envs.maze_route import REGIONS, region

DEFAULT_GENERATIONS = {"hard-maze": 250}  # other presets stop at their own `generations`


def furthest(folder: Path) -> tuple[int, int | None, list[int]]:
    """Highest region any offspring ended in, the first generation it did, and the last generation's counts per region."""
    best, at, counts = 0, None, [0] * len(REGIONS)
    for f in sorted((folder / "behaviors").glob("g*.npz")):
        with np.load(f) as d:
            r = region(*d["population"].T)
            if at is None or r.max() > best:
                best, at = int(r.max()), int(d["generation"])
            counts = np.bincount(r, minlength=len(REGIONS)).tolist()
    return best, at, counts


RESUME_OPTIONS = ("--workers", "--slots", "--device", "--cache-dir")  # the run's config keeps everything else


def _resume_options(extra: list[str]) -> list[str]:
    """The options of `extra` that `deepga resume` takes too (each with its value)."""
    out = []
    for i, arg in enumerate(extra):
        name = arg.split("=", 1)[0]
        if name in RESUME_OPTIONS:
            out += [arg] if "=" in arg else extra[i : i + 2]
    return out


def train(out: Path, preset: str, algo: str, seed: int, generations: int | None, extra: list[str],
          extend: bool = False) -> dict:
    folder = out / f"{algo}-seed{seed}"
    if extend and (folder / "checkpoint.dga").exists():
        if generations is None:
            raise SystemExit("--extend needs --generations: the new generation limit of the runs it continues")
        cmd = [sys.executable, "-m", "deepga_cli", "resume", str(folder), "--generations", str(generations), "--quiet",
               *_resume_options(extra)]
    else:
        cmd = [sys.executable, "-m", "deepga_cli", "train", "--preset", preset, "--algo", algo, "--seed", str(seed),
               "--frames", "1e12", "--out", str(folder), "--force", "--quiet", "--test-episodes", "0", *extra]
        if generations is not None:
            cmd += ["--generations", str(generations)]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    log = [json.loads(line) for line in (folder / "log.jsonl").read_text().splitlines()]
    reached, reached_at, counts = furthest(folder)
    best = max(log, key=lambda r: r["best_score"])
    first = next((r["generation"] for r in log if r["elite_score"] > -GOAL_RADIUS), None)
    return {"algo": algo, "seed": seed, "distance": -best["best_score"], "solved_at": first,
            "best_xy": best.get("elite_behavior"), "furthest_region": reached, "furthest_at": reached_at,
            "last_regions": counts,
            "final_elite_xy": log[-1].get("elite_behavior"), "generations": len(log),
            "wall_s": round(time.perf_counter() - t0, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="hard-maze", help="hard-maze (sensors) or image-hard-maze-small (images)")
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--generations", type=int, default=None,
                    help="generations per run (default: 250 for hard-maze, else the preset's own)")
    ap.add_argument("--out", type=Path, default=Path("runs/hard-maze"))
    ap.add_argument("--algos", default="ns,ga")
    ap.add_argument("--jobs", type=int, default=1,
                    help="trainings at once; above 1 each gets --workers 1 (unless given), seeds interleaved by algo")
    ap.add_argument("--seeds", default=None, help="comma-separated seeds (default: 0 .. runs-1)")
    ap.add_argument("--extend", action="store_true",
                    help="continue the runs already in --out to --generations instead of training them anew")
    ap.add_argument("--summary-only", action="store_true", help="Summarise the results files in --out, train nothing.")
    args, extra = ap.parse_known_args()
    args.out.mkdir(parents=True, exist_ok=True)
    algos = args.algos.split(",")
    generations = args.generations if args.generations is not None else DEFAULT_GENERATIONS.get(args.preset)
    if args.jobs > 1 and "--workers" not in extra:
        extra = [*extra, "--workers", "1"]
    seeds = [int(s) for s in args.seeds.split(",")] if args.seeds else list(range(args.runs))
    results = []
    if args.summary_only:
        latest = {}  # (algo, seed) -> its latest result: an extended run supersedes its shorter self
        for f in sorted(args.out.glob("results-*.jsonl")):
            for line in f.read_text().splitlines():
                r = json.loads(line)
                latest[r["algo"], r["seed"]] = r
        results = sorted(latest.values(), key=lambda r: (r["algo"], r["seed"]))
    else:
        order = [(algo, seed) for seed in seeds for algo in algos]  # NS and GA of one seed side by side
        with ThreadPoolExecutor(max(1, args.jobs)) as pool:
            futures = [pool.submit(train, args.out, args.preset, algo, seed, generations, extra, args.extend)
                       for algo, seed in order]
            for future in futures:
                r = future.result()
                results.append(r)
                print(json.dumps(r), flush=True)
                with open(args.out / f"results-{r['algo']}.jsonl", "a") as f:
                    f.write(json.dumps(r) + "\n")
    print()
    for algo in algos:
        rs = [r for r in results if r["algo"] == algo]
        solved = [r for r in rs if r["distance"] < GOAL_RADIUS]
        dists = sorted(round(r["distance"], 1) for r in rs)
        past = [r for r in rs if r.get("furthest_region", 0) >= 3]
        print(f"{algo}: {len(solved)}/{len(rs)} runs reached the goal (distance < {GOAL_RADIUS:g}),"
              f" {len(past)}/{len(rs)} had an offspring end past the middle corridor; best distances {dists}")
        for r in rs:
            if "last_regions" in r:
                print(f"  seed {r['seed']}: furthest {REGIONS[r['furthest_region']]!r} (generation"
                      f" {r['furthest_at']}); last generation's offspring per region {r['last_regions']}")


if __name__ == "__main__":
    main()
