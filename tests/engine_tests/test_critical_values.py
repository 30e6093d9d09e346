"""Critical values of the observation tests for a whole block (engine.quality.critical).

Known truth: error-free simulated blocks. Šidák's inequality (Šidák 1967: for jointly normal
test statistics of any correlation, P(all |w_i| <= c_i) >= prod P(|w_i| <= c_i)) bounds the
chance that an error-free block shows any test above the family-wise critical value by the
family-wise alpha; the per-test rule's chance grows with the number of tests.
"""
import numpy as np
import pytest
from scipy.stats import binom, norm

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
