"""The options of the kinodynamic estimate x (sessions 26, 27): ``x_stop_gradient`` keeps
every loss but the posterior CoM MSE from training p^x without changing any value;
``estimator_zero_init`` zeroes p^x's output kernel and nothing else; ``estimator_nominal_bias``
starts it at the standing robot; ``com_loss_normalized`` weighs each CoM entry by its target
variance."""

from __future__ import annotations

import dataclasses

import flax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import CFG, DIMS, FAST_COMPILE

from viploco.model import init_params, model_loss
from viploco.model.config import check_compatible


def _flat(tree) -> dict:
    return flax.traverse_util.flatten_dict(flax.core.unfreeze(tree))


def _estimator_grads(params, batch, cfg):
    """Loss value and the gradient leaves of p^x (estimator_net, estimator_out) of the model
    loss under ``cfg`` (here: every term but the posterior CoM MSE)."""
    def loss(p):
        return model_loss(p, batch, jax.random.PRNGKey(3), cfg)[0]
    value, grads = jax.jit(jax.value_and_grad(loss), compiler_options=FAST_COMPILE)(params)
    flat = _flat(grads.variables)
    return value, [np.asarray(g) for k, g in flat.items() if k[0].startswith("estimator")]


def test_stop_gradient_leaves_values_and_cuts_the_other_losses_off_p_x(params, batch):
    base_cfg = dataclasses.replace(CFG, x_stop_gradient=False)  # the option is on by default
    sg_cfg = dataclasses.replace(CFG, x_stop_gradient=True)
    base_params = init_params(jax.random.PRNGKey(0), base_cfg, DIMS)  # the fixture's key
    sg_params = init_params(jax.random.PRNGKey(0), sg_cfg, DIMS)
    for a, b in zip(jax.tree.leaves(base_params.variables),
                    jax.tree.leaves(sg_params.variables)):
        np.testing.assert_array_equal(a, b)
    no_post = {"com_post_scale": 0.0}
    v_base, g_base = _estimator_grads(base_params, batch,
                                      dataclasses.replace(base_cfg, **no_post))
    v_sg, g_sg = _estimator_grads(sg_params, batch, dataclasses.replace(sg_cfg, **no_post))
    assert float(v_sg) == pytest.approx(float(v_base), rel=1e-6)
    # without the option the heads, the GRU and the prior train p^x through x ...
    assert max(float(np.abs(g).max()) for g in g_base) > 1e-6
    # ... with it, nothing but the posterior CoM MSE (weighted 0 here) does
    assert all(float(np.abs(g).max()) == 0.0 for g in g_sg)


def test_stop_gradient_is_part_of_the_model_not_a_loss_field(params):
    with pytest.raises(ValueError):
        check_compatible(params.cfg, dataclasses.replace(
            params.cfg, x_stop_gradient=not params.cfg.x_stop_gradient))


def test_zero_init_zeroes_the_estimator_kernel_only(params):
    z = init_params(jax.random.PRNGKey(0), dataclasses.replace(CFG, estimator_zero_init=True),
                    DIMS)
    base, zero = _flat(params.variables), _flat(z.variables)
    assert base.keys() == zero.keys()
    for k in base:
        if k == ("estimator_out", "kernel"):
            assert float(jnp.abs(base[k]).max()) > 0.0
            np.testing.assert_array_equal(zero[k], 0.0)
        else:
            np.testing.assert_array_equal(zero[k], base[k])


def test_nominal_bias_makes_the_first_estimate_the_standing_robot(make_inputs):
    from viploco.model import observe_step

    dims = dataclasses.replace(DIMS, nominal_height=0.3, nominal_q=(0.1, -0.2, 0.3, -1.5))
    cfg = dataclasses.replace(CFG, estimator_zero_init=True, estimator_nominal_bias=True)
    p = init_params(jax.random.PRNGKey(0), cfg, dims)
    post, _, _ = jax.jit(observe_step, compiler_options=FAST_COMPILE)(
        p, **make_inputs(jax.random.PRNGKey(1)), key=jax.random.PRNGKey(2))
    want = np.zeros(dims.com)
    want[2], want[12:16] = 0.3, [0.1, -0.2, 0.3, -1.5]
    np.testing.assert_allclose(np.asarray(post.x), np.broadcast_to(want, post.x.shape),
                               atol=1e-7)


def test_nominal_q_must_match_the_joints():
    with pytest.raises(ValueError, match="nominal_q has 2 angles for 4 joints"):
        dataclasses.replace(DIMS, nominal_q=(0.1, 0.2))


def test_target_variance_hand_values():
    from viploco.model.losses import target_variance

    # (T=4, B=1, D=2): entry 0 is 0, 2, 4, 100 with the last sample masked out -> mean 2,
    # variance (4 + 0 + 4) / 3; entry 1 is constant -> the floor
    t = jnp.array([[[0.0, 5.0]], [[2.0, 5.0]], [[4.0, 5.0]], [[100.0, 5.0]]])
    mask = jnp.array([[True], [True], [True], [False]])
    np.testing.assert_allclose(np.asarray(target_variance(t, mask, 1e-4)), [8.0 / 3.0, 1e-4],
                               rtol=1e-6)
    g = jax.grad(lambda a: jnp.sum(target_variance(a, mask, 1e-4)))(t)
    np.testing.assert_array_equal(np.asarray(g), 0.0)  # a weight, not a term to train


def test_normalized_com_loss_is_the_logged_fvu(params, batch):
    """With every other weight 0, the loss is the posterior CoM term: the plain MSE by
    default, the fraction of variance unexplained with ``com_loss_normalized`` (both are
    logged either way, and differ on real data)."""
    zero = {f: 0.0 for f in ("reward_scale", "value_scale", "kl_scale", "cloning_scale",
                             "com_prior_scale", "recon_proprio_scale", "recon_depth_scale")}
    for normalized, metric in ((False, "model/com_post_mse"), (True, "model/com_post_fvu")):
        cfg = dataclasses.replace(CFG, com_loss_normalized=normalized, **zero)
        loss, m = jax.jit(lambda p, c=cfg: model_loss(p, batch, jax.random.PRNGKey(3), c),
                          compiler_options=FAST_COMPILE)(params)
        assert float(loss) == pytest.approx(float(m[metric]), rel=1e-6)
        assert float(m["model/com_post_fvu"]) != pytest.approx(float(m["model/com_post_mse"]))


def test_semi_implicit_prior_moves_the_joints_by_the_new_joint_velocity(params):
    """``prior_semi_implicit``: the same parameters and inputs give the same velocities,
    and joint angles moved by dt times the *updated* joint velocity (explicit: the old)."""
    from viploco.model.networks import InternalModel
    from viploco.model.rigid_body import split_com_state

    flat = _flat(params.variables)
    flat[("dynamics_out", "bias")] = jnp.full_like(flat[("dynamics_out", "bias")], 0.5)
    variables = flax.traverse_util.unflatten_dict(flat)
    h = jax.random.normal(jax.random.PRNGKey(4), (2, CFG.deter))
    x_prev = jax.random.normal(jax.random.PRNGKey(5), (2, DIMS.com))

    def prior(cfg):
        return InternalModel(cfg, DIMS).apply({"params": variables}, h, x_prev,
                                              method=InternalModel.dynamics_x)

    explicit = split_com_state(prior(dataclasses.replace(CFG, prior_semi_implicit=False)))
    semi = split_com_state(prior(dataclasses.replace(CFG, prior_semi_implicit=True)))
    q0, qd0 = split_com_state(x_prev)[4:]
    for i in (2, 3, 5):  # lin vel, ang vel, joint vel: the same update
        np.testing.assert_allclose(semi[i], explicit[i], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(explicit[4], q0 + CFG.dt * qd0, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(semi[4], q0 + CFG.dt * semi[5], rtol=1e-5, atol=1e-6)
    assert float(jnp.abs(semi[5] - qd0).max()) > 0.1  # the bias changed the joint velocity
