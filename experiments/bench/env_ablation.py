"""Where does the mixed-terrain env step spend its time? Ablations in one process.

    python experiments/bench/env_ablation.py [--envs 32] [--steps 20] [--repeats 3] [--out F]

Each row times the full Go1 env on the curriculum's tile mix (feet-only contacts, the
training default) with ONE part replaced by a constant, so the drop against the first row
is that part's cost (parts interact a little; rows do not add up exactly):

* ``reset_tile``: the per-step reset candidate's new tile (next_episode: curriculum update and
  tile generation, computed every step for every env and selected where an episode ended)
  replaced by the current tile;
* ``geometric_contacts``: the leg/trunk proximity test against all boxes replaced by "no
  contact";
* ``scan``: the 187 scan dots replaced by zeros;
* ``depth``: the 10 Hz depth render replaced by the held image;
* ``shared_window``: the shared 6-box window instead of per-foot slots (for comparison);
* ``per_foot_2``: 2 slots per foot instead of the default 3 (for comparison).

The first row is repeated at the end to show the drift of the machine during the run.
Timings are only comparable within one run on one machine (ratios). Writes JSON with --out.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from viploco.bench.common import check_choices, device_name, time_call
from viploco.bench.env_bench import full_env_rollout
from viploco.env.factory import build_env
from viploco.env.tile_terrain import TileTerrainConfig

PARTS = ("none", "reset_tile", "geometric_contacts", "scan", "depth", "shared_window",
         "per_foot_2")


def _ablate(env, part: str) -> None:
    hooks = env.terrain
    if part == "reset_tile":
        hooks.next_episode = lambda terrain, walked, commanded, key: terrain
    elif part == "geometric_contacts":
        hooks.touches = lambda terrain, points, radius: jnp.zeros(points.shape[:-1], bool)
    elif part == "scan":
        hooks.scan = lambda terrain, base_pos, yaw, height_norm: jnp.zeros((187,))
    elif part == "depth":
        hooks.depth = lambda terrain, *a: jnp.zeros(hooks.depth_shape)
    elif part not in ("none", "shared_window", "per_foot_2"):
        raise ValueError(part)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options (``argv`` default: ``sys.argv[1:]``), parts checked."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="go1")
    ap.add_argument("--envs", type=int, default=32)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--parts", default="none,reset_tile,geometric_contacts,scan,depth,"
                                       "shared_window,per_foot_2,none")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    check_choices(ap, a.parts, list(PARTS), "--parts")
    return a


def main() -> None:
    a = parse_args()
    rows = []
    for part in a.parts.split(","):
        tile = {"shared_window": TileTerrainConfig(slots_per_foot=0),
                "per_foot_2": TileTerrainConfig(slots_per_foot=2)}.get(part)
        env = build_env(a.robot, "mixed", tile=tile)
        _ablate(env, part)
        state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), a.envs))
        run = full_env_rollout(env, a.steps, 0.5)
        holder = {"s": state}

        def call():
            holder["s"] = run(holder["s"], jax.random.PRNGKey(1))
            return holder["s"].reward

        compile_s, t = time_call(call, a.repeats)
        sps = a.envs * a.steps / t
        rows.append({"device": device_name(), "robot": a.robot, "envs": a.envs,
                     "ablated": part, "control_steps_per_s": sps, "compile_s": compile_s})
        base = rows[0]["control_steps_per_s"]
        print(f"{part:>20s} {sps:12,.0f} control steps/s  x{sps / base:.3f} vs first row",
              flush=True)
    if a.out:
        meta = {"command": "python experiments/bench/env_ablation.py " + " ".join(
            f"--{k} {v}" for k, v in vars(a).items() if k != "out"),
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
