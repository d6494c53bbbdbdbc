"""FLOPs and bytes of the training iteration's two update phases, from XLA's cost analysis
(the CPU is enough), and the time they would take at given sustained rates.

    python experiments/bench/phase_flops.py [--robot go1] [--preset quick] [--flags "..."]

The floor for ``iteration_bench.py --phases`` (``policy_update`` and ``model_update``).
XLA's cost analysis counts a while loop's body once, whatever its trip count, so each
phase is measured by its loop body and multiplied out here:

* policy update: one minibatch step (the PPO loss's gradient and the Adam update, on
  ``num_envs x steps_per_env / num_minibatches`` samples) x ``num_epochs x
  num_minibatches``, plus one epoch's shuffle (the whole batch gathered in a permuted
  order) x ``num_epochs``;
* model update: one ``train_step`` on ``model_batch x model_seq_len`` with the chain fully
  unrolled (``chain_unroll = model_seq_len``: no loop left to undercount; same values) x
  ``model_updates``.

Nothing runs: the shapes come from ``jax.eval_shape`` and only the two bodies compile.
Writes ``--out`` (JSON) and prints a table.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shlex
import sys
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from planner_flops import _cost  # XLA's cost analysis of one jitted call

from viploco import model as im
from viploco.bench.common import print_table, run_metadata, write_json
from viploco.cli.train import parse_args as train_args
from viploco.training.ppo import PPOBatch, make_ppo_optimizer, ppo_loss
from viploco.training.trainer import Trainer

RATES_TFLOPS = (50.0, 200.0)
"""Sustained TF32 matrix rates to convert FLOPs to time: a poorly filled card and a
well-filled one (H100 dense TF32 peak ~495)."""
HBM_TBPS = 3.35
"""H100 SXM HBM3 bandwidth, TB/s (the byte floor)."""


def _minibatch(batch: Any, n: int) -> Any:
    return jax.tree.map(lambda s: jax.ShapeDtypeStruct((n,) + s.shape[2:], s.dtype), batch)


def policy_update_cost(tr: Trainer, ts: Any, ro: Any) -> dict[str, Any]:
    """Cost of the PPO epochs: one minibatch step and one epoch's shuffle, multiplied out."""
    p = tr.cfg.ppo
    trs = ro.steps
    f32 = lambda s: jax.ShapeDtypeStruct(s.shape, jnp.float32)
    rollout_batch = PPOBatch(obs=trs["obs"], actions=trs["action"], old_log_probs=trs["logp"],
                             old_values=trs["value"], advantages=f32(trs["value"]),
                             returns=f32(trs["value"]), true_lin_vel=trs["lin_vel"])
    T, B = trs["value"].shape
    n = T * B
    mb = _minibatch(rollout_batch, n // p.num_minibatches)
    opt = make_ppo_optimizer(p)
    grad_fn = jax.grad(ppo_loss, has_aux=True)

    def step(params, opt_state, minibatch):
        grads, _ = grad_fn(params, minibatch, p)
        updates, opt_state = opt.update(grads, opt_state, params)
        return jax.tree.map(jnp.add, params, updates), opt_state

    def shuffle(batch, key):
        perm = jax.random.permutation(key, n)
        return jax.tree.map(lambda x: jnp.take(x, perm, axis=0), batch)

    one = _cost(step, ts.ac_params, ts.ppo_opt, mb)
    flat = _minibatch(rollout_batch, n)
    shuf = _cost(shuffle, flat, jax.random.PRNGKey(0))
    steps = p.num_epochs * p.num_minibatches
    return {"phase": "policy_update", "samples_per_step": n // p.num_minibatches,
            "steps": steps, "step_gflop": one["flops"] / 1e9, "step_mb": one["bytes"] / 1e6,
            "shuffle_mb": shuf["bytes"] / 1e6,
            "gflop": (one["flops"] * steps + shuf["flops"] * p.num_epochs) / 1e9,
            "mb": (one["bytes"] * steps + shuf["bytes"] * p.num_epochs) / 1e6}


def model_update_cost(tr: Trainer, ts: Any) -> dict[str, Any]:
    """Cost of the internal model's updates: one train_step (chain unrolled) x updates."""
    tc = tr.cfg.train
    cfg = dataclasses.replace(tr.cfg.model, chain_unroll=tc.model_seq_len)
    params = jax.eval_shape(lambda: im.init_params(jax.random.PRNGKey(0), cfg, tr.model_dims))
    batch = jax.eval_shape(tr._sample_sequences, ts.buffer, jax.random.PRNGKey(0))

    def step(p, o, b, k):
        return im.train_step(p, o, b, k, cfg)[:2]

    one = _cost(step, params, ts.model_opt, batch, jax.random.PRNGKey(0))
    return {"phase": "model_update", "samples_per_step": tc.model_batch * tc.model_seq_len,
            "steps": tc.model_updates, "step_gflop": one["flops"] / 1e9,
            "step_mb": one["bytes"] / 1e6, "shuffle_mb": 0.0,
            "gflop": one["flops"] * tc.model_updates / 1e9,
            "mb": one["bytes"] * tc.model_updates / 1e6}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robot", default="go1")
    p.add_argument("--preset", default="quick")
    p.add_argument("--flags", default="", help="extra viploco-train flags, one string")
    p.add_argument("--out", type=Path, default=Path("experiments/results/phase_flops.json"))
    return p.parse_args(argv)


def main() -> None:
    a = parse_args()
    cfg = train_args(["--robot", a.robot, "--preset", a.preset, *shlex.split(a.flags)]).experiment
    tr = Trainer(cfg)
    ts = jax.eval_shape(tr.init, jax.random.PRNGKey(0))
    ro = jax.eval_shape(tr.rollout, ts, jax.random.PRNGKey(0))
    rows = [policy_update_cost(tr, ts, ro)]
    if tr.use_model:
        rows.append(model_update_cost(tr, ts))
    for r in rows:
        for rate in RATES_TFLOPS:
            r[f"ms_at_{rate:g}_tflops"] = r["gflop"] / rate
        r["ms_at_hbm"] = r["mb"] / 1e3 / HBM_TBPS
    cols = ["phase", "samples_per_step", "steps", "step_gflop", "step_mb", "gflop", "mb",
            *[f"ms_at_{r:g}_tflops" for r in RATES_TFLOPS], "ms_at_hbm"]
    print_table(rows, cols)
    write_json(rows, a.out, {**run_metadata(), "robot": a.robot, "preset": a.preset,
                             "flags": a.flags, "rates_tflops": list(RATES_TFLOPS),
                             "hbm_tbps": HBM_TBPS})


if __name__ == "__main__":
    main()
