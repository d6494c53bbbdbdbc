"""Test-wide settings: a persistent JAX compilation cache (MJX steps take tens of seconds
to compile on CPU) and CPU-sized defaults."""

import os

import jax

_cache = os.environ.get("JAX_COMPILATION_CACHE_DIR",
                        os.path.join(os.path.expanduser("~"), ".cache", "viploco-jax"))
jax.config.update("jax_compilation_cache_dir", _cache)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


import pytest  # noqa: E402


@pytest.fixture(scope="session")
def smoke_run(tmp_path_factory):
    """A 3-iteration `viploco-train --preset smoke` run folder (Go1, mixed terrain)."""
    from viploco.cli.train import main

    out = tmp_path_factory.mktemp("smoke") / "run"
    main(["--preset", "smoke", "--out", str(out), "--iterations", "3"])
    return out
