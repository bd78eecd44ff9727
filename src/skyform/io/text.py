"""Numbers as text for big files, made by numpy, not by a Python loop over the numbers.

A table is built as one byte matrix: each column's characters right-aligned in a fixed width,
padded with NUL bytes; the NUL bytes are dropped when the matrix is flattened, so every number
comes out at its own length (``12.5`` at three decimals is ``12.500``, ``-0.0004`` is
``0.000``: a zero is never negative).
"""

from __future__ import annotations

import numpy as np

PAD = 0  # the padding byte, dropped by :func:`join_rows`


_LUT = np.array([list(f"{k:03d}".encode()) for k in range(1000)], dtype=np.uint8)  # (1000, 3)


def _zero_padded(m: np.ndarray, width: int) -> np.ndarray:
    """(N, width) ASCII digits of the non-negative integers ``m``, with leading zeros."""
    groups = -(-width // 3)
    out = np.empty((m.size, 3 * groups), dtype=np.uint8)
    rest = m.copy()
    for g in range(groups - 1, -1, -1):  # three digits at a time, from a table
        rest, r = np.divmod(rest, 1000)
        out[:, 3 * g : 3 * g + 3] = _LUT[r]
    return out[:, 3 * groups - width :]


def _digits(m: np.ndarray, width: int) -> np.ndarray:
    """(N, width) ASCII digits of the non-negative integers ``m`` (N,), right-aligned,
    leading zeros as PAD (a zero is "0")."""
    m = np.asarray(m, dtype=np.int64)
    out = _zero_padded(m, width)
    count = np.maximum(1, np.searchsorted(10 ** np.arange(1, 19, dtype=np.int64), m, "right") + 1)
    out[np.arange(width)[None, :] < (width - count)[:, None]] = PAD
    return out


def fixed(x, decimals: int) -> np.ndarray:
    """(N, W) bytes of ``x`` (N,) with ``decimals`` digits after the point (rounded half to
    even at the last digit; no point when ``decimals`` is 0), right-aligned, PAD-padded."""
    x = np.asarray(x, dtype=np.float64).ravel()
    if not np.isfinite(x).all():
        raise ValueError("only finite numbers can be written as text")
    scale = 10**decimals
    m = np.rint(np.abs(x) * scale).astype(np.int64)
    neg = (x < 0) & (m > 0)
    ip, fp = np.divmod(m, scale)
    top = int(ip.max()) if ip.size else 0
    width = max(1, len(str(top)))
    cols = [np.full((x.size, 1), PAD, dtype=np.uint8), _digits(ip, width)]
    if decimals > 0:
        frac = _zero_padded(fp, decimals)
        cols += [np.full((x.size, 1), ord("."), dtype=np.uint8), frac]
    out = np.concatenate(cols, axis=1)
    if neg.any():  # the minus sign just before the first digit
        first = np.argmax(out[:, 1 : width + 1] != PAD, axis=1)  # column of it, 0-based
        r = np.nonzero(neg)[0]
        out[r, first[r]] = ord("-")
    return out


def integers(values) -> np.ndarray:
    """(N, W) bytes of non-negative integers, right-aligned, PAD-padded."""
    v = np.asarray(values, dtype=np.int64).ravel()
    if v.size and v.min() < 0:
        raise ValueError("integers() writes non-negative integers")
    top = int(v.max()) if v.size else 0
    return _digits(v, max(1, len(str(top))))


def constant(text: str, rows: int) -> np.ndarray:
    """(rows, len) bytes of the same ASCII ``text`` in every row."""
    b = np.frombuffer(text.encode("ascii"), dtype=np.uint8)
    return np.broadcast_to(b, (rows, b.size))


def strings(values) -> np.ndarray:
    """(N, W) bytes of strings (UTF-8), left-aligned, PAD-padded (a NUL in one is refused)."""
    enc = [str(v).encode("utf-8") for v in values]
    if any(b"\0" in b for b in enc):
        raise ValueError("a string written as text may not hold a NUL character")
    width = max([1, *(len(b) for b in enc)])
    return np.asarray(enc, dtype=f"S{width}").view(np.uint8).reshape(len(enc), width)


def join_rows(columns: list[np.ndarray]) -> np.ndarray:
    """The columns (each (N, w)) side by side, as one byte matrix (N, sum w)."""
    return np.concatenate([np.asarray(c, dtype=np.uint8) for c in columns], axis=1)


def to_bytes(matrix: np.ndarray) -> bytes:
    """The matrix's rows one after the other without the padding."""
    flat = np.ascontiguousarray(matrix).ravel()
    return flat[flat != PAD].tobytes()
