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

What: :func:`spd_solve`, the Cholesky factorisation and both triangular solves. On a GPU
they are one Pallas (Triton) kernel per batch (:func:`_gather_kernel`, ``GATHER``): ``ENVS``
systems per program, read in place into a tile of power-of-2 size, as whole-tile operations,
one column per step (:func:`_tiled_kernel` the same on a copy that XLA pads first).
Elsewhere the solve is XLA's batched Cholesky (LAPACK on a CPU, faster there than any
unrolled form: the kernel is for GPUs; tests run it interpreted on the CPU). The per-system
unrolled arithmetic as XLA ops on the (n, n, B) layout (:func:`_solve_lanes`) stays as a
benchmark form. A first kernel that gave each thread one system's factor in registers was right
but took 224 s to compile at n = 18 on an H100 (session 42, NOTES). Under
``vmap`` (as the env runs MJX) a ``custom_vmap`` rule hands the whole batch to that kernel;
nested ``vmap`` axes are merged into one batch. Under a ``jit`` whose envs are sharded over
several devices (viploco.training.distributed), ``custom_partitioning`` tells XLA's
partitioner that the solve splits along the batch: each device solves its own envs, with no
gather or exchange. Not differentiable (the env's physics never is).

On a GPU the result equals ``cho_solve(cho_factor((H + H^T) / 2), g)`` up to float rounding,
not bit for bit: the sums run in another order (tests/env/test_spd_solve.py).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

ENVS = 1
"""Systems per Pallas program (with ``GATHER``: one (32, 32) tile, n = 18 padded to N = 32;
4,096 programs at 4,096 envs). On an H100 (4,096 systems of n = 18, spd_solve_bench.py, one
call each session; MJX's cuSOLVER + cuBLAS solve: 115-116 us): session 43, 22.8 us at 1 x 1
with ``GATHER`` (2 x 2 with it 38.3), 50.8 at 1 x 1 without, 49.9 at 2 x 1, 53.1 at 2 x 2
(session 42's default), 58.4 at 4 x 4; 46.7 at 1 x 1 and 66.3 at 2 x 2 with
``ROW_BY_SUM``; session 42, 51.8 at 2 x 2, 61.3 at 4 x 4, 97.6 at 8 x 8."""
NUM_WARPS = 1
"""Warps per program (see ``ENVS``): fewer warps did better in every pair measured."""
ROW_BY_SUM = False
"""The ``row_by_sum`` form of :func:`_factor_solve_tile` in the env: off, because it was
measured without ``GATHER`` only (1 x 1: 46.7 against 50.8 us; 2 x 2: 66.3 against 53.1);
the two together have not been on a card."""
GATHER = True
"""The env's kernel reads H and g in place (:func:`_gather_kernel`) instead of the padded,
symmetrised copy XLA writes for :func:`_tiled_kernel`: 22.8 against 50.8 us per solve at
1 x 1 (session 43, H100), more than the copy's bytes alone predicted (5-12 us). In the env
(session 44, H100, Go1 mixed terrain, 4,096 envs): 588.5k control steps/s against 491.1k
with MJX's solves, and a training iteration 0.368 against 0.418 s."""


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


def _factor_solve_tile(a: jax.Array, r: jax.Array, n: int, row_by_sum: bool) -> jax.Array:
    """x for (E, N, N) symmetric ``a`` (identity in any padding past n) and (E, N) ``r``.

    Right-looking Cholesky, one column per step: column j of the trailing matrix, its
    pivot, the factor's column l_j, the rank-1 update A -= l_j l_j^T; the forward solve
    L y = g rides along (r -= l_j y_j); then the backward solve L^T x = y from the kept
    columns. Every step is a few whole-tile operations (masked sums pick a column or an
    entry), so the kernel is ~5 n tile operations, not n^3 / 6 scalar ones.

    ``row_by_sum``: the factor's column is needed along both tile axes for the rank-1
    update. By default it is computed along the rows and moved to the other axis (a layout
    change, through shared memory on a GPU); with ``row_by_sum`` it is also picked from the
    (symmetric) trailing matrix by a second masked sum, which needs no layout change. Which is
    faster is a measurement (experiments/bench/spd_solve_bench.py --tiles)."""
    rows = jax.lax.broadcasted_iota(jnp.int32, r.shape, 1)
    cols = jax.lax.broadcasted_iota(jnp.int32, a.shape, 2)
    rows3 = jax.lax.broadcasted_iota(jnp.int32, a.shape, 1)
    lcols, invs, ys = [], [], []
    for j in range(n):
        col = jnp.sum(jnp.where(cols == j, a, 0.0), axis=2)         # A[:, i, j]
        inv = jax.lax.rsqrt(jnp.sum(jnp.where(rows == j, col, 0.0), axis=1))
        lcol = jnp.where(rows >= j, col * inv[:, None], 0.0)        # L[:, i, j]
        if row_by_sum:
            row = jnp.sum(jnp.where(rows3 == j, a, 0.0), axis=1)    # A[:, j, k]
            inv_r = jax.lax.rsqrt(jnp.sum(jnp.where(rows == j, row, 0.0), axis=1))
            lrow = jnp.where(rows >= j, row * inv_r[:, None], 0.0)  # L[:, k, j]
        else:
            lrow = lcol
        a = a - lcol[:, :, None] * lrow[:, None, :]
        y = jnp.sum(jnp.where(rows == j, r, 0.0), axis=1) * inv
        r = r - lcol * y[:, None]
        lcols.append(lcol)
        invs.append(inv)
        ys.append(y)
    x = jnp.zeros_like(r)
    for i in reversed(range(n)):
        xi = (ys[i] - jnp.sum(lcols[i] * x, axis=1)) * invs[i]
        x = jnp.where(rows == i, xi[:, None], x)
    return x


def _tiled_kernel(h_ref, g_ref, x_ref, *, n: int, row_by_sum: bool) -> None:
    """One program: ``ENVS`` systems, each padded by XLA to N x N (N a power of 2, identity
    in the padding), as (ENVS, N, N) and (ENVS, N) blocks spread over the program's
    threads (:func:`_factor_solve_tile`)."""
    x_ref[...] = _factor_solve_tile(h_ref[...], g_ref[...], n, row_by_sum)


def _gather_kernel(h_ref, g_ref, x_ref, *, n: int, b: int, envs: int, size: int,
                   row_by_sum: bool) -> None:
    """One program: ``envs`` systems read straight from the flat (B n n,) H and (B n,) g
    (masked gathers of both triangles, averaged; identity in the padding), solved as
    :func:`_factor_solve_tile`, x stored masked into the flat (B n,) output. No padded copy
    of H in memory (the tiled kernel's XLA pad writes and reads 3.2x H at n = 18)."""
    from jax.experimental import pallas as pl
    from jax.experimental.pallas import triton as pl_triton

    env3 = pl.program_id(0) * envs + jax.lax.broadcasted_iota(jnp.int32, (envs, size, size), 0)
    i3 = jax.lax.broadcasted_iota(jnp.int32, (envs, size, size), 1)
    k3 = jax.lax.broadcasted_iota(jnp.int32, (envs, size, size), 2)
    ok3 = (env3 < b) & (i3 < n) & (k3 < n)
    base = env3 * (n * n)
    upper = pl_triton.load(h_ref.at[base + i3 * n + k3], mask=ok3, other=0.0)
    lower = pl_triton.load(h_ref.at[base + k3 * n + i3], mask=ok3, other=0.0)
    a = 0.5 * (upper + lower) + jnp.where((i3 == k3) & ~ok3, 1.0, 0.0)
    env2 = pl.program_id(0) * envs + jax.lax.broadcasted_iota(jnp.int32, (envs, size), 0)
    i2 = jax.lax.broadcasted_iota(jnp.int32, (envs, size), 1)
    ok2 = (env2 < b) & (i2 < n)
    at = env2 * n + i2
    r = pl_triton.load(g_ref.at[at], mask=ok2, other=0.0)
    pl_triton.store(x_ref.at[at], _factor_solve_tile(a, r, n, row_by_sum), mask=ok2)


def _solve_pallas(h: jax.Array, g: jax.Array, interpret: bool = False,
                  envs: int | None = None, num_warps: int | None = None,
                  row_by_sum: bool | None = None, gather: bool | None = None) -> jax.Array:
    """(B, n, n), (B, n) -> (B, n), one Pallas program per ``envs`` systems. By default
    (:func:`_tiled_kernel`) H is symmetrised and padded to (B', N, N) by XLA first (N the
    next power of 2 of n, B' a multiple of ``envs``; identity in the padding); with
    ``gather`` the kernel reads H and g as they are (:func:`_gather_kernel`)."""
    from jax.experimental import pallas as pl
    from jax.experimental.pallas import triton as pl_triton

    envs = envs or ENVS
    num_warps = num_warps or NUM_WARPS
    row_by_sum = ROW_BY_SUM if row_by_sum is None else row_by_sum
    gather = GATHER if gather is None else gather
    b, n = g.shape
    size = max(2, 1 << (n - 1).bit_length())
    # Triton, not the default Mosaic GPU backend
    params = pl_triton.CompilerParams(num_warps=num_warps, num_stages=1)
    programs = -(-b // envs)
    if gather:
        x = pl.pallas_call(
            functools.partial(_gather_kernel, n=n, b=b, envs=envs, size=size,
                              row_by_sum=row_by_sum),
            out_shape=jax.ShapeDtypeStruct((b * n,), g.dtype),
            grid=(programs,), compiler_params=params, interpret=interpret,
        )(h.reshape(-1), g.reshape(-1))
        return x.reshape(b, n)
    pad_b = programs * envs - b
    sym = 0.5 * (h + jnp.swapaxes(h, 1, 2))
    hp = jnp.pad(sym, ((0, pad_b), (0, size - n), (0, size - n)))
    pad_eye = jnp.diag((jnp.arange(size) >= n).astype(h.dtype))
    hp = hp + pad_eye
    if pad_b:  # whole identity systems in the padding envs (kept finite; dropped below)
        hp = hp.at[b:].set(jnp.eye(size, dtype=h.dtype))
    gp = jnp.pad(g, ((0, pad_b), (0, size - n)))
    x = pl.pallas_call(
        functools.partial(_tiled_kernel, n=n, row_by_sum=row_by_sum),
        out_shape=jax.ShapeDtypeStruct(gp.shape, g.dtype),
        grid=(programs,),
        in_specs=[pl.BlockSpec((envs, size, size), lambda i: (i, 0, 0)),
                  pl.BlockSpec((envs, size), lambda i: (i, 0))],
        out_specs=pl.BlockSpec((envs, size), lambda i: (i, 0)),
        compiler_params=params,
        interpret=interpret,
    )(hp, gp)
    return x[:b, :n]


def _solve_xla(h: jax.Array, g: jax.Array) -> jax.Array:
    """(B, n, n), (B, n) -> (B, n) by :func:`_solve_lanes` as XLA ops on the (n, n, B) and
    (n, B) transposes (elementwise over the envs)."""
    n = g.shape[1]
    hl, gl = jnp.moveaxis(h, 0, -1), jnp.moveaxis(g, 0, -1)
    x = _solve_lanes(lambda i, j: hl[i, j], lambda i: gl[i], n)
    return jnp.moveaxis(jnp.stack(x), -1, 0)


def _solve_lapack(h: jax.Array, g: jax.Array) -> jax.Array:
    """(B, n, n), (B, n) -> (B, n) by XLA's batched Cholesky (``cho_factor`` /
    ``cho_solve``, as MJX solves: LAPACK on a CPU) of the symmetrised H."""
    sym = 0.5 * (h + jnp.swapaxes(h, 1, 2))
    return jax.vmap(lambda s, b: jax.scipy.linalg.cho_solve(
        jax.scipy.linalg.cho_factor(s), b))(sym, g)


def solve_batch(h: jax.Array, g: jax.Array, use_pallas: bool | None = None) -> jax.Array:
    """x with H[b] x[b] = g[b] for (B, n, n) H (symmetric positive definite; its two
    triangles are averaged, as MJX does) and (B, n) g; (B, n).

    ``use_pallas``: None (default, ``DEFAULT_USE_PALLAS``) the Pallas kernel when the
    program is compiled for a CUDA GPU and XLA's batched Cholesky otherwise (LAPACK on a CPU,
    where it is the faster); True the kernel everywhere (interpreted off a GPU, for tests);
    False the per-system unrolled arithmetic as XLA ops (a benchmark form)."""
    b, n = g.shape
    if h.shape != (b, n, n):
        raise ValueError(f"solve_batch: H has shape {h.shape}, expected {(b, n, n)} for g of "
                         f"shape {g.shape}")
    if use_pallas is None:
        use_pallas = DEFAULT_USE_PALLAS
    if use_pallas is None:
        return jax.lax.platform_dependent(h, g, cuda=_solve_pallas, default=_solve_lapack)
    if use_pallas:
        return _solve_pallas(h, g, interpret=jax.default_backend() != "gpu")
    return _solve_xla(h, g)


DEFAULT_USE_PALLAS: bool | None = None
"""What ``solve_batch``'s None means, read when a program is traced: None (the kernel on a
CUDA GPU, XLA's Cholesky elsewhere). Tests set it to True to run the env's physics with the
kernel interpreted on the CPU."""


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


__all__ = ["ENVS", "GATHER", "NUM_WARPS", "ROW_BY_SUM", "solve_batch", "spd_solve"]
