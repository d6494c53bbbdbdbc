"""Can the internal model's estimator p^x fit x on a batch where x is a known function of
the inputs? A fixed-batch check for the options ``x_stop_gradient`` and
``estimator_zero_init`` (session 26; NOTES.md).

One fixed batch of hand-made data, the small model, ``--steps`` updates of the full
variational loss per arm. The proprioception is N(0, 1), and x is a linear map of it:
- height 0.3 + 0.1 p0;
- roll 0.1 p1;
- joint positions 0.2 p2..13;
- joint velocities 3 p14..25;
- everything else 0.

The rewards, value targets and expert actions are 0. The script prints the posterior's RMSE
per group before the updates and every quarter of the run. The targets' own spreads are
0.1 (height), 0.1 (roll), 0.2 (joint positions) and 3 (joint velocities): an estimate that
learned nothing does not go below them. Arms:

- ``base``: the defaults;
- ``zero``: ``estimator_zero_init``;
- ``sg``: ``x_stop_gradient``;
- ``fix``: both;
- ``norm``: ``com_loss_normalized`` (each entry's error over its target variance);
- ``fixn``: ``fix`` and ``norm``;
- ``com_only``: the defaults, with every loss weight but the posterior CoM MSE set to 0
  (the bar: p^x trained by its own loss alone).

    python experiments/x_overfit_check.py [--steps 400] [--lr 1e-4] [--arms base,fix,...]
        [--out check.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

ARMS = {
    "base": {},
    "zero": {"estimator_zero_init": True},
    "sg": {"x_stop_gradient": True},
    "fix": {"estimator_zero_init": True, "x_stop_gradient": True},
    "norm": {"com_loss_normalized": True},
    "fixn": {"estimator_zero_init": True, "x_stop_gradient": True,
             "com_loss_normalized": True},
    "com_only": {"cloning_scale": 0.0, "com_prior_scale": 0.0, "reward_scale": 0.0,
                 "value_scale": 0.0, "kl_scale": 0.0, "recon_proprio_scale": 0.0,
                 "recon_depth_scale": 0.0},
}
GROUPS = (("height", [2]), ("roll", [3]), ("joint pos", list(range(12, 24))),
          ("joint vel", list(range(24, 36))))
T, B = 16, 8


def make_batch(key: jax.Array):
    """(batch, dims): the fixed batch described in the module docstring (Go1 sizes, a
    small 8x8 depth image)."""
    from viploco.model import ModelBatch, ModelDims

    dims = ModelDims(proprio=45, action=12, joints=12, depth_hw=(8, 8))
    kp, kd, ka = jax.random.split(key, 3)
    p = jax.random.normal(kp, (T, B, dims.proprio))
    com = jnp.zeros((T, B, dims.com))
    com = (com.at[..., 2].set(0.3 + 0.1 * p[..., 0]).at[..., 3].set(0.1 * p[..., 1])
           .at[..., 12:24].set(0.2 * p[..., 2:14]).at[..., 24:36].set(3.0 * p[..., 14:26]))
    zeros = jnp.zeros((T, B))
    batch = ModelBatch(proprio=p, depth=jax.random.uniform(kd, (T, B, 8, 8)) - 0.5,
                       action=jax.random.normal(ka, (T, B, dims.action)), reward=zeros,
                       value_target=zeros, com_state=com,
                       expert_action=jnp.zeros((T, B, dims.action)),
                       is_first=jnp.zeros((T, B), bool).at[0].set(True))
    return batch, dims


def fit(params, batch) -> dict[str, float]:
    """Posterior RMSE per group on ``batch``."""
    from viploco import model as im

    prev = jnp.concatenate([jnp.zeros_like(batch.action[:1]), batch.action[:-1]])
    post, _, _ = im.observe_sequence(params, prev, batch.proprio, batch.depth, batch.is_first,
                                     jax.random.PRNGKey(1))
    target, _, _ = im.com_targets(batch.com_state, batch.is_first)
    err = np.asarray(post.x - target)
    return {name: float(np.sqrt(np.mean(err[..., idx] ** 2))) for name, idx in GROUPS}


def run_arm(name: str, steps: int, lr: float, batch, dims, seed: int) -> list[dict]:
    from viploco import model as im
    from viploco.model.config import small_model_config

    cfg = dataclasses.replace(small_model_config(), lr=lr, **ARMS[name])
    key = jax.random.PRNGKey(seed)
    params = im.init_params(key, cfg, dims)
    opt = im.make_optimizer(cfg).init(params)
    step = jax.jit(im.train_step, static_argnames="cfg")
    rows = [{"step": 0, **fit(params, batch)}]
    for i in range(steps):
        params, opt, _ = step(params, opt, batch, jax.random.fold_in(key, i), cfg)
        if (i + 1) % max(steps // 4, 1) == 0:
            rows.append({"step": i + 1, **fit(params, batch)})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--arms", default=",".join(ARMS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    arms = [a for a in args.arms.split(",") if a]
    unknown = [a for a in arms if a not in ARMS]
    if unknown:
        raise SystemExit(f"unknown arm(s) {unknown}; choose from {list(ARMS)}")
    batch, dims = make_batch(jax.random.PRNGKey(args.seed))
    out = {"argv": sys.argv, "steps": args.steps, "lr": args.lr, "device": str(jax.devices()[0]),
           "arms": {}}
    print(f"{'arm':9s} {'step':>5s} " + " ".join(f"{g:>10s}" for g, _ in GROUPS))
    for name in arms:
        rows = run_arm(name, args.steps, args.lr, batch, dims, args.seed)
        out["arms"][name] = rows
        for r in rows:
            print(f"{name:9s} {r['step']:5d} " + " ".join(f"{r[g]:10.3f}" for g, _ in GROUPS))
    if args.out is not None:
        from viploco.training.rundir import atomic_write_text

        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out, json.dumps(out, indent=2) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
