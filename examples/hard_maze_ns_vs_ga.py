"""The paper's Hard Maze finding, measured: GA-NS reaches the goal, the reward-only GA is trapped.

Trains `--runs` seeds of each algorithm with one budget through the real CLI
(`deepga train --preset hard-maze`), then counts the runs whose best
individual ended within the goal radius (distance < 10; every generation's
elite is its highest-reward, i.e. closest, individual, so a run reaches the
goal iff its best_score > -10) and prints the final distances.

    python examples/hard_maze_ns_vs_ga.py --runs 10 --generations 250 --out runs/hard-maze

The image version at a 2-core scale: `--env ImageHardMaze --arch nature-dqn
--population 100 --truncation 10 --sigma 0.005` (see the README).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

GOAL_RADIUS = 10.0


def train(out: Path, algo: str, seed: int, generations: int, extra: list[str]) -> dict:
    folder = out / f"{algo}-seed{seed}"
    cmd = [sys.executable, "-m", "deepga_cli", "train", "--preset", "hard-maze", "--algo", algo, "--seed", str(seed),
           "--generations", str(generations), "--frames", "1e12", "--out", str(folder), "--force", "--quiet",
           "--test-episodes", "0", *extra]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    log = [json.loads(line) for line in (folder / "log.jsonl").read_text().splitlines()]
    best = max(log, key=lambda r: r["best_score"])
    first = next((r["generation"] for r in log if r["elite_score"] > -GOAL_RADIUS), None)
    return {"algo": algo, "seed": seed, "distance": -best["best_score"], "solved_at": first,
            "final_elite_xy": log[-1].get("elite_behavior"), "wall_s": round(time.perf_counter() - t0, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--generations", type=int, default=250)
    ap.add_argument("--out", type=Path, default=Path("runs/hard-maze"))
    ap.add_argument("--algos", default="ns,ga")
    ap.add_argument("--summary-only", action="store_true", help="Summarise the results files in --out, train nothing.")
    args, extra = ap.parse_known_args()
    args.out.mkdir(parents=True, exist_ok=True)
    results = []
    if args.summary_only:
        results = [json.loads(line) for f in sorted(args.out.glob("*.jsonl")) for line in f.read_text().splitlines()]
    for algo in ([] if args.summary_only else args.algos.split(",")):
        for seed in range(args.runs):
            r = train(args.out, algo, seed, args.generations, extra)
            results.append(r)
            print(json.dumps(r), flush=True)
            with open(args.out / f"results-{algo}.jsonl", "a") as f:
                f.write(json.dumps(r) + "\n")
    print()
    for algo in args.algos.split(","):
        rs = [r for r in results if r["algo"] == algo]
        solved = [r for r in rs if r["distance"] < GOAL_RADIUS]
        dists = sorted(round(r["distance"], 1) for r in rs)
        print(f"{algo}: {len(solved)}/{len(rs)} runs reached the goal (distance < {GOAL_RADIUS:g});"
              f" best distances {dists}")


if __name__ == "__main__":
    main()
