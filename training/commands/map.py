"""Build a traversability map and its B-spline surface; save it, plot it, report the spline error.

The map comes from the paper's scenario (``--scenario paper``), a Perlin terrain
(``--octaves``, ``--seed``, ``--scale``, ``--h``, ``--bounds``) or an image
(``--dem FILE`` for heights, ``--image FILE`` for traversability, both with
``--bounds``). ``--out F.npz`` writes ``x``, ``y``, ``T`` (``T[i, j]`` at
``(x[i], y[j])``), the generator's ``params`` (JSON) and the spline's knots ``tx``,
``ty`` and coefficients ``c``, so that
``scipy.interpolate.NdBSpline((tx, ty), c, 3)`` is the exact surface; the file
also loads with ``TraversabilityMap.load``. ``--plot F.png`` draws the map with
its non-traversable area (``T > tau1``); several ``--octaves`` give a Fig. 1-style
panel, one map per octave count.

Limits, checked before any map is built: the map grid (from ``--bounds`` and ``--h``, or
the image's size) has at most ``MAX_GRID_NODES`` (2048 x 2048) nodes; ``1 <=
--oversample <= 64`` and the dense grid of the error report has at most 4096 x 4096
points; a panel has at most 24 maps. ``--out`` and ``--plot`` (two different files) are
checked first and written atomically.

Examples::

    trav-env map --scenario paper --plot paper.png --out paper.npz
    trav-env map --octaves 1 2 3 4 5 6 --seed 10 --plot fig1.png
    trav-env map --dem heights.png --bounds 0 20 0 20 --height-range 0 2
"""

from __future__ import annotations

import argparse
import os
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from trav_env.fileio import atomic_savefig, check_writable_file
from trav_env.maps import DEFAULT_PERLIN_SCALE, Terrain, TraversabilityMap, grid_axes
from trav_env.paper import PAPER
from trav_env.plotting import check_figure_path, map_figure, map_panel_figure
from trav_env.scenarios import paper_scenario
from trav_env.spline import BSplineSurface
from trav_env.training.cli import check_int, check_number

DEFAULT_OCTAVES = PAPER.octaves
DEFAULT_SEED = PAPER.seed
#: largest ``--oversample`` (dense samples per cell and axis of the error report)
MAX_OVERSAMPLE = 64
#: largest dense grid of an error report, points (4096 x 4096, about 0.8 GB of work arrays)
MAX_DENSE_POINTS = 2**24
#: most maps in one ``--octaves`` panel (8 rows of 3)
MAX_PANEL_MAPS = 24


def check_oversample(oversample: int, shape: tuple[int, int], option: str = "--oversample") -> int:
    """``oversample`` if within ``[1, MAX_OVERSAMPLE]`` and the dense grid of the error
    report of a map of ``shape`` nodes has at most ``MAX_DENSE_POINTS`` points."""
    check_int(oversample, option, 1, MAX_OVERSAMPLE, "MAX_OVERSAMPLE")
    nx, ny = ((n - 1) * oversample + 1 for n in shape)
    if nx * ny > MAX_DENSE_POINTS:
        raise ValueError(
            f"{option} {oversample} on a {shape[0]} x {shape[1]} map gives a {nx} x {ny} dense "
            f"grid, more than MAX_DENSE_POINTS = {MAX_DENSE_POINTS} points; lower it"
        )
    return oversample


def add_arguments(parser: argparse.ArgumentParser) -> None:
    source = parser.add_argument_group("map source (default: Perlin, octaves 4, seed 10)")
    source.add_argument("--scenario", choices=["paper"], help="the paper's map, start and goal")
    source.add_argument(
        "--octaves",
        type=int,
        nargs="+",
        metavar="O",
        help="Perlin octaves; several give a panel of examples",
    )
    source.add_argument("--seed", type=int, help=f"Perlin seed (default {DEFAULT_SEED})")
    source.add_argument(
        "--scale",
        type=float,
        default=DEFAULT_PERLIN_SCALE,
        help=f"Perlin horizontal scale, metres (default {DEFAULT_PERLIN_SCALE:g})",
    )
    source.add_argument("--persistence", type=float, default=0.5, help="Perlin persistence")
    source.add_argument("--lacunarity", type=float, default=2.0, help="Perlin lacunarity")
    source.add_argument(
        "--h", type=float, default=PAPER.h, help="grid spacing, metres (default 0.2)"
    )
    source.add_argument(
        "--bounds",
        type=float,
        nargs=4,
        metavar=("XMIN", "XMAX", "YMIN", "YMAX"),
        help="map extent, metres (default -7.5 7.5 -7.5 7.5)",
    )
    source.add_argument(
        "--dem", metavar="FILE", help="grayscale PNG/TIFF of heights (needs --bounds)"
    )
    source.add_argument(
        "--image",
        metavar="FILE",
        help="grayscale PNG/TIFF of traversability in [0, 1] (needs --bounds)",
    )
    source.add_argument(
        "--height-range",
        type=float,
        nargs=2,
        default=(0.0, 1.0),
        metavar=("LOW", "HIGH"),
        help="heights in metres of the darkest and brightest DEM pixel",
    )
    parser.add_argument(
        "--fit",
        choices=["paper", "interpolate"],
        default="paper",
        help="spline fit (default paper: control points = map values)",
    )
    parser.add_argument(
        "--tau1",
        type=float,
        default=PAPER.tau1,
        help="NTA threshold drawn and counted (default 0.9)",
    )
    parser.add_argument(
        "--oversample",
        type=int,
        default=8,
        help=f"dense samples per cell and axis of the error report, 1 to {MAX_OVERSAMPLE} "
        "(default 8)",
    )
    parser.add_argument("--out", metavar="F.npz", help="write map, knots and coefficients")
    parser.add_argument("--plot", metavar="F.png", help="draw the map (or a panel of maps)")


def _check_args(args: argparse.Namespace) -> None:
    files = [name for name in ("dem", "image") if getattr(args, name)]
    if len(files) > 1:
        raise ValueError("give at most one of --dem and --image")
    if files and args.bounds is None:
        raise ValueError(f"--{files[0]} needs --bounds XMIN XMAX YMIN YMAX (metres)")
    if args.scenario and (args.octaves or args.seed is not None or files or args.bounds):
        raise ValueError(
            "--scenario paper fixes the map: drop --octaves, --seed, --bounds, --dem, --image"
        )
    if files and (args.octaves or args.seed is not None):
        raise ValueError(f"--{files[0]} reads the map from a file: drop --octaves and --seed")
    if args.out and args.octaves and len(args.octaves) > 1:
        raise ValueError("--out writes one map: give a single --octaves value")
    if args.octaves and len(args.octaves) > MAX_PANEL_MAPS:
        raise ValueError(
            f"--octaves: at most {MAX_PANEL_MAPS} maps in a panel (MAX_PANEL_MAPS), "
            f"got {len(args.octaves)}"
        )
    if not 0.0 <= args.tau1 <= 1.0:
        raise ValueError(f"--tau1 must lie in [0, 1], got {args.tau1}")
    check_int(args.oversample, "--oversample", 1, MAX_OVERSAMPLE, "MAX_OVERSAMPLE")
    if args.seed is not None and args.seed < 0:
        raise ValueError(f"--seed must be a non-negative integer, got {args.seed}")
    for name in ("scale", "persistence", "lacunarity"):
        check_number(getattr(args, name), f"--{name}")
    for value in args.height_range:
        check_number(value, "--height-range", unit="m")
    if not files:  # the grid, from the bounds and h, before building anything
        bounds = PAPER.bounds if args.bounds is None else tuple(args.bounds)
        check_number(args.h, "--h", positive=True, unit="m")
        x, y = grid_axes(bounds, args.h)
        check_oversample(args.oversample, (x.size, y.size))
    if args.out:
        check_writable_file(args.out, "--out")
    if args.plot:
        check_figure_path(args.plot)
        check_writable_file(args.plot, "--plot")
    if args.out and args.plot and os.path.realpath(args.out) == os.path.realpath(args.plot):
        raise ValueError(
            f"--out and --plot name the same file {args.out!r}: the figure would replace the map"
        )


class _Built(NamedTuple):
    title: str
    map: TraversabilityMap
    terrain: Terrain
    start: NDArray[np.float64] | None = None
    goal: NDArray[np.float64] | None = None


def _build(args: argparse.Namespace) -> list[_Built]:
    """The requested maps, each with its terrain (the truth of the error report)."""
    if args.dem or args.image:
        kind, path = ("dem", args.dem) if args.dem else ("traversability", args.image)
        traversability_map = TraversabilityMap.from_image(
            path, args.bounds, kind=kind, height_range=tuple(args.height_range)
        )
        return [_Built(str(path), traversability_map, traversability_map.terrain())]
    perlin = {"scale": args.scale, "persistence": args.persistence, "lacunarity": args.lacunarity}
    if args.scenario == "paper":
        scenario = paper_scenario(h=args.h, **perlin)
        return [
            _Built("paper scenario", scenario.map, scenario.terrain, scenario.start, scenario.goal)
        ]
    bounds = PAPER.bounds if args.bounds is None else tuple(args.bounds)
    seed = DEFAULT_SEED if args.seed is None else args.seed
    built = []
    for octaves in args.octaves or [DEFAULT_OCTAVES]:
        traversability_map, terrain = TraversabilityMap.perlin(
            octaves=octaves, seed=seed, h=args.h, bounds=bounds, **perlin
        )
        built.append(_Built(f"octaves {octaves}, seed {seed}", traversability_map, terrain))
    return built


def _summary(title: str, traversability_map: TraversabilityMap, report: Any, tau1: float) -> str:
    values = traversability_map.values
    nx, ny = traversability_map.shape
    nta = float(np.mean(values > tau1))
    return (
        f"{title}: {nx} x {ny} nodes, h = {traversability_map.h:g} m, "
        f"bounds {tuple(round(b, 6) for b in traversability_map.bounds)}\n"
        f"  T range [{values.min():.4f}, {values.max():.4f}], NTA (T > {tau1:g}) "
        f"{100 * nta:.2f}% of nodes\n"
        f"  spline fit={report.fit}: E_max at nodes {report.node_max_error:.3e}, dense sup error "
        f"{report.dense_max_error:.3e}, RMS {report.dense_rms_error:.3e} "
        f"(x{report.oversample}); Prop. 1 {'holds' if report.prop1_holds else 'fails'}; "
        f"suggested epsilon {report.suggested_epsilon:.3e}"
    )


def save_map_and_spline(
    path: str, traversability_map: TraversabilityMap, surface: BSplineSurface
) -> None:
    """Write the map and the spline (``tx``, ``ty``, ``c``, ``fit``) to ``path``, atomically."""
    tx, ty = surface.knots
    traversability_map.save(path, tx=tx, ty=ty, c=surface.coefficients, fit=np.array(surface.fit))


def run(args: argparse.Namespace) -> int:
    _check_args(args)
    built = _build(args)
    for item in built:  # an image's grid is known once read (its size was checked first)
        check_oversample(args.oversample, item.map.shape)
    for item in built:
        surface = BSplineSurface.from_map(item.map, args.fit)
        report = surface.error_report(item.terrain, oversample=args.oversample)
        print(_summary(item.title, item.map, report, args.tau1))
        if args.out:
            save_map_and_spline(args.out, item.map, surface)
            print(f"  wrote {args.out}")
    if args.plot:
        if len(built) == 1:
            item = built[0]
            figure = map_figure(item.map, args.tau1, item.start, item.goal, title=item.title)
        else:
            figure = map_panel_figure([b.map for b in built], [b.title for b in built], args.tau1)
        atomic_savefig(figure, args.plot)
        print(f"  wrote {args.plot}")
    return 0
