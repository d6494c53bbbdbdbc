"""How a computation's float32 matrix products are computed (weights and results stay float32).

One switch, used by the planner (``MPPIConfig.matmul_precision``) and PPO's update
(``PPOConfig.matmul_precision``): :func:`matmul_scope` traces every product inside it with
the chosen dot algorithm."""

from __future__ import annotations

import contextlib
import enum

import jax


class MatmulPrecision(enum.Enum):
    """The dot algorithm of float32 matrix products."""

    DEFAULT = "default"
    """The backend's default for float32: TF32 tensor cores on recent NVIDIA GPUs, float32
    on CPU."""
    BF16 = "bf16"
    """bfloat16 inputs, float32 accumulation (``BF16_BF16_F32``): twice the tensor-core rate
    of TF32 on an H100; on CPU the backend default (float32)."""
    F32 = "f32"
    """True float32 (``F32_F32_F32``), the slowest; for checking the others."""


def dot_algorithm(precision: MatmulPrecision, backend: str) -> str | None:
    """The dot algorithm that ``precision`` means on ``backend`` (None: the backend default).

    XLA:CPU has no bf16 dot algorithm for every product shape (and computes bf16 requests in
    float32 where it has one), so BF16 is the default there."""
    if precision is MatmulPrecision.F32:
        return "F32_F32_F32"
    if precision is MatmulPrecision.BF16 and backend != "cpu":
        return "BF16_BF16_F32"
    return None


def matmul_scope(precision: MatmulPrecision) -> contextlib.AbstractContextManager:
    """Context that traces matrix products at ``precision`` on the default backend."""
    algorithm = dot_algorithm(precision, jax.default_backend())
    if algorithm is None:
        return contextlib.nullcontext()
    return jax.default_matmul_precision(algorithm)


def dot_precisions(jaxpr: jax.extend.core.Jaxpr) -> list:
    """The ``precision`` of every ``dot_general`` in ``jaxpr``, sub-jaxprs (scan bodies,
    custom rules) included: for checking that :func:`matmul_scope` reached every product."""
    out = []
    for eqn in jaxpr.eqns:
        if eqn.primitive.name == "dot_general":
            out.append(eqn.params["precision"])
        for v in eqn.params.values():
            for sub in v if isinstance(v, tuple) else (v,):
                if hasattr(sub, "eqns"):
                    out += dot_precisions(getattr(sub, "jaxpr", sub))
    return out
