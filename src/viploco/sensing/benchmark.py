"""Depth-camera throughput on realistic mixed tiles (wired into the CLI by ``cli/bench.py``)."""

from __future__ import annotations

import dataclasses
import statistics
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from viploco.sensing.camera import camera_pose
from viploco.sensing.depth import DepthConfig, render_depth
from viploco.terrain.curriculum import assign_types, quadruped_proportions
from viploco.terrain.tiles import TerrainConfig, generate, quadruped_terrain, spawn_pose
from viploco.terrain.types import NUM_LEVELS

GO1_MOUNT = (0.27, 0.0, 0.03)
"""Go1 camera mount in the base frame [m] (fact sheet A1)."""
GO1_BASE_HEIGHT = 0.30
"""Base height above the spawn surface used for the benchmark cameras [m]."""


def make_scene(envs: int, seed: int, terrain_cfg: TerrainConfig | None = None,
               ) -> tuple[Any, jax.Array, jax.Array, jax.Array]:
    """Mixed quadruped-curriculum tiles at random levels and Go1-like camera poses near the
    spawn: (terrains (B, ...), base_pos (B, 3), base_quat (B, 4), pitch (B,))."""
    tcfg = terrain_cfg or quadruped_terrain()
    key = jax.random.PRNGKey(seed)
    k_lvl, k_tile, k_spawn, k_yaw, k_pitch = jax.random.split(key, 5)
    types = assign_types(envs, quadruped_proportions())
    levels = jax.random.randint(k_lvl, (envs,), 0, NUM_LEVELS)
    terrains = jax.jit(jax.vmap(lambda t, lv, k: generate(t, lv, k, tcfg)))(
        types, levels, jax.random.split(k_tile, envs))
    spawn = jax.jit(jax.vmap(lambda tr, k: spawn_pose(tr, k, tcfg)))(
        terrains, jax.random.split(k_spawn, envs))
    base_pos = spawn + jnp.array([0.0, 0.0, GO1_BASE_HEIGHT])
    yaw = jax.random.uniform(k_yaw, (envs,), minval=-0.3, maxval=0.3)
    base_quat = jnp.stack([jnp.cos(yaw / 2), 0 * yaw, 0 * yaw, jnp.sin(yaw / 2)], -1)
    pitch = jnp.deg2rad(jax.random.uniform(k_pitch, (envs,), minval=-5.0, maxval=5.0))
    return terrains, base_pos, base_quat, pitch


def bench_depth(envs: int = 4096, repeats: int = 20, seed: int = 0,
                cfg: DepthConfig | None = None) -> dict[str, Any]:
    """Time one batched depth render (camera pose + ray cast) of ``envs`` cameras.

    Jits once, then reports the median over ``repeats`` timed calls (each followed by
    ``block_until_ready``). Returns ``{"envs", "ms_per_batch", "ms_min", "compile_s",
    "mrays_per_s", "height", "width", "num_boxes", "cull_boxes", "device", "mean_depth"}``.
    """
    dcfg = cfg or DepthConfig()
    terrains, base_pos, base_quat, pitch = make_scene(envs, seed)
    mount = jnp.asarray(GO1_MOUNT)

    def one(terrain, pos, quat, p):
        cam_pos, cam_rot = camera_pose(pos, quat, mount, p)
        return render_depth(terrain, cam_pos, cam_rot, dcfg)

    render = jax.jit(jax.vmap(one))
    t0 = time.perf_counter()
    out = render(terrains, base_pos, base_quat, pitch).block_until_ready()
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        render(terrains, base_pos, base_quat, pitch).block_until_ready()
        times.append(time.perf_counter() - t0)
    ms = 1e3 * statistics.median(times)
    return {
        "envs": envs,
        "ms_per_batch": ms,
        "ms_min": 1e3 * min(times),
        "compile_s": compile_s,
        "mrays_per_s": envs * dcfg.height * dcfg.width / (ms * 1e-3) / 1e6,
        "height": dcfg.height,
        "width": dcfg.width,
        "num_boxes": int(terrains.box_center.shape[1]),
        "cull_boxes": dcfg.cull_boxes,
        "device": str(jax.devices()[0]),
        "mean_depth": float(np.asarray(out).mean()),
        "config": dataclasses.asdict(dcfg),
    }
