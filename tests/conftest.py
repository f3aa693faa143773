"""Shared fixtures."""

from __future__ import annotations

import os
import tempfile

import matplotlib
import pytest

matplotlib.use("Agg")
# plans cached by TravTrack-v1 and the expert go to a throw-away folder, never to ~/.cache
os.environ.setdefault("TRAV_ENV_CACHE_DIR", tempfile.mkdtemp(prefix="trav-env-test-cache-"))


@pytest.fixture(scope="session")
def paper():
    """The paper's scenario (terrain, map, start, goal), built once per test session."""
    from trav_env.scenarios import paper_scenario

    return paper_scenario()


@pytest.fixture(scope="session")
def paper_spline(paper):
    """The B-spline surface (paper fit) of the paper's map."""
    from trav_env.spline import BSplineSurface

    return BSplineSurface.from_map(paper.map)
