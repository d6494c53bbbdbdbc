"""Configuration of the internal model (RSSM with kinodynamic CoM state).

Numbers come from ``shared/reference/method_numbers.md`` (VIP-Loco paper and the
authors' code). ``InternalModelConfig`` holds every hyper-parameter of the model,
its loss and its optimiser exactly once; ``ModelDims`` holds the data sizes
(proprioception, action, joints, depth image), which come from the robot / the
data and are never hard-coded.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import TYPE_CHECKING, Annotated

import tyro

from viploco.enum_fields import coerce_enum

if TYPE_CHECKING:  # pragma: no cover
    from viploco.model.state import ModelBatch

COM_BASE_DIM = 12
"""CoM part of the kinodynamic state: pos (3), rpy (3), lin vel (3), ang vel (3)."""


class Objective(enum.Enum):
    """Representation-learning objective of the internal model."""

    VARIATIONAL = "variational"
    """Paper Eq. 2: reward/value NLL, balanced KL, cloning, CoM MSE, reconstruction."""
    CONSISTENCY = "consistency"
    """Ablation: TD-MPC2 latent consistency instead of KL + reconstruction."""


class ChainRemat(enum.Enum):
    """What the update's sequential chain (the posterior scan of ``observe_sequence``) keeps
    for its backward pass. It changes where the work runs, never the values or gradients."""

    NONE = "none"
    """Autodiff's default: every residual a step needs is stored during the forward chain."""
    DOTS = "dots"
    """Only matrix-product outputs are stored; the backward chain recomputes the rest of
    each step (``jax.checkpoint_policies.dots_saveable``)."""
    NOTHING = "nothing"
    """Nothing inside a step is stored (only the scan's carry and outputs); the backward
    chain recomputes each step whole (``nothing_saveable``)."""


class ChainParamGrads(enum.Enum):
    """Where the update computes the gradient of the parameters used inside its sequential
    chain (GRU, p^z, p^x). The same gradient either way, up to float summation order."""

    IN_CHAIN = "in_chain"
    """Autodiff's form: every step of the backward chain computes its own weight gradients
    (batch-16 outer products, one per layer) and adds them to running sums."""
    BATCHED = "batched"
    """The backward chain computes only the cotangents that flow through it; the parameter
    gradient is then one vector-Jacobian product of the step over all T x B steps at once
    (``rssm.observe_sequence``): per layer one matrix product with T x B rows instead of T
    outer products and T additions."""


@dataclasses.dataclass(frozen=True)
class InternalModelConfig:
    """Hyper-parameters of the internal model, its loss and its optimiser.

    Five options of the kinodynamic estimate x are on by default since session 43
    (``x_stop_gradient``, ``estimator_zero_init``, ``estimator_nominal_bias``,
    ``com_loss_normalized``, ``prior_semi_implicit``): without them x drifts away from the
    state it estimates and the prior's one-step x is worse than a constant (README, "Four
    options make x an estimate again"; NOTES, session 43). Turning all five off
    (``--model.no-x-stop-gradient`` ...) gives the paper's Eq. 2 and explicit Euler prior as
    written."""

    # --- sizes -------------------------------------------------------------
    deter: int = 512
    """GRU (deterministic) state size h."""
    hidden: int = 512
    """Hidden width of the GRU input layer and of the prior / posterior nets."""
    stoch: int = 32
    """Number of categorical latents in z."""
    classes: int = 32
    """Classes per categorical latent."""
    enc_layers: int = 2
    """Proprioception encoder / decoder MLP depth."""
    enc_units: int = 512
    """Proprioception encoder / decoder MLP width."""
    cnn_depth: int = 16
    """Depth-CNN channel multiplier (channels cnn_depth * 2**stage)."""
    cnn_kernel: int = 4
    """Depth-CNN kernel size (stride 2 per stage)."""
    cnn_min_res: int = 4
    """The depth CNN halves the image until this resolution (64 -> 4: 4 stages)."""
    head_layers: int = 2
    """Depth of the head MLPs (reward, value, policy, CoM estimator, CoM dynamics)."""
    head_units: int = 512
    """Width of the head MLPs."""

    # --- distributions -----------------------------------------------------
    unimix: float = 0.01
    """Uniform mixture weight of the categorical latents."""
    head_std_min: float = 0.1
    """Lower bound of the learned Normal std of the heads."""
    head_std_max: float = 1.0
    """Upper bound of the learned Normal std of the heads."""

    # --- KL (DreamerV3 balancing) -----------------------------------------
    kl_dyn: float = 0.5
    """Weight of KL(sg(posterior) || prior) (trains the prior)."""
    kl_rep: float = 0.1
    """Weight of KL(posterior || sg(prior)) (trains the posterior)."""
    free_bits: float = 1.0
    """Each KL term is clamped from below at this many nats."""

    # --- Eq. 2 term weights (variational objective) -----------------------
    reward_scale: float = 0.2
    """Reward NLL weight (head loss scale 0.2)."""
    value_scale: float = 0.2
    """Value NLL weight (head loss scale 0.2)."""
    kl_scale: float = 1.0
    """beta of Eq. 2, multiplies kl_dyn * dyn + kl_rep * rep."""
    cloning_scale: float = 0.2
    """Action-cloning NLL weight (head loss scale 0.2)."""
    com_post_scale: float = 1.0
    """Weight of the posterior CoM MSE ||x_t - p^x(e_t, h_t)||^2."""
    com_prior_scale: float = 1.0
    """Weight of the prior CoM MSE ||x_{t+1} - d^x(h, x_t)||^2."""
    com_loss_normalized: bool = True
    """Divide each entry's squared CoM error by that entry's target variance over the
    batch (without gradient; floor ``com_variance_floor``) in both CoM terms, so every
    entry weighs the same: a constant estimate scores 1 per entry. Off (the plain
    MSE of Eq. 2): the joint velocities (~6 rad^2/s^2) outweigh the height (~0.01 m^2)
    ~600 to 1. The normalised errors are logged either way (``model/com_post_fvu``,
    ``model/com_prior_fvu``: fraction of variance unexplained)."""
    com_variance_floor: float = 1e-4
    """Smallest target variance a normalised CoM error divides by [unit^2]: (1 cm)^2 or
    (0.01 rad)^2, so that a nearly constant entry does not blow up the loss."""
    recon_proprio_scale: float = 1.0
    """Weight of the proprioception reconstruction (symlog MSE)."""
    recon_depth_scale: float = 1.0
    """Weight of the depth reconstruction (MSE)."""

    # --- kinodynamic state ---------------------------------------------------
    x_stop_gradient: bool = True
    """x enters the GRU, the prior d^x (its network and its Euler step) and the heads
    without gradient, so that only the posterior CoM MSE trains p^x. Off (the paper's
    Eq. 2 as written): every loss also uses x as a free latent, which pulls it away from the
    physical state it estimates (``experiments/model_fit.py``; NOTES, session 26)."""
    estimator_zero_init: bool = True
    """p^x's output layer starts at zero weights, so the first estimates are x = 0 rather
    than unit-scale noise (d^x's output layer always starts at zero)."""
    estimator_nominal_bias: bool = True
    """p^x's output bias starts at the robot's nominal state (``ModelDims.nominal_height``
    and ``nominal_q``, 0 elsewhere) instead of 0, so that with ``estimator_zero_init`` the
    first estimate is the standing robot and the absolute joint angles need not be learned
    from 0."""

    # --- kinodynamic prior -------------------------------------------------
    dt: float = 0.1
    """Model step [s] used by the explicit Euler rigid-body prior (10 Hz; the
    public code integrates with 0.2 s, a bug)."""
    prior_semi_implicit: bool = True
    """The prior's positions (base position, roll-pitch-yaw, joint angles) integrate the
    velocities *after* the network's force, torque and joint-velocity change (semi-implicit
    Euler), so the network reaches every entry of x_{t+1}. Off (the explicit Euler of the
    method): they integrate x_t's velocities, which no network output can correct; over
    the 0.1 s step a gait's joint speeds (~3 rad/s) move the joints by ~0.3 rad, and the
    prior's one-step x was worse than a constant (``model/com_prior_fvu`` 2.1, NOTES
    session 28)."""
    heading_frame: bool = True
    """Express x in the anchor's heading frame (``viploco.model.state``): the posterior has
    yaw 0 and its base velocity rotated by -yaw, the prior carries the yaw change and the
    displacement in the anchor's heading. False: world-frame yaw and base velocity, which
    egocentric observations cannot identify where the yaw is free (flat tiles); kept only
    for bundles trained before 2026-12-18 (the built-in Go1 policy until 2026-12-23)."""
    use_depth: bool = True
    """False: a blind internal model (PIP-Loco's setting, method_numbers: "VIP-Loco without
    depth"): the embedding is the proprio encoder's alone and there is no depth decoder;
    the depth image is neither read nor stored."""
    networks_read_anchored: bool = False
    """True: the GRU, d^x and the heads also read x's anchored entries (``frames``), whose
    weights training never reaches (those entries are 0 in every x it feeds them); as bundles
    trained before 2026-12-18 did, whose actors learned on the imagined x's this gave."""

    # --- objective ----------------------------------------------------------
    objective: Annotated[Objective, tyro.conf.EnumChoicesFromValues,
                         tyro.conf.arg(aliases=("--im-objective",))] = (
        Objective.VARIATIONAL)
    """Variational (Eq. 2) or TD-MPC2-style consistency (ablation)."""
    consistency_scale: float = 20.0
    """TD-MPC2 consistency coefficient."""
    consistency_reward_scale: float = 0.1
    """TD-MPC2 reward coefficient (replaces reward_scale under CONSISTENCY)."""
    consistency_value_scale: float = 0.1
    """TD-MPC2 value coefficient (replaces value_scale under CONSISTENCY)."""
    consistency_rho: float = 0.5
    """TD-MPC2 temporal weight rho**k over the open-loop rollout."""
    consistency_horizon: int = 3
    """Open-loop rollout length of the consistency loss (TD-MPC2 horizon)."""

    # --- imagination ---------------------------------------------------------
    imag_horizon: int = 5
    """Number of imagined x's given to the actor (Alg. 1, H)."""

    # --- how the update computes (never what) ---------------------------------
    chain_remat: Annotated[ChainRemat, tyro.conf.EnumChoicesFromValues] = ChainRemat.DOTS
    """What the update's posterior chain stores for its backward pass (same values and
    gradients). DOTS: the chain's kernels per step 131 -> 73 and one update 50.7 -> 47.0 ms
    on an H200 (16 x 64, session 31, ``experiments/bench/model_update_bench.py``); NOTHING
    gave 50.8 ms."""
    chain_unroll: int = 4
    """Time steps per loop iteration of the update's posterior scan (``lax.scan``'s
    ``unroll``; same values and gradients). 4: one update (paper sizes, 16 x 64) 23.0 -> 19.4
    ms on an H200, and its 1,684 ``memcpy32_post`` kernels gone (session 35,
    ``experiments/bench/model_update_bench.py``); 1 was the form before."""
    chain_param_grads: Annotated[ChainParamGrads, tyro.conf.EnumChoicesFromValues] = (
        ChainParamGrads.BATCHED)
    """Where the update's chain computes its parameter gradients (:class:`ChainParamGrads`;
    the same gradient up to float rounding). BATCHED: one update (paper sizes, 16 x 64)
    21.0 -> 18.5 ms and its kernels 4,596 -> 3,609; the training iteration 0.455 -> 0.414 s
    (225k -> 247k env steps/s) on an H100 (session 39, ``experiments/bench/
    iteration_bench.py``, ``model_update_bench.py``); IN_CHAIN was the form before."""

    # --- optimiser ----------------------------------------------------------
    lr: float = 1e-4
    """Adam learning rate."""
    adam_eps: float = 1e-8
    """Adam epsilon."""
    grad_clip: float = 1000.0
    """Global-norm gradient clip."""

    def __post_init__(self) -> None:
        coerce_enum(self, "chain_remat", ChainRemat)
        coerce_enum(self, "chain_param_grads", ChainParamGrads)
        coerce_enum(self, "objective", Objective)
        for name in (
            "deter", "hidden", "stoch", "classes", "enc_layers", "enc_units", "cnn_depth",
            "cnn_kernel", "cnn_min_res", "head_layers", "head_units", "consistency_horizon",
            "imag_horizon", "chain_unroll",
        ):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"InternalModelConfig.{name} must be >= 1, got "
                                 f"{getattr(self, name)}.")
        if not 0.0 <= self.unimix < 1.0:
            raise ValueError(f"InternalModelConfig.unimix must be in [0, 1), got {self.unimix}.")
        if not 0.0 < self.head_std_min < self.head_std_max:
            raise ValueError(
                "InternalModelConfig needs 0 < head_std_min < head_std_max, got "
                f"{self.head_std_min}, {self.head_std_max}."
            )
        if self.dt <= 0.0:
            raise ValueError(f"InternalModelConfig.dt must be > 0 [s], got {self.dt}.")

    @property
    def stoch_flat(self) -> int:
        """Flattened size of z (stoch * classes)."""
        return self.stoch * self.classes


# Fields that only shape the loss or the optimiser: a config passed to
# `model_loss` / `train_step` may differ from the one the parameters were built
# with in these fields, and in no other.
LOSS_FIELDS: tuple[str, ...] = (
    "kl_dyn", "kl_rep", "free_bits", "reward_scale", "value_scale", "kl_scale",
    "cloning_scale", "com_post_scale", "com_prior_scale", "com_loss_normalized",
    "com_variance_floor", "recon_proprio_scale",
    "recon_depth_scale", "objective", "consistency_scale", "consistency_reward_scale",
    "consistency_value_scale", "consistency_rho", "consistency_horizon", "imag_horizon",
    "lr", "adam_eps", "grad_clip",
)


def check_compatible(built: InternalModelConfig, given: InternalModelConfig) -> None:
    """Raise if ``given`` changes a field that shapes the networks of ``built``."""
    diff = [
        f.name for f in dataclasses.fields(InternalModelConfig)
        if f.name not in LOSS_FIELDS and getattr(built, f.name) != getattr(given, f.name)
    ]
    if diff:
        raise ValueError(
            f"The config passed to the model loss differs from the one the parameters were "
            f"built with in {diff}; only loss/optimiser fields may differ. Rebuild the "
            f"parameters with init_params(key, cfg, dims) or pass cfg=params.cfg."
        )


def small_model_config() -> InternalModelConfig:
    """Tiny sizes for CPU tests; every other field keeps its default."""
    return dataclasses.replace(
        InternalModelConfig(),
        deter=32, hidden=32, stoch=4, classes=4, enc_units=32, cnn_depth=2, head_units=32,
    )


@dataclasses.dataclass(frozen=True)
class ModelDims:
    """Data sizes of the internal model (from the robot spec or from the data)."""

    proprio: int
    """P: size of the proprioception vector."""
    action: int
    """na: size of the action."""
    joints: int
    """nj: number of joints in the kinodynamic state (TronA1-W: 8, incl. wheels)."""
    depth_hw: tuple[int, int] = (64, 64)
    """(H, W) of the depth image."""
    unbounded_joints: tuple[int, ...] = ()
    """Indices (0..nj-1) of joints without a position range (TronA1-W's wheels): their
    angle grows without bound and no observation identifies it, so x carries it relative
    to the anchor, like the base xy (``viploco.model.state``)."""
    nominal_height: float = 0.0
    """Base height [m] of the standing robot (``InternalModelConfig.estimator_nominal_bias``)."""
    nominal_q: tuple[float, ...] = ()
    """Joint angles q0 [rad] of the standing robot, nj of them; () = all 0."""

    def __post_init__(self) -> None:
        for name in ("proprio", "action", "joints"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"ModelDims.{name} must be >= 1, got {getattr(self, name)}.")
        object.__setattr__(self, "depth_hw", tuple(int(v) for v in self.depth_hw))
        unbounded = tuple(sorted({int(j) for j in self.unbounded_joints}))
        if any(j < 0 or j >= self.joints for j in unbounded):
            raise ValueError(f"ModelDims.unbounded_joints={self.unbounded_joints} must index "
                             f"the {self.joints} joints (0..{self.joints - 1}).")
        object.__setattr__(self, "unbounded_joints", unbounded)
        nominal_q = tuple(float(v) for v in self.nominal_q)
        if nominal_q and len(nominal_q) != self.joints:
            raise ValueError(f"ModelDims.nominal_q has {len(nominal_q)} angles for "
                             f"{self.joints} joints; pass one per joint or ().")
        object.__setattr__(self, "nominal_q", nominal_q)
        object.__setattr__(self, "nominal_height", float(self.nominal_height))

    def nominal_x(self) -> tuple[float, ...]:
        """(dx,) the standing robot's x: base height, q0; 0 elsewhere."""
        x = [0.0] * self.com
        x[2] = self.nominal_height
        x[COM_BASE_DIM:COM_BASE_DIM + self.joints] = self.nominal_q or [0.0] * self.joints
        return tuple(x)

    @property
    def com(self) -> int:
        """dx = 12 + 2 nj: size of the kinodynamic state x."""
        return COM_BASE_DIM + 2 * self.joints

    def cnn_stages(self, cfg: InternalModelConfig) -> int:
        """Number of stride-2 stages that take the depth image down to cfg.cnn_min_res."""
        h, w = self.depth_hw
        ratio = h / cfg.cnn_min_res
        stages = int(round(math.log2(ratio))) if ratio > 0 else -1
        if h != w or stages < 1 or cfg.cnn_min_res * 2**stages != h:
            raise ValueError(
                f"Depth image {self.depth_hw} cannot be halved down to "
                f"{cfg.cnn_min_res}x{cfg.cnn_min_res}: it must be square with side "
                f"cnn_min_res * 2**k (k >= 1). Change the image size or cnn_min_res."
            )
        return stages

    @classmethod
    def from_batch(cls, batch: ModelBatch) -> ModelDims:
        """Read the sizes off a ``ModelBatch`` (or any object with the same fields)."""
        dx = int(batch.com_state.shape[-1])
        if dx <= COM_BASE_DIM or (dx - COM_BASE_DIM) % 2:
            raise ValueError(
                f"com_state has {dx} entries; it must be 12 + 2*nj (pos, rpy, lin vel, "
                f"ang vel, q, qdot)."
            )
        return cls(
            proprio=int(batch.proprio.shape[-1]),
            action=int(batch.action.shape[-1]),
            joints=(dx - COM_BASE_DIM) // 2,
            depth_hw=tuple(batch.depth.shape[-2:]),
        )
