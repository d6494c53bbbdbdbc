"""Domain randomisation as pure functions: draw per-env parameters, apply them to the model."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from viploco.env.config import RandomizationConfig
from viploco.env.state import DomainParams


def nominal_domain(num_joints: int, num_bodies: int) -> DomainParams:
    """The un-randomised parameters (friction 1, no added mass, unit scales)."""
    return DomainParams(
        friction=jnp.ones(()), added_mass=jnp.zeros(()), com_shift=jnp.zeros(3),
        link_mass_scale=jnp.ones(num_bodies), kp_scale=jnp.ones(num_joints),
        kd_scale=jnp.ones(num_joints))


def cut(u: jax.Array, *shapes: tuple[int, ...]) -> list[jax.Array]:
    """Consecutive pieces of the flat vector ``u`` with the given shapes (sizes must add up)."""
    sizes = [int(np.prod(s, dtype=int)) for s in shapes]
    if sum(sizes) != u.shape[0]:
        raise ValueError(f"cut: pieces {shapes} need {sum(sizes)} numbers, u has {u.shape[0]}")
    out, start = [], 0
    for shape, n in zip(shapes, sizes):
        out.append(u[start:start + n].reshape(shape))
        start += n
    return out


def draw_uniforms(key: jax.Array, *shapes: tuple[int, ...]) -> list[jax.Array]:
    """U[0, 1) arrays of the given shapes from ONE draw of ``key``.

    A step needs some twenty small random arrays (DR, spawn, command, motor strength, push);
    drawn one by one, each ``jax.random`` call is its own chain of threefry kernels, which
    made up about half of the kernels the env adds to the physics (CPU census, 2026-12-18).
    One draw cut into pieces gives the same distribution with one chain."""
    n = sum(int(np.prod(s, dtype=int)) for s in shapes)
    return cut(jax.random.uniform(key, (n,)), *shapes)


def between(u: jax.Array, lo: float, hi: float) -> jax.Array:
    """Map U[0, 1) numbers linearly onto [lo, hi)."""
    return lo + (hi - lo) * u


def _domain_pieces(num_joints: int, num_bodies: int) -> tuple[tuple[int, ...], ...]:
    """friction, added mass, CoM shift, link mass scales, P and D gain factors."""
    return (), (), (3,), (num_bodies,), (num_joints,), (num_joints,)


def domain_draws(num_joints: int, num_bodies: int) -> tuple[int, ...]:
    """Shape of the U[0, 1) vector that ``domain_from_uniforms`` maps: friction, added mass,
    CoM shift (3), link mass scales (nbody), P and D gain factors (nj each)."""
    return (sum(int(np.prod(p, dtype=int)) for p in _domain_pieces(num_joints, num_bodies)),)


def domain_from_uniforms(u: jax.Array, cfg: RandomizationConfig, num_joints: int,
                         num_bodies: int, base_body: int) -> DomainParams:
    """One env's parameters from ``u`` (shape ``domain_draws(...)``, U[0, 1)), each mapped
    onto its range in ``cfg``; nominal when randomisation is off."""
    if not cfg.enabled:
        return nominal_domain(num_joints, num_bodies)
    if u.shape != domain_draws(num_joints, num_bodies):
        raise ValueError(f"domain_from_uniforms: u has shape {u.shape}, expected "
                         f"{domain_draws(num_joints, num_bodies)}")
    friction, mass, com, link, kp, kd = cut(u, *_domain_pieces(num_joints, num_bodies))
    link = between(link, *cfg.link_mass_scale)
    link = link.at[0].set(1.0).at[base_body].set(1.0)  # world body and base keep their mass
    return DomainParams(
        friction=between(friction, *cfg.friction),
        added_mass=between(mass, *cfg.added_base_mass),
        com_shift=between(com, -cfg.com_shift, cfg.com_shift),
        link_mass_scale=link,
        kp_scale=between(kp, *cfg.kp_scale),
        kd_scale=between(kd, *cfg.kd_scale),
    )


def sample_domain(key: jax.Array, cfg: RandomizationConfig, num_joints: int, num_bodies: int,
                  base_body: int) -> DomainParams:
    """Draw one env's parameters uniformly from the ranges of ``cfg``."""
    (u,) = draw_uniforms(key, domain_draws(num_joints, num_bodies))
    return domain_from_uniforms(u, cfg, num_joints, num_bodies, base_body)


def apply_domain(sys: mjx.Model, p: DomainParams, foot_geoms: np.ndarray,
                 base_body: int) -> mjx.Model:
    """Model with one env's friction, masses and base CoM (call inside vmap for a batch).

    Gains and motor strength are applied by the env's PD law, not here.
    """
    friction = sys.geom_friction.at[foot_geoms, 0].set(p.friction)
    mass = sys.body_mass * p.link_mass_scale
    mass = mass.at[base_body].add(p.added_mass)
    inertia = sys.body_inertia * p.link_mass_scale[:, None]  # scaled links keep their density
    ipos = sys.body_ipos.at[base_body].add(p.com_shift)
    return sys.tree_replace({"geom_friction": friction, "body_mass": mass,
                             "body_inertia": inertia, "body_ipos": ipos})
