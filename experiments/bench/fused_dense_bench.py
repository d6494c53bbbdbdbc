"""One fused dense layer alone: the Pallas kernel against XLA, per prologue.

    python experiments/bench/fused_dense_bench.py [--rows 521] [--width 512] [--repeats 5]
        --out FILE.json

Why: in session 44 every launch of the fused kernel (viploco.planning.fused_dense) took
17-88 us on an H100 inside the planner, whatever its tiling, where XLA's product of the same
layer takes 2-12 us. This isolates one layer, ``rows x width -> width`` (the planner's
candidate rows, the model's hidden size), applied ``--chain`` times in sequence (a
``fori_loop``, each output the next input) so that the device time per application is
measured without launch gaps, for each form:

* ``xla_raw``: ``x @ W`` (XLA, the floor of the product alone);
* ``xla_ln``: ``silu(LayerNorm(x)) @ W`` (``fused_dense``'s XLA form: reduction,
  elementwise, product);
* ``kernel_raw`` / ``kernel_ln``: ``fused_dense`` with the RAW / LN_SILU prologue (Pallas);
* ``kernel_ln_n1``: the LN_SILU kernel with a 1-column output (the reward mean's layer),
  whose time is all overhead;
* ``pallas_matmul``: a plain Pallas matmul in the documented block form (BlockSpecs of
  ``(BLOCK_M, K)`` and ``(K, BLOCK_N)``, slices of them in the K loop; rows padded to a
  multiple of ``BLOCK_M``), the reference for what Triton makes of a product at this size
  without ``fused_dense``'s gathered loads and masks;
* ``pallas_ln_matmul``: the same block form with the LN_SILU prologue (row statistics in a
  first K loop, each chunk normalised before its product): if it is as fast as
  ``pallas_matmul``, the prologue is not what slows ``fused_dense``.

* ``kernel_raw_in_trip`` / ``kernel_ln_in_trip``: the kernel with ``PREFETCH`` off (each K
  chunk loaded in the trip that uses it: session 44's kernel);
* ``kernel_ln_bf16``: the LN kernel with bfloat16 operands (``DOT_BF16``);
* ``kernel_ln@BMxBNxBKwW``: the LN kernel at other tilings (``--tilings``).

Times: the wall time of the chain per layer (it includes the ``fori_loop``'s per-trip
host round trip, ~10-15 us on an H100/H200: session 45's first run had every form at
19-32 us), and from one traced call the device time per layer (the kernels' summed
durations over ``--chain``) and the mean duration of the form's main kernel.

If ``kernel_raw`` is already far above ``xla_raw``, the kernel's loads or product are slow
(not its LayerNorm); if ``kernel_ln_n1`` is close to ``kernel_ln``, the time does not scale
with the work at all. Needs a CUDA GPU for the kernel forms (on a CPU they run interpreted:
correct, not timed meaningfully).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import tempfile
import time

import jax
import jax.numpy as jnp

from viploco.bench.common import device_name, time_call
from viploco.planning import fused_dense as fdm
from viploco.planning.fused_dense import Prologue, Segment, fused_dense


def _forms(width: int, tilings: list[str]):
    raw, ln = (Segment(Prologue.RAW, width),), (Segment(Prologue.LN_SILU, width),)

    def layer(segments, with_ln, use_pallas):
        def f(x, w, scale, bias):
            inputs = (x, scale, bias) if with_ln else (x,)
            return fused_dense(segments, inputs, w, use_pallas=use_pallas)[0]
        return f

    kln = layer(ln, True, True)

    def block_matmul(x, w, s, b, with_ln):
        from jax.experimental import pallas as pl
        from jax.experimental.pallas import triton as plt

        bm, bn, bk = fdm.BLOCK_M, fdm.BLOCK_N, fdm.BLOCK_K
        rows, kdim = x.shape
        n = w.shape[1]
        padded = -(-rows // bm) * bm
        xp = jnp.pad(x, ((0, padded - rows), (0, 0)))

        def body(x_ref, w_ref, s_ref, b_ref, o_ref):
            trips = kdim // bk
            if with_ln:
                def stats(t, c):
                    v = x_ref[:, pl.ds(t * bk, bk)]
                    return (c[0] + jnp.sum(v, 1, keepdims=True),
                            c[1] + jnp.sum(v * v, 1, keepdims=True))

                zero = jnp.zeros((bm, 1), jnp.float32)
                s1, s2 = jax.lax.fori_loop(0, trips, stats, (zero, zero))
                mean = s1 / kdim
                rstd = jax.lax.rsqrt(jnp.maximum(s2 / kdim - mean * mean, 0.0) + fdm.LN_EPS)

            def step(t, acc):
                xa = x_ref[:, pl.ds(t * bk, bk)]
                if with_ln:
                    g = s_ref[pl.ds(t * bk, bk)][None, :]
                    c = b_ref[pl.ds(t * bk, bk)][None, :]
                    xa = jax.nn.silu((xa - mean) * rstd * g + c)
                wb = w_ref[pl.ds(t * bk, bk), :]
                return acc + jnp.dot(xa, wb, preferred_element_type=jnp.float32)

            o_ref[...] = jax.lax.fori_loop(0, trips, step, jnp.zeros((bm, bn), jnp.float32))

        out = pl.pallas_call(
            body, out_shape=jax.ShapeDtypeStruct((padded, n), jnp.float32),
            grid=(padded // bm, n // bn),
            in_specs=[pl.BlockSpec((bm, kdim), lambda i, j: (i, 0)),
                      pl.BlockSpec((kdim, bn), lambda i, j: (0, j)),
                      pl.BlockSpec((kdim,), lambda i, j: (0,)),
                      pl.BlockSpec((kdim,), lambda i, j: (0,))],
            out_specs=pl.BlockSpec((bm, bn), lambda i, j: (i, j)),
            interpret=jax.default_backend() != "gpu",
            compiler_params=plt.CompilerParams(num_warps=fdm.NUM_WARPS,
                                               num_stages=fdm.NUM_STAGES),
        )(xp, w, s, b)
        return out[:rows]

    # name -> (layer, fused_dense module settings while it is traced)
    forms = {
        "xla_raw": (lambda x, w, s, b: x @ w, {}),
        "xla_ln": (layer(ln, True, False), {}),             # fused_dense's XLA form
        "kernel_raw": (layer(raw, False, True), {}),
        "kernel_ln": (kln, {}),
        # 1 output column, broadcast back to the width so the chain keeps its shape
        "kernel_ln_n1": (lambda x, w, s, b: x + kln(x, w[:, :1], s, b), {}),
        "kernel_raw_in_trip": (layer(raw, False, True), {"PREFETCH": False}),
        "kernel_ln_in_trip": (kln, {"PREFETCH": False}),
        "kernel_ln_bf16": (kln, {"DOT_BF16": True}),
        "pallas_matmul": (lambda x, w, s, b: block_matmul(x, w, s, b, False), {}),
        "pallas_ln_matmul": (lambda x, w, s, b: block_matmul(x, w, s, b, True), {}),
    }
    for t in tilings:
        forms[f"kernel_ln@{t}"] = (kln, fdm.tiling_settings(t))
    return forms


def device_time(fn, trace_dir: str) -> tuple[float, float, str]:
    """From one traced call of ``fn``: (summed kernel durations [us], mean duration of the
    kernel with the largest total [us], its name)."""
    from planner_profile import _trace_events, device_kernels, kernels_by_name

    with jax.profiler.trace(trace_dir, create_perfetto_trace=True):
        jax.block_until_ready(fn())
    kern = device_kernels(_trace_events(trace_dir))
    if not kern:
        return float("nan"), float("nan"), ""
    name, durs = max(kernels_by_name(kern).items(), key=lambda kv: sum(kv[1]))
    return sum(float(e["dur"]) for e in kern), statistics.fmean(durs), name


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options (``argv`` default: ``sys.argv[1:]``)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=521)
    ap.add_argument("--width", type=int, default=512)
    ap.add_argument("--chain", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--tilings", default="",
                    help="comma-separated BMxBNxBKwWARPS tilings of the LN kernel to add")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    a.tilings = [t for t in a.tilings.split(",") if t]
    for t in a.tilings:
        try:
            fdm.tiling_settings(t)
        except ValueError as e:
            ap.error(f"--tilings: {e}")
    return a


def main() -> None:
    a = parse_args()
    k = jax.random.split(jax.random.PRNGKey(0), 4)
    x = jax.random.normal(k[0], (a.rows, a.width))
    w = jax.random.normal(k[1], (a.width, a.width)) / a.width ** 0.5
    scale = 1.0 + 0.1 * jax.random.normal(k[2], (a.width,))
    bias = 0.1 * jax.random.normal(k[3], (a.width,))
    rows = []
    for name, (layer, settings) in _forms(a.width, a.tilings).items():
        def chain(x, w, s, b, layer=layer):
            return jax.lax.fori_loop(0, a.chain, lambda i, v: jnp.tanh(layer(v, w, s, b)), x)

        fn = jax.jit(chain)      # a new trace: the settings below are read while tracing
        try:
            with fdm.settings(settings):
                compile_s, sec = time_call(lambda fn=fn: fn(x, w, scale, bias), a.repeats)
                dev_us, main_us, main = device_time(lambda fn=fn: fn(x, w, scale, bias),
                                                    tempfile.mkdtemp(prefix="fused_dense_"))
        except Exception as e:  # noqa: BLE001 -- a form that does not compile: recorded
            rows.append({"form": name, "error": repr(e)[:300]})
            continue
        traced = not math.isnan(dev_us)      # NaN off a GPU (no device stream in the trace)
        rows.append({"form": name, "us_per_layer": 1e6 * sec / a.chain,
                     "device_us_per_layer": dev_us / a.chain if traced else None,
                     "main_kernel_us": main_us if traced else None,
                     "main_kernel": main[:80], "compile_s": compile_s})
    result = {"meta": {"device": device_name(), "jax": jax.__version__, "rows": a.rows,
                       "width": a.width, "chain": a.chain, "repeats": a.repeats,
                       "tiling": [fdm.BLOCK_M, fdm.BLOCK_N, fdm.BLOCK_K, fdm.NUM_WARPS,
                                  fdm.NUM_STAGES], "prefetch": fdm.PREFETCH,
                       "date": time.strftime("%Y-%m-%dT%H:%M:%S%z")}, "rows": rows}
    print(f"one dense layer, {device_name()}, {a.rows} x {a.width} -> {a.width}, "
          f"{a.chain} in sequence (each + tanh)")
    for r in rows:
        if "error" in r:
            print(f"  {r['form']:22s} error: {r['error']}")
        else:
            dev = r["device_us_per_layer"] or float("nan")
            main_us = r["main_kernel_us"] or float("nan")
            print(f"  {r['form']:22s} wall {r['us_per_layer']:6.1f} us  device {dev:6.1f} us"
                  f"  main kernel {main_us:6.1f} us  (compile {r['compile_s']:.1f} s)  "
                  f"{r['main_kernel'][:40]}")
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    with open(a.out, "w") as fh:
        json.dump(result, fh, indent=1)


if __name__ == "__main__":
    main()
