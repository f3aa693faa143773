"""The paper's section V set-up: every default the package takes from the paper, once.

The robot limits, the map, the scenario and the planner's horizon and margin all read
:data:`PAPER`; nothing else in the package writes these numbers out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["PAPER", "PaperSetup"]


@dataclass(frozen=True)
class PaperSetup:
    """Hoareau & Chapoutot, section V.

    Attributes:
        start, goal: ``(x, y, theta)``, metres and radians.
        bounds: domain ``(x_min, x_max, y_min, y_max)``, metres.
        h: map grid step, metres.
        octaves, seed: the Perlin map of Fig. 2.
        num_intervals: ``N``.
        final_times: the ``tf`` values of Figs. 2-5, seconds.
        final_time: the default ``tf``, seconds (the first of ``final_times``).
        epsilon: the spline-error margin of (13)-(15), traversability units.
        max_speed: unconstrained top speed, m/s.
        omega_max: largest turn rate, rad/s.
        speed_gain: ``K`` of eq. (9).
        tau0, tau1: the CTA and NTA thresholds of eqs. (8)-(9).
        iterations: the SCvx iterations the paper reports at ``tf = 8`` s.
    """

    start: tuple[float, float, float] = (-4.0, -7.0, 0.0)
    goal: tuple[float, float, float] = (4.0, 5.0, 0.0)
    bounds: tuple[float, float, float, float] = (-7.5, 7.5, -7.5, 7.5)
    h: float = 0.2
    octaves: int = 4
    seed: int = 10
    num_intervals: int = 40
    final_times: tuple[float, ...] = (8.0, 9.0, 10.0, 11.0)
    final_time: float = 8.0
    epsilon: float = 0.05
    max_speed: float = 20.0 / 3.6
    omega_max: float = math.pi / 3.0
    speed_gain: float = 5.0
    tau0: float = 0.2
    tau1: float = 0.9
    iterations: int = 15


#: The paper's set-up.
PAPER = PaperSetup()
