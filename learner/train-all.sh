#!/usr/bin/env bash
# Trains every variant and objective the tables need (resumable with --resume: a file that
# exists is continued, or kept if finished). `--fresh` retrains all nine: it builds first (the
# binary embeds the PT file), then removes the old files. The `w` files start from the hand-set
# weights; `w_b` and `w_b^t` start from the `w` file of their objective, expanded to their
# layout (coarse to fine: 90 and 1 890 parameters learned from 1 223 demonstrations), so they
# run after it. Their B+M+J+I runs skip the max-margin pre-training, which their start had.
# Every file with a row planned by both stages (B+M+J, B+M+J+I) serves the epoch that is best on
# validation planned by both stages (`--select joint`; B+M+J+I files always are): that is how the
# service plans with it. The B+M rows with no B+M+J row (human as target) and PT, never refined,
# are selected by the behaviour stage.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p learner
if [[ "${1:-}" == "--fresh" ]]; then
    rm -f learner/weights/ngsim-*.json
fi
t() { echo "=== $* $(date -u +%H:%M:%S)"; ./target/release/planner-learner train --epochs 6 --resume "$@"; }
w=learner/weights
t --variant w --objective bm --select joint --out learner/weights/ngsim-w-bm.json
t --variant w --objective bm --target human --out learner/weights/ngsim-w-bm-human.json
t --variant w --objective bm --refined-violator false --select joint --out learner/weights/ngsim-w-bm-lattice.json
t --variant w --objective bmi --pretrain 3 --out learner/weights/ngsim-w-bmi.json
# PT is never refined: its hinge holds the target below the lattice alone.
t --variant w --objective bm --path-only --refined-violator false --out learner/weights/ngsim-pt-bm.json
t --variant wb --objective bm --select joint --init $w/ngsim-w-bm.json --out $w/ngsim-wb-bm.json
t --variant wbt --objective bm --select joint --init $w/ngsim-w-bm.json --out $w/ngsim-wbt-bm.json
t --variant wb --objective bmi --pretrain 0 --init $w/ngsim-w-bmi.json --out $w/ngsim-wb-bmi.json
t --variant wbt --objective bmi --pretrain 0 --init $w/ngsim-w-bmi.json --out $w/ngsim-wbt-bmi.json
echo "=== done $(date -u +%H:%M:%S)"
