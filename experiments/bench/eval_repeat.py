"""Do evaluation runs of one command repeat each other? Cell by cell, bit for bit.

    python experiments/bench/eval_repeat.py ev_a ev_b [ev_c ...] --out repeat.json

Compares every pair of ``viploco-eval`` result folders (``results.json``) on the cells they
share (robot, terrain, level): how many cells have identical rows (success rate and mean
return equal to the last bit), the largest |Δ success| and |Δ return|, and the pooled
success of each run. Prints a table and writes JSON. Made for the GPU determinism check of
``--deterministic`` (experiments/bench/gpu_call_s38a.sh).
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path
from typing import Any

from viploco.evaluation.evaluate import read_results

KEYS = ("success_rate", "mean_return")


def _cells(run: Path) -> dict[tuple[str, str, int], dict[str, Any]]:
    rows = read_results(run / "results.json")
    return {(r["robot"], r["terrain"], int(r["level"])): r for r in rows}


def compare(a: Path, b: Path) -> dict[str, Any]:
    """One row: identical cells, largest differences and pooled success of runs a and b."""
    ca, cb = _cells(a), _cells(b)
    shared = sorted(set(ca) & set(cb))
    if not shared:
        raise ValueError(f"{a} and {b} share no (robot, terrain, level) cell")
    same = sum(all(ca[c][k] == cb[c][k] for k in KEYS) for c in shared)
    return {
        "a": str(a), "b": str(b), "cells": len(shared), "identical_cells": same,
        "max_abs_d_success": max(abs(ca[c]["success_rate"] - cb[c]["success_rate"])
                                 for c in shared),
        "max_abs_d_return": max(abs(ca[c]["mean_return"] - cb[c]["mean_return"])
                                for c in shared),
        "success_a": sum(ca[c]["success_rate"] for c in shared) / len(shared),
        "success_b": sum(cb[c]["success_rate"] for c in shared) / len(shared),
    }


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", type=Path, help="viploco-eval output folders (2 or more)")
    p.add_argument("--out", type=Path, default=Path("eval_repeat.json"))
    args = p.parse_args(argv)
    if len(args.runs) < 2:
        p.error("give at least two result folders")
    return args


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    args = parse_args(argv)
    rows = [compare(a, b) for a, b in itertools.combinations(args.runs, 2)]
    print(f"{'a':>24s} {'b':>24s} identical  max|d succ|  max|d ret|  succ a  succ b")
    for r in rows:
        print(f"{Path(r['a']).name:>24s} {Path(r['b']).name:>24s} {r['identical_cells']:4d}/"
              f"{r['cells']:<4d} {r['max_abs_d_success']:10.3f} {r['max_abs_d_return']:11.3f}"
              f"  {r['success_a']:.3f}   {r['success_b']:.3f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"rows": rows}, indent=2) + "\n")
    print(f"wrote {args.out}")
    return rows


if __name__ == "__main__":
    main()
