"""The Jacobians the solver uses are those of the residual functions it evaluates, in the
geodetic frame where every level frame turns with its position: central differences of the
residuals with the level frames recomputed at the perturbed state (the exact derivative)."""
import numpy as np
import pytest

from engine.problem.build import build_problem, tables_from_simulation
from engine.geometry.geodetic import KINDS
from engine.linearize.geodetic_block import linearize_geodetic
from engine.linearize.normals import linearize
from engine.simulate import SimulationSpec, simulate_block
from engine.linearize.kinds import weights
from engine.solve.solver import adjust


@pytest.fixture(scope="module")
def solved():
    spec = SimulationSpec(strips=3, photos_per_strip=8, points_per_photo=40, crs="EPSG:32633",
                          centre=(820000.0, 5500000.0), geodetic_points=0.2, seed=6,
                          geodetic={"slope_distance": 15, "horizontal_distance": 10, "zenith": 15,
                                    "azimuth": 8, "direction": 8, "angle": 8, "height_difference": 12})
    t = tables_from_simulation(simulate_block(spec))
    problem = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"],
                            frame="geodetic", crs=spec.crs, geodetic=t["geodetic"])
    return problem, adjust(problem)


def test_geodetic_jacobian_is_the_derivative_of_the_residuals(solved):
    problem, result = solved
    st, g, fr = result.state, problem.geodetic, problem.frame
    lev = fr.level_rotations(st.points)
    _, A = linearize_geodetic(g, st.points, st.orient, fr, lev)
    A = A.toarray()
    m = len(st.points)
    rowscale = np.abs(A).max(axis=1)
    h = 1e-3
    worst = {}
    for col in np.flatnonzero(np.abs(A[:, :3 * m]).sum(0) > 0):
        p, c = divmod(col, 3)
        e = np.zeros((m, 3))
        e[p] = lev[p][c]
        res = [linearize_geodetic(g, st.points + s * h * e, st.orient, fr,
                                  fr.level_rotations(st.points + s * h * e))[0] for s in (1, -1)]
        fd = -(res[0] - res[1]) / (2 * h)
        rel = np.abs(fd - A[:, col]) / rowscale
        for i in np.flatnonzero(rel > 0):
            worst[KINDS[g.kind[i]]] = max(worst.get(KINDS[g.kind[i]], 0.0), rel[i])
    # without the frame-turn terms azimuths and zenith angles were off by ~1e-4
    assert max(worst.values()) < 5e-6, worst


def test_collinearity_jacobian_includes_the_turning_photo_frame(solved):
    problem, result = solved
    ray_w, ctrl_w, fixed = weights(problem)
    st = result.state
    lin = linearize(problem, st, ray_w, ctrl_w, problem.frame)
    level = problem.frame.level_rotations(st.centres)
    h = 1e-2
    for j in (0, 7, 15):
        rays = np.flatnonzero(problem.rays.photo == j)
        for c in range(3):
            res = []
            for s in (1, -1):
                moved = st.copy()
                moved.centres[j] += s * h * level[j][c]
                res.append(linearize(problem, moved, ray_w, ctrl_w, problem.frame).residual[rays])
            fd = -(res[0] - res[1]) / (2 * h)
            an = lin.jac_photo[rays, :, c]
            assert np.abs(fd - an).max() < 1e-6 * np.abs(an).max(), (j, c)
