#!/usr/bin/python3
"""The declared selection rule of docs/results/mtc-conflict-v4/README.md.

  candidates: select_snapshot.py candidates EVENTS.csv SNAPSHOT_DIR [--min-updates N]
      EVENTS.csv is `mtc events JOB` of the run; prints the paths of the
      snapshots to validate: those whose periodic held-out evaluation has
      collisions per 1000 at most TL's, the 4 with the highest throughput
      (all if fewer; if none, the 4 with the fewest collisions).
  choose:     select_snapshot.py choose SELECT.csv
      SELECT.csv is deploy/validate_snapshots.sh's `mtc results --format csv`;
      prints the chosen snapshot and why: among the candidates beating TL on
      throughput, wait and collisions, the fewest collisions (ties: higher
      throughput); else the fewest collisions among those at most TL's, by
      throughput; else the fewest collisions.
"""

import csv
import os
import re
import sys

EVAL = re.compile(r"periodic evaluation at (\d+) updates: throughput ([\d.]+) e-3, wait ([\d.]+) s, "
                  r"collisions ([\d.]+) /1000 \(TL ([\d.]+) e-3, ([\d.]+) s, ([\d.]+) /1000\)")


def candidates(events, snapshot_dir, min_updates=0):
    rows = []
    with open(events) as f:
        for r in csv.DictReader(f):
            m = EVAL.search(r["message"])
            if not m:
                continue
            u, thr, wait, col, tthr, twait, tcol = m.groups()
            u = int(u)
            path = os.path.join(snapshot_dir, f"policy-{u:010d}.pb")
            if u < min_updates or not os.path.exists(path):
                continue
            rows.append(dict(updates=u, thr=float(thr), wait=float(wait), col=float(col),
                             tl_col=float(tcol), path=path))
    safe = [r for r in rows if r["col"] <= r["tl_col"]]
    if safe:
        picked = sorted(safe, key=lambda r: -r["thr"])[:4]
    else:
        picked = sorted(rows, key=lambda r: r["col"])[:4]
    for r in rows:
        mark = "*" if r in picked else " "
        print(f"# {mark} {r['updates']:>8} thr {r['thr']:6.2f} wait {r['wait']:6.2f} "
              f"coll {r['col']:5.1f} (TL coll {r['tl_col']:.1f})", file=sys.stderr)
    return [r["path"] for r in sorted(picked, key=lambda r: r["updates"])]


def choose(select_csv):
    rows = {}
    with open(select_csv) as f:
        for r in csv.DictReader(f):
            if r["subset"] == "all":
                rows[r["method"]] = dict(thr=float(r["throughput_e3"]), wait=float(r["avg_wait_s"]),
                                         col=float(r["collisions_per_1000"]))
    tl = rows.pop("tl")
    beats = {m: v for m, v in rows.items()
             if v["thr"] > tl["thr"] and v["wait"] < tl["wait"] and v["col"] <= tl["col"]}
    safe = {m: v for m, v in rows.items() if v["col"] <= tl["col"]}
    fewest = lambda pool: min(pool, key=lambda m: (pool[m]["col"], -pool[m]["thr"]))
    if beats:
        why, best = "beats TL on all three; the fewest collisions", fewest(beats)
    elif safe:
        why, best = "at most TL's collisions; the highest throughput", max(safe, key=lambda m: safe[m]["thr"])
    else:
        why, best = "none as safe as TL; the fewest collisions", fewest(rows)
    for m, v in sorted(rows.items()):
        print(f"# {'*' if m == best else ' '} {os.path.basename(m)}: thr {v['thr']:.2f} wait "
              f"{v['wait']:.2f} coll {v['col']:.1f}", file=sys.stderr)
    print(f"# TL: thr {tl['thr']:.2f} wait {tl['wait']:.2f} coll {tl['col']:.1f}", file=sys.stderr)
    print(f"# rule: {why}", file=sys.stderr)
    return best


if __name__ == "__main__":
    if len(sys.argv) >= 4 and sys.argv[1] == "candidates":
        mu = int(sys.argv[sys.argv.index("--min-updates") + 1]) if "--min-updates" in sys.argv else 0
        print("\n".join(candidates(sys.argv[2], sys.argv[3], mu)))
    elif len(sys.argv) == 3 and sys.argv[1] == "choose":
        print(choose(sys.argv[2]))
    else:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
