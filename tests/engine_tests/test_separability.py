"""Separability (engine.quality.separability): the correlations of a point's w-tests against a
dense textbook Q_vv = Q_ll - A N^-1 A' of the same linearization."""
import numpy as np

from dense import dense_system
from engine.problem.build import build_problem, tables_from_simulation
from engine.quality.separability import correlations
from engine.quality.statistics import observation_statistics
from engine.simulate import SimulationSpec, simulate_block
from engine.solve.solver import SolverOptions, adjust


def test_correlations_of_a_points_tests_equal_the_dense_residual_cofactors():
    """For rays of points with two to five rays and for control points: every correlation
    the engine gives equals Q_vv,ab / sqrt(Q_vv,aa Q_vv,bb) of the dense residual cofactor
    matrix between the observation's larger-|w| component and each component of its point's
    other observations (the largest |rho| per observation), to 1e-8."""
    spec = SimulationSpec(strips=2, photos_per_strip=5, points_per_photo=25, seed=3, crs="EPSG:32632")
    t = tables_from_simulation(simulate_block(spec))
    p = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                      crs="EPSG:32632")
    r = adjust(p, SolverOptions(variance_factor="a-priori"))
    st = observation_statistics(p, r, 0.001)
    A, w, _, N, _, keep = dense_system(p, r.linearization, r.fixed)
    # N^-1 through its Jacobi scaling (the photos' and points' unknowns differ by orders of
    # magnitude): the reference's own rounding then stays far below the tolerance
    d = 1.0 / np.sqrt(np.diag(N))
    q = d[:, None] * np.linalg.inv(d[:, None] * N * d[None, :]) * d[None, :]
    qvv = np.diag(np.where(w > 0, 1 / np.where(w > 0, w, 1), 0)) - A @ q @ A.T
    k = len(p.rays.photo)
    rows_of = {("image", a): [2 * a, 2 * a + 1] for a in range(k)}
    rows_of.update({("control", c): [2 * k + 3 * c + j for j in range(3)] for c in range(len(p.control.point))})
    n_rays = np.bincount(p.rays.point, minlength=len(p.points.ids))
    checked = 0
    picks = [("image", int(a)) for a in np.flatnonzero(n_rays[p.rays.point] >= 2)[::17]]
    picks += [("control", int(c)) for c in range(len(p.control.point)) if p.control.kind[c] != 4][:6]
    for kind, i in picks:
        out = correlations(p, r, st, kind, i)
        w_i = st.ray_w[i] if kind == "image" else st.control_w[i]
        mine = rows_of[(kind, i)][int(np.nanargmax(np.abs(w_i)))]
        for other_kind, j, rho in out:
            cols = [c for c in rows_of[(other_kind, j)] if w[c] > 0 and qvv[c, c] * w[c] > 1e-6]
            ref = qvv[mine, cols] / np.sqrt(qvv[mine, mine] * np.diag(qvv)[cols])
            # the largest |rho| (with its sign; equal ones either)
            assert abs(abs(rho) - np.abs(ref).max()) < 1e-8 and np.min(np.abs(ref - rho)) < 1e-8, \
                (kind, i, other_kind, j, rho, ref)
            checked += 1
    assert checked > 20
