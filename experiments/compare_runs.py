"""Compare training runs at equal iterations: a table of metric means over iteration windows
(printed, and written as JSON) and one panel per metric with every run overlaid.

    python experiments/compare_runs.py NAME=RUN_DIR[,RUN_DIR...] [NAME=... ...] --out DIR
        [--metrics model/loss,model/recon_depth,...] [--windows 50-100,250-300]
        [--baseline NAME] [--smooth K]

Several run folders in one arm are seeds: the table holds the mean over seeds of each
seed's window mean (the JSON also each seed's value and the std), the plot the mean curve
with a min-max band over seeds. With --baseline, every other arm's difference to it per
window and metric, with Welch's 95 % interval over seeds (seeds unpaired; needs 2 seeds per
arm), is printed and written as the JSON's "differences".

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

from viploco.cli.compare import UsageError, labelled_arms
from viploco.evaluation import stats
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
    ap.add_argument("runs", nargs="+",
                    help="NAME=RUN_DIR[,RUN_DIR...] (folders holding metrics.jsonl; several = seeds)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--metrics", default=",".join(DEFAULT_METRICS))
    ap.add_argument("--windows", default="", help="comma-separated LO-HI iteration windows")
    ap.add_argument("--baseline", default="", help="arm NAME the others are compared with")
    ap.add_argument("--smooth", type=int, default=1,
                    help="moving-average width of the plotted curves [iterations]")
    a = ap.parse_args()
    try:
        folders = labelled_arms(a.runs)
    except UsageError as e:
        ap.error(str(e))
    arms = {name: [{int(r["step"]): r for r in read_jsonl(Path(f) / "metrics.jsonl")}
                   for f in paths] for name, paths in folders.items()}
    if a.baseline and a.baseline not in arms:
        ap.error(f"--baseline {a.baseline!r} is none of the arms {list(arms)}")
    if a.smooth < 1:
        ap.error("--smooth must be >= 1")
    metrics = [m for m in a.metrics.split(",") if m]
    reached = min(max(r) for runs in arms.values() for r in runs) + 1
    try:
        windows = ([_window(w) for w in a.windows.split(",")] if a.windows
                   else [(max(reached - 100, 0), reached)])
    except ValueError as e:
        ap.error(str(e))

    def mean(rows: dict[int, dict], key: str, lo: int, hi: int) -> float | None:
        vals = [rows[i][key] for i in range(lo, hi) if i in rows and key in rows[i]]
        return float(np.mean(vals)) if vals else None

    per_seed = {(lo, hi, m, name): [v for r in runs if (v := mean(r, m, lo, hi)) is not None]
                for lo, hi in windows for m in metrics for name, runs in arms.items()}
    table = [{"window": f"{lo}-{hi}", "metric": m,
              **{name: (float(np.mean(v)) if (v := per_seed[(lo, hi, m, name)]) else None)
                 for name in arms},
              "seeds": {name: per_seed[(lo, hi, m, name)] for name in arms},
              "std_over_seeds": {name: (float(np.std(v)) if (v := per_seed[(lo, hi, m, name)])
                                        else None) for name in arms}}
             for lo, hi in windows for m in metrics]
    names = list(arms)
    print(f"{'iterations':>10s} {'metric':28s} " + " ".join(f"{n:>12s}" for n in names))
    for row in table:
        cells = " ".join(f"{row[n]:12.4g}" if row[n] is not None else f"{'-':>12s}"
                         for n in names)
        print(f"{row['window']:>10s} {row['metric']:28s} {cells}")
    differences = []
    if a.baseline:
        print(f"\ndifference to {a.baseline} (mean over seeds, Welch 95 % interval over seeds)")
        for lo, hi in windows:
            for m in metrics:
                b = per_seed[(lo, hi, m, a.baseline)]
                for name in names:
                    v = per_seed[(lo, hi, m, name)]
                    if name == a.baseline or not v or not b:
                        continue
                    ci = stats.welch_difference(*stats.spread(v), *stats.spread(b))
                    differences.append({"window": f"{lo}-{hi}", "metric": m, "arm": name,
                                        "baseline": a.baseline, "seeds": len(v),
                                        "seeds_baseline": len(b), "diff": ci.estimate,
                                        "low": ci.low, "high": ci.high,
                                        "excludes_zero": bool(ci.excludes_zero())})
                    print(f"{lo:>4d}-{hi:<5d} {m:28s} {name:>10s} {ci.estimate:+10.4g} "
                          f"({ci.low:+.4g}, {ci.high:+.4g})"
                          + ("  *" if ci.excludes_zero() else ""))
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "comparison.json").write_text(json.dumps(
        {"runs": folders,
         "iterations_reached": {n: [max(r) + 1 for r in runs] for n, runs in arms.items()},
         "rows": table, "differences": differences}, indent=2))
    cols = 3
    nrows = -(-len(metrics) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(5 * cols, 3.2 * nrows), squeeze=False)
    for ax, m in zip(axes.flat, metrics):
        for name, runs in arms.items():
            # iterations every seed logged; iteration 0's timings include compilation
            it = sorted(set.intersection(*[{i for i in r if m in r[i]} for r in runs])
                        - ({0} if m.startswith("perf/") else set()))
            if not it:
                continue
            curves = np.array([[r[i][m] for i in it] for r in runs], dtype=float)
            if a.smooth > 1 and curves.shape[1] >= a.smooth:
                kernel = np.ones(a.smooth) / a.smooth
                curves = np.array([np.convolve(c, kernel, mode="valid") for c in curves])
                it = it[a.smooth - 1:]
            color = f"C{names.index(name) % 10}"  # one colour per arm in every panel
            ax.plot(it, curves.mean(axis=0), lw=0.8, color=color,
                    label=name + (f" ({len(runs)} seeds)" if len(runs) > 1 else ""))
            if len(runs) > 1:
                ax.fill_between(it, curves.min(axis=0), curves.max(axis=0), color=color,
                                alpha=0.15, lw=0)
        ax.set_title(m, fontsize=9)
        ax.set_xlabel("iteration", fontsize=8)
        if m.startswith("model/") and m not in ("model/reward_nll", "model/value_nll"):
            ax.set_yscale("log")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(metrics):]:
        ax.set_visible(False)
    fig.tight_layout()
    fig.savefig(a.out / "comparison.png", dpi=110)
    print(f"wrote {a.out / 'comparison.json'} and {a.out / 'comparison.png'}")


if __name__ == "__main__":
    main()
