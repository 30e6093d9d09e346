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


def linearize_rays(photo, point, m, rates, centres, points, focal, x0, y0, photo_level, point_level,
                   turn=None):
    """Predicted image coordinates and the Jacobian blocks of every ray, gathered from the
    photos and points inside (one gather per array, no per-ray 3x3 products of rotations).

    photo, point (k,): each ray's photo and point. Per photo (n): m (n, 3, 3) the rotation from
    the level axes at its centre to the image (rotation_matrix of its angles); rates (n, 3, 3)
    the angle rates T of engine.geometry.rotation.angle_rates (dM = -[T da]x M); centres (n, 3);
    focal, x0, y0 (n,); photo_level (n, 3, 3) block frame -> level axes at the centre; ``turn``
    (n, 2, 3), optional: the rotation vectors (block frame, per metre moved east / north) by which
    the photo's level frame turns (the attitude refers to that frame, so moving the centre also
    turns the camera). Per point: points (m, 3), point_level (m, 3, 3).
    Returns predicted (k, 2), B (k, 2, 6) for (dE, dN, dU, domega, dphi, dkappa) of the photo,
    C (k, 2, 3) for (dE, dN, dU) of the point.

    With M = m R_j (block -> image), u = M (X - C) and D = dxy/du = c/u3 [-1, 0, u1/u3;
    0, -1, u2/u3] (the quotient x = x0 - c u1/u3, Wolf eq. D-10 to D-14 in vector form):
    by the point D M R_p', by the centre -D M R_j' = -D m; by the angles du = -[T da]x u =
    [u]x T da, so D [u]x T (D [u]x written out); by the frame's turn W_c (c = east, north)
    du = -M (W_c x d) = -(M W_c) x u (M [W]x = [M W]x M for a rotation), so D [u]x (M W_c): the
    angles and the turn in one product of D [u]x.
    """
    k = len(photo)
    m_photo = np.matmul(m, photo_level)                      # block -> image, per photo
    m_block = np.take(m_photo, photo, axis=0)
    d = np.take(points, point, axis=0) - np.take(centres, photo, axis=0)
    u = np.matmul(m_block, d[:, :, None])[:, :, 0]
    u1, u2, u3 = u[:, 0], u[:, 1], u[:, 2]
    f = np.take(focal, photo)
    a, b, cz = u1 / u3, u2 / u3, f / u3
    predicted = np.stack([np.take(x0, photo) - f * a, np.take(y0, photo) - f * b], axis=-1)
    dxy_du = np.zeros((k, 2, 3))
    dxy_du[:, 0, 0] = -cz
    dxy_du[:, 1, 1] = -cz
    dxy_du[:, 0, 2] = cz * a
    dxy_du[:, 1, 2] = cz * b
    jac_point = np.matmul(np.matmul(dxy_du, m_block), np.take(_transposed(point_level), point, axis=0))
    jac_centre = np.matmul(dxy_du, np.take(-m, photo, axis=0))
    du_cross = np.empty((k, 2, 3))                           # D [u]x
    du_cross[:, 0, 0] = -a * u2
    du_cross[:, 0, 1] = u3 + a * u1
    du_cross[:, 0, 2] = -u2
    du_cross[:, 1, 0] = -u3 - b * u2
    du_cross[:, 1, 1] = b * u1
    du_cross[:, 1, 2] = u1
    du_cross *= cz[:, None, None]
    if turn is None:
        return predicted, np.concatenate([jac_centre, np.matmul(du_cross, np.take(rates, photo, axis=0))],
                                         axis=2), jac_point
    # per photo (n, 3, 5): M W_east, M W_north, then T
    right = np.concatenate([np.matmul(m_photo, np.swapaxes(turn, 1, 2)), rates], axis=2)
    both = np.matmul(du_cross, np.take(right, photo, axis=0))
    jac_centre[:, :, :2] += both[:, :, :2]
    return predicted, np.concatenate([jac_centre, both[:, :, 2:]], axis=2), jac_point


def _transposed(a):
    """The matrices of ``a`` (n, r, c) transposed, contiguous (a gather of them then feeds a
    fast batched product)."""
    return np.ascontiguousarray(np.swapaxes(a, 1, 2))


def ray_directions(m, xy, focal, x0, y0):
    """Unit object-space directions (k, 3) of image rays: M^T (x - x0, y - y0, -c)."""
    v = np.stack([xy[:, 0] - x0, xy[:, 1] - y0, -focal], axis=-1)
    d = np.einsum("kji,kj->ki", m, v)
    return d / np.linalg.norm(d, axis=1, keepdims=True)
