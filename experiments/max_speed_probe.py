"""How fast do the robots' generalised velocities get on real (non-diverged) motion?

Evidence for ``TerminationConfig.max_speed`` (the divergence bound): every robot on flat
ground, 64 envs x 250 policy steps of random actions (std 1.5 in action units, so plenty of
falls), the max |qvel| over all coordinates per env step. Writes one JSON row per robot
(quantiles, max, terminations, steps flagged as diverged) and prints a table.

Run: python experiments/max_speed_probe.py --out experiments/results/cpu_max_speed_probe
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from viploco.bench.common import device_name, print_table, run_metadata, write_json
from viploco.env.core import make_env


def probe(robot: str, envs: int, steps: int, std: float, seed: int) -> dict:
    env = make_env(robot)
    s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(seed), envs))
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, None)))
    key = jax.random.PRNGKey(seed + 1)
    peaks, terminated, diverged = [], 0, 0
    for _ in range(steps):
        key, k = jax.random.split(key)
        s = step(s, std * jax.random.normal(k, (envs, env.action_size)), False)
        peaks.append(np.asarray(jnp.max(jnp.abs(s.data.qvel), axis=-1)))
        terminated += int(np.sum(np.asarray(s.terminated)))
        diverged += int(np.sum(np.asarray(s.metrics["episode/diverged"])))
    v = np.stack(peaks)
    q50, q99, q999 = np.quantile(v, [0.5, 0.99, 0.999])
    return {"robot": robot, "envs": envs, "steps": steps, "action_std": std,
            "max_abs_qvel_p50": float(q50), "p99": float(q99), "p99_9": float(q999),
            "max": float(v.max()), "terminations": terminated, "diverged_steps": diverged,
            "max_speed_bound": env.cfg.termination.max_speed}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", default="go1,cassie,trona1w")
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--steps", type=int, default=250)
    ap.add_argument("--std", type=float, default=1.5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    rows = [probe(r, a.envs, a.steps, a.std, a.seed) for r in a.robots.split(",")]
    print_table(rows, ["robot", "max_abs_qvel_p50", "p99", "p99_9", "max", "terminations",
                       "diverged_steps", "max_speed_bound"])
    write_json(rows, a.out / "max_speed_probe.json" if a.out else None,
               {**run_metadata(), "device": device_name(), "argv": sys.argv})


if __name__ == "__main__":
    main()
