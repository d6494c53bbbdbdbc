"""Solve many small symmetric positive definite systems ``H x = g`` at once, one env each.

Why: every MJX physics step factors the n x n mass matrix, and its Newton solver the n x n
Hessian (mass matrix plus the active constraints' ``J^T D J``) in every trip, with
``jax.scipy.linalg.cho_factor``, and solves with ``cho_solve``, one system per env. On a GPU
those become cuSOLVER's and cuBLAS's batched kernels (``potrf``, ``trsm``): at 4,096 Go1 envs
(n = 18) an H100 training iteration spent 31 ms in them for 400 factorisations and 500 pairs
of triangular solves, ~60 us per factorisation of a 5 MB batch (session 41's profile,
experiments/results/gpu_2026-12-25_s41/). The floor of that work is a few microseconds: one
pass over the matrices. viploco.env.fixed_solver uses this module for both
(``PhysicsConfig.unrolled_cholesky``).

What: :func:`spd_solve` is the Cholesky factorisation and both triangular solves written out
for one system, with every matrix entry a vector over the envs (``(n, n, B)`` layout, the
envs minor). On a GPU it is one Pallas (Triton) kernel in which each thread owns one env's
system and keeps its factor in registers; elsewhere the same code runs as XLA ops. Under
``vmap`` (as the env runs MJX) a ``custom_vmap`` rule hands the whole batch to that kernel;
nested ``vmap`` axes are merged into one batch. Under a ``jit`` whose envs are sharded over
several devices (viploco.training.distributed), ``custom_partitioning`` tells XLA's
partitioner that the solve splits along the batch: each device solves its own envs, with no
gather or exchange. Not differentiable (the env's physics never is).

The result equals ``cho_solve(cho_factor((H + H^T) / 2), g)`` up to float rounding, not bit
for bit: the sums run in another order (tests/env/test_spd_solve.py).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

BLOCK = 128
"""Envs per Pallas program (threads per block at the default 4 warps: one env each)."""


def _solve_lanes(load_h, load_g, n: int) -> list[jax.Array]:
    """Cholesky of (H + H^T) / 2 = L L^T, then L y = g and L^T x = y, for one system per
    lane. ``load_h(i, j)`` and ``load_g(i)`` give entry (i, j) of H and entry i of g as
    vectors over the lanes; the result is x as n such vectors."""
    inv_diag: list[jax.Array] = []
    low: list[list[jax.Array | None]] = [[None] * n for _ in range(n)]
    for j in range(n):
        s = load_h(j, j)
        for k in range(j):
            s = s - low[j][k] * low[j][k]
        inv = jax.lax.rsqrt(s)
        inv_diag.append(inv)
        for i in range(j + 1, n):
            t = 0.5 * (load_h(i, j) + load_h(j, i))
            for k in range(j):
                t = t - low[i][k] * low[j][k]
            low[i][j] = t * inv
    y: list[jax.Array] = []
    for i in range(n):
        t = load_g(i)
        for k in range(i):
            t = t - low[i][k] * y[k]
        y.append(t * inv_diag[i])
    x: list[jax.Array | None] = [None] * n
    for i in reversed(range(n)):
        t = y[i]
        for k in range(i + 1, n):
            t = t - low[k][i] * x[k]
        x[i] = t * inv_diag[i]
    return x  # type: ignore[return-value]


def _kernel(h_ref, g_ref, x_ref) -> None:
    n = g_ref.shape[0]
    x = _solve_lanes(lambda i, j: h_ref[i, j, :], lambda i: g_ref[i, :], n)
    for i in range(n):
        x_ref[i, :] = x[i]


def _solve_pallas(h: jax.Array, g: jax.Array, interpret: bool = False) -> jax.Array:
    """(n, n, B), (n, B) -> (n, B) with one Pallas program per ``BLOCK`` envs (B a multiple
    of ``BLOCK``)."""
    from jax.experimental import pallas as pl
    from jax.experimental.pallas import triton as pl_triton

    n, _, b = h.shape
    return pl.pallas_call(
        _kernel,
        out_shape=jax.ShapeDtypeStruct((n, b), h.dtype),
        grid=(b // BLOCK,),
        in_specs=[pl.BlockSpec((n, n, BLOCK), lambda i: (0, 0, i)),
                  pl.BlockSpec((n, BLOCK), lambda i: (0, i))],
        out_specs=pl.BlockSpec((n, BLOCK), lambda i: (0, i)),
        # Triton, not the default Mosaic GPU backend: the kernel is scalar code per thread
        compiler_params=pl_triton.CompilerParams(num_warps=BLOCK // 32, num_stages=1),
        interpret=interpret,
    )(h, g)


def _solve_xla(h: jax.Array, g: jax.Array) -> jax.Array:
    """The same arithmetic as the kernel, as XLA ops on (n, n, B) and (n, B)."""
    n = g.shape[0]
    return jnp.stack(_solve_lanes(lambda i, j: h[i, j], lambda i: g[i], n))


def solve_batch(h: jax.Array, g: jax.Array, use_pallas: bool | None = None) -> jax.Array:
    """x with H[b] x[b] = g[b] for (B, n, n) H (symmetric positive definite; its two
    triangles are averaged, as MJX does) and (B, n) g; (B, n).

    ``use_pallas``: None (default) the Pallas kernel when the program is compiled for a
    CUDA GPU and XLA ops otherwise; True the kernel everywhere (interpreted off a GPU, for
    tests); False XLA ops everywhere."""
    b, n = g.shape
    if h.shape != (b, n, n):
        raise ValueError(f"solve_batch: H has shape {h.shape}, expected {(b, n, n)} for g of "
                         f"shape {g.shape}")
    pad = -b % BLOCK
    hl = jnp.moveaxis(h, 0, -1)
    gl = jnp.moveaxis(g, 0, -1)
    if pad:  # identity systems in the padding lanes (kept finite; dropped below)
        eye = jnp.broadcast_to(jnp.eye(n, dtype=h.dtype)[:, :, None], (n, n, pad))
        hl = jnp.concatenate([hl, eye], axis=-1)
        gl = jnp.concatenate([gl, jnp.zeros((n, pad), g.dtype)], axis=-1)
    if use_pallas is None:
        x = jax.lax.platform_dependent(hl, gl, cuda=_solve_pallas, default=_solve_xla)
    elif use_pallas:
        x = _solve_pallas(hl, gl, interpret=jax.default_backend() != "gpu")
    else:
        x = _solve_xla(hl, gl)
    return jnp.moveaxis(x[:, :b], -1, 0)


def _solve_local(h: jax.Array, g: jax.Array) -> jax.Array:
    """:func:`solve_batch` with its default backend choice (two arguments, as
    ``custom_partitioning`` wants them)."""
    return solve_batch(h, g)


def _batch_only(sharding, ndim: int):
    """``sharding`` (a NamedSharding) kept on the leading (batch) axis only."""
    from jax.sharding import NamedSharding, PartitionSpec

    lead = sharding.spec[0] if len(sharding.spec) else None
    return NamedSharding(sharding.mesh, PartitionSpec(lead, *([None] * (ndim - 1))))


def _infer(mesh, arg_shapes, result_shape):
    del mesh, result_shape
    return _batch_only(arg_shapes[1].sharding, 2)


def _partition(mesh, arg_shapes, result_shape):
    del result_shape
    g_sharding = _batch_only(arg_shapes[1].sharding, 2)
    h_sharding = _batch_only(arg_shapes[1].sharding, 3)
    return mesh, _solve_local, g_sharding, (h_sharding, g_sharding)


def _make_partitioned():
    from jax.experimental.custom_partitioning import custom_partitioning

    f = custom_partitioning(_solve_local)
    f.def_partition(infer_sharding_from_operands=_infer, partition=_partition,
                    sharding_rule="b i j, b i -> b i")
    return f


_solve_batch_sharded = _make_partitioned()
"""``solve_batch`` that XLA's partitioner splits along the batch (per device, a local
``solve_batch`` on that device's envs); on one device, ``solve_batch`` itself."""


@jax.custom_batching.custom_vmap
def _batched(h: jax.Array, g: jax.Array) -> jax.Array:
    return _solve_batch_sharded(h, g)


@_batched.def_vmap
def _batched_rule(axis_size: int, in_batched, h: jax.Array, g: jax.Array):
    """A further vmap axis (at 0) is merged with the batch: (A, B, ...) -> (A * B, ...)."""
    h, g = _broadcast(axis_size, in_batched, h, g)
    a, b = g.shape[:2]
    x = _batched(h.reshape((a * b,) + h.shape[2:]), g.reshape((a * b,) + g.shape[2:]))
    return x.reshape(g.shape), True


def _broadcast(axis_size: int, in_batched, h: jax.Array, g: jax.Array):
    h_batched, g_batched = in_batched
    if not h_batched:
        h = jnp.broadcast_to(h, (axis_size,) + h.shape)
    if not g_batched:
        g = jnp.broadcast_to(g, (axis_size,) + g.shape)
    return h, g


@jax.custom_batching.custom_vmap
def spd_solve(h: jax.Array, g: jax.Array) -> jax.Array:
    """x with ((H + H^T) / 2) x = g for one (n, n) H and (n,) g; (n,). Meant to be
    ``vmap``-ed over envs: the batch then goes to :func:`solve_batch` as a whole."""
    return solve_batch(h[None], g[None])[0]


@spd_solve.def_vmap
def _spd_solve_rule(axis_size: int, in_batched, h: jax.Array, g: jax.Array):
    h, g = _broadcast(axis_size, in_batched, h, g)
    return _batched(h, g), True


__all__ = ["BLOCK", "solve_batch", "spd_solve"]
