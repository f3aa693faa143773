"""The evaluation's outputs: a terminal table, a markdown table, CSV, JSON and plots.

Every file is written atomically (:func:`trav_env.fileio.atomic_write`); the plots are
the driven paths of every agent on the first few episodes, the success rate and paper
cost per agent with their intervals, and the learning curves of the policies that came
from ``trav-env train`` runs (their ``evaluations.npz``).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from matplotlib.figure import Figure

from trav_env.envs.config import TRAVNAV_SCHEMA
from trav_env.fileio import atomic_write
from trav_env.plotting import map_axes, map_legend, new_axes, save_figure
from trav_env.suites import suite_episode
from trav_env.training.scoring import AgentSummary, EpisodeResult

__all__ = ["COLUMNS", "markdown_table", "terminal_table", "write_outputs"]

#: (header, summary field or rate, format) of the tables.
COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("success", "rate:success", "{:.1%}"),
    ("nta", "rate:nta", "{:.1%}"),
    ("out", "rate:out_of_bounds", "{:.1%}"),
    ("timeout", "rate:timeout", "{:.1%}"),
    ("paper cost", "cost", "{:.1f}"),
    ("cost / scvx", "cost_vs_scvx", "{:.3f}"),
    ("path [m]", "path_length", "{:.2f}"),
    ("time to goal [s]", "time_to_goal_s", "{:.2f}"),
    ("BARN", "barn", "{:.3f}"),
    ("clipped steps", "clipped_steps", "{:.1%}"),
    ("max clip [m/s]", "max_speed_clip", "{:.2f}"),
    ("decision [ms]", "decision_time_s", "ms"),
    ("planning [ms]", "planning_time_s", "ms"),
)


def _cell(summary: AgentSummary, key: str, fmt: str) -> str:
    value = summary.rates[key[5:]] if key.startswith("rate:") else getattr(summary, key)
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if fmt == "ms":
        return f"{1e3 * value:.3g}"
    return fmt.format(value)


def _seed_note(summary: AgentSummary) -> str:
    if not summary.over_seeds:
        return ""
    success = summary.over_seeds["success"]
    low, high = success["iqm_ci95"]
    return (
        f" ({summary.seeds} seeds: success {success['mean']:.1%} +- {success['std']:.1%}, "
        f"IQM {success['iqm']:.1%} [{low:.1%}, {high:.1%}])"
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
    notes = [f"{s.agent}{_seed_note(s)}" for s in summaries if s.over_seeds]
    return "\n".join(lines + notes)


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
            + " | ".join([s.agent + _seed_note(s), *(_cell(s, k, f) for _, k, f in COLUMNS)])
            + " |"
        )
    return "\n".join(lines) + "\n"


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
    """The JSON document: the settings, each agent's summary and every episode's scalars."""
    return {
        **meta,
        "summary": [s.as_dict() for s in summaries],
        "episodes": [r.row() for r in results],
    }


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
    _write_text(
        written[2], json.dumps(summary_json(summaries, results, meta), indent=1, default=_json)
    )
    if plots:
        written += _plots(out, summaries, results)
    return written


def _json(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def _plots(
    out: Path, summaries: Sequence[AgentSummary], results: Sequence[EpisodeResult]
) -> list[Path]:
    written = []
    # success rate and paper cost per agent, with their intervals
    fig = Figure(figsize=(9.0, 3.6))
    left, right = fig.subplots(1, 2)
    names = [s.agent for s in summaries]
    rates = [s.rates["success"] for s in summaries]
    errors = []
    for s in summaries:
        if s.over_seeds:
            low, high = s.over_seeds["success"]["iqm_ci95"]
            errors.append((max(s.rates["success"] - low, 0.0), max(high - s.rates["success"], 0.0)))
        else:
            n = max(s.episodes, 1)
            half = 1.96 * math.sqrt(max(s.rates["success"] * (1 - s.rates["success"]), 1e-12) / n)
            errors.append((half, half))
    left.bar(range(len(names)), rates, yerr=np.array(errors).T, color="tab:green", capsize=3)
    left.set_xticks(range(len(names)), names, rotation=30, ha="right", fontsize=7)
    left.set_ylim(0, 1.05)
    left.set_title("success rate (95 % interval)", fontsize=9)
    costs, cost_errors = [], []
    for s in summaries:
        values = [
            r.record.cost for r in results if r.task.agent.group == s.agent and r.record.success
        ]
        costs.append(np.mean(values) if values else np.nan)
        cost_errors.append(
            1.96 * np.std(values) / math.sqrt(len(values)) if len(values) > 1 else 0.0
        )
    right.bar(range(len(names)), costs, yerr=cost_errors, color="tab:blue", capsize=3)
    right.set_xticks(range(len(names)), names, rotation=30, ha="right", fontsize=7)
    right.set_title("paper cost over successes (95 % interval)", fontsize=9)
    fig.tight_layout()
    save_figure(fig, out / "scores.png")
    written.append(out / "scores.png")
    written += _path_plots(out, results)
    written += _learning_curves(out, results)
    return written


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
            folder = Path(spec.path)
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
