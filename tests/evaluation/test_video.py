"""Episode rendering: writes a video (or PNG frames), or raises the documented GL error."""

import os
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import jax
import numpy as np
import pytest

from viploco.env.factory import build_env
from viploco.evaluation import video
from viploco.terrain.tiles import generate
from viploco.terrain.types import TerrainType

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def env_and_tile():
    env = build_env("go1", terrain="climb", curriculum=False)  # builds the model; no jit
    terrain = generate(int(TerrainType.CLIMB), 5, jax.random.PRNGKey(0), env.terrain.cfg.tiles)
    return env, jax.tree.map(np.asarray, terrain)


def _trace(env, n: int = 4) -> np.ndarray:
    q = np.tile(env.index.home_qpos, (n, 1))
    q[:, 0] = np.linspace(0.0, 0.3, n)
    return q


def _check_output(out, n_frames: int) -> None:
    if out.is_dir():  # no mp4 writer: PNG frames
        frames = sorted(out.glob("frame_*.png"))
        assert len(frames) == n_frames
        assert all(f.read_bytes()[:8] == PNG_MAGIC for f in frames)
    else:
        assert out.suffix == ".mp4" and out.stat().st_size > 0


def test_render_model_places_every_box(env_and_tile):
    env, terrain = env_and_tile
    m = video.render_model(env, terrain, 64, 48)
    nb = terrain.box_center.shape[0]
    ids = [i for i in range(m.ngeom) if (m.geom(i).name or "").startswith("terrain_box_")]
    assert len(ids) == nb
    np.testing.assert_allclose(m.geom_pos[ids], terrain.box_center, atol=1e-6)
    np.testing.assert_allclose(m.geom_size[ids], terrain.box_half, atol=1e-6)
    np.testing.assert_allclose(m.geom_rgba[ids, 3] > 0, terrain.box_active)
    with pytest.raises(ValueError, match="ONE env"):
        video.render_model(env, jax.tree.map(lambda x: x[None], terrain))


def test_render_episode_in_process(env_and_tile, tmp_path):
    """Whatever MUJOCO_GL this process has: a file, or RenderBackendError naming the fix."""
    env, terrain = env_and_tile
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            out = video.render_episode(env, terrain, _trace(env), tmp_path / "ep.mp4", fps=50,
                                       width=64, height=48)
    except video.RenderBackendError as err:
        msg = str(err)
        assert "MUJOCO_GL" in msg and "libosmesa6" in msg and "egl" in msg
        return
    _check_output(out, 4)


def test_render_episode_with_egl_subprocess(tmp_path):
    """MUJOCO_GL=egl in a fresh process (it must be set before mujoco is imported)."""
    script = textwrap.dedent(f"""
        import warnings, jax, numpy as np
        from viploco.env.factory import build_env
        from viploco.evaluation import video
        from viploco.terrain.tiles import generate
        env = build_env("go1", terrain="climb", curriculum=False)
        tile = generate(5, 5, jax.random.PRNGKey(0), env.terrain.cfg.tiles)
        q = np.tile(env.index.home_qpos, (6, 1))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                out = video.render_episode(env, tile, q, {str(tmp_path / 'ep.mp4')!r}, fps=25,
                                           width=64, height=48)
            print("WROTE", out)
            frames = video.render_frames(env, tile, q[:1], 64, 48)
            print("MEAN", float(frames.mean()), frames.shape)
        except video.RenderBackendError as err:
            print("BACKEND_ERROR", err)
    """)
    envvars = dict(os.environ, MUJOCO_GL="egl", JAX_PLATFORMS="cpu")
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         env=envvars, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    if "BACKEND_ERROR" in res.stdout:
        assert "MUJOCO_GL" in res.stdout
        pytest.skip("no EGL on this machine: " + res.stdout.strip()[-300:])
    line = next(s for s in res.stdout.splitlines() if s.startswith("WROTE"))
    out = Path(line.split(maxsplit=1)[1])
    _check_output(out, 3)  # 6 states at 50 Hz played at <= 25 fps -> every 2nd state
    mean = float(next(s for s in res.stdout.splitlines() if s.startswith("MEAN")).split()[1])
    assert 5.0 < mean < 250.0, "the rendered frame is blank"
