"""Policy bundles: what evaluation and deployment need from a training run, and nothing else.

A bundle is a folder with ``config.json`` (the experiment config) and an orbax checkpoint of
:class:`PolicyBundle` (actor-critic and internal-model parameters and the observation
normaliser), stored in float16 to stay small (the shipped Go1 default is well under 20 MB).
``load_policy`` accepts a bundle folder or a training run folder (it then reads the run's
latest checkpoint).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from viploco import model as im
from viploco.training.checkpoint import Checkpointer
from viploco.training.config import ExperimentConfig, config_from_dict, config_to_dict
from viploco.training.networks import ActorCriticParams

BUNDLE_MARKER = "policy_bundle.json"


class PolicyLoadError(ValueError):
    """A checkpoint path that is missing, of another robot, or not a viploco policy."""


@struct.dataclass
class PolicyBundle:
    ac_params: ActorCriticParams
    model_params: im.InternalModelParams | None
    normalizer: Any
    cfg: ExperimentConfig = struct.field(pytree_node=False)


def _cast(tree: Any, dtype: Any) -> Any:
    return jax.tree.map(lambda a: a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating)
                        else a, tree)


def export_policy(trainer: Any, ts: Any, out_dir: Path | str) -> Path:
    """Write the policy part of a training state ``ts`` as a bundle folder."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    bundle = PolicyBundle(ac_params=ts.ac_params, model_params=ts.model_params,
                          normalizer=ts.normalizer, cfg=trainer.cfg)
    small = _cast(jax.device_get(bundle), jnp.float16)
    with Checkpointer(out, max_to_keep=1) as ck:
        ck.save(int(ts.iteration), small, {"robot": trainer.cfg.robot,
                                           "iteration": int(ts.iteration)})
    (out / "config.json").write_text(json.dumps({"experiment": config_to_dict(trainer.cfg)},
                                                indent=2))
    (out / BUNDLE_MARKER).write_text(json.dumps({"robot": trainer.cfg.robot,
                                                 "iteration": int(ts.iteration)}))
    return out


def read_config(path: Path) -> ExperimentConfig:
    cfg_file = path / "config.json"
    if not cfg_file.is_file():
        raise PolicyLoadError(f"{path} has no config.json: not a viploco run or policy bundle; "
                              "pass a folder written by viploco-train")
    data = json.loads(cfg_file.read_text())
    return config_from_dict(ExperimentConfig, data["experiment"])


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
    small = dataclasses.replace(cfg, train=dataclasses.replace(
        cfg.train, num_envs=max(cfg.train.model_batch, 1)))
    trainer = Trainer(small)
    ts = trainer.init(jax.random.PRNGKey(0))
    is_bundle = (path / BUNDLE_MARKER).is_file()
    if is_bundle:
        target = _cast(PolicyBundle(ac_params=ts.ac_params, model_params=ts.model_params,
                                    normalizer=ts.normalizer, cfg=cfg), jnp.float16)
        with Checkpointer(path) as ck:
            restored = ck.restore_latest(target)
        if restored is None:
            raise PolicyLoadError(f"{path} holds no checkpoint")
        bundle = _cast(restored[0], jnp.float32)
    elif (path / "policy" / BUNDLE_MARKER).is_file():
        return load_policy(path / "policy", robot)
    else:
        raise PolicyLoadError(f"{path} is not a policy bundle (no {BUNDLE_MARKER}); pass a "
                              "bundle folder such as <run>/policy written by viploco-train")
    return bundle, trainer
