"""The SCvx expert: plan once with SCvx, then track the plan in closed loop.

At each reset the expert plans on the episode's spline with
:class:`baselines.scvx.SCvxPlanner` over the env's own horizon (``tf = final_time``,
``N = num_intervals``, so the plan's nodes are the env's control instants) and then acts
in one of three modes:

- ``"track"`` (default): a time-varying LQR about the plan. The per-interval matrices
  ``A_k, B_k, C_k`` come from the **same** discretisation SCvx uses
  (:class:`baselines.scvx.discretization.Discretizer`, same hold and substeps), with
  ``x_{k+1} ~ A_k x_k + B_k u_k + C_k u_{k+1}``. The env holds each action constant over a
  period, so the input matrix of a held deviation is ``B_k + C_k``; the feed-forward is
  the interval's mean control ``(U_k + U_{k+1}) / 2`` and the feedback
  ``du_k = -K_k (x - X_k)`` (heading error wrapped) with ``K_k`` from the backward
  Riccati recursion of :func:`tvlqr_gains`. Feedback corrects what the plan's model does
  not know: substeps, the true terrain instead of the spline, speed clipping.
- ``"mpc"``: as ``"track"``, and every ``replan_every`` periods it re-plans from the
  current state over the time left (``N - k`` intervals), warm-started from the tail of
  the previous plan and starting with the control the previous plan applies at that
  instant (SCvx's ``initial_control``, in place of the paper's ``u_0 = 0``, which no
  moving car satisfies), then tracks the new plan if SCvx converged (else it keeps the
  previous one).
- ``"openloop"``: replays the feed-forward only, to show why tracking matters.

If the reset plan is not dynamically feasible (its largest defect exceeds
``defect_tolerance``, as when SCvx stops at its iteration limit with virtual control
left), :class:`FallbackPlanner` re-plans: from the straight-line initial guess, then to
the goal position with a relaxed goal heading, then after a turn on the spot. The most
feasible plan is kept. Plans are on the episode's clock (``plan.t`` starts at the period
the plan starts: 0 for the reset plan). In ``TravTrack-v0`` it tracks the env's own
reference (``env.unwrapped.reference``, made by the same :class:`FallbackPlanner`)
instead of planning.

After the plan's last node (or if the goal is not reached by then) it approaches the
goal with :class:`baselines.heuristics.StraightToGoalAgent` until the episode ends.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from baselines.agents import PrivilegedAgent
from baselines.heuristics import StraightToGoalAgent
from baselines.result import PlanResult, PlanStatus
from baselines.scvx import SCvxPlanner
from baselines.scvx.discretization import Discretizer
from trav_env.dynamics import DubinsCar, nearest_turn, wrap_angle
from trav_env.envs.plan_cache import PlanCache, cached_plan
from trav_env.scenarios import Scenario

__all__ = [
    "ExpertMode",
    "FallbackPlanner",
    "SCvxExpert",
    "TrackingWeights",
    "plan_defect",
    "plan_discretizer",
    "planner_for_env",
    "tvlqr_gains",
]

ExpertMode = Literal["track", "mpc", "openloop"]


@dataclass(frozen=True)
class TrackingWeights:
    """LQR weights of the tracker (diagonal ``Q``, ``R`` and terminal ``Q_N``).

    Attributes:
        position: weight of the position error, 1/m^2.
        heading: weight of the heading error, 1/rad^2.
        speed: weight of the speed correction, 1/(m/s)^2.
        turn_rate: weight of the turn-rate correction, 1/(rad/s)^2.
        terminal_scale: ``Q_N = terminal_scale * Q``.
    """

    position: float = 20.0
    heading: float = 2.0
    speed: float = 1.0
    turn_rate: float = 1.0
    terminal_scale: float = 5.0

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"TrackingWeights.{name} must be positive, got {value!r}")

    def matrices(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``(Q (3, 3), R (2, 2), Q_N (3, 3))``."""
        q = np.diag([self.position, self.position, self.heading])
        r = np.diag([self.speed, self.turn_rate])
        return q, r, self.terminal_scale * q


def tvlqr_gains(
    A: NDArray[np.float64],
    B: NDArray[np.float64],
    Q: NDArray[np.float64],
    R: NDArray[np.float64],
    Q_final: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Gains ``K_k`` ``(N, m, n)`` of the finite-horizon LQR of ``dx_{k+1} = A_k dx_k + B_k du_k``.

    Minimises ``sum_k dx_k' Q dx_k + du_k' R du_k + dx_N' Q_final dx_N`` by the backward
    Riccati recursion ``K_k = (R + B' P B)^-1 B' P A``, ``P_k = Q + A' P (A - B K_k)``;
    the control is ``du_k = -K_k dx_k``. ``A`` is ``(N, n, n)``, ``B`` is ``(N, n, m)``.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    if A.ndim != 3 or B.ndim != 3 or A.shape[:2] != B.shape[:2] or A.shape[1] != A.shape[2]:
        raise ValueError(f"A must be (N, n, n) and B (N, n, m), got {A.shape} and {B.shape}")
    num, n, m = B.shape
    if Q.shape != (n, n) or Q_final.shape != (n, n) or R.shape != (m, m):
        raise ValueError(
            f"Q, Q_final must be ({n}, {n}) and R ({m}, {m}), got {Q.shape}, {Q_final.shape}, "
            f"{R.shape}"
        )
    gains = np.empty((num, m, n))
    cost_to_go = np.array(Q_final, dtype=float)
    for k in range(num - 1, -1, -1):
        a, b = A[k], B[k]
        pb = cost_to_go @ b
        gains[k] = np.linalg.solve(R + b.T @ pb, pb.T @ a)
        cost_to_go = Q + a.T @ cost_to_go @ (a - b @ gains[k])
        cost_to_go = 0.5 * (cost_to_go + cost_to_go.T)
    return gains


def planner_for_env(env: Any, **overrides: Any) -> SCvxPlanner:
    """An :class:`SCvxPlanner` with the env's robot limits, margin ``epsilon`` and horizon.

    ``env`` is an unwrapped TravNav/TravTrack env; ``overrides`` are fields of
    :class:`~baselines.scvx.SCvxConfig` replacing these.
    """
    settings: dict[str, Any] = {
        "limits": env.limits,
        "epsilon": float(env.config["epsilon"]),
        "final_time": float(env.final_time),
        "num_intervals": int(env.config["num_intervals"]),
    }
    settings.update(overrides)
    return SCvxPlanner(**settings)


def plan_discretizer(plan: PlanResult) -> Discretizer:
    """The discretisation SCvx used for ``plan`` (its hold and substeps, from its settings)."""
    dt = float(plan.t[1] - plan.t[0])
    hold = plan.settings.get("hold", "foh")
    substeps = int(plan.settings.get("substeps", 10))
    return Discretizer(DubinsCar(), dt, hold=hold, substeps=substeps)


def plan_defect(plan: PlanResult) -> float:
    """Largest dynamics defect of ``plan``, ``max_k |X_{k+1} - flow(X_k, U)|``, m or rad."""
    defects = plan_discretizer(plan).defects(plan.X, plan.U)
    return float(np.max(np.abs(defects))) if np.all(np.isfinite(defects)) else math.inf


class FallbackPlanner:
    """SCvx on an env's current scenario, with fallbacks when the plan is not drivable.

    :meth:`plan` tries, keeping the plan of smallest dynamics defect (:func:`plan_defect`)
    and stopping at the first within ``defect_tolerance``:

    1. the planner's configured initial guess, then each of ``fallback_inits``;
    2. the goal heading replaced by the first plan's initial guess's heading of arrival
       (``TravNav-v0`` and ``TravTrack-v0`` succeed on the goal position alone, and a
       reversed goal heading costs a half turn the horizon may not have);
    3. with ``allow_turn``: that, after a turn on the spot toward the guess 0.5 m ahead
       (:meth:`relaxed_plan`).

    Whatever the attempt, the plan covers ``[0, tf]`` with the env's ``N`` intervals.

    Every method takes ``env``, an unwrapped TravNav/TravTrack env, and reads its public
    API (scenario, spline, limits, config, dt, final_time). Planners are kept per env
    limits, margin and horizon, so one instance serves many episodes.

    Args:
        fallback_inits: :class:`~baselines.scvx.SCvxConfig` ``init`` values of step 1.
        defect_tolerance: largest dynamics defect of an acceptable plan, m (or rad).
        plan_cache: a :class:`~trav_env.envs.plan_cache.PlanCache` for every attempt, or
            ``None``.
        overrides: fields of :class:`~baselines.scvx.SCvxConfig` for :func:`planner_for_env`.
    """

    def __init__(
        self,
        fallback_inits: tuple[str, ...] = ("straight",),
        defect_tolerance: float = 1e-3,
        plan_cache: PlanCache | None = None,
        **overrides: Any,
    ) -> None:
        if not (math.isfinite(defect_tolerance) and defect_tolerance > 0):
            raise ValueError(f"defect_tolerance must be positive, got {defect_tolerance!r}")
        self.fallback_inits = tuple(fallback_inits)
        self.defect_tolerance = float(defect_tolerance)
        self.plan_cache = plan_cache
        self.overrides = overrides
        self._planners: dict[tuple[Any, ...], SCvxPlanner] = {}

    @staticmethod
    def key_of(env: Any) -> tuple[Any, ...]:
        """What the planners depend on: limits, margin, horizon."""
        return (env.limits, env.config["epsilon"], env.final_time, env.config["num_intervals"])

    def planner(self, env: Any, init: str | None = None) -> SCvxPlanner:
        """The planner of ``env`` with initial guess ``init`` (``None``: the configured one)."""
        key = (*self.key_of(env), init)
        if key not in self._planners:
            overrides = dict(self.overrides)
            if init is not None:
                overrides["init"] = init
            self._planners[key] = planner_for_env(env, **overrides)
        return self._planners[key]

    def solve(
        self, env: Any, planner: SCvxPlanner, scenario: Scenario, periods_used: int = 0
    ) -> PlanResult:
        """``planner``'s plan of ``scenario`` over the env's horizon less ``periods_used``."""
        num_intervals = int(env.config["num_intervals"]) - periods_used
        final_time = float(env.final_time) - periods_used * float(env.dt)
        return cached_plan(
            self.plan_cache,
            planner,
            scenario,
            env.spline,
            final_time=final_time,
            num_intervals=num_intervals,
        )

    def plan(self, env: Any, allow_turn: bool = True) -> PlanResult:
        """The most drivable plan of ``env``'s scenario, on ``[0, tf]`` with ``N`` intervals."""
        scenario = env.scenario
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
            try:
                if turn is None:
                    plan = self.solve(env, self.planner(env, init), scenario)
                else:
                    assert first is not None
                    plan = self.relaxed_plan(env, first, turn)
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
        return best

    def relaxed_plan(self, env: Any, plan: PlanResult, turn: bool) -> PlanResult:
        """Plan to the goal position with ``plan``'s initial guess's heading of arrival, and
        (``turn``) first turn on the spot toward the guess 0.5 m ahead.

        The turn is a first-order-hold segment of ``m`` periods at ``u1 = 0`` whose turn
        rate ramps from 0 to ``r`` over the first period, holds ``r <= omega_max`` and
        ramps back to 0 over the last (so it joins the SCvx plan, which starts at rest,
        with no defect); SCvx plans the remaining ``N - m`` intervals from the turned state.
        The result covers ``[0, tf]`` with ``N`` intervals like any plan.
        """
        scenario = env.scenario
        start = np.array(scenario.start, dtype=float)
        goal = np.array(scenario.goal, dtype=float)
        guess = plan.initial_X if plan.initial_X is not None else plan.X
        behind = np.flatnonzero(np.hypot(*(guess[:, :2] - goal[:2]).T) > 0.5)
        if behind.size:
            direction = goal[:2] - guess[behind[-1], :2]
            goal[2] = math.atan2(direction[1], direction[0])
        dt = float(env.dt)
        num = int(env.config["num_intervals"])
        periods, angle = 0, 0.0
        ahead = np.flatnonzero(np.hypot(*(guess[:, :2] - start[:2]).T) > 0.5)
        if turn and ahead.size:
            direction = guess[ahead[0], :2] - start[:2]
            angle = float(wrap_angle(math.atan2(direction[1], direction[0]) - start[2]))
            periods = math.ceil(abs(angle) / (env.limits.omega_max * dt) - 1e-9) + 1
            if periods < 2 or num - periods < 4:
                raise ValueError(f"no time for a turn of {angle:.2f} rad on the spot")
        turned = dataclasses.replace(scenario, start=start + np.array([0.0, 0.0, angle]), goal=goal)
        planner = self.planner(env)
        rest = self.solve(env, planner, turned, periods)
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
        problem = planner.problem(env.spline, X[0], X[-1], float(env.final_time), num)
        c = planner.config
        margins = problem.plan_margins(X, U, c.defect_tolerance, c.hold, c.substeps)
        combined = dataclasses.replace(
            rest,
            t=np.linspace(0.0, float(env.final_time), num + 1),
            X=X,
            U=U,
            cost=problem.cost(X, U),
            margins=margins,
            initial_X=None if rest.initial_X is None else np.vstack([X_turn, rest.initial_X]),
            initial_U=None if rest.initial_U is None else np.vstack([U_turn, rest.initial_U]),
            settings={**rest.settings, "turn_periods": periods, "turn_angle": angle},
        )
        return combined


class SCvxExpert(PrivilegedAgent):
    """Plans with SCvx at reset and tracks the plan (see the module doc).

    Args:
        mode: ``"track"`` (TVLQR), ``"mpc"`` (TVLQR plus receding-horizon re-planning)
            or ``"openloop"`` (feed-forward replay).
        weights: the tracker's LQR weights.
        replan_every: ``"mpc"`` re-plans every this many control periods.
        min_replan_intervals: ``"mpc"`` stops re-planning when fewer intervals are left.
        plan_cache: a :class:`~trav_env.envs.plan_cache.PlanCache` for the reset plan
            (``None``: plan every episode).
        fallback_inits: initial guesses (:class:`~baselines.scvx.SCvxConfig` ``init``) tried
            in turn when the reset plan's dynamics defect exceeds ``defect_tolerance``.
        defect_tolerance: largest dynamics defect of an acceptable plan, m (or rad).
        planner_overrides: extra settings for :func:`planner_for_env`.
    """

    reference_label = "SCvx plan"

    def __init__(
        self,
        mode: ExpertMode = "track",
        weights: TrackingWeights | None = None,
        replan_every: int = 5,
        min_replan_intervals: int = 8,
        plan_cache: PlanCache | None = None,
        fallback_inits: tuple[str, ...] = ("straight",),
        defect_tolerance: float = 1e-3,
        **planner_overrides: Any,
    ) -> None:
        super().__init__()
        if mode not in ("track", "mpc", "openloop"):
            raise ValueError(f"mode must be 'track', 'mpc' or 'openloop', got {mode!r}")
        for label, value in (
            ("replan_every", replan_every),
            ("min_replan_intervals", min_replan_intervals),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{label} must be a positive integer, got {value!r}")
        self.mode: ExpertMode = mode
        self.name = {"track": "scvx", "mpc": "scvx-mpc", "openloop": "scvx-openloop"}[mode]
        self.weights = weights or TrackingWeights()
        self.replan_every = replan_every
        self.min_replan_intervals = min_replan_intervals
        #: The reset planner with its fallbacks.
        self.planners = FallbackPlanner(
            fallback_inits, defect_tolerance, plan_cache, **planner_overrides
        )
        self.plans: list[PlanResult] = []
        #: Every ``"mpc"`` re-plan of the episode, tracked or not (on the episode's clock).
        self.replans: list[PlanResult] = []
        self._approach = StraightToGoalAgent()
        self._offset = 0  # env period index of the current plan's node 0
        self._feedforward = np.zeros((0, 2))
        self._gains = np.zeros((0, 2, 3))

    @property
    def plan(self) -> PlanResult | None:
        """The plan made at reset (the first of :attr:`plans`)."""
        return self.plans[0] if self.plans else None

    @property
    def current_plan(self) -> PlanResult | None:
        """The plan being tracked (differs from :attr:`plan` after an ``"mpc"`` re-plan)."""
        return self.plans[-1] if self.plans else None

    def reset(self, env: gym.Env, info: dict[str, Any]) -> None:
        super().reset(env, info)
        self._approach.reset(env, info)
        reference = getattr(self.env, "reference", None)  # TravTrack-v0's episode reference
        if isinstance(reference, PlanResult):
            first = reference
        else:
            first = self.planners.plan(self.env, allow_turn=True)
        self.plans = [first]
        self.replans = []
        self._use(first, offset=0)

    @property
    def planner(self) -> SCvxPlanner:
        """The planner of the current env (its limits, horizon and ``planner_overrides``)."""
        return self.planners.planner(self.env)

    def _use(self, plan: PlanResult, offset: int) -> None:
        """Track ``plan`` from env period ``offset`` on: feed-forward and TVLQR gains."""
        if plan.status in (PlanStatus.SOLVER_ERROR,) or not np.all(np.isfinite(plan.X)):
            raise RuntimeError(f"SCvx returned no usable plan (status {plan.status.value})")
        discretizer = plan_discretizer(plan)
        linear = discretizer.linearize(plan.X, plan.U)
        q, r, q_final = self.weights.matrices()
        self._gains = tvlqr_gains(linear.A, linear.B + linear.C, q, r, q_final)
        self._feedforward = (
            0.5 * (plan.U[:-1] + plan.U[1:]) if discretizer.hold == "foh" else np.array(plan.U[:-1])
        )
        self._offset = offset

    def replan_control(self, state: NDArray[np.float64], period: int) -> NDArray[np.float64]:
        """The control ``(u1, u2)`` a re-plan at env period ``period`` starts with: the
        current plan's node control at that instant, clipped to the turn-rate limit and to
        the speed limit (14) of the planner at ``state`` (so that it is feasible there),
        m/s and rad/s."""
        plan = self.current_plan
        assert plan is not None
        control = np.array(plan.U[period - self._offset], dtype=float)
        limits, epsilon = self.env.limits, self.planner.config.epsilon
        traversability = self.env.spline.value_at(float(state[0]), float(state[1]))
        speed_limit = float(limits.speed_limit(traversability + epsilon))
        control[0] = float(np.clip(control[0], 0.0, speed_limit))
        control[1] = float(np.clip(control[1], -limits.omega_max, limits.omega_max))
        return control

    def _replan(self, state: NDArray[np.float64], period: int) -> None:
        """Re-plan from ``state`` at env period ``period``, warm-started from the current plan
        and starting with :meth:`replan_control`; the new plan is tracked if SCvx converged."""
        env, plan = self.env, self.current_plan
        assert plan is not None
        local = period - self._offset
        X0 = np.array(plan.X[local:])
        U0 = np.array(plan.U[local:])
        X0[0] = state
        X0[0, 2] = nearest_turn(float(state[2]), float(X0[1, 2]))
        intervals = X0.shape[0] - 1
        remaining = float(env.final_time) - period * float(env.dt)
        try:
            new = self.planner.plan(
                env.spline,
                X0[0],
                plan.X[-1],  # the goal the current plan reaches (relaxed heading included)
                final_time=remaining,
                num_intervals=intervals,
                initial=(X0, U0),
                traversability_map=env.scenario.map,
                initial_control=self.replan_control(state, period),
            )
        except (ValueError, RuntimeError):
            return  # keep tracking the previous plan
        new = dataclasses.replace(new, t=new.t + period * float(env.dt))
        self.replans.append(new)
        # converged: dynamically feasible, (13)-(14) hold at its nodes, a local optimum
        if new.converged:
            self.plans.append(new)
            self._use(new, offset=period)

    def control(self, state: NDArray[np.float64], time: float) -> NDArray[np.float64]:
        env = self.env
        period = round(time / float(env.dt))
        if (
            self.mode == "mpc"
            and period > self._offset
            and period % self.replan_every == 0
            and self.current_plan is not None
            and self.current_plan.num_intervals - (period - self._offset)
            >= self.min_replan_intervals
        ):
            self._replan(state, period)
        local = period - self._offset
        plan = self.current_plan
        if plan is None or local >= plan.num_intervals:
            return self._approach.control(state, time)
        control = np.array(self._feedforward[local])
        if self.mode != "openloop":
            error = np.asarray(state, dtype=float) - plan.X[local]
            error[2] = float(wrap_angle(error[2]))
            control -= self._gains[local] @ error
        return control
