"""Compare training runs at equal iterations: a table of metric means over iteration windows
(printed, and written as JSON) and one panel per metric with every run overlaid.

    python experiments/compare_runs.py NAME=RUN_DIR [NAME=RUN_DIR ...] --out DIR
        [--metrics model/loss,model/recon_depth,...] [--windows 50-100,250-300]

Equal iterations mean equal env steps and equal sequences for the internal model when the
runs share envs x steps per env and model_updates x model_batch (an A/B of how those
sequences are split into gradient steps, say). Without --windows the table uses the last
100 iterations that every run reached.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from viploco.training.logging import read_jsonl

DEFAULT_METRICS = ("episode/return", "model/loss", "model/reward_nll", "model/value_nll",
                   "model/kl", "model/cloning_nll", "model/com_prior_mse", "model/recon_depth",
                   "model/recon_proprio", "perf/iteration_s")


def _window(text: str) -> tuple[int, int]:
    """'LO-HI' -> (LO, HI); ValueError naming the expected form otherwise."""
    parts = text.split("-")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise ValueError(f"window {text!r}: write LO-HI, e.g. 250-300")
    lo, hi = int(parts[0]), int(parts[1])
    if lo >= hi:
        raise ValueError(f"window {text!r}: LO must be below HI")
    return lo, hi


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="NAME=RUN_DIR (a folder holding metrics.jsonl)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--metrics", default=",".join(DEFAULT_METRICS))
    ap.add_argument("--windows", default="", help="comma-separated LO-HI iteration windows")
    a = ap.parse_args()
    runs: dict[str, dict[int, dict]] = {}
    for spec in a.runs:
        name, sep, folder = spec.partition("=")
        if not sep:
            ap.error(f"run {spec!r}: write NAME=RUN_DIR")
        runs[name] = {int(r["step"]): r for r in read_jsonl(Path(folder) / "metrics.jsonl")}
    metrics = [m for m in a.metrics.split(",") if m]
    reached = min(max(r) for r in runs.values()) + 1
    try:
        windows = ([_window(w) for w in a.windows.split(",")] if a.windows
                   else [(max(reached - 100, 0), reached)])
    except ValueError as e:
        ap.error(str(e))

    def mean(rows: dict[int, dict], key: str, lo: int, hi: int) -> float | None:
        vals = [rows[i][key] for i in range(lo, hi) if i in rows and key in rows[i]]
        return float(np.mean(vals)) if vals else None

    table = [{"window": f"{lo}-{hi}", "metric": m,
              **{name: mean(rows, m, lo, hi) for name, rows in runs.items()}}
             for lo, hi in windows for m in metrics]
    names = list(runs)
    print(f"{'iterations':>10s} {'metric':28s} " + " ".join(f"{n:>12s}" for n in names))
    for row in table:
        cells = " ".join(f"{row[n]:12.4g}" if row[n] is not None else f"{'-':>12s}"
                         for n in names)
        print(f"{row['window']:>10s} {row['metric']:28s} {cells}")
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "comparison.json").write_text(json.dumps(
        {"runs": {n: s.partition("=")[2] for n, s in zip(names, a.runs)},
         "iterations_reached": {n: max(r) + 1 for n, r in runs.items()}, "rows": table},
        indent=2))
    cols = 3
    nrows = -(-len(metrics) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(5 * cols, 3.2 * nrows), squeeze=False)
    for ax, m in zip(axes.flat, metrics):
        for name, rows in runs.items():
            # iteration 0's timings include compilation
            it = np.array(sorted(i for i in rows if m in rows[i]
                                 and not (m.startswith("perf/") and i == 0)))
            if len(it):
                ax.plot(it, [rows[i][m] for i in it], lw=0.8, label=name)
        ax.set_title(m, fontsize=9)
        ax.set_xlabel("iteration", fontsize=8)
        if m.startswith("model/") and m not in ("model/reward_nll", "model/value_nll"):
            ax.set_yscale("log")
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(metrics):]:
        ax.set_visible(False)
    fig.tight_layout()
    fig.savefig(a.out / "comparison.png", dpi=110)
    print(f"wrote {a.out / 'comparison.json'} and {a.out / 'comparison.png'}")


if __name__ == "__main__":
    main()
