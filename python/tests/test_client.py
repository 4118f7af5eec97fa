"""mtc.client.Client against a real mtc-server on loopback (ephemeral ports, a temporary
MTC_HOME): a small evaluation job on two synthetic scenarios with one local worker, results as
DataFrames (cross-checked against `mtc results --format csv`), events, artifacts, refused
requests, an unreachable endpoint, cancel, and CURVE.

Run: PYTHONPATH=<build>/python /usr/bin/python3 -m pytest -q python/tests/test_client.py
($MTC_BUILD_DIR: the build directory, default <repo>/build). Skipped when the binaries are not
built.
"""

import io
import json
import math
import os
import re
import subprocess
import sys
import time
from collections import namedtuple
from contextlib import contextmanager
from pathlib import Path

import pytest

BUILD = Path(os.environ.get("MTC_BUILD_DIR") or Path(__file__).resolve().parents[2] / "build")
BIN = BUILD / "bin"
_MISSING = [n for n in ("mtc-server", "mtc", "mtc-worker", "mtc-scenarios")
            if not (BIN / n).exists()]
if _MISSING:
    pytest.skip(f"not built: {', '.join(_MISSING)} in {BIN} (set MTC_BUILD_DIR)",
                allow_module_level=True)

try:
    import mtc.client  # noqa: F401  (PYTHONPATH=<build>/python, as ctest sets it)
except ModuleNotFoundError as e:
    if e.name != "mtc":
        raise
    sys.path.insert(0, str(BUILD / "python"))

import pandas as pd  # noqa: E402

from mtc.client import Client, RequestRefused, ServerUnavailable  # noqa: E402
from mtc.v1 import jobs_pb2  # noqa: E402

# The workers and mtc-scenarios need SUMO's data (ctest sets SUMO_HOME).
ENV = dict(os.environ, SUMO_HOME=os.environ.get("SUMO_HOME") or "/usr/share/sumo")
SCENARIOS = {"synth-intersection-3leg-1000", "synth-roundabout-4leg-1000"}
Server = namedtuple("Server", "endpoint home log")


@contextmanager
def _mtc_server(home, log, *args):
    """Runs mtc-server on ephemeral loopback ports until the block ends; yields its endpoint."""
    (home / "server.json").unlink(missing_ok=True)
    cmd = [str(BIN / "mtc-server"), "--home", str(home), "--client-bind", "tcp://127.0.0.1:*",
           "--cluster-bind", "tcp://127.0.0.1:*", "--heartbeat-ms", "200", *map(str, args)]
    with open(log, "wb") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=ENV)
    try:
        for _ in range(150):
            if (home / "server.json").exists() or proc.poll() is not None:
                break
            time.sleep(0.1)
        if not (home / "server.json").exists():
            pytest.fail(f"mtc-server did not start (exit {proc.poll()}):\n"
                        + Path(log).read_text(errors="replace")[-3000:])
        yield json.loads((home / "server.json").read_text())["client"]
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("mtc")
    subprocess.run([str(BIN / "mtc-scenarios"), "synth", "--out", str(tmp / "catalog"),
                    "--topologies", "intersection:3:1:test,roundabout:4:1:test",
                    "--demands", "1000", "--jobs", "2"],
                   check=True, capture_output=True, timeout=120, env=ENV)
    home = tmp / "home"
    home.mkdir()
    with _mtc_server(home, tmp / "server.log", "--catalog", tmp / "catalog",
                     "--local-workers", 1, "--local-learners", 0) as endpoint:
        yield Server(endpoint, home, tmp / "server.log")


def _eval_spec(**over):
    spec = {"name": "py-eval", "methods": ["notl", "tl"], "scenarios": {"split": "test"},
            "penetrations": [1.0], "repeats": 1, "horizonSteps": 60, "workers": 1, "seed": 3}
    spec.update(over)
    return spec


def test_eval_job_results_events_and_artifacts(server, tmp_path):
    c = Client(server.endpoint)
    job_id = c.submit_eval(_eval_spec())
    seen = []
    final = c.watch(job_id, callback=seen.append, poll_s=0.2, timeout_s=45)
    assert final.state == "succeeded", f"{final.reason}\n{server.log.read_text()[-2000:]}"
    assert (final.kind, final.name, final.progress) == ("eval", "py-eval", 1.0)
    assert final.spec["horizon_steps"] == 60 and final.spec["methods"] == ["notl", "tl"]
    assert [e.seq for e in seen] == list(range(1, len(seen) + 1))
    assert {e.job_id for e in seen} == {job_id} and str(seen[-1]).startswith(f"[{job_id} succ")
    assert any(e.message == "job started" for e in seen) and seen[-1].state == "succeeded"

    # Table III rows: each method on all / intersection / roundabout.
    table = c.results(job_id)
    assert list(table.columns) == ["method", "penetration", "subset", "throughput_rate_e3",
                                   "avg_wait_s", "collisions_per_1000", "episodes", "seeds",
                                   "throughput_rate_e3_ci95", "avg_wait_s_ci95",
                                   "collisions_per_1000_ci95", "episodes_failed",
                                   "rv_collisions_per_1000", "rv_collisions_per_1000_ci95"]
    assert (table.episodes_failed == 0).all() and (table.rv_collisions_per_1000 == 0).all()
    assert set(table.seeds) == {1} and (table.throughput_rate_e3_ci95 == 0).all()  # one seed
    assert set(table.method) == {"notl", "tl"}
    for method in ("notl", "tl"):
        assert set(table[table.method == method].subset) == {"all", "intersection", "roundabout"}
    assert all(math.isfinite(v) and v > 0 for v in table.throughput_rate_e3)
    assert list(table[table.subset == "all"].episodes) == [2, 2]

    # One row per episode; the "all" rows are their means.
    eps = c.results(job_id, per_scenario=True)
    assert all(re.fullmatch(r"[a-z0-9_]+", col) for col in eps.columns)
    assert len(eps) == 4 and set(eps.scenario_id) == SCENARIOS
    assert set(zip(eps.scenario_id, eps.method)) == {(s, m) for s in SCENARIOS
                                                     for m in ("notl", "tl")}
    assert all(cat in sid for sid, cat in zip(eps.scenario_id, eps.category))
    assert set(eps.steps) == {60} and set(eps.seed) == {3} and not eps.failed.any()
    assert (eps.departed > 0).all() and eps.throughput_rate.map(math.isfinite).all()
    for method, group in eps.groupby("method"):
        row = table[(table.method == method) & (table.subset == "all")].iloc[0]
        assert row.throughput_rate_e3 == pytest.approx(group.throughput_rate.mean() * 1e3)

    # The C++ client reads the same results over the same contract.
    csv = subprocess.run([str(BIN / "mtc"), "results", job_id, "--format", "csv"], check=True,
                         capture_output=True, text=True, timeout=30,
                         env={**os.environ, "MTC_SERVER": server.endpoint}).stdout
    cli = pd.read_csv(io.StringIO(csv))
    assert list(cli.method) == list(table.method) and list(cli.subset) == list(table.subset)
    assert list(cli.throughput_e3) == pytest.approx(list(table.throughput_rate_e3), abs=1e-4)

    events = c.events(job_id)
    assert list(events.seq) == [e.seq for e in seen]
    assert list(events.message) == [e.message for e in seen]
    assert events.state.iloc[-1] == "succeeded" and "job_id" not in events.columns

    assert job_id in [j.job_id for j in c.jobs()]
    assert c.job(job_id).state == "succeeded"

    report = c.download(job_id, "report", out=tmp_path / "dl" / "table.md")
    assert "| notl |" in report.read_text() and "| tl |" in report.read_text()
    default = c.download(job_id, "report", out=tmp_path / "dl")
    assert default == tmp_path / "dl" / f"{job_id}-report.md" and default.read_bytes()
    assert sorted(p.name for p in (tmp_path / "dl").iterdir()) == sorted(
        ["table.md", f"{job_id}-report.md"])  # no temporary file left behind
    c.close()


def test_refused_requests_name_the_field(server):
    with Client(server.endpoint) as c:
        with pytest.raises(RequestRefused, match="penetration") as e:
            c.submit_eval(_eval_spec(penetrations=[1.5]))
        assert e.value.code == "INVALID_ARGUMENT" and "outside [0, 1]" in e.value.message
        with pytest.raises(RequestRefused, match=r"methods\[1\]"):
            c.submit_eval(_eval_spec(methods=["notl", "no-such-method"]))
        with pytest.raises(RequestRefused, match="max_updates"):
            c.submit_train({"scenarios": {"split": "test"}})  # no budget
        with pytest.raises(RequestRefused) as e:
            c.job("job-404")
        assert e.value.code == "NOT_FOUND" and "job-404" in e.value.message
        jobs = c.jobs()
        if jobs:
            with pytest.raises(RequestRefused, match="no artifact 'nonsense'"):
                c.download(jobs[0].job_id, "nonsense")
        # Bad arguments never reach the server.
        with pytest.raises(ValueError, match="horizon"):
            c.submit_eval({"methods": ["tl"], "horizon": 10})
        with pytest.raises(ValueError, match="mtc.v1.TrainSpec"):
            c.submit_train(jobs_pb2.EvalSpec())
        with pytest.raises(ValueError, match="job_id"):
            c.job("")
        assert c.jobs() == jobs  # the client still works after all that


def test_unreachable_server_raises_after_the_timeout(tmp_path):
    with Client(f"ipc://{tmp_path}/nobody.sock", timeout_s=0.3) as c:
        for _ in range(2):  # the socket is re-created after a timeout
            start = time.monotonic()
            with pytest.raises(ServerUnavailable, match="no reply .* within 300 ms"):
                c.jobs()
            assert time.monotonic() - start < 2
    with pytest.raises(ValueError, match="timeout_s"):
        Client("tcp://127.0.0.1:7700", timeout_s=0)


def test_default_endpoint_from_mtc_home(server, monkeypatch):
    monkeypatch.delenv("MTC_SERVER", raising=False)
    monkeypatch.setenv("MTC_HOME", str(server.home))
    with Client() as c:
        assert c.server == server.endpoint
        assert isinstance(c.jobs(), list)


def test_cancel(server):
    with Client(server.endpoint) as c:
        job_id = c.submit_eval(_eval_spec(methods=["tl"], horizonSteps=1000000, repeats=100))
        assert c.cancel(job_id).state == "cancelled"
        final = c.watch(job_id, poll_s=0.1, timeout_s=20)
        assert final.state == "cancelled" and "cancelled" in final.reason


def test_curve(tmp_path, monkeypatch):
    keys = tmp_path / "keys"
    for name in ("server", "alice", "eve"):
        subprocess.run([str(BIN / "mtc"), "keygen", "--out", str(keys / name)], check=True,
                       capture_output=True, timeout=30)
    (tmp_path / "allowed").write_text((keys / "alice.pub").read_text())
    home = tmp_path / "home"
    home.mkdir()
    with _mtc_server(home, tmp_path / "server.log", "--curve-secret", keys / "server.key",
                     "--curve-allow-clients", tmp_path / "allowed") as endpoint:
        with Client(endpoint, curve_secret=keys / "alice.key",
                    curve_server_key=keys / "server.pub") as c:
            assert c.jobs() == []
        monkeypatch.setenv("MTC_HOME", str(home))  # the server's key from server.json
        monkeypatch.delenv("MTC_SERVER", raising=False)
        with Client(curve_secret=keys / "alice.key") as c:
            assert c.jobs() == []
        # Refused handshakes fail at once, naming the cause.
        for kwargs, why in (({}, "requires CURVE"),
                            ({"curve_secret": keys / "eve.key"}, "allow-list")):
            start = time.monotonic()
            with pytest.raises(ServerUnavailable, match=why), Client(endpoint, timeout_s=10,
                                                                      **kwargs) as c:
                c.jobs()
            assert time.monotonic() - start < 5
        with pytest.raises(ValueError, match="curve_secret"):
            Client(endpoint, curve_server_key=keys / "server.pub")
