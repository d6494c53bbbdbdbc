"""Multi-device helpers: shard the env axis over a 1-D device mesh (``jax.sharding`` only).

Use::

    mesh = make_mesh()
    state = shard_envs(state, mesh)           # (num_envs, ...) leaves split over "envs"
    params = replicate(params, mesh)          # every device holds a full copy
    train_iteration = jax.jit(train_iteration)  # XLA propagates the shardings

Inside ``jit`` the per-env work (physics, rollouts, GAE over the env axis) runs locally on
each device; reductions over envs (losses, ``RunningStats.update``, gradient means) become
cross-device all-reduces automatically, so the same code is correct on 1 or N devices.
``constrain_envs`` pins an intermediate to the env sharding where propagation needs a hint.

Multi-host: call ``jax.distributed.initialize()`` in every process before creating the mesh.
``make_mesh()`` then spans the devices of all hosts (``jax.devices()`` is global) and the
same code runs unchanged. ``shard_envs`` / ``replicate`` need the same global value in every
process (e.g. built from the same seed); to assemble host-local data instead, use
``jax.make_array_from_process_local_data(env_sharding(mesh), local_array)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

ENV_AXIS = "envs"


def make_mesh(devices: Sequence[jax.Device] | None = None) -> Mesh:
    """1-D mesh with axis ``"envs"`` over ``devices`` (default: ``jax.devices()``, i.e. all
    local devices, or all hosts' devices after ``jax.distributed.initialize()``)."""
    devices = list(jax.devices() if devices is None else devices)
    if not devices:
        raise ValueError("make_mesh: got an empty device list.")
    return Mesh(np.asarray(devices, dtype=object), (ENV_AXIS,))


def env_sharding(mesh: Mesh) -> NamedSharding:
    """Sharding that splits the leading (env) axis over the mesh."""
    return NamedSharding(mesh, PartitionSpec(ENV_AXIS))


def replicated(mesh: Mesh) -> NamedSharding:
    """Sharding that replicates an array on every device of the mesh."""
    return NamedSharding(mesh, PartitionSpec())


def _check_env_leaves(tree: Any, mesh: Mesh, fn: str) -> None:
    n_dev = mesh.devices.size
    for path, leaf in jax.tree_util.tree_leaves_with_path(tree):
        shape = np.shape(leaf)
        if len(shape) == 0:
            raise ValueError(
                f"{fn}: leaf {jax.tree_util.keystr(path)} is a scalar and has no env axis; "
                "replicate it with replicate() instead."
            )
        if shape[0] % n_dev != 0:
            raise ValueError(
                f"{fn}: leaf {jax.tree_util.keystr(path)} has leading (env) size {shape[0]}, "
                f"not divisible by the {n_dev} devices of the mesh; choose num_envs as a "
                f"multiple of {n_dev}."
            )


def shard_envs(tree: Any, mesh: Mesh) -> Any:
    """Place every leaf (leading axis = envs) onto the mesh, split along that axis.

    Raises ``ValueError`` if a leaf is a scalar or its leading size is not divisible by the
    number of devices. On a single device this only commits the arrays to that device.
    """
    _check_env_leaves(tree, mesh, "shard_envs")
    return jax.device_put(tree, env_sharding(mesh))


def replicate(tree: Any, mesh: Mesh) -> Any:
    """Place every leaf, fully replicated, on all devices of the mesh (e.g. parameters)."""
    return jax.device_put(tree, replicated(mesh))


def constrain_envs(tree: Any, mesh: Mesh) -> Any:
    """Inside ``jit``: constrain every leaf to be split along its leading (env) axis."""
    _check_env_leaves(tree, mesh, "constrain_envs")
    return jax.lax.with_sharding_constraint(tree, env_sharding(mesh))
