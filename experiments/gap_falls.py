"""Where policies fail on the gap tile: fall rates from `viploco-eval` results and the end of
each recorded episode (one trace per cell), per arm, seeds pooled.

    python experiments/gap_falls.py NAME=EVAL_DIR[,EVAL_DIR...] NAME=... [--baseline NAME]
        [--paired] [--out FILE.json]

Each EVAL_DIR is a `viploco-eval --terrain gap` output folder (results.json, traces/).

1. Fall rate at level 0 (no gap: a fall there is off the corridor's sides or on the ground)
   and over levels 1-9, all episodes of the cells, with the Newcombe 95 % interval of each
   arm's difference to the baseline (episodes pooled over seeds). Where both arms have two
   or more EVAL_DIRs, also each folder's fall rate and the difference over seeds (each folder
   one sample, Welch's 95 % interval), which includes the spread between seeds that pooling
   hides. With --paired, folder i of each arm and folder i of the baseline evaluate the same
   policy under two settings (e.g. with and without --no-pushes): the difference over seeds
   is then the mean of the per-policy differences, with its Student-t interval.
2. How env 0's episode of each cell ended, from its trace (the base position at the end):
   success; timeout; a fall beside the corridor (|y| beyond the floor's half-width); a fall
   at a gap (base from 0.3 m before a gap's near edge to 0.5 m past its far edge: Go1's
   body is about 0.6 m long, so the hind feet may still be over the gap); any other fall.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from viploco.cli.compare import UsageError, labelled_arms
from viploco.evaluation import load_trace, read_results
from viploco.evaluation.stats import (
    mean_interval,
    newcombe_difference,
    spread,
    successes,
    welch_difference,
)

GROUPS = {"level 0": frozenset({0}), "levels 1-9": frozenset(range(1, 10))}
BEFORE_GAP_M = 0.3
PAST_GAP_M = 0.5


def seed_rates(per_dir: list[list[dict]], levels: frozenset[int]) -> list[float | None]:
    """Each evaluation folder's fall rate over the gap cells of ``levels`` (None for a
    folder without such a cell), in the folders' order."""
    tallies = [fall_tally(rows, levels) for rows in per_dir]
    return [k / n if n else None for k, n in tallies]


def fall_tally(rows: list[dict], levels: frozenset[int]) -> tuple[int, int]:
    """(falls, episodes) over the gap cells of ``levels`` among results ``rows``."""
    falls = episodes = 0
    for r in rows:
        if r["terrain"] == "gap" and r["level"] in levels:
            falls += successes(r["fall_rate"], r["episodes"])
            episodes += r["episodes"]
    return falls, episodes


def ending(trace: Path) -> dict:
    """The episode recorded in ``trace``: level, final base x and y [m], the floor's
    half-width [m], the gaps' x intervals [m] and the category (see the module docstring)."""
    t = load_trace(trace)
    x, y = t.qpos[-1, :2]
    c, h, act = t.terrain.box_center, t.terrain.box_half, t.terrain.box_active
    # the floor segments: active boxes with their top at z = 0 and longer than 1 m
    floor = act & (np.abs(c[:, 2] + h[:, 2]) <= 1e-6) & (h[:, 0] > 0.5)
    if not floor.any():
        raise ValueError(f"{trace}: no floor segment found; is this a gap-tile trace?")
    half_width = float(h[floor][0, 1])
    starts, ends = np.sort(c[floor, 0] - h[floor, 0]), np.sort(c[floor, 0] + h[floor, 0])
    gaps = list(zip(ends[:-1], starts[1:], strict=True))
    if t.success:
        kind = "success"
    elif not t.terminated:
        kind = "timeout"
    elif abs(y) > half_width:
        kind = "fall beside the corridor"
    elif any(g0 - BEFORE_GAP_M <= x <= g1 + PAST_GAP_M for g0, g1 in gaps):
        kind = "fall at a gap"
    else:
        kind = "other fall"
    return {"level": int(t.terrain.level), "x": float(x), "y": float(y),
            "half_width": half_width, "gaps": [[float(g0), float(g1)] for g0, g1 in gaps],
            "kind": kind}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("arms", nargs="+", help="NAME=EVAL_DIR[,EVAL_DIR...]")
    p.add_argument("--baseline", help="arm the others are compared with (default: the last)")
    p.add_argument("--paired", action="store_true",
                   help="folder i of every arm evaluates the same policy as folder i of the "
                        "baseline: compare over seeds pair by pair")
    p.add_argument("--out", type=Path, help="write the numbers as JSON")
    a = p.parse_args(argv)
    try:
        arms = {name: [Path(s) for s in paths]
                for name, paths in labelled_arms(a.arms).items()}
    except UsageError as e:
        p.error(str(e))
    for d in (d for dirs in arms.values() for d in dirs):
        if not (d / "results.json").is_file():
            p.error(f"{d}: no results.json (a viploco-eval --terrain gap folder?)")
    base = a.baseline or list(arms)[-1]
    if base not in arms:
        p.error(f"--baseline {base!r} is not one of the arms {list(arms)}")
    if a.paired and len({len(dirs) for dirs in arms.values()}) > 1:
        p.error("--paired needs the same number of folders in every arm, in the same order "
                f"of policies; got {', '.join(f'{n}: {len(d)}' for n, d in arms.items())}")

    per_dir = {name: [read_results(d / "results.json") for d in dirs]
               for name, dirs in arms.items()}
    rows = {name: [r for rs in per_dir[name] for r in rs] for name in arms}
    out: dict[str, dict] = {"fall_rate": {}, "endings": {}, "episodes": {}}
    for group, levels in GROUPS.items():
        tally = {name: fall_tally(rows[name], levels) for name in arms}
        if not any(n for _, n in tally.values()):
            print(f"{group:>10}: not evaluated in any arm")  # e.g. viploco-eval --levels 0
            continue
        kb, nb = tally[base]
        base_all = seed_rates(per_dir[base], levels)
        base_rates = [r for r in base_all if r is not None]
        for name in arms:
            k, n = tally[name]
            row = {"falls": k, "episodes": n, "fall_rate": k / n if n else None}
            if not n:
                print(f"{group:>10}  {name:>8}: not evaluated")
                out["fall_rate"].setdefault(group, {})[name] = row
                continue
            line = f"{group:>10}  {name:>8}: fall rate {k}/{n} = {row['fall_rate']:.3f}"
            if name != base and nb:
                d = newcombe_difference(k, n, kb, nb)
                row.update(difference=d.estimate, ci95=[d.low, d.high])
                line += f", vs {base} {d.estimate:+.3f} (95 % CI {d.low:+.3f} to {d.high:+.3f})"
            all_rates = seed_rates(per_dir[name], levels)
            rates = [r for r in all_rates if r is not None]
            row["seed_fall_rates"] = rates
            # pairs: folder i of this arm and of the baseline, both with cells of the group
            pairs = [x - y for x, y in zip(all_rates, base_all)
                     if x is not None and y is not None]
            if name != base and a.paired and len(pairs) >= 2:
                d = mean_interval(*spread(pairs))
                row.update(seed_difference=d.estimate, seed_ci95=[d.low, d.high],
                           paired=True)
                line += (f"; paired over seeds ({len(pairs)}) {d.estimate:+.3f}"
                         f" (t 95 % CI {d.low:+.3f} to {d.high:+.3f})")
            elif name != base and len(rates) >= 2 and len(base_rates) >= 2:
                d = welch_difference(*spread(rates), *spread(base_rates))
                row.update(seed_difference=d.estimate, seed_ci95=[d.low, d.high])
                line += (f"; over seeds ({len(rates)} vs {len(base_rates)}) {d.estimate:+.3f}"
                         f" (Welch 95 % CI {d.low:+.3f} to {d.high:+.3f})")
            out["fall_rate"].setdefault(group, {})[name] = row
            print(line)
    for name, dirs in arms.items():
        counts: dict[str, dict[str, int]] = {}
        for d in dirs:
            for trace in sorted((d / "traces").glob("trace_gap_L*.npz")):
                e = ending(trace)
                out["episodes"].setdefault(name, []).append({"eval_dir": str(d), **e})
                group = next(g for g, lv in GROUPS.items() if e["level"] in lv)
                counts.setdefault(group, {}).setdefault(e["kind"], 0)
                counts[group][e["kind"]] += 1
        out["endings"][name] = counts
        print(f"endings of env 0's episodes, {name}: {json.dumps(counts)}")
    if a.out:
        a.out.write_text(json.dumps(out, indent=1) + "\n")
        print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
