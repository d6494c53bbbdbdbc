"""Evaluation rollout split over all devices vs on one, in one process.

Why: ``viploco-eval`` splits its parallel episodes over every device when their number
divides by the device count (``viploco.evaluation.evaluate``). This times the same
:class:`GridRunner` rollout both ways (standing Go1 on climb tiles, scripted nominal pose,
no randomisation) after a warm-up run each. On CPU, force devices with
``XLA_FLAGS=--xla_force_host_platform_device_count=N``.

Run: ``python experiments/bench/eval_devices_bench.py --episodes 16 --out DIR``; writes
DIR/eval_devices.json and prints a table.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import time
from pathlib import Path

import numpy as np

from viploco.bench.common import device_name, print_table, run_metadata, write_json
from viploco.env.config import EnvConfig, RandomizationConfig
from viploco.env.factory import build_env
from viploco.evaluation.controller import scripted_controller
from viploco.terrain.types import TerrainType

ev = importlib.import_module("viploco.evaluation.evaluate")  # the module, not the function


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=16, help="episodes per cell (2 cells)")
    ap.add_argument("--episode-s", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()

    cfg = ev.EvalConfig(terrains=(TerrainType.CLIMB,), levels=(1, 8), episodes=args.episodes,
                        env=EnvConfig(episode_length_s=args.episode_s,
                                      randomization=RandomizationConfig(enabled=False)))
    env = build_env("go1", terrain="climb", cfg=cfg.env_config(), curriculum=False)
    ctrl = scripted_controller(np.zeros(env.action_size))
    cells = [(TerrainType.CLIMB, lv) for lv in cfg.levels]
    split = ev.GridRunner(env, ctrl, len(cells), cfg.episodes)
    ev._batch_mesh = lambda batch: None  # the same rollout, one device
    single = ev.GridRunner(env, ctrl, len(cells), cfg.episodes)
    rows = []
    for name, runner in (("all devices", split), ("one device", single)):
        runner(cells, cfg.seed)  # compile + warm-up
        t0 = time.perf_counter()
        for _ in range(args.repeats):
            runner(cells, cfg.seed)
        s = (time.perf_counter() - t0) / args.repeats
        devices = 1 if runner.mesh is None else runner.mesh.devices.size
        rows.append({"mode": name, "devices": devices, "envs": runner.batch,
                     "steps": runner.max_steps, "s_per_rollout": s})
    rows[0]["speedup_vs_one_device"] = rows[1]["s_per_rollout"] / rows[0]["s_per_rollout"]
    meta = {**run_metadata(), "device": device_name(), "cpu_count": os.cpu_count(),
            "argv": sys.argv}
    print(f"evaluation rollout, go1 climb, {meta['device']} x {meta['num_devices']}")
    print_table(rows, ["mode", "devices", "envs", "steps", "s_per_rollout"])
    write_json(rows, Path(args.out) / "eval_devices.json" if args.out else None, meta)

if __name__ == "__main__":
    main()
