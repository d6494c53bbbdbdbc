"""Does one internal-model update repeat bit for bit? If not, which gradient leaves differ?

Why: on an H100 under ``viploco-train --deterministic`` (XLA's
``--xla_gpu_deterministic_ops=true``) two runs with one seed were identical until the first
iteration with model updates, whose 17 model metrics then differed by 1e-7 to 4e-4 relative
(experiments/results/gpu_2026-12-25_s40/). This script runs the update's loss and gradient
(``jax.value_and_grad(model_loss)``, the trainer's) ``--repeats`` times in one process on
the same inputs, from one compiled program, and compares each result with the first: the
loss metrics (the forward pass) and every gradient leaf (the backward pass), exactly. A
layer whose leaf differs names where the nondeterministic kernel sits. Inputs: fresh
weights and a random batch of the trainer's shapes (as ``model_update_bench.py``).

Run: ``python experiments/bench/update_repeat.py [--deterministic] [--small] --out DIR``
(``--deterministic`` as the CLIs apply it, before JAX starts). Writes DIR/update_repeat.json
(per repeat: the differing metrics and leaves with their largest absolute and relative
difference) and prints them. On the CPU every repeat is identical.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robot", default="go1", help="whose data sizes (proprio, joints, depth)")
    ap.add_argument("--sequences", type=int, default=16, help="batch B of one update")
    ap.add_argument("--seq-len", type=int, default=64, help="T, model steps per sequence")
    ap.add_argument("--small", action="store_true", help="the small (CPU) model preset")
    ap.add_argument("--repeats", type=int, default=3, help="runs compared with the first")
    ap.add_argument("--deterministic", action="store_true",
                    help="XLA's deterministic GPU kernels (viploco.cli.runtime)")
    ap.add_argument("--out", default=None, help="folder for update_repeat.json")
    return ap.parse_args(argv)


def differences(first, other) -> list[dict]:
    """The leaves of two same-structured pytrees that are not bitwise equal: path, largest
    absolute difference, that over the first's largest magnitude."""
    import jax
    import numpy as np

    rows = []
    for (path, a), b in zip(jax.tree_util.tree_leaves_with_path(first), jax.tree.leaves(other),
                            strict=True):
        a, b = np.asarray(a), np.asarray(b)
        if np.array_equal(a, b, equal_nan=True):
            continue
        diff = float(np.max(np.abs(a.astype(np.float64) - b)))
        scale = float(np.max(np.abs(a))) or 1.0
        rows.append({"leaf": jax.tree_util.keystr(path), "max_abs": diff, "rel": diff / scale})
    return sorted(rows, key=lambda r: -r["rel"])


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    if args.deterministic:  # before the first computation of the process
        from viploco.cli.runtime import request_deterministic_ops
        request_deterministic_ops()
    import jax
    from model_update_bench import random_batch

    from viploco import model as im
    from viploco.bench.common import device_name, run_metadata, write_json
    from viploco.bench.planner_bench import fresh_model
    from viploco.model.losses import model_loss

    cfg = im.small_model_config() if args.small else im.InternalModelConfig()
    _, dims, params = fresh_model(args.robot, cfg, jax.random.PRNGKey(0))
    batch = random_batch(jax.random.PRNGKey(1), dims, args.seq_len, args.sequences)
    key = jax.random.PRNGKey(2)
    fn = jax.jit(jax.value_and_grad(model_loss, has_aux=True), static_argnames="cfg")
    compiled = fn.lower(params, batch, key, cfg).compile()
    (_, metrics0), grads0 = jax.block_until_ready(compiled(params, batch, key))
    rows = []
    for r in range(1, args.repeats + 1):
        (_, metrics), grads = jax.block_until_ready(compiled(params, batch, key))
        row = {"repeat": r, "metrics": differences(metrics0, metrics),
               "grads": differences(grads0.variables, grads.variables)}
        rows.append(row)
        print(f"repeat {r}: {len(row['metrics'])} of {len(metrics0)} loss metrics and "
              f"{len(row['grads'])} of {len(jax.tree.leaves(grads0.variables))} gradient "
              "leaves differ from the first run")
        for d in row["metrics"][:10] + row["grads"][:20]:
            print(f"  {d['leaf'][:90]:90s} abs {d['max_abs']:.2e} rel {d['rel']:.2e}")
    meta = {**run_metadata(), "device": device_name(), "argv": sys.argv,
            "deterministic": args.deterministic, "model": "small" if args.small else "paper",
            "sequences": args.sequences, "seq_len": args.seq_len,
            "xla_flags": os.environ.get("XLA_FLAGS", "")}
    write_json(rows, Path(args.out) / "update_repeat.json" if args.out else None, meta)


if __name__ == "__main__":
    main()
