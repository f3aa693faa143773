"""Matplotlib rendering of a navigation episode: map, NTA, path, robot and goal.

Frames are drawn off-screen with the Agg canvas (no display needed). The static
part (the map and its NTA contour, start and goal) is drawn once per episode and
cached as a bitmap; each frame restores it and redraws only the path and the
robot (blitting), so a frame costs a few milliseconds.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Polygon
from numpy.typing import NDArray

from trav_env.scenarios import Scenario

__all__ = ["EpisodeRenderer", "HumanWindow"]

_NON_INTERACTIVE = {"agg", "pdf", "ps", "svg", "pgf", "cairo", "template"}


class EpisodeRenderer:
    """Draws frames of one episode at a time.

    Args:
        size: side of the square frame, pixels.
        tau1: the NTA threshold drawn as a contour.
        goal_tolerance: radius of the goal disc, metres.
    """

    def __init__(self, size: int, tau1: float, goal_tolerance: float) -> None:
        self.size = size
        self.tau1 = tau1
        self.goal_tolerance = goal_tolerance
        self.figure = Figure(figsize=(size / 100.0, size / 100.0), dpi=100)
        self.canvas = FigureCanvasAgg(self.figure)
        ax = self.axes = self.figure.add_axes((0.09, 0.07, 0.88, 0.88))
        ax.tick_params(labelsize=7)
        self._image = ax.imshow(
            np.zeros((2, 2)),
            origin="lower",
            cmap="viridis",
            vmin=0.0,
            vmax=1.0,
            interpolation="nearest",
        )
        (self._start,) = ax.plot([], [], marker="o", color="white", markeredgecolor="black")
        (self._goal,) = ax.plot(
            [], [], marker="*", markersize=12, color="gold", markeredgecolor="black"
        )
        self._goal_disc = Circle(
            (0.0, 0.0), goal_tolerance, facecolor="none", edgecolor="white", linewidth=1.2
        )
        ax.add_patch(self._goal_disc)
        self._title = ax.set_title("", fontsize=8)
        self._nta = None
        self._background = None
        self._path = Line2D([], [], color="white", linewidth=1.8, animated=True)
        self._robot = Polygon(
            np.zeros((3, 2)),
            closed=True,
            facecolor="tab:red",
            edgecolor="black",
            linewidth=0.8,
            animated=True,
        )
        ax.add_line(self._path)
        ax.add_patch(self._robot)
        self._robot_size = 0.5

    def start_episode(self, scenario: Scenario) -> None:
        """Draw the static layer of ``scenario`` (map, NTA contour, start, goal) and cache it.

        The map is drawn with ``values[i, j]`` at ``(x[i], y[j])``: transposed, origin lower.
        """
        ax, m = self.axes, scenario.map
        half = 0.5 * m.h
        self._image.set_data(m.values.T)
        self._image.set_extent((m.x[0] - half, m.x[-1] + half, m.y[0] - half, m.y[-1] + half))
        if self._nta is not None:
            self._nta.remove()
            self._nta = None
        if m.values.min() < self.tau1 < m.values.max():
            self._nta = ax.contour(
                m.x, m.y, m.values.T, levels=[self.tau1], colors="red", linewidths=1.2
            )
        self._start.set_data([scenario.start[0]], [scenario.start[1]])
        self._goal.set_data([scenario.goal[0]], [scenario.goal[1]])
        self._goal_disc.set_center((float(scenario.goal[0]), float(scenario.goal[1])))
        self._title.set_text(f"{scenario.name}   (red: NTA, T > {self.tau1:g})")
        ax.set_xlim(m.x[0], m.x[-1])
        ax.set_ylim(m.y[0], m.y[-1])
        ax.set_aspect("equal")
        self._robot_size = 0.035 * max(m.x[-1] - m.x[0], m.y[-1] - m.y[0])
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
