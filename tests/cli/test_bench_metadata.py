"""viploco.bench.common.run_metadata: every benchmark record names the XLA flags of its
process (a GPU setting such as deterministic kernels changes timings: session 38 measured
the training iteration 0.450 s by default and 0.764 s with them, on one H100)."""

from viploco.bench.common import run_metadata


def test_records_name_the_processs_xla_flags(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_gpu_deterministic_ops=true")
    assert run_metadata()["XLA_FLAGS"] == "--xla_gpu_deterministic_ops=true"
    monkeypatch.delenv("XLA_FLAGS")
    assert run_metadata()["XLA_FLAGS"] == ""
