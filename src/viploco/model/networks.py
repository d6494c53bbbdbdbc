"""Flax (linen) networks of the internal model.

``InternalModel`` bundles every component of the paper (Sec. II-B):
preprocessing (proprio MLP + depth CNN -> embedding e), GRU cell g, encoder
(posterior p^z, estimator p^x), dynamics (prior d^z, rigid-body prior d^x),
decoder q, reward and value heads and the internal policy pi_phi. Its methods
are deterministic; sampling happens in :mod:`viploco.model.rssm` with explicit keys.
"""

from __future__ import annotations

import math
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from viploco.model.config import InternalModelConfig, ModelDims
from viploco.model.frames import anchored_mask, without_anchored
from viploco.model.latent import bounded_std, symlog, unimix_logp
from viploco.model.rigid_body import GRAVITY, rigid_body_step

Array = jax.Array


def _flatten_batch(x: Array, event_ndim: int) -> tuple[Array, tuple[int, ...]]:
    lead = x.shape[: x.ndim - event_ndim]
    return x.reshape((-1,) + x.shape[x.ndim - event_ndim:]), lead


def _inverse_softplus(y: float) -> float:
    return math.log(math.expm1(y))


class MLP(nn.Module):
    """``layers`` x (Dense -> LayerNorm -> SiLU)."""

    layers: int
    units: int

    @nn.compact
    def __call__(self, x: Array) -> Array:
        for _ in range(self.layers):
            x = nn.Dense(self.units, use_bias=False)(x)
            x = nn.silu(nn.LayerNorm()(x))
        return x


def gru_update(reset: Array, cand: Array, update: Array, h: Array) -> Array:
    """:class:`LayerNormGRU`'s new state from its normalised gate pre-activations (each
    (..., D)) and the old state h: reset and update gates, the update biased by -1."""
    reset = jax.nn.sigmoid(reset)
    cand = jnp.tanh(reset * cand)
    update = jax.nn.sigmoid(update - 1.0)
    return update * cand + (1.0 - update) * h


class LayerNormGRU(nn.Module):
    """GRU cell with a LayerNorm on the gates and an update bias of -1 (DreamerV3 style)."""

    units: int

    @nn.compact
    def __call__(self, h: Array, inp: Array) -> Array:
        parts = nn.Dense(3 * self.units, use_bias=False)(jnp.concatenate([inp, h], -1))
        return gru_update(*jnp.split(nn.LayerNorm()(parts), 3, axis=-1), h)


class DepthEncoder(nn.Module):
    """Stride-2 CNN: (..., H, W) -> (..., min_res * min_res * depth * 2**(stages-1))."""

    depth: int
    kernel: int
    stages: int

    @nn.compact
    def __call__(self, img: Array) -> Array:
        x, lead = _flatten_batch(img, 2)
        x = x[..., None]
        for i in range(self.stages):
            x = nn.Conv(self.depth * 2**i, (self.kernel, self.kernel), strides=(2, 2),
                        padding="SAME", use_bias=False)(x)
            x = nn.silu(nn.LayerNorm()(x))
        return x.reshape(lead + (-1,))


def _subpixel_taps(kernel: int, stride: int) -> tuple[list[list[tuple[int, int]]], int, int]:
    """For a 'SAME' transposed convolution of ``kernel`` taps and ``stride`` along one axis
    (``lax.conv_transpose``, kernel not flipped), output ``y[s*i + a]`` is the sum over taps
    ``t`` of ``W[t] * x[i + off]``: per phase ``a`` the list of (t, off), and the smallest
    and largest ``off`` over all phases."""
    pad_len = kernel + stride - 2
    pad_lo = kernel - 1 if stride > kernel - 1 else math.ceil(pad_len / 2)
    phases = [[(t, (a + t - pad_lo) // stride) for t in range(kernel)
               if (a + t - pad_lo) % stride == 0] for a in range(stride)]
    offs = [off for ph in phases for _, off in ph]
    return phases, min(offs), max(offs)


def subpixel_conv_transpose(x: Array, kernel: Array, stride: int) -> Array:
    """``lax.conv_transpose(x, kernel, (stride, stride), 'SAME')`` (NHWC, HWIO, what
    ``nn.ConvTranspose`` computes) without dilating the input: one stride-1 convolution
    whose outputs are the ``stride**2`` output phases, then a pixel shuffle.

    Same values (to float32 rounding) and gradients. XLA lowers the input-dilated form's
    weight gradient to a cuDNN kernel that took 20 ms per update for the decoder's last
    layer at 1,024 frames on an H200 (16 -> 1 channels, 32 -> 64 px); the stride-1 form
    has only standard convolutions and no products with inserted zeros
    (experiments/bench/NOTES.md, session 31).

    Args:
      x: (N, H, W, Cin).
      kernel: (k, k, Cin, Cout), the ``nn.ConvTranspose`` kernel.
      stride: the transposed convolution's stride.
    Returns:
      (N, stride*H, stride*W, Cout).
    """
    k, _, cin, cout = kernel.shape
    phases, lo, hi = _subpixel_taps(k, stride)
    size = hi - lo + 1
    # (size, size, Cin, stride, stride, Cout): the stride-1 kernel of every output phase
    sub = jnp.zeros((size, size, cin, stride, stride, cout), kernel.dtype)
    for a, ph_a in enumerate(phases):
        for b, ph_b in enumerate(phases):
            for ta, oa in ph_a:
                for tb, ob in ph_b:
                    sub = sub.at[oa - lo, ob - lo, :, a, b, :].set(kernel[ta, tb])
    y = jax.lax.conv_general_dilated(
        x, sub.reshape(size, size, cin, stride * stride * cout), window_strides=(1, 1),
        padding=((-lo, hi), (-lo, hi)), dimension_numbers=("NHWC", "HWIO", "NHWC"))
    n, h, w, _ = y.shape
    y = y.reshape(n, h, w, stride, stride, cout).transpose(0, 1, 3, 2, 4, 5)
    return y.reshape(n, h * stride, w * stride, cout)


class SubpixelConvTranspose(nn.Module):
    """``nn.ConvTranspose(features, (k, k), strides=(s, s), padding='SAME')`` with the same
    parameters (names, shapes, initialisers), computed by :func:`subpixel_conv_transpose`."""

    features: int
    kernel_size: int
    stride: int
    use_bias: bool = True

    @nn.compact
    def __call__(self, x: Array) -> Array:
        k = self.kernel_size
        kernel = self.param("kernel", nn.initializers.lecun_normal(),
                            (k, k, x.shape[-1], self.features))
        y = subpixel_conv_transpose(x, kernel, self.stride)
        if self.use_bias:
            y = y + self.param("bias", nn.initializers.zeros, (self.features,))
        return y


class DepthDecoder(nn.Module):
    """Mirror of :class:`DepthEncoder`: (..., F) -> (..., H, W) mean image."""

    depth: int
    kernel: int
    stages: int
    min_res: int

    @nn.compact
    def __call__(self, feat: Array) -> Array:
        x, lead = _flatten_batch(feat, 1)
        ch = self.depth * 2 ** (self.stages - 1)
        x = nn.Dense(self.min_res * self.min_res * ch)(x)
        x = x.reshape((-1, self.min_res, self.min_res, ch))
        for i in range(self.stages):
            last = i == self.stages - 1
            out_ch = 1 if last else self.depth * 2 ** (self.stages - 2 - i)
            # named as nn.ConvTranspose would be: the parameter tree (and bundles) stay
            x = SubpixelConvTranspose(out_ch, self.kernel, 2, use_bias=last,
                                      name=f"ConvTranspose_{i}")(x)
            if not last:
                x = nn.silu(nn.LayerNorm()(x))
        return x[..., 0].reshape(lead + x.shape[1:3])


class NormalHead(nn.Module):
    """MLP -> (mean, std), std in [std_min, std_max]."""

    layers: int
    units: int
    out: int
    std_min: float
    std_max: float
    zero_mean_init: bool = False

    @nn.compact
    def __call__(self, x: Array) -> tuple[Array, Array]:
        x = MLP(self.layers, self.units)(x)
        kinit = nn.initializers.zeros if self.zero_mean_init else nn.initializers.lecun_normal()
        mean = nn.Dense(self.out, kernel_init=kinit)(x)
        std = bounded_std(nn.Dense(self.out)(x), self.std_min, self.std_max)
        return mean, std


INITIAL_MASS = 1.0
"""Init of the learned mass [kg]. The force is a free network output, so only F / m
matters; m = 1 makes the force output an acceleration at init."""
INITIAL_INERTIA = 1.0
"""Init of each learned diagonal inertia entry [kg m^2]."""


def _gravity_compensation_bias(key: Array, shape: tuple[int, ...], dtype: Any = jnp.float32
                               ) -> Array:
    """Bias of the d^x output layer: force_z = m0 |g|, so the untrained prior predicts
    zero acceleration (kinematic extrapolation) instead of free fall."""
    del key
    return jnp.zeros(shape, dtype).at[2].set(-GRAVITY[2] * INITIAL_MASS)


class InternalModel(nn.Module):
    """All components of the internal model (see module docstring)."""

    cfg: InternalModelConfig
    dims: ModelDims

    def setup(self) -> None:
        c, d = self.cfg, self.dims
        stages = d.cnn_stages(c) if c.use_depth else 0
        # preprocessing
        self.proprio_encoder = MLP(c.enc_layers, c.enc_units)
        if c.use_depth:
            self.depth_encoder = DepthEncoder(c.cnn_depth, c.cnn_kernel, stages)
        # GRU cell g(h, z, x, a)
        self.gru_in = MLP(1, c.hidden)
        self.gru = LayerNormGRU(c.deter)
        self.initial_deter_param = self.param("initial_deter", nn.initializers.zeros, (c.deter,))
        # dynamics prior d^z(h), encoder posterior p^z(e, h)
        self.prior_net = MLP(1, c.hidden)
        self.prior_out = nn.Dense(c.stoch_flat)
        self.post_net = MLP(1, c.hidden)
        self.post_out = nn.Dense(c.stoch_flat)
        # estimator p^x(e, h): all of x except the base xy (0 by convention)
        self.estimator_net = MLP(c.head_layers, c.head_units)
        est_init = {}
        if c.estimator_zero_init:
            est_init["kernel_init"] = nn.initializers.zeros
        if c.estimator_nominal_bias:  # the output skips x's first two entries (base xy)
            nominal = jnp.asarray(d.nominal_x()[2:], jnp.float32)
            est_init["bias_init"] = lambda key, shape, dtype=jnp.float32: nominal.astype(dtype)
        self.estimator_out = nn.Dense(d.com - 2, **est_init)
        # rigid-body prior d^x(h, x): force (3), torque (3), joint-velocity change (nj)
        self.dynamics_net = MLP(c.head_layers, c.head_units)
        self.dynamics_out = nn.Dense(6 + d.joints, kernel_init=nn.initializers.zeros,
                                     bias_init=_gravity_compensation_bias)
        self.mass_raw = self.param(
            "mass_raw", nn.initializers.constant(_inverse_softplus(INITIAL_MASS)), ())
        self.inertia_raw = self.param(
            "inertia_raw", nn.initializers.constant(_inverse_softplus(INITIAL_INERTIA)), (3,))
        # decoder q
        self.proprio_decoder = MLP(c.enc_layers, c.enc_units)
        self.proprio_out = nn.Dense(d.proprio)
        if c.use_depth:
            self.depth_decoder = DepthDecoder(c.cnn_depth, c.cnn_kernel, stages, c.cnn_min_res)
        # heads
        head = dict(layers=c.head_layers, units=c.head_units, std_min=c.head_std_min,
                    std_max=c.head_std_max)
        self.reward_head = NormalHead(out=1, zero_mean_init=True, **head)
        self.value_head = NormalHead(out=1, zero_mean_init=True, **head)
        self.policy_head = NormalHead(out=d.action, **head)

    # --- preprocessing --------------------------------------------------------
    def embed(self, proprio: Array, depth: Array) -> Array:
        """(..., P), (..., H, W) -> (..., E) observation embedding e (a blind model,
        ``use_depth`` False, ignores ``depth``)."""
        if not self.cfg.use_depth:
            return self.proprio_encoder(symlog(proprio))
        return jnp.concatenate(
            [self.proprio_encoder(symlog(proprio)), self.depth_encoder(depth)], axis=-1)

    # --- recurrent core -----------------------------------------------------
    def initial_deter(self) -> Array:
        """(deter,) learned initial h."""
        return jnp.tanh(self.initial_deter_param)

    def step_deter(self, h: Array, z: Array, x: Array, action: Array) -> Array:
        """h_t = g(h_{t-1}, z_{t-1}, x_{t-1}, a_{t-1})."""
        x = self._network_view(x)
        inp = self.gru_in(jnp.concatenate([z, symlog(x), action], axis=-1))
        return self.gru(h, inp)

    # --- latent distributions ----------------------------------------------
    def _logp(self, logits: Array) -> Array:
        logits = logits.reshape(logits.shape[:-1] + (self.cfg.stoch, self.cfg.classes))
        return unimix_logp(logits, self.cfg.unimix)

    def prior_logp(self, h: Array) -> Array:
        """d^z(z | h): (..., deter) -> (..., stoch, classes) log-probabilities."""
        return self._logp(self.prior_out(self.prior_net(h)))

    def posterior_logp(self, h: Array, embed: Array) -> Array:
        """p^z(z | e, h): -> (..., stoch, classes) log-probabilities."""
        return self._logp(self.post_out(self.post_net(jnp.concatenate([h, embed], -1))))

    # --- kinodynamic state --------------------------------------------------
    def estimate_x(self, h: Array, embed: Array) -> Array:
        """p^x(e, h): (..., dx) posterior x, its anchored entries 0 (``frames``)."""
        out = self.estimator_out(self.estimator_net(jnp.concatenate([h, embed], -1)))
        x = jnp.concatenate([jnp.zeros(out.shape[:-1] + (2,), out.dtype), out], -1)
        return without_anchored(x, anchored_mask(self.cfg, self.dims))

    def physical(self) -> tuple[Array, Array]:
        """Learned mass () [kg] and diagonal inertia (3,) [kg m^2], both > 0."""
        return nn.softplus(self.mass_raw), nn.softplus(self.inertia_raw)

    def dynamics_x(self, h: Array, x_prev: Array) -> Array:
        """d^x(h, x): one Euler step of x_prev with network force/torque/joint-velocity change
        (semi-implicit with ``cfg.prior_semi_implicit``)."""
        seen = symlog(self._network_view(x_prev))
        out = self.dynamics_out(self.dynamics_net(jnp.concatenate([h, seen], -1)))
        mass, inertia = self.physical()
        if self.cfg.x_stop_gradient:
            x_prev = jax.lax.stop_gradient(x_prev)
        return rigid_body_step(x_prev, out[..., 0:3], out[..., 3:6], out[..., 6:], mass,
                               inertia, self.cfg.dt, semi_implicit=self.cfg.prior_semi_implicit)

    # --- decoder and heads ----------------------------------------------------
    def _network_view(self, x: Array) -> Array:
        """x as the GRU, d^x and the heads read it: anchored entries zeroed (``frames``)
        unless ``cfg.networks_read_anchored``; without gradient with ``cfg.x_stop_gradient``."""
        if self.cfg.x_stop_gradient:
            x = jax.lax.stop_gradient(x)
        if self.cfg.networks_read_anchored:
            return x
        return without_anchored(x, anchored_mask(self.cfg, self.dims))

    def _head_input(self, feat: Array) -> Array:
        """The feature [h, z, symlog(x)] as the heads read it (``_network_view`` of its x
        part; symlog keeps zeros at zero)."""
        off = self.cfg.deter + self.cfg.stoch_flat
        return jnp.concatenate([feat[..., :off], self._network_view(feat[..., off:])], -1)

    def decode(self, feat: Array) -> tuple[Array, Array]:
        """q(o | y): (..., F) -> symlog-proprio mean (..., P), depth mean (..., H, W)
        (a blind model: (..., 0, 0))."""
        feat = self._head_input(feat)
        proprio = self.proprio_out(self.proprio_decoder(feat))
        if not self.cfg.use_depth:
            return proprio, jnp.zeros(feat.shape[:-1] + (0, 0), feat.dtype)
        return proprio, self.depth_decoder(feat)

    def reward(self, feat: Array, action: Array) -> tuple[Array, Array]:
        """r(y, a): mean (...,), std (...,)."""
        mean, std = self.reward_head(jnp.concatenate([self._head_input(feat), action], -1))
        return mean[..., 0], std[..., 0]

    def value(self, feat: Array) -> tuple[Array, Array]:
        """V(y): mean (...,), std (...,)."""
        mean, std = self.value_head(self._head_input(feat))
        return mean[..., 0], std[..., 0]

    def policy(self, feat: Array) -> tuple[Array, Array]:
        """pi_phi(a | y): mean (..., na), std (..., na)."""
        return self.policy_head(self._head_input(feat))

    # --- init ---------------------------------------------------------------
    def init_all(self, proprio: Array, depth: Array, action: Array) -> Array:
        """Touch every component once (used by ``init``)."""
        c = self.cfg
        lead = proprio.shape[:-1]
        h = jnp.broadcast_to(self.initial_deter(), lead + (c.deter,))
        z = jnp.zeros(lead + (c.stoch_flat,))
        x = jnp.zeros(lead + (self.dims.com,))
        e = self.embed(proprio, depth)
        h = self.step_deter(h, z, x, action)
        self.prior_logp(h)
        self.posterior_logp(h, e)
        x = self.estimate_x(h, e)
        x = self.dynamics_x(h, x)
        feat = jnp.concatenate([h, z, symlog(x)], -1)
        self.decode(feat)
        self.reward(feat, action)
        self.value(feat)
        return self.policy(feat)[0]
