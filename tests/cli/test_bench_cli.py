"""viploco-bench: what a benchmark records next to its rows must be plain JSON."""

import json
from pathlib import Path

from viploco.cli.bench import EnvBench, PlannerBench
from viploco.planning.mppi import MatmulPrecision, MPPIConfig
from viploco.training.config import config_to_dict


def test_planner_meta_serialises_enum_options():
    # The H200 call of 2026-12-16 lost two rows to a TypeError on MatmulPrecision here.
    args = PlannerBench(mppi=MPPIConfig(matmul_precision=MatmulPrecision.BF16),
                        out=Path("x.json"))
    meta = json.loads(json.dumps(config_to_dict(args)))
    assert meta["mppi"]["matmul_precision"] == MatmulPrecision.BF16.value
    assert meta["robots"] == args.robots


def test_env_meta_serialises_paths():
    meta = json.loads(json.dumps(config_to_dict(EnvBench(out=Path("a/b.json")))))
    assert meta["out"] == "a/b.json"
