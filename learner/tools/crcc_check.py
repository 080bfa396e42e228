#!/usr/bin/env python3
"""Replay `planner-learner eval --plans` through CommonRoad's own collision checker.

The learner's overlap figures (Table II) come from the planner's own rectangle test against the
obstacles the importer put in each snapshot. This script checks the same plans independently:
it reads the original CommonRoad files with commonroad-io, builds CommonRoad's collision checker
(commonroad-drivability-checker's pycrcc) from every dynamic obstacle of the file but the ego
vehicle itself, whatever the snapshot kept, and tests the plan's footprint (an oriented
rectangle of the ego's size at each recorded pose) at each 0.1 s step. It prints both verdicts
at 1, 2 and 3 s and every episode where they differ.

    pip install commonroad-drivability-checker==2025.4.0 commonroad-io==2024.3
    planner-learner eval --weights W --joint --plans plans.json
    python3 learner/tools/crcc_check.py plans.json [--data data/ngsim] [--json out.json]
    python3 learner/tools/crcc_check.py --table out1.json out2.json ...   (a Markdown table of --json outputs)

Exit status 0 when the two agree on every episode at every horizon, 1 when they differ, 2 for bad
input.
"""

import argparse
import gzip
import json
import re
import sys
import tempfile
from pathlib import Path

STEP_S = 0.1


def load_scenario(data: Path, name: str):
    """The scenario `name` of `data` (`NAME.xml` or `NAME.xml.gz`)."""
    from commonroad.common.file_reader import CommonRoadFileReader

    plain = data / f"{name}.xml"
    if plain.exists():
        return CommonRoadFileReader(str(plain)).open()[0]
    packed = data / f"{name}.xml.gz"
    if not packed.exists():
        raise FileNotFoundError(f"{plain} (or .gz)")
    with tempfile.NamedTemporaryFile(suffix=".xml") as tmp:
        tmp.write(gzip.decompress(packed.read_bytes()))
        tmp.flush()
        return CommonRoadFileReader(tmp.name).open()[0]


def obstacle_objects(scenario):
    """Each dynamic obstacle's time-variant collision object, by id."""
    from commonroad_dc.collision.collision_detection.pycrcc_collision_dispatch import create_collision_object

    return {o.obstacle_id: create_collision_object(o) for o in scenario.dynamic_obstacles}


def first_hit(objects, ego_id: int, time_step: int, length: float, width: float, poses):
    """The first step (0 = now) at which the footprint collides with another road user, and whom."""
    import commonroad_dc.pycrcc as pycrcc

    checker = pycrcc.CollisionChecker()
    ids = []
    for oid, obj in objects.items():
        if oid != ego_id:
            checker.add_collision_object(obj)
            ids.append(oid)
    for k, (x, y, theta) in enumerate(poses):
        rect = pycrcc.RectOBB(length / 2.0, width / 2.0, theta, x, y)
        at = checker.time_slice(time_step + k)
        if at.collide(rect):
            whom = [ids[i] for i, o in enumerate(checker.obstacles()) if o.obstacle_at_time(time_step + k) is not None
                    and o.obstacle_at_time(time_step + k).collide(rect)]
            return k, whom
    return None, []


def table(paths) -> int:
    """One Markdown row per --json output: episodes, overlaps by CommonRoad's checker and by the
    learner's own test at each horizon, and how many episodes' verdicts differ."""
    print("| method | plans | episodes | CommonRoad 1 / 2 / 3 s | learner 1 / 2 / 3 s | verdicts differ |")
    print("|---|---|---|---|---|---|")
    for p in paths:
        try:
            d = json.loads(Path(p).read_text())
            rows, seconds = d["episodes"], d["seconds"]
        except (OSError, ValueError, KeyError) as e:
            print(f"crcc_check: {p}: {e}", file=sys.stderr)
            return 2
        n = max(len(rows), 1)
        pct = lambda key: " / ".join(f"{100.0 * sum(r[key][i] for r in rows) / n:.1f}" for i in range(len(seconds)))
        ours = pct("ours") if all(r["ours"] is not None for r in rows) else "-"
        differ = sum(1 for r in rows if r["ours"] is not None and r["ours"] != r["crcc"])
        print(f"| {d['method']} | {Path(d['source']).stem} | {len(rows)} | {pct('crcc')} | {ours} | {differ} |")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("plans", type=Path, nargs="?", help="the file `planner-learner eval --plans` wrote")
    ap.add_argument("--table", type=Path, nargs="+", help="print a Markdown table of these --json outputs and stop")
    ap.add_argument("--data", type=Path, default=Path("data/ngsim"), help="the directory of the CommonRoad files")
    ap.add_argument("--which", choices=["plan", "human"], default="plan", help="check the plans or the humans")
    ap.add_argument("--json", type=Path, help="write the per-episode verdicts here")
    args = ap.parse_args()
    if args.table:
        return table(args.table)
    if args.plans is None:
        ap.error("a plans file, or --table")

    try:
        doc = json.loads(args.plans.read_text())
        episodes = doc["episodes"]
        seconds = doc["seconds"]
    except (OSError, ValueError, KeyError) as e:
        print(f"crcc_check: {args.plans}: {e}", file=sys.stderr)
        return 2

    scenarios = {}
    rows = []
    for ep in episodes:
        name = ep["episode"]
        m = re.fullmatch(r"(.+)/vehicle-(\d+)(?:@\d+)?", name)
        if m is None:
            print(f"crcc_check: episode `{name}` is not FILE/vehicle-ID[@STEP]", file=sys.stderr)
            return 2
        file, ego_id = m.group(1), int(m.group(2))
        if file not in scenarios:
            try:
                scenarios[file] = obstacle_objects(load_scenario(args.data, file))
            except (OSError, ValueError) as e:
                print(f"crcc_check: {e}", file=sys.stderr)
                return 2
        objects = scenarios[file]
        if ego_id not in objects:
            print(f"crcc_check: {name}: vehicle {ego_id} is not in {file}", file=sys.stderr)
            return 2
        poses = ep[args.which]
        if poses is None:
            continue
        k, whom = first_hit(objects, ego_id, ep["time_step"], ep["length"], ep["width"], poses)
        theirs = [k is not None and k <= round(t / STEP_S) for t in seconds]
        ours = ep["overlap"] if args.which == "plan" else None
        rows.append({"episode": name, "first_step": k, "with": whom, "crcc": theirs, "ours": ours})

    n = len(rows)
    print(f"{doc.get('method', '?')}: {n} episodes ({args.which}), CommonRoad's collision checker")
    for i, t in enumerate(seconds):
        theirs = sum(r["crcc"][i] for r in rows)
        line = f"  within {t:.0f} s: {theirs} ({100.0 * theirs / max(n, 1):.1f} %)"
        if args.which == "plan":
            ours = sum(r["ours"][i] for r in rows)
            line += f"; the learner's own test: {ours} ({100.0 * ours / max(n, 1):.1f} %)"
        print(line)
    differ = [r for r in rows if r["ours"] is not None and r["ours"] != r["crcc"]]
    for r in rows:
        if r["first_step"] is not None or r in differ:
            mark = "DIFFERS" if r in differ else "agrees"
            at = "-" if r["first_step"] is None else f"{r['first_step'] * STEP_S:.1f} s"
            print(f"  {r['episode']}: first contact {at} with {r['with']} ({mark}; ours {r['ours']})")
    if args.json:
        out = {"method": doc.get("method"), "which": args.which, "source": str(args.plans), "seconds": seconds,
               "episodes": rows}
        args.json.write_text(json.dumps(out, indent=1))
    if args.which == "plan":
        print(f"  verdicts differ in {len(differ)} of {n} episodes")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
