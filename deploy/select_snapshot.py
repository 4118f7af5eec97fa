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
      throughput; else the fewest collisions. A row with failed episodes
      (episodes < episodes_total) or without those columns is refused: a
      snapshot is chosen only on complete validation rows.
  choose-subsets: select_snapshot.py choose-subsets SELECT.csv [--max-rv 1.0]
      the rule of docs/results/mtc-shield-v5/README.md (issue 25): eligible
      are the candidates with collisions per 1000 below TL's on the
      intersection AND the roundabout subset and RV-involved collisions per
      1000 at most --max-rv on the whole set; among them the highest
      throughput on the whole set (ties within 0.1: the lower wait); none
      eligible: the fewest collisions per 1000 on the whole set, said so.
      Partial rows are refused as for `choose`.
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


class PartialRows(ValueError):
    """SELECT.csv holds rows that are not complete validations."""


def read_rows(select_csv, need=()):
    """{method: {subset: row}} of complete rows; PartialRows otherwise."""
    rows = {}
    with open(select_csv) as f:
        reader = csv.DictReader(f)
        missing = {"episodes", "episodes_total", *need} - set(reader.fieldnames or [])
        if missing:
            raise PartialRows(f"{select_csv}: no column {', '.join(sorted(missing))} (made by an "
                              "older mtc?)")
        partial = []
        for r in reader:
            if int(r["episodes"]) != int(r["episodes_total"]) or int(r["episodes"]) == 0:
                partial.append(f"{os.path.basename(r['method'])} {r['subset']}: "
                               f"{r['episodes']}/{r['episodes_total']} episodes")
            rows.setdefault(r["method"], {})[r["subset"]] = r
        if partial:
            raise PartialRows(f"{select_csv}: partial validation rows (failed episodes): "
                              + "; ".join(partial))
    return rows


def choose_subsets(select_csv, max_rv=1.0):
    rows = read_rows(select_csv, need=("rv_collisions_per_1000",))
    if "tl" not in rows:
        raise PartialRows(f"{select_csv}: no tl rows to compare with")
    tl = rows.pop("tl")
    f = lambda r, k: float(r[k])
    subsets = ("intersection", "roundabout")
    for m, by in rows.items():
        for s in ("all",) + subsets:
            if s not in by or s not in tl:
                raise PartialRows(f"{select_csv}: {os.path.basename(m)} or tl has no {s} row")
    eligible = [m for m, by in rows.items()
                if all(f(by[s], "collisions_per_1000") < f(tl[s], "collisions_per_1000")
                       for s in subsets)
                and f(by["all"], "rv_collisions_per_1000") <= max_rv]
    if eligible:
        top = max(f(rows[m]["all"], "throughput_e3") for m in eligible)
        near = [m for m in eligible if f(rows[m]["all"], "throughput_e3") >= top - 0.1]
        best = min(near, key=lambda m: f(rows[m]["all"], "avg_wait_s"))
        why = "eligible (below TL's collisions on both subsets, RV-involved <= %g); the highest throughput" % max_rv
    else:
        best = min(rows, key=lambda m: f(rows[m]["all"], "collisions_per_1000"))
        why = "NONE eligible: the rule is not met; the fewest collisions per 1000"
    for m, by in sorted(rows.items()):
        cells = "  ".join(f"{s[:3]} thr {f(by[s], 'throughput_e3'):.2f} wait {f(by[s], 'avg_wait_s'):.2f} "
                          f"coll {f(by[s], 'collisions_per_1000'):.2f} rv {f(by[s], 'rv_collisions_per_1000'):.2f}"
                          for s in ("all",) + subsets)
        print(f"# {'*' if m == best else ' '}{'e' if m in eligible else ' '} {os.path.basename(m)}: {cells}",
              file=sys.stderr)
    cells = "  ".join(f"{s[:3]} thr {f(tl[s], 'throughput_e3'):.2f} wait {f(tl[s], 'avg_wait_s'):.2f} "
                      f"coll {f(tl[s], 'collisions_per_1000'):.2f}" for s in ("all",) + subsets)
    print(f"#    TL: {cells}", file=sys.stderr)
    print(f"# rule: {why}", file=sys.stderr)
    return best


def choose(select_csv):
    rows = {}
    with open(select_csv) as f:
        reader = csv.DictReader(f)
        missing = {"episodes", "episodes_total"} - set(reader.fieldnames or [])
        if missing:
            raise PartialRows(f"{select_csv}: no column {', '.join(sorted(missing))} (made by an "
                              "older mtc?): cannot tell complete rows from partial ones")
        partial = []
        for r in reader:
            if int(r["episodes"]) != int(r["episodes_total"]):
                partial.append(f"{os.path.basename(r['method'])} {r['subset']}: "
                               f"{r['episodes']}/{r['episodes_total']} episodes")
            if r["subset"] == "all":
                rows[r["method"]] = dict(thr=float(r["throughput_e3"]), wait=float(r["avg_wait_s"]),
                                         col=float(r["collisions_per_1000"]))
        if partial:
            raise PartialRows(f"{select_csv}: partial validation rows (failed episodes): "
                              + "; ".join(partial))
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
    elif len(sys.argv) >= 3 and sys.argv[1] == "choose-subsets":
        mr = float(sys.argv[sys.argv.index("--max-rv") + 1]) if "--max-rv" in sys.argv else 1.0
        try:
            print(choose_subsets(sys.argv[2], mr))
        except PartialRows as e:
            print(f"select_snapshot: {e}", file=sys.stderr)
            sys.exit(1)
    elif len(sys.argv) == 3 and sys.argv[1] == "choose":
        try:
            print(choose(sys.argv[2]))
        except PartialRows as e:
            print(f"select_snapshot: {e}", file=sys.stderr)
            sys.exit(1)
    else:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
