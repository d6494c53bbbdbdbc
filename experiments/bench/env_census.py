"""How many kernels does the env add to the physics? HLO census of one control step.

    python experiments/bench/env_census.py [--robot go1] [--terrain flat] [--out DIR]

Compiles, for a few envs, one control step of the full env (``full_env_rollout``: obs,
rewards, DR, commands, auto-reset, the 4 physics substeps) and of the bare ``mjx.step`` loop
(``bare_physics_rollout``: the same 4 substeps with a PD law), and counts the
kernel-launching instructions of each optimised program (``planner_profile.hlo_census``:
fusions, dots, custom calls; while bodies × their trip counts, unknown trip counts once). The
difference is what the env wraps around the physics. Rows: the package's env (the auto-reset
selects only the integration state of mjx.Data, ``physics.select_state``; a step's and a reset
candidate's uniforms come from one PRNG call each, ``randomization.draw_uniforms``) and, for
comparison, one change at a time: the select over every leaf of mjx.Data (before session 15);
one PRNG call per piece of the draws; JAX's ``unsafe_rbg`` PRNG instead of threefry (a floor
for what the draws cost: one RngBitGenerator op per call).

On the GPU at 4096 envs these wrapper kernels are small elementwise ones, a few µs each, so
their count is a proxy for the full env's gap to bare physics (0.58 ms of 6.1 ms per control
step on the H100, session 3). The census is backend-specific: XLA:CPU fuses less than
XLA:GPU, so read CPU counts as relative. Writes ``env_census.json`` into ``--out``.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from planner_profile import hlo_census  # noqa: E402

from viploco.bench.common import device_name, print_table, run_metadata, write_json  # noqa: E402
from viploco.bench.env_bench import bare_physics_rollout, full_env_rollout  # noqa: E402
from viploco.env import core  # noqa: E402
from viploco.env import physics as ph  # noqa: E402
from viploco.env.factory import build_env  # noqa: E402


@contextlib.contextmanager
def patched(obj, name, value):
    """``obj.name = value`` while the env step is traced."""
    original = getattr(obj, name)
    setattr(obj, name, value)
    try:
        yield
    finally:
        setattr(obj, name, original)


def _draws_per_piece(key, *shapes):
    keys = jax.random.split(key, len(shapes))
    return [jax.random.uniform(k, shape) for k, shape in zip(keys, shapes, strict=True)]


@contextlib.contextmanager
def patched_prng(impl: str):
    original = jax.config.jax_default_prng_impl
    jax.config.update("jax_default_prng_impl", impl)
    try:
        yield
    finally:
        jax.config.update("jax_default_prng_impl", original)


VARIANTS = {
    "package": contextlib.nullcontext,
    "select every leaf": lambda: patched(
        ph, "select_state",
        lambda p, new, old: jax.tree.map(lambda a, b: jnp.where(p, a, b), new, old)),
    "one PRNG call per piece": lambda: patched(core, "draw_uniforms", _draws_per_piece),
    "PRNG unsafe_rbg": lambda: patched_prng("unsafe_rbg"),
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
    rows, bare_n = [], None
    for name, variant in VARIANTS.items():
        with variant():  # keys made inside: the PRNG variant needs keys of its own kind
            state = jax.jit(jax.vmap(env.reset))(
                jax.random.split(jax.random.PRNGKey(0), a.envs))
            if bare_n is None:
                bare = kernels(bare_physics_rollout(env, 1), state.data)
                rows.append({"program": "bare physics", **bare})
                bare_n = bare["kernels_per_control_step"]
            full = kernels(full_env_rollout(env, 1, 0.5), state, jax.random.PRNGKey(1))
        full["env_kernels"] = full["kernels_per_control_step"] - bare_n
        rows.append({"program": f"full env, {name}", **full})
    print(f"{a.robot} on {a.terrain}, {device_name()}")
    print_table(rows, ["program", "kernels_per_control_step", "entry_kernels", "env_kernels"])
    meta = {**run_metadata(), "device": device_name(), "argv": sys.argv, "robot": a.robot,
            "terrain": a.terrain, "envs": a.envs}
    write_json(rows, a.out / "env_census.json" if a.out else None, meta)


if __name__ == "__main__":
    main()
