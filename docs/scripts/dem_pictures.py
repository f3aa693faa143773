"""Pictures of the real-terrain family (:mod:`trav_env.dem`) for the documentation.

Usage::

    python docs/scripts/dem_pictures.py OUT_DIR [--episodes N]

writes to ``OUT_DIR`` (the docs use ``docs/images/dem``):

* ``tiles.png``: the two DEM tiles (elevation, metres), their five bands coloured by
  split and the windows of each split drawn over them (at the default 15 m domain);
* ``windows.png``: the traversability maps of the first six episodes of suite
  ``dem-test``, with their starts and goals;
* ``paths.png``: the paths of the SCvx expert, A* + pure pursuit and MPPI on the first
  ``N`` (default 4) episodes of suite ``dem-test``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import matplotlib
import numpy as np

matplotlib.use("Agg")
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

import trav_env  # noqa: F401  (registers TravNav-v1)
from trav_env.baselines.registry import make_agent
from trav_env.dem import BAND_SPLITS, DEM_TILES, split_windows, tile_bands, tile_grid
from trav_env.plotting import draw_map, map_legend, save_figure
from trav_env.suites import DEM_SPLITS, suite_episode
from trav_env.training.evaluation import run_episode

BOUNDS = (-7.5, 7.5, -7.5, 7.5)
COLOURS = {"train": "tab:blue", "val": "tab:orange", "test": "tab:red"}
AGENTS = {"scvx": "tab:red", "astar-pp": "tab:blue", "mppi": "tab:green"}


def tiles_figure() -> Figure:
    fig = Figure(figsize=(13, 6), layout="constrained")
    axes = fig.subplots(1, len(DEM_TILES))
    for ax, tile in zip(axes, DEM_TILES.values(), strict=True):
        grid = tile_grid(tile.name)
        km = 1e-3
        extent = (0, grid.extent[0] * km, 0, grid.extent[1] * km)
        elevation = (
            grid.elevation
            if grid.nodata is None
            else np.ma.masked_where(grid.nodata, grid.elevation)
        )  # water (no data) left blank, on a light blue background
        ax.set_facecolor("lightsteelblue")
        image = ax.imshow(elevation.T, origin="lower", extent=extent, cmap="terrain")
        fig.colorbar(image, ax=ax, label="elevation, m", shrink=0.8)
        for (band, offset), split in zip(tile_bands(tile.name), BAND_SPLITS, strict=True):
            width, height = band.extent
            xy = (offset * km, 0.0) if tile.band_axis == "x" else (0.0, offset * km)
            ax.add_patch(
                Rectangle(xy, width * km, height * km, color=COLOURS[split], alpha=0.18, lw=0)
            )
            ax.add_patch(
                Rectangle(xy, width * km, height * km, fill=False, ec=COLOURS[split], lw=1.5)
            )
        for split in DEM_SPLITS:
            windows = [w for w in split_windows(split, BOUNDS) if w.tile == tile.name]
            sample = np.random.default_rng(0).permutation(len(windows))[:25]
            for w in (windows[k] for k in sample):
                x0, x1, y0, y1 = w.footprint()
                ax.add_patch(
                    Rectangle(
                        (x0 * km, y0 * km),
                        (x1 - x0) * km,
                        (y1 - y0) * km,
                        fill=False,
                        ec=COLOURS[split.removeprefix("dem-")],
                        lw=0.6,
                    )
                )
        counts = ", ".join(
            f"{s}: {sum(w.tile == tile.name for w in split_windows(s, BOUNDS))}" for s in DEM_SPLITS
        )
        ax.set_title(
            f"{tile.name}: scale 1/{1 / tile.scale:g}, windows {counts}\n"
            "(bands: blue train, orange val, red test; 25 windows of each split outlined)",
            fontsize=9,
        )
        ax.set_xlabel("east, km")
        ax.set_ylabel("north, km")
    return fig


def windows_figure() -> Figure:
    fig = Figure(figsize=(13, 8.6), layout="constrained")
    axes = fig.subplots(2, 3)
    overrides, _ = suite_episode("dem-test", 0)
    env = gym.make("trav_env:TravNav-v1", **overrides)
    for i, ax in enumerate(axes.flat):
        env.reset(seed=i)
        sc = env.unwrapped.scenario
        image = draw_map(ax, sc.map, 0.9, sc.start, sc.goal, f"dem-test {i}: {sc.name}")
    fig.colorbar(image, ax=axes, label="traversability T", shrink=0.8)
    map_legend(axes.flat[0], 0.9, fontsize=7)
    return fig


def paths_figure(episodes: int) -> Figure:
    columns = min(episodes, 2)
    rows = -(-episodes // columns)
    fig = Figure(figsize=(6.4 * columns, 5.6 * rows), layout="constrained")
    axes = fig.subplots(rows, columns, squeeze=False)
    for i, ax in enumerate(axes.flat[:episodes]):
        overrides, seed = suite_episode("dem-test", i)
        env = gym.make("trav_env:TravNav-v1", **overrides)
        outcomes = []
        for name, colour in AGENTS.items():
            record = run_episode(make_agent(name), env, seed=seed)
            sc = env.unwrapped.scenario
            if not outcomes:
                draw_map(ax, sc.map, 0.9, sc.start, sc.goal, None)
            ax.plot(record.path[:, 0], record.path[:, 1], "-", color=colour, lw=2, label=name)
            outcomes.append(f"{name} {record.outcome}")
        ax.set_title(f"dem-test {i}: {sc.name}\n{', '.join(outcomes)}", fontsize=9)
        ax.legend(fontsize=8, loc="lower right")
    for ax in axes.flat[episodes:]:
        ax.set_axis_off()
    return fig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--episodes", type=int, default=4)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    save_figure(tiles_figure(), args.out / "tiles.png", dpi=100)
    save_figure(windows_figure(), args.out / "windows.png", dpi=90)
    save_figure(paths_figure(args.episodes), args.out / "paths.png", dpi=90)
    print(f"wrote {args.out}/tiles.png, windows.png, paths.png")


if __name__ == "__main__":
    main()
