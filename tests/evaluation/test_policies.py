"""How the planner's action is applied (viploco.evaluation.policies.PlanApplication)."""

import jax
import numpy as np
import pytest

from viploco.evaluation.policies import PlanApplication, make_controller
from viploco.planning.mppi import MPPIConfig
from viploco.training.export import load_policy


def _actions(ctrl, env_state, steps, key):
    act = jax.jit(ctrl.act)
    s = ctrl.init(key, env_state)
    out = []
    for t in range(steps):
        a, s, _ = act(s, env_state, jax.random.fold_in(key, t))
        out.append(np.asarray(a))
    return np.stack(out)


def test_residual_with_a_trivial_planner_is_the_expert_and_direct_is_not(smoke_run):
    bundle, trainer = load_policy(smoke_run / "policy", robot="go1")
    env = trainer.env
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(1), 2))
    trivial = MPPIConfig(num_samples=0, policy_samples=1, num_elites=1, iterations=1)
    key = jax.random.PRNGKey(7)
    steps = env.cfg.model_decimation + 2  # two model ticks (t = 0 and t = decimation)
    expert = _actions(make_controller(bundle, trainer, "none"), state, steps, key)
    residual = _actions(make_controller(bundle, trainer, "mppi", trivial), state, steps, key)
    direct = _actions(make_controller(bundle, trainer, "mppi", trivial,
                                      PlanApplication.DIRECT), state, steps, key)
    np.testing.assert_allclose(residual, expert, atol=1e-5)
    # direct: pi_phi's first action held over the model step, not the expert's
    np.testing.assert_array_equal(direct[0], direct[env.cfg.model_decimation - 1])
    assert np.abs(direct - expert).max() > 1e-3
    with pytest.raises(TypeError, match="PlanApplication"):
        make_controller(bundle, trainer, "mppi", trivial, "direct")


def test_residual_offset_is_held_per_model_step_and_a_reset_env_replans_from_scratch(
        smoke_run):
    bundle, trainer = load_policy(smoke_run / "policy", robot="go1")
    env = trainer.env
    decim = env.cfg.model_decimation
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(1), 2))
    small = MPPIConfig(num_samples=8, policy_samples=2, num_elites=4, iterations=1)
    key = jax.random.PRNGKey(3)
    reset_at = 2                                  # env 0 resets between the first two ticks
    states = [state.replace(done=state.done.at[0].set(t == reset_at))
              for t in range(decim + 1)]

    def run(ctrl):
        act = jax.jit(ctrl.act)
        s = ctrl.init(key, state)
        out, held = [], []
        for t, es in enumerate(states):
            a, s, _ = act(s, es, jax.random.fold_in(key, t))
            out.append(np.asarray(a))
            held.append(np.asarray(s.held_action) if hasattr(s, "held_action") else None)
        return np.stack(out), held, act

    expert, _, _ = run(make_controller(bundle, trainer, "none"))
    mppi_ctrl = make_controller(bundle, trainer, "mppi", small)
    residual, held, act = run(mppi_ctrl)
    offset = residual - expert
    # env 1: the plan's offset (a_0 − μ_RL[0], as model_tick stores it) is added with the
    # right sign at every policy step of the first model step (both controllers see the same
    # model feature until the second tick, whose model state has seen their different
    # actions), and is replaced at the next tick
    for t in range(decim):
        np.testing.assert_allclose(offset[t, 1], held[0][1], atol=1e-5)
        np.testing.assert_array_equal(held[t][1], held[0][1])
    assert np.abs(held[0][1]).max() > 1e-4         # a real (non-zero) offset
    assert np.abs(held[decim][1] - held[0][1]).max() > 1e-6
    # env 0 after its reset: no plan of its own until the next tick, so the expert alone
    np.testing.assert_allclose(offset[reset_at:decim, 0], 0.0, atol=1e-6)
    # ... and at that tick it plans as a fresh controller does (plan state and model reset)
    s0 = mppi_ctrl.init(key, state)
    fresh, _, _ = act(s0, states[decim], jax.random.fold_in(key, decim))
    np.testing.assert_allclose(residual[decim, 0], np.asarray(fresh)[0], atol=1e-5)
    # FIRST_STEP: the same offset at the model step's first policy step, none at the others
    first_step, held_fs, _ = run(make_controller(bundle, trainer, "mppi", small,
                                                 PlanApplication.FIRST_STEP))
    np.testing.assert_allclose(held_fs[0][1], held[0][1], atol=1e-6)   # the same plan
    np.testing.assert_allclose(first_step[0, 1] - expert[0, 1], held[0][1], atol=1e-5)
    np.testing.assert_allclose(first_step[1:decim, 1], expert[1:decim, 1], atol=1e-6)
