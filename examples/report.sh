#!/usr/bin/env bash
# GA against random search on Frostbite, the paper's way (Sec. 4.2, SI Fig. "GA and RS across
# generations"): several short runs per algorithm, their learning curves (median over runs with a
# 95% bootstrap band) and the result tables (medians, head-to-head, Wilcoxon rank-sum p-values).
# Each quickstart run takes a few minutes on a laptop; 3 seeds x 2 algorithms is about half an hour,
# plus the 200 test episodes per run (EVAL_EPISODES=0 skips them).
set -euo pipefail
SEEDS=(1 2 3)
EVAL_EPISODES=${EVAL_EPISODES:-200}
for algo in ga rs; do
    for seed in "${SEEDS[@]}"; do
        out="runs/report/frostbite-$algo-seed$seed"
        deepga train --preset quickstart --algo "$algo" --seed "$seed" --out "$out" --force --quiet
        # The paper's final score: the best elite's mean over 200 test episodes. Without eval.json,
        # `deepga report` uses the quickstart's 8 test episodes (test.json), else the log's best_score.
        if [ "$EVAL_EPISODES" -gt 0 ]; then
            deepga eval "$out/best.dga" --episodes "$EVAL_EPISODES" --json > "$out/eval.json"
        fi
    done
done
deepga plot runs/report/* -o curves.png --svg   # curves.png and curves.svg
deepga report runs/report/* --markdown
