"""Exact marginal covariances from the factorized reduced system (no dense inverse).

Photo j: the 6x6 diagonal block of S^-1. Point p:
    Cov_p = V_p^-1 + Y_p' [S^-1]_p Y_p,   Y_jp = W_jp V_p^-1,
where [S^-1]_p holds the blocks of S^-1 between the photos that see p: all on the band, so the
selected inverse suffices. Both are cofactor matrices: multiply by the variance factor.
"""
import numpy as np


def photo_cofactors(structure, z):
    """(n, 6, 6) diagonal blocks of S^-1 in photo order."""
    return z.data[structure.slot_index[structure.diag_slot]].reshape(-1, 6, 6)


def point_cofactors(structure, z, inverses, normals, fixed, n_sets=0):
    """(m, 3, 3) marginal cofactor blocks of all points (fixed components get zero), and the
    cofactors of the set orientations (n_sets,), from the engine.linearize.normals.Normals W and WC."""
    v_inv, vc_inv = inverses
    W, WC = normals.W, normals.WC
    q = v_inv.copy()
    q_sets = np.zeros(n_sets)
    zs = z.data[structure.slot_index].reshape(-1, 6, 6)
    # both orientations of every slot block, so that block (a, b) is one gather
    both = np.concatenate([zs, np.swapaxes(zs, 1, 2)])
    for g in structure.groups:
        P, n = len(g.points), g.n
        y = np.matmul(W[g.rays], v_inv[g.points][:, None])          # (P, n, 6, 3)
        blocks = both[g.full_slot + structure.n_slots * g.full_trans]   # (P, n, n, 6, 6)
        # (Z_p Y_p)_a = sum_b Z_ab Y_b
        zy = np.matmul(blocks, y[:, None]).sum(axis=2)               # (P, n, 6, 3)
        q[g.points] += np.matmul(np.swapaxes(y.reshape(P, 6 * n, 3), 1, 2),
                                 zy.reshape(P, 6 * n, 3))
    m = len(q)
    for g, qc in zip(structure.cluster_groups, cluster_cofactors(structure, z, vc_inv, WC)):
        u = g.u
        # points first (3 unknowns each), then the sets: the same layout for the whole group
        unk = g.unknowns
        n_pts = int(np.count_nonzero(unk[0] < 3 * m)) // 3
        for lp in range(0, 3 * n_pts, 3):
            q[unk[:, lp] // 3] = qc[:, lp:lp + 3, lp:lp + 3]
        for ls in range(3 * n_pts, u):
            q_sets[unk[:, ls] - 3 * m] = qc[:, ls, ls]
    if fixed.any():
        q[fixed[:, :, None] | fixed[:, None, :]] = 0.0
    return 0.5 * (q + np.swapaxes(q, 1, 2)), q_sets


def slot_blocks(structure, z):
    """(n_slots, 6, 6) blocks of S^-1 at the structure's photo-pair slots, from the selected
    inverse ``z`` (or ``z`` itself when it already is that array)."""
    if isinstance(z, np.ndarray):
        return z
    return z.data[structure.slot_index].reshape(-1, 6, 6)


def cluster_cofactors(structure, z, vc_inv, WC):
    """Full (u x u) cofactor blocks of every geodetic network (cluster), per cluster group:
    Q_c = VC^-1 + Y_c' [S^-1]_c Y_c, Y_c = WC VC^-1 (list of (P, u, u)); ``z``: the selected
    inverse or its slot blocks."""
    zs = slot_blocks(structure, z)
    both = np.concatenate([zs, np.swapaxes(zs, 1, 2)])
    out = []
    for k, g in enumerate(structure.cluster_groups):
        P, n, u = len(g.clusters), g.n, g.u
        qc = vc_inv[k].copy()
        if n:
            y = np.matmul(WC[k], vc_inv[k][:, None])                                # (P,n,6,u)
            blocks = both[g.full_slot + structure.n_slots * g.full_trans]           # (P,n,n,6,6)
            zy = np.matmul(blocks, y[:, None]).sum(axis=2)                          # (P,n,6,u)
            qc += np.matmul(np.swapaxes(y.reshape(P, 6 * n, u), 1, 2), zy.reshape(P, 6 * n, u))
        out.append(qc)
    return out


def full_covariance(structure, solve, normals, inverses, fixed, photos, points, ray_photo):
    """The full cofactor matrix of the unknowns of the chosen ``photos`` (6 each: X, Y, Z in the
    centre's level axes, omega, phi, kappa) and ``points`` (3 each: east, north, up), in that
    order. From one multiple-right-hand-side solve with the factorized reduced system
    (``solve(b)`` = S^-1 b for ordered b: a factor's solve, or a sequential block's):
        Q_JJ = E_J' S^-1 E_J,   Q_JP = -E_J' S^-1 Y_P,   Q_PP = diag(V_p^-1) + Y_P' S^-1 Y_P,
    Y_p = W_p V_p^-1 (the point's rays' couplings). Points of geodetic networks are not
    supported here (ValueError); fixed components have zero rows and columns."""
    photos = np.asarray(photos, dtype=np.int64)
    points = np.asarray(points, dtype=np.int64)
    v_inv = inverses[0]
    n = structure.n_photos
    if structure.clusters is not None and np.any(structure.clusters.of_point[points] >= 0):
        raise ValueError("points tied by geodetic observations are not supported in the covariance export")
    cols = 6 * len(photos) + 3 * len(points)
    E = np.zeros((n, 6, cols))
    for a, j in enumerate(photos):
        E[j, :, 6 * a:6 * a + 6] = np.eye(6)
    ray_point = structure.ray_point
    for b, p in enumerate(points):
        mine = np.flatnonzero(ray_point == p)
        y = np.matmul(normals.W[mine], v_inv[p])                     # (r, 6, 3)
        np.add.at(E[:, :, 6 * len(photos) + 3 * b:6 * len(photos) + 3 * b + 3], ray_photo[mine], y)
    Eo = structure.to_ordered(E)
    Z = solve(Eo)
    q = Eo.T @ Z
    k = 6 * len(photos)
    q[:k, k:] *= -1.0
    q[k:, :k] *= -1.0
    for b, p in enumerate(points):
        sl = slice(k + 3 * b, k + 3 * b + 3)
        q[sl, sl] += v_inv[p]
    # fixed components: no unknowns
    f = np.r_[np.zeros(k, dtype=bool), fixed[points].ravel()]
    q[f, :] = 0.0
    q[:, f] = 0.0
    return 0.5 * (q + q.T)
