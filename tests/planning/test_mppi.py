"""Constrained MPPI on a toy model with a known optimum.

Toy model (na = nj = 2): y = {q (2,), qd (2,)}; the action is a position target reached in
one step, q' = a (+ noise), qd' = a − q; reward r(y, a) = −|q − t|², value V(y) = −|q − t|²,
x = [0 (12), q, qd]. The return separates over steps, so the unconstrained optimum is a_k = t
for every k; with q_0 ≤ c < t_0 the constrained optimum is a_k = (c, t_1).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from viploco.planning.benchmark import bench_planner
from viploco.planning.constraints import ConstraintLimits, StateLayout
from viploco.planning.model_adapter import internal_model_planner
from viploco.planning.mppi import (
    MatmulPrecision,
    MPPIConfig,
    PlannerModel,
    PlanState,
    _clip,
    _deb_better,
    _feasible,
    _rollout,
    _weighted,
    draw_step_noise,
    evaluate,
    fit_gaussian,
    init_plan_state,
    make_plan_fn,
    plan,
    policy_rollouts,
    select_elites,
    shift_plan,
    trust_region,
    warm_start,
)
from viploco.precision import dot_precisions

TARGET = jnp.array([0.8, -0.5])
INF = float("inf")


def _step(p, y, a, key):
    del p, key
    return dict(q=a, qd=a - y["q"])


def _noisy_step(p, y, a, key):
    return dict(q=a + p["noise"] * jax.random.normal(key, (2,)), qd=a - y["q"])


def _noisy_step_given_noise(p, y, a, noise):
    return dict(q=a + p["noise"] * noise, qd=a - y["q"])


def _cost(p, y):
    return -jnp.sum((y["q"] - p["target"]) ** 2)


def _com(y):
    return jnp.concatenate([jnp.zeros(12), y["q"], y["qd"]])


TOY = PlannerModel(
    step=_step,
    reward=lambda p, y, a: _cost(p, y),
    value=_cost,
    com_state=_com,
    policy=lambda p, y, k: 0.5 * jax.random.normal(k, (2,)),   # a poor, noisy policy
    policy_mean=lambda p, y: 0.25 * (p["target"] - y["q"]),    # a cautious mean policy
    discount=0.99,
)
NOISY = dataclasses.replace(TOY, step=_noisy_step)
# NOISY with its step noise drawn by the planner ahead of the rollouts: the same plans
NOISY_DRAWN = dataclasses.replace(TOY, step=_noisy_step_given_noise,
                                  step_noise=lambda p, k: jax.random.normal(k, (2,)))
PARAMS = dict(target=TARGET, noise=jnp.float32(0.3))
Y0 = dict(q=jnp.zeros(2), qd=jnp.zeros(2))
# Small but converging settings (first action within 0.003 / 0.02 of the optimum on 10 seeds).
CFG = MPPIConfig(horizon=3, iterations=10, num_samples=256, policy_samples=4, num_elites=32,
                 temperature=1.0, init_std_floor=0.5)


def _limits(q_high=(INF, INF), act=2.0) -> ConstraintLimits:
    return ConstraintLimits(
        q_low=jnp.full(2, -INF), q_high=jnp.array(q_high, jnp.float32), qd_max=jnp.full(2, INF),
        lin_vel_max=jnp.full(3, INF), ang_vel_max=jnp.full(3, INF),
        action_low=jnp.full(2, -act), action_high=jnp.full(2, act),
        layout=StateLayout.standard(2))


def _plan(cfg=CFG, limits=None, key=0, state=None, y0=Y0, params=PARAMS):
    state = init_plan_state(cfg, 2) if state is None else state
    fn = make_plan_fn(TOY, _limits() if limits is None else limits, cfg)  # shares jit_plan
    return fn(params, state, y0, jax.random.PRNGKey(key))


# jitted pieces: one compilation each instead of op-by-op dispatch
select = jax.jit(select_elites, static_argnums=(2, 3))
rollout = jax.jit(_rollout, static_argnames=("model", "cfg"))
score = jax.jit(evaluate, static_argnames=("model", "cfg"))


@pytest.fixture(scope="module")
def free_plan():
    return _plan()


# --------------------------------------------------------------------------------------------
# Pieces


def test_select_elites_never_weights_infeasible_when_some_feasible():
    cfg = MPPIConfig(temperature=0.1)
    r = jnp.array([10.0, 5.0, 3.0, 1.0, 8.0])
    v = jnp.array([1.0, 0.0, 0.0, 0.0, 0.5])
    idx, w, n = select(r, v, 4, cfg)
    assert list(np.asarray(idx)) == [1, 2, 3, 4]          # feasible by return, then filler
    expected = np.array([1.0, np.exp(-0.2), np.exp(-0.4), 0.0])
    np.testing.assert_allclose(w, expected / expected.sum(), rtol=1e-6)
    assert int(n) == 3


def test_select_elites_least_violating_when_none_feasible():
    r = jnp.array([10.0, 5.0, 3.0, 1.0])
    v = jnp.array([0.3, 0.1, 2.0, 0.2])
    idx, w, n = select(r, v, 2, MPPIConfig())
    assert list(np.asarray(idx)) == [1, 3] and int(n) == 0
    np.testing.assert_allclose(w, [0.5, 0.5])             # uniform (infeasible_temperature 0)
    _, w2, _ = select(r, v, 2, MPPIConfig(infeasible_temperature=10.0))
    np.testing.assert_allclose(w2, np.array([1.0, np.exp(-1.0)]) / (1 + np.exp(-1.0)), rtol=1e-6)


def test_shift_and_warm_start_hand_values():
    prev = jnp.array([[1.0], [2.0], [3.0]])
    fill = jnp.array([[7.0], [8.0], [9.0]])
    np.testing.assert_allclose(shift_plan(prev, fill, 1), [[2.0], [3.0], [9.0]])
    np.testing.assert_allclose(shift_plan(prev, fill, 2), [[3.0], [8.0], [9.0]])
    cfg = MPPIConfig(horizon=3, temporal_momentum=0.5)
    st = PlanState(mean=prev, std=jnp.full((3, 1), 1.0), has_prev=jnp.array(True))
    mu0, sd0 = warm_start(st, jnp.zeros((3, 1)), jnp.full((3, 1), 0.2), cfg)
    np.testing.assert_allclose(mu0, [[1.0], [1.5], [0.0]])  # 0.5·(2, 3, fill 0) + 0.5·0
    np.testing.assert_allclose(sd0, [[0.6], [0.6], [0.2]])
    mu0, _ = warm_start(st.replace(has_prev=jnp.array(False)), jnp.zeros((3, 1)),
                        jnp.ones((3, 1)), cfg)
    np.testing.assert_allclose(mu0, 0.0)                    # first call: policy only


def test_rollout_return_hand_value():
    cfg = MPPIConfig(horizon=2, discount=0.5)
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    p = dict(target=jnp.zeros(2), noise=jnp.float32(0.0))
    acts = jnp.array([[1.0, 0.0], [2.0, 0.0]])
    lim = _limits(q_high=(1.5, INF))
    ret, viol, xs = rollout(p, Y0, acts, keys, model=TOY, limits=lim, cfg=cfg)
    # r0 = 0 (q0 = 0), r1 = -1 (q1 = 1), V(q2 = 2) = -4: 0 + 0.5·(-1) + 0.25·(-4)
    assert float(ret) == pytest.approx(-1.5)
    assert float(viol) == pytest.approx(0.5)                # q2 = 2 > 1.5
    np.testing.assert_allclose(xs[:, 12], [0.0, 1.0, 2.0])


def test_return_discount_is_the_configs_else_the_models():
    p = dict(target=jnp.zeros(2), noise=jnp.float32(0.0))
    acts = jnp.array([[1.0, 0.0], [2.0, 0.0]])
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    half = dataclasses.replace(TOY, discount=0.5)
    ret, _, _ = rollout(p, Y0, acts, keys, model=half, limits=_limits(),
                        cfg=MPPIConfig(horizon=2))
    assert float(ret) == pytest.approx(-1.5)                # the model's 0.5, as above
    ret, _, _ = rollout(p, Y0, acts, keys, model=half, limits=_limits(),
                        cfg=MPPIConfig(horizon=2, discount=1.0))
    assert float(ret) == pytest.approx(-5.0)                # the config's 1.0: 0 - 1 - 4
    with pytest.raises(ValueError, match="MPPIConfig.discount"):
        rollout(p, Y0, acts, keys, model=dataclasses.replace(TOY, discount=None),
                limits=_limits(), cfg=MPPIConfig(horizon=2))


def test_internal_model_discount_is_on_the_value_heads_time_scale():
    # the value head regresses a λ-return discounted by γ per 50 Hz policy step; a model step
    # is 5 of them, so the planner's γ per model step is γ^5 (not γ)
    pm = internal_model_planner(0.99, 5)
    assert pm.discount == pytest.approx(0.99 ** 5)
    assert internal_model_planner(0.99, 5) is pm            # cached: no recompilation
    with pytest.raises(ValueError, match="model_decimation"):
        internal_model_planner(0.99, 0)


def test_latent_expectation_averages_returns_and_takes_max_violation():
    cfg = MPPIConfig(horizon=2, latent_samples=3)
    p = dict(target=TARGET, noise=jnp.float32(0.3))
    lim = _limits(q_high=(0.5, INF))
    acts = jnp.array([[[0.5, 0.0], [0.0, 0.0]]])
    keys = jax.random.split(jax.random.PRNGKey(1), 6).reshape(3, 2, -1)
    ret, viol, xs = score(p, Y0, acts, keys, model=NOISY, limits=lim, cfg=cfg)
    per = [rollout(p, Y0, acts[0], keys[i], model=NOISY, limits=lim, cfg=cfg) for i in range(3)]
    assert float(ret[0]) == pytest.approx(np.mean([float(q[0]) for q in per]), rel=1e-5)
    assert float(viol[0]) == pytest.approx(max(float(q[1]) for q in per), rel=1e-5)
    assert len({round(float(q[0]), 5) for q in per}) == 3    # the latent paths do differ
    np.testing.assert_allclose(xs[0], np.mean([np.asarray(q[2]) for q in per], 0), rtol=1e-5)


def test_config_validation():
    with pytest.raises(ValueError, match="policy_samples"):
        MPPIConfig(policy_samples=0)
    with pytest.raises(ValueError, match="std_min"):
        MPPIConfig(std_min=3.0)
    with pytest.raises(ValueError, match="init_plan_state"):
        _plan(state=init_plan_state(dataclasses.replace(CFG, horizon=4), 2))


# --------------------------------------------------------------------------------------------
# The planner


def test_converges_to_analytic_optimum(free_plan):
    action, state, info = free_plan
    np.testing.assert_allclose(action, TARGET, atol=0.02)
    assert state.mean.shape == (3, 2) and bool(state.has_prev)
    np.testing.assert_allclose(state.mean, np.broadcast_to(TARGET, (3, 2)), atol=0.1)
    assert info["plan_x"].shape == (4, 16)
    np.testing.assert_allclose(info["plan_x"][0], 0.0)     # x_0 = com_state(y0)
    # beats the policy it was warm-started from
    assert float(info["plan_return"]) > float(info["policy_return_max"])
    for k, v in info.items():
        assert np.all(np.isfinite(np.asarray(v, np.float32))), k


def test_same_key_same_action_other_key_differs(free_plan):
    again, _, _ = _plan()
    np.testing.assert_array_equal(free_plan[0], again)
    other, _, _ = _plan(key=1)
    assert not np.array_equal(free_plan[0], other)


def test_constrained_plan_is_feasible_at_the_bound(free_plan):
    assert float(free_plan[0][0]) > 0.7        # the unconstrained optimum breaks q_0 <= 0.5
    lim = _limits(q_high=(0.5, INF))
    action, _, info = _plan(limits=lim)
    assert bool(info["plan_feasible"]) and float(info["plan_violation"]) == 0.0
    # no infeasible elite ever has weight while some candidate is feasible
    n_it, v_it = np.asarray(info["num_feasible_per_iter"]), info["elite_violation_per_iter"]
    assert n_it.shape == (CFG.iterations,) and np.all(n_it > 0)
    np.testing.assert_array_equal(np.asarray(v_it), 0.0)
    assert bool(info["any_feasible"]) and int(info["num_feasible"]) > 0
    assert np.all(np.asarray(info["plan_x"][:, 12]) <= 0.5)
    np.testing.assert_allclose(action, [0.5, -0.5], atol=0.05)


def test_none_feasible_reports_and_picks_least_violating():
    # q_0 <= -0.5 but |a| <= 0.2 and q' = a: unreachable. Least violating: a_0 = -0.2 at every
    # step, violation 3 · 0.3 = 0.9.
    lim = _limits(q_high=(-0.5, INF), act=0.2)
    action, _, info = _plan(limits=lim)
    assert not bool(info["any_feasible"]) and int(info["num_feasible"]) == 0
    assert float(info["feasible_fraction"]) == 0.0 and not bool(info["plan_feasible"])
    assert float(action[0]) == pytest.approx(-0.2, abs=0.01)
    assert float(info["applied_violation"]) == pytest.approx(0.9, abs=0.01)
    assert float(info["applied_violation"]) <= float(info["plan_violation"]) + 1e-6


def test_no_samples_reduces_to_policy_mean():
    cfg = dataclasses.replace(CFG, num_samples=0, policy_samples=1)
    action, _, _ = _plan(cfg=cfg)
    np.testing.assert_allclose(action, 0.25 * TARGET, rtol=1e-6)
    # also with a previous plan: no temporal blending without samples
    prev = PlanState(mean=jnp.ones((3, 2)), std=jnp.ones((3, 2)), has_prev=jnp.array(True))
    action, _, _ = _plan(cfg=cfg, state=prev)
    np.testing.assert_allclose(action, 0.25 * TARGET, rtol=1e-6)


def test_trust_region_hand_values():
    ref, a = jnp.array([0.0, 0.0]), jnp.array([3.0, 4.0])          # offset norm 5
    tr = jax.jit(trust_region, static_argnames="cfg")
    out, norm, gated = tr(a, ref, jnp.float32(1.0), jnp.float32(1.0), cfg=MPPIConfig())
    np.testing.assert_array_equal(out, a)                             # off: the plan's action
    assert float(norm) == pytest.approx(5.0) and not bool(gated)
    out, _, _ = tr(a, ref, 1.0, 1.0, cfg=MPPIConfig(max_correction=1.0))
    np.testing.assert_allclose(out, [0.6, 0.8], rtol=1e-6)          # scaled onto the ball
    out, _, _ = tr(a, ref, 1.0, 1.0, cfg=MPPIConfig(max_correction=10.0))
    np.testing.assert_allclose(out, a, rtol=1e-6)                    # inside: unchanged
    out, _, _ = tr(a, ref + 1.0, 1.0, 1.0, cfg=MPPIConfig(max_correction=0.0))
    np.testing.assert_array_equal(out, ref + 1.0)                     # r = 0: the policy's
    gate = MPPIConfig(min_relative_gain=0.1)
    # R_π = -2: a 10 % gain needs R >= -1.8
    out, _, gated = tr(a, ref, jnp.float32(-1.9), jnp.float32(-2.0), cfg=gate)
    assert bool(gated)
    np.testing.assert_array_equal(out, ref)
    out, _, gated = tr(a, ref, jnp.float32(-1.7), jnp.float32(-2.0), cfg=gate)
    assert not bool(gated)
    np.testing.assert_allclose(out, a, rtol=1e-6)
    with pytest.raises(ValueError, match="max_correction"):
        MPPIConfig(max_correction=-1.0)
    with pytest.raises(ValueError, match="min_relative_gain"):
        MPPIConfig(min_relative_gain=-0.5)


def test_trust_region_in_the_planner_bounds_the_offset_and_keeps_the_search(free_plan):
    action, state, info = free_plan
    ref = np.asarray(info["policy_mean_first"])
    assert float(info["correction_norm"]) > 0.3                      # the search moved far
    bounded = _plan(cfg=dataclasses.replace(CFG, max_correction=0.1))
    np.testing.assert_allclose(np.linalg.norm(np.asarray(bounded[0]) - ref), 0.1, rtol=1e-4)
    np.testing.assert_allclose(bounded[1].mean, state.mean, rtol=1e-6)  # same plan kept
    # an unreachable gain gates the offset: the policy's first action is applied
    gated = _plan(cfg=dataclasses.replace(CFG, min_relative_gain=1e6))
    assert bool(gated[2]["gated"])
    np.testing.assert_allclose(gated[0], ref, rtol=1e-6)


def test_plan_uses_shifted_previous_plan():
    # α = 1 and β = 1: the mean never moves from μ_0 = shift(prev) with the policy-mean tail.
    # (also runs the latent-expectation option through the whole planner)
    cfg = dataclasses.replace(CFG, num_samples=8, policy_samples=1, temporal_momentum=1.0,
                              iteration_momentum=1.0, latent_samples=2)
    prev_mean = jnp.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]])
    prev = PlanState(mean=prev_mean, std=jnp.full((3, 2), 0.1), has_prev=jnp.array(True))
    action, state, info = _plan(cfg=cfg, state=prev)
    np.testing.assert_allclose(action, [0.3, 0.4], rtol=1e-6)
    # policy-mean rollout: a_0 = q1 = 0.25 t, a_1 = q2 = 0.1875 t, a_2 = 0.25 (t − q2)
    tail = 0.203125 * np.asarray(TARGET)
    np.testing.assert_allclose(state.mean, np.stack([prev_mean[1], prev_mean[2], tail]),
                               rtol=1e-5)
    assert not bool(info["used_fallback"])


def test_vmap_over_robots_matches_single_calls():
    cfg = CFG
    lim = _limits(q_high=(0.6, INF))
    y0s = dict(q=jnp.array([[0.0, 0.0], [0.3, -0.2], [-0.5, 0.1]]), qd=jnp.zeros((3, 2)))
    keys = jax.random.split(jax.random.PRNGKey(3), 3)
    states = jax.tree.map(lambda a: jnp.broadcast_to(a, (3,) + a.shape), init_plan_state(cfg, 2))
    batched = make_plan_fn(TOY, lim, cfg, batched=True)
    a_b, s_b, i_b = batched(PARAMS, states, y0s, keys)
    assert a_b.shape == (3, 2) and s_b.mean.shape == (3, 3, 2) and i_b["plan_x"].shape == (3, 4, 16)
    single = make_plan_fn(TOY, lim, cfg)
    for i in range(3):
        y0 = jax.tree.map(lambda a: a[i], y0s)
        a, s, inf = single(PARAMS, jax.tree.map(lambda a: a[i], states), y0, keys[i])
        np.testing.assert_allclose(a_b[i], a, atol=1e-5)
        np.testing.assert_allclose(s_b.mean[i], s.mean, atol=1e-5)
        np.testing.assert_allclose(i_b["plan_violation"][i], inf["plan_violation"], atol=1e-5)


def test_bench_planner_reports_latency():
    out = bench_planner(TOY, PARAMS, Y0, _limits(), CFG, robots=3, repeats=2)  # reuses vmap jit
    assert out["robots"] == 3 and out["median_ms"] > 0 and out["compile_s"] > 0
    assert out["num_samples"] == CFG.num_samples and out["horizon"] == 3


# --------------------------------------------------------------------------------------------
# Latency restructuring (unrolled scans, iteration 0 scored with the fixed candidates)

ROLLED = dict(unroll_horizon=False, unroll_iterations=False)
UNROLLED = dict(unroll_horizon=True, unroll_iterations=True)


def _reference_plan(params, plan_state, y0, key, model, limits, cfg):
    """The planner before the latency work (M > 0 only): the fixed candidates scored in their
    own rollout before the N-iteration scan, every iteration scoring its own samples."""
    h, na = cfg.horizon, limits.action_low.shape[0]
    k_eval, k_pol, k_iter = jax.random.split(key, 3)
    step_noise = draw_step_noise(params, k_eval, model, (cfg.latent_samples, h))
    score = functools.partial(evaluate, params, y0, step_noise=step_noise, model=model,
                              limits=limits, cfg=cfg)
    pol_actions = policy_rollouts(params, y0, jax.tree.map(lambda n: n[0], step_noise), k_pol,
                                  model, limits, cfg)
    mu_rl = pol_actions.mean(axis=0)
    sd_rl = jnp.clip(pol_actions.std(axis=0), cfg.std_min, cfg.std_max)
    mu0, sd0 = warm_start(plan_state, mu_rl, sd_rl, cfg)
    fixed_a = pol_actions
    if cfg.include_mean_candidates:
        prev = jnp.where(plan_state.has_prev,
                         shift_plan(plan_state.mean, mu_rl, cfg.shift_steps), mu_rl)
        fixed_a = jnp.concatenate([fixed_a, prev[None]], axis=0)
    fixed_r, fixed_v, _ = score(fixed_a)
    n_new = cfg.num_samples + (1 if cfg.include_mean_candidates else 0)
    k = min(cfg.num_elites, n_new + fixed_a.shape[0])

    def iteration(carry, it_key):
        mu, sd, best_a, best_r, best_v = carry
        eps = jax.random.normal(it_key, (cfg.num_samples, h, na), jnp.float32)
        new_a = _clip(mu[None] + sd[None] * eps, limits)
        if cfg.include_mean_candidates:
            new_a = jnp.concatenate([new_a, mu[None]], axis=0)
        new_r, new_v, _ = score(new_a)
        all_a = jnp.concatenate([new_a, fixed_a], axis=0)
        all_r = jnp.concatenate([new_r, fixed_r])
        all_v = jnp.concatenate([new_v, fixed_v])
        idx, w, n_feas = select_elites(all_r, all_v, k, cfg)
        mu_fit, sd_fit = fit_gaussian(all_a, idx, w)
        b = cfg.iteration_momentum
        mu = _clip(b * mu + (1.0 - b) * mu_fit, limits)
        sd = jnp.clip(b * sd + (1.0 - b) * sd_fit, cfg.std_min, cfg.std_max)
        i0 = idx[0]
        better = _deb_better(all_r[i0], all_v[i0], _feasible(all_v[i0], cfg),
                             best_r, best_v, _feasible(best_v, cfg))
        best_a = jnp.where(better, all_a[i0], best_a)
        best_r = jnp.where(better, all_r[i0], best_r)
        best_v = jnp.where(better, all_v[i0], best_v)
        stats = dict(n_feas=n_feas, r_mean=all_r.mean(), r_max=all_r.max(),
                     elite_r=_weighted(w, all_r[idx]), elite_v=_weighted(w, all_v[idx]))
        return (mu, sd, best_a, best_r, best_v), stats

    init = (mu0, sd0, fixed_a[0], jnp.float32(-jnp.inf), jnp.float32(jnp.inf))
    (mu, sd, best_a, best_r, best_v), stats = jax.lax.scan(
        iteration, init, jax.random.split(k_iter, cfg.iterations))
    last = {name: s[-1] for name, s in stats.items()}
    n_cand = n_new + fixed_a.shape[0]
    plan_r, plan_v, plan_x = score(mu[None])
    plan_r, plan_v, plan_x = plan_r[0], plan_v[0], plan_x[0]
    plan_f = _feasible(plan_v, cfg)
    if cfg.fallback_to_best:
        use_best = ~plan_f & _deb_better(best_r, best_v, _feasible(best_v, cfg),
                                         plan_r, plan_v, plan_f)
    else:
        use_best = jnp.array(False)
    action = jnp.where(use_best, best_a[0], mu[0])
    info = dict(
        plan_x=plan_x, plan_return=plan_r, plan_violation=plan_v, plan_feasible=plan_f,
        used_fallback=use_best, applied_return=jnp.where(use_best, best_r, plan_r),
        applied_violation=jnp.where(use_best, best_v, plan_v), num_feasible=last["n_feas"],
        feasible_fraction=last["n_feas"] / n_cand,
        any_feasible=plan_f | _feasible(best_v, cfg), return_mean=last["r_mean"],
        return_max=last["r_max"], elite_return=last["elite_r"],
        elite_violation=last["elite_v"], num_feasible_per_iter=stats["n_feas"],
        elite_violation_per_iter=stats["elite_v"],
        policy_return_mean=fixed_r[:cfg.policy_samples].mean(),
        policy_return_max=fixed_r[:cfg.policy_samples].max(), std_first=sd[0],
        policy_mean_first=mu_rl[0], correction_norm=jnp.linalg.norm(action - mu_rl[0]),
        gated=jnp.array(False))
    return action, PlanState(mean=mu, std=sd, has_prev=jnp.array(True)), info


reference_plan = jax.jit(_reference_plan, static_argnames=("model", "cfg"))
# Small settings for the reference comparisons (3 compilations per case).
SMALL = MPPIConfig(horizon=3, iterations=4, num_samples=64, policy_samples=4, num_elites=16,
                   temperature=1.0, init_std_floor=0.5)
PREV = PlanState(mean=jnp.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]]),
                 std=jnp.full((3, 2), 0.3), has_prev=jnp.array(True))


def _assert_same_plan(got, want, rtol=1e-6, atol=1e-6):
    (a, s, info), (a_ref, s_ref, info_ref) = got, want
    np.testing.assert_allclose(a, a_ref, rtol=rtol, atol=atol)
    np.testing.assert_allclose(s.mean, s_ref.mean, rtol=rtol, atol=atol)
    np.testing.assert_allclose(s.std, s_ref.std, rtol=rtol, atol=atol)
    np.testing.assert_array_equal(s.has_prev, s_ref.has_prev)
    assert set(info) == set(info_ref)
    for name, v in info.items():
        v, v_ref = np.asarray(v), np.asarray(info_ref[name])
        assert v.shape == v_ref.shape and v.dtype == v_ref.dtype, name
        if v.dtype.kind in "biu":                           # counts, flags: exactly equal
            np.testing.assert_array_equal(v, v_ref, err_msg=name)
        else:
            np.testing.assert_allclose(v, v_ref, rtol=rtol, atol=atol, err_msg=name)


# Test-only XLA option (as in tests/model/conftest.py): no LLVM optimisation, a third less
# CPU compile time for programs that run in milliseconds anyway.
FAST_COMPILE = {"xla_backend_optimization_level": 0}


def _batched(fn, cfg, model=TOY):
    """``fn`` (the planner or the reference) jitted and vmapped over (state, limits, key)."""
    one = lambda s, lim, k: fn(PARAMS, s, Y0, k, model, lim, cfg)
    return jax.jit(jax.vmap(one), compiler_options=FAST_COMPILE)


@pytest.fixture(scope="module")
def small_cases():
    """SMALL from three (state, limits, key) cases: free; constrained (q_0 <= 0.5) from a
    previous plan; nothing feasible (as in test_none_feasible_reports_and_picks_least_violating)
    from a previous plan. Plans of the reference, the rolled and the unrolled planner."""
    cases = [(init_plan_state(SMALL, 2), _limits()), (PREV, _limits(q_high=(0.5, INF))),
             (PREV, _limits(q_high=(-0.5, INF), act=0.2))]
    states, lims = jax.tree.map(lambda *a: jnp.stack(a), *cases)
    args = (states, lims, jax.random.split(jax.random.PRNGKey(5), len(cases)))
    rolled = dataclasses.replace(SMALL, **ROLLED)
    return dict(reference=_batched(_reference_plan, rolled)(*args),
                rolled=_batched(plan, rolled)(*args),
                unrolled=_batched(plan, dataclasses.replace(SMALL, **UNROLLED))(*args),
                scored_after=_batched(plan, dataclasses.replace(
                    rolled, score_after_rollout=True), NOISY)(*args),
                rolled_noisy=_batched(plan, rolled, NOISY)(*args),
                drawn_noisy=_batched(plan, rolled, NOISY_DRAWN)(*args))


def test_unroll_options_do_not_change_the_plan(small_cases):
    assert not (SMALL.unroll_horizon or SMALL.unroll_iterations)    # the defaults: rolled
    _assert_same_plan(small_cases["unrolled"], small_cases["rolled"], 1e-5, 1e-5)


def test_scoring_after_the_rollout_does_not_change_the_plan(small_cases):
    """Rewards and violations of the stacked states, summed in the sequential order: the same
    plans as scoring inside the chain (noisy latents, so the step keys matter too)."""
    assert not SMALL.score_after_rollout
    _assert_same_plan(small_cases["scored_after"], small_cases["rolled_noisy"], 1e-6, 1e-6)


def test_step_noise_drawn_ahead_does_not_change_the_plan(small_cases):
    """A model whose step draws its own noise from the step key and the same model with that
    noise drawn for the whole call by ``draw_step_noise``: the same plans."""
    _assert_same_plan(small_cases["drawn_noisy"], small_cases["rolled_noisy"], 1e-6, 1e-6)
    # not trivially: the noisy latents change the plan
    assert not np.allclose(small_cases["rolled_noisy"][0], small_cases["rolled"][0])


def test_draw_step_noise_shapes_and_default_keys():
    key = jax.random.PRNGKey(4)
    keys = draw_step_noise(PARAMS, key, TOY, (3, 2))          # default: the keys themselves
    np.testing.assert_array_equal(keys, jax.random.split(key, 6).reshape(3, 2, -1))
    noise = draw_step_noise(PARAMS, key, NOISY_DRAWN, (3, 2))
    assert noise.shape == (3, 2, 2)
    np.testing.assert_array_equal(noise[1, 0], jax.random.normal(keys[1, 0], (2,)))


def test_plan_matches_reference_implementation(small_cases):
    want = small_cases["reference"]
    np.testing.assert_array_equal(want[2]["any_feasible"], [True, True, False])
    # the same program up to the batching of iteration 0 with the fixed candidates
    _assert_same_plan(small_cases["rolled"], want)
    _assert_same_plan(small_cases["unrolled"], want, 1e-5, 1e-5)


def test_plan_matches_reference_noisy_latents_no_mean_candidates_one_iteration():
    # (rolled: cheaper to compile; the empty scan over iterations 1.. and the split of the
    # batched scores without the mean candidates are what is checked here)
    cfg = dataclasses.replace(SMALL, iterations=1, latent_samples=2, include_mean_candidates=False,
                              **ROLLED)
    states, lims = jax.tree.map(lambda *a: jnp.stack(a), (PREV, _limits()),
                                (init_plan_state(SMALL, 2), _limits(q_high=(0.5, INF))))
    args = (states, lims, jax.random.split(jax.random.PRNGKey(6), 2))
    want = _batched(_reference_plan, cfg, NOISY)(*args)
    _assert_same_plan(_batched(plan, cfg, NOISY)(*args), want)


def _rolled_loops(jaxpr) -> list[tuple[str, int]]:
    """(primitive, trip count) of the loops in ``jaxpr`` (recursively) that lower to a while
    loop of more than one trip."""
    out = []
    for eqn in jaxpr.eqns:
        if eqn.primitive.name == "while":
            out.append(("while", -1))
        elif eqn.primitive.name == "scan" and eqn.params["unroll"] < eqn.params["length"]:
            out.append(("scan", eqn.params["length"]))
        for v in eqn.params.values():
            for sub in v if isinstance(v, tuple) else (v,):
                if hasattr(sub, "eqns"):                  # (Closed)Jaxpr: cond, pjit, scan
                    out += _rolled_loops(getattr(sub, "jaxpr", sub))
    return out


def test_unrolled_planner_has_no_rolled_loops():
    # Checked on the jaxpr: on CPU the threefry PRNG lowers to a rolled loop of its own (on
    # GPU it is one kernel).
    cfg = dataclasses.replace(SMALL, iterations=5, **UNROLLED)     # N - 1 = 4 != H = 3
    args = (PARAMS, init_plan_state(cfg, 2), Y0, jax.random.PRNGKey(0), TOY, _limits())

    def jaxpr(fn, cfg):
        return jax.make_jaxpr(fn, static_argnums=(4, 6))(*args, cfg).jaxpr

    assert _rolled_loops(jaxpr(plan, cfg)) == []
    rolled = dataclasses.replace(cfg, **ROLLED)
    # H-step scans: the policy trajectories (the mean one with the sampled ones: one scan),
    # iteration 0 with the fixed candidates, one inside the scan over the N - 1 further
    # iterations, final mean. The reference scores the fixed candidates alone, then runs all
    # N iterations in the scan: one H-step rollout more.
    h, n = cfg.horizon, cfg.iterations
    assert sorted(_rolled_loops(jaxpr(plan, rolled))) == [("scan", h)] * 4 + [("scan", n - 1)]
    assert sorted(_rolled_loops(jaxpr(_reference_plan, rolled))) == (
        [("scan", h)] * 4 + [("scan", n)])


def test_matmul_precision_reaches_every_product_of_the_plan():
    """With ``matmul_precision`` set, every matrix product traced inside the plan (here the
    toy reward's) carries that dot algorithm; the default leaves them to the backend."""
    mat = dataclasses.replace(
        TOY, reward=lambda p, y, a: -jnp.sum((jnp.eye(2) @ y["q"] - p["target"]) ** 2))
    args = (PARAMS, init_plan_state(SMALL, 2), Y0, jax.random.PRNGKey(0), mat, _limits())

    def precisions(cfg):
        return dot_precisions(jax.make_jaxpr(plan, static_argnums=(4, 6))(*args, cfg).jaxpr)

    default = precisions(SMALL)
    assert default and all(p is None for p in default)
    f32 = precisions(dataclasses.replace(SMALL, matmul_precision=MatmulPrecision.F32))
    assert len(f32) == len(default)
    assert {str(p) for p in f32} == {"F32_F32_F32"}
    assert MPPIConfig(matmul_precision="f32").matmul_precision is MatmulPrecision.F32
    with pytest.raises(ValueError, match="matmul_precision"):
        MPPIConfig(matmul_precision="fp8")


@pytest.mark.parametrize("include_mean", [True, False])
def test_policy_rollouts_in_one_scan_equal_one_rollout_per_trajectory(include_mean):
    """The warm start runs every policy trajectory in one scan; each equals a closed-loop
    rollout of that trajectory alone (the mean policy for the first when
    ``include_policy_mean``, the sampled policy with its own keys otherwise)."""
    cfg = dataclasses.replace(CFG, policy_samples=3, include_policy_mean=include_mean)
    limits, key = _limits(act=0.4), jax.random.PRNGKey(5)
    noise = draw_step_noise(PARAMS, jax.random.PRNGKey(6), NOISY_DRAWN, (cfg.horizon,))
    acts = policy_rollouts(PARAMS, Y0, noise, key, NOISY_DRAWN, limits, cfg)
    keys = jax.random.split(key, cfg.policy_samples * cfg.horizon).reshape(
        cfg.policy_samples, cfg.horizon, -1)
    for i in range(cfg.policy_samples):
        y = Y0
        for t in range(cfg.horizon):
            if include_mean and i == 0:
                a = NOISY_DRAWN.policy_mean(PARAMS, y)
            else:
                a = NOISY_DRAWN.policy(PARAMS, y, keys[i, t])
            a = jnp.clip(a, -0.4, 0.4)
            np.testing.assert_array_equal(acts[i, t], a)
            y = NOISY_DRAWN.step(PARAMS, y, a, noise[t])
    assert float(jnp.std(acts[:, 1])) > 0.0          # the trajectories differ
