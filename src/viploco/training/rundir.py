"""Run directories: one folder per training run holding the resolved config and its outputs.

Layout written by the training pieces::

    <out>/config.json      resolved experiment config (this module)
    <out>/checkpoints/     orbax checkpoints, one folder per step (checkpoint.py)
    <out>/metrics.jsonl    one JSON line per logged iteration (logging.py)
    <out>/tb/              TensorBoard event files (logging.py)

Use::

    run_dir = prepare_run_dir(out, config_dict, resume=args.resume,
                              allowed_to_differ={"train.iterations", "out", "resume"})

A new run refuses a non-empty folder. A resumed run compares the new config with the saved
one key by key (dotted paths) and refuses to continue when anything outside
``allowed_to_differ`` changed: a different robot, network size or observation layout would
make the checkpoint meaningless or unloadable. On refusal nothing is written.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import stat
import tempfile
from collections.abc import Collection, Iterator, Mapping
from pathlib import Path
from typing import Any, BinaryIO

CONFIG_NAME = "config.json"
_MISSING = "(absent)"


class RunDirError(RuntimeError):
    """The output folder cannot be used as asked (new run into a non-empty folder, or
    resume of a folder that holds no run)."""


class ResumeMismatchError(RuntimeError):
    """Resuming with a config that differs from the saved one in keys that matter."""

    def __init__(self, run_dir: Path, differences: list[str]) -> None:
        self.run_dir = run_dir
        self.differences = differences
        lines = "\n  ".join(differences)
        if all(d.split(": ", 1)[1].startswith(_MISSING + " ->") for d in differences):
            # only keys the saved config lacks: the run was saved by an older viploco
            fix = ("These keys did not exist when the run was saved: it comes from an older "
                   "viploco, whose env/trainer behaved differently, so it cannot continue "
                   "exactly. Fix: start a new --out with this version (or resume with the "
                   "version that wrote the run).")
        else:
            fix = ("Fix: drop the flags that change these keys (viploco-train --resume DIR "
                   "alone continues with the saved config), or start a new --out.")
        super().__init__(
            f"Cannot resume {run_dir}: the config differs from the saved "
            f"{run_dir / CONFIG_NAME} in {len(differences)} key(s) (old -> new):\n  {lines}\n"
            + fix
        )


def flatten_config(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten nested mappings into ``{"a.b.c": value}``.

    Lists/tuples are leaf values (compared whole); an empty mapping is kept as the value
    ``{}`` so that its presence still counts.
    """
    flat: dict[str, Any] = {}
    for key, value in d.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            flat.update(flatten_config(value, prefix=f"{dotted}."))
        else:
            flat[dotted] = dict(value) if isinstance(value, Mapping) else value
    return flat


def _is_allowed(key: str, allowed: Collection[str]) -> bool:
    """``key`` is allowed if it equals an allowed key or lies below one (``"train"`` allows
    ``"train.iterations"``)."""
    return any(key == a or key.startswith(a + ".") for a in allowed)


def _same(a: Any, b: Any) -> bool:
    """Equal config values; NaN equals NaN and ``True`` does not equal ``1``."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b and isinstance(a, bool) == isinstance(b, bool)


def config_diff(old: Mapping[str, Any], new: Mapping[str, Any],
                allowed: Collection[str] = (),
                added: Mapping[str, Any] | None = None) -> list[str]:
    """Keys (dotted paths, sorted) whose values differ between ``old`` and ``new``, formatted
    ``"key: old -> new"``, ignoring keys in (or below) ``allowed``. A key present on one
    side only shows ``(absent)`` on the other. ``added`` maps keys introduced after a run
    may have been saved to the value that behaves as the code did before them: a key absent
    from ``old`` whose new value is that one counts as unchanged. Empty list = compatible."""
    f_old, f_new = flatten_config(old), flatten_config(new)
    added = added or {}
    out = []
    for key in sorted(set(f_old) | set(f_new)):
        if _is_allowed(key, allowed):
            continue
        a, b = f_old.get(key, _MISSING), f_new.get(key, _MISSING)
        if key not in f_old and key in added and key in f_new and _same(added[key], b):
            continue
        if key not in f_old or key not in f_new or not _same(a, b):
            out.append(f"{key}: {_show(a)} -> {_show(b)}")
    return out


def _show(v: Any) -> str:
    return v if v == _MISSING else json.dumps(v)


def _normalise(config_dict: Mapping[str, Any]) -> dict[str, Any]:
    """JSON round trip (tuples become lists) so a fresh config compares equal to a loaded
    one. Raises ``TypeError`` naming the problem if the dict is not JSON-serialisable."""
    try:
        text = json.dumps(config_dict, sort_keys=False)
    except TypeError as e:
        raise TypeError(
            f"prepare_run_dir: config_dict is not JSON-serialisable ({e}); convert it with "
            "dataclasses.asdict and turn paths/enums into strings first."
        ) from e
    return json.loads(text)


def _new_file_mode() -> int:
    """The mode ``open(path, "w")`` gives a new file: 0o666 less the process umask."""
    try:  # Linux: read the umask without changing it (os.umask would, for every thread)
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return 0o666 & ~int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


@contextlib.contextmanager
def atomic_open(path: Path) -> Iterator[BinaryIO]:
    """Open ``path`` for writing bytes so that readers see either the old or the new file,
    never a partial one: the bytes go to a temporary file in the same folder, which is
    fsynced and moved over ``path`` with ``os.replace`` when the block ends normally. An
    exception inside the block removes the temporary file and leaves ``path`` untouched.
    The file gets the mode of the one it replaces, or a new file's usual mode.

    Use::

        with atomic_open(out / "trace.npz") as f:
            np.savez(f, **arrays)
    """
    path = Path(path)
    # mkstemp creates the file 0600; give it the mode the replaced file had, or else the
    # one a plain open() would (0666 less the umask), so results stay readable as usual
    mode = stat.S_IMODE(path.stat().st_mode) if path.exists() else _new_file_mode()
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, mode)
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (:func:`atomic_open`). UTF-8, and the text's
    line endings as given (no newline translation)."""
    with atomic_open(path) as f:
        f.write(text.encode("utf-8"))


def atomic_write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON plus a final newline to ``path`` atomically
    (:func:`atomic_write_text`). NaN/Inf are written as JSON's ``NaN``/``Infinity`` (Python's
    reader takes them back), since metric rows may hold them."""
    atomic_write_text(path, json.dumps(obj, indent=2, allow_nan=True) + "\n")


def load_config(run_dir: Path) -> dict[str, Any]:
    """The config saved in ``run_dir/config.json``."""
    path = Path(run_dir) / CONFIG_NAME
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise RunDirError(
            f"{run_dir} holds no {CONFIG_NAME}, so there is no run to resume there. "
            "Fix: drop --resume to start a new run, or point --out at an existing run."
        ) from None
    except json.JSONDecodeError as e:
        raise RunDirError(
            f"{path} is not valid JSON ({e}); the run cannot be resumed safely. "
            "Fix: restore the file by hand or start a new --out."
        ) from e


def prepare_run_dir(out: Path, config_dict: Mapping[str, Any], resume: bool,
                    allowed_to_differ: Collection[str] = (),
                    added_keys: Mapping[str, Any] | None = None) -> Path:
    """Create (new run) or validate (resume) the run folder and return its absolute path.

    New run (``resume=False``): ``out`` must not exist or be empty; it is created and
    ``config.json`` is written atomically.
    Resume: ``out/config.json`` must exist and match ``config_dict`` on every key not in
    ``allowed_to_differ`` (dotted paths; a key also allows everything below it), a key
    the saved config lacks counting as unchanged when ``added_keys`` gives it the value it
    has now (see :func:`config_diff`). On a
    mismatch ``ResumeMismatchError`` lists the keys and nothing is written. When only
    allowed keys differ, the old file is kept as ``config.resume-<k>.json`` and
    ``config.json`` is replaced by the new config (the file always describes the latest
    segment of the run).
    """
    out = Path(out).expanduser().resolve()
    new = _normalise(config_dict)
    if not resume:
        if out.exists() and (not out.is_dir() or any(out.iterdir())):
            raise RunDirError(
                f"Output folder {out} already exists and is not empty. "
                "Fix: pass --resume to continue that run, or choose another --out."
            )
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_json(out / CONFIG_NAME, new)
        return out

    if not out.is_dir():
        raise RunDirError(
            f"--resume given but {out} does not exist. "
            "Fix: drop --resume to start a new run, or point --out at an existing run."
        )
    old = load_config(out)
    differences = config_diff(old, new, allowed_to_differ, added_keys)
    if differences:
        raise ResumeMismatchError(out, differences)
    if old != new:
        k = 1
        while (out / f"config.resume-{k}.json").exists():
            k += 1
        atomic_write_json(out / f"config.resume-{k}.json", old)
        atomic_write_json(out / CONFIG_NAME, new)
    return out
