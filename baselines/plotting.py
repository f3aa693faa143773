"""Figures 2-5 of the paper for a set of plans on one map (off-screen matplotlib figures).

- Fig. 2: the trajectories on the map, the initial trajectory in black;
- Fig. 3: ``u1`` against its speed limit (14) along each plan;
- Fig. 4: ``T~`` along each plan against ``tau1`` and ``tau1 - epsilon``;
- Fig. 5: ``u2`` against ``+- omega_max``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from trav_env.maps import Terrain, TraversabilityMap
from trav_env.plans import PlanResult
from trav_env.plotting import map_axes, map_legend, new_axes, save_figure
from trav_env.robot import RobotLimits
from trav_env.spline import BSplineSurface

__all__ = ["plot_figures"]


def _label(result: PlanResult) -> str:
    return f"tf = {result.t[-1]:g} s ({result.status.value})"


def plot_figures(
    results: Sequence[PlanResult],
    traversability_map: TraversabilityMap,
    spline: BSplineSurface,
    limits: RobotLimits,
    epsilon: float,
    directory: str | Path,
    prefix: str = "",
    terrain: Terrain | None = None,
) -> list[Path]:
    """Write ``fig2_trajectories.png`` .. ``fig5_u2.png`` into ``directory``; return their paths.

    With ``terrain``, Fig. 4 also shows the true ``T`` along the densely integrated path.
    """
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    colors = matplotlib.colormaps["plasma"](np.linspace(0.0, 0.8, max(len(results), 1)))
    paths = []

    start = goal = None
    if results:
        start, goal = results[0].X[0], results[0].X[-1]
    fig, ax = map_axes(
        traversability_map,
        limits.tau1,
        start,
        goal,
        title="Fig. 2: trajectories",
        figsize=(6.4, 5.6),
    )
    drawn_initial = []
    for result in results:
        if result.initial_X is not None and not any(
            np.array_equal(result.initial_X[:, :2], d) for d in drawn_initial
        ):
            ax.plot(
                result.initial_X[:, 0],
                result.initial_X[:, 1],
                "k--",
                lw=1.2,
                label="initial" if not drawn_initial else None,
            )
            drawn_initial.append(result.initial_X[:, :2])
    for result, color in zip(results, colors, strict=False):
        ax.plot(
            result.X[:, 0], result.X[:, 1], "-o", color=color, ms=2.5, lw=1.5, label=_label(result)
        )
    map_legend(ax, limits.tau1, fontsize=7)
    paths.append(_save(fig, out / f"{prefix}fig2_trajectories.png"))

    fig, ax = new_axes((6.4, 4.0))
    for result, color in zip(results, colors, strict=False):
        t_nodes = spline.value(result.X[:, 0], result.X[:, 1])
        ax.plot(result.t, result.U[:, 0], "-o", color=color, ms=2.5, label=f"u1, {_label(result)}")
        ax.plot(
            result.t,
            limits.speed_limit(t_nodes + epsilon),
            "--",
            color=color,
            lw=1.0,
            label=f"limit (14), tf = {result.t[-1]:g} s",
        )
    ax.set(xlabel="t [s]", ylabel="speed [m/s]", title="Fig. 3: u1 and its speed limit")
    ax.legend(fontsize=6, ncol=2)
    paths.append(_save(fig, out / f"{prefix}fig3_u1.png"))

    fig, ax = new_axes((6.4, 4.0))
    for result, color in zip(results, colors, strict=False):
        ax.plot(
            result.t,
            spline.value(result.X[:, 0], result.X[:, 1]),
            "o" if terrain is not None else "-o",
            color=color,
            ms=3,
            label=f"T~ at nodes, {_label(result)}",
        )
        if terrain is not None:
            times, states, _ = result.dense_trajectory()
            ax.plot(times, terrain(states[:, 0], states[:, 1]), "-", color=color, lw=1.0)
    ax.axhline(limits.tau1, color="red", lw=1.0, label="tau1")
    ax.axhline(limits.tau1 - epsilon, color="red", ls="--", lw=1.0, label="tau1 - epsilon")
    ax.axhline(limits.tau0, color="orange", ls=":", lw=1.0, label="tau0")
    ax.set(
        xlabel="t [s]",
        ylabel="traversability",
        title="Fig. 4: traversability along the path"
        + (" (lines: true T between nodes)" if terrain is not None else ""),
        ylim=(0, 1),
    )
    ax.legend(fontsize=7)
    paths.append(_save(fig, out / f"{prefix}fig4_traversability.png"))

    fig, ax = new_axes((6.4, 4.0))
    for result, color in zip(results, colors, strict=False):
        ax.plot(result.t, result.U[:, 1], "-o", color=color, ms=2.5, label=_label(result))
    for sign in (1, -1):
        ax.axhline(
            sign * limits.omega_max,
            color="red",
            ls="--",
            lw=1.0,
            label="+- omega_max" if sign > 0 else None,
        )
    ax.set(xlabel="t [s]", ylabel="u2 [rad/s]", title="Fig. 5: angular velocity u2")
    ax.legend(fontsize=7)
    paths.append(_save(fig, out / f"{prefix}fig5_u2.png"))
    return paths


def _save(fig: Figure, path: Path) -> Path:
    save_figure(fig, path, dpi=110)
    return path
