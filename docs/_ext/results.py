"""Tables of the results pages, from the files of ``docs/results`` (``results-table``).

Each file is ``{"command", "remake", "produced", "trav_env_version", "result"}``
(``docs/scripts/record.py`` writes it from a command's JSON output) or, for tables
whose commands train policies for hours, ``{"produced": "converted", "commands",
"columns", "rows"}`` (and an optional ``note``). A renderer here takes the file's
content and returns ``(header, rows, notes)``: notes are MyST lines printed under the
table.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
Table = tuple[list[str], list[list[Any]], list[str]]

#: Readable names of the classical agents of ``trav-env evaluate``.
AGENT_LABELS = {
    "scvx": "SCvx expert (TVLQR tracking)",
    "scvx-mpc": "SCvx, re-planning",
    "scvx-openloop": "SCvx plan, open loop",
    "astar-pp": "A* + pure pursuit",
    "mppi": "MPPI",
    "straight": "straight to goal",
    "random": "random",
}


def shell_lines(command: str, width: int = 88) -> list[str]:
    """A long command line wrapped at spaces with ``\\`` continuations."""
    lines, line = [], ""
    for word in command.split(" "):
        if line and len(line) + 1 + len(word) > width - 2:
            lines.append(line + " \\")
            line = "    " + word
        else:
            line = f"{line} {word}" if line else word
    return [*lines, line]


def provenance(record: dict[str, Any], path: Path) -> list[str]:
    """Where a table's data come from, and how to remake them (MyST lines)."""
    if record.get("produced") == "converted":
        lines = [
            f"Data: `{path}`, the summary of training runs too long for the docs build to "
            "repeat (tens of minutes to hours each), made by:",
            "",
            "```sh",
            *record["commands"],
            "```",
        ]
        if record.get("note"):
            lines += ["", record["note"]]
        return lines
    return [
        f"Data: `{path}`, the output of this command (trav-env {record['trav_env_version']}):",
        "",
        "```sh",
        *shell_lines(record["command"]),
        "```",
        "",
        "Remake the file with",
        "",
        "```sh",
        *shell_lines(record["remake"]),
        "```",
    ]


def _pct(x: float | None, digits: int = 1) -> str:
    return "-" if x is None else f"{100 * x:.{digits}f} %"


def _num(x: float | None, fmt: str = ".1f") -> str:
    return "-" if x is None else format(x, fmt)


def _shipped_names() -> dict[str, str]:
    """``kind:path`` of each shipped policy (as ``trav-env evaluate`` names it) -> name."""
    folder = ROOT / "training" / "reference_policies"
    names = {}
    for entry in json.loads((folder / "index.json").read_text()):
        path = f"training/reference_policies/{entry['path']}"
        names[f"{entry['kind']}:{path}"] = f"`{entry['name']}`"
        names[entry["name"]] = f"`{entry['name']}`"
    return names


def agent_label(agent: str) -> str:
    """The short name of an agent of an evaluation: a classical agent's, a shipped
    policy's index name, or the agent string as given."""
    return AGENT_LABELS.get(agent) or _shipped_names().get(agent) or f"`{agent}`"


def _interval(stat: list[float] | None, fmt: str = ".3f") -> str:
    """``[value, low, high]`` as ``value [low, high]``."""
    if not stat:
        return "-"
    value, low, high = stat
    return f"{value:{fmt}} [{low:{fmt}}, {high:{fmt}}]"


def _failures(rates: dict[str, float], digits: int = 1) -> list[str]:
    """The NTA, out-of-bounds and timeout rates of an agent's ``rates``, as cells."""
    return [_pct(rates[k], digits) for k in ("nta", "out_of_bounds", "timeout")]


def _ms(x: float | None) -> str:
    return "-" if x is None else f"{1e3 * x:.3g}"


def _evaluation(record: dict[str, Any], relative: bool) -> Table:
    header = [
        "agent",
        "success",
        "NTA",
        "out",
        "timeout",
        "cost (sum)",
        "cost (integral)",
        "cost / expert: ratio of means",
        "median ratio",
        "cheaper",
        "time to goal [s]",
        "BARN",
        "compute per episode [ms]: median, p95, max",
        "decision [ms]",
    ]
    rows = []
    for s in record["result"]["summary"]:
        r, paired = s["rates"], s.get("vs_expert", {})
        cheaper = paired.get("fraction_cheaper")
        rows.append(
            [
                agent_label(s["agent"]),
                _pct(r["success"]),
                *_failures(r),
                _num(s.get("cost")),
                _num(s.get("cost_integral")),
                _interval(paired.get("ratio_of_means")),
                _interval(paired.get("median_ratio")),
                "-" if not cheaper else f"{cheaper[0]:.0%} [{cheaper[1]:.0%}, {cheaper[2]:.0%}]",
                _num(s.get("time_to_goal_s"), ".2f"),
                _num(s.get("barn"), ".3f"),
                ", ".join(_ms(v) for v in s["compute_s"]),
                _ms(s.get("decision_time_s")),
            ]
        )
    result = record["result"]
    notes = [
        "",
        f"{result['env']}, suite `{result['suite']}`, {len(result.get('agents', []))} agents "
        f"on the same episodes; env config {result.get('env_kwargs') or 'the defaults'}. "
        "Cost (sum): the planner's objective, the sum over control periods of "
        "u1² + u2² + T, mean over successes; cost (integral): the same integrand integrated "
        "over time. Cost / expert: paired, on the episodes both solve, with 95 % bootstrap "
        "intervals. BARN: success x OT / clip(time, 2 OT, 8 OT), OT = the scenario's "
        "shortest traversable path at the top speed. Compute: every decision, re-plan and "
        "reset planning of an episode summed. One run per agent: no IQM over runs.",
    ]
    return header, rows, notes


def travnav_test200(record: dict[str, Any]) -> Table:
    """``trav-env evaluate`` of every agent and shipped policy on 200 ``test`` episodes."""
    return _evaluation(record, relative=True)


def imitation_val200(record: dict[str, Any]) -> Table:
    """The planner's clone and PPO started from it on 200 ``val`` episodes."""
    return _evaluation(record, relative=True)


def dem_test_classical(record: dict[str, Any]) -> Table:
    """The classical agents zero-shot on 200 ``dem-test`` episodes."""
    return _evaluation(record, relative=True)


def dem_test_policies(record: dict[str, Any]) -> Table:
    """The shipped policies (trained on Perlin terrains only) on 200 ``dem-test`` episodes."""
    return _evaluation(record, relative=True)


def transfer_gap(record: dict[str, Any]) -> Table:
    """Each shipped policy's success on Perlin ``test`` (``travnav_test200.json``) against
    ``dem-test`` (this record), the gap with a 95 % interval (normal approximation of the
    difference of two independent proportions)."""
    perlin_record = json.loads((ROOT / "docs" / "results" / "travnav_test200.json").read_text())
    perlin = {s["agent"]: s for s in perlin_record["result"]["summary"]}
    header = ["agent", "Perlin test", "dem-test", "gap (dem - Perlin), 95 % interval"]
    rows = []
    for s in record["result"]["summary"]:
        if s["agent"] not in perlin:
            continue
        p, n = perlin[s["agent"]]["rates"]["success"], perlin[s["agent"]]["episodes"]
        q, m = s["rates"]["success"], s["episodes"]
        gap = q - p
        half = 1.96 * (p * (1 - p) / n + q * (1 - q) / m) ** 0.5
        rows.append(
            [
                agent_label(s["agent"]),
                _pct(p),
                _pct(q),
                f"{100 * gap:+.1f} points [{100 * (gap - half):+.1f}, {100 * (gap + half):+.1f}]",
            ]
        )
    return (
        header,
        rows,
        [
            "",
            "Success rates, 200 episodes each; only `sac-mix-travnav` trained on DEM terrain "
            "(`dem-train`), the others on Perlin terrain alone.",
        ],
    )


def travtrack_test200(record: dict[str, Any]) -> Table:
    """The tracking policy against SCvx's open-loop replay and TVLQR tracking."""
    return _evaluation(record, relative=True)


def headline(record: dict[str, Any]) -> Table:
    """The README's table: the outcome rates and the cost ratio of each agent."""
    header = [
        "agent",
        "success",
        "NTA",
        "out of bounds",
        "timeout",
        "cost / expert (ratio of means)",
        "median ratio",
        "BARN",
    ]
    rows = []
    for s in record["result"]["summary"]:
        r, paired = s["rates"], s.get("vs_expert", {})
        rows.append(
            [
                agent_label(s["agent"]),
                _pct(r["success"]),
                *_failures(r),
                _interval(paired.get("ratio_of_means")),
                _interval(paired.get("median_ratio")),
                _num(s.get("barn"), ".3f"),
            ]
        )
    return header, rows, []


def seed_study(record: dict[str, Any], replaced: bool = False) -> Table:
    """``trav-env evaluate --seeds N``: each agent's success per training seed, the IQM and
    mean over seeds with their stratified-bootstrap intervals, the pooled outcome rates and
    the paired cost against the expert (and, if ``replaced``, the share of steps a safety
    filter replaced)."""
    header = [
        "agent",
        "success per seed",
        "IQM over seeds",
        "mean over seeds",
        "NTA",
        "out",
        "timeout",
        "cost / expert: ratio of means",
        "median ratio",
        "BARN",
        *(["replaced steps"] if replaced else []),
    ]
    rows = []
    for s in record["result"]["summary"]:
        r, paired = s["rates"], s.get("vs_expert", {})
        success = s.get("over_runs", {}).get("success")
        rows.append(
            [
                agent_label(s["agent"]),
                ", ".join(_pct(v) for v in success["runs"]) if success else _pct(r["success"]),
                _pct_interval(success["iqm"]) if success else "- (one run)",
                _pct_interval(success["mean"]) if success else "- (one run)",
                *_failures(r, 2),  # pooled over seeds: 1,000 or more episodes
                _interval(paired.get("ratio_of_means")),
                _interval(paired.get("median_ratio")),
                _num(s.get("barn"), ".3f"),
                *([_pct(s.get("replaced_steps", 0.0), 2)] if replaced else []),
            ]
        )
    result = record["result"]
    notes = [
        "",
        f"{result['env']}, suite `{result['suite']}`, {result['summary'][0]['episodes']} "
        "episodes per run. "
        "Success per seed: each training seed's policy (its best `val` checkpoint). IQM "
        "and mean over seeds with 95 % stratified-bootstrap intervals over runs (rliable's "
        "protocol). NTA, out, timeout: pooled over seeds' episodes. Cost / expert: paired "
        "on the episodes both solve, pooled over seeds, with 95 % bootstrap intervals.",
        *(
            [
                "Replaced steps: the mean over episodes of the share of steps whose action "
                "the safety filter replaced."
            ]
            if replaced
            else []
        ),
    ]
    return header, rows, notes


def safety_study(record: dict[str, Any]) -> Table:
    """:func:`seed_study` of agents behind the safety filter, with the share of steps it
    replaced."""
    return seed_study(record, replaced=True)


def _pct_interval(stat: list[float]) -> str:
    value, low, high = stat
    return f"{_pct(value)} [{_pct(low)}, {_pct(high)}]"


#: The files of the multi-seed study, one per suite, in the order the README shows them.
SEED_STUDY = ("seeds_val100", "seeds_test200", "seeds_holdout1000")


def seed_headline() -> Table:
    """The README's multi-seed table: per suite of :data:`SEED_STUDY` and multi-seed agent,
    the expert's success and the agent's per seed, IQM and paired cost."""
    header = [
        "suite",
        "agent",
        "episodes",
        "expert success",
        "success per seed",
        "IQM over seeds",
        "NTA (expert)",
        "cost / expert: ratio of means",
        "median ratio",
    ]
    rows = []
    for name in SEED_STUDY:
        result = json.loads((ROOT / "docs" / "results" / f"{name}.json").read_text())["result"]
        by_name = {s["agent"]: s for s in result["summary"]}
        expert = by_name["scvx"]
        for s in result["summary"]:
            success = s.get("over_runs", {}).get("success")
            if not success:
                continue
            paired = s.get("vs_expert", {})
            rows.append(
                [
                    f"`{result['suite']}`",
                    agent_label(s["agent"]),
                    expert["episodes"],
                    _pct(expert["rates"]["success"]),
                    ", ".join(_pct(v) for v in success["runs"]),
                    _pct_interval(success["iqm"]),
                    f"{_pct(s['rates']['nta'], 2)} ({_pct(expert['rates']['nta'], 2)})",
                    _interval(paired.get("ratio_of_means")),
                    _interval(paired.get("median_ratio")),
                ]
            )
    return header, rows, []


def markdown_table(table: Table) -> list[str]:
    """A table as Markdown lines (``|`` in cells escaped)."""
    header, rows, _ = table
    lines = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    lines += ["| " + " | ".join(str(c).replace("|", "\\|") for c in row) + " |" for row in rows]
    return lines


def spline_error(record: dict[str, Any]) -> Table:
    """``trav-env spline-error``: E_max and the sup error of both fits against ``h``."""
    result = record["result"]
    perlin = result["results"][0]
    header = ["h [m]", "paper fit: E_max (nodes)", "paper fit: sup", "interpolate fit: sup"]
    paper = perlin["fits"]["paper"]["reports"]
    interp = perlin["fits"]["interpolate"]["reports"]
    rows = [
        [
            f"{p['h']:g}",
            f"{p['node_max_error']:.2e}",
            f"{p['dense_max_error']:.2e}",
            f"{q['dense_max_error']:.2e}",
        ]
        for p, q in zip(paper, interp, strict=True)
    ]
    notes = [
        "",
        f"Terrain: {perlin['terrain']}; the sup error is taken over a grid "
        f"{result['oversample']}x finer than the map. Fitted orders (least-squares slope of "
        "log(sup error) against log(h)):",
        "",
    ]
    for terrain in result["results"]:
        fits = terrain["fits"]
        notes.append(
            f"- {terrain['terrain']}: paper fit {fits['paper']['order_sup']:.2f}, "
            f"interpolate fit {fits['interpolate']['order_sup']:.2f}"
        )
    holds = [p["prop1_holds"] for p in paper]
    notes += [
        "",
        f"Prop. 1 (sup error <= E_max) holds in {sum(holds)} of the {len(holds)} cases "
        "measured on the Perlin map.",
    ]
    return header, rows, notes


def view_error(record: dict[str, Any]) -> Table:
    """``docs/scripts/view_error.py``: how far the true terrain rises above two readings of
    the map near ``tau1``, as quantiles and as the share a margin covers."""
    result = record["result"]
    readings = {"bilinear": "map, bilinear", "map_view": "filter's view (`map_view`)"}
    quantiles = list(result["bilinear"]["quantiles"])
    margins = list(result["bilinear"]["covered"])
    names = {"0.5": "median", "1.0": "max"}
    header = [
        "reading",
        *(names.get(q, f"p{float(q) * 100:g}") for q in quantiles),
        *(f"covered by {float(m):g}" for m in margins),
    ]
    rows = [
        [
            label,
            *(f"{result[key]['quantiles'][q]:.4f}" for q in quantiles),
            *(_pct(result[key]["covered"][m], 2) for m in margins),
        ]
        for key, label in readings.items()
    ]
    notes = [
        "",
        f"True `T` minus the reading, at {result['bilinear']['points']:,} points "
        f"({result['oversample']} per cell and axis) where the true `T` is within "
        f"{result['band']} of tau1 = {result['tau1']}, on {result['terrains']} "
        f"`{result['split']}` terrains; a margin covers a point where the difference is "
        "at most the margin.",
    ]
    return header, rows, notes


def fidelity(record: dict[str, Any]) -> Table:
    """``trav-env bench fidelity``: the env's events and speeds against a 1 ms RK4."""
    result = record["result"]
    header = [
        "policy",
        "episodes",
        "steps",
        "events (bounds, NTA, goal)",
        "missed",
        "extra",
        "event position error",
        "end-state error",
        "speed over / under the limit",
        "steps clipped (mean, max clip)",
    ]
    rows = []
    for name, p in result["policies"].items():
        ev = p["events"]
        counts = [ev[k]["reference"] for k in ("out_of_bounds", "nta", "goal")]
        clip = p["clip"]
        rows.append(
            [
                name.replace("_", " "),
                f"{p['episodes']:,}",
                f"{p['steps']:,}",
                f"{sum(counts):,} ({', '.join(f'{c:,}' for c in counts)})",
                p["missed_events"],
                p["extra_events"],
                f"{1e3 * p['event_position_error_max_m']:.2f} mm",
                f"{1e3 * p['end_state_error_max_m']:.2f} mm",
                f"{p['speed_excess_max_mps']:.3f} / {p['speed_under_max_mps']:.3f} m/s",
                f"{_pct(clip['fraction_of_steps_clipped'], 0)} ({clip['mean_clip_mps']:.2f}, "
                f"{clip['max_clip_mps']:.2f} m/s)",
            ]
        )
    notes = [
        "",
        f"Mode `{result['mode']}`, reset seeds {result['reset_seeds'][0]} to "
        f"{result['reset_seeds'][1]}, reference RK4 step {1e3 * result['reference_step_s']:g} "
        f"ms; targets: {result['targets']['missed_events']} missed events, speed excess <= "
        f"{result['targets']['speed_excess_mps']} m/s.",
    ]
    return header, rows, notes


def _met(ok: bool) -> str:
    return "met" if ok else "missed"


def bench_env(record: dict[str, Any]) -> Table:
    """``trav-env bench env``: steps/s and reset times against Pendulum-v1."""
    r = record["result"]
    header = ["figure", "TravNav-v1", "reference (same run)", "ratio", "target"]
    rows = [
        [
            "steps/s",
            f"{r['travnav_steps_per_s']:,.0f}",
            f"Pendulum-v1: {r['pendulum_steps_per_s']:,.0f}",
            f"**{r['ratio']:.2f}**",
            f">= {r['target_ratio']:g} ({_met(r['ratio'] >= r['target_ratio'])})",
        ],
        [
            "steps/s with resets, a new random terrain each",
            f"{r['travnav_steps_per_s_with_resets']:,.0f}",
            f"Pendulum-v1 with resets: {r['pendulum_steps_per_s_with_resets']:,.0f}",
            f"**{r['ratio_with_resets']:.2f}**",
            f">= {r['target_ratio_with_resets']:g} "
            f"({_met(r['ratio_with_resets'] >= r['target_ratio_with_resets'])})",
        ],
    ]
    if r.get("terrain_bank"):
        rows.append(
            [
                f"the same from a bank of {r['terrain_bank']:,} terrains",
                f"{r['travnav_bank_steps_per_s_with_resets']:,.0f}",
                "the same Pendulum-v1 rounds",
                f"**{r['ratio_with_resets_bank']:.2f}**",
                f">= {r['target_ratio_with_resets']:g} "
                f"({_met(r['ratio_with_resets_bank'] >= r['target_ratio_with_resets'])})",
            ]
        )
    rows.append(
        [
            f"reset with a new random terrain inside episodes, median (mean), "
            f"{r['resets_in_episodes']:,} resets",
            f"{r['reset_in_episodes_median_ms']:.2f} ms ({r['reset_in_episodes_mean_ms']:.2f} ms)",
            "",
            "",
            "",
        ]
    )
    rows.append(
        [
            "reset with a new random terrain, back to back, median (max)",
            f"{r['reset_median_ms']:.2f} ms ({r['reset_max_ms']:.2f} ms)",
            f"from the bank: {r['reset_bank_median_ms']:.2f} ms" if r.get("terrain_bank") else "",
            "",
            f"median <= {r['target_reset_median_ms']:g} ms "
            f"({_met(r['reset_median_ms'] <= r['target_reset_median_ms'])})",
        ]
    )
    if r.get("track"):
        rows.append(
            [
                f"TravTrack-v1 reset from a planned-ahead store, median (max), "
                f"{r['track_resets']:,} resets",
                f"{r['track_reset_median_ms']:.2f} ms ({r['track_reset_max_ms']:.1f} ms)",
                f"read from disk: {r['track_reset_store_median_ms']:.2f} ms median",
                "",
                f"<= {r['target_track_reset_median_ms']:g} ms, max <= "
                f"{r['target_track_reset_max_ms']:g} ms "
                f"({_met(r['track_reset_median_ms'] <= r['target_track_reset_median_ms'])}, "
                f"{_met(r['track_reset_max_ms'] <= r['target_track_reset_max_ms'])})",
            ]
        )
    return header, rows, []


def bench_vec(record: dict[str, Any]) -> Table:
    """``trav-env bench vec``: the native vector env against single envs."""
    r = record["result"]
    header = [
        "threads",
        "vector env, steps only [steps/s]",
        "vector env with resets [steps/s]",
        "share of time in resets",
        "ratio to a single env with resets",
        "target",
    ]
    rows = []
    for n in r["threads"]:
        suffix = f"_{n}_thread" + ("s" if n > 1 else "")
        ratio = r["ratio_with_resets" + suffix]
        target = r["target_ratio" + suffix]
        rows.append(
            [
                n,
                f"{r['vector_steps_per_s' + suffix]:,.0f}",
                f"{r['vector_steps_per_s_with_resets' + suffix]:,.0f}",
                _pct(r["reset_time_share" + suffix], 0),
                f"**{ratio:.2f}**",
                f">= {target:g} ({_met(ratio >= target)})",
            ]
        )
    notes = [
        "",
        f"{r['num_envs']:,} sub-envs; the single env with resets ran at "
        f"{r['single_steps_per_s_with_resets']:,.0f} steps/s in the same run (ratios are "
        f"per round, then the median of {r['rounds']} rounds); random-action episodes of "
        f"{r['vector_mean_episode_steps']:.1f} steps on average.",
    ]
    if "kernel_us_per_step_pipelined" in r:
        notes.append(
            f"The compiled step alone, per sub-env step on one thread: "
            f"{r['kernel_us_per_step_pipelined']:.2f} us pipelined, "
            f"{r['kernel_us_per_step_unpipelined']:.2f} us unpipelined (the pipeline "
            f"{r['pipelining_speedup']:.2f}x faster), {r['kernel_us_per_step_resident']:.2f} us "
            f"with the episodes of {r['resident_rows']} rows only, which stay in cache (the "
            f"pipelined step {r['cache_gap']:.2f}x that)."
        )
    return header, rows, notes


def bench_train(record: dict[str, Any]) -> Table:
    """``trav-env bench train``: PPO on the native vector env against DummyVecEnv(4)."""
    r = record["result"]
    header = [
        "run",
        "steps/s",
        "env steps alone [steps/s]",
        "gradient updates [s]",
        "ratio",
        "target",
    ]
    rows = []
    for name, label in (("native", "native vector env"), ("dummy", "DummyVecEnv(4)")):
        run = r[name]
        rows.append(
            [
                f"PPO, {label}",
                f"{run['steps_per_s']:,.0f}",
                f"{run['env_steps_per_s']:,.0f}",
                f"{run['train_s']:.1f}",
                f"**{r['ratio']:.2f}** (collection {r['collect_ratio']:.2f}, env "
                f"{r['env_ratio']:.2f})"
                if name == "native"
                else "1",
                f">= {r['target_ratio']:g} ({_met(r['ratio'] >= r['target_ratio'])})"
                if name == "native"
                else "",
            ]
        )
    notes = [
        "",
        f"{r['timesteps']:,} timesteps per run, rollouts of {r['rollout_size']:,} env steps, "
        f"torch on {r['threads']} thread(s). Both runs make the same gradient updates, which "
        "bound the ratio from above however fast the env.",
    ]
    return header, rows, notes


def bench_learners(record: dict[str, Any]) -> Table:
    """``trav-env bench train`` (``--compare learners``): SB3 against SBX, alternated."""
    r = record["result"]
    header = [
        "algorithm",
        "SB3 steps/s",
        "SBX steps/s",
        "SBX / SB3 (per round)",
        "warm-up",
        "target",
    ]
    rows = []
    for algo, a in r["algos"].items():
        rate = {lib: a[lib]["steps_per_s"] for lib in ("sb3", "sbx")}
        ratio = a["ratio"]
        seconds = {
            lib: a[lib]["warmup"]["random_s"] + a[lib]["warmup"]["first_updates_s"]
            for lib in ("sb3", "sbx")
        }
        warm = f"SB3 {seconds['sb3']:.1f} s, SBX {seconds['sbx']:.1f} s"
        target = ""
        if algo == "sac":
            target = (
                f">= {r['target_sac_ratio']:g} ({_met(ratio['median'] >= r['target_sac_ratio'])})"
            )
        rows.append(
            [
                algo.upper(),
                f"{rate['sb3']['median']:.0f} ({rate['sb3']['min']:.0f}-{rate['sb3']['max']:.0f})",
                f"{rate['sbx']['median']:.0f} ({rate['sbx']['min']:.0f}-{rate['sbx']['max']:.0f})",
                f"**{ratio['median']:.2f}** ({ratio['min']:.2f}-{ratio['max']:.2f})",
                warm,
                target,
            ]
        )
    notes = [
        "",
        "Median (range) over the rounds. The warm-up (random steps, then the first updates: "
        "JAX's compilation for SBX) is not in the rates.",
    ]
    return header, rows, notes


def bench_planner(record: dict[str, Any]) -> Table:
    """``trav-env bench planner``: SCvx against the fastest IPOPT set-up, alternated round by
    round, on the paper's scenario and over random scenarios."""
    r = record["result"]
    best = r["ipopt"]["setup"]
    q = r["ratio_quartiles"]
    setup = r["setups"][best]
    header = ["figure", "SCvx", "IPOPT", "ratio", "target"]
    rows = [
        [
            "warm plan, tf = 8 s (median)",
            f"{1e3 * r['scvx']['warm_s']:.0f} ms, {r['scvx']['iterations']} iterations",
            f"{1e3 * r[best]['warm_s']:.0f} ms, {r[best]['iterations']} iterations "
            f"(`{best}`: {setup['substeps']} RK4 step(s) per interval"
            f"{', compiled' if setup['jit'] else ''}, from {setup['init']})",
            f"**{r['ratio']:.2f}** (per-round quartiles {q[0]:.2f}-{q[2]:.2f})",
            f"<= 0.5 ({_met(r['ratio'] <= 0.5)})",
        ],
        [
            "cold plan (a new planner)",
            f"{r['scvx']['cold_s']:.2f} s",
            f"{r[best]['cold_s']:.2f} s",
            f"{r['scvx']['cold_s'] / r[best]['cold_s']:.2f}",
            "",
        ],
        [
            "cost",
            f"{r['scvx']['cost']:.2f}",
            f"{r[best]['cost']:.2f}",
            f"{100 * r['cost_gap']:+.3f} %",
            f"within 2 % ({_met(abs(r['cost_gap']) <= 0.02)})",
        ],
    ]
    rnd = r.get("random")
    if rnd and rnd.get("ratio") is not None:
        rq = rnd["ratio_quartiles"]
        rows.append(
            [
                f"warm plan, {rnd['num_scenarios']} random scenarios (median of per-scenario "
                "ratios)",
                f"converged on {rnd['successes']['scvx']}/{rnd['num_scenarios']}",
                f"`{rnd['ipopt']}`: {rnd['successes'][rnd['ipopt']]}/{rnd['num_scenarios']}",
                f"**{rnd['ratio']:.2f}** (quartiles {rq[0]:.2f}-{rq[2]:.2f})",
                f"<= 0.5 ({_met(rnd['ratio'] <= 0.5)})",
            ]
        )
    rob = r.get("robustness")
    if rob:
        for init in ("astar", "straight"):
            o = rob[init]
            rows.append(
                [
                    f"converged on {rob['num_scenarios']} random scenarios, {init} start",
                    f"{o['successes']}/{o['num_scenarios']} (median {o['median_iterations']:g} "
                    f"iterations, {1e3 * o['median_time_s']:.0f} ms)",
                    "",
                    "",
                    f">= 95 % ({_met(o['success_rate'] >= 0.95)})" if init == "astar" else "",
                ]
            )
    return header, rows, []


def bench_spline(record: dict[str, Any]) -> Table:
    """``trav-env bench spline``: value and gradient against scipy's value alone."""
    r = record["result"]
    header = [
        "figure",
        "BSplineSurface.value_and_gradient",
        "RectBivariateSpline.ev (value)",
        "ratio",
        "target",
    ]
    rows = [
        [
            f"{r['points']:,} points (median of {r['repeats']})",
            f"{1e3 * r['bspline_value_and_gradient_s']:.0f} ms",
            f"{1e3 * r['scipy_rectbivariate_ev_value_s']:.0f} ms",
            f"**{r['ratio']:.1f}x** faster",
            f">= {r['target_ratio']:g}x ({_met(r['ratio'] >= r['target_ratio'])})",
        ]
    ]
    return header, rows, []


def paper_plans(record: dict[str, Any]) -> Table:
    """``trav-env plan --scenario paper``: one row per final time."""
    header = [
        "tf [s]",
        "status",
        "iterations (paper: 15 at tf = 8)",
        "cost",
        "max T~ at the nodes",
        "max T between nodes (true terrain)",
        "enters the NTA",
    ]
    rows = [
        [
            f"{p['tf']:g}",
            p["status"],
            p["iterations"],
            f"{p['cost']:.2f}",
            f"{p['max_spline_traversability_nodes']:.3f}",
            f"{p['verify']['max_traversability']:.3f}",
            "yes" if p["verify"]["enters_nta"] else "no",
        ]
        for p in record["result"]
    ]
    return header, rows, []


def converted(record: dict[str, Any]) -> Table:
    """A transcribed table: its columns and rows as recorded."""
    return list(record["columns"]), [list(r) for r in record["rows"]], []
