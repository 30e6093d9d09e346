"""The quality workflow of an adjustment, in one place: variance components, then blunder
detection (the tests, or data snooping that eliminates), then the control cross-validation,
then the observation statistics of the final adjustment. The Processing algorithms read their
parameters into :class:`QualityOptions`; the Observations panel's session uses the same."""
from dataclasses import dataclass

BLUNDER_MODES = ("off", "report", "eliminate")

# the stages' shares of the progress
_VCE, _MONTE_CARLO, _SNOOPING, _CROSS = (0.0, 0.3), (0.3, 0.45), (0.45, 0.85), (0.85, 1.0)


@dataclass(frozen=True)
class QualityOptions:
    """What the quality workflow does, and at which levels."""
    blunders: str = "report"          # one of BLUNDER_MODES
    alpha: float = 0.001              # observation tests (w, 2D), per test (rule per-test)
    power: float = 0.80               # for the minimal detectable biases
    alpha_global: float = 0.05        # global test of v'Pv
    max_rejections: int = 20          # of data snooping
    variance_components: bool = False
    cross_validation: bool = False
    vce_iterations: int = 10
    rule: str = "familywise"          # critical values: one of engine.quality.critical.TEST_RULES
    alpha_family: float = 0.05        # of the largest test (rule familywise)
    drop_unlocatable: bool = True     # snooping drops a point of two rays whose blunder it cannot place
    mc_draws: int = 1000              # of the Monte Carlo critical value (rule montecarlo)
    mc_seed: int = 1

    def __post_init__(self):
        from .critical import TEST_RULES
        if self.blunders not in BLUNDER_MODES:
            raise ValueError(f"blunder detection {self.blunders!r}: one of {', '.join(BLUNDER_MODES)}")
        if self.rule not in TEST_RULES:
            raise ValueError(f"test rule {self.rule!r}: one of {', '.join(TEST_RULES)}")

    def test_alpha(self, problem, critical=None):
        """The per-test level for ``problem``'s active observations (engine.quality.critical;
        ``critical``: the Monte Carlo critical value, rule montecarlo)."""
        from .critical import per_test_level
        return per_test_level(self.rule, self.alpha, self.alpha_family, problem, critical)

    def settings(self, test_alpha=None, monte_carlo=None):
        """(name, value) rows for the report (``test_alpha``: the per-test level used;
        ``monte_carlo``: (critical value, (low, high), seconds) of the Monte Carlo rule)."""
        from scipy.stats import norm
        if self.rule == "familywise":
            rows = [("Blunder detection", self.blunders),
                    ("Test rule", f"family-wise (Šidák): alpha {self.alpha_family} for the largest test")]
        elif self.rule == "montecarlo":
            rows = [("Blunder detection", self.blunders),
                    ("Test rule", f"Monte Carlo (Lehmann 2012): alpha {self.alpha_family} for the largest "
                                  f"test, {self.mc_draws} draws")]
            if monte_carlo is not None:
                c, (lo, hi), seconds = monte_carlo
                rows.append(("Monte Carlo critical value", f"{c:.3f} (95 %: {lo:.3f} - {hi:.3f}; {seconds:.1f} s)"))
        else:
            rows = [("Blunder detection", self.blunders), ("Test rule", "per test (Baarda)")]
        a = self.alpha if test_alpha is None else test_alpha
        rows += [("Alpha (each observation test)", f"{a:.3g}"),
                 ("Critical |w|", f"{norm.ppf(1 - a / 2):.3f}"),
                 ("Power", self.power), ("Alpha (global test)", self.alpha_global)]
        if self.blunders == "eliminate":
            rows.append(("Maximum rejections", self.max_rejections))
            rows.append(("Points of two rays with a blunder", "dropped" if self.drop_unlocatable else "kept"))
        return rows


@dataclass
class QualityOutcome:
    """What :func:`assess_quality` computed."""
    result: object                # the BlockResult after variance components and snooping
    options: QualityOptions
    stats: object = None          # engine.quality.statistics.ObservationStatistics
    snooping: object = None       # engine.quality.snooping.SnoopingReport
    vce: object = None            # engine.quality.vce.VarianceComponents
    cross: object = None          # engine.quality.cross_validation.CrossValidation
    block: object = None          # the SequentialBlock eliminated or cross-validated in
    test_alpha: float = None      # the per-test level of the final tests (options.rule)
    monte_carlo: tuple = None     # (critical value, (low, high), seconds) of the Monte Carlo rule

    @property
    def alpha(self):
        """The per-test level the tests, flags and MDBs used."""
        return self.options.alpha if self.test_alpha is None else self.test_alpha

    @property
    def settings(self):
        return self.options.settings(self.alpha, self.monte_carlo)


def assess_quality(problem, result, options, block_of, solver_options=None, progress=None,
                   is_cancelled=None):
    """Run the quality workflow on an adjusted ``result``; a :class:`QualityOutcome`.
    ``block_of(result)`` gives a SequentialBlock at a result (for eliminating and
    cross-validating); ``solver_options`` those of the re-adjustments of the variance
    components; ``progress(fraction, message)`` and ``is_cancelled()`` as for the solver."""
    from .cross_validation import cross_validate_control
    from .snooping import data_snooping
    from .statistics import observation_statistics
    progress = progress or (lambda f, m: None)

    def stage(span):
        return lambda f, m: progress(span[0] + f * (span[1] - span[0]), m)
    out = QualityOutcome(result, options)
    if options.variance_components:
        from .vce import estimate_variance_components
        out.result, out.vce = estimate_variance_components(
            problem, result, solver_options, options.vce_iterations, stage(_VCE), is_cancelled)
    critical = None
    if options.rule == "montecarlo" and options.blunders != "off":
        from .montecarlo import monte_carlo_critical_value
        base = observation_statistics(problem, out.result, 0.001, options.power, options.alpha_global,
                                      tests_only=True)
        out.monte_carlo = monte_carlo_critical_value(problem, out.result, base, options.alpha_family,
                                                     options.mc_draws, options.mc_seed, stage(_MONTE_CARLO),
                                                     is_cancelled)
        critical = out.monte_carlo[0]
    if options.blunders == "eliminate":
        out.block = block_of(out.result)
        out.snooping = data_snooping(out.block, options.test_alpha(problem, critical), options.power,
                                     options.max_rejections, True, stage(_SNOOPING), is_cancelled,
                                     options.alpha_family if options.rule == "familywise" else None,
                                     options.drop_unlocatable)
        out.result = out.block.result()
    if options.cross_validation:
        if out.block is None:
            out.block = block_of(out.result)
        out.cross = cross_validate_control(out.block, stage(_CROSS), is_cancelled)
    out.test_alpha = options.test_alpha(problem, critical)        # of the observations active now
    if options.blunders != "off":
        out.stats = observation_statistics(problem, out.result, out.test_alpha, options.power,
                                           options.alpha_global)
    progress(1.0, "Quality control done")
    return out
