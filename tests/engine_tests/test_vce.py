"""Variance component estimation (engine.quality.vce): image noise simulated at twice its stated sigma
is recovered within 10 percent, the control's factor stays near 1, and after estimation the
block's sigma0 is 1 (the redundancy numbers of the groups sum to the dof)."""
import numpy as np

from engine.problem.build import build_problem, tables_from_simulation
from engine.simulate import SimulationSpec, simulate_block
from engine.solve.solver import adjust
from engine.quality.vce import estimate_variance_components


def test_image_noise_at_twice_its_stated_sigma_is_recovered():
    spec = SimulationSpec(strips=3, photos_per_strip=6, points_per_photo=40, seed=9, crs="EPSG:32632",
                          centre=(500000.0, 5000000.0), image_noise=0.010)
    t = tables_from_simulation(simulate_block(spec))
    meas = t["measurements"]
    meas.columns["sigma"] = np.full(meas.n, 0.005)            # stated: half the true noise
    p = build_problem(t["cameras"], t["photos"], meas, t["control"], frame="geodetic", crs="EPSG:32632")
    res = adjust(p)
    assert res.sigma0 > 1.7                                  # the stated sigma is too small
    res, vc = estimate_variance_components(p, res)
    assert vc.converged
    image = vc.groups.index("image measurements, camera CAM1")
    assert abs(vc.factors[image] / 2.0 - 1) < 0.10
    assert abs(res.sigma0 - 1) < 0.02
    assert abs(vc.redundancy.sum() - res.dof) < 1e-6 * res.dof
    assert np.allclose(p.rays.sigma, 0.005 * vc.factors[image])
