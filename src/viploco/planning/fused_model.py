"""The internal model's planner step with shared layers (viploco.planning.fused_dense).

Why: one planner control step is a chain of 64 sequential model steps, and XLA runs each as
~40 small kernels on ~521 rows (an H200 trace of session 30: 9.3 ms of kernels per control
step, median 2.1 us). The time is the kernels' count, not their work: bf16 products, CUDA
graphs and full unrolls moved it by a few percent at most. This module computes the same
step (prior step y -> y' and the reward head's mean at y) as 8
:func:`~viploco.planning.fused_dense.fused_dense` layers plus a few elementwise ops: layers
that read the same inputs share one product (the GRU's input layer with the reward head's
first layer; the prior's first layer with the rigid-body net's), and each layer's input
normalisation (LayerNorm + SiLU, the GRU gates) belongs to the layer that reads it, so that
the Pallas form can do it while loading.

Measured (experiments/bench/NOTES.md): with ``fused_dense``'s XLA form (its default), one
control step at the paper's settings took 9.74 against 9.98 ms (H200, session 44), 10.20
against 9.92 and 8.89 against 9.21 (two H200 calls of session 45): within the spread
between calls (2,726 against 2,906 kernels). With its Pallas kernel, 18.2 against 11.5 ms on
an H100 (session 44) and 16.2 against 9.2 on an H200 (12.8 with bf16 operands; session 45).
Neither is the default planner model:
:func:`viploco.planning.model_adapter.internal_model_planner` stays the model's own step.

What: :func:`pack` rearranges :class:`viploco.model.InternalModelParams` into
:class:`FusedWeights` once per plan (``PlannerModel.prepare``), and :func:`fused_planner`
is the :class:`~viploco.planning.mppi.PlannerModel` whose step and reward run on them
(``step_reward``); value, policy and step noise are the model's own
(viploco.planning.model_adapter). Under ``vmap`` (the planner's candidates and latent
samples) a ``custom_vmap`` rule hands the whole batch to each layer at once.

The numbers equal the model's step up to float rounding (the sums run in another order;
tests/planning/test_fused_model.py).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from flax import struct

from viploco import model as im
from viploco.model.frames import anchored_mask
from viploco.model.latent import sample_straight_through_gumbel, unimix_logp
from viploco.model.rigid_body import rigid_body_step
from viploco.planning.fused_dense import Prologue, Segment, fused_dense
from viploco.planning.mppi import PlannerModel

Array = jax.Array


@struct.dataclass
class LNLayer:
    """A LayerNorm's scale and bias, (width,) each."""

    scale: Array
    bias: Array


@struct.dataclass
class FusedWeights:
    """The planner step's weights, rearranged for :func:`fused_step` (built by :func:`pack`).

    Shapes with S = stoch * classes, D = deter, U = hidden, V = head units, dx, na."""

    base: im.InternalModelParams
    """The model's own parameters (value, policy, noise; static cfg and dims)."""
    keep: Array
    """(dx,) 1.0 where the networks read x, 0.0 at its anchored entries."""
    w_in: Array
    """(S + dx + na + D, U + V): rows [z, symlog x, a, h]; columns [GRU input layer |
    reward head's first layer] (the GRU input layer's h rows are 0)."""
    ln_in: LNLayer
    """(U,) LayerNorm of the GRU input layer."""
    ln_r0: LNLayer
    """(V,) LayerNorm of the reward head's first layer."""
    w_gru: Array
    """(U + D, 3D) the GRU cell's product (rows [input, h])."""
    ln_gru: LNLayer
    """(3D,) the GRU's gate LayerNorm."""
    w_hx: Array
    """(D + dx, U + V): rows [h', symlog x]; columns [prior's layer | rigid-body net's first
    layer] (the prior's x rows are 0)."""
    ln_p: LNLayer
    """(U,) the prior layer's LayerNorm."""
    w_po: Array
    """(U, S) prior logits layer."""
    b_po: Array
    """(S,)."""
    ln_d: tuple[LNLayer, ...]
    """The rigid-body net's LayerNorms, (V,) each, in order."""
    w_d: tuple[Array, ...]
    """Its layers after the first, (V, V) each."""
    w_do: Array
    """(V, 6 + nj) force, torque and joint-velocity change."""
    b_do: Array
    """(6 + nj,)."""
    ln_r: tuple[LNLayer, ...]
    """The reward head's LayerNorms, (V,) each."""
    w_r: tuple[Array, ...]
    """Its layers after the first, (V, V) each."""
    w_rmean: Array
    """(V, 1) the reward mean's layer."""
    b_rmean: Array
    """(1,)."""
    mass: Array
    """() learned mass [kg]."""
    inertia: Array
    """(3,) learned diagonal inertia [kg m^2]."""


def _ln(tree: dict) -> LNLayer:
    return LNLayer(scale=tree["scale"], bias=tree["bias"])


def _mlp(tree: dict, layers: int) -> tuple[list[Array], list[LNLayer]]:
    return ([tree[f"Dense_{i}"]["kernel"] for i in range(layers)],
            [_ln(tree[f"LayerNorm_{i}"]) for i in range(layers)])


def pack(params: im.InternalModelParams) -> FusedWeights:
    """:class:`FusedWeights` of a model (cheap: concatenations of its weight matrices)."""
    cfg, dims = params.cfg, params.dims
    v = params.variables
    s, d, dx, na = cfg.stoch_flat, cfg.deter, dims.com, dims.action
    keep = jnp.ones((dx,), jnp.float32)
    if not cfg.networks_read_anchored:
        keep = jnp.asarray(~anchored_mask(cfg, dims), jnp.float32)
    (w_in0,), (ln_in,) = _mlp(v["gru_in"], 1)
    w_r, ln_r = _mlp(v["reward_head"]["MLP_0"], cfg.head_layers)
    # the GRU input layer reads [z, symlog x, a]; the reward head [h, z, symlog x, a]
    wr0 = w_r[0]
    w_r0 = jnp.concatenate([wr0[d:d + s + dx + na], wr0[:d]], axis=0)
    w_g = jnp.concatenate([w_in0, jnp.zeros((d, w_in0.shape[1]), w_in0.dtype)], axis=0)
    (w_p,), (ln_p,) = _mlp(v["prior_net"], 1)
    w_d, ln_d = _mlp(v["dynamics_net"], cfg.head_layers)
    w_pp = jnp.concatenate([w_p, jnp.zeros((dx, w_p.shape[1]), w_p.dtype)], axis=0)
    mass, inertia = im.physical_params(params)
    return FusedWeights(
        base=params, keep=keep,
        w_in=jnp.concatenate([w_g, w_r0], axis=1), ln_in=ln_in, ln_r0=ln_r[0],
        w_gru=v["gru"]["Dense_0"]["kernel"], ln_gru=_ln(v["gru"]["LayerNorm_0"]),
        w_hx=jnp.concatenate([w_pp, w_d[0]], axis=1), ln_p=ln_p,
        w_po=v["prior_out"]["kernel"], b_po=v["prior_out"]["bias"],
        ln_d=tuple(ln_d), w_d=tuple(w_d[1:]),
        w_do=v["dynamics_out"]["kernel"], b_do=v["dynamics_out"]["bias"],
        ln_r=tuple(ln_r), w_r=tuple(w_r[1:]),
        w_rmean=v["reward_head"]["Dense_0"]["kernel"],
        b_rmean=v["reward_head"]["Dense_0"]["bias"],
        mass=mass, inertia=inertia)


def _chain(x: Array, offset: int, width: int, lns: tuple[LNLayer, ...],
           ws: tuple[Array, ...], w_out: Array, b_out: Array) -> Array:
    """The layers after a head's first: each kernel normalises (LayerNorm + SiLU) the
    previous layer's raw output as it loads it. ``x`` (B, ...) holds the first layer's raw
    output in columns ``offset .. offset + width``."""
    for ln, w in zip(lns[:-1], ws, strict=True):
        x, _ = fused_dense((Segment(Prologue.LN_SILU, width, offset),),
                           (x, ln.scale, ln.bias), w)
        offset, width = 0, w.shape[1]
    out, _ = fused_dense((Segment(Prologue.LN_SILU, width, offset),),
                         (x, lns[-1].scale, lns[-1].bias), w_out, b_out)
    return out


@jax.custom_batching.custom_vmap
def fused_step(fw: FusedWeights, h: Array, z: Array, x: Array, a: Array, gumbel: Array
               ) -> tuple[Array, Array, Array, Array]:
    """One prior step and the reward mean at (y, a), for (B, ...) h, z, x, a and (B, stoch,
    classes) Gumbel noise: (h', z', x', reward (B,)). Under ``vmap`` (weights unbatched) the
    mapped axis is merged into B."""
    cfg = fw.base.cfg
    s, d, dx, na = cfg.stoch_flat, cfg.deter, x.shape[-1], a.shape[-1]
    u, vw = fw.ln_in.scale.shape[0], fw.ln_r0.scale.shape[0]
    o1, _ = fused_dense(
        (Segment(Prologue.RAW, s), Segment(Prologue.SYMLOG, dx), Segment(Prologue.RAW, na),
         Segment(Prologue.RAW, d)),
        (z, x, fw.keep, a, h), fw.w_in)
    parts, _ = fused_dense((Segment(Prologue.LN_SILU, u, 0), Segment(Prologue.RAW, d)),
                           (o1, fw.ln_in.scale, fw.ln_in.bias, h), fw.w_gru)
    reward = _chain(o1, u, vw, fw.ln_r, fw.w_r, fw.w_rmean, fw.b_rmean)[:, 0]
    o3, h_new = fused_dense((Segment(Prologue.GRU, d), Segment(Prologue.SYMLOG, dx)),
                            (parts, h, fw.ln_gru.scale, fw.ln_gru.bias, x, fw.keep), fw.w_hx)
    logits, _ = fused_dense((Segment(Prologue.LN_SILU, u, 0),),
                            (o3, fw.ln_p.scale, fw.ln_p.bias), fw.w_po, fw.b_po)
    out = _chain(o3, u, vw, fw.ln_d, fw.w_d, fw.w_do, fw.b_do)
    logp = unimix_logp(logits.reshape(logits.shape[0], cfg.stoch, cfg.classes), cfg.unimix)
    z_new = sample_straight_through_gumbel(gumbel, logp)
    x_new = rigid_body_step(x, out[:, 0:3], out[:, 3:6], out[:, 6:], fw.mass, fw.inertia,
                            cfg.dt, semi_implicit=cfg.prior_semi_implicit)
    return h_new, z_new, x_new, reward


@fused_step.def_vmap
def _fused_step_rule(axis_size: int, in_batched, fw, h, z, x, a, gumbel):
    if any(jax.tree.leaves(in_batched[0])):
        raise NotImplementedError("fused_step: vmap over the weights is not supported; map "
                                  "over the states and actions only.")
    args = []
    for arr, batched in zip((h, z, x, a, gumbel), in_batched[1:], strict=True):
        args.append(arr if batched else jnp.broadcast_to(arr, (axis_size,) + arr.shape))
    lead = args[0].shape[:2]
    flat = [arr.reshape((lead[0] * lead[1],) + arr.shape[2:]) for arr in args]
    outs = fused_step(fw, *flat)
    outs = tuple(o.reshape(lead + o.shape[1:]) for o in outs)
    return outs, (True, True, True, True)


def _step_reward(fw: FusedWeights, y: im.ModelState, action: Array, gumbel: Array
                 ) -> tuple[im.ModelState, Array]:
    h, z, x, r = fused_step(fw, y.h[None], y.z[None], y.x[None], action[None], gumbel)
    return im.ModelState(h=h[0], z=z[0], x=x[0]), r[0]


def _step(fw: FusedWeights, y: im.ModelState, action: Array, gumbel: Array) -> im.ModelState:
    return _step_reward(fw, y, action, gumbel)[0]


def _on_base(fn):
    @functools.wraps(fn)
    def wrapped(fw: FusedWeights, *args):
        return fn(fw.base, *args)

    return wrapped


@functools.lru_cache(maxsize=8)
def fused_planner(base: PlannerModel) -> PlannerModel:
    """The PlannerModel ``base`` (:func:`viploco.planning.model_adapter.internal_model_planner`)
    with its step and reward on :class:`FusedWeights`: the same plans up to float rounding.
    Cached: the same ``base`` gives the same object (one compilation)."""
    return PlannerModel(
        step=_step, reward=_on_base(base.reward), value=_on_base(base.value),
        com_state=base.com_state, policy=_on_base(base.policy),
        policy_mean=_on_base(base.policy_mean), step_noise=_on_base(base.step_noise),
        discount=base.discount, prepare=pack, step_reward=_step_reward)

