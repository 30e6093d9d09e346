"""Lens distortion (engine.geometry.distortion): the OpenCV forward model against COLMAP's own
implementation, both directions of both models, the Jacobians against central differences, and
simulated blocks with a distorted lens and an offset principal point adjusted against their
truth (chi-square bounds over independent blocks)."""
import csv
import os
from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from differences import predicted_derivative
from engine.geometry.distortion import BROWN, OPENCV, distorted, distortion_free, opencv_distort
from engine.linearize.kinds import ImageMeasurements
from engine.problem.build import build_problem, tables_from_simulation
from engine.problem.tables import Table
from engine.simulate import SimulationSpec, simulate_block
from engine.solve.solver import SolverOptions, adjust

HERE = os.path.dirname(os.path.abspath(__file__))
ALPHA = 0.001
LENSES = {   # k1 k2 k3 p1 p2 b1 b2 as of a strongly distorted lens of each model (153 mm, 230 mm format)
    "brown": (5e-7, -1e-11, 2e-16, 1e-6, -1e-6, 1e-4, -5e-5, 2e-4),
    "opencv": (-0.1, 0.03, -0.005, 1e-3, -2e-3, 0.02, 0.01, 0.0),
}


def test_opencv_forward_model_equals_colmap():
    """75 projections by COLMAP's FULL_OPENCV camera (scripts/opencv_reference.py): pixels
    from our mm frame (x right, y up, about the image centre) with its y flip."""
    with open(os.path.join(HERE, "data", "opencv_colmap.csv")) as fh:
        rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(fh)]
    s = 0.004                                           # any pixel size
    worst = 0.0
    for r in rows:
        c = r["fx"] * s
        x0, y0 = (r["cx"] - 2000.0) * s, -(r["cy"] - 1500.0) * s
        coeff = np.array([[r["k1"], r["k2"], r["k3"], r["p1"], r["p2"], 0.0, 0.0, 0.0]])
        xd, yd, _ = opencv_distort(np.array([c * r["x_n"]]), np.array([-c * r["y_n"]]), np.array([c]), coeff)
        u = (xd[0] + x0) / s + 2000.0
        v = 1500.0 - (yd[0] + y0) / s
        worst = max(worst, abs(u - r["u"]), abs(v - r["v"]))
    assert len(rows) == 75 and worst < 1e-8, worst


@pytest.mark.parametrize("name", ["brown", "opencv"])
def test_each_direction_inverts_the_other(name):
    rng = np.random.default_rng(1)
    k = 200
    xy = rng.uniform(-110, 110, (k, 2))
    model = np.full(k, BROWN if name == "brown" else OPENCV)
    focal, x0, y0 = np.full(k, 153.0), np.full(k, 0.01), np.full(k, -0.02)
    coeff = np.broadcast_to(np.array(LENSES[name]), (k, 8))
    back = distortion_free(distorted(xy, model, focal, x0, y0, coeff), model, focal, x0, y0, coeff)
    assert np.abs(back - xy).max() < 1e-10
    # and the lens is not the identity: tens of micrometres at the format's edge
    assert np.abs(distorted(xy, model, focal, x0, y0, coeff) - xy).max() > 0.02


def test_opencv_jacobian_by_central_differences():
    rng = np.random.default_rng(2)
    k = 50
    xb, yb = rng.uniform(-100, 100, k), rng.uniform(-100, 100, k)
    focal = np.full(k, 153.0)
    coeff = np.broadcast_to(np.array(LENSES["opencv"]), (k, 8))
    _, _, jac = opencv_distort(xb, yb, focal, coeff)
    h = 1e-4
    for col, (dx, dy) in enumerate(((h, 0.0), (0.0, h))):
        xp, yp, _ = opencv_distort(xb + dx, yb + dy, focal, coeff)
        xm, ym, _ = opencv_distort(xb - dx, yb - dy, focal, coeff)
        num = np.stack([(xp - xm) / (2 * h), (yp - ym) / (2 * h)], axis=-1)
        assert np.abs(num - jac[:, :, col]).max() < 1e-8


def _problem(name, seed=3, **kw):
    spec = SimulationSpec(**dict(dict(strips=3, photos_per_strip=6, points_per_photo=40, seed=seed,
                                      crs="EPSG:32632", principal_point=(0.012, -0.021),
                                      distortion_model=name, distortion=LENSES[name]), **kw))
    sim = simulate_block(spec)
    t = tables_from_simulation(sim)
    return sim, t, build_problem(t["cameras"], t["photos"], t["measurements"], t["control"],
                                 frame="geodetic", crs="EPSG:32632")


@pytest.mark.parametrize("name", ["brown", "opencv"])
def test_ray_jacobians_with_distortion_by_central_differences(name):
    """B and C of the image observations with each lens model against central differences of
    the predicted coordinates (corrections in the level axes at the centre and the point)."""
    _, _, p = _problem(name)
    result = adjust(p)
    state, lin = result.state, result.linearization
    rays = np.arange(0, len(p.rays.photo), 97)
    _, _, jac_photo, jac_point, _ = ImageMeasurements.linearize(p, state, lin.photo_level, lin.point_level,
                                                               p.frame)

    def residual(st):
        return ImageMeasurements.linearize(p, st, p.frame.level_rotations(st.centres),
                                           p.frame.level_rotations(st.points), p.frame)[1][rays]
    j, q = p.rays.photo[rays], p.rays.point[rays]
    for c in range(6):
        num = predicted_derivative(residual, state, lin.photo_level, c, 1e-3 if c < 3 else 1e-7)
        assert np.allclose(num, jac_photo[rays, :, c], rtol=1e-5, atol=1e-7 * np.abs(jac_photo[rays]).max())
    for c in range(3):
        num = predicted_derivative(residual, state, lin.point_level, c, 1e-3, of="point")
        assert np.allclose(num, jac_point[rays, :, c], rtol=1e-5, atol=1e-7 * np.abs(jac_point[rays]).max())
    assert len(np.unique(j)) > 5 and len(np.unique(q)) > 5


def _truth(sim, problem):
    tp = sim["true_points"]
    index = {pid: i for i, pid in enumerate(tp["point_id"])}
    rows = np.array([index[pid] for pid in problem.points.ids])
    return problem.frame.to_frame(np.stack([tp["X"], tp["Y"], tp["Z"]], -1)[rows])


@pytest.mark.parametrize("name", ["brown", "opencv"])
def test_blocks_with_a_distorted_lens_are_adjusted_to_their_truth(name):
    """20 independent blocks per model: one point each, its Mahalanobis distance to the truth
    with the a-priori variance factor; the sum within the chi-square bounds of 60 dof, every
    block's global test passing. Without the lens model the same blocks fail the global test."""
    rng = np.random.default_rng(5)
    d2, n = 0.0, 20
    for seed in range(1, n + 1):
        sim, t, p = _problem(name, seed=seed, points_per_photo=25)
        result = adjust(p, SolverOptions(variance_factor="a-priori"))
        lo, hi = chi2.ppf([ALPHA / 2, 1 - ALPHA / 2], result.dof)
        assert lo < result.sigma0 ** 2 * result.dof < hi
        truth = _truth(sim, p)
        i = rng.integers(len(truth))
        err = result.linearization.point_level[i] @ (result.state.points[i] - truth[i])
        d2 += err @ np.linalg.solve(result.point_cov[i], err)
        if seed == 1:
            cams = {k: v for k, v in t["cameras"].columns.items()
                    if k not in ("distortion_model", "k1", "k2", "k3", "p1", "p2", "b1", "b2", "as")}
            plain = build_problem(Table("CAMERAS", cams), t["photos"], t["measurements"], t["control"],
                                  frame="geodetic", crs="EPSG:32632")
            ignored = adjust(plain, SolverOptions(variance_factor="a-priori"))
            assert ignored.sigma0 ** 2 * ignored.dof > chi2.ppf(1 - ALPHA / 2, ignored.dof)
    lo, hi = chi2.ppf([ALPHA / 2, 1 - ALPHA / 2], 3 * n)
    assert lo < d2 < hi, f"sum of Mahalanobis distances {d2:.1f} outside [{lo:.1f}, {hi:.1f}]"


def test_lens_travels_in_the_state_file_and_is_part_of_its_fingerprint(tmp_path):
    from engine.files.state_file import fingerprint, load_state, save_state, state_problem
    _, t, p = _problem("opencv")
    result = adjust(p)
    path = str(tmp_path / "lens.seqstate")
    save_state(path, p, result.state, {})
    back = state_problem(load_state(path))
    assert np.array_equal(back.cameras.model, p.cameras.model)
    assert np.array_equal(back.cameras.distortion, p.cameras.distortion)
    assert fingerprint(back) == fingerprint(p)
    other = replace(p, cameras=replace(p.cameras, distortion=p.cameras.distortion * 1.01))
    assert fingerprint(other) != fingerprint(p)


def test_unknown_distortion_model_is_named():
    from engine.errors import InputError
    _, t, _ = _problem("brown")
    cams = dict(t["cameras"].columns, distortion_model=np.array(["fisheye"]))
    with pytest.raises(InputError, match="distortion_model.*|fisheye"):
        build_problem(Table("CAMERAS", cams), t["photos"], t["measurements"], t["control"],
                      frame="geodetic", crs="EPSG:32632")


@pytest.mark.parametrize("name", ["brown", "opencv"])
def test_sequential_updates_with_a_lens_equal_a_fresh_adjustment(name):
    """Image measurements switched off and on again with a distorted lens: the sequential
    result equals a fresh adjustment of the same active observations (0.1 mm, 0.1 % in sigmas)."""
    from engine.sequential.block import SequentialBlock
    _, t, p = _problem(name)
    seq = SequentialBlock(p, adjust(p))
    cnt = np.bincount(p.rays.point)
    rays = np.flatnonzero(cnt[p.rays.point] >= 5)[::37][:6]
    for change in (dict(rays_off=rays), dict(rays_on=rays[:3])):
        report = seq.update(**change)
        assert report.method == "sequential"
        _, _, fresh = _problem(name)
        fresh.rays.active[:] = p.rays.active
        ref, res = adjust(fresh), seq.result()
        assert res.dof == ref.dof and abs(res.sigma0 / ref.sigma0 - 1) < 1e-6
        assert np.abs(res.state.points - ref.state.points).max() < 1e-4
        sd, sd_ref = (np.sqrt(np.einsum("mii->mi", c)) for c in (res.point_cov, ref.point_cov))
        assert np.abs(sd / sd_ref - 1).max() < 1e-3
