"""The quality parameters of blockadjustment and updateadjustment, declared and read in one
place: Processing parameters -> engine.quality.workflow.QualityOptions -> the engine's
workflow (variance components, blunder detection, cross-validation); the messages it leaves in
the log."""
from ..engine.quality.critical import TEST_RULES
from ..engine.quality.workflow import BLUNDER_MODES, QualityOptions, assess_quality
from .base import explained, warn


class QualityParameters:
    """Names of the quality parameters."""
    BLUNDERS = "BLUNDERS"
    VARIANCE_COMPONENTS = "VARIANCE_COMPONENTS"
    CROSS_VALIDATION = "CROSS_VALIDATION"
    MAX_REJECTIONS = "MAX_REJECTIONS"
    TEST_RULE = "TEST_RULE"
    DROP_UNLOCATABLE = "DROP_UNLOCATABLE"
    MC_DRAWS = "MC_DRAWS"
    ALPHA_FAMILY = "ALPHA_FAMILY"
    ALPHA = "ALPHA"
    POWER = "POWER"
    ALPHA_GLOBAL = "ALPHA_GLOBAL"


P = QualityParameters

# the help of the parameters add_quality_parameters declares (blockadjustment, updateadjustment)
QUALITY_HELP = """
<h3>Quality control</h3>
<p><b>Blunder detection</b>: <i>report</i> (default) gives every observation's redundancy number,
w (standardized residual, a-priori sigma0), tau (a-posteriori), MDB at ALPHA and POWER and its
effect on the points (external reliability), the 2D test of each image measurement, and the
global test of v'Pv at ALPHA_GLOBAL; the residual layer's flag says ok, suspect, off or check.
<i>eliminate</i> runs data snooping: the observation with the largest |w| above the critical
value is switched off by a sequential update, the tests are computed again, up to
MAX_REJECTIONS; after each rejection the observations rejected before are tested again and
those no longer significant switched back on (re-insertion: a good observation taken for a
correlated neighbour's blunder comes back); when the rejected test is correlated beyond 0.9
with another suspect's (a control point seen twice and one of its rays), the pair is reported
with its correlation, in the report and the row's reason. Rejected rows keep flag rejected and
the reason.
A point seen in two photos
only (and not control) has the same test in both rays: a blunder there cannot be placed in one,
so snooping drops the point with its two rays as one rejection (DROP_UNLOCATABLE; otherwise
they stay, flagged, with that reason). A component without redundancy has no test (w empty,
MDB infinite, reason given). The 2D test of a ray is T = v' Q_vv^-1 v of its two coordinates,
chi-square with 2 degrees of freedom, or with 1 when the ray has a single redundant direction
(a point with two rays); the ray's redundancy in the layer is the sum over its two coordinates
(0 to 2). <i>off</i> skips the tests.</p>
<p><b>Critical values</b> (TEST_RULE): <i>family-wise</i> (default) sets the level of the largest
test of the block: with n tested components (two per image measurement) each test is made at
Šidák's 1 - (1 - ALPHA_FAMILY)^(1/n), so that an error-free block shows any flag with
probability ALPHA_FAMILY (0.05) at most, whatever its size; <i>per test</i> makes each test at
ALPHA (Baarda's level, 0.001), which on thousands of tests flags a few good observations of
every clean block; <i>Monte Carlo</i> draws MC_DRAWS noise vectors through the block's own
factorization and takes the 1 - ALPHA_FAMILY quantile of their largest |w| (Lehmann 2012): it
accounts for the tests' correlation, so the rate is ALPHA_FAMILY itself where Šidák's stays
below; it costs MC_DRAWS right-hand sides (not yet with correlated geodetic observations).
MDB and external reliability use the same level; the report states the rule, the level and the
critical |w| (Monte Carlo: with its 95 % band and its time).</p>
<p><b>Variance components</b> estimates the factor of the stated sigmas per group (image
measurements per camera, control, each geodetic kind, GNSS, IMU) and applies it. <b>Cross-validation</b>
leaves each control point out in turn (OUTPUT_CROSS_VALIDATION). OUTPUT_RELATIVE_ELLIPSES gives
relative error ellipses of connected points; COVARIANCE_OF with OUTPUT_COVARIANCE the full
covariance and correlation of chosen points and photos (CSV).</p>"""


def add_quality_parameters(alg):
    """BLUNDERS, VARIANCE_COMPONENTS, CROSS_VALIDATION, TEST_RULE, MAX_REJECTIONS,
    ALPHA_FAMILY, ALPHA, POWER and ALPHA_GLOBAL."""
    from qgis.core import QgsProcessingParameterBoolean, QgsProcessingParameterEnum, QgsProcessingParameterNumber
    from ..layers.compat import FLAG_ADVANCED, NUMBER_DOUBLE, NUMBER_INTEGER

    def advanced(p):
        p.setFlags(p.flags() | FLAG_ADVANCED)
        alg.addParameter(p)
    alg.addParameter(explained(QgsProcessingParameterEnum(
        P.BLUNDERS, alg.tr("Blunder detection"), options=list(BLUNDER_MODES), defaultValue=1),
        alg.tr("off: no statistics; report: tests and flags; eliminate: data snooping")))
    alg.addParameter(explained(QgsProcessingParameterBoolean(
        P.VARIANCE_COMPONENTS, alg.tr("Estimate and apply variance components"), defaultValue=False),
        alg.tr("One factor of the stated sigmas per observation group")))
    alg.addParameter(QgsProcessingParameterBoolean(
        P.CROSS_VALIDATION, alg.tr("Cross-validate the control (leave one out, by sequential updates)"),
        defaultValue=False))
    advanced(explained(QgsProcessingParameterEnum(
        P.TEST_RULE, alg.tr("Critical values of the observation tests"),
        options=["family-wise (Šidák)", "per test (Baarda)", "Monte Carlo (Lehmann; costs one solve per draw)"],
        defaultValue=0), alg.tr("family-wise: the level of the largest test of the block; per test: each test at "
                                "its own significance level")))
    advanced(QgsProcessingParameterNumber(P.MC_DRAWS, alg.tr("Monte Carlo critical value: number of draws"),
                                          NUMBER_INTEGER, defaultValue=1000, minValue=100, maxValue=1000000))
    advanced(explained(QgsProcessingParameterBoolean(
        P.DROP_UNLOCATABLE, alg.tr("Data snooping: drop points seen twice that show a blunder"), defaultValue=True),
        alg.tr("A blunder in a point seen twice cannot be placed in one of its two rays")))
    advanced(QgsProcessingParameterNumber(P.MAX_REJECTIONS, alg.tr("Maximum rejections of data snooping"),
                                          NUMBER_INTEGER, defaultValue=20, minValue=1, maxValue=100000))
    for name, desc, default in (
            (P.ALPHA_FAMILY, "Family-wise significance level (of the largest test of the block)", 0.05),
            (P.ALPHA, "Significance level of each observation test (w, 2D), rule per test", 0.001),
            (P.POWER, "Power of the tests, for the minimal detectable biases", 0.80),
            (P.ALPHA_GLOBAL, "Significance level of the global test", 0.05)):
        advanced(QgsProcessingParameterNumber(name, alg.tr(desc), NUMBER_DOUBLE, defaultValue=default,
                                              minValue=1e-9, maxValue=0.999999))


def quality_options(alg, parameters, context):
    """The :class:`QualityOptions` the parameters ask for."""
    return QualityOptions(
        blunders=BLUNDER_MODES[alg.parameterAsEnum(parameters, P.BLUNDERS, context)],
        alpha=alg.parameterAsDouble(parameters, P.ALPHA, context),
        rule=TEST_RULES[alg.parameterAsEnum(parameters, P.TEST_RULE, context)],
        alpha_family=alg.parameterAsDouble(parameters, P.ALPHA_FAMILY, context),
        drop_unlocatable=alg.parameterAsBool(parameters, P.DROP_UNLOCATABLE, context),
        mc_draws=alg.parameterAsInt(parameters, P.MC_DRAWS, context),
        power=alg.parameterAsDouble(parameters, P.POWER, context),
        alpha_global=alg.parameterAsDouble(parameters, P.ALPHA_GLOBAL, context),
        max_rejections=alg.parameterAsInt(parameters, P.MAX_REJECTIONS, context),
        variance_components=alg.parameterAsBool(parameters, P.VARIANCE_COMPONENTS, context),
        cross_validation=alg.parameterAsBool(parameters, P.CROSS_VALIDATION, context))


def quality(alg, parameters, context, feedback, block_of, result, problem, options=None):
    """The engine's quality workflow as the parameters ask (engine.quality.workflow), between 76
    and 88 % of the progress, with its messages; the
    :class:`engine.quality.workflow.QualityOutcome`. ``block_of(result)`` gives a
    SequentialBlock at ``result``; ``options``: the SolverOptions of the re-adjustments."""
    from .base import EngineFeedback, engine_errors
    opts = quality_options(alg, parameters, context)
    if opts.blunders == "eliminate":
        level = {"familywise": alg.tr("family-wise alpha {}").format(opts.alpha_family),
                 "montecarlo": alg.tr("the Monte Carlo critical value of alpha {}").format(opts.alpha_family),
                 "per-test": alg.tr("alpha {} per test").format(opts.alpha)}[opts.rule]
        feedback.pushInfo(alg.tr("Data snooping at {} (at most {} rejections)").format(
            level, opts.max_rejections))
    fb = EngineFeedback(feedback, 76, 88)
    q = engine_errors(lambda: assess_quality(problem, result, opts, block_of, options, fb.progress,
                                             fb.is_cancelled))
    if q.vce is not None:
        for name, f, r in zip(q.vce.groups, q.vce.factors, q.vce.redundancy):
            feedback.pushInfo(alg.tr("Variance component {}: sigma factor {:.3f} (redundancy {:.1f})").format(
                name, f, r))
        if not q.vce.converged:
            warn(feedback, alg.tr("Variance components did not settle in {} iterations").format(
                q.vce.iterations))
    if q.snooping is not None:
        for r in q.snooping.rejections:
            feedback.pushInfo(alg.tr("Rejected {}: {}").format(r.key, r.reason))
        for r, t, _ in q.snooping.readmitted:
            feedback.pushInfo(alg.tr("Re-admitted {}: its test back in is {:.2f}").format(r.key, t))
        for key, why in q.snooping.skipped:
            warn(feedback, alg.tr("Not rejected {}: {}").format(key, why))
        feedback.pushInfo(alg.tr("Data snooping: {} rejected in {:.2f} s; {}").format(
            len(q.snooping.rejections), q.snooping.seconds, q.snooping.stopped))
    if q.cross is not None:
        feedback.pushInfo(alg.tr("Cross-validation of {} control point(s)").format(len(q.cross.rows)))
    return q
