"""Agent labels: NAME=AGENT, shipped policies by their index names, short unique defaults
for kind:PATH, the labels in every output (with the full spec beside them in CSV and JSON),
and a score plot that stays readable for many agents."""

from __future__ import annotations

import csv
import itertools
import json
import warnings
from pathlib import Path

import pytest

import trav_env  # noqa: F401  (registers the environments)
from trav_env.training import cli, report
from trav_env.training.labels import path_label, split_label
from trav_env.training.report import write_outputs
from trav_env.training.scoring import agent_specs, evaluate_suite, parse_agent, summarise
from trav_env.training.shipped import POLICIES_DIR, shipped_policies


def test_split_label():
    assert split_label("best=sac:runs/sac/TravNav-v1_2") == ("best", "sac:runs/sac/TravNav-v1_2")
    assert split_label("scvx") == (None, "scvx")
    assert split_label("ppo:runs/a=b/x.zip") == (None, "ppo:runs/a=b/x.zip")  # '=' in a path
    assert split_label("a.b+c-1_2=straight") == ("a.b+c-1_2", "straight")
    # a filtered agent's label as the scorer spells it
    assert split_label("x+safe@0.02=safe@0.02:scvx") == ("x+safe@0.02", "safe@0.02:scvx")
    for bad, match in (
        ("=scvx", "label NAME"),
        ("-x=scvx", "label NAME"),
        ("my label=scvx", "label NAME"),
        (f"{'x' * 41}=scvx", "1 to 40"),
        ("best=", "give the agent after the label"),
    ):
        with pytest.raises(ValueError, match=match):
            split_label(bad)


def test_path_labels_are_the_part_that_tells_runs_apart():
    assert path_label("sac", Path("/r/sac/TravNav-v1_2")) == "sac:TravNav-v1_2"
    assert path_label("ppo", Path("/r/ppo-travnav/TravNav-v1.zip")) == "ppo:ppo-travnav"
    assert path_label("ppo", Path("/r/x/best_model.zip")) == "ppo:x/best_model"
    assert path_label("bc", Path("/r/bc-travnav.zip")) == "bc:bc-travnav"
    assert path_label("sac", Path("/r/a/TravNav-v1_1"), parts=2) == "sac:a/TravNav-v1_1"
    relative = path_label("sac", Path("../TravNav-v1_3"))
    assert relative == "sac:TravNav-v1_3"


def test_named_and_shipped_agents():
    best = parse_agent("best=sac:runs/sac/TravNav-v1_2")
    assert (best.name, best.group, best.kind, best.path) == (
        "best",
        "best",
        "sac",
        "runs/sac/TravNav-v1_2",
    )
    assert best.spec == "sac:runs/sac/TravNav-v1_2"
    for policy in shipped_policies():
        spec = parse_agent(policy.name)
        assert (spec.name, spec.kind, Path(spec.path)) == (policy.name, policy.kind, policy.path)
        assert spec.spec == f"{policy.kind}:{policy.path}"
        # its path names it too, with the same label; its folder, when it is a run's zip
        assert parse_agent(f"{policy.kind}:{policy.path}").name == policy.name
    folder = parse_agent(f"ppo:{POLICIES_DIR / 'ppo-travnav'}")
    assert folder.name == "ppo-travnav"
    assert parse_agent("fast=sac-travnav").name == "fast"
    with pytest.raises(ValueError, match="the label 'scvx' is the name of another agent"):
        parse_agent("scvx=straight")
    with pytest.raises(ValueError, match="the label 'sac-travnav' is the name of another"):
        parse_agent("sac-travnav=straight")
    assert parse_agent("scvx=scvx").name == "scvx"
    with pytest.raises(ValueError, match="sac-travnav"):  # the unknown-agent error lists them
        parse_agent("sac-trav")


def test_labels_are_unique_in_an_evaluation(tmp_path):
    for sub in ("a", "b"):
        (tmp_path / sub / "TravNav-v1_1").mkdir(parents=True)
    a, b = tmp_path / "a" / "TravNav-v1_1", tmp_path / "b" / "TravNav-v1_1"
    specs = agent_specs(["scvx", f"sac:{a}", f"sac:{b}", "x=straight", "y=straight"])
    assert [s.name for s in specs] == [
        "scvx",
        "sac:a/TravNav-v1_1",
        "sac:b/TravNav-v1_1",
        "x",
        "y",
    ]
    assert [s.spec for s in specs] == ["scvx", f"sac:{a}", f"sac:{b}", "straight", "straight"]
    with pytest.raises(ValueError, match="to score it twice, give each a label"):
        agent_specs(["straight", "straight"])
    with pytest.raises(ValueError, match="names the same agent"):
        agent_specs([f"sac:{a}", f"sac:{a}/../../a/TravNav-v1_1"])
    with pytest.raises(ValueError, match=r"\['x'\] are given to several agents"):
        agent_specs(["x=straight", "x=random"])
    with pytest.raises(ValueError, match="several agents"):
        evaluate_suite([parse_agent("straight")] * 2, "TravNav-v1", "val", 1, progress=False)


def test_seed_runs_share_the_label_without_their_run_number(tmp_path):
    for n in (1, 2):
        (tmp_path / f"TravNav-v1_{n}").mkdir()
    runs = agent_specs([f"ppo:{tmp_path / 'TravNav-v1_1'}", "scvx"], seeds=2)
    assert [(r.name, r.group) for r in runs] == [
        ("ppo:TravNav-v1_1", "ppo:TravNav-v1"),
        ("ppo:TravNav-v1_2", "ppo:TravNav-v1"),
        ("scvx", "scvx"),
    ]
    named = agent_specs([f"mine=ppo:{tmp_path / 'TravNav-v1_1'}"], seeds=2)
    assert [(r.name, r.group) for r in named] == [("mine_1", "mine"), ("mine_2", "mine")]
    assert named[1].spec == f"ppo:{tmp_path / 'TravNav-v1_2'}"
    with pytest.raises(ValueError, match="several seed runs"):
        agent_specs([f"a=ppo:{tmp_path / 'TravNav-v1_1'}", "a_2=straight"], seeds=2)


def test_every_output_shows_the_labels_and_keeps_the_specs(tmp_path, capsys):
    out, scores = tmp_path / "out", tmp_path / "scores.json"
    policy = f"ppo:{POLICIES_DIR / 'ppo-travnav'}"
    argv = ["evaluate", "--agents", policy, "quick=straight", "random", "--episodes", "1"]
    assert (
        cli.main(
            [*argv, "--suite", "val", "--no-progress", "--out", str(out), "--json", str(scores)]
        )
        == 0
    )
    printed = capsys.readouterr().out
    labels = ["ppo-travnav", "quick", "random"]
    specs = {"ppo-travnav": policy, "quick": "straight", "random": "random"}
    table = printed.splitlines()[3:6]
    assert [line.split()[0] for line in table] == labels
    assert str(POLICIES_DIR) not in printed
    assert [
        line.split(" | ")[0].strip("| ")
        for line in (out / "summary.md").read_text().split("\n\n")[0].splitlines()[2:]
    ] == labels
    assert str(POLICIES_DIR) not in (out / "summary.md").read_text()
    with open(out / "episodes.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["agent"], r["spec"]) for r in rows] == list(specs.items())
    for path in (scores, out / "results.json"):
        document = json.loads(path.read_text())
        assert document["agents"] == [{"label": k, "spec": v} for k, v in specs.items()]
        assert [(s["agent"], s["specs"]) for s in document["summary"]] == [
            (k, [v]) for k, v in specs.items()
        ]
        assert [(e["agent"], e["spec"]) for e in document["episodes"]] == list(specs.items())


def _no_overlap(boxes):
    ordered = sorted(boxes, key=lambda box: box.y0)
    return all(low.y1 <= high.y0 + 1e-6 for low, high in itertools.pairwise(ordered))


@pytest.mark.parametrize("count", [1, 3, 14])
def test_the_score_plot_is_readable_for_any_number_of_agents(count, tmp_path, monkeypatch):
    agents = [
        f"agent-with-a-long-label-{k:02d}={'straight' if k % 2 else 'random'}" for k in range(count)
    ]
    results = evaluate_suite(agent_specs(agents), "TravNav-v1", "val", 2, progress=False)
    figures = {}
    save = report.save_figure

    def keep(fig, path, *args, **kwargs):
        figures[Path(path).name] = fig
        save(fig, path, *args, **kwargs)

    monkeypatch.setattr(report, "save_figure", keep)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # tight_layout's "not compatible" among them
        write_outputs(tmp_path, summarise(results), results, {"env": "TravNav-v1"})
    fig = figures["scores.png"]
    fig.draw_without_rendering()
    left = fig.axes[0]
    ticks = [t for t in left.get_yticklabels() if t.get_text()]
    assert [t.get_text() for t in ticks] == [a.split("=")[0] for a in agents]  # first on top
    boxes = [t.get_window_extent() for t in ticks]
    assert _no_overlap(boxes)
    assert all(upper.y0 > lower.y0 for upper, lower in itertools.pairwise(boxes))
    canvas = fig.bbox
    assert all(canvas.x0 <= b.x0 and b.x1 <= canvas.x1 for b in boxes)  # not cut off
    assert all(canvas.y0 <= b.y0 and b.y1 <= canvas.y1 for b in boxes)
    for ax in fig.axes:
        assert _no_overlap([t.get_window_extent() for t in ax.get_yticklabels() if t.get_text()])
