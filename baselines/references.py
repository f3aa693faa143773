"""Reference plans for the environments: SCvx with fallbacks, as a reference planner.

:class:`FallbackPlanner` answers a :class:`~trav_env.plans.PlanRequest` (a scenario and a
horizon) with the most drivable SCvx plan it finds, and declares its settings: it is a
:class:`~trav_env.plans.ReferencePlanner`, the one ``TravTrack`` is handed and the one
the SCvx expert plans with. :func:`make_travtrack_env` is the entry point the
registration names: it wires this planner into ``TravTrack`` (the env module itself
imports no planner).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from trav_env.baselines.scvx import SCvxConfig, SCvxPlanner
from trav_env.baselines.scvx.planner import REVISION
from trav_env.dynamics import wrap_angle
from trav_env.envs.travtrack import TravTrackEnv
from trav_env.envs.vector import TravTrackVectorEnv
from trav_env.plans import PlanRequest, PlanResult, ReferencePlanner, plan_defect

__all__ = [
    "RESERVED_FIELDS",
    "FallbackPlanner",
    "make_travtrack_env",
    "make_travtrack_vector_env",
    "reference_planner",
]

#: SCvxConfig fields a request sets (the env's limits, margin and horizon).
RESERVED_FIELDS = ("limits", "epsilon", "final_time", "num_intervals")


def _check_overrides(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """``overrides`` as SCvxConfig fields, validated; ValueError naming a bad one."""
    if not isinstance(overrides, Mapping):
        raise ValueError(
            f"planner overrides must be a dict of SCvxConfig fields, got {overrides!r}"
        )
    known = {f.name for f in dataclasses.fields(SCvxConfig)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"unknown SCvxConfig field(s) {unknown}; known: {sorted(known)}")
    clash = sorted(set(overrides) & set(RESERVED_FIELDS))
    if clash:
        raise ValueError(f"{clash} come from the env's own keys (limits, epsilon, horizon)")
    SCvxPlanner(**overrides)  # validates the values
    return dict(overrides)


class FallbackPlanner:
    """SCvx on a request's scenario, with fallbacks when the plan is not drivable.

    :meth:`plan` tries, keeping the plan of smallest dynamics defect (:func:`plan_defect`)
    and stopping at the first within ``defect_tolerance``:

    1. the planner's configured initial guess, then each of ``fallback_inits``;
    2. the goal heading replaced by the first plan's initial guess's heading of arrival
       (``TravNav`` and ``TravTrack`` succeed on the goal position alone, and a reversed
       goal heading costs a half turn the horizon may not have);
    3. with ``allow_turn``: that, after a turn on the spot toward the guess 0.5 m ahead
       (:meth:`relaxed_plan`).

    Whatever the attempt, the plan covers ``[0, tf]`` with the request's ``N`` intervals.
    With a request's ``time_budget_s`` no attempt starts, and no SCvx iteration, past the
    budget: the plan is then the best so far (status ``time_limit`` if SCvx ran out). One
    instance serves many requests (an SCvx planner is kept per limits, margin and horizon).

    Args:
        fallback_inits: :class:`~trav_env.baselines.scvx.SCvxConfig` ``init`` values of step 1.
        defect_tolerance: largest dynamics defect of an acceptable plan, m (or rad).
        overrides: fields of :class:`~trav_env.baselines.scvx.SCvxConfig` (not the request's own:
            ``limits``, ``epsilon``, ``final_time``, ``num_intervals``).

    Raises:
        ValueError: for an unknown or invalid override, or a bad tolerance.
    """

    def __init__(
        self,
        fallback_inits: tuple[str, ...] = ("straight",),
        defect_tolerance: float = 1e-3,
        **overrides: Any,
    ) -> None:
        if not (math.isfinite(defect_tolerance) and defect_tolerance > 0):
            raise ValueError(f"defect_tolerance must be positive, got {defect_tolerance!r}")
        for init in fallback_inits:
            if init not in ("astar", "straight"):
                raise ValueError(f"fallback inits must be 'astar' or 'straight', got {init!r}")
        self.fallback_inits = tuple(fallback_inits)
        self.defect_tolerance = float(defect_tolerance)
        self.overrides = _check_overrides(overrides)
        self._planners: dict[tuple[Any, ...], SCvxPlanner] = {}

    @property
    def settings(self) -> dict[str, Any]:
        """Everything the plans depend on besides the request (JSON-able)."""
        config = SCvxConfig(**self.overrides).as_dict()
        for name in RESERVED_FIELDS:
            config.pop(name)
        return {
            "planner": "scvx-fallback",
            "revision": REVISION,
            "fallback_inits": list(self.fallback_inits),
            "defect_tolerance": self.defect_tolerance,
            "scvx": config,
        }

    def planner(self, request: PlanRequest, init: str | None = None) -> SCvxPlanner:
        """The SCvx planner of ``request``'s limits, margin and horizon with initial guess
        ``init`` (``None``: the configured one)."""
        key = (
            request.limits,
            float(request.epsilon),
            float(request.final_time),
            int(request.num_intervals),
            init,
        )
        if key not in self._planners:
            overrides = dict(self.overrides)
            if init is not None:
                overrides["init"] = init
            self._planners[key] = SCvxPlanner(
                limits=request.limits,
                epsilon=float(request.epsilon),
                final_time=float(request.final_time),
                num_intervals=int(request.num_intervals),
                **overrides,
            )
        return self._planners[key]

    def solve(
        self,
        request: PlanRequest,
        planner: SCvxPlanner,
        start: np.ndarray,
        goal: np.ndarray,
        periods_used: int = 0,
        deadline: float | None = None,
    ) -> PlanResult:
        """``planner``'s plan from ``start`` to ``goal`` over the request's horizon less
        ``periods_used`` control periods."""
        dt = float(request.final_time) / int(request.num_intervals)
        remaining = None if deadline is None else max(deadline - time.perf_counter(), 1e-9)
        return planner.plan(
            request.spline,
            start,
            goal,
            final_time=float(request.final_time) - periods_used * dt,
            num_intervals=int(request.num_intervals) - periods_used,
            traversability_map=request.scenario.map,
            time_limit_s=remaining,
        )

    def plan(self, request: PlanRequest, allow_turn: bool = True) -> PlanResult:
        """The most drivable plan of ``request``'s scenario, on ``[0, tf]`` with ``N``
        intervals."""
        started = time.perf_counter()
        deadline = None if request.time_budget_s is None else started + request.time_budget_s
        scenario = request.scenario
        start, goal = np.asarray(scenario.start, float), np.asarray(scenario.goal, float)
        best: PlanResult | None = None
        best_defect = math.inf
        attempts: list[tuple[str | None, bool | None]] = [
            (init, None) for init in (None, *self.fallback_inits)
        ]
        attempts.append((None, False))  # relaxed goal heading
        if allow_turn:
            attempts.append((None, True))  # relaxed goal heading after a turn on the spot
        first: PlanResult | None = None
        for init, turn in attempts:
            if first is not None and deadline is not None and time.perf_counter() >= deadline:
                break
            try:
                if turn is None:
                    plan = self.solve(
                        request, self.planner(request, init), start, goal, 0, deadline
                    )
                else:
                    assert first is not None
                    plan = self.relaxed_plan(request, first, turn, deadline)
            except ValueError:  # bad input: raise it; a fallback's (too little time): skip
                if first is None:
                    raise
                continue
            if first is None:
                first = plan
            defect = plan_defect(plan)
            if best is None or defect < best_defect:
                best, best_defect = plan, defect
            if best_defect <= self.defect_tolerance:
                break
        assert best is not None
        return dataclasses.replace(
            best,
            solve_time_s=time.perf_counter() - started,
            settings={**best.settings, "defect": best_defect},
        )

    def relaxed_plan(
        self, request: PlanRequest, plan: PlanResult, turn: bool, deadline: float | None = None
    ) -> PlanResult:
        """Plan to the goal position with ``plan``'s initial guess's heading of arrival, and
        (``turn``) first turn on the spot toward the guess 0.5 m ahead.

        The turn is a first-order-hold segment of ``m`` periods at ``u1 = 0`` whose turn
        rate ramps from 0 to ``r`` over the first period, holds ``r <= omega_max`` and
        ramps back to 0 over the last (so it joins the SCvx plan, which starts at rest,
        with no defect); SCvx plans the remaining ``N - m`` intervals from the turned state.
        The result covers ``[0, tf]`` with ``N`` intervals like any plan.
        """
        scenario = request.scenario
        start = np.array(scenario.start, dtype=float)
        goal = np.array(scenario.goal, dtype=float)
        guess = plan.initial_X if plan.initial_X is not None else plan.X
        behind = np.flatnonzero(np.hypot(*(guess[:, :2] - goal[:2]).T) > 0.5)
        if behind.size:
            direction = goal[:2] - guess[behind[-1], :2]
            goal[2] = math.atan2(direction[1], direction[0])
        num = int(request.num_intervals)
        final_time = float(request.final_time)
        dt = final_time / num
        periods, angle = 0, 0.0
        ahead = np.flatnonzero(np.hypot(*(guess[:, :2] - start[:2]).T) > 0.5)
        if turn and ahead.size:
            direction = guess[ahead[0], :2] - start[:2]
            angle = float(wrap_angle(math.atan2(direction[1], direction[0]) - start[2]))
            periods = math.ceil(abs(angle) / (request.limits.omega_max * dt) - 1e-9) + 1
            if periods < 2 or num - periods < 4:
                raise ValueError(f"no time for a turn of {angle:.2f} rad on the spot")
        turned = start + np.array([0.0, 0.0, angle])
        planner = self.planner(request)
        rest = self.solve(request, planner, turned, goal, periods, deadline)
        if periods == 0:
            return rest
        rate = angle / ((periods - 1) * dt)
        turn_rates = np.full(periods, rate)
        turn_rates[0] = 0.0
        headings = start[2] + dt * np.concatenate(
            [[0.0], np.cumsum(0.5 * (turn_rates[:-1] + turn_rates[1:]))]
        )
        X_turn = np.column_stack([np.full(periods, start[0]), np.full(periods, start[1]), headings])
        U_turn = np.column_stack([np.zeros(periods), turn_rates])
        X = np.vstack([X_turn, rest.X])
        U = np.vstack([U_turn, rest.U])
        problem = planner.problem(request.spline, X[0], X[-1], final_time, num)
        c = planner.config
        margins = problem.plan_margins(X, U, c.defect_tolerance, c.hold, c.substeps)
        return dataclasses.replace(
            rest,
            t=np.linspace(0.0, final_time, num + 1),
            X=X,
            U=U,
            cost=problem.cost(X, U),
            margins=margins,
            initial_X=None if rest.initial_X is None else np.vstack([X_turn, rest.initial_X]),
            initial_U=None if rest.initial_U is None else np.vstack([U_turn, rest.initial_U]),
            settings={**rest.settings, "turn_periods": periods, "turn_angle": angle},
        )


def reference_planner(planner: ReferencePlanner | Mapping[str, Any] | None) -> ReferencePlanner:
    """A reference planner from what a user passes to ``gym.make("TravTrack-v1", planner=...)``:
    a planner as it is, a dict of :class:`~trav_env.baselines.scvx.SCvxConfig` overrides for a
    :class:`FallbackPlanner`, or ``None`` for the default :class:`FallbackPlanner`."""
    if planner is None:
        return FallbackPlanner()
    if isinstance(planner, Mapping):
        return FallbackPlanner(**planner)
    if callable(getattr(planner, "plan", None)) and hasattr(planner, "settings"):
        return planner
    raise ValueError(
        "planner must be a reference planner (plan(request) and settings), a dict of "
        f"SCvxConfig overrides, or None; got {type(planner).__name__}"
    )


def make_travtrack_env(
    render_mode: str | None = None,
    planner: ReferencePlanner | Mapping[str, Any] | None = None,
    **config: Any,
) -> TravTrackEnv:
    """``TravTrack`` with SCvx references (the registration's entry point).

    Args:
        render_mode: as :class:`~trav_env.envs.travtrack.TravTrackEnv`.
        planner: see :func:`reference_planner`.
        config: the env's configuration keys.
    """
    return TravTrackEnv(render_mode=render_mode, planner=reference_planner(planner), **config)


def make_travtrack_vector_env(
    num_envs: int = 1,
    planner: ReferencePlanner | Mapping[str, Any] | None = None,
    **kwargs: Any,
) -> TravTrackVectorEnv:
    """The native batched ``TravTrack`` with SCvx references (the registration's vector
    entry point: ``gym.make_vec(..., vectorization_mode="vector_entry_point")``)."""
    return TravTrackVectorEnv(num_envs=num_envs, planner=reference_planner(planner), **kwargs)
