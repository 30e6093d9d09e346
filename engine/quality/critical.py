"""Critical values of the observation tests (w, 2D) for a whole block.

With n tests at a per-test level alpha_i the chance that an error-free block shows at least one
test above its critical value is 1 - (1 - alpha_i)^n: with thousands of tests and alpha_i =
0.001 most clean blocks look dirty. The family-wise rule (the default) sets the level of the
largest test instead: Šidák's alpha_i = 1 - (1 - alpha)^(1/n) makes that chance alpha for
independent tests and at most alpha for correlated ones (Šidák 1967; for data snooping
Lehmann 2012, J Geod 86: the critical value of max |w|). The Monte Carlo rule takes the
critical value of max |w| under the block's own correlation (engine.quality.montecarlo), which
makes the chance alpha itself. The per-test rule (Baarda's B-method level, alpha_i given)
stays available. MDB and external reliability use the same
alpha_i (engine.quality.statistics takes it as its ``alpha``).
"""
import numpy as np

TEST_RULES = ("familywise", "per-test", "montecarlo")


def sidak_alpha(alpha_family, n):
    """alpha_i = 1 - (1 - alpha)^(1/n) (Šidák), computed without cancellation for small alpha_i."""
    return float(-np.expm1(np.log1p(-alpha_family) / max(int(n), 1)))


def count_of_tests(problem):
    """The number of observation components the tests cover: two per active image measurement,
    the weighted components of active control rows, one per active geodetic observation, three
    per active GNSS or IMU observation (components without redundancy, which have no test,
    count too: the rule errs on the safe side by the few of them)."""
    n = 2 * int(np.count_nonzero(problem.rays.active))
    ctrl = problem.control
    if len(ctrl.point):
        n += int(np.count_nonzero(ctrl.components() & (ctrl.sigma > 0) & ctrl.active[:, None]))
    if problem.geodetic is not None:
        n += int(np.count_nonzero(problem.geodetic.active))
    for kind in ("gnss", "imu"):
        obs = getattr(problem, kind, None)
        if obs is not None:
            n += 3 * int(np.count_nonzero(obs.active))
    return n


def per_test_level(rule, alpha, alpha_family, problem, critical=None):
    """The per-test level of ``rule`` (TEST_RULES) for ``problem``'s active observations; the
    Monte Carlo rule's from its ``critical`` value of max |w| (engine.quality.montecarlo):
    alpha_i = 2 (1 - Phi(c)), the level whose critical |w| is c."""
    from scipy.stats import norm
    if rule == "familywise":
        return sidak_alpha(alpha_family, count_of_tests(problem))
    if rule == "per-test":
        return float(alpha)
    if rule == "montecarlo":
        if critical is None:
            raise ValueError("the Monte Carlo rule needs its critical value (engine.quality.montecarlo)")
        return float(2.0 * norm.sf(critical))
    raise ValueError(f"test rule {rule!r}: one of {', '.join(TEST_RULES)}")
