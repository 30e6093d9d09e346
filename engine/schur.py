"""Elimination of the points: the reduced camera system, its solution and back-substitution.

S = U - W V^-1 W' with S_jk = delta_jk U_j - sum_{p seen by j and k} W_jp V_p^-1 W_kp';
r = g_photo - W V^-1 g_point;  S dx_photo = r;  dx_p = V_p^-1 (g_p - sum_j W_jp' dx_j)
(Brown 1958; Triggs et al., Bundle adjustment - a modern synthesis, section 6.1).
With V_p^-1 = L_p L_p' and Z_jp = W_jp L_p, the point p contributes Z_p Z_p' where Z_p stacks
the Z_jp of its rays: one batched product per group of points with the same number of rays.
"""
import numpy as np

from .errors import SingularSystemError
from .small import cholesky3, inverse3


def point_inverses(V, damping=0.0):
    """V_p^-1 of all points (optionally of V + lambda diag V); raises for singular points."""
    if damping:
        V = V.copy()
        i = np.arange(3)
        V[:, i, i] *= 1.0 + damping
    v_inv, det = inverse3(V)
    bad = np.flatnonzero(~(det > 0) | ~np.isfinite(v_inv).all(axis=(1, 2)))
    if len(bad):
        raise SingularPointsError(bad)
    return v_inv


class SingularPointsError(SingularSystemError):
    def __init__(self, points):
        self.points = points
        super().__init__(f"{len(points)} point(s) are not determined by their observations")


def reduce_points(structure, normals, ray_point, damping=0.0):
    """Reduced camera matrix S (BlockTridiagonal), its right-hand side (ordered, padded) and
    V^-1 (m, 3, 3). ``damping`` multiplies the diagonals of U and V by (1 + lambda)
    (Levenberg-Marquardt) before the elimination."""
    U = normals.U
    if damping:
        U = U.copy()
        i = np.arange(6)
        U[:, i, i] *= 1.0 + damping
    v_inv = point_inverses(normals.V, damping)
    z = np.matmul(normals.W, cholesky3(v_inv)[ray_point])
    sums = np.zeros((structure.n_slots, 36))
    sums[structure.diag_slot] += U.reshape(-1, 36)
    for g in structure.groups:
        P, n = len(g.points), g.n
        zg = z[g.rays].reshape(P, 6 * n, 3)
        r = np.matmul(zg, np.swapaxes(zg, 1, 2)).reshape(P, n, 6, n, 6)
        sums -= g.to_slots @ r[g.pair_point, g.pair_a, :, g.pair_b, :].reshape(-1, 36)
    mat = structure.new_matrix()
    mat.data[structure.slot_index.ravel()] = sums.ravel()
    q = np.matmul(v_inv, normals.g_point[:, :, None])[:, :, 0]
    reduced_g = normals.g_photo - structure.sum_per_photo(
        np.matmul(normals.W, q[ray_point][:, :, None])[:, :, 0])
    return mat, structure.to_ordered(reduced_g), v_inv


def back_substitute(normals, v_inv, dx_photo, ray_photo, structure):
    """dx_p = V_p^-1 (g_p - sum_j W_jp' dx_j) for all points."""
    w_dx = np.matmul(np.swapaxes(normals.W, 1, 2), dx_photo[ray_photo][:, :, None])[:, :, 0]
    rhs = normals.g_point - _sum_per_point(structure, w_dx)
    return np.matmul(v_inv, rhs[:, :, None])[:, :, 0]


def _sum_per_point(structure, values):
    out = np.zeros((structure.n_points,) + values.shape[1:])
    for g in structure.groups:
        out[g.points] = values[g.rays].sum(axis=1)
    return out
