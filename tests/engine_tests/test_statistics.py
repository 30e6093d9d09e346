"""Observation statistics (engine.quality.statistics) against a dense textbook computation at the same
linearization: Q_vv = Q_ll -/+ A N^-1 A', redundancy numbers, w, the 2D ray test, MDB; the
redundancy numbers sum to the degrees of freedom; the global test."""
import numpy as np
import pytest
from scipy.stats import chi2, norm

from engine.problem.build import build_problem, tables_from_simulation
from engine.simulate import SimulationSpec, simulate_block
from engine.solve.solver import adjust
from engine.quality.statistics import global_test, mdb_factor, observation_statistics
from dense import dense_system

CASES = {
    "local, weighted control": dict(strips=2, photos_per_strip=4, points_per_photo=12),
    "geodetic UTM, fixed control": dict(strips=2, photos_per_strip=6, points_per_photo=10,
                                        crs="EPSG:32632", centre=(690000.0, 5300000.0),
                                        control_sigma_xy=0.0, control_sigma_z=0.0),
}


def _case(name, off=()):
    spec = SimulationSpec(**CASES[name])
    t = tables_from_simulation(simulate_block(spec))
    p = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"],
                      frame="geodetic" if spec.crs else "local", crs=spec.crs)
    p.rays.active[list(off)] = False
    return p, adjust(p)


@pytest.mark.parametrize("name", list(CASES))
def test_statistics_equal_dense(name):
    p, res = _case(name, off=[5, 40])
    st = observation_statistics(p, res)
    A, w, l, N, g, keep = dense_system(p, res.linearization, res.fixed)   # absent points fixed
    Q = np.linalg.inv(N)
    k = len(p.rays.photo)
    aqa = np.einsum("ri,ij,sj->rs", A[:2 * k], Q, A[:2 * k], optimize=True)
    used = p.rays.active & ~res.absent[p.rays.point]
    for a in np.flatnonzero(~res.absent[p.rays.point]):
        blk = aqa[2 * a:2 * a + 2, 2 * a:2 * a + 2]
        qll = np.diag(p.rays.sigma[a] ** 2)
        ref = qll - blk if used[a] else qll + blk
        assert np.allclose(st.ray_qvv[a], ref, rtol=1e-7, atol=1e-9 * qll.max()), a
    v = -res.ray_residual
    ref_w = v / np.sqrt(np.einsum("kii->ki", st.ray_qvv))
    # components without redundancy (below R_MIN: rounding) have no test
    from engine.quality.statistics import R_MIN
    ref_w[used[:, None] & ~(st.ray_r > R_MIN)] = np.nan
    assert np.allclose(st.ray_w, ref_w, equal_nan=True)
    assert np.all(np.isnan(st.ray_r[~used])) and np.all(st.ray_r[used] > 0) and np.all(st.ray_r[used] < 1)
    # redundancy numbers sum to the degrees of freedom
    total = np.nansum(st.ray_r) + np.nansum(st.control_r)
    assert abs(total - res.dof) < 1e-6 * res.dof
    # the 2D test of a ray and the MDB by their textbook formulas
    a = int(np.flatnonzero(used & (st.ray_t_dof == 2))[3])
    assert st.ray_t[a] == pytest.approx(v[a] @ np.linalg.solve(st.ray_qvv[a], v[a]), rel=1e-9)
    d0 = norm.ppf(1 - 0.001 / 2) + norm.ppf(0.8)
    assert st.ray_mdb[a, 0] == pytest.approx(d0 * p.rays.sigma[a, 0] / np.sqrt(st.ray_r[a, 0]), rel=1e-12)
    free = used & ~res.fixed[p.rays.point].all(axis=1)
    assert np.all(st.ray_external[free] > 0)
    assert np.all(st.ray_external[used & ~free] < 1e-12)        # fixed control does not move


def test_global_test_and_mdb_factor():
    assert mdb_factor(0.001, 0.80) == pytest.approx(4.13, abs=0.005)     # Baarda's delta0
    t = global_test(105.0, 100, 0.05)
    assert t["passed"] and t["lower"] == pytest.approx(chi2.ppf(0.025, 100))
    assert not global_test(160.0, 100, 0.05)["passed"]
    # a block simulated with its stated noise passes
    p, res = _case("local, weighted control")
    assert observation_statistics(p, res).global_test["passed"]


def test_w_of_a_simulated_block_and_a_planted_blunder():
    """The w of a block simulated with its stated noise have mean square 1; an image blunder of
    30 micrometres planted into one measurement has the largest |w|, above z(1 - 0.001/2)."""
    from engine.problem.tables import Table
    spec = SimulationSpec(strips=3, photos_per_strip=6, points_per_photo=40, seed=12)
    t = tables_from_simulation(simulate_block(spec))
    meas = t["measurements"]
    cols = {k: np.asarray(v).copy() for k, v in meas.columns.items()}
    counts = np.unique(cols["point_id"], return_counts=True)
    well = set(counts[0][counts[1] >= 5])
    row = next(i for i, pid in enumerate(cols["point_id"]) if pid in well)
    clean = build_problem(t["cameras"], t["photos"], meas, t["control"])
    st = observation_statistics(clean, adjust(clean))
    w2 = st.ray_w[np.isfinite(st.ray_w)] ** 2
    assert 0.85 < w2.mean() < 1.15
    cols["x"] = cols["x"].astype(float)
    cols["x"][row] += 0.030
    bad = build_problem(t["cameras"], t["photos"], Table(meas.name, cols, meas.rows, meas.fields), t["control"])
    st = observation_statistics(bad, adjust(bad))
    worst = np.nanargmax(np.abs(st.ray_w[:, 0]))
    assert bad.rays.row[worst] == meas.rows[row]
    assert abs(st.ray_w[worst, 0]) > norm.ppf(1 - 0.001 / 2)


def test_geodetic_statistics_equal_dense_and_redundancy_sums_to_dof():
    """A block with geodetic observations of every kind (networks, direction sets) and a
    correlated pair: Q_vv of the geodetic observations against the dense N^-1, and all
    redundancy numbers sum to the degrees of freedom."""
    from engine.linearize.geodetic_block import linearize_geodetic
    from engine.problem.tables import Table
    spec = SimulationSpec(strips=2, photos_per_strip=6, points_per_photo=20, crs="EPSG:32633",
                          centre=(820000.0, 5500000.0), geodetic_points=0.3,
                          geodetic={"slope_distance": 6, "horizontal_distance": 4, "zenith": 6, "azimuth": 3,
                                    "direction": 3, "angle": 3, "height_difference": 5})
    t = tables_from_simulation(simulate_block(spec))
    g = t["geodetic"]
    ids, kinds = np.asarray(g.columns["obs_id"]), list(g.columns["kind"])
    sig = np.asarray(g.columns["sigma"], dtype=float)
    dist = [i for i, kd in enumerate(kinds) if kd == "slope_distance"][:2]
    cov = Table("COVARIANCE", {"obs_id_a": [ids[dist[0]]], "obs_id_b": [ids[dist[1]]],
                               "value": [0.3 * sig[dist[0]] * sig[dist[1]]]})
    p = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                      crs="EPSG:32633", geodetic=g, covariance=cov)
    res = adjust(p)
    st = observation_statistics(p, res)
    total = np.nansum(st.ray_r) + np.nansum(st.control_r) + np.nansum(st.geodetic_r)
    assert abs(total - res.dof) < 1e-6 * res.dof
    assert np.isfinite(st.geodetic_w).all()
    assert np.all(st.geodetic_external[p.geodetic.active] > 0)
    # dense: Q_vv = C - A N^-1 A' for the geodetic rows (the whitened system's N)
    geo = p.geodetic
    s = res.state
    resid, Ag = linearize_geodetic(geo, s.points, s.orient, p.frame, res.linearization.point_level)
    from engine.linearize.geodetic_block import whitening
    W = whitening(geo)
    A, wts, l, N, gvec, keep = dense_system(p, res.linearization, res.fixed,
                                            (W @ resid, (W @ Ag).tocsr(), geo.active.astype(float)))
    Q = np.linalg.inv(N)
    rows = A[-len(geo.ids):]
    # un-whiten: A_raw = W^-1 A_white
    Winv = np.linalg.inv(W.toarray())
    a_raw = Winv @ rows
    C = Winv @ Winv.T
    qvv = C - a_raw @ Q @ a_raw.T
    ref_w = -res.geodetic_residual / np.sqrt(np.diag(qvv))
    assert np.allclose(st.geodetic_w, ref_w, rtol=1e-6)
    ref_r = np.diag(qvv @ np.linalg.inv(C))
    assert np.allclose(st.geodetic_r, ref_r, rtol=1e-6, atol=1e-9)
    # and the rays of network points against the dense Q as well
    k = len(p.rays.photo)
    net = np.flatnonzero(res.clusters.of_point[p.rays.point] >= 0)
    assert len(net) > 20
    for a in net:
        blk = A[2 * a:2 * a + 2] @ Q @ A[2 * a:2 * a + 2].T
        ref = np.diag(p.rays.sigma[a] ** 2) - blk
        assert np.allclose(st.ray_qvv[a], ref, rtol=1e-7, atol=1e-9 * p.rays.sigma[a].max() ** 2), a


def test_statistics_after_sequential_updates_equal_fresh():
    """The blocks of S^-1 the statistics need are downdated with every sequential correction:
    after switching measurements and a control point off (no relinearization) the statistics
    equal those of a fresh adjustment of the same active observations."""
    from engine.sequential.block import SequentialBlock
    spec = SimulationSpec(strips=2, photos_per_strip=6, points_per_photo=30, seed=4, crs="EPSG:32632",
                          centre=(600000.0, 5100000.0))
    t = tables_from_simulation(simulate_block(spec))

    def problem():
        return build_problem(t["cameras"], t["photos"], t["measurements"], t["control"],
                             frame="geodetic", crs="EPSG:32632")
    p = problem()
    seq = SequentialBlock(p, adjust(p))
    cnt = np.bincount(p.rays.point)
    rays = np.flatnonzero(cnt[p.rays.point] >= 4)[::11][:6]
    seq.update(rays_off=rays[:3])
    seq.update(rays_off=rays[3:], control_off=[1])
    assert seq.statistics_current
    a = observation_statistics(p, seq.result())
    q = problem()
    q.rays.active[:] = p.rays.active
    q.control.active[:] = p.control.active
    b = observation_statistics(q, adjust(q))
    # exactly the dense Q_vv of the linearized system the sequential block stands for
    from dataclasses import replace
    from engine.linearize.kinds import weights
    ray_w, ctrl_w, fixed = weights(p)
    res = seq.result()
    ray_w[res.absent[p.rays.point]] = 0.0
    lin = replace(seq.lin, weight=ray_w, control_weight=ctrl_w)
    A, _, _, N, _, _ = dense_system(p, lin, fixed | res.absent[:, None])
    Q = np.linalg.inv(N)
    for i in np.r_[rays, np.flatnonzero(p.rays.active)[::7]]:
        blk = A[2 * i:2 * i + 2] @ Q @ A[2 * i:2 * i + 2].T
        qll = np.diag(p.rays.sigma[i] ** 2)
        ref = qll - blk if p.rays.active[i] else qll + blk
        assert np.allclose(a.ray_qvv[i], ref, rtol=1e-7, atol=1e-9 * qll.max()), i
    # and close to a fresh adjustment (which linearizes at its own solution: r to 1e-3)
    assert a.dof == b.dof
    assert np.allclose(a.ray_r, b.ray_r, atol=2e-3, equal_nan=True)
    assert np.allclose(a.ray_w, b.ray_w, atol=2e-2, equal_nan=True)
    assert np.allclose(a.control_r, b.control_r, atol=2e-3, equal_nan=True)


def test_relative_covariances_equal_dense():
    from engine.marginals.relative import relative_covariances
    spec = SimulationSpec(strips=2, photos_per_strip=6, points_per_photo=20, crs="EPSG:32633",
                          centre=(820000.0, 5500000.0), geodetic_points=0.3,
                          geodetic={"slope_distance": 8, "zenith": 6, "height_difference": 5})
    t = tables_from_simulation(simulate_block(spec))
    p = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                      crs="EPSG:32633", geodetic=t["geodetic"])
    res = adjust(p)
    pairs, cov = relative_covariances(p, res)
    assert len(pairs) >= 5
    from engine.linearize.geodetic_block import linearize_geodetic, whitening
    s = res.state
    resid, Ag = linearize_geodetic(p.geodetic, s.points, s.orient, p.frame, res.linearization.point_level)
    W = whitening(p.geodetic)
    A, _, _, N, _, keep = dense_system(p, res.linearization, res.fixed,
                                       (W @ resid, (W @ Ag).tocsr(), p.geodetic.active.astype(float)))
    Q = np.zeros((len(keep), len(keep)))
    Q[np.ix_(keep, keep)] = np.linalg.inv(N)
    n = len(p.photos.ids)
    for (a, b), c in zip(pairs, cov):
        ia, ib = 6 * n + 3 * a + np.arange(3), 6 * n + 3 * b + np.arange(3)
        d = np.r_[-np.eye(3), np.eye(3)]
        idx = np.r_[ia, ib]
        ref = d.T @ Q[np.ix_(idx, idx)] @ d * res.variance_factor
        assert np.allclose(c, ref, rtol=1e-7, atol=1e-12)


def test_relative_covariances_of_points_sharing_photos_equal_dense():
    from engine.marginals.relative import neighbour_pairs, photo_pair_covariances
    p, res = _case("local, weighted control")
    pairs, found = neighbour_pairs(p, res)
    assert len(pairs) >= 10 and found == len(pairs)
    cov = photo_pair_covariances(p, res, pairs, res.factor.solve)
    A, _, _, N, _, keep = dense_system(p, res.linearization, res.fixed)
    Q = np.zeros((len(keep), len(keep)))
    Q[np.ix_(keep, keep)] = np.linalg.inv(N)
    n = len(p.photos.ids)
    d = np.r_[-np.eye(3), np.eye(3)]
    for (a, b), c in zip(pairs, cov):
        idx = np.r_[6 * n + 3 * a + np.arange(3), 6 * n + 3 * b + np.arange(3)]
        ref = d.T @ Q[np.ix_(idx, idx)] @ d * res.variance_factor
        assert np.allclose(c, ref, rtol=1e-7, atol=1e-14), (a, b)


def test_external_reliability_of_a_ray_is_the_shift_of_its_point_by_its_mdb():
    """Put the MDB of one coordinate into the observation and adjust again: the point moves
    by the external reliability (linear: to 1 %)."""
    p, res = _case("local, weighted control")
    st = observation_statistics(p, res)
    cnt = np.bincount(p.rays.point)
    a = next(i for i in range(len(p.rays.photo)) if cnt[p.rays.point[i]] >= 4
             and not res.fixed[p.rays.point[i]].any())
    shifts = []
    for c in (0, 1):
        q, _ = _case("local, weighted control")
        q.rays.xy[a, c] += st.ray_mdb[a, c]
        moved = adjust(q).state.points[p.rays.point[a]] - res.state.points[p.rays.point[a]]
        shifts.append(np.linalg.norm(moved))
    # the statistics report the larger of the two coordinates' shifts
    assert abs(max(shifts) / st.ray_external[a] - 1) < 0.01


def test_ray_cofactors_kept_current_by_sequential_updates():
    """The rays' A Q A' downdated with every correction (and recomputed for changed points)
    equals a full computation from the updated S^-1 blocks."""
    from engine.sequential.block import SequentialBlock
    from engine.quality.statistics import ray_cofactors
    p, res = _case("geodetic UTM, fixed control")
    seq = SequentialBlock(p, res)
    seq.track_ray_cofactors(ray_cofactors(p, seq.result()))
    cnt = np.bincount(p.rays.point)
    rays = np.flatnonzero(cnt[p.rays.point] >= 4)[::13][:5]
    for i in rays[:3]:
        seq.update(rays_off=[i])
    seq.update(rays_off=rays[3:], rays_on=rays[:1])
    ref = ray_cofactors(p, seq.result())
    ok = np.isfinite(ref).all(axis=(1, 2))
    assert np.array_equal(ok, np.isfinite(seq.ray_cofactors).all(axis=(1, 2)))
    scale = np.einsum("kii->ki", np.abs(ref[ok])).max(axis=1)[:, None, None]
    assert np.abs((seq.ray_cofactors[ok] - ref[ok]) / scale).max() < 1e-9
