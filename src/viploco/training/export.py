"""Policy bundles: what evaluation and deployment need from a training run, and nothing else.

A bundle is a folder with ``config.json`` (the experiment config) and an orbax checkpoint of
:class:`PolicyBundle` (actor-critic and internal-model parameters and the observation
normaliser). ``load_policy`` accepts a bundle folder or a training run folder (it then reads
the run's ``policy`` bundle).

Size. The full-size internal model has 15.6 M parameters. A bundle leaves out the two
decoders (4.5 M parameters; only the reconstruction loss of training uses them) and stores
every weight matrix of at least :data:`INT8_MIN_SIZE` entries as int8 with one float16 scale
per output column (symmetric, scale = max|w| / 127 over the column); all other floating
leaves are float16 and the observation normaliser stays float32. A full-size Go1 bundle is
then about 12 MB (float16 would be 23 MB). Weights are expanded to float32 on load, so
evaluation of a bundle measures exactly the shipped weights.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from viploco import model as im
from viploco.training.checkpoint import Checkpointer
from viploco.training.config import (
    ADDED_KEYS,
    ExperimentConfig,
    config_from_dict,
    config_to_dict,
)
from viploco.training.networks import ActorCriticParams
from viploco.training.rundir import atomic_write_json

BUNDLE_MARKER = "policy_bundle.json"
BUNDLE_FORMAT = "viploco-policy/2"
"""``format`` in the marker file; bundles of another format are refused with a message."""
EXPORT_DROPPED = ("depth_decoder", "proprio_decoder")
"""Internal-model modules left out of a bundle (used only by the reconstruction loss)."""
INT8_MIN_SIZE = 16384
"""Weight matrices (ndim >= 2) with at least this many entries are stored as int8."""


class PolicyLoadError(ValueError):
    """A checkpoint path that is missing, of another robot, or not a viploco policy."""


@struct.dataclass
class PolicyBundle:
    ac_params: ActorCriticParams
    model_params: im.InternalModelParams | None
    normalizer: Any
    cfg: ExperimentConfig = struct.field(pytree_node=False)
    iteration: int | None = struct.field(pytree_node=False, default=None)
    """Training iteration the bundle was exported at (from its marker file; None if unknown)."""


@struct.dataclass
class Int8Weight:
    """A weight matrix ``w ≈ q * scale`` stored in 8 bits."""

    q: jax.Array
    """int8, the shape of ``w``; values in [-127, 127]."""
    scale: jax.Array
    """float16, (w.shape[-1],): one scale per output column."""


def _compress_leaf(a: Any) -> Any:
    """Stored form of one leaf, computed on the host with numpy (no device kernels: on a GPU
    the former per-leaf ``jnp`` ops compiled a few kernels per distinct leaf shape, ~20 s at
    the first export). A ``jax.ShapeDtypeStruct`` gives the stored form's shapes/dtypes."""
    abstract = isinstance(a, jax.ShapeDtypeStruct)
    if not abstract:
        a = np.asarray(a)
    if not jnp.issubdtype(a.dtype, jnp.floating):
        return a
    if len(a.shape) >= 2 and math.prod(a.shape) >= INT8_MIN_SIZE:
        if abstract:
            return Int8Weight(q=jax.ShapeDtypeStruct(a.shape, jnp.int8),
                              scale=jax.ShapeDtypeStruct(a.shape[-1:], jnp.float16))
        a = a.astype(np.float32)
        scale = np.max(np.abs(a.reshape(-1, a.shape[-1])), axis=0) / np.float32(127.0)
        scale = np.where(scale > 0, scale, np.float32(1.0)).astype(np.float16)
        # np.round rounds half to even, like jnp.round
        q = np.clip(np.round(a / scale.astype(np.float32)), -127, 127).astype(np.int8)
        return Int8Weight(q=q, scale=scale)
    return jax.ShapeDtypeStruct(a.shape, jnp.float16) if abstract else a.astype(np.float16)


def _expand_leaf(a: Any) -> jax.Array:
    if isinstance(a, Int8Weight):
        return a.q.astype(jnp.float32) * a.scale.astype(jnp.float32)
    if jnp.issubdtype(a.dtype, jnp.floating):
        return a.astype(jnp.float32)
    return a


def _without_decoders(model_params: im.InternalModelParams | None
                      ) -> im.InternalModelParams | None:
    if model_params is None:
        return None
    kept = {k: v for k, v in model_params.variables.items() if k not in EXPORT_DROPPED}
    return model_params.replace(variables=kept)


def compress(bundle: PolicyBundle) -> PolicyBundle:
    """The stored form: decoders dropped, big kernels int8, other floats float16; the
    normaliser unchanged (float32). Leaves come back as numpy arrays: the kept part is fetched
    with one ``jax.device_get`` and quantised on the host. A bundle of
    ``jax.ShapeDtypeStruct`` leaves (``jax.eval_shape``) gives the stored shapes/dtypes."""
    # device_get leaves ShapeDtypeStruct leaves as they are
    bundle = jax.device_get(bundle.replace(model_params=_without_decoders(bundle.model_params)))
    return bundle.replace(
        ac_params=jax.tree.map(_compress_leaf, bundle.ac_params),
        model_params=jax.tree.map(_compress_leaf, bundle.model_params))


def expand(stored: PolicyBundle) -> PolicyBundle:
    """Inverse of :func:`compress` up to rounding: every floating leaf float32."""
    is_q = lambda x: isinstance(x, Int8Weight)
    return stored.replace(
        ac_params=jax.tree.map(_expand_leaf, stored.ac_params, is_leaf=is_q),
        model_params=jax.tree.map(_expand_leaf, stored.model_params, is_leaf=is_q))


def policy_of(ts: Any, cfg: ExperimentConfig) -> PolicyBundle:
    """The policy part of a training state ``ts`` (or of its ``jax.eval_shape``)."""
    return PolicyBundle(ac_params=ts.ac_params, model_params=ts.model_params,
                        normalizer=ts.normalizer, cfg=cfg)


def export_policy(trainer: Any, ts: Any, out_dir: Path | str) -> Path:
    """Write the policy part of a training state ``ts`` as a bundle folder."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    small = compress(policy_of(ts, trainer.cfg))  # numpy, on the host
    with Checkpointer(out, max_to_keep=1) as ck:
        ck.save(int(ts.iteration), small, {"robot": trainer.cfg.robot,
                                           "iteration": int(ts.iteration)})
    # atomic: a re-export into an existing bundle killed mid-write keeps the old, readable files
    atomic_write_json(out / "config.json", {"experiment": config_to_dict(trainer.cfg)})
    atomic_write_json(out / BUNDLE_MARKER, {"format": BUNDLE_FORMAT, "robot": trainer.cfg.robot,
                                            "iteration": int(ts.iteration)})
    return out


def read_config(path: Path) -> ExperimentConfig:
    cfg_file = path / "config.json"
    if not cfg_file.is_file():
        raise PolicyLoadError(f"{path} has no config.json: not a viploco run or policy bundle; "
                              "pass a folder written by viploco-train")
    data = json.loads(cfg_file.read_text())
    return config_from_dict(ExperimentConfig, data["experiment"], ADDED_KEYS)


def load_policy(path: Path | str, robot: str | None = None) -> tuple[PolicyBundle, Any]:
    """Load a bundle (or a run folder's latest checkpoint). Returns (bundle, trainer) where
    ``trainer`` is an un-run :class:`viploco.training.trainer.Trainer` for the config (its env
    and sizes), built with one env. Raises :class:`PolicyLoadError` with the fix."""
    import dataclasses

    from viploco.training.trainer import Trainer

    path = Path(path)
    if not path.exists():
        raise PolicyLoadError(f"checkpoint {path} does not exist; pass a policy bundle or a "
                              "viploco-train run folder (or omit --checkpoint for the default)")
    cfg = read_config(path)
    if robot is not None and cfg.robot != robot:
        raise PolicyLoadError(f"checkpoint {path} is for robot {cfg.robot!r}, not {robot!r}; "
                              f"pass --robot {cfg.robot} or a {robot} checkpoint")
    if not (path / BUNDLE_MARKER).is_file():
        if (path / "policy" / BUNDLE_MARKER).is_file():
            return load_policy(path / "policy", robot)
        raise PolicyLoadError(f"{path} is not a policy bundle (no {BUNDLE_MARKER}); pass a "
                              "bundle folder such as <run>/policy written by viploco-train")
    marker = json.loads((path / BUNDLE_MARKER).read_text())
    if marker.get("format") != BUNDLE_FORMAT:
        raise PolicyLoadError(
            f"{path} is a policy bundle of format {marker.get('format', 'viploco-policy/1')!r}"
            f", this viploco reads {BUNDLE_FORMAT!r}; re-export it from its training run "
            "(viploco.training.export.export_policy) or retrain")
    small = dataclasses.replace(cfg, train=dataclasses.replace(
        cfg.train, num_envs=max(cfg.train.model_batch, 1)))
    trainer = Trainer(small)
    # shapes only: the restore target needs no values, and compiling the train state's
    # initialisation (env reset included) took ~50 s of a 2-core CPU's cold start
    target = compress(jax.eval_shape(lambda k: policy_of(trainer.init(k), cfg),
                                     jax.random.PRNGKey(0)))
    with Checkpointer(path) as ck:
        restored = ck.restore_latest(target)
    if restored is None:
        raise PolicyLoadError(f"{path} holds no checkpoint")
    bundle = expand(restored[0]).replace(iteration=marker.get("iteration"))
    return bundle, trainer
