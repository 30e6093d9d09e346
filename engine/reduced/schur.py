"""Elimination of the points: the reduced camera system, its solution and back-substitution.

S = U - W V^-1 W' with S_jk = delta_jk U_j - sum_{p seen by j and k} W_jp V_p^-1 W_kp';
r = g_photo - W V^-1 g_point;  S dx_photo = r;  dx_p = V_p^-1 (g_p - sum_j W_jp' dx_j)
(Brown 1958; Triggs et al., Bundle adjustment - a modern synthesis, section 6.1).
With V_p^-1 = L_p L_p' and Z_jp = W_jp L_p, the point p contributes Z_p Z_p' where Z_p stacks
the Z_jp of its rays: one batched product per group of points with the same number of rays.
:func:`elimination` is that term for any unknowns eliminated with their normal block (a point,
a geodetic network): the batched system here and the sequential engine's changes of single
points and networks (engine.sequential) call it.
"""
import numpy as np

from ..errors import SingularSystemError
from ..geometry.small import cholesky3, inverse3


def elimination(W, L, g=None):
    """The Schur complement terms of unknowns eliminated with their normal block V, coupled to
    the photos by W (..., 6n, u), V^-1 = L L' given by L (..., u, u):
        W V^-1 W' = Z Z'  (Z = W L),   and with ``g`` (..., u)   W V^-1 g = Z (L' g).
    Batched over the leading axes; returns Z Z' (..., 6n, 6n), or (Z Z', W V^-1 g)."""
    Z = np.matmul(W, L)
    zz = np.matmul(Z, np.swapaxes(Z, -1, -2))
    if g is None:
        return zz
    return zz, np.matmul(Z, np.matmul(np.swapaxes(L, -1, -2), g[..., None]))[..., 0]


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
    the inverses (V^-1 (m, 3, 3) of the single points, [V_C^-1 per cluster group]).
    ``damping`` multiplies the diagonals of U, V and V_C by (1 + lambda) (Levenberg-Marquardt)
    before the elimination."""
    U = normals.U
    if damping:
        U = U.copy()
        i = np.arange(6)
        U[:, i, i] *= 1.0 + damping
    single = structure.singles
    v_inv = point_inverses(_single_points_V(structure, normals), damping)
    chol = cholesky3(v_inv)
    sums = np.zeros((structure.n_slots, 36))
    sums[structure.diag_slot] += U.reshape(-1, 36)
    for g in structure.groups:
        P, n = len(g.points), g.n
        sums -= g.to_slots @ g.pair_blocks(elimination(np.take(normals.W, g.rays, axis=0).reshape(P, 6 * n, 3),
                                                       np.take(chol, g.points, axis=0)))
    vc_inv = []
    pair_blocks = []
    for k, g in enumerate(structure.cluster_groups):
        if g.border:          # numbered apart: eliminated last (engine.reduced.network_border)
            vc_inv.append(None)
            continue
        P, n, u = len(g.clusters), g.n, g.u
        vc = normals.VC[k]
        if damping:
            vc = vc.copy()
            i = np.arange(u)
            vc[:, i, i] *= 1.0 + damping
        inv, ln = _cluster_inverses(vc, g)
        vc_inv.append(inv)
        if n:
            pair_blocks.append(g.pair_blocks(elimination(normals.WC[k].reshape(P, 6 * n, u), ln)))
    if pair_blocks:
        sums -= structure.cluster_to_slots @ np.concatenate(pair_blocks)
    mat = structure.new_matrix()
    mat.data[structure.slot_index.ravel()] = sums.ravel()
    rhs = reduced_rhs(structure, normals, (v_inv, vc_inv), ray_point, single)
    return mat, rhs, (v_inv, vc_inv)


def _single_points_V(structure, normals):
    """V of the points eliminated on their own (those of clusters, eliminated with their
    cluster, get the identity as a placeholder)."""
    V = normals.V
    if not structure.singles.all():
        V = V.copy()
        V[~structure.singles] = np.eye(3)
    return V


def eliminated_inverses(structure, normals):
    """(V^-1 (m, 3, 3) of the single points, [V_C^-1 per cluster group]): the inverses that
    reduce_points gives with S, without forming S."""
    return (point_inverses(_single_points_V(structure, normals)),
            [None if g.border else _cluster_inverses(normals.VC[k], g)[0]
             for k, g in enumerate(structure.cluster_groups)])


def _columns(a):
    """``a`` (..., r) or (..., r, q) as columns (..., r, q), and whether it was one vector."""
    return (a[..., None], True) if a.ndim == 2 else (a, False)


def reduced_rhs(structure, normals, inverses, ray_point, single):
    """r = g_photo - sum_p W_p V_p^-1 g_p - sum_C W_C V_C^-1 g_C (ordered), over the points
    marked ``single`` (eliminated on their own) and all clusters. Several right-hand sides
    (g_photo (n, 6, q), g_point (m, 3, q)) go through at once, without clusters."""
    v_inv, vc_inv = inverses
    g_point, one = _columns(normals.g_point)
    q = np.matmul(v_inv, g_point)
    q[~single] = 0.0
    per_ray = np.matmul(normals.W, q[ray_point])
    reduced_g = normals.g_photo - structure.sum_per_photo(per_ray[..., 0] if one else per_ray)
    if structure.cluster_groups and not one:
        raise ValueError("several right-hand sides with geodetic networks are not supported")
    photos, terms = [], []
    for k, g in enumerate(structure.cluster_groups):
        if g.n and not g.border:
            qc = np.matmul(vc_inv[k], normals.gC[k][:, :, None])[:, :, 0]     # (P, u)
            photos.append(g.photos.ravel())
            terms.append(np.einsum("pasu,pu->pas", normals.WC[k], qc).reshape(-1, 6))
    if photos:
        photos, terms = np.concatenate(photos), np.concatenate(terms)
        flat = (photos[:, None] * 6 + np.arange(6)[None, :]).ravel()
        reduced_g -= np.bincount(flat, weights=terms.ravel(), minlength=reduced_g.size).reshape(-1, 6)
    return structure.to_ordered(reduced_g)


def _cluster_inverses(vc, g):
    """V_C^-1 of every cluster of a group and its Cholesky factor (V_C^-1 = L L')."""
    try:
        inv = np.linalg.inv(vc)
        inv = 0.5 * (inv + np.swapaxes(inv, 1, 2))
        return inv, np.linalg.cholesky(inv)
    except np.linalg.LinAlgError:
        bad = [int(c) for c in g.clusters[~np.all(np.linalg.eigvalsh(vc) > 0, axis=1)]]
        raise SingularClustersError(bad) from None


class SingularClustersError(SingularSystemError):
    def __init__(self, clusters):
        self.clusters = clusters
        super().__init__(f"{len(clusters)} geodetically connected point group(s) are not determined")


def back_substitute(normals, inverses, dx_photo, ray_photo, structure, n_sets=0):
    """dx_p = V_p^-1 (g_p - sum_j W_jp' dx_j) for all points; for a cluster the same with its
    block (the networks of the border are left at zero: their corrections are the border's).
    Returns (dx_points (m, 3), dx_sets (n_sets,)); several right-hand sides
    (dx_photo (n, 6, q), g_point (m, 3, q)) at once, without clusters: (m, 3, q)."""
    v_inv, vc_inv = inverses
    d_photo, one = _columns(dx_photo)
    w_dx = np.matmul(np.swapaxes(normals.W, 1, 2), d_photo[ray_photo])
    g_point = normals.g_point[..., None] if one else normals.g_point
    dx = np.matmul(v_inv, g_point - structure.sum_per_point(w_dx))
    if not one:
        if structure.cluster_groups:
            raise ValueError("several right-hand sides with geodetic networks are not supported")
        return dx, np.zeros((n_sets,) + dx.shape[2:])
    dx = dx[..., 0]
    d_sets = np.zeros(n_sets)
    back_substitute_clusters(normals, vc_inv, dx_photo, structure, dx, d_sets)
    return dx, d_sets


def back_substitute_clusters(normals, vc_inv, dx_photo, structure, dx, d_sets):
    """dx_C = V_C^-1 (g_C - sum_j WC_j' dx_j) of the dense clusters, into the points' (m, 3) and
    sets' corrections in place (the border's networks are left as they are)."""
    m = len(dx)
    for k, g in enumerate(structure.cluster_groups):
        if g.border:          # the border's corrections (engine.reduced.network_border)
            continue
        rc = normals.gC[k]
        if g.n:
            rc = rc - np.einsum("pasu,pas->pu", normals.WC[k], dx_photo[g.photos])
        d = np.matmul(vc_inv[k], rc[:, :, None])[:, :, 0]
        unk = g.unknowns
        pt = unk < 3 * m
        dx.reshape(-1)[unk[pt]] = d[pt]
        d_sets[unk[~pt] - 3 * m] = d[~pt]
