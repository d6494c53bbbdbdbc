"""Trainer.init: the envs' first episodes start at spread-out steps of their time limit."""

import dataclasses

import jax
import numpy as np
import pytest

from viploco.training.config import smoke_preset
from viploco.training.trainer import Trainer


def test_first_episodes_start_at_random_steps_unless_switched_off():
    cfg = smoke_preset("go1")
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, num_envs=16))
    tr = Trainer(cfg)
    steps = np.asarray(tr.init(jax.random.PRNGKey(0)).env.info.step)
    assert steps.shape == (16,)
    assert steps.min() >= 0 and steps.max() < tr.env.episode_steps
    assert len(set(steps.tolist())) > 8                  # spread, not one common step
    off = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train,
                                                             random_initial_step=False))
    np.testing.assert_array_equal(np.asarray(Trainer(off).init(
        jax.random.PRNGKey(0)).env.info.step), 0)


def test_model_dt_must_be_the_envs_model_step():
    cfg = smoke_preset("go1")
    bad = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, dt=0.2))
    with pytest.raises(ValueError, match=r"model.dt \(0.2 s\).*--model.dt 0.1"):
        Trainer(bad)


def test_method_label_names_what_the_config_trains():
    from viploco.model.config import Objective
    from viploco.training.config import ModelFeature, method_label

    cfg = smoke_preset("go1")

    def label(feature, objective=Objective.VARIATIONAL):
        return method_label(dataclasses.replace(
            cfg, train=dataclasses.replace(cfg.train, feature=feature),
            model=dataclasses.replace(cfg.model, objective=objective)))

    assert label(ModelFeature.H_AND_IMAGINED) == "vip-loco (variational)"
    assert label(ModelFeature.H_AND_IMAGINED, Objective.CONSISTENCY) == "vip-loco (consistency)"
    assert label(ModelFeature.H_ONLY) == "wmp"            # not merged with VIP-Loco in Fig. 4
    assert label(ModelFeature.NONE) == "ppo (blind)"
    from viploco.training.networks import HistoryEncoderKind

    him = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, feature=ModelFeature.NONE),
                              networks=dataclasses.replace(
                                  cfg.networks, history_encoder=HistoryEncoderKind.HIM))
    assert method_label(him) == "him-loco"
    blind = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, use_depth=False))
    assert method_label(blind) == "pip-loco"
    assert method_label(dataclasses.replace(
        blind, model=dataclasses.replace(blind.model, objective=Objective.CONSISTENCY))
    ) == "pip-loco (consistency)"


def test_trainers_of_one_traced_config_share_the_env_and_the_compiled_iteration():
    """A second Trainer for a config that differs only in loop-only fields (how long, which
    start key, when to log and save) reuses the first one's env, jitted reset and jitted
    iteration (no second trace); any other difference gets its own."""
    from viploco.training.config import LOOP_ONLY_TRAIN_FIELDS

    cfg = smoke_preset("go1")
    a = Trainer(cfg)
    loop_only = {"iterations": 7, "seed": 3, "log_every": 5, "checkpoint_every": 2,
                 "keep_checkpoints": 9}
    assert set(loop_only) == set(LOOP_ONLY_TRAIN_FIELDS)
    b = Trainer(dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, **loop_only)))
    assert b.iteration is a.iteration and b.env is a.env and b._reset is a._reset
    assert b.cfg.train.iterations == 7  # the trainer keeps its own config
    traced = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, model_updates=3))
    c = Trainer(traced)
    assert c.iteration is not a.iteration and c.env is a.env
    other_env = dataclasses.replace(cfg, tiles=dataclasses.replace(cfg.tiles, initial_level=1))
    assert Trainer(other_env).env is not a.env
    explicit = Trainer(cfg, env=a.env)  # an explicit env is never shared
    assert explicit.iteration is not a.iteration and explicit._reset is not a._reset


def test_the_traced_iteration_reads_no_loop_only_field():
    """What makes the sharing above safe: the trainer never reads a loop-only field."""
    import inspect
    import re

    import viploco.training.trainer as trainer_mod
    from viploco.training.config import LOOP_ONLY_TRAIN_FIELDS

    src = inspect.getsource(trainer_mod)
    for field in LOOP_ONLY_TRAIN_FIELDS:  # also through an alias (tc = cfg.train; tc.seed)
        assert not re.search(rf"\.{field}\b", src), field
