"""Self-calibration: camera parameters estimated with the block (engine.reduced.border).

Published: DBAT's CAMCAL project (PhotoModeler calibration sheet, nine camera parameters) to
the digits DBAT prints, and DBAT's prague2016 adjustments of the same sheet with PhotoModeler's
calibrated lens held fixed (which checks the sign convention of the Brown model). Textbook: a
small calibrated block against the dense inverse of its normal matrix. Known truth: simulated
blocks with a distorted lens, a principal point offset and a focal length error, the
recovered parameters within their standard deviations (chi-square over many seeds).
"""
import os

import numpy as np
import pytest
from scipy.stats import chi2

from dense import dense_system
from differences import predicted_derivative
import engine.reduced.border as border_module
from engine.errors import InputError
from engine.geometry.distortion import CAMERA_PARAMETERS
from engine.linearize.kinds import ImageMeasurements
from engine.problem.build import build_problem, tables_from_simulation
from engine.problem.calibration import global_parameters, ray_columns
from engine.quality.statistics import observation_statistics
from engine.simulate import SimulationSpec, simulate_block
from engine.solve.initial import initial_state
from engine.solve.solver import SolverOptions, adjust
from refdata import (CAMCAL, PRAGUE_CAM, Printed, assert_photos_printed, assert_printed, camcal_tables,
                     dbat_report, ref_path)

ALPHA = 0.001
needs_reference = pytest.mark.skipif(not __import__("os").path.isdir(ref_path()),
                                     reason="reference data not found")


def _camera_report(path):
    """{name: (value, deviation)} of the camera section of a DBAT report (Printed numbers)."""
    out, name = {}, None
    for line in open(path, encoding="utf-8"):
        s = line.strip()
        head = s.split(" - ")[0].rstrip(":")
        if s.endswith(":"):       # a parameter's heading (or another one: Format width, ...)
            name = head if head in ("Camera Constant", "px", "py", "K1", "K2", "K3", "P1", "P2", "as") else None
            if name:
                out[name] = [None, None]
        elif name and s.startswith("Value:"):
            out[name][0] = Printed(s.split()[1])
        elif name and s.startswith("Deviation:"):
            out[name][1] = Printed(s.split()[1])
    return out


@needs_reference
@pytest.mark.parametrize("variant, published", [("weighted", "1.60984"), ("fixed", "1.78095")])
def test_prague2016_fixed_lens_reproduces_dbat(variant, published):
    """PhotoModeler's calibrated lens (K1 K2 K3 P1 P2) held fixed, control weighted (1 mm) or
    fixed: DBAT's sigma0 (its 2016 report) to the printed digits. With the opposite sign of the
    Brown correction the same data give sigma0 38."""
    t = camcal_tables(ref_path(*PRAGUE_CAM, "pmexports", f"{variant}-no-orient-pmexport.txt"),
                      PRAGUE_CAM + ("ref", f"ctrlpts-{variant}.txt"))
    p = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], units="mm")
    r = adjust(p)
    ref = dbat_report(ref_path(*PRAGUE_CAM, "dbatexports", f"{variant}-dbatreport.txt"))
    assert float(ref["sigma0"]) == float(published)
    assert_printed(r.sigma0, ref["sigma0"], "sigma0")


@pytest.fixture(scope="module")
def camcal():
    t = camcal_tables(ref_path(*CAMCAL, "pmexports", "camcal-pmexport.txt"), CAMCAL + ("ref", "camcal-fixed.txt"),
                      calibrate="focal x0 y0 k1 k2 k3 p1 p2 as", fixed_control=True)
    p = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], units="mm")
    return p, adjust(p)


@needs_reference
def test_camcal_sigma0_redundancy_and_unknowns(camcal):
    p, r = camcal
    ref = dbat_report(ref_path(*CAMCAL, "dbatexports", "camcal-dbatreport.txt"))
    assert r.dof == ref["dof"] == 3725
    assert r.n_unknowns == 423 and r.params.size == 9         # 9 IO, 126 EO, 288 OP
    assert_printed(r.sigma0, ref["sigma0"], "sigma0")


@needs_reference
def test_camcal_camera_parameters_and_deviations_to_printed_digits(camcal):
    """DBAT prints py with y down (ours is up) and the principal point, like us, in the image
    coordinates before the aspect scaling."""
    p, r = camcal
    ref = _camera_report(ref_path(*CAMCAL, "dbatexports", "camcal-dbatreport.txt"))
    sd = np.sqrt(np.diag(r.theta_cov))
    names = {"focal": "Camera Constant", "x0": "px", "y0": "py", "k1": "K1", "k2": "K2", "k3": "K3",
             "p1": "P1", "p2": "P2", "as": "as"}
    for i, (_, name) in enumerate(r.params.labels()):
        value, dev = ref[names[name]]
        sign = -1.0 if name == "y0" else 1.0
        assert_printed(sign * r.state.theta[i], value, name)
        assert_printed(sd[i], dev, f"sigma {name}")


@needs_reference
def test_camcal_photo_orientations_to_printed_digits(camcal):
    p, r = camcal
    ref = dbat_report(ref_path(*CAMCAL, "dbatexports", "camcal-dbatreport.txt"))
    centres = p.frame.from_frame(r.state.centres)
    angles = np.degrees(r.state.angles)
    sd = np.sqrt(np.einsum("nii->ni", r.photo_cov))
    assert len(ref["photos"]) == 21
    # the angles, like the centres, within one unit of DBAT's last digit (its stopping rule)
    assert_photos_printed(ref["photos"], [str(j + 1) for j in range(len(p.photos.ids))], centres, angles, sd,
                          angle_digits=1)


# Ebner's 12 parameters of a film camera (image base 76 mm on the 230 mm format): a few
# micrometres each at the format's edge
EBNER_LENS = (1e-8, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
              1e-5, -2e-5, 1e-7, -2e-7, 2e-7, -1e-7, 2e-9, -1e-9, 1e-9, -2e-9, 2e-11, -1e-11)


# Grün's 44 parameters of a film camera (image base 92 mm on the 230 mm format, 60 % overlap):
# each a displacement of up to 2 micrometres where its polynomial is 1
GRUEN_LENS = (0.0,) * 20 + tuple(0.002 * np.sin(np.arange(1, 45) * 1.7))


def _simulated(seed, model="brown", calibrate="focal x0 y0 k1 k2 p1 p2", **kw):
    lens = {"brown": (1e-8, 0.0, 0.0, 1e-7, -1e-7), "opencv": (-0.05, 0.01, 0.0, 1e-4, -2e-4),
            "ebner": EBNER_LENS, "gruen": GRUEN_LENS}[model]
    if model == "ebner":
        model, kw = "brown", dict(dict(ap_base=76.0), **kw)
    if model == "gruen":
        model, kw = "brown", dict(dict(ap_base=92.0, ap_model="gruen44"), **kw)
    spec = SimulationSpec(**dict(dict(strips=3, photos_per_strip=7, points_per_photo=40, seed=seed,
                                      crs="EPSG:32632", principal_point=(0.010, -0.010), relief=150.0,
                                      distortion_model=model, distortion=lens, focal_error=0.020,
                                      calibrate=calibrate), **kw))
    sim = simulate_block(spec)
    t = tables_from_simulation(sim)
    p = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                      crs="EPSG:32632")
    truth = build_problem(tables_from_simulation({"cameras": sim["true_camera"]})["cameras"], t["photos"],
                          t["measurements"], t["control"], frame="geodetic", crs="EPSG:32632").cameras.values()
    return sim, p, truth


@pytest.mark.parametrize("model, calibrate", [("brown", "focal x0 y0 k1 k2 k3 p1 p2 b2 as"),
                                              ("opencv", "focal x0 y0 k1 k2 k3 p1 p2 b1 b2"),
                                              ("ebner", "focal x0 y0 k1 ebner"),
                                              ("gruen", "focal x0 y0 k2 gruen")])
def test_camera_jacobians_by_central_differences(model, calibrate):
    """E, the Jacobian of the predicted image coordinates by every camera parameter, against
    central differences of the residuals (at a state away from the truth)."""
    sim, p, _ = _simulated(2, model, calibrate, strips=2, photos_per_strip=4)
    if model == "brown":
        p.cameras.calibrate[:, CAMERA_PARAMETERS.index("b1")] = True    # with as: the Jacobian only
    params = global_parameters(p)
    state = initial_state(p)
    state.theta = state.theta + 0.3 * np.abs(state.theta) + 1e-3 * (np.abs(state.theta) == 0) * \
        np.array([{"focal": 1, "x0": 1, "y0": 1}.get(n, 0) for _, n in params.labels()])
    lv = p.frame.level_rotations(state.centres), p.frame.level_rotations(state.points)
    E = ImageMeasurements.linearize(p, state, *lv, p.frame, params)[4]
    E = ray_columns(E, params, p.photos.camera[p.rays.photo])

    def residual(st):
        return ImageMeasurements.linearize(p, st, *lv, p.frame, params)[1]
    for c, (_, name) in enumerate(params.labels()):
        scale = np.abs(E[:, :, c]).max()
        h = 1e-4 / max(scale / 0.1, 1e-12) if name not in ("focal", "x0", "y0") else 1e-4
        num = predicted_derivative(residual, state, None, c, h, of="theta")
        assert np.allclose(num, E[:, :, c], rtol=1e-5, atol=1e-6 * scale), name


def _two_cameras(sim):
    """The simulated block's photos split between two cameras of the same calibration, the
    second calibrating fewer parameters (columns of two cameras in the border)."""
    t = tables_from_simulation(sim)
    cams = {k: np.r_[v, v] for k, v in t["cameras"].columns.items()}
    cams["camera_id"] = np.array(["CAM1", "CAM2"])
    cams["calibrate"] = np.array([cams["calibrate"][0], "focal k1"])
    t["cameras"] = type(t["cameras"])("CAMERAS", cams)
    ph = dict(t["photos"].columns)
    ph["camera_id"] = np.where(np.arange(len(ph["camera_id"])) % 2, "CAM2", "CAM1")
    t["photos"] = type(t["photos"])("PHOTOS", ph)
    return build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                         crs="EPSG:32632")


@pytest.mark.parametrize("cameras", [1, 2])
def test_calibrated_block_equals_the_dense_solution(cameras):
    """A small calibrated block at its solution (one camera, or two sharing the photos): the
    marginal covariances of photos, points and camera parameters and the rays' redundancy
    numbers equal those of the dense inverse of the full normal matrix (unknowns photos,
    points, camera parameters), and the dense gradient vanishes there."""
    sim, p, _ = _simulated(4, strips=2, photos_per_strip=5, points_per_photo=25)
    if cameras == 2:
        p = _two_cameras(sim)
        assert global_parameters(p).size == 7 + 2
    r = adjust(p, SolverOptions(variance_factor="a-priori"))
    lin, params = r.linearization, r.params
    A, w, l, _, _, keep = dense_system(p, lin, r.fixed)
    k = len(p.rays.photo)
    E = ray_columns(lin.jac_camera, params, p.photos.camera[p.rays.photo]).transpose(0, 1, 2).reshape(2 * k, -1)
    A = np.hstack([A, np.vstack([E, np.zeros((len(A) - 2 * k, params.size))])])
    N = A.T @ (w[:, None] * A)
    gradient = A.T @ (w * l)
    Q = np.linalg.inv(N)
    assert np.abs(gradient).max() < 1e-6 * np.sqrt(np.diag(N)).max()
    n = len(p.photos.ids)
    g = params.size
    np.testing.assert_allclose(r.theta_cov, Q[-g:, -g:], rtol=1e-7, atol=0)
    for j in range(n):
        np.testing.assert_allclose(r.photo_cov[j], Q[6 * j:6 * j + 6, 6 * j:6 * j + 6], rtol=1e-6,
                                   atol=1e-9 * np.abs(Q[6 * j:6 * j + 6, 6 * j:6 * j + 6]).max())
    col = np.full(keep.size, -1)
    col[np.flatnonzero(keep)] = np.arange(keep.sum())
    for i in range(0, len(p.points.ids), 7):
        idx = col[6 * n + 3 * i:6 * n + 3 * i + 3]
        if (idx < 0).any():
            continue
        np.testing.assert_allclose(r.point_cov[i], Q[np.ix_(idx, idx)], rtol=1e-6,
                                   atol=1e-9 * np.abs(Q[np.ix_(idx, idx)]).max())
    # relative covariances of point pairs (the relative ellipses): Q_pp + Q_qq - 2 Q_pq
    from engine.marginals.relative import photo_pair_covariances
    live = [i for i in range(0, len(p.points.ids), 5) if (col[6 * n + 3 * i:6 * n + 3 * i + 3] >= 0).all()]
    pairs = np.array(list(zip(live[:-1], live[1:])))
    rel = photo_pair_covariances(p, r, pairs, r.factor.solve)
    for (a, b), q in zip(pairs, rel):
        ia, ib = col[6 * n + 3 * a:6 * n + 3 * a + 3], col[6 * n + 3 * b:6 * n + 3 * b + 3]
        ref = Q[np.ix_(ia, ia)] + Q[np.ix_(ib, ib)] - Q[np.ix_(ia, ib)] - Q[np.ix_(ib, ia)]
        np.testing.assert_allclose(q, ref, rtol=1e-6, atol=1e-9 * np.abs(ref).max())
    stats = observation_statistics(p, r)
    qvv = np.diag(np.diag(1.0 / np.where(w > 0, w, np.inf))) - A @ Q @ A.T
    red = (np.diag(qvv) * w)[:2 * k].reshape(k, 2)
    np.testing.assert_allclose(stats.ray_r, red, rtol=1e-6, atol=1e-9)
    # external reliability: the point's shift by a ray's MDB, Q_p. A_a' P e_c MDB_c (the global
    # unknowns' part of Q_p. included)
    for a in range(0, k, 37):
        pt = col[6 * n + 3 * p.rays.point[a]:6 * n + 3 * p.rays.point[a] + 3]
        if (pt < 0).any():
            continue
        shift = [np.linalg.norm(Q[pt] @ A[2 * a + c] * w[2 * a + c] * stats.ray_mdb[a, c]) for c in range(2)]
        assert abs(max(shift) / stats.ray_external[a] - 1) < 1e-6, a


@pytest.mark.parametrize("model", ["brown", "opencv", "ebner", "gruen"])
def test_simulated_calibration_recovers_the_truth(model):
    """Twelve blocks (a 20 µm focal length error, a 10 µm principal point offset, k1 1e-8 mm^-2
    and p1, p2 1e-7 on the 230 mm format for brown; a lens of that size for opencv): the
    recovered camera parameters' Mahalanobis distance to the truth with their covariance
    (a-priori variance factor) sums within the chi-square bounds of 12 g degrees of freedom;
    so do the errors of one check point per block with their covariances (their ellipses,
    with the camera's rank-g terms; one per block, as the check points of a block share its
    errors and are not independent); each block's sigma0 passes its global test."""
    from engine.problem.model import KIND_CHECK
    d2, total = 0.0, 0
    c2, n_check = 0.0, 0
    for seed in range(1, 13):
        cal = {"ebner": dict(calibrate="focal x0 y0 k1 ebner"), "gruen": dict(calibrate="focal x0 y0 gruen")}
        sim, p, truth = _simulated(seed, model, **cal.get(model, {}))
        r = adjust(p, SolverOptions(variance_factor="a-priori"))
        params = r.params
        err = r.state.theta - truth[params.camera, params.parameter]
        d2 += err @ np.linalg.solve(r.theta_cov, err)
        total += params.size
        vpv = r.sigma0 ** 2 * r.dof
        assert chi2.ppf(ALPHA / 2, r.dof) < vpv < chi2.ppf(1 - ALPHA / 2, r.dof), seed
        tp = sim["true_points"]
        index = {pid: i for i, pid in enumerate(tp["point_id"])}
        for i in p.control.point[p.control.kind == KIND_CHECK][seed % 4:seed % 4 + 1]:
            t = index[p.points.ids[i]]
            true = p.frame.to_frame(np.array([[tp["X"][t], tp["Y"][t], tp["Z"][t]]]))[0]
            e = r.linearization.point_level[i] @ (r.state.points[i] - true)
            c2 += e @ np.linalg.solve(r.point_cov[i], e)
            n_check += 3
    lo, hi = chi2.ppf([ALPHA / 2, 1 - ALPHA / 2], total)
    assert lo < d2 < hi, (d2, lo, hi)
    lo, hi = chi2.ppf([ALPHA / 2, 1 - ALPHA / 2], n_check)
    assert n_check == 12 * 3 and lo < c2 < hi, (c2, n_check, lo, hi)


def test_calibrate_field_errors_name_row_and_field():
    sim, p, _ = _simulated(1, strips=2, photos_per_strip=3, points_per_photo=10)
    t = tables_from_simulation(sim)
    for text, word, field in (("focal k9", "k9", "calibrate"), ("focal b1 as", "b1 and as", "calibrate"),
                              ("ebner b1", "hold the affinity", "calibrate"),
                              ("focal ebner", "need ap_model ebner12", "ap_model"),
                              ("gruen k1", "already hold k1", "calibrate"),
                              ("focal p2 gruen", "already hold k1", "calibrate"),
                              ("focal gruen", "need ap_model gruen44", "ap_model")):
        t["cameras"].columns["calibrate"] = np.array([text])
        with pytest.raises(InputError) as exc:
            build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                          crs="EPSG:32632")
        message = str(exc.value)
        assert "CAMERAS" in message and f"field '{field}'" in message and word in message, message


def test_parameters_the_block_cannot_determine_are_named():
    """A border whose Schur complement is singular (two parameters with the same effect) is
    refused with a message naming them, not a failed Cholesky."""
    from engine.errors import SingularSystemError
    from engine.reduced.border import ReducedBorder, factor_border
    S_t = np.diag([4.0, 1.0, 1.0, 9.0])
    S_t[1, 2] = S_t[2, 1] = 1.0                    # parameters b and c: the same column
    reduced = ReducedBorder(np.zeros((12, 4)), S_t, np.zeros(4), None)
    with pytest.raises(SingularSystemError) as exc:
        factor_border(lambda b: b, reduced, ["C:a", "C:b", "C:c", "C:d"])
    text = str(exc.value)
    assert "C:b" in text and "C:c" in text and "C:a" not in text.split("involved:")[1].split(".")[0][:8]


@pytest.mark.parametrize("name, points", [("ebner", 3), ("gruen", 5)])
def test_additional_parameter_sets_are_orthogonal_on_their_grid(name, points):
    """Ebner's 12 on the 3 x 3 grid and Grün's 44 on the 5 x 5 grid of image points spaced
    evenly from -b to b: the fields (Δx, Δy) of the set are orthogonal to each other and to the
    six the exterior orientation absorbs (the shifts (1, 0), (0, 1), scale (x, y), rotation
    (-y, x), the tilts (x², xy), (xy, y²)), and with those six they span every field on the grid
    (2 n² values): the construction the module docstring states (Ebner 1976; Grün 1978)."""
    from engine.geometry.distortion import ebner_terms, gruen_terms
    b = 92.0
    t = np.linspace(-b, b, points)
    x, y = (a.ravel() for a in np.meshgrid(t, t))
    base = np.full(x.size, b)
    terms = (ebner_terms if name == "ebner" else gruen_terms)(x, y, base)      # (n², 2, q)
    q = terms.shape[2]
    assert q == {"ebner": 12, "gruen": 44}[name]
    one, zero = np.ones_like(x), np.zeros_like(x)
    absorbed = np.stack([np.stack(f, axis=1) for f in ((one, zero), (zero, one), (x, y), (-y, x),
                                               (x * x, x * y), (x * y, y * y))], axis=-1)
    fields = np.concatenate([terms, absorbed], axis=2).reshape(-1, q + 6)
    fields = fields / np.linalg.norm(fields, axis=0)
    gram = fields.T @ fields
    np.testing.assert_allclose(gram[:q, :q], np.eye(q), atol=1e-12)       # orthogonal among themselves
    np.testing.assert_allclose(gram[:q, q:], 0.0, atol=1e-12)             # and to the absorbed six
    assert np.linalg.matrix_rank(fields) == 2 * points ** 2 == q + 6


def test_camera_parameter_names_are_the_engine_order():
    assert CAMERA_PARAMETERS[:3] == ("focal", "x0", "y0") and len(CAMERA_PARAMETERS) == 67
    assert CAMERA_PARAMETERS[11:23] == tuple(f"e{i}" for i in range(1, 13))
    assert CAMERA_PARAMETERS[23:] == tuple(f"g{i}" for i in range(1, 45))


def _flight(seed, calibrate="boresight", corrections="shift_drift", **kw):
    """A GNSS/IMU-supported block with strip shifts and drifts and a boresight misalignment, four
    corner control points; the problem to estimate what ``calibrate`` and ``corrections`` ask."""
    spec = SimulationSpec(**dict(dict(strips=3, photos_per_strip=8, points_per_photo=30, seed=seed,
                                      crs="EPSG:32632", control_layout="corners", gnss_sigma=(0.05, 0.08),
                                      lever_arm=(0.12, -0.25, 1.4), imu_sigma=0.005,
                                      gnss_strip_shift=0.3, gnss_strip_drift=0.1,
                                      boresight=(0.05, -0.03, 0.08), calibrate=calibrate), **kw))
    sim = simulate_block(spec)
    t = tables_from_simulation(sim)
    p = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                      crs="EPSG:32632", gnss_corrections=corrections)
    return sim, p


def _truth_of(sim, params):
    """The simulation's true values of the global unknowns (boresight in rad)."""
    from engine.problem.calibration import MOUNT_PARAMETERS, STRIP_PARAMETERS
    cam = sim["true_camera"]
    strips = sim["true_gnss_corrections"]
    row = {str(s): i for i, s in enumerate(strips["strip"])}
    out = []
    for name in params.names:
        owner, par = name.split(":")
        if par in MOUNT_PARAMETERS:
            v = float(cam[par][0])
            out.append(np.radians(v) if par.startswith("boresight") else v)
        elif par in STRIP_PARAMETERS:
            kind, comp = par.split("_")
            out.append(float(strips[f"{kind}_{comp}"][row[owner]]))
        else:
            out.append(np.nan)
    return np.array(out)


@pytest.mark.parametrize("calibrate, corrections", [("boresight", "shift_drift"), ("lever", "none")])
def test_photo_observation_jacobians_by_the_global_unknowns(calibrate, corrections):
    """GNSS (lever arm, strip shift and drift) and IMU (boresight) Jacobians by the global
    unknowns against central differences of their residuals, away from the solution."""
    from engine.linearize.kinds import GnssAntennas, ImuAttitudes
    sim, p = _flight(1, calibrate, corrections, strips=2, photos_per_strip=4, points_per_photo=15)
    params = global_parameters(p)
    state = initial_state(p)
    state.theta = state.theta + 0.01 * (1 + np.arange(params.size))
    level = p.frame.level_rotations(state.centres)
    for kind in (GnssAntennas, ImuAttitudes):
        jt = kind.linearize(p, state, level, params)[2]
        for c in range(params.size):
            num = predicted_derivative(lambda st: kind.linearize(p, st, level, params)[0], state, None, c,
                                       1e-6, of="theta")
            assert np.abs(num - jt[:, :, c]).max() < 1e-6 * max(1.0, np.abs(jt[:, :, c]).max()), (kind, params.names[c])


@pytest.mark.parametrize("calibrate, corrections", [("boresight", "shift_drift"), ("lever boresight", "none")])
def test_strip_corrections_lever_and_boresight_recover_the_truth(calibrate, corrections):
    """Ten simulated flights (four corner control points, GNSS with 0.3 m strip shifts and
    0.1 m/km drifts, or none when the lever arm is estimated: a strip's shift and the lever arm
    are one offset per flight direction; IMU with a boresight of 0.05, -0.03, 0.08 deg): the
    estimated corrections, lever arm and boresight have Mahalanobis distances to the truth (a-priori variance factor)
    whose sum is within the chi-square bounds; each block's global test passes. Without the
    strip corrections the same blocks fail it."""
    d2, total = 0.0, 0
    strip_errors = {} if corrections != "none" else dict(gnss_strip_shift=0.0, gnss_strip_drift=0.0)
    for seed in range(1, 11):
        sim, p = _flight(seed, calibrate, corrections, **strip_errors)
        r = adjust(p, SolverOptions(variance_factor="a-priori"))
        err = r.state.theta - _truth_of(sim, r.params)
        d2 += err @ np.linalg.solve(r.theta_cov, err)
        total += r.params.size
        vpv = r.sigma0 ** 2 * r.dof
        assert chi2.ppf(ALPHA / 2, r.dof) < vpv < chi2.ppf(1 - ALPHA / 2, r.dof), seed
        if seed == 1 and corrections != "none":
            p.gnss_corrections = "none"
            plain = adjust(p, SolverOptions(variance_factor="a-priori"))
            assert plain.sigma0 ** 2 * plain.dof > chi2.ppf(1 - ALPHA / 2, plain.dof)
    lo, hi = chi2.ppf([ALPHA / 2, 1 - ALPHA / 2], total)
    assert lo < d2 < hi, (d2, lo, hi)


@pytest.mark.parametrize("couplings", [10 ** 9, 1], ids=["per-point-group", "block-sparse"])
def test_flight_with_global_unknowns_equals_the_dense_solution(couplings, monkeypatch):
    """A GNSS/IMU flight with a calibrated focal length and principal point, strip shifts and
    drifts and the boresight: the covariances of the global unknowns, the photos and the points,
    and the redundancy numbers of the rays and of the GNSS and IMU components, equal those of
    the dense inverse of the full normal matrix; the points' couplings to the border by either
    of their two products (engine.reduced.border.point_couplings)."""
    monkeypatch.setattr(border_module, "SPARSE_COLUMNS", couplings)
    sim, p = _flight(2, "focal x0 y0 boresight", "shift_drift", strips=2, photos_per_strip=5,
                     points_per_photo=20)
    r = adjust(p, SolverOptions(variance_factor="a-priori"))
    lin, params = r.linearization, r.params
    A, w, l, _, _, keep = dense_system(p, lin, r.fixed)
    k, n, g = len(p.rays.photo), len(p.photos.ids), params.size
    E = ray_columns(lin.jac_camera, params, p.photos.camera[p.rays.photo]).reshape(2 * k, -1)
    A = np.hstack([A, np.vstack([E, np.zeros((len(A) - 2 * k, g))])])
    blocks = [A]
    weights = [w]
    for name in ("gnss", "imu"):
        obs = lin.photo_obs[name]
        rows = np.zeros((3 * len(obs.photo), A.shape[1]))
        for i, j in enumerate(obs.photo):
            rows[3 * i:3 * i + 3, 6 * j:6 * j + 6] = obs.jacobian[i]
            rows[3 * i:3 * i + 3, -g:] = obs.jac_theta[i]
        blocks.append(rows)
        weights.append(obs.weight.ravel())
    A, w = np.vstack(blocks), np.concatenate(weights)
    Q = np.linalg.inv(A.T @ (w[:, None] * A))
    np.testing.assert_allclose(r.theta_cov, Q[-g:, -g:], rtol=1e-6, atol=0)
    for j in range(n):
        q = Q[6 * j:6 * j + 6, 6 * j:6 * j + 6]
        np.testing.assert_allclose(r.photo_cov[j], q, rtol=1e-6, atol=1e-9 * np.abs(q).max())
    column = np.full(keep.size, -1)
    column[keep] = np.arange(keep.sum())
    free = np.flatnonzero(~r.fixed.any(axis=1))
    assert len(free) > 0.9 * len(p.points.ids)
    for i in free:
        c = column[6 * n + 3 * i:6 * n + 3 * i + 3]
        q = Q[np.ix_(c, c)]
        np.testing.assert_allclose(r.point_cov[i], q, rtol=1e-6, atol=1e-9 * np.abs(q).max())
    stats = observation_statistics(p, r)
    qll = np.where(w > 0, 1.0 / np.where(w > 0, w, 1.0), 0.0)
    red = (qll - np.einsum("ij,jk,ik->i", A, Q, A)) * w
    np.testing.assert_allclose(stats.ray_r, red[:2 * k].reshape(k, 2), rtol=1e-6, atol=1e-9)
    start = len(blocks[0])
    for name in ("gnss", "imu"):
        q = 3 * len(lin.photo_obs[name].photo)
        np.testing.assert_allclose(stats.photo[name]["r"], red[start:start + q].reshape(-1, 3), rtol=1e-6, atol=1e-9)
        start += q


def test_camera_calibration_with_gnss_and_imu_but_no_boresight():
    """The IMU linearized with global unknowns none of which is its boresight (a calibrated
    camera, GNSS shifts per strip): the adjustment runs, the IMU rows have no border columns."""
    sim, p = _flight(3, "focal", "shift", strips=2, photos_per_strip=4, points_per_photo=15, boresight=(0, 0, 0))
    r = adjust(p)
    assert r.params.size == 1 + 2 * 3 and np.all(r.linearization.photo_obs["imu"].jac_theta == 0)


def _same(res, ref, theta_sd=0.01):
    """The sequential result equals a fresh adjustment: points and photos 0.1 mm, their and the
    global unknowns' sigmas 0.1 %, the global unknowns within 1 % of their sigma, sigma0 1e-6."""
    sd = lambda c: np.sqrt(np.einsum("mii->mi", c))      # noqa: E731
    assert res.dof == ref.dof and abs(res.sigma0 / ref.sigma0 - 1) < 1e-6
    assert np.abs(res.state.points - ref.state.points).max() < 1e-4
    assert np.abs(res.state.centres - ref.state.centres).max() < 1e-4
    s_theta = np.sqrt(np.diag(ref.theta_cov))
    assert np.abs((res.state.theta - ref.state.theta) / s_theta).max() < theta_sd
    assert np.abs(np.sqrt(np.diag(res.theta_cov)) / s_theta - 1).max() < 1e-3
    for a, b in ((res.point_cov, ref.point_cov), (res.photo_cov, ref.photo_cov)):
        assert np.nanmax(np.abs(sd(a) / sd(b) - 1)) < 1e-3


def test_sequential_switches_with_self_calibration_equal_fresh_adjustments():
    """A calibrated camera (focal x0 y0 k1 k2 p1 p2), the boresight and GNSS shifts and drifts
    per strip: a GNSS observation, an IMU observation and an image measurement switched off by
    key, then two of them on again, as the Observations panel does (a linear update and one
    Gauss-Newton iteration): equal to fresh adjustments, and so are the statistics."""
    from engine.sequential.block import SequentialBlock
    sim, p = _flight(2, "focal x0 y0 k1 k2 p1 p2 boresight", "shift_drift", points_per_photo=30)
    r = adjust(p)
    seq = SequentialBlock(p, r)
    ray = 100
    keys = ["GNSS:S2_004", "IMU:S1_005", f"{p.photos.ids[p.rays.photo[ray]]}/{p.points.ids[p.rays.point[ray]]}"]
    for change in (dict(off=keys), dict(on=keys[1:])):
        seq.switch(relinearize=1, **change)
        res = seq.result()
        ref = adjust(p, start=r.state)
        _same(res, ref)
        s_res, s_ref = observation_statistics(p, res), observation_statistics(p, ref)
        np.testing.assert_allclose(s_res.ray_r, s_ref.ray_r, atol=1e-3)
        np.testing.assert_allclose(s_res.photo["gnss"]["r"], s_ref.photo["gnss"]["r"], atol=1e-3)
    assert not p.gnss.active[3 + 8] and p.imu.active[4] and p.rays.active[ray]


def test_linear_update_with_a_border_is_the_exact_step_at_the_base():
    """Without relinearizing, an update of a block with global unknowns is the Gauss-Newton
    step at the base linearization with the new observations (the batch solver's step from the
    base state): the same corrections of the global unknowns and of the points, and sigma0 of
    the same linearized problem; the change of the strips' GNSS corrections then is far larger
    than the nonlinearity (0.3 mm on the centres) that one more iteration removes."""
    from engine.sequential.block import SequentialBlock
    from engine.solve.solver import _Normals, _linearize, _set_up, _step
    sim, p = _flight(2, "focal x0 y0 k1 k2 p1 p2 boresight", "shift_drift", points_per_photo=30)
    r = adjust(p)
    seq = SequentialBlock(p, r)
    report = seq.update(gnss_off=[11], imu_off=[4], rays_off=[100])
    assert report.method == "sequential" and report.rank > 0

    def check():
        setup = _set_up(p, r.state)
        lin = _linearize(p, r.state, setup)
        step = _step(p, setup, _Normals(p, setup, lin, None, r.state.theta), 0.0)
        scale = np.abs(step.d_theta).max()
        assert np.abs(seq.border.d_theta - step.d_theta).max() < 1e-8 * scale
        assert np.abs(seq.dx_point - step.dx_point).max() < 1e-8
        assert np.abs(seq.dx_photo - step.dx_photo).max() < 1e-8
    check()
    seq.result()           # forms the covariance terms, which the next updates then keep current
    # ten more updates, K carried through their corrections (not solved anew): still exact
    rng = np.random.default_rng(5)
    many = np.flatnonzero(np.bincount(p.rays.point)[p.rays.point] >= 5)
    for i in range(10):
        rays = rng.choice(many, 2, replace=False)
        report = seq.update(rays_off=rays, gnss_on=[11] if i == 3 else (), imu_on=[4] if i == 6 else (),
                            gnss_off=[int(rng.integers(len(p.gnss.photo)))] if i in (5, 7) else ())
        assert report.method == "sequential"
    assert len(seq.factor.chain) == 11          # no refactorization: K went through every one
    check()
    # the covariance terms kept current through those updates equal those formed anew
    kept = seq.result()
    seq.border._wk = None
    anew = seq.result()
    for a, b in ((kept.point_cov, anew.point_cov), (kept.photo_cov, anew.photo_cov), (kept.theta_cov, anew.theta_cov)):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12 * np.nanmax(np.abs(b)))
    seq.update(rays_on=[100], gnss_on=[11])       # and after one more update with a result between
    kept = seq.result()
    seq.border._wk = None
    anew = seq.result()
    np.testing.assert_allclose(kept.point_cov, anew.point_cov, rtol=1e-9, atol=1e-12 * np.nanmax(np.abs(anew.point_cov)))


def test_switching_off_what_determines_a_global_unknown_is_refused_unchanged():
    """Every GNSS observation of a strip off: its shift and drift are left without observations;
    the update is refused (UndeterminedError naming them) and the block is as it was."""
    from engine.errors import UndeterminedError
    from engine.sequential.block import SequentialBlock
    sim, p = _flight(3, "focal", "shift_drift", strips=2, photos_per_strip=5, points_per_photo=20)
    seq = SequentialBlock(p, adjust(p))
    before = seq.result()
    strip_one = np.flatnonzero(p.photos.strip[p.gnss.photo] == "S1")
    with pytest.raises(UndeterminedError, match="S1:"):
        seq.update(gnss_off=strip_one)
    assert p.gnss.active.all()
    after = seq.result()
    assert np.abs(after.state.theta - before.state.theta).max() < 1e-9
    assert abs(after.sigma0 - before.sigma0) < 1e-9


def test_calibrated_block_travels_in_the_state_file(tmp_path):
    """save_state / restore: the restored block's result equals the adjustment it was saved
    from (global unknowns and their sigmas), and it updates sequentially."""
    from engine.files.state_file import load_state, save_state, state_problem
    from engine.sequential.restore import restore
    sim, p = _flight(4, "focal x0 y0 boresight", "shift", strips=2, photos_per_strip=5, points_per_photo=20)
    r = adjust(p)
    path = str(tmp_path / "cal.seqstate")
    save_state(path, p, r.state)
    data = load_state(path)
    seq = restore(state_problem(data), data)
    res = seq.result()
    # the restore confirms the state by one Gauss-Newton iteration: the same minimum within
    # the stopping rule, far inside the sigmas
    sd = np.sqrt(np.diag(r.theta_cov))
    assert np.abs((res.state.theta - r.state.theta) / sd).max() < 1e-3
    assert np.abs(np.sqrt(np.diag(res.theta_cov)) / sd - 1).max() < 1e-4
    assert seq.problem.gnss_corrections == "shift" and seq.problem.cameras.calibrate.sum() == 6
    seq.switch(off=["GNSS:S1_002"], relinearize=0)
    assert not seq.problem.gnss.active[1]


def test_state_files_of_format_3_are_read_and_upgraded(tmp_path):
    """A calibrated block's state written by SeqAdjust 0.6.0 (format 3: 20 lens coefficients,
    without Grün's) loads: its lens coefficients and calibrate flags in the current layout (the
    same parameters estimated, the given k1 in place), its fingerprint still matching, and the
    restored block at the saved solution; the same old widths in a file that says format 4 are
    refused."""
    import zipfile
    from engine.files.state_check import checksum
    from engine.files.state_file import VERSION, load_state, state_problem
    from engine.problem.calibration import CALIBRATION_PARAMETERS
    from engine.sequential.restore import restore
    path = os.path.join(os.path.dirname(__file__), "data", "state_format3_calibrated.seqstate")
    with zipfile.ZipFile(path) as zf:
        assert int(np.load(zf.open("version.npy"))) == 3
    data = load_state(path)
    problem = state_problem(data)
    cams = problem.cameras
    assert cams.distortion.shape == (1, 64) and cams.distortion[0, 0] == 2e-9 and not cams.distortion[0, 1:].any()
    estimated = [n for n, f in zip(CALIBRATION_PARAMETERS, cams.calibrate[0]) if f]
    assert estimated == ["focal", "x0", "y0", "boresight_x", "boresight_y", "boresight_z"]
    res = restore(problem, data).result()
    sd = np.sqrt(np.diag(res.theta_cov))
    assert np.abs((res.state.theta - data["theta"]) / sd).max() < 1e-3
    with zipfile.ZipFile(path) as zf:
        arrays = {n[:-4]: np.load(zf.open(n)) for n in zf.namelist()}
    arrays["version"] = np.array(VERSION)
    arrays["checksum"] = np.array(checksum(arrays))
    forged = str(tmp_path / "forged.seqstate")
    with open(forged, "wb") as fh:
        np.savez(fh, **arrays)
    with pytest.raises(InputError) as exc:
        load_state(forged)
    assert "problem/cameras/distortion" in str(exc.value) and "(1, 64)" in str(exc.value)


def test_global_unknowns_with_geodetic_networks_are_refused_with_a_message():
    """Calibration in a block whose points are tied by geodetic observations is not built yet:
    a clear refusal, not a wrong answer."""
    from engine.errors import SingularSystemError
    spec = SimulationSpec(strips=2, photos_per_strip=4, points_per_photo=20, seed=2, crs="EPSG:32632",
                          geodetic={"slope_distance": 10}, calibrate="focal")
    t = tables_from_simulation(simulate_block(spec))
    p = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                      crs="EPSG:32632", geodetic=t["geodetic"])
    with pytest.raises(SingularSystemError, match="geodetic observations are not supported yet"):
        adjust(p)


def test_covariance_terms_do_not_depend_on_the_order_of_the_rays():
    """Rays in another order (as sequential additions append them, not sorted by photo): the
    same covariances of the points and the global unknowns."""
    from dataclasses import fields
    sim, p, _ = _simulated(6, strips=2, photos_per_strip=4, points_per_photo=20)
    r = adjust(p, SolverOptions(variance_factor="a-priori"))
    order = np.random.default_rng(1).permutation(len(p.rays.photo))
    rays = p.rays
    for f in fields(rays):
        value = getattr(rays, f.name)
        if value is not None:
            setattr(rays, f.name, value[order])
    shuffled = adjust(p, SolverOptions(variance_factor="a-priori"))
    assert np.any(np.diff(p.rays.photo) < 0)
    np.testing.assert_allclose(shuffled.point_cov, r.point_cov, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(shuffled.theta_cov, r.theta_cov, rtol=1e-6, atol=0)
