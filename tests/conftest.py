"""Shared fixtures."""

from __future__ import annotations

import matplotlib
import pytest

matplotlib.use("Agg")


@pytest.fixture(scope="session")
def paper():
    """The paper's scenario (terrain, map, start, goal), built once per test session."""
    from trav_env.scenarios import paper_scenario

    return paper_scenario()
