"""Is the tilt tile's slot too narrow for a policy, or does the policy not walk straight?

Evaluates a Go1 policy bundle (default: the built-in one) without the planner on the tilt
tile at level 0 with the slot's base width changed (the fact sheet's Go1 slot is
0.32 - 0.04 d m; Cassie's 0.42 - 0.04 d m). Everything else is ``viploco-eval``'s protocol
(evaluation command, full solver contacts, pushes on). For each width it prints and writes
the success rate (with its Wilson 95 % interval), the mean return and the mean distance.

    python experiments/tilt_slot_probe.py --widths 0.32 0.42 0.6 --episodes 8 --out DIR
    python experiments/tilt_slot_probe.py --widths 0.32 --centerline-lookahead 1.0 --out DIR
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path


def probe_tiles(tiles, width: float):
    """``tiles`` (a TileTerrainConfig) with the tilt slot's base width set to ``width`` [m]."""
    return dataclasses.replace(tiles, tiles=dataclasses.replace(tiles.tiles,
                                                                tilt_slot_base=width))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", type=Path, default=None,
                    help="policy bundle (default: the package's built-in Go1 policy)")
    ap.add_argument("--widths", type=float, nargs="+", default=[0.32, 0.42, 0.6],
                    help="slot base widths [m] at difficulty 0")
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--episode-s", type=float, default=15.0,
                    help="episode length [s] (viploco-eval's smoke preset: 15 s)")
    ap.add_argument("--centerline-lookahead", type=float, default=None,
                    help="heading mode steers back to the centre line within this many "
                         "metres (EnvConfig.centerline_lookahead; default: off, heading 0)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)

    from viploco.cli.eval import default_checkpoint, eval_env_config
    from viploco.evaluation.evaluate import EvalConfig, evaluate
    from viploco.evaluation.policies import make_controller
    from viploco.terrain.types import TerrainType
    from viploco.training.config import method_label
    from viploco.training.export import load_policy

    ckpt = args.checkpoint if args.checkpoint is not None else default_checkpoint("go1")
    bundle, trainer = load_policy(ckpt, robot="go1")
    env_cfg = dataclasses.replace(eval_env_config(bundle.cfg.env, args.episode_s),
                                  centerline_lookahead=args.centerline_lookahead)
    rows = []
    for width in args.widths:
        tiles = probe_tiles(bundle.cfg.tiles, width)
        cfg = EvalConfig(terrains=(TerrainType.TILT,), levels=(0,), episodes=args.episodes,
                         seed=args.seed, env=env_cfg, tiles=tiles)
        (row,) = evaluate("go1", method_label(bundle.cfg), "none",
                          lambda env: make_controller(bundle, trainer, "none"), cfg)
        row = {"slot_base_m": width, "centerline_lookahead_m": args.centerline_lookahead, **row}
        rows.append(row)
        print(f"slot {width:.2f} m: success {row['success_rate']:.2f} "
              f"[{row['success_ci95_low']:.2f}, {row['success_ci95_high']:.2f}], return "
              f"{row['mean_return']:.1f}, distance {row['mean_distance']:.2f} m, falls "
              f"{row['fall_rate']:.2f}", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "tilt_slot_probe.json").write_text(json.dumps(
        {"checkpoint": str(ckpt), "args": {k: str(v) for k, v in vars(args).items()},
         "rows": rows}, indent=1))
    print(f"wrote {args.out / 'tilt_slot_probe.json'}")


if __name__ == "__main__":
    main()
