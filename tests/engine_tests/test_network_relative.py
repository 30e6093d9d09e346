"""Relative precision of point pairs in a network adjustment (engine.network.adjust pairs=):
against the dense textbook inverse of the normal equations on a fixed network; on a free one
the standard deviation of the distance between two points (an estimable quantity) does not
depend on the datum, while the points' and the differences' covariances do (a rotation of the
datum turns the differences)."""
import os
from dataclasses import replace

import numpy as np
import pytest

from engine.files.gama import read_gama
from engine.geometry.frames import LocalFrame
from engine.linearize.geodetic_block import whitening
from engine.marginals.relative import distance_azimuth_precision
from engine.network.adjust import adjust_network, linearize
from engine.network.from_gama import problem_from_gama
from refdata import ref_path

GAMA = ref_path("gnu-gama", "gama-local")
pytestmark = pytest.mark.skipif(not os.path.isdir(GAMA), reason="reference data not found")


def _problem(name):
    return problem_from_gama(read_gama(os.path.join(GAMA, name + ".gkf")), LocalFrame())


def _all_pairs(problem):
    m = len(problem.point_ids)
    return np.array([(a, b) for a in range(m) for b in range(a + 1, m)], dtype=np.int64)


def test_relative_covariances_equal_the_dense_inverse_on_a_fixed_network():
    problem = _problem("gama-local")
    pairs = _all_pairs(problem)
    res = adjust_network(problem, pairs=pairs)
    # the textbook: Q = (A' P A)^-1 at the solution, Q_rel = Q_aa + Q_bb - Q_ab - Q_ba
    raw, A, index = linearize(problem, res.points, res.orientations)
    wa = (whitening(problem.observations) @ A).toarray()
    q = np.linalg.inv(wa.T @ wa) * res.variance_factor
    m = len(problem.point_ids)
    full = np.zeros((3 * m, 3 * m))
    rows = index.ravel()
    ok = rows >= 0
    full[np.ix_(np.flatnonzero(ok), np.flatnonzero(ok))] = q[np.ix_(rows[ok], rows[ok])]
    a3 = 3 * pairs[:, 0][:, None] + np.arange(3)
    b3 = 3 * pairs[:, 1][:, None] + np.arange(3)
    ref = (full[a3[:, :, None], a3[:, None, :]] + full[b3[:, :, None], b3[:, None, :]]
           - full[a3[:, :, None], b3[:, None, :]] - full[b3[:, :, None], a3[:, None, :]])
    assert np.abs(res.pair_cov - ref).max() < 1e-12 * np.abs(ref).max()
    assert np.abs(ref).max() > 0


@pytest.mark.parametrize("name", ["krumm/2D/Hoepke_Distance_free", "krumm/2D/Wolf_DistanceDirectionAngle_free"])
def test_the_precision_of_distances_does_not_depend_on_the_datum(name):
    problem = _problem(name)
    pairs = _all_pairs(problem)
    m = len(problem.point_ids)
    datums = [np.ones(m, dtype=bool), np.arange(m) < 3, np.arange(m) >= m - 3]
    results = [adjust_network(replace(problem, datum_points=d), pairs=pairs) for d in datums]

    def distance_sd(r):
        a, b = r.points[pairs[:, 0]], r.points[pairs[:, 1]]
        return distance_azimuth_precision(problem.frame.level_rotations(a), a, b, r.pair_cov)

    dist, s_dist, s_az = distance_sd(results[0])
    for r in results[1:]:
        assert np.abs(r.point_cov - results[0].point_cov).max() > 1e-3 * np.abs(results[0].point_cov).max()
        assert np.abs(r.pair_cov - results[0].pair_cov).max() > 1e-3 * np.abs(results[0].pair_cov).max()
        assert np.allclose(distance_sd(r)[1], s_dist, rtol=1e-8, atol=0)
    # a distance the network observed is known better than that one observation
    o = problem.observations
    where = {tuple(p): i for i, p in enumerate(pairs)}
    scale = np.sqrt(results[0].variance_factor)
    observed = [(where[(min(a, b), max(a, b))], sigma) for a, b, k, sigma in
                zip(o.station, o.target, o.kind, o.sigma) if k == 1]
    assert observed
    for i, sigma in observed:
        assert 0 < s_dist[i] < sigma * scale
    assert np.all(s_az[dist > 0] > 0)
