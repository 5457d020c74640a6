"""A fast, block-wise writer for all-numeric CSV tables (the trajectory, 1.5 M rows an hour).

pandas' ``to_csv`` with a ``float_format`` formats value by value in Python (≈ 18 µs a row of 14
floats). Here a block of rows becomes text without a Python object per value: for ``%.9g`` (the
trajectory's format) the nine significant digits and the decimal exponent of every value are
found with numpy (a value whose tenth digit is too close to a half to round it safely in binary,
or whose exponent is out of the exact powers of ten, is formatted by Python's own ``%.8e``), and
the characters are laid out in fixed slots, padded, and the padding dropped (≈ 1.7 µs a row of 14,
half the time of the ``%`` of a repeated row template that other formats use). Either way the text
is what ``%`` gives: ``,`` between values, ``\\n`` after each row. Non-finite values are written as
pandas writes them (NaN as an empty field), through pandas, block by block.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ._atomic import atomic_path

BLOCK_ROWS = 8192
"""Rows formatted at a time (memory: one block of text, not the table)."""
OUTPUT_DIGITS = 9
"""Significant digits of the numbers strokelab's CSV outputs hold: ``FLOAT_FORMAT``, the format the
compiled path below is written for."""
FLOAT_FORMAT = f"%.{OUTPUT_DIGITS}g"

_P10 = 10.0 ** np.arange(23)
"""The powers of ten that are exact in float64."""
_FOUR = np.stack([np.arange(10000) // 10 ** (3 - j) % 10 for j in range(4)], axis=1).astype(np.uint8)
_ZEROS4 = np.cumprod(_FOUR[:, ::-1] == 0, axis=1).sum(axis=1)
"""Trailing zeros of the four digits of 0..9999 (4 for 0)."""
_DIGITS4 = (_FOUR + ord("0")).view(np.uint32).ravel()
"""The four ASCII digits of 0..9999, one uint32 each."""
_STRIPPED4 = np.where(np.arange(4) < 4 - _ZEROS4[:, None], _FOUR + ord("0"), 0).astype(np.uint8).view(np.uint32).ravel()
"""The same with trailing zeros as padding (NUL)."""
_SLOTS = 24
"""Character slots of one value: sign, ``0.000`` of a fixed value below 1e-1, nine digits with a
slot after each of the first eight for the decimal point, separator (exponent form: its own)."""
_PAD, _MINUS, _PLUS, _DOT, _ZERO, _E = 0, ord("-"), ord("+"), ord("."), ord("0"), ord("e")


def format_rows(block: np.ndarray, float_format: str = FLOAT_FORMAT) -> str:
    """CSV text of a 2-D float block ``(n, m)``, one line per row, as pandas would write it."""
    return _rows_bytes(block, float_format).decode("ascii")


def _rows_bytes(block: np.ndarray, float_format: str) -> bytes:
    """:func:`format_rows`'s text as ASCII bytes (what the writer puts in the file)."""
    n, m = block.shape
    if n == 0:
        return b""
    if not np.isfinite(block).all():
        return pd.DataFrame(block).to_csv(header=False, index=False, float_format=float_format,
                                          lineterminator="\n").encode("ascii")
    if float_format == FLOAT_FORMAT:
        return _g9_text(block)
    row = ",".join([float_format] * m) + "\n"
    return ((row * n) % tuple(block.ravel().tolist())).encode("ascii")


def _significand(a: np.ndarray) -> tuple:
    """``(m, X)``: ``a`` (N,) ≥ 0 rounded to nine significant digits ``m · 10^(X-8)``, ``m`` in
    [1e8, 1e9) (0 for 0), int64, as ``%.8e`` rounds it."""
    nz = a > 0
    with np.errstate(all="ignore"):
        X = np.where(nz, np.floor(np.log10(a)), 0.0).astype(np.int64)
        for _ in range(3):          # log10 may be one off near a power of ten; so may the rounding
            k = 8 - X
            s = a * _P10[np.clip(k, 0, 22)] / _P10[np.clip(-k, 0, 22)]      # one rounding: ≤ 1.2e-7
            m = np.rint(s)
            up, down = m >= 1e9, (m < 1e8) & nz
            if not (up.any() or down.any()):
                break
            X = X + up - down
        unsure = ~(np.abs(s - np.floor(s) - 0.5) >= 1e-6) | (np.abs(k) > 22) | up | down
        m = np.where(unsure, 0.0, m).astype(np.int64)
    for i in np.flatnonzero(unsure & nz):
        text = "%.8e" % a[i]
        m[i], X[i] = int(text[0] + text[2:10]), int(text[11:])
    return m, X


def _g9_text(block: np.ndarray) -> bytes:
    """``%.9g`` CSV text (bytes) of a finite 2-D block ``(n, m)``."""
    n, cols = block.shape
    x = np.ascontiguousarray(block, float).ravel()
    m, X = _significand(np.abs(x))
    hi, lo = np.divmod(m, 10000)
    first, middle = np.divmod(hi, 10000)
    k = 9 - np.where(lo != 0, _ZEROS4[lo], 4 + np.where(middle != 0, _ZEROS4[middle], 4))   # digits kept
    packed = np.empty((len(x), 3), np.uint32)
    packed[:, 1] = np.where(lo != 0, _DIGITS4[middle], _STRIPPED4[middle])
    packed[:, 2] = _STRIPPED4[lo]
    digits = packed.view(np.uint8)[:, 3:12]
    digits[:, 0] = _ZERO + first
    fixed = (X >= -4) & (X < 9)                   # %g: positional notation, else exponent form
    cut = np.flatnonzero(fixed & (k < X + 1))     # integer-part zeros stay (100, not 1)
    if cut.size:
        d = digits[cut]
        digits[cut] = np.where((np.arange(9) <= X[cut, None]) & (d == _PAD), _ZERO, d)
    out = np.empty((len(x), _SLOTS), np.uint8)
    out[:, 0] = np.where(np.signbit(x), _MINUS, _PAD)
    below = fixed & (X < 0)                       # 0.000ddd
    out[:, 1] = np.where(below, _ZERO, _PAD)
    out[:, 2] = np.where(below, _DOT, _PAD)
    for slot, exponent in ((3, -2), (4, -3), (5, -4)):
        out[:, slot] = np.where(below & (X <= exponent), _ZERO, _PAD)
    out[:, 6:23:2] = digits
    out[:, 7:22:2] = _PAD
    dot = np.flatnonzero(fixed & (X >= 0) & (k > X + 1))
    out.reshape(-1)[dot * _SLOTS + 7 + 2 * X[dot]] = _DOT
    sep = np.full(cols, ord(","), np.uint8)
    sep[-1] = ord("\n")
    out[:, -1] = np.tile(sep, n)
    e = np.flatnonzero(~fixed)
    if e.size:
        out[e] = _exponent_form(out[e], digits[e], X[e], k[e])
    return out.tobytes().translate(None, b"\0")


def _exponent_form(slots: np.ndarray, digits: np.ndarray, X: np.ndarray, k: np.ndarray) -> np.ndarray:
    """The slots (E, 24) of values in ``%g``'s exponent form ``d.dddde±XX``, sign and separator kept."""
    form = np.full_like(slots, _PAD)
    form[:, 0], form[:, -1] = slots[:, 0], slots[:, -1]
    form[:, 1] = digits[:, 0]
    form[:, 2] = np.where(k > 1, _DOT, _PAD)
    form[:, 3:11] = digits[:, 1:]
    form[:, 11] = _E
    form[:, 12] = np.where(X < 0, _MINUS, _PLUS)
    a = np.abs(X)
    form[:, 13] = np.where(a >= 100, _ZERO + a // 100, _PAD)
    form[:, 14] = _ZERO + a // 10 % 10
    form[:, 15] = _ZERO + a % 10
    return form


def write_numeric_csv(path: str | Path, columns: list, arrays: list, float_format: str = FLOAT_FORMAT,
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
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write((",".join(columns) + "\n").encode("utf-8"))
        for i in range(0, n, block):
            f.write(_rows_bytes(np.hstack([a[i:i + block] for a in arrays]), float_format))
    return Path(path)
