"""Static coverage of per-foot slots for every robot's foot shape (CPU, no policy needed).

    python experiments/bench/foot_slot_static.py [--per-foot 3] [--samples 3000] [--out F]

For each robot and tile type (levels 0, 5, 9; the robot's own tile geometry), foot geoms are
placed at random on the tile: x, y uniform over the tile's walkable extent, random yaw (and
for capsules random pitch up to 30 deg), resting on the surface below (+ up to 2 cm). A box is
*touched* when the foot geom (sphere, or capsule sampled at 9 points along its axis) is within
2 mm of it; a *miss* is a touched box that is not among the ``--per-foot`` boxes nearest the
foot's centre (the env's rule). Prints the miss rate per robot and type; --out writes JSON.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from viploco.env.factory import build_env
from viploco.env.tile_terrain import nearest_boxes_3d
from viploco.terrain import queries
from viploco.terrain.tiles import generate
from viploco.terrain.types import TerrainType


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--per-foot", type=int, default=3)
    ap.add_argument("--samples", type=int, default=3000)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    rows = []
    for robot in ("go1", "cassie", "trona1w"):
        env = build_env(robot, "mixed")
        g = int(env.index.foot_geoms[0])
        gtype, size = env.mj_model.geom_type[g], env.mj_model.geom_size[g]
        radius = float(size[0])
        half = float(size[1]) if gtype == mujoco.mjtGeom.mjGEOM_CAPSULE else 0.0
        tcfg = env.terrain.cfg.tiles
        for t in TerrainType:
            miss = tot = 0
            for lvl in (0, 5, 9):
                ter = generate(int(t), lvl, jax.random.PRNGKey(lvl), tcfg)
                k1, k2, k3, k4 = jax.random.split(jax.random.PRNGKey(100 + lvl), 4)
                n = a.samples
                xy = jnp.stack([jax.random.uniform(k1, (n,), minval=tcfg.x_min, maxval=tcfg.x_max),
                                jax.random.uniform(k2, (n,), minval=-1.0, maxval=1.0)], -1)
                yaw = jax.random.uniform(k3, (n,), minval=-np.pi, maxval=np.pi)
                pitch = jax.random.uniform(k4, (n,), minval=-0.5, maxval=0.5)
                axis = jnp.stack([jnp.cos(yaw) * jnp.cos(pitch), jnp.sin(yaw) * jnp.cos(pitch),
                                  jnp.sin(pitch)], -1)
                lift = jax.random.uniform(k4, (n,), minval=0.0, maxval=0.02)
                z = queries.surface_height(ter, xy) + radius + jnp.abs(axis[:, 2]) * half + lift
                center = jnp.concatenate([xy, z[:, None]], -1)
                s = jnp.linspace(-half, half, 9) if half else jnp.zeros(1)
                pts = center[:, None, :] + s[None, :, None] * axis[:, None, :]  # (n, m, 3)
                d = jax.vmap(lambda p: queries.box_distance(ter, p).min(0))(pts)  # (n, nbox)
                touched = d <= radius + 0.002
                sel = nearest_boxes_3d(ter, center, a.per_foot)  # (n, P)
                in_sel = jnp.any(sel[..., None] == jnp.arange(d.shape[-1]), axis=1)
                has = jnp.any(touched, -1)
                tot += int(has.sum())
                miss += int(jnp.any(touched & ~in_sel, -1).sum())
            print(f"{robot:8s} {t.name.lower():12s} feet touching a box {tot:6d}  missed "
                  f"{miss:5d} ({miss / max(tot, 1):.4f})", flush=True)
            rows.append({"robot": robot, "terrain": t.name.lower(), "per_foot": a.per_foot,
                         "touching": tot, "missed": miss, "miss_rate": miss / max(tot, 1)})
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps({"meta": {
            "command": f"python experiments/bench/foot_slot_static.py --per-foot {a.per_foot} "
                       f"--samples {a.samples}",
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
