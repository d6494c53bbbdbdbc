"""The planner's model step: the model's own (XLA) against the fused kernels, per step.

    python experiments/bench/fused_step_bench.py [--robot go1] [--rows 521] [--steps 64]
        [--repeats 5] --out FILE.json

A chain of ``--steps`` sequential prior steps (with the reward head at each, as a candidate
rollout runs them) on ``--rows`` rows (521 = the paper's candidates per MPPI iteration, 500
samples + 20 policy trajectories + the mean), at the paper's model sizes, jitted as one
``scan``; both forms from the same weights and noise. Prints and writes, per form, the
microseconds per step (median of ``--repeats`` timed chains; ``fused_xla`` is the fused
step's arithmetic as XLA ops: its shared layers without the kernels) and, for the fused form, its
largest difference from the model's step over the chain (weights perturbed by
``--perturb``) (h, x, reward; and the fraction of
latent samples that differ) and the first step's.

On a CPU both forms are XLA ops (the fused one's reference arithmetic): the timing there says
nothing about the kernels. Needs a CUDA GPU for the kernel.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

import jax
import jax.numpy as jnp

from viploco import model as im
from viploco.bench.common import device_name, time_call
from viploco.bench.planner_bench import fresh_model
from viploco.planning import fused_dense as fdm
from viploco.planning.fused_model import fused_step, pack


def _chain(step):
    """``step(weights, y, a, noise) -> (y', r)`` chained by a scan, jitted; the weights are
    an argument, as in the planner (session 44's first three runs closed over them as
    constants, and there the fused step's XLA form was as slow as its kernels)."""
    def run(weights, y, actions, noise):
        def body(y, inp):
            a, g = inp
            y1, r = step(weights, y, a, g)
            return y1, (r, y1.x)

        return jax.lax.scan(body, y, (actions, noise))

    return jax.jit(run)


def _tiling_name() -> str:
    return (f"{fdm.BLOCK_M}x{fdm.BLOCK_N}x{fdm.BLOCK_K}w{fdm.NUM_WARPS}"
            f"s{fdm.NUM_STAGES}u{int(fdm.UNROLL)}")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options (``argv`` default: ``sys.argv[1:]``)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="go1")
    ap.add_argument("--rows", type=int, default=521)
    ap.add_argument("--steps", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--perturb", type=float, default=0.05,
                    help="std of noise added to every weight (the init leaves the reward and "
                         "force layers at 0, which would hide their differences)")
    ap.add_argument("--blocks", default="",
                    help="comma-separated kernel tilings to time besides the default, each "
                         "BMxBNxBKwWARPSsSTAGESuUNROLL (e.g. 64x64x32w4s2u1)")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    for b in a.blocks.split(","):
        try:
            if b:
                fdm.tiling_settings(b)
        except ValueError as e:
            ap.error(f"--blocks: {e}")
    return a


def main() -> None:
    a = parse_args()
    key = jax.random.PRNGKey(0)
    k_init, k_y, k_a, k_g = jax.random.split(key, 4)
    _, dims, params = fresh_model(a.robot, im.InternalModelConfig(), k_init)
    cfg = params.cfg
    leaves, tree = jax.tree.flatten(params.variables)
    noise_keys = jax.random.split(jax.random.PRNGKey(1), len(leaves))
    leaves = [w + a.perturb * jax.random.normal(k, w.shape)
              for w, k in zip(leaves, noise_keys, strict=True)]
    params = dataclasses.replace(params, variables=jax.tree.unflatten(tree, leaves))
    y0 = im.initial_state(params, a.rows)
    y0 = im.ModelState(h=jnp.tanh(jax.random.normal(k_y, y0.h.shape)), z=y0.z,
                       x=0.1 * jax.random.normal(k_y, y0.x.shape))
    actions = jax.random.normal(k_a, (a.steps, a.rows, dims.action))
    noise = jax.vmap(lambda k: im.prior_noise(params, k, (a.rows,)))(
        jax.random.split(k_g, a.steps))
    fw = pack(params)

    def model_step(p, y, act, g):
        return im.imagine_step_from_noise(p, y, act, g), im.reward(p, y, act).mean()

    def fused(w, y, act, g):
        h, z, x, r = fused_step(w, y.h, y.z, y.x, act, g)
        return im.ModelState(h=h, z=z, x=x), r

    default = _tiling_name()
    forms = [("model", None), ("fused", default), ("fused_in_trip", None), ("fused_xla", None)]
    forms += [("fused", b) for b in a.blocks.split(",") if b and b != default]
    outs, rows = {}, []
    for name, tiling in forms:
        label = name if tiling is None or tiling == default else f"fused_{tiling}"
        # fused_xla: the fused arithmetic (shared layers, one product each) as XLA ops;
        # the other fused forms: the Pallas kernel on a CUDA GPU; fused_in_trip: the kernel
        # with each K chunk loaded in the trip that uses it
        settings = {"DEFAULT_USE_PALLAS": False if name == "fused_xla" else None,
                    "PREFETCH": name != "fused_in_trip",
                    **(fdm.tiling_settings(tiling) if tiling is not None else {})}
        fn = _chain(model_step if name == "model" else fused)   # a new trace
        args = ((params if name == "model" else fw), y0, actions, noise)
        try:
            with fdm.settings(settings):
                compile_s, s = time_call(lambda fn=fn, args=args: fn(*args), a.repeats)
                outs[label] = fn(*args)
        except Exception as e:  # noqa: BLE001 -- a tiling Triton rejects: recorded
            rows.append({"form": label, "tiling": tiling, "error": repr(e)[:300]})
            continue
        rows.append({"form": label, "tiling": tiling, "us_per_step": 1e6 * s / a.steps,
                     "compile_s": compile_s})
    (yr, (rr, xr)), (yf, (rf, xf)) = outs["model"], outs["fused"]
    best = min((r for r in rows if "us_per_step" in r), key=lambda r: r["us_per_step"])
    diff = {"h_last": float(jnp.max(jnp.abs(yr.h - yf.h))),
            "x_max": float(jnp.max(jnp.abs(xr - xf))),
            "x_first_step": float(jnp.max(jnp.abs(xr[0] - xf[0]))),
            "reward_max": float(jnp.max(jnp.abs(rr - rf))),
            "reward_first_step": float(jnp.max(jnp.abs(rr[0] - rf[0]))),
            "z_rows_differ_last": float(jnp.mean(jnp.any(
                jnp.abs(yr.z - yf.z) > 0.5, axis=-1)))}
    result = {"meta": {"device": device_name(), "jax": jax.__version__, "robot": a.robot,
                       "rows": a.rows, "steps": a.steps, "repeats": a.repeats, "perturb": a.perturb,
                       "deter": cfg.deter, "hidden": cfg.hidden, "stoch": cfg.stoch,
                       "classes": cfg.classes, "head_units": cfg.head_units,
                       "date": time.strftime("%Y-%m-%dT%H:%M:%S%z")},
              "rows": rows, "fastest": best["form"], "difference": diff}
    print(f"model step chain, {device_name()}, {a.rows} rows x {a.steps} steps")
    print(f"  {'form':22s} {'us/step':>9s} {'compile s':>10s}")
    for r in rows:
        if "error" in r:
            print(f"  {r['form']:22s} error: {r['error']}")
            continue
        print(f"  {r['form']:22s} {r['us_per_step']:9.1f} {r['compile_s']:10.1f}")
    for k, v in diff.items():
        print(f"  {k:22s} {v:.3g}")
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    with open(a.out, "w") as fh:
        json.dump(result, fh, indent=1)


if __name__ == "__main__":
    main()
