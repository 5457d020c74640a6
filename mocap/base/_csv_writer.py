"""A fast, block-wise writer for all-numeric CSV tables (the trajectory, 1.5 M rows an hour).

pandas' ``to_csv`` with a ``float_format`` formats value by value in Python (≈ 18 µs a row of 14
floats); here a block of rows is formatted by one ``%`` of a repeated row template (≈ 3 µs a row),
which gives the same text: ``%.9g`` per value, ``,`` between, ``\\n`` after each row. Non-finite
values are written as pandas writes them (NaN as an empty field), through pandas, block by block.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ._atomic import atomic_path

BLOCK_ROWS = 8192
"""Rows formatted at a time (memory: one block of text, not the table)."""


def format_rows(block: np.ndarray, float_format: str = "%.9g") -> str:
    """CSV text of a 2-D float block ``(n, m)``, one line per row, as pandas would write it."""
    n, m = block.shape
    if n == 0:
        return ""
    if not np.isfinite(block).all():
        return pd.DataFrame(block).to_csv(header=False, index=False, float_format=float_format,
                                          lineterminator="\n")
    row = ",".join([float_format] * m) + "\n"
    return (row * n) % tuple(block.ravel().tolist())


def write_numeric_csv(path: str | Path, columns: list, arrays: list, float_format: str = "%.9g",
                      block: int = BLOCK_ROWS) -> Path:
    """Write columns of numbers to ``path`` atomically, ``block`` rows at a time.

    Parameters
    ----------
    columns : list of str
        The header, one name per output column.
    arrays : list of ndarray
        ``(N,)`` or ``(N, k)`` arrays whose columns, side by side, are the output columns.
    """
    arrays = [np.asarray(a, float).reshape(len(a), -1) for a in arrays]
    if sum(a.shape[1] for a in arrays) != len(columns):
        raise ValueError(f"{len(columns)} column names for {sum(a.shape[1] for a in arrays)} columns")
    n = len(arrays[0]) if arrays else 0
    with atomic_path(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as f:
        f.write(",".join(columns) + "\n")
        for i in range(0, n, block):
            f.write(format_rows(np.hstack([a[i:i + block] for a in arrays]), float_format))
    return Path(path)
