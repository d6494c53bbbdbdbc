"""Optimiser and one jittable update step of the internal model."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
from jax.flatten_util import ravel_pytree

from viploco.model.config import InternalModelConfig
from viploco.model.losses import model_loss
from viploco.model.state import InternalModelParams, ModelBatch


def make_optimizer(cfg: InternalModelConfig) -> optax.GradientTransformation:
    """Global-norm clip (cfg.grad_clip) followed by Adam (cfg.lr, cfg.adam_eps).

    Runs on the parameters flattened into one vector (``optax.flatten``): a handful of
    fused kernels instead of a few per parameter leaf (faster to compile and run).
    """
    return optax.flatten(optax.chain(
        optax.clip_by_global_norm(cfg.grad_clip),
        optax.adam(cfg.lr, eps=cfg.adam_eps),
    ))


def train_step(
    params: InternalModelParams,
    opt_state: optax.OptState,
    batch: ModelBatch,
    key: jax.Array,
    cfg: InternalModelConfig | None = None,
) -> tuple[InternalModelParams, optax.OptState, dict[str, jax.Array]]:
    """One gradient step on :func:`model_loss`.

    Jit with ``jax.jit(train_step, static_argnames="cfg")`` (the config is hashable).
    ``opt_state`` comes from ``make_optimizer(cfg).init(params)``. Metrics are those of
    the loss before the update, plus ``model/grad_norm`` (before clipping).
    """
    cfg = params.cfg if cfg is None else cfg
    (_, metrics), grads = jax.value_and_grad(model_loss, has_aux=True)(params, batch, key, cfg)
    updates, opt_state = make_optimizer(cfg).update(grads, opt_state, params)
    params = optax.apply_updates(params, updates)
    grad_norm = jnp.linalg.norm(ravel_pytree(grads)[0])
    metrics = dict(metrics, **{"model/grad_norm": grad_norm})
    return params, opt_state, metrics
