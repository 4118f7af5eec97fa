"""mtc.load_policy / NumpyPolicy against the worker's C++ inference; mtc-export.

The tests of NumpyPolicy, NativePolicy and the npz export need no torch and
run without it; those of load_policy and TorchScript take the `torch`
fixture, which skips them alone when torch is not installed.
"""

import os
import subprocess

import numpy as np
import pytest

import mtc
from mtc.v1 import policy_pb2



@pytest.fixture(scope="module")
def torch():
    """torch, for the tests that need it (skipped without it; the others run)."""
    return pytest.importorskip("torch")


@pytest.fixture(scope="module")
def real_observations(roundabout, intersection, policy_path):
    """10,000 observations the shipped policy meets on the roundabout and the intersection."""
    policy = mtc.NativePolicy(policy_path)
    xs = []
    for scen, seed in ((roundabout, 1), (intersection, 2), (roundabout, 3), (intersection, 4)):
        with mtc.ParallelEnv(scen, policy=policy_path, horizon=600, seed=seed) as env:
            env.reset()
            while env.steps < env.horizon and sum(len(x) for x in xs) < 10000:
                ids, o = env.observations_array()
                xs.append(o)
                env.step_arrays(ids, policy.act(o))
    x = np.concatenate(xs)[:10000]
    assert x.shape == (10000, 88)
    return x


def test_numpy_matches_cpp_inference(real_observations, policy_path):
    cpp = mtc.NativePolicy(policy_path)
    npp = mtc.NumpyPolicy(policy_path)
    a_cpp = cpp.act(real_observations)
    a_np = npp.act(real_observations)
    assert cpp.action_scale == 10.0
    # Within 1e-5 m/s^2 (float32 through three layers; the C++ kernel sums in
    # another order, with FMA: 8.3e-6 at most here with the AVX2 and AVX-512
    # kernels, 2.9e-6 with the generic one; python/README.md).
    assert np.abs(a_np - a_cpp).max() <= 1e-5
    assert np.std(a_cpp) > 0.1, "the policy does not act the same everywhere"


def test_torch_matches_cpp_inference(torch, real_observations, policy_path):
    cpp = mtc.NativePolicy(policy_path)
    tp = mtc.load_policy(policy_path)
    a_cpp = cpp.act(real_observations)
    with torch.no_grad():
        a_torch = tp(torch.from_numpy(real_observations)).numpy()[:, 0]
    assert cpp.action_scale == tp.action_scale == 10.0
    assert np.abs(a_torch - a_cpp).max() <= 1e-5
    assert tp.obs_dim == 88 and tp.rules == "mtc" and tp.observation == "conflict"


def test_numpy_distribution_shape(policy_path, real_observations):
    mean, log_std = mtc.NumpyPolicy(policy_path).distribution(real_observations[:5])
    assert mean.shape == (5, 1) and log_std.shape == (5, 1)
    assert float(log_std.min()) >= -20 and float(log_std.max()) <= 2


def test_distribution_and_stochastic_shape(torch, policy_path, real_observations):
    tp = mtc.load_policy(policy_path)
    mean, log_std = tp.distribution(torch.from_numpy(real_observations[:5]))
    assert mean.shape == (5, 1) and log_std.shape == (5, 1)
    assert float(log_std.min()) >= -20 and float(log_std.max()) <= 2
    m2, l2 = mtc.NumpyPolicy(policy_path).distribution(real_observations[:5])
    np.testing.assert_allclose(m2, mean.detach().numpy(), atol=1e-4)


def test_bad_policy_files_for_torch(torch, tmp_path, policy_path):
    with pytest.raises(FileNotFoundError):
        mtc.load_policy(str(tmp_path / "none.pb"))
    w = policy_pb2.PolicyWeights()
    w.ParseFromString(open(policy_path, "rb").read())
    w.params[10] += 1.0  # checksum no longer matches
    bad = tmp_path / "bad.pb"
    bad.write_bytes(w.SerializeToString())
    with pytest.raises(ValueError, match="checksum"):
        mtc.load_policy(str(bad))


def test_bad_policy_files(tmp_path, policy_path):
    junk = tmp_path / "junk.pb"
    junk.write_bytes(b"\xff\xff\xff not a protobuf")
    with pytest.raises(ValueError, match="junk.pb"):
        mtc.NumpyPolicy(str(junk))
    w = policy_pb2.PolicyWeights()
    w.ParseFromString(open(policy_path, "rb").read())
    w.params[10] += 1.0  # checksum no longer matches
    bad = tmp_path / "bad.pb"
    bad.write_bytes(w.SerializeToString())
    with pytest.raises(ValueError):
        mtc.NativePolicy(str(bad))
    # A policy of another observation size: refused naming the shapes.
    with pytest.raises(ValueError, match=r"takes \(n, 88\)"):
        mtc.NativePolicy(policy_path).act(np.zeros((3, 60), np.float32))
    with pytest.raises(ValueError, match=r"takes \(n, 88\)"):
        mtc.NumpyPolicy(policy_path).act(np.zeros((3, 60), np.float32))


def test_mtc_export_npz(tmp_path, policy_path, bin_dir, real_observations):
    cpp = mtc.NativePolicy(policy_path).act(real_observations[:500])
    npz = tmp_path / "p.npz"
    subprocess.run([str(bin_dir / "mtc-export"), policy_path, "--format", "npz", "--out", str(npz)],
                   check=True, capture_output=True)
    z = np.load(npz)
    h = real_observations[:500]
    for i in range(int(z["layers"])):
        h = h @ z[f"W{i}"].T + z[f"b{i}"]
        if i + 1 < int(z["layers"]):
            h = np.maximum(h, 0)
    a = float(z["action_scale"]) * np.tanh(h[:, : int(z["act_dim"])])[:, 0]
    assert np.abs(a - cpp).max() <= 1e-4
    assert str(z["observation"]) == "conflict"
    r = subprocess.run([str(bin_dir / "mtc-export"), str(tmp_path / "none.pb"), "--format", "npz"],
                       capture_output=True, text=True)
    assert r.returncode == 1 and "none.pb" in r.stderr
    r = subprocess.run([str(bin_dir / "mtc-export"), policy_path, "--format", "onnx"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "--format" in r.stderr


def test_mtc_export_torchscript(torch, tmp_path, policy_path, bin_dir, real_observations):
    cpp = mtc.NativePolicy(policy_path).act(real_observations[:500])
    pt = tmp_path / "p.pt"
    subprocess.run([str(bin_dir / "mtc-export"), policy_path, "--format", "torchscript",
                    "--out", str(pt)], check=True, capture_output=True)
    m = torch.jit.load(str(pt))
    with torch.no_grad():
        b = m(torch.from_numpy(real_observations[:500])).numpy()[:, 0]
    assert np.abs(b - cpp).max() <= 1e-4
