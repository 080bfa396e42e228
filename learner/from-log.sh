#!/usr/bin/env bash
# Learning from the service's log against learning from the XML files (learner/README.md, "From
# the service's log"): the train split replayed through a planner-service in shadow mode, then
# `w` B+M trained from that log as train-all.sh trains it, validated on data/ngsim; compare its validation L2 with
# learner/weights/ngsim-w-bm.json's. Work directory: $1 (default out/from-log; 2.2 GB of log).
set -euo pipefail
cd "$(dirname "$0")/.."
R=${1:-out/from-log}
rm -rf "$R" && mkdir -p "$R"
cargo build --release -p service -p client -p learner
printf 'log_total_mb = 8000\n' > "$R/service.toml"
# The train split: every file whose overlap group is neither test (G6) nor validation (G4, G11),
# in name order as the XML loader reads them: a log's drives come out in the order they were
# replayed, and training visits demonstrations in the order it gets them.
mapfile -t FILES < <(awk -F, 'NR > 1 && $6 != "G6" && $6 != "G4" && $6 != "G11" { print "data/ngsim/" $1 ".gz" }' data/ngsim/MANIFEST.csv | sort)
echo "${#FILES[@]} train files"
NAME="from-log-$$"
target/release/planner-service --name "$NAME" --config "$R/service.toml" --state-dir "$R/state" --log-dir "$R/log" --stats-every 3600 2> "$R/service.err" &
SVC=$!
trap 'kill -TERM $SVC 2>/dev/null || true' EXIT
sleep 2
# Exit code 3 (an answer after its budget) still leaves a whole log to learn from.
target/release/planner-client replay --service "$NAME" --scenario "${FILES[@]}" | tee "$R/replay.out" || echo "replay exited with $?"
kill -TERM $SVC && wait $SVC || true
trap - EXIT
grep "log closed" "$R/service.err" || true
target/release/planner-learner train --variant w --objective bm --select joint --epochs 6 --episodes "$R/log" --validate data/ngsim --out "$R/w-bm-log.json"
echo "from the XML files: $(grep -o '"selected_epoch": [0-9]*' learner/weights/ngsim-w-bm.json) (learner/weights/ngsim-w-bm.json; its history has each epoch's validation)"
target/release/planner-learner eval --weights "$R/w-bm-log.json" --split validation
target/release/planner-learner eval --weights learner/weights/ngsim-w-bm.json --split validation
