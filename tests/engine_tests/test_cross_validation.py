"""Control cross-validation by sequential downdates (engine.quality.cross_validation) against one full
adjustment per left-out control point, and against the simulation's truth: the discrepancies
given - predicted are within their predicted sigmas (chi-square over all points)."""
import numpy as np
from scipy.stats import chi2

from engine.problem.build import build_problem, tables_from_simulation
from engine.quality.cross_validation import cross_validate_control
from engine.sequential.block import SequentialBlock
from engine.simulate import SimulationSpec, simulate_block
from engine.solve.solver import adjust

SPEC = SimulationSpec(strips=3, photos_per_strip=6, points_per_photo=30, seed=5, crs="EPSG:32632",
                      centre=(500000.0, 5000000.0))


def test_leave_one_out_equals_full_adjustments_and_its_sigmas():
    t = tables_from_simulation(simulate_block(SPEC))

    def problem():
        return build_problem(t["cameras"], t["photos"], t["measurements"], t["control"],
                             frame="geodetic", crs="EPSG:32632")
    p = problem()
    res = adjust(p)
    seq = SequentialBlock(p, res)
    cv = cross_validate_control(seq)
    assert np.all(cv.status == "ok") and len(cv.rows) >= 8
    # the block is left as it was
    after = seq.result()
    assert np.abs(after.state.points - res.state.points).max() < 1e-9
    # against a full adjustment without each of three control points
    for n in (0, len(cv.rows) // 2, len(cv.rows) - 1):
        q = problem()
        q.control.active[cv.rows[n]] = False
        r = adjust(q)
        c = cv.rows[n]
        pnt = q.control.point[c]
        level = q.frame.level_rotations(r.state.points[[pnt]])[0]
        ref = level @ (q.control.xyz[c] - r.state.points[pnt])
        ok = np.isfinite(cv.d[n])
        assert np.abs(cv.d[n][ok] - ref[ok]).max() < 1e-4
        s_ref = np.sqrt(np.einsum("ii->i", r.point_cov[pnt]) + q.control.sigma[c] ** 2)
        assert np.abs(cv.sigma[n][ok] / s_ref[ok] - 1).max() < 1e-3
    # the discrepancies are as large as their sigmas say (sum of squares chi-square)
    z2 = np.nansum((cv.d / cv.sigma) ** 2)
    dof = int(np.isfinite(cv.d).sum())
    assert chi2.ppf(0.0005, dof) < z2 < chi2.ppf(0.9995, dof)
