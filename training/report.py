"""The evaluation's outputs: a terminal table, a markdown table, CSV, JSON and plots.

Every file is written atomically (:func:`trav_env.fileio.atomic_write`); the plots are
the driven paths of every agent on the first few episodes, the success rate and cost per
agent with their intervals, and the learning curves of the policies that came
from ``trav-env train`` runs (their ``evaluations.npz``). Agents are shown by their labels
(:mod:`trav_env.training.labels`); the CSV and JSON also give each agent's full ``spec``.
The JSON is strict (RFC 8259): a number that is not finite (the cost of an agent with no
success) is ``null``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from trav_env.envs.config import TRAVNAV_SCHEMA
from trav_env.fileio import atomic_write
from trav_env.plotting import map_axes, map_legend, new_axes, save_figure
from trav_env.suites import suite_episode
from trav_env.training.labels import expand_path
from trav_env.training.scoring import AgentSpec, AgentSummary, EpisodeResult, improvement_table

__all__ = [
    "COLUMNS",
    "agent_records",
    "markdown_table",
    "strict_json",
    "summary_json",
    "terminal_table",
    "write_outputs",
]

#: (header, summary field, format) of the tables. ``rate:X`` is a rate, ``vs:X`` a paired
#: cost statistic against the expert (value and 95 % interval), ``compute:i`` the median,
#: p95 and max of the compute per episode.
COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("success", "rate:success", "{:.1%}"),
    ("nta", "rate:nta", "{:.1%}"),
    ("out", "rate:out_of_bounds", "{:.1%}"),
    ("timeout", "rate:timeout", "{:.1%}"),
    ("cost (sum)", "cost", "{:.1f}"),
    ("cost (integral)", "cost_integral", "{:.1f}"),
    ("cost / expert: ratio of means", "vs:ratio_of_means", "{:.3f}"),
    ("median ratio", "vs:median_ratio", "{:.3f}"),
    ("cheaper", "vs:fraction_cheaper", "{:.0%}"),
    ("path [m]", "path_length", "{:.2f}"),
    ("time to goal [s]", "time_to_goal_s", "{:.2f}"),
    ("BARN", "barn", "{:.3f}"),
    ("clipped steps", "clipped_steps", "{:.1%}"),
    ("compute/episode [ms] median", "compute:0", "ms"),
    ("p95", "compute:1", "ms"),
    ("max", "compute:2", "ms"),
)
#: what the table's columns mean, printed under it
LEGEND = (
    "cost (sum): the planner's objective, sum over control periods of u1^2 + u2^2 + T, mean "
    "over successes; cost (integral): the same integrand integrated over time (sum x dt). "
    "cost / expert: on the episodes both solve, paired, with 95 % bootstrap intervals. "
    "BARN: success x OT / clip(time, 2 OT, 8 OT), OT = shortest traversable path / top speed. "
    "compute: decisions, re-plans and reset planning summed per episode."
)


def _value(summary: AgentSummary, key: str) -> Any:
    if key.startswith("rate:"):
        return summary.rates[key[5:]]
    if key.startswith("vs:"):
        stat = summary.vs_expert.get(key[3:])
        return None if stat is None else stat
    if key.startswith("compute:"):
        return summary.compute_s[int(key[8:])]
    return getattr(summary, key)


def _cell(summary: AgentSummary, key: str, fmt: str) -> str:
    value = _value(summary, key)
    if isinstance(value, list):  # [value, low, high]
        point, low, high = (fmt.format(v) for v in value)
        return f"{point} [{low}, {high}]"
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if fmt == "ms":
        return f"{1e3 * value:.3g}"
    return fmt.format(value)


def _runs_note(summary: AgentSummary) -> str:
    """rliable's aggregate over runs, or why there is none."""
    over = summary.over_runs
    if over.get("runs", 1) < 2:
        return ""
    success = over["success"]
    runs = ", ".join(f"{v:.1%}" for v in success["runs"])
    (iqm_value, low, high), (mean, m_low, m_high) = success["iqm"], success["mean"]
    return (
        f" ({over['runs']} runs: success {runs}; IQM {iqm_value:.1%} [{low:.1%}, {high:.1%}], "
        f"mean {mean:.1%} [{m_low:.1%}, {m_high:.1%}] over runs)"
    )


def terminal_table(summaries: Sequence[AgentSummary]) -> str:
    """The summary as aligned plain text."""
    headers = ["agent", *(h for h, _, _ in COLUMNS)]
    rows = [[s.agent, *(_cell(s, key, fmt) for _, key, fmt in COLUMNS)] for s in summaries]
    widths = [max(len(str(r[k])) for r in [headers, *rows]) for k in range(len(headers))]
    lines = [
        "  ".join(
            str(c).rjust(w) if k else str(c).ljust(w)
            for k, (c, w) in enumerate(zip(row, widths, strict=True))
        )
        for row in [headers, *rows]
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    notes = [f"{s.agent}{_runs_note(s)}" for s in summaries if _runs_note(s)]
    return "\n".join([*lines, *notes, LEGEND])


def markdown_table(summaries: Sequence[AgentSummary]) -> str:
    """The summary as a markdown table."""
    headers = ["agent", *(h for h, _, _ in COLUMNS)]
    lines = [
        "| " + " | ".join(headers) + " |",
        "| " + " | ".join("---" for _ in headers) + " |",
    ]
    for s in summaries:
        lines.append(
            "| "
            + " | ".join([s.agent + _runs_note(s), *(_cell(s, k, f) for _, k, f in COLUMNS)])
            + " |"
        )
    return "\n".join(lines) + "\n\n" + LEGEND + "\n"


def _write_text(path: Path, text: str) -> None:
    data = text.encode()
    atomic_write(path, lambda handle: handle.write(data))


def _csv(results: Sequence[EpisodeResult]) -> str:
    rows = [r.row() for r in results]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def summary_json(
    summaries: Sequence[AgentSummary], results: Sequence[EpisodeResult], meta: dict[str, Any]
) -> dict[str, Any]:
    """The JSON document: the settings, each agent's summary (with the ``specs`` of its
    runs) and every episode's scalars."""
    specs: dict[str, list[str]] = {}
    for result in results:
        runs = specs.setdefault(result.task.agent.group, [])
        if result.task.agent.spec not in runs:
            runs.append(result.task.agent.spec)
    return {
        **meta,
        "summary": [{**s.as_dict(), "specs": specs.get(s.agent, [])} for s in summaries],
        "probability_of_improvement": improvement_table(results),
        "episodes": [r.row() for r in results],
    }


def agent_records(specs: Sequence[AgentSpec]) -> list[dict[str, str]]:
    """The label and full spec of each agent (of each run, with several seeds), for the
    JSON's settings."""
    return [{"label": spec.name, "spec": spec.spec} for spec in specs]


def strict_json(document: Any) -> str:
    """``document`` as strict JSON (RFC 8259): NaN and infinities as ``null``, numpy
    scalars and arrays as numbers and lists, anything else that JSON lacks (paths) as its
    string."""
    return json.dumps(_jsonable(document), indent=1, allow_nan=False)


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray | np.generic):
        return _jsonable(value.tolist())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, bool | int | str):
        return value
    return str(value)


def write_outputs(
    out: Path,
    summaries: Sequence[AgentSummary],
    results: Sequence[EpisodeResult],
    meta: dict[str, Any],
    plots: bool = True,
) -> list[Path]:
    """Write ``summary.md``, ``episodes.csv``, ``results.json`` and the plots into ``out``;
    the paths written."""
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "summary.md", out / "episodes.csv", out / "results.json"]
    _write_text(written[0], markdown_table(summaries))
    _write_text(written[1], _csv(results))
    _write_text(written[2], strict_json(summary_json(summaries, results, meta)))
    if plots:
        written += _plots(out, summaries, results)
    return written


def _plots(
    out: Path, summaries: Sequence[AgentSummary], results: Sequence[EpisodeResult]
) -> list[Path]:
    return [
        _score_plot(out, summaries, results),
        *_path_plots(out, results),
        *_learning_curves(out, results),
    ]


def _score_plot(
    out: Path, summaries: Sequence[AgentSummary], results: Sequence[EpisodeResult]
) -> Path:
    """Success rate and cost per agent with their intervals: horizontal bars, one row
    per agent (first on top), the figure as tall as the agents need."""
    names = [s.agent for s in summaries]
    rows = np.arange(len(names))
    fig = Figure(figsize=(9.0, max(2.0, 1.0 + 0.3 * len(names))), layout="constrained")
    left, right = fig.subplots(1, 2, sharey=True)
    rates = [s.rates["success"] for s in summaries]
    left.barh(rows, rates, xerr=_success_errors(summaries), color="tab:green", capsize=3)
    left.set_yticks(rows, names, fontsize=8)
    left.invert_yaxis()
    left.set_xlim(0, 1.05)
    left.set_title("success rate (95 % interval)", fontsize=9)
    costs, cost_errors = _cost_bars(summaries, results)
    right.barh(rows, np.nan_to_num(costs), xerr=cost_errors, color="tab:blue", capsize=3)
    for row in rows[np.isnan(costs)]:
        right.text(0.0, row, " no success", va="center", fontsize=7, color="0.4")
    right.set_title("cost (sum over periods) over successes (95 % interval)", fontsize=9)
    target = out / "scores.png"
    save_figure(fig, target)
    return target


def _success_errors(summaries: Sequence[AgentSummary]) -> NDArray[np.float64]:
    """``(2, agents)`` lower and upper error bars of the success rates: the interval of the
    mean over runs (stratified bootstrap) with several runs, else the normal approximation of
    the binomial one (within [0, 1])."""
    errors = []
    for s in summaries:
        rate = s.rates["success"]
        if s.over_runs.get("runs", 1) > 1:
            _, low, high = s.over_runs["success"]["mean"]
            errors.append((max(rate - low, 0.0), max(high - rate, 0.0)))
        else:
            half = 1.96 * math.sqrt(max(rate * (1 - rate), 1e-12) / max(s.episodes, 1))
            errors.append((min(half, rate), min(half, 1.0 - rate)))
    return np.array(errors).T


def _cost_bars(
    summaries: Sequence[AgentSummary], results: Sequence[EpisodeResult]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Mean cost (sum over periods) over each agent's successes (NaN without one) and its 95 % half
    interval."""
    costs, errors = [], []
    for s in summaries:
        values = [
            r.record.cost for r in results if r.task.agent.group == s.agent and r.record.success
        ]
        costs.append(np.mean(values) if values else np.nan)
        errors.append(1.96 * np.std(values) / math.sqrt(len(values)) if len(values) > 1 else 0.0)
    return np.array(costs, dtype=float), np.array(errors, dtype=float)


def _path_plots(out: Path, results: Sequence[EpisodeResult], episodes: int = 4) -> list[Path]:
    written = []
    indices = sorted({r.task.index for r in results})[:episodes]
    for index in indices:
        chosen = [r for r in results if r.task.index == index]
        task = chosen[0].task
        overrides, seed = suite_episode(task.suite, index)
        # the episode's scenario, as TravNav draws it (TravTrack's are the same)
        config = {k: v for k, v in dict(task.env_kwargs).items() if k in TRAVNAV_SCHEMA.options}
        env = gym.make("trav_env:TravNav-v1", **{**config, **overrides}).unwrapped
        env.reset(seed=seed)
        scenario = env.scenario
        fig, ax = map_axes(
            scenario.map,
            env.limits.tau1,
            scenario.start,
            scenario.goal,
            title=f"{task.suite} episode {index}",
            figsize=(6.4, 5.6),
        )
        for result in chosen:
            path = result.record.path
            ax.plot(
                path[:, 0],
                path[:, 1],
                lw=1.6,
                label=f"{result.task.agent.name}: {result.record.outcome}",
            )
        map_legend(ax, env.limits.tau1, fontsize=6)
        target = out / f"paths_{task.suite}_{index}.png"
        save_figure(fig, target)
        written.append(target)
        env.close()
    return written


def _learning_curves(out: Path, results: Sequence[EpisodeResult]) -> list[Path]:
    curves = {}
    for result in results:
        spec = result.task.agent
        if spec.is_policy and spec.name not in curves:
            folder = expand_path(spec.path)
            folder = folder if folder.is_dir() else folder.parent
            log = folder / "evaluations.npz"
            if log.is_file():
                with np.load(log) as data:
                    steps = np.asarray(data["timesteps"])
                    key = "successes" if "successes" in data.files else "results"
                    values = np.asarray(data[key], dtype=float).mean(axis=1)
                curves[spec.name] = (steps, values, key)
    if not curves:
        return []
    fig, ax = new_axes(figsize=(6.4, 3.8))
    for name, (steps, values, key) in curves.items():
        ax.plot(
            steps,
            values,
            marker=".",
            label=f"{name} ({'success' if key == 'successes' else 'return'})",
        )
    ax.set_xlabel("training steps")
    ax.set_ylabel("validation success rate")
    ax.legend(fontsize=6)
    target = out / "learning_curves.png"
    save_figure(fig, target)
    return [target]
