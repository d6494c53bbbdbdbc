"""experiments/tilt_slot_probe.py: the width it sets reaches the Go1 evaluation env's tiles
(the robot's spec must not override it), and only the slot changes."""

import importlib.util
from pathlib import Path

import jax
import numpy as np
import pytest

from viploco.env.factory import build_env
from viploco.env.tile_terrain import TileTerrainConfig
from viploco.terrain.tiles import generate
from viploco.terrain.types import TerrainType

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "tilt_slot_probe.py"
_spec = importlib.util.spec_from_file_location("tilt_slot_probe", SCRIPT)
probe = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(probe)


def test_the_probe_width_reaches_the_go1_tilt_env_and_its_tiles():
    base = TileTerrainConfig()
    env = build_env("go1", "tilt", tile=probe.probe_tiles(base, 0.6), curriculum=False)
    tiles = env.terrain.cfg.tiles
    assert tiles.tilt_slot_base == 0.6
    default = build_env("go1", "tilt", tile=base, curriculum=False).terrain.cfg.tiles
    assert default.tilt_slot_base == pytest.approx(0.32)   # the fact sheet's Go1 slot
    assert tiles == type(tiles)(**{**default.__dict__, "tilt_slot_base": 0.6})
    # the level-0 tile's two wall pairs leave a 0.6 m slot: the inner wall faces at +-0.3 m
    t = generate(TerrainType.TILT, 0, jax.random.PRNGKey(0), tiles)
    c, h = np.asarray(t.box_center), np.asarray(t.box_half)
    walls = np.asarray(t.box_active) & (np.abs(c[:, 2] - 0.5) < 0.05) & (np.abs(h[:, 2] - 0.5)
                                                                         < 0.05)
    assert walls.sum() == 4                                 # left and right, two slots
    inner = np.abs(c[walls, 1]) - h[walls, 1]
    np.testing.assert_allclose(inner, 0.3, atol=1e-5)
