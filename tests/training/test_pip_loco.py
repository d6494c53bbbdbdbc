"""PIP-Loco baseline (a blind internal model, ``model.use_depth`` False): it trains where no
camera exists, stores no image, and its bundle loads without depth networks."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from viploco.training.config import method_label, smoke_preset
from viploco.training.export import export_policy, load_policy
from viploco.training.trainer import Trainer


def test_a_pip_loco_run_trains_a_blind_model_on_flat_ground(tmp_path):
    cfg = smoke_preset("go1")
    cfg = dataclasses.replace(cfg, terrain="flat",   # the flat floor has no camera
                              model=dataclasses.replace(cfg.model, use_depth=False))
    assert method_label(cfg) == "pip-loco"
    tr = Trainer(cfg)
    ts = tr.init(jax.random.PRNGKey(0))
    assert ts.buffer.depth.shape[-2:] == (0, 0)
    assert not {"depth_encoder", "depth_decoder"} & set(ts.model_params.variables)
    for _ in range(2):                      # the buffer holds a full sequence after 2
        ts, met = tr.iteration(ts)
    assert float(met["model/active"]) == 1.0
    assert float(met["model/recon_depth"]) == 0.0
    for name in ("model/loss", "model/com_post_mse", "model/recon_proprio"):
        assert np.isfinite(float(met[name])) and float(met[name]) > 0.0
    assert float(met["model/feature_change_at_model_step"]) > 0.0
    bundle, _ = load_policy(export_policy(tr, ts, tmp_path / "policy"), robot="go1")
    assert bundle.cfg.model.use_depth is False
    assert set(bundle.model_params.variables) == set(ts.model_params.variables) - {
        "proprio_decoder"}
