"""User-facing outputs: ellipses, grid axes, check point differences."""
import numpy as np
import pytest

from engine.problem.build import build_problem, tables_from_simulation
from engine.files.output import ellipse_rings, grid_rotation, point_rows
from engine.simulate import SimulationSpec, simulate_block
from engine.solve.solver import adjust


@pytest.fixture(scope="module")
def geodetic_block():
    spec = SimulationSpec(strips=2, photos_per_strip=5, points_per_photo=20, crs="EPSG:32633",
                          centre=(830000.0, 6100000.0))
    t = tables_from_simulation(simulate_block(spec))
    problem = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"],
                            frame="geodetic", crs=spec.crs)
    return problem, adjust(problem)


def test_ellipse_rings_match_the_rigorous_transform_of_every_vertex(geodetic_block):
    problem, result = geodetic_block
    rows = point_rows(problem, result)
    scale = 2000.0
    rings = ellipse_rings(rows, 0.95, scale, vertices=16)
    # rigorous: each vertex built in the point's level frame and transformed through the CRS
    frame = problem.frame
    k = np.sqrt(-2 * np.log(0.05)) * scale
    t = np.linspace(0, 2 * np.pi, 17)
    a, b, az = rows.ellipse[:, 0], rows.ellipse[:, 1], np.radians(rows.ellipse[:, 2])
    gamma = frame.grid_convergence(result.state.points)
    for i in range(0, len(rows.ids), 7):
        major = np.array([np.sin(az[i]), np.cos(az[i])])
        minor = np.array([np.cos(az[i]), -np.sin(az[i])])
        off_grid = k * (a[i] * np.cos(t)[:, None] * major + b[i] * np.sin(t)[:, None] * minor)
        off_level = off_grid @ grid_rotation(gamma[i:i + 1])[0]     # grid -> level (R^T x)
        level = result.linearization.point_level[i]
        local = result.state.points[i] + np.c_[off_level, np.zeros(len(t))] @ level
        exact = frame.from_frame(local)[:, :2]
        assert np.abs(rings[i] - exact).max() < 1e-3


def test_grid_sigmas_are_the_level_covariance_rotated_by_the_convergence(geodetic_block):
    problem, result = geodetic_block
    rows = point_rows(problem, result)
    gamma = problem.frame.grid_convergence(result.state.points)
    assert np.all(np.abs(np.degrees(gamma)) > 3)     # far from the central meridian
    r = grid_rotation(gamma)
    cov = r @ result.point_cov[:, :2, :2] @ np.swapaxes(r, 1, 2)
    assert np.allclose(rows.sigma[:, :2], np.sqrt(np.einsum("mii->mi", cov)))
    # the trace (and so the ellipse size) does not depend on the axes
    assert np.allclose(rows.ellipse[:, 0] ** 2 + rows.ellipse[:, 1] ** 2,
                       np.trace(result.point_cov[:, :2, :2], axis1=1, axis2=2))


def test_report_figures_are_inline_svg_with_their_data():
    """The report's figures: inline SVG (no external files), the histogram's bars sum to the
    number of w values, the block map has one ellipse per drawn point."""
    import re
    from engine.files.report_figures import block_map, w_histogram
    rng = np.random.default_rng(0)
    w = rng.normal(size=500)
    svg = w_histogram(w)
    assert svg.startswith("<svg") and "n = 500" in svg and "href" not in svg
    assert len(re.findall(r"<rect x=", svg)) == 40 + 1                 # 40 bins and the frame
    pts = rng.uniform(0, 1000, size=(50, 2))
    ell = np.c_[np.full(50, 0.01), np.full(50, 0.005), np.full(50, 30.0)]
    svg = block_map(rng.uniform(0, 1000, size=(4, 2)), pts, np.array(["tie"] * 50), ell, 500.0)
    assert svg.count("<ellipse") == 50 and svg.count("<circle") == 50


def test_residual_vectors_on_the_ground():
    """An image residual becomes a ground vector of length |v| x depth / c (near-vertical
    photos: depth about the flying height), pointing along the image's axes turned by kappa;
    control vectors are (vE, vN) enlarged by the same factor."""
    from engine.problem.build import build_problem, tables_from_simulation
    from engine.files.output import residual_vectors
    from engine.simulate import SimulationSpec, simulate_block
    from engine.solve.solver import adjust
    spec = SimulationSpec(strips=2, photos_per_strip=4, points_per_photo=20, seed=3)
    t = tables_from_simulation(simulate_block(spec))
    p = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"])
    res = adjust(p)
    seg, scale = residual_vectors(p, res)
    k = len(p.rays.photo)
    v = -res.ray_residual
    ground = np.linalg.norm(seg[:k, 1] - seg[:k, 0], axis=1) / scale
    expected = np.linalg.norm(v, axis=1) * spec.flying_height / spec.focal_length
    ok = expected > 1e-4
    assert np.median(np.abs(ground[ok] / expected[ok] - 1)) < 0.1
    # the strips fly east-west with kappa near 0 or 180 degrees: image x along grid east
    d = seg[:k, 1] - seg[:k, 0]
    kappa = np.cos(res.state.angles[p.rays.photo, 2])
    big = np.abs(v[:, 0]) > 3 * np.abs(v[:, 1])
    assert np.mean(np.sign(d[big, 0]) == np.sign(v[big, 0] * kappa[big])) > 0.9
    c = p.control
    comp = c.components()
    cv = np.linalg.norm(seg[k:k + len(c.point), 1] - seg[k:k + len(c.point), 0], axis=1) / scale
    assert np.allclose(cv, np.linalg.norm(-res.control_residual[:, :2] * comp[:, :2], axis=1))


def _brute_force_spacing(xy):
    """The median nearest-neighbour distance by all pairwise distances (independent of the
    k-d tree the engine uses)."""
    d = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    return float(np.median(d.min(axis=1)))


@pytest.mark.parametrize("points_per_photo", [15, 60])
def test_automatic_enlargements_follow_the_point_spacing(points_per_photo):
    """The automatic enlargements come from the median nearest-neighbour spacing of the points:
    the median 95 % ellipse is drawn with a major axis of at most half of it (and, the enlargement
    being rounded down to 1, 2 or 5 x 10^k, more than a fifth of it), the median image residual
    at most 0.3 of it; at two densities of points."""
    from engine.files.output import (automatic_ellipse_scale, confidence_scale, point_spacing,
                                     residual_vectors, round_down_125)
    spec = SimulationSpec(strips=2, photos_per_strip=4, points_per_photo=points_per_photo, seed=4)
    t = tables_from_simulation(simulate_block(spec))
    p = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"])
    res = adjust(p)
    rows = point_rows(p, res)
    spacing = _brute_force_spacing(res.state.points[:, :2])
    assert point_spacing(res.state.points) == pytest.approx(spacing, rel=1e-12)
    scale = automatic_ellipse_scale(res.state.points, rows, 0.95)
    assert scale == round_down_125(scale) and scale > 1
    drawn = 2 * confidence_scale(0.95) * np.median(rows.ellipse[:, 0]) * scale
    assert 0.5 * spacing / 2.5 < drawn <= 0.5 * spacing
    seg, r_scale = residual_vectors(p, res)
    k = len(p.rays.photo)
    vec = np.median(np.linalg.norm(seg[:k, 1] - seg[:k, 0], axis=1))       # map units = metres here
    assert r_scale == round_down_125(r_scale) and 0.3 * spacing / 2.5 < vec <= 0.3 * spacing * (1 + 1e-9)


def test_enlargements_round_down_to_one_two_five():
    from engine.files.output import round_down_125
    assert [round_down_125(v) for v in (0.3, 1.0, 1.9, 2.0, 4.99, 5.0, 9.99, 10.0, 2345.0)] == \
        [1.0, 1.0, 1.0, 2.0, 2.0, 5.0, 5.0, 10.0, 2000.0]
