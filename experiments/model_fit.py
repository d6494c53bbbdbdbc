"""How well a policy's internal model estimates the kinodynamic state x, entry by entry.

Rolls the policy (actor mean, no planner) out in its own training env (the curriculum's
tiles at level 0 unless ``--terrain`` names one type) for ``--model-steps`` model steps. At
every model step it compares the posterior x of Alg. 1 (``imagine_augment``, what the
actor's feature and the planner's x_0 are) with the training target of that step
(``viploco.model.frames.com_targets``: the env's com_state in the model's anchor
convention). It prints the RMSE per group of entries next to the target's own spread (the
RMSE of always predicting the target's mean), and writes JSON.

With ``--traces DIR`` nothing is rolled out: the level-0 traces that ``viploco-eval
--planner mppi`` wrote (``DIR/trace_*_L0.npz``, env 0's first episode per terrain) give the
planner's x_0 at each model step against the state then, for the entries a trace holds
(base height, roll and pitch, joint positions). This reads a GPU evaluation on any machine.

    python experiments/model_fit.py --checkpoint <bundle or run> [--envs 64]
        [--model-steps 60] [--terrain slope] [--out fit.json]
    python experiments/model_fit.py --traces <eval dir>/traces [--k-max 8] [--out fit.json]
    python experiments/model_fit.py --plot fit.png label=fit_a.json label=fit_b.json ...
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

GROUPS = (("base height z [m]", [2]), ("roll, pitch [rad]", [3, 4]),
          ("lin vel x, y (heading frame) [m/s]", [6, 7]), ("lin vel z [m/s]", [8]),
          ("ang vel [rad/s]", [9, 10, 11]))


def groups(dx: int) -> list[tuple[str, list[int]]]:
    """(name, indices) of x's entry groups for a state of size dx = 12 + 2 nj."""
    nj = (dx - 12) // 2
    return [*GROUPS, ("joint pos [rad]", list(range(12, 12 + nj))),
            ("joint vel [rad/s]", list(range(12 + nj, dx)))]


def rollout(trainer, bundle, key: jax.Array, model_steps: int, terrain_type: int | None):
    """(post_x, target, states): the posterior x and its target (K, B, dx) over
    ``model_steps`` model steps (the anchored entries are 0 in both, as in the loss), and the
    posterior model states themselves (a ``ModelState`` of (K, B, ...) arrays, the planner's
    y_0 at each step)."""
    from viploco import model as im
    from viploco.model.frames import com_targets
    from viploco.training.networks import actor_dist

    e, cfg = trainer.env, trainer.cfg
    B, decim = cfg.train.num_envs, trainer.decim
    k_env, k_roll = jax.random.split(key)
    if terrain_type is None:
        env_state = jax.jit(jax.vmap(e.reset))(jax.random.split(k_env, B))
    else:
        from viploco.evaluation.evaluate import cell_tiles
        k_tiles, k_eps = jax.random.split(k_env)
        # the env's own tile geometry (the robot's, as the evaluator uses it)
        tiles = cell_tiles(terrain_type, 0, jax.random.split(k_tiles, B), e.terrain.cfg.tiles)
        env_state = jax.jit(jax.vmap(e.reset_with_terrain))(jax.random.split(k_eps, B), tiles)
    mp, ac, norm = bundle.model_params, bundle.ac_params, bundle.normalizer
    step_env = jax.vmap(e.step, in_axes=(0, 0, None))

    @jax.jit
    def model_step(carry, k):
        env_state, y, prev_a, first = carry
        o = env_state.obs
        X, y = im.imagine_augment(mp, y, prev_a, o.proprio, o.depth, first, None, k)
        feat = trainer.model_feature(y, X)
        rec = (y.x, o.com_state, first, y)
        a0 = jnp.zeros((B, trainer.num_actions))
        nxt_first = jnp.zeros((B,), bool)
        for j in range(decim):
            pobs = trainer.policy_obs(norm, env_state, feat)
            a = actor_dist(ac, pobs).mean()
            if j == 0:
                a0 = jnp.clip(a, -e.spec.action_clip, e.spec.action_clip)
            env_state = step_env(env_state, a, j == decim - 1)
            nxt_first = nxt_first | env_state.done
            feat = jnp.where(env_state.done[:, None], trainer.initial_feature(mp, B), feat)
        return (env_state, y, a0, nxt_first), rec

    carry = (env_state, im.initial_state(mp, B), jnp.zeros((B, trainer.num_actions)),
             jnp.ones((B,), bool))
    recs = []
    for k in jax.random.split(k_roll, model_steps):
        carry, rec = model_step(carry, k)
        recs.append(jax.device_get(rec))
    post_x = np.stack([r[0] for r in recs])
    com = np.stack([r[1] for r in recs])
    first = np.stack([r[2] for r in recs])
    post_target, _, _ = com_targets(jnp.asarray(com), jnp.asarray(first),
                                    cfg.model.heading_frame, trainer.model_dims.unbounded_joints)
    states = jax.tree.map(lambda *a: np.stack(a), *[r[3] for r in recs])
    return post_x, np.asarray(post_target), states


def table(post_x: np.ndarray, target: np.ndarray,
          entry_groups: list[tuple[str, list[int]]] | None = None
          ) -> list[dict[str, float | str]]:
    """One row per group of entries of (K, B, d) estimates against their targets: the
    RMSE; the target's spread (the RMSE of always predicting its mean over K and B, the
    bar an estimate has to beat); the estimate's own spread; the mean error (bias)."""
    rows = []
    for name, idx in (entry_groups if entry_groups is not None else groups(post_x.shape[-1])):
        p, t = post_x[..., idx], target[..., idx]
        rmse = float(np.sqrt(np.mean((p - t) ** 2)))
        spread = float(np.sqrt(np.mean((t - t.mean(axis=(0, 1))) ** 2)))
        rows.append({"entries": name, "rmse": rmse, "target_spread": spread,
                     "pred_spread": float(np.sqrt(np.mean((p - p.mean(axis=(0, 1))) ** 2))),
                     "bias": float(np.mean(p - t))})
    return rows


def trace_pairs(path: Path, k: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(pred, actual) (K, 3 + nj) from one eval trace: the planner's x_k (k = 0: its
    posterior x; k > 0: the x its final plan predicts k model steps ahead) at each of the K
    model steps with a prediction whose target step lies inside the episode, and the state
    at that target step, over the entries a trace holds: base height [m], roll, pitch [rad],
    joint positions [rad]. For k > 0 the robot acted on the next plans, not on this one, so
    the error holds the replanning's changes as well as the model's."""
    from viploco.env.physics import quat_to_rpy
    from viploco.evaluation.evaluate import load_trace

    tr = load_trace(path)
    if tr.predicted_com is None:
        raise ValueError(f"{path} has no predictions (an evaluation with --planner none); "
                         "pass the traces of a --planner mppi evaluation")
    if not 0 <= k < tr.predicted_com.shape[1]:
        raise ValueError(f"k = {k} is outside the trace's 0..{tr.predicted_com.shape[1] - 1} "
                         "predicted steps")
    made = np.arange(0, tr.predicted_com.shape[0], tr.prediction_stride)
    made = made[made + k * tr.prediction_stride < tr.qpos.shape[0]]
    nj = (tr.predicted_com.shape[-1] - 12) // 2
    q = tr.qpos[made + k * tr.prediction_stride]
    rpy = np.asarray(jax.vmap(quat_to_rpy)(jnp.asarray(q[:, 3:7])))
    actual = np.concatenate([q[:, 2:3], rpy[:, 0:2], q[:, 7:7 + nj]], axis=-1)
    x0 = tr.predicted_com[made, k]
    pred = np.concatenate([x0[:, 2:3], x0[:, 3:5], x0[:, 12:12 + nj]], axis=-1)
    return pred, actual


def trace_table(paths: list[Path], k: int = 0) -> list[dict[str, float | str]]:
    """:func:`table`'s rows for the entries of :func:`trace_pairs` (k steps ahead), over
    every trace; each row also names its k."""
    pairs = [trace_pairs(p, k) for p in paths]
    pred = np.concatenate([p for p, _ in pairs])[:, None]
    actual = np.concatenate([a for _, a in pairs])[:, None]
    nj = pred.shape[-1] - 3
    rows = []
    for name, idx in (("base height z [m]", [0]), ("roll, pitch [rad]", [1, 2]),
                      ("joint pos [rad]", list(range(3, 3 + nj)))):
        rows.extend({**r, "k": k} for r in table(pred[..., idx], actual[..., idx],
                                                   [(name, list(range(len(idx))))]))
    return rows


def print_table(title: str, rows: list[dict[str, float | str]]) -> None:
    print(f"\n{title}")
    print(f"{'entries':38s} {'rmse':>8s} {'target spread':>14s} {'pred spread':>12s} "
          f"{'bias':>8s}")
    for r in rows:
        print(f"{r['entries']:38s} {r['rmse']:8.3f} {r['target_spread']:14.3f} "
              f"{r['pred_spread']:12.3f} {r['bias']:8.3f}")


def fit_rows(path: Path) -> list[dict[str, float | str]]:
    """The rows of a JSON this script wrote (its first arm for a rollout file)."""
    data = json.loads(Path(path).read_text())
    return data["rows"] if "rows" in data else next(iter(data["arms"].values()))


def plot_fits(out_png: Path, labelled: list[tuple[str, Path]]) -> Path:
    """Bars of RMSE / target spread per entry group, one bar per labelled JSON: below 1 an
    estimate beats the best constant."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tables = [(label, {r["entries"]: r for r in fit_rows(p)
                       if np.isfinite(r["target_spread"]) and r["target_spread"] > 0})
              for label, p in labelled]
    names = [n for n in tables[0][1] if all(n in t for _, t in tables)]
    fig, ax = plt.subplots(figsize=(max(6.0, 1.2 * len(names) + 2), 3.6))
    w = 0.8 / len(tables)
    for i, (label, t) in enumerate(tables):
        ratio = [t[n]["rmse"] / t[n]["target_spread"] for n in names]
        ax.bar(np.arange(len(names)) + (i - (len(tables) - 1) / 2) * w, ratio, w, label=label)
    ax.axhline(1.0, color="k", lw=1, ls="--")
    ax.set_xticks(np.arange(len(names)), [n.replace(" [", "\n[") for n in names], fontsize=8)
    ax.set_ylabel("RMSE / target spread")
    ax.set_title("posterior x against its target (1 = a constant's error)")
    ax.legend(fontsize=8, frameon=False)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=120)
    plt.close(fig)
    return out_png


def write_json(path: Path | None, obj: dict) -> None:
    """Write ``obj`` to ``path`` atomically (folders made as needed); None: nothing."""
    from viploco.training.rundir import atomic_write_json

    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path, obj)
    print(f"wrote {path}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", type=Path, default=None,
                    help="policy bundle or run folder (default: the built-in policy)")
    ap.add_argument("--robot", default="go1")
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--model-steps", type=int, default=60)
    ap.add_argument("--terrain", default=None, help="one tile type at level 0 (default: the "
                    "training curriculum's mix at level 0)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--traces", type=Path, default=None,
                    help="read an MPPI evaluation's trace folder instead of rolling out")
    ap.add_argument("--k-max", type=int, default=0,
                    help="with --traces: also the plan's predictions 1..K model steps ahead")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--plot", type=Path, default=None,
                    help="draw the JSONs given as label=path arguments into this PNG")
    ap.add_argument("fits", nargs="*", help="label=path of JSONs written by this script "
                    "(with --plot)")
    args = ap.parse_args(argv)
    if args.plot is not None:
        if not args.fits or any("=" not in f for f in args.fits):
            raise SystemExit("--plot needs label=path arguments, e.g. base=fit_base.json")
        labelled = [(f.split("=", 1)[0], Path(f.split("=", 1)[1])) for f in args.fits]
        print(f"wrote {plot_fits(args.plot, labelled)}")
        return 0
    if args.traces is not None:
        paths = sorted(args.traces.glob("trace_*_L0.npz"))
        if not paths:
            raise SystemExit(f"no trace_*_L0.npz in {args.traces}; pass the traces/ folder of "
                             "a viploco-eval --planner mppi run")
        rows = []
        for k in range(args.k_max + 1):
            rows_k = trace_table(paths, k)
            print_table(f"planner x_{k} against the state {k} model steps later, "
                        f"{len(paths)} level-0 traces in {args.traces}", rows_k)
            rows.extend(rows_k)
        write_json(args.out, {"traces": [str(p) for p in paths], "argv": sys.argv,
                              "rows": rows})
        return 0

    import dataclasses

    from viploco.cli.eval import default_checkpoint
    from viploco.terrain.types import TerrainType
    from viploco.training.export import load_policy
    from viploco.training.trainer import Trainer

    ckpt = args.checkpoint if args.checkpoint is not None else default_checkpoint(args.robot)
    bundle, _ = load_policy(ckpt, robot=args.robot)
    cfg = dataclasses.replace(bundle.cfg, train=dataclasses.replace(
        bundle.cfg.train, num_envs=args.envs))
    trainer = Trainer(cfg)
    ttype = None if args.terrain is None else int(TerrainType[args.terrain.upper()])
    key = jax.random.PRNGKey(args.seed)
    out = {"checkpoint": str(ckpt), "iteration": bundle.iteration, "envs": args.envs,
           "model_steps": args.model_steps, "terrain": args.terrain or "curriculum mix",
           "seed": args.seed, "argv": sys.argv, "device": str(jax.devices()[0]), "arms": {}}
    post_x, target, _ = rollout(trainer, bundle, key, args.model_steps, ttype)
    rows = table(post_x, target)
    # the training metric model/com_post_mse: the mean over every entry of x (the anchored
    # ones are 0 in both) and every step, here on the rollout's own data
    rows.append({"entries": "all (training's model/com_post_mse)",
                 "rmse": float(np.sqrt(np.mean((post_x - target) ** 2))),
                 "mse": float(np.mean((post_x - target) ** 2)),
                 "target_spread": float("nan"), "pred_spread": float("nan"),
                 "bias": float(np.mean(post_x - target))})
    out["arms"]["loaded weights"] = rows  # the key the committed fits carry
    print_table(f"loaded weights ({ckpt}, iteration {bundle.iteration}; {args.envs} envs x "
                f"{args.model_steps} model steps, {out['terrain']})", rows)
    write_json(args.out, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
