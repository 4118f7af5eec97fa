"""Drive a trained policy on one scenario and print the paper's metrics.

  PYTHONPATH=build/python /usr/bin/python3 python/examples/drive_policy.py \
      --scenario CATALOG/scenarios/test-roundabout-map-2-1000 [--policy models/mtc-conflict-v4.pb]

Trains nothing: the robot vehicles follow the policy's deterministic action
(the worker's C++ inference, or --torch for mtc.load_policy), the env runs
under the rules and observation the policy file records.
"""

import argparse
from pathlib import Path

import numpy as np

import mtc

REPO = Path(__file__).resolve().parents[2]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", required=True, help="scenario directory")
    ap.add_argument("--policy", default=str(REPO / "models" / "mtc-conflict-v4.pb"))
    ap.add_argument("--penetration", type=float, default=1.0)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--torch", action="store_true", help="act with the PyTorch module")
    a = ap.parse_args()

    if a.torch:
        import torch

        module = mtc.load_policy(a.policy)

        def act(obs):
            with torch.no_grad():
                return module(torch.from_numpy(obs)).numpy()[:, 0]
    else:
        act = mtc.NativePolicy(a.policy).act

    with mtc.ParallelEnv(a.scenario, penetration=a.penetration, policy=a.policy,
                         horizon=a.steps, seed=a.seed) as env:
        env.reset()
        while env.steps < env.horizon:
            ids, obs = env.observations_array()
            env.step_arrays(ids, act(obs) if ids else np.zeros(0, np.float32))
        m = env.metrics()
    print(f"{m['scenario_id']}  rules {m['rules']}  observation {m['observation']}  "
          f"{a.penetration:.0%} RV  {m['steps']} steps  seed {a.seed}")
    print(f"throughput rate     {1000 * m['throughput_rate']:.2f} x10^-3 per step")
    print(f"average wait        {m['avg_wait_s']:.2f} s")
    print(f"collisions          {m['collisions']} ({m['collisions_per_1000']:.1f} per 1000 vehicles)")
    print(f"departed / arrived  {m['departed']} / {m['arrived']}")


if __name__ == "__main__":
    main()
