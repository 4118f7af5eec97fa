"""mtc.ParallelEnv against the PettingZoo parallel protocol, and its errors."""

import json
import math
import subprocess

import numpy as np
import pytest

import mtc


def run_episode(env, seed, steps, rng_seed=0):
    """Random actions; checks the protocol every step; returns a trace for determinism."""
    rng = np.random.default_rng(rng_seed)
    obs, infos = env.reset(seed=seed)
    assert set(obs) == set(env.agents) == set(infos)
    alive = set(env.agents)
    ended = set()
    trace = []
    saw_agents = saw_end = False
    for _ in range(steps):
        for a in env.agents:
            assert env.observation_space(a).contains(obs[a]), a
        actions = {a: env.action_space(a).sample() * 0 + rng.uniform(-3, 3, 1).astype(np.float32)
                   for a in env.agents}
        acted = set(actions)
        obs, rew, term, trunc, info = env.step(actions)
        # Exactly the agents that acted get rewards, terminations, truncations and infos.
        assert set(rew) == set(term) == set(trunc) == set(info) == acted
        saw_agents |= bool(acted)
        for a in acted:
            assert isinstance(rew[a], float) and math.isfinite(rew[a])
            if term[a] or trunc[a]:
                saw_end = True
                assert a not in env.agents, f"{a} ended but still acts"
                assert a in obs  # its final observation
                ended.add(a)
            else:
                assert a in env.agents, f"{a} neither ended nor acts"
        # Agents never come back; newcomers are new.
        for a in env.agents:
            assert a not in ended, f"{a} came back"
            assert a in obs
        alive = set(env.agents)
        assert alive <= set(env.possible_agents)
        trace.append((tuple(env.agents), tuple(round(rew[a], 6) for a in sorted(rew)),
                      obs[env.agents[0]].tobytes() if env.agents else b""))
        if not env.agents and env.steps >= env.horizon:
            break
    return trace, saw_agents, saw_end


@pytest.mark.parametrize("which", ["roundabout", "intersection"])
def test_parallel_api_protocol_and_determinism(request, which):
    scen = request.getfixturevalue(which)
    env = mtc.ParallelEnv(scen, penetration=1.0, horizon=200, seed=5)
    assert env.observation_space("x").shape == (60,)
    assert env.action_space("x").shape == (1,)
    assert env.rules == "mtc" and env.observation == "paper" and env.speed_mode == 7
    t1, saw_agents, saw_end = run_episode(env, seed=5, steps=200)
    assert saw_agents and saw_end, "an episode of 200 steps at 1000 veh/h has RVs that leave"
    assert env.agents == [] and env.steps == 200
    m = env.metrics()
    assert m["steps"] == 200 and m["departed"] > 0 and m["seed"] == 5
    t2, _, _ = run_episode(env, seed=5, steps=200)
    assert t1 == t2, "same seed, same actions: same episode"
    t3, _, _ = run_episode(env, seed=6, steps=200)
    assert t3 != t1
    env.close()


def test_horizon_truncates_every_agent(roundabout):
    with mtc.ParallelEnv(roundabout, horizon=30, seed=1) as env:
        env.reset()
        while True:
            acts = {a: 0.0 for a in env.agents}
            obs, rew, term, trunc, info = env.step(acts)
            if env.steps == 30:
                break
        assert acts, "RVs act at step 30"
        assert all(trunc[a] or term[a] for a in acts)
        assert env.agents == []
        assert all("episode" in info[a] for a in acts)
        with pytest.raises(RuntimeError, match="episode is over"):
            env.step({})


def test_conflict_observation_and_paper_rules(roundabout):
    with mtc.ParallelEnv(roundabout, rules="paper", observation="conflict", horizon=20) as env:
        assert env.observation_space("a").shape == (88,)
        assert env.rules == "paper" and env.speed_mode == 39 and env.learning_reward == "global"
        env.reset(seed=2)
        for _ in range(20):
            _, rew, *_ = env.step({a: 1.0 for a in env.agents})
            if len(rew) > 1:  # the paper's global reward: shared by every RV
                assert len(set(rew.values())) == 1


def test_shield_and_collision_kinds_in_metrics(roundabout):
    """env safety "shield": interventions counted, kinds sum to the collisions."""
    with mtc.ParallelEnv(roundabout, safety="shield", horizon=200) as env:
        env.reset(seed=3)
        while env.agents or env.steps < env.horizon:
            env.step({a: 10.0 for a in env.agents})
            if env.steps >= env.horizon:
                break
        m = env.metrics()
    assert m["safety"] == "shield"
    assert m["shield_interventions"] > 0
    kinds = sum(m.get(k, 0) for k in ("collisions_same_lane", "collisions_junction_foe",
                                      "collisions_junction_same_movement",
                                      "collisions_junction_non_foe", "collisions_unplaced"))
    assert kinds == m.get("collisions", 0)
    who = sum(m.get(k, 0) for k in ("collisions_rv_rv", "collisions_rv_hv", "collisions_hv_hv"))
    assert who == m.get("collisions", 0)
    with pytest.raises(ValueError, match="env.safety"):
        mtc.ParallelEnv(roundabout, safety="helmet")


def test_step_arrays_matches_step(roundabout):
    env = mtc.ParallelEnv(roundabout, horizon=60, seed=3)
    env.reset()
    a_trace = []
    while env.steps < 60:
        ids, o = env.observations_array()
        r = env.step_arrays(ids, np.full(len(ids), 2.0, np.float32))
        a_trace.append((tuple(r["acted"]), r["rewards"].tobytes()))
    env.reset(seed=3)
    b_trace = []
    while env.steps < 60:
        acts = {a: 2.0 for a in env.agents}
        _, rew, *_ = env.step(acts)
        b_trace.append((tuple(acts), np.array([rew[a] for a in acts], np.float32).tobytes()))
    assert a_trace == b_trace
    env.close()


def test_bad_input_raises_and_env_stays_usable(roundabout, catalog, policy_path, tmp_path):
    env = mtc.ParallelEnv(roundabout, horizon=100, seed=1)
    env.reset()
    while not env.agents:
        env.step({})
    ids, _ = env.observations_array()
    with pytest.raises(ValueError, match="actions: shape"):
        env.step_arrays(ids, np.zeros(len(ids) + 1, np.float32))
    with pytest.raises(ValueError, match="not an agent"):
        env.step_arrays(ids[:-1] + ["no-such-vehicle"], np.zeros(len(ids), np.float32))
    with pytest.raises(ValueError, match="not a finite number"):
        env.step_arrays(ids, np.full(len(ids), np.nan, np.float32))
    with pytest.raises(ValueError, match="no action for agent"):
        env.step({})
    with pytest.raises(ValueError, match=r"actions\["):
        env.step({a: [1.0, 2.0] for a in ids})
    # Still usable after every refusal.
    obs, rew, *_ = env.step({a: 0.0 for a in ids})
    assert set(rew) == set(ids)
    env.close()
    with pytest.raises(RuntimeError, match="closed"):
        env.step({})
    # Construction errors name the field.
    with pytest.raises(FileNotFoundError, match="scenario_dir"):
        mtc.ParallelEnv(str(tmp_path / "nowhere"))
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises((ValueError, FileNotFoundError, RuntimeError), match="scenario_dir"):
        mtc.ParallelEnv(str(empty))
    with pytest.raises(ValueError, match="rules"):
        mtc.ParallelEnv(roundabout, rules="nonsense")
    with pytest.raises(ValueError, match="observation"):
        mtc.ParallelEnv(roundabout, observation="pixels")
    with pytest.raises(ValueError, match="penetration"):
        mtc.ParallelEnv(roundabout, penetration=1.5)
    with pytest.raises(ValueError, match="no_such_field"):
        mtc.ParallelEnv(roundabout, env={"no_such_field": 1})
    # A policy trained on the conflict observation refuses the paper's 60 floats.
    with pytest.raises(ValueError, match="observation"):
        mtc.ParallelEnv(roundabout, policy=policy_path, observation="paper")
    # The process stays usable: a new env runs.
    env2 = mtc.ParallelEnv(roundabout, horizon=5)
    env2.reset(seed=0)
    env2.step({a: 0.0 for a in env2.agents})
    env2.close()


def test_one_simulation_per_process(roundabout, intersection):
    a = mtc.ParallelEnv(roundabout, horizon=10)
    b = mtc.ParallelEnv(intersection, horizon=10)
    a.reset(seed=0)
    with pytest.raises(RuntimeError, match="one per process"):
        b.reset(seed=0)
    a.close()
    b.reset(seed=0)  # free once the other closed
    b.close()


def test_subproc_vec_env(roundabout, intersection):
    with mtc.SubprocVecEnv(2, [roundabout, intersection], seed=4, horizon=40) as venv:
        starts = venv.reset()
        assert len(starts) == 2
        for _ in range(40):
            outs = venv.step_arrays([(ids, np.ones(len(ids), np.float32))
                                     for ids, _ in starts])
            starts = [(o["ids"], o["obs"]) for o in outs]
        ms = venv.metrics()
        assert [m["scenario_id"] for m in ms] == ["synth-roundabout-4leg-1000",
                                                  "synth-intersection-4leg-1000"]
        assert all(m["steps"] == 40 for m in ms)
    # The same as one env in this process with the same seed.
    with mtc.ParallelEnv(roundabout, horizon=40, seed=4) as env:
        env.reset()
        while env.steps < 40:
            ids, _ = env.observations_array()
            env.step_arrays(ids, np.ones(len(ids), np.float32))
        single = env.metrics()
    assert {k: v for k, v in single.items() if k != "wall_s"} == \
        {k: v for k, v in ms[0].items() if k != "wall_s"}


def test_policy_in_env_matches_mtc_worker_rollout(roundabout, policy_path, bin_dir):
    """ParallelEnv driven by the C++ policy gives mtc-worker rollout's metrics, exactly."""
    steps, seed = 300, 7
    out = subprocess.run(
        [str(bin_dir / "mtc-worker"), "rollout", "--scenario", roundabout, "--policy", policy_path,
         "--penetration", "1", "--steps", str(steps), "--seed", str(seed), "--log", "error"],
        check=True, capture_output=True, text=True)
    worker = json.loads(out.stdout)
    policy = mtc.NativePolicy(policy_path)
    with mtc.ParallelEnv(roundabout, policy=policy_path, horizon=steps, seed=seed) as env:
        assert env.observation == "conflict" and env.rules == "mtc"
        env.reset()
        while env.steps < steps:
            ids, o = env.observations_array()
            env.step_arrays(ids, policy.act(o))
        ours = env.metrics()
    assert worker["departed"] > 50 and worker["arrived"] > 0
    skip = {"wall_s", "policy_ref", "seed"}
    for k, v in worker.items():
        if k in skip:
            continue
        assert ours[k] == v, f"{k}: ParallelEnv {ours[k]!r}, mtc-worker rollout {v!r}"
    assert int(worker["seed"]) == ours["seed"]
