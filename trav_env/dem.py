"""Terrains from digital elevation models (DEMs): the real-terrain family and a user's DEM.

A DEM is elevation in metres on a grid of cells (a GeoTIFF, an ``.npy``/``.npz`` array,
or one of the two real DEMs matplotlib ships). A rectangle of it, a *window*, becomes a
terrain over the env's domain:

* **Scaling.** A window of ``W_x x W_y`` real metres is mapped onto the domain ``bounds``
  by one horizontal factor ``s`` (env metres per real metre, ``W_x = (x_max - x_min) /
  s``), and elevations are multiplied by the same ``s``, so every slope (rise over run)
  is the real one. Lengths in the vertical shrink with it: a real roughness or step of
  ``d`` metres is ``s d`` env metres, and the limits of :class:`DemLimits` are in env
  metres. The shipped tiles use ``s = 1/60`` (Jacksboro: a 15 m domain is a 900 m
  window, a DEM cell 1.2 x 1.5 m) and ``s = 1/2000`` (topobathy: 30 km, a cell 1.2 m),
  so that the map grid (``h = 0.2`` m) resolves the DEM's cells and the perceived map's
  spline stays within the planner's margin ``epsilon`` of the truth, as on Perlin maps.
* **The truth.** The elevation is interpolated by a bicubic spline (interpolating,
  :class:`scipy.interpolate.RectBivariateSpline`), evaluated on a raster ``fine`` times
  finer than the map grid (spacing ``h / fine``), and turned into traversability by
  :func:`trav_env.maps.elevation_to_traversability` (slope, roughness and step over a
  square neighbourhood of side ``footprint``: the operator of the paper's Assumption 1)
  on that raster. The robot drives on the bilinear interpolation of this raster (a
  :class:`~trav_env.maps.RasterTerrain`, whose computed Lipschitz bound certifies the
  physics' events); the perceived map is the same raster at the map's nodes.
* **No data.** Cells without data (a raster's no-data value; at or below sea level on
  the topobathy tile: water) are non-traversable: ``T = max(T_elevation,
  smoothstep(clip(2 m, 0, 1)))`` with ``m`` the bicubic spline of the 0/1 no-data mask
  smoothed by a Gaussian of one cell (and raised to 1/2 on no-data nodes), so ``T = 1``
  on every no-data node and beyond the middle of a coast line, rising to it over about
  two cells with a continuous slope (a field the map's spline follows within the
  planner's margin). The elevation spline reads the nearest valid elevation there.

The **real-terrain family** (``terrain_seeds="dem-train" | "dem-val" | "dem-test"``):
the Jacksboro fault DEM (Tennessee, 403 x 344 cells of 3 arc-seconds, about 75 x 92 m)
and the topobathy DEM (British Columbia and Washington, 120 x 91 cells of 2 x 1.3
arc-minutes, about 2.4 km) are each cut into five east-west bands of DEM rows, from south
to north ``train, val, train, test, train``; each band is its own elevation grid (its
spline fitted to its rows only) and its windows lie inside it, so no test or validation
terrain shares a DEM cell with a training one. A band's windows lie on a lattice of
half a window's extent; topobathy windows with less than half land are left out. A
reset draws a tile, then one of its windows of the split, then a start and a goal as
for Perlin maps (:func:`trav_env.scenarios.random_scenario`'s rule), all from the
reset's generator: episode ``i`` of suite ``dem-test`` is ``reset(seed=i)``.
``terrain_seeds="train+dem-train"`` mixes families: each reset draws one of the ``+``
parts uniformly, then a terrain of it.
"""

from __future__ import annotations

import functools
import itertools
import math
import numbers
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage
from scipy.interpolate import RectBivariateSpline

from trav_env.maps import (
    MAX_GRID_NODES,
    RasterTerrain,
    TraversabilityMap,
    check_bounds,
    elevation_to_traversability,
    grid_axes,
)
from trav_env.paper import PAPER
from trav_env.scenarios import Scenario, _draw_endpoints, random_scenario
from trav_env.suites import DEM_SPLITS

__all__ = [
    "BAND_SPLITS",
    "DEM_TILES",
    "FAMILY_LIMITS",
    "DemLimits",
    "DemSplit",
    "DemWindow",
    "ElevationGrid",
    "TerrainMix",
    "check_terrain_source",
    "dem_window",
    "draw_scenario",
    "metres_per_degree",
    "raster_nodes",
    "read_dem",
    "split_windows",
    "terrain_family",
    "tile_bands",
    "tile_grid",
    "window_terrain",
    "window_truth",
]

#: File suffixes :func:`read_dem` reads.
DEM_SUFFIXES = (".tif", ".tiff", ".npy", ".npz")
#: Windows whose truth is kept in memory per process at least (LRU; about 0.8 MB each at
#: the default grid and fine = 4); the env's ``terrain_bank`` raises it.
WINDOW_CACHE = 96


# ---------------------------------------------------------------------------- geodesy


def metres_per_degree(latitude: float) -> tuple[float, float]:
    """``(metres per degree of longitude, metres per degree of latitude)`` at ``latitude``
    degrees on the WGS 84 ellipsoid (the usual cosine series, within a metre per degree)."""
    phi = math.radians(latitude)
    east = 111412.84 * math.cos(phi) - 93.5 * math.cos(3 * phi) + 0.118 * math.cos(5 * phi)
    north = 111132.954 - 559.822 * math.cos(2 * phi) + 1.175 * math.cos(4 * phi)
    return east, north


# ---------------------------------------------------------------------------- the operator


@dataclass(frozen=True)
class DemLimits:
    """How elevation becomes the traversability a robot drives on (paper, Assumption 1).

    Attributes:
        slope_limit: steepest slope the robot climbs, rise over run (scale-free).
        roughness_limit: largest RMS roughness it crosses, env metres.
        step_limit: highest step (height range within the footprint), env metres.
        footprint: side of the square neighbourhood the three are measured on, env metres.
        fine: truth raster nodes per map cell along each axis (>= 2): the truth's
            spacing is ``h / fine``.
    """

    slope_limit: float = 0.6
    roughness_limit: float = 0.02
    step_limit: float = 0.4
    footprint: float = 0.4
    fine: int = 4

    def __post_init__(self) -> None:
        for name in ("slope_limit", "roughness_limit", "step_limit", "footprint"):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, numbers.Real)
                or not (math.isfinite(value) and value > 0)
            ):
                raise ValueError(f"invalid {name}={value!r}: must be a positive number")
            object.__setattr__(self, name, float(value))
        if (
            isinstance(self.fine, bool)
            or not isinstance(self.fine, numbers.Integral)
            or not 2 <= self.fine <= 16
        ):
            raise ValueError(f"invalid fine={self.fine!r}: must be an integer in [2, 16]")
        object.__setattr__(self, "fine", int(self.fine))

    def window_nodes(self, h: float) -> int:
        """The footprint in truth raster nodes (odd, >= 3) at map spacing ``h``."""
        return 2 * max(1, round(self.footprint * self.fine / (2.0 * h))) + 1

    def as_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in ("slope_limit", "roughness_limit", "step_limit")} | {
            "footprint": self.footprint,
            "fine": self.fine,
        }


# ---------------------------------------------------------------------------- elevation grids


@dataclass(frozen=True, eq=False)
class ElevationGrid:
    """Elevation on a regular grid: ``elevation[i, j]`` metres at ``(x[i], y[j])``.

    ``x`` runs east and ``y`` north, metres from the grid's south-west node, each axis
    uniform (the two spacings may differ). ``nodata`` marks the nodes without data (their
    ``elevation`` is the nearest valid one), or is None.
    """

    elevation: NDArray[np.float64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    nodata: NDArray[np.bool_] | None = None
    name: str = "dem"

    @property
    def extent(self) -> tuple[float, float]:
        """``(east, north)`` extent of the grid's nodes, metres."""
        return float(self.x[-1] - self.x[0]), float(self.y[-1] - self.y[0])

    @functools.cached_property
    def spline(self) -> RectBivariateSpline:
        """The interpolating bicubic spline of the elevation."""
        return RectBivariateSpline(self.x, self.y, self.elevation, kx=3, ky=3, s=0)

    @functools.cached_property
    def mask(self) -> RectBivariateSpline | None:
        """The bicubic spline of the no-data mask smoothed by a Gaussian of one cell, at
        least 1/2 on the no-data nodes (None: no no-data node)."""
        if self.nodata is None or not self.nodata.any():
            return None
        cells = (1.0, 1.0)  # sigma in cells along x and y
        smooth = ndimage.gaussian_filter(self.nodata.astype(float), cells, mode="nearest")
        smooth[self.nodata] = np.maximum(smooth[self.nodata], 0.5)
        return RectBivariateSpline(self.x, self.y, smooth, kx=3, ky=3, s=0)

    def data_fraction(self, corner: tuple[float, float], size: tuple[float, float]) -> float:
        """The fraction of nodes with data in the rectangle ``corner + [0, size]``."""
        if self.nodata is None:
            return 1.0
        i = (self.x >= corner[0]) & (self.x <= corner[0] + size[0])
        j = (self.y >= corner[1]) & (self.y <= corner[1] + size[1])
        block = self.nodata[np.ix_(i, j)]
        return 1.0 - float(block.mean()) if block.size else 0.0


def _elevation_grid(
    rows: NDArray[np.float64],
    nodata: NDArray[np.bool_] | None,
    cell: tuple[float, float],
    name: str,
    source: str,
) -> ElevationGrid:
    """An :class:`ElevationGrid` from a raster ``rows[row, col]`` (row 0 at the north edge,
    columns eastward) of cells ``cell = (east, north)`` metres; ValueError naming
    ``source`` for a raster that is all no-data or too small for a bicubic spline."""
    z = np.asarray(rows, dtype=float)[::-1].T  # z[i, j]: column i eastward, row j northward
    mask = None if nodata is None else np.asarray(nodata, dtype=bool)[::-1].T
    if min(z.shape) < 4:
        raise ValueError(
            f"{source}: a DEM needs at least 4 x 4 cells (a bicubic spline), got "
            f"{rows.shape[0]} x {rows.shape[1]}"
        )
    if mask is not None:
        if mask.all():
            raise ValueError(f"{source}: every cell of the DEM window is no-data")
        if mask.any():  # the spline reads the nearest valid elevation there
            nearest = ndimage.distance_transform_edt(
                mask, return_distances=False, return_indices=True
            )
            z = z[tuple(nearest)]
        else:
            mask = None
    x = cell[0] * np.arange(z.shape[0])
    y = cell[1] * np.arange(z.shape[1])
    return ElevationGrid(np.ascontiguousarray(z), x, y, mask, name)


# ---------------------------------------------------------------------------- window -> terrain


def window_terrain(
    grid: ElevationGrid,
    corner: tuple[float, float],
    bounds: ArrayLike,
    h: float,
    scale: float,
    limits: DemLimits,
    params: Mapping[str, Any] | None = None,
) -> tuple[TraversabilityMap, RasterTerrain]:
    """The map and the true terrain of the window of ``grid`` whose south-west corner is
    ``corner`` (metres in the grid's coordinates), over ``bounds`` at map spacing ``h``,
    scaled by ``scale`` (env metres per real metre, elevation too; module doc).

    The truth is :func:`~trav_env.maps.elevation_to_traversability` of the scaled spline
    elevation on the raster of spacing ``h / limits.fine`` (its neighbourhoods reading the
    elevation beyond the window, so the window's edge is scored like its inside), with the
    no-data term; the map is that raster at the map's nodes, exactly.

    Raises:
        ValueError: if the window and its footprint margin do not fit in the grid.
    """
    b = check_bounds(bounds)
    x_map, y_map = grid_axes(b, h)
    fine = limits.fine
    hf = h / fine
    window = limits.window_nodes(h)
    r = window // 2
    nxf, nyf = (x_map.size - 1) * fine + 1, (y_map.size - 1) * fine + 1
    if (nxf + 2 * r) * (nyf + 2 * r) > MAX_GRID_NODES:
        raise ValueError(
            f"a {nxf} x {nyf} truth raster (h={h:g} m, fine={fine}) over bounds {b} has more "
            f"than MAX_GRID_NODES = {MAX_GRID_NODES} nodes"
        )
    ex = b[0] + hf * np.arange(-r, nxf + r)
    ey = b[2] + hf * np.arange(-r, nyf + r)
    gx = corner[0] + (ex - b[0]) / scale
    gy = corner[1] + (ey - b[2]) / scale
    slack = 1e-9 * max(1.0, *grid.extent)
    if (
        gx[0] < grid.x[0] - slack
        or gx[-1] > grid.x[-1] + slack
        or gy[0] < grid.y[0] - slack
        or (gy[-1] > grid.y[-1] + slack)
    ):
        raise ValueError(
            f"the window {gx[-1] - gx[0]:.6g} x {gy[-1] - gy[0]:.6g} m at ({gx[0]:.6g}, "
            f"{gy[0]:.6g}) m (the domain {b} at scale {scale:g} and its footprint margin) "
            f"does not fit in the DEM {grid.name!r} of {grid.extent[0]:.6g} x "
            f"{grid.extent[1]:.6g} m"
        )
    gx = np.clip(gx, grid.x[0], grid.x[-1])
    gy = np.clip(gy, grid.y[0], grid.y[-1])
    heights = scale * grid.spline(gx, gy)
    values = elevation_to_traversability(
        heights,
        hf,
        slope_limit=limits.slope_limit,
        roughness_limit=limits.roughness_limit,
        step_limit=limits.step_limit,
        window=window,
    )[r : r + nxf, r : r + nyf]
    if grid.mask is not None:
        u = np.clip(2.0 * grid.mask(gx[r : r + nxf], gy[r : r + nyf]), 0.0, 1.0)
        values = np.maximum(values, u * u * (3.0 - 2.0 * u))  # smoothstep: C1 at T = 1
    values = np.ascontiguousarray(values)
    xf, yf = ex[r : r + nxf].copy(), ey[r : r + nyf].copy()
    xf[::fine], yf[::fine] = x_map, y_map  # the map's nodes, bitwise
    terrain = RasterTerrain(values, xf, yf)
    info = {
        "generator": "dem",
        "source": grid.name,
        "corner": [float(corner[0]), float(corner[1])],
        "scale": float(scale),
        "bounds": list(b),
        "h": float(h),
        **limits.as_dict(),
        **dict(params or {}),
    }
    terrain.params = info  # type: ignore[attr-defined]
    return TraversabilityMap(values[::fine, ::fine], x_map, y_map, info), terrain


# ---------------------------------------------------------------------------- reading a DEM


def _rasterio() -> Any:
    try:
        import rasterio
    except ModuleNotFoundError:
        raise ModuleNotFoundError(
            'reading a GeoTIFF needs rasterio (the geo extra): pip install "trav-env[geo]"',
            name="rasterio",
        ) from None
    return rasterio


@dataclass(frozen=True)
class _Block:
    """The cells of a raster a window reads: columns ``col0 .. col0 + cols - 1`` from the
    west, rows ``row0 .. row0 + rows - 1`` from the south; ``corner`` is the window's
    south-west corner in metres from the block's south-west node."""

    col0: int
    cols: int
    row0: int
    rows: int
    corner: tuple[float, float]


def _block(
    shape: tuple[int, int],
    cell: tuple[float, float],
    extent: tuple[float, float] | None,
    offset: tuple[float, float] | None,
    source: str,
) -> _Block:
    """The block of a ``shape = (rows, cols)`` raster that a window of ``extent`` metres at
    ``offset`` (module :func:`read_dem`) needs, with three cells of margin each side where
    the raster has them; ValueError if the window does not fit."""
    n_rows, n_cols = shape
    if extent is None:
        return _Block(0, n_cols, 0, n_rows, (0.0, 0.0))
    spans = []
    for axis, size, step, cells, at in (
        ("x", extent[0], cell[0], n_cols, None if offset is None else offset[0]),
        ("y", extent[1], cell[1], n_rows, None if offset is None else offset[1]),
    ):
        need = size / step
        room = (cells - 1) * step
        if need > cells - 1 + 1e-9:
            raise ValueError(
                f"{source}: the domain needs {size:.6g} m along {axis} ({need:.4g} cells of "
                f"{step:.6g} m); the raster has {cells} cells ({room:.6g} m from its first "
                "node to its last): use a larger scale or a smaller domain"
            )
        start = 0.5 * (cells - 1 - need) if at is None else at / step
        if not (-1e-9 <= start <= cells - 1 - need + 1e-9):
            raise ValueError(
                f"{source}: a window of {size:.6g} m along {axis} at offset {at!r} m does "
                f"not fit in the raster's {room:.6g} m"
            )
        first = max(0, math.floor(start) - 3)
        last = min(cells - 1, math.ceil(start + need) + 3)
        spans.append((first, last - first + 1, (start - first) * step))
    (c0, nc, cx), (r0, nr, cy) = spans
    return _Block(c0, nc, r0, nr, (cx, cy))


def read_dem(
    path: str | os.PathLike[str],
    cell_size: float | tuple[float, float] | None = None,
    *,
    extent: tuple[float, float] | None = None,
    offset: tuple[float, float] | None = None,
    nodata: float | None = None,
) -> tuple[ElevationGrid, tuple[float, float]]:
    """Read the part of a DEM a window needs: ``(grid, corner)``, the window's south-west
    corner in the grid's metres.

    Args:
        path: a GeoTIFF (``.tif``/``.tiff``, read through rasterio: ``pip install
            "trav-env[geo]"``), an ``.npy`` array or an ``.npz`` holding one array (or an
            ``elevation`` array): elevation in metres, ``[row, col]`` with row 0 at the
            north edge and columns eastward (a north-up GeoTIFF's layout).
        cell_size: metres per cell, one number or ``(east, north)``; required for arrays
            and for a GeoTIFF without a CRS; a GeoTIFF with a CRS takes it from its
            transform (a geographic CRS's degrees converted to metres at the window's
            latitude, :func:`metres_per_degree`) unless given.
        extent: ``(east, north)`` metres of the window (None: the whole raster).
        offset: the window's south-west corner in metres from the raster's south-west
            node (None: the window centred on the raster).
        nodata: the no-data value of an array (a GeoTIFF's own is read from it, and its
            NaN cells are no-data too).

    Only the window's cells and a margin of three are read: a GeoTIFF by a windowed
    read, an ``.npy`` memory-mapped (an ``.npz`` member is read whole).

    Raises:
        FileNotFoundError: no file at ``path``.
        ModuleNotFoundError: a GeoTIFF without rasterio installed (``name="rasterio"``).
        ValueError: naming the file, for a suffix not in :data:`DEM_SUFFIXES`, an array
            that is not 2-D numbers, a raster smaller than the window or than 4 x 4
            cells, no cell size (no CRS and no ``cell_size``), NaN or infinite elevations
            in an array (mark them with ``nodata``), a window with no data at all, or a
            bad ``cell_size``.
    """
    path = Path(path)
    source = str(path)
    suffix = path.suffix.lower()
    if suffix not in DEM_SUFFIXES:
        raise ValueError(f"{source}: a DEM is one of {', '.join(DEM_SUFFIXES)}, got {suffix!r}")
    if not path.is_file():
        raise FileNotFoundError(f"no DEM file at {source}")
    cell = None if cell_size is None else _cell_size(cell_size, source)
    if suffix in (".tif", ".tiff"):
        rows, mask, cell, block = _read_geotiff(path, cell, extent, offset)
    else:
        if cell is None:
            raise ValueError(
                f"{source}: an array DEM has no cell size; give cell_size (metres per cell)"
            )
        array = _load_array(path, source)
        if array.ndim != 2 or array.dtype.kind not in "iuf":
            raise ValueError(
                f"{source}: a DEM array must be 2-D numbers [row, col], got shape "
                f"{array.shape} of {array.dtype}"
            )
        if min(array.shape) < 4:
            raise ValueError(f"{source}: a DEM needs at least 4 x 4 cells, got {array.shape}")
        block = _block(array.shape, cell, extent, offset, source)
        top = array.shape[0] - (block.row0 + block.rows)  # rows count from the north edge
        rows = np.asarray(
            array[top : top + block.rows, block.col0 : block.col0 + block.cols], dtype=float
        )
        bad = ~np.isfinite(rows)
        if bad.any():
            raise ValueError(
                f"{source}: {int(bad.sum())} NaN or infinite elevations in the DEM window; "
                "mark missing cells with a finite nodata value"
            )
        mask = None if nodata is None else rows == nodata
    grid = _elevation_grid(rows, mask, cell, path.name, source)
    return grid, block.corner


def _read_geotiff(
    path: Path,
    cell: tuple[float, float] | None,
    extent: tuple[float, float] | None,
    offset: tuple[float, float] | None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_], tuple[float, float], _Block]:
    """A GeoTIFF's window block (row 0 north), its no-data mask, the cell size in metres."""
    rasterio = _rasterio()
    from rasterio.errors import RasterioError
    from rasterio.windows import Window

    source = str(path)
    try:
        with rasterio.open(path) as src:
            t = src.transform
            if t.b != 0 or t.d != 0:
                raise ValueError(f"{source}: a rotated raster transform is not supported ({t})")
            shape = (src.height, src.width)
            if min(shape) < 4:
                raise ValueError(f"{source}: a DEM needs at least 4 x 4 cells, got {shape}")
            if cell is None:
                cell = _transform_cell(src, shape, extent, offset, source)
            block = _block(shape, cell, extent, offset, source)
            north_up = t.e < 0
            top = shape[0] - (block.row0 + block.rows) if north_up else block.row0
            west = block.col0 if t.a > 0 else shape[1] - (block.col0 + block.cols)
            data = src.read(
                1,
                window=Window(west, top, block.cols, block.rows),
                masked=True,
                out_dtype="float64",
            )
    except RasterioError as err:
        raise ValueError(f"{source}: not a readable GeoTIFF ({err})") from None
    rows = np.ma.getdata(data).astype(float)
    mask = np.ma.getmaskarray(data) | ~np.isfinite(rows)
    if not north_up:
        rows, mask = rows[::-1], mask[::-1]
    if t.a < 0:
        rows, mask = rows[:, ::-1], mask[:, ::-1]
    return rows, mask, cell, block


def _transform_cell(
    src: Any,
    shape: tuple[int, int],
    extent: tuple[float, float] | None,
    offset: tuple[float, float] | None,
    source: str,
) -> tuple[float, float]:
    """Metres per cell ``(east, north)`` from a GeoTIFF's transform and CRS."""
    t, crs = src.transform, src.crs
    if crs is None:
        raise ValueError(
            f"{source}: the GeoTIFF has no CRS, so its cell size is unknown; give cell_size "
            "(metres per cell)"
        )
    dx, dy = abs(t.a), abs(t.e)
    if not crs.is_geographic:
        try:
            factor = float(crs.linear_units_factor[1])
        except Exception:  # a CRS without linear units
            raise ValueError(
                f"{source}: the CRS {crs} has no linear units; give cell_size (metres per cell)"
            ) from None
        return dx * factor, dy * factor
    # degrees: metres at the window's latitude (first at the raster's centre, then at the
    # window's centre found with it)
    cell = None
    row = 0.5 * (shape[0] - 1)
    for _ in range(2):
        latitude = (t @ (0.5 * shape[1], row + 0.5))[1]
        east, north = metres_per_degree(latitude)
        cell = (dx * east, dy * north)
        if extent is None:
            break
        block = _block(shape, cell, extent, offset, source)
        centre_south = block.row0 + (block.corner[1] + 0.5 * extent[1]) / cell[1]
        row = shape[0] - 1 - centre_south if t.e < 0 else centre_south
    return cell


def _cell_size(value: Any, source: str) -> tuple[float, float]:
    pair = value if isinstance(value, (tuple, list)) else (value, value)
    ok = len(pair) == 2 and all(
        not isinstance(v, bool) and isinstance(v, numbers.Real) and math.isfinite(v) and v > 0
        for v in pair
    )
    if not ok:
        raise ValueError(
            f"{source}: cell_size must be a positive number of metres or (east, north), "
            f"got {value!r}"
        )
    return float(pair[0]), float(pair[1])


def _load_array(path: Path, source: str) -> NDArray[Any]:
    try:
        if path.suffix.lower() == ".npy":
            return np.load(path, mmap_mode="r", allow_pickle=False)
        with np.load(path, allow_pickle=False) as archive:
            names = archive.files
            name = "elevation" if "elevation" in names else (names[0] if len(names) == 1 else None)
            if name is None:
                raise ValueError(
                    f"{source}: an .npz DEM holds one array or an 'elevation' array, got {names}"
                )
            return archive[name]
    except ValueError as err:
        if str(err).startswith(source):
            raise
        raise ValueError(f"{source}: not a readable array ({err})") from None
    except OSError as err:
        raise ValueError(f"{source}: not a readable array ({err})") from None


# ---------------------------------------------------------------------------- a user's DEM


def _limits(values: Mapping[str, Any]) -> DemLimits:
    known = ("slope_limit", "roughness_limit", "step_limit", "footprint", "fine")
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ValueError(f"unknown DEM limits {unknown}: give some of {', '.join(known)}")
    return DemLimits(**values)


def dem_window(
    path: str | os.PathLike[str],
    cell_size: float | tuple[float, float] | None = None,
    *,
    bounds: ArrayLike = PAPER.bounds,
    h: float = PAPER.h,
    scale: float = 1.0,
    offset: tuple[float, float] | None = None,
    nodata: float | None = None,
    **limits: Any,
) -> tuple[TraversabilityMap, RasterTerrain]:
    """The map and the true terrain of a window of the DEM at ``path`` over ``bounds``.

    The window covers ``bounds`` at ``scale`` env metres per real metre (1: the DEM's own
    metres; elevations scaled alike, so slopes are kept), its south-west corner ``offset``
    metres from the raster's south-west node (None: centred); only its cells are read
    (:func:`read_dem`, which documents ``path``, ``cell_size`` and ``nodata``). The truth is
    :func:`window_terrain`'s, with ``limits`` the fields of :class:`DemLimits`. Pass the
    terrain to an env as ``reset(options={"map": terrain, "start": ..., "goal": ...})``,
    or name the file in the config key ``dem_path``.

    Raises:
        FileNotFoundError, ModuleNotFoundError, ValueError: as :func:`read_dem`; ValueError
            also for bad ``bounds``, ``h``, ``scale``, ``offset`` or ``limits``.
    """
    b = check_bounds(bounds)
    grid_axes(b, h)
    if (
        isinstance(scale, bool)
        or not isinstance(scale, numbers.Real)
        or not (math.isfinite(scale) and scale > 0)
    ):
        raise ValueError(f"scale must be a positive number (env metres per metre), got {scale!r}")
    if offset is not None:
        try:
            ox, oy = (float(v) for v in offset)
        except (TypeError, ValueError):
            ox = oy = math.nan
        if not (math.isfinite(ox) and math.isfinite(oy)):
            raise ValueError(f"offset must be 2 finite numbers (east, north) m, got {offset!r}")
        offset = (ox, oy)
    if nodata is not None and (
        isinstance(nodata, bool)
        or not isinstance(nodata, numbers.Real)
        or not math.isfinite(nodata)
    ):
        raise ValueError(f"nodata must be a finite number, got {nodata!r}")
    lim = _limits(limits)
    margin = 0.5 * lim.footprint / scale + 1e-9  # the footprint's reach beyond the window
    extent = ((b[1] - b[0]) / scale + 2 * margin, (b[3] - b[2]) / scale + 2 * margin)
    shifted = None if offset is None else (offset[0] - margin, offset[1] - margin)
    grid, corner = read_dem(path, cell_size, extent=extent, offset=shifted, nodata=nodata)
    corner = (corner[0] + margin, corner[1] + margin)
    try:
        return window_terrain(grid, corner, b, h, scale, lim, {"source": grid.name})
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None


@functools.lru_cache(maxsize=8)
def _user_window(
    path: str, stamp: tuple[int, int], cell: float | None, scale: float, bounds: Any, h: float
) -> tuple[TraversabilityMap, RasterTerrain]:
    del stamp  # part of the key: a file changed on disk is read anew
    return dem_window(path, cell, bounds=bounds, h=h, scale=scale)


def _config_window(config: Mapping[str, Any]) -> tuple[TraversabilityMap, RasterTerrain]:
    """The user DEM window of an env config (``dem_path``), read once per process."""
    path = str(config["dem_path"])
    try:
        st = os.stat(path)
    except OSError:
        raise FileNotFoundError(f"no DEM file at {path}") from None
    return _user_window(
        path,
        (st.st_mtime_ns, st.st_size),
        config["dem_cell_size"],
        config["dem_scale"],
        tuple(config["bounds"]),
        config["h"],
    )


# ---------------------------------------------------------------------------- the family


@dataclass(frozen=True)
class DemTile:
    """A shipped DEM of the real-terrain family.

    Attributes:
        name: its key in :data:`DEM_TILES`.
        scale: env metres per real metre of its windows (module doc).
        band_axis: ``"y"``: bands of rows (south to north); ``"x"``: of columns (west to east).
        min_data: least fraction of a window's DEM nodes with data (land).
    """

    name: str
    scale: float
    band_axis: str
    min_data: float


#: The tiles of the real-terrain family.
DEM_TILES: dict[str, DemTile] = {
    "jacksboro": DemTile("jacksboro", 1.0 / 60.0, "y", 0.0),
    "topobathy": DemTile("topobathy", 1.0 / 2000.0, "x", 0.5),
}
#: The split of each band of a tile, in band order.
BAND_SPLITS = ("train", "val", "train", "test", "train")
#: The family's operator (module doc).
FAMILY_LIMITS = DemLimits()


@functools.cache
def _tile_raster(
    name: str,
) -> tuple[NDArray[np.float64], NDArray[np.bool_] | None, tuple[float, float]]:
    """Tile ``name``'s raster ``[row, col]`` (row 0 at the north edge), its no-data mask
    and its cell ``(east, north)`` metres, from matplotlib's sample data."""
    from matplotlib import cbook

    if name == "jacksboro":
        with cbook.get_sample_data("jacksboro_fault_dem.npz") as data:
            rows = data["elevation"].astype(float)  # row 0 at the north edge
            latitude = 0.5 * (float(data["ymin"]) + float(data["ymax"]))
            east, north = metres_per_degree(latitude)
            return rows, None, (float(data["dx"]) * east, float(data["dy"]) * north)
    if name == "topobathy":
        with cbook.get_sample_data("topobathy.npz") as data:
            topo = data["topo"].astype(float)[::-1]  # its rows go north: row 0 north here
            latitude = data["latitude"].astype(float)
            longitude = data["longitude"].astype(float)
        east, north = metres_per_degree(0.5 * (latitude[0] + latitude[-1]))
        cell = (float(np.diff(longitude).mean()) * east, float(np.diff(latitude).mean()) * north)
        return topo, topo <= 0.0, cell  # at or below sea level: water
    raise ValueError(f"unknown DEM tile {name!r}; tiles are {sorted(DEM_TILES)}")


@functools.cache
def tile_grid(name: str) -> ElevationGrid:
    """The whole tile ``name`` as an :class:`ElevationGrid` (for pictures; the family's
    windows read :func:`tile_bands`)."""
    rows, mask, cell = _tile_raster(name)
    return _elevation_grid(rows, mask, cell, name, name)


@functools.cache
def tile_bands(name: str) -> tuple[tuple[ElevationGrid, float], ...]:
    """The bands of tile ``name``: ``(grid, offset)`` each, the band's own elevation grid
    (made of its rows or columns alone: its spline and no-data filling read no other band)
    and its first node's position along the band axis, in the tile's metres."""
    tile = DEM_TILES[name]
    rows, mask, cell = _tile_raster(name)
    n_rows, n_cols = rows.shape
    n = n_cols if tile.band_axis == "x" else n_rows
    cuts = [round(k * n / len(BAND_SPLITS)) for k in range(len(BAND_SPLITS) + 1)]
    bands = []
    for lo, hi in itertools.pairwise(cuts):
        if tile.band_axis == "x":  # columns lo..hi-1 from the west
            part = (slice(None), slice(lo, hi))
            offset = lo * cell[0]
        else:  # rows lo..hi-1 from the south
            part = (slice(n_rows - hi, n_rows - lo), slice(None))
            offset = lo * cell[1]
        band = _elevation_grid(
            rows[part], None if mask is None else mask[part], cell, f"{name}[{lo}:{hi}]", name
        )
        bands.append((band, offset))
    return tuple(bands)


@dataclass(frozen=True)
class DemWindow:
    """A window of a tile's band: the rectangle ``corner + [0, extent]`` of the band's grid
    (metres); ``origin`` is ``corner`` in the tile's metres."""

    tile: str
    band: int
    index: int
    corner: tuple[float, float]
    extent: tuple[float, float]
    origin: tuple[float, float]

    @property
    def name(self) -> str:
        return f"dem-{self.tile}-{self.band}-{self.index}"

    def footprint(self, margin: float = 0.0) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` in the tile's metres, grown by ``margin``."""
        x, y = self.origin
        return (x - margin, x + self.extent[0] + margin, y - margin, y + self.extent[1] + margin)


@dataclass(frozen=True)
class DemSplit:
    """A split of the real-terrain family (``terrain_seeds="dem-test"``, ...)."""

    name: str

    def __str__(self) -> str:
        return self.name


@dataclass(frozen=True)
class TerrainMix:
    """Terrain families mixed: each reset draws one of ``parts`` uniformly (a Perlin seed
    range or list, or a :class:`DemSplit`), then a terrain of it. ``spec`` is its
    ``terrain_seeds`` string (``"train+dem-train"``)."""

    parts: tuple[Any, ...]
    spec: str

    def __str__(self) -> str:
        return self.spec


def terrain_family(value: str, parse: Callable[[str], Any]) -> DemSplit | TerrainMix | None:
    """The :class:`DemSplit` or :class:`TerrainMix` a ``terrain_seeds`` string names, or None
    for any other string (a Perlin split). ``parse`` reads a ``+`` part that is not a DEM
    split (the config's own ``terrain_seeds`` check); ValueError for a bad part."""
    if "+" in value:
        names = value.split("+")
        if len(names) < 2 or any(not n for n in names):
            raise ValueError(
                f"a terrain mix is parts joined by '+' ('train+dem-train'), got {value!r}"
            )
        parts = tuple(terrain_family(n, parse) or parse(n) for n in names)
        return TerrainMix(parts, value)
    if value in DEM_SPLITS:
        return DemSplit(value)
    if value.startswith("dem-"):
        raise ValueError(f"unknown DEM split {value!r}; DEM splits are {list(DEM_SPLITS)}")
    return None


@functools.lru_cache(maxsize=64)
def split_windows(
    split: str, bounds: Any, limits: DemLimits = FAMILY_LIMITS
) -> tuple[DemWindow, ...]:
    """The windows of DEM split ``split`` (``"dem-train"``, ...) for a domain ``bounds``:
    per tile, in each band of the split, the lattice of corners half a window apart
    keeping the window and its footprint margin in the band, less the windows with too
    little data (:attr:`DemTile.min_data`)."""
    if split not in DEM_SPLITS:
        raise ValueError(f"unknown DEM split {split!r}; DEM splits are {list(DEM_SPLITS)}")
    b = check_bounds(bounds)
    name = split.removeprefix("dem-")
    windows = []
    for tile in DEM_TILES.values():
        extent = ((b[1] - b[0]) / tile.scale, (b[3] - b[2]) / tile.scale)
        margin = 0.5 * limits.footprint / tile.scale
        for band, (grid, offset) in enumerate(tile_bands(tile.name)):
            if BAND_SPLITS[band] != name:
                continue
            room = grid.extent
            lattice = []
            for e, r in zip(extent, room, strict=True):
                free = r - e - 2 * margin
                count = math.floor(free / (0.5 * e) + 1e-9) + 1 if free >= 0 else 0
                lattice.append([margin + k * 0.5 * e for k in range(count)])
            for cx in lattice[0]:
                for cy in lattice[1]:
                    if grid.data_fraction((cx, cy), extent) < tile.min_data:
                        continue
                    origin = (cx + offset, cy) if tile.band_axis == "x" else (cx, cy + offset)
                    windows.append(
                        DemWindow(tile.name, band, len(windows), (cx, cy), extent, origin)
                    )
    return tuple(windows)


def _window_truth(
    window: DemWindow, bounds: Any, h: float, limits: DemLimits
) -> tuple[TraversabilityMap, RasterTerrain]:
    grid, _ = tile_bands(window.tile)[window.band]
    return window_terrain(
        grid,
        window.corner,
        bounds,
        h,
        DEM_TILES[window.tile].scale,
        limits,
        {"source": window.name, "origin": list(window.origin)},
    )


@functools.cache
def _window_bank(size: int) -> Callable[..., tuple[TraversabilityMap, RasterTerrain]]:
    return functools.lru_cache(maxsize=size)(_window_truth)


def window_truth(
    window: DemWindow,
    bounds: ArrayLike,
    h: float,
    limits: DemLimits = FAMILY_LIMITS,
    bank: int = 0,
) -> tuple[TraversabilityMap, RasterTerrain]:
    """The map and the true terrain of a family window, kept per process in an LRU of
    ``max(bank, WINDOW_CACHE)`` windows (the env's ``terrain_bank``): a window drawn again
    is the same objects, not made anew."""
    make = _window_bank(max(int(bank), WINDOW_CACHE))
    return make(window, check_bounds(bounds), float(h), limits)


# ---------------------------------------------------------------------------- scenarios


def _endpoints(
    rng: np.random.Generator, traversability_map: TraversabilityMap, config: Mapping[str, Any]
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """A start and a goal on a map by :func:`~trav_env.scenarios.random_scenario`'s rule
    (the same draws from ``rng``), or None if the draw finds no pair."""
    x, y = traversability_map.x, traversability_map.y
    b, m = traversability_map.bounds, config["border_margin"]
    draws = rng.random(2)
    si, sj, gi, gj = _draw_endpoints(
        traversability_map.values,
        x,
        y,
        config["tau0"],
        config["tau1"] - config["epsilon"],
        (b[0] + m, b[1] - m, b[2] + m, b[3] - m),
        config["min_distance"],
        draws[0],
        draws[1],
    )
    if si < 0:
        return None
    headings = rng.uniform(-math.pi, math.pi, size=2)
    return np.array([x[si], y[sj], headings[0]]), np.array([x[gi], y[gj], headings[1]])


MAX_TRIES = 20


def raster_nodes(config: Mapping[str, Any]) -> int:
    """Nodes of the largest true-terrain raster a reset of an env with ``config`` (its
    checked config) makes: a DEM window's raster, ``fine`` times finer than the map's grid
    (:func:`window_terrain`), when its terrains include real ones (``dem_path``, a DEM split
    or a mix with one); 1 for Perlin terrains only, which are evaluated, not stored."""
    seeds = config["terrain_seeds"]
    parts = seeds.parts if isinstance(seeds, TerrainMix) else (seeds,)
    if config.get("dem_path") is None and not any(isinstance(p, DemSplit) for p in parts):
        return 1
    x, y = grid_axes(check_bounds(config["bounds"]), config["h"])
    fine = FAMILY_LIMITS.fine
    return ((x.size - 1) * fine + 1) * ((y.size - 1) * fine + 1)


def draw_scenario(rng: np.random.Generator, config: Mapping[str, Any]) -> Scenario:
    """The random scenario of a reset of an env with ``config`` (its checked config):
    on the DEM of ``dem_path``, on a window of a DEM split, on a part of a
    :class:`TerrainMix`, or on a Perlin terrain (:func:`~trav_env.scenarios.random_scenario`).

    Raises:
        RuntimeError: if :data:`MAX_TRIES` terrains (or draws, on a user's DEM) give no
            start/goal pair.
    """
    seeds = config["terrain_seeds"]
    if config.get("dem_path") is not None:
        traversability_map, terrain = _config_window(config)
        for _ in range(MAX_TRIES):
            pair = _endpoints(rng, traversability_map, config)
            if pair is not None:
                return Scenario(
                    terrain, traversability_map, *pair, f"dem-{Path(config['dem_path']).name}"
                )
        raise _no_pair(config, f"{MAX_TRIES} draws on the DEM {config['dem_path']}")
    if isinstance(seeds, TerrainMix):
        seeds = seeds.parts[int(rng.integers(len(seeds.parts)))]
    if not isinstance(seeds, DemSplit):
        return random_scenario(
            rng,
            terrain_seeds=seeds,
            bounds=config["bounds"],
            h=config["h"],
            octaves=config["octaves"],
            scale=config["terrain_scale"],
            tau0=config["tau0"],
            tau1=config["tau1"],
            epsilon=config["epsilon"],
            min_distance=config["min_distance"],
            border_margin=config["border_margin"],
            terrain_bank=config["terrain_bank"],
        )
    bounds = check_bounds(config["bounds"])
    windows = split_windows(seeds.name, bounds)
    tiles = sorted({w.tile for w in windows}, key=list(DEM_TILES).index)
    by_tile = {t: [w for w in windows if w.tile == t] for t in tiles}
    for _ in range(MAX_TRIES):
        pool = by_tile[tiles[int(rng.integers(len(tiles)))]]
        window = pool[int(rng.integers(len(pool)))]
        traversability_map, terrain = window_truth(
            window, bounds, config["h"], bank=config["terrain_bank"]
        )
        pair = _endpoints(rng, traversability_map, config)
        if pair is not None:
            return Scenario(terrain, traversability_map, *pair, window.name)
    raise _no_pair(config, f"{MAX_TRIES} windows of {seeds.name}")


def _no_pair(config: Mapping[str, Any], where: str) -> RuntimeError:
    return RuntimeError(
        f"no start/goal pair at least {config['min_distance']} m apart on connected free "
        f"ground (T < tau1 - epsilon = {config['tau1'] - config['epsilon']:.6g}) after "
        f"{where}; relax min_distance, tau0, epsilon or border_margin"
    )


def _parts(seeds: Any) -> tuple[Any, ...]:
    return seeds.parts if isinstance(seeds, TerrainMix) else (seeds,)


def check_terrain_source(config: dict[str, Any]) -> None:
    """The config check of the terrain sources (a cross-check of the env schemas): a DEM
    split has windows for the config's bounds; a ``dem_path`` DEM reads (once per process)
    and has a start/goal pair. ValueError naming the key otherwise."""
    if config.get("scenario") != "random":
        return
    for part in _parts(config["terrain_seeds"]):
        if isinstance(part, DemSplit) and not split_windows(
            part.name, check_bounds(config["bounds"])
        ):
            raise ValueError(
                f"invalid config terrain_seeds={str(config['terrain_seeds'])!r}: bounds "
                f"{tuple(config['bounds'])} are too large for the windows of {part.name} "
                f"(scales {', '.join(f'1/{1 / t.scale:g}' for t in DEM_TILES.values())})"
            )
    if config.get("dem_path") is None:
        return
    try:
        traversability_map, _ = _config_window(config)
    except (FileNotFoundError, ValueError) as err:
        raise ValueError(f"invalid config dem_path={config['dem_path']!r}: {err}") from None
    rng = np.random.default_rng(0)
    if not any(_endpoints(rng, traversability_map, config) is not None for _ in range(MAX_TRIES)):
        raise ValueError(
            f"invalid config dem_path={config['dem_path']!r}: its window has no start/goal "
            f"pair {config['min_distance']} m apart on connected free ground"
        )
