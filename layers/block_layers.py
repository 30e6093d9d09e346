"""The layers of a block adjustment (points, ellipses, photos, residuals): their fields and
their columns and geometries from an engine result, written by blockadjustment and
updateadjustment and kept in step by the Observations panel."""
import numpy as np

from ..engine.files.output import (camera_rows, control_rows, ellipse_rings, geodetic_rows, photo_rows, point_rows,
                                   residual_rows, residual_vectors)
from ..engine.problem.keys import control_keys_of, geodetic_keys_of
from .geometry import GeometryArray

POINT_SPEC = [("point_id", "str"), ("kind", "str"), ("X", "float"), ("Y", "float"), ("Z", "float"),
              ("sx", "float"), ("sy", "float"), ("sz", "float"), ("ellipse_a", "float"),
              ("ellipse_b", "float"), ("ellipse_azimuth", "float"), ("n_rays", "int"),
              ("dX", "float"), ("dY", "float"), ("dZ", "float")]
ELLIPSE_SPEC = [("point_id", "str"), ("kind", "str"), ("confidence", "float"), ("scale", "float"),
                ("a", "float"), ("b", "float"), ("azimuth", "float")]
PHOTO_SPEC = [("photo_id", "str"), ("camera_id", "str"), ("X", "float"), ("Y", "float"),
              ("Z", "float"), ("omega", "float"), ("phi", "float"), ("kappa", "float"),
              ("sX", "float"), ("sY", "float"), ("sZ", "float"), ("s_omega", "float"),
              ("s_phi", "float"), ("s_kappa", "float"), ("n_points", "int"),
              ("gnss_vE", "float"), ("gnss_vN", "float"), ("gnss_vU", "float"),
              ("imu_v_omega", "float"), ("imu_v_phi", "float"), ("imu_v_kappa", "float")]
RESIDUAL_SPEC = [("key", "str"), ("type", "str"), ("photo_id", "str"), ("point_id", "str"),
                 ("vx", "float"), ("vy", "float"), ("vE", "float"), ("vN", "float"),
                 ("vU", "float"), ("obs_id", "str"), ("kind", "str"), ("station", "str"),
                 ("target", "str"), ("residual", "float"), ("unit", "str"), ("active", "bool"),
                 ("redundancy", "float"), ("w", "float"), ("tau", "float"), ("mdb", "float"),
                 ("test_2d", "float"), ("external", "float"), ("flag", "str"), ("reason", "str")]
STAT_FIELDS = ("redundancy", "w", "tau", "mdb", "test_2d", "external", "flag", "reason")
RELATIVE_SPEC = [("point_a", "str"), ("point_b", "str"), ("relation", "str"), ("distance", "float"), ("a", "float"),
                 ("b", "float"), ("azimuth", "float"), ("s_distance", "float"), ("s_azimuth", "float"),
                 ("confidence", "float"), ("scale", "float")]
CROSS_SPEC = [("point_id", "str"), ("kind", "str"), ("dE", "float"), ("dN", "float"), ("dU", "float"),
              ("sE", "float"), ("sN", "float"), ("sU", "float"), ("max_ratio", "float"), ("status", "str")]
CAMERA_SPEC = [("camera_id", "str"), ("parameter", "str"), ("unit", "str"), ("value", "float"),
               ("given", "float"), ("sd", "float"), ("estimated", "bool"), ("prior_sigma", "float"),
               ("t", "float"), ("p_value", "float"), ("significant", "bool"),
               ("max_correlation", "float"), ("correlated_with", "str")]
SPECS = {"points": POINT_SPEC, "ellipses": ELLIPSE_SPEC, "photos": PHOTO_SPEC, "residuals": RESIDUAL_SPEC}
STATE_FILTER = "SeqAdjust state (*.seqstate)"


def block_output_columns(problem, result, confidence, scale, stats=None, residual_scale=0.0, points=None):
    """{role: (columns in the role's field order, a layers.geometry.GeometryArray)} for "points",
    "ellipses", "photos", "residuals", and the PointRows/PhotoRows/ControlRows, residual line
    segments and their enlargement the report uses. Points that take no part in the
    adjustment (too few active observations) have no point and no ellipse; their measurements
    stay among the residuals. ``points``: the point_rows of the result, when the caller has them."""
    points = point_rows(problem, result) if points is None else points
    photos = photo_rows(problem, result)
    controls = control_rows(problem, result)
    live = np.flatnonzero(np.isfinite(result.point_cov).all(axis=(1, 2))
                          & np.isfinite(result.state.points).all(axis=1))
    sub = points.subset(live)
    rings = ellipse_rings(sub, confidence, scale)
    m = len(live)
    segments, r_scale = residual_vectors(problem, result, residual_scale, points)
    content = {
        "points": ([sub.ids, sub.kind, *sub.xyz.T, *sub.sigma.T, *sub.ellipse.T, sub.n_rays,
                    *sub.check_diff.T], GeometryArray("pointz", sub.xyz)),
        "ellipses": ([sub.ids, sub.kind, np.full(m, confidence), np.full(m, scale), *sub.ellipse.T],
                     GeometryArray("polygon", rings)),
        "photos": ([photos.ids, photos.camera, *photos.xyz.T, *photos.angles.T, *photos.sigma.T,
                    photos.n_points, *photos.gnss_v.T, *photos.imu_v.T], GeometryArray("pointz", photos.xyz)),
        "residuals": (residual_columns(problem, result, residual_rows(problem, result), controls, stats),
                      GeometryArray("line", segments)),
    }
    return content, (points, photos, controls, segments, r_scale)


def camera_columns(problem, result, alpha):
    """The columns of the cameras table (CAMERA_SPEC order): every parameter of every camera."""
    from dataclasses import fields
    rows = camera_rows(problem, result, alpha)
    return [getattr(rows, f.name) for f in fields(rows)]


def photo_observation_rows(problem, result):
    """The residual layer's rows of the photos' observations, GNSS then IMU: key, type, photo
    id, v (GNSS: vE, vN, vU in m; IMU: NaN, its components being angles), residual (GNSS: the
    largest |v| in m; IMU: the largest |v| in deg, signed), unit, active."""
    from ..engine.problem.keys import photo_keys
    parts = {"key": [], "type": [], "photo_id": [], "v": [], "residual": [], "unit": [], "active": []}
    for kind, unit, to_unit in (("gnss", "m", 1.0), ("imu", "deg", 180.0 / np.pi)):
        obs = getattr(problem, kind)
        if obs is None:
            continue
        q = len(obs.photo)
        v = (-to_unit * result.photo_residual[kind] if result.photo_residual is not None
             else np.full((q, 3), np.nan))
        worst = np.take_along_axis(v, np.argmax(np.abs(np.nan_to_num(v)), axis=1)[:, None], axis=1)[:, 0]
        parts["key"].append(photo_keys(problem, kind))
        parts["type"].append(np.full(q, kind))
        parts["photo_id"].append(problem.photos.ids[obs.photo])
        parts["v"].append(v if kind == "gnss" else np.full((q, 3), np.nan))
        parts["residual"].append(worst)
        parts["unit"].append(np.full(q, unit))
        parts["active"].append(obs.active)
    empty = {"v": np.zeros((0, 3)), "residual": np.zeros(0), "active": np.zeros(0, dtype=bool)}
    return {name: np.concatenate(vals) if vals else empty.get(name, np.zeros(0, dtype=object))
            for name, vals in parts.items()}


def residual_columns(problem, result, residuals, controls, stats=None):
    """The RESIDUAL_SPEC columns: image measurements, then control, then geodetic rows;
    ``stats``: engine.quality.statistics.observation_rows for the quality fields (None: NULL)."""
    geo = geodetic_rows(problem, result)
    k, g, q = len(residuals.key), len(controls.ids), len(geo["obs_id"])
    ph = photo_observation_rows(problem, result)
    n = k + g + q + len(ph["key"])
    nan = np.full(n, np.nan)
    none = np.full(n, None, dtype=object)

    def col(image=None, control=None, geodetic=None, photo=None, fill=nan):
        out = fill.copy()
        for sl, v in ((slice(0, k), image), (slice(k, k + g), control), (slice(k + g, k + g + q), geodetic),
                      (slice(k + g + q, None), photo)):
            if v is not None:
                out[sl] = v
        return out
    return [
        col(residuals.key, control_keys_of(controls.ids), geodetic_keys_of(geo["obs_id"]), ph["key"], none),
        col(np.full(k, "image"), np.char.add("control ", controls.kind.astype(str)),
            np.full(q, "geodetic"), ph["type"], none),
        col(residuals.photo_id, None, None, ph["photo_id"], none),
        col(residuals.point_id, controls.ids, None, None, none),
        col(residuals.v[:, 0]), col(residuals.v[:, 1]),
        col(None, controls.v[:, 0], None, ph["v"][:, 0]), col(None, controls.v[:, 1], None, ph["v"][:, 1]),
        col(None, controls.v[:, 2], None, ph["v"][:, 2]),
        col(None, None, geo["obs_id"], None, none), col(None, None, geo["kind"], ph["type"], none),
        col(None, None, geo["station"], None, none), col(None, None, geo["target"], None, none),
        col(None, None, geo["residual"], ph["residual"]), col(None, None, geo["unit"], ph["unit"], none),
        col(residuals.active, controls.active, geo["active"], ph["active"], np.zeros(n, dtype=bool))] + [
        stats[f] if stats is not None else (none if f in ("flag", "reason") else nan) for f in STAT_FIELDS]
