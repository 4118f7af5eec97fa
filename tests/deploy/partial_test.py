#!/usr/bin/python3
"""Tables and model selection stop on a failed or partial evaluation (issue 26).

deploy/lib.sh's require_complete (used by eval_table3.sh and
validate_snapshots.sh before they write a table) against a stand-in `mtc`
that prints a given state and results CSV; deploy/select_snapshot.py choose
on complete and partial validation rows. Exit 0 when all checks hold.
"""

import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
HEADER = ("method,penetration,subset,throughput_e3,avg_wait_s,collisions_per_1000,episodes,seeds,"
          "throughput_e3_ci95,avg_wait_s_ci95,collisions_per_1000_ci95,episodes_total\n")
COMPLETE = HEADER + ("/s/policy-1.pb,1.00,all,12.0,20.0,5.0,32,1,0,0,0,32\n"
                     "/s/policy-2.pb,1.00,all,11.0,18.0,4.0,32,1,0,0,0,32\n"
                     "tl,0.00,all,10.0,25.0,6.0,32,1,0,0,0,32\n")
PARTIAL = COMPLETE.replace("/s/policy-2.pb,1.00,all,11.0,18.0,4.0,32,1,0,0,0,32",
                           "/s/policy-2.pb,1.00,all,11.0,18.0,4.0,29,1,0,0,0,32")

FAKE_MTC = """#!/bin/bash
case "$1" in
  status) echo "$2  eval  $FAKE_STATE  100%" ;;
  results) cat "$FAKE_CSV" ;;
  *) exit 2 ;;
esac
"""

failures = []


def check(cond, what):
    if not cond:
        failures.append(what)
        print("FAIL:", what, file=sys.stderr)


def require_complete(tmp, state, csv_text, allow=None):
    bin_dir = os.path.join(tmp, "bin")
    os.makedirs(bin_dir, exist_ok=True)
    with open(os.path.join(bin_dir, "mtc"), "w") as f:
        f.write(FAKE_MTC)
    os.chmod(os.path.join(bin_dir, "mtc"), 0o755)
    csv_path = os.path.join(tmp, "results.csv")
    with open(csv_path, "w") as f:
        f.write(csv_text)
    env = dict(os.environ, FAKE_STATE=state, FAKE_CSV=csv_path)
    env.pop("MTC_ALLOW_PARTIAL", None)
    if allow is not None:
        env["MTC_ALLOW_PARTIAL"] = allow
    return subprocess.run(["bash", "-c", f'. "{ROOT}/deploy/lib.sh"; require_complete "{bin_dir}" '
                           'j-7; echo TABLE WRITTEN'], env=env, capture_output=True, text=True)


with tempfile.TemporaryDirectory() as tmp:
    r = require_complete(tmp, "succeeded", COMPLETE)
    check(r.returncode == 0 and "TABLE WRITTEN" in r.stdout, f"complete job refused: {r.stderr}")
    r = require_complete(tmp, "succeeded", PARTIAL)
    check(r.returncode == 1 and "TABLE WRITTEN" not in r.stdout, "partial job went on")
    check("/s/policy-2.pb at 1.00 all: 29/32 episodes" in r.stderr, f"cell not named: {r.stderr}")
    check("MTC_ALLOW_PARTIAL=1" in r.stderr, f"override not named: {r.stderr}")
    r = require_complete(tmp, "failed", COMPLETE)
    check(r.returncode == 1 and "job j-7 is failed" in r.stderr, f"failed job: {r.stderr}")
    r = require_complete(tmp, "succeeded", PARTIAL, allow="1")
    check(r.returncode == 0 and "TABLE WRITTEN" in r.stdout and "warning:" in r.stderr,
          f"MTC_ALLOW_PARTIAL=1 did not go on with a warning: {r.stderr}")
    old = HEADER.replace(",episodes_total", "") + "tl,0.00,all,10,25,6,32,1,0,0,0\n"
    r = require_complete(tmp, "succeeded", old)
    check(r.returncode == 1 and "without episodes_total" in r.stderr, f"old CSV: {r.stderr}")

    select = os.path.join(ROOT, "deploy", "select_snapshot.py")
    for text, want_rc, want in ((COMPLETE, 0, "policy-2.pb"),
                                (PARTIAL, 1, "partial validation rows (failed episodes): "
                                             "policy-2.pb all: 29/32 episodes"),
                                (old, 1, "no column episodes_total")):
        path = os.path.join(tmp, "select.csv")
        with open(path, "w") as f:
            f.write(text)
        r = subprocess.run(["/usr/bin/python3", select, "choose", path], capture_output=True,
                           text=True)
        out = r.stdout + r.stderr
        check(r.returncode == want_rc and want in out,
              f"select_snapshot choose: rc {r.returncode}, want {want_rc} and {want!r}: {out}")

    # Issue 25's rule (choose-subsets): below TL's collisions on each subset
    # and RV-involved <= 1 per 1000, then the highest throughput.
    head = HEADER.rstrip("\n") + ",rv_collisions_per_1000,rv_collisions_per_1000_ci95\n"

    def rows(method, cells):
        return "".join(f"{method},1.00,{sub},{thr},{wait},{col},32,2,0,0,0,32,{rv},0\n"
                       for sub, (thr, wait, col, rv) in cells.items())
    tl = rows("tl", {"all": (10, 20, 6, 0), "intersection": (11, 19, 8, 0),
                     "roundabout": (9, 21, 4, 0)})
    a = rows("/s/policy-a.pb", {"all": (14, 10, 1, 1.0), "intersection": (15, 9, 1, 1),
                                "roundabout": (13, 11, 1, 1)})
    b = rows("/s/policy-b.pb", {"all": (16, 9, 2, 2.0), "intersection": (17, 8, 3, 3),
                                "roundabout": (15, 10, 1, 1)})  # more throughput, RV coll 2 > 1
    c = rows("/s/policy-c.pb", {"all": (18, 8, 3, 0.5), "intersection": (19, 7, 1, 0.5),
                                "roundabout": (17, 9, 5, 0.5)})  # roundabouts above TL's 4
    for text, want_rc, want in ((head + tl + a + b + c, 0, "policy-a.pb"),
                                (head + tl + b + c, 0, "NONE eligible"),
                                (head.replace(",rv_collisions_per_1000,rv_collisions_per_1000_ci95", "")
                                 + "tl,0.00,all,10,25,6,32,1,0,0,0,32\n", 1,
                                 "no column rv_collisions_per_1000")):
        path = os.path.join(tmp, "subsets.csv")
        with open(path, "w") as f:
            f.write(text)
        r = subprocess.run(["/usr/bin/python3", select, "choose-subsets", path],
                           capture_output=True, text=True)
        out = r.stdout + r.stderr
        check(r.returncode == want_rc and want in out,
              f"select_snapshot choose-subsets: rc {r.returncode}, want {want_rc} and {want!r}: {out}")
    r = subprocess.run(["/usr/bin/python3", select, "choose-subsets", path], capture_output=True,
                       text=True)

if failures:
    sys.exit(1)
print("ok")
