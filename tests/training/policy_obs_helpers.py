"""Shared test inputs for the actor-critic tests (imported by test_networks / test_ppo)."""

import jax
import jax.numpy as jnp
import numpy as np

from viploco.training.networks import ObsDims, PolicyObs

DIMS = ObsDims(proprio=10, privileged=7, action=3, model_feature=20)


def make_obs(seed: int, batch: int, dims: ObsDims = DIMS) -> PolicyObs:
    """Random inputs from numpy (no per-shape XLA compilation)."""
    rng = np.random.default_rng(seed)

    def normal(*shape: int) -> jax.Array:
        return jnp.asarray(rng.normal(size=shape), dtype=jnp.float32)

    return PolicyObs(
        history=normal(batch, dims.history_len, dims.proprio),
        command=normal(batch, 3),
        model_feature=normal(batch, dims.model_feature),
        privileged=normal(batch, dims.privileged),
        scan=normal(batch, dims.scan),
    )
