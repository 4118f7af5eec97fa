#!/usr/bin/python3
"""Environment steps/s: the Python binding (mtc.ParallelEnv, the C++ env) vs a plain
Python + libsumo implementation of the paper's environment loop.

Reference: the paper's environment loop written "the usual way" in Python
(xiaochy/MixedTraffic-Benchmark, Env.py): per-vehicle libsumo getters every
step, observations built in Python. ``PaperLoopEnv`` below is our own code
for that loop, made to do what ``worker/env.cc`` does per step so that both
variants simulate the same traffic and compute the same things:

  per step, for the RVs of the previous step: a = the fixed acceleration,
  target = clamp(v + a*dt, 0, getAllowedSpeed) -> vehicle.setSpeed (every RV,
  every step); rules "paper" and penetration < 1: human noise on the HVs
  (v +/- 10 m/s^2*dt, clamped, setSpeed); simulationStep(); departed
  vehicles: RV draw (P_rv), setType (copies of DEFAULT_VEHTYPE, as the C++
  env does), setSpeedMode (7 mtc / 39 paper); collisions from
  simulation.getCollisions() (vehicles newly involved); arrivals
  (getArrivedIDList) and control-zone exits; then vehicle.getIDList() and,
  per vehicle, getPosition, getSpeed, getAngle, getWaitingTime; the mean
  waiting time, the paper's global reward R = 1*R_thr + 2*R_col + 5*R_wait
  (worker/reward.cc terms); per RV the paper's 60-float observation
  (worker/observation.h: 10 front slots within 50 m, 5 rear within 20 m,
  |lateral| <= 5 m, nearest first, (lat, lon, vlat, vlon) normalized and
  clipped); per acted agent a reward and a done flag (dicts, RLlib-style).

The observation is built two ways a researcher would write it: pure Python
loops over all vehicles per RV (py-loops, the structure of the paper's
Env.py) and numpy over all vehicles per RV (py-numpy); by default both run
and the ratio is taken against the faster. ``--verify`` checks that the
binding and the Python loop simulate identical traffic (vehicles per step),
compute identical global rewards and identical observations.

The binding runs ``mtc.ParallelEnv(..., penetration, rules, observation="paper")``
with ``observations_array`` / ``step_arrays`` and the same fixed acceleration.
By default its learning reward is "global" (the paper's R, what the Python
loop computes); ``--learning-reward rules`` keeps the rule set's default
(under "mtc": the local signal, which adds the conflict search per RV).

libsumo holds one simulation per process and the binding uses libsumo too:
every measurement runs in its own subprocess (``--variant binding|python``,
printing one JSON line); the parent alternates the variants, takes medians
over ``--repeats`` and prints the table. Timed: the step loop only (SUMO's
start / the env's reset excluded, reported as startup_s).

Run (Debian's interpreter: it has numpy and Python libsumo):
  /usr/bin/python3 python/bench/bench_env.py                 # defaults below
  /usr/bin/python3 python/bench/bench_env.py --steps 100 --repeats 1
  /usr/bin/python3 python/bench/bench_env.py --verify --steps 300   # same traffic/obs/reward?
Options: --catalog DIR --scenarios ID,ID --steps N --repeats K --seed S
  --rules mtc|paper --accel A --penetration P --obs-impl both|loops|numpy
  --learning-reward global|rules --build-dir DIR --json FILE
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import statistics
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
import os as _os

# A catalog built by `mtc-scenarios build` of ../shared/benchmark.
DEFAULT_CATALOG = _os.environ.get("MTC_CATALOG", str(REPO / "mtc-data" / "catalog"))
DEFAULT_SCENARIOS = "train-roundabout-map_22-3000,test-roundabout-map-22-new-3000"
RESULT_MARK = "BENCH_ENV_RESULT "
REFERENCE = ("reference: the paper's environment loop in Python (per-vehicle libsumo getters), "
             "same scenario, same steps")

# The paper's observation (worker/observation.h ObservationConfig defaults).
FRONT_M, REAR_M, LATERAL_M = 50.0, 20.0, 5.0
FRONT_SLOTS, REAR_SLOTS = 10, 5
OBS_DIM = 4 * (FRONT_SLOTS + REAR_SLOTS)
# The paper's global reward (worker/reward.h RewardConfig defaults).
ALPHA, BETA, GAMMA = 1.0, 2.0, 5.0
WAIT_LOW_S, WAIT_HIGH_S = 20.0, 30.0
THROUGHPUT_NORM, COLLISION_NORM = 3.0, 2.0
ACTION_LIMIT = 10.0
DT = 1.0
DEFAULT_SPEED_MODE = 31
HALTING_SPEED = 0.1


# --- the scenario --------------------------------------------------------------------------


def load_scenario(scenario_dir: str) -> dict:
    """net/route paths, control zone and fastest lane speed, as worker/scenario.cc reads them."""
    with open(os.path.join(scenario_dir, "scenario.json")) as f:
        meta = json.load(f)
    net = os.path.join(scenario_dir, meta["net_path"])
    route = os.path.join(scenario_dir, meta["route_path"])
    max_lane_speed = 0.0
    junctions = {}
    for _, el in ET.iterparse(net):
        if el.tag == "edge" and el.get("function") != "internal":
            for lane in el.iter("lane"):
                max_lane_speed = max(max_lane_speed, float(lane.get("speed", 0)))
            el.clear()
        elif el.tag == "junction":
            if el.get("type") not in ("dead_end", "internal"):
                junctions[el.get("id")] = (float(el.get("x")), float(el.get("y")))
            el.clear()
    stats = meta.get("stats", {})
    if stats.get("zone_radius_m", 0) > 0:
        zone = (stats["zone_center_x"], stats["zone_center_y"], stats["zone_radius_m"])
    else:  # the disc around the zone's junctions (worker/scenario.cc's fallback)
        pts = [junctions[j] for j in stats.get("junction_ids", []) if j in junctions]
        pts = pts or list(junctions.values())
        cx = sum(p[0] for p in pts) / len(pts)
        cy = sum(p[1] for p in pts) / len(pts)
        r = max(math.hypot(p[0] - cx, p[1] - cy) for p in pts)
        zone = (cx, cy, max(15.0, r + 10.0))
    return {"id": meta.get("id", os.path.basename(scenario_dir)), "net": net, "route": route,
            "zone": zone, "max_speed": max_lane_speed if max_lane_speed > 0 else 13.89}


def sumo_command(sc: dict, seed: int) -> list:
    """The command line of worker/sumo_sim.cc CommandLine() with the EnvConfig defaults."""
    return ["sumo", "--net-file", sc["net"], "--route-files", sc["route"],
            "--seed", str(seed % 2147483647), "--step-length", "1",
            "--collision.action", "remove", "--collision.stoptime", "10",
            "--time-to-teleport", "300", "--default.carfollowmodel", "IDM",
            "--no-step-log", "true", "--no-warnings", "true", "--duration-log.disable", "true",
            "--verbose", "false", "--xml-validation", "never",
            "--collision.check-junctions", "true"]


# --- the plain Python + libsumo loop -------------------------------------------------------


def wait_term(w: float) -> float:
    if WAIT_LOW_S <= w <= WAIT_HIGH_S:
        return 1.0
    mid = 0.5 * (WAIT_LOW_S + WAIT_HIGH_S)
    return -min(1.0, abs(w - mid) / mid)


def clip1(v: float) -> float:
    return -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)


class PaperLoopEnv:
    """The paper's environment loop over Python libsumo, written the usual way.

    ``reset()`` -> obs dict; ``step({rv_id: accel})`` -> (obs, rewards, dones, info).
    """

    def __init__(self, sc: dict, rules: str, penetration: float, obs_impl: str):
        import libsumo  # Debian's Python libsumo (/usr/lib/python3/dist-packages)

        import numpy as np

        self.S = libsumo
        self.np = np
        self.sc = sc
        self.rules = rules
        self.penetration = penetration
        self.speed_mode = 39 if rules == "paper" else 7
        self.human_noise = rules == "paper"
        self.collision_terminal = rules != "paper"
        self.obs_impl = obs_impl
        self.zone_x, self.zone_y, self.zone_r = sc["zone"]
        self.inv_v = 1.0 / sc["max_speed"]

    def reset(self, seed: int):
        S = self.S
        S.start(sumo_command(self.sc, seed))
        S.vehicletype.copy("DEFAULT_VEHTYPE", "py_hv")
        S.vehicletype.copy("DEFAULT_VEHTYPE", "py_rv")
        for tls in S.trafficlight.getIDList():  # no right of way: lights held all-green
            state = S.trafficlight.getRedYellowGreenState(tls)
            S.trafficlight.setRedYellowGreenState(tls, "G" * len(state))
        self.rng = random.Random(seed)
        self.noise_rng = random.Random(seed + 1)
        self.records = {}  # id -> {"rv", "in_zone", "collided", "trip_wait"}
        self.speed = {}  # id -> speed after the last step
        self.rv_ids = []
        self.steps = 0
        self.departed = self.arrived = self.collisions = 0
        self.vehicle_steps = 0
        self.return_sum = 0.0
        self.wait_mean_sum = 0.0
        self.counted_steps = 0
        self.last_reward = 0.0
        return {}

    def close(self):
        self.S.close()

    def in_zone(self, x, y):
        dx, dy = x - self.zone_x, y - self.zone_y
        return dx * dx + dy * dy <= self.zone_r * self.zone_r

    def step(self, actions: dict):
        S = self.S
        # 1. the RVs' speed commands: clamp(v + a dt, 0, allowed)
        for vid, a in actions.items():
            a = max(-ACTION_LIMIT, min(ACTION_LIMIT, float(a)))
            target = self.speed[vid] + a * DT
            if target <= 0.0:
                target = 0.0
            else:
                target = min(target, S.vehicle.getAllowedSpeed(vid))
            S.vehicle.setSpeed(vid, target)
        # 1b. the paper's human noise: each HV v +/- 10 m/s^2 dt, 50/50
        if self.human_noise:
            for vid, v in self.speed.items():
                r = self.records.get(vid)
                if r is None or r["rv"] or r["collided"]:
                    continue
                target = v + (10.0 if self.noise_rng.random() < 0.5 else -10.0) * DT
                target = min(target, S.vehicle.getAllowedSpeed(vid)) if target > 0 else 0.0
                S.vehicle.setSpeed(vid, target)
        # 2. the simulation
        S.simulationStep()
        self.steps += 1
        # 3. departed vehicles: RV draw, vType, speed mode
        for vid in S.simulation.getDepartedIDList():
            rv = self.rng.random() < self.penetration
            self.records[vid] = {"rv": rv, "in_zone": False, "collided": False, "trip_wait": 0.0}
            self.departed += 1
            S.vehicle.setType(vid, "py_rv" if rv else "py_hv")
            if self.speed_mode != DEFAULT_SPEED_MODE:
                S.vehicle.setSpeedMode(vid, self.speed_mode)
        # 4. collisions: vehicles newly involved
        collided_now = set()
        for c in S.simulation.getCollisions():
            fresh = False
            for vid in (c.collider, c.victim):
                r = self.records.get(vid)
                if r is None or r["collided"]:
                    continue
                r["collided"] = True
                collided_now.add(vid)
                fresh = True
            if fresh:
                self.collisions += 1
        # 5. arrivals (collision removals excluded) and zone exits of arriving vehicles
        passed = 0
        arrived_now = 0
        arrived_clean, arrived_wreck = set(), set()
        for vid in S.simulation.getArrivedIDList():
            r = self.records.pop(vid, None)
            if r is None:
                continue
            if r["collided"]:
                arrived_wreck.add(vid)
                continue
            arrived_now += 1
            arrived_clean.add(vid)
            if r["in_zone"]:
                passed += 1
        self.arrived += arrived_now
        # 6. the network: per-vehicle getters
        ids = S.vehicle.getIDList()
        xs, ys, angles, speeds = [], [], [], []
        wait_sum = 0.0
        rv_index = []
        for i, vid in enumerate(ids):
            x, y = S.vehicle.getPosition(vid)
            v = S.vehicle.getSpeed(vid)
            angle = S.vehicle.getAngle(vid)
            w = S.vehicle.getWaitingTime(vid)
            xs.append(x)
            ys.append(y)
            angles.append(angle)
            speeds.append(v)
            wait_sum += w
            r = self.records.get(vid)
            if r is None:  # never seen departing: an HV
                r = self.records[vid] = {"rv": False, "in_zone": False, "collided": False,
                                         "trip_wait": 0.0}
            if w > 0:
                r["trip_wait"] += DT
            inside = self.in_zone(x, y)
            if r["in_zone"] and not inside and not r["collided"]:
                passed += 1
            r["in_zone"] = inside
            if r["rv"] and not (r["collided"] and self.collision_terminal):
                rv_index.append(i)
        n = len(ids)
        self.speed = dict(zip(ids, speeds))
        self.vehicle_steps += n
        mean_wait = wait_sum / n if n else 0.0
        if n or arrived_now:
            self.counted_steps += 1
            self.wait_mean_sum += mean_wait
        # 7. the paper's global reward
        r_thr = min(1.0, passed / THROUGHPUT_NORM) if passed > 0 else 0.0
        ncol = len(collided_now)
        r_col = 1.0 if ncol < 1 else -min(1.0, ncol / COLLISION_NORM)
        reward = ALPHA * r_thr + BETA * r_col + GAMMA * wait_term(mean_wait)
        self.return_sum += reward
        self.last_reward = reward
        # 8. the observations of the RVs that act next
        if self.obs_impl == "numpy":
            obs = self._observe_numpy(ids, xs, ys, angles, speeds, rv_index)
        else:
            obs = self._observe_loops(ids, xs, ys, angles, speeds, rv_index)
        self.rv_ids = list(obs.keys())
        # 9. per acted agent: reward and done
        rewards, dones = {}, {}
        for vid in actions:
            rewards[vid] = reward
            dones[vid] = vid not in obs and (vid in arrived_clean or
                                             (not self.collision_terminal and vid in arrived_wreck))
            if self.collision_terminal and vid in collided_now:
                dones[vid] = True
        return obs, rewards, dones, {"global_reward": reward, "vehicles": n}

    def _observe_numpy(self, ids, xs, ys, angles, speeds, rv_index):
        """Per RV, numpy over all vehicles: region mask, nearest first, normalize, pad."""
        np = self.np
        X = np.asarray(xs)
        Y = np.asarray(ys)
        th = np.radians(np.asarray(angles))
        FX, FY = np.sin(th), np.cos(th)  # forward; SUMO's angle: clockwise from north
        V = np.asarray(speeds)
        VX, VY = V * FX, V * FY
        inv_v = self.inv_v
        obs = {}
        for e in rv_index:
            fx, fy = FX[e], FY[e]
            rx, ry = fy, -fx  # right
            px = X - X[e]
            py = Y - Y[e]
            lat = px * rx + py * ry
            lon = px * fx + py * fy
            mask = (lat <= LATERAL_M) & (lat >= -LATERAL_M) & (lon <= FRONT_M) & (lon >= -REAR_M)
            mask[e] = False
            k = np.flatnonzero(mask)
            d2 = px[k] * px[k] + py[k] * py[k]
            rvx = VX[k] - VX[e]
            rvy = VY[k] - VY[e]
            feats = np.stack([lat[k] * (1.0 / LATERAL_M), lon[k],
                              (rvx * rx + rvy * ry) * inv_v, (rvx * fx + rvy * fy) * inv_v], axis=1)
            front = lon[k] >= 0
            o = np.empty(OBS_DIM, np.float32)
            for sel, slots, inv_len, pad, off in ((front, FRONT_SLOTS, 1.0 / FRONT_M, 1.0, 0),
                                                  (~front, REAR_SLOTS, 1.0 / REAR_M, -1.0,
                                                   4 * FRONT_SLOTS)):
                idx = np.flatnonzero(sel)
                idx = idx[np.argsort(d2[idx], kind="stable")[:slots]]
                block = np.full((slots, 4), pad)
                if len(idx):
                    f = feats[idx]
                    f[:, 1] *= inv_len
                    block[:len(idx)] = np.clip(f, -1.0, 1.0)
                o[off:off + 4 * slots] = block.ravel()
            obs[ids[e]] = o
        return obs

    def _observe_loops(self, ids, xs, ys, angles, speeds, rv_index):
        """Per RV, a Python loop over all vehicles (the paper's Env.py style)."""
        np = self.np
        n = len(ids)
        fwd = [(math.sin(math.radians(a)), math.cos(math.radians(a))) for a in angles]
        vel = [(speeds[i] * fwd[i][0], speeds[i] * fwd[i][1]) for i in range(n)]
        inv_v = self.inv_v
        obs = {}
        for e in rv_index:
            ex, ey = xs[e], ys[e]
            fx, fy = fwd[e]
            rx, ry = fy, -fx
            evx, evy = vel[e]
            front, rear = [], []
            for i in range(n):
                if i == e:
                    continue
                px, py = xs[i] - ex, ys[i] - ey
                lat = px * rx + py * ry
                if lat > LATERAL_M or lat < -LATERAL_M:
                    continue
                lon = px * fx + py * fy
                if lon > FRONT_M or lon < -REAR_M:
                    continue
                rvx, rvy = vel[i][0] - evx, vel[i][1] - evy
                c = (px * px + py * py, i, lat, lon, rvx * rx + rvy * ry, rvx * fx + rvy * fy)
                (front if lon >= 0 else rear).append(c)
            front.sort()
            rear.sort()
            o = []
            for cands, slots, inv_len, pad in ((front, FRONT_SLOTS, 1.0 / FRONT_M, 1.0),
                                               (rear, REAR_SLOTS, 1.0 / REAR_M, -1.0)):
                for s in range(slots):
                    if s < len(cands):
                        _, _, lat, lon, vlat, vlon = cands[s]
                        o += [clip1(lat * (1.0 / LATERAL_M)), clip1(lon * inv_len),
                              clip1(vlat * inv_v), clip1(vlon * inv_v)]
                    else:
                        o += [pad, pad, pad, pad]
            obs[ids[e]] = np.asarray(o, np.float32)
        return obs


def run_python(args) -> dict:
    import numpy as np

    sc = load_scenario(args.scenario_dir)
    env = PaperLoopEnv(sc, args.rules, args.penetration, args.obs_impl)
    t0 = time.perf_counter()
    obs = env.reset(args.seed)
    startup = time.perf_counter() - t0
    dump = {"vehicles": [], "reward": []} if args.dump else None
    agent_steps = 0
    last_ids, last_obs = [], None
    c0, t0 = time.process_time(), time.perf_counter()
    for _ in range(args.steps):
        if dump is not None:
            last_ids, last_obs = list(obs.keys()), (np.stack(list(obs.values())) if obs else None)
        actions = {vid: args.accel for vid in obs}
        agent_steps += len(actions)
        obs, rewards, dones, info = env.step(actions)
        if dump is not None:
            dump["vehicles"].append(info["vehicles"])
            dump["reward"].append(info["global_reward"])
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    version = env.S.getVersion()[1] if hasattr(env.S, "getVersion") else ""
    env.close()
    out = {"departed": env.departed, "arrived": env.arrived, "collisions": env.collisions,
           "vehicle_steps": env.vehicle_steps, "return_sum": env.return_sum,
           "avg_wait_s": env.wait_mean_sum / env.counted_steps if env.counted_steps else 0.0,
           "sumo": version}
    if dump is not None:
        write_dump(args.dump, dump, last_ids, last_obs)
    return finish(args, out, wall, cpu, startup, agent_steps)


# --- the binding -----------------------------------------------------------------------------


def run_binding(args) -> dict:
    import numpy as np

    import mtc

    cfg = {"learning_reward": "global"} if args.learning_reward == "global" else None
    t0 = time.perf_counter()
    env = mtc.ParallelEnv(args.scenario_dir, penetration=args.penetration, rules=args.rules,
                          observation="paper", seed=args.seed, horizon=args.steps, env=cfg)
    env.reset()
    startup = time.perf_counter() - t0
    dump = {"vehicles": [], "reward": []} if args.dump else None
    vehicle_steps = agent_steps = 0
    last_ids, last_obs = [], None
    c0, t0 = time.process_time(), time.perf_counter()
    while env.steps < args.steps:
        ids, obs = env.observations_array()
        if dump is not None:
            last_ids, last_obs = list(ids), (np.array(obs) if len(ids) else None)
        agent_steps += len(ids)
        r = env.step_arrays(ids, np.full(len(ids), args.accel, np.float32))
        vehicle_steps += r["vehicles"]
        if dump is not None:
            dump["vehicles"].append(r["vehicles"])
            dump["reward"].append(r["global_reward"])
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    m = env.metrics()
    out = {"departed": m.get("departed", 0), "arrived": m.get("arrived", 0),
           "collisions": m.get("collisions", 0), "vehicle_steps": vehicle_steps,
           "return_sum": m.get("mean_reward", 0.0) * env.steps,
           "avg_wait_s": m.get("avg_wait_s", 0.0), "speed_mode": env.speed_mode,
           "learning_reward": env.learning_reward}
    env.close()
    if dump is not None:
        write_dump(args.dump, dump, last_ids, last_obs)
    return finish(args, out, wall, cpu, startup, agent_steps)


def write_dump(path, dump, ids, obs):
    dump["ids"] = ids
    dump["obs"] = obs.tolist() if obs is not None else []
    with open(path, "w") as f:
        json.dump(dump, f)


def finish(args, out, wall, cpu, startup, agent_steps) -> dict:
    out.update({"variant": args.variant, "scenario": os.path.basename(args.scenario_dir.rstrip("/")),
                "steps": args.steps, "wall_s": wall, "cpu_s": cpu, "startup_s": startup,
                "steps_per_s": args.steps / wall if wall > 0 else float("inf"),
                "agent_steps": agent_steps,
                "mean_vehicles": out["vehicle_steps"] / args.steps})
    return out


# --- the parent: subprocesses, medians, the table ----------------------------------------------


def child_env(args) -> dict:
    env = dict(os.environ)
    env.setdefault("SUMO_HOME", "/usr/share/sumo")
    py = str(Path(args.build_dir) / "python")
    env["PYTHONPATH"] = py + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def impls_of(args) -> list:
    return ["loops", "numpy"] if args.obs_impl == "both" else [args.obs_impl]


def run_child(args, key, scenario_dir, dump=None) -> dict:
    """key: "binding" or "py-<impl>" (the Python loop with that observation implementation)."""
    variant, impl = ("binding", "loops") if key == "binding" else ("python", key[3:])
    cmd = [args.python, os.path.abspath(__file__), "--variant", variant,
           "--scenario-dir", scenario_dir, "--steps", str(args.steps), "--seed", str(args.seed),
           "--rules", args.rules, "--accel", repr(args.accel),
           "--penetration", repr(args.penetration), "--obs-impl", impl,
           "--learning-reward", args.learning_reward, "--build-dir", args.build_dir]
    if dump:
        cmd += ["--dump", dump]
    p = subprocess.run(cmd, env=child_env(args), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                       text=True)
    lines = [l for l in p.stdout.splitlines() if l.startswith(RESULT_MARK)]
    if p.returncode != 0 or not lines:
        sys.stderr.write(p.stdout[-4000:] + p.stderr[-4000:])
        raise SystemExit(f"bench_env: {key} on {scenario_dir} failed (exit {p.returncode})")
    r = json.loads(lines[-1][len(RESULT_MARK):])
    r["key"] = key
    return r


def verify(args, dirs) -> int:
    """Runs each variant once per scenario with dumps; compares traffic, rewards, observations."""
    import tempfile

    import numpy as np

    bad = 0
    if 0 < args.penetration < 1:
        print("note: with HVs the RV draws (and, rules paper, the human noise) use different "
              "RNGs in the two variants: traffic is expected to differ")
    keys = [f"py-{i}" for i in impls_of(args)]
    with tempfile.TemporaryDirectory() as tmp:
        for d in dirs:
            res, dumps = {}, {}
            for k in ["binding"] + keys:
                path = os.path.join(tmp, f"{k}.json")
                res[k] = run_child(args, k, d, dump=path)
                with open(path) as f:
                    dumps[k] = json.load(f)
            b = dumps["binding"]
            for k in keys:
                p = dumps[k]
                same_veh = b["vehicles"] == p["vehicles"]
                first = next((i for i, (x, y) in enumerate(zip(b["vehicles"], p["vehicles"]))
                              if x != y), 0)
                rdiff = max((abs(x - y) for x, y in zip(b["reward"], p["reward"])), default=0.0)
                same_ids = b["ids"] == p["ids"]
                odiff = (float(np.max(np.abs(np.asarray(b["obs"]) - np.asarray(p["obs"]))))
                         if same_ids and b["obs"] else (0.0 if same_ids else float("nan")))
                ok = same_veh and rdiff < 1e-6 and same_ids and odiff < 1e-5
                bad += not ok
                rb, rp = res["binding"], res[k]
                print(f"{os.path.basename(d)} binding vs {k}: vehicles per step "
                      f"{'identical' if same_veh else f'differ from step {first + 1}'}; "
                      f"departed {rb['departed']}/{rp['departed']}, "
                      f"arrived {rb['arrived']}/{rp['arrived']}, "
                      f"collisions {rb['collisions']}/{rp['collisions']}; "
                      f"max |global reward diff| {rdiff:.3g}; obs before the last step: "
                      f"{len(b['ids'])} agents, ids {'same' if same_ids else 'differ'}, "
                      f"max |diff| {odiff:.3g} -> {'OK' if ok else 'MISMATCH'}")
    return 1 if bad else 0


def fmt_rate(x):
    return f"{x:,.1f}"


def parent(args) -> int:
    dirs = []
    for sid in [s for s in args.scenarios.split(",") if s]:
        d = os.path.join(args.catalog, "scenarios", sid)
        if not os.path.isfile(os.path.join(d, "scenario.json")):
            raise SystemExit(f"bench_env: no scenario {sid} under {args.catalog}/scenarios")
        dirs.append(d)
    if args.verify:
        return verify(args, dirs)
    load0 = os.getloadavg()
    started = time.strftime("%Y-%m-%d %H:%M:%S")
    lr = ("global (the paper's R)" if args.learning_reward == "global"
          else "the rule set's default")
    py_keys = [f"py-{i}" for i in impls_of(args)]
    keys = ["binding"] + py_keys
    print("mtc bench_env: environment steps/s of the Python binding (mtc.ParallelEnv over the "
          "C++ env) vs a plain Python + libsumo loop")
    print(REFERENCE)
    print(f"rules {args.rules} (speed mode {39 if args.rules == 'paper' else 7}"
          f"{', human noise on HVs' if args.rules == 'paper' else ', no noise'}), "
          f"P_rv {args.penetration:g}, observation paper (60 floats), binding learning reward "
          f"{lr}, fixed action a = {args.accel:g} m/s^2 for every RV, steps {args.steps}, "
          f"repeats {args.repeats} (median), seed {args.seed}")
    print("Python loop: per-vehicle libsumo getters each step; its observation built with "
          + " and ".join({"loops": "pure Python loops (py-loops)",
                          "numpy": "numpy per RV (py-numpy)"}[i] for i in impls_of(args))
          + ("; ratio against the faster of the two" if len(py_keys) > 1 else ""))
    print(f"python {args.python}; {os.cpu_count()} CPUs; started {started}; load average at "
          f"start {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}")
    print("timed: the step loop only (SUMO start / env reset excluded); each run in its own "
          "process, the variants' order rotating per repeat")
    results = {os.path.basename(d): {k: [] for k in keys} for d in dirs}
    for rep in range(args.repeats):
        for d in dirs:
            order = keys[rep % len(keys):] + keys[:rep % len(keys)]
            for k in order:
                r = run_child(args, k, d)
                results[os.path.basename(d)][k].append(r)
                print(f"  run {rep + 1}/{args.repeats} {r['scenario']} {k:8s}: "
                      f"{fmt_rate(r['steps_per_s'])} steps/s ({r['wall_s']:.2f} s wall, "
                      f"{r['cpu_s']:.2f} s CPU), {r['vehicle_steps']} vehicle-steps, "
                      f"departed {r['departed']}, arrived {r['arrived']}, "
                      f"collisions {r['collisions']}", flush=True)
    load1 = os.getloadavg()
    print()
    head = (f"{'scenario':34s} {'veh(mean)':>9s} {'veh-steps B':>11s} {'veh-steps Py':>12s} "
            f"{'binding st/s':>12s} "
            + " ".join(f"{k + ' st/s':>13s}" for k in py_keys)
            + f" {'ratio':>7s} {'CPU ratio':>9s}")
    print(head)
    print("-" * len(head))
    summary = []
    med = lambda rs, k: statistics.median(r[k] for r in rs)  # noqa: E731
    for sid, rv in results.items():
        b = rv["binding"]
        b_rate, b_cpu = med(b, "steps_per_s"), med(b, "cpu_s")
        py_rate = {k: med(rv[k], "steps_per_s") for k in py_keys}
        best = max(py_keys, key=lambda k: py_rate[k])
        p = rv[best]
        row = {"scenario": sid, "mean_vehicles": med(b, "mean_vehicles"),
               "vehicle_steps_binding": med(b, "vehicle_steps"),
               "vehicle_steps_python": {k: med(rv[k], "vehicle_steps") for k in py_keys},
               "binding_steps_per_s": b_rate, "python_steps_per_s": py_rate,
               "ratio_against": best, "ratio": b_rate / py_rate[best],
               "cpu_ratio": med(p, "cpu_s") / b_cpu if b_cpu > 0 else float("nan")}
        summary.append(row)
        print(f"{sid:34s} {row['mean_vehicles']:9.1f} {row['vehicle_steps_binding']:11.0f} "
              f"{med(p, 'vehicle_steps'):12.0f} {fmt_rate(b_rate):>12s} "
              + " ".join(f"{fmt_rate(py_rate[k]):>13s}" for k in py_keys)
              + f" {row['ratio']:6.2f}x {row['cpu_ratio']:8.2f}x"
              + (f"  (vs {best})" if len(py_keys) > 1 else ""))
    print(f"ratio = binding steps/s / Python-loop steps/s (wall"
          f"{', the faster Python variant' if len(py_keys) > 1 else ''}); CPU ratio = its CPU s / "
          f"binding CPU s; medians over {args.repeats} run(s); veh(mean) = vehicles in the "
          f"network per step; veh-steps = sum over steps of vehicles in the network")
    print(f"load average at end {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}; finished "
          f"{time.strftime('%Y-%m-%d %H:%M:%S')}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"config": vars(args), "load_start": load0, "load_end": load1,
                       "summary": summary, "runs": results}, f, indent=1)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--catalog", default=DEFAULT_CATALOG)
    ap.add_argument("--scenarios", default=DEFAULT_SCENARIOS, help="comma-separated scenario ids")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--rules", choices=("mtc", "paper"), default="mtc",
                    help="mtc: speed mode 7, no noise (default, comparable traffic); paper: 39 + noise")
    ap.add_argument("--accel", type=float, default=2.0,
                    help="the fixed acceleration of every RV (m/s^2; 0 would freeze them)")
    ap.add_argument("--penetration", type=float, default=1.0)
    ap.add_argument("--obs-impl", choices=("both", "loops", "numpy"), default="both",
                    help="the Python loop's observation: pure Python loops, numpy per RV, or both "
                         "(default; the ratio is taken against the faster)")
    ap.add_argument("--learning-reward", choices=("global", "rules"), default="global",
                    help="binding: 'global' (the paper's R, as the Python loop) or the rule set's")
    ap.add_argument("--build-dir", default=os.environ.get("MTC_BUILD_DIR", str(REPO / "build")))
    ap.add_argument("--python", default=sys.executable, help="interpreter of the subprocesses")
    ap.add_argument("--json", help="also write the results here")
    ap.add_argument("--verify", action="store_true",
                    help="run each variant once with dumps and compare traffic, reward, observations")
    ap.add_argument("--variant", choices=("binding", "python"), help=argparse.SUPPRESS)
    ap.add_argument("--scenario-dir", help=argparse.SUPPRESS)
    ap.add_argument("--dump", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.steps < 1 or args.repeats < 1:
        ap.error("--steps and --repeats must be >= 1")
    if args.variant is None:
        return parent(args)
    if args.variant == "binding":
        sys.path.insert(0, str(Path(args.build_dir) / "python"))
        res = run_binding(args)
    else:
        res = run_python(args)
    print(RESULT_MARK + json.dumps(res), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
