"""Depth CNN of the internal model: forward and gradient time of the encoder, the decoder
and each of their layers, with the decoder's transposed convolutions in both forms.

Why: session 31's profile of one model update (H200, 16 x 64) put 29 of its 51 ms in cuDNN
kernels outside the chain, and a blind update took 21 ms. The decoder's gradient was the
culprit: ``nn.ConvTranspose`` is an input-dilated convolution, and its weight gradient ran
as a slow cuDNN kernel (20 ms for the last layer, 16 -> 1 channels at 1,024 frames). The
decoder now computes the same transposed convolutions as stride-1 convolutions plus a pixel
shuffle (``viploco.model.networks.subpixel_conv_transpose``). Rows: ``dilated`` (the
``lax.conv_transpose`` form) and ``subpixel`` (the package's), same weights and inputs.

Run: ``python experiments/bench/depth_cnn_bench.py [--frames 1024] --out DIR`` (paper sizes:
64 x 64 depth, channel multiplier 16, kernel 4). Writes DIR/depth_cnn.json, prints a table.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from viploco import model as im
from viploco.bench.common import device_name, print_table, run_metadata, write_json
from viploco.model.networks import DepthDecoder, DepthEncoder, subpixel_conv_transpose


def _ms(fn, *args, repeats: int) -> float:
    fn = jax.jit(fn)
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def _fwd_grad(apply, params, x, repeats: int) -> tuple[float, float]:
    grad = jax.grad(lambda p, x: jnp.sum(apply(p, x) ** 2))
    return _ms(apply, params, x, repeats=repeats), _ms(grad, params, x, repeats=repeats)


def dilated_conv_transpose(x: jax.Array, kernel: jax.Array, stride: int) -> jax.Array:
    """The old form, what ``nn.ConvTranspose(padding='SAME')`` computes: a convolution of
    the stride-dilated input (same signature as ``subpixel_conv_transpose``)."""
    return jax.lax.conv_transpose(x, kernel, (stride, stride), "SAME",
                                  dimension_numbers=("NHWC", "HWIO", "NHWC"))


FORMS = {"dilated": dilated_conv_transpose, "subpixel": subpixel_conv_transpose}


def transposed(form: str, stride: int):
    """One transposed convolution, kernel (k, k, Cin, Cout), in the given form."""
    return lambda w, x: FORMS[form](x, w, stride)


def decoder_layers(cfg: im.InternalModelConfig, size: int) -> list[tuple[int, int, int]]:
    """(Cin, Cout, input resolution) of each transposed convolution of the model's
    DepthDecoder, read from its initialised kernels (k, k, Cin, Cout)."""
    stages = im.ModelDims(proprio=1, action=1, joints=1, depth_hw=(size, size)).cnn_stages(cfg)
    dec = DepthDecoder(cfg.cnn_depth, cfg.cnn_kernel, stages, cfg.cnn_min_res)
    params = dec.init(jax.random.PRNGKey(0), jnp.zeros((1, 1)))["params"]
    return [(*params[f"ConvTranspose_{i}"]["kernel"].shape[2:], cfg.cnn_min_res * 2 ** i)
            for i in range(stages)]


def measure(frames: int, size: int, cfg: im.InternalModelConfig, repeats: int
            ) -> list[dict[str, Any]]:
    key = jax.random.PRNGKey(0)
    layers = decoder_layers(cfg, size)
    rows = []
    img = jax.random.uniform(key, (frames, size, size)) - 0.5
    enc = DepthEncoder(cfg.cnn_depth, cfg.cnn_kernel, len(layers))
    fwd, grad = _fwd_grad(enc.apply, enc.init(key, img[:1]), img, repeats)
    rows.append({"part": "encoder", "form": "conv", "fwd_ms": fwd, "grad_ms": grad})
    for form in ("dilated", "subpixel"):
        conv = transposed(form, 2)
        total_f = total_g = 0.0
        for cin, cout, res in layers:
            x = jax.random.normal(key, (frames, res, res, cin))
            w = nn.initializers.lecun_normal()(key, (cfg.cnn_kernel, cfg.cnn_kernel, cin, cout))
            fwd, grad = _fwd_grad(conv, w, x, repeats)
            total_f, total_g = total_f + fwd, total_g + grad
            rows.append({"part": f"convT {cin}->{cout} @{res}", "form": form, "fwd_ms": fwd,
                         "grad_ms": grad})
        rows.append({"part": "decoder convTs (sum)", "form": form, "fwd_ms": total_f,
                     "grad_ms": total_g})
    return rows


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options (``argv`` default: ``sys.argv[1:]``)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=1024, help="images per call (16 x 64)")
    ap.add_argument("--size", type=int, default=64, help="depth image side [px]")
    ap.add_argument("--depth", type=int, default=im.InternalModelConfig.cnn_depth,
                    help="channel multiplier")
    ap.add_argument("--kernel", type=int, default=im.InternalModelConfig.cnn_kernel)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default=None, help="folder for depth_cnn.json")
    return ap.parse_args(argv)


def main() -> None:
    a = parse_args()
    cfg = dataclasses.replace(im.InternalModelConfig(), cnn_depth=a.depth, cnn_kernel=a.kernel)
    rows = measure(a.frames, a.size, cfg, a.repeats)
    meta = {**run_metadata(), "device": device_name(), "argv": sys.argv, "frames": a.frames,
            "size": a.size, "depth": a.depth, "kernel": a.kernel}
    write_json(rows, Path(a.out) / "depth_cnn.json" if a.out else None, meta)
    print(f"depth CNN, {a.frames} frames of {a.size} x {a.size}, {meta['device']}")
    print_table(rows, ["part", "form", "fwd_ms", "grad_ms"])


if __name__ == "__main__":
    main()
