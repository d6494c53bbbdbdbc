"""The ELU MLP of the policy-side networks (actor, critic, encoders, HIM-Loco's estimator)
and the check of its layer sizes in their configs."""

from __future__ import annotations

import math
from collections.abc import Sequence

import flax.linen as nn
import jax

Array = jax.Array


def check_layer_sizes(config: object, *names: str) -> None:
    """Raise ``ValueError`` unless each named field of ``config`` is a tuple of positive ints
    (the hidden-layer sizes of an MLP), naming the config and field."""
    for name in names:
        sizes = getattr(config, name)
        if not isinstance(sizes, tuple) or any(int(s) <= 0 for s in sizes):
            raise ValueError(f"{type(config).__name__}.{name} must be a tuple of positive ints, "
                             f"got {sizes!r}.")


class MLP(nn.Module):
    """ELU MLP with a linear output layer: orthogonal init, gain sqrt(2) on the hidden layers
    and ``out_scale`` on the output layer."""

    hidden: Sequence[int]
    out: int
    out_scale: float = 1.0

    @nn.compact
    def __call__(self, x: Array) -> Array:
        for width in self.hidden:
            x = nn.elu(nn.Dense(width, kernel_init=nn.initializers.orthogonal(math.sqrt(2.0)))(x))
        return nn.Dense(self.out, kernel_init=nn.initializers.orthogonal(self.out_scale))(x)
