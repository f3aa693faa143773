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

Examples::

    trav-env map --scenario paper --plot paper.png --out paper.npz
    trav-env map --octaves 1 2 3 4 5 6 --seed 10 --plot fig1.png
    trav-env map --dem heights.png --bounds 0 20 0 20 --height-range 0 2
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from trav_env.maps import DEFAULT_PERLIN_SCALE, Terrain, TraversabilityMap
from trav_env.paper import PAPER
from trav_env.plotting import check_figure_path, map_figure, map_panel_figure, save_figure
from trav_env.scenarios import paper_scenario
from trav_env.spline import BSplineSurface

DEFAULT_OCTAVES = PAPER.octaves
DEFAULT_SEED = PAPER.seed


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
        help="dense samples per cell and axis of the error report (default 8)",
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
    if not 0.0 <= args.tau1 <= 1.0:
        raise ValueError(f"--tau1 must lie in [0, 1], got {args.tau1}")
    if args.oversample < 1:
        raise ValueError(f"--oversample must be >= 1, got {args.oversample}")
    if args.out and Path(args.out).is_dir():
        raise ValueError(f"--out {args.out} is a directory, give a file name (F.npz)")
    if args.plot:
        check_figure_path(args.plot)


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
    try:
        traversability_map.save(
            path, tx=tx, ty=ty, c=surface.coefficients, fit=np.array(surface.fit)
        )
    except OSError as err:
        raise ValueError(f"cannot write {path}: {err}") from None


def run(args: argparse.Namespace) -> int:
    _check_args(args)
    built = _build(args)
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
        save_figure(figure, args.plot)
        print(f"  wrote {args.plot}")
    return 0
