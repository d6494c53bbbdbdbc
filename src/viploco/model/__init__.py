"""Internal model of VIP-Loco: RSSM with kinodynamic CoM state, its losses, imagination.

Public API (pure functions over the pytrees of :mod:`viploco.model.state`)::

    params = init_params(key, cfg, dims)
    state = initial_state(params, B)
    post, prior, stats = observe_step(params, state, prev_action, proprio, depth, is_first, key)
    state = imagine_step(params, state, action, key)
    X, post = imagine_augment(params, state, prev_action, proprio, depth, is_first, H, key)
    loss, metrics = model_loss(params, batch, key, cfg)
    params, opt_state, metrics = train_step(params, opt_state, batch, key, cfg)
"""

from viploco.model.config import (
    ChainParamGrads,
    ChainRemat,
    InternalModelConfig,
    ModelDims,
    Objective,
    small_model_config,
)
from viploco.model.losses import com_targets, model_loss
from viploco.model.rigid_body import GRAVITY, rigid_body_step
from viploco.model.rssm import (
    embed,
    feature,
    imagine_augment,
    imagine_step,
    imagine_step_from_noise,
    imagine_step_with_logp,
    init_params,
    initial_state,
    observe_sequence,
    observe_step,
    physical_params,
    policy,
    prior_noise,
    reward,
    value,
)
from viploco.model.state import (
    InternalModelParams,
    ModelBatch,
    ModelState,
    ObserveStats,
)
from viploco.model.train import make_optimizer, train_step

__all__ = [
    "GRAVITY",
    "ChainParamGrads",
    "ChainRemat",
    "InternalModelConfig",
    "InternalModelParams",
    "ModelBatch",
    "ModelDims",
    "ModelState",
    "Objective",
    "ObserveStats",
    "com_targets",
    "embed",
    "feature",
    "imagine_augment",
    "imagine_step",
    "imagine_step_from_noise",
    "imagine_step_with_logp",
    "init_params",
    "initial_state",
    "make_optimizer",
    "model_loss",
    "observe_sequence",
    "observe_step",
    "physical_params",
    "policy",
    "prior_noise",
    "reward",
    "rigid_body_step",
    "small_model_config",
    "train_step",
    "value",
]
