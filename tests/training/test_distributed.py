"""Sharding helpers. The 2-device check runs in a subprocess with a forced host device count,
so this pytest process keeps its single CPU device."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np

from viploco.training.distributed import (
    ENV_AXIS,
    env_sharding,
    make_mesh,
    replicate,
    replicated,
    shard_envs,
)

SRC = pathlib.Path(__file__).resolve().parents[2] / "src"


def test_single_device_is_no_op_equivalent():
    mesh = make_mesh()
    assert mesh.axis_names == (ENV_AXIS,) and mesh.devices.size == jax.device_count()
    tree = {"a": np.arange(6.0).reshape(3, 2), "b": np.ones(3, np.int32)}
    out = shard_envs(tree, mesh)
    np.testing.assert_array_equal(np.asarray(out["a"]), tree["a"])
    assert out["b"].dtype == jnp.int32
    assert out["a"].sharding.is_equivalent_to(env_sharding(mesh), 2)
    rep = replicate({"w": np.ones((2, 2))}, mesh)
    assert rep["w"].sharding.is_equivalent_to(replicated(mesh), 2)


SCRIPT = textwrap.dedent(
    """
    import jax, jax.numpy as jnp, numpy as np
    from viploco.training.distributed import (constrain_envs, env_sharding, make_mesh,
                                              replicate, shard_envs)
    from viploco.training.normalization import RunningStats, update
    from viploco.training.ppo import compute_gae

    assert jax.device_count() == 2, jax.devices()
    mesh = make_mesh()
    rng = np.random.default_rng(0)
    x = rng.normal(size=(8, 3)).astype(np.float32)            # (envs, features)
    rewards = rng.normal(size=(4, 8)).astype(np.float32)      # (T, envs)
    values = rng.normal(size=(4, 8)).astype(np.float32)
    dones = (rng.uniform(size=(4, 8)) < 0.3).astype(np.float32)
    w = rng.normal(size=(3,)).astype(np.float32)

    @jax.jit
    def work(x, w, rewards, values, dones):
        x = constrain_envs(x, mesh)
        total = jnp.sum(x @ w)
        stats = update(RunningStats.init(3), x)
        adv, ret = compute_gae(rewards.T, values.T, dones.T, x[:, 0], 0.99, 0.95)
        return total, stats, adv

    single = work(x, w, rewards.T, values.T, dones.T)
    xs = shard_envs(x, mesh)
    assert len(xs.addressable_shards) == 2
    assert xs.addressable_shards[0].data.shape == (4, 3)
    batch = shard_envs({"r": rewards.T, "v": values.T, "d": dones.T}, mesh)  # (envs, T)
    sharded = work(xs, replicate(w, mesh), batch["r"], batch["v"], batch["d"])
    # GAE stays split along envs (its axis 1); the running stats come back replicated.
    adv_spec = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec(None, "envs"))
    assert sharded[2].sharding.is_equivalent_to(adv_spec, 2), sharded[2].sharding
    assert sharded[1].mean.sharding.is_fully_replicated
    for a, b in zip(jax.tree.leaves(single), jax.tree.leaves(sharded)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
    try:
        shard_envs(np.zeros((7, 3)), mesh)
    except ValueError as e:
        assert "not divisible" in str(e), e
    else:
        raise AssertionError("no error for 7 envs on 2 devices")
    print("SHARDED_OK")
    """
)


def test_two_device_sharded_reduction_matches_single_device():
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2")
    env["JAX_PLATFORMS"] = "cpu"
    env["PYTHONPATH"] = os.pathsep.join([str(SRC), env.get("PYTHONPATH", "")])
    proc = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert "SHARDED_OK" in proc.stdout
    assert jax.device_count() == 1 or jax.default_backend() != "cpu"
