"""The SCvx expert: plan once with SCvx, then track the plan in closed loop.

At each reset the expert plans on the episode's spline with
:class:`trav_env.baselines.scvx.SCvxPlanner` over the env's own horizon (``tf = final_time``,
``N = num_intervals``, so the plan's nodes are the env's control instants) and then acts
in one of three modes:

- ``"track"`` (default): a time-varying LQR about the plan. The per-interval matrices
  ``A_k, B_k, C_k`` come from the **same** discretisation SCvx uses
  (:class:`trav_env.baselines.scvx.discretization.Discretizer`, same hold and substeps), with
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
left), :class:`~trav_env.baselines.references.FallbackPlanner` re-plans: from the straight-line
initial guess, then to the goal position with a relaxed goal heading, then after a turn
on the spot. The most feasible plan is kept. Plans are on the episode's clock (``plan.t``
starts at the period the plan starts: 0 for the reset plan). In ``TravTrack-v1`` it
tracks the env's own reference (``env.unwrapped.reference``, made by the same planner)
instead of planning.

After the plan's last node (or if the goal is not reached by then) it approaches the
goal with :class:`trav_env.baselines.heuristics.StraightToGoalAgent` until the episode ends.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from trav_env.baselines.agents import PrivilegedAgent
from trav_env.baselines.heuristics import StraightToGoalAgent
from trav_env.baselines.references import FallbackPlanner
from trav_env.baselines.scvx import SCvxPlanner
from trav_env.baselines.scvx.discretization import Discretizer
from trav_env.dynamics import DubinsCar, nearest_turn, wrap_angle
from trav_env.plan_store import CachedPlanner, PlanStore
from trav_env.plans import PlanRequest, PlanResult, PlanStatus, ReferencePlanner

__all__ = [
    "POSITION_MARGIN",
    "ExpertMode",
    "SCvxExpert",
    "TrackingWeights",
    "plan_discretizer",
    "tvlqr_gains",
]

#: metres the expert's plans keep from the map's border (its tracking error stays well below)
POSITION_MARGIN = 0.25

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


def plan_discretizer(plan: PlanResult) -> Discretizer:
    """The discretisation SCvx used for ``plan`` (its hold and substeps, from its settings)."""
    dt = float(plan.t[1] - plan.t[0])
    hold = plan.settings.get("hold", "foh")
    substeps = int(plan.settings.get("substeps", 10))
    return Discretizer(DubinsCar(), dt, hold=hold, substeps=substeps)


class SCvxExpert(PrivilegedAgent):
    """Plans with SCvx at reset and tracks the plan (see the module doc).

    Args:
        mode: ``"track"`` (TVLQR), ``"mpc"`` (TVLQR plus receding-horizon re-planning)
            or ``"openloop"`` (feed-forward replay).
        weights: the tracker's LQR weights.
        replan_every: ``"mpc"`` re-plans every this many control periods.
        min_replan_intervals: ``"mpc"`` stops re-planning when fewer intervals are left.
        plan_store: a :class:`~trav_env.plan_store.PlanStore` that keeps the reset plans
            (``None``: plan every episode).
        fallback_inits: initial guesses (:class:`~trav_env.baselines.scvx.SCvxConfig`
            ``init``) tried in turn when the reset plan's dynamics defect exceeds
            ``defect_tolerance``.
        defect_tolerance: largest dynamics defect of an acceptable plan, m (or rad).
        planner_overrides: fields of :class:`~trav_env.baselines.scvx.SCvxConfig` for the planner;
            ``position_margin`` defaults to :data:`POSITION_MARGIN` (the plan keeps off the
            map's edge by more than the tracking error, so the car does not leave the map).
    """

    reference_label = "SCvx plan"

    def __init__(
        self,
        mode: ExpertMode = "track",
        weights: TrackingWeights | None = None,
        replan_every: int = 5,
        min_replan_intervals: int = 8,
        plan_store: PlanStore | None = None,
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
        planner_overrides.setdefault("position_margin", POSITION_MARGIN)
        self.planners = FallbackPlanner(fallback_inits, defect_tolerance, **planner_overrides)
        #: What plans the reset plan: the planners, through the store if there is one.
        self.reference_planner: ReferencePlanner = (
            self.planners if plan_store is None else CachedPlanner(self.planners, plan_store)
        )
        self._request: PlanRequest | None = None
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
        self._request = self.env.plan_request()
        reference = getattr(self.env, "reference", None)  # TravTrack's episode reference
        if isinstance(reference, PlanResult):
            first = reference
        else:
            first = self.reference_planner.plan(self._request)
        self.plans = [first]
        self.replans = []
        self._use(first, offset=0)

    @property
    def planner(self) -> SCvxPlanner:
        """The planner of the current episode (its limits, horizon and ``planner_overrides``)."""
        if self._request is None:
            raise RuntimeError("SCvxExpert.reset(env, info) must be called first")
        return self.planners.planner(self._request)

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
