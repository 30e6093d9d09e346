"""Global unknowns: the parameters that many photos share, estimated with the block.

* camera parameters (self-calibration): focal length, principal point, lens coefficients
  (CAMERA_PARAMETERS; CAMERAS ``calibrate``);
* the mount of the camera on the aircraft: the GNSS lever arm (m, image axes) and the boresight
  misalignment of the IMU (rad, small rotations about the image axes) (MOUNT_PARAMETERS;
  CAMERAS ``calibrate`` words ``lever`` and ``boresight``);
* GNSS corrections per strip: a shift (east, north, up, m) and optionally a drift (the same,
  m per km along the strip) (GNSS_CORRECTIONS).

Each is one column of the border of the reduced system (engine.reduced.border), in that order.
Their values travel in BlockState.theta; the cameras, lever arms and boresights at a state are
the problem's with those values in place (:func:`cameras_at`, :func:`mounts_at`)."""
from dataclasses import dataclass

import numpy as np

from ..geometry.distortion import CAMERA_PARAMETERS

MOUNT_PARAMETERS = ("lever_x", "lever_y", "lever_z", "boresight_x", "boresight_y", "boresight_z")
# the columns of Cameras.calibrate and Cameras.prior_sigma
CALIBRATION_PARAMETERS = CAMERA_PARAMETERS + MOUNT_PARAMETERS
GNSS_CORRECTIONS = ("none", "shift", "shift_drift")
STRIP_PARAMETERS = ("shift_E", "shift_N", "shift_U", "drift_E", "drift_N", "drift_U")


@dataclass(frozen=True)
class GlobalParameters:
    """The global unknowns of a problem, in the order of BlockState.theta: the camera
    parameters (the first ``n_camera``), the mounts, the strips' GNSS corrections."""
    names: tuple            # (g,) "camera_id:parameter" or "strip:parameter"
    camera: np.ndarray      # (n_camera,) camera index of each camera-parameter column
    parameter: np.ndarray   # (n_camera,) index into CAMERA_PARAMETERS
    start: np.ndarray       # (g,) the given values (also the priors' values)
    prior_sigma: np.ndarray  # (g,) a-priori standard deviation; 0: no prior (free)
    column: np.ndarray      # (c, 67) column of each camera parameter in theta, -1 when held
    mount_column: np.ndarray   # (c, 6) column of each lever arm / boresight component, -1 when held
    strip_column: np.ndarray   # (s, 6) column of each strip's shift / drift component, -1: none
    strip_of_photo: np.ndarray  # (n,) strip index of each photo, -1: none
    strip_time: np.ndarray     # (n,) km along the photo's strip from its middle (for the drift)
    strip_names: tuple = ()

    @property
    def size(self):
        return len(self.names)

    @property
    def n_camera(self):
        return len(self.camera)

    def labels(self):
        """(camera index, parameter name) of the camera-parameter columns."""
        return [(int(c), CAMERA_PARAMETERS[p]) for c, p in zip(self.camera, self.parameter)]


def global_parameters(problem):
    """The :class:`GlobalParameters` of ``problem`` (its cameras' ``calibrate`` flags and its
    GNSS corrections), or None when nothing is estimated."""
    cams = problem.cameras
    n_c, q = len(cams.ids), len(CAMERA_PARAMETERS)
    flags = cams.calibrate if cams.calibrate is not None else np.zeros((n_c, len(CALIBRATION_PARAMETERS)), bool)
    sigma = cams.prior_sigma if cams.prior_sigma is not None else np.zeros(flags.shape)
    corrections = getattr(problem, "gnss_corrections", "none") or "none"
    if not flags.any() and corrections == "none":
        return None
    cam, par = np.nonzero(flags[:, :q])
    names = [f"{cams.ids[c]}:{CAMERA_PARAMETERS[p]}" for c, p in zip(cam, par)]
    start = [cams.values()[cam, par]]
    prior = [sigma[cam, par]]
    column = np.full((n_c, q), -1, dtype=np.int64)
    column[cam, par] = np.arange(len(cam))
    mount_column = np.full((n_c, 6), -1, dtype=np.int64)
    mc, mp = np.nonzero(flags[:, q:])
    mount_column[mc, mp] = len(names) + np.arange(len(mc))
    names += [f"{cams.ids[c]}:{MOUNT_PARAMETERS[p]}" for c, p in zip(mc, mp)]
    start.append(given_mounts(cams)[mc, mp])
    prior.append(sigma[mc, q + mp])
    strip_of, strip_names, strip_time = _strips(problem)
    per_strip = {"none": 0, "shift": 3, "shift_drift": 6}[corrections]
    strip_column = np.full((len(strip_names), 6), -1, dtype=np.int64)
    if per_strip:
        strip_column[:, :per_strip] = len(names) + np.arange(len(strip_names) * per_strip).reshape(-1, per_strip)
        names += [f"{s}:{STRIP_PARAMETERS[k]}" for s in strip_names for k in range(per_strip)]
        start.append(np.zeros(len(strip_names) * per_strip))
        prior.append(np.zeros(len(strip_names) * per_strip))
    return GlobalParameters(tuple(names), cam, par, np.concatenate(start), np.concatenate(prior), column,
                            mount_column, strip_column, strip_of, strip_time, tuple(strip_names))


def given_mounts(cams):
    """(c, 6) the cameras' given lever arms (m) and boresights (rad)."""
    out = np.zeros((len(cams.ids), 6))
    if cams.lever is not None:
        out[:, :3] = cams.lever
    if getattr(cams, "boresight", None) is not None:
        out[:, 3:] = cams.boresight
    return out


def _strips(problem):
    """(strip index per photo (-1: none), strip names, km along the strip from its middle per
    photo): the PHOTOS strip field; the distance along each strip's main axis (the first
    principal direction of its photos' approximate centres, towards its last photo in table
    order)."""
    n = len(problem.photos.ids)
    strip = problem.photos.strip
    if strip is None:
        return np.full(n, -1), [], np.zeros(n)
    names = sorted({str(s) for s in strip if str(s)})
    index = {s: i for i, s in enumerate(names)}
    of = np.array([index.get(str(s), -1) for s in strip], dtype=np.int64)
    time = np.zeros(n)
    centres = problem.photos.centre
    for i in range(len(names)):
        mine = np.flatnonzero(of == i)
        d = centres[mine] - centres[mine].mean(axis=0)
        if len(mine) > 1:
            axis = np.linalg.svd(d, full_matrices=False)[2][0]
            if axis @ (d[-1] - d[0]) < 0:           # towards the strip's last photo
                axis = -axis
            time[mine] = d @ axis / 1000.0
    return of, names, time


def cameras_at(problem, theta, params=None):
    """The problem's cameras with the estimated camera parameters at ``theta`` (the cameras
    themselves when none is estimated)."""
    params = params if params is not None else global_parameters(problem)
    if params is None or not params.n_camera or not len(theta):
        return problem.cameras
    values = problem.cameras.values()
    values[params.camera, params.parameter] = theta[:params.n_camera]
    return problem.cameras.with_values(values)


def mounts_at(problem, theta, params=None):
    """(c, 6) lever arms (m) and boresights (rad) of the cameras at ``theta``."""
    values = given_mounts(problem.cameras)
    if params is not None and len(theta):
        held = params.mount_column < 0
        values[~held] = theta[params.mount_column[~held]]
    return values


def strip_corrections(params, theta, photos):
    """(q, 3) the GNSS correction (shift + time * drift, m, level axes) at the photos ``photos``
    and the (q, 6) weights of the strip's columns (1 for the shift, the photo's time for the
    drift; 0 where none)."""
    q = len(photos)
    if params is None or not len(params.strip_names):
        return np.zeros((q, 3)), np.zeros((q, 6))
    s = params.strip_of_photo[photos]
    cols = np.where(s[:, None] >= 0, params.strip_column[np.maximum(s, 0)], -1)
    weight = np.where(cols >= 0, 1.0, 0.0)
    weight[:, 3:] *= params.strip_time[photos][:, None]
    values = np.where(cols >= 0, theta[np.maximum(cols, 0)], 0.0)
    return values[:, :3] * weight[:, :3] + values[:, 3:] * weight[:, 3:], weight


def prior_cost(params, theta):
    """The priors' share of v'Pv: sum ((start - theta) / sigma)^2 over the weighted parameters."""
    if params is None:
        return 0.0
    w = params.prior_sigma > 0
    return float(np.sum(((params.start[w] - theta[w]) / params.prior_sigma[w]) ** 2))


def ray_columns(jac_camera, params, ray_camera):
    """(k, 2, g) the rays' Jacobians by the global unknowns, from their (k, 2, 67) Jacobians by
    their own camera's parameters."""
    col = params.column[ray_camera]
    out = np.zeros((len(col), 2, params.size))
    k, i = np.nonzero(col >= 0)
    out[k, :, col[k, i]] = jac_camera[k, :, i]
    return out
