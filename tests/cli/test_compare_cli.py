"""viploco-compare end to end on results files written by write_results (no env, no jit)."""

import json

import pytest

from viploco.cli import compare as cli
from viploco.evaluation.evaluate import write_results
from viploco.evaluation.plots import bands


def _rows(planner, success, ret, robot="go1"):
    return [{"robot": robot, "method": "vip-loco (variational)", "planner": planner,
             "terrain": t, "level": lv, "episodes": 20, "success_rate": success,
             "mean_return": ret + lv, "std_return": 3.0}
            for t in ("climb", "gap") for lv in (0, 1)]


def test_compare_writes_tables_plot_and_prints_verdicts(tmp_path, capsys):
    write_results(_rows("none", 0.2, 10.0), tmp_path / "none")
    write_results(_rows("mppi", 0.9, 20.0), tmp_path / "mppi")
    out = tmp_path / "cmp"
    cli.main([str(tmp_path / "none"), str(tmp_path / "mppi" / "results.json"),
              "--out", str(out)])
    text = capsys.readouterr().out
    assert "go1 climb: vip-loco (variational) + mppi vs vip-loco (variational): higher success" \
        in text
    doc = json.loads((out / "comparison.json").read_text())
    assert doc["baseline"] == "vip-loco (variational)" and doc["confidence"] == 0.95
    terrain_rows = [r for r in doc["rows"] if r["level"] == "all"]
    assert [r["terrain"] for r in terrain_rows] == ["climb", "gap", "all terrains"]
    assert terrain_rows[0]["episodes_arm"] == 40 and terrain_rows[0]["success_verdict"] == "better"
    assert terrain_rows[2]["episodes_arm"] == 80 and terrain_rows[2]["success_arm"] == 0.9
    assert len(doc["rows"]) == 3 + 4
    assert (out / "comparison.csv").read_text().startswith("robot,terrain,level,arm,baseline")
    assert "## Per terrain" in (out / "comparison.md").read_text()
    assert (out / "success_return.png").read_bytes()[:4] == b"\x89PNG"


def test_labels_seeds_and_baseline(tmp_path, capsys):
    for name, planner, s in (("a0", "mppi", 0.5), ("a1", "mppi", 0.6), ("b", "none", 0.5)):
        write_results(_rows(planner, s, 10.0), tmp_path / name)
    out = tmp_path / "cmp"
    cli.main([f"plan={tmp_path / 'a0'},{tmp_path / 'a1'}", f"blind={tmp_path / 'b'}",
              "--baseline", "blind", "--out", str(out), "--no-plot"])
    doc = json.loads((out / "comparison.json").read_text())
    assert doc["baseline"] == "blind" and len(doc["arms"]["plan"]) == 2
    climb = next(r for r in doc["rows"] if r["terrain"] == "climb" and r["level"] == "all")
    assert (climb["arm"], climb["episodes_arm"], climb["episodes_baseline"]) == ("plan", 80, 40)
    assert climb["success_arm"] == pytest.approx(0.55)
    assert climb["seeds_arm"] is None          # the baseline has one file: no seed table
    assert "over seeds" not in (out / "comparison.md").read_text()
    assert not (out / "success_return.png").exists()
    # two files on both sides: the per-terrain rows are also compared over seeds
    write_results(_rows("none", 0.7, 10.0), tmp_path / "b1")
    cli.main([f"plan={tmp_path / 'a0'},{tmp_path / 'a1'}",
              f"blind={tmp_path / 'b'},{tmp_path / 'b1'}", "--baseline", "blind",
              "--out", str(out), "--no-plot"])
    assert "over seeds (2 vs 2)" in capsys.readouterr().out
    doc = json.loads((out / "comparison.json").read_text())
    climb = next(r for r in doc["rows"] if r["terrain"] == "climb" and r["level"] == "all")
    assert (climb["seeds_arm"], climb["seeds_baseline"]) == (2, 2)
    assert climb["seed_success_verdict"] == "no detectable difference"   # 0.5, 0.6 vs 0.5, 0.7
    assert "## Per terrain over seeds" in (out / "comparison.md").read_text()
    # two unlabelled arms of the same method + planner get their folder names
    specs = [cli.parse_arm(str(tmp_path / "a0")), cli.parse_arm(str(tmp_path / "a1"))]
    labels = cli.arm_labels(specs, [_rows("mppi", 0.5, 1.0)] * 2)
    assert labels == ["vip-loco (variational) + mppi (a0)", "vip-loco (variational) + mppi (a1)"]


@pytest.mark.parametrize(("argv", "message"), [
    (["{d}/none"], "at least two arms"),
    (["{d}/none", "{d}/missing"], "no results file at"),
    (["x={d}/none", "x={d}/other"], "both labelled 'x'"),
    (["{d}/none", "{d}/other", "--baseline", "nope"], "--baseline 'nope' is none of the arms"),
    (["{d}/none", "{d}/cassie"], "share no"),
    (["{d}/none", "{d}/other", "--confidence", "95"], "confidence level must be in"),
])
def test_bad_input_exits_2_with_a_message(tmp_path, capsys, argv, message):
    write_results(_rows("none", 0.2, 10.0), tmp_path / "none")
    write_results(_rows("mppi", 0.2, 10.0), tmp_path / "other")
    write_results(_rows("mppi", 0.2, 10.0, robot="cassie"), tmp_path / "cassie")
    with pytest.raises(SystemExit) as exc:
        cli.main([a.format(d=tmp_path) for a in argv] + ["--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_plot_bands_are_episode_intervals_or_the_spread_over_files():
    one = _rows("none", 0.5, 10.0)
    b = bands(one, "success_rate")[("vip-loco (variational)", "climb")][0]
    assert b == (0.5, pytest.approx(0.29930, abs=1e-5), pytest.approx(0.70070, abs=1e-5))
    two = one + _rows("none", 0.7, 12.0)
    b = bands(two, "success_rate")[("vip-loco (variational)", "climb")][0]
    assert b == (pytest.approx(0.6), pytest.approx(0.5), pytest.approx(0.7))
    r = bands(one, "mean_return")[("vip-loco (variational)", "gap")][1]
    assert r[0] == 11.0 and r[1] < 11.0 < r[2]


def test_split_arm_reads_labels_and_paths_and_names_bad_specs():
    assert cli.split_arm("a/b") == (None, ["a/b"])
    assert cli.split_arm(" plan = x, y ,") == ("plan", ["x", "y"])
    for text, message, need in (("=x", "empty label", False), ("plan=", "no path", False),
                                ("x,y", "write LABEL=PATH", True)):
        with pytest.raises(cli.UsageError, match=message):
            cli.split_arm(text, need_label=need)


def test_arms_evaluated_under_different_settings_are_flagged(tmp_path, capsys):
    """Pushes on in one arm (no ``pushes`` key: written before --no-pushes existed) and off
    in the other: compared all the same, with a note printed and recorded."""
    meta = {"episode_s": 20.0, "eval_config": {"command_vx": 0.6},
            "physics": {"collide_penalty_bodies": True, "collide_termination_bodies": True}}
    write_results(_rows("none", 0.2, 10.0), tmp_path / "a", meta)
    write_results(_rows("none", 0.3, 10.0), tmp_path / "b", {**meta, "pushes": False})
    write_results(_rows("none", 0.3, 10.0), tmp_path / "c", {**meta, "pushes": True})
    out = tmp_path / "cmp"
    cli.main([f"A={tmp_path / 'a'}", f"B={tmp_path / 'b'}", "--out", str(out), "--no-plot"])
    assert "note: the arms were evaluated under different settings, pushes: A true; B false" \
        in capsys.readouterr().out
    doc = json.loads((out / "comparison.json").read_text())
    assert doc["setting_differences"] == ["pushes: A true; B false"]
    assert (out / "comparison.md").read_text().startswith("Note: the arms were evaluated")
    cli.main([f"A={tmp_path / 'a'}", f"C={tmp_path / 'c'}", "--out", str(out), "--no-plot"])
    assert "different settings" not in capsys.readouterr().out
    assert json.loads((out / "comparison.json").read_text())["setting_differences"] == []
