#!/usr/bin/env bash
# Every method's plans on the given splits, checked with CommonRoad's own collision checker
# beside the learner's test (learner/tools/crcc_check.py), and one Markdown table of the lot.
#   learner/tools/crcc-all.sh OUT_DIR [SPLIT...]     (default splits: test)
# Needs: pip install commonroad-drivability-checker==2025.4.0 commonroad-io==2024.3
# (PYTHON names the interpreter that has them; default python3). ONLY=REGEX keeps the runs
# whose name (human, cv, acc, pt, hand-b, hand-bj, w-bmi-bj, ...) matches.
set -euo pipefail
out=${1:?usage: crcc-all.sh OUT_DIR [SPLIT...]}
shift
splits=("${@:-test}")
py=${PYTHON:-python3}
here=$(cd "$(dirname "$0")/../.." && pwd)
cd "$here"
cargo build --release -q -p learner
eval=./target/release/planner-learner
mkdir -p "$out"
results=()
run() { # NAME SPLIT eval-args...
  local name=$1 split=$2
  shift 2
  [[ -z "${ONLY:-}" || "$name" =~ ^(${ONLY})$ ]] || return 0
  "$eval" eval --split "$split" --plans "$out/$name-$split.plans.json" "$@" >"$out/$name-$split.eval.txt" 2>&1
  local rc=0
  "$py" learner/tools/crcc_check.py "$out/$name-$split.plans.json" --json "$out/$name-$split.crcc.json" \
    >"$out/$name-$split.crcc.txt" || rc=$?
  # 1 = the verdicts differ somewhere (in the table); anything else is a failure.
  [ "$rc" -le 1 ] || { cat "$out/$name-$split.crcc.txt"; exit "$rc"; }
  results+=("$out/$name-$split.crcc.json")
}
w=learner/weights
for s in "${splits[@]}"; do
  run human "$s" --baseline human
  run cv "$s" --baseline cv
  run acc "$s" --baseline acc
  run pt "$s" --baseline pt
  run hand-b "$s"
  run hand-bj "$s" --joint
  for v in w wb wbt; do
    for o in bm bmi; do
      [ -f "$w/ngsim-$v-$o.json" ] || continue
      run "$v-$o-b" "$s" --weights "$w/ngsim-$v-$o.json"
      run "$v-$o-bj" "$s" --weights "$w/ngsim-$v-$o.json" --joint
    done
  done
done
"$py" learner/tools/crcc_check.py --table "${results[@]}" | tee "$out/table.md"
