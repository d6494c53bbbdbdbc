"""Figures: success rate / return vs level (Fig. 4 style) and predicted vs actual CoM height
(Fig. 5 style). matplotlib with the Agg backend (no display needed)."""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import MaxNLocator

from viploco.env.factory import terrain_name
from viploco.evaluation import stats
from viploco.evaluation.controller import COM_HEIGHT_INDEX
from viploco.evaluation.evaluate import EpisodeTrace, load_trace, read_results
from viploco.terrain.types import TerrainType
from viploco.training.rundir import atomic_open

NO_PLANNER = ("", "none", "no", "off", "null")
"""``planner`` labels that mean "policy only" (the line is labelled by the method alone)."""


def _save(fig: plt.Figure, out_png: Path) -> Path:
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        with atomic_open(out) as f:
            fig.savefig(f, dpi=120, bbox_inches="tight", format="png")
    finally:
        plt.close(fig)
    return out


def line_label(row: dict[str, Any], with_robot: bool = False) -> str:
    """Legend label of a row: its ``label`` when it has one (set by viploco-compare), else
    "method" or "method + planner"; prefixed by the robot if asked."""
    if row.get("label"):
        return f"{row.get('robot', '?')}: {row['label']}" if with_robot else str(row["label"])
    method = str(row.get("method", "?"))
    planner = row.get("planner")
    label = method if planner is None or str(planner).lower() in NO_PLANNER else (
        f"{method} + {planner}")
    return f"{row.get('robot', '?')}: {label}" if with_robot else label


def _terrain_order(names: Sequence[str]) -> list[str]:
    rank = {terrain_name(t): int(t) for t in TerrainType}
    return sorted(set(names), key=lambda n: (rank.get(n, len(rank)), n))


def _episode_interval(row: dict[str, Any], key: str) -> tuple[float, float]:
    """95 % interval over one row's episodes: Wilson for a rate, Student t for a mean return."""
    n = int(row.get("episodes") or 0)
    if n < 1:
        return math.nan, math.nan
    if key == "success_rate":
        ci = stats.wilson(stats.successes(float(row[key]), n), n)
    else:
        std = row.get("std_return")
        if std is None:
            return math.nan, math.nan
        ci = stats.mean_interval(float(row[key]), float(std), n)
    return ci.low, ci.high


def bands(rows: Sequence[dict[str, Any]], key: str
          ) -> dict[tuple[str, str], dict[int, tuple[float, float, float]]]:
    """{(line label, terrain): {level: (value, low, high)}} of ``key`` ("success_rate" or
    "mean_return"). A cell held by one row gets the 95 % interval over its episodes; a cell
    repeated over several rows (files: seeds) gets their mean +- 1 std over the rows."""
    with_robot = len({r.get("robot") for r in rows}) > 1
    acc: dict[tuple[str, str], dict[int, list[dict[str, Any]]]] = defaultdict(
        lambda: defaultdict(list))
    for r in rows:
        if r.get(key) is not None:
            acc[(line_label(r, with_robot), str(r["terrain"]))][int(r["level"])].append(r)
    out: dict[tuple[str, str], dict[int, tuple[float, float, float]]] = {}
    for line, cells in acc.items():
        out[line] = {}
        for lv, rs in sorted(cells.items()):
            values = np.array([float(r[key]) for r in rs])
            mean = float(values.mean())
            if len(rs) == 1:
                out[line][lv] = (mean, *_episode_interval(rs[0], key))
            else:
                std = float(values.std())
                out[line][lv] = (mean, mean - std, mean + std)
    return out


def plot_success_return(results_files: Sequence[Path], out_png: Path,
                        title: str | None = None,
                        labels: Sequence[str] | None = None) -> Path:
    """Fig. 4: one column per terrain; top row success rate [%] vs level, bottom row mean
    return vs level; one line per (method, planner) (and robot, when several) over all
    files, or per entry of ``labels`` (one per file) when given. Bands (:func:`bands`): the
    95 % interval over a cell's episodes (Wilson for success), or +-1 std over files where a
    cell is repeated across files (seeds); a note under the legend says which."""
    if labels is not None and len(labels) != len(results_files):
        raise ValueError(f"{len(labels)} labels for {len(results_files)} results files; give "
                         "one label per file")
    rows: list[dict[str, Any]] = []
    for i, f in enumerate(results_files):
        file_rows = read_results(Path(f))
        rows += file_rows if labels is None else [{**r, "label": labels[i]} for r in file_rows]
    if not rows:
        raise ValueError(f"no result rows in {[str(f) for f in results_files]}")
    terrains = _terrain_order([str(r["terrain"]) for r in rows])
    success, returns = bands(rows, "success_rate"), bands(rows, "mean_return")
    with_robot = len({r.get("robot") for r in rows}) > 1
    cell_rows = Counter((line_label(r, with_robot), str(r["terrain"]), int(r["level"]))
                        for r in rows)
    repeated = any(n > 1 for n in cell_rows.values())
    lines = sorted({label for label, _ in success} | {label for label, _ in returns})
    colors = {lb: plt.get_cmap("tab10")(i % 10) for i, lb in enumerate(lines)}
    # one marker shape per method, hollow after the first: equal values stay visible
    markers = {lb: ("o", "s", "^", "D", "v", "P")[i % 6] for i, lb in enumerate(lines)}
    hollow = {lb: i > 0 for i, lb in enumerate(lines)}
    ncol = len(terrains)
    fig, axes = plt.subplots(2, ncol, figsize=(3.0 * ncol + 0.5, 5.6), squeeze=False,
                             sharex="col")
    for j, terrain in enumerate(terrains):
        for i, (table, scale) in enumerate(((success, 100.0), (returns, 1.0))):
            ax = axes[i, j]
            for label in lines:
                cells = table.get((label, terrain))
                if not cells:
                    continue
                lv = np.array(list(cells))
                mean, low, high = (np.array([cells[k][i] for k in cells]) * scale
                                   for i in range(3))
                ax.plot(lv, mean, marker=markers[label], ms=5 if hollow[label] else 3.5,
                        mfc="none" if hollow[label] else colors[label], lw=1.5,
                        color=colors[label], label=label)
                if np.any(np.isfinite(low) & (high > low)):
                    if len(lv) == 1:  # a band over one level has no width: an error bar
                        ax.errorbar(lv, mean, yerr=[mean - low, high - mean], fmt="none",
                                    ecolor=colors[label], elinewidth=1.0, capsize=4, alpha=0.6)
                    else:
                        ax.fill_between(lv, low, high, color=colors[label], alpha=0.15, lw=0)
            ax.grid(alpha=0.3)
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            shown = sorted({lv for (_, t), cells in table.items() if t == terrain for lv in cells})
            if len(shown) == 1:  # one level: centre it instead of a ±0.05 axis around it
                ax.set_xticks(shown)
                ax.set_xlim(shown[0] - 0.5, shown[0] + 0.5)
            if i == 0:
                ax.set_title(terrain.replace("_", " "))
                ax.set_ylim(-5, 105)
            else:
                ax.set_xlabel("level")
        axes[0, 0].set_ylabel("success rate [%]")
        axes[1, 0].set_ylabel("mean return")
    seen: dict[str, Any] = {}
    for ax in axes.ravel():
        for handle, name in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(name, handle)
    fig.legend(list(seen.values()), list(seen.keys()), loc="lower center",
               ncol=min(len(seen), 5), frameon=False, bbox_to_anchor=(0.5, -0.02))
    fig.text(0.5, -0.05, "bands / bars: 95 % interval over episodes (Wilson for success)" + (
        "; ±1 std over files where a cell repeats across files" if repeated else ""),
        ha="center", fontsize=8, color="0.35")
    if title:
        fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return _save(fig, out_png)


def prediction_series(tr: EpisodeTrace, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(times [s], predicted CoM heights [m]) of the predictions ``k`` prediction steps
    ahead. The controller predicts every ``prediction_stride`` policy steps (at t = 0,
    stride, 2·stride, ...: the internal model's ticks) and holds that prediction in between,
    so only the entries at those times are fresh: the prediction made at time t for step k
    lands at t + k · stride · dt. Entries past the episode's end are dropped."""
    pred = tr.predicted_com
    made = np.arange(0, pred.shape[0], tr.prediction_stride)
    times = (made + k * tr.prediction_stride) * tr.dt
    keep = times <= tr.time[-1] + 1e-9
    return times[keep], pred[made[keep], k, COM_HEIGHT_INDEX]


def plot_com_prediction(trace: EpisodeTrace | Path, out_png: Path,
                        horizons: Sequence[int] | None = None, title: str | None = None) -> Path:
    """Fig. 5: actual base (CoM-state) height over the episode (black) vs the planner's
    predictions made ``k`` prediction steps earlier (red: k = 1, one step ahead; lighter
    dashed: the other ``horizons``, default (1, H)); see :func:`prediction_series` for
    which entries are used and when they land. Without predictions only the actual
    height is drawn. The terrain surface under the base is drawn in grey for reference."""
    tr = load_trace(Path(trace)) if not isinstance(trace, EpisodeTrace) else trace
    t = tr.time
    fig, ax = plt.subplots(figsize=(7.0, 3.2))
    ground = _surface_under(tr)
    if ground is not None:
        ax.fill_between(t, np.minimum(ground.min(), tr.base_height.min()) - 0.05, ground,
                        color="0.85", lw=0, label="terrain under base")
    ax.plot(t, tr.base_height, color="k", lw=1.8, label="actual")
    pred = tr.predicted_com
    if pred is not None and pred.shape[1] > 1:
        h_max = pred.shape[1] - 1
        ks = sorted({1, h_max}) if horizons is None else sorted(set(int(k) for k in horizons))
        bad = [k for k in ks if not 1 <= k <= h_max]
        if bad:
            raise ValueError(f"horizons {bad} outside 1..{h_max} (the trace predicts H={h_max} "
                             "steps)")
        for n, k in enumerate(ks):
            shift = k * tr.prediction_stride
            times, heights = prediction_series(tr, k)
            ax.plot(times, heights, color="tab:red",
                    lw=1.4 if n == 0 else 1.0, ls="-" if n == 0 else "--",
                    alpha=1.0 if n == 0 else 0.55,
                    label=f"predicted {k} step{'s' if k > 1 else ''} ahead "
                          f"({shift * tr.dt:.2f} s)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("base height [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8, frameon=False)
    outcome = "success" if tr.success else ("fell" if tr.terminated else "no success")
    ax.set_title(title if title is not None else f"CoM height ({outcome})")
    fig.tight_layout()
    return _save(fig, out_png)


def _surface_under(tr: EpisodeTrace) -> np.ndarray:
    """(L,) height [m] of the terrain surface under the base, counting only boxes whose
    bottom is below the base (so a crawl bar overhead is not "the ground")."""
    import jax
    import jax.numpy as jnp

    from viploco.terrain import queries

    ter = tr.terrain
    center, half, rot = (jnp.asarray(x) for x in (ter.box_center, ter.box_half, ter.box_rot))
    bottom = center[:, 2] - jnp.sum(jnp.abs(rot[:, 2, :]) * half, axis=-1)  # (NB,)
    active = jnp.asarray(ter.box_active, bool)

    def one(p: jax.Array) -> jax.Array:
        below = active & (bottom < p[2])
        return queries.surface_height_arrays(center, half, rot, below,
                                             jnp.asarray(ter.ground_z), p[None, 0:2])[0]

    return np.asarray(jax.vmap(one)(jnp.asarray(tr.qpos[:, 0:3], jnp.float32)))
