#!/usr/bin/env python3
"""Collisions by kind and by who per method, subset and RV share, from an eval
job's episodes (`mtc results JOB --format csv --per-scenario` on stdin), as
Markdown: sums over the cell's successful episodes (worker/collision_kinds.h),
and the share of collisions with an RV in them."""
import collections
import csv
import sys

KINDS = ["collisions_same_lane", "collisions_junction_foe", "collisions_junction_same_movement",
         "collisions_junction_non_foe", "collisions_unplaced"]
WHO = ["collisions_rv_rv", "collisions_rv_hv", "collisions_hv_hv", "collisions_rv_collider"]

rows = list(csv.DictReader(sys.stdin))
missing = [c for c in KINDS + WHO + ["collisions", "departed"] if rows and c not in rows[0]]
if missing:
    sys.exit(f"collision_kinds.py: the CSV has no column {', '.join(missing)} "
             "(made by an mtc older than issue 25?)")
acc = collections.defaultdict(lambda: collections.Counter())
for r in rows:
    if r.get("failed") == "1":
        continue
    for subset in ("all", r.get("category") or "?"):
        a = acc[(r["method"], round(float(r["penetration"]) * 100), subset)]
        a["episodes"] += 1
        for c in KINDS + WHO + ["collisions", "departed"]:
            a[c] += int(r[c])
order = {"all": 0, "intersection": 1, "roundabout": 2}
print("| Method | RV % | subset | episodes | collisions | same lane | junction foe | same movement "
      "| non-foe | unplaced | RV-RV | RV-HV | HV-HV | RV collider | per 1000 departed |")
print("|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
for (m, p, s), a in sorted(acc.items(), key=lambda kv: (kv[0][0], kv[0][1], order.get(kv[0][2], 9))):
    per = 1000.0 * a["collisions"] / a["departed"] if a["departed"] else 0.0
    print(f"| {m} | {p} | {s} | {a['episodes']} | {a['collisions']} | "
          + " | ".join(str(a[c]) for c in KINDS + WHO) + f" | {per:.2f} |")
print("\nSums over the episodes (kinds and who each sum to the collisions); per 1000 departed: "
      "all collisions of the cell over all its departed vehicles.")
