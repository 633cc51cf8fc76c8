#!/usr/bin/env python3
"""Means over seeds of saved plans, as the side-by-side table in
docs/planning.md prints them.

    deploy/plan-means.py out/cmp

reads OUT/<uavs>-<targets>-<seed>/<planner>.json (written by `a2uav-edge
plan --planner P ... --out OUT/<uavs>-<targets>-<seed>`) and prints one
Markdown row per size and planner: mean covered targets, targets declared
overloaded, UAVs used, links into σ, expected accomplished tasks/s, and
the median plan time (ms).
"""
import json
import statistics
import sys
from collections import defaultdict
from pathlib import Path

NAMES = {"greedy": "greedy (printed)"}


def main(root: Path) -> None:
    rows = defaultdict(list)
    for d in sorted(root.iterdir()):
        try:
            uavs, targets, _seed = (int(x) for x in d.name.split("-"))
        except ValueError:
            continue
        for f in sorted(d.glob("*.json")):
            plan = json.loads(f.read_text())
            if "predictions" not in plan:
                continue
            rows[(uavs, targets, f.stem)].append(plan)
    if not rows:
        sys.exit(f"{root}: no <uavs>-<targets>-<seed>/<planner>.json plans; run `a2uav-edge plan` first")
    order = {"greedy": 0, "greedy-archive": 1}
    print("| UAVs × targets | planner | covered | overloaded | UAVs used | σ links "
          "| expected accomplished (tasks/s) | plan time (ms) |")
    print("|---|---|---|---|---|---|---|---|")
    for (u, t, p) in sorted(rows, key=lambda k: (k[0], k[1], order.get(k[2], 2), k[2])):
        ps = rows[(u, t, p)]
        mean = lambda xs: sum(xs) / len(xs)
        covered = mean([sum(x["covered"] for x in f["predictions"]) for f in ps])
        over = mean([sum(x["covered"] and x["overloaded"] for x in f["predictions"]) for f in ps])
        used = mean([sum(v["role"] != "idle" for v in f["uavs"]) for f in ps])
        sigma = mean([sum(v.get("next_hop") == "edge" for v in f["uavs"]) for f in ps])
        exp = mean([f["expected_accomplished_per_s"] for f in ps])
        ms = statistics.median(f["plan_time_ms"] for f in ps)
        print(f"| {u} × {t} | {NAMES.get(p, p)} | {covered:.1f} | {over:.1f} | {used:.1f} "
              f"| {sigma:.1f} | {exp:.2f} | {ms:.2f} |")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(Path(sys.argv[1]))
