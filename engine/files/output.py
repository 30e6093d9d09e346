"""Results in user terms: input CRS coordinates, degrees, grid axes, error ellipses.

Pure numpy; the QGIS algorithms only copy these arrays into features.
Conventions: residuals v = adjusted - observed (the correction added to an observation);
check-point differences d = adjusted - given; sigmas along grid east, north and up;
ellipse azimuths in degrees clockwise from grid north, major axis, in [0, 180).
"""
from dataclasses import dataclass, fields

import numpy as np
from scipy.stats import chi2

from ..problem.model import KIND_CHECK, KIND_NAMES


def grid_rotation(gamma):
    """(n, 2, 2) level (east, north) -> grid (E, N) rotation for convergence gamma (rad):
    a vector at geodetic azimuth a has grid azimuth a - gamma."""
    c, s = np.cos(gamma), np.sin(gamma)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def grid_to_crs(frame, local):
    """(m, 2, 2): grid-axis metres (east and north along the grid) -> CRS units at each
    position, the projection's Jacobian times the level-to-grid rotation transposed; and the
    convergence (m,) it was made with."""
    jac, gamma = frame.grid_axes(local)
    return _grid_to_crs(jac, gamma), gamma


def _grid_to_crs(jac, gamma):
    """grid_to_crs from the projection's Jacobian and the convergence."""
    return jac @ np.swapaxes(grid_rotation(gamma), 1, 2)


def ellipse_axes(cov2):
    """1-sigma semi-axes a >= b and the major axis azimuth (rad, from north, in [0, pi)) of
    (n, 2, 2) covariances in (east, north): eigen-decomposition of the symmetric 2x2."""
    e = cov2[:, 0, 0]
    n = cov2[:, 1, 1]
    en = cov2[:, 0, 1]
    mean = 0.5 * (e + n)
    rad = np.sqrt(np.maximum(0.25 * (e - n) ** 2 + en ** 2, 0.0))
    a = np.sqrt(np.maximum(mean + rad, 0.0))
    b = np.sqrt(np.maximum(mean - rad, 0.0))
    # major axis direction (east, north) = eigenvector of the largest eigenvalue
    azimuth = 0.5 * np.arctan2(2 * en, n - e)   # angle from north towards east
    return a, b, np.mod(azimuth, np.pi)


def confidence_scale(confidence):
    """Factor from the 1-sigma ellipse to the ellipse at ``confidence`` (2 dof chi-square)."""
    return float(np.sqrt(chi2.ppf(confidence, 2)))


@dataclass
class PointRows:
    ids: np.ndarray
    kind: np.ndarray        # str
    xyz: np.ndarray         # (m, 3) input CRS
    sigma: np.ndarray       # (m, 3) grid east, north, up (m)
    ellipse: np.ndarray     # (m, 3) a, b (m), azimuth (deg)
    n_rays: np.ndarray
    check_diff: np.ndarray  # (m, 3), NaN where not a check point
    cov_grid: np.ndarray    # (m, 3, 3) in grid east, north, up
    to_crs: np.ndarray      # (m, 2, 2) grid metres -> CRS units at the point (grid_to_crs)

    def subset(self, index):
        """The rows ``index`` (indices or mask)."""
        return PointRows(*(getattr(self, f.name)[index] for f in fields(self)))


def precision_rows(frame, ids, kind, points, cov_level, n_obs):
    """Rows of adjusted points from block-frame positions and level-axes covariances (NaN
    rows, for points that took no part, stay NaN)."""
    with np.errstate(invalid="ignore"):
        xyz = frame.from_frame(points)
        jac, gamma = frame.grid_axes(points)
    rot = np.zeros((len(points), 3, 3))
    rot[:, :2, :2] = grid_rotation(gamma)
    rot[:, 2, 2] = 1.0
    cov = rot @ cov_level @ np.swapaxes(rot, 1, 2)
    sigma = np.sqrt(np.maximum(np.einsum("mii->mi", cov), 0.0))
    a, b, az = ellipse_axes(cov[:, :2, :2])
    return PointRows(np.asarray(ids), np.asarray(kind), xyz, sigma,
                     np.stack([a, b, np.degrees(az)], -1), np.asarray(n_obs),
                     np.full((len(points), 3), np.nan), cov, _grid_to_crs(jac, gamma))


def point_rows(problem, result):
    n_rays = np.bincount(problem.rays.point[problem.rays.active], minlength=len(problem.points.ids))
    rows = precision_rows(problem.frame, problem.points.ids,
                          np.array([KIND_NAMES[k] for k in problem.points.kind]),
                          result.state.points, result.point_cov, n_rays)
    ctrl = problem.control
    # check points, and control points switched off (they then act as check points)
    is_check = (ctrl.kind == KIND_CHECK) | ~ctrl.active
    if is_check.any():
        p = ctrl.point[is_check]
        rows.check_diff[p] = problem.frame.ground_differences(rows.xyz[p], ctrl.input_xyz[is_check])
    return rows


def ellipse_rings(rows, confidence, scale, vertices=32):
    """Closed rings (m, vertices + 1, 2) in CRS coordinates: the confidence ellipse of every
    point of ``rows`` (PointRows), enlarged ``scale`` times, drawn in the point's level frame and mapped to the CRS
    through the projection's Jacobian at the point (exact to the second-order term d^2 / R,
    under a millimetre for ellipses drawn tens of metres wide). 32 sides by default: the
    polygon departs from the ellipse by at most 1 - cos(pi / 32), half a percent of the semi-axis
    (a quarter pixel on an ellipse drawn 100 pixels wide), at two thirds of the bytes of 48."""
    k = confidence_scale(confidence) * scale
    t = np.linspace(0, 2 * np.pi, vertices + 1)
    a, b, az = rows.ellipse[:, 0], rows.ellipse[:, 1], np.radians(rows.ellipse[:, 2])
    # axes directions in grid (E, N): major at azimuth az, minor at az + 90 deg
    major = np.stack([np.sin(az), np.cos(az)], -1)
    minor = np.stack([np.cos(az), -np.sin(az)], -1)
    # the vertex at t: centre + J (k a cos t major + k b sin t minor), the CRS images of the
    # semi-axes (J the grid-to-CRS Jacobian) formed once per point
    axis_a = k * a[:, None] * np.matmul(rows.to_crs, major[:, :, None])[:, :, 0]      # (m, 2)
    axis_b = k * b[:, None] * np.matmul(rows.to_crs, minor[:, :, None])[:, :, 0]
    rings = np.multiply.outer(axis_a, np.cos(t))                  # (m, 2, v): t the fast axis
    rings += np.multiply.outer(axis_b, np.sin(t))
    rings += rows.xyz[:, :2, None]
    return np.ascontiguousarray(rings.transpose(0, 2, 1))


ELLIPSE_SHARE = 0.5     # the median drawn ellipse's major axis, as a share of the point spacing
RESIDUAL_SHARE = 0.3    # the median drawn image residual, as a share of the point spacing


def point_spacing(points):
    """The median horizontal distance (m) from a point to its nearest neighbour: positions
    (m, 3) in the block frame (metres along its level axes), NaN rows left out, points at the
    same place counted once (scipy.spatial.cKDTree). NaN with fewer than two points."""
    from scipy.spatial import cKDTree
    xy = np.asarray(points, dtype=float)[:, :2]
    xy = np.unique(xy[np.isfinite(xy).all(axis=1)], axis=0)
    if len(xy) < 2:
        return float("nan")
    dist, _ = cKDTree(xy).query(xy, k=2)
    return float(np.median(dist[:, 1]))


def round_down_125(raw):
    """The largest of 1, 2, 5 times a power of ten not above ``raw`` (> 0), at least 1: an
    enlargement that reads as a round number and never draws more than asked."""
    if not raw >= 1.0:
        return 1.0
    e = 10.0 ** np.floor(np.log10(raw))
    return float(max(m * e for m in (1, 2, 5) if m * e <= raw * (1 + 1e-12)))


def automatic_ellipse_scale(points, rows, confidence):
    """The enlargement at which the median confidence ellipse (at ``confidence``) is drawn with a
    major axis of at most ELLIPSE_SHARE of the median nearest-neighbour spacing of ``points``
    (block frame, :func:`point_spacing`), rounded down to 1, 2 or 5 times a power of ten (at
    least 1): neighbouring ellipses then rarely touch at any block size, where one scaled from
    the block's extent covered dense blocks with a solid mass. 1 when no ellipse has a size."""
    a = rows.ellipse[:, 0]
    a = a[np.isfinite(a) & (a > 0)]
    spacing = point_spacing(points)
    if not len(a) or not spacing > 0:
        return 1.0
    major = 2.0 * confidence_scale(confidence) * float(np.median(a))
    return round_down_125(ELLIPSE_SHARE * spacing / major)


@dataclass
class PhotoRows:
    ids: np.ndarray
    camera: np.ndarray
    xyz: np.ndarray        # (n, 3) input CRS
    angles: np.ndarray     # (n, 3) deg
    sigma: np.ndarray      # (n, 6): sX, sY, sZ (m, level axes), s_omega, s_phi, s_kappa (deg)
    n_points: np.ndarray
    gnss_v: np.ndarray = None   # (n, 3) m east, north, up: adjusted - observed antenna (NaN: none)
    imu_v: np.ndarray = None    # (n, 3) deg omega, phi, kappa: adjusted - observed attitude (NaN: none)


def photo_rows(problem, result):
    xyz = problem.frame.from_frame(result.state.centres)
    sd = np.sqrt(np.maximum(np.einsum("nii->ni", result.photo_cov), 0.0))
    sd[:, 3:] = np.degrees(sd[:, 3:])
    kappa = np.degrees((result.state.angles + np.pi) % (2 * np.pi) - np.pi)
    ang = np.degrees(result.state.angles)
    ang[:, 2] = kappa[:, 2]
    n_points = np.bincount(problem.rays.photo[problem.rays.active], minlength=len(xyz))
    v = {}
    for kind, unit in (("gnss", 1.0), ("imu", 180.0 / np.pi)):
        v[kind] = np.full((len(xyz), 3), np.nan)
        obs = getattr(problem, kind)
        if obs is not None and result.photo_residual is not None:
            v[kind][obs.photo] = -unit * result.photo_residual[kind]
    return PhotoRows(problem.photos.ids, problem.cameras.ids[problem.photos.camera], xyz, ang, sd,
                     n_points, v["gnss"], v["imu"])


@dataclass
class ResidualRows:
    key: np.ndarray
    photo_id: np.ndarray
    point_id: np.ndarray
    v: np.ndarray          # (k, 2) mm, adjusted - observed
    active: np.ndarray
    row: np.ndarray


def residual_rows(problem, result):
    from ..problem.keys import ray_keys
    rays = problem.rays
    photo = problem.photos.ids[rays.photo]
    point = problem.points.ids[rays.point]
    return ResidualRows(ray_keys(problem), photo, point, -result.ray_residual, rays.active, rays.row)


@dataclass
class ControlRows:
    ids: np.ndarray
    kind: np.ndarray
    v: np.ndarray          # (g, 3) adjusted - given, level east/north/up (m); NaN for check
    active: np.ndarray


def control_rows(problem, result):
    ctrl = problem.control
    v = -result.control_residual.copy()
    v[ctrl.kind == KIND_CHECK] = np.nan
    return ControlRows(problem.points.ids[ctrl.point], np.array([KIND_NAMES[k] for k in ctrl.kind]),
                       v, ctrl.active)


def check_statistics(rows):
    """RMSE and mean of check point differences per coordinate, and their count."""
    d = rows.check_diff[~np.isnan(rows.check_diff).any(axis=1)]
    if not len(d):
        return None
    return {"n": len(d), "rmse": np.sqrt((d ** 2).mean(axis=0)), "mean": d.mean(axis=0),
            "max": np.abs(d).max(axis=0)}


def geodetic_rows(problem, result):
    """Residuals v = adjusted - observed of the geodetic observations, in their own units."""
    g = problem.geodetic
    if g is None:
        empty = np.zeros(0)
        return {"obs_id": empty.astype(str), "kind": empty.astype(str), "station": empty.astype(str),
                "target": empty.astype(str), "residual": empty, "unit": empty.astype(str),
                "active": empty.astype(bool)}
    from ..geometry.geodetic import ANGULAR, KINDS
    from ..problem.geodetic_tables import from_radians
    v = -result.geodetic_residual
    angular = np.isin(g.kind, ANGULAR)
    ids = problem.points.ids
    return {"obs_id": g.ids, "kind": np.array([KINDS[k] for k in g.kind]), "station": ids[g.station],
            "target": ids[g.target], "residual": np.where(angular, from_radians(v, problem.geodetic_units), v),
            "unit": problem.geodetic_units, "active": g.active}


def residual_vectors(problem, result, scale=0.0, points=None):
    """Start and end (rows, 2, 2) in CRS coordinates of a line per residual row, and the
    enlargement used: image measurements from the adjusted point along the ground image of the
    residual, v_ground = M' (vx, vy, 0) |depth| / c (M the photo's rotation, depth the point's
    distance along the camera axis), enlarged ``scale`` times; control from the given point
    along (vE, vN); geodetic observations from station to target (not enlarged); GNSS from the
    observed antenna along (vE, vN), enlarged; IMU none (NaN). ``scale`` 0: the median image
    vector of the active measurements is drawn RESIDUAL_SHARE of the median nearest-neighbour
    spacing of the points long at most (rounded down to 1, 2, 5 x 10^k, at least 1).
    ``points``: the result's point_rows (positions and grid axes of every point), when at hand."""
    from ..geometry.rotation import rotation_matrix
    fr = problem.frame
    rays, ctrl, geo = problem.rays, problem.control, problem.geodetic
    st = result.state
    m_tot = rotation_matrix(st.angles) @ fr.level_rotations(st.centres)        # object -> image
    j, p = rays.photo, rays.point
    d = np.einsum("kij,kj->ki", m_tot[j], st.points[p] - st.centres[j])
    focal = problem.cameras.focal[problem.photos.camera[j]]
    v_img = np.zeros((len(j), 3))
    v_img[:, :2] = -result.ray_residual                                        # adjusted - observed
    # mm in the image x (depth in m / principal distance in mm) = metres on the ground
    ground = np.einsum("kji,kj->ki", m_tot[j], v_img) * (np.abs(d[:, 2]) / focal)[:, None]
    # the frame's conversions once per point (pyproj's transforms are most of the time), then per ray
    with np.errstate(invalid="ignore"):
        if points is None:
            points = point_rows(problem, result)
        xy_points, to_crs_points = points.xyz[:, :2], points.to_crs
        level = fr.level_rotations(st.points)
    start = xy_points[p]
    en = np.einsum("kij,kj->ki", level[p], ground)[:, :2]                       # east, north (m)
    if scale <= 0:
        length = np.linalg.norm(en[rays.active], axis=1) if len(en) else np.zeros(0)
        length = length[np.isfinite(length) & (length > 0)]
        spacing = point_spacing(st.points)
        scale = (round_down_125(RESIDUAL_SHARE * spacing / float(np.median(length)))
                 if len(length) and spacing > 0 else 1.0)
    # points that took no part: NaN lines
    image = np.stack([start, start + np.einsum("kij,kj->ki", to_crs_points[p], en * scale)], axis=1)
    c_start = ctrl.input_xyz[:, :2]
    cv = -result.control_residual[:, :2] * ctrl.components()[:, :2]    # constrained components only
    c_crs, _ = grid_to_crs(fr, ctrl.xyz)
    control = np.stack([c_start, c_start + np.einsum("kij,kj->ki", c_crs, cv * scale)], axis=1)
    parts = [image, control]
    if geo is not None:
        parts.append(np.stack([xy_points[geo.station], xy_points[geo.target]], axis=1))
    if problem.gnss is not None:     # from the observed antenna along (vE, vN), enlarged as control
        g = problem.gnss
        gv = (-result.photo_residual["gnss"][:, :2] if result.photo_residual is not None
              else np.zeros((len(g.photo), 2)))
        g_crs, _ = grid_to_crs(fr, g.value)
        start_g = g.input_value[:, :2]
        parts.append(np.stack([start_g, start_g + np.einsum("kij,kj->ki", g_crs, gv * scale)], axis=1))
    if problem.imu is not None:      # attitudes have no line on the map
        parts.append(np.full((len(problem.imu.photo), 2, 2), np.nan))
    return np.concatenate(parts), scale


@dataclass
class CameraRows:
    """Every parameter of every camera (CAMERA_PARAMETERS order within a camera), as adjusted."""
    camera_id: np.ndarray
    parameter: np.ndarray
    unit: np.ndarray
    value: np.ndarray          # adjusted (estimated) or as given (held)
    given: np.ndarray          # the CAMERAS table's value
    sd: np.ndarray             # NaN where held
    estimated: np.ndarray      # bool
    prior_sigma: np.ndarray    # NaN: held or free
    t: np.ndarray              # test statistic (see camera_rows)
    p_value: np.ndarray
    significant: np.ndarray    # bool (False where held)
    max_correlation: np.ndarray   # largest |correlation| with another parameter of the block
    correlated_with: np.ndarray   # that parameter ("camera:parameter")


CAMERA_ALPHA = 0.05       # significance level of the camera parameters' t-tests
PARAMETER_UNITS = {"focal": "mm", "x0": "mm", "y0": "mm", "k1": "mm^-2", "k2": "mm^-4", "k3": "mm^-6",
                   "p1": "mm^-1", "p2": "mm^-1", "b1": "", "b2": "", "as": "",
                   "lever_x": "m", "lever_y": "m", "lever_z": "m",
                   "boresight_x": "deg", "boresight_y": "deg", "boresight_z": "deg",
                   **{f"e{i}": u for i, u in zip(range(1, 13), ["", ""] + ["mm^-1"] * 4 + ["mm^-2"] * 4
                                                                 + ["mm^-3"] * 2)},
                   **{f"g{i}": "mm" for i in range(1, 45)}}
OPENCV_UNITS = {"k1": "", "k2": "", "k3": "", "p1": "", "p2": "", "b1": "mm", "b2": "mm"}


def camera_correlations(result):
    """(g, g) correlation matrix of the estimated camera parameters (empty without)."""
    if result.theta_cov is None:
        return np.zeros((0, 0))
    sd = np.sqrt(np.maximum(np.diag(result.theta_cov), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        return result.theta_cov / np.outer(sd, sd)


def camera_rows(problem, result, alpha=0.05):
    """:class:`CameraRows`: every parameter of every camera (CALIBRATION_PARAMETERS order:
    the camera's, then its lever arm in m and boresight in degrees). The significance test of
    an estimated parameter is Student's t with the adjustment's degrees of freedom, two-sided
    at ``alpha``: t = value / sd for the lens coefficients and the boresight (is the parameter
    needed at all?), t = (value - given) / sd for the focal length, the principal point and the
    lever arm (did the block change them?)."""
    from scipy.stats import t as student
    from ..geometry.distortion import CAMERA_PARAMETERS, EBNER, GRUEN, OPENCV
    from ..problem.calibration import CALIBRATION_PARAMETERS, given_mounts, cameras_at, mounts_at
    cams, params = problem.cameras, result.params
    theta = result.state.theta
    given = np.column_stack([cams.values(), given_mounts(cams)])
    now = np.column_stack([cameras_at(problem, theta, params).values(), mounts_at(problem, theta, params)])
    c, q = given.shape
    column = np.full((c, q), -1, dtype=np.int64)
    if params is not None:
        column[:, :len(CAMERA_PARAMETERS)] = params.column
        column[:, len(CAMERA_PARAMETERS):] = params.mount_column
    estimated = (column >= 0) & (result.theta_cov is not None)
    sd = np.full((c, q), np.nan)
    prior = np.full((c, q), np.nan)
    max_corr = np.full((c, q), np.nan)
    with_ = np.full((c, q), "", dtype=object)
    if estimated.any():
        cols = column[estimated]
        sd[estimated] = np.sqrt(np.maximum(np.diag(result.theta_cov), 0.0))[cols]
        prior[estimated] = np.where(params.prior_sigma[cols] > 0, params.prior_sigma[cols], np.nan)
        corr = np.abs(camera_correlations(result))
        np.fill_diagonal(corr, -1.0)
        if params.size > 1:
            best = np.argmax(corr, axis=1)
            max_corr[estimated] = corr[cols, best[cols]]
            with_[estimated] = np.array(params.names, dtype=object)[best[cols]]
    names = np.array([CALIBRATION_PARAMETERS] * c, dtype=object)
    against_given = np.isin(names, ("focal", "x0", "y0", "lever_x", "lever_y", "lever_z"))
    reference = np.where(against_given, given, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(estimated, (now - reference) / sd, np.nan)
    dof = max(int(result.dof), 1)
    p_value = np.where(estimated, 2.0 * student.sf(np.abs(np.nan_to_num(t)), dof), np.nan)
    significant = estimated & (p_value < alpha)
    opencv = cams.model == OPENCV if cams.model is not None else np.zeros(c, dtype=bool)
    unit = np.array([[OPENCV_UNITS.get(n, PARAMETER_UNITS[n]) if opencv[i] else PARAMETER_UNITS[n]
                      for n in CALIBRATION_PARAMETERS] for i in range(c)], dtype=object)
    deg = np.char.startswith(names.astype(str), "boresight")
    for a in (now, given, sd, prior):        # the boresight in degrees
        a[deg] = np.degrees(a[deg])
    ids = np.repeat(np.asarray(cams.ids, dtype=object), q).reshape(c, q)
    # Ebner's and Grün's rows only for the cameras that use them (ap_model ebner12, gruen44:
    # a given or estimated parameter of the set)
    keep = np.ones((c, q), dtype=bool)
    for names_of_set in (EBNER, GRUEN):
        in_set = np.isin(names, names_of_set)
        used = ((given != 0) & in_set).any(axis=1) | (estimated & in_set).any(axis=1)
        keep &= ~(in_set & ~used[:, None])
    return CameraRows(*(a[keep] for a in (ids, names, unit, now, given, sd, estimated, prior, t, p_value,
                                          significant, max_corr, with_)))


def strip_correction_rows(result):
    """[(strip, parameter, value, sd)] of the estimated GNSS corrections per strip (m; drift in
    m per km along the strip)."""
    from ..problem.calibration import STRIP_PARAMETERS
    params = result.params
    if params is None or result.theta_cov is None:
        return []
    sd = np.sqrt(np.maximum(np.diag(result.theta_cov), 0.0))
    return [(name, STRIP_PARAMETERS[k], float(result.state.theta[col]), float(sd[col]))
            for name, cols in zip(params.strip_names, params.strip_column)
            for k, col in enumerate(cols) if col >= 0]
