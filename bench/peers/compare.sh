#!/usr/bin/env bash
# Our behaviour stage against frenetix 0.4.0 and fiss-planner 1.0.0 on the same workload
# (common.py), on this machine, in one run: ours, then the peers, then ours again (to bracket
# drift from other load). Prints a markdown table; JSON goes to $OUT (default out/peers).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
venv=${PEERS_VENV:-$HOME/.cache/peers-venv}
reps=${REPS:-300}
out=${OUT:-$root/out/peers}
mkdir -p "$out"
if ! "$venv/bin/python" -c "import frenetix, fiss_planner, commonroad_dc.pycrcc" 2>/dev/null; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q frenetix==0.4.0 fiss-planner==1.0.0 commonroad-drivability-checker==2025.4.0
fi
cargo build --release -q -p bench --manifest-path "$root/Cargo.toml"
"$root/target/release/bench" behaviour --workload peer --reps "$reps" --json "$out/ours_1.json"
(cd "$here" && "$venv/bin/python" bench_frenetix.py --reps "$reps" --json "$out/frenetix.json")
(cd "$here" && "$venv/bin/python" bench_fiss.py --reps "$reps" --json "$out/fiss.json")
"$root/target/release/bench" behaviour --workload peer --reps "$reps" --json "$out/ours_2.json"
python3 "$here/table.py" "$out"
