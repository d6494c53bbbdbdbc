"""`viploco-train --preset smoke` end to end on CPU: learning loop, logs, checkpoints, exact
resume, clear errors, the NaN guard. One compiled iteration is shared through JAX's persistent
compilation cache (tests/conftest.py)."""

import json
import math

import pytest

from viploco.cli.train import main, parse_args
from viploco.training.config import config_to_dict
from viploco.training.logging import read_jsonl


def _train(*argv):
    main(["--preset", "smoke", *map(str, argv)])


def _mtimes(folder):
    """Modification time of every file below ``folder`` (to check that nothing was written)."""
    return {p: p.stat().st_mtime_ns for p in folder.rglob("*")}


@pytest.fixture(scope="module")
def runs(smoke_run, tmp_path_factory):
    full = smoke_run
    part = tmp_path_factory.mktemp("train") / "part"
    _train("--out", part, "--iterations", 2)
    # no --preset and no config flags: the config saved in the run folder is used
    main(["--resume", str(part), "--iterations", "3"])
    return full, part


def test_run_folder_contents(runs):
    full, _ = runs
    cfg = json.loads((full / "config.json").read_text())
    assert cfg["experiment"]["robot"] == "go1" and cfg["preset"] == "smoke"
    assert (full / "checkpoints").is_dir() and any((full / "tb").iterdir())
    rows = read_jsonl(full / "metrics.jsonl")
    assert [r["step"] for r in rows] == [0, 1, 2]
    keys = set(rows[-1])
    for k in ("reward/tracking_lin", "reward/collision", "ppo/policy_loss", "ppo/approx_kl",
              "model/loss", "model/kl", "model/com_post_mse", "terrain/mean_level",
              "terrain/level_stairs_up", "perf/env_steps_per_s", "episode/return"):
        assert k in keys, k
    for r in rows:
        for k, v in r.items():
            if k.startswith(("ppo/", "model/")):
                assert v is not None and math.isfinite(v), (k, v)


def test_model_runs_at_10_hz(runs):
    """The actor's model feature h is held between model steps (every 5 policy steps)."""
    rows = read_jsonl(runs[0] / "metrics.jsonl")
    for r in rows:
        assert r["model/feature_change_within_group"] == 0.0
        assert r["model/feature_change_at_model_step"] > 0.0


def test_internal_model_trains(runs):
    rows = read_jsonl(runs[0] / "metrics.jsonl")
    active = [r for r in rows if r["model/active"] == 1.0]
    assert active, "the internal model never updated in the smoke run"
    assert all(r["model/loss"] > 0 for r in active)


def test_resume_is_exact(runs):
    full, part = runs
    a = read_jsonl(full / "metrics.jsonl")
    b = read_jsonl(part / "metrics.jsonl")
    assert [r["step"] for r in b] == [0, 1, 2]
    skip = ("wall_time", "perf/")
    for ra, rb in zip(a, b):
        for k in ra:
            if k.startswith(skip):
                continue
            assert ra[k] == rb[k] or (ra[k] != ra[k] and rb[k] != rb[k]), (ra["step"], k)


def test_resume_with_other_robot_fails_and_writes_nothing(runs, capsys):
    _, part = runs
    before = _mtimes(part)
    with pytest.raises(SystemExit) as e:
        main(["--preset", "smoke", "--robot", "cassie", "--resume", str(part)])
    assert e.value.code == 2
    assert "robot" in capsys.readouterr().err
    after = _mtimes(part)
    assert before == after


def test_resume_defaults_come_from_the_run_folder(runs):
    """`--resume DIR` alone restores the saved config (here the smoke preset, which differs
    from the CLI's default quick preset), and a flag given with it still changes the field."""
    _, part = runs
    saved = json.loads((part / "config.json").read_text())
    args = parse_args(["--resume", str(part)])
    assert args.preset == "smoke"
    assert config_to_dict(args.experiment) == saved["experiment"]
    args = parse_args(["--resume", str(part), "--iterations", "7"])
    assert args.experiment.train.iterations == 7
    assert args.experiment.networks == parse_args(["--resume", str(part)]).experiment.networks


def test_resume_alone_with_other_robot_fails_and_writes_nothing(runs, capsys):
    _, part = runs
    before = _mtimes(part)
    with pytest.raises(SystemExit) as e:
        main(["--resume", str(part), "--robot", "cassie"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert 'experiment.robot: "go1" -> "cassie"' in err and "--resume DIR alone" in err
    after = _mtimes(part)
    assert before == after


def test_non_empty_out_without_resume_fails(runs, capsys):
    with pytest.raises(SystemExit) as e:
        _train("--out", runs[0])
    assert e.value.code == 2 and "--resume" in capsys.readouterr().err


def test_unknown_robot_lists_known(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["--preset", "smoke", "--robot", "spot", "--out", str(tmp_path / "x")])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "go1" in err and "cassie" in err and "trona1w" in err


def test_config_error_names_the_fix_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "bare_floor"
    with pytest.raises(SystemExit) as e:  # the internal model needs the tiles' depth camera
        _train("--terrain", "flat", "--out", out)
    assert e.value.code == 2
    assert "rough_flat" in capsys.readouterr().err
    assert not out.exists()  # so the corrected command can reuse --out


def test_nan_stops_run_and_keeps_last_checkpoint(tmp_path, monkeypatch, capsys):
    import viploco.training.trainer as trainer_mod

    orig_init = trainer_mod.Trainer.__init__

    def patched(self, *a, **k):
        orig_init(self, *a, **k)
        inner = self.iteration

        def poisoned(ts):
            ts, m = inner(ts)
            m = dict(m)
            if int(ts.iteration) >= 3:
                m["ppo/value_loss"] = float("nan")
            return ts, m

        self.iteration = poisoned

    monkeypatch.setattr(trainer_mod.Trainer, "__init__", patched)
    out = tmp_path / "nan"
    with pytest.raises(SystemExit) as e:
        # saves after iterations 1 and 3; iteration 2 (the first bad one) is no save, so
        # iteration 3 is already running when its metrics are read
        _train("--out", out, "--iterations", 5, "--train.checkpoint-every", 2)
    assert e.value.code == 3
    err = capsys.readouterr().err
    assert "ppo/value_loss" in err and "iteration 2" in err
    steps = sorted(int(p.name) for p in (out / "checkpoints").iterdir() if p.name.isdigit())
    assert steps == [2], steps  # the checkpoint after the last good save
    assert [r["step"] for r in read_jsonl(out / "metrics.jsonl")] == [0, 1]


def test_time_limit_stops_cleanly_with_checkpoint_and_policy(tmp_path, smoke_run):
    """--time-limit-s: the iteration in flight finishes, then checkpoint + bundle, then stop.
    Between saves one iteration runs ahead (the next is dispatched before this one's metrics
    are read), so when the limit is seen after iteration 0, iteration 1 is in flight: two
    iterations run, with the same metrics as the smoke run's, which saves after every
    iteration and so never runs ahead."""
    from viploco.training.export import BUNDLE_MARKER

    run = tmp_path / "limited"
    _train("--out", run, "--iterations", 50, "--train.checkpoint-every", 100,
           "--time-limit-s", 0.001, "--no-tensorboard")
    rows = read_jsonl(run / "metrics.jsonl")
    assert [r["step"] for r in rows] == [0, 1]
    marker = json.loads((run / "policy" / BUNDLE_MARKER).read_text())
    assert marker["iteration"] == 2 and marker["robot"] == "go1"
    for ra, rb in zip(read_jsonl(smoke_run / "metrics.jsonl"), rows):
        for k in rb:
            if not k.startswith(("wall_time", "perf/")):
                assert ra[k] == rb[k] or (ra[k] != ra[k] and rb[k] != rb[k]), (rb["step"], k)
    with pytest.raises(SystemExit):
        _train("--out", tmp_path / "bad", "--time-limit-s", 0)
