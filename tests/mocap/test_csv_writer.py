"""The numpy ``%.9g`` formatting of :func:`mocap.base.write_numeric_csv` gives Python's text exactly."""
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import given, settings, strategies as st

from mocap.base import write_numeric_csv


def _written(block, folder) -> str:
    path = write_numeric_csv(Path(folder) / "x.csv", [f"c{j}" for j in range(block.shape[1])], [block])
    return path.read_text().split("\n", 1)[1]


def _python(block) -> str:
    row = ",".join(["%.9g"] * block.shape[1]) + "\n"
    return (row * block.shape[0]) % tuple(block.ravel().tolist())


def test_g9_near_halves_powers_of_ten_and_extremes(tmp_path):
    rng = np.random.default_rng(3)
    tenth_digit_5 = (rng.integers(10 ** 8, 10 ** 9, 4000) * 10 + 5) * 10.0 ** rng.integers(-14, 6, 4000) / 1e9
    edges = np.array([0.0, -0.0, 1e8, 1e9, 999999999.5, 99999999.95, 1e-4, 1e-5, 9.999999995e-5, 100.0, 12.0,
                      1e22, 1e23, 1e-22, 1e-23, 5e-324, 1.7e308, 0.30000000000000004, 1.0000000005, 99.99999995])
    bits = rng.integers(0, 2 ** 63, 4000, dtype=np.int64).view(np.float64)
    for values in (tenth_digit_5, np.concatenate([edges, -edges]), bits[np.isfinite(bits)][:3996],
                   rng.standard_normal(4000) * 10.0 ** rng.integers(-12, 12, 4000)):
        block = values.reshape(-1, 4)
        assert _written(block, tmp_path) == _python(block)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=12))
def test_g9_any_finite_values(values):
    block = np.array(values).reshape(-1, 1)
    with tempfile.TemporaryDirectory() as folder:
        assert _written(block, folder) == _python(block)
