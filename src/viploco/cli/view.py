"""``viploco-view``: a picture of a tile with the robot at its spawn pose.

Shows (a) the tile's height map from above (void dark) with the spawn pose and heading,
the scan dots coloured by their observed value and the depth camera's view, (b) a side
section through the base with the camera's rays, (c) the depth image at spawn. Only the
env's reset runs (one jit compilation, no physics step).

Examples::

    viploco-view --robot go1 --terrain stairs_up --level 5 --out view.png
    viploco-view --robot go1 --terrain gap --out view.npz          # raw arrays instead
    viploco-view --robot go1 --terrain slope,stairs_up,gap,climb,tilt,crawl --out terrains.png

Terrain names: a tile type (rough_flat, slope, stairs_up, stairs_down, gap, climb, tilt,
crawl, discrete), 'mixed' (a type drawn from the robot's curriculum mix), or the aliases
'stairs' (stairs_up), 'slopes' (slope), 'gaps' (gap), 'flat' (rough_flat: training's 'flat',
a bare floor without camera, has nothing to show).
A comma-separated list draws a montage (PNG only).
"""

from __future__ import annotations

import dataclasses
import functools
import sys
from pathlib import Path
from typing import Any

import tyro

from viploco.cli import helptext
from viploco.env.factory import TERRAIN_CHOICES, parse_terrain
from viploco.terrain.types import NUM_LEVELS

TERRAIN_ALIASES: dict[str, str] = {"stairs": "stairs_up", "slopes": "slope", "gaps": "gap",
                                   "flat": "rough_flat"}
"""Extra terrain names accepted by viploco-view."""
VIEW_TERRAINS: tuple[str, ...] = tuple(t for t in TERRAIN_CHOICES if t != "flat")
"""Terrain names accepted, besides the aliases (tile types and 'mixed')."""


@dataclasses.dataclass(frozen=True)
class ViewArgs:
    """Draw a tile with the robot at spawn (PNG), or write the raw arrays (.npz)."""

    robot: str = "go1"
    """Robot name (robots/<name>)."""
    terrain: str = "stairs_up"
    """Tile type, 'mixed', an alias (stairs, slopes, gaps), or a comma-separated list
    (montage)."""
    level: int = 5
    """Difficulty level 0..9."""
    seed: int = 0
    """PRNG seed (tile randomness, spawn point, camera pitch noise)."""
    out: Path = Path("view.png")
    """Output file: .png (picture) or .npz (arrays: depth, depth_m, scan, scan_points,
    heights with its x/y axes, the terrain boxes, base and camera poses)."""
    randomize: bool = False
    """Apply the env's domain randomisation at reset (joint-angle noise, base velocity);
    off shows the nominal pose. The camera pitch noise applies either way."""
    resolution: float = 0.025
    """Height-map grid spacing [m]."""
    dpi: int = 130
    """PNG resolution."""


class UsageError(Exception):
    """Bad command-line value (reported without a traceback, exit code 2)."""


def canonical_terrain(name: str) -> str:
    """A terrain name of viploco-view -> 'mixed' or a tile type's name
    (:func:`viploco.env.factory.terrain_name`)."""
    key = name.strip().lower()
    key = TERRAIN_ALIASES.get(key, key)
    if key == "all":
        key = "mixed"
    if key not in VIEW_TERRAINS:
        aliases = ", ".join(f"{a} -> {b}" for a, b in TERRAIN_ALIASES.items())
        raise UsageError(f"unknown terrain {name!r}; choose one of {', '.join(VIEW_TERRAINS)} "
                         f"(aliases: {aliases})")
    return key


def check_args(args: ViewArgs) -> list[str]:
    """Validate ``args``; returns the canonical terrain names (raises :class:`UsageError`)."""
    from viploco.robots.spec import known_robots

    robots = known_robots()
    if args.robot not in robots:
        raise UsageError(f"unknown robot {args.robot!r}; choose one of {', '.join(robots)}")
    if not 0 <= args.level < NUM_LEVELS:
        raise UsageError(f"--level must be in 0..{NUM_LEVELS - 1}, got {args.level}")
    names = [canonical_terrain(t) for t in args.terrain.split(",") if t.strip()]
    if not names:
        raise UsageError(f"--terrain is empty; choose one of {', '.join(VIEW_TERRAINS)}")
    suffix = args.out.suffix.lower()
    if suffix not in (".png", ".npz"):
        raise UsageError(f"--out must end in .png or .npz, got {str(args.out)!r}")
    if suffix == ".npz" and len(names) > 1:
        raise UsageError("--out .npz takes one terrain; a list of terrains draws a PNG montage")
    if args.resolution <= 0:
        raise UsageError(f"--resolution must be > 0 [m], got {args.resolution}")
    return names


@functools.lru_cache(maxsize=4)
def _spawner(robot: str, level: int, randomize: bool, resolution: float) -> tuple[Any, ...]:
    """(env, jitted reset(key, tile) -> (state, arrays), x, y), cached so that repeated views
    in one process (montages, tests, notebooks) compile the reset once."""
    import jax
    import jax.numpy as jnp

    from viploco.env.config import EnvConfig, RandomizationConfig
    from viploco.env.factory import build_env
    from viploco.sensing import view as view_lib

    cfg = EnvConfig(randomization=RandomizationConfig(enabled=randomize))
    # 'mixed' hooks: the tile is generated outside and passed in, so one compiled reset
    # serves every type (the hooks' fixed_type only matters for the env's own tile draws).
    env = build_env(robot, "mixed", cfg=cfg, level=level, curriculum=False)
    hooks = env.terrain
    x, y = (jnp.asarray(a) for a in view_lib.ViewConfig(resolution=resolution).axes())
    mount = jnp.asarray(env.spec.camera.pos)

    @jax.jit
    def reset(key: jax.Array, tile: Any) -> tuple[Any, dict[str, jax.Array]]:
        state = env.reset_with_terrain(key, tile)
        arrays = view_lib.spawn_arrays(
            state.info.terrain, state.data.qpos[0:3], state.data.qpos[3:7],
            state.info.camera_pitch, state.obs.depth, mount, hooks.depth_cfg, hooks.cfg.scan,
            x, y)
        return state, arrays

    return env, reset, x, y


def spawn_views(args: ViewArgs, terrains: list[str]) -> list[Any]:
    """One :class:`~viploco.sensing.view.SpawnView` per canonical terrain name.

    The tile key and the reset key come from ``args.seed``: every terrain of a montage uses
    the same keys (same spawn point and camera pitch noise where the tile allows).
    """
    import jax

    from viploco.sensing import view as view_lib
    from viploco.terrain.tiles import generate

    env, reset, x, y = _spawner(args.robot, args.level, args.randomize, args.resolution)
    hooks = env.terrain
    k_tile, k_reset = jax.random.split(jax.random.PRNGKey(args.seed))
    views = []
    for name in terrains:
        if name == "mixed":
            tile = hooks.initial(k_tile)
        else:
            tile = generate(int(parse_terrain(name)), args.level, k_tile, hooks.cfg.tiles)
        state, arrays = reset(k_reset, tile)
        label = view_lib.terrain_label(int(state.info.terrain.terrain_type), args.level)
        if name == "mixed":
            label = f"mixed -> {label}"
        views.append(view_lib.collect(env, state, dict(arrays, x=x, y=y), args.robot, label))
    return views


def run(args: ViewArgs) -> Path:
    """Write the picture or arrays of ``args``; returns the output path."""
    terrains = check_args(args)
    from viploco.sensing import view as view_lib

    views = spawn_views(args, terrains)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if args.out.suffix.lower() == ".npz":
        view_lib.save_npz(views[0], args.out)
    else:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig = (view_lib.draw_view(views[0]) if len(views) == 1
               else view_lib.draw_montage(views))
        fig.savefig(args.out, dpi=args.dpi)
        plt.close(fig)
    return args.out


def main(argv: list[str] | None = None) -> None:
    helptext.install()
    args = tyro.cli(ViewArgs, args=argv, prog="viploco-view",
                    description=(__doc__ or "").replace("``", "").replace("::", ":"))
    try:
        out = run(args)
    except UsageError as e:
        print(f"viploco-view: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
