"""A trajectory plan as data: what planners produce and what the environments consume.

:class:`PlanResult` (its status, per-iteration records, states and controls at the nodes,
:meth:`~PlanResult.at`, :meth:`~PlanResult.dense_trajectory`, the check on the true
terrain :meth:`~PlanResult.verify`, and ``.npz`` :meth:`~PlanResult.save` /
:meth:`~PlanResult.load`), :func:`plan_defect`, and the small protocol an environment
asks a planner through: :class:`PlanRequest` in, :class:`PlanResult` out
(:class:`ReferencePlanner`). Planners live in :mod:`trav_env.baselines`; nothing here plans.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from trav_env.dynamics import DubinsCar, dubins_exact_step
from trav_env.fileio import atomic_write, read_npz
from trav_env.maps import Terrain
from trav_env.robot import RobotLimits
from trav_env.scenarios import Scenario
from trav_env.spline import BSplineSurface

__all__ = [
    "IterationRecord",
    "PlanRequest",
    "PlanResult",
    "PlanStatus",
    "ReferencePlanner",
    "VerificationReport",
    "plan_defect",
]

#: Version of the ``.npz`` layout of :meth:`PlanResult.save`; other versions do not load.
PLAN_FORMAT = 2


class PlanStatus(str, Enum):
    """How a plan ended."""

    CONVERGED = "converged"
    MAX_ITERATIONS = "max_iterations"
    TIME_LIMIT = "time_limit"
    INFEASIBLE = "infeasible"
    SOLVER_ERROR = "solver_error"


@dataclass(frozen=True)
class IterationRecord:
    """One outer iteration of an iterative planner (SCvx); NaN where not applicable."""

    iteration: int
    cost: float
    predicted_reduction: float
    actual_reduction: float
    ratio: float
    trust_radius: float
    virtual_control_norm: float
    slack_norm: float
    accepted: bool
    solve_time_s: float
    solver: str


@dataclass(frozen=True)
class VerificationReport:
    """The plan's controls integrated densely on the true terrain (see :meth:`PlanResult.verify`).

    Attributes:
        max_traversability: largest true ``T`` along the continuous path.
        max_traversability_nodes: largest true ``T`` at the integrated node states.
        max_speed_excess: largest ``u1(t) - speed_limit(T(x(t)))`` along the path, m/s
            (negative when the limit holds everywhere).
        enters_nta: whether ``T > tau1`` anywhere along the path.
        max_state_error: largest distance, metres, between the integrated path at the node
            times and the plan's nodes ``X[:, :2]``.
        final_position_error: distance, metres, from the integrated end point to ``X[-1, :2]``.
        samples: number of points checked along the path.
    """

    max_traversability: float
    max_traversability_nodes: float
    max_speed_excess: float
    enters_nta: bool
    max_state_error: float
    final_position_error: float
    samples: int

    def as_dict(self) -> dict[str, float | bool | int]:
        return asdict(self)


@dataclass
class PlanResult:
    """A trajectory plan.

    Attributes:
        status: how the planner ended.
        planner: ``"scvx"``, ``"ipopt"``, ...
        t: node times in seconds, shape ``(N + 1,)``.
        X: states ``(x, y, theta)`` at the nodes, shape ``(N + 1, 3)``.
        U: controls ``(u1, u2)`` at the nodes, shape ``(N + 1, 2)``.
        cost: the paper's objective ``sum_{k<N} u1_k^2 + u2_k^2 + T(x_k, y_k)`` on the spline.
        iterations: outer iterations taken (1 for a direct solver).
        solve_time_s: total wall time of the plan, seconds.
        iteration_times_s: wall time of each iteration, seconds.
        history: per-iteration records.
        margins: per-node margin of every constraint, ``name -> (N + 1,)`` array,
            non-negative where the constraint holds.
        initial_X, initial_U: the initial guess, same shapes as ``X`` and ``U``.
        settings: the planner's settings and the problem's parameters (JSON-able).
    """

    status: PlanStatus
    planner: str
    t: NDArray[np.float64]
    X: NDArray[np.float64]
    U: NDArray[np.float64]
    cost: float
    iterations: int
    solve_time_s: float
    iteration_times_s: list[float] = field(default_factory=list)
    history: list[IterationRecord] = field(default_factory=list)
    margins: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    initial_X: NDArray[np.float64] | None = None
    initial_U: NDArray[np.float64] | None = None
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def converged(self) -> bool:
        return self.status is PlanStatus.CONVERGED

    def copy(self) -> PlanResult:
        """A copy that shares nothing mutable with this plan (the records are frozen)."""
        return dataclasses.replace(
            self,
            t=self.t.copy(),
            X=self.X.copy(),
            U=self.U.copy(),
            iteration_times_s=list(self.iteration_times_s),
            history=list(self.history),
            margins={name: values.copy() for name, values in self.margins.items()},
            initial_X=None if self.initial_X is None else self.initial_X.copy(),
            initial_U=None if self.initial_U is None else self.initial_U.copy(),
            settings=copy.deepcopy(self.settings),
        )

    @property
    def num_intervals(self) -> int:
        """``N``."""
        return self.t.size - 1

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable summary with the full trajectory."""
        return {
            "planner": self.planner,
            "status": self.status.value,
            "iterations": self.iterations,
            "solve_time_s": self.solve_time_s,
            "cost": self.cost,
            "t": self.t.tolist(),
            "X": self.X.tolist(),
            "U": self.U.tolist(),
            "min_margins": {k: float(np.min(v)) for k, v in self.margins.items()},
            "settings": self.settings,
        }

    def at(self, time: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(states (..., 3), controls (..., 2))`` at ``time`` seconds: states linear between
        nodes, controls first-order hold; held at the first and last nodes outside
        ``[t_0, t_N]``."""
        t = np.clip(np.asarray(time, dtype=float), self.t[0], self.t[-1])
        states = np.stack([np.interp(t, self.t, self.X[:, i]) for i in range(3)], axis=-1)
        controls = np.stack([np.interp(t, self.t, self.U[:, i]) for i in range(2)], axis=-1)
        return states, controls

    def dense_trajectory(
        self, substeps: int = 20
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """The plan's controls integrated densely from ``X[0]`` with the core's Dubins car.

        The controls are first-order hold (linear between nodes). Each interval is cut
        into ``substeps`` pieces, each integrated by the exact Dubins step under the
        control at the piece's midpoint (error O((dt / substeps)^2)).

        Returns:
            ``(times (M,), states (M, 3), speeds (M,))`` at every piece's midpoint and end,
            ``M = 2 * substeps * N + 1``; the nodes are every ``2 * substeps`` samples.
        """
        if (
            isinstance(substeps, bool)
            or not isinstance(substeps, (int, np.integer))
            or substeps < 1
        ):
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        state = tuple(float(v) for v in self.X[0])
        times, states, speeds = [float(self.t[0])], [state], [float(self.U[0, 0])]
        for k in range(self.num_intervals):
            dt = (self.t[k + 1] - self.t[k]) / substeps
            for i in range(substeps):
                for fraction in (0.5, 1.0):
                    s = (i + fraction) / substeps
                    speeds.append(float((1.0 - s) * self.U[k, 0] + s * self.U[k + 1, 0]))
                    times.append(float(self.t[k] + s * (self.t[k + 1] - self.t[k])))
                s_mid = (i + 0.5) / substeps
                speed, turn_rate = (1.0 - s_mid) * self.U[k] + s_mid * self.U[k + 1]
                # the scalar kernel of DubinsCar.step(method="exact"), without its array checks
                states.append(dubins_exact_step(*state, speed, turn_rate, 0.5 * dt))
                state = dubins_exact_step(*state, speed, turn_rate, dt)
                states.append(state)
        return np.asarray(times), np.asarray(states), np.asarray(speeds)

    def save(self, path: str | os.PathLike[str], **meta: Any) -> None:
        """Write the plan to an ``.npz`` file atomically; ``meta`` (JSON-able) is stored with
        it and comes back as :meth:`load`'s second value."""
        record = {
            "format": PLAN_FORMAT,
            "status": self.status.value,
            "planner": self.planner,
            "cost": self.cost,
            "iterations": self.iterations,
            "solve_time_s": self.solve_time_s,
            "iteration_times_s": list(self.iteration_times_s),
            "history": [asdict(r) for r in self.history],
            "margins": sorted(self.margins),
            "settings": self.settings,
            "meta": meta,
        }
        arrays: dict[str, Any] = {
            "meta": np.array(json.dumps(record, default=_json_default)),
            "t": self.t,
            "X": self.X,
            "U": self.U,
        }
        if self.initial_X is not None and self.initial_U is not None:
            arrays["initial_X"] = self.initial_X
            arrays["initial_U"] = self.initial_U
        for name, margin in self.margins.items():
            arrays[f"margin:{name}"] = margin
        atomic_write(Path(path), lambda handle: np.savez(handle, **arrays))

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> tuple[PlanResult, dict[str, Any]]:
        """``(plan, meta)`` read from a file of :meth:`save`.

        Raises:
            FileNotFoundError: if there is no file at ``path``.
            ValueError: naming the file, for anything malformed (not an archive, another
                format version, metadata that is not an object, inconsistent shapes).
        """
        arrays = read_npz(path, required=("meta", "t", "X", "U"))
        try:
            record = json.loads(str(arrays["meta"]))
            if not isinstance(record, dict):
                raise ValueError(f"metadata is a {type(record).__name__}, not an object")
            if record.get("format") != PLAN_FORMAT:
                raise ValueError(f"format {record.get('format')!r}, expected {PLAN_FORMAT}")
            t, X, U = (np.asarray(arrays[k], dtype=np.float64) for k in ("t", "X", "U"))
            if t.ndim != 1 or t.size < 2 or X.shape != (t.size, 3) or U.shape != (t.size, 2):
                raise ValueError(f"inconsistent shapes t {t.shape}, X {X.shape}, U {U.shape}")
            initial = (
                (np.asarray(arrays["initial_X"], float), np.asarray(arrays["initial_U"], float))
                if "initial_X" in arrays and "initial_U" in arrays
                else (None, None)
            )
            plan = cls(
                status=PlanStatus(record["status"]),
                planner=str(record["planner"]),
                t=t,
                X=X,
                U=U,
                cost=float(record["cost"]),
                iterations=int(record["iterations"]),
                solve_time_s=float(record["solve_time_s"]),
                iteration_times_s=[float(v) for v in record["iteration_times_s"]],
                history=[IterationRecord(**r) for r in record["history"]],
                margins={n: np.asarray(arrays[f"margin:{n}"], float) for n in record["margins"]},
                initial_X=initial[0],
                initial_U=initial[1],
                settings=dict(record["settings"]),
            )
            meta = record.get("meta", {})
            if not isinstance(meta, dict):
                raise ValueError("its 'meta' entry is not an object")
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(f"{path}: not a plan file of this version ({err})") from None
        return plan, meta

    def verify(
        self, terrain: Terrain, limits: RobotLimits, substeps: int = 20
    ) -> VerificationReport:
        """Check the plan on the true ``terrain``, between nodes too.

        Integrates the controls with :meth:`dense_trajectory` and evaluates ``T`` and the
        speed limit of eq. (9) at every sample (no margin epsilon: this is the real thing).
        """
        _, states, speeds = self.dense_trajectory(substeps)
        values = np.asarray(terrain(states[:, 0], states[:, 1]), dtype=float)
        excess = speeds - np.asarray(limits.speed_limit(values))
        nodes = states[:: 2 * substeps]
        errors = np.hypot(*(nodes[:, :2] - self.X[:, :2]).T)
        return VerificationReport(
            max_traversability=float(values.max()),
            max_traversability_nodes=float(values[:: 2 * substeps].max()),
            max_speed_excess=float(excess.max()),
            enters_nta=bool(values.max() > limits.tau1),
            max_state_error=float(errors.max()),
            final_position_error=float(errors[-1]),
            samples=int(values.size),
        )


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (tuple, set)):
        return list(value)
    raise TypeError(f"{type(value).__name__} is not JSON-serialisable")


def plan_defect(plan: PlanResult) -> float:
    """Largest dynamics defect of ``plan``, ``max_k |X_{k+1} - flow(X_k, U)|``, m or rad.

    The flow is the Dubins car's under the plan's control hold and RK4 substeps (its
    ``settings["hold"]`` and ``["substeps"]``, default FOH with 10), the same integration
    the SCvx planner linearises (:meth:`~trav_env.dynamics.DubinsCar.held_flow`).
    """
    if not (np.all(np.isfinite(plan.X)) and np.all(np.isfinite(plan.U))):
        return math.inf
    dt = float(plan.t[1] - plan.t[0])
    hold = plan.settings.get("hold", "foh")
    substeps = int(plan.settings.get("substeps", 10))
    flow, _ = DubinsCar().held_flow(plan.X, plan.U, dt, substeps, hold, False)
    return float(np.max(np.abs(plan.X[1:] - flow)))


@dataclass(frozen=True, eq=False)
class PlanRequest:
    """What an environment asks a reference planner: plan this scenario over this horizon.

    Attributes:
        scenario: terrain, map, start and goal (the start and goal ``(x, y, theta)``).
        spline: the map's B-spline surface, the ``T~`` a planner plans on.
        limits: the robot (top speed, turn rate, ``K``, ``tau0``, ``tau1``).
        epsilon: the margin of (13)-(14), traversability units.
        final_time: ``tf``, seconds.
        num_intervals: ``N``; the plan has ``N + 1`` nodes on ``linspace(0, tf, N + 1)``.
        time_budget_s: wall time the planner may take, seconds (``None``: unbounded). A
            planner that runs out returns its best plan so far with status ``time_limit``;
            a plan store keys on it, so a plan made under one budget never serves another.
    """

    scenario: Scenario
    spline: BSplineSurface
    limits: RobotLimits
    epsilon: float
    final_time: float
    num_intervals: int
    time_budget_s: float | None = None

    def key_fields(self) -> dict[str, Any]:
        """The request's scalars, JSON-able (the map's and the spline's arrays are hashed
        apart): everything of the request that can change its plan."""
        budget = self.time_budget_s
        return {
            "start": np.asarray(self.scenario.start, float).tolist(),
            "goal": np.asarray(self.scenario.goal, float).tolist(),
            "limits": self.limits.as_dict(),
            "epsilon": float(self.epsilon),
            "final_time": float(self.final_time),
            "num_intervals": int(self.num_intervals),
            "fit": self.spline.fit,
            "time_budget_s": None if budget is None else float(budget),
        }

    def check_serves(self, plan: PlanResult, tolerance: float = 1e-6) -> str | None:
        """Why ``plan`` cannot be this request's reference, or ``None`` if it can.

        Checked: node times ``linspace(0, tf, N + 1)``, finite states and controls, the
        start state (heading to a whole turn), the goal position, controls within the
        limits (``0 <= u1 <= max_speed``, ``|u2| <= omega_max``), to ``tolerance``.
        """
        n, tf = int(self.num_intervals), float(self.final_time)
        if plan.t.shape != (n + 1,) or not np.allclose(plan.t, np.linspace(0.0, tf, n + 1)):
            return f"node times are not linspace(0, {tf:g}, {n + 1})"
        if not (np.all(np.isfinite(plan.X)) and np.all(np.isfinite(plan.U))):
            return "states or controls are not finite"
        start = np.asarray(self.scenario.start, float)
        goal = np.asarray(self.scenario.goal, float)
        turn = (plan.X[0, 2] - start[2]) / (2.0 * math.pi)
        if np.abs(plan.X[0, :2] - start[:2]).max() > tolerance or abs(turn - round(turn)) > 1e-9:
            return f"starts at {plan.X[0].tolist()}, not at {start.tolist()}"
        if np.abs(plan.X[-1, :2] - goal[:2]).max() > tolerance:
            return f"ends at {plan.X[-1, :2].tolist()}, not at the goal {goal[:2].tolist()}"
        speed, turn_rate = plan.U[:, 0], plan.U[:, 1]
        if speed.min() < -tolerance or speed.max() > self.limits.max_speed + tolerance:
            return "speeds outside [0, max_speed]"
        if np.abs(turn_rate).max() > self.limits.omega_max + tolerance:
            return "turn rates beyond omega_max"
        return None


class ReferencePlanner(Protocol):
    """A planner an environment can be handed: ``plan(request) -> PlanResult``.

    ``settings`` declares everything besides the request that the plan depends on
    (JSON-able): a plan cache keys on it, never on the planner's internals.
    """

    @property
    def settings(self) -> Mapping[str, Any]:
        """The planner's own settings (JSON-able)."""
        ...

    def plan(self, request: PlanRequest) -> PlanResult:
        """The reference of ``request``'s scenario on ``[0, tf]`` with ``N`` intervals."""
        ...
