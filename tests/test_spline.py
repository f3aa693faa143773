"""B-spline surface: basis identities, reproduction, derivatives, scipy equality, convergence."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import NdBSpline, make_interp_spline

from trav_env.maps import TraversabilityMap
from trav_env.spline import BASIS_MATRIX, BSplineSurface, _paper_coefficients

FITS = ("paper", "interpolate")


class SmoothTerrain:
    """An analytic C-infinity terrain in [0, 1] (a Terrain), for convergence tests."""

    def __init__(self, bounds=(-3.0, 3.0, -2.0, 2.0)) -> None:
        self.bounds = bounds

    def __call__(self, x, y):
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        return 0.5 + 0.25 * np.sin(0.9 * x + 0.3) * np.cos(0.7 * y - 0.2) + 0.1 * np.sin(0.5 * y)

    def value_at(self, x, y):
        return float(self(x, y))


def grid(h=0.25, bounds=(-2.0, 1.0, -1.0, 1.5)):
    x = np.arange(bounds[0], bounds[1] + h / 2, h)
    y = np.arange(bounds[2], bounds[3] + h / 2, h)
    return x, y


def points(rng, bounds, n=500, margin=0.0):
    x0, x1, y0, y1 = bounds
    return (
        rng.uniform(x0 - margin, x1 + margin, n),
        rng.uniform(y0 - margin, y1 + margin, n),
    )


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


@pytest.fixture(scope="module")
def random_values():
    x, y = grid()
    values = np.random.default_rng(7).uniform(0, 1, (x.size, y.size))
    return values, x, y


# ---------------------------------------------------------------- basis identities


def test_basis_rows_sum_to_one(rng):
    for t in rng.uniform(0, 1, 50):
        weights = np.array([1.0, t, t**2, t**3]) @ BASIS_MATRIX
        assert weights.sum() == pytest.approx(1.0, abs=1e-15)
        assert np.all(weights >= 0)  # convex combination inside a cell
    # derivative rows sum to zero: d/dt of a partition of unity
    for t in rng.uniform(0, 1, 10):
        assert (np.array([0.0, 1.0, 2 * t, 3 * t**2]) @ BASIS_MATRIX).sum() == pytest.approx(
            0.0, abs=1e-15
        )


@pytest.mark.parametrize("fit", FITS)
def test_partition_of_unity(fit, rng):
    x, y = grid()
    surface = BSplineSurface(np.ones((x.size, y.size)), x, y, fit=fit)
    np.testing.assert_allclose(surface.coefficients, 1.0, atol=1e-13)
    px, py = points(rng, surface.bounds, margin=0.5)
    np.testing.assert_allclose(surface.value(px, py), 1.0, atol=1e-13)
    gx, gy = surface.gradient(px, py)
    np.testing.assert_allclose(gx, 0.0, atol=1e-11)
    np.testing.assert_allclose(gy, 0.0, atol=1e-11)


# ---------------------------------------------------------------- reproduction


@pytest.mark.parametrize("fit", FITS)
def test_linear_functions_reproduced_everywhere(fit, rng):
    x, y = grid()
    gx, gy = np.meshgrid(x, y, indexing="ij")

    def linear(px, py):
        return 0.3 + 0.7 * px - 0.4 * py

    surface = BSplineSurface(linear(gx, gy), x, y, fit=fit)
    px, py = points(rng, surface.bounds, n=2000, margin=0.6)  # inside, near and outside the border
    px = np.concatenate([px, x, np.full(y.size, x[0]), np.full(y.size, x[-1])])
    py = np.concatenate([py, np.full(x.size, y[-1]), y, y])
    np.testing.assert_allclose(surface.value(px, py), linear(px, py), atol=1e-12)
    dx, dy = surface.gradient(px, py)
    np.testing.assert_allclose(dx, 0.7, atol=1e-11)
    np.testing.assert_allclose(dy, -0.4, atol=1e-11)
    for second in surface.hessian(px, py):
        np.testing.assert_allclose(second, 0.0, atol=1e-9)


def test_interpolate_passes_through_data(random_values):
    values, x, y = random_values
    surface = BSplineSurface(values, x, y, fit="interpolate")
    gx, gy = np.meshgrid(x, y, indexing="ij")
    np.testing.assert_allclose(surface.value(gx, gy), values, atol=1e-13)


def test_paper_fit_is_the_control_point_average(random_values):
    """fit='paper': control points are the data, so S at a node is (c- + 4c + c+)/6 per axis."""
    values, x, y = random_values
    surface = BSplineSurface(values, x, y, fit="paper")
    np.testing.assert_array_equal(surface.coefficients[1:-1, 1:-1], values)
    padded = np.pad(values, 1, mode="reflect", reflect_type="odd")
    kernel = np.array([1.0, 4.0, 1.0]) / 6.0
    smoothed = kernel[0] * padded[:-2] + kernel[1] * padded[1:-1] + kernel[2] * padded[2:]
    smoothed = (
        kernel[0] * smoothed[:, :-2] + kernel[1] * smoothed[:, 1:-1] + kernel[2] * smoothed[:, 2:]
    )
    gx, gy = np.meshgrid(x, y, indexing="ij")
    np.testing.assert_allclose(surface.value(gx, gy), smoothed, atol=1e-13)
    assert np.abs(surface.value(gx, gy) - values).max() > 1e-3  # it does not interpolate


def test_interpolate_reproduces_cubics(rng):
    x, y = grid(h=0.3)

    def cubic(px, py):
        return (
            0.2
            + px
            - 0.5 * py
            + 0.3 * px**2 * py
            - 0.1 * px**3
            + 0.05 * py**3
            + 0.02 * px**3 * py**3
            - 0.07 * px**2 * py**2
        )

    gx, gy = np.meshgrid(x, y, indexing="ij")
    surface = BSplineSurface(cubic(gx, gy), x, y, fit="interpolate")
    px, py = points(rng, surface.bounds, n=2000, margin=0.3)
    np.testing.assert_allclose(surface.value(px, py), cubic(px, py), atol=1e-11)
    eps = 1e-6
    fd_x = (cubic(px + eps, py) - cubic(px - eps, py)) / (2 * eps)
    np.testing.assert_allclose(surface.gradient(px, py)[0], fd_x, atol=1e-7)


def test_minimum_grid_sizes():
    x = np.arange(4.0)
    values = np.random.default_rng(0).uniform(0, 1, (4, 4))
    surface = BSplineSurface(values, x, x, fit="interpolate")
    gx, gy = np.meshgrid(x, x, indexing="ij")
    np.testing.assert_allclose(surface.value(gx, gy), values, atol=1e-13)
    # the paper fit works down to 2 x 2 nodes (a bilinear patch of linear data)
    two = np.arange(2.0)
    small = BSplineSurface([[0.0, 1.0], [2.0, 3.0]], two, two, fit="paper")
    assert small.value(0.5, 0.5) == pytest.approx(1.5)
    # below 2 nodes: a clear error, from the surface and from its compiled fit alike
    with pytest.raises(ValueError, match="at least 2 nodes"):
        BSplineSurface(np.zeros((1, 4)), np.arange(1.0), x, fit="paper")
    for shape in ((1, 4), (4, 1)):
        with pytest.raises(ValueError, match="at least 2 nodes"):
            _paper_coefficients(np.zeros(shape))


# ---------------------------------------------------------------- derivatives


@pytest.mark.parametrize("fit", FITS)
def test_gradient_and_hessian_match_finite_differences(fit, random_values, rng):
    values, x, y = random_values
    surface = BSplineSurface(values, x, y, fit=fit)
    px, py = points(rng, surface.bounds, n=400, margin=0.2)
    eps = 1e-5
    gx, gy = surface.gradient(px, py)
    fd_gx = (surface.value(px + eps, py) - surface.value(px - eps, py)) / (2 * eps)
    fd_gy = (surface.value(px, py + eps) - surface.value(px, py - eps)) / (2 * eps)
    np.testing.assert_allclose(gx, fd_gx, atol=1e-6)
    np.testing.assert_allclose(gy, fd_gy, atol=1e-6)
    hxx, hxy, hyy = surface.hessian(px, py)
    # the spline is only C2 across knots: difference the (C1) gradient instead of the value
    fd_hxx = (surface.gradient(px + eps, py)[0] - surface.gradient(px - eps, py)[0]) / (2 * eps)
    fd_hxy = (surface.gradient(px, py + eps)[0] - surface.gradient(px, py - eps)[0]) / (2 * eps)
    fd_hyx = (surface.gradient(px + eps, py)[1] - surface.gradient(px - eps, py)[1]) / (2 * eps)
    fd_hyy = (surface.gradient(px, py + eps)[1] - surface.gradient(px, py - eps)[1]) / (2 * eps)
    np.testing.assert_allclose(hxx, fd_hxx, atol=1e-4)
    np.testing.assert_allclose(hxy, fd_hxy, atol=1e-4)
    np.testing.assert_allclose(hxy, fd_hyx, atol=1e-4)
    np.testing.assert_allclose(hyy, fd_hyy, atol=1e-4)


def test_value_and_gradient_consistent_and_scalar_paths(random_values, rng):
    values, x, y = random_values
    surface = BSplineSurface(values, x, y, fit="interpolate")
    px, py = points(rng, surface.bounds, n=50, margin=0.3)
    value, gx, gy = surface.value_and_gradient(px, py)
    np.testing.assert_array_equal(value, surface.value(px, py))
    np.testing.assert_array_equal((gx, gy), surface.gradient(px, py))
    for k in range(px.size):
        scalar = surface.value_and_gradient_at(px[k], py[k])
        assert all(isinstance(v, float) for v in scalar)
        np.testing.assert_allclose(scalar, (value[k], gx[k], gy[k]), rtol=0, atol=1e-14)
        assert surface.value_at(px[k], py[k]) == pytest.approx(value[k], abs=1e-14)


def test_broadcasting_shapes(random_values, rng):
    values, x, y = random_values
    surface = BSplineSurface(values, x, y)
    px = rng.uniform(-2, 1, (2, 3, 1))
    py = rng.uniform(-1, 1.5, (1, 4))
    value = surface.value(px, py)
    assert value.shape == (2, 3, 4)
    assert all(g.shape == (2, 3, 4) for g in surface.gradient(px, py))
    assert all(h.shape == (2, 3, 4) for h in surface.hessian(px, py))
    assert value[1, 2, 3] == pytest.approx(surface.value_at(px[1, 2, 0], py[0, 3]), abs=1e-14)
    assert surface.value(0.1, 0.2).shape == ()
    assert surface.value(np.empty((0, 2)), 0.0).shape == (0, 2)
    # non-contiguous inputs
    both = rng.uniform(-2, 1, (6, 8))
    px, py = both[:, ::2], both[:, 1::2]
    assert not px.flags.c_contiguous
    np.testing.assert_array_equal(surface.value(px, py), surface.value(px.copy(), py.copy()))
    # 1-D strided columns (a trajectory's x and y), the path without copies
    nodes = rng.uniform(-1, 1, (9, 3))
    fast = surface.derivatives(nodes[:, 0], nodes[:, 1])
    slow = surface.derivatives(list(nodes[:, 0]), list(nodes[:, 1]))
    for a, b in zip(fast, slow, strict=True):
        np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------- scipy


@pytest.mark.parametrize("fit", FITS)
def test_equal_to_scipy_ndbspline(fit, random_values, rng):
    values, x, y = random_values
    surface = BSplineSurface(values, x, y, fit=fit)
    reference = surface.to_scipy()
    assert isinstance(reference, NdBSpline)
    px, py = points(rng, surface.bounds, n=2000, margin=0.4)
    xi = np.stack([px, py], axis=-1)
    np.testing.assert_allclose(surface.value(px, py), reference(xi), rtol=0, atol=1e-12)
    gx, gy = surface.gradient(px, py)
    np.testing.assert_allclose(gx, reference(xi, nu=(1, 0)), rtol=0, atol=1e-12)
    np.testing.assert_allclose(gy, reference(xi, nu=(0, 1)), rtol=0, atol=1e-12)
    hxx, hxy, hyy = surface.hessian(px, py)  # O(100) on random data: relative round-off
    np.testing.assert_allclose(hxx, reference(xi, nu=(2, 0)), rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(hxy, reference(xi, nu=(1, 1)), rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(hyy, reference(xi, nu=(0, 2)), rtol=1e-13, atol=1e-12)
    # knots: uniform, spacing h, 3 beyond each end
    tx, ty = surface.knots
    assert tx.size == x.size + 6 and ty.size == y.size + 6
    np.testing.assert_allclose(np.diff(tx), surface.h)
    np.testing.assert_allclose(tx[3:-3], x, atol=1e-12)


@pytest.mark.parametrize("upsampling", [1, 3, 4])
@pytest.mark.parametrize(
    ("fit", "shape"),  # the fixture's grid, and each fit's smallest grids, non-square
    [("paper", None), ("interpolate", None), ("paper", (2, 3)), ("paper", (3, 2)),
     ("interpolate", (4, 5)), ("interpolate", (5, 4))],
)  # fmt: skip
def test_a_sampled_grid_is_scipys_ndbspline_on_the_refined_grid(
    fit, shape, upsampling, random_values
):
    values, x, y = random_values
    if shape is not None:
        values, x, y = values[: shape[0], : shape[1]], x[: shape[0]], y[: shape[1]]
    surface = BSplineSurface(values, x, y, fit=fit)
    sampled, fx, fy = surface.sample(upsampling)
    assert sampled.shape == (upsampling * (x.size - 1) + 1, upsampling * (y.size - 1) + 1)
    np.testing.assert_allclose(fx[::upsampling], x, atol=1e-12)
    np.testing.assert_allclose(fy[::upsampling], y, atol=1e-12)
    gx, gy = np.meshgrid(fx, fy, indexing="ij")
    reference = surface.to_scipy()(np.stack([gx, gy], axis=-1))
    np.testing.assert_allclose(sampled, reference, rtol=0, atol=1e-12)


@pytest.mark.parametrize("upsampling", [0, -2, 2.0, True, "4"])
def test_a_bad_upsampling_is_refused_by_name(upsampling, random_values):
    with pytest.raises(ValueError, match=f"upsampling must be an integer >= 1, got {upsampling!r}"):
        BSplineSurface(*random_values).sample(upsampling)


def test_interpolate_equals_scipy_not_a_knot(random_values, rng):
    """Independent construction: scipy's not-a-knot cubic interpolation along x, then y."""
    values, x, y = random_values
    surface = BSplineSurface(values, x, y, fit="interpolate")
    along_x = make_interp_spline(x, values, k=3, bc_type="not-a-knot", axis=0)
    both = make_interp_spline(y, along_x.c, k=3, bc_type="not-a-knot", axis=1)
    # make_interp_spline puts the interpolated axis first: back to (x, y) order
    reference = NdBSpline((along_x.t, both.t), np.moveaxis(both.c, 0, 1), 3)
    px, py = points(rng, surface.bounds, n=2000, margin=0.3)
    xi = np.stack([px, py], axis=-1)
    np.testing.assert_allclose(surface.value(px, py), reference(xi), rtol=0, atol=1e-11)
    np.testing.assert_allclose(surface.gradient(px, py)[0], reference(xi, nu=(1, 0)), atol=1e-10)


# ---------------------------------------------------------------- convergence and error report


def fitted_order(hs, errors):
    return float(np.polyfit(np.log(hs), np.log(errors), 1)[0])


def test_convergence_orders_on_smooth_terrain():
    terrain = SmoothTerrain()
    hs = np.array([0.4, 0.2, 0.1])
    errors = {fit: [] for fit in FITS}
    for h in hs:
        traversability_map = TraversabilityMap.from_terrain(terrain, h)
        for fit in FITS:
            report = BSplineSurface.from_map(traversability_map, fit).error_report(
                terrain, oversample=4
            )
            errors[fit].append(report.dense_max_error)
    assert fitted_order(hs, errors["paper"]) == pytest.approx(2.0, abs=0.25)
    assert fitted_order(hs, errors["interpolate"]) == pytest.approx(4.0, abs=0.4)
    assert errors["interpolate"][-1] < errors["paper"][-1] / 50


def test_error_report_against_direct_measurement(paper):
    terrain, traversability_map = paper.terrain, paper.map
    for fit in FITS:
        surface = BSplineSurface.from_map(traversability_map, fit)
        report = surface.error_report(terrain, oversample=2)
        gx, gy = np.meshgrid(traversability_map.x, traversability_map.y, indexing="ij")
        node = np.abs(traversability_map.values - surface.value(gx, gy)).max()
        assert report.node_max_error == pytest.approx(node, abs=1e-15)
        dx = np.linspace(gx.min(), gx.max(), 2 * (traversability_map.x.size - 1) + 1)
        dy = np.linspace(gy.min(), gy.max(), 2 * (traversability_map.y.size - 1) + 1)
        mx, my = np.meshgrid(dx, dy, indexing="ij")
        dense = np.abs(terrain(mx, my) - surface.value(mx, my))
        assert report.dense_max_error == pytest.approx(dense.max(), abs=1e-15)
        assert report.dense_rms_error == pytest.approx(np.sqrt(np.mean(dense**2)), rel=1e-12)
        assert report.dense_max_error >= report.node_max_error  # the nodes are in the dense grid
        assert report.prop1_holds == (report.dense_max_error <= report.node_max_error + 1e-12)
        assert report.suggested_epsilon == report.dense_max_error
        assert report.as_dict()["fit"] == fit


# ---------------------------------------------------------------- errors


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_points_raise(random_values, bad):
    surface = BSplineSurface(*random_values)
    with pytest.raises(ValueError, match="finite"):
        surface.value([0.0, bad], [0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        surface.gradient(0.0, bad)
    with pytest.raises(ValueError, match="finite"):
        surface.hessian(bad, 0.0)


def test_construction_errors(random_values):
    values, x, y = random_values
    with pytest.raises(ValueError, match="fit"):
        BSplineSurface(values, x, y, fit="cubic")
    with pytest.raises(ValueError, match="at least 4 nodes"):
        BSplineSurface(values[:3], x[:3], y, fit="interpolate")
    with pytest.raises(ValueError, match="at least 2 nodes"):
        BSplineSurface(values[:1], x[:1], y)
    uneven = x.copy()
    uneven[3] += 0.05
    with pytest.raises(ValueError, match="uniform"):
        BSplineSurface(values, uneven, y)
    with pytest.raises(ValueError, match="uniform"):
        BSplineSurface(values[:, :5], x, np.linspace(0, 2, 5))  # spacing differs from x's
    with pytest.raises(ValueError, match="increasing"):
        BSplineSurface(values, x[::-1], y)
    with pytest.raises(ValueError, match="shape"):
        BSplineSurface(values.T, x, y)
    bad = values.copy()
    bad[2, 2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        BSplineSurface(bad, x, y)
    with pytest.raises(ValueError, match="oversample"):
        BSplineSurface(values, x, y).error_report(SmoothTerrain(), oversample=0)


@pytest.mark.parametrize("fit", ["paper", "interpolate"])
@pytest.mark.parametrize("sigma", [0.1, 0.3])
def test_smoothed_is_the_surface_convolved_with_a_lattice_gaussian(fit, sigma, rng):
    """Away from the border, the smoothed surface at p equals the explicit weighted sum of the
    original surface at the lattice shifts p - (a h, b h), with the normalised Gaussian
    weights of scipy.ndimage (truncated at 4 standard deviations)."""
    x, y = grid(bounds=(-4.0, 4.0, -3.0, 3.5))
    values = rng.uniform(0.0, 1.0, (x.size, y.size))
    surface = BSplineSurface(values, x, y, fit=fit)
    h = surface.h
    smooth = surface.smoothed(sigma)
    s = sigma / h
    radius = int(4.0 * s + 0.5)
    offsets = np.arange(-radius, radius + 1)
    weights = np.exp(-0.5 * (offsets / s) ** 2)
    weights /= weights.sum()
    margin = (radius + 2) * h
    px = rng.uniform(x[0] + margin, x[-1] - margin, 30)
    py = rng.uniform(y[0] + margin, y[-1] - margin, 30)
    expected = np.zeros_like(px)
    for a, wa in zip(offsets, weights, strict=True):
        for b, wb in zip(offsets, weights, strict=True):
            expected += wa * wb * surface.value(px - a * h, py - b * h)
    assert np.allclose(smooth.value(px, py), expected, atol=1e-12)
    # the original is untouched, and sigma = 0 gives it back
    assert np.allclose(surface.value(px, py), BSplineSurface(values, x, y, fit).value(px, py))
    assert np.array_equal(surface.smoothed(0.0).coefficients, surface.coefficients)
    # smoothing damps the detail: a smaller total variation of the control points
    assert (
        np.abs(np.diff(smooth.coefficients, axis=0)).sum()
        < np.abs(np.diff(surface.coefficients, axis=0)).sum()
    )


@pytest.mark.parametrize("sigma", [-0.1, float("nan"), "0.3", None])
def test_smoothed_rejects_bad_sigma(sigma, random_values):
    surface = BSplineSurface(*random_values)
    with pytest.raises(ValueError, match="sigma"):
        surface.smoothed(sigma)
