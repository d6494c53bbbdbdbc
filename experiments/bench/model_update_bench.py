"""Internal-model update: where the sequential chain goes, prior heads in the scan or after it.

Why: on the H100 the 10 internal-model updates of a training iteration took 0.62 s of its
0.96 s (session 3): each update runs a 64-step GRU chain forward and backward at batch 16,
latency-bound. ``observe_sequence`` used to scan the whole observe step, so the prior's
heads d^z(h) and d^x(h, x) and the prior's latent sample ran inside the chain although
nothing in the recurrence reads them. It now scans only the posterior part and runs the
prior's heads once on the whole (T, B) sequence. This script times one update
(``viploco.model.train_step``, value and gradient, Adam) both ways in one process and counts
the kernels per update in each compiled program.

Rows (one per variant): ``kernels_per_update`` (kernel-launching HLO instructions, while
bodies × trip counts: see ``planner_profile.hlo_census``), ``kernels_in_chain`` (the scan
bodies' kernels per time step, forward + backward), ``ms_per_update`` (median of
``--repeats`` after a warm-up), compile seconds. Variants: ``after_scan`` (the package's
``observe_sequence``: prior heads after the scan, the posterior's Gumbel noise drawn for all
steps before it), ``in_scan`` (the first form: a scan of ``observe_step_embedded``, rebuilt
here from the package's public pieces, same values), ``noise_in_chain`` (session 13's form:
prior heads after the scan, posterior noise drawn inside each step), ``remat_dots`` (the
package's form with the scan body rematerialised, only matmul outputs saved: fewer residual
stores in the forward chain, more recomputation in the backward one).

Run: ``python experiments/bench/model_update_bench.py --out DIR`` (defaults: paper sizes,
the data sizes of ``--robot`` (Go1), batch 16 × 64 steps). Writes DIR/model_update.json and
prints a table.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from planner_profile import hlo_census

from viploco import model as im
from viploco.bench.common import (
    check_choices,
    device_name,
    print_table,
    run_metadata,
    write_json,
)
from viploco.bench.planner_bench import fresh_model
from viploco.model import losses as model_losses
from viploco.model import rssm


def _sequence_start(params, proprio, depth, is_first, start):
    """What every form does before its scan: (T, B), the start state (the initial state with
    is_first[0] forced when none is given), is_first and the (T, B, E) embeddings."""
    t_len, batch = is_first.shape
    if start is None:
        start = rssm.initial_state(params, batch)
        is_first = is_first.at[0].set(True)
    return t_len, batch, start, is_first, rssm.embed(params, proprio, depth)


def observe_sequence_in_scan(params, prev_action, proprio, depth, is_first, key, start=None):
    """The first ``observe_sequence``: every part of the observe step inside the scan."""
    t_len, _, start, is_first, embeddings = _sequence_start(params, proprio, depth, is_first,
                                                            start)

    def body(state, inp):
        act, emb, first, k = inp
        post, prior, stats = rssm.observe_step_embedded(params, state, act, emb, first, k)
        return post, (post, prior, stats)

    _, out = jax.lax.scan(body, start, (prev_action, embeddings, is_first,
                                        jax.random.split(key, t_len)))
    return out


def observe_sequence_after_scan(*, noise_in_chain: bool, remat: bool):
    """``observe_sequence`` with the prior heads after the scan, rebuilt from the package's
    pieces: ``noise_in_chain`` draws the posterior's Gumbel noise inside each step (session
    13's form; same keys, same values), ``remat`` puts the scan body under
    ``jax.checkpoint`` saving only matmul outputs (the forward chain stores far fewer
    residuals: on CPU its body falls from 137 to 64 fusions, mostly dynamic-update-slices of
    saved values, and the backward chain recomputes the elementwise work: 78 -> 143)."""
    def observe(params, prev_action, proprio, depth, is_first, key, start=None):
        t_len, batch, start, is_first, embeddings = _sequence_start(params, proprio, depth,
                                                                    is_first, start)
        k_prior, k_post = jax.vmap(jax.random.split, out_axes=1)(jax.random.split(key, t_len))
        noise = jax.vmap(lambda k: rssm.prior_noise(params, k, (batch,)))

        def body(state, inp):
            act, emb, first, k_or_noise = inp
            gumbel = (rssm.prior_noise(params, k_or_noise, (batch,)) if noise_in_chain
                      else k_or_noise)
            post, prev_state, post_logp = rssm._posterior_step(params, state, act, emb, first,
                                                               gumbel)
            return post, (post, prev_state.x, post_logp)

        if remat:
            body = jax.checkpoint(body, policy=jax.checkpoint_policies.dots_saveable)
        per_step = k_post if noise_in_chain else noise(k_post)
        _, (post, prev_x, post_logp) = jax.lax.scan(
            body, start, (prev_action, embeddings, is_first, per_step))
        prior, prior_logp = rssm._prior_heads(params, post.h, prev_x, noise(k_prior))
        return post, prior, im.ObserveStats(post_logp=post_logp, prior_logp=prior_logp)
    return observe


VARIANTS = {"after_scan": rssm.observe_sequence, "in_scan": observe_sequence_in_scan,
            "noise_in_chain": observe_sequence_after_scan(noise_in_chain=True, remat=False),
            "remat_dots": observe_sequence_after_scan(noise_in_chain=False, remat=True)}


def random_batch(key: jax.Array, dims: im.ModelDims, t_len: int, batch: int) -> im.ModelBatch:
    ks = jax.random.split(key, 7)
    n = (t_len, batch)
    return im.ModelBatch(
        proprio=jax.random.normal(ks[0], n + (dims.proprio,)),
        depth=jax.random.uniform(ks[1], n + dims.depth_hw) - 0.5,
        action=jax.random.normal(ks[2], n + (dims.action,)),
        reward=jax.random.normal(ks[3], n),
        value_target=jax.random.normal(ks[4], n),
        com_state=0.1 * jax.random.normal(ks[5], n + (dims.com,)),
        expert_action=jax.random.normal(ks[6], n + (dims.action,)),
        is_first=jnp.zeros(n, bool).at[0].set(True),
    )


def chain_bodies(census: dict[str, Any], t_len: int) -> list[dict[str, int]]:
    """Kernels by kind in the body of each scan that runs T times (forward and backward)."""
    return [lp["kernels_in_body"] for lp in census["while_loops"] if lp["trip_count"] == t_len]


def measure(variant: str, params, opt_state, batch, repeats: int) -> dict[str, Any]:
    model_losses.observe_sequence = VARIANTS[variant]  # what model_loss calls
    try:
        # a fresh function per variant: jit's cache must not hand back the other's program
        step = jax.jit(lambda *a: im.train_step(*a))
        t0 = time.perf_counter()
        compiled = step.lower(params, opt_state, batch, jax.random.PRNGKey(0)).compile()
        compile_s = time.perf_counter() - t0
        census = hlo_census(compiled.as_text())
        out = compiled(params, opt_state, batch, jax.random.PRNGKey(0))
        jax.block_until_ready(out)
        times = []
        for i in range(repeats):
            t0 = time.perf_counter()
            out = compiled(params, opt_state, batch, jax.random.PRNGKey(i + 1))
            jax.block_until_ready(out)
            times.append(time.perf_counter() - t0)
    finally:
        model_losses.observe_sequence = rssm.observe_sequence
    t_len = batch.is_first.shape[0]
    bodies = chain_bodies(census, t_len)  # forward and backward chain
    return {
        "variant": variant,
        "ms_per_update": 1e3 * statistics.median(times),
        "ms_per_update_min": 1e3 * min(times),
        "compile_s": compile_s,
        "kernels_per_update": census.get("kernels_per_execution_implied"),
        "kernels_in_chain": sum(sum(b.values()) for b in bodies),
        "chain_bodies": bodies,
        "loss": float(out[2]["model/loss"]),
    }


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line options (``argv`` default: ``sys.argv[1:]``); ``variants`` as a checked
    list."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robot", default="go1", help="whose data sizes (proprio, joints, depth)")
    ap.add_argument("--sequences", type=int, default=16, help="batch B of one update")
    ap.add_argument("--seq-len", type=int, default=64, help="T, model steps per sequence")
    ap.add_argument("--small", action="store_true", help="the small (CPU) model preset")
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--variants", default="after_scan,in_scan,noise_in_chain,remat_dots")
    ap.add_argument("--out", default=None, help="folder for model_update.json")
    args = ap.parse_args(argv)
    args.variants = check_choices(ap, args.variants, list(VARIANTS), "--variants")
    return args


def main() -> None:
    args = parse_args()
    cfg = im.small_model_config() if args.small else im.InternalModelConfig()
    _, dims, params = fresh_model(args.robot, cfg, jax.random.PRNGKey(0))
    opt_state = im.make_optimizer(cfg).init(params)
    batch = random_batch(jax.random.PRNGKey(1), dims, args.seq_len, args.sequences)
    meta = {**run_metadata(), "device": device_name(), "argv": sys.argv,
            "robot": args.robot, "dims": dataclasses.asdict(dims),
            "model": "small" if args.small else "paper", "sequences": args.sequences,
            "seq_len": args.seq_len, "XLA_FLAGS": os.environ.get("XLA_FLAGS", "")}
    print(f"model update, {meta['model']} sizes, {args.sequences} x {args.seq_len}, "
          f"{meta['device']}")
    out = Path(args.out) / "model_update.json" if args.out else None
    rows = []
    for v in args.variants:
        rows.append(measure(v, params, opt_state, batch, args.repeats))
        # after every row, so a step stopped at its limit keeps what finished
        write_json(rows, out, meta)
    print_table(rows, ["variant", "ms_per_update", "kernels_per_update", "kernels_in_chain",
                       "compile_s", "loss"])

if __name__ == "__main__":
    main()
