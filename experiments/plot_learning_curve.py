"""Plot a training run's learning curve from its metrics.jsonl.

    python experiments/plot_learning_curve.py RUN_DIR/metrics.jsonl OUT.png [--title T]

Panels: mean episodic return, lin-vel tracking term, terrain level per type (episode length
for runs without a curriculum), PPO KL and entropy, every internal-model loss term (log
scale), env steps/s. The return and reward panels are clipped to the 0.5-99.5 % range of
their values when a few outliers (e.g. one iteration with a diverged simulation) would
otherwise flatten the curve; the panel title then says so.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from viploco.training.logging import read_jsonl


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("metrics", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--title", default="")
    a = ap.parse_args()
    rows = read_jsonl(a.metrics)
    it = np.array([r["step"] for r in rows])

    def col(k):
        return np.array([r.get(k, np.nan) for r in rows], dtype=float)

    def robust_ylim(x, *series):
        """Clip the y-range to the 0.5-99.5 % quantiles when outliers stretch it > 5x."""
        v = np.concatenate([c[np.isfinite(c)] for c in series])
        if v.size < 20:
            return False
        lo, hi = np.quantile(v, [0.005, 0.995])
        pad = 0.1 * max(hi - lo, 1e-9)
        if (v.max() - v.min()) > 5 * (hi - lo + 2 * pad):
            x.set_ylim(lo - pad, hi + pad)
            return True
        return False

    fig, ax = plt.subplots(2, 3, figsize=(15, 7.5))
    ax[0, 0].plot(it, col("episode/return"), lw=0.8)
    clipped = robust_ylim(ax[0, 0], col("episode/return"))
    ax[0, 0].set_title("mean episodic return (finished episodes)"
                       + (" [y clipped to 0.5-99.5 %]" if clipped else ""))
    ax[0, 1].plot(it, col("reward/tracking_lin"), lw=0.8, label="tracking_lin (scaled, per step)")
    ax[0, 1].plot(it, col("train/reward_per_step"), lw=0.8, label="total reward per step")
    ax[0, 1].legend(fontsize=8)
    clipped = robust_ylim(ax[0, 1], col("reward/tracking_lin"), col("train/reward_per_step"))
    ax[0, 1].set_title("reward per policy step" + (" [y clipped to 0.5-99.5 %]" if clipped else ""))
    levels = [k for k in rows[-1] if k.startswith("terrain/level_") and np.isfinite(col(k)).any()]
    for k in levels:
        ax[0, 2].plot(it, col(k), lw=0.8, label=k.split("_", 1)[1])
    if levels:
        ax[0, 2].set_title("terrain level per type")
        ax[0, 2].legend(fontsize=7, ncol=2)
    else:  # no curriculum (e.g. --terrain flat): how long episodes last instead
        ax[0, 2].plot(it, col("episode/length"), lw=0.8)
        ax[0, 2].set_title("mean episode length [policy steps] (finished episodes)")
    ax[1, 0].plot(it, col("ppo/approx_kl"), lw=0.8, label="approx KL")
    ax[1, 0].plot(it, col("ppo/lr") * 100, lw=0.8, label="lr x100")
    ax[1, 0].set_yscale("log")
    ax[1, 0].legend(fontsize=8)
    ax[1, 0].set_title("PPO")
    for k in rows[-1]:
        if k.startswith("model/") and any(s in k for s in ("nll", "mse", "kl_loss", "recon",
                                                              "consistency", "loss")):
            v = col(k)
            if np.nanmax(np.abs(v)) > 0:
                ax[1, 1].plot(it, np.abs(v), lw=0.8, label=k[6:])
    ax[1, 1].set_yscale("log")
    ax[1, 1].legend(fontsize=6, ncol=2)
    ax[1, 1].set_title("internal-model loss terms (|value|)")
    ax[1, 2].plot(it, col("perf/env_steps_per_s"), lw=0.8)
    ax[1, 2].set_title("env steps/s (end to end)")
    for x in ax.flat:
        x.set_xlabel("iteration")
        x.grid(alpha=0.3)
    fig.suptitle(a.title)
    fig.tight_layout()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=110)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
