"""Sweep the grid spacing h and measure the B-spline error of both fits (Prop. 1, Corollary 1).

For each terrain (Perlin maps for each ``--octaves``, and a smooth analytic
terrain) and each ``h``, the map is sampled from one fixed terrain with
``TraversabilityMap.from_terrain`` (the Perlin terrain is normalised once, on
the finest grid, so its field does not change with ``h``). For both fits it
prints E_max at the nodes (Prop. 1's quantity), the sup and RMS error against
the terrain over a grid ``--oversample`` times finer than the map, whether Prop.
1 holds (dense sup <= E_max), the suggested epsilon (eq. 15), and the fitted
convergence order: the least-squares slope of log(error) against log(h). On
smooth data the paper fit is O(h^2) and the interpolating fit O(h^4).

Limits, checked before any sweep: each ``h`` gives a grid of at most ``MAX_GRID_NODES``
nodes, ``1 <= --oversample <= 64`` and the dense grid of the finest ``h`` has at most
4096 x 4096 points (as for ``trav-env map``). Output goes to stdout only.

Example::

    trav-env spline-error --h 0.5 0.3 0.2 0.1 0.05 --octaves 4 --seed 10
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from trav_env.maps import (
    DEFAULT_PERLIN_SCALE,
    Bounds,
    PerlinTerrain,
    Terrain,
    TraversabilityMap,
    grid_axes,
)
from trav_env.paper import PAPER
from trav_env.spline import BSplineSurface
from trav_env.training.cli import check_number
from trav_env.training.commands.map import MAX_OVERSAMPLE, check_oversample

FITS = ("paper", "interpolate")


class SmoothTerrain:
    """An analytic, infinitely differentiable terrain with values in [0.15, 0.85].

    ``T = 0.5 + 0.25 sin(2 pi x / Lx + 0.3) cos(2 pi y / Ly - 0.2) + 0.1 sin(2 pi y / Ly)``
    with ``Lx``, ``Ly`` the extents of ``bounds``.
    """

    def __init__(self, bounds: Bounds) -> None:
        self.bounds = bounds
        self._kx = 2 * np.pi / (bounds[1] - bounds[0])
        self._ky = 2 * np.pi / (bounds[3] - bounds[2])

    @property
    def params(self) -> dict[str, Any]:
        return {"generator": "smooth", "bounds": list(self.bounds)}

    def __call__(self, x: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        return (
            0.5
            + 0.25 * np.sin(self._kx * x + 0.3) * np.cos(self._ky * y - 0.2)
            + 0.1 * np.sin(self._ky * y)
        )

    def value_at(self, x: float, y: float) -> float:
        return float(self(x, y))


def fitted_order(hs: ArrayLike, errors: ArrayLike) -> float:
    """Least-squares slope of ``log(error)`` against ``log(h)`` (nan if an error is 0)."""
    e = np.asarray(errors, dtype=float)
    if np.any(e <= 0):
        return float("nan")
    return float(np.polyfit(np.log(np.asarray(hs, dtype=float)), np.log(e), 1)[0])


def sweep(terrain: Terrain, hs: list[float], oversample: int) -> dict[str, Any]:
    """Error reports of both fits for each ``h`` and the fitted orders, as a JSON-ready dict."""
    fits: dict[str, Any] = {}
    for fit in FITS:
        rows = []
        for h in hs:
            traversability_map = TraversabilityMap.from_terrain(terrain, h)
            surface = BSplineSurface.from_map(traversability_map, fit)
            rows.append(surface.error_report(terrain, oversample=oversample).as_dict())
        fits[fit] = {
            "reports": rows,
            "order_sup": fitted_order(hs, [r["dense_max_error"] for r in rows]),
            "order_rms": fitted_order(hs, [r["dense_rms_error"] for r in rows]),
            "order_node": fitted_order(hs, [r["node_max_error"] for r in rows]),
        }
    return fits


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--h",
        type=float,
        nargs="+",
        default=[0.5, 0.3, 0.2, 0.1, 0.05],
        help="grid spacings in metres, each dividing the extent (default 0.5 0.3 0.2 0.1 0.05)",
    )
    parser.add_argument(
        "--terrain",
        choices=["perlin", "smooth"],
        nargs="+",
        default=["perlin", "smooth"],
        help="terrains to measure (default both)",
    )
    parser.add_argument(
        "--octaves",
        type=int,
        nargs="+",
        default=[PAPER.octaves],
        help="Perlin octaves, one sweep each (default 4)",
    )
    parser.add_argument("--seed", type=int, default=PAPER.seed, help="Perlin seed (default 10)")
    parser.add_argument(
        "--scale",
        type=float,
        default=DEFAULT_PERLIN_SCALE,
        help=f"Perlin scale, metres (default {DEFAULT_PERLIN_SCALE:g})",
    )
    parser.add_argument(
        "--bounds",
        type=float,
        nargs=4,
        default=list(PAPER.bounds),
        metavar=("XMIN", "XMAX", "YMIN", "YMAX"),
        help="extent, metres (default -7.5 7.5 -7.5 7.5)",
    )
    parser.add_argument(
        "--oversample",
        type=int,
        default=4,
        help=f"dense samples per cell and axis, 1 to {MAX_OVERSAMPLE} (default 4)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _print_table(name: str, hs: list[float], fits: dict[str, Any]) -> None:
    print(f"\n{name}")
    print(
        f"  {'fit':<12}{'h [m]':>7}{'E_max nodes':>13}{'dense sup':>12}{'dense RMS':>12}"
        f"{'Prop. 1':>9}{'epsilon':>11}"
    )
    for fit, result in fits.items():
        for h, r in zip(hs, result["reports"], strict=True):
            print(
                f"  {fit:<12}{h:>7g}{r['node_max_error']:>13.3e}{r['dense_max_error']:>12.3e}"
                f"{r['dense_rms_error']:>12.3e}{'holds' if r['prop1_holds'] else 'fails':>9}"
                f"{r['suggested_epsilon']:>11.3e}"
            )
    for fit, result in fits.items():
        node = "" if fit == "interpolate" else f", E_max {result['order_node']:.2f}"
        print(
            f"  fitted order ({fit}): sup {result['order_sup']:.2f}, "
            f"RMS {result['order_rms']:.2f}{node}"
        )


def run(args: argparse.Namespace) -> int:
    hs = sorted({float(h) for h in args.h}, reverse=True)
    if len(hs) < 2:
        raise ValueError(f"--h needs at least 2 distinct spacings to fit an order, got {args.h}")
    if min(hs) <= 0 or not np.all(np.isfinite(hs)):
        raise ValueError(f"--h values must be positive metres, got {args.h}")
    if args.seed < 0:
        raise ValueError(f"--seed must be a non-negative integer, got {args.seed}")
    check_number(args.scale, "--scale", positive=True, unit="m")
    for h in hs:  # every h must fit the extent: fail before the heavy work
        x, y = grid_axes(args.bounds, h)
    check_oversample(args.oversample, (x.size, y.size))  # the finest h's dense grid
    bounds: Bounds = (float(x[0]), float(x[-1]), float(y[0]), float(y[-1]))
    terrains: list[tuple[str, Terrain]] = []
    if "perlin" in args.terrain:
        for octaves in args.octaves:
            terrain = PerlinTerrain(
                bounds, octaves=octaves, seed=args.seed, scale=args.scale, h=hs[-1]
            )
            terrains.append(
                (f"perlin octaves={octaves} seed={args.seed} scale={args.scale:g}", terrain)
            )
    if "smooth" in args.terrain:
        terrains.append(("smooth analytic", SmoothTerrain(bounds)))
    results = []
    start = time.perf_counter()
    for name, terrain in terrains:
        fits = sweep(terrain, hs, args.oversample)
        results.append(
            {"terrain": name, "params": dict(getattr(terrain, "params", {})), "h": hs, "fits": fits}
        )
        if not args.json:
            _print_table(name, hs, fits)
    if args.json:
        print(json.dumps({"oversample": args.oversample, "results": results}, indent=2))
    else:
        print(f"\n({time.perf_counter() - start:.1f} s)")
    return 0
