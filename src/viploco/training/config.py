"""Experiment configuration: one frozen dataclass per component, composed in :class:`ExperimentConfig`.

Presets (``smoke``, ``quick``, ``paper``) are functions that return a full config;
they change sizes and counts only. The CLI exposes every field once (tyro reads these
dataclasses), and the resolved config is saved with every run.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any

import tyro

from viploco.env.config import EnvConfig
from viploco.env.tile_terrain import TileTerrainConfig
from viploco.model.config import InternalModelConfig, Objective, small_model_config
from viploco.robots.model import PhysicsConfig
from viploco.training.networks import HistoryEncoderKind, NetworkConfig, small_network_config
from viploco.training.ppo import PPOConfig


class ModelFeature(enum.Enum):
    """What the actor and critic receive from the internal model (the method's core switch)."""

    H_AND_IMAGINED = "h_and_imagined"
    """VIP-Loco: sg(h, X) with X the H imagined kinodynamic states (Alg. 1)."""
    H_ONLY = "h_only"
    """WMP: sg(h) only (the imagined states are zeros)."""
    NONE = "none"
    """Blind PPO (no internal model in the policy input)."""


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Loop-level settings of the trainer."""

    num_envs: Annotated[int, tyro.conf.arg(aliases=("--envs",))] = 4096
    """Parallel envs (sharded over all local devices)."""
    iterations: Annotated[int, tyro.conf.arg(aliases=("--iterations",))] = 1500
    """PPO iterations (each: rollout, PPO epochs, internal-model updates)."""
    seed: Annotated[int, tyro.conf.arg(aliases=("--seed",))] = 0
    model_updates: int = 10
    """Internal-model gradient steps per iteration (method_numbers: 10)."""
    model_batch: int = 16
    """Sequences per internal-model update (method_numbers: 16)."""
    model_seq_len: int = 64
    """Model steps per training sequence (method_numbers: 64; 6.4 s at 10 Hz)."""
    model_buffer_len: int = 64
    """Model steps kept per env in the ring buffer of recent sequences (>= model_seq_len)."""
    model_warmup_env_steps: int = 10_000
    """Internal-model updates start after this many env steps (method_numbers: 10k) and once
    the buffer holds a full sequence."""
    feature: Annotated[ModelFeature, tyro.conf.EnumChoicesFromValues] = (
        ModelFeature.H_AND_IMAGINED)
    random_initial_step: bool = True
    """Start each env's first episode at a uniformly random step of its time limit (as
    rsl_rl's ``init_at_random_ep_len``): the envs' time-outs then spread over the iterations
    instead of all falling in the same one every episode length. False: every env at step 0."""
    log_every: int = 1
    checkpoint_every: int = 50
    """Iterations between checkpoints (and one at the end)."""
    keep_checkpoints: int = 2

    def __post_init__(self) -> None:
        if self.num_envs < 1 or self.iterations < 0:
            raise ValueError("TrainConfig: num_envs must be >= 1 and iterations >= 0")
        if self.model_buffer_len < self.model_seq_len:
            raise ValueError("TrainConfig: model_buffer_len must be >= model_seq_len")
        if self.model_batch > self.num_envs:
            raise ValueError(
                f"TrainConfig: model_batch ({self.model_batch}) > num_envs ({self.num_envs}); "
                "lower --train.model-batch or raise --envs")


LOOP_ONLY_TRAIN_FIELDS = ("iterations", "seed", "log_every", "checkpoint_every",
                          "keep_checkpoints")
"""TrainConfig fields that only the Python loop of ``viploco-train`` reads (how long, which
start key, when to log and save), never the traced iteration. Two configs that differ only
in these trace the same iteration (``viploco.training.trainer`` shares it between them)."""


@dataclasses.dataclass(frozen=True)
class ExperimentConfig:
    """A whole training run."""

    robot: str = "go1"
    terrain: str = "mixed"
    """'mixed' (curriculum mix), 'flat' (bare floor, no camera), or one tile type, e.g.
    'rough_flat' or 'stairs_up' (viploco.env.factory.TERRAIN_CHOICES)."""
    env: EnvConfig = EnvConfig()
    tiles: TileTerrainConfig = TileTerrainConfig()
    model: InternalModelConfig = InternalModelConfig()
    networks: NetworkConfig = NetworkConfig()
    ppo: PPOConfig = dataclasses.field(default_factory=lambda: PPOConfig(steps_per_env=25))
    train: TrainConfig = TrainConfig()


def method_label(cfg: ExperimentConfig) -> str:
    """The method a config trains, as results files and Fig. 4 name it: "vip-loco
    (variational)" / "vip-loco (consistency)" (h and imagined states), "wmp" / "wmp
    (consistency)" (h only), "ppo (blind)" (no internal model in the policy input), "him-loco"
    (no internal model, HIM-Loco's estimator reads the history), "pip-loco" (h and imagined
    states of a blind internal model, ``model.use_depth`` False)."""
    feature, objective = cfg.train.feature, cfg.model.objective
    him_estimator = cfg.networks.history_encoder is HistoryEncoderKind.HIM
    if feature is ModelFeature.NONE:
        return "him-loco" if him_estimator else "ppo (blind)"
    if feature is ModelFeature.H_ONLY:
        label = "wmp" if objective is Objective.VARIATIONAL else f"wmp ({objective.value})"
    elif not cfg.model.use_depth:
        label = ("pip-loco" if objective is Objective.VARIATIONAL
                 else f"pip-loco ({objective.value})")
    else:
        label = f"vip-loco ({objective.value})"
    return f"{label} + him estimator" if him_estimator else label


def traced_config(cfg: ExperimentConfig) -> ExperimentConfig:
    """``cfg`` with the fields that only the Python loop reads (``LOOP_ONLY_TRAIN_FIELDS``) at
    their defaults: configs with equal traced configs trace the same iteration."""
    defaults = TrainConfig()
    loop_only = {f: getattr(defaults, f) for f in LOOP_ONLY_TRAIN_FIELDS}
    return dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, **loop_only))


def smoke_preset(robot: str = "go1") -> ExperimentConfig:
    """Finishes on a 2-core CPU in a few minutes: tiny nets, 8 envs, 2 iterations."""
    return ExperimentConfig(
        robot=robot,
        env=EnvConfig(physics=PhysicsConfig()),
        model=dataclasses.replace(small_model_config(), objective=Objective.VARIATIONAL),
        networks=small_network_config(),
        ppo=PPOConfig(steps_per_env=10, num_epochs=2, num_minibatches=2),
        train=TrainConfig(num_envs=8, iterations=2, model_updates=1, model_batch=4,
                          model_seq_len=4, model_buffer_len=4, model_warmup_env_steps=0,
                          checkpoint_every=1),
    )


def quick_preset(robot: str = "go1") -> ExperimentConfig:
    """A short GPU run: full-size nets, 4096 envs, 300 iterations."""
    return dataclasses.replace(ExperimentConfig(robot=robot),
                               train=TrainConfig(iterations=300))


def paper_preset(robot: str = "go1") -> ExperimentConfig:
    """The paper's settings (5k iterations at 4096 envs)."""
    return dataclasses.replace(ExperimentConfig(robot=robot),
                               train=TrainConfig(iterations=5000))


PRESETS = {"smoke": smoke_preset, "quick": quick_preset, "paper": paper_preset}


ADDED_KEYS = {"env.randomization.pushes": True, "model.x_stop_gradient": False,
              "model.estimator_zero_init": False, "model.estimator_nominal_bias": False,
              "model.com_loss_normalized": False, "model.com_variance_floor": 1e-4,
              "model.prior_semi_implicit": False, "env.centerline_lookahead": None,
              "model.chain_remat": "dots", "model.chain_unroll": 4,
              "env.physics.reuse_mass_factor": True, "model.chain_param_grads": "batched",
              "env.physics.solver_fixed_trips": True, "ppo.matmul_precision": "default",
              "env.physics.unrolled_cholesky": False}
"""Config keys added after runs were saved without them, with the value that behaves as the
code did before: a saved config without the key is rebuilt with that value
(:func:`config_from_dict`, for runs and policy bundles), and its run resumes when it has
that value. Add a key here only when that value reproduces the old behaviour exactly:
``model.chain_remat``: every setting computes the same values and gradients, runs before it
had NONE; likewise ``model.chain_unroll``, to float rounding, runs before it had 1;
``model.chain_param_grads``, to float rounding, runs before it had IN_CHAIN;
``env.physics.reuse_mass_factor``: the same physics bit for bit, plain ``mjx.step`` before;
``env.physics.solver_fixed_trips``: the same physics bit for bit on the CPU, MJX's solver loop
before; ``ppo.matmul_precision``: the backend default, as before the option;
``env.physics.unrolled_cholesky``: off, MJX's Cholesky solves, as before the option; the five
x options (``model.x_stop_gradient`` ... ``model.prior_semi_implicit``): off, as before each
existed. These six differ from today's defaults (the kernel on since session 42, the x
options since session 43); every other value here is its field's default."""


def config_from_dict(cls: type, data: Any, added_keys: Mapping[str, Any] | None = None,
                     _prefix: str = "") -> Any:
    """Rebuild a (nested) config dataclass from :func:`viploco.cli.train.config_to_dict` output.

    Unknown keys raise ``ValueError`` naming them (a config from another viploco version).
    A field the saved config lacks takes its ``added_keys`` value (dotted path relative to
    ``cls``; for an ExperimentConfig, :data:`ADDED_KEYS`: the behaviour of the code that saved
    it) where one is given, else the current default.
    """
    import typing

    if not (dataclasses.is_dataclass(cls) and isinstance(data, dict)):
        return data
    hints = typing.get_type_hints(cls, include_extras=True)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown field(s) {unknown} in the saved config")
    kwargs = {}
    for f in dataclasses.fields(cls):
        path = _prefix + f.name
        if f.name not in data:
            if added_keys and path in added_keys:
                kwargs[f.name] = _coerce(hints[f.name], added_keys[path])
            continue
        kwargs[f.name] = _coerce(hints[f.name], data[f.name], added_keys, path + ".")
    return cls(**kwargs)


def _coerce(tp: Any, value: Any, added_keys: Mapping[str, Any] | None = None,
            prefix: str = "") -> Any:
    """``value`` as type ``tp``; a nested config dataclass through :func:`config_from_dict`
    (``added_keys`` and the dotted ``prefix`` of its fields passed on)."""
    import types
    import typing

    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        return _coerce(typing.get_args(tp)[0], value, added_keys, prefix)
    if origin in (typing.Union, types.UnionType):
        if value is None:
            return None
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return _coerce(args[0], value, added_keys, prefix) if len(args) == 1 else value
    if dataclasses.is_dataclass(tp):
        return config_from_dict(tp, value, added_keys, prefix)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        if issubclass(tp, int):
            return tp(int(value))
        return tp(value)
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v) for v in value)
        return tuple(_coerce(a, v) for a, v in zip(args, value))
    return value


def config_to_dict(obj: Any) -> Any:
    """JSON-able dict of a (nested) config dataclass; enums by value, tuples as lists."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: config_to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, enum.Enum):
        return obj.value if not isinstance(obj, int) else int(obj)
    if isinstance(obj, (list, tuple)):
        return [config_to_dict(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    return obj
