"""The observation kinds of a block adjustment, each with its weighting and its linearization
(residual and Jacobians at a state) apart, as a factor and its noise model are in GTSAM:

    kind            residual l = observed - predicted      Jacobians                       weighting
    image           xy - collinearity(photo, point) (k, 2)  B (k, 2, 6), C (k, 2, 3)        1/sigma^2 per coordinate
                    with lens distortion (geometry/distortion.py): Brown corrects xy, OpenCV
                    distorts the projection (B, C times its 2x2 Jacobian); E (k, 2, 67) by the
                    camera parameters when some are estimated (self-calibration)
    control         R_p (X_control - X_p)          (g, 3)   identity (the point's level     1/sigma^2 per component;
                                                            axes)                            sigma 0: held fixed
    geodetic        value - predict(kind)          (k_g,)   sparse A (points, set           whitening W (1/sigma;
                                                            orientations)                    L^-1 of correlated groups)
    gnss            R (G - X0) - m' e - d          (q, 3)   (q, 3, 6) by the photo;         1/sigma^2 east, north, up
                                                            by lever arm e, strip shift d
    imu             wrap(imu - angles - T^-1 b)    (q, 3)   identity on the angles;         1/sigma^2 per angle
                                                            T^-1 by the boresight b

The equations themselves are in engine.geometry (collinearity.py, geodetic.py); the normal
equations (engine.linearize.normals) and the sequential engine take residuals, Jacobians and
weights only from here. A new kind (camera parameters, GNSS/IMU per photo) is one more class
with the same two methods.
"""
import numpy as np

from ..geometry.collinearity import linearize_rays
from ..geometry.distortion import (BROWN, OPENCV, brown_parameter_jacobian, distortion_free, opencv_distort,
                                   opencv_parameter_jacobian, rows_of)
from ..geometry.rotation import angle_rates
from ..problem.calibration import cameras_at, mounts_at, strip_corrections
from ..geometry.geodetic import wrap
from ..geometry.rotation import rotation_and_derivatives, rotation_and_rates
from .geodetic_block import linearize_geodetic, whitening


class ImageMeasurements:
    """Image coordinates of points in photos (the rays)."""

    @staticmethod
    def weights(problem):
        """(k, 2) 1/sigma^2 of the active rays, 0 for those switched off."""
        rays = problem.rays
        return np.where(rays.active[:, None], 1.0 / rays.sigma ** 2, 0.0)

    @staticmethod
    def linearize(problem, state, photo_level, point_level, frame, params=None):
        """(predicted (k, 2), residual (k, 2), B (k, 2, 6), C (k, 2, 3), E (k, 2, 67) or None) at
        ``state``, the corrections in the level axes at each centre and point; E, the Jacobian
        by the ray's camera parameters (CAMERA_PARAMETERS order), when ``params``
        (engine.problem.calibration.GlobalParameters) estimates some."""
        rays = problem.rays
        cams = cameras_at(problem, state.theta, params)
        m, angle_t = rotation_and_rates(state.angles)
        photo_cam = problem.photos.camera
        rates = frame.frame_turn_rates(state.centres)                  # (n, 2, 3), level axes
        # in the block frame: W_c = R_j' w_c
        turn = np.einsum("nji,ncj->nci", photo_level, rates) if rates.any() else None
        predicted, jac_photo, jac_point = linearize_rays(
            rays.photo, rays.point, m, angle_t, state.centres, state.points, cams.focal[photo_cam],
            cams.x0[photo_cam], cams.y0[photo_cam], photo_level, point_level, turn)
        if params is None and not cams.distorts():
            return predicted, rays.xy - predicted, jac_photo, jac_point, None
        cam = photo_cam[rays.photo]
        columns = None if params is None else (params.column >= 0).any(axis=0)
        return ImageMeasurements._with_distortion(cams, cam, rays.xy, predicted, jac_photo, jac_point,
                                                  columns)

    @staticmethod
    def _with_distortion(cams, cam, xy, predicted, jac_photo, jac_point, columns):
        """Brown (a correction of the measurement): residual = corrected measurement - pinhole
        projection, Jacobians unchanged. OpenCV (forward): predicted = distort(projection),
        the Jacobians multiplied by the distortion's 2x2 Jacobian (engine.geometry.distortion).
        With ``columns`` (a (67,) mask of the camera parameters estimated in some camera) also
        E by the camera parameters (brown_parameter_jacobian, opencv_parameter_jacobian), those
        columns only (the others 0)."""
        calibrating = columns is not None
        k = len(cam)
        per_camera = cams.values()
        # one camera: its values broadcast to the rays (views), not copied per ray
        values = np.broadcast_to(per_camera[0], (k, per_camera.shape[1])) if len(per_camera) == 1 else per_camera[cam]
        model = cams.model[cam] if cams.model is not None else np.full(k, BROWN)
        focal, x0, y0, coeff = values[:, 0], values[:, 1], values[:, 2], values[:, 3:]
        compared = xy.copy()
        E = np.zeros((k, 2, values.shape[1])) if calibrating and not (model == BROWN).all() else None
        base = cams.ebner_base(cam)
        if (model == BROWN).any():
            b = rows_of(model == BROWN)
            bb = None if base is None else base[b]
            compared[b] = distortion_free(xy[b], model[b], focal[b], x0[b], y0[b], coeff[b], base=bb)
            if calibrating and isinstance(b, slice):      # every ray: E is its result
                E = brown_parameter_jacobian(xy, focal, x0, y0, coeff, predicted, bb, columns)
            elif calibrating:
                E[b] = brown_parameter_jacobian(xy[b], focal[b], x0[b], y0[b], coeff[b], predicted[b], bb,
                                                columns)
        o = model == OPENCV
        if o.any():
            predicted, jac_photo, jac_point = predicted.copy(), jac_photo.copy(), jac_point.copy()
            xb, yb = predicted[o, 0] - x0[o], predicted[o, 1] - y0[o]
            xd, yd, jac = opencv_distort(xb, yb, focal[o], coeff[o])
            if calibrating:
                E[o] = opencv_parameter_jacobian(xb, yb, focal[o], coeff[o])
            predicted[o] = np.stack([xd + x0[o], yd + y0[o]], axis=-1)
            jac_photo[o] = jac @ jac_photo[o]
            jac_point[o] = jac @ jac_point[o]
        return predicted, compared - predicted, jac_photo, jac_point, E


class ControlPoints:
    """Given coordinates of points, as priors on the points' own level-frame components."""

    @staticmethod
    def weights(problem, rows=None):
        """(weight (g, 3), fixed (g, 3)) of the control rows (all, or ``rows``): 1/sigma^2 on the
        components an active row constrains with sigma > 0, and the components it holds fixed
        (sigma <= 0); zero and False elsewhere."""
        control = problem.control
        comp = control.components(rows)
        sigma = control.sigma if rows is None else control.sigma[rows]
        weighted = comp & (sigma > 0)
        weight = np.zeros(comp.shape)
        weight[weighted] = 1.0 / sigma[weighted] ** 2
        return weight, comp & (sigma <= 0)

    @staticmethod
    def linearize(problem, state, point_level):
        """Residuals (g, 3) in the level axes at each point; the Jacobian is the identity."""
        ctrl = problem.control
        return np.einsum("gij,gj->gi", point_level[ctrl.point], ctrl.xyz - state.points[ctrl.point])


class GeodeticObservations:
    """Distances, directions, angles, zenith angles, azimuths, height differences, coordinates
    and vectors between points (engine.geometry.geodetic, engine.linearize.geodetic_block)."""

    @staticmethod
    def weights(problem):
        """Sparse W (k x k) with W C W' = I over the active observations: whitened rows carry
        unit weights."""
        return whitening(problem.geodetic)

    @staticmethod
    def linearize(problem, state, point_level):
        """(residual (k,), A (k x (3m + sets)) sparse) at ``state``."""
        return linearize_geodetic(problem.geodetic, state.points, state.orient, problem.frame, point_level)


class GnssAntennas:
    """GNSS antenna positions per photo: antenna = X0 + M' e + d, with M = m(omega, phi, kappa) R
    the object-to-image rotation (R: block -> level frame at the centre), e the camera's lever
    arm in the image-space axes and d the GNSS correction of the photo's strip (shift + t drift,
    t the photo's km along its strip; engine.problem.calibration), in the level axes at the
    centre. Residual in those axes:
        l = R (G - X0) - m' e - d,   d(predicted)/d(centre correction) = I,
        d(predicted)/d(angle a) = (dm/da)' e,   d/d e = m',   d/d shift = I,   d/d drift = t I;
    the level frame's turn over the lever arm (about 1.6e-7 rad per metre moved) is left out of
    the Jacobian (a relative error of that size in it, none in the residual)."""

    @staticmethod
    def weights(problem):
        """(q, 3) 1/sigma^2 of the active rows (east, north, up), 0 for those switched off."""
        return _row_weights(problem.gnss)

    @staticmethod
    def linearize(problem, state, photo_level, params=None):
        """(residual (q, 3), Jacobian (q, 3, 6) by the photo's corrections dE dN dU d omega
        d phi d kappa, Jacobian (q, 3, g) by the global unknowns or None) at ``state``."""
        g = problem.gnss
        j = g.photo
        m, dm = rotation_and_derivatives(state.angles[j])
        cam = problem.photos.camera[j]
        lever = mounts_at(problem, state.theta, params)[cam, :3]
        shift, strip_weight = strip_corrections(params, state.theta, j)
        offset = np.einsum("kji,kj->ki", m, lever)                            # m' e
        residual = np.einsum("kij,kj->ki", photo_level[j], g.value - state.centres[j]) - offset - shift
        jac = np.zeros((len(j), 3, 6))
        jac[:, :, :3] = np.eye(3)
        for a in range(3):
            jac[:, :, 3 + a] = np.einsum("kji,kj->ki", dm[a], lever)
        if params is None:
            return residual, jac, None
        jt = np.zeros((len(j), 3, params.size))
        for i in range(3):                       # lever arm component i: column i of m'
            col = params.mount_column[cam, i]
            k = np.flatnonzero(col >= 0)
            jt[k, :, col[k]] = m[k, i, :]
        s = params.strip_of_photo[j]
        for c in range(6):                       # shift E N U, drift E N U
            col = np.where(s >= 0, params.strip_column[np.maximum(s, 0), c], -1)
            k = np.flatnonzero(col >= 0)
            jt[k, c % 3, col[k]] = strip_weight[k, c]
        return residual, jac, jt


class ImuAttitudes:
    """IMU attitudes per photo as direct observations of omega, phi, kappa, with the camera's
    boresight b (IMU -> camera, small rotations about the image axes: M_camera = (I + [b]x)
    M_imu to first order, so M_imu = (I - [b]x) M_camera) turned into angles by T^-1, T the map
    from angle changes to rotations about the image axes (dM = -[T da]x M,
    engine.geometry.rotation.angle_rates):
        l = wrap(imu - angles - T^-1 b),   d(predicted)/d(angles) = I,   d/d b = T^-1
    (first order in b: boresights are below a degree; the term of order b in d/d angles is left
    out)."""

    @staticmethod
    def weights(problem):
        """(q, 3) 1/sigma^2 of the active rows, 0 for those switched off."""
        return _row_weights(problem.imu)

    @staticmethod
    def linearize(problem, state, photo_level, params=None):
        """(residual (q, 3) rad, Jacobian (q, 3, 6), Jacobian (q, 3, g) by the global unknowns or
        None) at ``state``."""
        g = problem.imu
        j = g.photo
        cam = problem.photos.camera[j]
        b = mounts_at(problem, state.theta, params)[cam, 3:]
        t_inv = None
        if np.any(b) or (params is not None and (params.mount_column[:, 3:] >= 0).any()):
            t_inv = np.linalg.inv(angle_rates(state.angles[j]))
        correction = np.einsum("kij,kj->ki", t_inv, b) if t_inv is not None else 0.0
        residual = wrap(g.value - state.angles[j] - correction)
        jac = np.zeros((len(j), 3, 6))
        jac[:, :, 3:] = np.eye(3)
        if params is None:
            return residual, jac, None
        jt = np.zeros((len(j), 3, params.size))
        for i in range(3 if t_inv is not None else 0):
            col = params.mount_column[cam, 3 + i]
            k = np.flatnonzero(col >= 0)
            jt[k, :, col[k]] = t_inv[k, :, i]
        return residual, jac, jt


PHOTO_KINDS = {"gnss": GnssAntennas, "imu": ImuAttitudes}


def _row_weights(obs):
    """(q, 3) 1/sigma^2 of the active rows of PhotoObservations, 0 for those switched off."""
    return np.where(obs.active[:, None], 1.0 / obs.sigma ** 2, 0.0)


def weights(problem):
    """Ray weights (k, 2), control weights (g, 3) and the fixed components (m, 3) per point."""
    ctrl = problem.control
    ctrl_w, fix_rows = ControlPoints.weights(problem)
    fixed = np.zeros((len(problem.points.ids), 3), dtype=bool)
    fixed[ctrl.point[fix_rows.any(axis=1)]] |= fix_rows[fix_rows.any(axis=1)]
    return ImageMeasurements.weights(problem), ctrl_w, fixed
