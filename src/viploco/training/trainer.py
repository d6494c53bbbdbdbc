"""One jitted training iteration: rollout with the internal model in the loop, PPO, model updates.

Timing. The policy runs at 50 Hz; the internal model steps every ``model_decimation``
(= 5) policy steps (10 Hz). A rollout of ``steps_per_env`` policy steps (a multiple of 5)
is a scan over model steps, each a scan over 5 policy steps:

* at the model step: Alg. 1 (``imagine_augment``) on the current proprio + depth gives
  the imagined states X and the posterior y; the actor/critic feature sg(h, X) is held
  for the next 5 policy steps;
* the env renders depth on the last policy step of each group, so the next model step
  sees a fresh image (depth at 10 Hz, all envs in lockstep);
* an env that resets inside a group gets the initial-state feature until the next model
  step, where its model restarts (``is_first``).

After the rollout: GAE and PPO epochs; the model steps of the rollout are appended to a
ring buffer of the last ``model_buffer_len`` model steps per env, from which
``model_updates`` gradient steps are taken on ``model_batch`` sequences of
``model_seq_len`` steps (once the warm-up is over). Everything is one compiled function;
Python only runs between iterations. In code the three phases are ``Trainer.rollout``,
``Trainer.policy_update`` and ``Trainer.model_update``, composed by ``_iteration`` (and
timed one by one by ``experiments/bench/iteration_bench.py --phases``).

Sharing. Trainers built in one process without an explicit env share the env and its
jitted reset when their env configs are equal, and the jitted iteration when their traced
configs are (``viploco.training.config.traced_config``). A second run
of a config (``--resume`` in a notebook, the test suite's smoke runs) then reuses the trace
and the compiled program instead of tracing the env, the internal model and PPO again
(~25 s of the smoke preset's ~30 s on a 2-core CPU). The iteration's trace reads only the
config and objects built from it.
"""

from __future__ import annotations

import collections
import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct
from jax.sharding import NamedSharding, PartitionSpec

from viploco import model as im
from viploco.env.core import LocomotionEnv
from viploco.env.factory import build_env
from viploco.env.state import EnvState
from viploco.model.latent import symlog
from viploco.terrain.curriculum import mean_level_per_type
from viploco.terrain.types import TerrainType
from viploco.training import him
from viploco.training import normalization as rs
from viploco.training.config import ExperimentConfig, ModelFeature, traced_config
from viploco.training.distributed import ENV_AXIS, make_mesh, replicated
from viploco.training.networks import (
    ActorCriticParams,
    HistoryEncoderKind,
    ObsDims,
    PolicyObs,
    actor_dist,
    critic_value,
    init_actor_critic,
)
from viploco.training.ppo import PPOBatch, compute_gae, make_ppo_optimizer, ppo_update

Array = jax.Array


@struct.dataclass
class ObsNormalizer:
    """Running statistics of the actor/critic inputs (part of the training state)."""

    proprio: rs.RunningStats
    """(P,) stats of proprio vectors (applied to every history entry)."""
    privileged: rs.RunningStats
    """(D,) stats of the privileged vector."""


@struct.dataclass
class ModelBuffer:
    """Ring buffer of the last L model steps of every env (time-major (L, B, ...))."""

    proprio: Array
    depth: Array
    """(L, B, H, W) uint8, depth quantised from [-0.5, 0.5] to 0..255."""
    action: Array
    reward: Array
    value_target: Array
    com_state: Array
    expert_action: Array
    is_first: Array
    write: Array
    """() int32 next write slot."""
    count: Array
    """() int32 model steps written so far (saturates at L)."""


@struct.dataclass
class TrainState:
    """Everything a training run carries between iterations (checkpointed whole)."""

    env: EnvState
    model_state: im.ModelState
    """y for the next model step, (B, ...)."""
    model_prev_action: Array
    """(B, na) action applied at the previous model step."""
    is_first: Array
    """(B,) bool, the next model step starts a new episode."""
    ac_params: ActorCriticParams
    ppo_opt: optax.OptState
    lr: Array
    estimator_opt: optax.OptState | None
    """Optimiser state of the HIM-Loco estimator (None unless
    ``networks.history_encoder`` is HIM)."""
    model_params: im.InternalModelParams | None
    model_opt: optax.OptState | None
    normalizer: ObsNormalizer
    buffer: ModelBuffer | None
    key: Array
    iteration: Array
    env_steps: Array
    """() float32 env steps taken so far (float: int32 overflows at paper scale)."""


@struct.dataclass
class Rollout:
    """Phase 1's output: the state after the rollout and what it recorded."""

    env: EnvState
    """(B, ...) the envs after the last policy step."""
    model_state: im.ModelState
    """(B, ...) y for the next model step."""
    prev_action: Array
    """(B, na) action applied at the last model step."""
    is_first: Array
    """(B,) bool, the next model step starts a new episode."""
    steps: dict[str, Any]
    """Per policy step, (T, B, ...): obs, action, logp, value, reward, done, trunc, lin_vel
    [m/s], metrics, proprio_raw, priv_raw."""
    model_steps: dict[str, Any]
    """Per model step, (K, B, ...): proprio, depth, com_state, is_first, action,
    expert_action, reward (summed over the model step's policy steps)."""
    rate_metrics: dict[str, Array]
    """The 10 Hz check (``_feature_rate``); empty without a model."""


@struct.dataclass
class PolicyUpdate:
    """Phase 2's output: the actor-critic after PPO and the updated normaliser."""

    ac_params: ActorCriticParams
    ppo_opt: optax.OptState
    lr: Array
    estimator_opt: optax.OptState | None
    normalizer: ObsNormalizer
    returns: Array
    """(T, B) GAE returns (the model's value targets)."""
    metrics: dict[str, Array]


@struct.dataclass
class ModelUpdate:
    """Phase 3's output: the internal model after its updates and the ring buffer."""

    model_params: im.InternalModelParams | None
    model_opt: optax.OptState | None
    buffer: ModelBuffer | None
    env_steps: Array
    metrics: dict[str, Array]


def _quantize(depth: Array) -> Array:
    return jnp.clip(jnp.round((depth + 0.5) * 255.0), 0, 255).astype(jnp.uint8)


def _dequantize(q: Array) -> Array:
    return q.astype(jnp.float32) / 255.0 - 0.5


_SHARED_MAX = 4
_shared_envs: collections.OrderedDict[tuple, tuple[LocomotionEnv, Any]] = (
    collections.OrderedDict())
"""(robot, terrain, env config, tile config) -> (env, jitted batched reset)."""
_shared_iterations: collections.OrderedDict[ExperimentConfig, Any] = collections.OrderedDict()
"""traced config -> jitted iteration. Both hold the most recent ``_SHARED_MAX`` entries (see
the module docstring)."""


def _shared(table: collections.OrderedDict, key: Any, build: Any) -> Any:
    """``table[key]``, built by ``build()`` on a miss; the table keeps its ``_SHARED_MAX`` most
    recently used entries."""
    if key in table:
        table.move_to_end(key)
        return table[key]
    table[key] = value = build()
    while len(table) > _SHARED_MAX:
        table.popitem(last=False)
    return value


class Trainer:
    """Builds the env, the networks and the jitted iteration for one experiment."""

    def __init__(self, cfg: ExperimentConfig, env: LocomotionEnv | None = None) -> None:
        self.cfg = cfg
        share = env is None
        if share:
            def new_env():
                built = build_env(cfg.robot, cfg.terrain, cfg=cfg.env, tile=cfg.tiles)
                return built, jax.jit(jax.vmap(built.reset))

            env, self._reset = _shared(_shared_envs, (cfg.robot, cfg.terrain, cfg.env,
                                                      cfg.tiles), new_env)
        else:
            self._reset = jax.jit(jax.vmap(env.reset))
        self.env = env
        e = self.env
        self.decim = e.cfg.model_decimation
        T = cfg.ppo.steps_per_env
        if T % self.decim:
            raise ValueError(
                f"ppo.steps_per_env ({T}) must be a multiple of env.model_decimation "
                f"({self.decim}) so that every rollout starts on a model step")
        self.model_steps = T // self.decim
        model_dt = e.dt * self.decim
        if abs(cfg.model.dt - model_dt) > 1e-9:
            raise ValueError(
                f"model.dt ({cfg.model.dt} s) is not the env's model step ({model_dt:g} s = "
                f"policy step {e.dt:g} s x model_decimation {self.decim}): "
                f"the rigid-body prior would integrate the wrong step; pass --model.dt "
                f"{model_dt:g}")
        shapes = e.observation_shapes()
        self.num_actions = e.action_size
        self.use_model = cfg.train.feature is not ModelFeature.NONE
        self.model_sees_depth = self.use_model and cfg.model.use_depth
        depth_hw = shapes["depth"] if self.model_sees_depth else (0, 0)
        if self.model_sees_depth and depth_hw == (0, 0):
            raise ValueError(
                f"terrain {cfg.terrain!r} has no depth camera; the internal model needs one. "
                "Train on tiles (--terrain mixed, a type, or rough_flat for the flat tile), use "
                "a blind model (--model.no-use-depth) or --train.feature none")
        self.com_dim = shapes["com_state"][0]
        self.proprio_dim = shapes["proprio"][0]
        self.model_dims = im.ModelDims(proprio=self.proprio_dim, action=self.num_actions,
                                       joints=(self.com_dim - 12) // 2,
                                       depth_hw=depth_hw,
                                       unbounded_joints=e.spec.unbounded_joints,
                                       nominal_height=e.spec.nominal_base_height,
                                       nominal_q=tuple(e.spec.nominal_q))
        horizon = cfg.model.imag_horizon
        feat_dim = (cfg.model.deter + horizon * self.com_dim) if self.use_model else 1
        self.obs_dims = ObsDims(proprio=self.proprio_dim, privileged=shapes["privileged"][0],
                                action=self.num_actions, model_feature=feat_dim,
                                history_len=shapes["history"][0], scan=shapes["scan"][0])
        self.net_cfg = dataclasses.replace(cfg.networks, use_model_feature=self.use_model)
        self.ppo_opt = make_ppo_optimizer(cfg.ppo)
        self.use_him = cfg.networks.history_encoder is HistoryEncoderKind.HIM
        self.him_opt = (him.make_him_optimizer(cfg.networks.him, cfg.ppo.learning_rate)
                        if self.use_him else None)
        self.model_opt = im.make_optimizer(cfg.model) if self.use_model else None
        new_iteration = lambda: jax.jit(self._iteration, donate_argnums=0)
        self.iteration = (_shared(_shared_iterations, traced_config(cfg), new_iteration)
                          if share else new_iteration())

    # ------------------------------------------------------------------ init
    def init(self, key: Array) -> TrainState:
        cfg, e = self.cfg, self.env
        B = cfg.train.num_envs
        k_env, k_ac, k_model, k_step, key = jax.random.split(key, 5)
        env_state = self._reset(jax.random.split(k_env, B))
        if cfg.train.random_initial_step:
            steps = jax.random.randint(k_step, (B,), 0, e.episode_steps, jnp.int32)
            env_state = env_state.replace(info=env_state.info.replace(step=steps))
        ac = init_actor_critic(k_ac, self.net_cfg, self.obs_dims)
        model_params = model_opt = buffer = None
        if self.use_model:
            model_params = im.init_params(k_model, cfg.model, self.model_dims)
            model_opt = self.model_opt.init(model_params)
            buffer = self._empty_buffer(B)
            y0 = im.initial_state(model_params, B)
        else:
            y0 = im.ModelState(h=jnp.zeros((B, 1)), z=jnp.zeros((B, 1)), x=jnp.zeros((B, 1)))
        ts = TrainState(
            env=env_state, model_state=y0, model_prev_action=jnp.zeros((B, self.num_actions)),
            is_first=jnp.ones((B,), bool), ac_params=ac, ppo_opt=self.ppo_opt.init(ac),
            lr=jnp.float32(cfg.ppo.learning_rate),
            estimator_opt=self.him_opt.init(ac.history_encoder) if self.use_him else None,
            model_params=model_params,
            model_opt=model_opt,
            normalizer=ObsNormalizer(rs.RunningStats.init(self.proprio_dim),
                                     rs.RunningStats.init(self.obs_dims.privileged)),
            buffer=buffer, key=key, iteration=jnp.zeros((), jnp.int32),
            env_steps=jnp.zeros((), jnp.float32))
        return self.place(ts)

    def place(self, ts: TrainState) -> TrainState:
        """Shard the per-env parts of the state over all devices (env axis), replicate the rest.

        On one device this only commits the arrays; with several, the jitted iteration runs
        SPMD over the ``envs`` mesh axis (GSPMD inserts the collectives: PPO/model losses and
        normalisation statistics reduce over all envs). Multi-host: call
        ``jax.distributed.initialize()`` first; the mesh then spans every host's devices.
        """
        mesh = make_mesh()
        n = mesh.devices.size
        if self.cfg.train.num_envs % n:
            raise ValueError(f"num_envs ({self.cfg.train.num_envs}) must be divisible by the "
                             f"{n} devices; change --envs")
        by_env = NamedSharding(mesh, PartitionSpec(ENV_AXIS))
        by_env_t = NamedSharding(mesh, PartitionSpec(None, ENV_AXIS))
        rep = replicated(mesh)
        put = lambda tree, sh: jax.device_put(tree, sh)
        buffer = ts.buffer
        if buffer is not None:
            buffer = jax.tree.map(lambda a: put(a, by_env_t if a.ndim >= 2 else rep), buffer)
        return ts.replace(
            env=put(ts.env, by_env), model_state=put(ts.model_state, by_env),
            model_prev_action=put(ts.model_prev_action, by_env),
            is_first=put(ts.is_first, by_env), buffer=buffer,
            ac_params=put(ts.ac_params, rep), ppo_opt=put(ts.ppo_opt, rep), lr=put(ts.lr, rep),
            estimator_opt=put(ts.estimator_opt, rep),
            model_params=put(ts.model_params, rep), model_opt=put(ts.model_opt, rep),
            normalizer=put(ts.normalizer, rep), key=put(ts.key, rep),
            iteration=put(ts.iteration, rep), env_steps=put(ts.env_steps, rep))

    def _empty_buffer(self, B: int) -> ModelBuffer:
        L = self.cfg.train.model_buffer_len
        H, W = self.model_dims.depth_hw
        z = lambda *s: jnp.zeros((L, B, *s))
        return ModelBuffer(
            proprio=z(self.proprio_dim), depth=jnp.zeros((L, B, H, W), jnp.uint8),
            action=z(self.num_actions), reward=z(), value_target=z(), com_state=z(self.com_dim),
            expert_action=z(self.num_actions), is_first=jnp.zeros((L, B), bool),
            write=jnp.zeros((), jnp.int32), count=jnp.zeros((), jnp.int32))

    # ------------------------------------------------------------------ helpers
    def policy_obs(self, normalizer: ObsNormalizer, env_state: EnvState,
                   feature: Array) -> PolicyObs:
        o = env_state.obs
        cmd = env_state.info.command * jnp.array([1.0, 1.0, self.env.cfg.ang_vel_scale])
        return PolicyObs(
            history=rs.normalize(normalizer.proprio, o.history),
            command=cmd,
            model_feature=jax.lax.stop_gradient(feature),
            privileged=rs.normalize(normalizer.privileged, o.privileged),
            scan=o.scan)

    def model_feature(self, y: im.ModelState, X: Array) -> Array:
        """(B, F) feature sg(h, X) for the actor/critic (per cfg.train.feature)."""
        B = y.h.shape[0]
        if not self.use_model:
            return jnp.zeros((B, 1))
        # symlog keeps the imagined states (velocities, positions) on a bounded scale for the
        # actor/critic MLPs, also while the model is still poor early in training
        X = symlog(X.reshape(B, -1))
        if self.cfg.train.feature is ModelFeature.H_ONLY:
            X = jnp.zeros_like(X)
        return jax.lax.stop_gradient(jnp.concatenate([y.h, X], axis=-1))

    def initial_feature(self, params: im.InternalModelParams | None, B: int) -> Array:
        if not self.use_model:
            return jnp.zeros((B, 1))
        y0 = im.initial_state(params, B)
        return self.model_feature(y0, jnp.zeros((B, self.cfg.model.imag_horizon, self.com_dim)))

    # ------------------------------------------------------------------ iteration
    def _iteration(self, ts: TrainState) -> tuple[TrainState, dict[str, Array]]:
        key, k_roll, k_ppo, k_model = jax.random.split(ts.key, 4)
        ro = self.rollout(ts, k_roll)
        pu = self.policy_update(ts, ro, k_ppo)
        mu = self.model_update(ts, ro, pu.returns, k_model)

        trs = ro.steps
        metrics = {k: jnp.mean(v) for k, v in trs["metrics"].items()
                   if k.startswith("reward/")}
        done_count = jnp.sum(trs["metrics"]["episode/done"])
        for k in ("return", "length", "distance", "terminated", "diverged"):
            metrics[f"episode/{k}"] = (jnp.sum(trs["metrics"][f"episode/{k}"])
                                       / jnp.maximum(done_count, 1.0))
        metrics["episode/count"] = done_count
        metrics["train/reward_per_step"] = jnp.mean(trs["reward"])
        metrics.update(pu.metrics)
        metrics.update(mu.metrics)
        metrics.update(ro.rate_metrics)
        metrics.update(self._terrain_metrics(ro.env))
        new = ts.replace(env=ro.env, model_state=ro.model_state, model_prev_action=ro.prev_action,
                         is_first=ro.is_first, ac_params=pu.ac_params, ppo_opt=pu.ppo_opt,
                         lr=pu.lr, estimator_opt=pu.estimator_opt,
                         model_params=mu.model_params, model_opt=mu.model_opt,
                         normalizer=pu.normalizer, buffer=mu.buffer, key=key,
                         iteration=ts.iteration + 1, env_steps=mu.env_steps)
        return new, metrics

    # The iteration's three phases, separate so that ``iteration_bench.py --phases`` can time
    # each under its own jit; the iteration composes them in one program.
    def rollout(self, ts: TrainState, key: Array) -> Rollout:
        """Phase 1: ``steps_per_env`` policy steps of every env, the internal model stepping
        every ``model_decimation`` of them (pure; ``ts`` is only read)."""
        B = self.cfg.train.num_envs
        step_env = jax.vmap(self.env.step, in_axes=(0, 0, None))
        feat0 = self.initial_feature(ts.model_params, B)

        def model_step(carry, k):
            env_state, y, prev_a, is_first = carry
            k_im, k_pol = jax.random.split(k)
            o = env_state.obs
            if self.use_model:
                X, y = im.imagine_augment(ts.model_params, y, prev_a, o.proprio, o.depth,
                                          is_first, None, k_im)
                feat = self.model_feature(y, X)
            else:
                feat = feat0
            # a blind model stores no image: (B, 0, 0)
            depth = o.depth if self.model_sees_depth else o.depth[..., :0, :0]
            m_obs = (o.proprio, depth, o.com_state, is_first)

            def policy_step(c, inp):
                env_state, feat, first_next, r_sum, a0, a0_mean = c
                j, kk = inp
                pobs = self.policy_obs(ts.normalizer, env_state, feat)
                dist = actor_dist(ts.ac_params, pobs)
                a = dist.sample(seed=kk)
                logp = dist.log_prob(a)
                v = critic_value(ts.ac_params, pobs)
                # the model sees the action the env applies (clipped), as the planner's are
                clip = self.env.spec.action_clip
                a0 = jnp.where(j == 0, jnp.clip(a, -clip, clip), a0)
                a0_mean = jnp.where(j == 0, dist.mean(), a0_mean)
                nxt = step_env(env_state, a, j == self.decim - 1)
                done = nxt.done
                feat = jnp.where(done[:, None], feat0, feat)
                tr = dict(obs=pobs, action=a, logp=logp, value=v, reward=nxt.reward,
                          done=nxt.terminated, trunc=nxt.truncated,
                          lin_vel=env_state.obs.privileged[:, :3], metrics=nxt.metrics,
                          proprio_raw=env_state.obs.proprio, priv_raw=env_state.obs.privileged)
                # a model step's reward is its own episode's: an env reset inside the model
                # step stops adding (the new episode's rewards are not this transition's)
                r_sum = r_sum + jnp.where(first_next, 0.0, nxt.reward)
                return (nxt, feat, first_next | done, r_sum, a0, a0_mean), tr

            zeros_a = jnp.zeros((B, self.num_actions))
            c0 = (env_state, feat, jnp.zeros((B,), bool), jnp.zeros((B,)), zeros_a, zeros_a)
            (env_state, _, first_next, r_sum, a0, a0_mean), trs = jax.lax.scan(
                policy_step, c0, (jnp.arange(self.decim), jax.random.split(k_pol, self.decim)))
            m = dict(proprio=m_obs[0], depth=m_obs[1], com_state=m_obs[2], is_first=m_obs[3],
                     action=a0, expert_action=a0_mean, reward=r_sum)
            return (env_state, y, a0, first_next), (trs, m)

        carry0 = (ts.env, ts.model_state, ts.model_prev_action, ts.is_first)
        (env_state, y, prev_a, is_first), (trs, ms) = jax.lax.scan(
            model_step, carry0, jax.random.split(key, self.model_steps))
        rate_metrics = self._feature_rate(trs) if self.use_model else {}
        # (K, 5, B, ...) -> (T, B, ...)
        trs = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), trs)
        return Rollout(env=env_state, model_state=y, prev_action=prev_a, is_first=is_first,
                       steps=trs, model_steps=ms, rate_metrics=rate_metrics)

    def policy_update(self, ts: TrainState, ro: Rollout, key: Array) -> PolicyUpdate:
        """Phase 2: GAE, the PPO epochs (and HIM-Loco's estimator), the normaliser update."""
        cfg, trs = self.cfg, ro.steps
        # a separate stream for the HIM update: the other methods' draws stay as they were
        k_him = jax.random.fold_in(key, 1)
        # Bootstrap value with the feature the actor held last (the rollout ends on a group
        # boundary, so the next step is a model step; the held feature is the standard
        # approximation of the one it would compute there).
        last_feat = trs["obs"].model_feature[-1]
        last_v = critic_value(ts.ac_params, self.policy_obs(ts.normalizer, ro.env, last_feat))
        adv, returns = compute_gae(trs["reward"], trs["value"], trs["done"], last_v,
                                   cfg.ppo.gamma, cfg.ppo.gae_lambda, trs["trunc"])
        batch = PPOBatch(obs=trs["obs"], actions=trs["action"], old_log_probs=trs["logp"],
                         old_values=trs["value"], advantages=adv, returns=returns,
                         true_lin_vel=trs["lin_vel"])
        ac, ppo_opt, lr, ppo_metrics = ppo_update(ts.ac_params, ts.ppo_opt, ts.lr, batch, key,
                                                  cfg.ppo)
        estimator_opt, him_metrics = ts.estimator_opt, {}
        if self.use_him:
            estimator, estimator_opt, him_metrics = self._him_update(
                ac, ts.estimator_opt, trs, ro.env, ts.normalizer, lr, k_him)
            ac = ac.replace(history_encoder=estimator)
        normalizer = ObsNormalizer(rs.update(ts.normalizer.proprio, trs["proprio_raw"]),
                                   rs.update(ts.normalizer.privileged, trs["priv_raw"]))
        metrics = {f"ppo/{k}": v for k, v in ppo_metrics.items()}
        metrics.update(him_metrics)
        return PolicyUpdate(ac_params=ac, ppo_opt=ppo_opt, lr=lr, estimator_opt=estimator_opt,
                            normalizer=normalizer, returns=returns, metrics=metrics)

    def model_update(self, ts: TrainState, ro: Rollout, returns: Array,
                     key: Array) -> ModelUpdate:
        """Phase 3: the rollout's model steps into the ring buffer, then the internal model's
        ``model_updates`` gradient steps (once the buffer is full and the warm-up is over).
        ``returns``: (T, B) the PPO returns, whose model-step entries are the value targets."""
        B = self.cfg.train.num_envs
        model_params, model_opt, buffer = ts.model_params, ts.model_opt, ts.buffer
        metrics: dict[str, Array] = {}
        env_steps = ts.env_steps + B * self.cfg.ppo.steps_per_env
        if self.use_model:
            ms = dict(ro.model_steps, value_target=returns[:: self.decim])
            buffer = self._append(buffer, ms)
            model_params, model_opt, metrics = self._model_updates(
                model_params, model_opt, buffer, env_steps, key)
        return ModelUpdate(model_params=model_params, model_opt=model_opt, buffer=buffer,
                           env_steps=env_steps, metrics=metrics)

    def _him_update(self, ac: ActorCriticParams, opt: optax.OptState, trs: dict[str, Any],
                    last_env: EnvState, normalizer: ObsNormalizer, lr: Array, key: Array):
        """The HIM-Loco estimator's update on this rollout: for each step t the history the
        actor saw, the next step's proprio frame and true velocity (from the state after the
        rollout for the last step), steps that ended an episode left out."""
        # the rollout's histories are normalised with its statistics; so is the last frame
        last_frame = rs.normalize(normalizer.proprio, last_env.obs.history)[:, -1]
        batch = him.next_step_batch(trs["obs"].history, trs["lin_vel"],
                                    trs["done"] | trs["trunc"], last_frame,
                                    last_env.obs.privileged[:, :3])
        p = self.cfg.ppo
        return him.him_update(ac.history_encoder, opt, batch, key, self.cfg.networks.him, lr,
                              p.num_epochs, p.num_minibatches)

    @staticmethod
    def _feature_rate(trs: dict[str, Any]) -> dict[str, Array]:
        """Check of the 10 Hz rate: how much the actor's model feature moved between
        consecutive policy steps inside a group (must be 0 except after a reset) and across
        model steps (> 0 once the model is trained)."""
        f = trs["obs"].model_feature  # (K, 5, B, F)
        done = (trs["done"] | trs["trunc"]).astype(f.dtype)  # (K, 5, B)
        within = jnp.sum(jnp.abs(f[:, 1:] - f[:, :-1]), axis=-1) * (1.0 - done[:, :-1])
        across = jnp.sum(jnp.abs(f[1:, 0] - f[:-1, -1]), axis=-1)
        return {"model/feature_change_within_group": jnp.mean(within),
                "model/feature_change_at_model_step": jnp.mean(across) if f.shape[0] > 1
                else jnp.zeros(())}

    def _append(self, buf: ModelBuffer, ms: dict[str, Array]) -> ModelBuffer:
        L = self.cfg.train.model_buffer_len
        K = self.model_steps
        idx = (buf.write + jnp.arange(K)) % L

        def put(dst, src):
            return dst.at[idx].set(src.astype(dst.dtype))

        return buf.replace(
            proprio=put(buf.proprio, ms["proprio"]), depth=put(buf.depth, _quantize(ms["depth"])),
            action=put(buf.action, ms["action"]), reward=put(buf.reward, ms["reward"]),
            value_target=put(buf.value_target, ms["value_target"]),
            com_state=put(buf.com_state, ms["com_state"]),
            expert_action=put(buf.expert_action, ms["expert_action"]),
            is_first=put(buf.is_first, ms["is_first"]),
            write=(buf.write + K) % L, count=jnp.minimum(buf.count + K, L))

    def _sample_sequences(self, buf: ModelBuffer, key: Array) -> im.ModelBatch:
        tc = self.cfg.train
        L, S = tc.model_buffer_len, tc.model_seq_len
        k_env, k_start = jax.random.split(key)
        envs = jax.random.choice(k_env, tc.num_envs, (tc.model_batch,), replace=False)
        # chronological start: the oldest slot is `write` once the buffer is full
        start = buf.write + jax.random.randint(k_start, (), 0, L - S + 1)
        t_idx = (start + jnp.arange(S)) % L

        def take(a):
            return a[t_idx][:, envs]

        first = take(buf.is_first).at[0].set(True)  # a sequence starts from the initial state
        return im.ModelBatch(
            proprio=take(buf.proprio), depth=_dequantize(take(buf.depth)),
            action=take(buf.action), reward=take(buf.reward),
            value_target=take(buf.value_target), com_state=take(buf.com_state),
            expert_action=take(buf.expert_action), is_first=first)

    def _model_updates(self, params, opt, buf: ModelBuffer, env_steps: Array, key: Array):
        tc = self.cfg.train
        ready = (buf.count >= tc.model_buffer_len) & (env_steps >= tc.model_warmup_env_steps)

        def train(args):
            params, opt = args

            def one(c, k):
                p, o = c
                k_s, k_l = jax.random.split(k)
                batch = self._sample_sequences(buf, k_s)
                p, o, met = im.train_step(p, o, batch, k_l, self.cfg.model)
                return (p, o), met

            (params, opt), mets = jax.lax.scan(one, (params, opt),
                                               jax.random.split(key, tc.model_updates))
            return params, opt, jax.tree.map(jnp.mean, mets)

        shapes = jax.eval_shape(train, (params, opt))[2]

        def skip(args):
            params, opt = args
            return params, opt, jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)

        params, opt, mets = jax.lax.cond(ready, train, skip, (params, opt))
        mets = dict(mets)
        mets["model/active"] = ready.astype(jnp.float32)
        return params, opt, mets

    def _terrain_metrics(self, env_state: EnvState) -> dict[str, Array]:
        terrain = env_state.info.terrain
        if not hasattr(terrain, "terrain_type"):
            return {}
        per_type = mean_level_per_type(terrain.terrain_type, terrain.level)
        out = {"terrain/mean_level": jnp.mean(terrain.level.astype(jnp.float32))}
        for t in TerrainType:
            out[f"terrain/level_{t.name.lower()}"] = per_type[int(t)]
        return out
