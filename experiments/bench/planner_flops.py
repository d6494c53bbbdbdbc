"""FLOPs and bytes of the planner's work, from XLA's cost analysis (CPU is enough).

    python experiments/bench/planner_flops.py [--robot go1]

The floor for ``viploco-bench planner``: XLA's cost analysis of ONE candidate model step
(prior step + reward head + CoM read-out + constraint check, the body of the candidate
rollout) and of one expert-actor step in the model, at the paper's model sizes, times the
number of such steps one control step performs with the paper's MPPI settings:

* policy rollouts: M_pi x H actor steps;
* candidate rollouts: H x [(M + 1 + M_pi + 1) (iteration 0 with the fixed set)
  + (N - 1)(M + 1) (later iterations) + 1 (final mean)] candidate steps.

Prints the totals and the time they take at a given sustained rate, for the H100's
tensor-core rates (dense: TF32 ~495, BF16 ~990 TFLOP/s peak; small batches reach a fraction).
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp

from viploco import model as im
from viploco.bench.planner_bench import default_planner_model, fresh_model
from viploco.planning.constraints import constraint_violation
from viploco.planning.model_adapter import robot_limits
from viploco.planning.mppi import MPPIConfig


def _cost(fn, *args) -> dict[str, float]:
    c = jax.jit(fn).lower(*args).compile().cost_analysis()
    c = c[0] if isinstance(c, (list, tuple)) else c
    return {"flops": float(c.get("flops", 0.0)), "bytes": float(c.get("bytes accessed", 0.0))}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robot", default="go1")
    ap.add_argument("--batch", type=int, default=521, help="candidates scored at once")
    a = ap.parse_args()
    cfg = MPPIConfig()
    env, _, params = fresh_model(a.robot, im.InternalModelConfig(), jax.random.PRNGKey(0))
    pm = default_planner_model(env.cfg)
    limits = robot_limits(env.spec, env.index)
    B, na = a.batch, env.action_size
    y = im.initial_state(params, B)
    acts = jnp.zeros((B, na))
    keys = jax.random.split(jax.random.PRNGKey(1), B)

    def cand_step(p, y, a, k):
        def one(yi, ai, ki):
            r = pm.reward(p, yi, ai)
            y1 = pm.step(p, yi, ai, ki)
            return y1, r, constraint_violation(pm.com_state(y1), ai, limits)
        return jax.vmap(one)(y, a, k)

    def actor_step(p, y, k):
        def one(yi, ki):
            ai = pm.policy(p, yi, ki)
            return pm.step(p, yi, ai, ki), ai
        return jax.vmap(one)(y, k)

    c_cand = _cost(cand_step, params, y, acts, keys)
    c_act = _cost(actor_step, params, y, keys)
    per_cand = {k: v / B for k, v in c_cand.items()}
    per_act = {k: v / B for k, v in c_act.items()}
    H, N, M, Mp = cfg.horizon, cfg.iterations, cfg.num_samples, cfg.policy_samples
    cand_steps = H * ((M + 1 + Mp + 1) + (N - 1) * (M + 1) + 1)
    act_steps = Mp * H
    flops = cand_steps * per_cand["flops"] + act_steps * per_act["flops"]
    byts = cand_steps * per_cand["bytes"] + act_steps * per_act["bytes"]
    print(f"one candidate model step: {per_cand['flops'] / 1e6:.2f} MFLOP, "
          f"{per_cand['bytes'] / 1e6:.2f} MB accessed (batch {B}, XLA cost analysis)")
    print(f"one actor step in the model: {per_act['flops'] / 1e6:.2f} MFLOP")
    print(f"control step, paper settings (H {H}, N {N}, M {M}, M_pi {Mp}): "
          f"{cand_steps} candidate steps + {act_steps} actor steps = "
          f"{flops / 1e9:.0f} GFLOP, {byts / 1e9:.1f} GB accessed; "
          f"sequential model steps: {H} (actor) + {N * H} (iterations) + {H} (final mean)")
    for rate in (50, 150, 300, 600):
        print(f"  at {rate} TFLOP/s sustained: {flops / rate / 1e9:.2f} ms per robot")


if __name__ == "__main__":
    main()
