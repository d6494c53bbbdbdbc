"""Run directories (config.json, resume checks) and orbax checkpoints (exact round trip,
retention, atomic saves, fallback from an unreadable step, layout mismatch).

Three checks run in a subprocess: a real SIGKILL in the middle of a save (synchronous and
asynchronous), and a state sharded over 2 forced CPU devices (this pytest process keeps its
single device)."""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import textwrap
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import optax
import orbax.checkpoint as ocp
import pytest
from flax import struct

from viploco.training.checkpoint import (
    CheckpointCorruptError,
    Checkpointer,
    CheckpointFallbackWarning,
    CheckpointMismatchError,
    restore_latest,
    save_checkpoint,
)
from viploco.training.rundir import (
    ResumeMismatchError,
    RunDirError,
    atomic_open,
    atomic_write_json,
    atomic_write_text,
    config_diff,
    flatten_config,
    prepare_run_dir,
)

SRC = pathlib.Path(__file__).resolve().parents[2] / "src"

# ============================================================================ run directory

CONFIG = {
    "env": {"robot": "go1", "num_envs": 16, "obs": {"depth": [64, 64]}},
    "train": {"iterations": 100, "lr": 1e-3, "log": {"every": 10}},
    "out": "runs/a",
    "resume": False,
}
ALLOWED = {"train.iterations", "train.log", "out", "resume"}


def _with(config, dotted, value):
    new = json.loads(json.dumps(config))
    *parents, leaf = dotted.split(".")
    d = new
    for p in parents:
        d = d[p]
    d[leaf] = value
    return new


def _snapshot(folder: pathlib.Path):
    return {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in sorted(folder.iterdir())}


def test_flatten_and_diff_hand_values():
    flat = flatten_config({"a": {"b": 1, "c": {"d": [1, 2]}}, "e": {}, "f": None})
    assert flat == {"a.b": 1, "a.c.d": [1, 2], "e": {}, "f": None}
    old = {"a": {"b": 1, "c": True}, "x": 2.0, "gone": 1}
    new = {"a": {"b": 2, "c": 1}, "x": 2.0, "added": "s"}
    assert config_diff(old, new) == [
        'a.b: 1 -> 2',
        'a.c: true -> 1',          # True and 1 compare equal in Python, not here
        'added: (absent) -> "s"',
        'gone: 1 -> (absent)',
    ]
    assert config_diff(old, new, allowed={"a", "added", "gone"}) == []
    assert config_diff({"n": float("nan")}, {"n": float("nan")}) == []


def test_new_run_writes_config(tmp_path):
    out = tmp_path / "run"
    cfg = _with(CONFIG, "env.obs.depth", (64, 64))          # tuples are stored as lists
    run_dir = prepare_run_dir(out, cfg, resume=False)
    assert run_dir == out.resolve()
    assert json.loads((out / "config.json").read_text()) == CONFIG
    assert sorted(p.name for p in out.iterdir()) == ["config.json"]   # no temp file left
    # An existing empty folder is fine too.
    (tmp_path / "empty").mkdir()
    prepare_run_dir(tmp_path / "empty", CONFIG, resume=False)


def test_new_run_refuses_non_empty_folder(tmp_path):
    (tmp_path / "junk.txt").write_text("x")
    with pytest.raises(RunDirError, match="--resume.*another --out"):
        prepare_run_dir(tmp_path, CONFIG, resume=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["junk.txt"]


def test_resume_with_other_robot_is_refused_and_writes_nothing(tmp_path):
    out = tmp_path / "run"
    prepare_run_dir(out, CONFIG, resume=False)
    (out / "metrics.jsonl").write_text('{"step": 0}\n')
    before = _snapshot(out)
    new = _with(_with(CONFIG, "env.robot", "cassie"), "env.num_envs", 32)
    new = _with(new, "train.iterations", 500)                # allowed, not listed
    with pytest.raises(ResumeMismatchError) as info:
        prepare_run_dir(out, new, resume=True, allowed_to_differ=ALLOWED)
    msg = str(info.value)
    assert 'env.robot: "go1" -> "cassie"' in msg
    assert "env.num_envs: 16 -> 32" in msg
    assert "train.iterations" not in msg
    assert "--resume DIR alone" in msg and "start a new --out" in msg
    assert info.value.differences == ['env.num_envs: 16 -> 32',
                                      'env.robot: "go1" -> "cassie"']
    assert _snapshot(out) == before


def test_resume_of_a_run_saved_by_an_older_version_says_so(tmp_path):
    """A key the saved config lacks (a field added to the code since) is refused like any
    difference, but the message must not tell the user to drop flags they never passed."""
    out = tmp_path / "run"
    prepare_run_dir(out, CONFIG, resume=False)
    before = _snapshot(out)
    new = _with(CONFIG, "env.termination_max_speed", 1000.0)
    with pytest.raises(ResumeMismatchError) as info:
        prepare_run_dir(out, new, resume=True, allowed_to_differ=ALLOWED)
    msg = str(info.value)
    assert "env.termination_max_speed: (absent) -> 1000.0" in msg
    assert "older viploco" in msg and "start a new --out" in msg
    assert "drop the flags" not in msg
    assert _snapshot(out) == before


def test_resume_accepts_an_added_key_at_its_old_behaviour(tmp_path):
    """A key added since the run was saved (``added_keys``: its value that behaves as the
    code did before) resumes at that value and is refused at any other."""
    out = tmp_path / "run"
    prepare_run_dir(out, CONFIG, resume=False)
    added = {"env.pushes": True}
    with pytest.raises(ResumeMismatchError, match=r"env.pushes: \(absent\) -> false"):
        prepare_run_dir(out, _with(CONFIG, "env.pushes", False), resume=True, added_keys=added)
    new = _with(CONFIG, "env.pushes", True)
    with pytest.raises(ResumeMismatchError):  # not listed: refused as before
        prepare_run_dir(out, new, resume=True)
    assert prepare_run_dir(out, new, resume=True, added_keys=added) == out.resolve()
    assert json.loads((out / "config.json").read_text()) == new
    assert json.loads((out / "config.resume-1.json").read_text()) == CONFIG


def test_added_keys_name_real_fields_and_rebuild_configs_saved_without_them(tmp_path):
    """Every ``ADDED_KEYS`` entry names a real config field. A config saved without those
    keys is rebuilt with their old values (not today's defaults: ``unrolled_cholesky`` is on
    by default since session 42 and the five x options since session 43, off for older runs
    and bundles), and its run resumes."""
    import pathlib as _pl

    from viploco.cli.train import ADDED_KEYS
    from viploco.training.config import ExperimentConfig, config_from_dict, config_to_dict
    from viploco.training.export import read_config
    from viploco.training.rundir import flatten_config

    fresh = config_to_dict(ExperimentConfig())
    assert set(ADDED_KEYS) <= set(flatten_config(fresh))
    old = json.loads(json.dumps(fresh))
    for key in ADDED_KEYS:
        *parents, leaf = key.split(".")
        node = old
        for p in parents:
            node = node[p]
        del node[leaf]
    rebuilt = config_from_dict(ExperimentConfig, old, ADDED_KEYS)
    flat = flatten_config(config_to_dict(rebuilt))
    for key, value in ADDED_KEYS.items():
        assert flat[key] == value, key
    assert ExperimentConfig().env.physics.unrolled_cholesky
    assert not rebuilt.env.physics.unrolled_cholesky
    x_options = ("x_stop_gradient", "estimator_zero_init", "estimator_nominal_bias",
                 "com_loss_normalized", "prior_semi_implicit")  # on by default since session 43
    assert all(getattr(ExperimentConfig().model, o) for o in x_options)
    assert not any(getattr(rebuilt.model, o) for o in x_options)
    out = tmp_path / "run"
    prepare_run_dir(out, {"experiment": old}, resume=False)
    again = {"experiment": config_to_dict(rebuilt)}
    added = {f"experiment.{k}": v for k, v in ADDED_KEYS.items()}
    assert prepare_run_dir(out, again, resume=True, added_keys=added) == out.resolve()
    # the built-in policy was saved before the kernel: it keeps MJX's solves
    import viploco

    bundle = _pl.Path(viploco.__file__).parent / "assets" / "go1_policy"
    assert not read_config(bundle).env.physics.unrolled_cholesky


def test_resume_allows_listed_keys(tmp_path):
    out = tmp_path / "run"
    prepare_run_dir(out, CONFIG, resume=False)
    new = _with(_with(CONFIG, "train.iterations", 500), "train.log.every", 5)
    new = _with(_with(new, "resume", True), "out", "elsewhere")
    assert prepare_run_dir(out, new, resume=True, allowed_to_differ=ALLOWED) == out.resolve()
    assert json.loads((out / "config.json").read_text()) == new
    assert json.loads((out / "config.resume-1.json").read_text()) == CONFIG
    # Identical config: nothing new is written.
    before = _snapshot(out)
    prepare_run_dir(out, new, resume=True, allowed_to_differ=ALLOWED)
    assert _snapshot(out) == before


def test_resume_without_a_run_is_refused(tmp_path):
    with pytest.raises(RunDirError, match="does not exist"):
        prepare_run_dir(tmp_path / "nope", CONFIG, resume=True)
    with pytest.raises(RunDirError, match="no config.json"):
        prepare_run_dir(tmp_path, CONFIG, resume=True)
    assert list(tmp_path.iterdir()) == []


def test_config_must_be_json(tmp_path):
    with pytest.raises(TypeError, match="not JSON-serialisable"):
        prepare_run_dir(tmp_path / "r", {"path": pathlib.Path("x")}, resume=False)


# ============================================================================ checkpoints

@struct.dataclass
class Normalizer:
    mean: jax.Array
    count: jax.Array


@struct.dataclass
class TrainState:
    params: dict
    opt_state: optax.OptState
    norm: Normalizer
    key: jax.Array          # typed key
    raw_key: jax.Array      # uint32 (2,)
    iteration: int          # Python scalar leaf
    lr_scale: float
    counts: np.ndarray      # host numpy leaf
    robot: str = struct.field(pytree_node=False, default="go1")


_OPT = optax.adam(1e-3)


def make_state(seed: int, hidden: int = 3) -> TrainState:
    """A train state with every kind of leaf, built from numpy (no eager-op compiles)."""
    rng = np.random.default_rng(seed)
    params = {"actor": {"w": jnp.asarray(rng.normal(size=(hidden, 2)), jnp.float32),
                        "b": jnp.asarray(np.arange(2) * seed, jnp.float32)},
              "log_std": jnp.asarray(np.full(2, -0.5 * seed), jnp.bfloat16)}
    adam, empty = _OPT.init(params)
    # A non-trivial optimiser state (count > 0, moments != 0).
    adam = adam._replace(
        count=jnp.asarray(seed + 1, jnp.int32),
        mu=jax.tree.map(lambda x: jnp.asarray(np.full(x.shape, seed + 0.25), x.dtype), params),
        nu=jax.tree.map(lambda x: jnp.asarray(np.full(x.shape, seed + 0.5), x.dtype), params))
    key_data = np.asarray([seed, seed + 100], np.uint32)
    return TrainState(params=params, opt_state=(adam, empty),
                      norm=Normalizer(jnp.asarray(np.full(4, 0.1 * seed), jnp.float32),
                                      jnp.asarray(seed, jnp.int32)),
                      key=jax.random.wrap_key_data(jnp.asarray(key_data)),
                      raw_key=jnp.asarray(key_data + 1),
                      iteration=seed * 10, lr_scale=0.5 + seed, counts=np.arange(3) + seed)


def assert_same(a, b):
    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    assert ta == tb
    for x, y in zip(la, lb):
        assert type(x) is type(y) or (isinstance(x, jax.Array) and isinstance(y, jax.Array))
        if isinstance(x, jax.Array) and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            assert jax.random.key_impl(x) == jax.random.key_impl(y)
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        assert np.asarray(x).dtype == np.asarray(y).dtype
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_round_trip_is_exact(tmp_path):
    state = make_state(1)
    extra = {"robot": "go1", "env_steps": 12345, "wall_time": 1.5,
             "metrics": {"ret": np.float32(2.5), "bad": float("nan")}}
    path = save_checkpoint(tmp_path, 7, state, extra)
    assert path == tmp_path.resolve() / "checkpoints" / "7"
    restored, step, got_extra = restore_latest(tmp_path, make_state(0))
    assert step == 7
    assert got_extra == {"robot": "go1", "env_steps": 12345, "wall_time": 1.5,
                         "metrics": {"ret": 2.5, "bad": None}}
    assert_same(restored, state)
    assert isinstance(restored.iteration, int) and restored.iteration == 10
    assert isinstance(restored.counts, np.ndarray)
    assert restored.params["log_std"].dtype == jnp.bfloat16
    assert jax.dtypes.issubdtype(restored.key.dtype, jax.dtypes.prng_key)
    np.testing.assert_array_equal(jax.random.key_data(restored.key), [1, 101])
    assert restored.opt_state[0].count.dtype == jnp.int32 and int(restored.opt_state[0].count) == 2


def test_restore_into_abstract_target(tmp_path):
    state = {"w": jnp.arange(6.0).reshape(3, 2), "n": jnp.int32(4)}
    save_checkpoint(tmp_path, 1, state)
    abstract = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), state)
    restored, _, _ = restore_latest(tmp_path, abstract)
    assert isinstance(restored["w"], jax.Array)
    assert_same(restored, state)


def test_no_checkpoint_gives_none(tmp_path):
    assert restore_latest(tmp_path, make_state(0)) is None


def test_keeps_last_n_and_steps_must_increase(tmp_path):
    with Checkpointer(tmp_path, max_to_keep=2) as ckpt:
        for step in (10, 20, 30):
            ckpt.save(step, make_state(step // 10), {"step": step})
        assert ckpt.steps() == [20, 30]
        assert sorted(p.name for p in ckpt.directory.iterdir()) == ["20", "30"]
        with pytest.raises(ValueError, match="not newer than the latest checkpoint 30"):
            ckpt.save(30, make_state(3))
        restored, step, extra = ckpt.restore(20, make_state(0))
        assert step == 20 and extra == {"step": 20}
        assert_same(restored, make_state(2))
    # Reopening sees the same steps.
    assert Checkpointer(tmp_path).steps() == [20, 30]


def test_failed_save_keeps_last_good(tmp_path, monkeypatch):
    ckpt = Checkpointer(tmp_path)
    ckpt.save(1, make_state(1), {"ok": True})
    original = ocp.StandardCheckpointHandler.async_save

    async def write_then_fail(self, *args, **kwargs):
        futures = await original(self, *args, **kwargs)   # the arrays are (being) written ...
        for f in futures or ():
            f.result()
        raise OSError("disk full (simulated)")          # ... then the save dies

    monkeypatch.setattr(ocp.StandardCheckpointHandler, "async_save", write_then_fail)
    with pytest.raises(OSError, match="simulated"):
        ckpt.save(2, make_state(2))
    monkeypatch.undo()
    leftovers = [p.name for p in ckpt.directory.iterdir() if p.name != "1"]
    assert leftovers and all("tmp" in name for name in leftovers)   # partial, never a step
    assert ckpt.steps() == [1]
    restored, step, extra = ckpt.restore_latest(make_state(0))
    assert step == 1 and extra == {"ok": True}
    assert_same(restored, make_state(1))
    ckpt.save(2, make_state(2))
    assert ckpt.steps() == [1, 2]
    assert_same(ckpt.restore_latest(make_state(0))[0], make_state(2))
    assert sorted(p.name for p in ckpt.directory.iterdir()) == ["1", "2"]


def _state_leaves_deleted(state) -> None:
    """Free the device buffers of every jax leaf (what donating them to the next iteration
    does)."""
    for x in jax.tree.leaves(state):
        if isinstance(x, jax.Array):
            x.delete()


def test_async_save_copies_to_host_before_returning(tmp_path):
    """``save`` returns before the write, after the arrays are on the host: deleting the
    device buffers at once (as a donating next iteration does) leaves the checkpoint exact."""
    ckpt = Checkpointer(tmp_path, max_to_keep=2, asynchronous=True)
    ckpt.save(1, make_state(1), {"step": 1})
    state = make_state(2)
    path = ckpt.save(2, state, {"step": 2})
    _state_leaves_deleted(state)
    assert ckpt.steps() == [1, 2] and path.is_dir()   # steps() waited for the write
    ckpt.save(3, make_state(3))
    ckpt.close()                                      # waits for step 3
    assert sorted(p.name for p in ckpt.directory.iterdir()) == ["2", "3"]
    with Checkpointer(tmp_path, asynchronous=True) as again:
        restored, step, extra = again.restore(2, make_state(0))
        assert step == 2 and extra == {"step": 2}
        assert_same(restored, make_state(2))
        assert_same(again.restore_latest(make_state(0))[0], make_state(3))


class _FailingCommit:
    """A commit future of orbax's background write that fails (like a full disk)."""

    def result(self, timeout=None):
        raise OSError("disk full in the background (simulated)")

    def cancel(self):
        pass


@pytest.mark.parametrize("surfaces_at", ["save", "steps", "close"])
def test_async_background_error_surfaces_and_keeps_last_good(tmp_path, monkeypatch,
                                                             surfaces_at):
    ckpt = Checkpointer(tmp_path, asynchronous=True)
    ckpt.save(1, make_state(1), {"ok": True})
    original = ocp.StandardCheckpointHandler.async_save

    async def fail_in_background(self, *args, **kwargs):
        return [*(await original(self, *args, **kwargs) or ()), _FailingCommit()]

    monkeypatch.setattr(ocp.StandardCheckpointHandler, "async_save", fail_in_background)
    ckpt.save(2, make_state(2))                       # returns: the failure is in the write
    monkeypatch.undo()
    with pytest.raises(OSError, match="simulated") as info:
        {"save": lambda: ckpt.save(3, make_state(3)), "steps": ckpt.steps,
         "close": ckpt.close}[surfaces_at]()
    assert "background write of checkpoint step 2" in " ".join(info.value.__notes__)
    assert ckpt.steps() == [1]                        # raised once; the tmp folder removed
    assert [p.name for p in ckpt.directory.iterdir()] == ["1"]
    restored, step, extra = ckpt.restore_latest(make_state(0))
    assert step == 1 and extra == {"ok": True}
    assert_same(restored, make_state(1))
    ckpt.save(2, make_state(2))
    ckpt.close()
    assert Checkpointer(tmp_path).steps() == [1, 2]


def test_leftover_tmp_folder_is_ignored_and_cleaned(tmp_path):
    save_checkpoint(tmp_path, 1, make_state(1))
    junk = tmp_path / "checkpoints" / "2.orbax-checkpoint-tmp-1234"
    (junk / "state").mkdir(parents=True)
    (junk / "state" / "garbage").write_bytes(b"\x00" * 10)
    ckpt = Checkpointer(tmp_path)
    assert ckpt.steps() == [1]
    assert not junk.exists()
    assert ckpt.restore_latest(make_state(0))[1] == 1


# orbax's failed reads can call back into an already closed event loop (harmless).
_ORBAX_LOOP_NOISE = pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")


def _garble_step(step_dir: pathlib.Path) -> None:
    data = [p for p in (step_dir / "state").rglob("*") if p.is_file() and p.parent.name == "d"]
    assert data, list((step_dir / "state").rglob("*"))
    for p in data:
        p.write_bytes(b"garbage")


@_ORBAX_LOOP_NOISE
def test_corrupt_newest_falls_back_with_warning(tmp_path):
    ckpt = Checkpointer(tmp_path)
    ckpt.save(1, make_state(1))
    ckpt.save(2, make_state(2))
    _garble_step(ckpt.step_dir(2))
    with pytest.warns(CheckpointFallbackWarning) as record:
        restored, step, _ = ckpt.restore_latest(make_state(0))
    assert step == 1
    assert_same(restored, make_state(1))
    text = " ".join(str(w.message) for w in record)
    assert "checkpoints/2 cannot be read" in text and "previous checkpoint (step 1)" in text
    # The unreadable step is moved aside (not deleted), so training can save step 2 again.
    assert (tmp_path / "checkpoints_unreadable" / "2").is_dir()
    assert ckpt.steps() == [1]
    ckpt.save(2, make_state(2))
    assert ckpt.restore_latest(make_state(0))[1] == 2


@_ORBAX_LOOP_NOISE
def test_only_checkpoint_corrupt_raises(tmp_path):
    ckpt = Checkpointer(tmp_path)
    ckpt.save(5, make_state(1))
    _garble_step(ckpt.step_dir(5))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CheckpointFallbackWarning)
        with pytest.raises(CheckpointCorruptError) as info:
            ckpt.restore_latest(make_state(0))
    msg = str(info.value)
    assert str(ckpt.step_dir(5)) in msg and "delete the folder" in msg
    assert ckpt.step_dir(5).is_dir()                      # nothing moved when nothing restored


@_ORBAX_LOOP_NOISE
def test_missing_metadata_is_corrupt(tmp_path):
    ckpt = Checkpointer(tmp_path)
    ckpt.save(1, make_state(1))
    ckpt.save(2, make_state(2))
    for p in (ckpt.step_dir(2) / "meta").iterdir():
        p.unlink()
    with pytest.warns(CheckpointFallbackWarning) as record:
        assert ckpt.restore_latest(make_state(0))[1] == 1
    assert "checkpoints/2 cannot be read" in str(record[0].message)


def test_shape_mismatch_names_the_leaf(tmp_path):
    save_checkpoint(tmp_path, 1, make_state(1, hidden=3))
    with pytest.raises(CheckpointMismatchError) as info:
        restore_latest(tmp_path, make_state(0, hidden=4))
    msg = str(info.value)
    # Fields flatten in declaration order: params.actor.w is the first differing leaf
    # (opt_state.0.mu.actor.w differs as well but comes later).
    assert "'params.actor.w'" in msg and "opt_state" not in msg
    assert "(3, 2)" in msg and "(4, 2)" in msg and "start a new --out" in msg


def test_structure_and_key_mismatch(tmp_path):
    save_checkpoint(tmp_path, 1, make_state(1))
    target = make_state(0)
    bigger = target.replace(params={**target.params, "extra": jnp.zeros(2)})
    with pytest.raises(CheckpointMismatchError, match="different state structure"):
        restore_latest(tmp_path, bigger)
    raw_for_typed = target.replace(key=jax.random.key_data(target.key))  # same (2,) uint32
    with pytest.raises(CheckpointMismatchError, match="'key' has key_impl"):
        restore_latest(tmp_path, raw_for_typed)
    wrong_dtype = target.replace(norm=Normalizer(target.norm.mean.astype(jnp.bfloat16),
                                                 target.norm.count))
    with pytest.raises(CheckpointMismatchError, match="'norm.mean' has dtype"):
        restore_latest(tmp_path, wrong_dtype)


# One subprocess with 2 forced CPU devices does both: first a sharded round trip in
# argv[1] (prints SHARDED_OK), then a save into argv[2] that SIGKILLs itself after the
# arrays are written but before the checkpoint is finalised.
_SCRIPT = textwrap.dedent(
    """
    import os, signal, sys
    import jax, jax.numpy as jnp, numpy as np
    import orbax.checkpoint as ocp
    from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
    from viploco.training.checkpoint import Checkpointer

    assert jax.device_count() == 2, jax.devices()
    mesh = Mesh(np.asarray(jax.devices()), ("envs",))
    split, rep = NamedSharding(mesh, P("envs")), NamedSharding(mesh, P())
    state = {"obs": jax.device_put(jnp.arange(12.0).reshape(4, 3), split),
             "w": jax.device_put(jnp.ones((3, 2)), rep),
             "keys": jax.device_put(jax.random.split(jax.random.key(0), 4), split)}
    ckpt = Checkpointer(sys.argv[1])
    ckpt.save(3, state)
    target = {"obs": jax.device_put(jnp.zeros((4, 3)), split),
              "w": jax.device_put(jnp.zeros((3, 2)), rep),
              "keys": jax.device_put(jax.random.split(jax.random.key(1), 4), split)}
    out, step, _ = ckpt.restore_latest(target)
    assert step == 3
    assert out["obs"].sharding.is_equivalent_to(split, 2), out["obs"].sharding
    assert out["w"].sharding.is_equivalent_to(rep, 2), out["w"].sharding
    np.testing.assert_array_equal(out["obs"], np.arange(12.0).reshape(4, 3))
    np.testing.assert_array_equal(jax.random.key_data(out["keys"]),
                                  jax.random.key_data(state["keys"]))
    # Restoring into a different sharding (all replicated) follows the target.
    out2, _, _ = ckpt.restore_latest(jax.device_put(target, rep))
    assert out2["obs"].sharding.is_equivalent_to(rep, 2)
    np.testing.assert_array_equal(out2["obs"], np.arange(12.0).reshape(4, 3))
    print("SHARDED_OK", flush=True)

    ckpt = Checkpointer(sys.argv[2])
    ckpt.save(1, {"w": jnp.arange(6.0), "n": jnp.int32(1)})
    original = ocp.StandardCheckpointHandler.async_save

    async def write_then_die(self, *args, **kwargs):
        for f in await original(self, *args, **kwargs) or ():
            f.result()
        os.kill(os.getpid(), signal.SIGKILL)

    ocp.StandardCheckpointHandler.async_save = write_then_die
    ckpt.save(2, {"w": jnp.arange(6.0) * 2, "n": jnp.int32(2)})
    print("save returned: the kill did not happen")
    """
)


@pytest.fixture(scope="module")
def subprocess_run(tmp_path_factory):
    sharded, killed = tmp_path_factory.mktemp("sharded"), tmp_path_factory.mktemp("killed")
    env = {**os.environ, "PYTHONPATH": str(SRC), "JAX_PLATFORMS": "cpu",
           "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    proc = subprocess.run([sys.executable, "-c", _SCRIPT, str(sharded), str(killed)],
                          env=env, capture_output=True, text=True, timeout=180)
    return proc, killed


def test_sharded_state_round_trip_two_cpu_devices(subprocess_run):
    proc, _ = subprocess_run
    assert "SHARDED_OK" in proc.stdout, proc.stdout + proc.stderr[-3000:]


# The asynchronous save: `save` returns, then the process is SIGKILLed while the background
# thread is writing (after the arrays are written, before the checkpoint is finalised).
_ASYNC_KILL_SCRIPT = textwrap.dedent(
    """
    import os, signal, sys
    import jax.numpy as jnp
    import orbax.checkpoint as ocp
    from viploco.training.checkpoint import Checkpointer

    ckpt = Checkpointer(sys.argv[1], asynchronous=True)
    ckpt.save(1, {"w": jnp.arange(6.0), "n": jnp.int32(1)})
    original = ocp.StandardCheckpointHandler.async_save

    class DieInBackground:
        def result(self, timeout=None):
            os.kill(os.getpid(), signal.SIGKILL)

        def cancel(self):
            pass

    async def write_then_die_in_background(self, *args, **kwargs):
        return [*(await original(self, *args, **kwargs) or ()), DieInBackground()]

    ocp.StandardCheckpointHandler.async_save = write_then_die_in_background
    ckpt.save(2, {"w": jnp.arange(6.0) * 2, "n": jnp.int32(2)})
    print("SAVE_RETURNED", flush=True)
    ckpt.close()
    print("close returned: the kill did not happen")
    """
)


@pytest.fixture(scope="module")
def async_killed_run(tmp_path_factory):
    killed = tmp_path_factory.mktemp("async_killed")
    env = {**os.environ, "PYTHONPATH": str(SRC), "JAX_PLATFORMS": "cpu"}
    proc = subprocess.run([sys.executable, "-c", _ASYNC_KILL_SCRIPT, str(killed)],
                          env=env, capture_output=True, text=True, timeout=180, check=False)
    return proc, killed


def test_kill_during_save_keeps_last_good(subprocess_run):
    proc, run_dir = subprocess_run
    _check_killed_run(proc, run_dir)


def test_kill_during_async_save_keeps_last_good(async_killed_run):
    proc, run_dir = async_killed_run
    assert "SAVE_RETURNED" in proc.stdout, proc.stdout + proc.stderr[-3000:]
    _check_killed_run(proc, run_dir)


def _check_killed_run(proc, run_dir):
    """Step 1 intact, step 2 only a temporary folder; the run continues from step 1."""
    assert proc.returncode == -9, proc.stdout + proc.stderr[-3000:]
    names = sorted(p.name for p in (run_dir / "checkpoints").iterdir())
    assert names[0] == "1" and len(names) == 2 and "tmp" in names[1], names
    ckpt = Checkpointer(run_dir)
    target = {"w": jnp.zeros(6), "n": jnp.int32(0)}
    state, step, _ = ckpt.restore_latest(target)
    assert step == 1 and int(state["n"]) == 1
    np.testing.assert_array_equal(state["w"], np.arange(6.0))
    ckpt.save(2, {"w": jnp.arange(6.0) * 2, "n": jnp.int32(2)})
    assert ckpt.restore_latest(target)[1] == 2
    assert sorted(p.name for p in ckpt.directory.iterdir()) == ["1", "2"]


def test_empty_leaves_round_trip(tmp_path):
    """MJX data holds zero-size arrays (e.g. no actuator activations); they must round-trip."""
    import jax.numpy as jnp

    from viploco.training.checkpoint import Checkpointer

    state = {"a": jnp.arange(3.0), "empty": jnp.zeros((4, 0)), "b": jnp.ones((2, 2))}
    with Checkpointer(tmp_path) as ck:
        ck.save(1, state)
        target = {"a": jnp.zeros(3), "empty": jnp.zeros((4, 0)), "b": jnp.zeros((2, 2))}
        out, step, _ = ck.restore_latest(target)
    assert step == 1 and out["empty"].shape == (4, 0)
    assert float(out["a"][2]) == 2.0 and float(out["b"].sum()) == 4.0
    # into an abstract target (what load_policy passes): the empty leaf comes back an array
    abstract = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), target)
    with Checkpointer(tmp_path) as ck:
        out, _, _ = ck.restore_latest(abstract)
    assert isinstance(out["empty"], jax.Array) and out["empty"].shape == (4, 0)
    assert float(out["b"].sum()) == 4.0


def test_atomic_open_replaces_whole_or_keeps_the_old_file(tmp_path):
    path = tmp_path / "trace.npz"
    path.write_bytes(b"old")
    # an error inside the block: the old bytes stay and no temporary file is left behind
    with pytest.raises(RuntimeError, match="mid-write"), atomic_open(path) as f:
        f.write(b"half")
        raise RuntimeError("mid-write")
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["trace.npz"]
    # a normal end: the new bytes replace the old ones; text keeps its line endings as given
    with atomic_open(path) as f:
        f.write(b"new")
    assert path.read_bytes() == b"new"
    atomic_write_text(tmp_path / "a.txt", "x\r\ny\n\u00e9")
    assert (tmp_path / "a.txt").read_bytes() == "x\r\ny\n\u00e9".encode()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "trace.npz"]
    # JSON: indented, a final newline, NaN kept (metric rows may hold it)
    atomic_write_json(tmp_path / "b.json", {"a": [1, float("nan")]})
    assert (tmp_path / "b.json").read_text() == '{\n  "a": [\n    1,\n    NaN\n  ]\n}\n'


def test_atomic_open_gives_the_usual_file_mode(tmp_path):
    # a new file: what open() would give (0666 less the umask), not mkstemp's 0600
    umask = os.umask(0o022)
    os.umask(umask)
    atomic_write_text(tmp_path / "new.json", "{}")
    assert (tmp_path / "new.json").stat().st_mode & 0o777 == 0o666 & ~umask
    # a replaced file keeps its mode
    old = tmp_path / "old.json"
    old.write_text("{}")
    old.chmod(0o640)
    atomic_write_text(old, "[]")
    assert old.stat().st_mode & 0o777 == 0o640 and old.read_text() == "[]"
