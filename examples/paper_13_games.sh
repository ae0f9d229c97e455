#!/usr/bin/env bash
# All 13 games of the paper x 5 seeds, GA and random search (a cluster's worth of work).
set -euo pipefail
here=$(dirname "$0")
for game in Amidar Assault Asterix Asteroids Atlantis Enduro Frostbite Gravitar Kangaroo Seaquest Skiing Venture Zaxxon; do
  for seed in 0 1 2 3 4; do
    "$here/atari_ga_1b.sh" "$game" "$seed"
    "$here/atari_random_search_1b.sh" "$game" "$seed"
  done
done
