"""MPPI (model-predictive path integral control), vectorised in numpy over samples.

At each control period the agent samples ``num_samples`` perturbations ``eps ~ N(0,
diag(noise_std^2))`` of its nominal control sequence over ``horizon`` periods, rolls all
of them out at once with :meth:`trav_env.dynamics.DubinsCar.step` (the env's own dynamics,
speed command clipped to the speed limit of eq. (9) on the spline ``T~``, as the env clips
it on the terrain), and scores each rollout ``i``::

    S_i = sum_h [ w_c (u1^2 + u2^2) + w_T T~(x_h, y_h)             (the paper's stage cost)
                  + w_v max(u1_cmd - v_max(T~), 0)^2                (speed-limit excess)
                  + w_nta [T~(x_h, y_h) > tau1 - margin]            (NTA penalty)
                  + w_nta [p_{h+1} outside the bounds]
                  + w_g |p_h - goal|                                (progress)
                  + w_h (1 - cos alpha_h) ]                         (facing the goal)
          + w_f |p_H - goal| + w_nta [T~(p_H) > tau1 - margin]      (terminal cost)

with ``alpha_h`` the bearing of the goal in the body frame (the facing term lets the
car turn on the spot toward the goal when driving forward is blocked, e.g. at the border).
The new nominal sequence is the softmin average ``sum_i w_i U_i`` of the sampled
sequences (clipped to the actuator box) with ``w_i ∝ exp(-(S_i - min S) / temperature)``;
its first control is applied, the sequence is shifted by one period and the last control
repeated.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from trav_env.baselines.agents import PrivilegedAgent
from trav_env.dynamics import DubinsCar

__all__ = ["MPPIAgent", "MPPIConfig"]


@dataclass(frozen=True)
class MPPIConfig:
    """MPPI settings.

    Attributes:
        num_samples: sampled control sequences per period (the batch of the rollouts).
        horizon: look-ahead in control periods (``horizon * dt`` seconds).
        iterations: MPPI updates per control period.
        temperature: ``lambda`` of the softmin weights, in cost units (lower: greedier).
        noise_std: standard deviations of the perturbations of ``(u1, u2)``, m/s and rad/s.
        control_weight: ``w_c``, weight of ``u1^2 + u2^2`` (the paper's: 1).
        traversability_weight: ``w_T``, weight of ``T~`` (the paper's: 1).
        speed_excess_weight: ``w_v``, per (m/s)^2 of commanded speed above the limit.
        nta_penalty: ``w_nta``, per rollout node with ``T~ > tau1 - nta_margin``.
        nta_margin: safety margin below ``tau1`` (``None``: the env's ``epsilon``).
        goal_weight: ``w_g``, per metre of distance to the goal at every node.
        heading_weight: ``w_h``, per unit of ``1 - cos alpha`` at every node.
        terminal_goal_weight: ``w_f``, per metre of distance to the goal at the horizon.
        seed: seed of the sampling generator (reseeded at each episode for reproducibility).
    """

    num_samples: int = 256
    horizon: int = 20
    iterations: int = 1
    temperature: float = 5.0
    noise_std: tuple[float, float] = (1.5, 0.6)
    control_weight: float = 1.0
    traversability_weight: float = 1.0
    speed_excess_weight: float = 50.0
    nta_penalty: float = 1.0e4
    nta_margin: float | None = None
    goal_weight: float = 10.0
    heading_weight: float = 10.0
    terminal_goal_weight: float = 50.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("num_samples", "horizon", "iterations"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if not (math.isfinite(self.temperature) and self.temperature > 0):
            raise ValueError(f"temperature must be positive, got {self.temperature!r}")
        if len(self.noise_std) != 2 or not all(math.isfinite(s) and s > 0 for s in self.noise_std):
            raise ValueError(f"noise_std must be two positive numbers, got {self.noise_std!r}")
        for name in (
            "control_weight",
            "traversability_weight",
            "speed_excess_weight",
            "nta_penalty",
            "nta_margin",
            "goal_weight",
            "heading_weight",
            "terminal_goal_weight",
        ):
            value = getattr(self, name)
            if name == "nta_margin" and value is None:
                continue
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a non-negative finite number, got {value!r}")


class MPPIAgent(PrivilegedAgent):
    """MPPI on the env's spline and dynamics (privileged: reads ``env.unwrapped``)."""

    name = "mppi"

    def __init__(self, config: MPPIConfig | None = None, **overrides: Any) -> None:
        super().__init__()
        base = asdict(config or MPPIConfig())
        unknown = sorted(set(overrides) - set(base))
        if unknown:
            raise ValueError(f"unknown MPPI settings {unknown}; known: {sorted(base)}")
        base.update(overrides)
        self.config = MPPIConfig(**base)
        self.car = DubinsCar()
        self.rng: np.random.Generator
        self.nominal: NDArray[np.float64]
        self._nta_margin: float

    def reset(self, env: gym.Env, info: dict[str, Any]) -> None:
        super().reset(env, info)
        margin = self.config.nta_margin
        self._nta_margin = float(self.env.config["epsilon"]) if margin is None else margin
        self.rng = np.random.default_rng(self.config.seed)
        self.nominal = np.zeros((self.config.horizon, 2))  # from rest, as the paper's u_0 = 0

    def rollout_costs(
        self, state: NDArray[np.float64], controls: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Costs ``S_i`` ``(K,)`` of control sequences ``controls`` ``(K, H, 2)`` from ``state``."""
        env, cfg = self.env, self.config
        limits = env.limits
        goal = env.scenario.goal[:2]
        xmin, xmax, ymin, ymax = env.scenario.map.bounds
        num = controls.shape[0]
        states = np.broadcast_to(state, (num, 3)).copy()
        cost = np.zeros(num)
        for h in range(controls.shape[1]):
            traversability = env.spline.value(states[:, 0], states[:, 1])
            limit = limits.speed_limit(traversability)
            command = controls[:, h]
            applied = np.stack([np.minimum(command[:, 0], limit), command[:, 1]], axis=-1)
            cost += cfg.control_weight * np.sum(applied**2, axis=-1)
            cost += cfg.traversability_weight * traversability
            cost += cfg.speed_excess_weight * np.maximum(command[:, 0] - limit, 0.0) ** 2
            cost += cfg.nta_penalty * (traversability > limits.tau1 - self._nta_margin)
            to_goal_x, to_goal_y = goal[0] - states[:, 0], goal[1] - states[:, 1]
            distance = np.hypot(to_goal_x, to_goal_y)
            cost += cfg.goal_weight * distance
            facing = (np.cos(states[:, 2]) * to_goal_x + np.sin(states[:, 2]) * to_goal_y) / (
                np.maximum(distance, 1e-9)
            )
            cost += cfg.heading_weight * (1.0 - facing)
            states = self.car.step(states, applied, env.dt)
            outside = (
                (states[:, 0] < xmin)
                | (states[:, 0] > xmax)
                | (states[:, 1] < ymin)
                | (states[:, 1] > ymax)
            )
            cost += cfg.nta_penalty * outside
        final_traversability = env.spline.value(states[:, 0], states[:, 1])
        cost += cfg.nta_penalty * (final_traversability > limits.tau1 - self._nta_margin)
        cost += cfg.terminal_goal_weight * np.hypot(states[:, 0] - goal[0], states[:, 1] - goal[1])
        return cost

    def control(self, state: NDArray[np.float64], time: float) -> NDArray[np.float64]:
        cfg, limits = self.config, self.env.limits
        low = np.array([0.0, -limits.omega_max])
        high = np.array([limits.max_speed, limits.omega_max])
        std = np.asarray(cfg.noise_std)
        for _ in range(cfg.iterations):
            noise = self.rng.normal(size=(cfg.num_samples, cfg.horizon, 2)) * std
            noise[0] = 0.0  # keep the nominal sequence itself among the samples
            controls = np.clip(self.nominal + noise, low, high)
            costs = self.rollout_costs(state, controls)
            weights = np.exp(-(costs - costs.min()) / cfg.temperature)
            weights /= weights.sum()
            self.nominal = np.einsum("k,khm->hm", weights, controls)
        action = self.nominal[0].copy()
        self.nominal = np.roll(self.nominal, -1, axis=0)
        self.nominal[-1] = self.nominal[-2]
        return action
