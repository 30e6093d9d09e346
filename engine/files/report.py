"""The HTML report of a block adjustment: self-contained, no external resources."""
import html
import time

import numpy as np
from scipy.stats import norm

from ..files.output import check_statistics

CSS = """body{font-family:sans-serif;margin:1.5em;color:#222}h1{font-size:1.4em}
h2{font-size:1.15em;border-bottom:1px solid #bbb;margin-top:1.6em}
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ccc;padding:2px 8px;
text-align:right}th{background:#eee}td.l,th.l{text-align:left}.warn{color:#a40}"""


class _Html(str):
    """A table cell that is markup already (not escaped)."""


def _cell(v):
    return v if isinstance(v, _Html) else html.escape(str(v))


def _table(header, rows, left=1):
    out = ["<table><tr>"]
    out += [f"<th class='l'>{html.escape(h)}</th>" if i < left else f"<th>{html.escape(h)}</th>"
            for i, h in enumerate(header)]
    out.append("</tr>")
    for r in rows:
        out.append("<tr>" + "".join(
            f"<td class='l'>{_cell(v)}</td>" if i < left else f"<td>{_cell(v)}</td>"
            for i, v in enumerate(r)) + "</tr>")
    out.append("</table>")
    return "".join(out)


def _f(x, d=4):
    return "" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{x:.{d}f}"


def _cameras_table(cams):
    """Interior orientation and lens of every camera as the adjustment used them."""
    from ..geometry.distortion import COEFFICIENTS, MODELS
    names = {code: name for name, code in MODELS.items()}
    rows = []
    for i, cid in enumerate(cams.ids):
        lens = ("none" if cams.distortion is None or not np.any(cams.distortion[i])
                else names[int(cams.model[i])] + ": " + ", ".join(
                    f"{k} {v:.6g}" for k, v in zip(COEFFICIENTS, cams.distortion[i]) if v))
        rows.append((str(cid), f"{cams.focal[i]:.4f}", f"{cams.x0[i]:.4f}", f"{cams.y0[i]:.4f}", lens))
    return _table(["Camera", "Focal length (mm)", "x0 (mm)", "y0 (mm)", "Lens distortion"], rows)


def _calibration_section(problem, result):
    """The cameras' parameters with their standard deviations and significance tests
    (engine.files.output.camera_rows), and the correlation matrix of the estimated ones, those
    above 0.9 in absolute value marked."""
    from .output import CAMERA_ALPHA, camera_correlations, camera_rows
    rows = camera_rows(problem, result, CAMERA_ALPHA)
    body = []
    for i in range(len(rows.parameter)):
        if not rows.estimated[i] and not rows.value[i] and rows.parameter[i] not in ("focal", "x0", "y0"):
            continue            # a lens coefficient neither given nor estimated
        body.append((rows.camera_id[i], rows.parameter[i], rows.unit[i], f"{rows.value[i]:.8g}",
                     f"{rows.given[i]:.8g}", f"{rows.sd[i]:.3g}" if rows.estimated[i] else "held",
                     f"{rows.prior_sigma[i]:.3g}" if np.isfinite(rows.prior_sigma[i]) else "",
                     _f(rows.t[i], 2), _f(rows.p_value[i], 4),
                     ("yes" if rows.significant[i] else _Html("<b class='warn'>no</b>")) if rows.estimated[i] else "",
                     (f"{rows.max_correlation[i]:.3f} ({rows.correlated_with[i]})"
                      if np.isfinite(rows.max_correlation[i]) else "")))
    out = [_table(["Camera", "Parameter", "Unit", "Value", "Given", "Sd", "Prior sd", "t", "p", "Significant",
                   "Largest |correlation|"], body, left=3),
           f"<p>Significance: Student's t with {result.dof} degrees of freedom, two-sided at "
           f"{CAMERA_ALPHA}: the lens coefficients against zero, the focal length and the principal "
           "point against their given values. A parameter that is not significant is one the block "
           "does not support: hold it (or give it a prior).</p>"]
    params = result.params
    mine = np.r_[np.arange(params.n_camera), np.sort(params.mount_column[params.mount_column >= 0])]
    corr = camera_correlations(result)[np.ix_(mine, mine)]
    names = [params.names[i] for i in mine]
    cells = [(names[a], *[(_Html(f"<b class='warn'>{corr[a, b]:.3f}</b>") if a != b and abs(corr[a, b]) > 0.9
                           else f"{corr[a, b]:.3f}") for b in range(len(names))]) for a in range(len(names))]
    out.append("<h3>Correlations of the camera parameters</h3>"
               + _table(["", *names], cells) + "<p>Marked: |correlation| above 0.9.</p>")
    return "".join(out)


def _photo_observations_table(problem, result):
    """RMS of the active GNSS residuals (m, east north up) and IMU residuals (deg), and the
    largest, per kind."""
    from ..problem.calibration import mounts_at
    rows = []
    for kind, unit, names in (("gnss", 1.0, ("E", "N", "U")), ("imu", 180.0 / np.pi, ("omega", "phi", "kappa"))):
        obs = getattr(problem, kind)
        if obs is None or kind not in result.photo_residual:
            continue
        v = unit * result.photo_residual[kind][obs.active]
        rms = np.sqrt(np.mean(v ** 2, axis=0)) if len(v) else np.full(3, np.nan)
        big = np.abs(v).max(axis=0) if len(v) else np.full(3, np.nan)
        lever = ""
        estimated = result.params is not None and (result.params.mount_column >= 0).any()
        if kind == "gnss" and (problem.cameras.lever is not None or estimated):
            arms = mounts_at(problem, result.state.theta, result.params)[:, :3]
            lever = "; lever arms " + ", ".join(f"{c}: {tuple(round(float(x), 4) for x in e)}"
                                                for c, e in zip(problem.cameras.ids, arms))
        elif kind == "imu" and (problem.cameras.boresight is not None or estimated):
            b = np.degrees(mounts_at(problem, result.state.theta, result.params)[:, 3:])
            lever = "; boresights (deg) " + ", ".join(f"{c}: {tuple(round(float(x), 5) for x in e)}"
                                                      for c, e in zip(problem.cameras.ids, b))
        rows.append((kind.upper(), int(obs.active.sum()), len(obs.active),
                     " / ".join(f"{n} {r:.4g}" for n, r in zip(names, rms)),
                     " / ".join(f"{n} {b:.4g}" for n, b in zip(names, big)) + lever))
    table = _table(["Observations", "Active", "Rows", "RMS (m; deg)", "Largest |v|"], rows)
    g, strips = problem.gnss, problem.photos.strip
    if g is None or strips is None or "gnss" not in result.photo_residual:
        return table
    per_strip = []
    for name in np.unique(strips[g.photo]):
        mine = g.active & (strips[g.photo] == name)
        if mine.any():
            v = result.photo_residual["gnss"][mine]
            rms = np.sqrt(np.mean(v ** 2, axis=0))
            per_strip.append((str(name), int(mine.sum()), *(f"{x:.4f}" for x in rms),
                              *(f"{x:+.4f}" for x in -v.mean(axis=0))))
    table += "<h3>GNSS residuals per strip (m)</h3>" + _table(
        ["Strip", "Photos", "RMS E", "RMS N", "RMS U", "Mean vE", "Mean vN", "Mean vU"], per_strip)
    from .output import strip_correction_rows
    corrections = strip_correction_rows(result)
    if corrections:
        table += ("<h3>GNSS corrections per strip (estimated)</h3>" + _table(
            ["Strip", "Parameter", "Value", "Sd"], [(s, k, f"{v:+.4f}", f"{d:.4f}") for s, k, v, d in corrections], left=2)
            + "<p>Shift in m along east, north, up at each photo; drift in m per km along the strip "
              "from its middle.</p>")
    return table


SOLVER_STEPS = {"setup": "set-up", "iterations": "iterations", "covariance": "covariances",
                "total": "all (set-up to covariances)"}


def timing_rows(solver, steps):
    """(label, seconds) of the report's timings: the run's ``steps`` in their order, the solver's
    own (engine.solve.solver.adjust's timings) as parts of the first engine step after it, so
    that no part reads as larger than its whole."""
    rows = list(steps.items())
    parts = [(f"... of which the solver: {SOLVER_STEPS.get(k, k)}", t) for k, t in solver.items()]
    at = next((i + 1 for i, (k, _) in enumerate(rows) if "(engine)" in k), len(rows))
    return rows[:at] + parts + rows[at:]


def block_report(problem, result, points, photos, controls, settings, extra_timings=None,
                 title="SeqAdjust bundle block adjustment", extra=()):
    """HTML text of the report. ``settings``: ordered (name, value) pairs of the run's options;
    ``extra``: (title, html) sections after the convergence table."""
    rays = problem.rays
    n_act = int(rays.active.sum())
    stats = check_statistics(points)
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
             f"<style>{CSS}</style></head><body><h1>{html.escape(title)}</h1>",
             f"<p>{html.escape(time.strftime('%Y-%m-%d %H:%M:%S'))}</p>"]
    parts.append("<h2>Summary</h2>")
    summary = [
        ("Photos", len(problem.photos.ids)), ("Cameras", len(problem.cameras.ids)),
        ("Object points", len(problem.points.ids)),
        ("Image measurements (active / total)", f"{n_act} / {len(rays.photo)}"),
        ("Control points used", int(problem.control.components().any(axis=1).sum())),
        ("Check points", int((problem.control.kind == 4).sum())),
        ("Observations", result.n_observations), ("Unknowns", result.n_unknowns),
        ("Degrees of freedom", result.dof),
        ("A-posteriori sigma0", _f(result.sigma0, 4)),
        ("Covariances scaled by", f"{result.variance_factor_source} variance factor "
                                  f"({_f(result.variance_factor, 4)})"),
        ("Iterations", len(result.iterations)),
        ("Frame", problem.frame.name),
    ]
    parts.append(_table(["Item", "Value"], summary))
    parts.append(f"<p>{html.escape(result.datum)} Precisions refer to this datum.</p>")
    if getattr(result, "network_routes", ""):     # how the geodetic networks were eliminated
        parts.append(f"<p>{html.escape(result.network_routes)}</p>")
    if getattr(result, "approximation_order", None):    # survey points without rays
        parts.append(approximations_section(problem.points.ids, result.approximation_order,
                                            "points with rays or control are not listed"))
    if problem.warnings:
        parts.append("<h2>Warnings</h2><ul>" + "".join(
            f"<li class='warn'>{html.escape(w)}</li>" for w in problem.warnings) + "</ul>")
    parts.append("<h2>Settings</h2>" + _table(["Setting", "Value"], settings))
    calibrated = result.params is not None and (result.params.n_camera or (result.params.mount_column >= 0).any())
    if not calibrated:
        parts.append("<h2>Cameras (held fixed)</h2>" + _cameras_table(problem.cameras))
    else:
        parts.append("<h2>Cameras (self-calibrated)</h2>" + _calibration_section(problem, result))
    if result.photo_residual:
        parts.append("<h2>GNSS and IMU</h2>" + _photo_observations_table(problem, result))
    parts.append("<h2>Convergence</h2>" + _table(
        ["Iteration", "v'Pv", "Damping", "Max position step (m)", "Max angle step (rad)", "Accepted"],
        [(r.iteration, f"{r.cost:.6g}", f"{r.damping:.3g}", f"{r.max_position_step:.3g}",
          f"{r.max_angle_step:.3g}", ("yes (below the tolerance: converged)" if r.final else "yes") if r.accepted else "no")
         for r in result.iterations]))
    for heading, body in extra:
        parts.append(f"<h2>{html.escape(heading)}</h2>" + body)
    parts.append("<h2>Check points</h2>")
    if stats:
        parts.append(_table(["Statistic", "dX (m)", "dY (m)", "dZ (m)"], [
            ("RMSE", *[_f(v) for v in stats["rmse"]]), ("Mean", *[_f(v) for v in stats["mean"]]),
            ("Max |d|", *[_f(v) for v in stats["max"]])]))
        sel = np.flatnonzero(~np.isnan(points.check_diff).any(axis=1))
        parts.append(_table(["Point", "dX (m)", "dY (m)", "dZ (m)", "sx", "sy", "sz"],
                            [(points.ids[i], *[_f(v) for v in points.check_diff[i]],
                              *[_f(v) for v in points.sigma[i]]) for i in sel]))
        parts.append("<p>d = adjusted - given coordinates; check points do not enter the "
                     "adjustment.</p>")
    else:
        parts.append("<p>No check points.</p>")
    parts.append("<h2>Control point residuals</h2>")
    used = ~np.isnan(controls.v).any(axis=1)
    if used.any():
        rows = [(controls.ids[i], controls.kind[i], *[_f(v) for v in controls.v[i]],
                 "yes" if controls.active[i] else "no") for i in np.flatnonzero(used)]
        parts.append(_table(["Point", "Kind", "vE (m)", "vN (m)", "vU (m)", "Active"], rows, left=2))
        parts.append("<p>v = adjusted - given, along east, north and up at the point "
                     "(components that a kind does not constrain are shown but not used).</p>")
    else:
        parts.append("<p>No control.</p>")
    parts.append("<h2>Precision of object points</h2>")
    s = points.sigma
    ok = ~np.isnan(s).any(axis=1)
    parts.append(_table(["", "sx (m)", "sy (m)", "sz (m)", "ellipse a (m)"], [
        ("mean", *[_f(v) for v in s[ok].mean(axis=0)], _f(points.ellipse[ok, 0].mean())),
        ("max", *[_f(v) for v in s[ok].max(axis=0)], _f(points.ellipse[ok, 0].max()))]))
    ps = photos.sigma
    parts.append("<h2>Precision of photos</h2>" + _table(
        ["", "sX (m)", "sY (m)", "sZ (m)", "s_omega (deg)", "s_phi (deg)", "s_kappa (deg)"], [
            ("mean", *[_f(v, 5) for v in ps.mean(axis=0)]), ("max", *[_f(v, 5) for v in ps.max(axis=0)])]))
    v = -result.ray_residual[rays.active]
    if len(v):
        rms = np.sqrt((v ** 2).mean(axis=0))
        parts.append("<h2>Image residuals</h2>" + _table(
            ["", "vx (mm)", "vy (mm)"], [("RMS", _f(rms[0], 5), _f(rms[1], 5)),
                                         ("max |v|", _f(np.abs(v[:, 0]).max(), 5), _f(np.abs(v[:, 1]).max(), 5))]))
    g = problem.geodetic
    if g is not None and len(g.kind):
        from ..geometry.geodetic import ANGULAR, KINDS
        from ..problem.geodetic_tables import from_radians
        z = result.geodetic_residual / g.sigma
        rows = []
        for k in np.unique(g.kind):
            sel = (g.kind == k) & g.active
            if not sel.any():
                continue
            unit = problem.geodetic_units[sel][0]
            v = -result.geodetic_residual[sel]
            v = from_radians(v, problem.geodetic_units[sel]) if k in ANGULAR else v
            rows.append((KINDS[k], int(sel.sum()), unit, f"{np.sqrt(np.mean(v ** 2)):.5g}",
                         f"{np.sqrt(np.mean(z[sel] ** 2)):.2f}", f"{np.abs(z[sel]).max():.2f}"))
        n_survey = int(np.count_nonzero(problem.points.kind == 5))
        parts.append("<h2>Geodetic observations</h2>" + _table(
            ["Kind", "Active", "Unit", "RMS residual", "RMS v/sigma", "max |v|/sigma"], rows, left=1))
        parts.append(f"<p>{problem.n_sets} direction set(s); {n_survey} survey point(s) determined by "
                     "geodetic observations only. v = adjusted - observed.</p>")
    parts.append("<h2>Timings</h2>" + _table(["Step", "Seconds"], [
        (k, f"{t:.3f}") for k, t in timing_rows(result.timings, extra_timings or {})]))
    parts.append("<h2>Conventions</h2><p>Rotation M = R_kappa R_phi R_omega (object to image, "
                 "Wolf/Dewitt), angles relative to the local level frame (east, north, up) at the "
                 "projection centre; x = x0 - c (M dX)_1/(M dX)_3, y = y0 - c (M dX)_2/(M dX)_3. "
                 "Point sigmas along grid east, north and up; ellipse azimuths clockwise from "
                 "grid north; photo position sigmas along the local east, north, up axes.</p>")
    parts.append("</body></html>")
    return "\n".join(parts)


def approximations_section(point_ids, order, not_listed):
    """The "Approximate coordinates" section: how each point's approximation was found from the
    geodetic observations (engine.network.approximate.Approximations.order), in that order."""
    return ("<h2>Approximate coordinates</h2><p>Computed from the geodetic observations, in this "
            f"order ({html.escape(not_listed)}).</p>"
            + _table(["Step", "Point", "Component", "How"],
                     [(k + 1, point_ids[p], c, how) for k, (p, c, how) in enumerate(order)], left=4))


def network_report(problem, result, rows, residual_rows, settings, title="SeqAdjust network adjustment"):
    """HTML report of a geodetic network adjustment."""
    o = problem.observations
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
             f"<style>{CSS}</style></head><body><h1>{html.escape(title)}</h1>",
             f"<p>{html.escape(time.strftime('%Y-%m-%d %H:%M:%S'))}</p><h2>Summary</h2>"]
    from ..geometry.geodetic import KINDS
    counts = ", ".join(f"{KINDS[k]} {int((o.kind == k).sum())}" for k in np.unique(o.kind))
    parts.append(_table(["Item", "Value"], [
        ("Points", len(problem.point_ids)), ("Observations", counts),
        ("Direction sets", 0 if o.set_ids is None else len(o.set_ids)),
        ("Unknowns", result.n_unknowns), ("Datum defect", result.defect),
        ("Degrees of freedom", result.dof), ("A-posteriori sigma0", _f(result.sigma0, 4)),
        ("Variance factor applied", _f(result.variance_factor, 4)), ("Iterations", result.iterations),
        ("Frame", problem.frame.name)]))
    parts.append(f"<p>Datum: {html.escape(result.datum)}. Precisions refer to this datum.</p>")
    parts.append("<h2>Settings</h2>" + _table(["Setting", "Value"], settings))
    if result.warnings:
        parts.append("".join(f"<p>Warning: {html.escape(w)}</p>" for w in result.warnings))
    if result.approximation_order:
        parts.append(approximations_section(problem.point_ids, result.approximation_order,
                                            "points given in the POINTS table are not listed"))
    parts.append("<h2>Adjusted points</h2>" + _table(
        ["Point", "Kind", "X", "Y", "Z", "sx (m)", "sy (m)", "sz (m)", "a (m)", "b (m)", "azimuth (deg)"],
        [(rows.ids[i], rows.kind[i], _f(rows.xyz[i, 0]), _f(rows.xyz[i, 1]), _f(rows.xyz[i, 2]),
          *[_f(v, 4) for v in rows.sigma[i]], _f(rows.ellipse[i, 0], 4), _f(rows.ellipse[i, 1], 4),
          _f(rows.ellipse[i, 2], 1)) for i in range(len(rows.ids))], left=2))
    ids, kinds, stations, targets, v, units = residual_rows
    worst = np.argsort(-np.abs(result.residual / np.where(o.sigma > 0, o.sigma, 1.0)))[:20]
    parts.append("<h2>Largest normalized residuals</h2>" + _table(
        ["Observation", "Kind", "Station", "Target", "v", "unit", "|v|/sigma"],
        [(ids[i], kinds[i], stations[i], targets[i], f"{v[i]:.6g}", units[i],
          f"{abs(result.residual[i]) / o.sigma[i]:.2f}") for i in worst], left=4))
    parts.append("<p>v = adjusted - observed, in the unit of the observation.</p></body></html>")
    return "\n".join(parts)


def statistics_sections(problem, stats, rows, alpha, snooping=None, worst=20):
    """(title, html) sections of the quality statistics: the global test, the observations
    with the largest |w| (``rows``: engine.quality.statistics.observation_rows) and the observations
    rejected by data snooping (engine.quality.snooping.SnoopingReport)."""
    from ..problem.keys import all_keys
    gt = stats.global_test
    test = _table(["Item", "Value"], [
        ("v'Pv (a-priori sigma0 = 1)", _f(gt["statistic"], 2)), ("Degrees of freedom", stats.dof),
        (f"Accepted range (chi-square, alpha {gt['alpha']})", f"{_f(gt['lower'], 2)} - {_f(gt['upper'], 2)}"),
        ("A-posteriori sigma0", _f(stats.sigma0, 4)), ("Result", "passed" if gt["passed"] else "FAILED"),
        ("Sum of redundancy numbers", _f(float(np.nansum(rows["redundancy"][rows["flag"] != "off"])), 2))])
    keys = all_keys(problem)
    with np.errstate(invalid="ignore"):
        a = np.where(np.isfinite(rows["w"]), np.abs(rows["w"]), -1.0)
    order = np.argsort(-a)[:worst]
    order = order[a[order] >= 0]
    n_sus = int(np.count_nonzero(rows["flag"] == "suspect"))
    body = (f"<p>{n_sus} observation(s) flagged suspect at alpha {alpha:.3g} per test (|w| above "
            f"{_f(float(norm.ppf(1 - alpha / 2)), 3)}, or the 2D test of a ray above its critical "
            "value). w: standardized residual with the a-priori sigma0; tau: with the "
            "a-posteriori one; r: redundancy number; MDB: minimal detectable bias (image "
            "measurements in mm, control in m, geodetic observations in their unit).</p>")
    body += _table(["Observation", "w", "tau", "r", "MDB", "Flag"], [
        (keys[i], _f(rows["w"][i], 2), _f(rows["tau"][i], 2), _f(rows["redundancy"][i], 3),
         _f(rows["mdb"][i], 4), rows["flag"][i]) for i in order], left=1)
    sections = [("Global test", test), ("Largest standardized residuals", body)]
    if snooping is not None:
        rej = (f"<p>Data snooping at alpha {alpha:.3g} per test (critical |w| {_f(snooping.critical_value, 3)}): "
               f"{len(snooping.rejections)} observation(s) rejected, one at a time by sequential "
               f"updates, then relinearized; stopped: {html.escape(snooping.stopped)}.</p>")
        rej += _table(["Step", "Observation", "Kind", "|w| when rejected"], [
            (r.step, r.key, r.kind, _f(abs(r.w), 2)) for r in snooping.rejections], left=0)
        if snooping.inseparable:
            rej += ("<p>Not separable: the rejected observation's test and another suspect's are "
                    "correlated beyond 0.9, so the blunder may be in either (check both):</p>")
            rej += _table(["Rejected", "Other suspect", "rho"], [
                (a, b_, _f(rho, 3)) for a, b_, rho in snooping.inseparable], left=2)
        if snooping.readmitted:
            rej += ("<p>Re-admitted: rejected, then re-tested after later rejections and no longer "
                    "significant (their test back in below the critical value):</p>")
            rej += _table(["Rejected at step", "Observation", "|w| when rejected", "|w| back in"], [
                (r.step, r.key, _f(abs(r.w), 2), _f(t, 2)) for r, t, _ in snooping.readmitted], left=1)
        if snooping.skipped:
            rej += "<p>Not removable (they would leave parameters undetermined):</p><ul>" + "".join(
                f"<li>{html.escape(k)}: {html.escape(w)}</li>" for k, w in snooping.skipped) + "</ul>"
        sections.append(("Rejected observations", rej))
    return sections


def variance_components_section(vce):
    """(title, html) of the estimated variance components (engine.quality.vce.VarianceComponents)."""
    body = ("<p>Factors of the stated sigmas estimated per group (Förstner: s^2 = v'Pv / r of "
            f"the group), iterated {vce.iterations} time(s), "
            f"{'converged' if vce.converged else 'not converged'}; the adjustment uses the "
            "rescaled sigmas.</p>")
    body += _table(["Group", "Sigma factor", "Redundancy"], [
        (name, _f(float(f), 3), _f(float(r), 1)) for name, f, r in zip(vce.groups, vce.factors, vce.redundancy)])
    return ("Variance components", body)


def cross_validation_section(cv):
    """(title, html) of the control cross-validation (engine.quality.cross_validation)."""
    with np.errstate(invalid="ignore"):
        ratio = np.nanmax(np.abs(cv.d / cv.sigma), axis=1)
    body = ("<p>Each control point left out in turn by a sequential update: d = given - the "
            "block's position without it, along east, north and up (m), and its predicted "
            "standard deviation (the block's without the point, and the control's own).</p>")
    body += _table(["Point", "Kind", "dE", "dN", "dU", "sE", "sN", "sU", "max |d|/s", "Status"], [
        (cv.ids[i], cv.kind[i], *[_f(v) for v in cv.d[i]], *[_f(v) for v in cv.sigma[i]],
         _f(float(ratio[i]), 2), cv.status[i]) for i in range(len(cv.ids))], left=2)
    return ("Control cross-validation", body)


def figures_section(problem, points, photos, controls, w, scale, vectors=None, vector_scale=None):
    """(title, html) of the pictures (engine.files.report_figures): w histogram, block map, precision
    against position. ``points``/``photos``/``controls``: engine.files.output rows; ``w``: the
    standardized residuals of the active observations; ``scale``: the ellipse enlargement;
    ``vectors``: (k, 2, 2) image residual vectors on the ground (engine.files.output.residual_vectors)."""
    from ..files.report_figures import block_map, precision_against_position, w_histogram
    geographic = getattr(problem.frame, "is_geographic", False)
    per_metre = 1.0 / 111320.0 if geographic else 1.0          # map units per metre, roughly
    live = np.isfinite(points.ellipse[:, 0])
    ell = points.ellipse.copy()
    ell[:, :2] *= per_metre
    c_xy = problem.control.input_xyz[:, :2]
    v = controls.v[:, :2] * per_metre
    extent = float(np.ptp(points.xyz[live, :2], axis=0).max()) if live.sum() > 1 else 1.0
    vmax = float(np.nanmax(np.abs(v))) if np.isfinite(v).any() else 0.0
    v_scale = 10 ** np.floor(np.log10(extent / 30 / vmax)) if vmax > 0 else None
    parts = [w_histogram(w),
             block_map(photos.xyz[:, :2], points.xyz[:, :2], points.kind, ell, scale, c_xy, v, v_scale,
                       vectors=vectors, vector_scale=vector_scale),
             precision_against_position(points.xyz[:, :2], points.ellipse[:, 0], points.sigma[:, 2])]
    return ("Figures", "".join(f"<div>{p}</div>" for p in parts if p))
