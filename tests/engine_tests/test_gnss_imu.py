"""GNSS antenna positions (with the camera's lever arm) and IMU attitudes per photo in the
block adjustment (engine.linearize.kinds.GnssAntennas, ImuAttitudes): Jacobians by central
differences, simulated blocks with only corner control against their truth (chi-square bounds
over independent blocks), sequential switching by key equal to fresh adjustments, the state
file round trip."""
import numpy as np
import pytest
from scipy.stats import chi2

from differences import predicted_derivative
from engine.linearize.kinds import GnssAntennas, ImuAttitudes
from engine.problem.build import build_problem, tables_from_simulation
from engine.problem.model import KIND_CHECK
from engine.simulate import SimulationSpec, simulate_block
from engine.solve.solver import SolverOptions, adjust

ALPHA = 0.001
LEVER = (0.12, -0.25, 1.4)


def _problem(seed=3, lever=LEVER, **kw):
    spec = SimulationSpec(**dict(dict(strips=3, photos_per_strip=6, points_per_photo=30, seed=seed,
                                      crs="EPSG:32632", control_layout="corners", gnss_sigma=(0.05, 0.08),
                                      lever_arm=LEVER, imu_sigma=0.005), **kw))
    sim = simulate_block(spec)
    t = tables_from_simulation(sim)
    if lever is not LEVER:
        t["cameras"].columns.update({k: np.array([v]) for k, v in zip(("lever_x", "lever_y", "lever_z"), lever)})
    return sim, t, build_problem(t["cameras"], t["photos"], t["measurements"], t["control"],
                                 frame="geodetic", crs="EPSG:32632")


@pytest.mark.parametrize("kind", [GnssAntennas, ImuAttitudes])
def test_photo_observation_jacobians_by_central_differences(kind):
    _, _, p = _problem()
    result = adjust(p)
    state = result.state
    level = result.linearization.photo_level
    _, jac, _ = kind.linearize(p, state, level)
    for c in range(6):
        num = predicted_derivative(lambda st: kind.linearize(p, st, p.frame.level_rotations(st.centres))[0],
                                   state, level, c, 1e-3 if c < 3 else 1e-6)
        assert np.abs(num - jac[:, :, c]).max() < 1e-6 * max(1.0, np.abs(jac[:, :, c]).max()), c


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def test_blocks_with_gnss_imu_and_corner_control_against_their_truth():
    """20 blocks of 3 x 6 photos with four full control points in the corners, GNSS on every
    photo (5 / 8 cm, lever arm 1.4 m) and IMU (0.005 deg): one point and one photo per block,
    their Mahalanobis distances summed within chi-square bounds; every global test passes. The
    lever arm left out (or its sign flipped) makes the global test fail."""
    rng = np.random.default_rng(11)
    d2_points = d2_photos = 0.0
    n = 20
    for seed in range(1, n + 1):
        sim, _, p = _problem(seed=seed)
        assert np.count_nonzero(p.control.kind != KIND_CHECK) == 4 and len(p.gnss.photo) == len(p.imu.photo) == 18
        r = adjust(p, SolverOptions(variance_factor="a-priori"))
        lo, hi = chi2.ppf([ALPHA / 2, 1 - ALPHA / 2], r.dof)
        assert lo < r.sigma0 ** 2 * r.dof < hi
        tp = sim["true_points"]
        index = {pid: i for i, pid in enumerate(tp["point_id"])}
        truth = p.frame.to_frame(np.stack([tp["X"], tp["Y"], tp["Z"]], -1)[[index[i] for i in p.points.ids]])
        i = rng.integers(len(truth))
        e = r.linearization.point_level[i] @ (r.state.points[i] - truth[i])
        d2_points += e @ np.linalg.solve(r.point_cov[i], e)
        ph = sim["true_photos"]
        centres = p.frame.to_frame(np.stack([ph["X"], ph["Y"], ph["Z"]], -1))
        angles = np.radians(np.stack([ph["omega"], ph["phi"], ph["kappa"]], -1))
        j = rng.integers(len(centres))
        e6 = np.r_[r.linearization.photo_level[j] @ (r.state.centres[j] - centres[j]),
                   _wrap(r.state.angles[j] - angles[j])]
        d2_photos += e6 @ np.linalg.solve(r.photo_cov[j], e6)
        if seed == 1:
            for wrong in ((0.0, 0.0, 0.0), tuple(-v for v in LEVER)):
                _, _, q = _problem(seed=seed, lever=wrong)
                bad = adjust(q, SolverOptions(variance_factor="a-priori"))
                assert bad.sigma0 ** 2 * bad.dof > chi2.ppf(1 - ALPHA / 2, bad.dof)
    for d2, dof in ((d2_points, 3 * n), (d2_photos, 6 * n)):
        lo, hi = chi2.ppf([ALPHA / 2, 1 - ALPHA / 2], dof)
        assert lo < d2 < hi, f"{d2:.1f} outside [{lo:.1f}, {hi:.1f}]"


def test_gnss_alone_gives_the_datum():
    """No control point at all: GNSS on every photo fixes position, scale and orientation."""
    _, _, p = _problem(control_layout="none", imu_sigma=None)
    assert np.count_nonzero(p.control.kind != KIND_CHECK) == 0 and p.imu is None
    r = adjust(p, SolverOptions(variance_factor="a-priori"))
    lo, hi = chi2.ppf([ALPHA / 2, 1 - ALPHA / 2], r.dof)
    assert lo < r.sigma0 ** 2 * r.dof < hi
    assert np.isfinite(r.point_cov).all()


def test_gnss_and_imu_switched_by_key_equal_a_fresh_adjustment():
    from engine.sequential.block import SequentialBlock
    _, _, p = _problem()
    seq = SequentialBlock(p, adjust(p))
    off = ["GNSS:S1_002", "GNSS:S2_004", "IMU:S3_001", "IMU:S1_002"]
    for change in (dict(off=off), dict(on=off[1:3])):
        report = seq.switch(relinearize=0, **change)
        assert report.method == "sequential" and report.rank > 0
        _, _, fresh = _problem()
        fresh.gnss.active[:] = p.gnss.active
        fresh.imu.active[:] = p.imu.active
        ref, res = adjust(fresh), seq.result()
        assert res.dof == ref.dof and abs(res.sigma0 / ref.sigma0 - 1) < 1e-6
        assert np.abs(res.state.centres - ref.state.centres).max() < 1e-4
        assert np.abs(res.state.points - ref.state.points).max() < 1e-4
        for a, b in ((res.point_cov, ref.point_cov), (res.photo_cov, ref.photo_cov)):
            s, s_ref = (np.sqrt(np.einsum("mii->mi", c)) for c in (a, b))
            assert np.abs(s / s_ref - 1).max() < 1e-3
        # the residuals as the coordinates: 0.1 mm, and 1e-6 rad (0.2") for the attitudes
        for kind, tol in (("gnss", 1e-4), ("imu", 1e-6)):
            assert np.abs(res.photo_residual[kind] - ref.photo_residual[kind]).max() < tol
    assert not p.gnss.active[list(p.photos.ids[p.gnss.photo]).index("S1_002")]
    from engine.errors import InputError
    with pytest.raises(InputError, match="GNSS:photo_id"):
        seq.switch(off=["GNSS:nowhere"])


def test_gnss_and_imu_travel_in_the_state_file(tmp_path):
    from engine.files.state_file import fingerprint, load_state, save_state, state_problem
    from engine.sequential.restore import restore
    _, _, p = _problem()
    p.gnss.active[3] = False
    r = adjust(p)
    path = str(tmp_path / "gnss.seqstate")
    save_state(path, p, r.state, {})
    data = load_state(path)
    back = state_problem(data)
    for kind in ("gnss", "imu"):
        a, b = getattr(back, kind), getattr(p, kind)
        assert np.array_equal(a.photo, b.photo) and np.allclose(a.value, b.value) and np.array_equal(a.active, b.active)
    assert np.allclose(back.cameras.lever, p.cameras.lever) and fingerprint(back) == fingerprint(p)
    assert np.array_equal(back.photos.strip, p.photos.strip) and set(p.photos.strip) == {"S1", "S2", "S3"}
    _, _, q = _problem()
    block = restore(q, data)
    assert not q.gnss.active[3] and abs(block.sigma0 / r.sigma0 - 1) < 1e-6


def test_incomplete_gnss_rows_are_named():
    from engine.errors import InputError
    from engine.problem.tables import Table
    _, t, _ = _problem()
    cols = dict(t["photos"].columns)
    z = np.asarray(cols["gnss_Z"], dtype=object).copy()
    z[4] = None
    cols["gnss_Z"] = z
    with pytest.raises(InputError, match="gnss_Z"):
        build_problem(t["cameras"], Table("PHOTOS", cols), t["measurements"], t["control"],
                      frame="geodetic", crs="EPSG:32632")
    cols = dict(t["photos"].columns, sigma_gnss_z=np.zeros(len(cols["gnss_Z"])))
    cols["gnss_Z"] = t["photos"].columns["gnss_Z"]
    with pytest.raises(InputError, match="sigma_gnss_z"):
        build_problem(t["cameras"], Table("PHOTOS", cols), t["measurements"], t["control"],
                      frame="geodetic", crs="EPSG:32632")


def test_redundancy_with_gnss_and_imu_sums_to_the_dof_and_a_gnss_blunder_is_rejected():
    """The redundancy numbers of all observations, GNSS and IMU components included, sum to the
    degrees of freedom; a 60 cm error in one photo's GNSS height is the one data snooping rejects
    (its key and reason in the rejected rows), and the residuals equal a fresh adjustment without it."""
    from engine.quality.snooping import data_snooping, rejected_rows
    from engine.quality.statistics import observation_rows, observation_statistics
    from engine.sequential.block import SequentialBlock
    _, _, p = _problem()
    r = adjust(p)
    rows = observation_rows(p, observation_statistics(p, r, 0.001), 0.001)
    assert len(rows["redundancy"]) == len(p.rays.photo) + len(p.control.point) + 36
    assert abs(np.nansum(rows["redundancy"]) - r.dof) < 1e-6 * r.dof
    j = 7
    p.gnss.value[j] += 0.6 * p.frame.level_rotations(p.gnss.value[[j]])[0, 2]
    seq = SequentialBlock(p, adjust(p))
    report = data_snooping(seq, 0.001, max_rejections=3)
    assert [x.key for x in report.rejections] == [f"GNSS:{p.photos.ids[p.gnss.photo[j]]}"]
    assert list(rejected_rows(p, report)) == [len(p.rays.photo) + len(p.control.point) + j]
    _, _, fresh = _problem()
    fresh.gnss.active[j] = False
    ref = adjust(fresh)
    assert np.abs(seq.result().state.centres - ref.state.centres).max() < 1e-4


def test_gnss_in_another_crs_is_refused_and_a_far_antenna_is_a_warning():
    from engine.errors import InputError
    from engine.problem.tables import Table
    _, t, _ = _problem()
    cols = dict(t["photos"].columns)
    lon = np.asarray(cols["gnss_X"], dtype=float).copy()
    lon[5] = 9.01                                     # degrees where UTM metres belong
    with pytest.raises(InputError, match=r"row 6.*gnss_X|gnss_X.*row 6"):
        build_problem(t["cameras"], Table("PHOTOS", dict(cols, gnss_X=lon)), t["measurements"], t["control"],
                      frame="geodetic", crs="EPSG:32632")
    east = np.asarray(cols["gnss_X"], dtype=float).copy()
    east[5] += 800.0
    p = build_problem(t["cameras"], Table("PHOTOS", dict(cols, gnss_X=east)), t["measurements"], t["control"],
                      frame="geodetic", crs="EPSG:32632")
    assert any("GNSS antenna" in w and "S1_006" in w for w in p.warnings)


def test_variance_components_of_gnss_and_imu():
    """GNSS noise three times its stated sigma: the GNSS group's factor is 3 within the
    chi-square bounds of its redundancy; the IMU and image groups stay near 1."""
    from engine.quality.vce import estimate_variance_components
    _, _, p = _problem(gnss_sigma=(0.15, 0.24), strips=4, photos_per_strip=10)
    p.gnss.sigma[:] = p.gnss.sigma / 3.0
    _, vc = estimate_variance_components(p, adjust(p))
    assert vc.converged and vc.groups[-2:] == ["GNSS", "IMU"]
    for name, truth in (("GNSS", 3.0), ("IMU", 1.0), ("image measurements, camera CAM1", 1.0)):
        i = vc.groups.index(name)
        lo, hi = chi2.ppf([ALPHA / 2, 1 - ALPHA / 2], vc.redundancy[i])
        assert lo < (vc.factors[i] / truth) ** 2 * vc.redundancy[i] < hi, (name, vc.factors[i])
