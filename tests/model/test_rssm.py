"""Forward API: shapes, anchor convention, reset masking, determinism, imagination."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from viploco.model import (
    GRAVITY,
    ChainParamGrads,
    ChainRemat,
    InternalModelConfig,
    ModelState,
    imagine_step_from_noise,
    imagine_step_with_logp,
    initial_state,
    observe_sequence,
    observe_step,
    physical_params,
    prior_noise,
)


@pytest.fixture(scope="module")
def out(params, forward, make_inputs):
    return forward(params, **make_inputs(jax.random.PRNGKey(1)), key=jax.random.PRNGKey(2))


def _assert_state(s: ModelState, lead: tuple[int, ...], cfg, dims) -> None:
    assert s.h.shape == lead + (cfg.deter,)
    assert s.z.shape == lead + (cfg.stoch_flat,)
    assert s.x.shape == lead + (dims.com,)
    for leaf in jax.tree.leaves(s):
        assert np.isfinite(np.asarray(leaf)).all()


def test_shapes_of_every_output(out, cfg, dims, batch_size) -> None:
    B = batch_size
    F = cfg.deter + cfg.stoch_flat + dims.com
    for name in ("post", "prior", "next", "post_aug", "initial"):
        _assert_state(out[name], (B,), cfg, dims)
    assert out["stats"].post_logp.shape == (B, cfg.stoch, cfg.classes)
    assert out["stats"].prior_logp.shape == (B, cfg.stoch, cfg.classes)
    assert out["feature"].shape == (B, F)
    assert out["action"].shape == (B, dims.action)
    assert out["action_logp"].shape == (B,)
    for name in ("reward_mean", "reward_std", "value_mean", "value_std"):
        assert out[name].shape == (B,)
    assert out["X"].shape == (B, cfg.imag_horizon, dims.com)
    for leaf in jax.tree.leaves(out):
        assert np.isfinite(np.asarray(leaf)).all()


def test_head_std_bounds(out, cfg) -> None:
    for name in ("policy_std", "reward_std", "value_std"):
        s = np.asarray(out[name])
        assert (s >= cfg.head_std_min - 1e-6).all() and (s <= cfg.head_std_max + 1e-6).all()


def test_latent_samples_are_one_hot(out, cfg, batch_size) -> None:
    B = batch_size
    for name in ("post", "prior", "next", "initial"):
        groups = np.asarray(out[name].z).reshape(B, cfg.stoch, cfg.classes)
        np.testing.assert_allclose(groups.sum(-1), 1.0, atol=1e-6)
        np.testing.assert_allclose(groups.max(-1), 1.0, atol=1e-6)


def test_posterior_xy_is_zero_and_imagination_starts_there(out) -> None:
    np.testing.assert_array_equal(out["post"].x[:, :2], 0.0)
    np.testing.assert_array_equal(out["X"][:, 0, :2], 0.0)
    # X[0] is the posterior of the observe step with the applied action (Alg. 1, k = 0)
    for a, b in zip(jax.tree.leaves(out["post_aug"]), jax.tree.leaves(out["post"])):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(out["X"][:, 0], out["post_aug"].x, rtol=1e-6, atol=1e-6)
    # later x's come from the prior: xy move away from the anchor
    assert np.abs(np.asarray(out["X"][:, 1:, :2])).sum() > 0


def test_posterior_and_prior_share_h(out) -> None:
    np.testing.assert_array_equal(out["post"].h, out["prior"].h)


def test_untrained_prior_is_kinematic_extrapolation(params, out, make_inputs, cfg, dims) -> None:
    """At init d^x outputs force = m|g| (gravity compensated), zero torque and dq̇."""
    prev = make_inputs(jax.random.PRNGKey(1))["prev_state"].x
    mass, inertia = physical_params(params)
    np.testing.assert_allclose([mass, *inertia], 1.0, rtol=1e-6)
    nj, dt, x = dims.joints, cfg.dt, np.asarray(out["prior"].x)
    np.testing.assert_allclose(x[:, 0:3], prev[:, 0:3] + dt * prev[:, 6:9], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(x[:, 6:9], prev[:, 6:9], rtol=1e-5, atol=1e-6)
    w = prev[:, 9:12]
    np.testing.assert_allclose(x[:, 9:12], w, rtol=1e-5, atol=1e-6)  # I = 1: no gyroscopic term
    np.testing.assert_allclose(x[:, 12:12 + nj], prev[:, 12:12 + nj] + dt * prev[:, 12 + nj:],
                               rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(x[:, 12 + nj:], prev[:, 12 + nj:], rtol=1e-5, atol=1e-6)
    # first imagined prior step of Alg. 1 extrapolates the posterior the same way
    post, xs = np.asarray(out["post_aug"].x), np.asarray(out["X"])
    np.testing.assert_allclose(xs[:, 1, 0:3], post[:, 0:3] + dt * post[:, 6:9], rtol=1e-5,
                               atol=1e-6)
    assert GRAVITY[2] < 0


def test_reset_masking(params, forward, make_inputs, batch_size) -> None:
    """is_first replaces the previous state by the initial one and the action by zeros."""
    key, B = jax.random.PRNGKey(5), batch_size
    inp = make_inputs(jax.random.PRNGKey(3), is_first=[True] + [False] * (B - 1))
    reset = forward(params, **inp, key=key)
    clean = dict(inp, prev_state=reset["initial"], prev_action=jnp.zeros_like(inp["prev_action"]),
                 is_first=jnp.zeros((B,), bool))
    ref = forward(params, **clean, key=key)
    np.testing.assert_allclose(reset["post"].h[0], ref["post"].h[0], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(reset["prior"].x[0], ref["prior"].x[0], rtol=1e-6, atol=1e-6)
    # the other envs kept their own (random) previous state
    assert np.abs(np.asarray(reset["post"].h[1:] - ref["post"].h[1:])).max() > 1e-3
    # the learned initial h is tanh(0) = 0 at init, and x0 = 0
    np.testing.assert_array_equal(reset["initial"].h, 0.0)
    np.testing.assert_array_equal(reset["initial"].x, 0.0)


def test_determinism_per_key(params, forward, out, make_inputs) -> None:
    inp = make_inputs(jax.random.PRNGKey(1))
    same = forward(params, **inp, key=jax.random.PRNGKey(2))
    for a, b in zip(jax.tree.leaves(out), jax.tree.leaves(same)):
        np.testing.assert_array_equal(a, b)
    other = forward(params, **inp, key=jax.random.PRNGKey(3))
    assert not np.array_equal(out["post"].z, other["post"].z)
    # deterministic parts do not depend on the key
    np.testing.assert_array_equal(out["post"].h, other["post"].h)
    np.testing.assert_array_equal(out["post"].x, other["post"].x)


def test_imagination_samples_depend_on_key(train_run, forward, make_inputs) -> None:
    """After training, d^x depends on h (zero-initialised output layer at init), so the
    sampled latents and policy actions change the imagined x's."""
    params = train_run["params"]
    inp = make_inputs(jax.random.PRNGKey(1))
    a = forward(params, **inp, key=jax.random.PRNGKey(2))
    b = forward(params, **inp, key=jax.random.PRNGKey(3))
    np.testing.assert_array_equal(a["X"][:, 0], a["post_aug"].x)
    assert not np.allclose(a["X"][:, 1:], b["X"][:, 1:])


def test_imagine_step_from_noise_matches_the_key(params, make_inputs, cfg, dims) -> None:
    """``imagine_step`` with a key == ``imagine_step_from_noise`` with ``prior_noise`` of that
    key, and the latent is jax.random.categorical's draw from the prior for that key."""
    inp = make_inputs(jax.random.PRNGKey(4))
    state, action, key = inp["prev_state"], inp["prev_action"], jax.random.PRNGKey(5)
    b = action.shape[0]

    @jax.jit
    def both(p):
        y_key, logp = imagine_step_with_logp(p, state, action, key)
        y_noise = imagine_step_from_noise(p, state, action, prior_noise(p, key, (b,)))
        return y_key, y_noise, logp

    y_key, y_noise, logp = both(params)
    assert prior_noise(params, key, (b,)).shape == (b, cfg.stoch, cfg.classes)
    for a, c in zip(jax.tree.leaves(y_key), jax.tree.leaves(y_noise)):
        np.testing.assert_array_equal(a, c)
    idx = np.argmax(np.asarray(y_key.z).reshape(b, cfg.stoch, cfg.classes), -1)
    np.testing.assert_array_equal(idx, jax.random.categorical(key, logp))


def test_observe_sequence_equals_a_loop_of_observe_steps(params, batch) -> None:
    """The sequence computes the prior's heads after its scan, on all (T, B) at once; it
    must give what observe_step gives step by step (same keys, a reset at t = 3 in env 1):
    posterior, prior (h, z sample, Euler-integrated x) and both log-probs."""
    t_len, b = batch.is_first.shape
    prev_action = jnp.concatenate([jnp.zeros_like(batch.action[:1]), batch.action[:-1]], 0)
    key = jax.random.PRNGKey(7)

    @jax.jit
    def both(p):
        seq = observe_sequence(p, prev_action, batch.proprio, batch.depth, batch.is_first, key)
        state, steps = initial_state(p, b), []
        for t, k in enumerate(jax.random.split(key, t_len)):
            first = batch.is_first[t] | (t == 0)
            post, prior, stats = observe_step(p, state, prev_action[t], batch.proprio[t],
                                              batch.depth[t], first, k)
            steps.append((post, prior, stats))
            state = post
        return seq, jax.tree.map(lambda *a: jnp.stack(a), *steps)

    seq, loop = both(params)
    assert bool(batch.is_first[3, 1]) and not bool(batch.is_first[3, 0])
    names = ["post", "prior", "stats"]
    for name, a, c in zip(names, seq, loop):
        for leaf_a, leaf_c in zip(jax.tree.leaves(a), jax.tree.leaves(c)):
            assert leaf_a.shape == leaf_c.shape, name
            np.testing.assert_allclose(leaf_a, leaf_c, rtol=1e-5, atol=1e-5, err_msg=name)
    # the prior's x is an Euler step from the previous posterior x (and from the reset state
    # where an episode starts), not from the posterior at the same t
    assert not np.allclose(seq[1].x[1:], seq[0].x[1:])


def test_chain_remat_changes_neither_values_nor_gradients(params, batch) -> None:
    """``cfg.chain_remat`` only moves work between the forward and backward chains: the
    sequence's outputs and the gradient of a loss through the whole chain are the same with
    every setting (to float32 rounding: the recomputed step may fuse differently)."""
    grad = _chain_loss_grad(params, batch)
    ref_v, ref_g = grad(params.variables, (("chain_remat", ChainRemat.NONE),))
    for remat in (ChainRemat.DOTS, ChainRemat.NOTHING):
        v, g = grad(params.variables, (("chain_remat", remat),))
        np.testing.assert_allclose(v, ref_v, rtol=1e-5, err_msg=remat.value)
        for a, b in zip(jax.tree.leaves(g), jax.tree.leaves(ref_g)):
            np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5, err_msg=remat.value)
    with pytest.raises(ValueError, match="chain_remat='all' is unknown"):
        InternalModelConfig(chain_remat="all")


def _chain_loss_grad(params, batch):
    """jit(value_and_grad) of a loss through the whole posterior chain, with the model
    config's fields replaced by the static ``changes`` ((name, value) pairs)."""
    prev_action = jnp.concatenate([jnp.zeros_like(batch.action[:1]), batch.action[:-1]], 0)
    key = jax.random.PRNGKey(3)

    def loss(variables, changes):
        p = params.replace(variables=variables,
                           cfg=dataclasses.replace(params.cfg, **dict(changes)))
        post, prior, stats = observe_sequence(p, prev_action, batch.proprio, batch.depth,
                                              batch.is_first, key)
        return (jnp.sum(post.h ** 2) + jnp.sum(post.x * prior.x)
                + jnp.sum(stats.post_logp * jnp.exp(stats.prior_logp)))

    return jax.jit(jax.value_and_grad(loss), static_argnums=1)


def test_chain_unroll_changes_neither_values_nor_gradients(params, batch) -> None:
    """``cfg.chain_unroll`` (time steps per loop iteration of the chain) computes the same
    sequence outputs and loss gradient as one step per iteration (to float32 rounding),
    also when it does not divide T; a non-positive unroll is refused."""
    grad = _chain_loss_grad(params, batch)
    ref_v, ref_g = grad(params.variables, (("chain_unroll", 1),))
    assert params.cfg.chain_unroll == 4  # the default
    for unroll in (4, 3):
        v, g = grad(params.variables, (("chain_unroll", unroll),))
        np.testing.assert_allclose(v, ref_v, rtol=1e-5)
        leaves = jax.tree_util.tree_flatten_with_path(g)[0]
        for (path, a), b in zip(leaves, jax.tree.leaves(ref_g)):
            np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5,
                                       err_msg=f"unroll {unroll} {jax.tree_util.keystr(path)}")
    with pytest.raises(ValueError, match="chain_unroll must be >= 1"):
        InternalModelConfig(chain_unroll=0)


def test_batched_chain_param_grads_equal_autodiff(params, batch) -> None:
    """``ChainParamGrads.BATCHED`` (the chain's parameter gradient as one product over all
    steps after the backward chain) gives the same outputs and loss gradient as autodiff's
    in-chain form, for every remat setting and an unroll that does not divide T; every
    leaf that the chain uses has a non-zero gradient (a dropped term would show)."""
    grad = _chain_loss_grad(params, batch)
    ref_v, ref_g = grad(params.variables, (("chain_param_grads", ChainParamGrads.IN_CHAIN),))
    assert params.cfg.chain_param_grads is ChainParamGrads.BATCHED  # the default
    for remat, unroll in ((ChainRemat.DOTS, 4), (ChainRemat.NONE, 3), (ChainRemat.NOTHING, 1)):
        changes = (("chain_param_grads", ChainParamGrads.BATCHED), ("chain_remat", remat),
                   ("chain_unroll", unroll))
        v, g = grad(params.variables, changes)
        np.testing.assert_allclose(v, ref_v, rtol=1e-6)
        leaves = jax.tree_util.tree_flatten_with_path(g)[0]
        for (path, a), b in zip(leaves, jax.tree.leaves(ref_g)):
            np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5,
                                       err_msg=f"{remat.value} {jax.tree_util.keystr(path)}")
    for name in ("gru", "gru_in", "post_net", "post_out", "estimator_net", "estimator_out"):
        for leaf in jax.tree.leaves(ref_g[name]):
            assert float(jnp.max(jnp.abs(leaf))) > 0.0, name
    with pytest.raises(ValueError, match="chain_param_grads='later' is unknown"):
        InternalModelConfig(chain_param_grads="later")


def test_init_params_deterministic_per_key(params, cfg, dims) -> None:
    from viploco.model import init_params

    same = init_params(jax.random.PRNGKey(0), cfg, dims)  # cached compile of the fixture's
    other = init_params(jax.random.PRNGKey(1), cfg, dims)
    for a, b in zip(jax.tree.leaves(params), jax.tree.leaves(same)):
        np.testing.assert_array_equal(a, b)
    kernel = params.variables["post_out"]["kernel"]
    assert not np.array_equal(kernel, other.variables["post_out"]["kernel"])
    assert 0.05 < float(np.std(kernel)) < 1.0  # lecun-normal scale, not all zeros


def test_networks_do_not_read_the_anchored_entries(train_run, make_inputs, dims) -> None:
    """Base xy, yaw (heading frame) and the angle of an unbounded joint are anchor-relative
    (``viploco.model.frames``): shifting them changes no network output (GRU, d^x, heads,
    latent), the prior carries the shift through unchanged, and the posterior sets them to
    0. The base height is not anchored and does reach the GRU."""
    import dataclasses

    from viploco.model import policy, reward, value

    p = train_run["params"]
    p = p.replace(dims=dataclasses.replace(p.dims, unbounded_joints=(1,)))
    inp = make_inputs(jax.random.PRNGKey(8))
    state, action = inp["prev_state"], inp["prev_action"]
    anchored = [0, 1, 5, 12 + 1]
    shift = np.zeros(dims.com, np.float32)
    shift[anchored] = [3.0, -2.0, 1.5, 40.0]
    noise = prior_noise(p, jax.random.PRNGKey(9), (action.shape[0],))

    @jax.jit
    def outputs(s):
        return (imagine_step_from_noise(p, s, action, noise), reward(p, s, action).mean(),
                value(p, s).mean(), policy(p, s).mean())

    a, b = outputs(state), outputs(state.replace(x=state.x + shift))
    np.testing.assert_array_equal(a[0].h, b[0].h)
    np.testing.assert_array_equal(a[0].z, b[0].z)
    np.testing.assert_allclose(np.asarray(b[0].x - a[0].x), np.broadcast_to(shift, a[0].x.shape),
                               atol=1e-4)
    for u, v in zip(a[1:], b[1:]):
        np.testing.assert_array_equal(u, v)
    taller = outputs(state.replace(x=state.x.at[:, 2].add(1.0)))
    assert np.abs(np.asarray(taller[0].h - a[0].h)).max() > 1e-4
    post, _, _ = observe_step(p, **inp, key=jax.random.PRNGKey(10))
    np.testing.assert_array_equal(np.asarray(post.x)[:, anchored], 0.0)
    assert np.abs(np.asarray(post.x)[:, 2:5]).min() > 0  # the rest is estimated


def test_networks_read_anchored_restores_the_old_inputs(params, make_inputs, cfg) -> None:
    """``networks_read_anchored`` (bundles trained before 2026-12-18) feeds the anchored
    entries to the networks again: shifting the base xy then changes the GRU state."""
    import dataclasses

    old = params.replace(cfg=dataclasses.replace(cfg, networks_read_anchored=True))
    inp = make_inputs(jax.random.PRNGKey(8))
    state, action = inp["prev_state"], inp["prev_action"]
    noise = prior_noise(old, jax.random.PRNGKey(9), (action.shape[0],))
    step = jax.jit(lambda s: imagine_step_from_noise(old, s, action, noise).h)
    moved = state.replace(x=state.x.at[:, 0].add(3.0))
    assert np.abs(np.asarray(step(moved) - step(state))).max() > 1e-4
