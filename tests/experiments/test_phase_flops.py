"""experiments/bench/phase_flops.py: its premise (XLA's cost analysis counts a while loop's
body once) and a smoke-size run."""

import importlib.util
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp

BENCH = Path(__file__).resolve().parents[2] / "experiments" / "bench"
_spec = importlib.util.spec_from_file_location("phase_flops", BENCH / "phase_flops.py")
pf = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(pf)


def test_cost_analysis_counts_a_loop_body_once():
    """Why the script multiplies bodies out: 10 trips of a (64 x 256) @ (256 x 256) product
    are 10 x 2 x 64 x 256 x 256 FLOPs unrolled, but one trip's worth as a scan. If XLA ever
    counts trip counts, the script would count the loops twice over: this fails first."""
    w, x = jnp.ones((256, 256)), jnp.ones((64, 256))

    def scanned(x, w):
        return jax.lax.scan(lambda c, _: (jnp.tanh(c @ w), None), x, None, length=10)[0]

    def unrolled(x, w):
        for _ in range(10):
            x = jnp.tanh(x @ w)
        return x

    one = 2 * 64 * 256 * 256
    assert abs(pf._cost(unrolled, x, w)["flops"] - 10 * one) < 0.01 * one
    assert abs(pf._cost(scanned, x, w)["flops"] - one) < 0.01 * one


def test_smoke_run_writes_both_phases(tmp_path, monkeypatch, capsys):
    out = tmp_path / "f.json"
    monkeypatch.setattr(sys, "argv", ["phase_flops.py", "--preset", "smoke", "--out", str(out)])
    pf.main()
    rows = {r["phase"]: r for r in json.loads(out.read_text())["rows"]}
    assert set(rows) == {"policy_update", "model_update"}
    p = rows["policy_update"]
    # smoke: 8 envs x steps_per_env samples in num_minibatches steps per epoch
    assert p["steps"] > 0 and p["step_gflop"] > 0
    assert abs(p["gflop"] - p["step_gflop"] * p["steps"]) <= 0.05 * p["gflop"]
    m = rows["model_update"]
    assert m["gflop"] == m["step_gflop"] * m["steps"] and m["step_mb"] > 0
    assert "policy_update" in capsys.readouterr().out
