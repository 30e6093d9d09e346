"""The approximations the adjustment starts from: photos as given, points from control where
given, otherwise by forward intersection (a control point on one ray at its height), survey
points from the geodetic observations, direction-set orientations as circular means; fixed
control components put exactly on their values."""
import numpy as np

from ..geometry.geodetic import set_orientation
from ..problem.calibration import global_parameters
from ..problem.estimates import BlockState
from .intersection import intersect_points, intersect_with_height


def snap_fixed_components(problem, points):
    """Put the fixed components of active control points (sigma 0) exactly on their given
    values, in each point's level frame (their unknowns are removed, so the iterations never
    move them): x += R' (c * R (X_control - x)) with c the fixed components."""
    ctrl = problem.control
    fix = ctrl.components() & (ctrl.sigma <= 0)
    rows = np.flatnonzero(fix.any(axis=1))
    if not len(rows):
        return
    p = ctrl.point[rows]
    level = problem.frame.level_rotations(points[p])
    diff = np.einsum("gij,gj->gi", level, ctrl.xyz[rows] - points[p])
    points[p] += np.einsum("gji,gj->gi", level, diff * fix[rows])


def initial_state(problem, order=None):
    """Photo approximations as given; points from control where given, otherwise by forward
    intersection; fixed components put exactly on their control values; survey points without
    rays from the geodetic observations (how, in ``order`` when given: a list it extends with
    engine.network.approximate.Approximations.order)."""
    frame = problem.frame
    centres = problem.photos.centre.copy()
    angles = problem.photos.angles.copy()
    points = intersect_points(problem, centres, angles, problem.rays.active, frame)
    # points whose rays are all switched off stay where all their rays put them (they take no
    # part in the adjustment, see absent_points)
    lost = np.isnan(points).any(axis=1)
    if lost.any():
        every = intersect_points(problem, centres, angles, np.ones(len(problem.rays.photo), bool), frame)
        points[lost] = every[lost]
    if problem.points.approx is not None:
        given = ~np.isnan(problem.points.approx).any(axis=1)
        points[given] = problem.points.approx[given]
    ctrl = problem.control
    comp = ctrl.components()
    full = comp.all(axis=1)
    points[ctrl.point[full]] = ctrl.xyz[full]
    # partial control (or a control point on one ray only): combine what is known
    missing = np.isnan(points).any(axis=1)
    if missing.any():
        _complete_single_rays(problem, centres, angles, points, missing)
    partial = comp.any(axis=1) & ~full
    if partial.any():
        p = ctrl.point[partial]
        level = frame.level_rotations(points[p])
        diff = np.einsum("gij,gj->gi", level, ctrl.xyz[partial] - points[p])
        points[p] += np.einsum("gji,gj->gi", level, diff * comp[partial])
    orient = np.zeros(problem.n_sets)
    if problem.geodetic is not None:
        points = _complete_from_geodetic(problem, points, order)
        orient = _set_orientations(problem.geodetic, points, frame, problem.n_sets)
    params = global_parameters(problem)
    theta = params.start.copy() if params is not None else np.zeros(0)
    return BlockState(centres, angles, points, orient, theta)


def _complete_from_geodetic(problem, points, order=None):
    """Survey points without rays: approximations from the geodetic observations (polar
    points, intersections, free stations, levelling, local networks) relative to the points
    known so far; how each was found appended to ``order``."""
    missing = np.isnan(points).any(axis=1)
    if not missing.any():
        return points
    from ..network.approximate import approximate
    from ..problem.model import NetworkProblem
    unknown = np.zeros(points.shape, dtype=bool)
    unknown[missing] = True
    net = NetworkProblem(problem.points.ids, points, unknown, np.zeros(points.shape),
                         problem.geodetic, problem.frame)
    found = approximate(net)
    if order is not None:
        order.extend(found.order)
    return found.x


def _set_orientations(obs, points, frame, n_sets):
    """Orientation of every direction set: circular mean of azimuth - direction."""
    orient = np.zeros(n_sets)
    level = frame.level_rotations(points)
    for s in range(n_sets):
        sel = np.flatnonzero(obs.set_index == s)
        orient[s] = set_orientation(points[obs.station[sel]], points[obs.target[sel]], obs.value[sel],
                                    level[obs.station[sel]])
    return orient


def _complete_single_rays(problem, centres, angles, points, missing):
    """Approximations of control points on a single ray: intersect the ray with the control
    height (vertical or full control), or with the mean height of the other points."""
    ctrl = problem.control
    rays = problem.rays
    up_known = ~np.isnan(points[:, 2]) & ~missing
    mean_up = float(np.nanmean(points[up_known, 2])) if up_known.any() else 0.0
    target = np.full(len(points), mean_up)
    has_up = ctrl.components()[:, 2]
    target[ctrl.point[has_up]] = ctrl.xyz[has_up, 2]
    idx = np.flatnonzero(missing)
    first_ray = np.full(len(points), -1)
    act = np.flatnonzero(rays.active)
    first_ray[rays.point[act][::-1]] = act[::-1]
    idx = idx[first_ray[idx] >= 0]
    if len(idx):
        points[idx] = intersect_with_height(problem, centres, angles, first_ray[idx],
                                            target[idx], problem.frame)
