"""The outputs of a block adjustment, shared by blockadjustment and updateadjustment: declaring
them and writing points, ellipses, photos, residuals (their columns: layers.block_layers),
cross-validation, relative ellipses, the covariance matrix, the report and the state file."""
import os
import time

import numpy as np
from qgis.core import (QgsCoordinateReferenceSystem, QgsProcessingOutputNumber,
                       QgsProcessingParameterFeatureSink, QgsProcessingParameterFileDestination)

from ..engine.files.output import automatic_ellipse_scale, ellipse_rings, point_rows, point_spacing, round_down_125
from ..engine.files.report import (block_report, cross_validation_section, figures_section,
                                   statistics_sections, variance_components_section)
from ..engine.files.state_file import save_state
from ..engine.quality.snooping import rejected_rows
from ..engine.quality.statistics import all_w, observation_rows
from ..engine.quality.workflow import QualityOptions, QualityOutcome
from ..engine.files.output import CAMERA_ALPHA
from ..layers.block_layers import (CAMERA_SPEC, CROSS_SPEC, RELATIVE_SPEC, SPECS, STATE_FILTER,
                                   block_output_columns, camera_columns)
from ..layers.compat import SOURCE_LINE, SOURCE_POINT, SOURCE_POLYGON, SOURCE_VECTOR
from ..layers.geometry import GeometryArray
from ..layers.precision_styles import class_breaks, photos_renderer, points_renderer
from .base import engine_errors, explained, warn


def add_block_outputs(alg):
    """Declare the sinks, the report, the state file and the numeric outputs on ``alg``."""
    alg.addParameter(QgsProcessingParameterFeatureSink(
        "OUTPUT_POINTS", alg.tr("Adjusted points"), SOURCE_POINT))
    # secondary outputs: created by default in the dialog, left out when a script does not name them
    alg.addParameter(QgsProcessingParameterFeatureSink(
        "OUTPUT_ELLIPSES", alg.tr("Error ellipses"), SOURCE_POLYGON, optional=True, createByDefault=True))
    alg.addParameter(QgsProcessingParameterFeatureSink(
        "OUTPUT_PHOTOS", alg.tr("Adjusted photos"), SOURCE_POINT, optional=True, createByDefault=True))
    alg.addParameter(explained(QgsProcessingParameterFeatureSink(
        "OUTPUT_RESIDUALS", alg.tr("Residuals (enlarged residual lines)"), SOURCE_LINE, optional=True,
        createByDefault=True), alg.tr("Image residuals enlarged on the ground from the adjusted point, control "
                                      "residual vectors, geodetic observations from station to target")))
    alg.addParameter(explained(QgsProcessingParameterFeatureSink(
        "OUTPUT_CAMERAS", alg.tr("Cameras (parameters with their precision)"), SOURCE_VECTOR, optional=True,
        createByDefault=True), alg.tr("Every camera parameter with its standard deviation, significance test "
                                      "and largest correlation")))
    alg.addParameter(QgsProcessingParameterFileDestination(
        "OUTPUT_REPORT", alg.tr("Report"), fileFilter="HTML files (*.html)", optional=True))
    alg.addParameter(explained(QgsProcessingParameterFileDestination(
        "OUTPUT_STATE", alg.tr("Adjustment state (for sequential updates)"), fileFilter=STATE_FILTER, optional=True,
        createByDefault=True), alg.tr("Not given: written beside the adjusted points (adj.gpkg -> adj.seqstate)")))
    alg.addParameter(QgsProcessingParameterFeatureSink(
        "OUTPUT_CROSS_VALIDATION", alg.tr("Control cross-validation (when the control is cross-validated)"),
        SOURCE_VECTOR, optional=True, createByDefault=False))
    alg.addParameter(explained(QgsProcessingParameterFeatureSink(
        "OUTPUT_RELATIVE_ELLIPSES", alg.tr("Relative error ellipses of connected points"), SOURCE_POLYGON,
        optional=True, createByDefault=False), alg.tr("Pairs connected by geodetic observations, and each point "
                                                      "with its nearest neighbour among the points of its photos")))
    from qgis.core import QgsProcessingParameterRasterDestination, QgsProcessingParameterString
    alg.addParameter(explained(QgsProcessingParameterRasterDestination(
        "OUTPUT_PRECISION_MAP", alg.tr("Precision map (raster of the points' standard deviations)"), optional=True,
        createByDefault=False), alg.tr("GeoTIFF in the output CRS: band 1 the horizontal, band 2 the vertical "
                                       "standard deviation (m), interpolated between the points; for the whole "
                                       "block at once, where single ellipses are too small to read")))
    add_relative_pairs_parameter(alg)
    alg.addParameter(explained(QgsProcessingParameterString(
        "COVARIANCE_OF", alg.tr("Full covariance of these points and photos (ids)"), optional=True),
        alg.tr("Point and photo ids, comma separated")))
    alg.addParameter(QgsProcessingParameterFileDestination(
        "OUTPUT_COVARIANCE", alg.tr("Covariance and correlation matrix (CSV)"), fileFilter="CSV files (*.csv)",
        optional=True, createByDefault=False))
    for name, desc in (("SIGMA0", "A-posteriori sigma0"), ("DOF", "Degrees of freedom"),
                       ("ITERATIONS", "Iterations"), ("ELLIPSE_SCALE_USED", "Ellipse enlargement used"),
                       ("SUSPECTS", "Observations flagged suspect"),
                       ("REJECTED", "Observations rejected by data snooping"),
                       ("GLOBAL_TEST_PASSED", "Global test passed (1) or failed (0)")):
        alg.addOutput(QgsProcessingOutputNumber(name, alg.tr(desc)))


def default_state(plan):
    """The state file is written by default, beside the adjusted points (points.gpkg ->
    points.seqstate), so that the Observations panel can switch observations after any run."""
    plan.default_beside("OUTPUT_STATE", "OUTPUT_POINTS", ".seqstate")


MIN_GAP_MM = 1.5     # the median gap between points on the map below which ellipses and residuals hide


def readable_to(spacing):
    """The smallest scale (its denominator) at which the block's ellipses and residual lines are
    drawn: where the median distance between neighbouring points (``spacing``, m) is MIN_GAP_MM on
    the map, rounded down to 1, 2, 5 x 10^n (0: at every scale, when the spacing is unknown).
    Zoomed out beyond it the points alone show the block."""
    return round_down_125(spacing / (MIN_GAP_MM / 1000.0)) if spacing > 0 else 0.0


def run_label(name):
    """What tells the layers of this run apart in the legend: ``name`` (the block's) and the time."""
    return f"{name} {time.strftime('%H:%M:%S')}".strip()


def _number(v):
    return f"{v:.0f}" if float(v).is_integer() else f"{v:g}"


def layer_names(confidence, scale, residual_scale, run=""):
    """The names of the block's layers in the project: the confidence and enlargement of the
    ellipses, the enlargement of the image residuals, and the run."""
    suffix = f" ({run})" if run else ""
    return {"points": "Adjusted points" + suffix,
            "ellipses": f"Error ellipses {_number(100 * confidence)} %, x{_number(scale)}" + suffix,
            "photos": "Adjusted photos" + suffix,
            "residuals": f"Residuals (images x{_number(residual_scale)})" + suffix}


def write_block_outputs(alg, parameters, context, feedback, problem, result, crs, confidence,
                        scale, report_settings, timings, title="SeqAdjust bundle block adjustment",
                        quality_=None, solve=None, run=""):
    """Write every output of a block adjustment; returns the results dict (without the state).

    ``scale`` 0 = automatic; ``report_settings`` (name, value) pairs; ``timings`` {what: s};
    ``quality_``: the engine.quality.workflow.QualityOutcome (None: quality fields NULL);
    ``solve``: S^-1 b of the current system (default the result's factor); ``run``: the
    :func:`run_label` in the layers' names."""
    t0 = time.perf_counter()
    q = quality_ or QualityOutcome(result, QualityOptions(blunders="off"))
    stats, snooping, alpha = q.stats, q.snooping, q.alpha
    points = point_rows(problem, result)
    if scale <= 0:
        scale = automatic_ellipse_scale(result.state.points, points, confidence)
    absent = ~(np.isfinite(result.point_cov).all(axis=(1, 2)) & np.isfinite(result.state.points).all(axis=1))
    if absent.any():
        feedback.pushInfo(alg.tr("{} point(s) take no part (too few active observations): {}").format(
            int(absent.sum()), ", ".join(str(p) for p in problem.points.ids[absent][:30])))
    rejected = rejected_rows(problem, snooping) if snooping is not None else None
    rows = observation_rows(problem, stats, alpha, rejected) if stats is not None else None
    content, (points, photos, controls, segments, r_scale) = block_output_columns(
        problem, result, confidence, scale, rows, points=points)
    state_path = alg.outputs.final("OUTPUT_STATE")
    names = layer_names(confidence, scale, r_scale, run)
    visible = readable_to(point_spacing(result.state.points))
    h_points = np.hypot(points.sigma[:, 0], points.sigma[:, 1])
    h_photos = np.hypot(photos.sigma[:, 0], photos.sigma[:, 1])
    renderers = {"points": points_renderer(class_breaks(h_points), 0.0, visible),
                 "photos": photos_renderer(class_breaks(h_photos), 0.0)}
    results = {}
    for n, (key, role) in enumerate((("OUTPUT_POINTS", "points"), ("OUTPUT_ELLIPSES", "ellipses"),
                                     ("OUTPUT_PHOTOS", "photos"), ("OUTPUT_RESIDUALS", "residuals"))):
        columns, geometries = content[role]
        dest = alg.outputs.write_layer(key, SPECS[role], columns, geometries, crs, feedback, role)
        if dest is None:
            continue
        results[key] = dest
        feedback.setProgress(82 + 4 * n)
        alg.outputs.style(key, role, {"seqadjust/role": role, "seqadjust/state": state_path or "",
                                      "seqadjust/report": alg.outputs.final("OUTPUT_REPORT") or ""}, names[role],
                          visible if role in ("ellipses", "residuals") else 0.0, renderers.get(role))
    results.update(write_precision_map(alg, feedback, points, crs, run))
    dest = alg.outputs.write_layer("OUTPUT_CAMERAS", CAMERA_SPEC, camera_columns(problem, result, CAMERA_ALPHA),
                                   None, QgsCoordinateReferenceSystem(), feedback, "cameras")
    if dest is not None:
        results["OUTPUT_CAMERAS"] = dest
    report_path = alg.outputs.file("OUTPUT_REPORT")
    if report_path:
        settings = list(report_settings) + [("Ellipse enlargement", scale)]
        extra = [] if stats is None else statistics_sections(problem, stats, rows, alpha, snooping)
        if q.vce is not None:
            extra.append(variance_components_section(q.vce))
        if q.cross is not None:
            extra.append(cross_validation_section(q.cross))
        vectors = segments[:len(problem.rays.photo)][problem.rays.active]
        extra.append(figures_section(problem, points, photos, controls,
                                     all_w(problem, stats) if stats is not None else [], scale, vectors,
                                     r_scale))
        html = block_report(problem, result, points, photos, controls, settings,
                            {**timings, "writing layers (QGIS)": time.perf_counter() - t0}, title=title,
                            extra=extra)
        with open(report_path, "w", encoding="utf-8") as fh:
            fh.write(html)
        results["OUTPUT_REPORT"] = report_path
    results.update(write_relative_ellipses(alg, parameters, context, feedback, problem, result, crs,
                                           confidence, scale, solve))
    if q.cross is not None:
        c = q.cross
        with np.errstate(invalid="ignore"):
            z = np.nanmax(np.abs(c.d / c.sigma), axis=1)
        dest = alg.outputs.write_layer("OUTPUT_CROSS_VALIDATION", CROSS_SPEC,
                                       [c.ids, c.kind, *c.d.T, *c.sigma.T, z, c.status], None,
                                       QgsCoordinateReferenceSystem(), feedback, "cross-validation")
        if dest is not None:
            results["OUTPUT_CROSS_VALIDATION"] = dest
    results.update({"SIGMA0": result.sigma0, "DOF": result.dof,
                    "ITERATIONS": len(result.iterations), "ELLIPSE_SCALE_USED": scale})
    results["REJECTED"] = len(snooping.rejections) if snooping is not None else 0
    if rows is not None:
        results["SUSPECTS"] = int(np.count_nonzero(rows["flag"] == "suspect"))
        results["GLOBAL_TEST_PASSED"] = int(stats.global_test["passed"])
        feedback.pushInfo(alg.tr("Global test: v'Pv = {:.1f}, {} dof, accepted range {:.1f} - {:.1f}: {}; "
                                 "{} suspect observation(s) at alpha {:.3g} per test").format(
            stats.global_test["statistic"], stats.dof, stats.global_test["lower"],
            stats.global_test["upper"], "passed" if stats.global_test["passed"] else "FAILED",
            results["SUSPECTS"], alpha))
    return results


def write_state(alg, parameters, context, feedback, problem, state, settings):
    """OUTPUT_STATE when asked for: {"OUTPUT_STATE": path} or {}."""
    path = alg.outputs.file("OUTPUT_STATE")
    if not path:
        return {}
    save_state(path, problem, state, settings)
    feedback.pushInfo(alg.tr("State written to {}").format(alg.outputs.final("OUTPUT_STATE")))
    return {"OUTPUT_STATE": path}


def write_covariance(alg, parameters, context, feedback, problem, result, solve):
    """OUTPUT_COVARIANCE for COVARIANCE_OF: {"OUTPUT_COVARIANCE": path} or {}. One row per pair
    of unknowns: row, column, covariance, correlation; photos X, Y, Z (m, level axes at the
    centre), omega, phi, kappa (deg); points E, N, U (m); scaled by the variance factor."""
    import csv
    from qgis.core import QgsProcessingException
    from ..engine.marginals.marginals import Marginals
    from ..engine.problem.keys import parse_keys
    path = alg.outputs.file("OUTPUT_COVARIANCE")
    ids = parse_keys(alg.parameterAsString(parameters, "COVARIANCE_OF", context))
    if not path or not ids:
        if path and not ids:
            warn(feedback, alg.tr("OUTPUT_COVARIANCE needs COVARIANCE_OF (point and photo ids)"))
        return {}
    ph = {str(p): i for i, p in enumerate(problem.photos.ids)}
    pt = {str(p): i for i, p in enumerate(problem.points.ids)}
    unknown = [i for i in ids if i not in ph and i not in pt]
    if unknown:
        raise QgsProcessingException(alg.tr("COVARIANCE_OF: no photo or point {}").format(", ".join(unknown[:10])))
    photos = [ph[i] for i in ids if i in ph]
    points = [pt[i] for i in ids if i in pt and i not in ph]
    if result.absent is not None and np.any(result.absent[points]):
        raise QgsProcessingException(alg.tr("COVARIANCE_OF: points that take no part in the adjustment"))
    try:
        q = Marginals.of_result(result, problem.n_sets, solve).joint(photos, points, problem.rays.photo)
    except ValueError as exc:
        raise QgsProcessingException(f"COVARIANCE_OF: {exc}") from None
    factor = result.variance_factor or 1.0
    labels, unit = [], []
    for j in photos:
        labels += [f"{problem.photos.ids[j]}:{c}" for c in ("X", "Y", "Z", "omega", "phi", "kappa")]
        unit += [1.0, 1.0, 1.0] + [180.0 / np.pi] * 3
    for p in points:
        labels += [f"{problem.points.ids[p]}:{c}" for c in ("E", "N", "U")]
        unit += [1.0] * 3
    u = np.array(unit)
    cov = factor * q * u[:, None] * u[None, :]
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.where(np.outer(sd, sd) > 0, cov / np.outer(sd, sd), 0.0)
    tmp = path + ".part"
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["row", "column", "covariance", "correlation"])
        for a, la in enumerate(labels):
            for b, lb in enumerate(labels):
                w.writerow([la, lb, repr(float(cov[a, b])), repr(float(corr[a, b]))])
    os.replace(tmp, path)
    return {"OUTPUT_COVARIANCE": path}


def write_precision_map(alg, feedback, points, crs, run=""):
    """OUTPUT_PRECISION_MAP when asked for: the points' standard deviations on a grid
    (engine.files.precision_grid) as a GeoTIFF, coloured by the horizontal one when loaded."""
    path = alg.outputs.file("OUTPUT_PRECISION_MAP")
    if not path:
        return {}
    from ..engine.files.precision_grid import precision_grid
    from ..layers.precision_raster import precision_renderer, write_geotiff
    live = np.isfinite(points.sigma).all(axis=1)
    try:
        grid = precision_grid(points.xyz[live, :2], points.sigma[live])
    except ValueError as exc:
        warn(feedback, alg.tr("The precision map was not written: {}").format(exc))
        return {}
    write_geotiff(path, grid, crs.toWkt() if crs.isValid() else "")
    rows, cols = grid.shape
    feedback.pushInfo(alg.tr("Precision map: {} x {} cells of {:.4g} CRS units").format(cols, rows, grid.cell))
    alg.outputs.style("OUTPUT_PRECISION_MAP", None, None,
                      alg.tr("Precision map, horizontal sd (m)") + (f" ({run})" if run else ""), renderer=precision_renderer)
    return {"OUTPUT_PRECISION_MAP": alg.outputs.final("OUTPUT_PRECISION_MAP")}


def chosen_pairs(alg, chosen, point_ids):
    """(P, 2) point indices of the RELATIVE_PAIRS ``chosen`` (engine.problem.keys.parse_pairs);
    QgsProcessingException naming a point that is not in ``point_ids`` or a pair of one point."""
    from qgis.core import QgsProcessingException
    index = {str(p): i for i, p in enumerate(point_ids)}
    missing = [p for pair in chosen for p in pair if p not in index]
    if missing:
        raise QgsProcessingException(alg.tr("RELATIVE_PAIRS: no point {}").format(", ".join(missing[:10])))
    same = [a for a, b in chosen if a == b]
    if same:
        raise QgsProcessingException(alg.tr("RELATIVE_PAIRS: the pair {0}, {0} is one point").format(same[0]))
    return np.array([[index[a], index[b]] for a, b in chosen], dtype=np.int64).reshape(-1, 2)


def add_relative_pairs_parameter(alg):
    """RELATIVE_PAIRS: the point pairs asked for in the relative ellipses output (blockadjustment,
    networkadjustment)."""
    from qgis.core import QgsProcessingParameterString
    alg.addParameter(explained(QgsProcessingParameterString(
        "RELATIVE_PAIRS", alg.tr("Relative precision of these point pairs (a, b; c, d)"), optional=True),
        alg.tr("Pairs of point ids, the two ids of a pair separated by a comma, pairs by semicolons or "
               "lines: their relative ellipse and the standard deviations of distance and azimuth in "
               "the relative ellipses output")))


def write_relative_ellipses(alg, parameters, context, feedback, problem, result, crs, confidence, scale,
                            solve=None):
    """OUTPUT_RELATIVE_ELLIPSES: one ellipse per pair of connected points, at the pair's
    midpoint, with the standard deviation of their distance: pairs connected by geodetic
    observations, and every other point with its nearest neighbour among the points of its
    photos (at most engine.marginals.relative.MAX_PHOTO_PAIRS, the shortest)."""
    from ..engine.marginals.relative import (chosen_pair_covariances, distance_azimuth_precision, neighbour_pairs,
                                             photo_pair_covariances, relative_covariances)
    from ..engine.files.output import precision_rows
    from ..engine.problem.keys import parse_pairs
    from qgis.core import QgsProcessingException
    chosen = engine_errors(lambda: parse_pairs(alg.parameterAsString(parameters, "RELATIVE_PAIRS", context)))
    if not alg.outputs.wanted("OUTPUT_RELATIVE_ELLIPSES"):
        if chosen:
            warn(feedback, alg.tr("The relative precision of the chosen pairs needs the relative error "
                                  "ellipses output (OUTPUT_RELATIVE_ELLIPSES)"))
        return {}
    c_pairs = chosen_pairs(alg, chosen, problem.points.ids)
    if result.absent is not None and len(c_pairs) and result.absent[c_pairs].any():
        raise QgsProcessingException(alg.tr("RELATIVE_PAIRS: points that take no part in the adjustment"))
    c_cov = engine_errors(lambda: chosen_pair_covariances(problem, result, c_pairs, solve or result.factor.solve))
    g_pairs, g_cov = relative_covariances(problem, result)
    p_pairs, found = neighbour_pairs(problem, result)
    if found > len(p_pairs):
        feedback.pushInfo(alg.tr("{} neighbour pairs sharing photos; the {} shortest are given").format(
            found, len(p_pairs)))
    p_cov = photo_pair_covariances(problem, result, p_pairs, solve or result.factor.solve)
    pairs = np.r_[c_pairs, g_pairs, p_pairs].astype(np.int64)
    cov = np.r_[c_cov, g_cov, p_cov]
    relation = np.r_[np.full(len(c_pairs), "chosen"), np.full(len(g_pairs), "geodetic"),
                     np.full(len(p_pairs), "photos")].astype(object)
    pts = result.state.points
    mid = 0.5 * (pts[pairs[:, 0]] + pts[pairs[:, 1]])
    rows = precision_rows(problem.frame, [f"{problem.points.ids[a]}-{problem.points.ids[b]}" for a, b in pairs],
                          np.full(len(pairs), "relative"), mid, cov, np.zeros(len(pairs), int))
    dist, s_dist, s_az = distance_azimuth_precision(problem.frame.level_rotations(pts[pairs[:, 0]]),
                                                    pts[pairs[:, 0]], pts[pairs[:, 1]], cov)
    s_az = np.degrees(s_az) * 3600.0
    rings = ellipse_rings(rows, confidence, scale)
    n = len(pairs)
    dest = alg.outputs.write_layer("OUTPUT_RELATIVE_ELLIPSES", RELATIVE_SPEC, [
        problem.points.ids[pairs[:, 0]], problem.points.ids[pairs[:, 1]], relation, dist, *rows.ellipse.T, s_dist,
        s_az, np.full(n, confidence), np.full(n, scale)], GeometryArray("polygon", rings), crs, feedback,
        "relative ellipses")
    feedback.pushInfo(alg.tr("{} relative error ellipses").format(n))
    return {"OUTPUT_RELATIVE_ELLIPSES": dest}
