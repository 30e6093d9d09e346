"""Global unknowns: the parameters of the cameras that are estimated (self-calibration).

Each is one column of the border of the reduced system (engine.reduced.border). Their values
travel in BlockState.theta; the cameras at a state are the problem's cameras with those values
in place (:func:`cameras_at`). Units are the cameras' own: mm for focal length and principal
point, the lens coefficients' (engine.geometry.distortion)."""
from dataclasses import dataclass

import numpy as np

from ..geometry.distortion import CAMERA_PARAMETERS


@dataclass(frozen=True)
class GlobalParameters:
    """The estimated camera parameters of a problem, in the order of BlockState.theta."""
    names: tuple            # (g,) "camera_id:parameter"
    camera: np.ndarray      # (g,) camera index
    parameter: np.ndarray   # (g,) index into CAMERA_PARAMETERS
    start: np.ndarray       # (g,) the CAMERAS table's values (also the priors' values)
    prior_sigma: np.ndarray  # (g,) a-priori standard deviation; 0: no prior (free)
    column: np.ndarray      # (c, 11) column of each camera parameter in theta, -1 when held

    @property
    def size(self):
        return len(self.names)

    def labels(self):
        """(camera index, parameter name) of each column."""
        return [(int(c), CAMERA_PARAMETERS[p]) for c, p in zip(self.camera, self.parameter)]


def global_parameters(problem):
    """The :class:`GlobalParameters` of ``problem`` (its cameras' ``calibrate`` flags), or None
    when nothing is estimated."""
    cams = problem.cameras
    if cams.calibrate is None or not cams.calibrate.any():
        return None
    cam, par = np.nonzero(cams.calibrate)
    column = np.full(cams.calibrate.shape, -1, dtype=np.int64)
    column[cam, par] = np.arange(len(cam))
    sigma = cams.prior_sigma[cam, par] if cams.prior_sigma is not None else np.zeros(len(cam))
    names = tuple(f"{cams.ids[c]}:{CAMERA_PARAMETERS[p]}" for c, p in zip(cam, par))
    return GlobalParameters(names, cam, par, cams.values()[cam, par], sigma, column)


def cameras_at(problem, theta, params=None):
    """The problem's cameras with the estimated parameters at ``theta`` (the cameras themselves
    when nothing is estimated)."""
    params = params if params is not None else global_parameters(problem)
    if params is None or not len(theta):
        return problem.cameras
    values = problem.cameras.values()
    values[params.camera, params.parameter] = theta
    return problem.cameras.with_values(values)


def prior_cost(params, theta):
    """The priors' share of v'Pv: sum ((start - theta) / sigma)^2 over the weighted parameters."""
    if params is None:
        return 0.0
    w = params.prior_sigma > 0
    return float(np.sum(((params.start[w] - theta[w]) / params.prior_sigma[w]) ** 2))


def ray_columns(jac_camera, params, ray_camera):
    """(k, 2, g) the rays' Jacobians by the global unknowns, from their (k, 2, 11) Jacobians by
    their own camera's parameters."""
    col = params.column[ray_camera]
    out = np.zeros((len(col), 2, params.size))
    k, i = np.nonzero(col >= 0)
    out[k, :, col[k, i]] = jac_camera[k, :, i]
    return out
