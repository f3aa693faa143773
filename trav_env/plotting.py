"""Map figures: a traversability map with its non-traversable area, and Fig. 1-style panels.

Matplotlib is imported lazily so that importing :mod:`trav_env` stays light; the
functions draw on a given :class:`matplotlib.axes.Axes` or build a figure and
save it. Coordinates are metres; ``values[i, j]`` is drawn at ``(x[i], y[j])``
with x to the right and y up.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from trav_env.fileio import atomic_savefig

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from matplotlib.image import AxesImage

    from trav_env.maps import TraversabilityMap

__all__ = [
    "check_figure_path",
    "draw_map",
    "map_axes",
    "map_figure",
    "map_legend",
    "map_panel_figure",
    "new_axes",
    "save_figure",
]

#: Colour map of traversability: light = free ground (T = 0), dark = non-traversable (T = 1).
CMAP = "viridis_r"
NTA_COLOR = "red"
#: Opacity of the NTA fill of :func:`draw_map`.
NTA_ALPHA = 0.35
#: Face colour of the start and goal markers (black edge).
MARKER_COLOR = "white"
#: Label of the colorbar of a map.
COLORBAR_LABEL = "traversability T"


def draw_map(
    ax: Axes,
    traversability_map: TraversabilityMap,
    tau1: float | None = 0.9,
    start: ArrayLike | None = None,
    goal: ArrayLike | None = None,
    title: str | None = None,
    *,
    shade_nta: bool = True,
    goal_tolerance: float | None = None,
) -> AxesImage:
    """Draw ``traversability_map`` on ``ax``; returns the image (for a colorbar).

    The one way the package draws a map: ``values[i, j]`` as the cell centred on
    ``(x[i], y[j])``, colour map :data:`CMAP` over ``[0, 1]``, axes limited to the
    map's bounds. ``tau1`` draws the boundary of the non-traversable area
    ``T > tau1`` in :data:`NTA_COLOR` (None: none) and, with ``shade_nta``, fills
    that area with it, translucent. ``start`` and ``goal`` (``(x, y, ...)`` in
    metres) are marked when given, and ``goal_tolerance`` (metres) draws the disc
    of the goal.
    """
    from matplotlib.patches import Circle

    m = traversability_map
    x0, x1, y0, y1 = m.bounds
    half = 0.5 * m.h
    image = ax.imshow(
        m.values.T,
        origin="lower",
        extent=(x0 - half, x1 + half, y0 - half, y1 + half),
        cmap=CMAP,
        vmin=0.0,
        vmax=1.0,
        interpolation="nearest",
    )
    if tau1 is not None and m.values.min() <= tau1 < m.values.max():
        if shade_nta:
            ax.contourf(m.x, m.y, m.values.T, levels=[tau1, 1.0], colors=NTA_COLOR, alpha=NTA_ALPHA)
        ax.contour(m.x, m.y, m.values.T, levels=[tau1], colors=NTA_COLOR, linewidths=1.2)
    for point, marker, label in ((start, "o", "start"), (goal, "*", "goal")):
        if point is not None:
            p = np.asarray(point, dtype=float)
            ax.plot(
                p[0],
                p[1],
                marker,
                color=MARKER_COLOR,
                markeredgecolor="black",
                markersize=11 if marker == "*" else 8,
                label=label,
                zorder=3,
            )
    if goal is not None and goal_tolerance is not None:
        p = np.asarray(goal, dtype=float)
        ax.add_patch(
            Circle(
                (float(p[0]), float(p[1])),
                goal_tolerance,
                facecolor="none",
                edgecolor="black",
                linewidth=1.0,
                zorder=3,
            )
        )
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title:
        ax.set_title(title)
    return image


def map_legend(ax: Axes, tau1: float | None, **legend_kwargs: Any) -> None:
    """The legend of ``ax``'s labelled artists plus, when ``tau1`` is given, the NTA."""
    from matplotlib.patches import Patch

    handles, _ = ax.get_legend_handles_labels()
    if tau1 is not None:
        handles.append(
            Patch(
                facecolor=NTA_COLOR,
                edgecolor=NTA_COLOR,
                alpha=NTA_ALPHA,
                label=f"NTA T > {tau1:g}",
            )
        )
    if handles:
        options = {"loc": "upper left", "fontsize": "small", "framealpha": 0.8, **legend_kwargs}
        ax.legend(handles=handles, **options)


def new_axes(figsize: tuple[float, float] = (6.4, 4.0)) -> tuple[Figure, Axes]:
    """A new off-screen figure (constrained layout, no pyplot) with one axes."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.add_subplot()


def map_axes(
    traversability_map: TraversabilityMap,
    tau1: float | None = 0.9,
    start: ArrayLike | None = None,
    goal: ArrayLike | None = None,
    title: str | None = None,
    *,
    goal_tolerance: float | None = None,
    figsize: tuple[float, float] = (6.4, 5.4),
) -> tuple[Figure, Axes]:
    """A new figure with the map (:func:`draw_map`) and its colorbar; returns it and the axes.

    Draw paths on the axes, then call :func:`map_legend`.
    """
    fig, ax = new_axes(figsize)
    image = draw_map(
        ax, traversability_map, tau1, start, goal, title, goal_tolerance=goal_tolerance
    )
    fig.colorbar(image, ax=ax, label=COLORBAR_LABEL)
    return fig, ax


def map_figure(
    traversability_map: TraversabilityMap,
    tau1: float | None = 0.9,
    start: ArrayLike | None = None,
    goal: ArrayLike | None = None,
    title: str | None = None,
) -> Figure:
    """One map with a colorbar and, when ``tau1`` is given, the NTA in the legend."""
    fig, ax = map_axes(traversability_map, tau1, start, goal, title)
    map_legend(ax, tau1)
    return fig


def map_panel_figure(
    maps: Sequence[TraversabilityMap],
    titles: Sequence[str],
    tau1: float | None = 0.9,
    columns: int = 3,
) -> Figure:
    """A Fig. 1-style grid of example maps sharing one colorbar."""
    from matplotlib.figure import Figure

    if len(maps) != len(titles) or not maps:
        raise ValueError(f"need as many titles as maps (>= 1), got {len(maps)} and {len(titles)}")
    columns = max(1, min(columns, len(maps)))
    rows = -(-len(maps) // columns)
    fig = Figure(figsize=(3.2 * columns + 0.8, 3.1 * rows), layout="constrained")
    axes = fig.subplots(rows, columns, squeeze=False)
    image = None
    for ax, m, title in zip(axes.flat[: len(maps)], maps, titles, strict=True):
        image = draw_map(ax, m, tau1, title=title)
    for ax in axes.flat[len(maps) :]:
        ax.set_axis_off()
    fig.colorbar(image, ax=axes, label=COLORBAR_LABEL, shrink=0.9)
    return fig


def check_figure_path(path: str | os.PathLike[str]) -> Path:
    """``path`` as a :class:`~pathlib.Path`; ValueError unless matplotlib can write its format.

    Call it before heavy work so that a bad ``--plot`` argument fails at once.
    """
    from matplotlib.backend_bases import FigureCanvasBase

    path = Path(path)
    suffix = path.suffix.lower().lstrip(".")
    formats = FigureCanvasBase.get_supported_filetypes()
    if suffix not in formats:
        raise ValueError(
            f"cannot draw to {path}: the suffix must be one of {', '.join(sorted(formats))}"
        )
    if path.is_dir():
        raise ValueError(f"cannot draw to {path}: it is a directory")
    return path


def save_figure(fig: Figure, path: str | os.PathLike[str], dpi: int = 120) -> None:
    """Save ``fig`` (format from the file suffix) atomically, creating the folder if needed."""
    path = check_figure_path(path)
    try:
        atomic_savefig(fig, path, dpi=dpi)
    except OSError as err:
        raise ValueError(f"cannot write {path}: {err}") from None
