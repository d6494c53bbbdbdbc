"""The two baselines with their own pieces, trained for real in one compiled run (one
compilation for both, to keep CI short): HIM-Loco's estimator (``networks.history_encoder``
him) on top of PIP-Loco's blind internal model (``model.use_depth`` False) on flat ground,
where no camera exists. Each piece must train, and the bundle must load and act the same."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from viploco.training.config import smoke_preset
from viploco.training.export import export_policy, load_policy
from viploco.training.networks import HistoryEncoderKind, actor_dist
from viploco.training.trainer import Trainer


def test_him_estimator_and_blind_model_train_and_their_bundle_acts_the_same(tmp_path):
    cfg = smoke_preset("go1")
    cfg = dataclasses.replace(
        cfg, terrain="flat",                                   # the flat floor has no camera
        model=dataclasses.replace(cfg.model, use_depth=False),
        networks=dataclasses.replace(cfg.networks, history_encoder=HistoryEncoderKind.HIM))
    tr = Trainer(cfg)
    ts = tr.init(jax.random.PRNGKey(0))
    assert ts.buffer.depth.shape[-2:] == (0, 0)                # no image stored
    assert not {"depth_encoder", "depth_decoder"} & set(ts.model_params.variables)
    before = jax.tree.map(np.asarray, ts.ac_params.history_encoder)
    for _ in range(2):                      # the model's buffer holds a full sequence after 2
        ts, met = tr.iteration(ts)
    # the blind model trains
    assert float(met["model/active"]) == 1.0
    assert float(met["model/recon_depth"]) == 0.0
    for name in ("model/loss", "model/com_post_mse", "model/recon_proprio"):
        assert np.isfinite(float(met[name])) and float(met[name]) > 0.0
    # the estimator trains: every leaf (encoder, target, prototypes) moved
    for name in ("him/velocity_loss", "him/swap_loss"):
        assert np.isfinite(float(met[name])) and float(met[name]) > 0.0
    assert 0.0 < float(met["him/valid_fraction"]) <= 1.0
    moved = jax.tree.map(lambda a, b: float(np.abs(a - np.asarray(b)).max()), before,
                         ts.ac_params.history_encoder)
    assert min(jax.tree.leaves(moved)) > 0.0
    # the bundle: the same configuration, no depth networks, the same actions
    bundle, _ = load_policy(export_policy(tr, ts, tmp_path / "policy"), robot="go1")
    assert bundle.cfg.model.use_depth is False
    assert bundle.cfg.networks.history_encoder is HistoryEncoderKind.HIM
    assert set(bundle.model_params.variables) == set(ts.model_params.variables) - {
        "proprio_decoder"}
    feat = jax.numpy.zeros((cfg.train.num_envs, tr.obs_dims.model_feature))
    obs = tr.policy_obs(ts.normalizer, ts.env, feat)
    np.testing.assert_allclose(np.asarray(actor_dist(bundle.ac_params, obs).mean()),
                               np.asarray(actor_dist(ts.ac_params, obs).mean()), atol=2e-2)
