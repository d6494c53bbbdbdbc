"""Which constraints the planner finds violated, and how far its plan moves from the policy.

Rolls a policy (actor mean, no planner) out on one tile type at level 0 for
``--model-steps`` model steps (``model_fit.rollout``), keeps the posterior model states of
the last ``--plan-steps`` steps of every env, and calls the planner once on each of them
(a cold start: no previous plan to blend). It prints, over those calls:

- how often any candidate was feasible, the mean feasible fraction of the last
  iteration's candidates, and how often the applied action came from the fallback;
- the final plan's summed violation split by kind of bound
  (``viploco.planning.constraints.violation_terms``: joint positions, joint speeds, base
  linear and angular velocity, actions), over its H predicted states;
- the size of the planner's correction (|first planned action − the model policy's mean
  first action|, what ``--plan-application residual`` adds to the expert's action).

``--no-use-constraints`` reruns the same calls with every candidate feasible, to see how
much of the correction the constraints cause.

    python experiments/planner_feasibility.py [--checkpoint BUNDLE] [--terrain stairs_up]
        [--envs 4] [--model-steps 12] [--plan-steps 4] [--num-samples 500]
        [--iterations 6] [--policy-samples 20] [--num-elites 100] [--no-use-constraints]
        [--out feas.json]

Defaults are the paper's planner (MPPIConfig()); on a CPU one call of it takes seconds. The
smoke preset's planner of ``viploco-eval``: ``--num-samples 32 --iterations 2
--policy-samples 4 --num-elites 8``.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

_spec = importlib.util.spec_from_file_location("model_fit", Path(__file__).with_name(
    "model_fit.py"))
model_fit = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(model_fit)


def plan_terms(plan_x: jax.Array, mu: jax.Array, limits) -> dict[str, jax.Array]:
    """(B,) summed violation per kind of bound of the final plans: states x_1..x_H of
    ``plan_x`` (B, H + 1, dx) with the actions ``mu`` (B, H, na) that lead to them."""
    from viploco.planning.constraints import violation_terms

    per = jax.vmap(jax.vmap(violation_terms, in_axes=(0, 0, None)), in_axes=(0, 0, None))(
        plan_x[:, 1:], mu, limits)
    return {k: jnp.sum(v, axis=1) for k, v in per.items()}


def summarize(info: dict, terms: dict, correction: np.ndarray) -> dict[str, float]:
    """Scalars over the B planner calls."""
    out = {"calls": int(correction.shape[0]),
           "any_feasible_rate": float(np.mean(info["any_feasible"])),
           "feasible_fraction": float(np.mean(info["feasible_fraction"])),
           "fallback_rate": float(np.mean(info["used_fallback"])),
           "plan_violation": float(np.mean(info["plan_violation"])),
           "plan_return": float(np.mean(info["plan_return"])),
           "policy_return_mean": float(np.mean(info["policy_return_mean"])),
           "correction_l2": float(np.mean(np.linalg.norm(correction, axis=-1))),
           "correction_max_abs": float(np.mean(np.max(np.abs(correction), axis=-1)))}
    out.update({f"violation/{k}": float(np.mean(v)) for k, v in terms.items()})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", type=Path, default=None,
                    help="policy bundle or run folder (default: the built-in policy)")
    ap.add_argument("--robot", default="go1")
    ap.add_argument("--terrain", default="stairs_up")
    ap.add_argument("--envs", type=int, default=4)
    ap.add_argument("--model-steps", type=int, default=12)
    ap.add_argument("--plan-steps", type=int, default=4,
                    help="plan from the last this many model steps of every env")
    ap.add_argument("--num-samples", type=int, default=None, help="M (default: MPPIConfig's)")
    ap.add_argument("--iterations", type=int, default=None, help="N (default: MPPIConfig's)")
    ap.add_argument("--policy-samples", type=int, default=None,
                    help="M_pi (default: MPPIConfig's)")
    ap.add_argument("--num-elites", type=int, default=None, help="K (default: MPPIConfig's)")
    ap.add_argument("--use-constraints", action=argparse.BooleanOptionalAction, default=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    if not 1 <= args.plan_steps <= args.model_steps:
        raise SystemExit(f"--plan-steps must be in 1..--model-steps ({args.model_steps}), "
                         f"got {args.plan_steps}")

    from viploco.cli.eval import default_checkpoint
    from viploco.evaluation.policies import planner_model
    from viploco.planning.constraints import VIOLATION_TERMS
    from viploco.planning.model_adapter import robot_limits
    from viploco.planning.mppi import MPPIConfig, init_plan_state, make_plan_fn
    from viploco.terrain.types import TerrainType
    from viploco.training.config import config_to_dict
    from viploco.training.export import load_policy
    from viploco.training.trainer import Trainer

    ckpt = args.checkpoint if args.checkpoint is not None else default_checkpoint(args.robot)
    bundle, _ = load_policy(ckpt, robot=args.robot)
    if bundle.model_params is None:
        raise SystemExit(f"{ckpt} has no internal model (--train.feature none): nothing to "
                         "plan with")
    # the rollout needs only the env count; the model batch is capped so that small counts
    # pass the training config's check (nothing is trained here)
    cfg = dataclasses.replace(bundle.cfg, train=dataclasses.replace(
        bundle.cfg.train, num_envs=args.envs,
        model_batch=min(bundle.cfg.train.model_batch, args.envs)))
    trainer = Trainer(cfg)
    key_roll, key_plan = jax.random.split(jax.random.PRNGKey(args.seed))
    _, _, states = model_fit.rollout(trainer, bundle, key_roll, args.model_steps,
                                     int(TerrainType[args.terrain.upper()]))
    # (K, B, ...) -> the last plan_steps steps of every env, flattened to (plan_steps * B, ...)
    y0 = jax.tree.map(lambda a: jnp.asarray(a[-args.plan_steps:]).reshape(
        (-1,) + a.shape[2:]), states)
    calls = args.plan_steps * args.envs

    over = {k: v for k, v in (("num_samples", args.num_samples),
                              ("iterations", args.iterations),
                              ("policy_samples", args.policy_samples),
                              ("num_elites", args.num_elites)) if v is not None}
    mppi = dataclasses.replace(MPPIConfig(), use_constraints=args.use_constraints, **over)
    env = trainer.env
    limits = robot_limits(env.spec, env.index)
    na = env.action_size
    ps = jax.tree.map(lambda a: jnp.broadcast_to(a, (calls,) + a.shape),
                      init_plan_state(mppi, na))
    fn = make_plan_fn(planner_model(cfg), limits, mppi, batched=True)
    t0 = time.perf_counter()
    action, ps, info = fn(bundle.model_params, ps, y0, jax.random.split(key_plan, calls))
    jax.block_until_ready(action)
    seconds = time.perf_counter() - t0
    terms = plan_terms(info["plan_x"], ps.mean, limits)
    correction = np.asarray(action - info["policy_mean_first"])
    row = summarize(jax.device_get(info), jax.device_get(terms), correction)

    print(f"\nplanner on {calls} posterior states ({args.envs} envs x last {args.plan_steps} "
          f"model steps, {args.terrain} level 0), M {mppi.num_samples}, N {mppi.iterations}, "
          f"constraints {'on' if mppi.use_constraints else 'off'} ({seconds:.1f} s with the "
          "compile)")
    for k, v in row.items():
        print(f"  {k:28s} {v:10.4f}" if isinstance(v, float) else f"  {k:28s} {v:10d}")
    out = {"checkpoint": str(ckpt), "terrain": args.terrain, "envs": args.envs,
           "model_steps": args.model_steps, "plan_steps": args.plan_steps,
           "mppi": config_to_dict(mppi), "violation_terms": list(VIOLATION_TERMS),
           "device": str(jax.devices()[0]), "argv": sys.argv, "seconds": seconds, "row": row}
    model_fit.write_json(args.out, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
