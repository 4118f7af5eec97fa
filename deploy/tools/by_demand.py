#!/usr/bin/env python3
"""Per-demand view of an eval job's episodes (`mtc results JOB --format json --per-scenario` on stdin):
mean throughput rate (1e-3), average wait (s) and collisions per 1000 per method,
penetration and demand level (veh/h, the scenario id's last field), as Markdown."""
import collections
import json
import sys

report = json.load(sys.stdin)
report = report.get("report", report)
acc = collections.defaultdict(lambda: [0.0, 0.0, 0.0, 0])


def field(e, snake, camel):
    """The results JSON is snake_case (mtc >= 0.1 with JSON in one convention); older camelCase."""
    return e.get(snake, e.get(camel, 0))


for e in report.get("episodes", []):
    if e.get("failed"):
        continue
    sid = field(e, "scenario_id", "scenarioId")
    demand = int(field(e, "demand_veh_h", "demandVehH") or sid.rsplit("-", 1)[1])
    a = acc[(e["method"], round(e.get("penetration", 0) * 100), demand)]
    a[0] += field(e, "throughput_rate", "throughputRate") * 1e3
    a[1] += field(e, "avg_wait_s", "avgWaitS")
    a[2] += field(e, "collisions_per_1000", "collisionsPer1000")
    a[3] += 1
print("| Method | RV % | veh/h | thr (1e-3) | wait (s) | coll/1000 | episodes |")
print("|---|---:|---:|---:|---:|---:|---:|")
for (m, p, d), (t, w, c, n) in sorted(acc.items(), key=lambda kv: (kv[0][2], kv[0][0], kv[0][1])):
    label = "policy" if m not in ("notl", "tl", "full-throttle", "shielded-full-throttle", "random") else m
    print(f"| {label} | {p} | {d} | {t / n:.2f} | {w / n:.2f} | {c / n:.1f} | {n} |")
