#!/usr/bin/env bash
# Trains every variant and objective the tables need (resumable with --resume: a file that
# exists is continued, or kept if finished). `--fresh` retrains all nine from the hand-set
# weights: it builds first (the binary embeds the PT file), then removes the old files.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p learner
if [[ "${1:-}" == "--fresh" ]]; then
    rm -f learner/weights/ngsim-*.json
fi
t() { echo "=== $* $(date -u +%H:%M:%S)"; ./target/release/planner-learner train --epochs 6 --pretrain 3 --resume "$@"; }
t --variant w --objective bm --out learner/weights/ngsim-w-bm.json
t --variant w --objective bm --target human --out learner/weights/ngsim-w-bm-human.json
t --variant w --objective bm --refined-violator false --out learner/weights/ngsim-w-bm-lattice.json
t --variant w --objective bmi --out learner/weights/ngsim-w-bmi.json
# PT is never refined: its hinge holds the target below the lattice alone.
t --variant w --objective bm --path-only --refined-violator false --out learner/weights/ngsim-pt-bm.json
t --variant wb --objective bm --out learner/weights/ngsim-wb-bm.json
t --variant wbt --objective bm --out learner/weights/ngsim-wbt-bm.json
t --variant wb --objective bmi --out learner/weights/ngsim-wb-bmi.json
t --variant wbt --objective bmi --out learner/weights/ngsim-wbt-bmi.json
echo "=== done $(date -u +%H:%M:%S)"
