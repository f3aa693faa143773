"""Planner-vs-policy scoring on seeded suites: ``trav-env evaluate``'s engine.

Every agent runs the same episodes: episode ``i`` of a suite is the env's ``reset(seed=i)``
on the suite's terrains (:func:`trav_env.suites.suite_episode`), whatever the agent, the
worker or the backend (:mod:`trav_env.training.backends`), so results are paired and reproducible.
An agent is named as on the command line (:func:`parse_agent`): a classical agent of
:mod:`trav_env.baselines.registry` (``scvx``, ``astar-pp``, ``mppi``, ``straight``, ``random``, ...)
or a trained policy ``kind:PATH`` (:mod:`trav_env.training.policies`), scored in the env
configuration it was trained with (its observation settings) under the suite's scenarios;
``safe:AGENT`` (``safe@MARGIN:AGENT``) is any of them behind a
:class:`~trav_env.baselines.safety.SafetyFilter` (labelled ``...+safe``, ``...+safe@MARGIN``
at another margin than the default).

:func:`summarise` gives, per agent (a group of training seeds counts as one agent):
success, NTA, out-of-bounds and timeout rates; over successes the cost (the planner's
objective, ``sum_k u1^2 + u2^2 + T`` over the control periods, and the same integrand
integrated over time beside it), the path length and the time to goal; the cost against
the SCvx expert's on the episodes both solve, as paired statistics with bootstrap
intervals (ratio of means, median per-episode ratio, fraction of episodes cheaper:
:func:`~trav_env.training.metrics.paired_cost_statistics`); the BARN score with each
scenario's optimal time ``OT`` = its shortest traversable path (the geodesic distance
through ``T <= tau1``) at the top speed (:func:`~trav_env.training.metrics.barn_score`);
the compute per episode (median, p95 and max of every decision, re-plan and reset
planning summed); how often and how much the speed limit clipped the commanded speed.
Over the runs of an agent (its training seeds), rliable's protocol: one score per run and
task (its success rate on the suite), the IQM, mean and median across runs with
stratified bootstrap intervals over runs, and the performance profile; with one run,
the summary says so instead (an IQM of one run means nothing).
"""

from __future__ import annotations

import contextlib
import math
import numbers
import os
import re
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from trav_env.baselines import gym_id
from trav_env.baselines.agents import Agent
from trav_env.baselines.registry import AGENTS, make_agent
from trav_env.baselines.safety import DEFAULT_MARGIN, SafetyFilter, safe_suffix
from trav_env.geodesic import geodesic_length
from trav_env.suites import SUITES, suite_episode
from trav_env.training.backends import map_tasks
from trav_env.training.evaluation import EpisodeRecord, run_episode
from trav_env.training.extras import require
from trav_env.training.labels import expand_path, path_label, split_label
from trav_env.training.metrics import (
    aggregate_mean,
    aggregate_median,
    barn_score,
    bootstrap_interval,
    improvement_interval,
    iqm,
    paired_cost_statistics,
    performance_profile,
    probability_of_improvement,
    spread,
)
from trav_env.training.policies import POLICY_KINDS, LoadedPolicy, load_policy
from trav_env.training.shipped import ShippedPolicy, shipped_policies
from trav_env.training.threads import one_torch_thread

__all__ = [
    "AgentSpec",
    "EpisodeResult",
    "EpisodeTask",
    "Workspace",
    "agent_specs",
    "check_env_kwargs",
    "episode_config",
    "evaluate_suite",
    "improvement_table",
    "optimal_time",
    "parse_agent",
    "run_scores",
    "run_task",
    "seed_runs",
    "summarise",
]


@dataclass(frozen=True)
class AgentSpec:
    """An agent of an evaluation.

    Attributes:
        name: its label in tables, files and plots (:mod:`trav_env.training.labels`).
        kind: a registry name, or a policy kind of :data:`~trav_env.training.policies.POLICY_KINDS`.
        path: the policy's path (``None`` for a classical agent).
        group: the label that several training seeds of one policy share, for the aggregate
            over seeds (``name`` itself for one run).
        spec: the agent itself: ``scvx``, or ``kind:PATH`` (a shipped policy's full path),
            after ``safe@MARGIN:`` when filtered.
        filter_margin: the :class:`~trav_env.baselines.safety.SafetyFilter`'s margin the
            agent acts behind (None: no filter).
    """

    name: str
    kind: str
    path: str | None = None
    group: str = ""
    spec: str = ""
    filter_margin: float | None = None

    @property
    def is_policy(self) -> bool:
        return self.path is not None


def parse_agent(text: str) -> AgentSpec:
    """The :class:`AgentSpec` of ``text``: a classical agent (``scvx``), a trained policy
    ``kind:PATH``, a shipped policy's index name, or any of them as ``NAME=AGENT``; labelled
    as :mod:`trav_env.training.labels` says.

    Raises:
        ValueError: naming ``text`` and the known names, for an unknown agent, a bad label,
            or a label that is another agent's name.
    """
    label, agent = split_label(text)
    spec = _unlabelled_agent(agent)
    if label is None or label == spec.name:
        return spec
    if label in AGENTS or label in _shipped_names():
        raise ValueError(f"{text!r}: the label {label!r} is the name of another agent")
    return replace(spec, name=label, group=label)


def _shipped_names() -> list[str]:
    return [policy.name for policy in shipped_policies()]


#: the prefix of a filtered agent, ``safe:AGENT`` or ``safe@MARGIN:AGENT``
SAFE_PREFIX = "safe"


def _unlabelled_agent(text: str) -> AgentSpec:
    kind, sep, path = text.partition(":")
    if sep and kind.partition("@")[0] == SAFE_PREFIX:
        margin = _filter_margin(kind, text)
        if not path:
            raise ValueError(f"{text!r}: give the agent after {kind}:, {kind}:AGENT")
        inner = _unlabelled_agent(path)
        if inner.filter_margin is not None:
            raise ValueError(f"{text!r} is filtered twice: give {SAFE_PREFIX}: once")
        return _filtered(inner, margin)
    if sep:
        if kind not in POLICY_KINDS:
            raise ValueError(
                f"unknown policy kind {kind!r} in {text!r}; policies are "
                f"{', '.join(f'{k}:PATH' for k in POLICY_KINDS)}"
            )
        if not path:
            raise ValueError(f"{text!r}: give the policy's path, {kind}:PATH")
        require("train", f"agent {text!r}")
        label = _policy_label(kind, path)
        return AgentSpec(label, kind, path, label, text)
    if text in AGENTS:
        return AgentSpec(text, text, None, text, text)
    shipped = next((p for p in shipped_policies() if p.name == text), None)
    if shipped is None:
        raise ValueError(
            f"unknown agent {text!r}; agents are {sorted(AGENTS)}, the shipped policies "
            f"{_shipped_names()} and {', '.join(f'{k}:PATH' for k in POLICY_KINDS)}"
        )
    require("train", f"agent {text!r}")
    path = str(shipped.path)
    return AgentSpec(text, shipped.kind, path, text, f"{shipped.kind}:{path}")


def _filter_margin(prefix: str, text: str) -> float:
    """The margin of ``safe`` (:data:`~trav_env.baselines.safety.DEFAULT_MARGIN`) or
    ``safe@MARGIN``; ValueError naming ``text`` for a margin that is not a number in
    ``[0, 1)``."""
    _, at, margin = prefix.partition("@")
    if not at:
        return DEFAULT_MARGIN
    try:
        value = float(margin)
    except ValueError:
        value = math.nan
    if not 0.0 <= value < 1.0:
        raise ValueError(
            f"{text!r}: safe@MARGIN takes a traversability margin in [0, 1) (and below the "
            f"env's tau1), got {margin!r}"
        )
    return value + 0.0  # (-0.0 is 0.0)


def _filtered(spec: AgentSpec, margin: float, suffix: bool = True) -> AgentSpec:
    """``spec`` behind a safety filter of ``margin``, its labels ending in
    :func:`safe_suffix` if ``suffix``."""
    end = safe_suffix(margin) if suffix else ""
    return replace(
        spec,
        name=spec.name + end,
        group=spec.group + end,
        spec=_filter_prefix(margin) + spec.spec,
        filter_margin=margin,
    )


def _filter_prefix(margin: float) -> str:
    """What a filter of ``margin`` puts before its agent's spec: ``safe@MARGIN:``."""
    return f"{SAFE_PREFIX}@{margin!r}:"


def _unfiltered(spec: AgentSpec) -> AgentSpec:
    """The agent behind ``spec``'s filter (``spec`` itself when it has none)."""
    if spec.filter_margin is None:
        return spec
    end = safe_suffix(spec.filter_margin)
    return replace(
        spec,
        name=spec.name.removesuffix(end),
        group=spec.group.removesuffix(end),
        spec=spec.spec.partition(":")[2],
        filter_margin=None,
    )


def _policy_label(kind: str, path: str, parts: int = 1) -> str:
    """A shipped policy's index name, else :func:`~trav_env.training.labels.path_label`."""
    where = expand_path(path)
    if where.exists():
        for policy in shipped_policies():
            if policy.kind == kind and any(os.path.samefile(p, where) for p in _places(policy)):
                return policy.name
    return path_label(kind, where, parts)


def _places(policy: ShippedPolicy) -> list[Path]:
    """The paths that name a shipped policy: its file, and the run folder of a run's zip."""
    folder = policy.path.parent
    is_run = policy.path.suffix == ".zip" and (folder / "run.json").is_file()
    return [policy.path, folder] if is_run else [policy.path]


def _target(spec: AgentSpec) -> str:
    """What ``spec`` scores, whatever it is called: the agent, or the policy's file."""
    prefix = "" if spec.filter_margin is None else _filter_prefix(spec.filter_margin)
    if not spec.is_policy:
        return prefix + spec.kind
    return f"{prefix}{spec.kind}:{os.path.abspath(expand_path(spec.path))}"


def agent_specs(texts: Sequence[str], seeds: int = 1) -> list[AgentSpec]:
    """The agents ``texts`` of one evaluation (:func:`parse_agent`), each with a label of its
    own, with ``seeds`` training seeds of each policy (:func:`seed_runs`).

    Labels of ``kind:PATH`` that coincide take more of their paths.

    Raises:
        ValueError: for a bad agent, an agent given twice without a label for each, a label
            given twice, or seed runs of two policies that overlap.
    """
    parsed = [(split_label(text)[0] is not None, parse_agent(text)) for text in texts]
    seen: dict[str, str] = {}
    for (labelled, spec), text in zip(parsed, texts, strict=True):
        if not labelled and _target(spec) in seen:
            raise ValueError(
                f"{text!r} names the same agent as {seen[_target(spec)]!r}; to score it "
                f"twice, give each a label: a={text} b={text}"
            )
        seen.setdefault(_target(spec), text)
    specs = _distinct_labels(parsed)
    _refuse_repeated([s.name for s in specs], "agents")
    runs = [run for spec in specs for run in seed_runs(spec, seeds)]
    _refuse_repeated([r.name for r in runs], "seed runs")
    return runs


def _distinct_labels(parsed: list[tuple[bool, AgentSpec]]) -> list[AgentSpec]:
    """The specs, the unlabelled policies among them with as much of their paths as tells
    their labels apart."""
    specs = [spec for _, spec in parsed]
    changed, parts = True, 1
    while changed:
        changed, parts = False, parts + 1
        counts = Counter(_unfiltered(s).name for s in specs)
        for k, (labelled, spec) in enumerate(parsed):
            if not labelled and spec.is_policy and counts[_unfiltered(specs[k]).name] > 1:
                label = _policy_label(spec.kind, spec.path, parts)
                label += "" if spec.filter_margin is None else safe_suffix(spec.filter_margin)
                changed = changed or label != specs[k].name
                specs[k] = replace(specs[k], name=label, group=label)
    return specs


def _refuse_repeated(labels: Sequence[str], what: str) -> None:
    repeated = sorted(label for label, n in Counter(labels).items() if n > 1)
    if repeated:
        raise ValueError(
            f"the label(s) {repeated} are given to several {what}; give each agent a label "
            "of its own, NAME=AGENT"
        )


def _is_shipped(spec: AgentSpec) -> bool:
    """Whether ``spec`` is a shipped policy (in :data:`POLICIES_DIR`): one run."""
    from trav_env.training.shipped import POLICIES_DIR

    return expand_path(spec.path).resolve().is_relative_to(POLICIES_DIR.resolve())


def seed_runs(spec: AgentSpec, seeds: int) -> list[AgentSpec]:
    """``seeds`` training seeds of a policy: its run folder's siblings of the same name with
    another run number (``TravNav-v1_1``, ``_2``, ...), in order, labelled by the policy's
    label without its run number plus each run's (``sac:TravNav-v1_2``); a classical agent
    and a shipped policy (one run) once."""
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ValueError(f"seeds must be a positive integer, got {seeds!r}")
    if spec.filter_margin is not None:
        suffix = spec.group.endswith(safe_suffix(spec.filter_margin))  # (not a user's label)
        runs = seed_runs(_unfiltered(spec), seeds)
        return [_filtered(run, spec.filter_margin, suffix) for run in runs]
    if seeds == 1 or not spec.is_policy or _is_shipped(spec):
        return [spec]
    path = expand_path(spec.path)
    match = re.fullmatch(r"(.*)_(\d+)", path.name)
    if not match:
        raise ValueError(f"{spec.path}: --seeds needs a run folder named <env>_<n>")
    runs = sorted(
        (p for p in path.parent.glob(f"{match.group(1)}_*") if re.fullmatch(r".*_\d+", p.name)),
        key=lambda p: int(p.name.rsplit("_", 1)[1]),
    )
    if len(runs) < seeds:
        raise ValueError(f"{spec.path}: --seeds {seeds} but {len(runs)} runs of this config")
    group = re.sub(r"_\d+$", "", spec.name)
    return [
        AgentSpec(
            f"{group}_{run.name.rsplit('_', 1)[1]}",
            spec.kind,
            str(run),
            group,
            f"{spec.kind}:{run}",
        )
        for run in runs[:seeds]
    ]


@dataclass(frozen=True)
class EpisodeTask:
    """One episode to run: the agent, the env and the suite's episode."""

    agent: AgentSpec
    env_id: str
    suite: str
    index: int
    env_kwargs: tuple[tuple[str, Any], ...] = ()


@dataclass
class EpisodeResult:
    """An episode's record and what the scoring adds to it."""

    task: EpisodeTask
    record: EpisodeRecord
    barn: float
    optimal_time_s: float
    seed_group: str = ""

    def row(self) -> dict[str, Any]:
        """The scalars of the episode, for CSV and JSON (``agent`` its label)."""
        row = {
            "agent": self.task.agent.name,
            "group": self.task.agent.group,
            "spec": self.task.agent.spec,
            "suite": self.task.suite,
            "episode": self.task.index,
            **self.record.summary(),
            "barn": self.barn,
            "optimal_time_s": self.optimal_time_s,
        }
        row["agent"] = self.task.agent.name  # the label, not the agent's own name
        return row


class Workspace:
    """A worker's agents and envs, made once per (agent, env configuration)."""

    def __init__(self) -> None:
        self.agents: dict[AgentSpec, tuple[Agent, LoadedPolicy | None]] = {}
        self.envs: dict[tuple[Any, ...], gym.Env] = {}

    def agent(self, spec: AgentSpec) -> tuple[Agent, LoadedPolicy | None]:
        if spec not in self.agents:
            if spec.filter_margin is not None:
                agent, loaded = self.agent(_unfiltered(spec))
                self.agents[spec] = (SafetyFilter(agent, margin=spec.filter_margin), loaded)
            elif spec.is_policy:
                loaded = load_policy(spec.kind, spec.path, name=spec.name)
                self.agents[spec] = (loaded.agent, loaded)
            else:
                self.agents[spec] = (make_agent(spec.kind), None)
        return self.agents[spec]

    def env(self, env_id: str, config: Mapping[str, Any]) -> gym.Env:
        key = (env_id, _hashable(config))
        if key not in self.envs:
            self.envs[key] = gym.make(gym_id(env_id), **config)
        return self.envs[key]


def _hashable(value: Any) -> Any:
    """``value`` with its lists as tuples and its dicts as sorted tuples of items, to key on."""
    if isinstance(value, Mapping):
        return tuple(sorted((k, _hashable(v)) for k, v in value.items()))
    if isinstance(value, list | tuple):
        return tuple(_hashable(v) for v in value)
    return value


def check_env_kwargs(env_kwargs: Mapping[str, Any], suite: str) -> None:
    """ValueError naming the keys of the user's ``env_kwargs`` that ``suite`` sets itself for
    each episode (its scenario, terrain seeds, ...), and any number in them that is not
    finite."""
    overrides, _ = suite_episode(suite, 0)
    taken = [key for key in env_kwargs if key in overrides]
    if taken:
        them = "it" if len(taken) == 1 else "them"
        settings = ", ".join(f"{k}={overrides[k]!r}" for k in taken)
        raise ValueError(
            f"env kwargs {', '.join(taken)}: the suite sets {them} for each episode (suite "
            f"{suite!r}: {settings}); choose the episodes with the suite (--suite)"
        )
    for key, value in env_kwargs.items():
        if not _finite(value):
            raise ValueError(f"env kwargs {key}={value!r}: not a finite number")


def _finite(value: Any) -> bool:
    if isinstance(value, Mapping):
        return all(_finite(v) for v in value.values())
    if isinstance(value, list | tuple):
        return all(_finite(v) for v in value)
    if isinstance(value, numbers.Real) and not isinstance(value, numbers.Integral):
        return math.isfinite(float(value))
    return True


_WORKSPACE: Workspace | None = None


def episode_config(task: EpisodeTask, loaded: LoadedPolicy | None) -> tuple[dict[str, Any], int]:
    """The env configuration of ``task`` (the policy's, the user's, then the suite's) and the
    reset seed."""
    overrides, seed = suite_episode(task.suite, task.index)
    config: dict[str, Any] = {}
    if loaded is not None:
        config.update(loaded.env_kwargs)
    config.update(dict(task.env_kwargs))
    config.update(overrides)
    return config, seed


def run_task(task: EpisodeTask) -> EpisodeResult:
    """Run one episode (in whatever process: agents and envs are made once per process)."""
    global _WORKSPACE
    if _WORKSPACE is None:
        _WORKSPACE = Workspace()
    agent, loaded = _WORKSPACE.agent(task.agent)
    config, seed = episode_config(task, loaded)
    env = _WORKSPACE.env(task.env_id, config)
    if loaded is not None:
        loaded.check_env(env)
    if hasattr(agent, "seed"):
        agent.seed(task.index)  # agents with generators: the same actions wherever it runs
    with one_torch_thread() if loaded is not None else contextlib.nullcontext():
        record = run_episode(agent, env, seed=seed)
    optimal = optimal_time(env)
    barn = barn_score(record.success, record.sim_time_s, optimal)
    return EpisodeResult(task, record, barn, optimal, task.agent.group)


def optimal_time(env: gym.Env) -> float:
    """BARN's optimal time of the env's episode, seconds: the shortest path from the start
    to the goal through traversable ground (``T <= tau1``, on the episode's map) driven at
    the top speed (:func:`~trav_env.geodesic.geodesic_length` / ``max_speed``)."""
    unwrapped: Any = env.unwrapped
    scenario, limits = unwrapped.scenario, unwrapped.limits
    length = geodesic_length(scenario.map, scenario.start, scenario.goal, limits.tau1)
    return max(length, 1e-9) / float(limits.max_speed)


def evaluate_suite(
    agents: Sequence[AgentSpec],
    env_id: str,
    suite: str,
    episodes: int,
    *,
    env_kwargs: Mapping[str, Any] | None = None,
    backend: str = "local",
    workers: int = 1,
    address: str | None = None,
    num_cpus: int | None = None,
    progress: bool = True,
) -> list[EpisodeResult]:
    """Every agent on episodes ``0 .. episodes - 1`` of ``suite``; results in task order
    (agents, then episodes).

    Raises:
        ValueError: for an unknown suite, a bad episode count, ``env_kwargs`` that the suite
            sets (:func:`check_env_kwargs`) or that the env refuses, an agent or policy that
            cannot be made, two agents of one label (checked here, before any episode).
    """
    if suite not in SUITES:
        raise ValueError(f"unknown suite {suite!r}; suites are {list(SUITES)}")
    _refuse_repeated([spec.name for spec in agents], "agents")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    suite_episode(suite, episodes - 1)  # the suite has that many episodes
    check_env_kwargs(env_kwargs or {}, suite)
    kwargs = tuple(sorted((env_kwargs or {}).items()))
    # bad agents and models fail here, before any episode runs
    probe = Workspace()
    for spec in agents:
        _, loaded = probe.agent(spec)
        config, _ = episode_config(EpisodeTask(spec, env_id, suite, 0, kwargs), loaded)
        env = probe.env(env_id, config)
        tau1 = float(env.unwrapped.limits.tau1)
        if spec.filter_margin is not None and not spec.filter_margin < tau1:
            raise ValueError(
                f"{spec.spec!r}: the safety margin {spec.filter_margin!r} is not below "
                f"tau1 = {tau1} of {env_id}"
            )
        if loaded is not None:
            if loaded.env_id is not None and loaded.env_id != env_id:
                raise ValueError(f"{spec.path}: a policy of {loaded.env_id}, evaluated on {env_id}")
            loaded.check_env(env)
    tasks = [
        EpisodeTask(spec, env_id, suite, i, kwargs) for spec in agents for i in range(episodes)
    ]
    return map_tasks(
        run_task,
        tasks,
        backend=backend,
        workers=workers,
        address=address,
        num_cpus=num_cpus,
        progress=progress,
    )


#: thresholds of the performance profiles of success (fractions of episodes)
PROFILE_TAUS = tuple(np.round(np.linspace(0.5, 1.0, 11), 3))
#: bootstrap replications of the intervals (rliable's default)
BOOTSTRAP_REPS = 2000


@dataclass
class AgentSummary:
    """What :func:`summarise` says of one agent (or one group of training seeds).

    Attributes:
        agent: the label.
        episodes: episodes per run.
        runs: training seeds (1 for a classical agent).
        rates: success, nta, out_of_bounds and timeout, over every run's episodes.
        cost: mean over successes of the cost summed over periods (the planner's objective).
        cost_integral: the same, integrated over time (``cost * dt``).
        path_length: mean over successes, metres. time_to_goal_s: mean, seconds.
        barn: mean BARN score over the episodes.
        vs_expert: the paired cost statistics against the expert on the episodes both
            solve: ``{"episodes": n, "ratio_of_means": [value, low, high],
            "median_ratio": [...], "fraction_cheaper": [...]}`` (95 % intervals), or
            ``{"episodes": 0}`` without a common success.
        compute_s: ``[median, p95, max]`` of the compute per episode, seconds.
        decision_time_s: median wall time of one decision, seconds.
        clipped_steps, max_speed_clip, max_speed_excess: the speed limit's clipping.
        replaced_steps: the mean over episodes of the share of steps whose action a safety
            filter replaced.
        over_runs: rliable's protocol over runs: for ``success`` and ``barn``, the score of
            each run, and ``iqm``, ``mean`` and ``median`` as ``[value, low, high]``;
            ``success_profile``: the fraction of runs above each of ``profile_taus`` with
            its interval. With one run: ``{"runs": 1, "note": ...}``.
    """

    agent: str
    episodes: int
    runs: int
    rates: dict[str, float]
    cost: float
    cost_integral: float
    path_length: float
    time_to_goal_s: float
    barn: float
    vs_expert: dict[str, Any]
    compute_s: list[float]
    decision_time_s: float
    clipped_steps: float
    max_speed_clip: float
    max_speed_excess: float
    replaced_steps: float = 0.0
    over_runs: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)

    def ratio_of_means(self) -> float:
        """The cost's ratio of means against the expert (NaN without a common success)."""
        return self.vs_expert["ratio_of_means"][0] if self.vs_expert["episodes"] else math.nan


def _nanmean(values: Sequence[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return float(np.mean(finite)) if finite else math.nan


def _with_interval(value: float, interval: tuple[float, float]) -> list[float]:
    return [float(value), float(interval[0]), float(interval[1])]


def _vs_expert(members: Sequence[EpisodeResult], expert: Mapping[int, EpisodeRecord]) -> dict:
    """Paired cost statistics on the episodes both solve (pooled over runs)."""
    pairs = [
        (m.record.cost, expert[m.task.index].cost)
        for m in members
        if m.record.success and m.task.index in expert
    ]
    if not pairs:
        return {"episodes": 0}
    costs, reference = np.array(pairs).T
    stats = paired_cost_statistics(costs, reference, reps=BOOTSTRAP_REPS)
    return {"episodes": len(pairs), **{name: list(v) for name, v in stats.items()}}


def run_scores(members: Sequence[EpisodeResult]) -> dict[str, NDArray[np.float64]]:
    """The score matrices ``(runs, 1)`` of rliable's protocol: each run's success rate and
    mean BARN score on the suite (the one task), runs in order of appearance."""
    runs: dict[str, list[EpisodeResult]] = {}
    for m in members:
        runs.setdefault(m.task.agent.name, []).append(m)
    return {
        "success": np.array([[np.mean([r.record.success for r in rs])] for rs in runs.values()]),
        "barn": np.array([[np.mean([r.barn for r in rs])] for rs in runs.values()]),
    }


def _over_runs(scores: Mapping[str, NDArray[np.float64]]) -> dict[str, Any]:
    runs = len(scores["success"])
    if runs < 2:
        return {"runs": 1, "note": "one run: no IQM or interval over runs"}
    out: dict[str, Any] = {"runs": runs}
    for name, matrix in scores.items():
        out[name] = {
            "runs": matrix[:, 0].tolist(),
            **{
                stat: _with_interval(function(matrix), bootstrap_interval(matrix, function))
                for stat, function in (
                    ("iqm", iqm),
                    ("mean", aggregate_mean),
                    ("median", aggregate_median),
                )
            },
        }
    matrix = scores["success"]
    out["profile_taus"] = list(PROFILE_TAUS)
    out["success_profile"] = [
        _with_interval(
            performance_profile(matrix, [tau])[0],
            bootstrap_interval(matrix, lambda m, t=tau: float(np.mean(m > t))),
        )
        for tau in PROFILE_TAUS
    ]
    return out


def summarise(results: Sequence[EpisodeResult], reference: str = "scvx") -> list[AgentSummary]:
    """Per agent group (module doc), in the order the agents first appear; costs against
    the first group of the agent kind ``reference`` (whatever its label) with no safety
    filter."""
    groups: dict[str, list[EpisodeResult]] = {}
    for result in results:
        groups.setdefault(result.task.agent.group, []).append(result)
    expert_group = next(
        (
            g
            for g, ms in groups.items()
            if ms[0].task.agent.kind == reference and ms[0].task.agent.filter_margin is None
        ),
        "",
    )
    expert = {r.task.index: r.record for r in groups.get(expert_group, []) if r.record.success}
    summaries = []
    for group, members in groups.items():
        records = [m.record for m in members]
        successes = [r for r in records if r.success]
        rates = {
            outcome: float(np.mean([r.outcome == outcome for r in records]))
            for outcome in ("success", "nta", "out_of_bounds", "timeout")
        }
        scores = run_scores(members)
        runs = len(scores["success"])
        summaries.append(
            AgentSummary(
                agent=group,
                episodes=len(records) // runs,
                runs=runs,
                rates=rates,
                cost=_nanmean([r.cost for r in successes]),
                cost_integral=_nanmean([r.cost_integral for r in successes]),
                path_length=_nanmean([r.path_length for r in successes]),
                time_to_goal_s=_nanmean([r.sim_time_s for r in successes]),
                barn=float(np.mean([m.barn for m in members])),
                vs_expert=_vs_expert(members, expert),
                compute_s=list(spread([r.compute_time_s for r in records])),
                decision_time_s=float(np.median([r.decision_time_s for r in records])),
                clipped_steps=float(np.mean([r.clipped_steps for r in records])),
                max_speed_clip=max((r.max_speed_clip for r in records), default=0.0),
                max_speed_excess=max(r.max_speed_excess for r in records),
                replaced_steps=float(np.mean([r.replaced_steps for r in records])),
                over_runs=_over_runs(scores),
            )
        )
    return summaries


def improvement_table(results: Sequence[EpisodeResult]) -> dict[str, list[float]]:
    """rliable's probability of improvement on success between every ordered pair of agents
    of which one has several runs: ``{"A > B": [P, low, high]}`` (95 % interval)."""
    groups: dict[str, list[EpisodeResult]] = {}
    for result in results:
        groups.setdefault(result.task.agent.group, []).append(result)
    scores = {g: run_scores(ms)["success"] for g, ms in groups.items()}
    table = {}
    for a, x in scores.items():
        for b, y in scores.items():
            if a != b and max(len(x), len(y)) > 1:
                table[f"{a} > {b}"] = _with_interval(
                    probability_of_improvement(x, y),
                    improvement_interval(x, y, reps=BOOTSTRAP_REPS),
                )
    return table
