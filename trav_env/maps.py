"""Terrains and traversability maps.

Two things are kept apart:

* a **terrain** is the true traversability field ``T(x, y)`` in ``[0, 1]`` that the
  robot physically drives on, evaluable at any point (:class:`PerlinTerrain`,
  :class:`RasterTerrain`);
* a **map** (:class:`TraversabilityMap`) is the sampling of a terrain on a
  uniform grid of spacing ``h``: what a planner or a policy perceives.

Index convention, used everywhere in the package: ``values[i, j]`` is ``T`` at
``(x[i], y[j])`` (``indexing="ij"``). Coordinates are metres; ``bounds`` are
``(x_min, x_max, y_min, y_max)``. ``T = 0`` is flat free ground, ``T = 1`` the
least traversable.
"""

from __future__ import annotations

import functools
import json
import math
import numbers
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol, runtime_checkable

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from trav_env.compiled_terrain import (
    CompiledTerrain,
    axis_coordinate,
    bilinear_value_at,
    terrain_value_and_gradient,
    terrain_values,
)
from trav_env.fileio import atomic_write, read_npz
from trav_env.paper import PAPER
from trav_env.pcg64 import uniforms
from trav_env.perlin import pnoise2_gradient_bound, pnoise2_smooth_grid

__all__ = [
    "DEFAULT_PERLIN_SCALE",
    "MAX_GRID_NODES",
    "PerlinTerrain",
    "RasterTerrain",
    "Terrain",
    "TraversabilityMap",
    "bilinear",
    "check_bounds",
    "check_perlin_range",
    "compiled_terrain",
    "elevation_to_traversability",
    "grid_axes",
    "validate_grid",
]

Bounds = tuple[float, float, float, float]

#: Default horizontal length scale of Perlin terrains, metres: on the paper's 15 m
#: domain it gives a few non-traversable islands per map, as in the paper's Fig. 1.
DEFAULT_PERLIN_SCALE = 4.0
#: Largest number of nodes of a map grid (2048 x 2048): 32 MiB per float64 array.
MAX_GRID_NODES = 2**22
#: Perlin octaves are limited so that the finest octave's lattice coordinate stays within
#: float32's integer precision (the noise is computed in float32, as the noise package's).
_FLOAT32_INTEGERS = 2.0**24


@runtime_checkable
class Terrain(Protocol):
    """The true traversability field: ``T(x, y)`` in ``[0, 1]`` at any point (metres)."""

    bounds: Bounds

    def __call__(self, x: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
        """``T`` on arrays of any broadcast shape."""
        ...

    def value_at(self, x: float, y: float) -> float:
        """``T`` at one point, without array overhead."""
        ...


def _evaluate(compiled: CompiledTerrain, x: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
    """``T`` of a compiled terrain on arrays of any broadcast shape."""
    xa, ya = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
    out = np.empty(xa.size)
    terrain_values(
        compiled.params,
        compiled.values,
        compiled.x,
        compiled.y,
        np.ascontiguousarray(xa).ravel(),
        np.ascontiguousarray(ya).ravel(),
        out,
    )
    return out.reshape(xa.shape)


def compiled_terrain(terrain: Terrain) -> CompiledTerrain:
    """``terrain`` for the compiled kernels: a :class:`PerlinTerrain` or
    :class:`RasterTerrain` (``terrain.compiled()``); ValueError for any other."""
    compiled = getattr(terrain, "compiled", None)
    if not callable(compiled):
        raise ValueError(
            f"the environments drive on a PerlinTerrain or a RasterTerrain, got "
            f"{type(terrain).__name__}; sample other fields into a RasterTerrain"
        )
    return compiled()


def _finite(value: float) -> bool:
    """Whether a real number is finite (an integer beyond float's range is not)."""
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def check_bounds(bounds: ArrayLike) -> Bounds:
    """``bounds`` as 4 floats ``(x_min, x_max, y_min, y_max)``, metres; ValueError otherwise."""
    if type(bounds) is tuple and len(bounds) == 4 and all(type(v) is float for v in bounds):
        # already checked bounds (a config's, a terrain's), on every reset: no numpy round trip
        x_min, x_max, y_min, y_max = bounds
        if -math.inf < x_min < x_max < math.inf and -math.inf < y_min < y_max < math.inf:
            return bounds
    try:
        b = np.asarray(bounds, dtype=float)
    except (TypeError, ValueError):
        b = np.empty(0)
    if b.shape != (4,) or not np.all(np.isfinite(b)):
        raise ValueError(
            f"bounds must be 4 finite numbers (x_min, x_max, y_min, y_max), got {bounds!r}"
        )
    if not (b[0] < b[1] and b[2] < b[3]):
        raise ValueError(f"bounds must satisfy x_min < x_max and y_min < y_max, got {bounds!r}")
    return (float(b[0]), float(b[1]), float(b[2]), float(b[3]))


def grid_axes(bounds: ArrayLike, h: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Node coordinates ``(x, y)`` of a uniform grid of spacing ``h`` metres over ``bounds``
    (read-only arrays, shared by the calls with the same arguments).

    The extent of each axis must be a whole number of steps ``h``.
    """
    b = check_bounds(bounds)
    if isinstance(h, bool) or not isinstance(h, numbers.Real) or not (_finite(h) and h > 0):
        raise ValueError(f"grid spacing h must be a positive number of metres, got {h!r}")
    return _grid_axes(b, float(h))


@functools.lru_cache(maxsize=32)
def _grid_axes(b: Bounds, h: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    counts = []
    for lo, hi, name in ((b[0], b[1], "x"), (b[2], b[3], "y")):
        steps = (hi - lo) / h
        n = round(steps) if steps < 2**40 else 2**40
        if n < 1 or abs(steps - n) > 1e-6 * max(1.0, steps):
            raise ValueError(
                f"the {name} extent {hi - lo:g} m is not a whole number of steps h={h:g} m"
            )
        counts.append(n + 1)
    if counts[0] * counts[1] > MAX_GRID_NODES:
        raise ValueError(
            f"h={h:g} m over bounds {b} gives a {counts[0]} x {counts[1]} grid, more than "
            f"MAX_GRID_NODES = {MAX_GRID_NODES} nodes"
        )
    x, y = b[0] + h * np.arange(counts[0]), b[2] + h * np.arange(counts[1])
    x.setflags(write=False)
    y.setflags(write=False)
    return x, y


def _check_axis(axis: ArrayLike, name: str) -> NDArray[np.float64]:
    a = np.asarray(axis, dtype=float)
    if a.ndim != 1 or a.size < 2:
        raise ValueError(f"axis {name} must be 1-D with at least 2 nodes, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"axis {name} contains NaN or infinite values")
    if not (a[1:] > a[:-1]).all():
        raise ValueError(f"axis {name} must be strictly increasing")
    return a


def _check_values(values: ArrayLike, nx: int, ny: int) -> NDArray[np.float64]:
    v = np.asarray(values, dtype=float)
    if v.shape != (nx, ny):
        raise ValueError(f"values must have shape (len(x), len(y)) = {(nx, ny)}, got {v.shape}")
    if not np.isfinite(v).all():
        bad = int(np.count_nonzero(~np.isfinite(v)))
        raise ValueError(f"values contain {bad} NaN or infinite entries")
    return np.ascontiguousarray(v)


def validate_grid(
    values: ArrayLike, x: ArrayLike, y: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], float]:
    """Check a uniform grid and return ``(values, x, y, h)`` as float arrays.

    Raises :class:`ValueError` for a wrong shape, NaN or infinite entries, a
    non-increasing axis, or spacing that is not uniform and equal on both axes.
    """
    xa = _check_axis(x, "x")
    ya = _check_axis(y, "y")
    if xa.size * ya.size > MAX_GRID_NODES:
        raise ValueError(
            f"a {xa.size} x {ya.size} grid has more than MAX_GRID_NODES = {MAX_GRID_NODES} nodes"
        )
    v = _check_values(values, xa.size, ya.size)
    h = float(xa[-1] - xa[0]) / (xa.size - 1)
    for a, name in ((xa, "x"), (ya, "y")):
        # |diff - h| <= atol + rtol h, as np.allclose(diff, h, rtol=1e-6, atol=1e-9 h)
        if np.abs((a[1:] - a[:-1]) - h).max() > (1e-9 + 1e-6) * h:
            raise ValueError(f"axis {name} must be uniform with the same spacing as x (h={h:g} m)")
    return v, xa, ya, h


# ---------------------------------------------------------------------------
# terrains


@numba.njit(cache=True)
def _bilinear(
    values: NDArray[np.float64],
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    px: NDArray[np.float64],
    py: NDArray[np.float64],
    out: NDArray[np.float64],
) -> None:
    """Bilinear interpolation of ``values`` on axes ``x, y``; points clamped to the raster
    (in index coordinates, where the grid is uniform with unit spacing)."""
    for k in range(px.shape[0]):
        u, _ = axis_coordinate(x, px[k])
        v, _ = axis_coordinate(y, py[k])
        out[k] = bilinear_value_at(values, 0.0, 0.0, 1.0, u, v)


def bilinear(
    values: NDArray[np.float64],
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    px: ArrayLike,
    py: ArrayLike,
) -> NDArray[np.float64]:
    """Bilinear interpolation of a grid (``values[i, j]`` at ``(x[i], y[j])``) at points.

    Points outside the grid take the value of the nearest border point.
    """
    pxa, pya = np.broadcast_arrays(np.asarray(px, dtype=float), np.asarray(py, dtype=float))
    out = np.empty(pxa.size)
    _bilinear(
        values, x, y, np.ascontiguousarray(pxa).ravel(), np.ascontiguousarray(pya).ravel(), out
    )
    return out.reshape(pxa.shape)


class RasterTerrain:
    """Bilinear interpolation of a raster: the truth for maps that come from data.

    Args:
        values: traversability in ``[0, 1]``, shape ``(len(x), len(y))``.
        x, y: strictly increasing node coordinates in metres (need not be uniform).

    Points outside the raster take the value of the nearest border point.
    """

    def __init__(self, values: ArrayLike, x: ArrayLike, y: ArrayLike) -> None:
        self.x = _check_axis(x, "x")
        self.y = _check_axis(y, "y")
        self.values = _check_values(values, self.x.size, self.y.size)
        self.bounds: Bounds = (
            float(self.x[0]),
            float(self.x[-1]),
            float(self.y[0]),
            float(self.y[-1]),
        )
        self._compiled: CompiledTerrain | None = None

    def __call__(self, x: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
        return _evaluate(self.compiled(), x, y)

    def value_at(self, x: float, y: float) -> float:
        c = self.compiled()
        return terrain_value_and_gradient(c.params, c.values, c.x, c.y, float(x), float(y))[0]

    def compiled(self) -> CompiledTerrain:
        """The terrain for the compiled kernels (:mod:`trav_env.compiled_terrain`)."""
        if self._compiled is None:
            self._compiled = CompiledTerrain.raster(self.values, self.x, self.y)
        return self._compiled


@numba.njit(cache=True)
def _normalise(raw: NDArray[np.float64]) -> tuple[float, float]:
    """Rescale ``raw`` in place to ``[0, 1]`` by its range: ``clip((raw - low) * inv_span,
    0, 1)``; returns ``(low, inv_span)`` (``inv_span`` 0 for a constant grid)."""
    low, high = raw.flat[0], raw.flat[0]
    for v in raw.flat:
        low, high = min(low, v), max(high, v)
    span = high - low
    inv_span = 1.0 / span if span > 0 else 0.0
    for k in range(raw.size):
        raw.flat[k] = min(max((raw.flat[k] - low) * inv_span, 0.0), 1.0)
    return low, inv_span


def check_perlin_range(bounds: Bounds, octaves: int, scale: float, lacunarity: float = 2.0) -> None:
    """ValueError unless the finest octave's lattice coordinate of a :class:`PerlinTerrain`
    stays below 2^24 (float32's integers) over ``bounds``: too many octaves, too large
    bounds or too small a scale. Cheap: what a config checks before any terrain is made."""
    reach = max(abs(v) for v in bounds) / scale + 1.0
    try:
        finest = reach * lacunarity ** (int(octaves) - 1)
    except OverflowError:  # thousands of octaves
        finest = float("inf")
    if finest >= _FLOAT32_INTEGERS:
        raise ValueError(
            f"invalid octaves={octaves!r} for lacunarity {lacunarity:g} over bounds "
            f"{tuple(bounds)} at scale {scale:g} m: the finest octave's lattice "
            f"coordinate reaches {finest:.3g}, beyond float32's integers (2^24)"
        )


#: Most octaves of a :class:`PerlinTerrain` (at lacunarity 1 no range check bounds them).
MAX_OCTAVES = 64


def _check_perlin_numbers(
    octaves: Any, seed: Any, scale: Any, persistence: Any, lacunarity: Any, h: Any
) -> None:
    """ValueError naming the first of :class:`PerlinTerrain`'s numbers that is invalid."""
    if (  # every reset makes a terrain: plain valid numbers pass without the general checks
        type(octaves) is int
        and type(seed) is int
        and all(type(v) is float for v in (scale, persistence, lacunarity, h))
        and 1 <= octaves <= MAX_OCTAVES
        and 0 <= seed < 2**63
        and 0.0 < scale < math.inf
        and 0.0 < persistence <= 1.0
        and 1.0 <= lacunarity <= 16.0
        and 0.0 < h < math.inf
    ):
        return
    if (
        isinstance(octaves, bool)
        or not isinstance(octaves, (int, np.integer))
        or not 1 <= octaves <= MAX_OCTAVES
    ):
        raise ValueError(f"invalid octaves={octaves!r}: an integer in [1, {MAX_OCTAVES}]")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**63:
        raise ValueError(f"seed must be an integer in [0, 2^63), got {seed!r}")
    for name, value, ok in (
        ("scale", scale, lambda v: v > 0),
        ("persistence", persistence, lambda v: 0 < v <= 1),
        ("lacunarity", lacunarity, lambda v: 1 <= v <= 16),
        ("h", h, lambda v: v > 0),
    ):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
            raise ValueError(f"invalid {name}={value!r}: not a number")
        if not (_finite(value) and ok(float(value))):
            raise ValueError(f"invalid {name}={value!r}")


class PerlinTerrain:
    """Perlin-noise traversability (paper, section III): the ``noise`` package's ``pnoise2``.

    ``T(x, y) = clip((P(x, y) - P_min) / (P_max - P_min), 0, 1)`` with
    ``P(x, y) = pnoise2(x / scale + ox, y / scale + oy, octaves, persistence,
    lacunarity, base)``, where ``P_min`` and ``P_max`` are the extremes of ``P``
    on the map grid of spacing ``h`` over ``bounds``: the map is exactly
    normalised to ``[0, 1]`` and the field between nodes is clipped to it. ``P`` is the
    smooth function the ``noise`` package's ``pnoise2`` rounds to float32, evaluated in
    float64 by the compiled :mod:`trav_env.perlin` (the two differ by about 1e-7): the map's
    values are this terrain at its nodes, exactly, and the physics drives on it.

    ``pnoise2``'s ``base`` alone repeats every 256 values, so the seed also sets
    a coordinate offset ``(ox, oy)`` in ``[0, 1)^2`` drawn from
    ``numpy.random.default_rng(seed)``:
    every non-negative integer seed gives a different terrain, and the same seed
    and parameters give the same terrain bitwise.

    Args:
        bounds: ``(x_min, x_max, y_min, y_max)`` in metres.
        octaves: number of noise layers (more = finer detail), >= 1; the finest layer's
            lattice coordinate must stay below 2^24 (float32's integers) over ``bounds``.
        seed: integer in ``[0, 2^63)``.
        scale: horizontal length in metres of one unit of noise input (larger = smoother).
        persistence: amplitude ratio between octaves, in (0, 1].
        lacunarity: frequency ratio between octaves, in [1, 16].
        h: spacing of the normalisation grid in metres.
    """

    #: ``pnoise2``'s lattice repeat (the noise package's default).
    REPEAT = 1024.0

    def __init__(
        self,
        bounds: ArrayLike = PAPER.bounds,
        octaves: int = PAPER.octaves,
        seed: int = PAPER.seed,
        scale: float = DEFAULT_PERLIN_SCALE,
        persistence: float = 0.5,
        lacunarity: float = 2.0,
        h: float = PAPER.h,
    ) -> None:
        _check_perlin_numbers(octaves, seed, scale, persistence, lacunarity, h)
        self.bounds: Bounds = check_bounds(bounds)
        self.octaves = int(octaves)
        self.seed = int(seed)
        self.scale = float(scale)
        self.persistence = float(persistence)
        self.lacunarity = float(lacunarity)
        self.h = float(h)
        check_perlin_range(self.bounds, octaves, self.scale, self.lacunarity)
        # offsets within one noise lattice cell: noise works in float32, so larger
        # coordinates would quantise the terrain (at ~250, into 0.1 mm steps)
        offset = np.empty(2)
        uniforms(self.seed, offset)  # numpy.random.default_rng(seed).uniform(0, 1, 2)
        self._ox, self._oy = float(offset[0]), float(offset[1])
        self._base = self.seed % 256
        self.x, self.y = grid_axes(self.bounds, self.h)
        raw = np.empty((self.x.size, self.y.size))
        inv_scale = 1.0 / self.scale  # as the compiled terrain evaluates points
        pnoise2_smooth_grid(
            self.x * inv_scale + self._ox,
            self.y * inv_scale + self._oy,
            self.octaves,
            self.persistence,
            self.lacunarity,
            self.REPEAT,
            self._base,
            raw,
        )
        self._low, self._inv_span = _normalise(raw)
        #: ``T`` on the normalisation grid ``(x, y)``, shape ``(len(x), len(y))``.
        self.grid_values = raw
        self._compiled: CompiledTerrain | None = None

    @property
    def params(self) -> dict[str, Any]:
        """The generator's parameters (JSON-serialisable)."""
        return {
            "generator": "perlin",
            "bounds": list(self.bounds),
            "octaves": self.octaves,
            "seed": self.seed,
            "scale": self.scale,
            "persistence": self.persistence,
            "lacunarity": self.lacunarity,
            "h": self.h,
        }

    def compiled(self) -> CompiledTerrain:
        """The terrain for the compiled kernels (:mod:`trav_env.compiled_terrain`)."""
        if self._compiled is None:
            self._compiled = CompiledTerrain.perlin(
                octaves=self.octaves,
                persistence=self.persistence,
                lacunarity=self.lacunarity,
                repeat=self.REPEAT,
                base=self._base,
                scale=self.scale,
                offset=(self._ox, self._oy),
                low=self._low,
                inv_span=self._inv_span,
                gradient_bound=pnoise2_gradient_bound(
                    self.octaves, self.persistence, self.lacunarity
                ),
            )
        return self._compiled

    def __call__(self, x: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
        return _evaluate(self.compiled(), x, y)

    def value_at(self, x: float, y: float) -> float:
        c = self.compiled()
        return terrain_value_and_gradient(c.params, c.values, c.x, c.y, float(x), float(y))[0]


# ---------------------------------------------------------------------------
# elevation


def elevation_to_traversability(
    heights: ArrayLike,
    h: float,
    slope_limit: float = 0.5,
    roughness_limit: float = 0.05,
    step_limit: float = 0.3,
    window: int = 3,
) -> NDArray[np.float64]:
    """Traversability from a digital elevation model: the operator of Assumption 1.

    ``T = clip(max(slope / slope_limit, roughness / roughness_limit,
    step / step_limit), 0, 1)``, computed per node over a ``window x window``
    neighbourhood (edges replicated), where

    * ``slope`` is ``|grad z|`` (rise over run, dimensionless) of the least-squares
      plane fitted to the window;
    * ``roughness`` is the RMS residual of that plane fit, metres;
    * ``step`` is the height range ``max z - min z`` within the window (clipped
      to the grid), metres.

    Each term is scaled by the robot's limit, so ``T = 1`` where any one of them
    reaches it (non-traversable) and ``T = 0`` on flat, smooth ground. Every term
    is a continuous function of the heights, hence so is ``T``. At the border the
    plane fit extends the grid by linear extrapolation (``z[-k] = 2 z[0] - z[k]``),
    which continues a plane exactly.

    Args:
        heights: elevation in metres on a grid of spacing ``h``, shape ``(nx, ny)``.
        h: grid spacing in metres.
        slope_limit: steepest slope the robot climbs (rise over run).
        roughness_limit: largest RMS roughness it crosses, metres.
        step_limit: highest step it climbs, metres.
        window: odd neighbourhood size in nodes, >= 3.
    """
    try:
        z = np.asarray(heights, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"heights must be a 2-D grid of numbers, got {heights!r}") from None
    if z.ndim != 2 or min(z.shape) < 2:
        raise ValueError(
            f"heights must be a 2-D grid with at least 2 x 2 nodes, got shape {z.shape}"
        )
    if z.size > MAX_GRID_NODES:
        raise ValueError(
            f"heights: a {z.shape[0]} x {z.shape[1]} grid has more than MAX_GRID_NODES = "
            f"{MAX_GRID_NODES} nodes"
        )
    if not np.all(np.isfinite(z)):
        bad = int(np.count_nonzero(~np.isfinite(z)))
        raise ValueError(f"heights contain {bad} NaN or infinite values")
    for name, value in (
        ("h", h),
        ("slope_limit", slope_limit),
        ("roughness_limit", roughness_limit),
        ("step_limit", step_limit),
    ):
        number = not isinstance(value, bool) and isinstance(value, (int, float, np.number))
        if not (number and np.isfinite(value) and value > 0):
            unit = " of metres" if name == "h" else ""
            raise ValueError(f"{name} must be a positive number{unit}, got {value!r}")
    if (
        isinstance(window, bool)
        or not isinstance(window, (int, np.integer))
        or window < 3
        or window % 2 == 0
    ):
        raise ValueError(f"window must be an odd integer >= 3, got {window!r}")
    if window // 2 >= min(z.shape):
        raise ValueError(f"window {window} is too large for a grid of shape {z.shape}")

    # Border: for the plane fit the grid is extended by linear extrapolation (odd
    # reflection, z[-k] = 2 z[0] - z[k]), which continues any plane exactly, so a
    # tilted plane scores the same at the border as inside; the step uses only real
    # heights. Heights are centred first so large elevations cost no precision.
    r = window // 2
    zp = np.pad(z - z.mean(), r, mode="reflect", reflect_type="odd")
    inner = (slice(r, r + z.shape[0]), slice(r, r + z.shape[1]))

    def mean(a: NDArray[np.float64]) -> NDArray[np.float64]:
        return ndimage.uniform_filter(a, size=window, mode="nearest")[inner]

    # local coordinates: use the node offsets within the window (a plane fit
    # z ~ a + b u + c v with u, v in metres, centred, so the normal equations decouple);
    # the window means of z * u and z * v, separably: u varies along axis 0 only, v along 1
    offsets = (np.arange(window) - r) * h
    su2 = float(np.mean(offsets**2))
    weights = offsets / window
    along_0 = ndimage.uniform_filter1d(zp, size=window, axis=1, mode="nearest")
    along_1 = ndimage.uniform_filter1d(zp, size=window, axis=0, mode="nearest")
    zu = ndimage.correlate1d(along_0, weights, axis=0, mode="nearest")[inner]  # mean of z * u
    zv = ndimage.correlate1d(along_1, weights, axis=1, mode="nearest")[inner]
    slope_x = zu / su2
    slope_y = zv / su2
    z_mean = mean(zp)
    z2_mean = mean(zp * zp)
    # residual variance of the plane fit: var(z) - b^2 var(u) - c^2 var(v)
    residual = np.maximum(z2_mean - z_mean**2 - (slope_x**2 + slope_y**2) * su2, 0.0)
    roughness = np.sqrt(residual)
    slope = np.hypot(slope_x, slope_y)
    step = ndimage.maximum_filter(z, size=window, mode="nearest") - ndimage.minimum_filter(
        z, size=window, mode="nearest"
    )
    score = np.maximum.reduce([slope / slope_limit, roughness / roughness_limit, step / step_limit])
    return np.clip(score, 0.0, 1.0)


# ---------------------------------------------------------------------------
# maps

_NPZ_KEYS = ("x", "y", "T")


@dataclass(frozen=True, eq=False)
class TraversabilityMap:
    """A terrain sampled on a uniform grid: what a planner or a policy perceives.

    Attributes:
        values: ``T`` in ``[0, 1]``, shape ``(nx, ny)``; ``values[i, j]`` at ``(x[i], y[j])``.
        x: node x coordinates in metres, shape ``(nx,)``, uniform spacing ``h``.
        y: node y coordinates in metres, shape ``(ny,)``, same spacing.
        params: the generator's parameters (JSON-serialisable), saved with the map.
    """

    values: NDArray[np.float64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    params: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        values, x, y, _ = validate_grid(self.values, self.x, self.y)
        if values.min() < 0.0 or values.max() > 1.0:
            raise ValueError(
                f"traversability values must lie in [0, 1], got range "
                f"[{values.min():.4g}, {values.max():.4g}]"
            )
        if not isinstance(self.params, Mapping):
            raise ValueError(f"params must be a mapping, got {type(self.params).__name__}")
        try:
            json.dumps(dict(self.params))
        except (TypeError, ValueError) as err:
            raise ValueError(f"params must be JSON-serialisable: {err}") from None
        for name, arr in (("values", values), ("x", x), ("y", y)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "params", dict(self.params))

    @property
    def h(self) -> float:
        """Grid spacing in metres."""
        return float(self.x[-1] - self.x[0]) / (self.x.size - 1)

    @property
    def bounds(self) -> Bounds:
        """``(x_min, x_max, y_min, y_max)`` in metres."""
        return (float(self.x[0]), float(self.x[-1]), float(self.y[0]), float(self.y[-1]))

    @property
    def shape(self) -> tuple[int, int]:
        return (self.x.size, self.y.size)

    @classmethod
    def from_terrain(
        cls, terrain: Terrain, h: float, bounds: ArrayLike | None = None
    ) -> TraversabilityMap:
        """Sample ``terrain`` on the grid of spacing ``h`` over ``bounds`` (default: its own)."""
        x, y = grid_axes(terrain.bounds if bounds is None else bounds, h)
        gx, gy = np.meshgrid(x, y, indexing="ij")
        params = dict(getattr(terrain, "params", {}))
        return cls(np.asarray(terrain(gx, gy), dtype=float), x, y, params)

    @classmethod
    def perlin(
        cls,
        octaves: int = 4,
        seed: int = 10,
        h: float = 0.2,
        bounds: ArrayLike = (-7.5, 7.5, -7.5, 7.5),
        **kwargs: Any,
    ) -> tuple[TraversabilityMap, PerlinTerrain]:
        """A Perlin map and its terrain; ``kwargs`` go to :class:`PerlinTerrain`."""
        terrain = PerlinTerrain(bounds=bounds, octaves=octaves, seed=seed, h=h, **kwargs)
        return cls._of_valid_grid(
            terrain.grid_values, terrain.x, terrain.y, terrain.params
        ), terrain

    @staticmethod
    def perlin_bank(size: int) -> PerlinMaker:
        """:meth:`perlin` keeping the last ``size`` maps it made in memory (LRU): a map made
        again is the same immutable object, bitwise what :meth:`perlin` makes. One bank per
        ``size``, shared by every caller in the process (the envs of a vector env). A map
        of the default grid (76 x 76 nodes) and its terrain take about 50 kB."""
        if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1:
            raise ValueError(f"a terrain bank's size must be an integer >= 1, got {size!r}")
        return _perlin_bank(int(size))

    @classmethod
    def _of_valid_grid(
        cls,
        values: NDArray[np.float64],
        x: NDArray[np.float64],
        y: NDArray[np.float64],
        params: Mapping[str, Any],
    ) -> TraversabilityMap:
        """A map of arrays the package made itself (a generator's grid, already valid: uniform
        axes of :func:`grid_axes`, finite values in ``[0, 1]``, JSON-able params), without
        re-checking them: a random scenario's reset makes one."""
        self = object.__new__(cls)
        for name, arr in (("values", values), ("x", x), ("y", y)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "params", dict(params))
        return self

    def terrain(self) -> RasterTerrain:
        """The map as a terrain (bilinear between nodes), for maps that come from data."""
        return RasterTerrain(self.values, self.x, self.y)

    def save(self, path: str | os.PathLike[str], **extra: ArrayLike) -> None:
        """Write ``x``, ``y``, ``T``, ``params`` (JSON) and the ``extra`` arrays to an
        ``.npz`` file, atomically."""
        arrays = {
            "x": self.x,
            "y": self.y,
            "T": self.values,
            "params": np.array(json.dumps(dict(self.params))),
            **extra,
        }
        atomic_write(Path(path), lambda handle: np.savez(handle, **arrays))

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> TraversabilityMap:
        """Read a map written by :meth:`save` (or any ``.npz`` with ``x``, ``y``, ``T``).

        Raises:
            FileNotFoundError: if there is no file at ``path``.
            ValueError: naming the file, for a file that is not such a map (not an
                ``.npz``, truncated or corrupt, too large, missing arrays, bad values).
        """
        arrays = read_npz(path, required=_NPZ_KEYS)
        try:
            x, y, values = (np.asarray(arrays[k], dtype=float) for k in _NPZ_KEYS)
            params = json.loads(str(arrays["params"])) if "params" in arrays else {}
            return cls(values, x, y, params)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{path}: not a traversability map ({err})") from None

    @classmethod
    def from_image(
        cls,
        path: str | os.PathLike[str],
        bounds: ArrayLike,
        kind: Literal["traversability", "dem"] = "traversability",
        height_range: tuple[float, float] = (0.0, 1.0),
        **dem_limits: float,
    ) -> TraversabilityMap:
        """Load a grayscale PNG or TIFF as a map.

        The image's columns run along x and its rows along y, top row at
        ``y_max`` (as a map is drawn). Its pixel grid must fit ``bounds`` with
        equal spacing on both axes. ``kind="traversability"`` scales pixel
        intensities to ``[0, 1]`` by the image type's full range (8/16 bit) or,
        for float images, takes them as they are; ``kind="dem"`` maps the
        intensity range linearly onto ``height_range`` metres and applies
        :func:`elevation_to_traversability` with ``dem_limits``.
        """
        import warnings

        from PIL import Image, UnidentifiedImageError

        if kind not in ("traversability", "dem"):
            raise ValueError(f"kind must be 'traversability' or 'dem', got {kind!r}")
        b = check_bounds(bounds)
        try:
            lo, hi = (float(v) for v in height_range)
        except (TypeError, ValueError):
            lo = hi = float("nan")
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise ValueError(f"height_range must be 2 finite heights, metres, got {height_range!r}")
        known = ("slope_limit", "roughness_limit", "step_limit", "window")
        unknown = sorted(set(dem_limits) - set(known))
        if unknown:
            raise ValueError(f"unknown DEM limits {unknown}: give some of {', '.join(known)}")
        path = Path(path)
        try:
            with warnings.catch_warnings():
                # PIL's own bomb warning (at 89 M pixels) is moot: the limit here is lower
                warnings.simplefilter("ignore", Image.DecompressionBombWarning)
                image = Image.open(path)
            with image:
                # the size comes from the header: check it before decoding any pixel
                width, height = image.size
                if width * height > MAX_GRID_NODES:
                    raise ValueError(
                        f"{path}: a {width} x {height} image ({width * height} pixels) gives "
                        f"more than MAX_GRID_NODES = {MAX_GRID_NODES} map nodes"
                    )
                mode = image.mode
                pixels = np.asarray(image)
        except Image.DecompressionBombError as err:  # beyond PIL's own limit, at open
            raise ValueError(
                f"{path}: image too large ({err}); the limit is MAX_GRID_NODES = "
                f"{MAX_GRID_NODES} pixels"
            ) from None
        except UnidentifiedImageError:
            raise ValueError(f"{path}: not a readable image") from None
        except FileNotFoundError:
            raise
        except OSError as err:  # truncated or corrupt image data
            raise ValueError(f"{path}: unreadable image ({err})") from None
        if mode == "P" or pixels.ndim != 2:
            raise ValueError(
                f"{path}: expected a single-channel grayscale image, got mode {mode!r}"
            )
        if np.issubdtype(pixels.dtype, np.integer):
            full = float(np.iinfo(pixels.dtype).max)
            if mode.startswith("I") and pixels.max() <= 65535 and pixels.dtype != np.uint8:
                full = 65535.0
            unit = pixels.astype(float) / full
        else:
            unit = pixels.astype(float)
        # image rows go from y_max down to y_min: flip and transpose to values[i, j] at (x[i], y[j])
        grid = np.ascontiguousarray(unit[::-1, :].T)
        nx, ny = grid.shape
        if nx < 2 or ny < 2:
            raise ValueError(f"{path}: image must be at least 2 x 2 pixels, got {pixels.shape}")
        hx, hy = (b[1] - b[0]) / (nx - 1), (b[3] - b[2]) / (ny - 1)
        if not np.isclose(hx, hy, rtol=1e-6):
            raise ValueError(
                f"{path}: a {ny} x {nx} image over bounds {b} gives unequal spacing "
                f"hx={hx:g}, hy={hy:g} m"
            )
        x = b[0] + hx * np.arange(nx)
        y = b[2] + hx * np.arange(ny)
        params: dict[str, Any] = {
            "generator": f"image:{kind}",
            "source": path.name,
            "bounds": list(b),
        }
        if kind == "traversability":
            values = grid
        else:
            heights = lo + (hi - lo) * grid
            values = elevation_to_traversability(heights, hx, **dem_limits)
            params.update(height_range=[lo, hi], **dem_limits)
        try:
            return cls(values, x, y, params)
        except ValueError as err:
            raise ValueError(f"{path}: {err}") from None

    @classmethod
    def from_dem(
        cls,
        path: str | os.PathLike[str],
        cell_size: float | tuple[float, float] | None = None,
        *,
        bounds: ArrayLike = PAPER.bounds,
        h: float = PAPER.h,
        scale: float = 1.0,
        offset: tuple[float, float] | None = None,
        nodata: float | None = None,
        **limits: Any,
    ) -> TraversabilityMap:
        """The map of a window of a digital elevation model over ``bounds``.

        ``path`` is a GeoTIFF (through rasterio: ``pip install "trav-env[geo]"``; metres
        per cell from its transform, a geographic CRS's degrees converted at the window's
        latitude) or an ``.npy``/``.npz`` array ``[row, col]`` (row 0 north) with
        ``cell_size`` metres per cell. The window covers ``bounds`` at ``scale`` env metres
        per DEM metre (elevation scaled alike, so slopes are kept), its south-west corner
        ``offset`` metres from the raster's south-west node (None: centred); only its cells
        are read. No-data cells (``nodata`` for arrays) are non-traversable. ``limits``:
        :class:`trav_env.dem.DemLimits` (slope, roughness, step, footprint, fine).

        The map samples the true terrain of :func:`trav_env.dem.dem_window` (which returns
        both) at its nodes: :func:`elevation_to_traversability` of the bicubic spline of the
        elevation on a raster ``fine`` times finer than ``h``.

        Raises:
            FileNotFoundError: no file at ``path``.
            ModuleNotFoundError: a GeoTIFF without rasterio (``name="rasterio"``).
            ValueError: naming the file and the fault: no CRS or cell size, all no-data,
                NaN, not 2-D, smaller than the window (:func:`trav_env.dem.read_dem`).
        """
        from trav_env.dem import dem_window  # the DEM module builds on this one

        traversability_map, _ = dem_window(
            path,
            cell_size,
            bounds=bounds,
            h=h,
            scale=scale,
            offset=offset,
            nodata=nodata,
            **limits,
        )
        return traversability_map


#: What makes a Perlin map and its terrain: :meth:`TraversabilityMap.perlin` or a bank of it.
PerlinMaker = Callable[..., tuple[TraversabilityMap, PerlinTerrain]]


@functools.cache
def _perlin_bank(size: int) -> PerlinMaker:
    return functools.lru_cache(maxsize=size)(TraversabilityMap.perlin)
