"""The map, spline-error and bench spline commands, run in-process through
:func:`trav_env.training.cli.main`."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image
from scipy.interpolate import NdBSpline

from trav_env.maps import TraversabilityMap
from trav_env.spline import BSplineSurface
from trav_env.training.cli import main, parse_key_values

SMALL = ["--h", "0.25", "--bounds", "-2", "2", "-1.5", "1.5"]


@pytest.mark.parametrize("fit", ["paper", "interpolate"])
def test_map_out_rebuilds_exact_surface(tmp_path, capsys, fit):
    out = tmp_path / "map.npz"
    code = main(
        [
            "map",
            "--octaves",
            "3",
            "--seed",
            "5",
            *SMALL,
            "--fit",
            fit,
            "--out",
            str(out),
            "--oversample",
            "2",
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "17 x 13 nodes" in text and "h = 0.25 m" in text and "NTA" in text
    assert f"fit={fit}" in text and "E_max" in text and "suggested epsilon" in text
    with np.load(out, allow_pickle=False) as data:
        assert {"x", "y", "T", "tx", "ty", "c"} <= set(data.files)
        rebuilt = NdBSpline((data["tx"], data["ty"]), data["c"], 3)
        x, y, values = data["x"], data["y"], data["T"]
    # the file is a map too, and its spline is the command's spline
    loaded = TraversabilityMap.load(out)
    np.testing.assert_array_equal(loaded.values, values)
    assert loaded.params["octaves"] == 3 and loaded.params["seed"] == 5
    surface = BSplineSurface.from_map(loaded, fit)
    rng = np.random.default_rng(0)
    px, py = rng.uniform(-2, 2, 500), rng.uniform(-1.5, 1.5, 500)
    np.testing.assert_allclose(rebuilt(np.stack([px, py], -1)), surface.value(px, py), atol=1e-12)
    if fit == "interpolate":
        gx, gy = np.meshgrid(x, y, indexing="ij")
        np.testing.assert_allclose(rebuilt(np.stack([gx, gy], -1)), values, atol=1e-12)
    assert [p.name for p in tmp_path.iterdir()] == ["map.npz"]  # written atomically


def test_map_plots(tmp_path, capsys):
    single, panel = tmp_path / "map.png", tmp_path / "figs" / "panel.png"
    assert main(["map", "--octaves", "2", *SMALL, "--plot", str(single), "--oversample", "1"]) == 0
    assert (
        main(
            [
                "map",
                "--octaves",
                "1",
                "2",
                "3",
                "--seed",
                "4",
                *SMALL,
                "--plot",
                str(panel),
                "--oversample",
                "1",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert text.count("nodes, h = 0.25 m") == 4
    for path in (single, panel):
        with Image.open(path) as image:
            assert image.size[0] > 200 and image.size[1] > 200
    with Image.open(panel) as a, Image.open(single) as b:
        assert a.size != b.size


def test_map_paper_scenario(tmp_path, capsys):
    assert (
        main(["map", "--scenario", "paper", "--oversample", "1", "--plot", str(tmp_path / "p.png")])
        == 0
    )
    text = capsys.readouterr().out
    assert "paper scenario: 76 x 76 nodes, h = 0.2 m" in text


def test_map_from_images(tmp_path, capsys):
    heights = np.tile(np.linspace(0, 1, 9), (7, 1))  # rows are y, columns x
    Image.fromarray(np.round(heights * 255).astype(np.uint8)).save(tmp_path / "dem.png")
    assert (
        main(
            [
                "map",
                "--dem",
                str(tmp_path / "dem.png"),
                "--bounds",
                "0",
                "4",
                "0",
                "3",
                "--height-range",
                "0",
                "2",
                "--out",
                str(tmp_path / "dem.npz"),
            ]
        )
        == 0
    )
    dem_map = TraversabilityMap.load(tmp_path / "dem.npz")
    assert dem_map.shape == (9, 7) and dem_map.params["generator"] == "image:dem"
    np.testing.assert_allclose(dem_map.values, 1.0)  # slope 2 m / 4 m = slope_limit
    Image.fromarray(np.round(heights * 0.5 * 255).astype(np.uint8)).save(tmp_path / "t.png")
    assert (
        main(
            [
                "map",
                "--image",
                str(tmp_path / "t.png"),
                "--bounds",
                "0",
                "4",
                "0",
                "3",
                "--out",
                str(tmp_path / "t.npz"),
            ]
        )
        == 0
    )
    np.testing.assert_allclose(
        TraversabilityMap.load(tmp_path / "t.npz").values[:, 0],
        np.round(np.linspace(0, 127.5, 9)) / 255,
    )
    assert "9 x 7 nodes" in capsys.readouterr().out


def test_spline_error_json(capsys):
    code = main(
        [
            "spline-error",
            "--h",
            "0.5",
            "0.25",
            "0.125",
            "--bounds",
            "-2",
            "2",
            "-2",
            "2",
            "--octaves",
            "2",
            "--oversample",
            "2",
            "--json",
        ]
    )
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    names = [r["terrain"] for r in result["results"]]
    assert names[0].startswith("perlin octaves=2") and names[1] == "smooth analytic"
    smooth = result["results"][1]["fits"]
    assert smooth["paper"]["order_sup"] == pytest.approx(2.0, abs=0.3)
    assert smooth["interpolate"]["order_sup"] == pytest.approx(4.0, abs=0.6)
    perlin = result["results"][0]
    assert perlin["h"] == [0.5, 0.25, 0.125]
    for fit in ("paper", "interpolate"):
        reports = perlin["fits"][fit]["reports"]
        assert [r["h"] for r in reports] == pytest.approx([0.5, 0.25, 0.125])
        for r in reports:
            assert r["dense_max_error"] >= r["node_max_error"] - 1e-15
            assert r["suggested_epsilon"] == r["dense_max_error"]
    interp = perlin["fits"]["interpolate"]["reports"]
    assert max(r["node_max_error"] for r in interp) < 1e-12  # it passes through the map


def test_spline_error_table(capsys):
    assert (
        main(
            [
                "spline-error",
                "--h",
                "1",
                "0.5",
                "--bounds",
                "0",
                "4",
                "0",
                "4",
                "--terrain",
                "smooth",
                "--oversample",
                "2",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "smooth analytic" in text and "fitted order (paper)" in text and "perlin" not in text


def test_bench_spline_json(capsys):
    assert main(["bench", "spline", "--points", "2000", "--repeats", "1", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["points"] == 2000 and figures["ratio"] > 0
    assert figures["ratio"] == pytest.approx(
        figures["scipy_rectbivariate_ev_value_s"] / figures["bspline_value_and_gradient_s"]
    )
    assert main(["bench", "spline", "--points", "1000", "--repeats", "1"]) == 0
    assert "ratio (speed-up)" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, match",
    [
        (["map", "--h", "0.4"], "whole number"),
        (["map", "--octaves", "0"], "octaves"),
        (["map", "--dem", "x.png"], "needs --bounds"),
        (["map", "--dem", "absent.png", "--bounds", "0", "1", "0", "1"], "absent.png"),
        (["map", "--scenario", "paper", "--seed", "3"], "--scenario paper"),
        (["map", "--octaves", "1", "2", "--out", "x.npz"], "single --octaves"),
        (["map", "--tau1", "2"], "tau1"),
        (["map", "--bounds", "1", "0", "0", "1"], "x_min < x_max"),
        (["map", "--plot", "map.xyz"], "suffix must be one of"),
        (["map", "--out", "."], "is a folder"),
        (["map", "--plot", "."], "suffix"),
        (["spline-error", "--h", "0.5"], "at least 2"),
        (["spline-error", "--h", "0.4", "0.2"], "whole number"),
        (["spline-error", "--h", "0.5", "-0.25"], "positive"),
        (["bench", "spline", "--points", "0"], "points"),
    ],
)
def test_bad_arguments_exit_2_cleanly(argv, match, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "error:" in err and match in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "argv", [["map", "--fit", "cubic"], ["map", "--h", "abc"], ["spline-error", "--json", "1"]]
)
def test_argparse_errors_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert "error:" in capsys.readouterr().err


def test_key_value_options_read_json_values_and_name_the_option():
    got = parse_key_values(["a=1", "b=0.5", "c=true", "d=[1, 2]", "e=text", "f=a=b"], "--set")
    assert got == {"a": 1, "b": 0.5, "c": True, "d": [1, 2], "e": "text", "f": "a=b"}
    for bad in ("novalue", "=1"):
        with pytest.raises(ValueError, match=f"--env-kwargs takes KEY=VALUE, got '{bad}'"):
            parse_key_values([bad], "--env-kwargs")
