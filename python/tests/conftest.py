"""Shared fixtures of the Python tests: the build tree, a synthetic catalog, the shipped policy.

ctest runs these with PYTHONPATH=<build>/python and MTC_BUILD_DIR=<build>;
run by hand: ``PYTHONPATH=build/python /usr/bin/python3 -m pytest python/tests``.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BUILD = Path(os.environ.get("MTC_BUILD_DIR", REPO / "build"))
if str(BUILD / "python") not in sys.path and not os.environ.get("PYTHONPATH"):
    sys.path.insert(0, str(BUILD / "python"))


@pytest.fixture(scope="session")
def build_dir() -> Path:
    return BUILD


@pytest.fixture(scope="session")
def bin_dir() -> Path:
    d = BUILD / "bin"
    if not (d / "mtc-worker").exists():
        pytest.skip(f"no mtc binaries in {d} (build first)")
    return d


@pytest.fixture(scope="session")
def catalog(tmp_path_factory, bin_dir) -> Path:
    """A synthetic catalog: a 4-leg roundabout and a 4-leg intersection at 1000 veh/h."""
    out = tmp_path_factory.mktemp("catalog")
    env = dict(os.environ, SUMO_HOME=os.environ.get("SUMO_HOME", "/usr/share/sumo"))
    subprocess.run(
        [str(bin_dir / "mtc-scenarios"), "synth", "--out", str(out),
         "--topologies", "roundabout:4:1:test,intersection:4:1:test", "--demands", "1000"],
        check=True, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    return out


@pytest.fixture(scope="session")
def roundabout(catalog) -> str:
    return str(catalog / "scenarios" / "synth-roundabout-4leg-1000")


@pytest.fixture(scope="session")
def intersection(catalog) -> str:
    return str(catalog / "scenarios" / "synth-intersection-4leg-1000")


@pytest.fixture(scope="session")
def policy_path() -> str:
    """The shipped policy (88-float conflict observation, rules mtc)."""
    return str(REPO / "models" / "mtc-conflict-v3.pb")
