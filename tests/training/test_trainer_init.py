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
