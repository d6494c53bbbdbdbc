"""``viploco-compare``: methods side by side, with 95 % intervals and a plain verdict.

Takes two or more evaluation results (``viploco-eval``'s ``results.json``) and compares each
with the first (or ``--baseline``) on the (robot, terrain, level) cells they share:
difference of success rate (Newcombe interval) and of mean return (Welch interval), and
whether the difference is detectable ("better", "worse", "no detectable difference": the
95 % interval excludes 0 or not). Per terrain the levels are pooled, which is the row to read
first: one cell of 20 episodes only resolves differences of about 30 points.

Examples::

    viploco-compare ev/none ev/mppi --out ev/compare            # planning vs no planning
    viploco-compare none=ev/none mppi=ev/mppi wmp=ev_wmp/none
    viploco-compare vip=s0/ev,s1/ev,s2/ev wmp=w0/ev,w1/ev       # seeds pooled per method

An arm is ``PATH`` or ``LABEL=PATH[,PATH...]``; a PATH is a results.json / results.csv or a
folder that holds results.json. Without a label an arm is named by its rows' method and
planner ("vip-loco + mppi"), plus its folder where two arms would share a name. Several
paths in one arm pool their episodes cell by cell (seeds). Pooling treats episodes as
independent, so it does not show the spread between seeds. Where both arms have two or more
paths, each per-terrain row is therefore also compared over seeds: each path's success rate
and mean return over the row's cells, with Welch's interval over paths. That table, and the
"over seeds" part of the printed verdicts, is the one to trust before claiming a
difference. The plot's bands over files show the same spread.

Writes ``DIR/comparison.json`` (per-cell and per-terrain rows, with the inputs and the
confidence level), ``DIR/comparison.csv``, ``DIR/comparison.md`` (tables) and
``DIR/success_return.png`` (Fig. 4 style, every arm overlaid, 95 % bands), and prints the
per-terrain verdicts. Arms evaluated under different settings that change what a success
means (episode length, command, pushes, solver contacts: ``EVAL_SETTINGS`` of
``viploco.evaluation.compare``) are compared all the same, with a note printed, at the top
of comparison.md and under ``setting_differences`` in comparison.json.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Annotated, Any

import tyro

from viploco.cli import helptext


@dataclasses.dataclass(frozen=True)
class CompareArgs:
    """Compare evaluation results of several methods against a baseline, with intervals."""

    arms: Annotated[tuple[str, ...], tyro.conf.Positional, tyro.conf.arg(metavar="ARM")]
    """Two or more arms: PATH or LABEL=PATH[,PATH...] (a results.json / .csv, or a folder
    holding results.json)."""
    baseline: str = ""
    """Label of the arm the others are compared with (default: the first arm)."""
    out: Path = Path("comparison")
    """Output folder (comparison.json / .csv / .md, success_return.png)."""
    confidence: float = 0.95
    """Confidence level of the intervals, in (0, 1)."""
    plot: bool = True
    """Write the overlaid Fig-4-style plot."""


class UsageError(Exception):
    """Bad command-line value (reported without a traceback, exit code 2)."""


def _results_path(text: str) -> Path:
    p = Path(text)
    if p.is_dir():
        p = p / "results.json"
    if not p.is_file():
        raise UsageError(f"no results file at {text!r} (give a results.json / results.csv or "
                         "the folder viploco-eval --out wrote)")
    return p


@dataclasses.dataclass(frozen=True)
class ArmSpec:
    """An arm as given: its label (None: from its rows) and results files."""

    label: str | None
    paths: tuple[Path, ...]


def split_arm(text: str, *, need_label: bool = False) -> tuple[str | None, list[str]]:
    """``PATH[,PATH...]`` or ``LABEL=PATH[,PATH...]`` -> (label or None, paths as written).

    Raises UsageError for an empty label, no path, or (``need_label``) a missing label.
    Shared by ``viploco-compare`` and the scripts under ``experiments/`` that take arms."""
    label, sep, rest = text.partition("=")
    if not sep:
        label, rest = "", text
    label = label.strip()
    if sep and not label:
        raise UsageError(f"arm {text!r}: empty label before '='")
    if need_label and not label:
        raise UsageError(f"arm {text!r}: write LABEL=PATH[,PATH...]")
    parts = [s.strip() for s in rest.split(",") if s.strip()]
    if not parts:
        raise UsageError(f"arm {text!r}: no path after the label")
    return label or None, parts


def labelled_arms(specs: list[str]) -> dict[str, list[str]]:
    """``LABEL=PATH[,PATH...]`` specs -> {label: paths as written}, in order. Raises
    UsageError for a bad spec (:func:`split_arm`) or two arms with one label. Used by the
    scripts under ``experiments/`` that take labelled arms."""
    arms: dict[str, list[str]] = {}
    for spec in specs:
        label, paths = split_arm(spec, need_label=True)
        if label in arms:
            raise UsageError(f"two arms are named {label!r}")
        arms[label] = paths
    return arms


def parse_arm(text: str) -> ArmSpec:
    """``PATH`` or ``LABEL=PATH[,PATH...]`` -> ArmSpec (files checked to exist)."""
    label, parts = split_arm(text)
    return ArmSpec(label, tuple(_results_path(s) for s in parts))


def arm_labels(specs: list[ArmSpec], rows: list[list[dict[str, Any]]]) -> list[str]:
    """Labels: given ones, else the rows' method (+ planner), with the folder added where
    two arms would share a name. Raises UsageError for duplicate given labels."""
    from viploco.evaluation.plots import line_label

    names = [s.label or (line_label(r[0]) if r else "?") for s, r in zip(specs, rows)]
    labels = [f"{n} ({s.paths[0].parent.name or s.paths[0].parent})"
              if s.label is None and names.count(n) > 1 else n for n, s in zip(names, specs)]
    dup = sorted({lb for lb in labels if labels.count(lb) > 1})
    if dup:
        raise UsageError(f"two arms are both labelled {dup[0]!r}; name them: LABEL=PATH")
    return labels


def run(args: CompareArgs) -> tuple[Path, list[str]]:
    """Compare, write the outputs; returns (output folder, per-terrain summary lines)."""
    from viploco.evaluation import compare, stats
    from viploco.evaluation.evaluate import csv_text, read_metadata, read_results
    from viploco.training.rundir import atomic_write_json, atomic_write_text

    if len(args.arms) < 2:
        raise UsageError(f"give at least two arms to compare, got {len(args.arms)}")
    try:
        stats.z_value(args.confidence)
    except ValueError as e:
        raise UsageError(str(e)) from None
    specs = [parse_arm(a) for a in args.arms]
    try:
        file_rows = [[read_results(p) for p in s.paths] for s in specs]
    except (ValueError, json.JSONDecodeError) as e:
        raise UsageError(f"could not read results: {e}") from None
    rows = [[r for f in files for r in f] for files in file_rows]
    labels = arm_labels(specs, rows)
    if args.baseline and args.baseline not in labels:
        raise UsageError(f"--baseline {args.baseline!r} is none of the arms: {labels}")
    differ = compare.setting_differences(labels, [
        [read_metadata(p) if p.suffix == ".json" else {} for p in s.paths] for s in specs])
    for line in differ:
        print(f"note: the arms were evaluated under different settings, {line}", flush=True)
    base_i = labels.index(args.baseline) if args.baseline else 0
    try:
        arms = [compare.arm_from_files(lb, f) for lb, f in zip(labels, file_rows)]
        cell_rows: list[compare.Comparison] = []
        terrain_rows: list[compare.Comparison] = []
        for i, arm in enumerate(arms):
            if i != base_i:
                c, t = compare.compare_arms(arm, arms[base_i], args.confidence)
                cell_rows += c
                terrain_rows += t
    except ValueError as e:
        raise UsageError(str(e)) from None

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    flat = [c.row() for c in terrain_rows + cell_rows]
    doc = {"format": "viploco-compare/1", "confidence": args.confidence,
           "baseline": labels[base_i],
           "arms": {lb: [str(p) for p in s.paths] for lb, s in zip(labels, specs)},
           "setting_differences": differ, "rows": flat}
    atomic_write_json(out / "comparison.json", doc)
    atomic_write_text(out / "comparison.csv", csv_text(flat))
    pct = f"{100 * args.confidence:g} %"
    seeds_md = compare.seeds_markdown(
        terrain_rows, f"## Per terrain over seeds (each results file one sample; Welch {pct} "
        "intervals)")
    md = (compare.markdown(terrain_rows, f"## Per terrain (levels pooled; {pct} intervals)")
          + (f"\n{seeds_md}" if seeds_md else "")
          + "\n" + compare.markdown(cell_rows, f"## Per cell ({pct} intervals)"))
    if differ:
        md = ("Note: the arms were evaluated under different settings:\n\n"
              + "".join(f"- {line}\n" for line in differ) + "\n" + md)
    atomic_write_text(out / "comparison.md", md)
    if args.plot:
        from viploco.evaluation.plots import plot_success_return
        files = [p for s in specs for p in s.paths]
        file_labels = [lb for lb, s in zip(labels, specs) for _ in s.paths]
        plot_success_return(files, out / "success_return.png", labels=file_labels)
    return out, compare.summary_lines(terrain_rows)


def main(argv: list[str] | None = None) -> None:
    helptext.install()
    args = tyro.cli(CompareArgs, args=argv, prog="viploco-compare",
                    description=(__doc__ or "").replace("``", "").replace("::", ":"))
    try:
        out, lines = run(args)
    except UsageError as e:
        print(f"viploco-compare: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    for line in lines:
        print(line)
    print(f"wrote {out}/comparison.json, comparison.csv, comparison.md"
          + (", success_return.png" if args.plot else ""))


if __name__ == "__main__":
    main()
