"""Expert transitions as arrays: what imitation learns from and datasets store.

A light module (numpy only), so the datasets of the base install need no torch.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["Demonstrations"]


@dataclass
class Demonstrations:
    """Expert transitions: ``observations (T, n)``, ``actions (T, 2)`` in the action space,
    ``rewards (T,)``, ``episode_starts (T,)`` (True at each episode's first step) and the
    infos of the steps."""

    observations: NDArray[np.float32]
    actions: NDArray[np.float32]
    rewards: NDArray[np.float64]
    episode_starts: NDArray[np.bool_]
    infos: list[dict[str, Any]] = field(default_factory=list)

    def __post_init__(self) -> None:
        n = len(self.observations)
        if not (len(self.actions) == len(self.rewards) == len(self.episode_starts) == n):
            raise ValueError(
                "demonstrations need as many actions, rewards and starts as observations"
            )

    def __len__(self) -> int:
        return len(self.observations)

    def __add__(self, other: Demonstrations) -> Demonstrations:
        return Demonstrations(
            np.concatenate([self.observations, other.observations]),
            np.concatenate([self.actions, other.actions]),
            np.concatenate([self.rewards, other.rewards]),
            np.concatenate([self.episode_starts, other.episode_starts]),
            self.infos + other.infos,
        )
