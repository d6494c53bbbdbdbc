"""Actor-critic parameter initialisation: op by op vs jitted, each cold in a fresh process.

Why: ``init_actor_critic`` runs jitted (one compile per network config and obs sizes);
op by op, flax's initialisers dispatched ~100 small ops at every training start. This times
both (``--mode eager`` uses the un-jitted function, ``networks._init_actor_critic.__wrapped__``)
in fresh subprocesses with an empty compilation cache, and checks the parameters are equal.

Run: ``python experiments/bench/ac_init_bench.py --out DIR``; writes DIR/ac_init.json.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = """
import sys, time
t0 = time.perf_counter()
import jax, numpy as np
from viploco.training import networks as n
cfg = n.small_network_config() if sys.argv[1] == "smoke" else n.NetworkConfig()
dims = n.ObsDims(proprio=45, privileged=50, action=12, model_feature=692)
fn = n._init_actor_critic.__wrapped__ if sys.argv[2] == "eager" else n.init_actor_critic
t1 = time.perf_counter()
p = jax.block_until_ready(fn(jax.random.PRNGKey(0), cfg, dims))
t2 = time.perf_counter()
np.savez(sys.argv[3], *[np.asarray(x) for x in jax.tree.leaves(p)])
print(t2 - t1)
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    import numpy as np

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for nets in ("smoke", "paper"):
            leaves = {}
            for mode in ("eager", "jit"):
                env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=os.path.join(tmp, mode + nets))
                path = os.path.join(tmp, f"{nets}_{mode}.npz")
                out = subprocess.run([sys.executable, "-c", CHILD, nets, mode, path], env=env,
                                     capture_output=True, text=True, check=True)
                rows.append({"networks": nets, "mode": mode,
                             "cold_s": float(out.stdout.strip().splitlines()[-1])})
                with np.load(path) as z:
                    leaves[mode] = [z[k] for k in z.files]
            same = all(np.array_equal(a, b) for a, b in zip(*leaves.values(), strict=True))
            rows[-1]["bitwise_equal_to_eager"] = same
    from viploco.bench.common import print_table, run_metadata, write_json

    meta = {**run_metadata(), "device": "cpu", "cpu_count": os.cpu_count(), "argv": sys.argv}
    print_table(rows, ["networks", "mode", "cold_s", "bitwise_equal_to_eager"])
    write_json(rows, Path(args.out) / "ac_init.json" if args.out else None, meta)

if __name__ == "__main__":
    main()
