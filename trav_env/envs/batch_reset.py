"""Random Perlin resets of many episodes at once, for the native vector env.

A reset of ``TravNav-v1`` with ``scenario="random"`` on a Perlin terrain draws a terrain
seed and a start and goal from the env's generator, makes the terrain's map, finds the
endpoints on it (:func:`trav_env.scenarios.random_scenario`), fits the map's spline and
packs the episode. :class:`PerlinResets` does the same for every resetting sub-env of a
vector env with two compiled calls: :func:`draw_maps` (the maps, written straight into
the episode rows, and the endpoints) and :func:`start_episodes` (the spline, the packed
header, the first state and observation). Only the draws from each sub-env's generator
stay in Python, in the order :func:`~trav_env.scenarios.random_scenario` makes them, so
each sub-env's episode is bitwise the one a single env reset with the same seed packs.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from trav_env.compiled_terrain import PARAMETERS, perlin_parameters
from trav_env.envs import kernel
from trav_env.envs.kernel import EPISODE
from trav_env.maps import PerlinTerrain, _normalise, grid_axes
from trav_env.pcg64 import uniforms
from trav_env.perlin import pnoise2_gradient_bound, pnoise2_smooth_grid
from trav_env.scenarios import _draw_endpoints, random_scenario
from trav_env.spline import _paper_coefficients

__all__ = ["PerlinResets", "draw_maps", "draw_maps_parallel", "start_episodes", "supports"]

_E = EPISODE.at
#: Terrains a random scenario draws before it gives up (as random_scenario's max_tries).
MAX_TRIES = inspect.signature(random_scenario).parameters["max_tries"].default
# the noise parameters random scenarios leave at PerlinTerrain's defaults
_PERLIN = inspect.signature(PerlinTerrain).parameters
_PERSISTENCE = _PERLIN["persistence"].default
_LACUNARITY = _PERLIN["lacunarity"].default


def supports(config: Mapping[str, Any]) -> bool:
    """Whether episodes of ``config`` (a checked TravNav config) can be reset in a batch:
    random scenarios on Perlin terrain seeds, the paper's spline fit, no coarse patch and
    the straight-line progress metric (other configs reset one sub-env at a time)."""
    return (
        config["scenario"] == "random"
        and config.get("dem_path") is None
        and isinstance(config["terrain_seeds"], (range, list, tuple))
        and config["fit"] == "paper"
        and not config["coarse_patch_size"]
        and config["progress_metric"] != "geodesic"
        and not config["geodesic_observation"]
    )


@numba.njit(cache=True)
def _draw_map(
    rows: NDArray[np.float64],
    which: NDArray[np.int64],
    k: int,
    map_at: int,
    gx: NDArray[np.float64],
    gy: NDArray[np.float64],
    scale: float,
    seeds: NDArray[np.int64],
    octaves: int,
    persistence: float,
    lacunarity: float,
    repeat: float,
    gradient_bound: float,
    tau0: float,
    free_below: float,
    inner: NDArray[np.float64],
    min_distance: float,
    draws: NDArray[np.float64],
    params: NDArray[np.float64],
    ends: NDArray[np.int64],
) -> None:
    nx, ny = gx.size, gy.size
    row = rows[which[k]]
    values = row[map_at : map_at + nx * ny].reshape((nx, ny))
    offset = np.empty(2)
    uniforms(seeds[k], offset)  # PerlinTerrain's offset of its seed
    inv_scale = 1.0 / scale
    base = seeds[k] % 256
    pnoise2_smooth_grid(
        gx * inv_scale + offset[0],
        gy * inv_scale + offset[1],
        octaves,
        persistence,
        lacunarity,
        repeat,
        base,
        values,
    )
    low, inv_span = _normalise(values)
    perlin_parameters(
        params[k],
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
    si, sj, gi, gj = _draw_endpoints(
        values, gx, gy, tau0, free_below, inner, min_distance, draws[k, 0], draws[k, 1]
    )
    ends[k, 0], ends[k, 1], ends[k, 2], ends[k, 3] = si, sj, gi, gj


@numba.njit(cache=True)
def draw_maps(rows, which, *args):
    """For each ``k``: the Perlin map of the terrain seed ``seeds[k]`` on the grid ``(gx,
    gy)``, normalised to ``[0, 1]``, written into row ``which[k]`` at ``map_at``, its
    :class:`~trav_env.compiled_terrain.CompiledTerrain` parameters in ``params[k]``, and
    the grid indices ``(si, sj, gi, gj)`` of its start and goal for the draws ``draws[k]``
    in ``ends[k]`` (``-1`` if there is no pair): the arithmetic of
    :class:`~trav_env.maps.PerlinTerrain` and :func:`~trav_env.scenarios.random_scenario`.
    Arguments: ``rows, which, map_at, gx, gy, scale, seeds, octaves, persistence,
    lacunarity, repeat, gradient_bound, tau0, free_below, inner, min_distance, draws,
    params, ends``."""
    for k in range(which.size):
        _draw_map(rows, which, k, *args)


@numba.njit(cache=True, parallel=True)
def draw_maps_parallel(rows, which, *args):
    """:func:`draw_maps` over numba's threads."""
    for k in numba.prange(which.size):
        _draw_map(rows, which, k, *args)


@numba.njit(cache=True)
def start_episodes(
    rows: NDArray[np.float64],
    terrains: NDArray[np.float64],
    works: NDArray[np.float64],
    obs: NDArray[np.float32],
    which: NDArray[np.int64],
    template: NDArray[np.float64],
    terrain_params: NDArray[np.float64],
    starts: NDArray[np.float64],
    goals: NDArray[np.float64],
) -> None:
    """For each ``k``, row ``i = which[k]`` (its map already drawn): the header and the
    config's arrays of ``template`` (an episode of the same config), the goal and terrain
    parameters of ``k``, the map's spline (the paper's fit), then :func:`kernel.start`
    from ``starts[k]`` into ``works[i]`` and ``obs[i]``."""
    header = kernel.episode_view(template)
    coef_at, map_at = int(header.coef), int(header.map)
    nx, ny = int(header.map_nx), int(header.map_ny)
    tail = map_at + nx * ny
    for k in range(which.size):
        i = which[k]
        row = rows[i]
        row[:coef_at] = template[:coef_at]
        row[tail:] = template[tail:]
        ph = kernel.episode_view(row).physics
        ph.goal_x, ph.goal_y = goals[k, 0], goals[k, 1]
        row[_E.terrain : _E.terrain + PARAMETERS] = terrain_params[k]
        coef = _paper_coefficients(row[map_at:tail].reshape((nx, ny)))
        row[coef_at:map_at] = coef.ravel()
        kernel.start(row, terrains[i], works[i], obs[i], starts[k, 0], starts[k, 1], starts[k, 2])


class PerlinResets:
    """Batched random resets of a vector env's sub-envs (config: :func:`supports`).

    Args:
        config: the sub-envs' checked config.
    """

    def __init__(self, config: Mapping[str, Any]) -> None:
        c = self.config = config
        self.x, self.y = grid_axes(c["bounds"], c["h"])
        self.seeds: Sequence[int] = c["terrain_seeds"]
        if len(self.seeds) == 0:
            raise ValueError("terrain_seeds must not be empty")
        b = (float(self.x[0]), float(self.x[-1]), float(self.y[0]), float(self.y[-1]))
        m = c["border_margin"]
        self.inner = np.array([b[0] + m, b[1] - m, b[2] + m, b[3] - m])
        self.gradient_bound = pnoise2_gradient_bound(c["octaves"], _PERSISTENCE, _LACUNARITY)

    def reset(
        self,
        rows: NDArray[np.float64],
        terrains: NDArray[np.float64],
        works: NDArray[np.float64],
        obs: NDArray[np.float32],
        which: NDArray[np.int64],
        rngs: list[np.random.Generator],
        template: NDArray[np.float64],
        parallel: bool = False,
    ) -> list[tuple[int, NDArray[np.float64], NDArray[np.float64]]]:
        """Reset rows ``which`` (``rngs[k]`` the generator of row ``which[k]``'s scenario) on
        an episode of ``template``'s layout (the maps over numba's threads with ``parallel``);
        returns each row's ``(terrain seed, start,
        goal)``.

        Raises:
            RuntimeError: if :data:`MAX_TRIES` terrains give a row no start/goal pair.
        """
        c = self.config
        count = which.size
        terrain_seeds = np.zeros(count, np.int64)
        params = np.zeros((count, PARAMETERS))
        tried = np.zeros((count, PARAMETERS))  # the parameters of each try's terrains
        ends = np.zeros((count, 4), np.int64)
        found = np.zeros((count, 4), np.int64)
        pending = np.arange(count)
        for _ in range(MAX_TRIES):
            n = pending.size
            draws = np.empty((n, 2))
            for j, k in enumerate(pending):
                rng = rngs[k]
                terrain_seeds[k] = self.seeds[int(rng.integers(len(self.seeds)))]
                draws[j] = rng.random(2)
            (draw_maps_parallel if parallel else draw_maps)(
                rows,
                which[pending],
                int(template[_E.map]),
                self.x,
                self.y,
                c["terrain_scale"],
                terrain_seeds[pending],
                c["octaves"],
                _PERSISTENCE,
                _LACUNARITY,
                PerlinTerrain.REPEAT,
                self.gradient_bound,
                c["tau0"],
                c["tau1"] - c["epsilon"],
                self.inner,
                c["min_distance"],
                draws,
                tried,
                ends,
            )
            params[pending] = tried[:n]
            found[pending] = ends[:n]
            failed = ends[:n, 0] < 0
            pending = pending[failed]
            if pending.size == 0:
                break
        if pending.size:
            raise RuntimeError(
                f"no start/goal pair at least {c['min_distance']} m apart on connected free "
                f"ground (T < tau1 - epsilon = {c['tau1'] - c['epsilon']:.6g}) after "
                f"{MAX_TRIES} terrains; relax min_distance, tau0, epsilon or border_margin"
            )
        starts, goals = np.empty((count, 3)), np.empty((count, 3))
        starts[:, 0], starts[:, 1] = self.x[found[:, 0]], self.y[found[:, 1]]
        goals[:, 0], goals[:, 1] = self.x[found[:, 2]], self.y[found[:, 3]]
        for k, rng in enumerate(rngs):
            starts[k, 2], goals[k, 2] = rng.uniform(-math.pi, math.pi, size=2)
        start_episodes(rows, terrains, works, obs, which, template, params, starts, goals)
        return [(int(terrain_seeds[k]), starts[k], goals[k]) for k in range(count)]
