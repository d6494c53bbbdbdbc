"""Process-level XLA settings that a CLI applies before JAX starts its backends.

Run-to-run determinism on a GPU. On the CPU a compiled program gives the same numbers every
time. On a GPU, XLA implements some scatter-adds and reductions with atomics, whose order
varies between runs, so two runs of the same command with the same seed differ by float
rounding. Legged locomotion with contacts is chaotic, so over an episode those differences
grow into different outcomes. Session 37 saw the effect: the same `viploco-eval` command was
run twice on one H100, and cells of 20 episodes moved by up to 15 success points, while the
pooled rates stayed within sampling noise (experiments/results/gpu_h100_2026-12-24_s37/).
XLA's ``--xla_gpu_deterministic_ops=true`` makes those operations deterministic. Session 38
measured it on one H100 (experiments/results/gpu_h100_2026-12-24_s38/): two evaluations
with it agreed in all 30 cells, two without it in none; the evaluation took +19 % wall time,
the planner's control step the same (11.4 against 11.5 ms), the training iteration +70 %
(0.764 against 0.450 s). It does not make training repeat on a GPU: in session 40 two
training runs with it matched until the internal model's first update and differed from
there on (experiments/results/gpu_2026-12-25_s40/). The op that varies is the weight
gradient of the depth encoder's first convolution: the only one of 104 gradient leaves that
differs between repeats of one update, with the flag or without it (session 41,
experiments/bench/update_repeat.py, experiments/results/gpu_2026-12-25_s41/).

JAX reads ``XLA_FLAGS`` only when its backends start, i.e. at the first computation of the
process.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping

DETERMINISTIC_FLAG = "--xla_gpu_deterministic_ops=true"
"""XLA's switch for deterministic GPU kernels (ignored by the CPU backend)."""


def _backends_started() -> bool:
    from jax._src import xla_bridge  # private; public JAX has no such query

    return bool(xla_bridge.backends_are_initialized())


def request_deterministic_ops(environ: MutableMapping[str, str] | None = None) -> str:
    """Add :data:`DETERMINISTIC_FLAG` to ``XLA_FLAGS`` for this process; returns the flags.

    Nothing to do if the flag is already there. Raises ValueError if JAX's backends have
    already started in this process (the flag would be silently ignored)."""
    env = os.environ if environ is None else environ
    flags = env.get("XLA_FLAGS", "")
    if DETERMINISTIC_FLAG in flags.split():
        return flags
    if _backends_started():
        raise ValueError(
            "--deterministic must take effect before JAX's first computation, but this "
            "process has already started its backends; run the command in a fresh process, "
            f"or set XLA_FLAGS='{DETERMINISTIC_FLAG}' before Python starts")
    env["XLA_FLAGS"] = f"{flags} {DETERMINISTIC_FLAG}".strip()
    return env["XLA_FLAGS"]
