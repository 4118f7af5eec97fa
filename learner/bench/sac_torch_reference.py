#!/usr/bin/python3
"""PyTorch reference for mtc-bench-learner: the same SAC update as
learner/sac.cc (twin critics + targets with Polyak averaging, tanh-squashed
Gaussian actor with clamped log-std, learned temperature, Adam, importance
weights), on one fixed random batch, single thread, CPU.

Prints one JSON line: {"updates_per_s": [per round], "median": ..., ...}.
Run with Debian's interpreter (/usr/bin/python3) and python3-torch.
"""
import argparse
import json
import math
import statistics
import sys
import time


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--obs", type=int, default=60)
    p.add_argument("--act", type=int, default=1)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--hidden", default="256,256")
    p.add_argument("--rounds", type=int, default=7)
    p.add_argument("--updates-per-round", type=int, default=50)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()

    try:
        import torch
        import torch.nn as nn
    except ImportError as e:  # reported by the C++ benchmark as "unavailable"
        print(json.dumps({"error": "torch not importable: %s" % e}))
        return 3

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    hidden = [int(h) for h in args.hidden.split(",")]

    def mlp(inp, out):
        layers, last = [], inp
        for h in hidden:
            layers += [nn.Linear(last, h), nn.ReLU()]
            last = h
        layers.append(nn.Linear(last, out))
        return nn.Sequential(*layers)

    obs_dim, act_dim, bsz = args.obs, args.act, args.batch
    actor = mlp(obs_dim, 2 * act_dim)
    q1, q2 = mlp(obs_dim + act_dim, 1), mlp(obs_dim + act_dim, 1)
    t1, t2 = mlp(obs_dim + act_dim, 1), mlp(obs_dim + act_dim, 1)
    t1.load_state_dict(q1.state_dict())
    t2.load_state_dict(q2.state_dict())
    for p_ in list(t1.parameters()) + list(t2.parameters()):
        p_.requires_grad_(False)
    log_alpha = torch.zeros(1, requires_grad=True)
    lr, gamma, tau, scale = 3e-4, 0.99, 5e-3, 10.0
    target_entropy = -float(act_dim)
    opt_actor = torch.optim.Adam(actor.parameters(), lr=lr)
    opt_q1 = torch.optim.Adam(q1.parameters(), lr=lr)
    opt_q2 = torch.optim.Adam(q2.parameters(), lr=lr)
    opt_alpha = torch.optim.Adam([log_alpha], lr=lr)

    obs = torch.rand(bsz, obs_dim) * 2 - 1
    next_obs = torch.rand(bsz, obs_dim) * 2 - 1
    action = (torch.rand(bsz, act_dim) * 2 - 1) * scale
    reward = torch.randn(bsz, 1)
    done = (torch.rand(bsz, 1) < 0.05).float()
    weight = torch.rand(bsz, 1) * 0.5 + 0.5
    log2 = math.log(2.0)
    half_log_2pi = 0.5 * math.log(2 * math.pi)

    def sample(o):
        out = actor(o)
        mean, log_std = out[:, :act_dim], out[:, act_dim:].clamp(-20.0, 2.0)
        std = log_std.exp()
        eps = torch.randn_like(mean)
        u = mean + std * eps
        a = torch.tanh(u)
        logp = (-0.5 * eps.pow(2) - log_std - half_log_2pi
                - 2.0 * (log2 - u - nn.functional.softplus(-2.0 * u))).sum(1, keepdim=True)
        return a, logp

    def update():
        alpha = log_alpha.exp().detach()
        with torch.no_grad():
            a2, logp2 = sample(next_obs)
            x2 = torch.cat([next_obs, a2], 1)
            v = torch.min(t1(x2), t2(x2)) - alpha * logp2
            y = reward + gamma * (1 - done) * v
        x = torch.cat([obs, action / scale], 1)
        c1, c2 = q1(x), q2(x)
        critic_loss = (weight * (c1 - y).pow(2)).mean() + (weight * (c2 - y).pow(2)).mean()
        opt_q1.zero_grad(set_to_none=True)
        opt_q2.zero_grad(set_to_none=True)
        critic_loss.backward()
        opt_q1.step()
        opt_q2.step()

        for p_ in list(q1.parameters()) + list(q2.parameters()):
            p_.requires_grad_(False)
        a, logp = sample(obs)
        xa = torch.cat([obs, a], 1)
        actor_loss = (alpha * logp - torch.min(q1(xa), q2(xa))).mean()
        opt_actor.zero_grad(set_to_none=True)
        actor_loss.backward()
        opt_actor.step()
        for p_ in list(q1.parameters()) + list(q2.parameters()):
            p_.requires_grad_(True)

        alpha_loss = -(log_alpha * (logp.detach() + target_entropy)).mean()
        opt_alpha.zero_grad(set_to_none=True)
        alpha_loss.backward()
        opt_alpha.step()
        with torch.no_grad():
            for net, tgt in ((q1, t1), (q2, t2)):
                for ps, pt in zip(net.parameters(), tgt.parameters()):
                    pt.mul_(1 - tau).add_(ps, alpha=tau)

    for _ in range(5):
        update()
    rates = []
    for _ in range(args.rounds):
        t0 = time.perf_counter()
        for _ in range(args.updates_per_round):
            update()
        rates.append(args.updates_per_round / (time.perf_counter() - t0))
    # The BLAS actually loaded (Debian's torch links the generic libblas.so.3,
    # which the alternatives system points at OpenBLAS when it is installed).
    blas = sorted({line.split()[-1] for line in open("/proc/self/maps")
                   if "blas" in line.lower() and "/" in line})
    print(json.dumps({
        "updates_per_s": rates,
        "median": statistics.median(rates),
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "blas": blas,
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
