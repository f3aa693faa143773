"""``TravTrack-v0``: follow the SCvx reference of the episode across a traversability map.

The same car, terrain, physics, termination and scenarios as ``TravNav-v0``
(:class:`~trav_env.envs.travnav.TravNavEnv` is the base class: nothing is duplicated),
but at each reset the episode's reference is planned with SCvx
(:class:`baselines.scvx.SCvxPlanner`, the env's limits, ``epsilon``, ``final_time`` and
``num_intervals``) through the :class:`~trav_env.envs.plan_cache.PlanCache`, and the task
is to follow it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from baselines.result import PlanResult, PlanStatus
from trav_env.dynamics import wrap_angle
from trav_env.envs.config import (
    TRAVNAV_SCHEMA,
    ConfigSchema,
    Option,
    nonnegative_float,
    positive_int,
)
from trav_env.envs.plan_cache import PlanCache
from trav_env.envs.travnav import TravNavEnv, goal_distance, read_step_infos

__all__ = ["TRAVTRACK_SCHEMA", "TravTrackEnv"]


def _optional_directory(value: Any) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str) and not hasattr(value, "__fspath__"):
        raise ValueError("must be None or a directory path")
    return str(value)


def _flag(value: Any) -> bool:
    if not isinstance(value, bool):
        raise ValueError("must be True or False")
    return value


def _planner_overrides(value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ValueError("must be a dict of SCvxConfig fields")
    from baselines.scvx import SCvxConfig

    known = {f for f in SCvxConfig.__dataclass_fields__}
    reserved = {"limits", "epsilon", "final_time", "num_intervals"}
    unknown = sorted(set(value) - known)
    if unknown:
        raise ValueError(f"unknown SCvxConfig field(s) {unknown}")
    clash = sorted(set(value) & reserved)
    if clash:
        raise ValueError(f"{clash} come from the env's own keys; set those instead")
    return dict(value)


def _check_track(config: dict[str, Any]) -> None:
    """TravTrack relations: ``time_limit`` covers ``final_time + grace_time``."""
    window = config["final_time"] + config["grace_time"]
    if config["time_limit"] < window - 1e-9:
        raise ValueError(
            f"invalid config time_limit={config['time_limit']!r}: shorter than final_time + "
            f"grace_time = {window:g} s"
        )


_TRACK_OPTIONS = {
    "grace_time": Option(
        2.0,
        "success window after tf, s; the episode is truncated at tf + grace_time",
        nonnegative_float,
    ),
    "preview_steps": Option(5, "reference states previewed in the observation", positive_int),
    "preview_stride": Option(1, "control periods between previewed states", positive_int),
    "w_tracking": Option(1.0, "penalty per m^2 of position error, per second", nonnegative_float),
    "w_heading": Option(0.5, "penalty per rad^2 of heading error, per second", nonnegative_float),
    "w_effort": Option(
        0.01, "penalty per (u1^2 + u2^2) of the applied controls, per second", nonnegative_float
    ),
    "plan_cache_dir": Option(
        None,
        "directory of the on-disk plan cache (None: "
        "$TRAV_ENV_CACHE_DIR or ~/.cache/trav-env/plans)",
        _optional_directory,
    ),
    "plan_cache_disk": Option(True, "keep plans on disk too (False: memory only)", _flag),
    "planner": Option(
        {},
        "SCvxConfig overrides of the reference planner, e.g. {'max_iterations': 30}",
        _planner_overrides,
    ),
}
#: The configuration of ``TravTrack-v0``: every ``TravNav-v0`` key plus the tracking keys.
#: ``time_limit`` defaults to ``final_time + grace_time``.
TRAVTRACK_SCHEMA = TRAVNAV_SCHEMA.extend(
    options=_TRACK_OPTIONS,
    derived={"time_limit": lambda config: config["final_time"] + config["grace_time"]},
    checks=[_check_track],
)

#: Entries per previewed reference state: forward, left (m), heading difference (rad).
_PREVIEW_WIDTH = 3
#: Tracking entries before the preview.
_TRACK_HEAD = 5


def _goal_free_reward(info: Mapping[str, Any]) -> float:
    """The reward terms that do not depend on the goal: tracking, heading, effort, terminal."""
    return (
        info["reward_tracking"]
        + info["reward_heading"]
        + info["reward_effort"]
        + info["reward_terminal"]
    )


class TravTrackEnv(TravNavEnv):
    """Follow the episode's SCvx reference (the physics and scenarios of ``TravNav-v0``).

    ## Observation space
    ``Box(float32)``: the ``TravNav-v0`` vector observation (``9 + P*P`` entries, see
    :class:`~trav_env.envs.travnav.TravNavEnv`) followed by

    | entries        | meaning                                                   | bounds        |
    |----------------|-----------------------------------------------------------|---------------|
    | 0, 1           | tracking error: reference position now relative to the    | +- diagonal   |
    |                | robot, body frame (forward, left), m                      |               |
    | 2              | heading error ``wrap(theta_ref - theta)``, rad            | [-pi, pi]     |
    | 3, 4           | reference controls now ``(u1_ref, u2_ref)``, m/s, rad/s   | actuator box  |
    | 5 + 3j .. +2   | reference state ``(j + 1) * preview_stride`` periods      | +- diagonal,  |
    |                | ahead, body frame: forward, left (m), heading diff (rad)  | [-pi, pi]     |

    for ``j = 0 .. preview_steps - 1``. "Now" is the env's time; the reference is the
    plan's nodes interpolated linearly (states) and by first-order hold (controls), held
    at its last node after ``tf``. With ``obs_mode="goal"`` this vector is the
    ``observation`` entry of TravNav's goal ``Dict`` (``achieved_goal`` and
    ``desired_goal`` are positions), and ``compute_reward``
    (:meth:`tracking_goal_reward`) recomputes the success bonus for any goal, for HER.

    ## Rewards
    ``-(w_tracking |p - p_ref|^2 + w_heading dtheta^2 + w_effort (u1^2 + u2^2)) dt``
    after the step, ``- nta_penalty`` on entering the NTA, ``- out_of_bounds_penalty``
    on leaving the bounds, ``+ success_bonus`` on reaching the goal. ``info`` adds
    ``tracking_error`` (m), ``heading_error`` (rad), ``reward_tracking``,
    ``reward_heading``, ``reward_effort`` and ``reference_status`` to TravNav's keys;
    ``reset``'s ``info`` adds ``reference_status``, ``reference_cost`` (the paper's cost of
    the plan on the spline) and ``reference_defect`` (its largest dynamics defect, m: a
    plan SCvx stopped at its iteration limit may not be exactly drivable).

    ## Episode end
    As ``TravNav-v0`` (NTA, out of bounds, goal within ``goal_tolerance``), truncated at
    ``time_limit`` = ``final_time + grace_time`` by default: success means reaching the
    goal within tolerance by ``tf + grace_time``.

    ## Reference plans
    Planned at reset with SCvx on the episode's spline over ``(final_time,
    num_intervals)``, with the expert's fallbacks when SCvx leaves a plan that is not
    drivable (:class:`~baselines.expert.FallbackPlanner`: another initial guess, then a
    relaxed goal heading, then a turn on the spot first), and
    cached per scenario (:class:`~trav_env.envs.plan_cache.PlanCache`, keyed by the map,
    start, goal and planner settings; ``plan_cache_dir``, ``plan_cache_disk``): a reset
    of a scenario seen before costs no planning. The plan
    is :attr:`reference` on ``env.unwrapped`` (a :class:`~baselines.result.PlanResult`);
    :meth:`reference_at` evaluates it at any time.

    ## Arguments
    ``gym.make("trav_env:TravTrack-v0", **config)``: every key of ``TravNav-v0`` and the
    keys of :data:`TRAVTRACK_SCHEMA` (``print(TRAVTRACK_SCHEMA.describe())``).
    """

    config_schema: ConfigSchema = TRAVTRACK_SCHEMA

    def __init__(self, render_mode: str | None = None, **config: Any) -> None:
        super().__init__(render_mode=render_mode, **config)
        c = self.config
        b = c["bounds"]
        reach = math.hypot(b[1] - b[0], b[3] - b[2])
        limits = self.limits
        track_low = [-reach, -reach, -math.pi, 0.0, -limits.omega_max]
        track_high = [reach, reach, math.pi, limits.max_speed, limits.omega_max]
        preview_low = [-reach, -reach, -math.pi] * c["preview_steps"]
        preview_high = [reach, reach, math.pi] * c["preview_steps"]
        self._track_low = np.array(track_low + preview_low, dtype=np.float32)
        self._track_high = np.array(track_high + preview_high, dtype=np.float32)
        self._goal_conditioned = isinstance(self.observation_space, spaces.Dict)
        base = self.observation_space
        vector = base["observation"] if self._goal_conditioned else base
        augmented = spaces.Box(
            np.concatenate([vector.low, self._track_low]),
            np.concatenate([vector.high, self._track_high]),
            dtype=np.float32,
        )
        if self._goal_conditioned:
            self.compute_reward = self.tracking_goal_reward  # TravNav's goal_reward is not ours
            self.observation_space = spaces.Dict(
                {
                    "observation": augmented,
                    "achieved_goal": base["achieved_goal"],
                    "desired_goal": base["desired_goal"],
                }
            )
        else:
            self.observation_space = augmented
        self.plan_cache = PlanCache(c["plan_cache_dir"], disk=c["plan_cache_disk"])
        self._planners: Any = None
        #: The episode's reference plan (set by :meth:`reset`).
        self.reference: PlanResult | None = None
        self._preview_offsets = np.arange(1, c["preview_steps"] + 1) * c["preview_stride"] * self.dt

    # ------------------------------------------------------------------ public API

    @property
    def planners(self) -> Any:
        """The :class:`~baselines.expert.FallbackPlanner` of the references (made on first use)."""
        if self._planners is None:
            from baselines.expert import FallbackPlanner

            self._planners = FallbackPlanner(plan_cache=self.plan_cache, **self.config["planner"])
        return self._planners

    def reference_at(self, time: float | ArrayLike) -> tuple[NDArray[np.float64], ...]:
        """Reference ``(states (..., 3), controls (..., 2))`` at ``time`` seconds.

        States are interpolated linearly between nodes, controls by first-order hold;
        both are held at the last node after ``tf`` (and at the first before 0).
        """
        if self.reference is None:
            raise RuntimeError("call reset() before reference_at()")
        return self.reference.at(time)

    # ------------------------------------------------------------------ gym API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        observation, info = super().reset(seed=seed, options=options)
        plan = self.planners.plan(self)
        if plan.status is PlanStatus.SOLVER_ERROR or not (
            np.all(np.isfinite(plan.X)) and np.all(np.isfinite(plan.U))
        ):
            raise RuntimeError(
                f"SCvx gave no usable reference for scenario {self.scenario.name!r} "
                f"(status {plan.status.value})"
            )
        from baselines.expert import plan_defect

        self.reference = plan
        info = {
            **info,
            "reference_status": plan.status.value,
            "reference_cost": plan.cost,
            "reference_defect": plan_defect(plan),
        }
        return self._augment(observation, self._tracking(*self._reference_ahead())[0]), info

    def step(self, action: ArrayLike) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self.reference is None:
            raise RuntimeError("call reset() before step()")
        return super().step(action)

    def _finish_step(self, observation: Any, info: dict[str, Any]) -> tuple[Any, float]:
        """TravNav's observation augmented, the tracking terms added to ``info``, and the
        tracking reward (class doc)."""
        c = self.config
        tracking, tracking_error, heading_error = self._tracking(*self._reference_ahead())
        effort = info["speed"] ** 2 + info["turn_rate"] ** 2
        reward_tracking = -c["w_tracking"] * tracking_error**2 * self.dt
        reward_heading = -c["w_heading"] * heading_error**2 * self.dt
        reward_effort = -c["w_effort"] * effort * self.dt
        info.update(
            tracking_error=tracking_error,
            heading_error=heading_error,
            reward_tracking=reward_tracking,
            reward_heading=reward_heading,
            reward_effort=reward_effort,
            reference_status=self.reference.status.value,
        )
        if self._goal_conditioned:
            reward = float(
                self.tracking_goal_reward(
                    observation["achieved_goal"], observation["desired_goal"], info
                )
            )
        else:
            reward = _goal_free_reward(info) + info["reward_success"]
        return self._augment(observation, tracking), reward

    def tracking_goal_reward(
        self, achieved_goal: ArrayLike, desired_goal: ArrayLike, info: Any
    ) -> float | NDArray[np.float64]:
        """The step reward for goal positions ``(..., 2)`` (metres), batched over leading axes.

        ``compute_reward`` of ``obs_mode="goal"`` (for HER). The tracking, heading, effort
        and terminal terms come from the step ``info`` (one dict, or an array of them);
        the success bonus is recomputed for ``desired_goal``.
        """
        achieved = np.asarray(achieved_goal, dtype=float)
        desired = np.asarray(desired_goal, dtype=float)
        fixed = read_step_infos(info, _goal_free_reward, "the reward terms")
        shape = np.broadcast_shapes(achieved.shape, desired.shape)[:-1]
        reward = fixed.reshape(shape) + self._success_bonus(goal_distance(achieved, desired))
        return float(reward) if reward.ndim == 0 else reward

    # ------------------------------------------------------------------ internals

    def _reference_ahead(self) -> tuple[NDArray[np.float64], ...]:
        """The reference ``(states, controls)`` now and at the preview times."""
        return self.reference_at(np.concatenate([[self.time], self.time + self._preview_offsets]))

    def _augment(self, observation: Any, tracking: NDArray[np.float32]) -> Any:
        """TravNav's observation followed by the ``tracking`` entries (layout in the class doc)."""
        if self._goal_conditioned:
            vector = observation["observation"]
            return {**observation, "observation": np.concatenate([vector, tracking])}
        return np.concatenate([observation, tracking])

    def _tracking(
        self, states: NDArray[np.float64], controls: NDArray[np.float64]
    ) -> tuple[NDArray[np.float32], float, float]:
        """The tracking entries of the observation (layout in the class doc), the tracking
        error (m) and the heading error (rad) for the reference ``states``, ``controls``
        now and at the preview times."""
        x, y, theta = self._x, self._y, self._theta
        cos_t, sin_t = math.cos(theta), math.sin(theta)
        dx, dy = states[:, 0] - x, states[:, 1] - y
        forward = cos_t * dx + sin_t * dy
        left = -sin_t * dx + cos_t * dy
        heading = wrap_angle(states[:, 2] - theta)
        head = [forward[0], left[0], heading[0], controls[0, 0], controls[0, 1]]
        preview = np.stack([forward[1:], left[1:], heading[1:]], axis=-1).ravel()
        entries = np.clip(
            np.concatenate([head, preview]).astype(np.float32), self._track_low, self._track_high
        )
        return entries, math.hypot(dx[0], dy[0]), float(heading[0])
