"""Approximate object points by forward intersection of image rays."""
import numpy as np

from ..geometry.collinearity import ray_directions
from ..geometry.distortion import distortion_free
from ..geometry.small import symmetric_eigenvalues3
from ..linearize.normals import sum_by
from ..geometry.rotation import rotation_matrix


def image_xy(problem, index):
    """Distortion-free image coordinates (k, 2) of the rays ``index``
    (engine.geometry.distortion.distortion_free; the measurements when no camera distorts)."""
    rays, cams = problem.rays, problem.cameras
    if not cams.distorts():
        return rays.xy[index]
    cam = problem.photos.camera[rays.photo[index]]
    return distortion_free(rays.xy[index], cams.model[cam], cams.focal[cam], cams.x0[cam], cams.y0[cam],
                           cams.distortion[cam], base=cams.ebner_base(cam))


def intersect_points(problem, centres, angles, ray_mask, frame):
    """Least-squares intersection of the rays of every point (:func:`intersect_rays`): (m, 3)
    block-frame points, NaN where fewer than two rays intersect well."""
    rays = problem.rays
    cams = problem.cameras
    m_tot = rotation_matrix(angles) @ frame.level_rotations(centres)
    sel = np.flatnonzero(ray_mask)
    j, p = rays.photo[sel], rays.point[sel]
    cam = problem.photos.camera[j]
    d = ray_directions(m_tot[j], image_xy(problem, sel), cams.focal[cam], cams.x0[cam], cams.y0[cam])
    return intersect_rays(p, d, centres[j], len(problem.points.ids))


def intersect_rays(point, d, origin, n_pts):
    """The least-squares intersection of rays (origins (k, 3), unit directions d (k, 3)) grouped
    by ``point`` (k,): per point sum_a (I - d_a d_a') X = sum_a (I - d_a d_a') C_a; (n_pts, 3),
    NaN where fewer than two rays intersect well."""
    proj = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
    a = sum_by(point, proj, n_pts)
    b = sum_by(point, np.einsum("kij,kj->ki", proj, origin), n_pts)
    count = np.bincount(point, minlength=n_pts)
    out = np.full((n_pts, 3), np.nan)
    # a well-conditioned A means rays that are not parallel
    ok = count >= 2
    if ok.any():
        smallest, largest = symmetric_eigenvalues3(a[ok])
        good = smallest > 1e-8 * np.maximum(largest, 1e-300)
        idx = np.flatnonzero(ok)[good]
        out[idx] = np.linalg.solve(a[idx], b[idx][:, :, None])[:, :, 0]
    return out


def intersect_with_height(problem, centres, angles, ray_index, up_value, frame):
    """Point on a single ray whose block-frame up coordinate equals ``up_value``: the
    approximation of a control point seen in one photo only (ray_index: one ray per point)."""
    rays = problem.rays
    cams = problem.cameras
    j = rays.photo[ray_index]
    m_tot = rotation_matrix(angles[j]) @ frame.level_rotations(centres[j])
    cam = problem.photos.camera[j]
    d = ray_directions(m_tot, image_xy(problem, ray_index), cams.focal[cam], cams.x0[cam], cams.y0[cam])
    t = (up_value - centres[j, 2]) / d[:, 2]
    return centres[j] + t[:, None] * d
