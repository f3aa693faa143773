"""Robot limits and the traversability specifications of section IV (TA, CTA, NTA)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from trav_env.paper import PAPER

__all__ = ["RobotLimits"]


@dataclass(frozen=True)
class RobotLimits:
    """What the robot can do, and how traversability restricts it.

    Attributes:
        max_speed: unconstrained top speed ``max_speed`` in m/s (paper: 20/3.6).
        omega_max: largest turn rate ``|u2|`` in rad/s (paper: pi/3).
        speed_gain: the velocity gain ``K`` of eq. (9) (paper: 5).
        tau0: traversability below which speed is unrestricted (TA), in [0, 1] (paper: 0.2).
        tau1: traversability above which ground is non-traversable (NTA), in [0, 1] (paper: 0.9).
    """

    max_speed: float = PAPER.max_speed
    omega_max: float = PAPER.omega_max
    speed_gain: float = PAPER.speed_gain
    tau0: float = PAPER.tau0
    tau1: float = PAPER.tau1

    def __post_init__(self) -> None:
        for name in ("max_speed", "omega_max"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if not (math.isfinite(self.speed_gain) and self.speed_gain >= 0):
            raise ValueError(f"speed_gain (K) must be >= 0, got {self.speed_gain!r}")
        if not (0.0 <= self.tau0 < self.tau1 <= 1.0):
            raise ValueError(
                f"thresholds must satisfy 0 <= tau0 < tau1 <= 1, got tau0={self.tau0!r}, "
                f"tau1={self.tau1!r}"
            )

    def speed_limit(self, traversability: ArrayLike | float) -> NDArray[np.float64] | float:
        """Admissible speed of eq. (9), m/s: ``max_speed / (1 + K max(T - tau0, 0))``.

        A Python float in gives a float out (the environment's hot path); arrays broadcast.
        """
        if isinstance(traversability, float):
            return self.max_speed / (1.0 + self.speed_gain * max(traversability - self.tau0, 0.0))
        t = np.asarray(traversability, dtype=float)
        return self.max_speed / (1.0 + self.speed_gain * np.maximum(t - self.tau0, 0.0))

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)
