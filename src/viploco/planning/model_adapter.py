"""The internal model (viploco.model) as a :class:`PlannerModel`, and robot-spec constraints.

Choices:

* The planner's policy prior is the internal policy pi_phi of the model (trained by behaviour
  cloning of the expert actor, paper Sec. II-B): in imagination there is no proprioception
  history for the expert actor's encoder, and pi_phi is what Alg. 1 already uses to roll the
  expert's behaviour out in the model.
* Rewards and values are the heads' means; the expectation over the stochastic latent
  (paper footnote) comes from the planner's ``latent_samples`` step-key sequences.
* A step's randomness is the Gumbel noise of its categorical latent sample
  (``step_noise``): the planner draws a whole call's up front, and a step given the noise
  drawn from a key samples the same latent as ``imagine_step`` with that key.
* The model's reward is the (undiscounted) sum of the 5 policy-step rewards of one model
  step, and its value head regresses the λ-return discounted by PPO's γ per policy step. The
  planner's return Σ γ^k r_k + γ^H V_H is on the value head's time scale with γ = γ_PPO^5
  per model step (``PlannerModel.discount``; 0.99^5 ≈ 0.951 by default). The paper's code
  discounts by 0.99 per model step, which weighs the value tail 0.92 instead of 0.67 at
  H = 8 (``MPPIConfig.discount`` = 0.99 reproduces it).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import numpy as np

from viploco import model as im
from viploco.planning.constraints import ConstraintConfig, ConstraintLimits, make_limits
from viploco.planning.mppi import PlannerModel
from viploco.robots.model import RobotIndex
from viploco.robots.spec import RobotSpec


def _batch1(y: im.ModelState) -> im.ModelState:
    return jax.tree.map(lambda a: a[None], y)


def _unbatch(y: im.ModelState) -> im.ModelState:
    return jax.tree.map(lambda a: a[0], y)


def _step(params: im.InternalModelParams, y: im.ModelState, action: jax.Array,
          gumbel: jax.Array) -> im.ModelState:
    return _unbatch(im.imagine_step_from_noise(params, _batch1(y), action[None], gumbel))


def _step_noise(params: im.InternalModelParams, key: jax.Array) -> jax.Array:
    """(1, stoch, classes) Gumbel noise of the latent sample (``_step`` batches y to 1)."""
    return im.prior_noise(params, key, (1,))


def _reward(params: im.InternalModelParams, y: im.ModelState, action: jax.Array) -> jax.Array:
    return im.reward(params, _batch1(y), action[None]).mean()[0]


def _value(params: im.InternalModelParams, y: im.ModelState) -> jax.Array:
    return im.value(params, _batch1(y)).mean()[0]


def _com(y: im.ModelState) -> jax.Array:
    return y.x


def _policy(params: im.InternalModelParams, y: im.ModelState, key: jax.Array) -> jax.Array:
    return im.policy(params, _batch1(y)).sample(seed=key)[0]


def _policy_mean(params: im.InternalModelParams, y: im.ModelState) -> jax.Array:
    return im.policy(params, _batch1(y)).mean()[0]


@functools.lru_cache(maxsize=8)
def internal_model_planner(policy_gamma: float, model_decimation: int) -> PlannerModel:
    """The PlannerModel over :mod:`viploco.model` (params: its ``InternalModelParams``) for a
    model trained with PPO's ``policy_gamma`` per policy step and ``model_decimation`` policy
    steps per model step (``PPOConfig.gamma``, ``EnvConfig.model_decimation``): its discount
    per model step is ``policy_gamma ** model_decimation``. Cached: the same arguments give
    the same object, which avoids recompiling the planner."""
    if not 0.0 < policy_gamma <= 1.0 or model_decimation < 1:
        raise ValueError(f"internal_model_planner needs 0 < policy_gamma <= 1 and "
                         f"model_decimation >= 1, got {policy_gamma}, {model_decimation}.")
    return PlannerModel(step=_step, reward=_reward, value=_value, com_state=_com,
                        policy=_policy, policy_mean=_policy_mean, step_noise=_step_noise,
                        discount=float(policy_gamma) ** int(model_decimation))


def robot_limits(spec: RobotSpec, index: RobotIndex,
                 cfg: ConstraintConfig | None = None) -> ConstraintLimits:
    """Constraint set C of a robot: joint ranges from the MJCF (unlimited joints such as wheels
    are unconstrained), velocity limits and action clip from the spec, twist bounds from
    ``cfg`` with the forward bound widened to 1.5x the robot's top commanded speed."""
    cfg = cfg if cfg is not None else ConstraintConfig()
    vx = max(cfg.lin_vel_max[0], 1.5 * spec.commands.vx[1])
    cfg = dataclasses.replace(cfg, lin_vel_max=(vx, *cfg.lin_vel_max[1:]))
    return make_limits(q_range=np.asarray(index.joint_range, np.float64),
                       velocity_limit=np.asarray(spec.velocity_limit),
                       action_low=-spec.action_clip, action_high=spec.action_clip,
                       num_actions=spec.num_joints, config=cfg)
