"""Shared helpers of the hardening tests: a cheap reference planner, the one-line error
check of the command line, TravTrack with counted references."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

import trav_env  # noqa: F401  (registers the environments)
from trav_env.plans import PlanResult, PlanStatus

REPO = Path(__file__).resolve().parents[1]
NAV = "trav_env:TravNav-v1"
TRACK = "trav_env.baselines:TravTrack-v1"
SMALL = (-2.0, 2.0, -1.5, 1.5)


class StraightPlanner:
    """A reference planner that serves any request: a straight line from the start to the
    goal at constant speed, heading held (cheap; its plans pass ``check_serves``)."""

    calls = 0

    @property
    def settings(self):
        return {"planner": "straight-line"}

    def plan(self, request):
        type(self).calls += 1
        n, tf = int(request.num_intervals), float(request.final_time)
        start = np.asarray(request.scenario.start, float)
        goal = np.asarray(request.scenario.goal, float)
        s = np.linspace(0.0, 1.0, n + 1)[:, None]
        X = np.column_stack([(1 - s) * start[:2] + s * goal[:2], np.full(n + 1, start[2])])
        speed = float(np.hypot(*(goal[:2] - start[:2]))) / tf
        U = np.column_stack([np.full(n + 1, speed), np.zeros(n + 1)])
        t = np.linspace(0.0, tf, n + 1)
        return PlanResult(PlanStatus.CONVERGED, "straight", t, X, U, 0.0, 1, 0.0)


def one_line_error(capsys, command: str) -> str:
    err = capsys.readouterr().err
    assert err.startswith(f"trav-env {command}: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    return err


def make_track(cache_dir, **config):
    """TravTrack-v1 through gym.make, its references from a counted :class:`StraightPlanner`."""
    config.setdefault("scenario", "paper")
    return gym.make(TRACK, planner=StraightPlanner(), plan_cache_dir=str(cache_dir), **config)


def runtime_warnings(caught) -> list[str]:
    return [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
