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
