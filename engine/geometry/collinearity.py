"""Collinearity observation equations and their analytic Jacobians, vectorized over rays.

Model (Wolf/Dewitt): u = M (X - C), x = x0 - c u1/u3, y = y0 - c u2/u3, with M the
object-to-image rotation of the photo, C its projection centre and X the point.
Parameters are corrections in local level axes: a photo's centre correction and a point's
correction are both expressed in the east/north/up axes at that photo or point, so that
priors and output precisions refer to those axes directly.
"""
import numpy as np


def project(m, centre, point, focal, x0, y0):
    """Image coordinates (k, 2) of points (k, 3) in photos with rotations m (k, 3, 3)."""
    u = np.einsum("kij,kj->ki", m, point - centre)
    return np.stack([x0 - focal * u[:, 0] / u[:, 2], y0 - focal * u[:, 1] / u[:, 2]], axis=-1), u


def linearize_rays(m, dm, centre, point, focal, x0, y0, photo_level, point_level, turn=None):
    """Predicted image coordinates and the Jacobian blocks of every ray.

    m: (k, 3, 3) block frame -> image rotation of each ray's photo; dm: its derivatives by
    (omega, phi, kappa), a tuple of three (k, 3, 3); photo_level / point_level: (k, 3, 3)
    block frame -> local level rotations at the photo centre and at the point.
    Returns predicted (k, 2), B (k, 2, 6) for (dE, dN, dU, domega, dphi, dkappa) of the photo,
    C (k, 2, 3) for (dE, dN, dU) of the point. ``turn`` (k, 2, 3), optional: the rotation vectors
    (block frame, per metre moved east / north) by which each photo's level frame turns; the
    attitude refers to that frame, so moving the centre also turns the camera. Derivatives of the quotient x = x0 - c u1/u3:
    dx/dX = -c (u3 du1/dX - u1 du3/dX) / u3^2 with du/dX = M (Wolf eq. D-10 to D-14 in vector
    form).
    """
    d = point - centre
    u = np.einsum("kij,kj->ki", m, d)
    inv_u3 = 1.0 / u[:, 2]
    cz = focal * inv_u3
    predicted = np.stack([x0 - cz * u[:, 0], y0 - cz * u[:, 1]], axis=-1)
    # d(x, y)/du, a (k, 2, 3) matrix: [-c/u3, 0, c u1/u3^2 ; 0, -c/u3, c u2/u3^2]
    dxy_du = np.zeros((len(u), 2, 3))
    dxy_du[:, 0, 0] = -cz
    dxy_du[:, 1, 1] = -cz
    dxy_du[:, 0, 2] = cz * u[:, 0] * inv_u3
    dxy_du[:, 1, 2] = cz * u[:, 1] * inv_u3
    dxy_dx = dxy_du @ m                                   # by the point, block frame
    jac_point = np.einsum("kij,klj->kil", dxy_dx, point_level)   # @ point_level^T
    jac_centre = -np.einsum("kij,klj->kil", dxy_dx, photo_level)
    if turn is not None:
        # du = -M [w_c]x R_j d = -m (W_c x d) with W_c = R_j' w_c in the block frame, so the
        # extra term is -dxy/dX (W_c x d): one cross product per ray
        for c in range(2):
            jac_centre[:, :, c] -= np.einsum("kij,kj->ki", dxy_dx, np.cross(turn[:, c], d))
    jac_angles = np.stack([np.einsum("kij,kj->ki", dxy_du, np.einsum("kij,kj->ki", dmi, d))
                           for dmi in dm], axis=-1)
    return predicted, np.concatenate([jac_centre, jac_angles], axis=-1), jac_point


def ray_directions(m, xy, focal, x0, y0):
    """Unit object-space directions (k, 3) of image rays: M^T (x - x0, y - y0, -c)."""
    v = np.stack([xy[:, 0] - x0, xy[:, 1] - y0, -focal], axis=-1)
    d = np.einsum("kji,kj->ki", m, v)
    return d / np.linalg.norm(d, axis=1, keepdims=True)
