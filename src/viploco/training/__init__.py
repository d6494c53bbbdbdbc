"""Expert-policy training: actor-critic networks, PPO, observation normalisation, sharding.

The trainer loop (``trainer.py``) composes these pure pieces into one jitted iteration.
"""

from viploco.training.distributed import (
    constrain_envs,
    env_sharding,
    make_mesh,
    replicate,
    replicated,
    shard_envs,
)
from viploco.training.networks import (
    ActorCriticParams,
    NetworkConfig,
    ObsDims,
    PolicyObs,
    actor_dist,
    actor_mean_log_std,
    critic_value,
    estimated_velocity,
    init_actor_critic,
    model_feature_dim,
    small_network_config,
)
from viploco.training.normalization import RunningStats
from viploco.training.ppo import (
    PPOBatch,
    PPOConfig,
    compute_gae,
    make_ppo_optimizer,
    ppo_loss,
    ppo_update,
)

__all__ = [
    "ActorCriticParams",
    "NetworkConfig",
    "ObsDims",
    "PPOBatch",
    "PPOConfig",
    "PolicyObs",
    "RunningStats",
    "actor_dist",
    "actor_mean_log_std",
    "compute_gae",
    "constrain_envs",
    "critic_value",
    "env_sharding",
    "estimated_velocity",
    "init_actor_critic",
    "make_mesh",
    "make_ppo_optimizer",
    "model_feature_dim",
    "ppo_loss",
    "ppo_update",
    "replicate",
    "replicated",
    "shard_envs",
    "small_network_config",
]
