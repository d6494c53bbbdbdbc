"""Do bf16 matrix arithmetic or scoring after the rollout change the plans? (Run on the GPU;
on CPU every precision computes float32.)

    python experiments/bench/planner_precision_check.py [--robots 8] [--out FILE]

The built-in Go1 policy's internal model, model states from the first observation of
``--robots`` Go1 envs on mixed tiles, one planner call at the paper's settings per variant
(each matmul precision; the default precision with ``score_after_rollout``) with the same
keys. Reports, against the float32 (``F32_F32_F32``) plan: the largest and mean
absolute difference of the applied first action (action units: the policy's normalised
joint offsets), of the predicted return of the final mean, and whether feasibility agreed.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from viploco import model as im
from viploco.cli.eval import default_checkpoint
from viploco.env.factory import build_env
from viploco.planning.model_adapter import internal_model_planner, robot_limits
from viploco.planning.mppi import MatmulPrecision, MPPIConfig, init_plan_state, plan
from viploco.training.config import config_to_dict
from viploco.training.export import load_policy


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options (``argv`` default: ``sys.argv[1:]``)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=8)
    ap.add_argument("--out", type=Path, default=None)
    return ap.parse_args(argv)


def main() -> None:
    a = parse_args()
    bundle, _ = load_policy(default_checkpoint("go1"), robot="go1")
    env = build_env("go1", "mixed", cfg=bundle.cfg.env)
    B = a.robots
    s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), B))
    mp = bundle.model_params
    y0 = im.initial_state(mp, B)
    _, y = jax.jit(lambda: im.imagine_augment(
        mp, y0, jnp.zeros((B, env.action_size)), s.obs.proprio, s.obs.depth,
        jnp.ones(B, bool), None, jax.random.PRNGKey(1)))()
    pm = internal_model_planner(bundle.cfg.ppo.gamma, env.cfg.model_decimation)
    limits = robot_limits(env.spec, env.index)
    keys = jax.random.split(jax.random.PRNGKey(2), B)
    out = {}
    variants = {p.value: MPPIConfig(matmul_precision=p) for p in MatmulPrecision}
    variants["default+score_after_rollout"] = MPPIConfig(score_after_rollout=True)
    for name, cfg in variants.items():
        ps = jax.tree.map(lambda x: jnp.broadcast_to(x, (B,) + x.shape),
                          init_plan_state(cfg, env.action_size))
        fn = jax.jit(jax.vmap(plan, in_axes=(None, 0, 0, 0, None, None, None)),
                     static_argnums=(4, 6))
        act, _, info = fn(mp, ps, y, keys, pm, limits, cfg)
        out[name] = (np.asarray(act), np.asarray(info["plan_return"]),
                     np.asarray(info["plan_feasible"]))
    ref = out[MatmulPrecision.F32.value]
    rows = []
    for name, (act, ret, feas) in out.items():
        rows.append({"device": str(jax.devices()[0].device_kind), "robots": B,
                     "variant": name,
                     "max_abs_action_diff": float(np.abs(act - ref[0]).max()),
                     "mean_abs_action_diff": float(np.abs(act - ref[0]).mean()),
                     "max_abs_return_diff": float(np.abs(ret - ref[1]).max()),
                     "return_scale": float(np.abs(ref[1]).mean()),
                     "feasibility_agrees": float((feas == ref[2]).mean())})
        print(json.dumps(rows[-1]))
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps({"meta": {
            "command": f"python experiments/bench/planner_precision_check.py --robots {B}",
            "mppi": config_to_dict(MPPIConfig()),
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}, "rows": rows},
            indent=1))


if __name__ == "__main__":
    main()
