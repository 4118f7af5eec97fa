"""The examples in python/examples run and print the paper's metrics."""

import os
import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def run(script, *args):
    r = subprocess.run([sys.executable, str(EXAMPLES / script), *args], capture_output=True,
                       text=True, timeout=120, env=dict(os.environ))
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_drive_policy(roundabout, policy_path):
    out = run("drive_policy.py", "--scenario", roundabout, "--policy", policy_path, "--steps", "200")
    assert "rules mtc  observation conflict" in out
    assert "throughput rate" in out and "per 1000 vehicles" in out
    out_torch = run("drive_policy.py", "--scenario", roundabout, "--policy", policy_path,
                    "--steps", "200", "--torch")
    assert "throughput rate" in out_torch


def test_random_actions(intersection):
    out = run("random_actions.py", "--scenario", intersection, "--steps", "150", "--seed", "3")
    assert "synth-intersection-4leg-1000: 150 steps" in out
    assert "collisions" in out
