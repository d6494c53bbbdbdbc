"""Do per-foot terrain slots miss boxes the feet touch? (CPU; no GPU needed.)

    python experiments/bench/foot_slot_coverage.py [--per-foot 2] [--steps 250] [--out FILE]

The built-in Go1 policy (expert actor, no planner) walks every tile type at levels 0, 5 and 9
(4 envs each, one batched rollout) with feet-only solver contacts and per-foot slots. At
every policy step it records which boxes each foot's slots held (chosen from the feet at the
start of the step, as the env does) and which of the tile's boxes the foot actually touches
at the end of the step (geometric: foot-centre-to-box distance <= foot radius + ``--eps``,
default 2 mm; ``--eps 0``: only boxes the foot penetrates; all boxes of the tile). A *miss* is a touched box that was not in that foot's slots: the solver
did not see it during that step. The same touches are also checked against the shared
window of 6 boxes nearest the base (what the solver saw before per-foot slots). Prints a
table per tile type and writes JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from viploco.cli.eval import default_checkpoint
from viploco.env.factory import build_env
from viploco.env.tile_terrain import TileTerrainConfig, nearest_boxes, nearest_boxes_3d
from viploco.evaluation.policies import make_controller
from viploco.terrain import queries
from viploco.terrain.tiles import generate
from viploco.terrain.types import TerrainType
from viploco.training.export import load_policy

LEVELS = (0, 5, 9)
EPISODES = 4


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--per-foot", type=int, default=2)
    ap.add_argument("--window", type=int, default=6)
    ap.add_argument("--steps", type=int, default=250)
    ap.add_argument("--eps", type=float, default=0.002, help="touch margin [m]")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()

    bundle, trainer = load_policy(default_checkpoint("go1"), robot="go1")
    env_cfg = bundle.cfg.env  # feet-only physics is the default training physics
    tile = dataclasses.replace(TileTerrainConfig(), slots_per_foot=a.per_foot)
    env = build_env("go1", "mixed", cfg=env_cfg, tile=tile, curriculum=False)
    ctrl = make_controller(bundle, trainer, "none")
    radius = float(env.mj_model.geom_size[env.index.foot_geoms[0], 0])
    foot = jnp.asarray(env.index.foot_geoms)
    cells = [(t, lv) for t in TerrainType for lv in LEVELS]
    types = jnp.repeat(jnp.asarray([int(t) for t, _ in cells]), EPISODES)
    levels = jnp.repeat(jnp.asarray([lv for _, lv in cells]), EPISODES)
    B = len(cells) * EPISODES
    tcfg = env.terrain.cfg.tiles

    @jax.jit
    def run(key):
        k_tile, k_env, k_ctrl, k_loop = jax.random.split(key, 4)
        terr = jax.vmap(lambda t, lv, k: generate(t, lv, k, tcfg))(
            types, levels, jax.random.split(k_tile, B))
        s0 = jax.vmap(env.reset_with_terrain)(jax.random.split(k_env, B), terr)
        c0 = ctrl.init(k_ctrl, s0)

        def body(carry, t):
            state, cs, k, alive = carry
            k, k_act = jax.random.split(k)
            actions, cs, _ = ctrl.act(cs, state, k_act)
            feet0 = jax.vmap(env._feet_now)(state)  # (B, nf, 3)
            ter = state.info.terrain
            sel = jax.vmap(lambda tr, f: nearest_boxes_3d(tr, f, a.per_foot))(ter, feet0)
            win = jax.vmap(lambda tr, b: nearest_boxes(tr, b, a.window))(ter,
                                                                          state.data.qpos[:, :3])
            refresh = ((t + 1) % env.cfg.model_decimation) == 0
            nxt = jax.vmap(env.step, in_axes=(0, 0, None))(state, actions, refresh)
            feet1 = nxt.data.geom_xpos[:, foot]
            touch = jax.vmap(queries.box_distance)(ter, feet1) <= radius + a.eps  # (B, nf, nbox)
            nb = touch.shape[-1]
            in_sel = jnp.any(sel[..., None] == jnp.arange(nb), axis=-2)  # (B, nf, nbox)
            in_win = jnp.any(win[:, :, None] == jnp.arange(nb), axis=1)[:, None, :]
            valid = alive & ~nxt.done  # first episode only, and not across an auto-reset
            touching = jnp.any(touch, -1) & valid[:, None]  # (B, nf)
            miss = jnp.any(touch & ~in_sel, -1) & valid[:, None]
            miss_w = jnp.any(touch & ~in_win, -1) & valid[:, None]
            return (nxt, cs, k, alive & ~nxt.done), (touching, miss, miss_w)

        _, (touching, miss, miss_w) = jax.lax.scan(
            body, (s0, c0, k_loop, jnp.ones(B, bool)), jnp.arange(a.steps))
        return touching.sum((0, 2)), miss.sum((0, 2)), miss_w.sum((0, 2))

    t0 = time.time()
    touching, miss, miss_w = (np.asarray(x) for x in run(jax.random.PRNGKey(0)))
    wall = time.time() - t0
    rows = []
    for i, t in enumerate(TerrainType):
        sl = slice(i * len(LEVELS) * EPISODES, (i + 1) * len(LEVELS) * EPISODES)
        n, m, mw = int(touching[sl].sum()), int(miss[sl].sum()), int(miss_w[sl].sum())
        rows.append({"terrain": t.name.lower(), "foot_steps_touching_a_box": n,
                     "missed_per_foot": m, "missed_window": mw,
                     "miss_rate_per_foot": m / max(n, 1), "miss_rate_window": mw / max(n, 1)})
    print(f"{'terrain':>12s} {'touching':>9s} {'missed per-foot':>16s} {'missed window':>14s}")
    for r in rows:
        print(f"{r['terrain']:>12s} {r['foot_steps_touching_a_box']:9d} "
              f"{r['missed_per_foot']:8d} ({r['miss_rate_per_foot']:.4f}) "
              f"{r['missed_window']:6d} ({r['miss_rate_window']:.4f})")
    meta = {"command": "python experiments/bench/foot_slot_coverage.py "
                       f"--per-foot {a.per_foot} --window {a.window} --steps {a.steps} --eps {a.eps}",
            "policy": "built-in go1 (expert actor, no planner)", "levels": LEVELS,
            "episodes_per_cell": EPISODES, "touch_eps_m": a.eps, "wall_s": wall,
            "device": str(jax.devices()[0]), "date": time.strftime("%Y-%m-%d %H:%M UTC",
                                                                  time.gmtime())}
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
        print("wrote", a.out)


if __name__ == "__main__":
    main()
