"""mtc in Python: the environment, the service's client, and policy files.

  mtc.ParallelEnv     PettingZoo-style parallel env over the C++ Env (libsumo)
  mtc.SubprocVecEnv   several envs, one process each (libsumo: one per process)
  mtc.NativePolicy    the worker's C++ policy inference
  mtc.load_policy     a policy file as a torch.nn.Module
  mtc.NumpyPolicy     the same forward pass in NumPy
  mtc.Client          the mtc-server client (pyzmq)

The native module (``mtc._mtc``) is imported only by the env and
NativePolicy, so the client and the policy readers work without it.
"""

__all__ = ["ParallelEnv", "SubprocVecEnv", "NativePolicy", "load_policy", "NumpyPolicy",
           "read_policy_file", "Client", "observation_dim"]

_LAZY = {
    "ParallelEnv": ("env", "ParallelEnv"),
    "SubprocVecEnv": ("env", "SubprocVecEnv"),
    "load_policy": ("policy", "load_policy"),
    "NumpyPolicy": ("policy", "NumpyPolicy"),
    "read_policy_file": ("policy", "read_policy_file"),
    "Client": ("client", "Client"),
    "NativePolicy": ("_mtc", "NativePolicy"),
    "observation_dim": ("_mtc", "observation_dim"),
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        mod, attr = _LAZY[name]
        value = getattr(importlib.import_module(f".{mod}", __name__), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'mtc' has no attribute {name!r}")
