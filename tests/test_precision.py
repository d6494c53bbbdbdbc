"""viploco.precision: what each matmul precision means per backend."""

from viploco.precision import MatmulPrecision, dot_algorithm


def test_dot_algorithm_per_backend():
    assert dot_algorithm(MatmulPrecision.BF16, "gpu") == "BF16_BF16_F32"
    assert dot_algorithm(MatmulPrecision.BF16, "cpu") is None   # XLA:CPU lacks it for some dots
    assert dot_algorithm(MatmulPrecision.F32, "cpu") == "F32_F32_F32"
    assert dot_algorithm(MatmulPrecision.DEFAULT, "gpu") is None
