"""Errors that name the bad value (octaves, huge bounds) rather than a symptom deep
inside (``values contain NaN``), in the library and on the command line."""

from __future__ import annotations

import pytest

import trav_env  # noqa: F401  (registers the environments)
from trav_env.maps import PerlinTerrain, TraversabilityMap
from trav_env.training.cli import main

from support import SMALL, one_line_error

# -- errors that name the bad value -----------------------------------------------------------


@pytest.mark.parametrize("octaves", [150, 151, 1000, 5000])
def test_too_many_octaves_name_the_value(octaves, capsys):
    """ "Errors that name the bad value: `octaves >= 150` ... (not "values contain
    NaN")." """
    for build in (
        lambda: PerlinTerrain(octaves=octaves, bounds=SMALL, h=0.25),
        lambda: TraversabilityMap.perlin(octaves=octaves, h=0.25, bounds=SMALL),
    ):
        with pytest.raises(ValueError, match=f"octaves={octaves}") as info:
            build()
        assert "NaN" not in str(info.value)
    assert main(["map", "--octaves", str(octaves), "--h", "0.5"]) == 2
    err = one_line_error(capsys, "map")
    assert f"octaves={octaves}" in err and "NaN" not in err


@pytest.mark.parametrize("extent", [1e20, 1e300])
def test_huge_bounds_name_the_value(extent, capsys):
    """ "Errors that name the bad value: ... huge bounds (not "values contain
    NaN")." """
    bounds = (0.0, extent, 0.0, extent)
    with pytest.raises(ValueError, match=f"{extent:g}".replace("+", r"\+")) as info:
        TraversabilityMap.perlin(octaves=4, h=extent / 100, bounds=bounds)
    assert "NaN" not in str(info.value)
    argv = ["map", "--bounds", "0", repr(extent), "0", repr(extent), "--h", repr(extent / 100)]
    assert main(argv) == 2
    err = one_line_error(capsys, "map")
    assert f"{extent:g}" in err and "NaN" not in err
    assert main(["map", "--bounds", "0", repr(extent), "0", repr(extent)]) == 2
    err = one_line_error(capsys, "map")
    assert f"{extent:g}" in err and "NaN" not in err
