"""How many kernels does the env add to the physics? HLO census of one control step.

    python experiments/bench/env_census.py [--robot go1] [--terrain flat] [--out DIR]

Compiles, for a few envs, one control step of the full env (``full_env_rollout``: obs,
rewards, DR, commands, auto-reset, the 4 physics substeps) and of the bare ``mjx.step`` loop
(``bare_physics_rollout``: the same 4 substeps with a PD law), and counts the
kernel-launching instructions of each optimised program (``planner_profile.hlo_census``:
fusions, dots, custom calls; while bodies × their trip counts, unknown trip counts once). The
difference is what the env wraps around the physics. Rows: the package's auto-reset (only the
integration state of mjx.Data is selected, ``physics.select_state``) and, for comparison, the
earlier select over every leaf of mjx.Data.

On the GPU at 4096 envs these wrapper kernels are small elementwise ones, a few µs each, so
their count is a proxy for the full env's gap to bare physics (0.58 ms of 6.1 ms per control
step on the H100, session 3). The census is backend-specific: XLA:CPU fuses less than
XLA:GPU, so read CPU counts as relative. Writes ``env_census.json`` into ``--out``.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from planner_profile import hlo_census  # noqa: E402

from viploco.bench.common import device_name, print_table, run_metadata, write_json  # noqa: E402
from viploco.bench.env_bench import bare_physics_rollout, full_env_rollout  # noqa: E402
from viploco.env import physics as ph  # noqa: E402
from viploco.env.factory import build_env  # noqa: E402

SELECTS = {
    "state": ph.select_state,
    "every_leaf": lambda p, new, old: jax.tree.map(lambda a, b: jnp.where(p, a, b), new, old),
}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options (``argv`` default: ``sys.argv[1:]``)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="go1")
    ap.add_argument("--terrain", default="flat")
    ap.add_argument("--envs", type=int, default=4, help="batch compiled (counts do not depend "
                                                      "on it)")
    ap.add_argument("--out", type=Path, default=None, help="folder for env_census.json")
    return ap.parse_args(argv)


def kernels(fn, *args) -> dict:
    c = hlo_census(fn.lower(*args).compile().as_text())
    return {"kernels_per_control_step": c["kernels_per_execution_implied"],
            "entry_kernels": sum(c["entry_kernels"].values()),
            "unknown_trip_counts": c["unknown_trip_counts"]}


def main() -> None:
    a = parse_args()
    env = build_env(a.robot, a.terrain)
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), a.envs))
    bare = kernels(bare_physics_rollout(env, 1), state.data)
    rows = [{"program": "bare physics", **bare}]
    original = ph.select_state
    for name, select in SELECTS.items():
        ph.select_state = select  # what env.step calls when it is traced
        try:
            full = kernels(full_env_rollout(env, 1, 0.5), state, jax.random.PRNGKey(1))
        finally:
            ph.select_state = original
        full["env_kernels"] = full["kernels_per_control_step"] - bare["kernels_per_control_step"]
        rows.append({"program": f"full env, auto-reset select: {name}", **full})
    print(f"{a.robot} on {a.terrain}, {device_name()}")
    print_table(rows, ["program", "kernels_per_control_step", "entry_kernels", "env_kernels"])
    meta = {**run_metadata(), "device": device_name(), "argv": sys.argv, "robot": a.robot,
            "terrain": a.terrain, "envs": a.envs, "XLA_FLAGS": os.environ.get("XLA_FLAGS", "")}
    write_json(rows, a.out / "env_census.json" if a.out else None, meta)


if __name__ == "__main__":
    main()
