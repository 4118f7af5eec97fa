"""mtc policy files (binary mtc.v1.PolicyWeights) in NumPy and PyTorch.

A policy file is the SAC actor: fully connected layers with ReLU after all
but the last; the last gives 2*act_dim rows, the Gaussian mean then the
log-std (clamped to [-20, 2]). The deterministic action is
``action_scale * tanh(mean)`` -- what ``mtc-worker`` drives with. ``params``
holds, per layer, the weight matrix column-major (out x in) then the bias;
``checksum`` is the CRC-32 of the little-endian float32 bytes of params.
"""

from __future__ import annotations

import os
import zlib
from dataclasses import dataclass, field
from typing import List, Tuple

import numpy as np

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


@dataclass
class PolicyFile:
    """A policy file's contents, checked (layers chained, sizes, checksum, finite)."""

    path: str
    layers: List[Tuple[np.ndarray, np.ndarray]]  # (W (out, in) float32, b (out,) float32)
    obs_dim: int
    act_dim: int
    action_scale: float
    version: int
    updates: int
    job_id: str
    rules: str
    observation: str
    learning_reward: str
    meta: dict = field(default_factory=dict)


def read_policy_file(path: str) -> PolicyFile:
    """Reads and checks a policy file: FileNotFoundError, or ValueError naming the field."""
    from .v1 import policy_pb2

    with open(path, "rb") as f:
        data = f.read()
    w = policy_pb2.PolicyWeights()
    try:
        w.ParseFromString(data)
    except Exception as e:  # google.protobuf.message.DecodeError
        raise ValueError(f"{path}: not an mtc.v1.PolicyWeights ({e})") from None
    params = np.asarray(w.params, dtype="<f4")
    if zlib.crc32(params.tobytes()) != w.checksum:
        raise ValueError(f"{path}: checksum: the params do not match (CRC-32 differs)")
    if not np.all(np.isfinite(params)):
        raise ValueError(f"{path}: params: not all finite")
    if w.obs_dim == 0 or w.act_dim == 0 or not w.layers:
        raise ValueError(f"{path}: obs_dim/act_dim/layers: empty")
    if not w.action_scale > 0:
        raise ValueError(f"{path}: action_scale: {w.action_scale} is not > 0")
    layers, at, prev = [], 0, w.obs_dim
    for i, s in enumerate(w.layers):
        n_in, n_out = getattr(s, "in"), s.out
        if n_in != prev:
            raise ValueError(f"{path}: layers[{i}].in: {n_in}, want {prev}")
        if at + n_in * n_out + n_out > params.size:
            raise ValueError(f"{path}: params: {params.size} floats, too few for layers[{i}]")
        W = params[at:at + n_in * n_out].reshape(n_in, n_out).T.astype(np.float32)  # column-major
        at += n_in * n_out
        b = params[at:at + n_out].astype(np.float32)
        at += n_out
        layers.append((np.ascontiguousarray(W), b))
        prev = n_out
    if prev != 2 * w.act_dim:
        raise ValueError(f"{path}: layers: the last gives {prev} outputs, want 2*act_dim = {2 * w.act_dim}")
    if at != params.size:
        raise ValueError(f"{path}: params: {params.size} floats, the layers use {at}")
    return PolicyFile(os.fspath(path), layers, w.obs_dim, w.act_dim, float(w.action_scale),
                      w.version, w.updates, w.job_id, w.rules, w.observation, w.learning_reward)


class NumpyPolicy:
    """The actor's forward pass in NumPy (no torch needed)."""

    def __init__(self, path: str):
        self.file = read_policy_file(path)
        self.obs_dim, self.act_dim = self.file.obs_dim, self.file.act_dim
        self.action_scale = self.file.action_scale

    def _check(self, obs):
        x = np.asarray(obs, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] != self.obs_dim:
            raise ValueError(f"obs: shape {x.shape}, the policy {self.file.path} takes (n, {self.obs_dim})")
        return x

    def distribution(self, obs) -> Tuple[np.ndarray, np.ndarray]:
        """(mean, log_std), each (n, act_dim)."""
        h = self._check(obs)
        for i, (W, b) in enumerate(self.file.layers):
            h = h @ W.T + b
            if i + 1 < len(self.file.layers):
                h = np.maximum(h, 0.0)
        return h[:, :self.act_dim], np.clip(h[:, self.act_dim:], LOG_STD_MIN, LOG_STD_MAX)

    def act(self, obs) -> np.ndarray:
        """Deterministic actions: (n,) for act_dim 1, else (n, act_dim)."""
        mean, _ = self.distribution(obs)
        a = (self.action_scale * np.tanh(mean)).astype(np.float32)
        return a[:, 0] if self.act_dim == 1 else a


def load_policy(path: str):
    """The policy as a ``torch.nn.Module``: ``module(obs) -> deterministic actions (n, act_dim)``.

    ``module.distribution(obs)`` gives (mean, log_std); ``module.obs_dim``,
    ``.rules``, ``.observation`` what it was trained under.
    """
    import torch

    pf = read_policy_file(path)

    class MtcPolicy(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.layers = torch.nn.ModuleList()
            for W, b in pf.layers:
                lin = torch.nn.Linear(W.shape[1], W.shape[0])
                with torch.no_grad():
                    lin.weight.copy_(torch.from_numpy(W))
                    lin.bias.copy_(torch.from_numpy(b))
                self.layers.append(lin)
            self.act_dim: int = pf.act_dim
            self.obs_dim: int = pf.obs_dim
            self.action_scale: float = pf.action_scale

        def distribution(self, obs: torch.Tensor):
            h = obs
            n = len(self.layers)
            for i, lin in enumerate(self.layers):
                h = lin(h)
                if i + 1 < n:
                    h = torch.relu(h)
            return h[:, :self.act_dim], torch.clamp(h[:, self.act_dim:], -20.0, 2.0)

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            mean, _ = self.distribution(obs)
            return self.action_scale * torch.tanh(mean)

    m = MtcPolicy()
    m.rules, m.observation, m.learning_reward = pf.rules, pf.observation, pf.learning_reward
    m.version, m.path = pf.version, pf.path
    return m.eval()
