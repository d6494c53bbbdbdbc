"""Timing helpers shared by the benchmarks."""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import statistics
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax

from viploco.training.rundir import atomic_write_json


def device_name() -> str:
    d = jax.devices()[0]
    return f"{d.platform}:{getattr(d, 'device_kind', d.platform)}"


def peak_device_memory_bytes() -> int | None:
    """Peak memory in use on this process's first local device so far [bytes]; None where
    the backend keeps no statistics (CPU)."""
    return (jax.local_devices()[0].memory_stats() or {}).get("peak_bytes_in_use")


def time_call(fn: Callable[[], Any], repeats: int) -> tuple[float, float]:
    """(compile+first-run seconds, median seconds of ``repeats`` further runs); blocks on results.
    Benchmarks time ``fn(*args)`` as ``time_call(lambda: fn(*args), repeats)``."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return first, statistics.median(times)


def run_metadata() -> dict[str, Any]:
    """When, with what, and under which XLA flags (per process: a GPU setting such as
    ``--xla_gpu_deterministic_ops=true`` changes timings, so every record names it)."""
    return {
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "jax": jax.__version__,
        "python": platform.python_version(),
        "num_devices": jax.device_count(),
        "XLA_FLAGS": os.environ.get("XLA_FLAGS", ""),
    }


def print_table(rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> None:
    widths = [max(len(c), *(len(_fmt(r.get(c))) for r in rows)) for c in columns]
    print("  ".join(c.ljust(w) for c, w in zip(columns, widths)))
    for r in rows:
        print("  ".join(_fmt(r.get(c)).ljust(w) for c, w in zip(columns, widths)), flush=True)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:,.3f}" if abs(v) < 100 else f"{v:,.0f}"
    return str(v)


def write_json(rows: Sequence[dict[str, Any]], out: Path | None, meta: dict[str, Any]) -> None:
    if out is None:
        return
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out, {"meta": meta, "rows": list(rows)})
    print(f"wrote {out}")


def check_choices(ap: argparse.ArgumentParser, text: str, choices: Sequence[str],
                  option: str) -> list[str]:
    """The comma-separated names of ``option`` (e.g. ``--variants``), each one of
    ``choices``; otherwise ``ap.error`` (exit 2) naming the unknown ones and the choices."""
    names = text.split(",")
    unknown = [n for n in names if n not in choices]
    if unknown:
        ap.error(f"{option}: unknown {unknown}; choose from {list(choices)}")
    return names
