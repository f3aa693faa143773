"""One evaluation loop for every agent: planners, controllers and trained policies alike.

:func:`evaluate` runs ``episodes`` episodes of any agent with the
:class:`~trav_env.baselines.agents.Agent` interface and returns one :class:`EpisodeRecord`
per episode: the outcome (exactly one of success, NTA, out of bounds, timeout), the
paper's cost ``sum_k u1_k^2 + u2_k^2 + T_k`` summed from the per-step ``info``
(``cost_control`` and ``cost_traversability``), the wall time, and the driven path.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from trav_env.baselines.agents import Agent
from trav_env.plans import PlanResult

__all__ = ["OUTCOMES", "TIMING_FIELDS", "EpisodeRecord", "Outcome", "evaluate", "run_episode"]

Outcome = Literal["success", "nta", "out_of_bounds", "timeout"]
#: The outcomes of an episode, exactly one per episode.
OUTCOMES: tuple[Outcome, ...] = ("success", "nta", "out_of_bounds", "timeout")


#: the fields of an :class:`EpisodeRecord` that are wall times (everything else is the same
#: for the same episode wherever it runs)
TIMING_FIELDS = (
    "wall_time_s",
    "reset_time_s",
    "decision_time_s",
    "compute_time_s",
    "reference_planning_s",
)


@dataclass
class EpisodeRecord:
    """What happened in one episode.

    Attributes:
        agent: the agent's name.
        scenario: the scenario's name (``"paper"``, ``"random-<terrain seed>"``, ...).
        seed: the seed passed to ``env.reset`` (``None`` if none).
        final_time: the env's tf, seconds.
        outcome: ``"success"``, ``"nta"``, ``"out_of_bounds"`` or ``"timeout"``.
        reason: one sentence saying why the episode ended.
        success, nta, out_of_bounds, timeout: the outcome as flags (exactly one is true).
        steps: control periods taken.
        sim_time_s: simulated time at the end, seconds.
        cost: the planner's objective (the paper's (10)) summed over the control periods,
            ``sum_k u1_k^2 + u2_k^2 + T(x_k)`` = ``cost_control + cost_traversability``.
        cost_integral: the same integrand integrated over time, ``cost * period_s``
            ((m/s)^2 s + (rad/s)^2 s + s).
        period_s: the control period ``dt``, seconds.
        cost_control: ``sum_k u1_k^2 + u2_k^2`` of the applied controls ((m/s)^2 + (rad/s)^2).
        cost_traversability: ``sum_k T(x_k)`` on the true terrain at the nodes.
        cost_on_spline: the paper's objective with the spline ``T~`` (as a planner computes it),
            ``cost_control + sum_k T~(x_k)``.
        total_reward: undiscounted return.
        max_traversability: largest true ``T`` met along the episode (nodes and substeps).
        max_speed_excess: largest speed excess reported by ``info``, m/s.
        final_goal_distance: distance from the last position to the goal, metres.
        reset_time_s: wall time of ``agent.reset`` (planning, for planners), seconds.
        wall_time_s: wall time of the whole episode including ``env.reset``, seconds.
        path: the driven states ``(steps + 1, 3)``, from ``env.unwrapped.state``.
        times: the times of ``path``, seconds, from ``env.unwrapped.time``.
        goal_error_at_tf: distance to the goal at the first step at or after ``final_time``
            (or at the end, if the episode ended before), metres.
        plan_deviation: largest distance between the driven position and the agent's plan at
            the same time (the plan's positions interpolated linearly between its nodes),
            over the plan's duration, metres (NaN without a plan).
        path_length: length of the driven path (straight segments between the periods'
            states), metres.
        decision_time_s: median wall time of the agent's ``predict`` over the steps, seconds.
        compute_time_s: the agent's compute in the episode, seconds: every ``predict``
            (re-planning included) summed, its ``reset`` (planning at the start), and the
            planning of the env's reference inside ``env.reset`` where it has one
            (TravTrack: the reference plan's solve time, whether planned now or read
            from the plan store).
        reference_planning_s: that last part alone (0 without a reference), seconds.
        clipped_steps: fraction of the steps in which the speed limit held the speed below
            the command.
        max_speed_clip: largest command minus applied speed, m/s.
        mean_speed_clip: mean over the clipped steps of the period's largest clip, m/s.
        replaced_steps: fraction of the steps whose action a safety filter replaced (the
            agent's ``interventions``; 0 for an agent without a filter).
        reference_path: the agent's plan or waypoints ``(K, 2)`` if it has one.
    """

    agent: str
    scenario: str
    seed: int | None
    final_time: float
    outcome: Outcome
    reason: str
    success: bool
    nta: bool
    out_of_bounds: bool
    timeout: bool
    steps: int
    sim_time_s: float
    cost: float
    cost_integral: float
    period_s: float
    cost_control: float
    cost_traversability: float
    cost_on_spline: float
    total_reward: float
    max_traversability: float
    max_speed_excess: float
    final_goal_distance: float
    reset_time_s: float
    wall_time_s: float
    goal_error_at_tf: float
    plan_deviation: float
    path_length: float = math.nan
    decision_time_s: float = math.nan
    compute_time_s: float = math.nan
    reference_planning_s: float = 0.0
    clipped_steps: float = 0.0
    max_speed_clip: float = 0.0
    mean_speed_clip: float = 0.0
    replaced_steps: float = 0.0
    path: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)), repr=False)
    times: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0), repr=False)
    reference_path: NDArray[np.float64] | None = field(default=None, repr=False)

    def summary(self) -> dict[str, Any]:
        """The scalar fields (no paths), JSON-serialisable."""
        out = asdict(self)
        out.pop("path")
        out.pop("times")
        out.pop("reference_path")
        return out


def _outcome(info: dict[str, Any], terminated: bool, truncated: bool) -> tuple[Outcome, str]:
    if info.get("is_success", False):
        return "success", "reached the goal within tolerance"
    if info.get("nta", False):
        return "nta", "entered the non-traversable area (T > tau1)"
    if info.get("out_of_bounds", False):
        return "out_of_bounds", "left the map bounds"
    if truncated:
        return "timeout", "time budget exhausted before reaching the goal"
    raise RuntimeError(
        f"episode terminated={terminated} without success, NTA or out-of-bounds in info: "
        f"{sorted(k for k, v in info.items() if v is True)}"
    )


def _plan_deviation(
    driven: NDArray[np.float64], times: NDArray[np.float64], plan: PlanResult
) -> float:
    """``max |p(t) - X(t)|`` over the driven samples within the plan's time span, metres."""
    within = times <= plan.t[-1] + 1e-9
    planned, _ = plan.at(times[within])
    return float(np.max(np.hypot(*(driven[within, :2] - planned[:, :2]).T)))


def run_episode(
    agent: Agent, env: gym.Env, seed: int | None = None, max_steps: int = 100_000
) -> EpisodeRecord:
    """Run one episode of ``agent`` in ``env`` (reset with ``seed``) and record it."""
    started = time.perf_counter()
    observation, info = env.reset(seed=seed)
    unwrapped: Any = env.unwrapped
    reset_started = time.perf_counter()
    agent.reset(env, info)
    reset_time = time.perf_counter() - reset_started
    path = [np.asarray(unwrapped.state, dtype=float)]
    times = [float(unwrapped.time)]
    state = None
    episode_start = np.ones((1,), dtype=bool)
    cost_control = cost_traversability = spline_traversability = total_reward = 0.0
    max_traversability = max_speed_excess = -math.inf
    clips: list[float] = []
    decisions: list[float] = []
    terminated = truncated = False
    steps = 0
    while not (terminated or truncated):
        if steps >= max_steps:
            raise RuntimeError(f"episode did not end within max_steps={max_steps}")
        decided = time.perf_counter()
        action, state = agent.predict(
            observation, state=state, episode_start=episode_start, deterministic=True
        )
        decisions.append(time.perf_counter() - decided)
        episode_start = np.zeros((1,), dtype=bool)
        observation, reward, terminated, truncated, info = env.step(action)
        if info["speed_clipped_time"] > 0.0:
            clips.append(float(info["speed_clip_max"]))
        steps += 1
        total_reward += float(reward)
        cost_control += float(info["cost_control"])
        cost_traversability += float(info["cost_traversability"])
        spline_traversability += float(info["spline_traversability"])
        max_traversability = max(max_traversability, float(info["max_traversability"]))
        max_speed_excess = max(max_speed_excess, float(info["speed_excess"]))
        path.append(np.asarray(unwrapped.state, dtype=float))
        times.append(float(unwrapped.time))
    outcome, reason = _outcome(info, terminated, truncated)
    driven, stamps = np.array(path), np.array(times)
    goal = np.asarray(unwrapped.scenario.goal, dtype=float)
    reference = agent.reference_path
    plan = agent.plan
    plan_deviation = math.nan if plan is None else _plan_deviation(driven, stamps, plan)
    at_tf = min(int(np.searchsorted(stamps, float(unwrapped.final_time) - 1e-9)), len(stamps) - 1)
    env_reference = getattr(unwrapped, "reference", None)
    reference_planning = float(getattr(env_reference, "solve_time_s", 0.0) or 0.0)
    cost = cost_control + cost_traversability
    return EpisodeRecord(
        agent=agent.name,
        scenario=str(unwrapped.scenario.name),
        seed=seed,
        final_time=float(unwrapped.final_time),
        outcome=outcome,
        reason=reason,
        success=outcome == "success",
        nta=outcome == "nta",
        out_of_bounds=outcome == "out_of_bounds",
        timeout=outcome == "timeout",
        steps=steps,
        sim_time_s=float(unwrapped.time),
        cost=cost,
        cost_integral=cost * float(unwrapped.dt),
        period_s=float(unwrapped.dt),
        cost_control=cost_control,
        cost_traversability=cost_traversability,
        cost_on_spline=cost_control + spline_traversability,
        total_reward=total_reward,
        max_traversability=max_traversability,
        max_speed_excess=max_speed_excess,
        final_goal_distance=float(np.hypot(*(driven[-1, :2] - goal[:2]))),
        goal_error_at_tf=float(np.hypot(*(driven[at_tf, :2] - goal[:2]))),
        reset_time_s=reset_time,
        wall_time_s=time.perf_counter() - started,
        plan_deviation=plan_deviation,
        path_length=float(np.sum(np.hypot(*np.diff(driven[:, :2], axis=0).T))),
        decision_time_s=float(np.median(decisions)) if decisions else math.nan,
        compute_time_s=float(np.sum(decisions)) + reset_time + reference_planning,
        reference_planning_s=reference_planning,
        clipped_steps=len(clips) / max(steps, 1),
        max_speed_clip=max(clips, default=0.0),
        mean_speed_clip=float(np.mean(clips)) if clips else 0.0,
        replaced_steps=getattr(agent, "interventions", 0) / max(steps, 1),
        path=driven,
        times=stamps,
        reference_path=None if reference is None else np.array(reference, dtype=float),
    )


def evaluate(
    agent: Agent,
    env: gym.Env,
    episodes: int | None = None,
    seeds: Sequence[int | None] | None = None,
) -> list[EpisodeRecord]:
    """Run ``agent`` for several episodes and return their records.

    Args:
        agent: any :class:`~trav_env.baselines.agents.Agent`.
        env: a TravNav-v1 or TravTrack-v1 env (from ``gym.make``, wrappers allowed).
        episodes: number of episodes; with ``seeds`` it must equal ``len(seeds)``.
        seeds: one ``reset`` seed per episode (default ``0 .. episodes - 1``).
    """
    if seeds is None:
        if episodes is None:
            raise ValueError("give episodes, seeds, or both")
        if episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {episodes!r}")
        seeds = list(range(episodes))
    else:
        seeds = list(seeds)
        if episodes is not None and episodes != len(seeds):
            raise ValueError(f"episodes={episodes} but {len(seeds)} seeds were given")
        if not seeds:
            raise ValueError("seeds must not be empty")
    return [run_episode(agent, env, seed) for seed in seeds]
