"""Same-process A/B on CPU: mixed-terrain Go1 env with and without the contact cap and the
penalty-body collisions (16 envs). Writes experiments/results/cpu/contact_cap_cpu16.json."""

import json
import sys

from viploco.bench.common import print_table, run_metadata
from viploco.bench.env_bench import bench_env
from viploco.env.factory import build_env
from viploco.robots.model import PhysicsConfig

rows = []
for name, phys in [("default (cap -1)", PhysicsConfig(max_contact_points=-1)),
                   ("cap 32", PhysicsConfig(max_contact_points=32)),
                   ("cap 32, no penalty-body collisions",
                    PhysicsConfig(max_contact_points=32, collide_penalty_bodies=False))]:
    env = build_env("go1", "mixed", physics=phys)
    r = bench_env(env, 16, 20, 3, "mixed", bare=False)
    r["variant"] = name
    rows.append(r)
    print_table(rows[-1:], ["device", "variant", "envs", "control_steps_per_s"])
out = sys.argv[1] if len(sys.argv) > 1 else "experiments/results/cpu/contact_cap_cpu16.json"
json.dump({"meta": {**run_metadata(), "command": "python experiments/bench/contact_cap_cpu.py"},
           "rows": rows}, open(out, "w"), indent=2)
