"""What the evaluator asks of a policy (with or without a planner): the :class:`Controller`.

A controller acts on the WHOLE batch of envs at once (it is not vmapped by the evaluator),
so a planner can batch its own rollouts. Both functions are pure and are traced inside the
evaluator's jitted ``lax.scan``:

* ``init(key, env_state) -> ctrl_state`` — called once on the batch of first states;
* ``act(ctrl_state, env_state, key) -> (actions (B, na), ctrl_state, info)``.

``env_state`` is the batched :class:`viploco.env.state.EnvState` the controller acts on
(its ``done`` (B,) flags mark envs that were just auto-reset, i.e. whose state is the first
of a new episode: recurrent controllers should restart their memory there). ``info`` is a
dict of batched arrays; the evaluator reads the optional key

* ``"predicted_com"`` (B, H + 1, dx): the planner's predicted kinodynamic state
  (layout of ``Observation.com_state``; index 2 is the base height [m]) for the current
  time (k = 0) and the next H prediction steps, each ``prediction_stride`` policy steps
  apart (the internal model runs every ``EnvConfig.model_decimation`` policy steps).

Every key of ``info`` must be present at every step (fixed pytree structure under scan).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from viploco.env.state import EnvState

PREDICTED_COM = "predicted_com"
"""``info`` key of the planner's kinodynamic prediction (B, H + 1, dx)."""
COM_HEIGHT_INDEX = 2
"""Index of the base height [m] in the kinodynamic state (base pos x, y, z first)."""

InitFn = Callable[[jax.Array, EnvState], Any]
ActFn = Callable[[Any, EnvState, jax.Array], tuple[jax.Array, Any, dict[str, jax.Array]]]


@dataclasses.dataclass(frozen=True)
class Controller:
    """A batched policy/planner as two pure functions (see module docstring)."""

    init: InitFn
    """``init(key, env_state (B envs)) -> ctrl_state`` (any pytree)."""
    act: ActFn
    """``act(ctrl_state, env_state, key) -> (actions (B, na), ctrl_state, info dict)``."""
    name: str = "controller"
    """Label for logs."""
    prediction_stride: int | None = None
    """Policy steps between consecutive ``predicted_com`` entries; None = the env's
    ``model_decimation`` (the internal model's 10 Hz step)."""


def zero_controller(num_actions: int) -> Controller:
    """Always the nominal action (zeros: joint targets at q0, wheels at rest)."""
    if num_actions < 1:
        raise ValueError(f"zero_controller: num_actions must be >= 1, got {num_actions}")

    def init(key: jax.Array, env_state: EnvState) -> jax.Array:
        return jnp.zeros((), jnp.int32)

    def act(ctrl_state: jax.Array, env_state: EnvState,
            key: jax.Array) -> tuple[jax.Array, jax.Array, dict[str, jax.Array]]:
        batch = env_state.done.shape[0]
        return jnp.zeros((batch, num_actions)), ctrl_state, {}

    return Controller(init=init, act=act, name="zero")


def scripted_controller(actions: jax.Array, horizon: int | None = None,
                        prediction_stride: int | None = None) -> Controller:
    """Plays a fixed action sequence, the same for every env; holds the last row at the end.

    Args:
      actions: (T, na) actions per policy step (or (na,) for a constant action).
      horizon: if given, ``info["predicted_com"]`` (B, horizon + 1, dx) is emitted: the
        current ``obs.com_state`` held constant over the horizon (a "nothing changes"
        prediction, for exercising the prediction bookkeeping and plots).
      prediction_stride: see :class:`Controller`.

    ``ctrl_state`` is the () int32 step counter of env 0's time line (it does not restart at
    auto-resets; the evaluator only scores each env's first episode).
    """
    table = jnp.atleast_2d(jnp.asarray(actions, jnp.float32))
    if table.ndim != 2 or table.shape[0] < 1:
        raise ValueError(f"scripted_controller: actions must be (T, na) or (na,), got "
                         f"{jnp.shape(actions)}")
    if horizon is not None and horizon < 0:
        raise ValueError(f"scripted_controller: horizon must be >= 0, got {horizon}")

    def init(key: jax.Array, env_state: EnvState) -> jax.Array:
        return jnp.zeros((), jnp.int32)

    def act(ctrl_state: jax.Array, env_state: EnvState,
            key: jax.Array) -> tuple[jax.Array, jax.Array, dict[str, jax.Array]]:
        batch = env_state.done.shape[0]
        row = table[jnp.minimum(ctrl_state, table.shape[0] - 1)]
        info: dict[str, jax.Array] = {}
        if horizon is not None:
            com = env_state.obs.com_state
            info[PREDICTED_COM] = jnp.broadcast_to(
                com[:, None, :], (batch, horizon + 1, com.shape[-1]))
        return jnp.broadcast_to(row, (batch, table.shape[1])), ctrl_state + 1, info

    return Controller(init=init, act=act, name="scripted", prediction_stride=prediction_stride)
