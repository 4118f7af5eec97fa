"""mtc-export POLICY.pb --format npz|torchscript [--out FILE]

Writes a policy file for use outside mtc:
  npz          W0, b0, W1, b1, ... (W: (out, in) float32) and obs_dim, act_dim,
               action_scale, version, rules, observation, learning_reward;
               the deterministic action is action_scale * tanh(first act_dim
               outputs), ReLU after every layer but the last
  torchscript  a scripted torch.nn.Module: forward(obs (n, obs_dim)) -> (n, act_dim)
Exit codes: 0 written, 1 the policy file is missing or bad, 2 usage.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile

import numpy as np


def _atomic(out: str, write) -> None:
    d = os.path.dirname(os.path.abspath(out))
    fd, tmp = tempfile.mkstemp(dir=d, prefix="mtc-export-", suffix=".part")
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, out)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def export(path: str, fmt: str, out: str) -> str:
    from .policy import load_policy, read_policy_file

    if fmt == "npz":
        pf = read_policy_file(path)
        arrays = {}
        for i, (W, b) in enumerate(pf.layers):
            arrays[f"W{i}"], arrays[f"b{i}"] = W, b
        meta = dict(obs_dim=pf.obs_dim, act_dim=pf.act_dim, action_scale=pf.action_scale,
                    version=pf.version, rules=pf.rules, observation=pf.observation,
                    learning_reward=pf.learning_reward, layers=len(pf.layers))
        arrays.update({k: np.asarray(v) for k, v in meta.items()})

        def write(tmp):
            with open(tmp, "wb") as f:
                np.savez(f, **arrays)
    elif fmt == "torchscript":
        import torch

        scripted = torch.jit.script(load_policy(path))

        def write(tmp):
            scripted.save(tmp)
    else:
        raise ValueError(f"--format: {fmt!r}, want npz or torchscript")
    _atomic(out, write)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="mtc-export", description=__doc__.split("\n\n")[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("policy", help="policy file (binary mtc.v1.PolicyWeights)")
    ap.add_argument("--format", required=True, choices=["npz", "torchscript"])
    ap.add_argument("--out", help="output file (default: POLICY with .npz or .pt)")
    a = ap.parse_args(argv)
    out = a.out or os.path.splitext(a.policy)[0] + (".npz" if a.format == "npz" else ".pt")
    try:
        export(a.policy, a.format, out)
    except (OSError, ValueError) as e:
        print(f"mtc-export: {e}", file=sys.stderr)
        return 1
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
