"""Terrains and maps: Perlin seeds, raster interpolation, elevation operator, files and images."""

from __future__ import annotations

import hashlib
import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy.interpolate import RegularGridInterpolator

from trav_env.compiled_terrain import bilinear_value_and_gradient_at, raster_lipschitz
from trav_env.maps import (
    PerlinTerrain,
    RasterTerrain,
    Terrain,
    TraversabilityMap,
    atomic_write,
    elevation_to_traversability,
    grid_axes,
)

SMALL = (-2.0, 2.0, -1.0, 2.0)  # a small map keeps the Perlin tests fast

# ---------------------------------------------------------------- Perlin


@pytest.fixture(scope="module")
def perlin_by_seed():
    return {seed: PerlinTerrain(SMALL, octaves=4, seed=seed) for seed in (0, 1, 256, 512, 65536)}


def test_perlin_seeds_differ(perlin_by_seed):
    # pnoise2's base repeats every 256: seeds 0, 256, 512 and 65536 share a base
    for (a, ta), (b, tb) in itertools.combinations(perlin_by_seed.items(), 2):
        difference = np.abs(ta.grid_values - tb.grid_values).mean()
        assert difference > 0.05, f"seeds {a} and {b} give nearly the same terrain"


def test_perlin_same_seed_bitwise_equal(perlin_by_seed):
    again = PerlinTerrain(SMALL, octaves=4, seed=256)
    assert again.grid_values.tobytes() == perlin_by_seed[256].grid_values.tobytes()
    rng = np.random.default_rng(0)
    px, py = rng.uniform(-2, 2, 200), rng.uniform(-1, 2, 200)
    assert again(px, py).tobytes() == perlin_by_seed[256](px, py).tobytes()


def grid_digest(seed: int) -> str:
    return hashlib.sha256(
        PerlinTerrain(SMALL, octaves=3, seed=seed).grid_values.tobytes()
    ).hexdigest()


def test_perlin_bitwise_equal_in_fresh_process():
    code = (
        "import hashlib; from trav_env.maps import PerlinTerrain; "
        f"print(hashlib.sha256(PerlinTerrain({SMALL!r}, octaves=3, seed=4242)"
        ".grid_values.tobytes()).hexdigest())"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == grid_digest(4242)


def test_perlin_range_and_normalisation(perlin_by_seed):
    for terrain in perlin_by_seed.values():
        assert isinstance(terrain, Terrain)
        assert terrain.grid_values.min() == 0.0
        assert terrain.grid_values.max() == 1.0
        rng = np.random.default_rng(3)
        dense = terrain(rng.uniform(-2.5, 2.5, 3000), rng.uniform(-1.5, 2.5, 3000))
        assert dense.min() >= 0.0 and dense.max() <= 1.0
    terrain = perlin_by_seed[1]
    gx, gy = np.meshgrid(terrain.x, terrain.y, indexing="ij")
    assert terrain(gx, gy).tobytes() == terrain.grid_values.tobytes()
    for px, py in [(0.13, -0.7), (-2.0, 2.0), (1.99, 0.5)]:
        assert terrain.value_at(px, py) == terrain(px, py)


def test_perlin_map_matches_terrain():
    traversability_map, terrain = TraversabilityMap.perlin(octaves=2, seed=3, h=0.25, bounds=SMALL)
    assert traversability_map.values.tobytes() == terrain.grid_values.tobytes()
    assert traversability_map.h == pytest.approx(0.25)
    assert traversability_map.bounds == SMALL
    assert traversability_map.params["seed"] == 3 and traversability_map.params["octaves"] == 2
    resampled = TraversabilityMap.from_terrain(terrain, 0.5)
    np.testing.assert_array_equal(resampled.values, traversability_map.values[::2, ::2])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"octaves": 0}, "octaves"),
        ({"octaves": 2.5}, "octaves"),
        ({"seed": -1}, "seed"),
        ({"seed": 1.0}, "seed"),
        ({"scale": 0.0}, "scale"),
        ({"persistence": 1.5}, "persistence"),
        ({"lacunarity": 0.5}, "lacunarity"),
        ({"h": 0.0}, "h"),
        ({"h": 0.3}, "whole number"),
        ({"bounds": (1, 0, 0, 1)}, "x_min < x_max"),
        ({"bounds": (0, 1, 0)}, "4 finite"),
        ({"bounds": (0, np.nan, 0, 1)}, "4 finite"),
        ({"bounds": (0.0, 1.0, 1.0, 0.0)}, "y_min < y_max"),
        ({"bounds": (0.0, 1.0, 0.0, np.inf)}, "4 finite"),
        ({"scale": 10**400}, "invalid scale"),  # beyond float: a ValueError, not Overflow
        # plain floats and ints just outside the ranges (the checks' fast path)
        ({"octaves": True}, "octaves"),
        ({"seed": 2**63}, "seed"),
        ({"scale": float("nan")}, "invalid scale"),
        ({"scale": float("inf")}, "invalid scale"),
        ({"persistence": 0.0}, "persistence"),
        ({"lacunarity": 16.5}, "lacunarity"),
        ({"h": float("inf")}, "invalid h"),
        ({"h": "0.25"}, "not a number"),
        # at lacunarity 1 the range check cannot bound the octaves: the cap does
        ({"octaves": 65, "lacunarity": 1.0}, "octaves=65"),
        (
            {"octaves": np.int64(2**63 - 1), "lacunarity": 1.0},
            r"octaves=np.int64\(9223372036854775807\)",
        ),
        ({"octaves": 2**64, "lacunarity": 1.0}, "octaves=18446744073709551616"),
    ],
)
def test_perlin_bad_arguments(kwargs, match):
    args = {"bounds": SMALL, **kwargs}
    with pytest.raises(ValueError, match=match):
        PerlinTerrain(**args)


def test_perlin_numbers_of_any_real_type_make_the_same_terrain():
    plain = PerlinTerrain(bounds=SMALL, octaves=3, seed=7, scale=2.0, h=0.25)
    other = PerlinTerrain(
        bounds=SMALL, octaves=np.int64(3), seed=np.uint32(7), scale=2, h=np.float32(0.25)
    )
    assert plain.grid_values.tobytes() == other.grid_values.tobytes()


def test_grid_axes():
    x, y = grid_axes((-1, 1, 0, 0.5), 0.25)
    np.testing.assert_allclose(x, np.linspace(-1, 1, 9))
    np.testing.assert_allclose(y, np.linspace(0, 0.5, 3))
    for h in (-0.1, np.inf, np.nan, 10**400):
        with pytest.raises(ValueError, match="positive"):
            grid_axes((0, 1, 0, 1), h)


# ---------------------------------------------------------------- raster


def test_raster_terrain_matches_regular_grid_interpolator():
    rng = np.random.default_rng(5)
    x = np.cumsum(rng.uniform(0.1, 0.5, 9))  # non-uniform axes are allowed for rasters
    y = np.cumsum(rng.uniform(0.1, 0.5, 7))
    values = rng.uniform(0, 1, (9, 7))
    terrain = RasterTerrain(values, x, y)
    reference = RegularGridInterpolator((x, y), values, method="linear")
    px = rng.uniform(x[0] - 1, x[-1] + 1, 3000)
    py = rng.uniform(y[0] - 1, y[-1] + 1, 3000)
    # outside the raster: the nearest border point
    clipped = np.stack([np.clip(px, x[0], x[-1]), np.clip(py, y[0], y[-1])], axis=-1)
    np.testing.assert_allclose(terrain(px, py), reference(clipped), rtol=0, atol=1e-14)
    assert terrain(px.reshape(30, 100), py.reshape(30, 100)).shape == (30, 100)
    for k in range(20):
        assert terrain.value_at(px[k], py[k]) == pytest.approx(reference(clipped[k])[0], abs=1e-14)
    gx, gy = np.meshgrid(x, y, indexing="ij")
    np.testing.assert_allclose(terrain(gx, gy), values, atol=1e-15)
    assert terrain.bounds == (x[0], x[-1], y[0], y[-1])


def test_a_rasters_lipschitz_constant_bounds_its_slopes_and_is_reached_at_a_corner():
    """Against finite differences of scipy's bilinear interpolation: no slope inside a cell
    exceeds the constant, and the steepest cell's corner (nearly) reaches it."""
    rng = np.random.default_rng(8)
    for _ in range(20):
        nx, ny = rng.integers(2, 12, 2)
        x = np.cumsum(rng.uniform(0.05, 0.5, nx))
        y = np.cumsum(rng.uniform(0.05, 0.5, ny))
        values = rng.uniform(0, 1, (nx, ny)) ** rng.uniform(0.3, 3)
        bound = raster_lipschitz(values, x, y)
        reference = RegularGridInterpolator((x, y), values, method="linear")
        steepest = 0.0
        for i, j in itertools.product(range(nx - 1), range(ny - 1)):
            for tu, tv in itertools.product((1e-4, 0.3, 1 - 1e-4), repeat=2):
                px = x[i] + tu * (x[i + 1] - x[i])
                py = y[j] + tv * (y[j + 1] - y[j])
                d = 1e-5 * min(x[i + 1] - x[i], y[j + 1] - y[j])  # inside the cell
                gx = (reference([[px + d, py]]) - reference([[px - d, py]]))[0] / (2 * d)
                gy = (reference([[px, py + d]]) - reference([[px, py - d]]))[0] / (2 * d)
                steepest = max(steepest, float(np.hypot(gx, gy)))
        assert steepest <= bound * (1 + 1e-6)
        assert steepest >= bound * (1 - 1e-3)  # (1e-4 of a cell from its corners)


def test_a_rasters_lipschitz_constant_is_the_per_cell_formula_bitwise():
    """The compiled constant equals the per-cell formula written with numpy arrays (the
    same rounding), ties and two-node axes included."""
    rng = np.random.default_rng(9)
    for k in range(300):
        nx, ny = rng.integers(2, 30, 2)
        values = rng.uniform(0, 1, (nx, ny))
        if k % 3 == 0:  # many equal slopes
            values = np.round(values * 4) / 4
        x = np.cumsum(rng.uniform(0.01, 1.0, nx))
        y = np.cumsum(rng.uniform(0.01, 1.0, ny))
        gx = np.abs(np.diff(values, axis=0)) / np.diff(x)[:, None]
        gy = np.abs(np.diff(values, axis=1)) / np.diff(y)[None, :]
        slopes = np.hypot(np.maximum(gx[:, 1:], gx[:, :-1]), np.maximum(gy[1:, :], gy[:-1, :]))
        assert raster_lipschitz(values, x, y) == float(slopes.max()) * (1.0 + 1e-12)


def test_bilinear_at_matches_regular_grid_interpolator_on_a_uniform_grid():
    rng = np.random.default_rng(6)
    h, x0, y0 = 0.3, -1.2, 0.4
    values = rng.uniform(0, 1, (11, 8))
    x, y = x0 + h * np.arange(11), y0 + h * np.arange(8)
    reference = RegularGridInterpolator((x, y), values, method="linear")
    points = np.column_stack(
        [rng.uniform(x[0] - 1, x[-1] + 1, 500), rng.uniform(y[0] - 1, y[-1] + 1, 500)]
    )
    points = np.vstack([points, [[x[-1], y[-1]], [x[0], y[-1]], [x[3], y[5]]]])  # nodes
    clipped = np.column_stack(
        [np.clip(points[:, 0], x[0], x[-1]), np.clip(points[:, 1], y[0], y[-1])]
    )
    expected = reference(clipped)
    for (px, py), want in zip(points, expected, strict=True):
        value, _, _ = bilinear_value_and_gradient_at(values, x0, y0, 1.0 / h, px, py)
        assert value == pytest.approx(want, abs=1e-14)


def test_map_terrain_is_bilinear():
    traversability_map, _ = TraversabilityMap.perlin(octaves=2, seed=0, h=0.5, bounds=SMALL)
    terrain = traversability_map.terrain()
    assert isinstance(terrain, RasterTerrain)
    assert terrain(0.25, 0.25) == pytest.approx(
        traversability_map.values[4:6, 2:4].mean(), abs=1e-14
    )


# ---------------------------------------------------------------- elevation


def brute_force_traversability(z, h, slope_limit, roughness_limit, step_limit, window):
    """Per-node least-squares plane fit on the window (the documented border rules)."""
    r = window // 2
    padded = np.pad(z, r, mode="reflect", reflect_type="odd")  # linear extrapolation
    offsets = (np.arange(window) - r) * h
    u, v = np.meshgrid(offsets, offsets, indexing="ij")
    design = np.column_stack([np.ones(u.size), u.ravel(), v.ravel()])
    out = np.empty_like(z)
    for i, j in np.ndindex(z.shape):
        patch = padded[i : i + window, j : j + window].ravel()
        coef, *_ = np.linalg.lstsq(design, patch, rcond=None)
        slope = np.hypot(coef[1], coef[2])
        roughness = np.sqrt(np.mean((patch - design @ coef) ** 2))
        real = z[max(i - r, 0) : i + r + 1, max(j - r, 0) : j + r + 1]
        step = real.max() - real.min()
        out[i, j] = max(slope / slope_limit, roughness / roughness_limit, step / step_limit)
    return np.clip(out, 0, 1)


@pytest.mark.parametrize("window", [3, 5])
def test_elevation_matches_brute_force_plane_fit(window):
    rng = np.random.default_rng(11)
    h = 0.2
    x = np.arange(12) * h
    y = np.arange(10) * h
    gx, gy = np.meshgrid(x, y, indexing="ij")
    z = 0.08 * np.sin(2 * gx) * np.cos(3 * gy) + 0.005 * rng.standard_normal(gx.shape)
    limits = {"slope_limit": 0.8, "roughness_limit": 0.02, "step_limit": 0.5}
    expected = brute_force_traversability(z, h, window=window, **limits)
    got = elevation_to_traversability(z, h, window=window, **limits)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
    assert 0.05 < got.mean() < 0.95  # no trivial saturation: every term matters somewhere
    # each term on its own, with the other limits out of reach
    for term in limits:
        one = {k: (v if k == term else 1e6) for k, v in limits.items()}
        np.testing.assert_allclose(
            elevation_to_traversability(z, h, window=window, **one),
            brute_force_traversability(z, h, window=window, **one),
            rtol=0,
            atol=1e-9,
        )


def test_elevation_flat_and_tilted_planes():
    h = 0.1
    assert np.all(elevation_to_traversability(np.full((8, 9), 1234.5), h) == 0.0)
    x = np.arange(8) * h
    y = np.arange(9) * h
    gx, gy = np.meshgrid(x, y, indexing="ij")
    plane = 500.0 + 0.2 * gx - 0.15 * gy
    t = elevation_to_traversability(plane, h, slope_limit=0.5, step_limit=10.0)
    np.testing.assert_allclose(t, np.hypot(0.2, 0.15) / 0.5, rtol=1e-9)  # border included
    steep = elevation_to_traversability(10 * plane, h, slope_limit=0.5, step_limit=10.0)
    assert np.all(steep == 1.0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"heights": np.zeros(5)}, "2-D"),
        ({"heights": np.full((3, 3), np.nan)}, "NaN"),
        ({"h": 0.0}, "h must be"),
        ({"slope_limit": 0.0}, "slope_limit"),
        ({"roughness_limit": -1.0}, "roughness_limit"),
        ({"step_limit": np.inf}, "step_limit"),
        ({"window": 4}, "odd"),
        ({"window": 1}, "odd"),
        ({"window": 9}, "too large"),
    ],
)
def test_elevation_bad_arguments(kwargs, match):
    args = {"heights": np.zeros((4, 4)), "h": 0.1, **kwargs}
    with pytest.raises(ValueError, match=match):
        elevation_to_traversability(**args)


# ---------------------------------------------------------------- map files


@pytest.fixture(scope="module")
def small_map():
    return TraversabilityMap.perlin(octaves=3, seed=8, h=0.25, bounds=SMALL)[0]


def test_map_is_immutable(small_map):
    with pytest.raises(ValueError):
        small_map.values[0, 0] = 0.5
    with pytest.raises(AttributeError):
        small_map.h = 1.0  # type: ignore[misc]


def test_save_load_round_trip_bitwise(small_map, tmp_path):
    path = tmp_path / "sub" / "map.npz"
    small_map.save(path)
    loaded = TraversabilityMap.load(path)
    for name in ("values", "x", "y"):
        assert getattr(loaded, name).tobytes() == getattr(small_map, name).tobytes()
    assert loaded.params == json.loads(json.dumps(small_map.params))
    with np.load(path, allow_pickle=False) as data:  # readable by anyone without pickle
        assert set(data.files) == {"x", "y", "T", "params"}
    assert [p.name for p in path.parent.iterdir()] == ["map.npz"]  # no temporary left


def write_npz(path: Path, **arrays) -> Path:
    np.savez(path, **arrays)
    return path


def test_load_malformed_files(small_map, tmp_path):
    x, y, t = small_map.x, small_map.y, np.array(small_map.values)
    (tmp_path / "random.npz").write_bytes(np.random.default_rng(0).bytes(500))
    nan = t.copy()
    nan[1, 1] = np.nan
    cases = {
        tmp_path / "random.npz": "malformed",
        write_npz(tmp_path / "no_t.npz", x=x, y=y): "missing arrays \\['T'\\]",
        write_npz(tmp_path / "shape.npz", x=x, y=y, T=t.T): "shape",
        write_npz(tmp_path / "nan.npz", x=x, y=y, T=nan): "NaN",
        write_npz(tmp_path / "axis.npz", x=x[::-1], y=y, T=t): "increasing",
        write_npz(tmp_path / "range.npz", x=x, y=y, T=t * 2 - 0.5): "\\[0, 1\\]",
        write_npz(tmp_path / "text.npz", x=np.array(["a", "b"]), y=y, T=t): "malformed",
        write_npz(tmp_path / "params.npz", x=x, y=y, T=t, params=np.array("[1, 2]")): "mapping",
        write_npz(tmp_path / "badjson.npz", x=x, y=y, T=t, params=np.array("{")): "malformed",
    }
    for path, match in cases.items():
        with pytest.raises(ValueError, match=match) as info:
            TraversabilityMap.load(path)
        assert path.name in str(info.value)
    with pytest.raises(FileNotFoundError):
        TraversabilityMap.load(tmp_path / "absent.npz")


def test_save_is_atomic(small_map, tmp_path):
    # the target exists as a directory: the final rename fails, nothing is left behind
    target = tmp_path / "taken.npz"
    target.mkdir()
    with pytest.raises(OSError):
        small_map.save(target)
    assert target.is_dir() and sorted(p.name for p in tmp_path.iterdir()) == ["taken.npz"]

    # a write that fails half-way leaves a previous file untouched and no temporary
    path = tmp_path / "map.npz"
    small_map.save(path)
    before = path.read_bytes()

    def failing(handle):
        handle.write(b"partial")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write(path, failing)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map.npz", "taken.npz"]


def test_map_validation(small_map):
    x, y, t = small_map.x, small_map.y, small_map.values
    with pytest.raises(ValueError, match="\\[0, 1\\]"):
        TraversabilityMap(t + 0.5, x, y)
    with pytest.raises(ValueError, match="JSON"):
        TraversabilityMap(t, x, y, {"bad": object()})
    with pytest.raises(ValueError, match="mapping"):
        TraversabilityMap(t, x, y, [1, 2])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="uniform"):
        TraversabilityMap(t[:, :4], x, np.array([0.0, 1.0, 2.0, 3.0]))


# ---------------------------------------------------------------- images


def image_grid():
    """A 5 x 7 (rows x columns) ramp: distinct values, orientation recoverable."""
    rows, cols = 5, 7
    return np.arange(rows * cols, dtype=float).reshape(rows, cols) / (rows * cols - 1)


@pytest.mark.parametrize("kind", ["8bit", "16bit", "float"])
def test_image_as_traversability(tmp_path, kind):
    unit = image_grid()
    if kind == "8bit":
        pixels = np.round(unit * 255).astype(np.uint8)
        path, expected, tol = tmp_path / "map.png", pixels / 255.0, 1e-15
    elif kind == "16bit":
        pixels = np.round(unit * 65535).astype(np.uint16)
        path, expected, tol = tmp_path / "map.png", pixels / 65535.0, 1e-15
    else:
        pixels = unit.astype(np.float32)
        path, expected, tol = tmp_path / "map.tif", pixels.astype(float), 0.0
    Image.fromarray(pixels).save(path)
    bounds = (10.0, 13.0, -1.0, 1.0)  # 7 columns over 3 m, 5 rows over 2 m: h = 0.5
    m = TraversabilityMap.from_image(path, bounds)
    assert m.shape == (7, 5) and m.h == pytest.approx(0.5) and m.bounds == pytest.approx(bounds)
    # top row is y_max, left column is x_min
    assert m.values[0, -1] == pytest.approx(expected[0, 0], abs=tol)
    assert m.values[-1, 0] == pytest.approx(expected[-1, -1], abs=tol)
    np.testing.assert_allclose(m.values, expected[::-1, :].T, atol=tol)


def test_image_as_dem(tmp_path):
    # a tilted plane of heights (rise 0.2 m per metre along x) written as a 16-bit PNG
    cols, rows, h = 9, 6, 0.25
    x = np.arange(cols) * h
    heights = np.tile(0.2 * x, (rows, 1))  # image rows are y, columns x
    pixels = np.round(heights / heights.max() * 65535).astype(np.uint16)
    Image.fromarray(pixels).save(tmp_path / "dem.png")
    bounds = (0.0, (cols - 1) * h, 0.0, (rows - 1) * h)
    m = TraversabilityMap.from_image(
        tmp_path / "dem.png",
        bounds,
        kind="dem",
        height_range=(0.0, heights.max()),
        slope_limit=0.4,
        step_limit=5.0,
    )
    np.testing.assert_allclose(m.values, 0.5, atol=1e-4)  # slope 0.2 / limit 0.4
    assert m.params["generator"] == "image:dem" and m.params["slope_limit"] == 0.4
    # float TIFF DEM, heights in metres, with a bump in the top-left corner (x_min, y_max)
    dem = np.zeros((rows, cols), dtype=np.float32)
    dem[0, 0] = 1.0
    Image.fromarray(dem).save(tmp_path / "dem.tif")
    bumpy = TraversabilityMap.from_image(tmp_path / "dem.tif", bounds, kind="dem")
    assert bumpy.values[0, -1] == 1.0 and bumpy.values[-1, 0] == pytest.approx(0.0, abs=1e-12)


def test_image_errors(tmp_path):
    Image.fromarray(np.zeros((5, 7), np.uint8)).save(tmp_path / "ok.png")
    with pytest.raises(ValueError, match="unequal spacing"):
        TraversabilityMap.from_image(tmp_path / "ok.png", (0.0, 3.0, 0.0, 3.0))
    with pytest.raises(ValueError, match="x_min < x_max"):
        TraversabilityMap.from_image(tmp_path / "ok.png", (3.0, 0.0, 0.0, 2.0))
    with pytest.raises(ValueError, match="4 finite"):
        TraversabilityMap.from_image(tmp_path / "ok.png", (0.0, 3.0))
    with pytest.raises(ValueError, match="kind"):
        TraversabilityMap.from_image(tmp_path / "ok.png", (0, 3, 0, 2), kind="height")
    Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(tmp_path / "rgb.png")
    with pytest.raises(ValueError, match="grayscale"):
        TraversabilityMap.from_image(tmp_path / "rgb.png", (0, 3, 0, 3))
    Image.fromarray(np.zeros((4, 4), np.uint8)).convert("P").save(tmp_path / "palette.png")
    with pytest.raises(ValueError, match="grayscale"):
        TraversabilityMap.from_image(tmp_path / "palette.png", (0, 3, 0, 3))
    Image.fromarray(np.arange(1024, dtype=np.uint16).reshape(32, 32)).save(tmp_path / "ok16.png")
    (tmp_path / "cut.png").write_bytes((tmp_path / "ok16.png").read_bytes()[:80])
    with pytest.raises(ValueError, match="unreadable image"):
        TraversabilityMap.from_image(tmp_path / "cut.png", (0, 3, 0, 3))
    (tmp_path / "junk.png").write_bytes(b"not an image at all")
    with pytest.raises(ValueError, match="not a readable image"):
        TraversabilityMap.from_image(tmp_path / "junk.png", (0, 3, 0, 3))
    Image.fromarray(np.full((4, 4), 2.0, np.float32)).save(tmp_path / "big.tif")
    with pytest.raises(ValueError, match="\\[0, 1\\]"):
        TraversabilityMap.from_image(tmp_path / "big.tif", (0, 3, 0, 3))
    with pytest.raises(FileNotFoundError):
        TraversabilityMap.from_image(tmp_path / "absent.png", (0, 3, 0, 3))
