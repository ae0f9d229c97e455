#!/usr/bin/env bash
# The paper's random search baseline: every generation 1,000 fresh initialisations,
# elites chosen exactly as in the GA, the same 1B game-frame budget.
set -euo pipefail
game=${1:-Frostbite}
seed=${2:-0}
deepga train --preset atari --algo rs --env "$game" --frames 1e9 --seed "$seed" --out "runs/$game-rs-1b-seed$seed"
