"""The first doubles of ``numpy.random.default_rng(seed)``, compiled.

A Perlin terrain's noise offset is ``numpy.random.default_rng(seed).uniform(0, 1, 2)``.
Making that generator costs tens of microseconds of Python (a ``SeedSequence``, a
``PCG64``, a ``Generator``) at every reset that draws a new terrain; :func:`uniforms` is the
same arithmetic in numba code, bitwise equal:

* ``SeedSequence(seed)``: the seed as little-endian 32-bit words, hashed into a pool of
  four words (``mix_entropy``), which ``generate_state(4, uint64)`` expands;
* ``PCG64``: the 128-bit LCG seeded from those words (``pcg_setseq_128_srandom_r``), each
  output the XSL-RR permutation of the state after one step;
* a double is the output's top 53 bits times ``2**-53``, and ``uniform(0, 1)`` is
  ``0 + 1 * double``, the same value.

128-bit integers are ``(high, low)`` pairs of ``uint64``.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["uniforms"]

_U32 = np.uint64(0xFFFFFFFF)
_XSHIFT = np.uint64(16)
_INIT_A, _MULT_A = np.uint64(0x43B0D7E5), np.uint64(0x931E8875)
_INIT_B, _MULT_B = np.uint64(0x8B51F9DD), np.uint64(0x58F38DED)
_MIX_L, _MIX_R = np.uint64(0xCA01F9DD), np.uint64(0x4973F715)
_POOL = 4
#: PCG's default 128-bit multiplier, (high, low)
_MULT_HIGH, _MULT_LOW = np.uint64(2549297995355413924), np.uint64(4865540595714422341)
_ONE, _32, _11, _58, _64 = np.uint64(1), np.uint64(32), np.uint64(11), np.uint64(58), np.uint64(64)


@numba.njit(cache=True)
def _hashmix(value: np.uint64, hash_const: np.uint64) -> tuple[np.uint64, np.uint64]:
    """SeedSequence's ``hashmix`` on 32-bit words: ``(hashed value, next hash constant)``."""
    value = (value ^ hash_const) & _U32
    hash_const = (hash_const * _MULT_A) & _U32
    value = (value * hash_const) & _U32
    return value ^ (value >> _XSHIFT), hash_const


@numba.njit(cache=True)
def _mix(x: np.uint64, y: np.uint64) -> np.uint64:
    result = (_MIX_L * x - _MIX_R * y) & _U32
    return result ^ (result >> _XSHIFT)


@numba.njit(cache=True)
def _pool(seed: np.uint64) -> NDArray[np.uint64]:
    """``SeedSequence(seed).pool`` (``mix_entropy`` of the seed's 32-bit words)."""
    words = np.zeros(2, np.uint64)
    count = 0
    rest = seed
    while True:  # little-endian words; 0 is one word
        words[count] = rest & _U32
        count += 1
        rest = rest >> _32
        if rest == 0:
            break
    pool = np.zeros(_POOL, np.uint64)
    hash_const = _INIT_A
    for i in range(_POOL):
        pool[i], hash_const = _hashmix(words[i] if i < count else np.uint64(0), hash_const)
    for i_src in range(_POOL):
        for i_dst in range(_POOL):
            if i_src != i_dst:
                hashed, hash_const = _hashmix(pool[i_src], hash_const)
                pool[i_dst] = _mix(pool[i_dst], hashed)
    return pool


@numba.njit(cache=True)
def _mul_high(a: np.uint64, b: np.uint64) -> np.uint64:
    """The high 64 bits of the 128-bit product ``a * b``."""
    a_lo, a_hi, b_lo, b_hi = a & _U32, a >> _32, b & _U32, b >> _32
    lo_lo = a_lo * b_lo
    cross = (lo_lo >> _32) + (a_hi * b_lo & _U32) + a_lo * b_hi
    return a_hi * b_hi + (a_hi * b_lo >> _32) + (cross >> _32)


@numba.njit(cache=True)
def _step(
    high: np.uint64, low: np.uint64, inc_high: np.uint64, inc_low: np.uint64
) -> tuple[np.uint64, np.uint64]:
    """``state * MULT + inc`` modulo 2**128."""
    product_low = low * _MULT_LOW
    product_high = _mul_high(low, _MULT_LOW) + high * _MULT_LOW + low * _MULT_HIGH
    new_low = product_low + inc_low
    carry = _ONE if new_low < product_low else np.uint64(0)
    return product_high + inc_high + carry, new_low


@numba.njit(cache=True)
def uniforms(seed: int, out: NDArray[np.float64]) -> None:
    """Fill ``out`` (float64, 1-d) with ``numpy.random.default_rng(seed).uniform(0.0, 1.0,
    out.size)``, bitwise, for an integer ``0 <= seed < 2**63`` (numba code and Python)."""
    pool = _pool(np.uint64(seed))
    words = np.zeros(8, np.uint64)  # generate_state(4, uint64) as 32-bit words
    hash_const = _INIT_B
    for i in range(8):
        value = (pool[i % _POOL] ^ hash_const) & _U32
        hash_const = (hash_const * _MULT_B) & _U32
        value = (value * hash_const) & _U32
        words[i] = value ^ (value >> _XSHIFT)
    state = np.zeros(4, np.uint64)  # seed high, seed low, inc high, inc low
    for k in range(4):
        state[k] = words[2 * k] | (words[2 * k + 1] << _32)
    # pcg_setseq_128_srandom_r: inc = (initseq << 1) | 1; step; state += initstate; step
    inc_high = (state[2] << _ONE) | (state[3] >> np.uint64(63))
    inc_low = (state[3] << _ONE) | _ONE
    high, low = _step(np.uint64(0), np.uint64(0), inc_high, inc_low)
    new_low = low + state[1]
    high = high + state[0] + (_ONE if new_low < low else np.uint64(0))
    high, low = _step(high, new_low, inc_high, inc_low)
    for k in range(out.size):
        high, low = _step(high, low, inc_high, inc_low)
        mixed = high ^ low
        rotation = high >> _58
        word = (mixed >> rotation) | (mixed << ((_64 - rotation) & np.uint64(63)))
        out[k] = np.float64(word >> _11) * (1.0 / 9007199254740992.0)
