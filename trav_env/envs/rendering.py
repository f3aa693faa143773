"""Matplotlib rendering of a navigation episode: map, NTA, path, robot and goal.

Frames are drawn off-screen with the Agg canvas (no display needed). The static
part (the map with its NTA, start and goal, drawn by :func:`trav_env.plotting.draw_map`
like every map of the package) is drawn once per episode and cached as a bitmap;
each frame restores it and redraws only the path and the robot (blitting), so a
frame costs a few milliseconds.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Polygon
from numpy.typing import NDArray

from trav_env.plotting import draw_map
from trav_env.scenarios import Scenario

__all__ = ["EpisodeRenderer", "HumanWindow"]

_NON_INTERACTIVE = {"agg", "pdf", "ps", "svg", "pgf", "cairo", "template"}


class EpisodeRenderer:
    """Draws frames of one episode at a time.

    Args:
        size: side of the square frame, pixels.
        tau1: the NTA threshold, shaded and outlined on the map.
        goal_tolerance: radius of the goal disc, metres.
    """

    def __init__(self, size: int, tau1: float, goal_tolerance: float) -> None:
        self.size = size
        self.tau1 = tau1
        self.goal_tolerance = goal_tolerance
        self.figure = Figure(figsize=(size / 100.0, size / 100.0), dpi=100)
        self.canvas = FigureCanvasAgg(self.figure)
        ax = self.axes = self.figure.add_axes((0.11, 0.09, 0.86, 0.85))
        ax.tick_params(labelsize=7)
        ax.xaxis.label.set_fontsize(7)
        ax.yaxis.label.set_fontsize(7)
        self._background = None
        self._path = Line2D([], [], color="tab:red", linewidth=1.8, animated=True)
        self._robot = Polygon(
            np.zeros((3, 2)),
            closed=True,
            facecolor="tab:red",
            edgecolor="black",
            linewidth=0.8,
            animated=True,
        )
        self._robot_size = 0.5

    def start_episode(self, scenario: Scenario) -> None:
        """Draw the static layer of ``scenario`` (map, NTA, start, goal) and cache it.

        The map is drawn by :func:`trav_env.plotting.draw_map`, as in every figure
        of the package; the path and the robot are animated artists drawn per frame.
        """
        ax, m = self.axes, scenario.map
        for artist in [*ax.images, *ax.collections, *ax.lines, *ax.patches]:
            artist.remove()  # the previous episode's layer (cheaper than ax.clear())
        draw_map(
            ax,
            m,
            self.tau1,
            scenario.start,
            scenario.goal,
            goal_tolerance=self.goal_tolerance,
        )
        ax.set_title(f"{scenario.name}   (red: NTA, T > {self.tau1:g})", fontsize=8)
        ax.add_line(self._path)
        ax.add_patch(self._robot)
        x0, x1, y0, y1 = m.bounds
        self._robot_size = 0.035 * max(x1 - x0, y1 - y0)
        self.canvas.draw()
        self._background = self.canvas.copy_from_bbox(self.figure.bbox)

    def frame(self, path_x: list[float], path_y: list[float], theta: float) -> NDArray[np.uint8]:
        """An RGB frame ``(size, size, 3)``: the cached map, the path and the robot at its end."""
        if self._background is None:
            raise RuntimeError("start_episode must be called before frame")
        self.canvas.restore_region(self._background)
        self._path.set_data(path_x, path_y)
        x, y, r = path_x[-1], path_y[-1], self._robot_size
        c, s = math.cos(theta), math.sin(theta)
        self._robot.set_xy(
            [
                (x + r * c, y + r * s),
                (x - 0.6 * r * c - 0.5 * r * s, y - 0.6 * r * s + 0.5 * r * c),
                (x - 0.6 * r * c + 0.5 * r * s, y - 0.6 * r * s - 0.5 * r * c),
            ]
        )
        self.axes.draw_artist(self._path)
        self.axes.draw_artist(self._robot)
        return np.asarray(self.canvas.buffer_rgba())[:, :, :3].copy()


class HumanWindow:
    """Shows frames in a pyplot window when the backend is interactive (a display exists).

    On a headless machine (Agg backend) :meth:`show` does nothing and
    :attr:`available` is False.
    """

    def __init__(self, fps: float) -> None:
        import matplotlib
        import matplotlib.pyplot as plt

        self._plt = plt
        self.fps = fps
        self.available = matplotlib.get_backend().lower() not in _NON_INTERACTIVE
        self._image = None
        self._figure = None

    def show(self, frame: NDArray[np.uint8]) -> None:
        if not self.available:
            return
        plt = self._plt
        if self._image is None or not plt.fignum_exists(self._figure.number):
            self._figure = plt.figure("trav-env")
            ax = self._figure.add_axes((0, 0, 1, 1))
            ax.set_axis_off()
            self._image = ax.imshow(frame)
        else:
            self._image.set_data(frame)
        plt.pause(1.0 / self.fps)

    def close(self) -> None:
        if self._figure is not None:
            self._plt.close(self._figure)
            self._figure = None
            self._image = None
