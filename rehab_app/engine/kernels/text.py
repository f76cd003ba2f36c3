"""Sample rows as CSV text, compiled: Python's ``"%.9g" % x`` costs about 0.25 µs a number,
more than a whole simulated step.

Each number is written with nine significant digits in ``%g`` style (fixed notation for
exponents −4 to 8, scientific otherwise, trailing zeros dropped), so the text matches
``"%.9g" % x`` except that the ninth digit may differ by one where the exact value lies
within about 1e-7 of a rounding tie; reading a number back gives the value to within one
unit of its ninth digit. NaN and infinities are written ``nan``, ``inf``, ``-inf``.
"""

from __future__ import annotations

import math

import numpy as np

from rehab_app.engine.jit import kernel

DIGITS = 9
MAX_CHARS = 16
"""Longest number written: sign, nine digits, point, ``e-308``."""

_EXP_MIN, _EXP_MAX = -330, 310
_POW10 = np.array([10.0**k for k in range(0, 23)])  # exact powers of ten
_POW10_ALL = np.array([float(f"1e{k}") for k in range(_EXP_MIN, _EXP_MAX)])
_LOG10_2 = 0.30102999566398120
_COMMA, _NEWLINE, _POINT, _MINUS, _PLUS, _ZERO = 44, 10, 46, 45, 43, 48


@kernel
def _put(out: np.ndarray, pos: int, text: bytes) -> int:
    for b in text:
        out[pos] = b
        pos += 1
    return pos


@kernel
def _scale(x: float, shift: int) -> float:
    """``x·10^shift``, exact in the power where possible (correctly rounded result)."""
    if 0 <= shift <= 22:
        return x * _POW10[shift]
    if -22 <= shift < 0:
        return x / _POW10[-shift]
    if shift > 300:  # subnormal x: two steps, 10^shift itself would overflow
        return (x * 1e300) * _POW10_ALL[shift - 300 - _EXP_MIN]
    if shift > 0:
        return x * _POW10_ALL[shift - _EXP_MIN]
    return x / _POW10_ALL[-shift - _EXP_MIN]


@kernel
def _digits(x: float) -> tuple[np.uint64, int]:
    """``(m, e)`` with ``x ≈ m·10^(e−8)``, ``10⁸ ≤ m < 10⁹`` (``x`` finite and positive)."""
    e = math.floor((math.frexp(x)[1] - 1) * _LOG10_2)  # within one of log10(x)
    m = np.uint64(0)
    for _ in range(3):
        m = np.uint64(round(_scale(x, DIGITS - 1 - e)))
        if m >= 1_000_000_000:
            e += 1
        elif m < 100_000_000:
            e -= 1
        else:
            break
    return m, e


@kernel
def _write_uint(out: np.ndarray, pos: int, m: np.uint64, width: int) -> int:
    """The ``width`` last decimal digits of ``m`` (zero-padded) at ``out[pos:]``."""
    ten = np.uint64(10)
    for k in range(pos + width - 1, pos - 1, -1):
        q = m // ten
        out[k] = _ZERO + np.uint8(m - q * ten)
        m = q
    return pos + width


@kernel
def write_number(out: np.ndarray, pos: int, x: float) -> int:
    """Write ``x`` at ``out[pos:]`` (see the module docstring); returns the new position."""
    if x != x:
        return _put(out, pos, b"nan")
    if x == math.inf:
        return _put(out, pos, b"inf")
    if x == -math.inf:
        return _put(out, pos, b"-inf")
    if x < 0.0 or (x == 0.0 and math.copysign(1.0, x) < 0.0):
        out[pos] = _MINUS
        pos += 1
        x = -x
    if x == 0.0:
        out[pos] = _ZERO
        return pos + 1
    m, e = _digits(x)
    ten = np.uint64(10)
    n = DIGITS  # significant digits left once trailing zeros are dropped
    while n > 1 and m % ten == 0:
        m //= ten
        n -= 1
    if 0 <= e < DIGITS:  # fixed notation, integer part of e + 1 digits
        if n <= e + 1:
            pos = _write_uint(out, pos, m, n)
            for _ in range(e + 1 - n):
                out[pos] = _ZERO
                pos += 1
            return pos
        split = np.uint64(_POW10[n - e - 1])
        head = m // split
        pos = _write_uint(out, pos, head, e + 1)
        out[pos] = _POINT
        return _write_uint(out, pos + 1, m - head * split, n - e - 1)
    if -4 <= e < 0:  # fixed notation, 0.000ddd
        out[pos] = _ZERO
        out[pos + 1] = _POINT
        pos += 2
        for _ in range(-e - 1):
            out[pos] = _ZERO
            pos += 1
        return _write_uint(out, pos, m, n)
    split = np.uint64(_POW10[n - 1])  # scientific: d.ddde±XX
    head = m // split
    out[pos] = _ZERO + np.uint8(head)
    pos += 1
    if n > 1:
        out[pos] = _POINT
        pos = _write_uint(out, pos + 1, m - head * split, n - 1)
    out[pos] = 101  # e
    out[pos + 1] = _MINUS if e < 0 else _PLUS
    pos += 2
    exponent = abs(e)
    return _write_uint(out, pos, np.uint64(exponent), 3 if exponent >= 100 else 2)


@kernel
def format_rows(rows: np.ndarray) -> np.ndarray:
    """``rows`` (shape ``(k, width)``) as CSV lines, UTF-8 bytes (a ``uint8`` array)."""
    n, width = rows.shape
    out = np.empty(n * width * (MAX_CHARS + 1), dtype=np.uint8)
    pos = 0
    for r in range(n):
        for c in range(width):
            pos = write_number(out, pos, rows[r, c])
            out[pos] = _COMMA if c < width - 1 else _NEWLINE
            pos += 1
    return out[:pos]
