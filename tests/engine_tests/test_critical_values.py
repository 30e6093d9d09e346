"""Critical values of the observation tests for a whole block (engine.quality.critical).

Known truth: error-free simulated blocks. Šidák's inequality (Šidák 1967: for jointly normal
test statistics of any correlation, P(all |w_i| <= c_i) >= prod P(|w_i| <= c_i)) bounds the
chance that an error-free block shows any test above the family-wise critical value by the
family-wise alpha; the per-test rule's chance grows with the number of tests.
"""
import numpy as np
import pytest
from scipy.stats import binom, chi2, norm

from engine.problem.build import build_problem, tables_from_simulation
from engine.quality.critical import count_of_tests, per_test_level, sidak_alpha
from engine.quality.statistics import observation_statistics
from engine.quality.workflow import QualityOptions, assess_quality
from engine.simulate import SimulationSpec, simulate_block
from engine.solve.solver import SolverOptions, adjust

ALPHA = 0.001       # of the checks on many seeds


def test_sidak_level_gives_the_family_level_for_independent_tests():
    for family, n in ((0.05, 1), (0.05, 2700), (0.01, 10 ** 6), (0.2, 37)):
        a = sidak_alpha(family, n)
        assert abs((1 - (1 - a) ** n) - family) < 1e-12 * max(1, n) and 0 < a <= family


def _clean_block(seed):
    spec = SimulationSpec(strips=2, photos_per_strip=5, points_per_photo=30, seed=seed, crs="EPSG:32632")
    t = tables_from_simulation(simulate_block(spec))
    p = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                      crs="EPSG:32632")
    return p, adjust(p, SolverOptions(variance_factor="a-priori"))


def test_error_free_blocks_are_flagged_at_most_at_the_family_wise_rate():
    """400 error-free blocks of about 520 tested components (image measurements and control):
    the number with any |w| above the family-wise critical value (family alpha 0.05) stays
    within the binomial bound of a 5 % rate; with the per-test rule (alpha 0.001 each) far more
    clean blocks show a flag than 5 % would allow (what the family-wise default is for)."""
    seeds = 400
    family = per_test = 0
    for seed in range(1, seeds + 1):
        p, r = _clean_block(seed)
        n = count_of_tests(p)
        a = per_test_level("familywise", 0.001, 0.05, p)
        assert a == sidak_alpha(0.05, n) and 400 < n < 650
        st = observation_statistics(p, r, a, 0.8, tests_only=True)
        w = np.r_[np.abs(st.ray_w).ravel(), np.abs(st.control_w).ravel()]
        w = w[np.isfinite(w)]
        assert len(w) <= n
        family += w.max() > norm.ppf(1 - a / 2)
        per_test += w.max() > norm.ppf(1 - 0.001 / 2)
    upper = binom.ppf(1 - ALPHA, seeds, 0.05)
    assert family <= upper, (family, upper)
    assert per_test > upper, (per_test, upper)


def test_the_workflow_reports_the_rule_and_uses_its_level():
    """assess_quality with the default (family-wise) options tests at Šidák's level over the
    block's tested components and says so in its settings rows; the per-test rule at ALPHA."""
    p, r = _clean_block(3)
    q = assess_quality(p, r, QualityOptions(), None)
    assert q.alpha == pytest.approx(sidak_alpha(0.05, count_of_tests(p)), rel=1e-12)
    rows = dict(q.settings)
    assert "family-wise" in rows["Test rule"] and rows["Critical |w|"] == f"{norm.ppf(1 - q.alpha / 2):.3f}"
    # the MDB follows the level: larger at the family-wise critical value than at 0.001
    q2 = assess_quality(p, r, QualityOptions(rule="per-test", alpha=0.001), None)
    assert q2.alpha == 0.001 and "per test" in dict(q2.settings)["Test rule"]
    ok = np.isfinite(q.stats.ray_mdb) & np.isfinite(q2.stats.ray_mdb)
    ratio = (norm.ppf(1 - q.alpha / 2) + norm.ppf(0.8)) / (norm.ppf(1 - 0.0005) + norm.ppf(0.8))
    np.testing.assert_allclose(q.stats.ray_mdb[ok] / q2.stats.ray_mdb[ok], ratio, rtol=1e-9)
    with pytest.raises(ValueError):
        QualityOptions(rule="bonferroni")


def test_the_2d_test_of_a_ray_takes_the_rank_of_its_residual_cofactor():
    """ray_test_2d against the textbook on random 2x2 cofactors: full rank, v' Q_vv^-1 v with 2
    degrees of freedom; rank one to rounding (a ray of a point seen twice), v' Q_vv^+ v with 1
    (the pseudo-inverse, for residuals in its range as residuals are), the same for a rounding
    error of 1e-12 either way; none, no test."""
    from engine.quality.statistics import ray_test_2d
    rng = np.random.default_rng(4)
    k = 200
    sigma = rng.uniform(0.002, 0.006, (k, 2))
    d = np.stack([np.diag(s) for s in sigma])
    full = np.array([(lambda a: a @ a.T * 0.2)(rng.normal(size=(2, 2))) for _ in range(k)])
    u = rng.normal(size=(k, 2))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    rank1 = 0.4 * u[:, :, None] * u[:, None, :]
    v_any = rng.normal(size=(k, 2)) * sigma
    # residuals lie in the range of their cofactor (v = -Q_vv P e): of rank one, along D u
    v_line = np.einsum("kij,kj->ki", d, u) * rng.normal(size=(k, 1))
    used = np.ones(k, dtype=bool)
    for normalized, v, dof in ((full, v_any, 2), (rank1, v_line, 1), (rank1 + 1e-12 * np.eye(2), v_line, 1),
                               (rank1 - 1e-12 * np.eye(2), v_line, 1), (np.zeros((k, 2, 2)), v_any, 0)):
        qvv = d @ normalized @ d
        t, t_dof = ray_test_2d(qvv, v, sigma, used)
        assert (t_dof == dof).all()
        if dof == 0:
            assert np.isnan(t).all()
            continue
        ref = np.array([vi @ np.linalg.pinv(q, rcond=1e-6, hermitian=True) @ vi for q, vi in zip(qvv, v)])
        np.testing.assert_allclose(t, ref, rtol=1e-8)


def test_monte_carlo_critical_value_equals_the_dense_textbook():
    """The engine's Monte Carlo critical value of max |w| (noise adjusted through the block's
    factorization) against the same drawn densely: v = -Q_vv P e with Q_vv = Q_ll - A N^-1 A'
    of the dense normal matrix, e ~ N(0, Q_ll), w = v / sigma_v over the tested components;
    the two 95 % quantiles (4000 draws each, independent draws) agree within their Monte Carlo
    bands."""
    from dense import dense_system
    from engine.quality.montecarlo import monte_carlo_critical_value
    p, r = _clean_block(5)
    st = observation_statistics(p, r, 0.001, 0.8, tests_only=True)
    c, (lo, hi), _ = monte_carlo_critical_value(p, r, st, 0.05, draws=4000, seed=3)
    A, w, _, N, _, _ = dense_system(p, r.linearization, r.fixed)
    Q = np.linalg.inv(N)
    qvv = np.diag(np.where(w > 0, 1 / np.where(w > 0, w, 1), 0)) - A @ Q @ A.T
    sd = np.sqrt(np.clip(np.diag(qvv), 0, None))
    tested = (w > 0) & (np.diag(qvv) * w > 1e-6)
    rng = np.random.default_rng(11)
    e = rng.standard_normal((4000, len(w))) / np.sqrt(np.where(w > 0, w, np.inf))
    v = -(qvv @ (w[:, None] * e.T)).T
    maxima = np.abs(v[:, tested] / sd[tested]).max(axis=1)
    dense_c = np.quantile(maxima, 0.95)
    half = (hi - lo) / 2
    assert abs(c - dense_c) < 1.5 * half, (c, dense_c, lo, hi)
    assert 3.0 < c < sidak_critical(0.05, count_of_tests(p)) + half


def sidak_critical(alpha, n):
    return norm.ppf(1 - sidak_alpha(alpha, n) / 2)


def test_error_free_blocks_are_flagged_at_the_monte_carlo_rate():
    """150 error-free blocks, each with its own Monte Carlo critical value (500 draws): the
    number with any |w| above it is within the binomial bounds of the 5 % asked (the rule
    accounts for the tests' correlation: the rate is alpha itself, where Šidák's stays below)."""
    seeds, flagged = 150, 0
    from engine.quality.montecarlo import monte_carlo_critical_value
    for seed in range(1, seeds + 1):
        p, r = _clean_block(1000 + seed)
        st = observation_statistics(p, r, 0.001, 0.8, tests_only=True)
        c, _, _ = monte_carlo_critical_value(p, r, st, 0.05, draws=500, seed=seed)
        w = np.r_[np.abs(st.ray_w).ravel(), np.abs(st.control_w).ravel()]
        flagged += np.nanmax(w) > c
    lo, hi = binom.ppf([ALPHA / 2, 1 - ALPHA / 2], seeds, 0.05)
    assert lo <= flagged <= hi, (flagged, lo, hi)


def test_monte_carlo_is_refused_with_a_message_where_it_cannot_draw_yet():
    """A block with correlated geodetic observations (a COVARIANCE table): the Monte Carlo rule
    is refused with a typed error that names the way out (the family-wise rule), not a
    traceback."""
    from engine.errors import InputError
    p, r = _geodetic_block(covariance=True)
    with pytest.raises(InputError) as exc:
        assess_quality(p, r, QualityOptions(rule="montecarlo"), None)
    assert "family-wise" in str(exc.value) and "correlated geodetic observations" in str(exc.value)


def test_observations_without_redundancy_have_no_test_and_say_why():
    """A height control point left with one ray: its ray and its height fix the point and
    nothing checks them (redundancy 0 to rounding). Their rows have no w (NaN), an infinite MDB
    and the reason, not the quotient of two rounding errors; the block's other rows keep
    their tests."""
    from engine.problem.model import KIND_NAMES
    from engine.quality.statistics import observation_rows
    p, _ = _clean_block(3)
    ctrl = p.control
    g = next(int(c) for c in range(len(ctrl.point)) if KIND_NAMES[ctrl.kind[c]] == "vertical"
             and np.count_nonzero(p.rays.point == ctrl.point[c]) >= 2)
    rays = np.flatnonzero(p.rays.point == ctrl.point[g])
    p.rays.active[rays[1:]] = False
    r = adjust(p, SolverOptions(variance_factor="a-priori"))
    st = observation_statistics(p, r, 0.001)
    assert np.all(st.control_r[g, 2] < 1e-6) and np.isnan(st.control_w[g, 2]) and np.isinf(st.control_mdb[g, 2])
    assert np.isnan(st.ray_w[rays[0]]).all() and np.isinf(st.ray_mdb[rays[0]]).all()
    rows = observation_rows(p, st, 0.001)
    k = len(p.rays.photo)
    assert "not testable" in rows["reason"][k + g] and "not testable" in rows["reason"][rays[0]]
    assert np.isfinite(rows["w"][:k][p.rays.active]).sum() > 0.9 * p.rays.active.sum()


def _geodetic_block(covariance=False):
    """A small block whose tie points carry slope distances and zenith angles (geodetic networks
    inside the block); with ``covariance`` two of its distances correlated."""
    spec = SimulationSpec(strips=2, photos_per_strip=4, points_per_photo=25, seed=5, crs="EPSG:32632",
                          geodetic={"slope_distance": 8, "zenith": 6}, geodetic_points=0.15)
    t = tables_from_simulation(simulate_block(spec))
    cov = None
    if covariance:
        from engine.problem.tables import Table
        g = t["geodetic"]
        ids, sig = np.asarray(g.columns["obs_id"]), np.asarray(g.columns["sigma"], dtype=float)
        d = [i for i, k in enumerate(g.columns["kind"]) if k == "slope_distance"][:2]
        cov = Table("COVARIANCE", {"obs_id_a": [ids[d[0]]], "obs_id_b": [ids[d[1]]], "value": [0.4 * sig[d[0]] * sig[d[1]]]})
    p = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                      crs="EPSG:32632", geodetic=t["geodetic"], covariance=cov)
    return p, adjust(p, SolverOptions(variance_factor="a-priori"))


def _gnss_block(global_unknowns):
    """A GNSS/IMU block; with ``global_unknowns`` also its camera (focal, principal point, k1)
    calibrated, a boresight and a lever arm estimated and GNSS shifts per strip: a bordered
    system (engine.reduced.border)."""
    extra = dict(calibrate="focal x0 y0 k1 lever boresight", focal_error=0.02, gnss_strip_shift=0.3,
                 boresight=(0.05, -0.03, 0.08), lever_arm=(0.12, -0.25, 1.4)) if global_unknowns else {}
    spec = SimulationSpec(**dict(dict(strips=3, photos_per_strip=6, points_per_photo=30, seed=4, crs="EPSG:32632",
                                      control_layout="corners", gnss_sigma=(0.05, 0.08), imu_sigma=0.005), **extra))
    t = tables_from_simulation(simulate_block(spec))
    p = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                      crs="EPSG:32632", gnss_corrections="shift" if global_unknowns else "none")
    return p, adjust(p, SolverOptions(variance_factor="a-priori"))


@pytest.mark.parametrize("block", ["gnss", "global unknowns", "geodetic networks"])
def test_monte_carlo_draws_have_the_redundancy_of_every_tested_component(block):
    """The w of adjusted noise (the Monte Carlo draws) have unit variance on every tested
    component, rays, control, GNSS and IMU rows, as Var(v_i) = sigma_i^2 r_i with the redundancy
    numbers of the statistics (which come from the covariance path, not from the draws): mean of
    w^2 over 600 draws within its chi-square bounds per component (independent draws: chi-square
    with 600 degrees of freedom over 600, Šidák-corrected over the components); untested
    components stay 0. With global unknowns the draws go through the border's arrowhead solve
    and the statistics take its rank-g covariance terms; with geodetic networks through their
    dense blocks, against the statistics' network cofactors: the two must still agree."""
    from engine.quality.montecarlo import _NoiseSystem
    global_unknowns = block == "global unknowns"
    p, r = _geodetic_block() if block == "geodetic networks" else _gnss_block(global_unknowns)
    assert (r.params is not None) == global_unknowns
    st = observation_statistics(p, r, 0.001, 0.8, tests_only=True)
    system = _NoiseSystem(p, r, st)
    draws = 600
    w = np.concatenate([system.standardized(np.random.default_rng(b), 100) for b in range(draws // 100)], axis=1)
    lin = r.linearization
    geo = p.geodetic is not None
    kinds = np.concatenate([np.full(st.ray_r.size, "rays"), np.full(st.control_r.size, "control")]
                           + [np.full(st.photo[k]["r"].size, k) for k in (lin.photo_obs or {})]
                           + ([np.full(len(p.geodetic.ids), "geodetic")] if geo else [])
                           + ([np.full(r.params.size, "prior")] if global_unknowns else []))
    observed = np.concatenate([np.sqrt(lin.weight).ravel() > 0, lin.control_weight.ravel() > 0]
                              + [o.weight.ravel() > 0 for o in (lin.photo_obs or {}).values()]
                              + ([np.asarray(p.geodetic.active, dtype=bool)] if geo else [])
                              + ([r.params.prior_sigma > 0] if global_unknowns else []))
    kinds = kinds[observed]
    tested = system.scale > 0
    assert ({"rays", "control", "geodetic"} if geo else {"rays", "control", "gnss", "imu"}) <= set(kinds[tested])
    mean_sq = (w[tested] ** 2).mean(axis=1)
    level = sidak_alpha(ALPHA, tested.sum())
    lo, hi = chi2.ppf([level / 2, 1 - level / 2], draws) / draws
    assert lo < mean_sq.min() and mean_sq.max() < hi, (mean_sq.min(), mean_sq.max(), lo, hi)
    assert not w[~tested].any()
