#!/usr/bin/env python3
"""Markdown tables from the testbed runs under OUT (deploy/testbed/matrix.sh).

Overall per run (the edge's report and the agents' drop counters), per
phase (tasks by creation time, cut at the schedule's step times), and the
paired comparison of the trunk cut: closed − open loop per repeat, with a
Student t 95 % interval over the repeats.
"""
import json
import math
import pathlib
import re
import statistics
import sys

out = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "out/testbed")
runs = {p.parent.name: json.loads(p.read_text()) for p in sorted(out.glob("*/testbed.json"))}
if not runs:
    sys.exit(f"no */testbed.json under {out}: run deploy/testbed/matrix.sh first")

# Two-sided 95 % Student t quantiles by degrees of freedom.
T95 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262}


def dropped(r, reason):
    return sum(a.get("dropped", {}).get(reason, 0) for a in r["agents"].values())


def agents(r, key):
    return sum(a.get(key, 0) for a in r["agents"].values())


def fmt(x, d=1):
    return "–" if x is None else f"{x:.{d}f}"


def interval(xs):
    """Mean and 95 % half-width (None with fewer than two values)."""
    m = statistics.mean(xs)
    if len(xs) < 2:
        return m, None
    return m, T95.get(len(xs) - 1, 1.96) * statistics.stdev(xs) / math.sqrt(len(xs))


print("| run | generated | delivered | accomplished | share of generated | p90 / p99 arrival (ms) | late at edge | dropped expired / hopeless / expired in flight | bytes sent, all hops (MB) | level changes |")
print("|---|---|---|---|---|---|---|---|---|---|")
for name, r in runs.items():
    o = r["report"]["overall"]
    g = agents(r, "generated")
    lat = r["report"]["arrival_latency"]
    print(
        f"| {name} | {g} | {o['delivered']} | {o['accomplished']} | "
        f"{100 * o['accomplished'] / max(g, 1):.1f} % | {fmt(lat['p90_ms'])} / {fmt(lat['p99_ms'])} | {o['expired']} | "
        f"{dropped(r, 'expired')} / {dropped(r, 'hopeless')} / {dropped(r, 'expired_in_flight')} | "
        f"{agents(r, 'bytes_sent') / 1e6:.1f} | {len(r.get('level_changes', []))} |"
    )
print()
print("Per phase (tasks by creation time; the schedule's step times cut the run):")
print()
print("| run | phase (s) | delivered | on time | accomplished | accomplished/s | p95 arrival (ms) | accuracy sd (points) | level changes (/min) |")
print("|---|---|---|---|---|---|---|---|---|")
for name, r in runs.items():
    if not (name.startswith("cut") or name.startswith("steady")):
        continue
    for p in r["phases"]:
        print(
            f"| {name} | {p['from_s']:.0f}–{p['to_s']:.0f} | {p['delivered']} | {p['on_time']} | "
            f"{p['accomplished']} | {p['accomplished_per_s']:.2f} | {fmt(p['p95_arrival_ms'])} | "
            f"{fmt(p['accuracy_sd_points'])} | {p['level_changes']} ({p['level_changes_per_min']:.1f}) |"
        )

# Paired: cut-closed-R against cut-open-R, phase by phase.
pairs = sorted(
    int(m.group(1))
    for n in runs
    if (m := re.fullmatch(r"cut-open-(\d+)", n)) and f"cut-closed-{m.group(1)}" in runs
)
if pairs:
    print()
    print(f"Trunk cut, closed − open loop, paired by repeat (n = {len(pairs)} pairs; 95 % t interval):")
    print()
    print("| phase | open accomplished/s | closed accomplished/s | closed − open | closed / open | closed p95 arrival (ms) | closed accuracy sd (points) |")
    print("|---|---|---|---|---|---|---|")
    for k, label in enumerate(["before (0–10 s)", "cut (10–70 s)", "restored (70 s–end)"]):
        o = [runs[f"cut-open-{r}"]["phases"][k]["accomplished_per_s"] for r in pairs]
        c = [runs[f"cut-closed-{r}"]["phases"][k]["accomplished_per_s"] for r in pairs]
        d = [b - a for a, b in zip(o, c)]
        m, h = interval(d)
        ratio = statistics.mean(c) / statistics.mean(o) if statistics.mean(o) > 0 else float("inf")
        p95 = [runs[f"cut-closed-{r}"]["phases"][k]["p95_arrival_ms"] for r in pairs]
        sd = [runs[f"cut-closed-{r}"]["phases"][k]["accuracy_sd_points"] for r in pairs]
        p95 = [x for x in p95 if x is not None]
        sd = [x for x in sd if x is not None]
        print(
            f"| {label} | {statistics.mean(o):.2f} | {statistics.mean(c):.2f} | "
            f"{m:+.2f} ± {fmt(h, 2)} | {ratio:.2f}× | {fmt(max(p95) if p95 else None, 0)} (worst) | "
            f"{fmt(statistics.mean(sd) if sd else None)} |"
        )
