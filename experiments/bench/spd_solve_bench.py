"""The Newton solver's per-env SPD solves at the env's batch: MJX's Cholesky against
viploco.env.spd_solve.

Why: at 4,096 Go1 envs an H100 training iteration spent ~31 ms in cuSOLVER's batched
Cholesky and cuBLAS's triangular solves (400 factorisations, 500 solve pairs: session 41's
profile), ~60 us per 18 x 18 factorisation of the whole batch. Floor: the batch is 5.3 MB
(read once) and ~8 MFLOP, a few microseconds. Forms, each ``jit(vmap(...))`` over (B, n, n)
H and (B, n) g, as the solver calls them:

- ``cholesky``: ``cho_solve(cho_factor((H + H^T) / 2), g)``, MJX's Newton step;
- ``spd_solve``: viploco.env.spd_solve.spd_solve (one Pallas kernel on a CUDA GPU);
- ``spd_solve_xla``: the per-system unrolled arithmetic as XLA ops
  (``solve_batch(..., use_pallas=False)``, the path off a GPU);
- ``spd_solve_ExW`` (``--tiles``): the kernel with E systems per program and W warps;
  suffix ``s`` with ``row_by_sum`` (no layout change per column), ``g`` with ``gather`` (H
  read in place, no padded copy).

Each row (printed as it is measured): microseconds per call (median of ``--repeats`` timed calls, each a scan of
``--calls`` solves so that launch overhead is amortised as in the env's loop), and the
largest error against ``cholesky`` relative to its largest entry, and the seconds the timed
program took to compile. Session 42 (H100): the first kernel (a thread per system, the
factor written out as n^3 / 6 scalar steps in registers) took 224 s to compile at n = 18;
the kernel is now tiled (viploco.env.spd_solve._tiled_kernel).

Run: ``python experiments/bench/spd_solve_bench.py [--batch 4096] [--n 18] --out DIR``;
writes DIR/spd_solve.json and prints the table.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=4096, help="systems per call (envs)")
    ap.add_argument("--n", type=int, nargs="+", default=[18], help="system sizes (Go1: 18)")
    ap.add_argument("--calls", type=int, default=100, help="solves per timed program")
    ap.add_argument("--repeats", type=int, default=5, help="timed programs per form")
    ap.add_argument("--tiles", default="",
                    help="extra Pallas forms, ENVSxWARPS[s][g] comma-separated (e.g. 2x2,8x4,2x2sg): "
                         "systems per program and warps, against the default "
                         "spd_solve.ENVS x NUM_WARPS; s: the factor's row by a second "
                         "masked sum (row_by_sum); g: H read by masked gathers, no padded "
                         "copy (gather); GPU only")
    ap.add_argument("--out", default=None, help="folder for spd_solve.json")
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    import jax
    import jax.numpy as jnp

    from viploco.bench.common import device_name, print_table, run_metadata, time_call, write_json
    from viploco.env import spd_solve as sp

    def cholesky(h, g):
        sym = 0.5 * (h + h.T)
        return jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(sym), g)

    forms = {"cholesky": jax.vmap(cholesky), "spd_solve": jax.vmap(sp.spd_solve),
             "spd_solve_xla": lambda h, g: sp.solve_batch(h, g, use_pallas=False)}
    for tile in filter(None, args.tiles.split(",")):
        m = re.fullmatch(r"(\d+)x(\d+)([sg]*)", tile)
        if m is None:
            raise SystemExit(f"--tiles: {tile!r} is not ENVSxWARPS[s][g] (e.g. 2x2, 2x2sg)")
        kw = {"envs": int(m[1]), "num_warps": int(m[2]), "row_by_sum": "s" in m[3],
              "gather": "g" in m[3]}
        forms[f"spd_solve_{tile}"] = lambda h, g, kw=kw: sp._solve_pallas(h, g, **kw)
    rows = []
    for n in args.n:
        a = jax.random.normal(jax.random.PRNGKey(0), (args.batch, n, n))
        h = a @ jnp.swapaxes(a, 1, 2) / n + jnp.eye(n)
        g = jax.random.normal(jax.random.PRNGKey(1), (args.batch, n))
        ref = jax.jit(forms["cholesky"])(h, g)
        for name, f in forms.items():
            row = {"device": device_name(), "form": name, "batch": args.batch, "n": n}
            try:
                # a chain of solves (each g the last x, rescaled), as the solver's trips chain
                def chain(h, g, f=f):
                    def body(x, _):
                        y = f(h, x)
                        return y / jnp.max(jnp.abs(y), axis=-1, keepdims=True), None
                    return jax.lax.scan(body, g, None, length=args.calls)[0]
                one = jax.jit(f)
                err = float(jnp.abs(one(h, g) - ref).max() / jnp.abs(ref).max())
                t0 = time.perf_counter()
                compiled = jax.jit(chain).lower(h, g).compile()
                compile_s = time.perf_counter() - t0
                _, med = time_call(lambda c=compiled: c(h, g), args.repeats)
                row.update(us_per_call=1e6 * med / args.calls, rel_error=err,
                           compile_s=compile_s, error=None)
            except Exception as e:  # noqa: BLE001 - the row says why (e.g. no Triton)
                row.update(us_per_call=float("nan"), rel_error=float("nan"),
                           compile_s=float("nan"), error=f"{type(e).__name__}: {str(e)[:300]}")
            rows.append(row)
            print(row, flush=True)  # as it comes: a call cut short keeps the rows so far
    print_table(rows, ["device", "form", "batch", "n", "us_per_call", "rel_error", "compile_s",
                       "error"])
    write_json(rows, Path(args.out) / "spd_solve.json" if args.out else None,
               {**run_metadata(), "argv": sys.argv})


if __name__ == "__main__":
    main()
