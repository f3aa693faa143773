"""``TravNav-v1``: drive a Dubins car to a goal across a traversability map (paper, sec. IV-V)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from trav_env.dem import draw_scenario
from trav_env.envs import batch_reset, infos, kernel
from trav_env.envs.config import TRAVNAV_SCHEMA, ConfigSchema, check_seed
from trav_env.envs.kernel import (
    GEODESIC_FIELDS,
    GOAL_HEAD,
    INFO,
    REWARD_TERMS,
    STATE,
    VECTOR_HEAD,
)
from trav_env.geodesic import map_geodesic_field
from trav_env.layout import Layout
from trav_env.maps import Terrain, TraversabilityMap, compiled_terrain, grid_axes
from trav_env.physics import PERIOD, PHYSICS, advance
from trav_env.plans import PlanRequest
from trav_env.robot import RobotLimits
from trav_env.scenarios import Scenario, check_endpoint, paper_scenario
from trav_env.spline import BSplineSurface

__all__ = ["TravNavEnv", "goal_distance", "read_step_infos"]


def goal_distance(
    achieved: NDArray[np.float64], desired: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Distances in metres between positions ``(..., 2)`` (broadcast over leading axes)."""
    return np.hypot(achieved[..., 0] - desired[..., 0], achieved[..., 1] - desired[..., 1])


def read_step_infos(
    info: Mapping[str, Any] | Sequence[Mapping[str, Any]],
    read: Callable[[Mapping[str, Any]], Any],
    needs: str,
) -> NDArray[np.float64]:
    """``read(i)`` for each step info ``i`` of a ``compute_reward`` call, as a float array.

    ``info`` is one info dict or an array/sequence of them (an HER batch); row ``k``
    of the result is ``read`` of the ``k``-th. ValueError, naming ``needs``, when an
    info lacks what ``read`` takes from it.
    """
    infos = [info] if isinstance(info, Mapping) else list(np.asarray(info, dtype=object).ravel())
    try:
        return np.array([read(i) for i in infos], dtype=float)
    except (KeyError, TypeError):
        raise ValueError(
            f"compute_reward needs the step info ({needs}); with SB3's HerReplayBuffer pass "
            "replay_buffer_kwargs={'copy_info_dict': True}"
        ) from None


#: Reward terms that depend on the goal (recomputed by ``compute_reward`` for HER).
_GOAL_TERMS = ("progress_reward", "success_reward", "timeout_penalty")
_I = INFO.at
_S = STATE.at
_W = STATE.size  # the info's offset in a work row
#: Attributes a pickle leaves out: views of ``_work`` (relinked on unpickling) and the
#: renderer and window (remade by the next ``render``).
_UNPICKLED = ("_state", "_info", "_renderer", "_window")
#: the kernel's terrain values for a Perlin terrain (it reads a raster's only)
_PERLIN_RASTER = np.zeros((1, 1))
_FIRST_ROW = np.zeros(1, np.int64)


class _RenderModes(list):
    """``metadata["render_modes"]``: ``in`` refuses a mode that is not a string with a
    ValueError naming it and the modes (``gym.make`` asks it before it calls the env)."""

    def __contains__(self, mode: object) -> bool:
        if mode is not None and not isinstance(mode, str):
            raise ValueError(f"render_mode must be None or one of {list(self)}, got {mode!r}")
        return super().__contains__(mode)


class TravNavEnv(gym.Env):
    """Drive a Dubins car from a start to a goal across a traversability map.

    The robot (paper, Example 1) lives on a terrain ``T(x, y)`` in ``[0, 1]`` and
    perceives it through a map (grid of spacing ``h``) and the map's cubic
    B-spline surface ``S``. Entering the non-traversable area (``T > tau1``) or
    leaving the bounds ends the episode; on constrained ground (``T > tau0``) the
    speed is limited by eq. (9), continuously along the path. Physical defaults are the
    paper's (section V).

    ## Action space
    ``Box(-1, 1, (2,), float32)``: ``u1 = (a0 + 1) / 2 * max_speed`` in
    ``[0, max_speed]`` m/s and ``u2 = a1 * omega_max`` in ``[-omega_max,
    omega_max]`` rad/s. Finite actions outside the box are clipped into it; an action
    that is not 2 finite real numbers raises :class:`ValueError`.

    ## Observation space
    ``obs_mode="vector"``: ``Box(float32)``, every entry clipped into finite bounds,
    laid out by :attr:`observation_layout` (read entries by name:
    ``obs[env.unwrapped.observation_layout.slice("speed_limit")]``):

    | field                    | entry                                       | bounds          |
    |--------------------------|---------------------------------------------|-----------------|
    | goal_ahead, goal_left    | goal in the body frame, m                   | +- diagonal     |
    | goal_bearing_sin, _cos   | of the bearing to the goal                  | [-1, 1]         |
    | speed_limit              | eq. (9) on the true terrain at the robot    | [0, max_speed]  |
    | spline_value             | S at the robot                              | [0, 1]          |
    | spline_dx, spline_dy     | dS/dx, dS/dy at the robot, 1/m              | +- 4 / h        |
    | time_left                | s                                           | [0, time_limit] |
    | patch                    | map patch, P x P (default 9 x 9), row-major | [0, 1]          |
    | coarse_patch             | max-pooled map, C x C (coarse_patch_size)   | [0, 1]          |
    | geodesic_ahead, _left    | steepest descent of the geodesic distance,  | [-1, 1]         |
    |                          | body frame, unit (geodesic_observation)     |                 |
    | geodesic_distance        | geodesic distance to the goal, m (same)     | [0, grid bound] |

    The patch samples the **map** bilinearly on a grid of ``P = patch_size`` points per
    side, ``patch_spacing`` metres apart, centred on the robot and rotated with it:
    entry ``(a, b)`` lies ``(a - (P-1)/2) * spacing`` metres ahead and ``(b - (P-1)/2) *
    spacing`` to the left. The coarse patch (``coarse_patch_size > 0``) samples alike the
    map max-pooled over squares of side ``coarse_patch_spacing``, so a thin NTA between its
    points is seen. Points outside the map read ``1.0`` (non-traversable). With
    ``geodesic_observation=True`` (and ``progress_metric="geodesic"``) three entries
    follow the patches: the progress reward's geodesic field (bilinear, at the position
    clipped into the bounds), the direction in which it falls fastest, the way round the
    NTA, and its value, as a global planner's next waypoint would tell a local one (the
    value's bound holds for maps on the config's grid; a finer custom map's is clipped).

    ``obs_mode="goal"``: ``Dict(observation, achieved_goal, desired_goal)`` for HER.
    ``observation`` starts with ``heading_sin, heading_cos`` instead of the four goal
    fields; ``achieved_goal`` is the robot position ``(x, y)`` and ``desired_goal`` the
    goal position, both ``Box(float64)`` over the bounds. In this mode (only) the env
    has ``compute_reward = goal_reward``, which recomputes the step reward for any
    goal, batched; it needs the step ``info`` (SB3's ``HerReplayBuffer(copy_info_dict=True)``).

    ## Dynamics
    The command is held over the control period ``dt = final_time / num_intervals``
    (0.2 s). The heading turns at ``u2`` (plus ``steering_bias``); the speed is
    ``min(u1, limit(T(x(t))))`` with eq. (9) on the **true terrain** at every instant
    (``speed_limit_mode="clip"``), or ``u1`` with the excess over the limit charged in
    the reward (``"penalize"``); ``speed_limit_sampling="node"`` holds the limit at the
    period's start instead (the paper's discrete constraint). The integration and the
    event detection are :mod:`trav_env.physics`: pieces at most ``integration_step``
    metres long, the speed linear in time on each and read on the true terrain at their
    ends, the position the exact arc at the piece's mean speed. Error bound: step-size
    control keeps the speed's interpolation error (at the piece's half time, and across
    a kink where the limit starts or stops binding) and the mismatch between the speed
    and the distance covered below ``speed_tolerance`` (0.01 m/s), so a period's end lies
    within ``speed_tolerance * dt / 2`` (1 mm) of the linear-speed path; measured against
    a 1 ms RK4 integration (``trav-env bench fidelity``, 2,000 episodes): the speed at
    most 0.010 m/s over and 0.018 m/s under the true limit, end states within 1.5 mm.
    An NTA entry, a bounds exit and a goal pass are certified by the terrain's Lipschitz
    bound (the event function is 1-Lipschitz along the path) and located to
    ``event_tolerance`` (0.1 mm) of path: only an excursion
    shorter than that can go unseen.

    ## Rewards
    The sum, over :data:`~trav_env.envs.kernel.REWARD_TERMS`, of each term times the
    config key of the same name (``dt`` is the period, shorter when it ends at an
    event):

    | term (config key)       | value                                    | default weight |
    |-------------------------|------------------------------------------|----------------|
    | control_cost            | -(u1^2 + u2^2) dt, applied controls      | 1              |
    | traversability_cost     | -T(x_k) dt, true terrain at the node     | 1              |
    | speed_excess_cost       | -integral of max(u1 - limit, 0) dt, m    | 10 (penalize)  |
    | progress_reward         | decrease of the goal distance, m         | 3              |
    | success_reward          | 1 on reaching the goal                   | 40             |
    | nta_penalty             | -1 on entering the NTA                   | 40             |
    | out_of_bounds_penalty   | -1 on leaving the bounds                 | 40             |
    | timeout_penalty         | -1 at the time limit without success     | 40             |

    The first two are the paper's stage cost, weighted 1:1 as the planner optimises it;
    the others make it learnable. ``info["rewards"]`` holds each weighted term;
    ``info["cost_control"] = u1^2 + u2^2`` and ``info["cost_traversability"] = T(x_k)``
    are the paper's terms (``info["spline_traversability"]``: ``S(x_k)``), so the paper's
    objective of a rollout is the sum of the two over its steps. Other keys:
    ``is_success``, ``nta``, ``out_of_bounds``, ``speed_limit`` (at the new position,
    m/s), ``speed`` (the period's mean applied speed), ``speed_command``, ``turn_rate``,
    ``speed_excess`` (largest command over the limit, m/s), ``speed_clipped_time`` (s the
    limit held the speed below the command) and ``speed_clip_max`` (m/s),
    ``traversability`` (true T at the new position), ``max_traversability``,
    ``distance_to_goal``, ``previous_position``, ``time``, ``time_limit_reached``. The
    reset info has the same keys.

    ## Episode end
    Terminated at the first instant the robot leaves the bounds, enters the NTA (true
    ``T > tau1``) or comes within ``goal_tolerance`` metres of the goal position (the
    goal heading is not required); the state is that instant's. Truncated when the
    elapsed control periods reach ``time_limit`` (rounded up to whole periods; default
    ``2 * final_time`` = 16 s, 80 periods): the env keeps its own time budget, so it is
    registered without ``max_episode_steps``. ``step`` after the end, before ``reset``,
    raises.

    ## Scenarios and reset options
    ``scenario="random"`` (default): each reset draws a new solvable terrain, start and
    goal (:func:`trav_env.scenarios.random_scenario`), the terrain seed from
    ``terrain_seeds`` (default the ``train`` split, :mod:`trav_env.suites`).
    ``terrain_bank=n`` keeps the last ``n`` terrains made in memory (shared by the envs of
    a process), so a terrain drawn again is not made anew: with ``terrain_seeds`` a set of
    ``n`` seeds, e.g. ``"train:1000"`` (the split's first 1,000), a training bank whose
    resets only draw a new start and goal (the episodes are bitwise those made without it).
    ``terrain_seeds="dem-train"`` (``"dem-val"``, ``"dem-test"``) draws windows of real
    elevation data instead (:mod:`trav_env.dem`), ``"train+dem-train"`` either family, and
    ``dem_path`` a user's DEM (GeoTIFF, ``.npy``, ``.npz``), its window over the bounds at
    ``dem_scale`` env metres per DEM metre.
    ``scenario="paper"``: the paper's map, start and goal. ``reset(options={"map": m,
    "start": s, "goal": g})`` uses your own map: ``m`` a :class:`TraversabilityMap` (its
    bilinear interpolation is the terrain), a :class:`~trav_env.maps.PerlinTerrain` or
    :class:`~trav_env.maps.RasterTerrain` (sampled at ``h``) or a :class:`Scenario`;
    ``start``/``goal`` are ``(x, y, theta)``, required with a map and optional
    otherwise; a start or goal in the NTA or out of bounds raises ValueError.

    ## Privileged API (on ``env.unwrapped``; agents rely on these names)
    ``scenario`` (the current :class:`Scenario`), ``spline`` (the
    :class:`BSplineSurface` of its map, ``fit`` from the config), ``limits``
    (:class:`RobotLimits`), ``config`` (the merged config dict), ``dt`` (control
    period, s), ``final_time`` (tf, s), ``state`` (copy of ``(x, y, theta)``,
    theta unwrapped), ``time`` (elapsed, s), ``control_from_action(action) ->
    (u1, u2)``, ``action_from_control(control) -> action`` and ``plan_request()`` (the
    episode as a :class:`~trav_env.plans.PlanRequest`).

    ## Arguments
    ``gym.make("trav_env:TravNav-v1", render_mode=None, **config)``: every key
    of :func:`trav_env.envs.config.default_config` (unknown keys and invalid
    values raise ValueError). ``render_mode`` is ``"rgb_array"`` or ``"human"``
    (a window only if matplotlib has an interactive backend).

    ## Version History
    * v1, added later without a change of behaviour: the ``terrain_bank`` key (a cache of
      terrains; the episodes are bitwise those without it); real terrain
      (:mod:`trav_env.dem`): ``terrain_seeds`` DEM splits (``"dem-test"``) and mixes
      (``"train+dem-train"``), the ``dem_path``, ``dem_cell_size`` and ``dem_scale`` keys.
    * v1: the speed limit (9) holds along the whole path (it was read at the period's
      start and held), NTA entries, bounds exits and goal passes are detected anywhere
      in a period with a certified bound (they were checked at 2 substeps), the reward is
      a dict of named terms with the paper's stage cost weighted 1:1 and a timeout
      penalty (the control was weighted 0.05), ``substeps`` is replaced by
      ``integration_step``, ``speed_tolerance`` and ``event_tolerance``, the
      ``speed_limit_sampling``, ``steering_bias``, ``coarse_patch_*``,
      ``progress_metric``, ``geodesic_observation`` and ``episode_pool`` keys are new,
      random terrains come from the named seed splits (``terrain_seeds``, default
      ``train``),
      the goal-mode observation drops its two constant entries, and ``step`` after the
      end of an episode raises. The old behaviour of the limit is
      ``speed_limit_sampling="node"``.
    * v0: initial version (removed; ``gym.make("TravNav-v0")`` names its successor).
    """

    metadata = {"render_modes": _RenderModes(["human", "rgb_array"]), "render_fps": 5}  # noqa: RUF012
    config_schema: ConfigSchema = TRAVNAV_SCHEMA

    def __init__(self, render_mode: str | None = None, **config: Any) -> None:
        self.config: dict[str, Any] = self.config_schema.make(
            {**config, "render_mode": render_mode}
        )
        c = self.config
        self.render_mode: str | None = c["render_mode"]
        self.limits = RobotLimits(
            max_speed=c["max_speed"],
            omega_max=c["omega_max"],
            speed_gain=c["speed_gain"],
            tau0=c["tau0"],
            tau1=c["tau1"],
        )
        self.final_time: float = c["final_time"]
        self.dt: float = c["final_time"] / c["num_intervals"]
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.dt}
        self._period_budget = math.ceil(c["time_limit"] / self.dt - 1e-9)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._goal_mode = c["obs_mode"] == "goal"
        #: The layout of the (vector) observation: ``observation_layout.slice(name)``.
        self.observation_layout: Layout = self._observation_layout()
        low, high = self._observation_bounds()
        self._low = np.array([low[n] for n in self._expand(self.observation_layout)], np.float32)
        self._high = np.array([high[n] for n in self._expand(self.observation_layout)], np.float32)
        b = c["bounds"]
        self._position_low = np.array([b[0], b[2]])
        self._position_high = np.array([b[1], b[3]])
        vector = spaces.Box(self._low, self._high, dtype=np.float32)
        if self._goal_mode:
            # only goal-mode envs have compute_reward: SB3 takes its presence for a GoalEnv
            self.compute_reward = self.goal_reward
            position = spaces.Box(self._position_low, self._position_high, dtype=np.float64)
            self.observation_space = spaces.Dict(
                {"observation": vector, "achieved_goal": position, "desired_goal": position}
            )
        else:
            self.observation_space = vector
        self._patch_offsets = _patch_offsets(c["patch_size"], c["patch_spacing"])
        self._coarse_offsets = _patch_offsets(c["coarse_patch_size"], c["coarse_patch_spacing"])
        self._weights = np.array([float(c.get(name, 0.0)) for name in REWARD_TERMS])
        self._episode = np.zeros(0)  # the kernel's episode array: each reset rewrites it in place
        self._link_arrays(np.zeros(STATE.size + INFO.size), np.zeros(self._low.shape, np.float32))
        self._state[_S.done] = 1.0
        self._paper: Scenario | None = None
        self._map_cache: tuple[TraversabilityMap, BSplineSurface, NDArray | None] | None = None
        self._renderer = None
        self._window = None
        self._scenario: Scenario | None = None
        self._spline: BSplineSurface | None = None
        # (terrain seed, start, goal) of an episode a compiled reset began, whose scenario,
        # spline and compiled terrain are made when first asked for
        self._recipe: tuple[int, NDArray[np.float64], NDArray[np.float64]] | None = None
        # random Perlin resets after the first: compiled, as a native vector env's (made at
        # the first such reset). A terrain bank keeps its maps in Python, so its resets are
        # not compiled; a vector env's batched resets make every map anew, bank or not.
        self._compiles_resets = (
            type(self) is TravNavEnv and batch_reset.supports(c) and not c["terrain_bank"]
        )
        self._compiled_resets: batch_reset.PerlinResets | None = None
        self._raster = _PERLIN_RASTER  # the kernel's terrain values (a raster's, else (1, 1))
        self._random_layout = False  # whether _episode is laid out as a random episode

    def _link_arrays(
        self,
        work: NDArray[np.float64],
        obs: NDArray[np.float32],
        episode: NDArray[np.float64] | None = None,
    ) -> None:
        """Keep the kernel's state and info in ``work`` (``STATE.size + INFO.size``, the
        state then the info: ``_state`` and ``_info`` are its views), the observation in
        ``obs`` and, if given, the episode in ``episode`` (the current episode is copied
        into it, and later resets pack theirs into it): the one place that makes these
        links, for a new env, an unpickled one and a vector env's rows."""
        self._work = work
        self._state = work[: STATE.size]
        self._info = work[STATE.size :]
        self._obs = obs
        if episode is not None:
            if self._episode.size:  # (none before the first reset)
                episode[: self._episode.size] = self._episode
            self._episode = episode

    def use_rows(
        self,
        work: NDArray[np.float64],
        obs: NDArray[np.float32],
        episode: NDArray[np.float64] | None = None,
    ) -> None:
        """Keep the state and info in ``work`` (``STATE.size + INFO.size``), the observation
        in ``obs`` and, if given, the episode in ``episode`` (at least its size; the current episode
        is copied into it, and later resets pack theirs into it): a native vector env's
        rows."""
        self._link_arrays(work, obs, episode)

    def __getstate__(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if k not in _UNPICKLED}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._renderer = self._window = None
        self._link_arrays(self._work, self._obs)

    # ------------------------------------------------------------------ layout

    def _observation_layout(self) -> Layout:
        """The fields of the vector observation (a subclass appends its own)."""
        c = self.config
        head = GOAL_HEAD if self._goal_mode else VECTOR_HEAD
        fields = [(name, 1) for name in head.names]
        fields.append(("patch", c["patch_size"] ** 2))
        if c["coarse_patch_size"]:
            fields.append(("coarse_patch", c["coarse_patch_size"] ** 2))
        if c["geodesic_observation"]:
            fields += [(name, 1) for name in GEODESIC_FIELDS.names]
        return Layout("observation", fields)

    def _observation_bounds(self) -> tuple[dict[str, float], dict[str, float]]:
        """``(low, high)`` of every observation field."""
        c = self.config
        b = c["bounds"]
        reach = math.hypot(b[1] - b[0], b[3] - b[2])
        gradient = 4.0 / c["h"]
        bounds = {
            "goal_ahead": (-reach, reach),
            "goal_left": (-reach, reach),
            "goal_bearing_sin": (-1.0, 1.0),
            "goal_bearing_cos": (-1.0, 1.0),
            "heading_sin": (-1.0, 1.0),
            "heading_cos": (-1.0, 1.0),
            "speed_limit": (0.0, c["max_speed"]),
            "spline_value": (0.0, 1.0),
            "spline_dx": (-gradient, gradient),
            "spline_dy": (-gradient, gradient),
            "time_left": (0.0, self._period_budget * self.dt),
            "patch": (0.0, 1.0),
            "coarse_patch": (0.0, 1.0),
            "geodesic_ahead": (-1.0, 1.0),
            "geodesic_left": (-1.0, 1.0),
            "geodesic_distance": (0.0, _geodesic_distance_bound(c)),
        }
        return {k: v[0] for k, v in bounds.items()}, {k: v[1] for k, v in bounds.items()}

    @staticmethod
    def _expand(layout: Layout) -> list[str]:
        """Each field's name once per entry."""
        return [name for name in layout.names for _ in range(layout.sizes[name])]

    # ------------------------------------------------------------------ public API

    @property
    def scenario(self) -> Scenario | None:
        """The current :class:`Scenario` (None before the first reset)."""
        if self._recipe is not None:
            self._make_recipe_scenario()
        return self._scenario

    @scenario.setter
    def scenario(self, value: Scenario | None) -> None:
        self._recipe = None
        self._scenario = value

    @property
    def spline(self) -> BSplineSurface | None:
        """The :class:`BSplineSurface` of the current scenario's map (``fit`` from the config)."""
        if self._recipe is not None:
            self._make_recipe_scenario()
        return self._spline

    @spline.setter
    def spline(self, value: BSplineSurface | None) -> None:
        self._spline = value

    @property
    def state(self) -> NDArray[np.float64]:
        """Copy of the robot state ``(x, y, theta)``: metres, metres, radians (unwrapped)."""
        return self._state[_S.x : _S.theta + 1].copy()

    @property
    def time(self) -> float:
        """Elapsed time of the episode, s."""
        return float(self._state[_S.time])

    def plan_request(self, time_budget_s: float | None = None) -> PlanRequest:
        """The current episode as a :class:`~trav_env.plans.PlanRequest`: its scenario and
        spline, the env's limits and margin ``epsilon``, over ``[0, final_time]`` with
        ``num_intervals`` intervals (the env's control instants)."""
        if self.scenario is None or self.spline is None:
            raise RuntimeError("call reset() before plan_request()")
        return PlanRequest(
            scenario=self.scenario,
            spline=self.spline,
            limits=self.limits,
            epsilon=float(self.config["epsilon"]),
            final_time=float(self.final_time),
            num_intervals=int(self.config["num_intervals"]),
            time_budget_s=time_budget_s,
        )

    def period_trace(
        self, state: ArrayLike, action: ArrayLike, max_rows: int = 4096
    ) -> tuple[NDArray[np.float64], dict[str, float]]:
        """The integration of one control period from ``state`` under ``action``, as the
        env's step runs it on the current episode (:func:`trav_env.physics.advance`): its
        pieces' ends ``(rows, 5)`` with columns :data:`~trav_env.physics.TRACE_COLUMNS`
        (time s, x, y m, theta rad, speed m/s; the speed is linear in time between rows),
        and the period's :data:`~trav_env.physics.PERIOD` figures. The env's state is not
        changed. For checking the physics against an independent integration."""
        if self.scenario is None:  # (also makes a batched reset's terrain)
            raise RuntimeError("call reset() before period_trace()")
        x, y, theta = (float(v) for v in np.asarray(state, dtype=float).reshape(3))
        u1, u2 = self.control_from_action(action)
        omega = self.limits.omega_max
        u2 = min(max(u2 + self.config["steering_bias"], -omega), omega)
        trace = np.zeros((max_rows, 5))
        out = np.zeros(PERIOD.size)
        ep = self._episode
        rows = advance(
            self._terrain.params,
            self._terrain.values,
            self._terrain.x,
            self._terrain.y,
            ep[kernel.EPISODE.slice("physics")],
            x,
            y,
            theta,
            u1,
            u2,
            self.dt,
            out,
            trace,
        )
        return trace[: min(rows, max_rows)].copy(), PERIOD.read(out)

    def physics_settings(self) -> NDArray[np.float64]:
        """A copy of the current episode's :data:`~trav_env.physics.PHYSICS` record: what
        :func:`~trav_env.physics.advance` reads to drive a period of this episode (the robot's
        limits, the integration scheme, the goal and the bounds)."""
        if self.scenario is None:  # (also makes a batched reset's terrain)
            raise RuntimeError("call reset() before physics_settings()")
        return self._episode[kernel.EPISODE.slice("physics")].copy()

    def control_from_action(self, action: ArrayLike) -> tuple[float, float]:
        """``(u1, u2)`` in (m/s, rad/s) of an action (clipped into ``[-1, 1]^2``)."""
        a_speed, a_turn = _check_action(action)
        return kernel.action_to_control(
            a_speed, a_turn, self.limits.max_speed, self.limits.omega_max
        )

    def action_from_control(self, control: ArrayLike) -> NDArray[np.float32]:
        """The action in ``[-1, 1]^2`` (float32) of ``(u1, u2)``, clipped into the box."""
        u = np.asarray(control, dtype=float)
        if u.shape != (2,) or not np.all(np.isfinite(u)):
            raise ValueError(f"control must be 2 finite numbers (u1, u2), got {control!r}")
        action = np.array([2.0 * u[0] / self.limits.max_speed - 1.0, u[1] / self.limits.omega_max])
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    # ------------------------------------------------------------------ gym API

    def reset(
        self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        self._start_episode(seed, options)
        info = self._info_dict(self._work.tolist())
        if self.render_mode == "human":
            self.render()
        return self._observation(), info

    def _start_episode(self, seed: int | None, options: Mapping[str, Any] | None) -> None:
        """:meth:`reset` without building its observation and info dict, or rendering: the
        new episode's scenario, arrays, state, info array and observation array (what a
        vector env's autoreset needs)."""
        if options is not None and not isinstance(options, Mapping):
            raise ValueError(f"reset options must be a mapping, got {type(options).__name__}")
        random = not options
        if self._compiles_resets and random and self._random_layout:
            self._compiled_reset(seed)
            return
        super().reset(seed=check_seed(seed))
        self.scenario = self._make_scenario(options or {})
        self.spline, _ = self._spline_and_pooled(self.scenario.map)
        self._terrain = compiled_terrain(self.scenario.terrain)
        self._raster = self._terrain.values
        start, goal = self.scenario.start, self.scenario.goal
        self._episode = self._pack_episode(goal)
        kernel.start(self._episode, self._raster, self._work, self._obs, *start)
        # the episode array holds a random episode's layout: the next one can be compiled
        self._random_layout = random and self.render_mode is None
        self._desired_goal = np.minimum(
            np.maximum(goal[:2], self._position_low), self._position_high
        )
        self._path_x, self._path_y = [float(start[0])], [float(start[1])]
        if self._renderer is not None:
            self._renderer.start_episode(self.scenario)

    def _compiled_reset(self, seed: int | None) -> None:
        """A random Perlin episode packed into this env's arrays by compiled code
        (:class:`~trav_env.envs.batch_reset.PerlinResets`, one row), bitwise the episode the
        reset through :func:`~trav_env.scenarios.random_scenario` packs; its scenario and
        spline are made when first asked for."""
        if self._compiled_resets is None:
            self._compiled_resets = batch_reset.PerlinResets(self.config)
        rng = self.begin_batched_reset(seed)
        try:
            ((terrain_seed, start, goal),) = self._compiled_resets.reset(
                self._episode[None],
                _PERLIN_RASTER[None],
                self._work[None],
                self._obs[None],
                _FIRST_ROW,
                [rng],
                self._episode,
            )
        except RuntimeError:  # no scenario: the episode array is half rewritten
            self._random_layout = False
            self._state[_S.done] = 1.0
            raise
        self.end_batched_reset(terrain_seed, start, goal)

    def step(self, action: ArrayLike) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self._scenario is None and self._recipe is None:
            raise RuntimeError("call reset() before step()")
        if self._state[_S.done]:
            raise RuntimeError("the episode has ended (terminated or truncated); call reset()")
        a_speed, a_turn = _check_action(action)
        kernel.step(self._episode, self._raster, self._work, self._obs, a_speed, a_turn)
        values = self._work.tolist()  # Python floats, in one pass
        info = self._info_dict(values)
        observation = self._observation()
        if self.render_mode is not None:
            self._path_x.append(float(self._state[_S.x]))
            self._path_y.append(float(self._state[_S.y]))
            if self.render_mode == "human":
                self.render()
        # the reward in goal mode too: goal_reward of the actual goal
        terminated = values[_W + _I.terminated] != 0.0
        truncated = values[_W + _I.truncated] != 0.0
        return observation, values[_W + _I.reward], terminated, truncated, info

    def goal_reward(
        self, achieved_goal: ArrayLike, desired_goal: ArrayLike, info: Mapping | Sequence[Mapping]
    ) -> float | NDArray[np.float64]:
        """The step reward for goal positions ``(..., 2)`` (metres), batched over leading axes.

        ``info`` is the step's info dict, or an array/sequence of them (one per batch
        entry). The goal-free terms come from ``info["rewards"]``; the progress from
        ``info["previous_position"]`` to ``achieved_goal``, the success reward and the
        timeout penalty are recomputed for ``desired_goal``.
        """
        achieved = np.asarray(achieved_goal, dtype=float)
        desired = np.asarray(desired_goal, dtype=float)
        rows = read_step_infos(
            info,
            lambda i: (
                sum(v for k, v in i["rewards"].items() if k not in _GOAL_TERMS),
                *i["previous_position"],
                float(i["time_limit_reached"]),
            ),
            "'rewards', 'previous_position' and 'time_limit_reached'",
        )
        shape = np.broadcast_shapes(achieved.shape, desired.shape)[:-1]
        previous = rows[:, 1:3].reshape(*shape, 2)
        timed_out = rows[:, 3].reshape(shape) > 0.5
        d_after = goal_distance(achieved, desired)
        c = self.config
        reached = d_after <= c["goal_tolerance"]
        reward = (
            rows[:, 0].reshape(shape)
            + c["progress_reward"] * (goal_distance(previous, desired) - d_after)
            + np.where(reached, c["success_reward"], 0.0)
            - np.where(timed_out & ~reached, c["timeout_penalty"], 0.0)
        )
        return float(reward) if reward.ndim == 0 else reward

    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        if self.scenario is None:
            raise RuntimeError("call reset() before render()")
        if self._renderer is None:
            from trav_env.envs.rendering import EpisodeRenderer  # matplotlib, on first use

            self._renderer = EpisodeRenderer(
                self.config["render_size"], self.limits.tau1, self.config["goal_tolerance"]
            )
            self._renderer.start_episode(self.scenario)
        frame = self._renderer.frame(self._path_x, self._path_y, float(self._state[_S.theta]))
        if self.render_mode == "rgb_array":
            return frame
        if self._window is None:
            from trav_env.envs.rendering import HumanWindow

            self._window = HumanWindow(self.metadata["render_fps"])
        self._window.show(frame)
        return None

    def close(self) -> None:
        if self._window is not None:
            self._window.close()
            self._window = None
        self._renderer = None

    # ------------------------------------------------------------------ batched resets

    def begin_batched_reset(self, seed: int | None) -> np.random.Generator:
        """The first half of a reset that a native vector env computes for many sub-envs at
        once (:mod:`trav_env.envs.batch_reset`): seed the env as :meth:`reset` does and return
        the generator its random scenario is drawn from (``episode_pool``'s episode's)."""
        super().reset(seed=check_seed(seed))
        rng = self.np_random
        if self.config["episode_pool"] is not None:
            rng = np.random.default_rng(int(rng.integers(self.config["episode_pool"])))
        return rng

    def end_batched_reset(
        self, terrain_seed: int, start: NDArray[np.float64], goal: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """The second half: the episode on the Perlin terrain ``terrain_seed`` from ``start``
        to ``goal`` (``(x, y, theta)``) has been packed into this env's episode, state and
        observation rows; its :attr:`scenario` and :attr:`spline` are made when first read.
        Returns the desired goal (the goal's position clipped into the bounds)."""
        self._scenario = self._spline = None
        self._recipe = (int(terrain_seed), start, goal)
        self._raster = _PERLIN_RASTER
        self._desired_goal = np.minimum(
            np.maximum(goal[:2], self._position_low), self._position_high
        )
        self._path_x, self._path_y = [float(start[0])], [float(start[1])]
        return self._desired_goal

    def _make_recipe_scenario(self) -> None:
        """The scenario, spline and compiled terrain of a batched reset's episode: bitwise
        those :func:`~trav_env.scenarios.random_scenario` makes for its terrain seed."""
        seed, start, goal = self._recipe
        self._recipe = None
        c = self.config
        make_map = (
            TraversabilityMap.perlin_bank(c["terrain_bank"])
            if c["terrain_bank"]
            else TraversabilityMap.perlin
        )
        traversability_map, terrain = make_map(
            octaves=c["octaves"], seed=seed, h=c["h"], bounds=c["bounds"], scale=c["terrain_scale"]
        )
        self._scenario = Scenario(terrain, traversability_map, start, goal, f"random-{seed}")
        self._spline, _ = self._spline_and_pooled(traversability_map)
        self._terrain = compiled_terrain(terrain)
        if self._renderer is not None:
            self._renderer.start_episode(self._scenario)

    # ------------------------------------------------------------------ internals

    def _spline_and_pooled(
        self, traversability_map: TraversabilityMap
    ) -> tuple[BSplineSurface, NDArray[np.float64] | None]:
        """The map's spline (and max-pooled values for the coarse patch), rebuilt only for a
        new map (maps are immutable)."""
        cached = self._map_cache
        if cached is not None and cached[0] is traversability_map:
            return cached[1], cached[2]
        spline = BSplineSurface.from_map(traversability_map, fit=self.config["fit"])
        pooled = None
        if self.config["coarse_patch_size"]:
            cells = max(1, round(self.config["coarse_patch_spacing"] / traversability_map.h))
            pooled = ndimage.maximum_filter(traversability_map.values, size=cells, mode="nearest")
        self._map_cache = (traversability_map, spline, pooled)
        return spline, pooled

    def _physics(self, goal: NDArray[np.float64]) -> NDArray[np.float64]:
        c = self.config
        b = self.scenario.map.bounds
        return PHYSICS.pack(
            max_speed=c["max_speed"],
            speed_gain=c["speed_gain"],
            tau0=c["tau0"],
            tau1=c["tau1"],
            clip=float(c["speed_limit_mode"] == "clip"),
            node_limit=float(c["speed_limit_sampling"] == "node"),
            integration_step=c["integration_step"],
            speed_tolerance=c["speed_tolerance"],
            event_tolerance=c["event_tolerance"],
            goal_x=goal[0],
            goal_y=goal[1],
            goal_tolerance=c["goal_tolerance"],
            x_min=b[0],
            x_max=b[1],
            y_min=b[2],
            y_max=b[3],
        )

    def _geodesic_field(self, goal: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """The progress reward's geodesic distance field (``progress_metric="geodesic"``)."""
        if self.config["progress_metric"] != "geodesic":
            return None
        c = self.config
        return map_geodesic_field(self.scenario.map, goal, c["tau1"] - c["epsilon"])

    def _reference_arrays(self) -> tuple[Any, NDArray[np.float64], float, float]:
        """``(reference (t, X, U) or None, preview times, tracking clip, worst tracking
        rate)``: none for TravNav; TravTrack overrides."""
        return None, np.zeros(0), 0.0, 0.0

    def _episode_bytes(self) -> int:
        """Bytes of the float64 arrays a random scenario's reset makes and keeps, on the
        config's grid of ``n`` nodes (``nx x ny``): the episode array (:func:`kernel.
        pack_episode`: its header, observation bounds, patch offsets, the spline's ``(nx + 2)
        (ny + 2)`` control points, the map and, as configured, its max-pooled and geodesic
        twins), and the map and spline (and max-pooled map) the env keeps. A vector env's
        memory check (:class:`~trav_env.envs.vector.TravNavVectorEnv`) adds them up."""
        c = self.config
        x, y = grid_axes(c["bounds"], c["h"])
        nodes, control_points = x.size * y.size, (x.size + 2) * (y.size + 2)
        pooled = nodes if c["coarse_patch_size"] else 0
        geodesic = nodes if c["progress_metric"] == "geodesic" else 0
        episode = (
            kernel.EPISODE.size
            + 2  # a Perlin terrain's axes
            + 2 * self._low.size
            + self._patch_offsets.size
            + self._coarse_offsets.size
            + control_points
            + nodes
            + pooled
            + geodesic
        )
        kept = nodes + control_points + pooled
        return 8 * (episode + kept)

    def _pack_episode(self, goal: NDArray[np.float64]) -> NDArray[np.float64]:
        m, spline = self.scenario.map, self.spline
        _, pooled = self._spline_and_pooled(m)
        reference, preview, clip, worst = self._reference_arrays()
        return kernel.pack_episode(
            physics=self._physics(goal),
            terrain_params=self._terrain.params,
            terrain_x=self._terrain.x,
            terrain_y=self._terrain.y,
            dt=self.dt,
            period_budget=self._period_budget,
            omega_max=self.limits.omega_max,
            steering_bias=self.config["steering_bias"],
            weights=self._weights,
            tracking_clip=clip,
            worst_tracking_rate=worst,
            goal_mode=self._goal_mode,
            obs_low=self._low,
            obs_high=self._high,
            patch_offsets=self._patch_offsets,
            coarse_offsets=self._coarse_offsets,
            coefficients=spline.coefficients,
            spline_origin=(float(spline.x[0]), float(spline.y[0])),
            spline_h=spline.h,
            map_values=m.values,
            map_origin=(float(m.x[0]), float(m.y[0])),
            map_h=m.h,
            pooled=pooled,
            geodesic=self._geodesic_field(goal),
            reference=reference,
            preview_times=preview,
            geodesic_observed=self.config["geodesic_observation"],
            reuse=self._episode,  # the last episode's array (a vector env's row), rewritten
        )

    def _observation(self) -> Any:
        if not self._goal_mode:
            return self._obs.copy()
        position = self._state[_S.x : _S.y + 1]
        return {
            "observation": self._obs.copy(),
            "achieved_goal": np.clip(position, self._position_low, self._position_high),
            "desired_goal": self._desired_goal.copy(),
        }

    @property
    def episode_info(self) -> dict[str, Any]:
        """The info entries fixed for the episode (none for TravNav; TravTrack's reference
        figures)."""
        return {}

    def _info_dict(self, row: list[float]) -> dict[str, Any]:
        """The ``info`` dict of the last step (or reset) from the kernel's work row as a
        list, ``self._work.tolist()`` (:func:`trav_env.envs.infos.info_dict`)."""
        return infos.info_dict(row)

    def _make_scenario(self, options: Mapping[str, Any]) -> Scenario:
        unknown = sorted(set(options) - {"map", "start", "goal"})
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; valid: ['goal', 'map', 'start']")
        source = options.get("map")
        if source is not None and not isinstance(source, Scenario):
            if "start" not in options or "goal" not in options:
                raise ValueError("reset option 'map' needs 'start' and 'goal' (x, y, theta) too")
            terrain, traversability_map = self._terrain_and_map(source)
            base = Scenario(terrain, traversability_map, np.zeros(3), np.zeros(3), "custom")
        elif source is not None:
            base = source
        if source is not None:
            compiled_terrain(base.terrain)  # a terrain the physics can drive on
            # the observation space (goal positions, relative-goal range) is declared over
            # the config's bounds: a map beyond them would be observed clipped
            inner, outer = base.map.bounds, self.config["bounds"]
            if not (
                outer[0] <= inner[0]
                and inner[1] <= outer[1]
                and outer[2] <= inner[2]
                and inner[3] <= outer[3]
            ):
                raise ValueError(
                    f"reset option 'map' has bounds {tuple(inner)}, beyond the env's bounds "
                    f"{tuple(outer)} (config 'bounds', over which the observations are declared)"
                )
        elif self.config["scenario"] == "paper":
            if self._paper is None:
                self._paper = paper_scenario(h=self.config["h"])
            base = self._paper
        else:
            base = self._random_scenario()
        if "start" not in options and "goal" not in options:
            return base
        bounds, tau1 = base.map.bounds, self.limits.tau1
        start = check_endpoint(
            options.get("start", base.start), base.terrain, bounds, tau1, "start"
        )
        goal = check_endpoint(options.get("goal", base.goal), base.terrain, bounds, tau1, "goal")
        return Scenario(base.terrain, base.map, start, goal, base.name)

    def _terrain_and_map(self, source: Any) -> tuple[Terrain, TraversabilityMap]:
        if isinstance(source, TraversabilityMap):
            return source.terrain(), source
        if isinstance(source, Terrain):
            return source, TraversabilityMap.from_terrain(source, h=self.config["h"])
        raise ValueError(
            f"reset option 'map' must be a TraversabilityMap, a Terrain or a Scenario, "
            f"got {type(source).__name__}"
        )

    def _random_scenario(self) -> Scenario:
        c = self.config
        rng = self.np_random
        if c["episode_pool"] is not None:  # episode i: the generator reset(seed=i) seeds
            rng = np.random.default_rng(int(rng.integers(c["episode_pool"])))
        # Perlin seeds (random_scenario), DEM windows, a mix of them or a user's DEM
        return draw_scenario(rng, c)


def _geodesic_distance_bound(config: Mapping[str, Any]) -> float:
    """An upper bound of the geodesic field (:func:`~trav_env.geodesic.geodesic_distance`),
    m: a grid path visits each node once, and an unreachable node adds the diagonal."""
    x, y = grid_axes(config["bounds"], config["h"])
    diagonal = math.hypot(x[-1] - x[0], y[-1] - y[0])
    return x.size * y.size * config["h"] * math.sqrt(2.0) + 2.0 * diagonal


def _patch_offsets(size: int, spacing: float) -> NDArray[np.float64]:
    """Body-frame offsets ``(size^2, 2)`` (ahead, left), metres, of a square patch."""
    ticks = (np.arange(size) - 0.5 * (size - 1)) * spacing
    ahead, left = np.meshgrid(ticks, ticks, indexing="ij")
    return np.ascontiguousarray(np.stack([ahead.ravel(), left.ravel()], axis=1))


def _check_action(action: ArrayLike) -> tuple[float, float]:
    """An action's two entries as floats; ValueError unless 2 finite real numbers."""
    if type(action) is np.ndarray and action.shape == (2,) and action.dtype.kind == "f":
        a_speed, a_turn = action.tolist()
    else:
        try:
            a = np.asarray(action)
        except (TypeError, ValueError):
            raise ValueError(f"action must be 2 finite numbers, got {action!r}") from None
        if a.shape != (2,) or a.dtype.kind not in "fiu" or a.dtype == np.bool_:
            raise ValueError(
                f"action must be 2 finite real numbers, shape (2,), got {action!r} "
                f"(shape {a.shape}, dtype {a.dtype})"
            )
        a_speed, a_turn = (float(v) for v in a)
    if not (math.isfinite(a_speed) and math.isfinite(a_turn)):
        raise ValueError(f"action must be finite, got {action!r}")
    return a_speed, a_turn
