"""Pure-function API of the internal model (RSSM with kinodynamic state).

One model step (10 Hz), following Alg. 1 of the paper::

    h_t   = g(h_{t-1}, z_{t-1}, x_{t-1}, a_{t-1})          GRU cell
    prior: z_t ~ d^z(h_t),      x_t = d^x(h_t, x_{t-1})      (rigid-body Euler step)
    post:  z_t ~ p^z(e_t, h_t), x_t = p^x(e_t, h_t)          (base xy = 0, the new anchor)

Every function is batched over a leading axis ``B``, takes explicit PRNG keys
and works under ``jit`` / ``vmap`` / ``scan``. Positions follow the anchor
convention of :mod:`viploco.model.state`.
"""

from __future__ import annotations

import functools
from typing import Any

import distrax
import jax
import jax.numpy as jnp

from viploco.model.config import ChainParamGrads, ChainRemat, InternalModelConfig, ModelDims
from viploco.model.latent import (
    gumbel_noise,
    mode_onehot,
    sample_straight_through_gumbel,
    symlog,
)
from viploco.model.networks import InternalModel
from viploco.model.state import InternalModelParams, ModelState, ObserveStats

Array = jax.Array


def _module(params: InternalModelParams) -> InternalModel:
    return InternalModel(params.cfg, params.dims)


def _apply(params: InternalModelParams, method: Any, *args: Any) -> Any:
    return _module(params).apply({"params": params.variables}, *args, method=method)


@functools.partial(jax.jit, static_argnums=(1, 2))  # one compile per (cfg, dims), cached
def _init_variables(key: Array, cfg: InternalModelConfig, dims: ModelDims) -> Any:
    # The ~100 initialisers draw from the RBG generator seeded by ``key``: half the XLA
    # compile time of threefry on CPU (10 s -> 5 s). Deterministic per key on a given
    # backend; values differ between CPU and GPU (XLA's RBG is per backend).
    rbg = jax.random.wrap_key_data(jax.random.bits(key, (4,), jnp.uint32), impl="rbg")
    return InternalModel(cfg, dims).init(
        rbg, jnp.zeros((1, dims.proprio)), jnp.zeros((1,) + dims.depth_hw),
        jnp.zeros((1, dims.action)), method=InternalModel.init_all)["params"]


def init_params(key: Array, cfg: InternalModelConfig, dims: ModelDims) -> InternalModelParams:
    """Initialise all networks of the internal model.

    Args:
      key: PRNG key (raw or typed).
      cfg: model config.
      dims: data sizes (see ``ModelDims.from_batch``).
    Returns:
      Parameters carrying ``cfg`` and ``dims`` as static fields.
    """
    if cfg.use_depth:
        dims.cnn_stages(cfg)  # validates the image size early with a clear message
    return InternalModelParams(variables=_init_variables(key, cfg, dims), cfg=cfg, dims=dims)


def initial_state(params: InternalModelParams, batch: int) -> ModelState:
    """Learned initial state: h0 = tanh(w), z0 = mode of d^z(h0), x0 = 0. Shapes (batch, ...)."""
    cfg = params.cfg
    h0 = _apply(params, InternalModel.initial_deter)
    z0 = mode_onehot(_apply(params, InternalModel.prior_logp, h0))
    return ModelState(
        h=jnp.broadcast_to(h0, (batch, cfg.deter)),
        z=jnp.broadcast_to(z0, (batch, cfg.stoch_flat)),
        x=jnp.zeros((batch, params.dims.com), h0.dtype),
    )


def _reset(params: InternalModelParams, state: ModelState, action: Array, is_first: Array
           ) -> tuple[ModelState, Array]:
    init = initial_state(params, is_first.shape[0])
    keep = ~is_first.astype(bool)
    state = jax.tree.map(lambda s, i: jnp.where(keep[:, None], s, i), state, init)
    return state, jnp.where(keep[:, None], action, 0.0)


def _prior(params: InternalModelParams, state: ModelState, action: Array, gumbel: Array
           ) -> tuple[ModelState, Array]:
    """One prior step with the latent's Gumbel noise given (:func:`prior_noise`); returns
    the new state and the prior log-probs (B, stoch, classes)."""
    h = _apply(params, InternalModel.step_deter, state.h, state.z, state.x, action)
    return _prior_heads(params, h, state.x, gumbel)


def _prior_heads(params: InternalModelParams, h: Array, x_prev: Array, gumbel: Array
                 ) -> tuple[ModelState, Array]:
    """The prior's outputs given its GRU state: d^z(h) sampled with ``gumbel`` and
    d^x(h, x_prev). Any leading axes: one step's (B,), or a whole sequence's (T, B) at once
    in :func:`observe_sequence`."""
    logp = _apply(params, InternalModel.prior_logp, h)
    x = _apply(params, InternalModel.dynamics_x, h, x_prev)
    return ModelState(h=h, z=sample_straight_through_gumbel(gumbel, logp), x=x), logp


def prior_noise(params: InternalModelParams, key: Array, batch_shape: tuple[int, ...]
                ) -> Array:
    """(*batch_shape, stoch, classes) Gumbel noise: all the randomness of one prior step
    (:func:`imagine_step` with ``key`` equals :func:`imagine_step_from_noise` with this).
    The posterior's latent sample draws its noise the same way from its own key."""
    return gumbel_noise(key, (*batch_shape, params.cfg.stoch, params.cfg.classes))


def embed(params: InternalModelParams, proprio: Array, depth: Array) -> Array:
    """Observation embedding e: (B, P), (B, H, W) -> (B, E)."""
    return _apply(params, InternalModel.embed, proprio, depth)


def _posterior_step(
    params: InternalModelParams,
    prev_state: ModelState,
    prev_action: Array,
    embedding: Array,
    is_first: Array,
    post_gumbel: Array,
) -> tuple[ModelState, ModelState, Array]:
    """The recurrent part of a posterior step: reset, GRU, p^z sampled with the Gumbel
    noise ``post_gumbel`` (B, stoch, classes) (:func:`prior_noise` of the step's posterior
    key), p^x. Returns the posterior, the (reset) previous state the step started from and
    the posterior log-probs (B, stoch, classes)."""
    prev_state, prev_action = _reset(params, prev_state, prev_action, is_first)
    h = _apply(params, InternalModel.step_deter, prev_state.h, prev_state.z, prev_state.x,
               prev_action)
    post_logp = _apply(params, InternalModel.posterior_logp, h, embedding)
    post = ModelState(
        h=h,
        z=sample_straight_through_gumbel(post_gumbel, post_logp),
        x=_apply(params, InternalModel.estimate_x, h, embedding),
    )
    return post, prev_state, post_logp


def observe_step_embedded(
    params: InternalModelParams,
    prev_state: ModelState,
    prev_action: Array,
    embedding: Array,
    is_first: Array,
    key: Array,
) -> tuple[ModelState, ModelState, ObserveStats]:
    """:func:`observe_step` from a precomputed embedding ``e`` (B, E)."""
    k_prior, k_post = jax.random.split(key)
    batch_shape = prev_action.shape[:-1]
    post, prev_state, post_logp = _posterior_step(params, prev_state, prev_action, embedding,
                                                  is_first, prior_noise(params, k_post, batch_shape))
    prior, prior_logp = _prior_heads(params, post.h, prev_state.x,
                                     prior_noise(params, k_prior, batch_shape))
    return post, prior, ObserveStats(post_logp=post_logp, prior_logp=prior_logp)


def observe_step(
    params: InternalModelParams,
    prev_state: ModelState,
    prev_action: Array,
    proprio: Array,
    depth: Array,
    is_first: Array,
    key: Array,
) -> tuple[ModelState, ModelState, ObserveStats]:
    """One posterior step.

    Where ``is_first`` is set, ``prev_state`` is replaced by :func:`initial_state`
    and ``prev_action`` by zeros before the GRU update.

    Args:
      params: model parameters.
      prev_state: state y_{t-1}, leaves (B, ...).
      prev_action: (B, na) action applied during the previous model step.
      proprio: (B, P) proprioception at t.
      depth: (B, H, W) depth image at t, in [-0.5, 0.5].
      is_first: (B,) bool, first step of an episode.
      key: PRNG key.
    Returns:
      (post_state, prior_state, stats): posterior y_t (x xy = 0), prior y_t (same h,
      x Euler-integrated from prev_state.x), and the two latent distributions.
    """
    e = embed(params, proprio, depth)
    return observe_step_embedded(params, prev_state, prev_action, e, is_first, key)


def observe_sequence(
    params: InternalModelParams,
    prev_action: Array,
    proprio: Array,
    depth: Array,
    is_first: Array,
    key: Array,
    start: ModelState | None = None,
) -> tuple[ModelState, ModelState, ObserveStats]:
    """Scan :func:`observe_step` over time-major sequences.

    Args:
      prev_action: (T, B, na) action applied before step t (zeros where unknown).
      proprio: (T, B, P); depth: (T, B, H, W); is_first: (T, B).
      start: state before t = 0; default None starts every sequence from the
        initial state (is_first[0] is then forced to True).
    Returns:
      post, prior, stats with leaves (T, B, ...).
    """
    t_len, batch = is_first.shape
    if start is None:
        start = initial_state(params, batch)
        is_first = is_first.at[0].set(True)
    embeddings = embed(params, proprio, depth)  # one big batched encoder call
    keys = jax.random.split(key, t_len)
    k_prior, k_post = jax.vmap(jax.random.split, out_axes=1)(keys)  # as observe_step splits

    # Only the posterior is recurrent (h_t needs z_{t-1}, x_{t-1} of the posterior); the
    # prior's heads d^z(h_t), d^x(h_t, x_{t-1}) feed nothing in the chain, so they run once
    # on the whole (T, B) sequence after the scan: the sequential chain (forward and
    # backward) keeps the GRU, p^z and p^x only. The posterior's Gumbel noise depends only
    # on the step keys, so it is drawn for all T before the scan too (no generator in the
    # chain). Same values as a loop of observe_step.
    noise = jax.vmap(lambda k: prior_noise(params, k, (batch,)))
    chain = (_posterior_chain if params.cfg.chain_param_grads is ChainParamGrads.IN_CHAIN
             else _posterior_chain_batched_param_grads)
    post, prev_x, post_logp = chain(params, start, prev_action, embeddings, is_first,
                                    noise(k_post))
    prior, prior_logp = _prior_heads(params, post.h, prev_x, noise(k_prior))
    return post, prior, ObserveStats(post_logp=post_logp, prior_logp=prior_logp)


def _posterior_chain(params: InternalModelParams, start: ModelState, prev_action: Array,
                     embeddings: Array, is_first: Array, gumbel: Array, taps: Any = None
                     ) -> tuple[ModelState, Array, Array]:
    """The posterior scan of :func:`observe_sequence`: (T, B, ...) inputs -> the posteriors,
    the (reset) previous x of each step and the posterior log-probs, all (T, B, ...).
    ``taps``: zeros shaped like the outputs (or None), added to each step's outputs, so that
    their cotangent is each step's whole output cotangent, the part carried to the next step
    included (:func:`_posterior_chain_batched_param_grads`)."""

    def body(state: ModelState, inp: tuple[Array, ...]) -> tuple[ModelState, Any]:
        act, emb, first, gum, tap = inp
        post, prev_state, post_logp = _posterior_step(params, state, act, emb, first, gum)
        out = (post, prev_state.x, post_logp)
        if tap is not None:
            out = jax.tree.map(jnp.add, out, tap)
        return out[0], out

    body = _REMAT[params.cfg.chain_remat](body)
    _, out = jax.lax.scan(body, start, (prev_action, embeddings, is_first, gumbel, taps),
                          unroll=params.cfg.chain_unroll)
    return out


def _posterior_chain_batched_param_grads(
    params: InternalModelParams, start: ModelState, prev_action: Array, embeddings: Array,
    is_first: Array, gumbel: Array,
) -> tuple[ModelState, Array, Array]:
    """:func:`_posterior_chain` with ``ChainParamGrads.BATCHED`` gradients (same values).

    Backward: the chain's own vector-Jacobian product with the parameters held constant
    gives the cotangents of ``start`` and of the embeddings, and through zero ``taps`` the
    whole output cotangent g_t of every step. The parameter gradient is then
    sum_t J_params(step_t)^T g_t, taken as one vector-Jacobian product of
    :func:`_posterior_step` over all T x B steps at once (their inputs are the forward
    chain's states). ``prev_action``, ``is_first`` and ``gumbel`` are data: no cotangent."""
    t_len, batch = is_first.shape

    def run(variables: Any, start: ModelState, embeddings: Array, taps: Any):
        return _posterior_chain(params.replace(variables=variables), start, prev_action,
                                embeddings, is_first, gumbel, taps)

    @jax.custom_vjp
    def chain(variables: Any, start: ModelState, embeddings: Array):
        return run(variables, start, embeddings, None)

    def fwd(variables: Any, start: ModelState, embeddings: Array):
        taps = jax.eval_shape(run, variables, start, embeddings, None)
        taps = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), taps)
        out, vjp = jax.vjp(lambda s, e, tp: run(variables, s, e, tp), start, embeddings, taps)
        return out, (vjp, variables, start, embeddings, out[0])

    def bwd(res: Any, g: Any):
        vjp, variables, start, embeddings, post = res
        d_start, d_embeddings, g_steps = vjp(g)
        rows = t_len * batch

        def flat(a: Array) -> Array:
            return a.reshape((rows,) + a.shape[2:])

        # the state each step started from: start, then the posteriors of steps 0..T-2
        prev = jax.tree.map(lambda s, p: flat(jnp.concatenate([s[None], p[:-1]])), start, post)

        def all_steps(vs: Any):
            out_post, prev_state, logp = _posterior_step(
                params.replace(variables=vs), prev, flat(prev_action), flat(embeddings),
                flat(is_first), flat(gumbel))
            return out_post, prev_state.x, logp

        _, vjp_params = jax.vjp(all_steps, variables)
        (d_variables,) = vjp_params(jax.tree.map(flat, g_steps))
        return d_variables, d_start, d_embeddings

    chain.defvjp(fwd, bwd)
    return chain(params.variables, start, embeddings)


_REMAT = {
    ChainRemat.NONE: lambda f: f,
    ChainRemat.DOTS: lambda f: jax.checkpoint(f, policy=jax.checkpoint_policies.dots_saveable),
    ChainRemat.NOTHING: lambda f: jax.checkpoint(
        f, policy=jax.checkpoint_policies.nothing_saveable),
}
"""How :func:`observe_sequence` wraps its scan body for each ``cfg.chain_remat``."""


def imagine_step(params: InternalModelParams, state: ModelState, action: Array, key: Array
                 ) -> ModelState:
    """One prior step y_{t+1} = (g, d^z, d^x)(y_t, a_t). Leaves (B, ...), action (B, na)."""
    return imagine_step_from_noise(params, state, action,
                                   prior_noise(params, key, action.shape[:-1]))


def imagine_step_from_noise(params: InternalModelParams, state: ModelState, action: Array,
                            gumbel: Array) -> ModelState:
    """:func:`imagine_step` with the step's randomness drawn ahead: ``gumbel`` (B, stoch,
    classes) from :func:`prior_noise` (the planner draws a whole call's at once)."""
    return _prior(params, state, action, gumbel)[0]


def imagine_step_with_logp(params: InternalModelParams, state: ModelState, action: Array,
                           key: Array) -> tuple[ModelState, Array]:
    """:func:`imagine_step` also returning the prior log-probs (B, stoch, classes)."""
    return _prior(params, state, action, prior_noise(params, key, action.shape[:-1]))


def feature(state: ModelState) -> Array:
    """Head input [h, z, symlog(x)]: (B, deter + stoch*classes + dx)."""
    return jnp.concatenate([state.h, state.z, symlog(state.x)], axis=-1)


def reward_from_feature(params: InternalModelParams, feat: Array, action: Array
                        ) -> distrax.Normal:
    """Reward distribution from a feature (..., F) and action (..., na); event shape ()."""
    mean, std = _apply(params, InternalModel.reward, feat, action)
    return distrax.Normal(mean, std)


def value_from_feature(params: InternalModelParams, feat: Array) -> distrax.Normal:
    """Value distribution from a feature (..., F); event shape ()."""
    mean, std = _apply(params, InternalModel.value, feat)
    return distrax.Normal(mean, std)


def policy_from_feature(params: InternalModelParams, feat: Array
                        ) -> distrax.MultivariateNormalDiag:
    """Internal-policy distribution from a feature (..., F); event shape (na,)."""
    mean, std = _apply(params, InternalModel.policy, feat)
    return distrax.MultivariateNormalDiag(mean, std)


def decode_from_feature(params: InternalModelParams, feat: Array) -> tuple[Array, Array]:
    """Decoder means: symlog-proprio (..., P) and depth (..., H, W)."""
    return _apply(params, InternalModel.decode, feat)


def reward(params: InternalModelParams, state: ModelState, action: Array) -> distrax.Normal:
    """r_phi(r | y, a) over a model step; batch shape (B,). Use ``.mean()`` for a point value."""
    return reward_from_feature(params, feature(state), action)


def value(params: InternalModelParams, state: ModelState) -> distrax.Normal:
    """V_phi(y); batch shape (B,)."""
    return value_from_feature(params, feature(state))


def policy(params: InternalModelParams, state: ModelState) -> distrax.MultivariateNormalDiag:
    """Internal policy pi_phi(a | y); batch shape (B,), event shape (na,)."""
    return policy_from_feature(params, feature(state))


def physical_params(params: InternalModelParams) -> tuple[Array, Array]:
    """Learned mass () [kg] and diagonal inertia (3,) [kg m^2] of the rigid-body prior."""
    return _apply(params, InternalModel.physical)


def imagine_augment(
    params: InternalModelParams,
    state_prev: ModelState,
    prev_action: Array,
    proprio: Array,
    depth: Array,
    is_first: Array,
    horizon: int | None,
    key: Array,
) -> tuple[Array, ModelState]:
    """Imagination augmentation (Alg. 1).

    k = 0 is the posterior step of :func:`observe_step` with the action actually
    applied (so the actor sees the same state the model is trained on); the
    remaining ``horizon - 1`` steps are prior steps with actions sampled from
    the internal policy pi_phi.

    Args:
      params: model parameters.
      state_prev: y_0 (previous model state), leaves (B, ...).
      prev_action: (B, na) action applied during the previous model step.
      proprio: (B, P); depth: (B, H, W); is_first: (B,) bool.
      horizon: number of imagined x's H (None: ``params.cfg.imag_horizon``); static.
      key: PRNG key.
    Returns:
      X: (B, H, dx) imagined kinodynamic states x_1..x_H; positions relative to the
         current base xy (X[:, 0, :2] == 0).
      post_state: y_1, the posterior state that seeds the next cycle.
    """
    horizon = params.cfg.imag_horizon if horizon is None else int(horizon)
    if horizon < 1:
        raise ValueError(f"imagine_augment needs horizon >= 1, got {horizon}.")
    k_obs, k_roll = jax.random.split(key)
    post, _, _ = observe_step(params, state_prev, prev_action, proprio, depth, is_first, k_obs)
    if horizon == 1:
        return post.x[:, None], post

    def body(state: ModelState, k: Array) -> tuple[ModelState, Array]:
        k_act, k_step = jax.random.split(k)
        action = policy(params, state).sample(seed=k_act)
        state = imagine_step(params, state, action, k_step)
        return state, state.x

    _, xs = jax.lax.scan(body, post, jax.random.split(k_roll, horizon - 1))
    imagined = jnp.concatenate([post.x[None], xs], axis=0)  # (H, B, dx)
    return jnp.swapaxes(imagined, 0, 1), post
