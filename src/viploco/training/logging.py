"""Metrics logging (``metrics.jsonl`` + TensorBoard scalars) and a terminal progress bar.

Use::

    with MetricsLogger(run_dir, per_type_labels=TERRAIN_NAMES) as log:
        for it in range(start, total):
            metrics = ...                       # dict of floats / jax arrays
            log.log(it, metrics)

Reduction of metric values (one line = one ``log`` call):

* Python/numpy/jax scalars -> ``float`` (integers and bools stay ``int``).
* Arrays whose name ends in ``_per_type`` -> a list of floats (one per terrain type, in the
  order of the array); in TensorBoard each entry is its own scalar
  ``<name>/<label>`` (labels from ``per_type_labels``, else the index).
* Any other array -> its mean (NaN propagates, so the NaN guard still sees it).
* Non-finite floats are written as JSON ``null`` (strict JSON); ``read_jsonl`` turns
  ``null`` back into ``nan``. TensorBoard receives the raw value.

Each JSON line is ``{"step": int, "wall_time": float (s since epoch), <metrics>...}``
and is flushed when written, so a crash loses at most the line being written.

TensorBoard files go to ``run_dir/tb``. The writer uses ``tensorboardX``'s event-file
writer, or ``tensorboard``'s if only that is installed (the GPU machine has tensorboard but
not tensorboardX); with neither, TensorBoard output is skipped with a warning and JSONL
logging works as usual.
"""

from __future__ import annotations

import json
import math
import sys
import time
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import ModuleType
from typing import IO, Any

import jax
import numpy as np
from tqdm import tqdm

from viploco.training.rundir import atomic_write_text

METRICS_NAME = "metrics.jsonl"
TB_DIR = "tb"
PER_TYPE_SUFFIX = "_per_type"
_RESERVED = ("step", "wall_time")


# ----------------------------------------------------------------------------- reduction

def reduce_metric(name: str, value: Any) -> float | int | list[float]:
    """One metric value as written to JSONL (see the module docstring). Non-finite floats
    are kept as ``nan``/``inf`` here; ``_json_value`` turns them into ``None``."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "biuf":
        raise TypeError(
            f"MetricsLogger: metric '{name}' is not numeric ({type(value).__name__}); "
            "log numbers/arrays only (put strings in the checkpoint's `extra`).")
    if name.endswith(PER_TYPE_SUFFIX) and arr.ndim >= 1:
        return [float(v) for v in arr.reshape(arr.shape[0], -1).mean(axis=1)]
    if arr.size == 0:
        return float("nan")
    if arr.ndim > 0:
        return float(arr.mean())
    if np.issubdtype(arr.dtype, np.bool_) or np.issubdtype(arr.dtype, np.integer):
        return int(arr)
    return float(arr)


def _json_value(v: float | list[float]) -> Any:
    if isinstance(v, list):
        return [_json_value(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def read_jsonl(path: Path | str, null_as_nan: bool = True) -> list[dict[str, Any]]:
    """All records of a ``metrics.jsonl`` file. ``null`` values (non-finite floats when
    written) become ``nan`` unless ``null_as_nan=False``. A truncated last line (a crash
    mid-write) is skipped with a warning; a malformed line elsewhere raises ``ValueError``."""
    path = Path(path)
    lines = path.read_text().splitlines()
    records = []
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as e:
            if i == len(lines) - 1:
                warnings.warn(f"{path}: skipping truncated last line {i + 1}.", stacklevel=2)
                break
            raise ValueError(f"{path}: line {i + 1} is not valid JSON ({e}).") from e
        if null_as_nan:
            rec = {k: _null_to_nan(v) for k, v in rec.items()}
        records.append(rec)
    return records


def _null_to_nan(v: Any) -> Any:
    if v is None:
        return float("nan")
    if isinstance(v, list):
        return [_null_to_nan(x) for x in v]
    return v


# ----------------------------------------------------------------------------- tensorboard

def _tb_modules() -> tuple[Any, ModuleType, ModuleType] | None:
    """(EventFileWriter class, event_pb2, summary_pb2) from tensorboardX or tensorboard."""
    try:
        from tensorboardX.event_file_writer import EventFileWriter
        from tensorboardX.proto import event_pb2, summary_pb2
        return EventFileWriter, event_pb2, summary_pb2
    except ImportError:
        pass
    try:
        from tensorboard.compat.proto import event_pb2, summary_pb2
        from tensorboard.summary.writer.event_file_writer import EventFileWriter
        return EventFileWriter, event_pb2, summary_pb2
    except ImportError:
        return None


class _ScalarWriter:
    """Scalar-only TensorBoard event writer over an ``EventFileWriter`` implementation."""

    def __init__(self, logdir: Path, modules: tuple[Any, ModuleType, ModuleType],
                 purge_step: int | None, flush_secs: int) -> None:
        writer_cls, self._event_pb2, self._summary_pb2 = modules
        logdir.mkdir(parents=True, exist_ok=True)
        self._writer = writer_cls(str(logdir), flush_secs=flush_secs)
        if purge_step is not None:
            # TensorBoard hides events with step >= purge_step from earlier files (the
            # mechanism SummaryWriter(purge_step=...) uses): a resumed run does not show
            # the crashed run's tail twice.
            ev = self._event_pb2
            self._writer.add_event(ev.Event(step=purge_step, file_version="brain.Event:2"))
            self._writer.add_event(ev.Event(
                step=purge_step, session_log=ev.SessionLog(status=ev.SessionLog.START)))

    def add_scalars(self, step: int, scalars: Mapping[str, float], wall_time: float) -> None:
        values = [self._summary_pb2.Summary.Value(tag=tag, simple_value=float(v))
                  for tag, v in scalars.items()]
        self._writer.add_event(self._event_pb2.Event(
            wall_time=wall_time, step=step, summary=self._summary_pb2.Summary(value=values)))

    def flush(self) -> None:
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()


# ----------------------------------------------------------------------------- logger

class MetricsLogger:
    """Appends one JSON line per ``log`` call to ``run_dir/metrics.jsonl`` and writes the
    same values as TensorBoard scalars under ``run_dir/tb``.

    ``resume_step``: when resuming from a checkpoint at that step, lines with a larger step
    (written by the interrupted run after its last checkpoint) are dropped from
    ``metrics.jsonl`` and hidden in TensorBoard, so the file has one line per step.
    ``per_type_labels``: names for the entries of ``*_per_type`` metrics in TensorBoard.
    """

    def __init__(self, run_dir: Path | str, tensorboard: bool = True,
                 resume_step: int | None = None,
                 per_type_labels: Sequence[str] | None = None,
                 flush_secs: int = 10) -> None:
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.path = self.run_dir / METRICS_NAME
        self.per_type_labels = list(per_type_labels) if per_type_labels is not None else None
        if resume_step is not None and self.path.exists():
            self._truncate_after(int(resume_step))
        self._file: IO[str] | None = open(self.path, "a")  # noqa: SIM115 - closed in close()
        self._tb: _ScalarWriter | None = None
        if tensorboard:
            modules = _tb_modules()
            if modules is None:
                warnings.warn("MetricsLogger: neither tensorboardX nor tensorboard is "
                              "installed; writing metrics.jsonl only (pip install "
                              "tensorboardX for TensorBoard files).", stacklevel=2)
            else:
                purge = None if resume_step is None else int(resume_step) + 1
                self._tb = _ScalarWriter(self.run_dir / TB_DIR, modules, purge, flush_secs)

    def _truncate_after(self, step: int) -> None:
        kept = []
        for line in self.path.read_text().splitlines():
            try:
                if json.loads(line)["step"] <= step:
                    kept.append(line)
            except (json.JSONDecodeError, KeyError, TypeError):
                continue  # a truncated line from the crash
        atomic_write_text(self.path, "".join(line + "\n" for line in kept))

    def log(self, step: int, metrics: Mapping[str, Any]) -> dict[str, Any]:
        """Write one record for ``step``; returns the record as written (before NaN ->
        null). Jax arrays are fetched from the device in one transfer."""
        if self._file is None:
            raise RuntimeError("MetricsLogger.log called after close().")
        for key in _RESERVED:
            if key in metrics:
                raise ValueError(f"MetricsLogger: '{key}' is reserved; rename that metric.")
        host = jax.device_get(dict(metrics))
        reduced = {name: reduce_metric(name, v) for name, v in host.items()}
        wall_time = time.time()
        record = {"step": int(step), "wall_time": wall_time, **reduced}
        line = json.dumps({k: _json_value(v) for k, v in record.items()}, allow_nan=False)
        self._file.write(line + "\n")
        self._file.flush()
        if self._tb is not None:
            self._tb.add_scalars(int(step), self._scalars(reduced), wall_time)
        return record

    def _scalars(self, reduced: Mapping[str, float | int | list[float]]) -> dict[str, float]:
        out: dict[str, float] = {}
        for name, v in reduced.items():
            if isinstance(v, list):
                labels = self.per_type_labels
                for i, x in enumerate(v):
                    label = labels[i] if labels is not None and i < len(labels) else str(i)
                    out[f"{name}/{label}"] = x
            else:
                out[name] = float(v)
        return out

    def flush(self) -> None:
        if self._file is not None:
            self._file.flush()
        if self._tb is not None:
            self._tb.flush()

    def close(self) -> None:
        """Flush and close both outputs (idempotent)."""
        if self._file is not None:
            self._file.close()
            self._file = None
        if self._tb is not None:
            self._tb.close()
            self._tb = None

    def __enter__(self) -> MetricsLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ----------------------------------------------------------------------------- progress

class ProgressBar:
    """tqdm bar over training iterations: ``it/total [elapsed<ETA]`` plus env steps/s,
    mean return and mean terrain level.

    Refreshes at most every 0.5 s on a terminal and every 30 s otherwise (log files get a
    line now and then instead of a stream of carriage returns); output goes to stderr.
    """

    def __init__(self, total_iterations: int, start: int = 0, *, file: IO[str] | None = None,
                 disable: bool = False) -> None:
        file = sys.stderr if file is None else file
        tty = hasattr(file, "isatty") and file.isatty()
        self._bar = tqdm(total=total_iterations, initial=start, unit="it", file=file,
                         mininterval=0.5 if tty else 30.0, dynamic_ncols=tty,
                         smoothing=0.1, desc="train", disable=disable)
        self._done = start

    def update(self, iteration: int, steps_per_s: float, mean_return: float,
               mean_level: float) -> None:
        """``iteration``: 0-based index of the iteration that just finished (the bar shows
        ``iteration + 1`` done)."""
        self._bar.set_postfix_str(
            f"sps={_si(steps_per_s)} ret={mean_return:.3g} lvl={mean_level:.2f}", refresh=False)
        self._bar.update(iteration + 1 - self._done)
        self._done = iteration + 1

    @property
    def n(self) -> int:
        """Iterations done so far (``start`` plus the updates)."""
        return self._done

    def write(self, message: str) -> None:
        """Print a line without breaking the bar."""
        self._bar.write(message, file=self._bar.fp)

    def close(self) -> None:
        self._bar.close()

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _si(x: float) -> str:
    """3 significant digits with k/M suffix: 123456 -> '123k'."""
    if not math.isfinite(x):
        return str(x)
    for div, suffix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(x) >= div:
            return f"{x / div:.3g}{suffix}"
    return f"{x:.3g}"
