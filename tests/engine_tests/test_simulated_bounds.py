"""Simulated blocks: errors against the known truth fall within the bounds that the computed
covariances predict.

Within one block the errors of neighbouring points are correlated, so averages over its points
are not chi-square distributed. Independent samples come from independent blocks: for each seed
one point and one photo are drawn, and their Mahalanobis distances (with the a-priori variance
factor, the noise being known) are summed: chi-square with 3 and 6 dof per seed.
"""
import numpy as np
import pytest
from scipy.stats import chi2

from engine.problem.build import build_problem, tables_from_simulation
from engine.simulate import SimulationSpec, simulate_block
from engine.solve.solver import SolverOptions, adjust

ALPHA = 0.001


def _run(spec):
    sim = simulate_block(spec)
    t = tables_from_simulation(sim)
    problem = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"],
                            frame="geodetic" if spec.crs else "local", crs=spec.crs)
    return sim, problem, adjust(problem, SolverOptions(variance_factor="a-priori"))


def _truth(sim, problem):
    tp = sim["true_points"]
    index = {p: i for i, p in enumerate(tp["point_id"])}
    rows = np.array([index[p] for p in problem.points.ids])
    points = problem.frame.to_frame(np.stack([tp["X"], tp["Y"], tp["Z"]], -1)[rows])
    ph = sim["true_photos"]
    centres = problem.frame.to_frame(np.stack([ph["X"], ph["Y"], ph["Z"]], -1))
    angles = np.radians(np.stack([ph["omega"], ph["phi"], ph["kappa"]], -1))
    return points, centres, angles


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


@pytest.mark.parametrize("crs,centre,n_seeds", [(None, (500000.0, 5000000.0), 100),
                                                ("EPSG:32633", (820000.0, 5600000.0), 60)])
def test_errors_against_truth_are_within_chi_square_bounds(crs, centre, n_seeds):
    # 100 blocks give 300 dof for the points: a covariance 1.5 times off fails the test
    seeds = range(1, n_seeds + 1)
    rng = np.random.default_rng(99)
    d2_points, d2_photos, sigma_tests = 0.0, 0.0, []
    for seed in seeds:
        spec = SimulationSpec(strips=3, photos_per_strip=6, points_per_photo=25, seed=seed,
                              crs=crs, centre=centre)
        sim, problem, result = _run(spec)
        points, centres, angles = _truth(sim, problem)
        i = rng.integers(len(points))
        err = result.linearization.point_level[i] @ (result.state.points[i] - points[i])
        d2_points += err @ np.linalg.solve(result.point_cov[i], err)
        j = rng.integers(len(centres))
        level = result.linearization.photo_level[j]
        e6 = np.r_[level @ (result.state.centres[j] - centres[j]),
                   _wrap(result.state.angles[j] - angles[j])]
        d2_photos += e6 @ np.linalg.solve(result.photo_cov[j], e6)
        sigma_tests.append(chi2.cdf(result.sigma0 ** 2 * result.dof, result.dof))
    n = len(seeds)
    for d2, dof in ((d2_points, 3 * n), (d2_photos, 6 * n)):
        lo, hi = chi2.ppf([ALPHA / 2, 1 - ALPHA / 2], dof)
        assert lo < d2 < hi, f"sum of Mahalanobis distances {d2:.1f} outside [{lo:.1f}, {hi:.1f}]"
    # the global test of every block passes at alpha (none is rejected two-sided)
    p = np.asarray(sigma_tests)
    assert np.all((p > ALPHA / 2) & (p < 1 - ALPHA / 2))


def test_check_points_agree_with_predicted_precision():
    spec = SimulationSpec(strips=4, photos_per_strip=8, points_per_photo=40, check_points=30,
                          seed=7)
    sim, problem, result = _run(spec)
    points, _, _ = _truth(sim, problem)
    check = np.flatnonzero(problem.points.kind == 4)
    assert len(check) == 30
    err = np.einsum("mij,mj->mi", result.linearization.point_level[check],
                    result.state.points[check] - points[check])
    # independent check points are far apart: use them as one sample each, per coordinate
    z2 = np.sum(err ** 2 / np.einsum("mii->mi", result.point_cov[check]))
    lo, hi = chi2.ppf([ALPHA / 2, 1 - ALPHA / 2], 3 * len(check))
    assert lo < z2 < hi


def test_larger_block_converges_with_sigma0_near_one():
    spec = SimulationSpec(strips=6, photos_per_strip=12, points_per_photo=60, seed=3,
                          approx_position_error=10.0, approx_angle_error=2.0)
    _, _, result = _run(spec)
    lo, hi = chi2.ppf([ALPHA / 2, 1 - ALPHA / 2], result.dof)
    assert lo < result.sigma0 ** 2 * result.dof < hi
    assert len(result.iterations) <= 10
