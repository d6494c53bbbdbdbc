"""One training iteration end to end (rollout with the internal model in the loop, PPO, the
internal-model updates), timed in one process per call, one row per variant of the config.

Why: ``viploco-train`` reports its rate per iteration, but two configs can only be compared
as ratios on one card in one process. Variants: ``default`` (the config of ``--preset`` and
``--flags``: the paper's 10 model updates) and ``updates5`` (the same with
``--train.model-updates 5``, the measured faster setting of the README) and ``unroll1``
(``--model.chain-unroll 1``: the update's chain as before session 35) and ``mjx_step``
(``--env.physics.no-reuse-mass-factor``: plain ``mjx.step``, with the integrator's repeated
factorisation, as before session 36) and ``in_chain`` (``--model.chain-param-grads
in_chain``: the update chain's parameter gradients inside the backward chain, as before
session 39; session 39 timed the new default as the variant ``batched``) and
``while_solver`` (``--env.physics.no-solver-fixed-trips``: MJX's data-dependent solver loop,
as before session 40) and ``ppo_bf16`` (``--ppo.matmul-precision bf16``: PPO's update with
bf16 matrix products, an option since session 40) and ``unrolled_cholesky``
(``--env.physics.unrolled-cholesky``: the physics step's Cholesky solves by
viploco.env.spd_solve, an option since session 41 and the default since session 42, so now the
same as ``default``; kept for the records of sessions 41-42) and ``mjx_cholesky``
(``--env.physics.no-unrolled-cholesky``: MJX's cuSOLVER/cuBLAS solves, as before session 42;
``while_solver`` also turns the option off, as it needs the fixed-trip solver).

Rows: ``s_per_iteration`` (median of ``--iterations`` timed iterations, after the model
updates have started; each is waited for before the next is dispatched),
``s_per_iteration_back_to_back`` (the mean of as many more dispatched back to back, waited
for once at the end: the card never waits for the host between them, as in
``viploco-train`` between checkpoints since session 40), ``env_steps_per_s`` (envs × steps
per env / ``s_per_iteration``),
``first_iteration_s`` (compile + run), ``speedup_vs_first`` (against the first variant) and,
with ``--trace K``, the device's busy time per stream line over K profiled iterations
(``busy_ms_by_stream``), as a union (``busy_ms``), the time two streams ran kernels at
once (``overlap_ms``) and the kernels with the most time (``top_kernels``: name, launches
and ms per iteration).

``--phases R`` then also times the iteration's three phases, each under its own jit from the
state the timed iterations left (median of R runs each): ``rollout`` (the env, the actor and
the internal model in the loop), ``env_replay`` (the env alone, replaying the rollout's
actions from the same start: the same env trajectory, so rollout − env_replay is the actor
and the model in the loop), ``policy_update`` (GAE, PPO epochs, normaliser) and
``model_update`` (the ring buffer append and the model updates); ``phases_sum_s`` against
``s_per_iteration`` says what composing them in one program saves. With ``--trace K`` too,
each phase is also profiled alone over K calls: ``phase_<name>_busy_ms``, ``_kernels`` (per
call) and ``_top_kernels`` (the 15 with the most time), so a lever can be chosen per phase.

Run: ``python experiments/bench/iteration_bench.py --flags "<viploco-train flags>"
--variants default,updates5 --iterations 10 --trace 2 [--phases 5] --out DIR`` (defaults: Go1,
``--preset quick``, 4,096 envs). Writes DIR/iteration.json and prints a table. Session 34
also timed a ``concurrent`` variant here (the updates on a second GPU stream); XLA rejected
it, and it is gone (NOTES, session 34).
"""

from __future__ import annotations

import argparse
import functools
import os
import shlex
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from planner_profile import _trace_events, busy_us, device_kernels, device_threads, kernels_by_name

from viploco.bench.common import (
    check_choices,
    device_name,
    print_table,
    run_metadata,
    time_call,
    write_json,
)
from viploco.cli.train import parse_args as train_args
from viploco.training.trainer import Trainer

VARIANTS = {"default": [], "updates5": ["--train.model-updates", "5"],
            "unroll1": ["--model.chain-unroll", "1"],
            "mjx_step": ["--env.physics.no-reuse-mass-factor"],
            "in_chain": ["--model.chain-param-grads", "in_chain"],
            "while_solver": ["--env.physics.no-solver-fixed-trips",
                             "--env.physics.no-unrolled-cholesky"],
            "ppo_bf16": ["--ppo.matmul-precision", "bf16"],
            "unrolled_cholesky": ["--env.physics.unrolled-cholesky"],
            "mjx_cholesky": ["--env.physics.no-unrolled-cholesky"]}


def stream_overlap(kernels: list[dict[str, Any]], threads: dict[tuple[int, int], str],
                   iterations: int) -> dict[str, Any]:
    """Busy time per stream line, their union and the overlap, ms per iteration."""
    by_line: dict[str, list[dict[str, Any]]] = {}
    for e in kernels:
        by_line.setdefault(threads.get((e["pid"], e["tid"]), str(e["tid"])), []).append(e)
    per = {name: busy_us(ev) / iterations / 1e3 for name, ev in sorted(by_line.items())}
    union = busy_us(kernels) / iterations / 1e3
    return {"busy_ms_by_stream": per, "busy_ms": union,
            "overlap_ms": sum(per.values()) - union,
            "kernels_by_stream": {n: len(ev) / iterations for n, ev in sorted(by_line.items())}}


def top_kernels(kernels: list[dict[str, Any]], iterations: int, n: int = 30) -> list[list]:
    """The ``n`` kernels with the most summed time: [name, launches, ms], per iteration."""
    rows = [[name, len(d) / iterations, sum(d) / iterations / 1e3]
            for name, d in kernels_by_name(kernels).items()]
    return sorted(rows, key=lambda r: -r[2])[:n]


def print_top_kernels(rows: list[list]) -> None:
    """One line per [name, launches, ms] row of :func:`top_kernels`."""
    for name, count, ms in rows:
        print(f"  {name[:64]:64s} {count:8.1f} {ms:8.3f} ms")


def env_replay(tr: Trainer, env_state: Any, actions: jax.Array) -> Any:
    """The env alone over one rollout: ``actions`` (T, B, na) applied from ``env_state`` in
    the rollout's groups of ``decim`` steps (depth rendered on each group's last step)."""
    step = jax.vmap(tr.env.step, in_axes=(0, 0, None))
    groups = actions.reshape((tr.model_steps, tr.decim) + actions.shape[1:])

    def group(s, a_g):
        def one(s, inp):
            j, a = inp
            return step(s, a, j == tr.decim - 1), None
        s, _ = jax.lax.scan(one, s, (jnp.arange(tr.decim), a_g))
        return s, None

    return jax.lax.scan(group, env_state, groups)[0]


def profile(run: Callable[[], Any], calls: int) -> tuple[list, dict, list]:
    """(events, device stream names, device kernels) of ``calls`` traced runs of ``run``
    (which waits for its own results)."""
    with tempfile.TemporaryDirectory() as d:
        with jax.profiler.trace(d, create_perfetto_trace=True):
            for _ in range(calls):
                run()
        events = _trace_events(d)
    threads = device_threads(events)
    return events, threads, device_kernels(events, threads)


def trace_kernels(fn: Any, args: tuple, calls: int) -> dict[str, Any]:
    """Device busy time [ms per call] and top kernels of ``calls`` traced calls of ``fn``
    (compiled already); on the CPU there are no device events (busy 0, no kernels)."""
    _, _, kernels = profile(lambda: jax.block_until_ready(fn(*args)), calls)
    return {"busy_ms": busy_us(kernels) / calls / 1e3, "kernels": len(kernels) / calls,
            "top_kernels": top_kernels(kernels, calls, n=15)}


def time_phases(tr: Trainer, ts: Any, repeats: int, trace: int = 0) -> dict[str, Any]:
    """Each phase of ``tr``'s iteration under its own jit, from ``ts`` (not donated); with
    ``trace`` > 0 also each phase's device busy time and top kernels over that many calls.
    ``phase_<name>_first_s`` is the first timed call: compilation included for env_replay
    and model_update, not for rollout and policy_update (already run once to make the
    later phases' inputs)."""
    k_roll, k_ppo, k_model = jax.random.split(jax.random.PRNGKey(1), 3)
    roll, pol, mod = jax.jit(tr.rollout), jax.jit(tr.policy_update), jax.jit(tr.model_update)
    replay = jax.jit(lambda s, a: env_replay(tr, s, a))
    out: dict[str, Any] = {}
    ro = roll(ts, k_roll)
    pu = pol(ts, ro, k_ppo)
    for name, fn, args in (("rollout", roll, (ts, k_roll)),
                           ("env_replay", replay, (ts.env, ro.steps["action"])),
                           ("policy_update", pol, (ts, ro, k_ppo)),
                           ("model_update", mod, (ts, ro, pu.returns, k_model))):
        first, med = time_call(functools.partial(fn, *args), repeats)
        out[f"phase_{name}_s"] = med
        out[f"phase_{name}_first_s"] = first
        if trace:
            t = trace_kernels(fn, args, trace)
            out[f"phase_{name}_busy_ms"] = t["busy_ms"]
            out[f"phase_{name}_kernels"] = t["kernels"]
            out[f"phase_{name}_top_kernels"] = t["top_kernels"]
    out["phase_actor_and_model_in_loop_s"] = out["phase_rollout_s"] - out["phase_env_replay_s"]
    out["phases_sum_s"] = sum(out[f"phase_{n}_s"] for n in
                              ("rollout", "policy_update", "model_update"))
    return out


def bench_variant(argv: list[str], iterations: int, trace: int,
                  max_warm: int, phases: int = 0) -> dict[str, Any]:
    cfg = train_args(argv).experiment
    tr = Trainer(cfg)
    ts = tr.init(jax.random.PRNGKey(0))
    t0 = time.perf_counter()
    ts, met = tr.iteration(ts)
    jax.block_until_ready(met)
    first_s = time.perf_counter() - t0
    warm = 1
    while float(met.get("model/active", 1.0)) < 1.0:
        if warm >= max_warm:
            raise RuntimeError(f"model updates not active after {warm} iterations")
        ts, met = tr.iteration(ts)
        warm += 1
    ts, met = tr.iteration(ts)            # one more with the updates (their first run)
    jax.block_until_ready(met)
    times = []
    for _ in range(iterations):
        t = time.perf_counter()
        ts, met = tr.iteration(ts)
        jax.block_until_ready(met)
        times.append(time.perf_counter() - t)
    s_it = statistics.median(times)
    # the same number of iterations dispatched back to back, one wait at the end: the card
    # never waits for the host between them (as viploco-train runs them between checkpoints)
    t = time.perf_counter()
    for _ in range(iterations):
        ts, met = tr.iteration(ts)
    jax.block_until_ready(met)
    back_to_back = (time.perf_counter() - t) / iterations
    steps = cfg.train.num_envs * cfg.ppo.steps_per_env
    row: dict[str, Any] = {
        "device": device_name(), "robot": cfg.robot, "envs": cfg.train.num_envs,
        "model_updates": cfg.train.model_updates,
        "s_per_iteration": s_it, "s_per_iteration_min": min(times),
        "s_per_iteration_back_to_back": back_to_back,
        "env_steps_per_s": steps / s_it, "first_iteration_s": first_s,
        "warm_iterations": warm, "timed_iterations": iterations,
        "model_loss_last": float(met["model/loss"]) if "model/loss" in met else None}
    if trace:
        def one_iteration() -> None:
            nonlocal ts, met
            ts, met = tr.iteration(ts)
            jax.block_until_ready(met)

        events, threads, kernels = profile(one_iteration, trace)
        row.update(stream_overlap(kernels, threads, trace))
        row["top_kernels"] = top_kernels(kernels, trace)
        if not events:
            row["trace_note"] = "the profiler wrote no perfetto trace"
    if phases:
        row.update(time_phases(tr, ts, phases, trace))
    return row


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robot", default="go1")
    p.add_argument("--preset", default="quick")
    p.add_argument("--flags", default="", help="extra viploco-train flags, one string")
    p.add_argument("--variants", default="default")
    p.add_argument("--iterations", type=int, default=10)
    p.add_argument("--trace", type=int, default=0, help="profiled iterations (0: none)")
    p.add_argument("--phases", type=int, default=0,
                   help="time each phase under its own jit, median of this many (0: no)")
    p.add_argument("--max-warm", type=int, default=40)
    p.add_argument("--out", default="experiments/results/iteration_bench")
    a = p.parse_args(argv)
    a.variants = check_choices(p, a.variants, list(VARIANTS), "--variants")
    return a


def main() -> None:
    a = parse_args()
    base = ["--robot", a.robot, "--preset", a.preset, *shlex.split(a.flags)]
    # run_metadata names XLA_FLAGS: they are per process, so one setting per run
    meta = {**run_metadata(), "robot": a.robot, "preset": a.preset, "flags": a.flags}
    out = Path(a.out) / "iteration.json"
    rows: list[dict[str, Any]] = []
    for v in a.variants:
        try:
            row = {"variant": v, **bench_variant(base + VARIANTS[v], a.iterations, a.trace,
                                                 a.max_warm, a.phases)}
        except Exception as err:  # noqa: BLE001 (a variant that does not compile is a result)
            row = {"variant": v, "device": device_name(), "error": f"{type(err).__name__}: {err}"}
        rows.append(row)
        base_s = rows[0].get("s_per_iteration")
        for r in rows:
            if base_s and r.get("s_per_iteration"):
                r["speedup_vs_first"] = base_s / r["s_per_iteration"]
        print_table([row], ["variant", "s_per_iteration", "env_steps_per_s",
                            "first_iteration_s", "busy_ms", "overlap_ms", "error"])
        print(row.get("busy_ms_by_stream"), flush=True)
        if "phases_sum_s" in row:
            print_table([{k[len("phase_"):-2]: v for k, v in row.items()
                          if k.startswith("phase_") and k.endswith("_s")
                          and not k.endswith("first_s")}
                         | {"sum": row["phases_sum_s"], "iteration": row["s_per_iteration"]}],
                        ["rollout", "env_replay", "actor_and_model_in_loop", "policy_update",
                         "model_update", "sum", "iteration"])
            for name in ("rollout", "env_replay", "policy_update", "model_update"):
                if f"phase_{name}_busy_ms" in row:
                    print(f"{name}: busy {row[f'phase_{name}_busy_ms']:.1f} ms, "
                          f"{row[f'phase_{name}_kernels']:.0f} kernels per call")
                    print_top_kernels(row[f"phase_{name}_top_kernels"])
        print_top_kernels(row.get("top_kernels", []))
        write_json(rows, out, meta)                # after every variant: a crash keeps rows
    print_table(rows, ["variant", "s_per_iteration", "s_per_iteration_back_to_back",
                       "env_steps_per_s", "speedup_vs_first"])


if __name__ == "__main__":
    main()
