"""trav_env.perlin: bitwise equality with noise.pnoise2, exact gradients, rigorous bounds."""

from __future__ import annotations

import math
import platform

import noise
import numpy as np
import pytest

from trav_env import perlin as P

X86_64 = platform.machine().lower() in ("x86_64", "amd64")


def same(a: float, b: float) -> bool:
    """Bitwise equality of two results (NaN equals NaN, the signs of zeros must agree)."""
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)


def reference(x, y, octaves, persistence, lacunarity, repeatx, repeaty, base) -> float:
    return noise.pnoise2(
        x,
        y,
        octaves=octaves,
        persistence=persistence,
        lacunarity=lacunarity,
        repeatx=repeatx,
        repeaty=repeaty,
        base=base,
    )


def random_cases(rng: np.random.Generator, n: int) -> list[tuple]:
    """Arguments covering what the package accepts: coordinates from 1e-4 to 1e5 of either
    sign, octaves 1..8 plus large ones, assorted persistence / lacunarity / repeat, base 0..256.
    """
    octaves = [1, 2, 3, 4, 5, 6, 7, 8, 24, 40]
    persistence = [0.5, 0.25, 0.7, 1.0, 1.3, -0.5, 0.0]
    lacunarity = [2.0, 1.5, 2.5, 3.0, 1.0, 0.7, -2.0]
    repeats = [1024.0, 1024.0, 4.0, 7.0, 2.5, 256.0, 1e6, 0.75, 300.0]
    cases = []
    for _ in range(n):
        scale = 10.0 ** rng.uniform(-4, 5)
        x, y = (float(v) for v in rng.normal(0.0, scale, 2))
        cases.append(
            (
                x,
                y,
                int(rng.choice(octaves)),
                float(rng.choice(persistence)),
                float(rng.choice(lacunarity)),
                float(rng.choice(repeats)),
                float(rng.choice(repeats)),
                int(rng.integers(0, 257)),
            )
        )
    return cases


# ---------------------------------------------------------------------------
# values


def test_scalar_bitwise_equal_to_noise_on_broad_sweep():
    rng = np.random.default_rng(12345)
    cases = random_cases(rng, 6000)
    bad = [c for c in cases if not same(P.pnoise2_at(*c), reference(*c))]
    assert not bad, f"{len(bad)} mismatches, e.g. {bad[:3]}"
    # the sweep really covers non-trivial values
    values = np.array([P.pnoise2_at(*c) for c in cases[:500]])
    assert np.nanstd(values) > 0.05


def test_every_base_and_octave_count_at_fixed_points():
    pts = [(0.3, 0.7), (-12.25, 3.5), (100.1, -200.9), (1e-4, -1e-4)]
    for base in range(257):
        for octaves in (1, 2, 4, 8):
            for x, y in pts:
                got = P.pnoise2_at(x, y, octaves, 0.5, 2.0, 1024.0, 1024.0, base)
                want = reference(x, y, octaves, 0.5, 2.0, 1024.0, 1024.0, base)
                assert same(got, want), (x, y, octaves, base, got, want)


def test_defaults_are_the_packages():
    rng = np.random.default_rng(3)
    for x, y in rng.normal(0.0, 50.0, (200, 2)):
        assert same(P.pnoise2_at(float(x), float(y)), noise.pnoise2(float(x), float(y)))
        assert same(
            P.pnoise2_at(float(x), float(y), 5), noise.pnoise2(float(x), float(y), octaves=5)
        )
    # integer coordinates are accepted (converted to float as the package does)
    assert same(P.pnoise2_at(3, -7), noise.pnoise2(3, -7))


def test_small_repeats_tile_and_match():
    rng = np.random.default_rng(4)
    for rx, ry in [(4.0, 4.0), (4.0, 1024.0), (3.0, 5.0), (1.0, 1.0), (8.0, 2.0)]:
        for x, y in rng.uniform(-40.0, 40.0, (200, 2)):
            args = (float(x), float(y), 3, 0.5, 2.0, rx, ry, 7)
            assert same(P.pnoise2_at(*args), reference(*args))
        if ry > 8.0:
            continue
        # positive coordinates tile with the repeat (integer repeats), up to the float32
        # rounding of x + repeat (~1e-6 here)
        for x, y in rng.uniform(0.0, 3.0, (20, 2)):
            a = P.pnoise2_at(float(x), float(y), 1, 0.5, 2.0, rx, ry, 7)
            b = P.pnoise2_at(float(x) + rx, float(y) + ry, 1, 0.5, 2.0, rx, ry, 7)
            assert abs(a - b) < 1e-5


@pytest.mark.skipif(not X86_64, reason="out-of-range float->int casts are x86-64 behaviour")
def test_edge_cases_bitwise():
    inf, nan = math.inf, math.nan
    points = [
        (0.0, 0.0),
        (-0.0, 0.0),
        (0.0, -0.0),
        (1e10, 0.3),
        (1e39, 0.5),
        (inf, 0.2),
        (nan, 0.1),
        (-3e9, 2.5),
        (2.0**31 - 100.5, 0.25),
        (-(2.0**31), 0.7),
        (1e7 + 0.5, -1e7 + 0.25),
        (-1e-30, 1e-30),
        (-1e-10, 5.0),
        (123.456, -987.654),
    ]
    bad = []
    for x, y in points:
        for octaves in (1, 2, 8, 33, 64, 129, 200):
            for rx in (1024.0, 0.0, -5.0, inf, nan, 1e30, 4.0, 2.5):
                for base in (0, 17, 255, 256):
                    c = (x, y, octaves, 0.5, 2.0, rx, 1024.0, base)
                    if not same(P.pnoise2_at(*c), reference(*c)):
                        bad.append(c)
    for pers in (-1.0, 0.0, 1.0, 1e-30, 1e30, inf):
        for lac in (0.0, -2.0, 1.0, 1e20):
            for octaves in (1, 2, 3, 4):
                c = (0.37, 1.3, octaves, pers, lac, 1024.0, 1024.0, 5)
                if not same(P.pnoise2_at(*c), reference(*c)):
                    bad.append(c)
    assert not bad, f"{len(bad)} mismatches, e.g. {bad[:3]}"
    # float32 quantisation: inputs closer than a float32 spacing give the same value
    assert P.pnoise2_at(1000.0, 3.0) == P.pnoise2_at(1000.0 + 1e-5, 3.0)
    # octaves beyond float32 range of the frequency give NaN, as in the package
    assert math.isnan(P.pnoise2_at(0.3, 0.7, 200))


def test_base_256_is_not_base_0():
    # base is added after "& 255": 256 shifts the second-level lookups, unlike 0
    pts = np.random.default_rng(5).uniform(-50.0, 50.0, (300, 2))
    diff = [
        P.pnoise2_at(x, y, 1, 0.5, 2.0, 1024.0, 1024.0, 256) != P.pnoise2_at(x, y) for x, y in pts
    ]
    assert any(diff)


@pytest.mark.skipif(not X86_64, reason="reproduces the memory layout of the x86-64 build")
def test_bases_outside_the_table_match_the_installed_build():
    # undefined behaviour in C (reads the tables next to PERM); reproduced for -256..705
    rng = np.random.default_rng(6)
    bases = [-256, -255, -100, -1, 257, 300, 511, 512, 600, 705]
    bases += [int(b) for b in rng.integers(P.BASE_MIN, P.BASE_MAX + 1, 30)]
    for base in bases:
        for x, y in rng.normal(0.0, 30.0, (40, 2)):
            c = (float(x), float(y), int(rng.integers(1, 5)), 0.5, 2.0, 1024.0, 1024.0, base)
            assert same(P.pnoise2_at(*c), reference(*c)), c


def test_invalid_arguments_raise():
    with pytest.raises(ValueError):
        noise.pnoise2(0.1, 0.2, octaves=0)
    for octaves in (0, -3):
        with pytest.raises(ValueError):
            P.pnoise2_at(0.1, 0.2, octaves)
        with pytest.raises(ValueError):
            P.pnoise2_gradient_bound(octaves)
    for base in (P.BASE_MIN - 1, P.BASE_MAX + 1, 10**6):
        with pytest.raises(ValueError):
            P.pnoise2_at(0.1, 0.2, 1, 0.5, 2.0, 1024.0, 1024.0, base)
    out = np.empty((3, 4))
    with pytest.raises(ValueError):
        P.pnoise2_grid(np.zeros(3), np.zeros(5), 1, 0.5, 2.0, 1024.0, 1024.0, 0, out)
    with pytest.raises(ValueError):
        P.pnoise2_points(np.zeros(3), np.zeros(4), 1, 0.5, 2.0, 1024.0, 1024.0, 0, np.empty(3))


def test_fmod_helpers_are_exact():
    rng = np.random.default_rng(7)
    x = rng.normal(0.0, 1.0, 3000) * 10.0 ** rng.uniform(-40, 38, 3000)
    r = rng.normal(0.0, 1.0, 3000) * 10.0 ** rng.uniform(-40, 38, 3000)
    specials = [0.0, -0.0, np.inf, -np.inf, np.nan, 1.0, -1.0, 3.0, 1e-45, 3e38]
    xs = np.concatenate([x, np.repeat(specials, len(specials)), [7.0, -7.0, 1e30, -2.5]])
    rs = np.concatenate([r, np.tile(specials, len(specials)), [7.0, 3.5, 3.0, 0.5]])
    for dtype, fmod in ((np.float32, P._fmod32), (np.float64, P._fmod64)):
        with np.errstate(all="ignore"):
            a = xs.astype(dtype)
            b = rs.astype(dtype)
            want = np.fmod(a, b)
        for k in range(len(a)):
            got = fmod(a[k], b[k])
            assert same(float(got), float(want[k])), (dtype, a[k], b[k], got, want[k])


# ---------------------------------------------------------------------------
# grid and points


def test_grid_76x76_four_octaves_equals_noise():
    # the environment's use: 76 x 76 normalisation grid, 4 octaves, scale 4 m
    axis = np.linspace(-7.5, 7.5, 76) / 4.0
    xs, ys = axis + 0.318, axis + 0.771
    for base in (0, 10, 255):
        out = np.empty((76, 76))
        P.pnoise2_grid(xs, ys, 4, 0.5, 2.0, 1024.0, 1024.0, base, out)
        want = np.array([[reference(a, b, 4, 0.5, 2.0, 1024, 1024, base) for b in ys] for a in xs])
        assert np.array_equal(out, want)


def test_grid_and_points_equal_scalar_on_random_inputs():
    rng = np.random.default_rng(8)
    for trial in range(60):
        nx, ny = (int(v) for v in rng.integers(0, 23, 2))
        if trial == 0:
            nx, ny = 1, 1
        scale = 10.0 ** rng.uniform(-2, 3)
        xs = rng.normal(0.0, scale, nx)
        ys = rng.normal(0.0, scale, ny)
        if trial % 3 == 0:
            xs.sort()
            ys.sort()
        if trial % 5 == 0 and ny > 2:
            ys[1] = ys[0]  # duplicates
        c = random_cases(rng, 1)[0][2:]
        out = np.empty((nx, ny))
        P.pnoise2_grid(xs, ys, *c, out)
        want = np.array([[P.pnoise2_at(a, b, *c) for b in ys] for a in xs]).reshape(nx, ny)
        ref = np.array([[reference(a, b, *c) for b in ys] for a in xs]).reshape(nx, ny)
        assert np.array_equal(out, want, equal_nan=True), (trial, c)
        assert np.array_equal(out, ref, equal_nan=True), (trial, c)
        # points form on the same coordinates
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        pts = np.empty(gx.size)
        P.pnoise2_points(gx.ravel(), gy.ravel(), *c, pts)
        assert np.array_equal(pts.reshape(nx, ny), ref, equal_nan=True), (trial, c)


def test_grid_preserves_sign_of_zero_with_one_octave():
    # noise2 at integer points is +-0; with one octave the package returns it unchanged
    xs = np.arange(-3.0, 4.0)
    out = np.empty((7, 7))
    P.pnoise2_grid(xs, xs, 1, 0.5, 2.0, 1024.0, 1024.0, 3, out)
    for i, a in enumerate(xs):
        for j, b in enumerate(xs):
            assert same(out[i, j], reference(a, b, 1, 0.5, 2.0, 1024, 1024, 3))


# ---------------------------------------------------------------------------
# gradients


def smooth_cases(rng: np.random.Generator, n: int) -> list[tuple]:
    """Cases away from lattice-wrap discontinuities: |coordinates| < 500 < repeat = 1024."""
    cases = []
    for _ in range(n):
        scale = 10.0 ** rng.uniform(-2, 2.5)
        x, y = (float(v) for v in np.clip(rng.normal(0.0, scale, 2), -500.0, 500.0))
        cases.append(
            (
                x,
                y,
                int(rng.integers(1, 9)),
                float(rng.choice([0.5, 0.3, 0.8, 1.0])),
                float(rng.choice([2.0, 1.7, 2.5, 3.0])),
                1024.0,
                1024.0,
                int(rng.integers(0, 256)),
            )
        )
    return cases


def test_value_and_gradient_value_is_pnoise2():
    for c in smooth_cases(np.random.default_rng(9), 500):
        value, gx, gy = P.pnoise2_value_and_gradient_at(*c)
        assert same(value, reference(*c))
        _, gx64, gy64 = P._pnoise2_vg64(*c)
        assert (gx, gy) == (gx64, gy64)


def test_float64_function_matches_noise():
    # the function being differentiated is pnoise2 up to float32 rounding, whose effect
    # grows with |x f_k| (the C code rounds x * freq to float32)
    worst = 0.0
    for c in smooth_cases(np.random.default_rng(10), 2000):
        value, _, _ = P._pnoise2_vg64(*c)
        lip = P.pnoise2_gradient_bound(*c[2:5])
        tol = 2e-6 + 2.0**-22 * (abs(c[0]) + abs(c[1])) * lip
        worst = max(worst, abs(value - reference(*c)) / tol)
    assert worst < 1.0


def test_gradient_matches_central_differences():
    worst = 0.0
    for c in smooth_cases(np.random.default_rng(11), 1500):
        x, y = float(np.clip(c[0], -100, 100)), float(np.clip(c[1], -100, 100))
        octaves, rest = c[2], c[3:]
        fmax = max(1.0, abs(rest[1]) ** (octaves - 1))
        while fmax > 200.0:  # keep float64 rounding of x f_k small against the step
            octaves -= 1
            fmax /= abs(rest[1])
        rest = (octaves, *rest)
        _, gx, gy = P._pnoise2_vg64(x, y, *rest)
        h = 1e-4 / fmax
        fdx = (P._pnoise2_vg64(x + h, y, *rest)[0] - P._pnoise2_vg64(x - h, y, *rest)[0]) / (2 * h)
        fdy = (P._pnoise2_vg64(x, y + h, *rest)[0] - P._pnoise2_vg64(x, y - h, *rest)[0]) / (2 * h)
        err = math.hypot(gx - fdx, gy - fdy) / (1.0 + math.hypot(gx, gy))
        worst = max(worst, err)
    assert worst < 2e-6


def test_gradient_matches_differences_of_noise_itself():
    worst = 0.0
    for c in smooth_cases(np.random.default_rng(12), 400):
        x, y = float(np.clip(c[0], -50, 50)), float(np.clip(c[1], -50, 50))
        rest = (2, 0.5, 2.0, 1024.0, 1024.0, c[7])
        _, gx, gy = P.pnoise2_value_and_gradient_at(x, y, *rest)
        h = 1e-3
        fdx = (reference(x + h, y, *rest) - reference(x - h, y, *rest)) / (2 * h)
        fdy = (reference(x, y + h, *rest) - reference(x, y - h, *rest)) / (2 * h)
        worst = max(worst, math.hypot(gx - fdx, gy - fdy))
    assert worst < 5e-3


# ---------------------------------------------------------------------------
# bounds


def octave_sums(octaves: int, persistence: float, lacunarity: float) -> tuple[float, float, float]:
    """sum |a_k f_k|, sum |a_k| f_k^2 and |sum a_k| with float32 a_k, f_k as in the C loop."""
    p, lac = np.float32(persistence), np.float32(lacunarity)
    amp, freq, norm = np.float32(1.0), np.float32(1.0), np.float32(0.0)
    s1 = s2 = 0.0
    for _ in range(octaves):
        s1 += abs(float(amp) * float(freq))
        s2 += abs(float(amp)) * float(freq) ** 2
        norm = np.float32(norm + amp)
        freq = np.float32(freq * lac)
        amp = np.float32(amp * p)
    return s1, s2, abs(float(norm))


def test_single_octave_certificate():
    gmax, gsup, hmax, hsup = P._octave_bound_certificate(1024)
    assert gsup <= P.OCTAVE_GRADIENT_BOUND and hsup <= P.OCTAVE_HESSIAN_BOUND
    assert gmax <= gsup and hmax <= hsup
    # the grid maximum is attained at a cell centre: an independent evaluation there
    # (corner gradients (-1,-1), (-1,1) on the bottom row, (-1,1), (-1,-1) on the top)
    g = {(0, 0): (-1, -1), (1, 0): (-1, 1), (0, 1): (-1, 1), (1, 1): (-1, -1)}

    def cell(u: float, v: float) -> float:
        fade = lambda t: t**3 * (t * (6 * t - 15) + 10)  # noqa: E731
        total = 0.0
        for (a, b), (gu, gv) in g.items():
            w = (fade(u) if a else 1 - fade(u)) * (fade(v) if b else 1 - fade(v))
            total += w * (gu * (u - a) + gv * (v - b))
        return total

    h = 1e-6
    du = (cell(0.5 + h, 0.5) - cell(0.5 - h, 0.5)) / (2 * h)
    dv = (cell(0.5, 0.5 + h) - cell(0.5, 0.5 - h)) / (2 * h)
    assert math.hypot(du, dv) == pytest.approx(2.75, abs=1e-6)
    assert gmax == pytest.approx(2.75, abs=1e-9)
    assert 12.5 < hmax < P.OCTAVE_HESSIAN_BOUND


def test_single_octave_bounds_hold_on_the_real_lattice():
    # all 16 table gradients occur; sample value-noise cells of every base
    rng = np.random.default_rng(13)
    gmax = hmax = 0.0
    h = 1e-5
    for _ in range(10000):
        x, y = (float(v) for v in rng.uniform(0.0, 256.0, 2))
        base = int(rng.integers(0, 256))
        _, gx, gy = P._noise2_vg64(x, y, 1024.0, 1024.0, base)
        gmax = max(gmax, math.hypot(gx, gy))
        _, ax, ay = P._noise2_vg64(x + h, y, 1024.0, 1024.0, base)
        _, bx, by = P._noise2_vg64(x - h, y, 1024.0, 1024.0, base)
        _, cx, cy = P._noise2_vg64(x, y + h, 1024.0, 1024.0, base)
        _, dx, dy = P._noise2_vg64(x, y - h, 1024.0, 1024.0, base)
        hxx, hxy = (ax - bx) / (2 * h), 0.5 * ((ay - by) + (cx - dx)) / (2 * h)
        hyy = (cy - dy) / (2 * h)
        hmax = max(hmax, abs(hxx + hyy) / 2 + math.hypot((hxx - hyy) / 2, hxy))
    assert gmax <= P.OCTAVE_GRADIENT_BOUND
    assert hmax <= P.OCTAVE_HESSIAN_BOUND
    print(f"one octave: max |grad| {gmax:.4f}, max ||hess|| {hmax:.4f} sampled")
    assert gmax > 0.85 * P.OCTAVE_GRADIENT_BOUND  # the bound is nearly attained
    assert hmax > 0.75 * P.OCTAVE_HESSIAN_BOUND


@pytest.mark.parametrize(
    ("octaves", "persistence", "lacunarity"),
    [(1, 0.5, 2.0), (2, 0.5, 2.0), (4, 0.5, 2.0), (8, 0.5, 2.0), (4, 0.8, 1.7), (3, 1.0, 3.0)],
)
def test_multi_octave_bounds_hold(octaves, persistence, lacunarity):
    s1, s2, norm = octave_sums(octaves, persistence, lacunarity)
    gbound = P.pnoise2_gradient_bound(octaves, persistence, lacunarity)
    hbound = P.pnoise2_hessian_bound(octaves, persistence, lacunarity)
    assert gbound == pytest.approx(P.OCTAVE_GRADIENT_BOUND * s1 / norm, rel=1e-9)
    assert hbound == pytest.approx(P.OCTAVE_HESSIAN_BOUND * s2 / norm, rel=1e-9)
    rng = np.random.default_rng(14)
    fmax = abs(lacunarity) ** (octaves - 1)
    h = 1e-5 / fmax
    gmax = hmax = 0.0
    for _ in range(2500):
        x, y = (float(v) for v in rng.uniform(-300.0, 300.0, 2))
        args = (octaves, persistence, lacunarity, 1024.0, 1024.0, 42)
        _, gx, gy = P.pnoise2_value_and_gradient_at(x, y, *args)
        gmax = max(gmax, math.hypot(gx, gy))
        _, ax, ay = P._pnoise2_vg64(x + h, y, *args)
        _, bx, by = P._pnoise2_vg64(x - h, y, *args)
        _, cx, cy = P._pnoise2_vg64(x, y + h, *args)
        _, dx, dy = P._pnoise2_vg64(x, y - h, *args)
        hxx, hxy = (ax - bx) / (2 * h), 0.5 * ((ay - by) + (cx - dx)) / (2 * h)
        hyy = (cy - dy) / (2 * h)
        hmax = max(hmax, abs(hxx + hyy) / 2 + math.hypot((hxx - hyy) / 2, hxy))
    assert gmax <= gbound
    assert hmax <= hbound
    assert gmax > 0.3 * gbound  # not vacuous


def test_bound_is_a_lipschitz_constant_of_pnoise2_along_segments():
    # |P(p) - P(q)| <= L |p - q| for pnoise2 itself, up to its float32 rounding
    rng = np.random.default_rng(15)
    bound = P.pnoise2_gradient_bound(4, 0.5, 2.0)
    worst = 0.0
    for _ in range(3000):
        p = rng.uniform(-100.0, 100.0, 2)
        q = p + rng.normal(0.0, 10.0 ** rng.uniform(-3, 0), 2)
        a = P.pnoise2_at(float(p[0]), float(p[1]), 4)
        b = P.pnoise2_at(float(q[0]), float(q[1]), 4)
        rounding = 2e-6 + 2.0**-23 * float(np.abs(p).sum() + np.abs(q).sum()) * bound
        worst = max(worst, (abs(a - b) - rounding) / float(np.hypot(*(q - p))))
    assert worst <= bound


# --- the smooth function the environments drive on -----------------------------------------


@pytest.mark.parametrize("octaves", [1, 2, 4, 6, 8])
def test_smooth_function_equals_noise_to_float32_precision(octaves):
    """``pnoise2_smooth`` is what ``pnoise2`` rounds to float32: equal to float32 precision
    (the inputs' rounding, ``2^-24 |x| f`` per octave, times the gradient bound), with the
    float64 reference ``_pnoise2_vg64`` bitwise."""
    rng = np.random.default_rng(octaves)
    bound = P.pnoise2_gradient_bound(octaves, 0.5, 2.0)
    for _ in range(400):
        x, y = rng.uniform(-60.0, 60.0, 2)
        base = int(rng.integers(0, 256))
        value, gx, gy = P.pnoise2_smooth(x, y, octaves, 0.5, 2.0, 1024.0, base)
        reference = noise.pnoise2(x, y, octaves=octaves, persistence=0.5, lacunarity=2.0, base=base)
        finest = 2.0 ** (octaves - 1)
        tolerance = 2e-7 + bound * 2.0**-23 * (abs(x) + abs(y)) * finest
        assert abs(value - reference) <= tolerance
        assert (value, gx, gy) == P._pnoise2_vg64(x, y, octaves, 0.5, 2.0, 1024.0, 1024.0, base)


def test_smooth_grid_is_the_pointwise_function_bitwise():
    rng = np.random.default_rng(0)
    xs = np.sort(rng.uniform(-3.0, 4.0, 37))
    ys = np.sort(rng.uniform(-2.0, 3.0, 29))
    out = np.empty((37, 29))
    for octaves, persistence, lacunarity, base in (
        (1, 0.5, 2.0, 0),
        (4, 0.5, 2.0, 10),
        (7, 0.5, 2.0, 255),
        (5, 0.8, 3.7, 42),
    ):
        P.pnoise2_smooth_grid(xs, ys, octaves, persistence, lacunarity, 1024.0, base, out)
        pointwise = [
            [P.pnoise2_smooth(x, y, octaves, persistence, lacunarity, 1024.0, base)[0] for y in ys]
            for x in xs
        ]
        np.testing.assert_array_equal(out, pointwise)  # every node, to the last bit
    unsorted = xs[::-1].copy()  # the node-by-node path
    P.pnoise2_smooth_grid(unsorted, ys, 4, 0.5, 2.0, 1024.0, 3, out)
    assert out[0, 0] == P.pnoise2_smooth(unsorted[0], ys[0], 4, 0.5, 2.0, 1024.0, 3)[0]


def test_smooth_wraps_like_noise_beyond_the_repeat():
    x, y = 1500.25, -2000.75  # beyond repeat - 1: the exact (fmod) path
    value, _, _ = P.pnoise2_smooth(x, y, 3, 0.5, 2.0, 1024.0, 7)
    assert value == pytest.approx(
        noise.pnoise2(x, y, octaves=3, repeatx=1024, repeaty=1024, base=7), abs=1e-3
    )
