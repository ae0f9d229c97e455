"""The paper's Hard Maze finding, measured: GA-NS reaches the goal, the reward-only GA is trapped.

Trains `--runs` seeds of each algorithm with one budget through the real CLI
(`deepga train --preset PRESET`), then counts the runs whose best individual
ended within the goal radius (distance < 10; every generation's elite is its
highest-reward, i.e. closest, individual, so a run reaches the goal iff its
best_score > -10) and prints the final distances. For runs that never reach
the goal it also says how far along the one way round any offspring got
(`REGIONS`, from `behaviors/`): on the Image Hard Maze at a 2-core scale
GA-NS reaches the goal in some runs only (2 of 5 seeds, README), and that is
where the others still differ from the GA.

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

from deepga_cli.envs.maze import GOAL_RADIUS
from deepga_cli.envs.maze.route import REGIONS
from deepga_cli.reporting.maze_progress import NORTH, TOP, exploration

DEFAULT_GENERATIONS = {"hard-maze": 250}  # other presets stop at their own `generations`


def explored(folder: Path) -> dict:
    """Where the run's offspring ended along the way round (`exploration`), as the results file keeps it."""
    e = exploration(folder)
    return {"furthest_region": e.furthest, "furthest_at": e.first[e.furthest], "last_regions": list(e.last),
            "ends_per_region": list(e.ends), "first_per_region": list(e.first), "top_west_x": e.top_west_x,
            "top_closest": e.top_closest, "top_closest_xy": e.top_closest_xy}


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
    best = max(log, key=lambda r: r["best_score"])
    first = next((r["generation"] for r in log if r["elite_score"] > -GOAL_RADIUS), None)
    return {"algo": algo, "seed": seed, "distance": -best["best_score"], "solved_at": first,
            "best_xy": best.get("elite_behavior"), **explored(folder),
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
                folder = args.out / f"{r['algo']}-seed{r['seed']}"
                if (folder / "behaviors").is_dir():  # recount: results files of older versions lack some figures
                    r |= explored(folder)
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
        past = [r for r in rs if r.get("furthest_region", 0) >= NORTH]
        print(f"{algo}: {len(solved)}/{len(rs)} runs reached the goal (distance < {GOAL_RADIUS:g}),"
              f" {len(past)}/{len(rs)} had an offspring end past the middle corridor; best distances {dists}")
        for r in rs:
            if "last_regions" not in r:
                continue
            line = f"  seed {r['seed']}: furthest {REGIONS[r['furthest_region']]!r} (generation {r['furthest_at']})"
            if "ends_per_region" in r:
                first_top = r["first_per_region"][TOP]
                line += f"; {sum(r['ends_per_region'][NORTH:]):,} end positions past the middle corridor"
                line += f", {sum(r['ends_per_region'][TOP:]):,} in the top corridor or beyond"
                if first_top is not None:
                    x, y = r["top_closest_xy"]
                    line += (f" (first at generation {first_top}, westernmost x = {r['top_west_x']:.0f},"
                             f" closest {r['top_closest']:.1f} from the goal at ({x:.0f}, {y:.0f}))")
            print(line + f"; last generation's offspring per region {r['last_regions']}")


if __name__ == "__main__":
    main()
