"""The true terrain as compiled code: a packed description, its value and gradient anywhere.

The environments integrate the robot on the true terrain ``T(x, y)`` in numba code, so a
terrain is handed to it as a :class:`CompiledTerrain`: a small float array of
parameters (its kind first) and, for a raster, the raster. Two kinds:

* Perlin (:class:`~trav_env.maps.PerlinTerrain`): ``T = clip((P(x / scale + ox,
  y / scale + oy) - low) * inv_span, 0, 1)`` with ``P`` the smooth function the ``noise``
  package's ``pnoise2`` rounds to float32, in float64 (:func:`trav_env.perlin.pnoise2_smooth`;
  the two differ by about 1e-7);
* raster (:class:`~trav_env.maps.RasterTerrain`): bilinear interpolation of a grid on
  increasing axes, the nearest border value outside.

Each carries a rigorous Lipschitz constant of ``T`` (1/m), which the event detection
of :mod:`trav_env.physics` uses to certify that nothing happens between two samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from trav_env.perlin import pnoise2_smooth

__all__ = [
    "KIND_PERLIN",
    "KIND_RASTER",
    "CompiledTerrain",
    "axis_coordinate",
    "bilinear_value_and_gradient_at",
    "bilinear_value_at",
    "perlin_parameters",
    "raster_lipschitz",
    "terrain_value_and_gradient",
    "terrain_values",
]

KIND_PERLIN = 0
KIND_RASTER = 1

# parameter slots of a Perlin terrain
_P_OCTAVES, _P_PERSISTENCE, _P_LACUNARITY, _P_REPEAT, _P_BASE = 1, 2, 3, 4, 5
_P_INV_SCALE, _P_OX, _P_OY, _P_LOW, _P_INV_SPAN = 6, 7, 8, 9, 10
#: slot of the Lipschitz constant, the same for every kind
LIPSCHITZ = 11
PARAMETERS = 12


@numba.njit(cache=True)
def perlin_parameters(
    params: NDArray[np.float64],
    octaves: int,
    persistence: float,
    lacunarity: float,
    repeat: float,
    base: int,
    scale: float,
    offset_x: float,
    offset_y: float,
    low: float,
    inv_span: float,
    gradient_bound: float,
) -> None:
    """Write a Perlin terrain's parameters into ``params`` ``(PARAMETERS,)`` (numba code and
    Python; :meth:`CompiledTerrain.perlin` has the arguments' meaning)."""
    params[:] = 0.0
    params[0] = KIND_PERLIN
    params[_P_OCTAVES] = octaves
    params[_P_PERSISTENCE] = persistence
    params[_P_LACUNARITY] = lacunarity
    params[_P_REPEAT] = repeat
    params[_P_BASE] = base
    params[_P_INV_SCALE] = 1.0 / scale
    params[_P_OX], params[_P_OY] = offset_x, offset_y
    params[_P_LOW] = low
    params[_P_INV_SPAN] = inv_span
    params[LIPSCHITZ] = gradient_bound * inv_span / scale


@dataclass(frozen=True, eq=False)
class CompiledTerrain:
    """A terrain as the compiled kernels read it.

    Attributes:
        params: ``(PARAMETERS,)`` float64: the kind, its parameters, the Lipschitz
            constant of ``T`` (1/m) at slot :data:`LIPSCHITZ`.
        values: the raster, ``(nx, ny)`` (``(1, 1)`` for Perlin).
        x, y: the raster's increasing axes, metres (``(1,)`` for Perlin).
    """

    params: NDArray[np.float64]
    values: NDArray[np.float64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]

    @property
    def lipschitz(self) -> float:
        """A bound on ``|grad T|``, 1/m."""
        return float(self.params[LIPSCHITZ])

    @classmethod
    def perlin(
        cls,
        *,
        octaves: int,
        persistence: float,
        lacunarity: float,
        repeat: float,
        base: int,
        scale: float,
        offset: tuple[float, float],
        low: float,
        inv_span: float,
        gradient_bound: float,
    ) -> CompiledTerrain:
        """A Perlin terrain; ``gradient_bound`` bounds ``|grad P|`` per noise unit."""
        params = np.zeros(PARAMETERS)
        perlin_parameters(
            params,
            octaves,
            persistence,
            lacunarity,
            repeat,
            base,
            scale,
            offset[0],
            offset[1],
            low,
            inv_span,
            gradient_bound,
        )
        empty = np.zeros(1)
        return cls(params, np.zeros((1, 1)), empty, empty.copy())

    @classmethod
    def raster(
        cls, values: NDArray[np.float64], x: NDArray[np.float64], y: NDArray[np.float64]
    ) -> CompiledTerrain:
        """A raster terrain on increasing axes ``x (nx,)``, ``y (ny,)`` (metres)."""
        values = np.ascontiguousarray(values, dtype=float)
        x = np.ascontiguousarray(x, dtype=float)
        y = np.ascontiguousarray(y, dtype=float)
        params = np.zeros(PARAMETERS)
        params[0] = KIND_RASTER
        params[LIPSCHITZ] = raster_lipschitz(values, x, y)
        return cls(params, values, x, y)


@numba.njit(cache=True)
def _cell_slopes(
    values: NDArray[np.float64], x: NDArray[np.float64], y: NDArray[np.float64], i: int, j: int
) -> tuple[float, float]:
    """The largest ``|dT/dx|`` and ``|dT/dy|`` (1/m) of the bilinear cell ``(i, j)``."""
    v00, v10 = values[i, j], values[i + 1, j]
    v01, v11 = values[i, j + 1], values[i + 1, j + 1]
    gx = max(abs(v10 - v00), abs(v11 - v01)) / (x[i + 1] - x[i])
    gy = max(abs(v01 - v00), abs(v11 - v10)) / (y[j + 1] - y[j])
    return gx, gy


@numba.njit(cache=True)
def raster_lipschitz(
    values: NDArray[np.float64], x: NDArray[np.float64], y: NDArray[np.float64]
) -> float:
    """The largest ``|grad T|`` (1/m) of the bilinear interpolation of a raster.

    In a cell, ``dT/dx`` is a convex combination of the cell's two x-differences over its
    width, and ``dT/dy`` likewise, so ``|grad T| <= hypot(max |dx diff| / hx, max |dy diff|
    / hy)`` per cell; the constant is the largest over the cells (outside, ``T`` is
    constant across the border). Compiled: one pass finds the largest squared slope, and
    ``hypot`` is taken only on the cells within rounding of it (the same result as on all).
    """
    nx, ny = values.shape[0] - 1, values.shape[1] - 1
    steepest = 0.0
    for i in range(nx):
        for j in range(ny):
            gx, gy = _cell_slopes(values, x, y, i, j)
            steepest = max(steepest, gx * gx + gy * gy)
    largest = 0.0
    for i in range(nx):
        for j in range(ny):
            gx, gy = _cell_slopes(values, x, y, i, j)
            if gx * gx + gy * gy >= steepest * (1.0 - 1e-9):
                largest = max(largest, math.hypot(gx, gy))
    return largest * (1.0 + 1e-12)


@numba.njit(cache=True)
def bilinear_value_and_gradient_at(
    values: NDArray[np.float64], x0: float, y0: float, inv_h: float, px: float, py: float
) -> tuple[float, float, float]:
    """Bilinear interpolation of a uniform grid at one point, and its gradient.

    ``values[i, j]`` (shape ``(nx, ny)``, both >= 2) is the value at ``(x0 + i h, y0 + j h)``
    with ``h = 1 / inv_h`` metres; a point outside the grid takes the value of the nearest
    border point (gradient 0 across the border). The single implementation of bilinear
    interpolation in the package: map patches, raster terrains and
    :func:`trav_env.maps.bilinear` all come here (or to :func:`bilinear_value_at`, its
    value alone).
    """
    i, j, tu, tv, inside_x, inside_y = _bilinear_cell(values, x0, y0, inv_h, px, py)
    v00, v10, v01, v11 = values[i, j], values[i + 1, j], values[i, j + 1], values[i + 1, j + 1]
    value = _bilinear_mix(tu, tv, v00, v10, v01, v11)
    d_x = ((1.0 - tv) * (v10 - v00) + tv * (v11 - v01)) * inv_h if inside_x else 0.0
    d_y = ((1.0 - tu) * (v01 - v00) + tu * (v11 - v10)) * inv_h if inside_y else 0.0
    return value, d_x, d_y


@numba.njit(cache=True)
def bilinear_value_at(
    values: NDArray[np.float64], x0: float, y0: float, inv_h: float, px: float, py: float
) -> float:
    """The value of :func:`bilinear_value_and_gradient_at` alone (bitwise), without the
    gradient's arithmetic: what an observation patch samples."""
    i, j, tu, tv, _, _ = _bilinear_cell(values, x0, y0, inv_h, px, py)
    v00, v10, v01, v11 = values[i, j], values[i + 1, j], values[i, j + 1], values[i + 1, j + 1]
    return _bilinear_mix(tu, tv, v00, v10, v01, v11)


@numba.njit(cache=True, inline="always")
def _bilinear_cell(
    values: NDArray[np.float64], x0: float, y0: float, inv_h: float, px: float, py: float
) -> tuple[int, int, float, float, bool, bool]:
    """The grid cell ``(i, j)`` of a point (the nearest border cell outside), its local
    coordinates ``(tu, tv)`` in ``[0, 1]`` and whether the point lies inside along x, y."""
    nx, ny = values.shape
    u = (px - x0) * inv_h
    v = (py - y0) * inv_h
    inside_x = 0.0 <= u <= nx - 1.0
    inside_y = 0.0 <= v <= ny - 1.0
    u = min(max(u, 0.0), nx - 1.0)
    v = min(max(v, 0.0), ny - 1.0)
    i = min(int(u), nx - 2)
    j = min(int(v), ny - 2)
    return i, j, u - i, v - j, inside_x, inside_y


@numba.njit(cache=True, inline="always")
def _bilinear_mix(tu: float, tv: float, v00: float, v10: float, v01: float, v11: float) -> float:
    """The bilinear blend of a cell's corner values at local coordinates ``(tu, tv)``."""
    return (1.0 - tu) * ((1.0 - tv) * v00 + tv * v01) + tu * ((1.0 - tv) * v10 + tv * v11)


@numba.njit(cache=True)
def axis_coordinate(axis: NDArray[np.float64], p: float) -> tuple[float, float]:
    """``(index coordinate, d index / d p)`` of ``p`` on an increasing axis: ``i + t`` in the
    cell ``[axis[i], axis[i + 1]]`` (clamped to the axis), so that a grid on any axes is a
    unit grid in index coordinates."""
    n = axis.shape[0]
    q = min(max(p, axis[0]), axis[n - 1])
    i = min(max(np.searchsorted(axis, q, side="right") - 1, 0), n - 2)
    width = axis[i + 1] - axis[i]
    return i + (q - axis[i]) / width, 1.0 / width


@numba.njit(cache=True)
def terrain_value_and_gradient(
    params: NDArray[np.float64],
    values: NDArray[np.float64],
    axis_x: NDArray[np.float64],
    axis_y: NDArray[np.float64],
    x: float,
    y: float,
) -> tuple[float, float, float]:
    """``(T, dT/dx, dT/dy)`` of a :class:`CompiledTerrain` at ``(x, y)`` metres (1/m).

    Where ``T`` is clipped (Perlin at 0 or 1) or outside a raster, the gradient is 0.
    """
    if params[0] == KIND_PERLIN:
        inv_scale = params[_P_INV_SCALE]
        p, px, py = pnoise2_smooth(
            x * inv_scale + params[_P_OX],
            y * inv_scale + params[_P_OY],
            int(params[_P_OCTAVES]),
            params[_P_PERSISTENCE],
            params[_P_LACUNARITY],
            params[_P_REPEAT],
            int(params[_P_BASE]),
        )
        inv_span = params[_P_INV_SPAN]
        t = (p - params[_P_LOW]) * inv_span
        if t <= 0.0:
            return 0.0, 0.0, 0.0
        if t >= 1.0:
            return 1.0, 0.0, 0.0
        k = inv_span * inv_scale
        return t, k * px, k * py
    u, du = axis_coordinate(axis_x, x)
    v, dv = axis_coordinate(axis_y, y)
    # outside the raster the nearest border value: no slope across the border
    du = du if axis_x[0] <= x <= axis_x[axis_x.shape[0] - 1] else 0.0
    dv = dv if axis_y[0] <= y <= axis_y[axis_y.shape[0] - 1] else 0.0
    t, d_u, d_v = bilinear_value_and_gradient_at(values, 0.0, 0.0, 1.0, u, v)
    return t, d_u * du, d_v * dv


@numba.njit(cache=True)
def terrain_values(
    params: NDArray[np.float64],
    values: NDArray[np.float64],
    axis_x: NDArray[np.float64],
    axis_y: NDArray[np.float64],
    px: NDArray[np.float64],
    py: NDArray[np.float64],
    out: NDArray[np.float64],
) -> None:
    """``out[k] = T(px[k], py[k])`` (:func:`terrain_value_and_gradient`'s value)."""
    for k in range(px.shape[0]):
        out[k] = terrain_value_and_gradient(params, values, axis_x, axis_y, px[k], py[k])[0]
