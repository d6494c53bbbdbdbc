"""One dense layer with its input's normalisation done in the same GPU kernel.

Why: the planner's model step is a chain of small dense layers (``Dense -> LayerNorm ->
SiLU`` on ~521 rows, viploco.model.networks). XLA gives each layer three kernels: the matrix
product, a reduction for the LayerNorm's row statistics, and an elementwise pass that
normalises and activates, each 2-12 us on an H100 (session 30's trace: ~41 kernels per
model step; experiments/bench/NOTES.md). Here a
layer's consumer does its producer's normalisation while it loads its input: one kernel per
layer instead of three.

What: :func:`fused_dense`, ``out = sum_s prologue_s(x_s) @ W[rows of s] (+ bias)``, where
the K rows of ``W`` are split into segments, one per input, and each segment's input is
transformed as it is loaded (:class:`Prologue`):

* ``RAW``: as is;
* ``SYMLOG``: ``symlog(x)`` with the entries where ``keep`` is 0 set to 0 (the model's view
  of x, viploco.model.frames);
* ``LN_SILU``: ``silu(LayerNorm(x))`` with the layer's scale and bias (flax's LayerNorm:
  eps 1e-6, variance E[x^2] - E[x]^2 clipped at 0), the row statistics computed in the
  kernel (each program recomputes its rows' statistics: K floats per row, read twice);
* ``GRU``: the new GRU state h' from the GRU's raw gate pre-activations (B, 3D) and h (B, D)
  (viploco.model.networks.LayerNormGRU: LayerNorm over the 3D gates, then reset, candidate
  and update). Programs of the first output column block also store h' (the second output).

An input can be a column window of a wider array (``offset``): the consumer reads its part
of a fused producer's output in place, without a slicing copy.

The kernel is one Pallas (Triton) program per (row block, column block) with the K loop
inside; :func:`fused_dense_reference` is the same arithmetic as XLA ops, which tests compare
against the kernel interpreted on the CPU. **Status: the kernel is off by default**
(``DEFAULT_USE_PALLAS``): measured, it is slower than XLA's own kernels. One 521 x 512 ->
512 layer on an H200 (session 45, experiments/bench/NOTES.md): XLA's product 7.97 us of
device time, this kernel 10.57 us with a RAW input and 18.92 with the LayerNorm + SiLU
prologue (12.03 at 16 x 64 x 64 tiles); the prologue's two K loops alone (a 1-column output)
15.18 us. Each program walks K in sequence at ~0.45 us a trip, with or without the loads
issued a trip ahead (``PREFETCH``: -2 %); smaller tiles (more programs to hide it) help. A planner
control step took 16.24 ms with the kernel against 9.21 with the model's own step (H200);
so viploco.planning.fused_model's step runs the XLA form unless the kernel is turned on.
Matrix products use the default precision (TF32 on an H100, as XLA's own) unless
``DOT_BF16``. Not differentiable (the planner does not differentiate the model).
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import functools
import re
from collections.abc import Iterator, Mapping
from typing import Any

import jax
import jax.numpy as jnp

from viploco.model.latent import symlog
from viploco.model.networks import gru_update

Array = jax.Array

LN_EPS = 1e-6
"""flax.linen.LayerNorm's default epsilon (the model's LayerNorms use it)."""
BLOCK_M = 32
"""Rows per program. 521 candidate rows give 17 row blocks."""
BLOCK_N = 64
"""Output columns per program."""
BLOCK_K = 32
"""K chunk per loop trip."""
NUM_WARPS = 4
"""Warps per program."""
NUM_STAGES = 2
"""Triton software-pipelining stages of the K loop."""
PREFETCH = True
"""Issue each K chunk's loads one loop trip ahead (:func:`_kernel`); False: in the trip that
uses them (session 44's kernel). H200, session 45: -10 % for a RAW layer, -2 % for an LN
layer, -3 % for the planner (experiments/bench/NOTES.md)."""
DOT_BF16 = False
"""Round both operands of each chunk's product to bfloat16 (float32 accumulation), as
``MPPIConfig.matmul_precision`` BF16 does for XLA's products; default off (TF32)."""
UNROLL = False
"""Unroll the K loops into straight-line code (Python loops) instead of ``fori_loop``.
Measured on an H100 (session 44, experiments/bench/NOTES.md): 383 against 375 us per model
step rolled, and 51 s of compilation against 2: off."""


_TILING = re.compile(r"(\d+)x(\d+)x(\d+)w(\d+)(?:s(\d+))?(?:u([01]))?")


def tiling_settings(name: str) -> dict[str, int | bool]:
    """The module settings that a tiling name ``BMxBNxBKwW[sS][uU]`` stands for (BLOCK_M,
    BLOCK_N, BLOCK_K, NUM_WARPS, and NUM_STAGES / UNROLL when given), for benchmarks that
    sweep tilings. They are read when a program is traced."""
    m = _TILING.fullmatch(name)
    if m is None:
        raise ValueError(f"tiling {name!r} is not BMxBNxBKwWARPS[sSTAGES][uUNROLL], e.g. "
                         "16x64x64w4 or 64x64x32w4s2u0")
    bm, bn, bk, warps, stages, unroll = m.groups()
    out: dict[str, int | bool] = {"BLOCK_M": int(bm), "BLOCK_N": int(bn), "BLOCK_K": int(bk),
                                  "NUM_WARPS": int(warps)}
    if stages is not None:
        out["NUM_STAGES"] = int(stages)
    if unroll is not None:
        out["UNROLL"] = unroll == "1"
    return out


_SETTINGS = ("BLOCK_M", "BLOCK_N", "BLOCK_K", "NUM_WARPS", "NUM_STAGES", "PREFETCH",
             "DOT_BF16", "UNROLL", "DEFAULT_USE_PALLAS")


@contextlib.contextmanager
def settings(values: Mapping[str, Any]) -> Iterator[None]:
    """This module's settings (tiling, ``PREFETCH``, ``DOT_BF16``, ``UNROLL``,
    ``DEFAULT_USE_PALLAS``) changed to ``values`` inside the block and restored after it,
    for benchmarks that compare them. They are read when a program is traced, so trace
    (e.g. call a new jit the first time) inside the block."""
    unknown = sorted(set(values) - set(_SETTINGS))
    if unknown:
        raise ValueError(f"fused_dense.settings: unknown setting(s) {unknown}; the settings "
                         f"are {list(_SETTINGS)}.")
    module = globals()
    saved = {k: module[k] for k in values}
    module.update(values)
    try:
        yield
    finally:
        module.update(saved)


class Prologue(enum.Enum):
    """How a segment's input is transformed as the kernel loads it (module docstring)."""

    RAW = "raw"
    SYMLOG = "symlog"
    LN_SILU = "ln_silu"
    GRU = "gru"


@dataclasses.dataclass(frozen=True)
class Segment:
    """One input of :func:`fused_dense` and its K rows of W (static description).

    ``width``: K rows of W it feeds (for ``GRU``: D, the state size); ``offset``: first
    column of the input array that it reads (``LN_SILU``/``RAW``/``SYMLOG``: columns
    ``offset .. offset + width``; ``GRU``: 0)."""

    prologue: Prologue
    width: int
    offset: int = 0


def _ln(x: Array, scale: Array, bias: Array) -> Array:
    mean = jnp.mean(x, -1, keepdims=True)
    var = jnp.maximum(jnp.mean(x * x, -1, keepdims=True) - mean * mean, 0.0)
    return (x - mean) * jax.lax.rsqrt(var + LN_EPS) * scale + bias


def _segment_input(seg: Segment, arrays: tuple[Array, ...]) -> Array:
    """The transformed (B, width) input of one segment, as XLA ops."""
    if seg.prologue is Prologue.GRU:
        parts, h, scale, bias = arrays
        return gru_update(*jnp.split(_ln(parts, scale, bias), 3, axis=-1), h)
    x = arrays[0][:, seg.offset: seg.offset + seg.width]
    if seg.prologue is Prologue.RAW:
        return x
    if seg.prologue is Prologue.SYMLOG:
        return jnp.where(arrays[1] > 0.5, symlog(x), 0.0)
    return jax.nn.silu(_ln(x, arrays[1], arrays[2]))


def _arity(p: Prologue) -> int:
    return {Prologue.RAW: 1, Prologue.SYMLOG: 2, Prologue.LN_SILU: 3, Prologue.GRU: 4}[p]


def _split_inputs(segments: tuple[Segment, ...], inputs: tuple[Array, ...]
                  ) -> list[tuple[Array, ...]]:
    out, i = [], 0
    for seg in segments:
        n = _arity(seg.prologue)
        out.append(tuple(inputs[i: i + n]))
        i += n
    if i != len(inputs):
        raise ValueError(f"fused_dense: the segments take {i} input arrays, got {len(inputs)}.")
    return out


def fused_dense_reference(segments: tuple[Segment, ...], inputs: tuple[Array, ...],
                          w: Array, bias: Array | None) -> tuple[Array, Array | None]:
    """:func:`fused_dense` as XLA ops: (out (B, N), h' (B, D) or None)."""
    parts = _split_inputs(segments, inputs)
    xs = [_segment_input(s, a) for s, a in zip(segments, parts, strict=True)]
    out = jnp.concatenate(xs, axis=-1) @ w
    if bias is not None:
        out = out + bias
    h_new = next((x for s, x in zip(segments, xs, strict=True)
                  if s.prologue is Prologue.GRU), None)
    return out, h_new


def _loop(trips: int, body, carry):
    """``fori_loop(0, trips, body, carry)``, as a Python loop when ``UNROLL`` (Pallas'
    Triton lowering has no partial unroll)."""
    if not UNROLL:
        return jax.lax.fori_loop(0, trips, body, carry)
    for t in range(trips):
        carry = body(t, carry)
    return carry


def _kernel(*refs, segments: tuple[Segment, ...], widths: tuple[int, ...], b: int, n: int,
            has_bias: bool, has_gru: bool) -> None:
    """One program: rows ``pid_m * BLOCK_M ...`` x columns ``pid_n * BLOCK_N ...`` of out.

    ``refs``: the segments' flat input refs (as :func:`_split_inputs`), flat W (K n,),
    bias (n,) if any, then the flat outputs out (b n,) and h' (b D,) if a GRU segment.

    Each K loop trip ``fetch``es its chunk's loads and ``use``s them (prologue, then the
    product). With ``PREFETCH`` a trip issues the next chunk's loads before it uses the
    current one (carried in registers), so that their latency can overlap its work (built to
    test whether loads that pass through a prologue before ``dot`` go un-pipelined: they
    hardly do, see ``PREFETCH``). Loads past a segment's width are masked off (no memory
    access).
    """
    from jax.experimental import pallas as pl
    from jax.experimental.pallas import triton as plt

    n_in = sum(_arity(s.prologue) for s in segments)
    groups, rest = _split_inputs(segments, refs[:n_in]), refs[n_in:]
    w_ref = rest[0]
    bias_ref = rest[1] if has_bias else None
    out_ref = rest[1 + has_bias]
    hnew_ref = rest[2 + has_bias] if has_gru else None
    bm, bn, bk = BLOCK_M, BLOCK_N, BLOCK_K
    pid_m, pid_n = pl.program_id(0), pl.program_id(1)
    rows = pid_m * bm + jax.lax.broadcasted_iota(jnp.int32, (bm, 1), 0)
    cols = pid_n * bn + jax.lax.broadcasted_iota(jnp.int32, (1, bn), 1)
    row_ok, col_ok = rows < b, cols < n
    kk = jax.lax.broadcasted_iota(jnp.int32, (1, bk), 1)       # chunk columns
    kr = jax.lax.broadcasted_iota(jnp.int32, (bk, 1), 0)       # chunk rows of W

    def x_ok(k0, width):
        return row_ok & ((k0 + kk) < width)

    def load_x(ref, width_total, col0, width, k0):
        c = k0 + kk
        return plt.load(ref.at[rows * width_total + col0 + c], mask=x_ok(k0, width),
                        other=0.0)

    def vec(ref, k0, width, off=0):
        c = k0 + kk
        return plt.load(ref.at[off + c], mask=c < width, other=0.0)

    def pipelined(trips, fetch, use, carry):
        """``carry = use(t, fetch(t), carry)`` for t < trips, the fetches one trip ahead
        with ``PREFETCH``."""
        if not PREFETCH:
            return _loop(trips, lambda t, c: use(t, fetch(t), c), carry)

        def body(t, c):
            cur, inner = c
            nxt = fetch(t + 1)
            return nxt, use(t, cur, inner)

        return _loop(trips, body, (fetch(0), carry))[1]

    def row_stats(ref, width_total, col0, width):
        # elementwise (bm, bk) sums; one reduction across the chunk at the end
        def use(t, v, c):
            return c[0] + v, c[1] + v * v

        zero = jnp.zeros((bm, bk), jnp.float32)
        s, ss = pipelined(-(-width // bk),
                          lambda t: load_x(ref, width_total, col0, width, t * bk), use,
                          (zero, zero))
        mean = jnp.sum(s, axis=1, keepdims=True) / width
        var = jnp.maximum(jnp.sum(ss, axis=1, keepdims=True) / width - mean * mean, 0.0)
        return mean, jax.lax.rsqrt(var + LN_EPS)

    acc = jnp.zeros((bm, bn), jnp.float32)
    k_base = 0
    for seg, wt, arrs in zip(segments, widths, groups, strict=True):
        width = seg.width
        stats = None
        if seg.prologue is Prologue.LN_SILU:
            stats = row_stats(arrs[0], wt, seg.offset, width)
        elif seg.prologue is Prologue.GRU:
            stats = row_stats(arrs[0], 3 * width, 0, 3 * width)

        def fetch_x(k0, seg=seg, wt=wt, arrs=arrs, width=width):
            """The chunk's loads (floats only: masks are recomputed where used)."""
            if seg.prologue is Prologue.GRU:
                parts, h, scale, bias = arrs
                return (tuple(load_x(parts, 3 * width, g * width, width, k0) for g in range(3))
                        + (load_x(h, width, 0, width, k0),)
                        + tuple(vec(scale, k0, width, g * width) for g in range(3))
                        + tuple(vec(bias, k0, width, g * width) for g in range(3)))
            v = load_x(arrs[0], wt, seg.offset, width, k0)
            if seg.prologue is Prologue.RAW:
                return (v,)
            if seg.prologue is Prologue.SYMLOG:
                return v, vec(arrs[1], k0, width)
            return v, vec(arrs[1], k0, width), vec(arrs[2], k0, width)

        def transform(k0, got, seg=seg, width=width, stats=stats):
            ok = x_ok(k0, width)
            if seg.prologue is Prologue.GRU:
                m, r = stats
                gates = [(got[g] - m) * r * got[4 + g] + got[7 + g] for g in range(3)]
                a = gru_update(*gates, got[3])
                plt.store(hnew_ref.at[rows * width + k0 + kk], a, mask=ok & (pid_n == 0))
                return jnp.where(ok, a, 0.0)
            if seg.prologue is Prologue.RAW:
                return got[0]
            if seg.prologue is Prologue.SYMLOG:
                return jnp.where(ok & (got[1] > 0.5), symlog(got[0]), 0.0)
            m, r = stats
            return jnp.where(ok, jax.nn.silu((got[0] - m) * r * got[1] + got[2]), 0.0)

        def fetch(t, fetch_x=fetch_x, width=width, k_base=k_base):
            k0 = t * bk
            wv = plt.load(w_ref.at[(k_base + k0 + kr) * n + cols],
                          mask=((k0 + kr) < width) & col_ok, other=0.0)
            return fetch_x(k0) + (wv,)

        def use(t, got, acc, transform=transform):
            a, wv = transform(t * bk, got[:-1]), got[-1]
            if DOT_BF16:
                a, wv = a.astype(jnp.bfloat16), wv.astype(jnp.bfloat16)
            return acc + jnp.dot(a, wv, preferred_element_type=jnp.float32)

        acc = pipelined(-(-width // bk), fetch, use, acc)
        k_base += width
    if has_bias:
        acc = acc + plt.load(bias_ref.at[cols], mask=col_ok, other=0.0)
    plt.store(out_ref.at[rows * n + cols], acc, mask=row_ok & col_ok)


def _fused_dense_pallas(segments: tuple[Segment, ...], inputs: tuple[Array, ...], w: Array,
                        bias: Array | None, interpret: bool = False
                        ) -> tuple[Array, Array | None]:
    from jax.experimental import pallas as pl
    from jax.experimental.pallas import triton as plt

    parts = _split_inputs(segments, inputs)
    b = parts[0][0].shape[0]
    n = w.shape[1]
    widths = tuple(a[0].shape[1] for a in parts)   # row stride of each segment's array
    gru = [(s, a) for s, a in zip(segments, parts, strict=True) if s.prologue is Prologue.GRU]
    if len(gru) > 1:
        raise ValueError("fused_dense: at most one GRU segment.")
    out_shape = [jax.ShapeDtypeStruct((b * n,), jnp.float32)]
    if gru:
        out_shape.append(jax.ShapeDtypeStruct((b * gru[0][0].width,), jnp.float32))
    flat = [a.astype(jnp.float32).reshape(-1) for a in inputs]
    flat.append(w.astype(jnp.float32).reshape(-1))
    if bias is not None:
        flat.append(bias.astype(jnp.float32).reshape(-1))
    grid = (-(-b // BLOCK_M), -(-n // BLOCK_N))
    outs = pl.pallas_call(
        functools.partial(_kernel, segments=segments, widths=widths, b=b, n=n,
                          has_bias=bias is not None, has_gru=bool(gru)),
        out_shape=tuple(out_shape), grid=grid, interpret=interpret,
        compiler_params=plt.CompilerParams(num_warps=NUM_WARPS, num_stages=NUM_STAGES),
    )(*flat)
    out = outs[0].reshape(b, n)
    h_new = outs[1].reshape(b, gru[0][0].width) if gru else None
    return out, h_new


def _check(segments: tuple[Segment, ...], inputs: tuple[Array, ...], w: Array) -> None:
    parts = _split_inputs(segments, inputs)
    k = sum(s.width for s in segments)
    if w.ndim != 2 or w.shape[0] != k:
        raise ValueError(f"fused_dense: W has shape {w.shape}, expected ({k}, N) for segments "
                         f"of widths {[s.width for s in segments]}.")
    b = parts[0][0].shape[0]
    for s, a in zip(segments, parts, strict=True):
        if a[0].ndim != 2 or a[0].shape[0] != b:
            raise ValueError(f"fused_dense: every input must be (B = {b}, width); got "
                             f"{a[0].shape} for a {s.prologue.value} segment.")
        need = 3 * s.width if s.prologue is Prologue.GRU else s.offset + s.width
        if a[0].shape[1] < need:
            raise ValueError(f"fused_dense: a {s.prologue.value} segment of width {s.width} "
                             f"at offset {s.offset} reads {need} columns; its input has "
                             f"{a[0].shape[1]}.")


def fused_dense(segments: tuple[Segment, ...], inputs: tuple[Array, ...], w: Array,
                bias: Array | None = None, use_pallas: bool | None = None
                ) -> tuple[Array, Array | None]:
    """``sum_s prologue_s(inputs of s) @ W[rows of s] (+ bias)`` for (B, ...) inputs.

    Args:
      segments: static description of each K segment (module docstring).
      inputs: the segments' arrays in order: ``RAW`` (x,), ``SYMLOG`` (x, keep (width,)),
        ``LN_SILU`` (x, scale (width,), bias (width,)), ``GRU`` (parts (B, 3D), h (B, D),
        scale (3D,), bias (3D,)).
      w: (K, N), K the sum of the segments' widths. bias: (N,) or None.
      use_pallas: None: ``DEFAULT_USE_PALLAS``'s choice (XLA ops unless it is changed);
        True: the kernel everywhere (interpreted off a GPU, for tests); False: XLA ops.
    Returns:
      out (B, N) float32, and h' (B, D) of the GRU segment (None without one).
    """
    _check(segments, inputs, w)
    ref = functools.partial(fused_dense_reference, segments)
    if use_pallas is None:
        use_pallas = DEFAULT_USE_PALLAS
    if use_pallas is None:
        has_gru = any(s.prologue is Prologue.GRU for s in segments)

        def gpu(*a):
            return _as_tuple(_fused_dense_pallas(segments, a[:-2], a[-2], a[-1]), has_gru)

        def cpu(*a):
            return _as_tuple(ref(a[:-2], a[-2], a[-1]), has_gru)

        if bias is None:
            bias = jnp.zeros((w.shape[1],), w.dtype)
        res = jax.lax.platform_dependent(*inputs, w, bias, cuda=gpu, default=cpu)
        return res[0], (res[1] if has_gru else None)
    if use_pallas:
        return _fused_dense_pallas(segments, inputs, w, bias,
                                   interpret=jax.default_backend() != "gpu")
    return ref(inputs, w, bias)


DEFAULT_USE_PALLAS: bool | None = False
"""What ``fused_dense``'s None means, read when a program is traced. False (default): XLA
ops everywhere, because the kernel is the slower (a planner control step 18.2 against 11.5
ms on an H100 in session 44, 16.2 against 9.2 ms on an H200 in session 45;
experiments/bench/NOTES.md). None: the kernel on a CUDA GPU, XLA ops elsewhere (to measure
it: ``planner_profile.py --variants fused``). True: the kernel everywhere, interpreted off a
GPU (tests)."""


def _as_tuple(res: tuple[Array, Array | None], has_gru: bool) -> tuple[Array, ...]:
    return (res[0], res[1]) if has_gru else (res[0],)
