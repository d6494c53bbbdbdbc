"""Shared fixtures of the internal-model tests: tiny sizes, compiled once per session."""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from viploco.model import (
    ModelBatch,
    ModelDims,
    ModelState,
    Objective,
    feature,
    imagine_augment,
    imagine_step,
    init_params,
    initial_state,
    make_optimizer,
    model_loss,
    observe_step,
    policy,
    reward,
    small_model_config,
    train_step,
    value,
)

# One layer per MLP on top of the small preset: half the XLA compile time on CPU. p^x's
# output layer starts random (not zero, the default): with a zero estimator and d^x's zero
# output layer every x would stay at the standing robot, and the tests could not tell the
# prior's integration or the anchor frames from a constant.
CFG = dataclasses.replace(small_model_config(), enc_layers=1, head_layers=1,
                          estimator_zero_init=False)
# Distinct sizes catch mixed-up axes; a 16x16 image (2 CNN stages) keeps compiles short.
DIMS = ModelDims(proprio=9, action=5, joints=4, depth_hw=(16, 16))
T, B = 6, 3
TRAIN_STEPS = 12
TRAIN_LR = 1e-3  # loss-only field: 12 steps at the default 1e-4 move too little to test
# Test-only XLA option: no LLVM optimisation, roughly a third less compile time on CPU for
# programs that run in milliseconds anyway.
FAST_COMPILE = {"xla_backend_optimization_level": 0}


@pytest.fixture(scope="session")
def cfg() -> Any:
    return CFG


@pytest.fixture(scope="session")
def dims() -> ModelDims:
    return DIMS


@pytest.fixture(scope="session")
def batch_size() -> int:
    return B


@pytest.fixture(scope="session")
def params() -> Any:
    return init_params(jax.random.PRNGKey(0), CFG, DIMS)


def random_state(key: jax.Array, batch: int = B) -> ModelState:
    kh, kz, kx = jax.random.split(key, 3)
    idx = jax.random.randint(kz, (batch, CFG.stoch), 0, CFG.classes)
    z = jax.nn.one_hot(idx, CFG.classes).reshape(batch, -1)
    return ModelState(h=jnp.tanh(jax.random.normal(kh, (batch, CFG.deter))), z=z,
                      x=jax.random.normal(kx, (batch, DIMS.com)))


def step_inputs(key: jax.Array, is_first: Any = None) -> dict[str, Any]:
    ks = jax.random.split(key, 4)
    return dict(
        prev_state=random_state(ks[0]),
        prev_action=jax.random.normal(ks[1], (B, DIMS.action)),
        proprio=jax.random.normal(ks[2], (B, DIMS.proprio)),
        depth=jax.random.uniform(ks[3], (B,) + DIMS.depth_hw) - 0.5,
        is_first=jnp.zeros((B,), bool) if is_first is None else jnp.asarray(is_first),
    )


def _forward(params: Any, prev_state: ModelState, prev_action: jax.Array, proprio: jax.Array,
             depth: jax.Array, is_first: jax.Array, key: jax.Array) -> dict[str, Any]:
    """Every public forward function once, in one compilation."""
    # imagine_augment(key) runs its posterior step with split(key)[0]: use the same key
    # here, so post must equal post_aug exactly.
    k_obs, k_img, k_act = jax.random.split(key, 3)
    post, prior, stats = observe_step(params, prev_state, prev_action, proprio, depth,
                                      is_first, k_obs)
    pol = policy(params, post)
    action = pol.sample(seed=k_act)
    rew, val = reward(params, post, action), value(params, post)
    xs, post_aug = imagine_augment(params, prev_state, prev_action, proprio, depth, is_first,
                                   None, key)
    return dict(
        post=post, prior=prior, stats=stats, next=imagine_step(params, post, action, k_img),
        feature=feature(post), action=action, action_logp=pol.log_prob(action),
        policy_std=pol.stddev(), reward_mean=rew.mean(), reward_std=rew.stddev(),
        value_mean=val.mean(), value_std=val.stddev(), X=xs, post_aug=post_aug,
        initial=initial_state(params, B),
    )


@pytest.fixture(scope="session")
def make_inputs() -> Any:
    """``make_inputs(key, is_first=None)``: random observe-step inputs (batch B)."""
    return step_inputs


@pytest.fixture(scope="session")
def forward() -> Any:
    return jax.jit(_forward, compiler_options=FAST_COMPILE)


def toy_batch(key: jax.Array) -> ModelBatch:
    """A fixed batch with a smooth CoM trajectory (walking along +x) and one reset."""
    ks = jax.random.split(key, 8)
    t = jnp.arange(T, dtype=jnp.float32)[:, None]
    com = 0.1 * jax.random.normal(ks[0], (T, B, DIMS.com))
    com = com.at[..., 0].add(0.05 * t).at[..., 2].add(0.3).at[..., 6].add(0.5)
    is_first = jnp.zeros((T, B), bool).at[0].set(True).at[3, 1].set(True)
    return ModelBatch(
        proprio=jax.random.normal(ks[1], (T, B, DIMS.proprio)),
        depth=jax.random.uniform(ks[2], (T, B) + DIMS.depth_hw) - 0.5,
        action=jax.random.normal(ks[3], (T, B, DIMS.action)),
        reward=jax.random.normal(ks[4], (T, B)),
        value_target=2.0 + jax.random.normal(ks[5], (T, B)),
        com_state=com,
        expert_action=0.5 * jax.random.normal(ks[6], (T, B, DIMS.action)),
        is_first=is_first,
    )


@pytest.fixture(scope="session")
def batch() -> ModelBatch:
    return toy_batch(jax.random.PRNGKey(42))


def _train(params: Any, batch: ModelBatch, objective: Objective) -> dict[str, Any]:
    """TRAIN_STEPS jitted train steps with a fixed key; metrics per step."""
    cfg = dataclasses.replace(CFG, objective=objective, lr=TRAIN_LR)
    step = jax.jit(train_step, static_argnames="cfg", compiler_options=FAST_COMPILE)
    p, opt = params, make_optimizer(cfg).init(params)
    key = jax.random.PRNGKey(7)
    history = []
    for _ in range(TRAIN_STEPS):
        p, opt, metrics = step(p, opt, batch, key, cfg)
        history.append({k: np.asarray(v) for k, v in metrics.items()})
    # same inputs again: must reproduce the first step exactly
    _, _, again = step(params, make_optimizer(cfg).init(params), batch, key, cfg)
    return dict(history=history, params=p, first_again=again)


@pytest.fixture(scope="session")
def train_run(params: Any, batch: ModelBatch) -> dict[str, Any]:
    """Variational objective (the paper's)."""
    return _train(params, batch, Objective.VARIATIONAL)


@pytest.fixture(scope="session")
def train_run_consistency(params: Any, batch: ModelBatch) -> dict[str, Any]:
    """Consistency objective; one more ~15 s compile on CPU, so only slow tests use it."""
    return _train(params, batch, Objective.CONSISTENCY)


@pytest.fixture(scope="session")
def consistency_metrics(params: Any, batch: ModelBatch) -> dict[str, np.ndarray]:
    """Forward loss of the consistency objective (much cheaper to compile than a step)."""
    cfg = dataclasses.replace(CFG, objective=Objective.CONSISTENCY)
    loss = jax.jit(lambda p, b, k: model_loss(p, b, k, cfg), compiler_options=FAST_COMPILE)
    _, metrics = loss(params, batch, jax.random.PRNGKey(7))
    return {k: np.asarray(v) for k, v in metrics.items()}
