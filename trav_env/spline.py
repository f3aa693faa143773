"""Uniform cubic bivariate B-spline surface of a traversability map (paper, section II).

The surface is the tensor product of uniform cubic B-splines on the map's node
grid, evaluated in the matrix form of eq. (6): in the cell ``[x_i, x_{i+1}] x
[y_j, y_{j+1}]`` with local parameters ``t = (x - x_i)/h`` and ``s = (y - y_j)/h``,

    S(x, y) = [1 t t^2 t^3] M P M^T [1 s s^2 s^3]^T,

where ``M`` is the constant basis matrix of eq. (6) and ``P`` the 4 x 4 block of
control points ``c[i-1 .. i+2, j-1 .. j+2]``. Derivatives (eqs. 4-5) differentiate
the power vectors; they are exact, not finite differences.

Index convention (as everywhere in :mod:`trav_env`): ``values[i, j]`` is ``T`` at
``(x[i], y[j])``; control point ``c[i, j]`` belongs to the same node.

Border: a uniform cubic spline over ``n`` nodes needs one control point beyond
each end of each axis. With ``fit="paper"`` they are extrapolated linearly,
``c[-1] = 2 c[0] - c[1]``, which makes the surface's second derivative across
the border zero and its border values equal to the data. With
``fit="interpolate"`` they are the extra unknowns of the interpolation system,
closed by the *not-a-knot* condition (the third derivative is continuous at the
second and the second-to-last node), which keeps the O(h^4) accuracy up to the
border. Outside the node rectangle the surface continues the polynomial of the
nearest border cell (as :class:`scipy.interpolate.NdBSpline` extrapolates).
"""

from __future__ import annotations

import copy
import functools
import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Literal

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import solve_banded

from trav_env.maps import Terrain, TraversabilityMap, validate_grid

if TYPE_CHECKING:
    from scipy.interpolate import NdBSpline

__all__ = [
    "BASIS_MATRIX",
    "BSplineSurface",
    "Fit",
    "SplineErrorReport",
    "evaluate_kernel",
    "surface_point",
]

Fit = Literal["paper", "interpolate"]

#: The uniform cubic B-spline basis matrix of eq. (6), including its factor 1/6.
BASIS_MATRIX: NDArray[np.float64] = (
    np.array(
        [
            [1.0, 4.0, 1.0, 0.0],
            [-3.0, 0.0, 3.0, 0.0],
            [3.0, -6.0, 3.0, 0.0],
            [-1.0, 3.0, -3.0, 1.0],
        ]
    )
    / 6.0
)


@numba.njit(cache=True)
def _weights(t: float, m: NDArray[np.float64], a: int) -> tuple[float, float, float]:
    """Column ``a`` of ``[1 t t^2 t^3] M`` (eq. (6)) and its first two t-derivatives."""
    return (
        m[0, a] + t * (m[1, a] + t * (m[2, a] + t * m[3, a])),
        m[1, a] + t * (2.0 * m[2, a] + 3.0 * t * m[3, a]),
        2.0 * m[2, a] + 6.0 * t * m[3, a],
    )


@numba.njit(cache=True)
def surface_point(
    coef: NDArray[np.float64], x0: float, y0: float, inv_h: float, px: float, py: float
) -> tuple[float, float, float, float, float, float]:
    """The surface of ``coef`` at one point: ``(S, dS/dx, dS/dy, d2S/dx2, d2S/dxdy, d2S/dy2)``.

    The pointwise implementation of the cubic B-spline surface (eq. (6)): in the cell of
    ``(px, py)`` (the nearest border cell outside the grid), ``S = w(t) P w(s)^T`` with
    ``w(t) = [1 t t^2 t^3] M``, ``P`` the cell's 4 x 4 control points; the derivatives
    differentiate the power vectors (exact). Numba code (e.g. an environment's step
    kernel) calls it directly with :attr:`BSplineSurface.coefficients`. On a whole refined
    grid, :meth:`BSplineSurface.sample` applies the same ``w(t)`` row by row.

    Args:
        coef: padded control points, shape ``(nx + 2, ny + 2)``.
        x0, y0: coordinates of the first map node, metres.
        inv_h: ``1 / h``, the inverse node spacing, 1/m.
        px, py: the point, metres, finite (not checked).
    """
    nx = coef.shape[0] - 2
    ny = coef.shape[1] - 2
    m = BASIS_MATRIX
    u = (px - x0) * inv_h
    i = min(max(int(np.floor(u)), 0), nx - 2)
    t = u - i
    v = (py - y0) * inv_h
    j = min(max(int(np.floor(v)), 0), ny - 2)
    s = v - j
    value = d_x = d_y = d_xx = d_xy = d_yy = 0.0
    for a in range(4):
        wx0, wx1, wx2 = _weights(t, m, a)
        r0 = r1 = r2 = 0.0  # row a of P times w(s) and its s-derivatives
        for b in range(4):
            c = coef[i + a, j + b]
            wy0, wy1, wy2 = _weights(s, m, b)
            r0 += c * wy0
            r1 += c * wy1
            r2 += c * wy2
        value += wx0 * r0
        d_x += wx1 * r0
        d_y += wx0 * r1
        d_xx += wx2 * r0
        d_xy += wx1 * r1
        d_yy += wx0 * r2
    h2 = inv_h * inv_h
    return value, d_x * inv_h, d_y * inv_h, d_xx * h2, d_xy * h2, d_yy * h2


@numba.njit(cache=True)
def evaluate_kernel(
    coef: NDArray[np.float64],
    x0: float,
    y0: float,
    inv_h: float,
    px: NDArray[np.float64],
    py: NDArray[np.float64],
    order: int,
    out: NDArray[np.float64],
) -> None:
    """:func:`surface_point` at points ``(px[k], py[k])`` into ``out[:, k]``.

    Args:
        coef, x0, y0, inv_h: as :func:`surface_point`.
        px, py: point coordinates, metres, shape ``(K,)``, finite (not checked).
        order: 0 (value), 1 (and gradient) or 2 (and Hessian).
        out: filled in place, shape ``(1, K)``, ``(3, K)`` or ``(6, K)`` at least: rows
            ``T``; then ``dT/dx, dT/dy`` (1/m) if ``order >= 1``; then ``d2T/dx2,
            d2T/dxdy, d2T/dy2`` (1/m^2) if ``order >= 2``.
    """
    for k in range(px.shape[0]):
        value, d_x, d_y, d_xx, d_xy, d_yy = surface_point(coef, x0, y0, inv_h, px[k], py[k])
        out[0, k] = value
        if order >= 1:
            out[1, k] = d_x
            out[2, k] = d_y
        if order >= 2:
            out[3, k] = d_xx
            out[4, k] = d_xy
            out[5, k] = d_yy


@functools.lru_cache(maxsize=16)
def _not_a_knot_system(n: int) -> NDArray[np.float64]:
    """Banded form (4 sub-, 4 super-diagonals) of the interpolation system of one axis,
    read-only (one per ``n``, cached).

    Unknowns ``c[-1] .. c[n]``; rows: not-a-knot at node 1, ``(c[k-1] + 4 c[k] +
    c[k+1]) / 6 = f[k]`` for ``k = 0 .. n-1``, not-a-knot at node ``n-2``.
    """
    size = n + 2
    dense = np.zeros((size, size))
    dense[0, 0:5] = [1.0, -4.0, 6.0, -4.0, 1.0]
    for k in range(n):
        dense[k + 1, k : k + 3] = [1.0 / 6.0, 4.0 / 6.0, 1.0 / 6.0]
    dense[size - 1, size - 5 :] = [1.0, -4.0, 6.0, -4.0, 1.0]
    lower = upper = 4
    banded = np.zeros((lower + upper + 1, size))
    for j in range(size):
        for i in range(max(0, j - upper), min(size, j + lower + 1)):
            banded[upper + i - j, j] = dense[i, j]
    banded.setflags(write=False)
    return banded


def _interpolation_coefficients(values: NDArray[np.float64]) -> NDArray[np.float64]:
    """Control points (padded) whose surface passes through ``values`` at the nodes."""
    nx, ny = values.shape
    rhs = np.zeros((nx + 2, ny))
    rhs[1:-1] = values
    along_x = solve_banded((4, 4), _not_a_knot_system(nx), rhs)
    rhs = np.zeros((ny + 2, nx + 2))
    rhs[1:-1] = along_x.T
    return np.ascontiguousarray(solve_banded((4, 4), _not_a_knot_system(ny), rhs).T)


@numba.njit(cache=True)
def _paper_coefficients(values: NDArray[np.float64]) -> NDArray[np.float64]:
    """Control points equal to the map values, padded by linear extrapolation
    (``c[-1] = 2 c[0] - c[1]`` on each side, rows then columns; numpy's odd reflection).
    Every reset of an env fits one: compiled, one pass."""
    nx, ny = values.shape
    if nx < 2 or ny < 2:
        raise ValueError("the paper's fit needs at least 2 nodes on each axis")
    coef = np.empty((nx + 2, ny + 2))
    coef[1:-1, 1:-1] = values
    for j in range(ny):
        coef[0, j + 1] = 2.0 * values[0, j] - values[1, j]
        coef[nx + 1, j + 1] = 2.0 * values[nx - 1, j] - values[nx - 2, j]
    for i in range(nx + 2):
        coef[i, 0] = 2.0 * coef[i, 1] - coef[i, 2]
        coef[i, ny + 1] = 2.0 * coef[i, ny] - coef[i, ny - 1]
    return coef


def _sampling_weights(
    axis: NDArray[np.float64], k: int
) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]:
    """``k`` points per cell of ``axis`` (its last node too): each point's cell ``i`` (its
    control points ``i .. i + 3`` of the padded ones), its weights ``w(t)`` (shape ``(points,
    4)``) and the points, metres."""
    n = axis.size
    index = np.arange(k * (n - 1) + 1)
    cells = np.minimum(index // k, n - 2)  # the last node: t = 1 in the last cell
    t = index / k - cells
    return (
        cells,
        np.vander(t, 4, increasing=True) @ BASIS_MATRIX,
        np.linspace(axis[0], axis[-1], t.size),
    )


@numba.njit(cache=True)
def _sample_kernel(
    coef: NDArray[np.float64],
    cells_x: NDArray[np.intp],
    w_x: NDArray[np.float64],
    cells_y: NDArray[np.intp],
    w_y: NDArray[np.float64],
    out: NDArray[np.float64],
) -> None:
    """``out[r, q] = w_x[r] P w_y[q]^T``, ``P`` the 4 x 4 control points of the cell of point
    ``(r, q)`` (:func:`_sampling_weights`): the rows of ``coef`` weighted along x, then
    their columns along y."""
    along_x = np.zeros(coef.shape[1])
    for r in range(cells_x.size):
        along_x[:] = 0.0
        for a in range(4):
            along_x += w_x[r, a] * coef[cells_x[r] + a]
        for q in range(cells_y.size):
            j = cells_y[q]
            out[r, q] = (
                w_y[q, 0] * along_x[j]
                + w_y[q, 1] * along_x[j + 1]
                + w_y[q, 2] * along_x[j + 2]
                + w_y[q, 3] * along_x[j + 3]
            )


@dataclass(frozen=True)
class SplineErrorReport:
    """Measured approximation error of a spline against the map and the terrain.

    ``node_max_error`` is Prop. 1's ``E_max``: max over nodes of ``|T - S|``.
    ``dense_max_error`` and ``dense_rms_error`` compare ``S`` with the terrain on
    a grid ``oversample`` times finer than the map. ``prop1_holds`` tells
    whether the dense sup error is at most ``E_max`` (Prop. 1's claim).
    ``suggested_epsilon`` is the margin of eqs. (13)-(15) this measurement
    supports: the dense sup error, since that is what a plan actually faces.
    """

    fit: str
    h: float
    node_max_error: float
    dense_max_error: float
    dense_rms_error: float
    oversample: int
    prop1_holds: bool
    suggested_epsilon: float

    def as_dict(self) -> dict[str, float | int | str | bool]:
        return asdict(self)


class BSplineSurface:
    """Cubic B-spline surface ``S(x, y)`` of a map on a uniform grid.

    Args:
        values: map values, shape ``(nx, ny)``, ``values[i, j]`` at ``(x[i], y[j])``.
        x: node x coordinates in metres, shape ``(nx,)``, uniform spacing ``h``.
        y: node y coordinates in metres, shape ``(ny,)``, the same spacing ``h``.
        fit: ``"paper"`` (control points are the map values: O(h^2), does not
            pass through the data) or ``"interpolate"`` (passes through the data:
            O(h^4) on smooth data).
    """

    def __init__(self, values: ArrayLike, x: ArrayLike, y: ArrayLike, fit: Fit = "paper") -> None:
        values, x, y, h = validate_grid(values, x, y)
        self._fit_grid(values, x, y, h, fit)

    def _fit_grid(
        self,
        values: NDArray[np.float64],
        x: NDArray[np.float64],
        y: NDArray[np.float64],
        h: float,
        fit: Fit,
    ) -> None:
        if fit == "paper":
            coef = _paper_coefficients(values)
        elif fit == "interpolate":
            if min(values.shape) < 4:
                raise ValueError(
                    f"fit='interpolate' needs at least 4 nodes per axis, got shape {values.shape}"
                )
            coef = _interpolation_coefficients(values)
        else:
            raise ValueError(f"fit must be 'paper' or 'interpolate', got {fit!r}")
        self.x: NDArray[np.float64] = x
        self.y: NDArray[np.float64] = y
        self.h: float = h
        self.fit: Fit = fit
        #: Control points, shape ``(nx + 2, ny + 2)``: ``coefficients[i + 1, j + 1]``
        #: belongs to node ``(x[i], y[j])``, the outer ring is the border padding.
        self.coefficients: NDArray[np.float64] = coef
        self._x0 = float(x[0])
        self._y0 = float(y[0])
        self._inv_h = 1.0 / h

    @classmethod
    def from_map(cls, traversability_map: TraversabilityMap, fit: Fit = "paper") -> BSplineSurface:
        """The surface of a :class:`~trav_env.maps.TraversabilityMap` (a valid grid already)."""
        self = object.__new__(cls)
        m = traversability_map
        self._fit_grid(m.values, m.x, m.y, m.h, fit)
        return self

    def smoothed(self, sigma: float) -> BSplineSurface:
        """This surface with its control points Gaussian-filtered, ``sigma`` in metres.

        The surface is linear in its control points, so this is the surface convolved with
        a Gaussian of standard deviation ``sigma`` sampled on the lattice (same knots, same
        bounds, same fit label): fine detail below ``sigma`` is averaged out, values stay
        in the range of the original control points. The border padding is filtered with
        the rest (``mode="nearest"`` beyond it).

        Raises:
            ValueError: if ``sigma`` is not a non-negative number.
        """
        from scipy.ndimage import gaussian_filter

        if not (isinstance(sigma, (int, float)) and math.isfinite(sigma) and sigma >= 0):
            raise ValueError(f"sigma must be a non-negative number of metres, got {sigma!r}")
        surface = copy.copy(self)
        surface.coefficients = gaussian_filter(self.coefficients, sigma / self.h, mode="nearest")
        return surface

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the node grid, metres."""
        return (float(self.x[0]), float(self.x[-1]), float(self.y[0]), float(self.y[-1]))

    def _run(self, x: ArrayLike, y: ArrayLike, order: int) -> tuple[NDArray[np.float64], ...]:
        if (
            isinstance(x, np.ndarray)
            and isinstance(y, np.ndarray)
            and x.ndim == 1
            and x.shape == y.shape
            and x.dtype == y.dtype == np.float64
        ):  # the common case (e.g. a trajectory's columns): no broadcasting, no copies
            shape, px, py = x.shape, x, y
        else:
            xa, ya = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
            shape = xa.shape
            px = np.ascontiguousarray(xa).reshape(-1)
            py = np.ascontiguousarray(ya).reshape(-1)
        if not (np.all(np.isfinite(px)) and np.all(np.isfinite(py))):
            raise ValueError("spline evaluation points must be finite (got NaN or inf)")
        out = np.empty((1 + 2 * order + (order == 2), px.size))
        evaluate_kernel(self.coefficients, self._x0, self._y0, self._inv_h, px, py, order, out)
        return tuple(row.reshape(shape) for row in out)

    def value(self, x: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
        """``S(x, y)`` on arrays of any (broadcast) shape; coordinates in metres."""
        return self._run(x, y, 0)[0]

    def gradient(
        self, x: ArrayLike, y: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(dS/dx, dS/dy)`` in 1/metre, eqs. (4a)-(4b)."""
        _, gx, gy = self._run(x, y, 1)
        return gx, gy

    def value_and_gradient(
        self, x: ArrayLike, y: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``(S, dS/dx, dS/dy)`` in one pass."""
        value, gx, gy = self._run(x, y, 1)
        return value, gx, gy

    def hessian(
        self, x: ArrayLike, y: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``(d2S/dx2, d2S/dxdy, d2S/dy2)`` in 1/metre^2."""
        _, _, _, hxx, hxy, hyy = self._run(x, y, 2)
        return hxx, hxy, hyy

    def derivatives(self, x: ArrayLike, y: ArrayLike) -> tuple[NDArray[np.float64], ...]:
        """``(S, dS/dx, dS/dy, d2S/dx2, d2S/dxdy, d2S/dy2)`` in one pass (units as above)."""
        return self._run(x, y, 2)

    def value_and_gradient_at(self, x: float, y: float) -> tuple[float, float, float]:
        """Scalar fast path of :meth:`value_and_gradient` for one point (no array overhead)."""
        value, d_x, d_y, _, _, _ = surface_point(
            self.coefficients, self._x0, self._y0, self._inv_h, float(x), float(y)
        )
        return value, d_x, d_y

    def value_at(self, x: float, y: float) -> float:
        """Scalar fast path of :meth:`value`."""
        return self.value_and_gradient_at(x, y)[0]

    def sample(
        self, upsampling: int
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``S`` on the node grid refined ``upsampling`` times per cell and axis: ``(values,
        x, y)``, ``values`` of shape ``(upsampling * (nx - 1) + 1, upsampling * (ny - 1) +
        1)``, axes in metres. The weights ``w(t) = [1 t t^2 t^3] M`` of :func:`surface_point`
        applied along x, then along y (compiled, four products per point and axis)."""
        integral = isinstance(upsampling, (int, np.integer)) and not isinstance(upsampling, bool)
        if not (integral and upsampling >= 1):
            raise ValueError(f"upsampling must be an integer >= 1, got {upsampling!r}")
        cells_x, w_x, x = _sampling_weights(self.x, int(upsampling))
        cells_y, w_y, y = _sampling_weights(self.y, int(upsampling))
        values = np.empty((x.size, y.size))
        _sample_kernel(self.coefficients, cells_x, w_x, cells_y, w_y, values)
        return values, x, y

    @property
    def knots(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Full knot vectors ``(tx, ty)`` in the convention of scipy (``len = n + 6``)."""
        tx = self._x0 + self.h * np.arange(-3, self.x.size + 3)
        ty = self._y0 + self.h * np.arange(-3, self.y.size + 3)
        return tx, ty

    def to_scipy(self) -> NdBSpline:
        """An equal :class:`scipy.interpolate.NdBSpline` (same knots and coefficients)."""
        from scipy.interpolate import NdBSpline

        return NdBSpline(self.knots, self.coefficients, k=3)

    def error_report(self, terrain: Terrain, oversample: int = 8) -> SplineErrorReport:
        """Measure the approximation error against ``terrain`` (Prop. 1, eq. 15).

        ``E_max`` uses the terrain at the nodes (the discrete map); the dense sup
        error uses ``oversample`` samples per cell and axis over the whole grid.
        """
        if oversample < 1:
            raise ValueError(f"oversample must be >= 1, got {oversample}")
        gx, gy = np.meshgrid(self.x, self.y, indexing="ij")
        node_error = np.abs(np.asarray(terrain(gx, gy)) - self.value(gx, gy))
        dense_x = np.linspace(self.x[0], self.x[-1], oversample * (self.x.size - 1) + 1)
        dense_y = np.linspace(self.y[0], self.y[-1], oversample * (self.y.size - 1) + 1)
        dx, dy = np.meshgrid(dense_x, dense_y, indexing="ij")
        dense_error = np.abs(np.asarray(terrain(dx, dy)) - self.value(dx, dy))
        node_max = float(node_error.max())
        dense_max = float(dense_error.max())
        return SplineErrorReport(
            fit=self.fit,
            h=self.h,
            node_max_error=node_max,
            dense_max_error=dense_max,
            dense_rms_error=float(np.sqrt(np.mean(dense_error**2))),
            oversample=oversample,
            prop1_holds=bool(dense_max <= node_max + 1e-12),
            suggested_epsilon=dense_max,
        )
