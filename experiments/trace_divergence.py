"""How far two recordings of the same episode drift apart: pairs of `viploco-eval` traces of
one cell (same tiles, first state and env noise), e.g. run once in a batch of many cells and
once alone, or the same command twice.

    python experiments/trace_divergence.py A/traces/trace_gap_L0.npz B/traces/trace_gap_L0.npz
        [A2.npz B2.npz ...] [--steps 1,10,50,100,200,400] [--out FILE.json]

For each pair: whether the terrain (every box) is identical, the episode lengths [policy
steps], the first step whose base/joint positions differ at all, and the largest |difference|
of any qpos entry [m or rad] at the given steps (over the steps both episodes reached).
Identical recordings print ``identical``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from viploco.evaluation import load_trace

DEFAULT_STEPS = (1, 10, 50, 100, 200, 400)


def divergence(a_path: Path, b_path: Path, steps: tuple[int, ...] = DEFAULT_STEPS) -> dict:
    """The comparison of two traces (see the module docstring) as a JSON-ready dict."""
    a, b = load_trace(a_path), load_trace(b_path)
    same_terrain = all(np.array_equal(np.asarray(getattr(a.terrain, f.name)),
                                      np.asarray(getattr(b.terrain, f.name)))
                       for f in dataclasses.fields(a.terrain))
    n = min(len(a.qpos), len(b.qpos))
    gap = np.abs(np.asarray(a.qpos[:n], np.float64) - np.asarray(b.qpos[:n], np.float64))
    per_step = gap.max(axis=1) if n else np.zeros(0)
    differs = np.flatnonzero(per_step > 0)
    return {"a": str(a_path), "b": str(b_path), "same_terrain": bool(same_terrain),
            "length": [len(a.qpos), len(b.qpos)],
            "identical": bool(len(a.qpos) == len(b.qpos) and differs.size == 0
                              and a.success == b.success and a.terminated == b.terminated),
            "first_differing_step": int(differs[0]) if differs.size else None,
            "max_abs_qpos_difference": {str(s): float(per_step[s]) for s in steps if s < n},
            "success": [bool(a.success), bool(b.success)],
            "terminated": [bool(a.terminated), bool(b.terminated)]}


def _steps(text: str) -> tuple[int, ...]:
    try:
        out = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"--steps must be comma-separated integers, got "
                                         f"{text!r}") from None
    if not out or min(out) < 0:
        raise argparse.ArgumentTypeError(f"--steps must be integers >= 0, got {text!r}")
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("traces", nargs="+", type=Path, help="pairs of trace .npz files: A B [A B ...]")
    p.add_argument("--steps", type=_steps, default=DEFAULT_STEPS)
    p.add_argument("--out", type=Path, help="write the comparisons as JSON")
    a = p.parse_args(argv)
    if len(a.traces) % 2:
        p.error(f"give the traces in pairs (A B [A B ...]), got {len(a.traces)} files")
    for t in a.traces:
        if not t.is_file():
            p.error(f"{t}: no such trace (viploco-eval writes DIR/traces/trace_<type>_L<k>.npz)")
    rows = [divergence(x, y, a.steps) for x, y in zip(a.traces[::2], a.traces[1::2])]
    for r in rows:
        head = f"{r['a']} vs {r['b']}: "
        if r["identical"]:
            print(head + "identical")
            continue
        diffs = ", ".join(f"step {s} {v:.1e}" for s, v in r["max_abs_qpos_difference"].items())
        print(head + f"terrain {'same' if r['same_terrain'] else 'DIFFERENT'}, lengths "
              f"{r['length'][0]}/{r['length'][1]}, first difference at step "
              f"{r['first_differing_step']}; max |dqpos| {diffs}")
    if a.out:
        a.out.write_text(json.dumps({"steps": list(a.steps), "pairs": rows}, indent=2) + "\n")
        print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
