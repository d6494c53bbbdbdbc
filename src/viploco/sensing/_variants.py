# temporary GPU comparison script (deleted after measuring)
import json, statistics, time, sys
import jax, jax.numpy as jnp
from viploco.sensing import depth as D
from viploco.sensing.benchmark import make_scene, GO1_MOUNT
from viploco.sensing.camera import camera_pose
from viploco.terrain.tiles import Terrain

def render_bcast(terrain: Terrain, cam_pos: jax.Array, cam_rot: jax.Array,
                 cfg: "D.DepthConfig") -> jax.Array:
    """(H, W) metric depth along the optical axis [m], in ``[0, far]``.

    Args:
      terrain: one env's tile.
      cam_pos: (3,) camera position in the world [m].
      cam_rot: (3, 3) rotation camera -> world (see :func:`viploco.sensing.camera.camera_pose`).
    """
    sy_np, sz_np = D._pixel_slopes(cfg)
    sy = jnp.asarray(sy_np)[None, :, None]  # (1, W, 1)
    sz = jnp.asarray(sz_np)[:, None, None]  # (H, 1, 1)
    center, half, rot, active = D._select_boxes(terrain, cam_pos, cfg.cull_boxes)

    # Camera -> box frame: direction d_box = M d_cam with d_cam = (1, sy, sz); origin o.
    m = jnp.einsum("kji,jl->kil", rot, cam_rot)  # (K, 3, 3) = R_box^T R_cam
    o = jnp.einsum("kji,kj->ki", rot, cam_pos[None] - center)  # (K, 3)
    t_in = jnp.full((cfg.height, cfg.width, center.shape[0]), -jnp.inf)
    t_out = jnp.full((cfg.height, cfg.width, center.shape[0]), jnp.inf)
    for i in range(3):  # slab per box axis, broadcast to (H, W, K)
        d = m[:, i, 0] + m[:, i, 1] * sy + m[:, i, 2] * sz
        inv = D._safe_inv(d)
        t1 = (-half[:, i] - o[:, i]) * inv
        t2 = (half[:, i] - o[:, i]) * inv
        t_in = jnp.maximum(t_in, jnp.minimum(t1, t2))
        t_out = jnp.minimum(t_out, jnp.maximum(t1, t2))
    hit = (t_in <= t_out) & (t_out > 0.0) & active
    t_box = jnp.min(jnp.where(hit, jnp.maximum(t_in, 0.0), cfg.far), axis=-1)  # (H, W)

    # Ground half-space z <= ground_z.
    dz = cam_rot[2, 0] + cam_rot[2, 1] * sy[..., 0] + cam_rot[2, 2] * sz[..., 0]  # (H, W)
    height = cam_pos[2] - terrain.ground_z
    t_ground = jnp.where(dz < 0.0, height / jnp.maximum(-dz, D._EPS), cfg.far)
    t_ground = jnp.where(height > 0.0, t_ground, 0.0)
    return jnp.clip(jnp.minimum(t_box, t_ground), 0.0, cfg.far)



def render_unrolled(terrain, cam_pos, cam_rot, cfg):
    sy_np, sz_np = D._pixel_slopes(cfg)
    sy = jnp.asarray(sy_np)[None, :]; sz = jnp.asarray(sz_np)[:, None]
    center, half, rot, active = D._select_boxes(terrain, cam_pos, cfg.cull_boxes)
    m = jnp.einsum("kji,jl->kil", rot, cam_rot); o = jnp.einsum("kji,kj->ki", rot, cam_pos[None] - center)
    best = jnp.full((cfg.height, cfg.width), cfg.far)
    for k in range(center.shape[0]):
        tin = -jnp.inf; tout = jnp.inf
        for i in range(3):
            d = m[k, i, 0] + m[k, i, 1] * sy + m[k, i, 2] * sz
            inv = D._safe_inv(d)
            t1 = (-half[k, i] - o[k, i]) * inv; t2 = (half[k, i] - o[k, i]) * inv
            tin = jnp.maximum(tin, jnp.minimum(t1, t2)); tout = jnp.minimum(tout, jnp.maximum(t1, t2))
        hit = (tin <= tout) & (tout > 0.0) & active[k]
        best = jnp.minimum(best, jnp.where(hit, jnp.maximum(tin, 0.0), cfg.far))
    dz = cam_rot[2, 0] + cam_rot[2, 1] * sy + cam_rot[2, 2] * sz
    height = cam_pos[2] - terrain.ground_z
    tg = jnp.where(dz < 0.0, height / jnp.maximum(-dz, D._EPS), cfg.far)
    tg = jnp.where(height > 0.0, tg, 0.0)
    return jnp.clip(jnp.minimum(best, tg), 0.0, cfg.far)

def render_scan(terrain, cam_pos, cam_rot, cfg):
    sy_np, sz_np = D._pixel_slopes(cfg)
    sy = jnp.asarray(sy_np)[None, :]; sz = jnp.asarray(sz_np)[:, None]
    center, half, rot, active = D._select_boxes(terrain, cam_pos, cfg.cull_boxes)
    m = jnp.einsum("kji,jl->kil", rot, cam_rot); o = jnp.einsum("kji,kj->ki", rot, cam_pos[None] - center)
    def body(best, xs):
        mk, ok, hk, ak = xs
        tin = -jnp.inf; tout = jnp.inf
        for i in range(3):
            d = mk[i, 0] + mk[i, 1] * sy + mk[i, 2] * sz
            inv = D._safe_inv(d)
            t1 = (-hk[i] - ok[i]) * inv; t2 = (hk[i] - ok[i]) * inv
            tin = jnp.maximum(tin, jnp.minimum(t1, t2)); tout = jnp.minimum(tout, jnp.maximum(t1, t2))
        hit = (tin <= tout) & (tout > 0.0) & ak
        return jnp.minimum(best, jnp.where(hit, jnp.maximum(tin, 0.0), cfg.far)), None
    best, _ = jax.lax.scan(body, jnp.full((cfg.height, cfg.width), cfg.far), (m, o, half, active))
    dz = cam_rot[2, 0] + cam_rot[2, 1] * sy + cam_rot[2, 2] * sz
    height = cam_pos[2] - terrain.ground_z
    tg = jnp.where(dz < 0.0, height / jnp.maximum(-dz, D._EPS), cfg.far)
    tg = jnp.where(height > 0.0, tg, 0.0)
    return jnp.clip(jnp.minimum(best, tg), 0.0, cfg.far)

def timeit(fn, args, repeats=30):
    t0 = time.perf_counter(); out = fn(*args).block_until_ready(); c = time.perf_counter() - t0
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter(); fn(*args).block_until_ready(); ts.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(ts), 1e3 * min(ts), c, out

res = []
mount = jnp.asarray(GO1_MOUNT)
for envs in [int(a) for a in sys.argv[1].split(",")]:
    scene = make_scene(envs, 0)
    ref = None
    for name, impl, cull in [("bcast", render_bcast, 0), ("current", D.render_depth, 0), ("unrolled", render_unrolled, 0), ("scan", render_scan, 0),
                             ("bcast_cull8", render_bcast, 8), ("unrolled_cull8", render_unrolled, 8)]:
        cfg = D.DepthConfig(cull_boxes=cull)
        def one(t, p, q, pi, impl=impl, cfg=cfg):
            cp, cr = camera_pose(p, q, mount, pi); return impl(t, cp, cr, cfg)
        f = jax.jit(jax.vmap(one))
        med, mn, c, out = timeit(f, scene)
        if ref is None: ref = out
        err = float(jnp.max(jnp.abs(out - ref)))
        frac = float(jnp.mean(jnp.abs(out - ref) > 1e-3))
        r = dict(envs=envs, impl=name, ms=med, ms_min=mn, compile_s=c, max_err_vs_exact=err, frac_px_diff=frac)
        print(json.dumps(r), flush=True); res.append(r)
