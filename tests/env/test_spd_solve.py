"""The unrolled SPD solve equals MJX's Cholesky solve up to rounding, batched as the env runs."""

import os
import pathlib
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from physics_helpers import batch_rollout, drop, tilted_box

from viploco.env import spd_solve as sp
from viploco.env.factory import build_env
from viploco.env.integrator import make_step
from viploco.robots.model import PhysicsConfig

N = 18  # Go1's nv
SRC = pathlib.Path(__file__).resolve().parents[2] / "src"


def _systems(batch: int, n: int = N):
    """Random SPD H (with a small asymmetric part, which the solve averages away, as MJX's
    symmetrisation does) and right-hand sides, and the reference x from cho_factor/cho_solve."""
    a = jax.random.normal(jax.random.PRNGKey(0), (batch, n, n))
    h = a @ jnp.swapaxes(a, 1, 2) + n * jnp.eye(n)
    h = h + 0.01 * jax.random.normal(jax.random.PRNGKey(1), (batch, n, n))
    g = jax.random.normal(jax.random.PRNGKey(2), (batch, n))
    sym = 0.5 * (h + jnp.swapaxes(h, 1, 2))
    ref = jax.vmap(lambda s, b: jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(s), b))
    return h, g, ref(sym, g)


def _rel(x, ref) -> float:
    return float(jnp.abs(x - ref).max() / jnp.abs(ref).max())


@pytest.mark.parametrize("use_pallas", [False, True])
def test_solve_batch_matches_cholesky(use_pallas):
    """B = 129, the default form (interpreted on the CPU); a partial last program is in
    test_kernel_variants_match_cholesky."""
    h, g, ref = _systems(129)
    x = jax.jit(lambda h, g: sp.solve_batch(h, g, use_pallas))(h, g)
    assert x.shape == (129, N)
    assert _rel(x, ref) < 1e-5


def test_kernel_variants_match_cholesky():
    """The kernel's other tilings, its ``row_by_sum`` form and its ``gather`` form (B = 7:
    a partial last program read by masks), which the benchmark compares, interpreted: the
    same solution to rounding."""
    h, g, ref = _systems(7)
    for envs, row_by_sum, gather in ((1, False, False), (2, False, False), (4, True, False),
                                     (4, False, True), (1, False, True)):
        x = sp._solve_pallas(h, g, interpret=True, envs=envs, row_by_sum=row_by_sum,
                             gather=gather)
        assert _rel(x, ref) < 1e-5


def test_vmapped_solve_takes_the_whole_batch():
    """vmap (the env's), nested vmap and an unbatched H all give the reference; the batch
    reaches ``solve_batch`` whole."""
    h, g, ref = _systems(12, n=5)
    assert _rel(jax.jit(jax.vmap(sp.spd_solve))(h, g), ref) < 1e-5
    nested = jax.jit(jax.vmap(jax.vmap(sp.spd_solve)))(h.reshape(3, 4, 5, 5), g.reshape(3, 4, 5))
    assert _rel(nested.reshape(12, 5), ref) < 1e-5
    one_h = jax.vmap(sp.spd_solve, in_axes=(None, 0))(h[0], g)
    sym0 = 0.5 * (h[0] + h[0].T)
    ref0 = jax.vmap(lambda b: jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(sym0), b))(g)
    assert _rel(one_h, ref0) < 1e-5
    assert _rel(sp.spd_solve(h[0], g[0]), ref[0]) < 1e-5
    seen = []
    real = sp.solve_batch
    try:
        sp.solve_batch = lambda h, g, use_pallas=None: seen.append(h.shape) or real(h, g)
        jax.vmap(sp.spd_solve)(h, g)
    finally:
        sp.solve_batch = real
    assert (12, 5, 5) in seen   # the rule's call (the (1, 5, 5) one is custom_vmap's trace)


def test_shape_mismatch_is_named():
    with pytest.raises(ValueError, match="expected"):
        sp.solve_batch(jnp.zeros((3, 4, 4)), jnp.zeros((3, 5)))


def test_option_needs_the_fixed_loop():
    with pytest.raises(ValueError, match="solver_fixed_trips"):
        PhysicsConfig(unrolled_cholesky=True, solver_fixed_trips=False)
    m = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
    with pytest.raises(ValueError, match="solver_fixed_trips"):
        make_step(m, reuse_mass_factor=True, solver_fixed_trips=False, unrolled_cholesky=True)


def _cholesky_calls(hlo: str) -> int:
    return sum("potrf" in ln and "custom-call" in ln for ln in hlo.splitlines())


@pytest.fixture(scope="module")
def mjx_rollout():
    """3 Go1s on mixed terrain, 40 vmapped physics steps under a PD law towards random
    targets (tests/env/physics_helpers.py), with MJX's solves: (final mjx.Data, HLO text)."""
    env = build_env("go1", "mixed", physics=PhysicsConfig(unrolled_cholesky=False))
    return batch_rollout(env, env.physics_step)


def test_go1_physics_with_the_kernel_matches_mjx_to_rounding(monkeypatch, mjx_rollout):
    """The rollout of ``mjx_rollout`` with every Cholesky solve of the step by the GPU's
    kernel (interpreted on the CPU): the same states as MJX's to ~1e-4, and no Cholesky call
    of XLA's left in the compiled step."""
    monkeypatch.setattr(sp, "DEFAULT_USE_PALLAS", True)
    env = build_env("go1", "mixed", physics=PhysicsConfig(unrolled_cholesky=True))
    b, hlo = batch_rollout(env, env.physics_step)
    a, hlo_mjx = mjx_rollout
    calls_mjx, calls_unrolled = _cholesky_calls(hlo_mjx), _cholesky_calls(hlo)
    assert float(jnp.abs(a._impl.efc_force).max()) > 1.0        # in contact
    assert np.isfinite(np.asarray(b.qpos)).all()
    np.testing.assert_allclose(np.asarray(b.qpos), np.asarray(a.qpos), atol=1e-4)
    # joint velocities of up to ~10 rad/s after contact events, which amplify the rounding
    np.testing.assert_allclose(np.asarray(b.qvel), np.asarray(a.qvel), atol=1e-2)
    assert calls_mjx >= 3 and calls_unrolled == 0   # M's, Newton's at creation and per trip


def test_go1_step_with_the_option_lowers_to_kernels_only_for_cuda(mjx_rollout):
    """The option's env step (the default) lowered for a CUDA GPU (possible without one) has
    Triton kernels for its solves and no cuSOLVER/cuBLAS call; on the CPU it falls back to
    XLA's Cholesky (LAPACK), and the 40 steps of the rollout are MJX's bit for bit."""
    assert PhysicsConfig().unrolled_cholesky                     # the default
    env = build_env("go1", "mixed")
    states = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(5), 3))
    step = jax.jit(jax.vmap(lambda d: env.physics_step(env.sys, d)))
    text = step.trace(states.data).lower(lowering_platforms=("cuda",)).as_text()
    calls = [ln for ln in text.splitlines() if "stablehlo.custom_call" in ln]
    assert sum("xla.gpu.triton" in c for c in calls) >= 3
    assert not [c for c in calls if "cusolver" in c or "potrf" in c or "trsm" in c]
    b, _ = batch_rollout(env, env.physics_step)
    a = mjx_rollout[0]
    np.testing.assert_array_equal(np.asarray(b.qpos), np.asarray(a.qpos))
    np.testing.assert_array_equal(np.asarray(b.qvel), np.asarray(a.qvel))


def test_box_on_plane_with_unrolled_cholesky_matches_mjx_step():
    """A tilted box dropped on a plane, 60 implicitfast steps, unbatched: spd_solve's
    unbatched form (mass matrix, solver and integrator) gives mjx.step's states to
    rounding."""
    m = tilted_box("implicitfast")
    step = make_step(m, reuse_mass_factor=True, solver_fixed_trips=True, unrolled_cholesky=True)
    a, b = drop(m, step)
    assert float(jnp.abs(a._impl.efc_force).max()) > 0.0
    np.testing.assert_allclose(np.asarray(b.qpos), np.asarray(a.qpos), atol=1e-5)


def test_lowers_to_one_triton_kernel_for_cuda():
    """Lowered for a CUDA GPU (possible without one): the batch's solve is one Triton
    custom call, not Pallas's default Mosaic GPU backend (session 41: its program did not
    compile in 50 s on an H100) and not cuSOLVER."""
    h = jnp.broadcast_to(jnp.eye(N), (256, N, N))
    g = jnp.ones((256, N))
    text = jax.jit(jax.vmap(sp.spd_solve)).trace(h, g).lower(
        lowering_platforms=("cuda",)).as_text()
    calls = [ln for ln in text.splitlines() if "stablehlo.custom_call" in ln]
    assert len(calls) == 1 and "xla.gpu.triton" in calls[0]
    assert f"grid_x = {256 // sp.ENVS} " in calls[0]      # a program per ENVS envs


SHARDED = textwrap.dedent("""
    import jax, jax.numpy as jnp
    from jax.sharding import NamedSharding, PartitionSpec
    from viploco.env import spd_solve as sp
    from viploco.training.distributed import ENV_AXIS, make_mesh

    assert jax.device_count() == 2
    mesh = make_mesh()
    a = jax.random.normal(jax.random.PRNGKey(0), (300, 6, 6))
    h = a @ jnp.swapaxes(a, 1, 2) + 6 * jnp.eye(6)
    g = jax.random.normal(jax.random.PRNGKey(1), (300, 6))
    ref = jax.vmap(lambda h, g: jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(h), g))(h, g)
    envs = NamedSharding(mesh, PartitionSpec(ENV_AXIS))
    f = jax.jit(lambda h, g: 2.0 * jax.vmap(sp.spd_solve)(h, g + 0.0), in_shardings=(envs, envs))
    x = f(h, g)
    text = f.lower(h, g).compile().as_text()
    assert float(jnp.abs(x - 2.0 * ref).max()) < 1e-5
    assert x.sharding.is_equivalent_to(envs, 2), x.sharding
    assert not [ln for ln in text.splitlines() if "all-gather" in ln or "all-to-all" in ln
                or "collective-permute" in ln or "all-reduce" in ln]
    print("ok")
""")


def test_sharded_envs_solve_on_their_own_device():
    """Two (forced host) devices, envs sharded as the trainer shards them: the solve is split
    along the batch by its custom_partitioning rule, so the compiled program moves no data
    between devices, and the values are right."""
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2",
           "PYTHONPATH": str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    r = subprocess.run([sys.executable, "-c", SHARDED], env=env, capture_output=True,
                       text=True, timeout=300, check=False)
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stderr[-3000:]
