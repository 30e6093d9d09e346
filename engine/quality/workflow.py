"""The quality workflow of an adjustment, in one place: variance components, then blunder
detection (the tests, or data snooping that eliminates), then the control cross-validation,
then the observation statistics of the final adjustment. The Processing algorithms read their
parameters into :class:`QualityOptions`; the Observations panel's session uses the same."""
from dataclasses import dataclass

BLUNDER_MODES = ("off", "report", "eliminate")

# the stages' shares of the progress
_VCE, _SNOOPING, _CROSS = (0.0, 0.4), (0.4, 0.85), (0.85, 1.0)


@dataclass(frozen=True)
class QualityOptions:
    """What the quality workflow does, and at which levels."""
    blunders: str = "report"          # one of BLUNDER_MODES
    alpha: float = 0.001              # observation tests (w, 2D)
    power: float = 0.80               # for the minimal detectable biases
    alpha_global: float = 0.05        # global test of v'Pv
    max_rejections: int = 20          # of data snooping
    variance_components: bool = False
    cross_validation: bool = False
    vce_iterations: int = 10

    def __post_init__(self):
        if self.blunders not in BLUNDER_MODES:
            raise ValueError(f"blunder detection {self.blunders!r}: one of {', '.join(BLUNDER_MODES)}")

    def settings(self):
        """(name, value) rows for the report."""
        rows = [("Blunder detection", self.blunders), ("Alpha (observation tests)", self.alpha),
                ("Power", self.power), ("Alpha (global test)", self.alpha_global)]
        if self.blunders == "eliminate":
            rows.append(("Maximum rejections", self.max_rejections))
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

    @property
    def alpha(self):
        return self.options.alpha

    @property
    def settings(self):
        return self.options.settings()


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
    if options.blunders == "eliminate":
        out.block = block_of(out.result)
        out.snooping = data_snooping(out.block, options.alpha, options.power, options.max_rejections, True,
                                     stage(_SNOOPING), is_cancelled)
        out.result = out.block.result()
    if options.cross_validation:
        if out.block is None:
            out.block = block_of(out.result)
        out.cross = cross_validate_control(out.block, stage(_CROSS), is_cancelled)
    if options.blunders != "off":
        out.stats = observation_statistics(problem, out.result, options.alpha, options.power,
                                           options.alpha_global)
    progress(1.0, "Quality control done")
    return out
