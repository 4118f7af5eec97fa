"""Step the environment with random accelerations (the PettingZoo dict API).

  PYTHONPATH=build/python /usr/bin/python3 python/examples/random_actions.py \
      --scenario CATALOG/scenarios/test-intersection-map-10-1000
"""

import argparse

import mtc


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", required=True, help="scenario directory")
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rules", default="mtc", choices=["mtc", "paper"])
    a = ap.parse_args()

    env = mtc.ParallelEnv(a.scenario, rules=a.rules, horizon=a.steps, seed=a.seed)
    obs, infos = env.reset()
    total, ended, most = 0.0, 0, 0
    while env.steps < env.horizon:
        actions = {agent: env.action_space(agent).sample() for agent in env.agents}
        obs, rewards, terminations, truncations, infos = env.step(actions)
        total += sum(rewards.values())
        ended += sum(terminations.values())
        most = max(most, len(env.agents))
    m = env.metrics()
    env.close()
    print(f"{m['scenario_id']}: {m['steps']} steps, at most {most} agents at once, "
          f"{ended} terminated, learning reward {total:.1f} in all")
    print(f"throughput rate {1000 * m['throughput_rate']:.2f} x10^-3, wait {m['avg_wait_s']:.2f} s, "
          f"collisions {m['collisions_per_1000']:.1f} per 1000")


if __name__ == "__main__":
    main()
