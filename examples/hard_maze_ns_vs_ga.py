"""The paper's Hard Maze finding, measured: GA-NS reaches the goal, the reward-only GA is trapped.

Trains `--runs` seeds of each algorithm with one budget through the real CLI
(`deepga train --preset PRESET`), then counts the runs whose best individual
ended within the goal radius (distance < 10; every generation's elite is its
highest-reward, i.e. closest, individual, so a run reaches the goal iff its
best_score > -10) and prints the final distances.

    python examples/hard_maze_ns_vs_ga.py --runs 10 --generations 250 --out runs/hard-maze

The Image Hard Maze at a 2-core scale (`image-hard-maze-small`: conv-tiny, see
the README), GA-NS and the GA side by side, one worker each:

    python examples/hard_maze_ns_vs_ga.py --preset image-hard-maze-small --runs 2 --jobs 2 --out runs/image-maze-small

Extra options go to `deepga train` unchanged (e.g. `--sigma 0.02`).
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

GOAL_RADIUS = 10.0
ESCAPE_Y = 30.0  # north of this lie only the top corridor and the goal room: reached the long way round, past Trap 2
DEFAULT_GENERATIONS = {"hard-maze": 250}  # other presets stop at their own `generations`


def first_escape(folder: Path) -> int | None:
    """The first generation in which some offspring ended north of ESCAPE_Y (from `behaviors/`), else None."""
    for f in sorted((folder / "behaviors").glob("g*.npz")):
        with np.load(f) as d:
            if (d["population"][:, 1] < ESCAPE_Y).any():
                return int(d["generation"])
    return None


def train(out: Path, preset: str, algo: str, seed: int, generations: int | None, extra: list[str]) -> dict:
    folder = out / f"{algo}-seed{seed}"
    cmd = [sys.executable, "-m", "deepga_cli", "train", "--preset", preset, "--algo", algo, "--seed", str(seed),
           "--frames", "1e12", "--out", str(folder), "--force", "--quiet", "--test-episodes", "0", *extra]
    if generations is not None:
        cmd += ["--generations", str(generations)]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    log = [json.loads(line) for line in (folder / "log.jsonl").read_text().splitlines()]
    best = max(log, key=lambda r: r["best_score"])
    first = next((r["generation"] for r in log if r["elite_score"] > -GOAL_RADIUS), None)
    return {"algo": algo, "seed": seed, "distance": -best["best_score"], "solved_at": first,
            "escaped_at": first_escape(folder), "best_xy": best.get("elite_behavior"),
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
    ap.add_argument("--summary-only", action="store_true", help="Summarise the results files in --out, train nothing.")
    args, extra = ap.parse_known_args()
    args.out.mkdir(parents=True, exist_ok=True)
    algos = args.algos.split(",")
    generations = args.generations if args.generations is not None else DEFAULT_GENERATIONS.get(args.preset)
    if args.jobs > 1 and "--workers" not in extra:
        extra = [*extra, "--workers", "1"]
    results = []
    if args.summary_only:
        results = [json.loads(line) for f in sorted(args.out.glob("*.jsonl")) for line in f.read_text().splitlines()]
    else:
        order = [(algo, seed) for seed in range(args.runs) for algo in algos]  # NS and GA of one seed side by side
        with ThreadPoolExecutor(max(1, args.jobs)) as pool:
            futures = [pool.submit(train, args.out, args.preset, algo, seed, generations, extra) for algo, seed in order]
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
        escaped = [r for r in rs if r.get("escaped_at") is not None]
        print(f"{algo}: {len(solved)}/{len(rs)} runs reached the goal (distance < {GOAL_RADIUS:g}),"
              f" {len(escaped)}/{len(rs)} had an offspring end north of y = {ESCAPE_Y:g};"
              f" best distances {dists}")


if __name__ == "__main__":
    main()
