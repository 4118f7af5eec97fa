"""The mtc environment in Python: PettingZoo's parallel API over the C++ Env.

``ParallelEnv`` drives ``mtc::worker::Env`` on libsumo through the native
module (``mtc._mtc.NativeEnv``): the same code as ``mtc-worker rollout`` and
``mtc-worker train``, so rules, observation, rewards and metrics are the
worker's. Agents are the robot vehicles (RVs), named by their SUMO vehicle
ids; they appear when they depart and leave when they arrive, collide (rule
set ``mtc``) or vanish (teleport).

``step(actions)`` returns five dicts in PettingZoo's shape. ``rewards``,
``terminations``, ``truncations`` and ``infos`` hold exactly the agents that
acted. ``observations`` holds the agents that act next and, for an agent
that acted and ended, its final observation. ``terminations[a]`` is True when
``a`` left the network or collided (its own penalty is in its reward);
``truncations[a]`` when the horizon was reached or ``a`` vanished. The
reward is the learning reward of the rule set (``mtc``: per agent, every
step <= 0; ``paper``: the global reward shared by all); the paper's global
reward and, at the episode's end, its metrics are in ``infos``.

``step_arrays(ids, actions)`` is the same step with NumPy arrays and no
per-agent dicts (for learners).

libsumo holds one simulation per process: one ``ParallelEnv`` runs at a
time in a process (a second one's ``reset`` raises RuntimeError). For
several, ``SubprocVecEnv`` runs each in its own process.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import xml.etree.ElementTree as ET
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from . import spaces

_UINT64_FIELDS = ("seed",)  # protobuf JSON prints uint64 as strings


def _native():
    from . import _mtc  # the C++ extension, imported when an env is made

    return _mtc


def _metrics_dict(m: Dict[str, Any]) -> Dict[str, Any]:
    for k in _UINT64_FIELDS:
        if k in m and isinstance(m[k], str):
            m[k] = int(m[k])
    return m


def _route_vehicle_ids(scenario_dir: str) -> List[str]:
    """Ids of the vehicles and trips in the scenario's routes (possible agents)."""
    route = None
    meta = os.path.join(scenario_dir, "scenario.json")
    if os.path.isfile(meta):
        with open(meta) as f:
            rp = json.load(f).get("route_path")
        if rp:
            route = os.path.join(scenario_dir, rp)
    if route is None:
        found = [n for n in sorted(os.listdir(scenario_dir)) if n.endswith(".rou.xml")]
        route = os.path.join(scenario_dir, found[0]) if found else None
    if route is None or not os.path.isfile(route):
        return []
    ids = []
    for _, el in ET.iterparse(route):
        if el.tag in ("vehicle", "trip") and "id" in el.attrib:
            ids.append(el.attrib["id"])
        el.clear()
    return ids


class ParallelEnv:
    """PettingZoo-style parallel multi-agent env over one mtc scenario.

    Args:
      scenario_dir: a scenario directory (``scenario.json``, or one
        ``*.net.xml`` and one ``*.rou.xml``), e.g. one of a catalog's
        ``scenarios/<id>``.
      penetration: RV share P_rv (each departing vehicle is an RV with this
        probability, seeded).
      rules: ``"mtc"`` (default: speed mode 7 for every vehicle, no noise,
        per-agent learning reward) or ``"paper"`` (the authors' code).
      observation: ``"paper"`` (60 floats, default) or ``"conflict"`` (88).
      safety: ``"off"`` (default) or ``"shield"``: the safety layer between
        the RVs' actions and SUMO (worker/shield.h); ``metrics()`` then counts
        its interventions, and collisions by kind either way.
      seed: the seed of the first ``reset()`` without one; later resets
        without a seed take the next integers.
      horizon: steps per episode.
      traffic_lights: the TL baseline (static signals, penetration 0).
      policy: a policy file; the rules, observation, learning reward and
        safety layer it records fill those not given, and one given differently is refused
        (ValueError naming both), as ``mtc-worker rollout --policy`` does.
      env: further ``mtc.v1.EnvConfig`` fields by their proto names, e.g.
        ``{"speed_mode": 39, "zone_halt_cost": 0.5, "reward_gamma": 5}``.
      render_mode: only ``None`` (``mtc-worker rollout --gui`` is the viewer).
    """

    metadata = {"name": "mtc_parallel_v1", "render_modes": [], "is_parallelizable": True}

    def __init__(
        self,
        scenario_dir: str,
        penetration: float = 1.0,
        rules: Optional[str] = None,
        observation: Optional[str] = None,
        safety: Optional[str] = None,
        seed: int = 0,
        horizon: int = 3000,
        traffic_lights: bool = False,
        policy: Optional[str] = None,
        env: Optional[Dict[str, Any]] = None,
        render_mode: Optional[str] = None,
    ):
        if render_mode is not None:
            raise ValueError(
                f"render_mode: {render_mode!r} is not supported (None only); "
                "watch a policy with `mtc-worker rollout --gui`"
            )
        if not os.path.isdir(scenario_dir):
            raise FileNotFoundError(f"scenario_dir: {scenario_dir}: no such directory")
        cfg = dict(env or {})
        for name, value in (("rules", rules), ("observation", observation), ("safety", safety)):
            if value is not None:
                if not isinstance(value, str):
                    raise ValueError(f"{name}: want a string, got {type(value).__name__}")
                cfg[name] = value
        if not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed: want an integer >= 0, got {seed!r}")
        if not isinstance(horizon, (int, np.integer)):
            raise ValueError(f"horizon: want an integer, got {horizon!r}")
        self.render_mode = None
        self.scenario_dir = scenario_dir
        self._native_env = _native().NativeEnv(
            scenario_dir, json.dumps(cfg), float(penetration), bool(traffic_lights),
            int(horizon), policy or "")
        self._next_seed = int(seed)
        self._seed = None
        self._possible = None
        self._obs_space = spaces.Box(-np.inf, np.inf, (self._native_env.obs_dim,), np.float32)
        limit = self._native_env.action_limit
        self._act_space = spaces.Box(-limit, limit, (1,), np.float32)
        self.penetration = float(penetration)
        self.traffic_lights = bool(traffic_lights)
        self.agents: List[str] = []
        self._obs_array = np.zeros((0, self._native_env.obs_dim), np.float32)
        self.last_step: Dict[str, Any] = {}

    # --- the PettingZoo parallel API ---------------------------------------------------------

    @property
    def possible_agents(self) -> List[str]:
        """Every vehicle of the scenario's routes (which become RVs is drawn per episode)."""
        if self._possible is None:
            self._possible = _route_vehicle_ids(self.scenario_dir)
        return self._possible

    @property
    def max_num_agents(self) -> int:
        return len(self.possible_agents)

    @property
    def num_agents(self) -> int:
        return len(self.agents)

    def observation_space(self, agent: str):
        return self._obs_space

    def action_space(self, agent: str):
        return self._act_space

    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None):
        """Starts an episode: ``(observations, infos)`` of the agents that act first."""
        if seed is not None:
            if not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ValueError(f"seed: want an integer >= 0, got {seed!r}")
            self._next_seed = int(seed)
        self._seed = self._next_seed
        self._next_seed += 1
        ids, obs = self._native_env.reset(self._seed)
        self.agents = list(ids)
        self._obs_array = obs
        self.last_step = {}
        return {a: obs[i] for i, a in enumerate(ids)}, {a: {} for a in ids}

    def step(self, actions: Dict[str, Any]):
        """One step with an acceleration (m/s^2) per current agent."""
        if not isinstance(actions, dict):
            raise ValueError(f"actions: want a dict agent -> action, got {type(actions).__name__}")
        ids = list(actions.keys())
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions: no action for agent(s) {missing[:5]}")
        values = np.empty(len(ids), np.float32)
        for i, a in enumerate(ids):
            v = np.asarray(actions[a], dtype=np.float32).reshape(-1)
            if v.shape != (1,):
                raise ValueError(f"actions[{a!r}]: shape {np.shape(actions[a])}, want (1,) or a scalar")
            values[i] = v[0]
        r = self.step_arrays(ids, values)
        acted = r["acted"]
        obs = {a: r["obs"][i] for i, a in enumerate(r["ids"])}
        rewards, terms, truncs, infos = {}, {}, {}, {}
        common = {"global_reward": r["global_reward"], "step": r["step"]}
        if r["episode_over"]:
            common["episode"] = self.metrics()
        for i, a in enumerate(acted):
            rewards[a] = float(r["rewards"][i])
            terms[a] = bool(r["terminated"][i])
            truncs[a] = bool(r["truncated"][i])
            infos[a] = dict(common)
            if terms[a] or truncs[a]:
                obs[a] = r["next_obs"][i]
        return obs, rewards, terms, truncs, infos

    def render(self):
        return None

    def close(self):
        self._native_env.close()
        self.agents = []

    def state(self):
        raise NotImplementedError("mtc has no global state vector (agents observe locally)")

    # --- arrays ------------------------------------------------------------------------------

    def step_arrays(self, ids: Sequence[str], actions) -> Dict[str, Any]:
        """One step with arrays: ``ids`` the current agents (any order), ``actions`` (n,).

        Returns a dict: ``acted`` (the agents that acted, in the env's order),
        ``rewards``, ``terminated``, ``truncated`` (n,) and ``next_obs`` (n,
        obs_dim) for them; ``ids`` and ``obs`` (m, obs_dim) of the agents that
        act next; ``global_reward``, ``step``, ``vehicles``, ``episode_over``.
        """
        r = self._native_env.step(list(ids), np.asarray(actions, dtype=np.float32))
        self.agents = list(r["ids"])
        self._obs_array = r["obs"]
        self.last_step = {k: r[k] for k in ("global_reward", "step", "vehicles", "episode_over")}
        return r

    def observations_array(self):
        """(ids, obs (n, obs_dim) float32) of the agents that act next, without stepping."""
        return list(self.agents), self._obs_array

    def metrics(self) -> Dict[str, Any]:
        """The episode's metrics so far (mtc.v1.EpisodeMetrics fields, snake_case)."""
        m = _metrics_dict(self._native_env.metrics())
        m["method"] = "tl" if self.traffic_lights else ("policy" if self.penetration > 0 else "notl")
        return m

    # --- what it runs under ------------------------------------------------------------------

    @property
    def obs_dim(self) -> int:
        return self._native_env.obs_dim

    @property
    def rules(self) -> str:
        return self._native_env.rules

    @property
    def observation(self) -> str:
        return self._native_env.observation

    @property
    def learning_reward(self) -> str:
        return self._native_env.learning_reward

    @property
    def speed_mode(self) -> int:
        return self._native_env.speed_mode

    @property
    def scenario_id(self) -> str:
        return self._native_env.scenario_id

    @property
    def horizon(self) -> int:
        return self._native_env.horizon

    @property
    def steps(self) -> int:
        return self._native_env.steps

    @property
    def seed(self) -> Optional[int]:
        """The seed of the current episode (None before the first reset)."""
        return self._seed

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# --- several envs: one process each ----------------------------------------------------------


def _subproc_main(conn, kwargs):
    try:
        env = ParallelEnv(**kwargs)
    except Exception as e:  # reported to the parent, which raises it
        conn.send(("error", e))
        conn.close()
        return
    conn.send(("ok", env.obs_dim))
    while True:
        try:
            cmd, arg = conn.recv()
        except EOFError:
            break
        try:
            if cmd == "reset":
                env.reset(seed=arg)
                out = env.observations_array()
            elif cmd == "step":
                out = env.step_arrays(*arg)
            elif cmd == "metrics":
                out = env.metrics()
            elif cmd == "close":
                env.close()
                conn.send(("ok", None))
                break
            else:
                raise ValueError(f"unknown command {cmd!r}")
            conn.send(("ok", out))
        except Exception as e:
            conn.send(("error", e))
    conn.close()


class SubprocVecEnv:
    """``n`` ParallelEnvs, each in its own process (libsumo: one simulation per process).

    ``scenario_dir`` is one directory for all or a list of ``n``; ``seed`` is
    the first env's seed, env ``i`` gets ``seed + i``; other keyword
    arguments go to every ``ParallelEnv``. Calls take and return lists, one
    entry per env, and run the envs in parallel.
    """

    def __init__(self, n: int, scenario_dir, seed: int = 0, start_method: str = "spawn", **kwargs):
        if not isinstance(n, int) or n < 1:
            raise ValueError(f"n: want an integer >= 1, got {n!r}")
        dirs = [scenario_dir] * n if isinstance(scenario_dir, (str, os.PathLike)) else list(scenario_dir)
        if len(dirs) != n:
            raise ValueError(f"scenario_dir: {len(dirs)} directories for n={n} envs")
        ctx = mp.get_context(start_method)
        self._conns, self._procs = [], []
        self.closed = False
        for i in range(n):
            parent, child = ctx.Pipe()
            kw = dict(kwargs, scenario_dir=str(dirs[i]), seed=seed + i)
            p = ctx.Process(target=_subproc_main, args=(child, kw), daemon=True)
            p.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(p)
        self.obs_dims = [self._receive(c) for c in self._conns]
        self.num_envs = n

    def _receive(self, conn):
        try:
            status, value = conn.recv()
        except EOFError:
            raise RuntimeError("SubprocVecEnv: an env process died") from None
        if status == "error":
            raise value
        return value

    def _call(self, cmd, args):
        if self.closed:
            raise RuntimeError("SubprocVecEnv: closed")
        for c, a in zip(self._conns, args):
            c.send((cmd, a))
        # Every env's reply is read before an error is raised, so that the
        # next call does not read this one's answers.
        replies = []
        for i, c in enumerate(self._conns):
            try:
                status, value = c.recv()
            except EOFError:
                status, value = "error", RuntimeError(f"SubprocVecEnv: env {i}'s process died")
            replies.append((status, value))
        for status, value in replies:
            if status == "error":
                raise value
        return [value for _, value in replies]

    def reset(self, seeds: Optional[Sequence[Optional[int]]] = None):
        """[(ids, obs (n_i, obs_dim))] per env."""
        return self._call("reset", seeds if seeds is not None else [None] * self.num_envs)

    def step_arrays(self, ids_and_actions: Sequence):
        """[(ids, actions)] per env -> [step_arrays dict] per env."""
        if len(ids_and_actions) != self.num_envs:
            raise ValueError(f"ids_and_actions: {len(ids_and_actions)} entries for {self.num_envs} envs")
        return self._call("step", [(list(i), np.asarray(a, np.float32)) for i, a in ids_and_actions])

    def metrics(self):
        return self._call("metrics", [None] * self.num_envs)

    def close(self):
        if self.closed:
            return
        for c in self._conns:
            try:
                c.send(("close", None))
                c.recv()
            except (EOFError, OSError, BrokenPipeError):
                pass
        for p in self._procs:
            p.join(timeout=10)
            if p.is_alive():
                p.kill()
        self.closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
