#!/usr/bin/env python3
"""Checks the deployment manifests against the real binaries.

  manifests_test.py manifests BIN_DIR   render deploy/k8s (base and every
      overlay) with `kubectl kustomize` and read deploy/compose.yaml; every
      container's command must be an mtc binary of BIN_DIR, and every
      argument it is given must be accepted by that binary's flag parser
      (the binary is run with those arguments plus --help: an unknown flag or
      a missing value exits 2). Ports and Service names must agree: members
      reach the server through a Service (or compose service) port that leads
      to the server's --cluster-bind port; probes ask the --client-bind port.
      Exits 77 (CTest: skipped) when kubectl is absent.
  manifests_test.py probes BIN_DIR      runs the members' health probes of
      compose.yaml and the k8s base, as written, against the health file of a
      real `mtc-worker serve` joined to a real mtc-server: they pass while
      the server answers and fail once the file is old.
"""
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]
K8S = ROOT / "deploy" / "k8s"
COMPOSE = ROOT / "deploy" / "compose.yaml"
BINARIES = {"mtc", "mtc-server", "mtc-learner", "mtc-worker", "mtc-scenarios"}
# Values the cluster fills in at run time, for $(VAR) expansion.
FIELD_VALUES = {"status.podIP": "10.1.2.3", "metadata.name": "pod-0"}

failures = []


def fail(where, what):
    failures.append(f"{where}: {what}")


# Binaries whose first argument is a command (mtc-learner: optional "serve").
SUBCOMMANDS = {"mtc", "mtc-worker", "mtc-scenarios"}


def mtc_commands(bin_dir):
    """The commands `mtc --help` lists (indented words under "commands:")."""
    out = subprocess.run([f"{bin_dir}/mtc", "--help"], capture_output=True, text=True).stdout
    return set(re.findall(r"^  ([a-z]+)\b", out.split("commands:", 1)[-1], re.M))


def run_flags(where, argv, bin_dir):
    """Runs argv[0] from bin_dir with argv[1:] + --help: the flag parser must accept every
    argument, and the usage printed must be that of the (sub)command given."""
    exe = Path(bin_dir) / argv[0]
    if argv[0] not in BINARIES or not exe.exists():
        fail(where, f"command {argv[0]!r} is not an mtc binary in {bin_dir}")
        return
    words = []
    for a in argv[1:]:
        if a.startswith("-"):
            break
        words.append(a)
    if argv[0] in SUBCOMMANDS and not words:
        fail(where, f"{' '.join(argv)}: {argv[0]} takes its command first")
        return
    if argv[0] == "mtc" and words[0] not in mtc_commands(bin_dir):
        fail(where, f"{' '.join(argv)}: mtc has no command {words[0]!r}")
        return
    p = subprocess.run([str(exe), *argv[1:], "--help"], capture_output=True, text=True, timeout=30)
    usage = " ".join(["usage:", argv[0], *words[:2 if argv[0] == "mtc" else 1]])
    first = (p.stdout.splitlines() or [""])[0]
    if p.returncode != 0 or not (first == usage or first.startswith(usage + " ")):
        err = (p.stderr or p.stdout).strip().splitlines()
        fail(where, f"{' '.join(argv)} is refused by {argv[0]} (exit {p.returncode}): "
             f"{err[0] if err else ''}")


def flag_value(args, name):
    """Value of --name=V or --name V in args, else None."""
    for i, a in enumerate(args):
        if a.startswith(f"--{name}="):
            return a.split("=", 1)[1]
        if a == f"--{name}" and i + 1 < len(args):
            return args[i + 1]
    return None


def endpoint(where, text):
    m = re.fullmatch(r"tcp://([^:/]+):(\d+|\*)", text or "")
    if not m:
        fail(where, f"{text!r} is not tcp://HOST:PORT")
        return None, None
    return m.group(1), m.group(2)


def expand(where, s, env):
    def sub(m):
        if m.group(1) not in env:
            fail(where, f"$({m.group(1)}) is not defined in the container's env")
            return m.group(0)
        return env[m.group(1)]
    return re.sub(r"\$\(([A-Za-z_][A-Za-z0-9_]*)\)", sub, str(s))


def container_env(c):
    env = {}
    for e in c.get("env", []):
        if "value" in e:
            env[e["name"]] = str(e["value"])
        elif "valueFrom" in e and "fieldRef" in e["valueFrom"]:
            path = e["valueFrom"]["fieldRef"]["fieldPath"]
            env[e["name"]] = FIELD_VALUES.get(path, "x")
    return env


def find_kubectl():
    k = os.environ.get("KUBECTL") or shutil.which("kubectl")
    return k


def render(kubectl, path):
    p = subprocess.run([kubectl, "kustomize", str(path)], capture_output=True, text=True,
                       timeout=60)
    if p.returncode != 0:
        fail(str(path), f"kubectl kustomize failed: {p.stderr.strip()}")
        return []
    return [d for d in yaml.safe_load_all(p.stdout) if d]


def check_k8s(objs, where, bin_dir):
    services = {o["metadata"]["name"]: o for o in objs if o["kind"] == "Service"}
    pvcs = {o["metadata"]["name"] for o in objs if o["kind"] == "PersistentVolumeClaim"}
    for o in objs:
        if o["kind"] == "PersistentVolumeClaim" and "ReadWriteMany" in o["spec"].get("accessModes", []):
            fail(f"{where}/{o['metadata']['name']}", "ReadWriteMany: no claim may need shared storage")
    workloads = [o for o in objs if o["kind"] in ("Deployment", "StatefulSet", "Job")]
    if not {"mtc-server", "mtc-learner", "mtc-worker"} <= {o["metadata"]["name"] for o in workloads}:
        fail(where, "mtc-server, mtc-learner and mtc-worker Deployments expected")
    server_ports = {}  # container port number -> (pod labels, port name)
    cluster_port = client_port = None
    members = []
    for o in workloads:
        name = o["metadata"]["name"]
        spec = o["spec"]["template"]["spec"]
        labels = o["spec"]["template"]["metadata"].get("labels", {})
        sel = o["spec"]["selector"]["matchLabels"]
        if any(labels.get(k) != v for k, v in sel.items()):
            fail(f"{where}/{name}", "selector does not match the pod template's labels")
        volumes = {v["name"]: v for v in spec.get("volumes", [])}
        for v in volumes.values():
            if "persistentVolumeClaim" in v and v["persistentVolumeClaim"]["claimName"] not in pvcs:
                fail(f"{where}/{name}", f"claim {v['persistentVolumeClaim']['claimName']} not rendered")
        sc = spec.get("securityContext", {})
        if not sc.get("runAsNonRoot") or sc.get("runAsUser", 0) == 0:
            fail(f"{where}/{name}", "pods must run as non-root")
        for c in spec.get("initContainers", []) + spec["containers"]:
            cw = f"{where}/{name}/{c['name']}"
            env = container_env(c)
            argv = [expand(cw, s, env) for s in c.get("command", []) + c.get("args", [])]
            if not argv:
                fail(cw, "no command")
                continue
            run_flags(cw, argv, bin_dir)
            for m in c.get("volumeMounts", []):
                if m["name"] not in volumes:
                    fail(cw, f"volumeMount {m['name']} has no volume")
            # Key files come from a Secret mounted where the flags look.
            secret_dirs = [m["mountPath"] for m in c.get("volumeMounts", [])
                           if "secret" in volumes.get(m["name"], {})]
            probe_cmds = [c.get(p, {}).get("exec", {}).get("command", [])
                          for p in ("readinessProbe", "livenessProbe")]
            for a in argv + [x for cmd in probe_cmds for x in cmd]:
                for path in re.findall(r"/etc/mtc/keys/[\w.-]+", str(a)):
                    if not any(path.startswith(d.rstrip("/") + "/") for d in secret_dirs):
                        fail(cw, f"{path} is not on a mounted Secret")
            mounts = {m["mountPath"]: volumes.get(m["name"], {}) for m in c.get("volumeMounts", [])}
            if argv[0] in ("mtc-learner", "mtc-worker"):
                # Issue 18: members share no volume with the server; their
                # own home is an emptyDir of their pod.
                for path, vol in mounts.items():
                    if "persistentVolumeClaim" in vol:
                        fail(cw, f"a member mounts the claim {vol['persistentVolumeClaim']['claimName']}"
                             f" at {path}: members must not share the server's volume")
                home = flag_value(argv, "home")
                if not home:
                    fail(cw, "a member needs --home (its own directory)")
                elif not any((home + "/").startswith(p.rstrip("/") + "/") and "emptyDir" in v
                             for p, v in mounts.items()):
                    fail(cw, f"--home {home} is not on an emptyDir of the pod")
            elif "/var/lib/mtc" not in mounts:
                fail(cw, "MTC_HOME (/var/lib/mtc) is not mounted")
            res = c.get("resources", {})
            if "memory" not in res.get("requests", {}) or "memory" not in res.get("limits", {}):
                fail(cw, "memory request and limit expected")
            if c in spec.get("initContainers", []):
                continue
            for probe in ("readinessProbe", "livenessProbe"):
                if probe not in c:
                    fail(cw, f"no {probe}")
                    continue
                cmd = [expand(cw, s, env) for s in c[probe].get("exec", {}).get("command", [])]
                if cmd and cmd[0] in BINARIES:
                    run_flags(f"{cw}/{probe}", cmd, bin_dir)
            if argv[0] == "mtc-server":
                for p in c.get("ports", []):
                    server_ports[p["containerPort"]] = (labels, p.get("name"))
                _, cluster_port = endpoint(cw, flag_value(argv, "cluster-bind"))
                _, client_port = endpoint(cw, flag_value(argv, "client-bind"))
                for probe in ("readinessProbe", "livenessProbe"):
                    cmd = c.get(probe, {}).get("exec", {}).get("command", [])
                    if cmd[:1] == ["mtc"]:
                        host, port = endpoint(f"{cw}/{probe}", flag_value(cmd, "server"))
                        if port != client_port:
                            fail(f"{cw}/{probe}", f"asks port {port}, the client API is on {client_port}")
            elif argv[0] in ("mtc-learner", "mtc-worker"):
                members.append((cw, argv))
    if cluster_port is None:
        fail(where, "no mtc-server container")
        return
    for p in (cluster_port, client_port):
        if p is not None and int(p) not in server_ports:
            fail(where, f"server binds port {p} but declares no such containerPort")
    for cw, argv in members:
        host, port = endpoint(cw, flag_value(argv, "server"))
        svc = services.get(host)
        if svc is None:
            fail(cw, f"--server host {host!r} is not a rendered Service ({sorted(services)})")
            continue
        ports = [p for p in svc["spec"]["ports"] if str(p["port"]) == port]
        if not ports:
            fail(cw, f"Service {host} has no port {port}")
            continue
        target = ports[0].get("targetPort", ports[0]["port"])
        hit = [n for n, (lab, pname) in server_ports.items() if target in (n, pname)
               and all(lab.get(k) == v for k, v in svc["spec"]["selector"].items())]
        if not hit:
            fail(cw, f"Service {host}:{port} targets {target!r}, no server container port of its selector")
        elif str(hit[0]) != cluster_port:
            fail(cw, f"Service {host}:{port} leads to server port {hit[0]}, the cluster API is on {cluster_port}")
        if argv[0] == "mtc-learner" and flag_value(argv, "bind-host") != FIELD_VALUES["status.podIP"]:
            fail(cw, "the learner must bind (and advertise) the pod address from the downward API")
    print(f"{where}: {len(objs)} objects, {len(workloads)} workloads, "
          f"{len(members)} member containers checked")


def compose_interpolate(text):
    """${VAR:-default} / ${VAR} / $$ as compose does, every variable unset."""
    def sub(m):
        return "$" if m.group(0) == "$$" else (m.group(3) or "")
    return re.sub(r"\$\$|\$\{([A-Za-z_][A-Za-z0-9_]*)(:?-([^}]*))?\}", sub, text)


def healthcheck_argv(service):
    """The compose healthcheck as an argv (CMD list, or CMD-SHELL split like sh would)."""
    test = service.get("healthcheck", {}).get("test", [])
    if isinstance(test, str):
        return shlex.split(test)
    if test[:1] == ["CMD"]:
        return test[1:]
    if test[:1] == ["CMD-SHELL"] and len(test) == 2:
        return shlex.split(test[1])
    return []


def load_compose():
    return yaml.safe_load(compose_interpolate(COMPOSE.read_text()))


def check_compose(bin_dir):
    doc = load_compose()
    svcs = doc["services"]
    for need in ("server", "learner", "worker"):
        if need not in svcs:
            fail("compose", f"service {need} missing")
    server_cmd = svcs["server"]["command"]
    _, cluster_port = endpoint("compose/server", flag_value(server_cmd, "cluster-bind"))
    _, client_port = endpoint("compose/server", flag_value(server_cmd, "client-bind"))
    published = [str(p).rsplit(":", 1)[-1] for p in svcs["server"].get("ports", [])]
    if client_port not in published:
        fail("compose/server", f"client API port {client_port} is not published ({published})")
    for name, s in svcs.items():
        where = f"compose/{name}"
        cmd = s.get("command")
        if isinstance(cmd, str) or not cmd:
            fail(where, "command must be a list")
            continue
        if cmd[:2] == ["sh", "-c"]:
            continue  # one-shot helpers; their mtc commands are checked below
        run_flags(where, cmd, bin_dir)
        for p in s.get("ports", []):
            if name != "server":
                fail(where, f"publishes {p}: a fixed host port breaks scaling")
        hc = healthcheck_argv(s)
        if hc and hc[0] in BINARIES:
            run_flags(f"{where}/healthcheck", hc, bin_dir)
            host, port = endpoint(f"{where}/healthcheck", flag_value(hc, "server"))
            if port != client_port:
                fail(f"{where}/healthcheck", f"asks port {port}, the client API is on {client_port}")
        if cmd[0] in ("mtc-learner", "mtc-worker"):
            host, port = endpoint(where, flag_value(cmd, "server"))
            if host not in svcs or port != cluster_port:
                fail(where, f"--server {host}:{port} is not the server service's cluster port "
                     f"{cluster_port}")
            # Issue 18: no volume of the server's; --home on one of its own.
            vols = {}
            for v in s.get("volumes", []):
                parts = str(v).split(":")
                if len(parts) == 1:
                    vols[parts[0]] = None  # anonymous: this container's own
                else:
                    vols[parts[1]] = parts[0]
            server_vols = {str(v).split(":")[0] for v in svcs["server"].get("volumes", [])
                           if ":" in str(v) and not str(v).endswith(":ro")}
            for path, source in vols.items():
                if source in server_vols:
                    fail(where, f"mounts the server's volume {source} at {path}")
            home = flag_value(cmd, "home")
            if not home or home not in vols or vols[home] is not None:
                fail(where, f"--home {home!r} is not an anonymous volume of its own")
    # The one-shot helpers (sh -c): every mtc command line in them, and the
    # files they write (mtc keygen --out BASE: BASE.key, BASE.pub; > FILE).
    written = set()
    for name, s in svcs.items():
        cmd = s.get("command") or []
        if cmd[:2] != ["sh", "-c"]:
            continue
        script = cmd[2]
        found = 0
        for m in re.finditer(r"(?:^|[;&|{]\s*|exec\s+)(mtc(?:-[a-z]+)?)\b([^;|&}]*)", script):
            argv = [m.group(1), *shlex.split(m.group(2))]
            run_flags(f"compose/{name}", argv, bin_dir)
            found += 1
            if argv[1:2] == ["keygen"]:
                base = flag_value(argv, "out")
                written |= {f"{base}.key", f"{base}.pub"}
        if not found:
            fail(f"compose/{name}", "a helper that runs no mtc command")
        cd = re.search(r"cd (\S+)", script)
        written |= {m.group(1) for m in re.finditer(r"> *([\w./-]+)", script)}
        if cd:
            written = {w if w.startswith("/") else f"{cd.group(1)}/{w}" for w in written}
    # Key files the roles read must be ones a helper writes.
    for name, s in svcs.items():
        for a in (s.get("command") or []) + healthcheck_argv(s):
            for path in re.findall(r"/etc/mtc/keys/[\w.-]+", str(a)):
                if path not in written:
                    fail(f"compose/{name}", f"reads {path}, which no helper writes ({sorted(written)})")
    print(f"compose: {len(svcs)} services checked")


def manifests(bin_dir):
    check_compose(bin_dir)
    kubectl = find_kubectl()
    if not kubectl:
        print("SKIPPED the Kubernetes part: kubectl not found "
              "(apt-get install kubernetes-client, or set KUBECTL)")
        return 77 if not failures else 1
    dirs = [K8S / "base"] + sorted(p for p in (K8S / "overlays").iterdir() if p.is_dir())
    for d in dirs:
        check_k8s(render(kubectl, d), str(d.relative_to(ROOT)), bin_dir)
    return 0


def member_probes():
    """(where, argv, env) of every shell health probe of the members."""
    out = []
    for s in ("learner", "worker"):
        test = load_compose()["services"][s]["healthcheck"]["test"]
        if isinstance(test, str):
            argv = ["sh", "-c", test]
        else:
            argv = ["sh", "-c", test[1]] if test[0] == "CMD-SHELL" else test[1:]
        out.append((f"compose/{s}", argv, {}))
    for f in ("learner.yaml", "worker.yaml"):
        for o in yaml.safe_load_all((K8S / "base" / f).read_text()):
            if not o or o["kind"] != "Deployment":
                continue
            for c in o["spec"]["template"]["spec"]["containers"]:
                env = container_env(c)
                for probe in ("readinessProbe", "livenessProbe"):
                    out.append((f"k8s/{f}/{probe}", c[probe]["exec"]["command"], env))
    return out


def probes(bin_dir):
    tmp = Path(tempfile.mkdtemp(prefix="mtc-probes."))
    procs = []
    try:
        home = tmp / "home"
        server = subprocess.Popen(
            [f"{bin_dir}/mtc-server", "--home", str(home), "--client-bind", "tcp://127.0.0.1:*",
             "--cluster-bind", "tcp://127.0.0.1:*", "--heartbeat-ms", "200"],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        procs.append(server)
        cluster = json.loads(server.stdout.readline())["cluster"]
        health = tmp / "health"
        worker = subprocess.Popen(
            [f"{bin_dir}/mtc-worker", "serve", "--server", cluster, "--member-id", "probe-test",
             "--health-file", str(health)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        procs.append(worker)
        deadline = time.time() + 20
        while not health.exists() and time.time() < deadline:
            time.sleep(0.1)
        if not health.exists():
            fail("probes", "mtc-worker serve --health-file never wrote the file")
            return 1
        first = health.stat().st_mtime_ns
        time.sleep(1.0)
        if health.stat().st_mtime_ns == first:
            fail("probes", "the health file is not rewritten while the server answers")

        def run_all(expect_ok, label):
            for where, argv, env in member_probes():
                argv = [a.replace("/tmp/mtc-health", str(health)) for a in argv]
                e = dict(os.environ, **env)
                if "MTC_HEALTH_FILE" in env:
                    e["MTC_HEALTH_FILE"] = str(health)
                rc = subprocess.run(argv, env=e, capture_output=True, timeout=10).returncode
                if (rc == 0) != expect_ok:
                    fail(where, f"{label}: probe {argv} exited {rc}")
        run_all(True, "server answering")
        # The server goes away: the file stops being rewritten.
        server.send_signal(signal.SIGKILL)
        server.wait()
        time.sleep(0.5)
        stale = health.stat().st_mtime_ns
        time.sleep(1.0)
        if health.stat().st_mtime_ns != stale:
            fail("probes", "the health file is rewritten with no server answering")
        # Two minutes without contact, as the probes see it.
        old = time.time() - 120
        os.utime(health, (old, old))
        run_all(False, "no contact for 120 s")
        health.unlink()
        run_all(False, "no health file")
        print(f"probes: {len(member_probes())} member probes run against a real worker's health file")
        return 0
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
        shutil.rmtree(tmp, ignore_errors=True)


def main():
    if len(sys.argv) != 3 or sys.argv[1] not in ("manifests", "probes"):
        print(__doc__)
        return 2
    rc = manifests(sys.argv[2]) if sys.argv[1] == "manifests" else probes(sys.argv[2])
    for f in failures:
        print("FAIL", f)
    if failures:
        return 1
    if rc == 0:
        print("ok")
    return rc


if __name__ == "__main__":
    sys.exit(main())
