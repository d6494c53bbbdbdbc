"""Controllers for a trained policy bundle: the expert actor alone, or with the MPPI planner.

Both run the internal model exactly as in training: one model step (Alg. 1) every
``model_decimation`` policy steps on the fresh depth image, its feature sg(h, X) held in
between, and a restart (``is_first``) for envs that were just reset.

* ``planner = none``: the expert actor's mean action at every policy step (50 Hz).
* ``planner = mppi``: at every model step, constrained MPPI (Alg. 2) from the posterior model
  state (re-planning at 10 Hz, the rate the model state advances; see
  ``viploco.planning.mppi``). How its first action a_0 is applied during the
  ``model_decimation`` policy steps of that model step is :class:`PlanApplication`:

  - ``RESIDUAL`` (default): a_t = expert(o_t) + (a_0 − μ_RL[0]), i.e. the expert actor keeps
    acting closed-loop at 50 Hz and the planner shifts it by how far its optimised first
    action moved from the model policy's own first action. With M = 0, M_π = 1 and one
    elite the offset is 0 and the controller is the expert actor exactly.
  - ``FIRST_STEP``: the same offset at the model step's first policy step only; the expert
    acts alone at the other ``model_decimation - 1``. This is what the model's action means:
    the internal model is trained on the action of each model step's first policy step, with
    the expert acting for the rest of the step, so a plan scores exactly that. RESIDUAL
    applies the scored offset for the whole model step.
  - ``DIRECT``: a_0 itself, held for the model step (the planner drives the robot alone).

  Why the default is RESIDUAL: the planner's policy prior is the internal policy π_φ, which
  sees the model state only (no proprioception since the last model step). Held open-loop
  for 0.1 s, π_φ's action (M = 0) or the MPPI optimum does not walk: on the CPU reduced
  protocol (experiments/results/cpu_go1_eval_reduced) DIRECT scored mean return 1.5 against
  9.1 for the expert alone, and DIRECT with M = 0 was as bad, so the loss comes from the
  open-loop prior, not from the search. RESIDUAL scored 7.3 there (same success rate as the
  expert): with that early model (3.8 min of training) planning does not help yet, nor with
  the 7.6-minute H200 policy at the paper's settings (experiments/results/
  gpu_h200_2026-12-23_s28; over levels 0–9, gpu_h200_2026-12-24_s30). The paper applies
  the planned action directly at 40–50 Hz; that needs the planner inside the 20 ms step
  (10.3 ms on the H100, 9.8 ms on the H200) and a planner that reads the current
  proprioception.

``info['predicted_com']`` carries the plan's predicted kinodynamic states (H + 1, dx), for
the Fig-5-style plot; they are seen from the model's anchor (``viploco.model.frames``: xy,
yaw and wheel angles relative to it), while the base height, which the plot draws, is
world z.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from viploco import model as im
from viploco.evaluation.controller import PREDICTED_COM, Controller
from viploco.planning.application import PlanApplication
from viploco.planning.model_adapter import internal_model_planner, robot_limits
from viploco.planning.mppi import MPPIConfig, PlannerModel, init_plan_state, plan
from viploco.training.config import ExperimentConfig
from viploco.training.export import PolicyBundle
from viploco.training.networks import actor_dist

__all__ = ["PlanApplication", "make_controller"]


@struct.dataclass
class _State:
    t: jax.Array
    """() int32 policy steps since the start of the evaluation."""
    y: im.ModelState
    prev_action: jax.Array
    is_first: jax.Array
    feature: jax.Array
    held_action: jax.Array
    """(B, na) DIRECT: the plan's first action; RESIDUAL: its offset from μ_RL[0]."""
    plan: Any
    predicted: jax.Array


def planner_model(cfg: ExperimentConfig) -> PlannerModel:
    """The internal model as the planner sees it, for a policy trained with ``cfg``: its
    return discount is the value head's (PPO's γ per policy step, to the model decimation)."""
    return internal_model_planner(cfg.ppo.gamma, cfg.env.model_decimation)


def make_controller(bundle: PolicyBundle, trainer: Any, planner: str,
                    mppi: MPPIConfig | None = None,
                    application: PlanApplication = PlanApplication.RESIDUAL) -> Controller:
    """Controller for ``bundle`` (``trainer`` supplies the env sizes and helpers)."""
    if planner not in ("none", "mppi"):
        raise ValueError(f"unknown planner {planner!r}; choose 'none' or 'mppi'")
    if planner == "mppi" and bundle.model_params is None:
        raise ValueError("this policy has no internal model (trained with --train.feature "
                         "none): the planner needs one; use --planner none")
    if not isinstance(application, PlanApplication):
        raise TypeError(f"application must be a PlanApplication, got {application!r}")
    direct = application == PlanApplication.DIRECT
    env = trainer.env
    decim = env.cfg.model_decimation
    mppi = mppi if mppi is not None else MPPIConfig()
    limits = robot_limits(env.spec, env.index)
    pm = planner_model(trainer.cfg)
    params, mparams, norm = bundle.ac_params, bundle.model_params, bundle.normalizer
    na, dx = env.action_size, trainer.com_dim
    H = mppi.horizon

    def init(key: jax.Array, env_state: Any) -> _State:
        B = env_state.done.shape[0]
        y = (im.initial_state(mparams, B) if mparams is not None else
             im.ModelState(h=jnp.zeros((B, 1)), z=jnp.zeros((B, 1)), x=jnp.zeros((B, 1))))
        ps = jax.tree.map(lambda a: jnp.broadcast_to(a, (B,) + a.shape),
                          init_plan_state(mppi, na))
        return _State(t=jnp.zeros((), jnp.int32), y=y, prev_action=jnp.zeros((B, na)),
                      is_first=jnp.ones((B,), bool),
                      feature=trainer.initial_feature(mparams, B),
                      held_action=jnp.zeros((B, na)), plan=ps,
                      predicted=jnp.zeros((B, H + 1, dx)))

    def model_tick(s: _State, env_state: Any, key: jax.Array) -> _State:
        o = env_state.obs
        first = s.is_first | env_state.done
        if mparams is None:
            return s.replace(is_first=jnp.zeros_like(first))
        k_im, k_plan = jax.random.split(key)
        X, y = im.imagine_augment(mparams, s.y, s.prev_action, o.proprio, o.depth, first, None,
                                  k_im)
        s = s.replace(y=y, is_first=jnp.zeros_like(first), feature=trainer.model_feature(y, X))
        if planner == "mppi":
            B = first.shape[0]
            ps = jax.tree.map(lambda a, b: jnp.where(
                jnp.reshape(first, (B,) + (1,) * (a.ndim - 1)), b, a), s.plan,
                jax.tree.map(lambda a: jnp.broadcast_to(a, (B,) + a.shape),
                             init_plan_state(mppi, na)))
            act, ps, info = jax.vmap(plan, in_axes=(None, 0, 0, 0, None, None, None))(
                mparams, ps, y, jax.random.split(k_plan, B), pm, limits, mppi)
            held = act if direct else act - info["policy_mean_first"]
            s = s.replace(plan=ps, held_action=held, predicted=info["plan_x"])
        return s

    def act(s: _State, env_state: Any, key: jax.Array):
        k_tick, _ = jax.random.split(key)
        # an env reset between model steps restarts at the next model step
        s = s.replace(is_first=s.is_first | env_state.done,
                      feature=jnp.where(env_state.done[:, None],
                                        trainer.initial_feature(mparams, env_state.done.shape[0]),
                                        s.feature))
        tick = (s.t % decim) == 0
        s = jax.lax.cond(tick, lambda: model_tick(s, env_state, k_tick), lambda: s)
        pobs = trainer.policy_obs(norm, env_state, s.feature)
        expert = actor_dist(params, pobs).mean()
        if planner == "mppi":
            if direct:
                planned = s.held_action
            elif application == PlanApplication.FIRST_STEP:
                planned = jnp.where(tick, expert + s.held_action, expert)
            else:
                planned = expert + s.held_action
            # an env reset since the last model step (still is_first) has no plan of its own
            # yet: the held action is its previous episode's, so the expert acts alone
            a = jnp.where(s.is_first[:, None], expert, planned)
        else:
            a = expert
        # the model's previous action is the one the env applies (clipped, as in training)
        clip = env.spec.action_clip
        prev = jnp.where(tick, jnp.clip(a, -clip, clip), s.prev_action)
        s = s.replace(t=s.t + 1, prev_action=prev)
        return a, s, {PREDICTED_COM: s.predicted}

    name = f"vip-loco/{planner}" + (f"/{application.value}" if planner == "mppi" else "")
    return Controller(init=init, act=act, name=name, prediction_stride=decim)
