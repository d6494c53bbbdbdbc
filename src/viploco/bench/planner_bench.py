"""Planner latency per control step with the real internal model (paper's settings), with the
paper's component breakdown, and batched throughput.

Weights are freshly initialised: latency does not depend on their values. A control step is
Alg. 1 on the new observation (depth encode + GRU + imagination) followed by Alg. 2 (MPPI).
Components are timed as separate jitted calls on the same inputs:

* ``encode``: proprio MLP + depth CNN embedding;
* ``gru``: one posterior step (embedding included);
* ``imagination``: Alg. 1 with H imagined states;
* ``sampling_eval``: rolling out and scoring every candidate of one MPPI iteration
  (Gaussian samples + policy trajectories) in the model, times the iterations;
* ``elite_update``: elite selection + weighted refit, times the iterations.

``compile_s`` is the first (tracing + compiling) call of the whole control step; with the
planner's optional full unrolls (``MPPIConfig.unroll_horizon`` / ``unroll_iterations``,
reported in the row) it grows with N · H.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from viploco import model as im
from viploco.bench.common import device_name, peak_device_memory_bytes, time_call
from viploco.env.config import EnvConfig
from viploco.env.factory import build_env
from viploco.planning.model_adapter import internal_model_planner, robot_limits
from viploco.planning.mppi import (
    MPPIConfig,
    PlannerModel,
    draw_step_noise,
    evaluate,
    fit_gaussian,
    init_plan_state,
    matmul_scope,
    plan,
    select_elites,
)
from viploco.training.ppo import PPOConfig


def _median_ms(fn, args, repeats: int) -> float:
    return 1e3 * time_call(lambda: fn(*args), repeats)[1]


def fresh_model(robot: str, model_cfg: im.InternalModelConfig, key: jax.Array
                ) -> tuple[Any, im.ModelDims, im.InternalModelParams]:
    """(the robot's mixed-terrain env, its model dims, freshly initialised model params)."""
    env = build_env(robot, "mixed")
    shapes = env.observation_shapes()
    nj = (shapes["com_state"][0] - 12) // 2
    dims = im.ModelDims(proprio=shapes["proprio"][0], action=env.action_size, joints=nj,
                        depth_hw=shapes["depth"], unbounded_joints=env.spec.unbounded_joints)
    return env, dims, im.init_params(key, model_cfg, dims)


@dataclasses.dataclass(frozen=True)
class ControlStep:
    """One robot-batch control step at fixed inputs, ready to time or profile: ``fn(*args)``
    returns (action (B, na), plan state, model state y). Inputs are zeros (proprio, depth,
    previous action) on an episode's first step; weights are freshly initialised."""

    fn: Callable[..., Any]
    args: tuple[Any, ...]
    """(params, y_prev, plan state, keys (B, 2))."""
    env: Any
    dims: im.ModelDims
    limits: Any
    model: Any
    """The :class:`~viploco.planning.mppi.PlannerModel`."""
    proprio: jax.Array
    depth: jax.Array
    prev_action: jax.Array
    first: jax.Array
    key: jax.Array


def default_planner_model(env_cfg: EnvConfig | None = None) -> PlannerModel:
    """The internal model's PlannerModel at the default PPO γ and ``env_cfg``'s (default:
    EnvConfig()'s) model decimation; for timing, where the discount changes no kernel."""
    env_cfg = env_cfg if env_cfg is not None else EnvConfig()
    return internal_model_planner(PPOConfig().gamma, env_cfg.model_decimation)


def control_step(robot: str, cfg: MPPIConfig, model_cfg: im.InternalModelConfig,
                 robots: int, seed: int = 0,
                 planner_model: PlannerModel | None = None) -> ControlStep:
    """Alg. 1 on a new observation, then Alg. 2 (vmapped over ``robots``), as one jit.
    ``planner_model``: the internal model's PlannerModel unless given (e.g. a variant of it
    to compare)."""
    key, k_init, k_im, k_plan = jax.random.split(jax.random.PRNGKey(seed), 4)
    env, dims, params = fresh_model(robot, model_cfg, k_init)
    limits = robot_limits(env.spec, env.index)
    pm = default_planner_model(env.cfg) if planner_model is None else planner_model
    na = env.action_size
    B = robots
    proprio = jnp.zeros((B, dims.proprio))
    depth = jnp.zeros((B, *dims.depth_hw))
    prev_a = jnp.zeros((B, na))
    first = jnp.ones((B,), bool)
    y_prev = im.initial_state(params, B)
    pstate = jax.tree.map(lambda a: jnp.broadcast_to(a, (B,) + a.shape), init_plan_state(cfg, na))
    keys = jax.random.split(k_plan, B)

    @jax.jit
    def fn(params, y_prev, pstate, keys):
        X, y = im.imagine_augment(params, y_prev, prev_a, proprio, depth, first, None, k_im)
        act, pstate, info = jax.vmap(plan, in_axes=(None, 0, 0, 0, None, None, None))(
            params, pstate, y, keys, pm, limits, cfg)
        return act, pstate, y

    return ControlStep(fn=fn, args=(params, y_prev, pstate, keys), env=env, dims=dims,
                       limits=limits, model=pm, proprio=proprio, depth=depth,
                       prev_action=prev_a, first=first, key=key)


def bench_planner_real(robot: str, cfg: MPPIConfig, model_cfg: im.InternalModelConfig,
                       robots: int, repeats: int, seed: int = 0) -> dict[str, Any]:
    cs = control_step(robot, cfg, model_cfg, robots, seed)
    params, y_prev = cs.args[0], cs.args[1]
    pm, limits, na, B, key = cs.model, cs.limits, cs.env.action_size, robots, cs.key
    proprio, depth, prev_a, first = cs.proprio, cs.depth, cs.prev_action, cs.first

    compile_s, total_s = time_call(lambda: cs.fn(*cs.args), repeats)
    total = 1e3 * total_s
    peak = peak_device_memory_bytes()
    row: dict[str, Any] = {
        "device": device_name(), "robot": robot, "robots": B, "ms_per_step": total,
        "compile_s": compile_s, "horizon": cfg.horizon, "iterations": cfg.iterations,
        "samples": cfg.num_samples, "policy_samples": cfg.policy_samples,
        "elites": cfg.num_elites, "latent_samples": cfg.latent_samples,
        "unroll_horizon": cfg.unroll_horizon, "unroll_iterations": cfg.unroll_iterations,
        "matmul_precision": cfg.matmul_precision.value,
        "score_after_rollout": cfg.score_after_rollout,
        "peak_mem_gb": None if peak is None else peak / 1e9,
    }
    if B == 1:
        enc = jax.jit(lambda p: im.embed(p, proprio, depth))
        gru = jax.jit(lambda p: im.observe_step(p, y_prev, prev_a, proprio, depth, first,
                                                 key)[0])
        imag = jax.jit(lambda p: im.imagine_augment(p, y_prev, prev_a, proprio, depth, first,
                                                    None, key))
        y1 = jax.tree.map(lambda a: a[0], imag(params)[1])
        C = cfg.num_samples + cfg.policy_samples + 1
        acts = jnp.zeros((C, cfg.horizon, na))
        # drawn once, outside the timed evaluation: plan draws it once per call
        noise = draw_step_noise(params, key, pm, (cfg.latent_samples, cfg.horizon))

        def ev_fn(p):
            with matmul_scope(cfg):
                return evaluate(p, y1, acts, noise, pm, limits, cfg)

        ev = jax.jit(ev_fn)
        rets = jax.random.normal(key, (C,))
        viol = jnp.zeros((C,))

        @jax.jit
        def elite(rets, viol):
            idx, w, _ = select_elites(rets, viol, cfg.num_elites, cfg)
            return fit_gaussian(acts, idx, w)

        row["encode_ms"] = _median_ms(enc, (params,), repeats)
        row["gru_ms"] = _median_ms(gru, (params,), repeats)
        row["imagination_ms"] = _median_ms(imag, (params,), repeats)
        row["sampling_eval_ms"] = cfg.iterations * _median_ms(ev, (params,), repeats)
        row["elite_update_ms"] = cfg.iterations * _median_ms(elite, (rets, viol), repeats)
    return row
