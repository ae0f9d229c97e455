#!/usr/bin/env bash
# Learning shown at a 2-core scale: the GA on Hopper-v5 with the paper's Humanoid recipe, scaled down.
# The paper's 2x256 tanh MLP (69,635 parameters here), normalized-columns init, inputs normalised by
# statistics of 1,000 random policies, no elite re-evaluation; N = 100 + 1, T = 10, sigma = 0.02.
# About 25 minutes on 2 cores; prints the elite's score per generation, then plots the curve.
set -euo pipefail
OUT=${OUT:-runs/hopper/ga-seed0}
deepga train --env Hopper --arch mlp --init normc --population 100 --truncation 10 --sigma 0.02 \
  --episodes 1 --elite-episodes 0 --obs-norm-policies 1000 --max-episode-frames 1000 \
  --frames "${FRAMES:-3e6}" --seed "${SEED:-0}" --out "$OUT" --test-episodes 10 "$@"
python - "$OUT/log.jsonl" <<'PY'
import json, sys
for r in map(json.loads, open(sys.argv[1])):
    if r["generation"] % 10 == 0 or r["generation"] == 1:
        print(f'generation {r["generation"]:4d}  frames {r["frames"]:>9,}  elite {r["elite_score"]:8.1f}  best {r["best_score"]:8.1f}')
PY
deepga plot "$OUT" -o "$OUT/curve.png"
