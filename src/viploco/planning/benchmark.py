"""Planner latency benchmark: jit once, then time ``repeats`` calls (block_until_ready).

``python -m viploco.planning.benchmark`` times the planner on a synthetic model of the
internal model's size (GRU 512 + 32×32 latent + MLP heads, random weights) so latency can be
read before the real model exists; the lead wires the real model in through
:func:`bench_planner`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from viploco.planning.constraints import ConstraintLimits, make_limits
from viploco.planning.mppi import MPPIConfig, PlannerModel, init_plan_state, make_plan_fn


def bench_planner(model: PlannerModel, params: Any, y0: Any, limits: ConstraintLimits,
                  cfg: MPPIConfig, robots: int = 1, repeats: int = 20,
                  seed: int = 0) -> dict[str, Any]:
    """Median latency of one planner call for ``robots`` robots (vmapped when > 1).

    Args:
      model, params, limits, cfg: as for :func:`viploco.planning.mppi.plan`.
      y0: one robot's (unbatched) model state; it is tiled over the robots.
      robots: batch size B (>= 1).
      repeats: timed calls after the compiling one (>= 1).
    Returns:
      dict with ``median_ms``, ``min_ms``, ``p90_ms`` (per call, all robots), ``compile_s``
      (first call, compile included), ``robots``, ``repeats``, ``backend``, ``device`` and
      the planner sizes (H, N, M, M_π, K, latent samples).
    """
    if robots < 1 or repeats < 1:
        raise ValueError(f"robots and repeats must be >= 1, got {robots}, {repeats}.")
    na = limits.action_low.shape[0]
    state = init_plan_state(cfg, na)
    # one key per call (the compiling one first), split per robot when batched: handing out
    # `key` itself or fold_in(key, i) would repeat the compiling call's sub-keys
    call_keys = jax.random.split(jax.random.PRNGKey(seed), repeats + 1)
    batched = robots > 1
    if batched:
        tile = lambda a: jnp.broadcast_to(a, (robots,) + jnp.shape(a))
        y0 = jax.tree.map(tile, y0)
        state = jax.tree.map(tile, state)
    keys_of = (lambda k: jax.random.split(k, robots)) if batched else (lambda k: k)
    keys = keys_of(call_keys[0])
    fn = make_plan_fn(model, limits, cfg, batched=batched)

    t0 = time.perf_counter()
    action, state, _ = fn(params, state, y0, keys)
    jax.block_until_ready((action, state))
    compile_s = time.perf_counter() - t0

    times = []
    for i in range(repeats):
        keys = keys_of(call_keys[i + 1])
        t0 = time.perf_counter()
        action, state, info = fn(params, state, y0, keys)
        jax.block_until_ready((action, state, info))
        times.append((time.perf_counter() - t0) * 1e3)
    times_np = np.asarray(times)
    dev = jax.devices()[0]
    return dict(
        median_ms=float(statistics.median(times)), min_ms=float(times_np.min()),
        p90_ms=float(np.percentile(times_np, 90)), compile_s=compile_s, robots=robots,
        repeats=repeats, backend=jax.default_backend(), device=dev.device_kind,
        horizon=cfg.horizon, iterations=cfg.iterations, num_samples=cfg.num_samples,
        policy_samples=cfg.policy_samples, num_elites=cfg.num_elites,
        latent_samples=cfg.latent_samples)


# --------------------------------------------------------------------------------------------
# Synthetic model of the internal model's size (for latency only; random weights)


def _dense(key: jax.Array, n_in: int, n_out: int) -> dict[str, jax.Array]:
    return dict(w=jax.random.normal(key, (n_in, n_out)) / np.sqrt(n_in), b=jnp.zeros(n_out))


def _mlp(params: list[dict[str, jax.Array]], x: jax.Array) -> jax.Array:
    for i, p in enumerate(params):
        x = x @ p["w"] + p["b"]
        if i < len(params) - 1:
            x = jax.nn.silu(x)
    return x


def synthetic_model(num_joints: int = 12, num_actions: int = 12, hidden: int = 512,
                    stoch: int = 32, classes: int = 32, units: int = 512,
                    seed: int = 0) -> tuple[PlannerModel, Any, Any]:
    """(model, params, y0) shaped like the RSSM: GRU ``hidden``, ``stoch``×``classes`` latent,
    2-layer heads of ``units``; x is the 12 + 2·nj CoM state integrated with Euler steps."""
    dx = 12 + 2 * num_joints
    dz = stoch * classes
    feat = hidden + dz + dx
    ks = iter(jax.random.split(jax.random.PRNGKey(seed), 16))
    mlp = lambda sizes: [_dense(next(ks), a, b) for a, b in zip(sizes[:-1], sizes[1:])]  # noqa
    params = dict(
        gru_in=mlp([dz + dx + num_actions, units]),
        gru=_dense(next(ks), units + hidden, 3 * hidden),
        prior=mlp([hidden, units, dz]),
        dx=mlp([hidden + dx + num_actions, units, dx]),
        reward=mlp([feat + num_actions, units, units, 1]),
        value=mlp([feat, units, units, 1]),
        actor=mlp([hidden + dx, 256, 128, 64, num_actions]),
    )

    def features(y):
        return jnp.concatenate([y["h"], y["z"], y["x"]])

    def step(p, y, a, key):
        inp = _mlp(p["gru_in"], jnp.concatenate([y["z"], y["x"], a]))
        g = jnp.concatenate([jax.nn.silu(inp), y["h"]]) @ p["gru"]["w"] + p["gru"]["b"]
        r, c, u = jnp.split(g, 3)
        r, u = jax.nn.sigmoid(r), jax.nn.sigmoid(u - 1.0)
        h = u * jnp.tanh(r * c) + (1 - u) * y["h"]
        logits = _mlp(p["prior"], h).reshape(stoch, classes)
        z = jax.nn.one_hot(jax.random.categorical(key, logits), classes).reshape(-1)
        x = y["x"] + 0.1 * jnp.tanh(_mlp(p["dx"], jnp.concatenate([h, y["x"], a])))
        return dict(h=h, z=z, x=x)

    model = PlannerModel(
        step=step,
        reward=lambda p, y, a: _mlp(p["reward"], jnp.concatenate([features(y), a]))[0],
        value=lambda p, y: _mlp(p["value"], features(y))[0],
        com_state=lambda y: y["x"],
        policy=lambda p, y, k: jnp.tanh(_mlp(p["actor"], jnp.concatenate([y["h"], y["x"]])))
        + 0.3 * jax.random.normal(k, (num_actions,)),
        policy_mean=lambda p, y: jnp.tanh(_mlp(p["actor"], jnp.concatenate([y["h"], y["x"]]))),
        discount=0.95,
    )
    y0 = dict(h=jnp.zeros(hidden), z=jnp.zeros(dz), x=jnp.zeros(dx))
    return model, params, y0


def synthetic_limits(num_joints: int = 12, num_actions: int = 12) -> ConstraintLimits:
    """Symmetric ±1 rad joint ranges, 20 rad/s, actions in [−1, 1] (latency only)."""
    q_range = np.stack([-np.ones(num_joints), np.ones(num_joints)], axis=1)
    return make_limits(q_range, 20.0 * np.ones(num_joints), -1.0, 1.0, num_actions)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[1])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--num-samples", type=int, default=MPPIConfig.num_samples)
    ap.add_argument("--iterations", type=int, default=MPPIConfig.iterations)
    ap.add_argument("--latent-samples", type=int, default=MPPIConfig.latent_samples)
    args = ap.parse_args()
    cfg = dataclasses.replace(MPPIConfig(), num_samples=args.num_samples,
                              iterations=args.iterations, latent_samples=args.latent_samples)
    model, params, y0 = synthetic_model()
    limits = synthetic_limits()
    for b in args.robots:
        print(json.dumps(bench_planner(model, params, y0, limits, cfg, b, args.repeats)))


if __name__ == "__main__":
    main()
