"""``TravTrack-v1``: follow the episode's reference plan across a traversability map.

The same car, terrain, physics, termination and scenarios as ``TravNav-v1``
(:class:`~trav_env.envs.travnav.TravNavEnv` is the base class, and both step through the
same compiled kernel), but at each reset the episode's reference is asked of the
:class:`~trav_env.plans.ReferencePlanner` the env is handed (``gym.make`` wires in the SCvx
one), through a plan cache, and the task is to follow it.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from trav_env.envs import infos
from trav_env.envs.config import (
    TRAVNAV_SCHEMA,
    ConfigSchema,
    Option,
    at_most,
    nonnegative_float,
    positive_float,
    positive_int,
)
from trav_env.envs.kernel import PREVIEW_WIDTH, TRACKING_HEAD
from trav_env.envs.travnav import TravNavEnv
from trav_env.layout import Layout
from trav_env.plan_store import DEFAULT_MAX_BYTES, CachedPlanner, PlanStore, default_cache_dir
from trav_env.plans import PlanResult, PlanStatus, ReferencePlanner, plan_defect

__all__ = ["TRAVTRACK_SCHEMA", "TravTrackEnv"]


def _optional_directory(value: Any) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str) and not hasattr(value, "__fspath__"):
        raise ValueError("must be None or a directory path")
    return str(value)


def _flag(value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError("must be True or False")
    return bool(value)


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
        at_most(nonnegative_float, 1e4),
    ),
    "preview_steps": Option(
        5, "reference states previewed in the observation (<= 100)", at_most(positive_int, 100)
    ),
    "preview_stride": Option(
        1, "control periods between previewed states (<= 100)", at_most(positive_int, 100)
    ),
    "tracking_cost": Option(
        1.0, "weight of -min(|p - p_ref|, tracking_clip)^2 dt", at_most(nonnegative_float, 1e6)
    ),
    "heading_cost": Option(
        0.5, "weight of -wrap(theta_ref - theta)^2 dt", at_most(nonnegative_float, 1e6)
    ),
    "early_end_penalty": Option(
        1.0,
        "weight of -(time left) x the largest tracking cost rate, on an NTA entry or a bounds "
        "exit: ending early never pays",
        at_most(nonnegative_float, 1e6),
    ),
    "tracking_clip": Option(
        3.0, "the tracking cost's error is clipped at this, m", at_most(positive_float, 1e3)
    ),
    "reference_time_budget": Option(
        2.0,
        "wall time a reset may spend planning, s; past it the best plan so far is the "
        "reference (status time_limit)",
        at_most(positive_float, 3600.0),
    ),
    "plan_cache_dir": Option(
        None,
        "folder of the on-disk plan cache, or of a store planned ahead by `trav-env plan "
        "--suite` (None: $TRAV_ENV_CACHE_DIR or ~/.cache/trav-env/plans)",
        _optional_directory,
    ),
    "plan_cache_disk": Option(True, "keep plans on disk too (False: memory only)", _flag),
    "plan_cache_max_mb": Option(
        DEFAULT_MAX_BYTES / 2**20,
        "size bound of the on-disk plan cache, MiB (oldest plans evicted first)",
        at_most(positive_float, 2**20),
    ),
}
#: The configuration of ``TravTrack-v1``: every ``TravNav-v1`` key plus the tracking keys;
#: ``time_limit`` defaults to ``final_time + grace_time``, and the reward weights to
#: tracking (the paper's stage cost and the progress off, a small control cost).
TRAVTRACK_SCHEMA = TRAVNAV_SCHEMA.extend(
    options=_TRACK_OPTIONS,
    defaults={
        "control_cost": 0.01,
        "traversability_cost": 0.0,
        "progress_reward": 0.0,
        "success_reward": 10.0,
        "nta_penalty": 10.0,
        "out_of_bounds_penalty": 10.0,
        "timeout_penalty": 0.0,
    },
    derived={"time_limit": lambda config: config["final_time"] + config["grace_time"]},
    checks=[_check_track],
)


class TravTrackEnv(TravNavEnv):
    """Follow the episode's reference plan (the physics and scenarios of ``TravNav-v1``).

    ## Observation space
    ``Box(float32)``: the ``TravNav-v1`` observation followed by these fields of
    :attr:`observation_layout`:

    | field                     | entry                                               | bounds |
    |---------------------------|-----------------------------------------------------|--------|
    | reference_ahead, _left    | reference position now, body frame, m               | +- diag|
    | heading_error             | ``wrap(theta_ref - theta)``, rad                    | +- pi  |
    | reference_speed, _turn_rate | reference controls now, m/s, rad/s                | box    |
    | preview                   | per previewed state ``(j + 1) * preview_stride``    | +- diag|
    |                           | periods ahead: ahead, left (m), heading diff (rad)  | +- pi  |

    "Now" is the env's time; the reference is the plan's nodes interpolated linearly
    (states) and by first-order hold (controls), held at its last node after ``tf``. With
    ``obs_mode="goal"`` this vector is the ``observation`` entry of TravNav's goal ``Dict``.

    ## Rewards
    TravNav's terms (:data:`~trav_env.envs.kernel.REWARD_TERMS`) with these defaults:
    ``tracking_cost`` 1 (``-min(|p - p_ref|, tracking_clip)^2 dt``), ``heading_cost`` 0.5
    (``-dtheta^2 dt``), ``control_cost`` 0.01, ``success_reward`` 10, ``nta_penalty`` and
    ``out_of_bounds_penalty`` 10, and ``early_end_penalty`` 1: on an NTA entry or a bounds
    exit it charges the time left times the largest rate the tracking terms can cost, so
    ending an episode early never pays more than finishing it (the paper's stage cost,
    the progress and the timeout are off). ``info`` adds ``tracking_error`` (m),
    ``heading_error`` (rad), ``reference_converged``, ``reference_cost`` (the paper's cost
    of the plan on the spline) and ``reference_defect`` (its largest dynamics defect, m: a
    plan stopped at its iteration or time limit may not be exactly drivable).

    ## Episode end
    As ``TravNav-v1`` (NTA, out of bounds, goal within ``goal_tolerance``), truncated at
    ``time_limit`` = ``final_time + grace_time`` by default.

    ## Reference plans
    At reset the env asks the planner it was handed (``planner``: anything with
    ``plan(request) -> PlanResult`` and ``settings``, :class:`~trav_env.plans.ReferencePlanner`)
    for the episode's :class:`~trav_env.plans.PlanRequest`, with a time budget of
    ``reference_time_budget`` seconds: a reset never waits on an unbounded plan (the SCvx
    planner then returns its best plan so far). Plans go through a
    :class:`~trav_env.plan_store.CachedPlanner` (``plan_cache_dir``, ``plan_cache_disk``,
    ``plan_cache_max_mb``), keyed on the request and the planner's declared settings: a
    scenario seen before, or planned ahead into the folder by ``trav-env plan --suite``,
    costs no planning. A folder that cannot be used gives one warning and no disk cache.
    The plan is :attr:`reference` (a :class:`~trav_env.plans.PlanResult`);
    :meth:`reference_at` evaluates it at any time.

    ## Arguments
    ``gym.make("trav_env.baselines:TravTrack-v1", planner=None, **config)``: ``planner`` is a
    reference planner or a dict of :class:`~trav_env.baselines.scvx.SCvxConfig` overrides (the
    registered entry point, :func:`trav_env.baselines.references.make_travtrack_env`); every key of
    ``TravNav-v1`` and of :data:`TRAVTRACK_SCHEMA` (``print(TRAVTRACK_SCHEMA.describe())``).

    ## Version History
    * v1, added later without a change of behaviour: TravNav-v1's ``terrain_bank`` key.
    * v1: TravNav-v1's physics and events; the reference comes from the planner the env is
      handed, within a time budget; the reward's terms are named, ending early never pays
      (``early_end_penalty``; v0 paid an exit over falling behind), the tracking error is
      clipped; the plan cache is size-bounded, checks what it serves and survives an
      unusable folder.
    * v0: initial version (removed).
    """

    config_schema: ConfigSchema = TRAVTRACK_SCHEMA

    def __init__(
        self,
        render_mode: str | None = None,
        planner: ReferencePlanner | None = None,
        **config: Any,
    ) -> None:
        if planner is None or not callable(getattr(planner, "plan", None)):
            raise ValueError(
                "TravTrackEnv needs a reference planner (plan(request) -> PlanResult); "
                "gym.make('trav_env:TravTrack-v1') wires in the SCvx one"
            )
        super().__init__(render_mode=render_mode, **config)
        c = self.config
        store = None
        if c["plan_cache_disk"]:
            directory = c["plan_cache_dir"] or default_cache_dir()
            try:
                store = PlanStore(directory, max_bytes=int(c["plan_cache_max_mb"] * 2**20))
            except (ValueError, OSError) as err:
                warnings.warn(
                    f"plan cache {str(directory)!r} is not usable ({err}); planning without it",
                    RuntimeWarning,
                    stacklevel=2,
                )
        #: The reference planner, behind the plan cache.
        self.reference_planner = CachedPlanner(planner, store)
        #: The episode's reference plan (set by :meth:`reset`).
        self.reference: PlanResult | None = None
        self._preview_times = np.arange(1, c["preview_steps"] + 1) * c["preview_stride"] * self.dt
        self._reference_info: dict[str, Any] = {}

    # ------------------------------------------------------------------ layout

    def _observation_layout(self) -> Layout:
        base = super()._observation_layout()
        fields = [(name, base.sizes[name]) for name in base.names]
        fields += [(name, 1) for name in TRACKING_HEAD.names]
        fields.append(("preview", PREVIEW_WIDTH * self.config["preview_steps"]))
        return Layout("observation", fields)

    def _observation_bounds(self) -> tuple[dict[str, float], dict[str, float]]:
        low, high = super()._observation_bounds()
        b = self.config["bounds"]
        reach = math.hypot(b[1] - b[0], b[3] - b[2])
        for name, lo, hi in (
            ("reference_ahead", -reach, reach),
            ("reference_left", -reach, reach),
            ("heading_error", -math.pi, math.pi),
            ("reference_speed", 0.0, self.config["max_speed"]),
            ("reference_turn_rate", -self.config["omega_max"], self.config["omega_max"]),
            ("preview", -reach, reach),
        ):
            low[name], high[name] = lo, hi
        return low, high

    def _expand(self, layout: Layout) -> list[str]:
        names = super()._expand(layout)
        # the preview's heading entries are angles, bounded by pi
        preview = layout.slice("preview")
        for k in range(preview.start + 2, preview.stop, PREVIEW_WIDTH):
            names[k] = "heading_error"
        return names

    # ------------------------------------------------------------------ public API

    def reference_at(self, time: float | ArrayLike) -> tuple[NDArray[np.float64], ...]:
        """Reference ``(states (..., 3), controls (..., 2))`` at ``time`` seconds.

        States are interpolated linearly between nodes, controls by first-order hold;
        both are held at the last node after ``tf`` (and at the first before 0).
        """
        if self.reference is None:
            raise RuntimeError("call reset() before reference_at()")
        return self.reference.at(time)

    def _start_episode(self, seed: int | None, options: Mapping[str, Any] | None) -> None:
        self.reference = None
        super()._start_episode(seed, options)

    # ------------------------------------------------------------------ internals

    def _reference_arrays(self) -> tuple[Any, NDArray[np.float64], float, float]:
        c = self.config
        request = self.plan_request(time_budget_s=c["reference_time_budget"])
        plan = self.reference_planner.plan(request)
        self.reference = plan
        self._reference_info = {
            "reference_converged": plan.status is PlanStatus.CONVERGED,
            "reference_cost": float(plan.cost),
            "reference_defect": plan_defect(plan),
        }
        clip = c["tracking_clip"]
        worst = (
            c["tracking_cost"] * clip**2
            + c["heading_cost"] * math.pi**2
            + c["control_cost"] * (c["max_speed"] ** 2 + c["omega_max"] ** 2)
            + c["traversability_cost"]
        )
        return (plan.t, plan.X, plan.U), self._preview_times, clip, worst

    def _episode_bytes(self) -> int:
        # the reference in the episode (t, X, U: 6 per node) and its preview times, and the
        # plan kept (t, X, U, the initial guess and the margins: about 16 per node)
        nodes = self.config["num_intervals"] + 1
        return super()._episode_bytes() + 8 * (self.config["preview_steps"] + 22 * nodes)

    @property
    def episode_info(self) -> dict[str, Any]:
        """The reference's figures: ``reference_converged``, ``reference_cost`` and
        ``reference_defect`` (m)."""
        return dict(self._reference_info)

    def _info_dict(self, row: list[float]) -> dict[str, Any]:
        return infos.info_dict(row, tracking=True, episode=self._reference_info)
