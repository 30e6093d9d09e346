"""The structured solution (Schur complement, block tridiagonal Cholesky, selected inverse)
equals a dense textbook solution of the same normal equations: x = N^-1 A'Pl, Q = N^-1."""
import numpy as np
import pytest

from engine.linearize import normals as nrm
from engine.problem.build import build_problem, tables_from_simulation
from engine.marginals.covariance import photo_cofactors, point_cofactors
from engine.reduced.structure import ReducedStructure
from engine.reduced.schur import back_substitute, reduce_points
from engine.simulate import SimulationSpec, simulate_block
from engine.linearize.geodetic_block import find_clusters, linearize_geodetic
from engine.solve.initial import initial_state
from engine.linearize.kinds import weights
from engine.solve.solver import adjust
from dense import dense_system

CASES = {
    "local, weighted control": dict(spec=dict(strips=2, photos_per_strip=4, points_per_photo=12)),
    "local, fixed control, several band blocks": dict(
        spec=dict(strips=2, photos_per_strip=9, points_per_photo=10, control_sigma_xy=0.0,
                  control_sigma_z=0.0)),
    "geodetic UTM, mixed kinds": dict(
        spec=dict(strips=3, photos_per_strip=5, points_per_photo=10, crs="EPSG:32632",
                  centre=(690000.0, 5300000.0))),
    "geodetic observations of every kind (clusters, direction sets)": dict(
        spec=dict(strips=2, photos_per_strip=6, points_per_photo=20, crs="EPSG:32633",
                  centre=(820000.0, 5500000.0), geodetic_points=0.3,
                  geodetic={"slope_distance": 6, "horizontal_distance": 4, "zenith": 6, "azimuth": 3,
                            "direction": 3, "angle": 3, "height_difference": 5})),
}


def _problem(spec):
    spec = SimulationSpec(**spec)
    t = tables_from_simulation(simulate_block(spec))
    return build_problem(t["cameras"], t["photos"], t["measurements"], t["control"],
                         frame="geodetic" if spec.crs else "local", crs=spec.crs,
                         geodetic=t["geodetic"] if spec.geodetic else None)


@pytest.mark.parametrize("case", list(CASES))
def test_one_step_and_cofactors_equal_dense(case):
    problem = _problem(CASES[case]["spec"])
    ray_w, ctrl_w, fixed = weights(problem)
    state = initial_state(problem)
    clusters = (find_clusters(len(problem.points.ids), problem.geodetic, problem.n_sets)
                if problem.geodetic is not None else None)
    structure = ReducedStructure(len(problem.photos.ids), problem.rays.photo, problem.rays.point,
                                 len(problem.points.ids), centres=state.centres, clusters=clusters)
    lin = nrm.linearize(problem, state, ray_w, ctrl_w, problem.frame)
    glin = None
    if problem.geodetic is not None:
        g = problem.geodetic
        res, A = linearize_geodetic(g, state.points, state.orient, problem.frame, lin.point_level)
        glin = (res, A, np.where(g.active, 1.0 / g.sigma ** 2, 0.0), res)
        assert len(clusters.size) >= 2
    normals = nrm.form_normals(problem, lin, fixed, structure, glin)
    mat, rhs, v_inv = reduce_points(structure, normals, problem.rays.point)
    factor = mat.cholesky()
    dx_photo = structure.from_ordered(factor.solve(rhs))
    dx_point, dx_sets = back_substitute(normals, v_inv, dx_photo, problem.rays.photo, structure,
                                        problem.n_sets)

    A, p, l, N, g, keep = dense_system(problem, lin, fixed, None if glin is None else glin[:3])
    x = np.linalg.solve(N, g)
    full = np.zeros(len(keep))
    full[keep] = x
    n = len(problem.photos.ids)
    ours = np.r_[dx_photo.ravel(), dx_point.ravel(), dx_sets]
    assert np.abs(ours - full).max() <= 1e-9 * np.abs(full).max()

    Q = np.linalg.inv(N)
    Qfull = np.zeros((len(keep), len(keep)))
    Qfull[np.ix_(keep, keep)] = Q
    z = factor.selected_inverse()
    qp = photo_cofactors(structure, z)
    qx, q_sets = point_cofactors(structure, z, v_inv, normals, fixed, problem.n_sets)
    ref_p = np.stack([Qfull[6 * j:6 * j + 6, 6 * j:6 * j + 6] for j in range(n)])
    ref_x = np.stack([Qfull[6 * n + 3 * i:6 * n + 3 * i + 3, 6 * n + 3 * i:6 * n + 3 * i + 3]
                      for i in range(len(problem.points.ids))])
    # relative to the size of each block's diagonal (the blocks differ by orders of magnitude)
    scale_p = np.sqrt(np.einsum("nii->ni", ref_p))
    scale_x = np.sqrt(np.einsum("mii->mi", ref_x))
    assert np.abs((qp - ref_p) / (scale_p[:, :, None] * scale_p[:, None, :])).max() < 1e-9
    ok = ~fixed
    free = ok[:, :, None] & ok[:, None, :]
    denom = np.where(free, scale_x[:, :, None] * scale_x[:, None, :], 1.0)
    assert np.abs(((qx - ref_x) / denom)[free]).max() < 1e-9
    if fixed.any():
        assert np.all(qx[fixed] == 0.0)
    if problem.n_sets:
        ref_s = np.diag(Qfull)[-problem.n_sets:]
        assert np.abs(q_sets / ref_s - 1).max() < 1e-9
    if "several" in case:
        assert structure.nb >= 2, "the case is meant to exercise more than one band block"


def test_converged_sigma0_equals_dense_residuals():
    problem = _problem(CASES["local, weighted control"]["spec"])
    result = adjust(problem)
    ray_w, ctrl_w, fixed = weights(problem)
    A, p, l, N, g, keep = dense_system(problem, result.linearization, fixed)
    # at convergence the dense step is zero and v'Pv / (n - u) is sigma0^2
    assert np.abs(np.linalg.solve(N, g)).max() < 1e-6
    n_obs = int(np.count_nonzero(p))
    assert result.dof == n_obs - A.shape[1]
    assert abs(result.sigma0 ** 2 - np.sum(p * l ** 2) / result.dof) < 1e-9 * result.sigma0 ** 2


def test_full_covariance_of_chosen_unknowns_equals_dense():
    from engine.marginals.covariance import full_covariance
    problem = _problem(CASES["local, fixed control, several band blocks"]["spec"])
    res = adjust(problem)
    A, p, l, N, g, keep = dense_system(problem, res.linearization, res.fixed)
    Q = np.zeros((len(keep), len(keep)))
    Q[np.ix_(keep, keep)] = np.linalg.inv(N)
    n = len(problem.photos.ids)
    photos = [0, 7, n - 1]
    pts = [3, 40, int(problem.control.point[0])]           # the last one has fixed components
    idx = np.r_[[6 * j + i for j in photos for i in range(6)], [6 * n + 3 * q + i for q in pts for i in range(3)]]
    ref = Q[np.ix_(idx, idx)]
    ours = full_covariance(res.structure, res.factor.solve, res.normals, res.inverses, res.fixed, photos, pts,
                           problem.rays.photo)
    scale = np.sqrt(np.outer(np.diag(ref), np.diag(ref)))
    ok = scale > 0
    assert np.abs((ours - ref)[ok] / scale[ok]).max() < 1e-9
    assert np.all(ours[~ok] == 0)
