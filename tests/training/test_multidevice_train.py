"""The training iteration sharded over 2 (forced) CPU devices: env arrays split over the
`envs` mesh axis, parameters replicated, finite metrics. Runs in a subprocess so the main
pytest process keeps one device. Slow (one extra compile of the whole iteration)."""

import os
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent("""
    import jax, numpy as np
    from viploco.training.config import smoke_preset
    from viploco.training.trainer import Trainer
    assert jax.device_count() == 2, jax.devices()
    tr = Trainer(smoke_preset("go1"))
    ts = tr.init(jax.random.PRNGKey(0))
    q = ts.env.data.qpos
    assert len(q.sharding.device_set) == 2 and not q.sharding.is_fully_replicated
    ts, m = tr.iteration(ts)
    ts, m = tr.iteration(ts)
    q = ts.env.data.qpos
    assert len(q.sharding.device_set) == 2 and not q.sharding.is_fully_replicated, q.sharding
    leaf = jax.tree.leaves(ts.ac_params)[0]
    assert leaf.sharding.is_fully_replicated
    bad = [k for k, v in m.items() if k.startswith(("ppo/", "model/"))
           and not np.isfinite(np.asarray(v)).all()]
    assert not bad, bad
    print("OK", float(m["ppo/loss"]))
""")


@pytest.mark.slow
def test_iteration_runs_sharded_over_two_devices():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2",
               JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                         text=True, timeout=1500)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "OK" in out.stdout
