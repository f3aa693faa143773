"""Terrains from elevation data: the real-terrain family, its splits, a user's DEM."""

from __future__ import annotations

import itertools
import math
import sys

import gymnasium as gym
import numpy as np
import pytest

import trav_env  # noqa: F401  (registers the envs)
from trav_env.dem import (
    BAND_SPLITS,
    DEM_TILES,
    FAMILY_LIMITS,
    DemLimits,
    DemSplit,
    TerrainMix,
    dem_window,
    metres_per_degree,
    read_dem,
    split_windows,
    tile_bands,
    window_truth,
)
from trav_env.maps import RasterTerrain, TraversabilityMap, elevation_to_traversability
from trav_env.suites import DEM_SPLITS, SUITES, suite_episode

BOUNDS = (-7.5, 7.5, -7.5, 7.5)
SMALL = (0.0, 4.0, 0.0, 3.0)  # a small domain for the user-DEM tests


def surface(east, north):
    """A smooth bicubic elevation, metres: a bicubic spline reproduces it exactly."""
    return 50.0 + 0.12 * east - 0.05 * north + 2e-3 * east * north - 3e-4 * east**2 * north


def raster(n_rows, n_cols, cell):
    """``surface`` on a raster ``[row, col]``, row 0 at the north edge."""
    east = cell * np.arange(n_cols)
    north = cell * np.arange(n_rows)[::-1]
    return surface(east[None, :], north[:, None])


def by_hand(corner, bounds, h, scale, limits):
    """The documented truth, computed independently: ``surface`` (in the raster's metres
    from its south-west node) at the fine nodes and ``r`` nodes beyond, scaled by ``scale``,
    :func:`elevation_to_traversability` with the footprint window, cropped; the map is the
    fine raster at every ``fine``-th node."""
    fine = limits.fine
    hf = h / fine
    w = limits.window_nodes(h)
    r = w // 2
    nx = round((bounds[1] - bounds[0]) / hf) + 1
    ny = round((bounds[3] - bounds[2]) / hf) + 1
    ex = hf * np.arange(-r, nx + r)
    ey = hf * np.arange(-r, ny + r)
    east = corner[0] + ex / scale
    north = corner[1] + ey / scale
    z = scale * surface(east[:, None], north[None, :])
    t = elevation_to_traversability(
        z,
        hf,
        slope_limit=limits.slope_limit,
        roughness_limit=limits.roughness_limit,
        step_limit=limits.step_limit,
        window=w,
    )[r : r + nx, r : r + ny]
    return t, t[::fine, ::fine]


LIMITS = DemLimits(slope_limit=0.3, roughness_limit=0.004, step_limit=0.1, footprint=0.4, fine=4)


# ---------------------------------------------------------------- geodesy


def test_metres_per_degree_matches_reference_values():
    # reference lengths of a degree on WGS 84 (e.g. the NGA's calculator)
    east, north = metres_per_degree(45.0)
    assert east == pytest.approx(78846.8, abs=1.0)
    assert north == pytest.approx(111131.7, abs=1.0)
    east, north = metres_per_degree(0.0)
    assert east == pytest.approx(111319.5, abs=1.0)
    assert north == pytest.approx(110574.3, abs=1.0)


# ---------------------------------------------------------------- splits


def test_bands_partition_each_tile():
    for name in DEM_TILES:
        bands = tile_bands(name)
        assert len(bands) == len(BAND_SPLITS)
        tile = DEM_TILES[name]
        axis = 0 if tile.band_axis == "x" else 1
        sizes = [grid.elevation.shape[axis] for grid, _ in bands]
        whole = sum(sizes)
        rows, cols = {"jacksboro": (344, 403), "topobathy": (91, 120)}[name]
        assert whole == (cols if tile.band_axis == "x" else rows)
        # consecutive, non-overlapping: each band starts one cell after the last one ends
        cell = bands[0][0].x[1] if axis == 0 else bands[0][0].y[1]
        for (a, start_a), (_, start_b) in itertools.pairwise(bands):
            end_a = start_a + (a.extent[0] if axis == 0 else a.extent[1])
            assert start_b == pytest.approx(end_a + cell)


def test_no_window_of_one_split_overlaps_another_splits():
    windows = {s: split_windows(s, BOUNDS) for s in DEM_SPLITS}
    assert all(len(w) >= 40 for w in windows.values()), {k: len(v) for k, v in windows.items()}
    for a, b in itertools.combinations(DEM_SPLITS, 2):
        for wa in windows[a]:
            for wb in windows[b]:
                if wa.tile != wb.tile:
                    continue
                # the footprint grown by the neighbourhood the truth reads beyond it
                margin = 0.5 * FAMILY_LIMITS.footprint / DEM_TILES[wa.tile].scale
                fa, fb = wa.footprint(margin), wb.footprint(margin)
                overlap = fa[0] < fb[1] and fb[0] < fa[1] and fa[2] < fb[3] and fb[2] < fa[3]
                assert not overlap, (a, wa, b, wb)
                assert wa.band != wb.band


def test_windows_lie_in_their_band_of_their_split():
    for split in DEM_SPLITS:
        for w in split_windows(split, BOUNDS):
            grid, _ = tile_bands(w.tile)[w.band]
            assert f"dem-{BAND_SPLITS[w.band]}" == split
            margin = 0.5 * FAMILY_LIMITS.footprint / DEM_TILES[w.tile].scale
            assert w.corner[0] - margin >= -1e-9 and w.corner[1] - margin >= -1e-9
            assert w.corner[0] + w.extent[0] + margin <= grid.extent[0] + 1e-6
            assert w.corner[1] + w.extent[1] + margin <= grid.extent[1] + 1e-6
            scale = DEM_TILES[w.tile].scale
            assert w.extent == pytest.approx((15.0 / scale, 15.0 / scale))


def test_dem_suites_are_reproducible_and_named():
    assert set(DEM_SPLITS) <= set(SUITES)
    overrides, seed = suite_episode("dem-test", 7)
    assert seed == 7 and overrides["terrain_seeds"] == "dem-test"
    a = gym.make("trav_env:TravNav-v1", **overrides)
    b = gym.make("trav_env:TravNav-v1", **overrides)
    names = set()
    for i in range(3):
        a.reset(seed=i)
        b.reset(seed=5)
        b.reset(seed=i)
        sa, sb = a.unwrapped.scenario, b.unwrapped.scenario
        assert sa.name == sb.name and sa.name.startswith("dem-")
        np.testing.assert_array_equal(sa.start, sb.start)
        np.testing.assert_array_equal(sa.goal, sb.goal)
        np.testing.assert_array_equal(sa.map.values, sb.map.values)
        names.add(sa.name)
        test_names = {w.name for w in split_windows("dem-test", BOUNDS)}
        assert sa.name in test_names
    assert len(names) > 1


def test_family_scenario_is_solvable_and_truth_matches_map():
    env = gym.make("trav_env:TravNav-v1", terrain_seeds="dem-val")
    c = env.unwrapped.config
    for i in range(3):
        env.reset(seed=i)
        sc = env.unwrapped.scenario
        assert isinstance(sc.terrain, RasterTerrain)
        # the map is the truth at its nodes, and the truth is finer than the map
        gx, gy = np.meshgrid(sc.map.x, sc.map.y, indexing="ij")
        np.testing.assert_array_equal(sc.terrain(gx, gy), sc.map.values)
        assert sc.terrain.x.size == (sc.map.x.size - 1) * FAMILY_LIMITS.fine + 1
        for p in (sc.start, sc.goal):
            i_, j_ = np.argmin(abs(sc.map.x - p[0])), np.argmin(abs(sc.map.y - p[1]))
            assert sc.map.values[i_, j_] < c["tau0"]
        assert math.dist(sc.start[:2], sc.goal[:2]) >= c["min_distance"]


def test_family_truth_lipschitz_bound_holds():
    window = split_windows("dem-train", BOUNDS)[5]
    _, terrain = window_truth(window, BOUNDS, 0.2)
    bound = terrain.compiled().lipschitz
    rng = np.random.default_rng(0)
    p = rng.uniform(-7.5, 7.5, size=(4000, 2))
    q = p + rng.normal(scale=0.02, size=p.shape)
    slope = np.abs(terrain(p[:, 0], p[:, 1]) - terrain(q[:, 0], q[:, 1])) / np.hypot(*(p - q).T)
    assert slope.max() <= bound
    assert slope.max() > 0.3 * bound  # the bound is not vacuous


def test_family_has_obstacles_but_is_mostly_drivable():
    nta, free = [], []
    for window in split_windows("dem-train", BOUNDS)[::25]:
        m, _ = window_truth(window, BOUNDS, 0.2)
        nta.append(np.mean(m.values > 0.9))
        free.append(np.mean(m.values < 0.9))
    assert 0.005 < np.mean(nta) < 0.3
    assert np.mean(free) > 0.7


def test_terrain_mix_draws_both_families():
    env = gym.make("trav_env:TravNav-v1", terrain_seeds="train:50+dem-train")
    seeds = env.unwrapped.config["terrain_seeds"]
    assert isinstance(seeds, TerrainMix) and str(seeds) == "train:50+dem-train"
    assert seeds.parts[0] == range(0, 50) and seeds.parts[1] == DemSplit("dem-train")
    kinds = set()
    for i in range(12):
        env.reset(seed=i)
        kinds.add(env.unwrapped.scenario.name.split("-")[0])
    assert kinds == {"random", "dem"}


@pytest.mark.parametrize(
    "value, match",
    [
        ("dem-foo", "unknown DEM split"),
        ("train+", "parts joined"),
        ("train+dem-bar", "unknown DEM split"),
        ("train+nope", "unknown seed split"),
        ("dem-test:5", "unknown DEM split"),
    ],
)
def test_bad_family_names(value, match):
    with pytest.raises(ValueError, match=match):
        gym.make("trav_env:TravNav-v1", terrain_seeds=value)


def test_bounds_too_large_for_the_family():
    with pytest.raises(ValueError, match="too large for the windows of dem-test"):
        gym.make(
            "trav_env:TravNav-v1",
            terrain_seeds="dem-test",
            bounds=(-100.0, 100.0, -100.0, 100.0),
            h=1.0,
        )


# ---------------------------------------------------------------- the truth of a window


def test_window_truth_is_the_documented_operator_npy(tmp_path):
    cell = 2.0
    path = tmp_path / "dem.npy"
    np.save(path, raster(30, 40, cell))
    scale, offset, h = 0.25, (11.0, 9.0), 0.1
    m, terrain = dem_window(
        path, cell, bounds=SMALL, h=h, scale=scale, offset=offset, **vars_of(LIMITS)
    )
    fine, coarse = by_hand(offset, SMALL, h, scale, LIMITS)
    np.testing.assert_allclose(terrain.values, fine, atol=1e-9)
    np.testing.assert_allclose(m.values, coarse, atol=1e-9)
    assert 0.05 < m.values.mean() < 0.95  # the terms matter
    # from_dem gives the same map
    again = TraversabilityMap.from_dem(
        path, cell, bounds=SMALL, h=h, scale=scale, offset=offset, **vars_of(LIMITS)
    )
    np.testing.assert_array_equal(again.values, m.values)
    assert again.params["generator"] == "dem" and again.params["source"] == "dem.npy"


def vars_of(limits):
    return {
        k: getattr(limits, k)
        for k in ("slope_limit", "roughness_limit", "step_limit", "footprint", "fine")
    }


def test_slopes_are_kept_by_the_scaling(tmp_path):
    # a plane of slope 0.2 stays 0.2 at any scale: T = 0.2 / slope_limit everywhere
    cell = 5.0
    east = cell * np.arange(50)
    north = cell * np.arange(40)[::-1]
    plane = 300.0 + 0.12 * east[None, :] + 0.16 * north[:, None]
    path = tmp_path / "plane.npy"
    np.save(path, plane)
    for scale in (0.02, 0.05):
        m = TraversabilityMap.from_dem(
            path, cell, bounds=SMALL, h=0.1, scale=scale, step_limit=10.0
        )
        np.testing.assert_allclose(m.values, 0.2 / DemLimits().slope_limit, atol=1e-9)


def test_centred_window_by_default(tmp_path):
    cell = 2.0
    path = tmp_path / "dem.npz"
    np.savez(path, elevation=raster(30, 40, cell))
    scale, h = 0.25, 0.1
    m = TraversabilityMap.from_dem(path, cell, bounds=SMALL, h=h, scale=scale, **vars_of(LIMITS))
    extent = (4.0 / scale, 3.0 / scale)
    centre = ((0.5 * (39 * cell - extent[0])), (0.5 * (29 * cell - extent[1])))
    _, coarse = by_hand(centre, SMALL, h, scale, LIMITS)
    np.testing.assert_allclose(m.values, coarse, atol=1e-9)


def test_nodata_is_non_traversable(tmp_path):
    cell = 2.0
    z = raster(30, 40, cell)
    z[12:15, 18:21] = -9999.0  # rows from the north, columns from the west
    path = tmp_path / "holes.npy"
    np.save(path, z)
    scale, offset, h = 0.25, (11.0, 9.0), 0.1
    _, terrain = dem_window(
        path, cell, bounds=SMALL, h=h, scale=scale, offset=offset, nodata=-9999.0, **vars_of(LIMITS)
    )
    # a no-data node: east 19 * cell, north (29 - 13) * cell in the raster's metres
    hole = ((19 * cell - offset[0]) * scale, ((29 - 13) * cell - offset[1]) * scale)
    assert terrain.value_at(*hole) == 1.0
    # away from the hole the elevation term alone, as by hand
    fine, _ = by_hand(offset, SMALL, h, scale, LIMITS)
    far = np.hypot(*np.meshgrid(terrain.x - hole[0], terrain.y - hole[1], indexing="ij")) > 2.5
    np.testing.assert_allclose(terrain.values[far], fine[far], atol=1e-9)


# ---------------------------------------------------------------- GeoTIFF

rasterio = pytest.importorskip("rasterio")


def write_tiff(path, rows, transform=None, crs=None, nodata=None):
    from rasterio.transform import from_origin

    transform = transform or from_origin(0.0, rows.shape[0] * 2.0, 2.0, 2.0)
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        height=rows.shape[0],
        width=rows.shape[1],
        count=1,
        dtype="float32" if rows.dtype == np.float32 else "float64",
        transform=transform,
        crs=crs,
        nodata=nodata,
    ) as dst:
        dst.write(rows, 1)


def test_geotiff_projected_crs_matches_the_array(tmp_path):
    from rasterio.transform import from_origin

    cell = 2.0
    z = raster(30, 40, cell)
    path = tmp_path / "dem.tif"
    write_tiff(path, z, from_origin(500000.0, 4100000.0, cell, cell), crs="EPSG:32617")
    scale, offset, h = 0.25, (11.0, 9.0), 0.1
    m = TraversabilityMap.from_dem(
        path, bounds=SMALL, h=h, scale=scale, offset=offset, **vars_of(LIMITS)
    )
    _, coarse = by_hand(offset, SMALL, h, scale, LIMITS)
    np.testing.assert_allclose(m.values, coarse, atol=1e-9)


def test_geotiff_without_crs_needs_a_cell_size(tmp_path):
    z = raster(30, 40, 2.0)
    path = tmp_path / "nocrs.tif"
    write_tiff(path, z)
    with pytest.raises(ValueError, match="no CRS"):
        TraversabilityMap.from_dem(path, bounds=SMALL, h=0.1, scale=0.25)
    m = TraversabilityMap.from_dem(path, 2.0, bounds=SMALL, h=0.1, scale=0.25, **vars_of(LIMITS))
    centre = (0.5 * (78.0 - 16.0), 0.5 * (58.0 - 12.0))
    np.testing.assert_allclose(m.values, by_hand(centre, SMALL, 0.1, 0.25, LIMITS)[1], atol=1e-9)


def test_geotiff_geographic_crs_cell_from_latitude(tmp_path):
    from rasterio.transform import from_origin

    # 3 arc-seconds at latitude ~45: the cell in metres is metres_per_degree's
    deg = 1.0 / 1200.0
    rows = np.zeros((40, 50))
    path = tmp_path / "geo.tif"
    write_tiff(path, rows, from_origin(7.0, 45.0 + 20 * deg, deg, deg), crs="EPSG:4326")
    grid, _ = read_dem(path)
    east, north = metres_per_degree(45.0)
    assert grid.x[1] == pytest.approx(deg * east, rel=1e-6)
    assert grid.y[1] == pytest.approx(deg * north, rel=1e-6)
    assert deg * east == pytest.approx(65.7, abs=0.1)  # about 66 m east, 93 m north
    assert deg * north == pytest.approx(92.6, abs=0.1)


def test_geotiff_nodata_and_windowed_read(tmp_path, monkeypatch):
    cell = 2.0
    east, north = cell * np.arange(400), cell * np.arange(300)[::-1]
    z = (100.0 + 0.05 * east[None, :] + 0.03 * north[:, None]).astype(np.float32)
    z[149:152, 197:200] = -32768.0
    path = tmp_path / "big.tif"
    write_tiff(path, z, crs="EPSG:32617", nodata=-32768.0)
    from rasterio.io import DatasetReader

    windows = []
    read = DatasetReader.read

    def spy(self, *args, **kwargs):
        windows.append(kwargs.get("window"))
        return read(self, *args, **kwargs)

    monkeypatch.setattr(DatasetReader, "read", spy)
    m, terrain = dem_window(path, bounds=SMALL, h=0.1, scale=0.25)
    assert len(windows) == 1 and windows[0].width < 40 and windows[0].height < 30
    # the centred window holds the hole: its nodes are non-traversable
    centre = (0.5 * (399 * cell - 16.0), 0.5 * (299 * cell - 12.0))
    hole = ((198 * cell - centre[0]) * 0.25, ((299 - 150) * cell - centre[1]) * 0.25)
    assert SMALL[0] < hole[0] < SMALL[1] and SMALL[2] < hole[1] < SMALL[3]
    assert terrain.value_at(*hole) == 1.0
    assert np.mean(m.values < 1.0) > 0.8
    # a plane: its slope term, or its step over the footprint if larger (default limits)
    d = DemLimits()
    plane = max(math.hypot(0.05, 0.03) / d.slope_limit, (0.05 + 0.03) * d.footprint / d.step_limit)
    for far in ((3.8, 0.2), (3.8, 2.8), (0.2, 0.2)):
        assert terrain.value_at(*far) == pytest.approx(plane, rel=1e-3)  # float32 heights


def test_geotiff_all_nodata(tmp_path):
    path = tmp_path / "empty.tif"
    write_tiff(path, np.full((20, 20), -1.0), crs="EPSG:32617", nodata=-1.0)
    with pytest.raises(ValueError, match="every cell of the DEM window is no-data"):
        TraversabilityMap.from_dem(path, bounds=SMALL, h=0.1, scale=0.25)


def test_missing_rasterio_is_one_clear_error(tmp_path, monkeypatch):
    path = tmp_path / "dem.tif"
    write_tiff(path, raster(20, 20, 2.0), crs="EPSG:32617")
    monkeypatch.setitem(sys.modules, "rasterio", None)
    with pytest.raises(ModuleNotFoundError, match=r'pip install "trav-env\[geo\]"') as err:
        TraversabilityMap.from_dem(path, bounds=SMALL, h=0.1, scale=0.25)
    assert err.value.name == "rasterio"


# ---------------------------------------------------------------- bad rasters


@pytest.mark.parametrize(
    "array, kwargs, match",
    [
        (np.zeros(50), {"cell_size": 1.0}, "must be 2-D"),
        (np.zeros((3, 50)), {"cell_size": 1.0}, "at least 4 x 4"),
        (np.zeros((10, 10)), {"cell_size": 1.0}, "the domain needs"),  # too small for it
        (np.full((30, 40), np.nan), {"cell_size": 2.0}, "NaN"),
        (np.zeros((30, 40)), {}, "no cell size"),
        (np.zeros((30, 40)), {"cell_size": -1.0}, "cell_size must be"),
        (np.zeros((30, 40)), {"cell_size": 2.0, "nodata": 0.0}, "no-data"),
        (np.array([["a"] * 40] * 30), {"cell_size": 2.0}, "2-D numbers"),
    ],
)
def test_bad_arrays(tmp_path, array, kwargs, match):
    path = tmp_path / "bad.npy"
    np.save(path, array)
    with pytest.raises(ValueError, match=match) as err:
        TraversabilityMap.from_dem(path, bounds=SMALL, h=0.1, scale=0.25, **kwargs)
    assert "bad.npy" in str(err.value) or match == "cell_size must be"


def test_bad_files_and_arguments(tmp_path):
    with pytest.raises(FileNotFoundError, match="no DEM file"):
        TraversabilityMap.from_dem(tmp_path / "none.npy", 1.0)
    (tmp_path / "dem.png").write_bytes(b"x")
    with pytest.raises(ValueError, match="a DEM is one of"):
        TraversabilityMap.from_dem(tmp_path / "dem.png", 1.0)
    (tmp_path / "junk.npy").write_bytes(b"not an array")
    with pytest.raises(ValueError, match="not a readable array"):
        TraversabilityMap.from_dem(tmp_path / "junk.npy", 1.0)
    np.savez(tmp_path / "two.npz", a=np.zeros((9, 9)), b=np.zeros((9, 9)))
    with pytest.raises(ValueError, match="one array or an 'elevation' array"):
        TraversabilityMap.from_dem(tmp_path / "two.npz", 1.0)
    np.save(tmp_path / "ok.npy", raster(30, 40, 2.0))
    for kwargs, match in (
        ({"scale": 0.0}, "scale must be"),
        ({"offset": (1.0,)}, "offset must be"),
        ({"offset": (1000.0, 0.0)}, "does not fit"),
        ({"slope_limit": -1.0}, "slope_limit"),
        ({"fine": 1}, "fine"),
        ({"wheels": 4}, "unknown DEM limits"),
        ({"nodata": math.nan}, "nodata must be"),
    ):
        with pytest.raises(ValueError, match=match):
            TraversabilityMap.from_dem(
                tmp_path / "ok.npy", 2.0, **{"bounds": SMALL, "h": 0.1, "scale": 0.25, **kwargs}
            )


# ---------------------------------------------------------------- the env option


def test_env_dem_path_drives_on_the_dem_window(tmp_path):
    path = tmp_path / "field.npy"
    cell = 2.0
    east, north = cell * np.arange(60), cell * np.arange(60)[::-1]
    hills = 3.0 * np.sin(east[None, :] / 9.0) * np.cos(north[:, None] / 7.0)
    np.save(path, 100.0 + 0.02 * east[None, :] + hills)
    config = {
        "dem_path": str(path),
        "dem_cell_size": cell,
        "dem_scale": 0.25,
        "bounds": (-7.5, 7.5, -7.5, 7.5),
    }
    env = gym.make("trav_env:TravNav-v1", **config)
    env.reset(seed=3)
    sc = env.unwrapped.scenario
    m, terrain = dem_window(path, cell, bounds=config["bounds"], h=0.2, scale=0.25)
    np.testing.assert_array_equal(sc.map.values, m.values)
    np.testing.assert_array_equal(sc.terrain.values, terrain.values)
    env.reset(seed=4)
    assert env.unwrapped.scenario.map is sc.map  # read once per process
    assert not np.array_equal(env.unwrapped.scenario.start, sc.start)


@pytest.mark.parametrize(
    "config, match",
    [
        ({"dem_path": "missing.npy", "dem_cell_size": 1.0}, "no DEM file"),
        ({"dem_path": 3}, "must be a file path"),
        ({"dem_cell_size": 0.0}, "dem_cell_size"),
        ({"dem_scale": -1.0}, "dem_scale"),
    ],
)
def test_env_dem_path_errors(config, match):
    with pytest.raises(ValueError, match=match):
        gym.make("trav_env:TravNav-v1", **config)


def test_env_dem_path_without_cell_size(tmp_path):
    path = tmp_path / "field.npy"
    np.save(path, raster(60, 60, 2.0))
    with pytest.raises(ValueError, match=r"invalid config dem_path=.*no cell size"):
        gym.make("trav_env:TravNav-v1", dem_path=str(path))


def test_bench_fidelity_reads_dem_truths_independently():
    from trav_env.training.commands.bench_fidelity import TrueTerrain

    window = split_windows("dem-val", BOUNDS)[3]
    _, terrain = window_truth(window, BOUNDS, 0.2)
    reference = TrueTerrain([terrain, terrain])
    rng = np.random.default_rng(1)
    px, py = rng.uniform(-8.0, 8.0, size=(2, 500))  # some beyond the bounds: border values
    rows = rng.integers(2, size=500)
    np.testing.assert_allclose(reference(px, py, rows), terrain(px, py), rtol=0, atol=1e-12)
