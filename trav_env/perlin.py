"""Compiled 2-D Perlin "improved" noise, bitwise equal to :func:`noise.pnoise2`.

A numba re-expression of ``noise2``/``py_noise2`` in ``_perlin.c`` of the PyPI
package ``noise`` (Casey Duncan): Ken Perlin's permutation table, the 16
gradients ``GRAD3[h & 15][:2]`` (``(+-1, +-1)``, ``(+-1, 0)``, ``(0, +-1)``), the
quintic fade ``6t^5 - 15t^4 + 10t^3``, lattice wrapping by ``fmodf`` at
``repeat * freq``, the ``base`` offset added to the wrapped lattice indices, and
the fBm loop ``total += noise2(x f, y f, rx f, ry f, base) * a`` normalised by
the summed amplitudes. Every operation is done in float32 in the C code's order,
so values are *bitwise* equal to the package's (not merely close).

All coordinates are in *noise input units* (one lattice cell per unit at the
first octave); gradients are per noise input unit.

Kernels (``numba.njit``; callable from Python and from other numba code):

* :func:`pnoise2_at` - one value.
* :func:`pnoise2_value_and_gradient_at` - value and exact analytic gradient.
* :func:`pnoise2_grid` - a tensor grid ``out[i, j] = pnoise2(xs[i], ys[j])``.
* :func:`pnoise2_points` - scattered points.
* :func:`pnoise2_gradient_bound`, :func:`pnoise2_hessian_bound` - rigorous
  Lipschitz constants of the value and of the gradient.

Behaviour of the C code that is reproduced on purpose:

* Arguments are converted to C ``float`` (``x``, ``y``, ``persistence``,
  ``lacunarity``, ``repeatx``, ``repeaty``) and ``int`` (``octaves``, ``base``) first,
  so inputs are quantised to float32 (spacing ``<= 2^-23 |x|``, 6.1e-5 at 1000), and
  so is ``x * freq`` in each octave: high octaves at large coordinates are coarse.
* Lattice indices are ``(int)floorf(fmodf(x, repeat))``; the C ``(int)`` cast of an
  out-of-range float (``|x freq| >= 2^31``, NaN) gives ``INT_MIN`` as on x86-64.
* ``base`` is added *after* ``& 255`` and indexes the 512-entry table directly, so
  only ``0 <= base <= 256`` is well defined in C (256 is not the same as 0).
  Other bases read the constant tables stored next to ``PERM`` in the extension
  (undefined behaviour in C); for ``-256 <= base <= 705`` those neighbours are the
  ``SIMPLEX``, ``GRAD4`` and ``GRAD3`` tables of ``_noise.h`` (layout of the
  installed build, checked by the tests), which :data:`_TABLE` reproduces. Beyond
  that range the package reads unrelated memory (or crashes); the kernels raise
  ``ValueError`` there.
* With ``octaves == 1`` the C code returns the single-octave value without the
  ``0 + n`` of the loop (matters only for the sign of a zero).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "BASE_MAX",
    "BASE_MIN",
    "pnoise2_at",
    "pnoise2_gradient_bound",
    "pnoise2_grid",
    "pnoise2_hessian_bound",
    "pnoise2_points",
    "pnoise2_smooth",
    "pnoise2_smooth_grid",
    "pnoise2_value_and_gradient_at",
]

# ---------------------------------------------------------------------------
# constant tables of _noise.h

# Ken Perlin's permutation; the C table PERM is this sequence twice (512 bytes)
_PERM256 = (
    151, 160, 137, 91, 90, 15, 131, 13, 201, 95, 96, 53, 194, 233, 7, 225, 140, 36, 103, 30, 69,
    142, 8, 99, 37, 240, 21, 10, 23, 190, 6, 148, 247, 120, 234, 75, 0, 26, 197, 62, 94, 252,
    219, 203, 117, 35, 11, 32, 57, 177, 33, 88, 237, 149, 56, 87, 174, 20, 125, 136, 171, 168,
    68, 175, 74, 165, 71, 134, 139, 48, 27, 166, 77, 146, 158, 231, 83, 111, 229, 122, 60, 211,
    133, 230, 220, 105, 92, 41, 55, 46, 245, 40, 244, 102, 143, 54, 65, 25, 63, 161, 1, 216, 80,
    73, 209, 76, 132, 187, 208, 89, 18, 169, 200, 196, 135, 130, 116, 188, 159, 86, 164, 100,
    109, 198, 173, 186, 3, 64, 52, 217, 226, 250, 124, 123, 5, 202, 38, 147, 118, 126, 255, 82,
    85, 212, 207, 206, 59, 227, 47, 16, 58, 17, 182, 189, 28, 42, 223, 183, 170, 213, 119, 248,
    152, 2, 44, 154, 163, 70, 221, 153, 101, 155, 167, 43, 172, 9, 129, 22, 39, 253, 19, 98,
    108, 110, 79, 113, 224, 232, 178, 185, 112, 104, 218, 246, 97, 228, 251, 34, 242, 193, 238,
    210, 144, 12, 191, 179, 162, 241, 81, 51, 145, 235, 249, 14, 239, 107, 49, 192, 214, 31,
    181, 199, 106, 157, 184, 84, 204, 176, 115, 121, 50, 45, 127, 4, 150, 254, 138, 236, 205,
    93, 222, 114, 67, 29, 24, 72, 243, 141, 128, 195, 78, 66, 215, 61, 156, 180,
)  # fmt: skip

# GRAD3 (pnoise2 uses the first two columns of rows h = hash & 15)
_GRAD3 = (
    (1, 1, 0), (-1, 1, 0), (1, -1, 0), (-1, -1, 0),
    (1, 0, 1), (-1, 0, 1), (1, 0, -1), (-1, 0, -1),
    (0, 1, 1), (0, -1, 1), (0, 1, -1), (0, -1, -1),
    (1, 0, -1), (-1, 0, -1), (0, -1, 1), (0, 1, 1),
)  # fmt: skip

# SIMPLEX and GRAD4, only needed to reproduce what bases outside 0..256 read
_SIMPLEX_ROWS = (
    (0, 1, 2, 3), (0, 1, 3, 2), (0, 0, 0, 0), (0, 2, 3, 1), (0, 0, 0, 0), (0, 0, 0, 0),
    (0, 0, 0, 0), (1, 2, 3, 0), (0, 2, 1, 3), (0, 0, 0, 0), (0, 3, 1, 2), (0, 3, 2, 1),
    (0, 0, 0, 0), (0, 0, 0, 0), (0, 0, 0, 0), (1, 3, 2, 0), (0, 0, 0, 0), (0, 0, 0, 0),
    (0, 0, 0, 0), (0, 0, 0, 0), (0, 0, 0, 0), (0, 0, 0, 0), (0, 0, 0, 0), (0, 0, 0, 0),
    (1, 2, 0, 3), (0, 0, 0, 0), (1, 3, 0, 2), (0, 0, 0, 0), (0, 0, 0, 0), (0, 0, 0, 0),
    (2, 3, 0, 1), (2, 3, 1, 0), (1, 0, 2, 3), (1, 0, 3, 2), (0, 0, 0, 0), (0, 0, 0, 0),
    (0, 0, 0, 0), (2, 0, 3, 1), (0, 0, 0, 0), (2, 1, 3, 0), (0, 0, 0, 0), (0, 0, 0, 0),
    (0, 0, 0, 0), (0, 0, 0, 0), (0, 0, 0, 0), (0, 0, 0, 0), (0, 0, 0, 0), (0, 0, 0, 0),
    (2, 0, 1, 3), (0, 0, 0, 0), (0, 0, 0, 0), (0, 0, 0, 0), (3, 0, 1, 2), (3, 0, 2, 1),
    (0, 0, 0, 0), (3, 1, 2, 0), (2, 1, 0, 3), (0, 0, 0, 0), (0, 0, 0, 0), (0, 0, 0, 0),
    (3, 1, 0, 2), (0, 0, 0, 0), (3, 2, 0, 1), (3, 2, 1, 0),
)  # fmt: skip


_GRAD4 = (
    (0, 1, 1, 1), (0, 1, 1, -1), (0, 1, -1, 1), (0, 1, -1, -1),
    (0, -1, 1, 1), (0, -1, 1, -1), (0, -1, -1, 1), (0, -1, -1, -1),
    (1, 0, 1, 1), (1, 0, 1, -1), (1, 0, -1, 1), (1, 0, -1, -1),
    (-1, 0, 1, 1), (-1, 0, 1, -1), (-1, 0, -1, 1), (-1, 0, -1, -1),
    (1, 1, 0, 1), (1, 1, 0, -1), (1, -1, 0, 1), (1, -1, 0, -1),
    (-1, 1, 0, 1), (-1, 1, 0, -1), (-1, -1, 0, 1), (-1, -1, 0, -1),
    (1, 1, 1, 0), (1, 1, -1, 0), (1, -1, 1, 0), (1, -1, -1, 0),
    (-1, 1, 1, 0), (-1, 1, -1, 0), (-1, -1, 1, 0), (-1, -1, -1, 0),
)  # fmt: skip


def _build_table() -> NDArray[np.uint8]:
    """The bytes the C code can index: SIMPLEX | PERM | PERM | GRAD4 | GRAD3 (1472 bytes)."""
    perm = np.array(_PERM256 + _PERM256, dtype=np.uint8)
    simplex = np.array(_SIMPLEX_ROWS, dtype=np.uint8).ravel()
    grad4 = np.array(_GRAD4, dtype="<f4").view(np.uint8).ravel()
    grad3 = np.array(_GRAD3, dtype="<f4").view(np.uint8).ravel()
    return np.ascontiguousarray(np.concatenate([simplex, perm, grad4, grad3]))


#: byte table: ``_TABLE[_OFF + k]`` is what the C code's ``PERM[k]`` reads, for
#: ``-256 <= k < 960``.
_TABLE = _build_table()
_OFF = 256
#: range of ``base`` reproduced (the C code reads ``PERM[base .. base + 510]``)
BASE_MIN = -_OFF
BASE_MAX = _TABLE.shape[0] - _OFF - 511
_GX = np.array([g[0] for g in _GRAD3], dtype=np.float32)
_GY = np.array([g[1] for g in _GRAD3], dtype=np.float32)

_INT_MIN = -2147483648

# ---------------------------------------------------------------------------
# float32 building blocks (the C code's operations, in its order)


@numba.njit(cache=True)
def _c_int(v: float) -> int:
    """C ``(int)`` cast of a float on x86-64 (cvttss2si): truncation, ``INT_MIN`` out of range."""
    if v >= -2147483648.0 and v < 2147483648.0:
        return np.int64(v)
    return _INT_MIN


@numba.njit(cache=True)
def _check_args(octaves: int, base: int) -> None:
    if octaves < 1:
        raise ValueError("Expected octaves value > 0")
    if base < BASE_MIN or base > BASE_MAX:
        raise ValueError("base outside -256..705 (noise reads outside its tables there)")


@numba.njit(cache=True)
def _fmod32(x: np.float32, r: np.float32) -> np.float32:
    """C ``fmodf(x, r)``, exactly, without the library call.

    ``|x| < |r|`` (the usual case) returns ``x``. Otherwise the remainder is found
    by binary long division: ``|x|`` minus ``|r| 2^k`` for decreasing ``k``, each
    subtraction exact (Sterbenz). A plain ``np.fmod`` behind a branch gets
    speculated by LLVM, i.e. called for every point.
    """
    ax = abs(x)
    ar = abs(r)
    if ax < ar:
        return x
    if not (ax < np.float32(np.inf)) or not (ar > np.float32(0.0)):
        return np.float32(np.nan)  # x infinite or NaN, r NaN or zero
    d = ar
    while d + d <= ax:
        d = d + d
    while d >= ar:
        if ax >= d:
            ax = ax - d
        d = d * np.float32(0.5)
    return -ax if x < np.float32(0.0) else ax


@numba.njit(cache=True)
def _fmod64(x: float, r: float) -> float:
    """C ``fmod(x, r)`` for float64, exactly, as :func:`_fmod32`."""
    ax = abs(x)
    ar = abs(r)
    if ax < ar:
        return x
    if not (ax < np.inf) or not (ar > 0.0):
        return np.nan
    d = ar
    while d + d <= ax:
        d = d + d
    while d >= ar:
        if ax >= d:
            ax = ax - d
        d = d * 0.5
    return -ax if x < 0.0 else ax


@numba.njit(cache=True)
def _lattice32(x: np.float32, r: np.float32, base: int) -> tuple[int, int]:
    """Table indices ``(i & 255) + base`` and ``(ii & 255) + base`` of a float32 coordinate."""
    i = _c_int(np.floor(_fmod32(x, r)))
    ii = _c_int(_fmod32(np.float32(i + 1), r))
    return (i & 255) + base, (ii & 255) + base


@numba.njit(cache=True)
def _hashes(i0: int, i1: int, j0: int, j1: int) -> tuple[int, int, int, int]:
    """Gradient numbers ``PERM[PERM[PERM[i] + j]] & 15`` of the corners 00, 10, 01, 11."""
    a = np.int64(_TABLE[_OFF + i0])
    b = np.int64(_TABLE[_OFF + i1])
    h00 = np.int64(_TABLE[_OFF + np.int64(_TABLE[_OFF + a + j0])]) & 15
    h10 = np.int64(_TABLE[_OFF + np.int64(_TABLE[_OFF + b + j0])]) & 15
    h01 = np.int64(_TABLE[_OFF + np.int64(_TABLE[_OFF + a + j1])]) & 15
    h11 = np.int64(_TABLE[_OFF + np.int64(_TABLE[_OFF + b + j1])]) & 15
    return h00, h10, h01, h11


@numba.njit(cache=True)
def _fade32(t: np.float32) -> np.float32:
    return t * t * t * (t * (t * np.float32(6.0) - np.float32(15.0)) + np.float32(10.0))


@numba.njit(cache=True)
def _noise2_32(x: np.float32, y: np.float32, rx: np.float32, ry: np.float32, base: int):
    """C ``noise2``: one octave, float32 in and out."""
    i0, i1 = _lattice32(x, rx, base)
    j0, j1 = _lattice32(y, ry, base)
    h00, h10, h01, h11 = _hashes(i0, i1, j0, j1)
    u = x - np.floor(x)
    v = y - np.floor(y)
    one = np.float32(1.0)
    um = u - one
    vm = v - one
    fu = _fade32(u)
    fv = _fade32(v)
    d00 = u * _GX[h00] + v * _GY[h00]
    d10 = um * _GX[h10] + v * _GY[h10]
    d01 = u * _GX[h01] + vm * _GY[h01]
    d11 = um * _GX[h11] + vm * _GY[h11]
    lo = d00 + fu * (d10 - d00)
    hi = d01 + fu * (d11 - d01)
    return lo + fv * (hi - lo)


@numba.njit(cache=True, error_model="numpy")
def _pnoise2_32(
    x: np.float32,
    y: np.float32,
    octaves: int,
    persistence: np.float32,
    lacunarity: np.float32,
    rx: np.float32,
    ry: np.float32,
    base: int,
):
    """C ``py_noise2`` after argument parsing (float32 arguments, float32 result)."""
    if octaves == 1:
        return _noise2_32(x, y, rx, ry, base)
    freq = np.float32(1.0)
    amp = np.float32(1.0)
    total = np.float32(0.0)
    norm = np.float32(0.0)
    for _ in range(octaves):
        total += _noise2_32(x * freq, y * freq, rx * freq, ry * freq, base) * amp
        norm += amp
        freq *= lacunarity
        amp *= persistence
    return total / norm


@numba.njit(cache=True)
def _f32(v: float) -> np.float32:
    """C ``float`` argument conversion (through double, as ``PyArg_Parse`` ``"f"``)."""
    return np.float32(np.float64(v))


# ---------------------------------------------------------------------------
# public kernels


@numba.njit(cache=True, error_model="numpy")
def pnoise2_at(
    x: float,
    y: float,
    octaves: int = 1,
    persistence: float = 0.5,
    lacunarity: float = 2.0,
    repeatx: float = 1024.0,
    repeaty: float = 1024.0,
    base: int = 0,
) -> float:
    """``noise.pnoise2(x, y, octaves, persistence, lacunarity, repeatx, repeaty, base)``.

    ``x, y`` in noise input units; returns the package's float32 result as a float,
    bitwise equal. ``octaves >= 1`` and ``-256 <= base <= 705`` (else ``ValueError``).
    """
    _check_args(octaves, base)
    return np.float64(
        _pnoise2_32(
            _f32(x),
            _f32(y),
            octaves,
            _f32(persistence),
            _f32(lacunarity),
            _f32(repeatx),
            _f32(repeaty),
            base,
        )
    )


@numba.njit(cache=True, inline="always")
def _cell_terms(
    u: float, v: float, h00: int, h10: int, h01: int, h11: int
) -> tuple[float, float, float]:
    """One octave in one lattice cell, in float64: ``(n, dn/du, dn/dv)`` at the fractions
    ``(u, v)`` from the corner hashes (the quintic fade, the corner gradients' dot
    products, and their bilinear blend)."""
    s = u * u * u * (u * (u * 6.0 - 15.0) + 10.0)
    t = v * v * v * (v * (v * 6.0 - 15.0) + 10.0)
    ds = 30.0 * u * u * (u - 1.0) * (u - 1.0)
    dt = 30.0 * v * v * (v - 1.0) * (v - 1.0)
    gx00, gy00 = np.float64(_GX[h00]), np.float64(_GY[h00])
    gx10, gy10 = np.float64(_GX[h10]), np.float64(_GY[h10])
    gx01, gy01 = np.float64(_GX[h01]), np.float64(_GY[h01])
    gx11, gy11 = np.float64(_GX[h11]), np.float64(_GY[h11])
    d00 = gx00 * u + gy00 * v
    d10 = gx10 * (u - 1.0) + gy10 * v
    d01 = gx01 * u + gy01 * (v - 1.0)
    d11 = gx11 * (u - 1.0) + gy11 * (v - 1.0)
    lo = d00 + s * (d10 - d00)
    hi = d01 + s * (d11 - d01)
    lo_u = gx00 + s * (gx10 - gx00) + ds * (d10 - d00)
    hi_u = gx01 + s * (gx11 - gx01) + ds * (d11 - d01)
    lo_v = gy00 + s * (gy10 - gy00)
    hi_v = gy01 + s * (gy11 - gy01)
    return (
        lo + t * (hi - lo),
        lo_u + t * (hi_u - lo_u),
        lo_v + t * (hi_v - lo_v) + dt * (hi - lo),
    )


@numba.njit(cache=True)
def _lattice64(x: float, r: float, base: int) -> tuple[int, int]:
    i = _c_int(np.floor(_fmod64(x, r)))
    ii = _c_int(_fmod64(np.float64(i + 1), r))
    return (i & 255) + base, (ii & 255) + base


@numba.njit(cache=True)
def _noise2_vg64(x: float, y: float, rx: float, ry: float, base: int) -> tuple[float, float, float]:
    """One octave in float64 at a float64 point: ``(n, dn/dx, dn/dy)``, same cells and gradients."""
    i0, i1 = _lattice64(x, rx, base)
    j0, j1 = _lattice64(y, ry, base)
    h00, h10, h01, h11 = _hashes(i0, i1, j0, j1)
    u = x - np.floor(x)
    v = y - np.floor(y)
    return _cell_terms(u, v, h00, h10, h01, h11)


@numba.njit(cache=True, error_model="numpy")
def _pnoise2_vg64(
    x: float,
    y: float,
    octaves: int,
    persistence: float,
    lacunarity: float,
    repeatx: float,
    repeaty: float,
    base: int,
) -> tuple[float, float, float]:
    """``(P, dP/dx, dP/dy)`` in float64 at the float64 point ``(x, y)``.

    ``P(x, y) = sum_k a_k n_k(f_k x, f_k y) / M``: the function ``pnoise2``
    evaluates in float32, with its float32 amplitudes ``a_k``, frequencies ``f_k``,
    periods ``repeat * f_k`` and normaliser ``M = sum_k a_k`` taken as exact
    constants and everything else done in float64. ``pnoise2`` differs from ``P``
    by its float32 roundings: of the arithmetic (~1e-7) and of the inputs and the
    products ``x f_k`` (about ``2^-24 (|x| + |y|)`` times the gradient bound).
    """
    _check_args(octaves, base)
    p32 = _f32(persistence)
    l32 = _f32(lacunarity)
    rx32 = _f32(repeatx)
    ry32 = _f32(repeaty)
    xd = np.float64(x)
    yd = np.float64(y)
    freq = np.float32(1.0)
    amp = np.float32(1.0)
    norm = np.float32(0.0)
    val = 0.0
    gx = 0.0
    gy = 0.0
    for _ in range(octaves):
        f = np.float64(freq)
        a = np.float64(amp)
        n, nu, nv = _noise2_vg64(
            xd * f, yd * f, np.float64(rx32 * freq), np.float64(ry32 * freq), base
        )
        val += a * n
        gx += a * f * nu
        gy += a * f * nv
        norm += amp
        freq *= l32
        amp *= p32
    m = np.float64(norm)
    return val / m, gx / m, gy / m


@numba.njit(cache=True, error_model="numpy")
def pnoise2_smooth(
    x: float,
    y: float,
    octaves: int,
    persistence: float,
    lacunarity: float,
    repeat: float,
    base: int,
) -> tuple[float, float, float]:
    """``(P, dP/dx, dP/dy)`` of the smooth function ``pnoise2`` evaluates, in float64.

    The function of :func:`_pnoise2_vg64` (``pnoise2`` is its float32 rounding: they
    differ by about 1e-7), fast: where ``|x|, |y| < repeat - 1`` no octave's lattice
    wraps, so the lattice index is ``floor`` and ``& 255`` alone, without ``fmod``; other
    points take :func:`_pnoise2_vg64`. ``repeat`` is both axes'. This is the terrain the
    environments' physics drives on (tens of evaluations per control period).
    """
    if not (abs(x) < repeat - 1.0 and abs(y) < repeat - 1.0):
        return _pnoise2_vg64(x, y, octaves, persistence, lacunarity, repeat, repeat, base)
    _check_args(octaves, base)
    p32 = _f32(persistence)
    l32 = _f32(lacunarity)
    freq = np.float32(1.0)
    amp = np.float32(1.0)
    norm = np.float32(0.0)
    val = 0.0
    gx = 0.0
    gy = 0.0
    for _ in range(octaves):
        f = np.float64(freq)
        a = np.float64(amp)
        xf = x * f
        yf = y * f
        fx = np.floor(xf)
        fy = np.floor(yf)
        i = np.int64(fx)
        j = np.int64(fy)
        u = xf - fx
        v = yf - fy
        h00, h10, h01, h11 = _hashes(
            (i & 255) + base, ((i + 1) & 255) + base, (j & 255) + base, ((j + 1) & 255) + base
        )
        n, n_u, n_v = _cell_terms(u, v, h00, h10, h01, h11)
        val += a * n
        gx += a * f * n_u
        gy += a * f * n_v
        norm += amp
        freq *= l32
        amp *= p32
    m = np.float64(norm)
    return val / m, gx / m, gy / m


@numba.njit(cache=True)
def _axis_cells(
    coords: NDArray[np.float64],
    f: float,
    cell: NDArray[np.int64],
    frac: NDArray[np.float64],
    fade: NDArray[np.float64],
    runs: NDArray[np.int64],
) -> int:
    """One octave on one sorted axis: each node's lattice cell, fraction and fade, and the
    runs of nodes in the same cell (``runs[r]`` the first node of run ``r``); the count."""
    count = 0
    last = np.int64(-(2**62))
    for i in range(coords.shape[0]):
        xf = coords[i] * f
        fx = np.floor(xf)
        k = np.int64(fx)
        u = xf - fx
        cell[i], frac[i] = k, u
        fade[i] = u * u * u * (u * (u * 6.0 - 15.0) + 10.0)
        if k != last:
            runs[count] = i
            count += 1
            last = k
    runs[count] = coords.shape[0]
    return count


@numba.njit(cache=True, error_model="numpy")
def pnoise2_smooth_grid(
    xs: NDArray[np.float64],
    ys: NDArray[np.float64],
    octaves: int,
    persistence: float,
    lacunarity: float,
    repeat: float,
    base: int,
    out: NDArray[np.float64],
) -> None:
    """``out[i, j] = pnoise2_smooth(xs[i], ys[j], ...)[0]`` on a tensor grid of increasing
    axes: per octave and axis, the lattice cells, fractions and fades once, and the corner
    gradients once per pair of cells.

    The same arithmetic as :func:`pnoise2_smooth`, node by node, so the two agree to the
    last bit (a map and its terrain are one function). Unsorted axes, or points where a
    lattice may wrap, take :func:`pnoise2_smooth` node by node.
    """
    nx, ny = xs.shape[0], ys.shape[0]
    out[:, :] = 0.0
    if nx == 0 or ny == 0:
        return
    reach = max(np.abs(xs).max(), np.abs(ys).max())
    increasing = np.all(np.diff(xs) > 0.0) and np.all(np.diff(ys) > 0.0)
    if not (reach < repeat - 1.0 and increasing):
        for i in range(nx):
            for j in range(ny):
                out[i, j] = pnoise2_smooth(
                    xs[i], ys[j], octaves, persistence, lacunarity, repeat, base
                )[0]
        return
    _check_args(octaves, base)
    p32 = _f32(persistence)
    l32 = _f32(lacunarity)
    freq = np.float32(1.0)
    amp = np.float32(1.0)
    norm = np.float32(0.0)
    cx, ux, sx, rx = np.empty(nx, np.int64), np.empty(nx), np.empty(nx), np.empty(nx + 1, np.int64)
    cy, vy, ty, ry = np.empty(ny, np.int64), np.empty(ny), np.empty(ny), np.empty(ny + 1, np.int64)
    vm = np.empty(ny)
    # the corner gradients (x and y of corners 00, 10, 01, 11) at each y node, for one x run
    g = np.empty((8, ny))
    gx00, gy00, gx10, gy10, gx01, gy01, gx11, gy11 = g[0], g[1], g[2], g[3], g[4], g[5], g[6], g[7]
    for _ in range(octaves):
        f = np.float64(freq)
        a = np.float64(amp)
        nrx = _axis_cells(xs, f, cx, ux, sx, rx)
        nry = _axis_cells(ys, f, cy, vy, ty, ry)
        for j in range(ny):
            vm[j] = vy[j] - 1.0
        for r in range(nrx):
            k = cx[rx[r]]
            i0, i1 = (k & 255) + base, ((k + 1) & 255) + base
            for q in range(nry):
                m = cy[ry[q]]
                h00, h10, h01, h11 = _hashes(i0, i1, (m & 255) + base, ((m + 1) & 255) + base)
                for j in range(ry[q], ry[q + 1]):
                    gx00[j], gy00[j] = _GX[h00], _GY[h00]
                    gx10[j], gy10[j] = _GX[h10], _GY[h10]
                    gx01[j], gy01[j] = _GX[h01], _GY[h01]
                    gx11[j], gy11[j] = _GX[h11], _GY[h11]
            # a long branch-free loop over y for each x node of the run (vectorised)
            for i in range(rx[r], rx[r + 1]):
                u, s = ux[i], sx[i]
                um = u - 1.0
                row = out[i]
                for j in range(ny):
                    v, w, t = vy[j], vm[j], ty[j]
                    d00 = gx00[j] * u + gy00[j] * v
                    d10 = gx10[j] * um + gy10[j] * v
                    d01 = gx01[j] * u + gy01[j] * w
                    d11 = gx11[j] * um + gy11[j] * w
                    lo = d00 + s * (d10 - d00)
                    hi = d01 + s * (d11 - d01)
                    row[j] += a * (lo + t * (hi - lo))
        norm += amp
        freq *= l32
        amp *= p32
    out /= np.float64(norm)


@numba.njit(cache=True, error_model="numpy")
def pnoise2_value_and_gradient_at(
    x: float,
    y: float,
    octaves: int = 1,
    persistence: float = 0.5,
    lacunarity: float = 2.0,
    repeatx: float = 1024.0,
    repeaty: float = 1024.0,
    base: int = 0,
) -> tuple[float, float, float]:
    """``(pnoise2(x, y, ...), d/dx, d/dy)``: value (bitwise as :func:`pnoise2_at`) and gradient.

    The gradient (per noise input unit) is the exact derivative, evaluated in
    float64 at the unrounded ``(x, y)``, of the smooth function ``P`` that the C
    code evaluates in float32: ``P(x, y) = sum_k a_k n_k(f_k x, f_k y) / sum_k a_k``
    with the float32 amplitudes ``a_k`` and frequencies ``f_k`` of its octave loop,
    and the same lattice cells and gradients. It is continuous wherever ``P`` is
    (see :func:`pnoise2_gradient_bound`).
    """
    _check_args(octaves, base)
    value = _pnoise2_32(
        _f32(x),
        _f32(y),
        octaves,
        _f32(persistence),
        _f32(lacunarity),
        _f32(repeatx),
        _f32(repeaty),
        base,
    )
    _, gx, gy = _pnoise2_vg64(x, y, octaves, persistence, lacunarity, repeatx, repeaty, base)
    return np.float64(value), gx, gy


@numba.njit(cache=True)
def _axis_octave(
    c32: NDArray[np.float32],
    freq: np.float32,
    rep: np.float32,
    base: int,
    lat0: NDArray[np.int64],
    lat1: NDArray[np.int64],
    start: NDArray[np.int64],
    frac: NDArray[np.float32],
    frac_m1: NDArray[np.float32],
    fade: NDArray[np.float32],
) -> int:
    """Per-axis data of one octave; returns the number of runs.

    Fills the lattice table indices ``lat0, lat1``, the fraction, fraction - 1 and
    fade weight of each coordinate, and cuts the axis into runs of consecutive
    points with equal lattice indices: run ``r`` is ``start[r] <= k < start[r + 1]``.
    """
    one = np.float32(1.0)
    n = c32.shape[0]
    for k in range(n):
        c = c32[k] * freq
        t = c - np.floor(c)
        frac[k] = t
        frac_m1[k] = t - one
        fade[k] = _fade32(t)
    # kept out of the loop above on purpose: the run count is loop-carried, so this
    # loop stays scalar and _fmod's library call is only made when it is needed
    nrun = 0
    for k in range(n):
        i0, i1 = _lattice32(c32[k] * freq, rep, base)
        lat0[k] = i0
        lat1[k] = i1
        if nrun == 0 or i0 != lat0[k - 1] or i1 != lat1[k - 1]:
            start[nrun] = k
            nrun += 1
    start[nrun] = n
    return nrun


@numba.njit(cache=True, error_model="numpy")
def pnoise2_grid(
    xs: NDArray[np.float64],
    ys: NDArray[np.float64],
    octaves: int,
    persistence: float,
    lacunarity: float,
    repeatx: float,
    repeaty: float,
    base: int,
    out: NDArray[np.float64],
) -> None:
    """Fill ``out[i, j] = pnoise2(xs[i], ys[j], ...)`` (bitwise as :func:`pnoise2_at`).

    ``xs`` shape ``(nx,)``, ``ys`` shape ``(ny,)``, ``out`` shape ``(nx, ny)`` float64,
    all in noise input units. Per octave, the lattice indices, fractions and fade
    weights are computed once per axis, and each axis is cut into runs of points
    in the same lattice cell. For each run of ``xs`` the corner gradients are
    looked up once per run of ``ys`` and spread into rows over ``ys``; every
    ``xs[i]`` of the run is then one branch-free, vectorised float32 loop over
    ``ys`` doing exactly the C code's operations. Fastest for sorted axes (any
    order is correct).
    """
    _check_args(octaves, base)
    nx = xs.shape[0]
    ny = ys.shape[0]
    if out.shape[0] != nx or out.shape[1] != ny:
        raise ValueError("out must have shape (len(xs), len(ys))")
    p32 = _f32(persistence)
    l32 = _f32(lacunarity)
    rx32 = _f32(repeatx)
    ry32 = _f32(repeaty)
    x32 = np.empty(nx, np.float32)
    for i in range(nx):
        x32[i] = _f32(xs[i])
    # rows padded to a multiple of 8 floats (repeating the last y): no scalar loop tails
    nyp = (ny + 7) // 8 * 8
    y32 = np.empty(nyp, np.float32)
    for j in range(nyp):
        y32[j] = _f32(ys[min(j, ny - 1)]) if ny > 0 else np.float32(0.0)
    xi0 = np.empty(nx, np.int64)
    xi1 = np.empty(nx, np.int64)
    xu = np.empty(nx, np.float32)
    xum = np.empty(nx, np.float32)
    xf = np.empty(nx, np.float32)
    xstart = np.empty(nx + 1, np.int64)
    yj0 = np.empty(nyp, np.int64)
    yj1 = np.empty(nyp, np.int64)
    yv = np.empty(nyp, np.float32)
    yvm = np.empty(nyp, np.float32)
    yf = np.empty(nyp, np.float32)
    ystart = np.empty(nyp + 1, np.int64)
    # along ys, for the current x cell: corner gradients' x components gx.. and the
    # y terms vy.. = (v - b) * gy of grad2
    g = np.empty((8, nyp), np.float32)
    gx00, gx10, gx01, gx11 = g[0], g[1], g[2], g[3]
    vy00, vy10, vy01, vy11 = g[4], g[5], g[6], g[7]
    # octaves == 1: the C code returns noise2 itself; -0 + n == n for every n (also -0)
    total = np.full((nx, nyp), np.float32(-0.0) if octaves == 1 else np.float32(0.0))
    freq = np.float32(1.0)
    amp = np.float32(1.0)
    norm = np.float32(0.0)
    for _ in range(octaves):
        nxrun = _axis_octave(x32, freq, rx32 * freq, base, xi0, xi1, xstart, xu, xum, xf)
        nyrun = _axis_octave(y32, freq, ry32 * freq, base, yj0, yj1, ystart, yv, yvm, yf)
        for xr in range(nxrun):
            i_first = xstart[xr]
            a = np.int64(_TABLE[_OFF + xi0[i_first]])
            b = np.int64(_TABLE[_OFF + xi1[i_first]])
            for yr in range(nyrun):
                j0 = yj0[ystart[yr]]
                j1 = yj1[ystart[yr]]
                h00 = np.int64(_TABLE[_OFF + np.int64(_TABLE[_OFF + a + j0])]) & 15
                h10 = np.int64(_TABLE[_OFF + np.int64(_TABLE[_OFF + b + j0])]) & 15
                h01 = np.int64(_TABLE[_OFF + np.int64(_TABLE[_OFF + a + j1])]) & 15
                h11 = np.int64(_TABLE[_OFF + np.int64(_TABLE[_OFF + b + j1])]) & 15
                c00 = _GX[h00]
                c10 = _GX[h10]
                c01 = _GX[h01]
                c11 = _GX[h11]
                e00 = _GY[h00]
                e10 = _GY[h10]
                e01 = _GY[h01]
                e11 = _GY[h11]
                for j in range(ystart[yr], ystart[yr + 1]):
                    gx00[j] = c00
                    gx10[j] = c10
                    gx01[j] = c01
                    gx11[j] = c11
                    # y parts of grad2, v * gy: exact (gy in {-1, 0, 1})
                    vy00[j] = yv[j] * e00
                    vy10[j] = yv[j] * e10
                    vy01[j] = yvm[j] * e01
                    vy11[j] = yvm[j] * e11
            for i in range(i_first, xstart[xr + 1]):
                u = xu[i]
                um = xum[i]
                fu = xf[i]
                for j in range(nyp):
                    # grad2: products by 0 / +-1 are exact, the sum rounds as in C
                    d00 = u * gx00[j] + vy00[j]
                    d10 = um * gx10[j] + vy10[j]
                    d01 = u * gx01[j] + vy01[j]
                    d11 = um * gx11[j] + vy11[j]
                    lo = d00 + fu * (d10 - d00)
                    hi = d01 + fu * (d11 - d01)
                    total[i, j] = total[i, j] + (lo + yf[j] * (hi - lo)) * amp
        norm += amp
        freq *= l32
        amp *= p32
    for i in range(nx):
        for j in range(ny):
            out[i, j] = np.float64(total[i, j] / norm)


@numba.njit(cache=True, error_model="numpy")
def pnoise2_points(
    px: NDArray[np.float64],
    py: NDArray[np.float64],
    octaves: int,
    persistence: float,
    lacunarity: float,
    repeatx: float,
    repeaty: float,
    base: int,
    out: NDArray[np.float64],
) -> None:
    """Fill ``out[k] = pnoise2(px[k], py[k], ...)``; ``px, py, out`` shape ``(n,)`` float64."""
    _check_args(octaves, base)
    n = px.shape[0]
    if py.shape[0] != n or out.shape[0] != n:
        raise ValueError("px, py and out must have the same length")
    p32 = _f32(persistence)
    l32 = _f32(lacunarity)
    rx32 = _f32(repeatx)
    ry32 = _f32(repeaty)
    for k in range(n):
        out[k] = np.float64(
            _pnoise2_32(_f32(px[k]), _f32(py[k]), octaves, p32, l32, rx32, ry32, base)
        )


# ---------------------------------------------------------------------------
# Lipschitz bounds

# crude analytic bounds of the fade f(t) = 6t^5 - 15t^4 + 10t^3 on [0, 1]
_FADE_D1 = 30.0 / 16.0  # max |f'| = 30 t^2 (1-t)^2 at t = 1/2
_FADE_D2 = 10.0 / math.sqrt(3.0)  # max |f''| = 60 t(1-t)(1-2t) at t = (3 - sqrt 3)/6
_FADE_D3 = 60.0  # max |f'''| = |360 t^2 - 360 t + 60| at t = 0, 1
#: crude bound of |D^3 n[d, w, w]| (unit d, w) of one octave; see _octave_bound_certificate
_THIRD_CRUDE = 2.0 * math.sqrt(2.0) * (3.0 * _FADE_D3 + 6.0 * _FADE_D2)
#: certified sup over the plane of |grad n| and ||hess n||_2 of one octave n
#: (``_octave_bound_certificate(1024)`` gives 2.7590 and 12.978; observed 2.75, 12.559)
OCTAVE_GRADIENT_BOUND = 2.76
OCTAVE_HESSIAN_BOUND = 13.0


@numba.njit(cache=True)
def _octave_bound_certificate(n: int) -> tuple[float, float, float, float]:
    """Certified one-octave bounds ``(max |grad|, sup |grad|, max ||hess||, sup ||hess||)``.

    The maxima are over the grid of spacing ``1 / n``, the sups are rigorous bounds.

    One octave in a lattice cell, local coordinates ``(u, v)`` in ``[0, 1]^2``:
    ``n = sum_ab S_a(u) T_b(v) g_ab . (u - a, v - b)`` with ``S_1 = f(u)``,
    ``S_0 = 1 - f(u)`` (``T`` likewise in ``v``) and ``g_ab`` among the 16 table
    vectors, all in the square ``[-1, 1]^2``. ``grad n`` and ``hess n`` are linear in
    the ``g_ab``, so ``|grad n|`` and ``||hess n||_2`` are convex in them and their
    maxima over the choices are at the square's vertices ``(+-1, +-1)``, which are
    table vectors: 4^4 = 256 corner choices, 128 up to ``n -> -n``. The reflections
    ``u -> 1 - u`` and ``v -> 1 - v`` map choices to choices, so ``[0, 1/2]^2`` suffices.

    Both maxima are taken on the grid ``(i/n, j/n)`` of that quarter (``n`` even)
    and a Lipschitz remainder is added for the distance ``<= 1/(n sqrt 2)`` from any
    point to the nearest node. For ``||hess n||_2`` it is ``T = 2 sqrt2 K`` bounding
    ``|D^3 n[d, w, w]| <= K (|d_1| + |d_2|)(|w_1| + |w_2|)^2`` for unit ``d, w``, where
    ``K = 3 max|f'''| + 6 max|f''| = 180 + 20 sqrt3`` bounds every third partial:
    ``n_uuu = sum_ab (S_a''' T_b d_ab + 3 S_a'' T_b gx_ab)`` with ``d_ab`` the corner
    value, ``|d_0b| + |d_1b| <= 3``, ``sum_b T_b = 1``, ``|gx| <= 1``; the mixed
    partials are at most ``4 max|f'| max|f''| + 2 max|f''| + 8 max|f'|^2 < 83``.
    For ``|grad n|`` the remainder uses the certified Hessian bound. Cells are
    closed, so this bounds every cell (and the noise is C^2 across cell edges where
    the lattice hashing is consistent). Float64 rounding here is ~1e-15, far below
    the margins of the rounded-up constants.
    """
    if n < 2 or n % 2:
        raise ValueError("n must be even and >= 2")
    h = 1.0 / n
    m = n // 2
    g2max = 0.0
    hmax = 0.0
    # per corner (a, b) and gradient component (x: k = 2c, y: k = 2c + 1):
    # (n_u, n_v, n_uu, n_uv, n_vv) of S_a T_b (u - a) and of S_a T_b (v - b)
    p = np.empty((8, 5))
    for iu in range(m + 1):
        u = iu * h
        s = u * u * u * (u * (u * 6.0 - 15.0) + 10.0)
        s1 = 30.0 * u * u * (u - 1.0) * (u - 1.0)
        s2 = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
        for iv in range(m + 1):
            v = iv * h
            t = v * v * v * (v * (v * 6.0 - 15.0) + 10.0)
            t1 = 30.0 * v * v * (v - 1.0) * (v - 1.0)
            t2 = 60.0 * v * (1.0 - v) * (1.0 - 2.0 * v)
            for c in range(4):
                a = c & 1
                b = c >> 1
                sa, sa1, sa2 = (s, s1, s2) if a else (1.0 - s, -s1, -s2)
                tb, tb1, tb2 = (t, t1, t2) if b else (1.0 - t, -t1, -t2)
                xa = u - a
                yb = v - b
                k = 2 * c
                p[k, 0] = sa1 * tb * xa + sa * tb
                p[k, 1] = sa * tb1 * xa
                p[k, 2] = sa2 * tb * xa + 2.0 * sa1 * tb
                p[k, 3] = sa1 * tb1 * xa + sa * tb1
                p[k, 4] = sa * tb2 * xa
                k += 1
                p[k, 0] = sa1 * tb * yb
                p[k, 1] = sa * tb1 * yb + sa * tb
                p[k, 2] = sa2 * tb * yb
                p[k, 3] = sa1 * tb1 * yb + sa1 * tb
                p[k, 4] = sa * tb2 * yb + 2.0 * sa * tb1
            for combo in range(128):
                # corner 00 has x sign +1; bits give the other seven signs
                acc0 = 0.0
                acc1 = 0.0
                acc2 = 0.0
                acc3 = 0.0
                acc4 = 0.0
                for k in range(8):
                    sign = 1.0 if k == 0 else (1.0 - 2.0 * ((combo >> (k - 1)) & 1))
                    acc0 += sign * p[k, 0]
                    acc1 += sign * p[k, 1]
                    acc2 += sign * p[k, 2]
                    acc3 += sign * p[k, 3]
                    acc4 += sign * p[k, 4]
                g2 = acc0 * acc0 + acc1 * acc1
                if g2 > g2max:
                    g2max = g2
                half = 0.5 * (acc2 - acc4)
                hn = 0.5 * abs(acc2 + acc4) + math.sqrt(half * half + acc3 * acc3)
                if hn > hmax:
                    hmax = hn
    reach = h / math.sqrt(2.0)
    hess_bound = hmax + _THIRD_CRUDE * reach
    gmax = math.sqrt(g2max)
    return gmax, gmax + hess_bound * reach, hmax, hess_bound


@numba.njit(cache=True)
def _octave_sums(octaves: int, persistence: float, lacunarity: float) -> tuple[float, float, float]:
    """``(sum |a_k f_k|, sum |a_k| f_k^2, |sum a_k|)`` with the C loop's float32 ``a_k, f_k``."""
    if octaves < 1:
        raise ValueError("Expected octaves value > 0")
    p32 = _f32(persistence)
    l32 = _f32(lacunarity)
    if octaves == 1:
        return 1.0, 1.0, 1.0
    freq = np.float32(1.0)
    amp = np.float32(1.0)
    norm = np.float32(0.0)
    s1 = 0.0
    s2 = 0.0
    for _ in range(octaves):
        a = abs(np.float64(amp))
        f = abs(np.float64(freq))
        s1 += a * f
        s2 += a * f * f
        norm += amp
        freq *= l32
        amp *= p32
    return s1, s2, abs(np.float64(norm))


@numba.njit(cache=True, error_model="numpy")
def pnoise2_gradient_bound(
    octaves: int, persistence: float = 0.5, lacunarity: float = 2.0
) -> float:
    """Rigorous bound of ``|grad pnoise2|`` (Euclidean, per noise input unit).

    ``P = sum_k a_k n_k(f_k x) / M`` (``a_k = persistence^k``, ``f_k = lacunarity^k``
    as the C loop computes them in float32, ``M`` their float32 sum), so
    ``|grad P| <= G1 sum_k |a_k f_k| / |M|`` where ``G1 =`` :data:`OCTAVE_GRADIENT_BOUND`
    ``= 2.76`` bounds ``|grad n|`` of one octave (certified by
    :func:`_octave_bound_certificate`; the sup is 2.75, at cell centres: fade slope
    15/8 times a corner-value jump of 2, minus 1). For the defaults and 4 octaves:
    ``2.76 * 4 / 1.875 = 5.888``.

    Valid for the smooth function ``P`` that :func:`pnoise2_value_and_gradient_at`
    differentiates, wherever it is continuous: everywhere if every octave's
    ``repeat * f_k`` is an integer (e.g. ``repeat = 1024``, integer lacunarity) and,
    for negative coordinates, a multiple of 256; otherwise ``P`` jumps across the
    wrap lines. ``pnoise2`` itself is ``P`` of the float32-rounded input plus float32
    rounding (~1e-7), a step function at float32 resolution.
    """
    s1, _, norm = _octave_sums(octaves, persistence, lacunarity)
    return OCTAVE_GRADIENT_BOUND * s1 / norm * (1.0 + 1e-12)


@numba.njit(cache=True, error_model="numpy")
def pnoise2_hessian_bound(octaves: int, persistence: float = 0.5, lacunarity: float = 2.0) -> float:
    """Rigorous bound of ``||hess pnoise2||_2`` (largest ``|d^2 P / ds^2|`` along a unit direction).

    ``H1 sum_k |a_k| f_k^2 / |M|`` with ``H1 =`` :data:`OCTAVE_HESSIAN_BOUND` ``= 13``
    (certified; observed sup 12.56), i.e. a Lipschitz constant of the gradient;
    same validity as :func:`pnoise2_gradient_bound` (the noise is C^2 across cells).
    """
    _, s2, norm = _octave_sums(octaves, persistence, lacunarity)
    return OCTAVE_HESSIAN_BOUND * s2 / norm * (1.0 + 1e-12)
