"""Time B-spline value + gradient at random points against scipy's RectBivariateSpline.ev.

On the paper's map (octaves 4, seed 10, h = 0.2 m), ``BSplineSurface.value_and_gradient``
(value and both partial derivatives) and ``scipy.interpolate.RectBivariateSpline.ev``
(value only, cubic interpolating spline of the same map) are timed on the same
``--points`` random points in the map, in the same run, after a warm-up (numba
compilation). Each time is the median of ``--repeats`` runs; ``ratio`` is the scipy
time over ours (the speed-up; target >= 3). ``--points`` is at most 10^7 (about 80 MB
per coordinate array, a few seconds per timed run) and ``--repeats`` at most 1000.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections.abc import Callable

import numpy as np
from scipy.interpolate import RectBivariateSpline

from trav_env.maps import TraversabilityMap
from trav_env.paper import PAPER
from trav_env.spline import BSplineSurface
from trav_env.training.cli import check_int

#: largest ``--points`` (10 x the default)
MAX_POINTS = 10**7
#: largest ``--repeats``
MAX_REPEATS = 1000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--points",
        type=int,
        default=1_000_000,
        help="number of random evaluation points, 1 to 10^7 (default 10^6)",
    )
    parser.add_argument(
        "--repeats",
        type=int,
        default=5,
        help=f"timed runs, median, 1 to {MAX_REPEATS} (default 5)",
    )
    parser.add_argument(
        "--fit",
        choices=["paper", "interpolate"],
        default="paper",
        help="fit of our surface (same kernel either way)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the random points, >= 0")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def median_time(call: Callable[[], object], repeats: int) -> float:
    """Median wall time in seconds of ``repeats`` calls, after one warm-up call."""
    call()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def run(args: argparse.Namespace) -> int:
    check_int(args.points, "--points", 1, MAX_POINTS, "MAX_POINTS")
    check_int(args.repeats, "--repeats", 1, MAX_REPEATS, "MAX_REPEATS")
    check_int(args.seed, "--seed", 0)

    traversability_map, _ = TraversabilityMap.perlin(
        octaves=PAPER.octaves, seed=PAPER.seed, h=PAPER.h, bounds=PAPER.bounds
    )
    surface = BSplineSurface.from_map(traversability_map, args.fit)
    reference = RectBivariateSpline(
        traversability_map.x, traversability_map.y, traversability_map.values, kx=3, ky=3, s=0
    )
    x0, x1, y0, y1 = traversability_map.bounds
    rng = np.random.default_rng(args.seed)
    px = rng.uniform(x0, x1, args.points)
    py = rng.uniform(y0, y1, args.points)

    ours = median_time(lambda: surface.value_and_gradient(px, py), args.repeats)
    scipy_ev = median_time(lambda: reference.ev(px, py), args.repeats)
    figures = {
        "points": args.points,
        "repeats": args.repeats,
        "fit": args.fit,
        "bspline_value_and_gradient_s": ours,
        "scipy_rectbivariate_ev_value_s": scipy_ev,
        "bspline_points_per_s": args.points / ours,
        "scipy_points_per_s": args.points / scipy_ev,
        "ratio": scipy_ev / ours,
        "target_ratio": 3.0,
        "python": platform.python_version(),
    }
    if args.json:
        print(json.dumps(figures, indent=2))
    else:
        print(
            f"{args.points} random points on the paper map "
            f"({traversability_map.shape[0]} x {traversability_map.shape[1]}, h = "
            f"{traversability_map.h:g} m), median of {args.repeats}:"
        )
        print(f"  BSplineSurface.value_and_gradient (fit={args.fit}): {1e3 * ours:9.2f} ms")
        print(f"  RectBivariateSpline.ev (value only):          {1e3 * scipy_ev:9.2f} ms")
        print(f"  ratio (speed-up): {figures['ratio']:.2f}x (target >= 3)")
    return 0
