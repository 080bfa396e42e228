"""Markdown table of one compare.sh run: medians, p99s and the ratio of each peer to us."""
import json
import os
import sys

out = sys.argv[1]
ours = {}
for f in ("ours_1.json", "ours_2.json"):
    for r in json.load(open(os.path.join(out, f))):
        ours.setdefault(r["threads"], []).append(r)
peers = json.load(open(os.path.join(out, "frenetix.json")))["results"] + json.load(open(os.path.join(out, "fiss.json")))["results"]

print("| planner | threads | median ms | p99 ms | foreign load (cores) | peer median / our median |")
print("|---|---|---|---|---|---|")
for t, rs in sorted(ours.items()):
    for i, r in enumerate(rs):
        print(f"| ours (run {i + 1}, all 30 sub-costs, {r['candidates']} candidates) | {t} | {r['median_ms']:.3f} | {r['p99_ms']:.3f} | - | 1 |")
for p in peers:
    if p.get("mode") == "cold":
        continue
    t = p["threads"]
    mine = max(r["median_ms"] for r in ours.get(t, [{"median_ms": float("nan")}]))
    print(f"| {p['name']} | {t} | {p['median_ms']:.3f} | {p['p99_ms']:.3f} | {p.get('foreign_load_cores', 0):.2f} | {p['median_ms'] / mine:.2f} |")
print()
print("Ratios use the slower of our two runs at the same thread count.")
