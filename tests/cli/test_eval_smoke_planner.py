"""`viploco-eval --preset smoke`'s planner: small search sizes, other options kept."""

import dataclasses

from viploco.cli.eval import SMOKE_PLANNER_SIZES, smoke_planner
from viploco.planning.mppi import MPPIConfig


def test_defaults_get_the_small_search():
    cfg = smoke_planner(MPPIConfig())
    assert (cfg.num_samples, cfg.iterations, cfg.policy_samples, cfg.num_elites) == (32, 2, 4, 8)
    assert dataclasses.replace(cfg, **{f: getattr(MPPIConfig(), f)
                                       for f in SMOKE_PLANNER_SIZES}) == MPPIConfig()


def test_other_options_are_kept_with_the_small_search():
    # session 28's trap: --mppi.no-use-constraints used to bring back the paper's M 500, N 6
    cfg = smoke_planner(MPPIConfig(use_constraints=False, max_correction=0.1))
    assert cfg.num_samples == 32 and cfg.iterations == 2
    assert not cfg.use_constraints and cfg.max_correction == 0.1


def test_a_size_given_on_the_command_line_is_used_as_given():
    cfg = MPPIConfig(num_samples=64)
    assert smoke_planner(cfg) == cfg
