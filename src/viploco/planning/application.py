"""How a controller applies the planner's first action between model steps.

A light module of its own so that CLIs can take it as an option without importing the
evaluation stack; the two modes are explained in :mod:`viploco.evaluation.policies`.
"""

from __future__ import annotations

import enum


class PlanApplication(enum.Enum):
    """RESIDUAL: expert action + (plan a_0 − μ_RL[0]) at every policy step; FIRST_STEP: the
    same offset at the model step's first policy step only, the expert alone at the others;
    DIRECT: a_0 itself, held for the model step."""

    RESIDUAL = "residual"
    FIRST_STEP = "first_step"
    DIRECT = "direct"
