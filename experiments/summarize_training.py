"""One JSON row summarising a training run (issue 4 evidence) from its metrics.jsonl.

    python experiments/summarize_training.py RUN_DIR --device "NVIDIA H100 80GB HBM3" \
        --command "viploco-train ..." --out experiments/results/<dir>/train_go1.json

``env_steps_per_s`` is end to end: env steps of the logged iterations over their summed
iteration wall time (``perf/iteration_s``; since session 40, with one iteration running
ahead between checkpoints, from the previous iteration's end to this one's, after a save
from this one's dispatch; rollout with the internal model in the loop, PPO and model updates;
the first iteration, which carries the compilation, is left out and reported separately as
``first_iteration_s``; so is the first iteration of every ``--resume`` segment).
``env_steps_per_s_wall`` is the same over wall-clock time instead: what happens between
iterations (checkpoint saves and policy exports every ``checkpoint_every`` iterations,
logging) is included; per ``--resume`` segment, from the end of its first iteration to the
end of its last. ``tracking_lin_fraction`` is the mean lin-vel tracking reward per step over
the last 10 % of iterations divided by its maximum (scale x policy dt).
``wall_minutes`` sums the segments of a run continued with ``--resume``; the last return is
that of the last iteration in which episodes finished.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
from pathlib import Path

import numpy as np

from viploco.robots.spec import load_spec
from viploco.training.logging import read_jsonl


def summarize(run: Path) -> dict:
    rows = read_jsonl(run / "metrics.jsonl")
    if len(rows) < 2:
        raise SystemExit(f"{run}: fewer than 2 logged iterations")
    cfg = json.loads((run / "config.json").read_text())["experiment"]
    robot, envs = cfg["robot"], cfg["train"]["num_envs"]
    steps_per_iter = envs * cfg["ppo"]["steps_per_env"]
    spec = load_spec(robot)
    phys = cfg["env"]["physics"]
    dt = phys["timestep"] * phys["decimation"]
    track_max = spec.reward_scales["tracking_lin"] * dt
    tail = rows[-max(1, len(rows) // 10):]

    def last(key: str) -> float:
        v = rows[-1].get(key)
        return float("nan") if v is None else float(v)

    def first(key: str) -> float:
        v = rows[0].get(key)
        return float("nan") if v is None else float(v)

    def last_finished(key: str) -> float:
        """Last value logged in an iteration in which episodes finished (0 is logged when
        none did)."""
        for r in reversed(rows):
            if r.get("episode/count", 1) and r.get(key) is not None:
                return float(r[key])
        return float("nan")

    # --resume segments [a, b): perf/wall_s restarts at 0 in each. The run's wall time sums
    # the segments' last values; the first iteration of each carries a compilation and is
    # left out of both rates.
    nan = float("nan")
    t_wall = [r.get("perf/wall_s", nan) for r in rows]
    starts = [i for i in range(len(rows)) if i == 0 or t_wall[i] < t_wall[i - 1]]
    segments = list(zip(starts, starts[1:] + [len(rows)]))
    wall_s = sum(t_wall[b - 1] for _, b in segments)
    seg_wall = sum(t_wall[b - 1] - t_wall[a] for a, b in segments)
    it_s = np.array([r["perf/iteration_s"] for i, r in enumerate(rows) if i not in starts])

    levels = {k.split("/", 1)[1]: (first(k), last(k)) for k in rows[-1]
              if k.startswith("terrain/level_") and math.isfinite(last(k))}
    peak = [r.get("perf/peak_device_mem_gb") for r in rows if r.get("perf/peak_device_mem_gb")]
    return {
        "robot": robot, "envs": envs, "iterations": len(rows),
        "env_steps": last("perf/env_steps"),
        "env_steps_per_s": (float(steps_per_iter * len(it_s) / it_s.sum()) if it_s.size
                            else nan),
        "env_steps_per_s_wall": (float(steps_per_iter * len(it_s) / seg_wall) if seg_wall > 0
                                 else nan),
        "first_iteration_s": float(rows[0]["perf/iteration_s"]),
        "peak_gpu_mem_gb": float(max(peak)) if peak else float("nan"),
        "wall_minutes": wall_s / 60.0,
        "mean_terrain_level": last("terrain/mean_level"),
        "terrain_level_first_last": levels,
        "episode_return_first_last": (first("episode/return"), last_finished("episode/return")),
        "tracking_lin_fraction": float(np.mean([r["reward/tracking_lin"] for r in tail])
                                       / track_max),
        "tracking_lin_fraction_first": float(rows[0]["reward/tracking_lin"] / track_max),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("run", type=Path)
    ap.add_argument("--device", required=True)
    ap.add_argument("--command", required=True)
    ap.add_argument("--out", type=Path)
    a = ap.parse_args()
    row = {"device": a.device, **summarize(a.run)}
    doc = {"meta": {"command": a.command, "device": a.device,
                    "summarized": datetime.datetime.now(datetime.UTC).isoformat(
                        timespec="seconds")},
           "rows": [row]}
    text = json.dumps(doc, indent=2, default=lambda x: None if isinstance(x, float)
                      and math.isnan(x) else x)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
