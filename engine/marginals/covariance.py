"""Exact marginal covariances from the factorized reduced system (no dense inverse).

Photo j: the 6x6 diagonal block of S^-1. Point p:
    Cov_p = V_p^-1 + Y_p' [S^-1]_p Y_p,   Y_jp = W_jp V_p^-1,
where [S^-1]_p holds the blocks of S^-1 between the photos that see p: all on the band, so the
selected inverse suffices. Both are cofactor matrices: multiply by the variance factor.

The point marginal is written once for each way of getting at S^-1: from the selected inverse
(:func:`inverse_times_couplings`, :func:`cofactors_from_inverse`: points, geodetic networks and
the photo-point cross blocks of the statistics) and by solves with the factor
(:func:`cofactors_by_solve`: the joint covariance export and the sequential engine's changed
points and networks). A ray's A Q A' is :func:`ray_cofactor`.
"""
import numpy as np


def both_orientations(structure, z):
    """The slot blocks of S^-1 and their transposes stacked, so that block (a, b) of any pair
    of photos is one gather: index ``slot + n_slots * transposed``."""
    zs = slot_blocks(structure, z)
    return np.concatenate([zs, np.swapaxes(zs, 1, 2)])


def inverse_times_couplings(structure, both, group, y):
    """[S^-1 Y]_a = sum_b Z_ab Y_b over the photos a, b of each eliminated unit of a group
    (points with the same number of rays, or geodetic networks): y (P, n, 6, u) -> (P, n, 6, u);
    ``both`` from :func:`both_orientations`. Minus this is the photo-unit cross cofactor Q_jp."""
    blocks = both[group.full_slot + structure.n_slots * group.full_trans]       # (P, n, n, 6, 6)
    return np.matmul(blocks, y[:, None]).sum(axis=2)


def cofactors_from_inverse(v_inv, y, zy):
    """Q = V^-1 + Y' [S^-1 Y] per eliminated unit: v_inv (P, u, u), y and zy (P, n, 6, u)."""
    P, n, _, u = y.shape
    return v_inv + np.matmul(np.swapaxes(y.reshape(P, 6 * n, u), 1, 2), zy.reshape(P, 6 * n, u))


def photo_point_cross(structure, z, normals, inverses, ray_photo):
    """(k, 6, 3) Q_jp of every ray's photo and point: -sum_j' Z_jj' W_j'p V_p^-1; for a point
    of a geodetic network the network's columns of -sum_j' Z_jj' WC_j' VC^-1."""
    v_inv, vc_inv = inverses
    W = normals.W
    out = np.full(W.shape, np.nan)
    both = both_orientations(structure, z)
    for g in structure.groups:
        y = np.matmul(W[g.rays], v_inv[g.points][:, None])              # (P, n, 6, 3)
        out[g.rays] = -inverse_times_couplings(structure, both, g, y)
    cl = structure.clusters
    if cl is None:
        return out
    ray_point = structure.ray_point
    net = cl.of_point[ray_point]
    n_photos = structure.n_photos
    for k, g in enumerate(structure.cluster_groups):
        mine = np.flatnonzero((net >= 0) & (structure.cluster_group_of[np.maximum(net, 0)] == k))
        if g.border:          # the border's cross blocks (engine.reduced.network_border.NetworkTerms)
            out[mine] = 0.0
            continue
        if not len(mine) or not g.n:
            continue
        y = np.matmul(normals.WC[k], vc_inv[k][:, None])                 # (P, n, 6, u)
        zy = inverse_times_couplings(structure, both, g, y)              # (P, n, 6, u)
        pos = structure.cluster_pos_in[net[mine]]
        keys = (np.arange(len(g.clusters))[:, None] * n_photos + g.photos).ravel()
        order = np.argsort(keys)
        slot = order[np.searchsorted(keys[order], pos * n_photos + ray_photo[mine])] % g.n
        loc = cl.point_local[ray_point[mine]][:, None] + np.arange(3)
        out[mine] = -zy[pos[:, None], slot[:, None], :, loc].transpose(0, 2, 1)
    return out


def cofactors_by_solve(structure, solve, E, v_inv, width):
    """Q = V^-1 + E' S^-1 E for consecutive groups of ``width`` columns of E (n, 6, t * width),
    each the couplings Y = W V^-1 of one eliminated unit summed per photo, with v_inv
    (t, width, width); ``solve(b)`` = S^-1 b for ordered b. Returns (Q (t, width, width),
    X = S^-1 E (n, 6, t * width)); -X is the cross cofactor of the photos and the units."""
    n = E.shape[0]
    X = structure.from_ordered(solve(structure.to_ordered(E)))
    t = E.shape[2] // width
    q = np.einsum("nita,nitb->tab", E.reshape(n, 6, t, width), X.reshape(n, 6, t, width))
    return v_inv + q, X


def ray_cofactor(B, C, q_photo, q_point, q_cross):
    """A Q_xx A' of rays (k, 2, 2) from their Jacobians B (k, 2, 6), C (k, 2, 3), the cofactors of
    their photo (k, 6, 6), point (k, 3, 3) and the cross block Q_jp (k, 6, 3):
        B Q_jj B' + C Q_pp C' + B Q_jp C' + (B Q_jp C')'."""
    cross = np.matmul(np.matmul(B, q_cross), np.swapaxes(C, 1, 2))
    return (np.matmul(np.matmul(B, q_photo), np.swapaxes(B, 1, 2))
            + np.matmul(np.matmul(C, q_point), np.swapaxes(C, 1, 2))
            + cross + np.swapaxes(cross, 1, 2))


def photo_cofactors(structure, z):
    """(n, 6, 6) diagonal blocks of S^-1 in photo order (``z``: the selected inverse or its
    slot blocks)."""
    if isinstance(z, np.ndarray):
        return z[structure.diag_slot]
    return z.data[structure.slot_index[structure.diag_slot]].reshape(-1, 6, 6)


def point_cofactors(structure, z, inverses, normals, fixed, n_sets=0):
    """(m, 3, 3) marginal cofactor blocks of all points (fixed components get zero), and the
    cofactors of the set orientations (n_sets,), from the engine.linearize.normals.Normals W and WC."""
    v_inv, vc_inv = inverses
    W, WC = normals.W, normals.WC
    q = v_inv.copy()
    q_sets = np.zeros(n_sets)
    both = both_orientations(structure, z)
    for g in structure.groups:
        y = np.matmul(W[g.rays], v_inv[g.points][:, None])          # (P, n, 6, 3)
        q[g.points] = cofactors_from_inverse(v_inv[g.points], y,
                                             inverse_times_couplings(structure, both, g, y))
    m = len(q)
    for g, qc in zip(structure.cluster_groups, cluster_cofactors(structure, z, vc_inv, WC)):
        u = g.u
        # points first (3 unknowns each), then the sets: the same layout for the whole group
        unk = g.unknowns
        n_pts = int(np.count_nonzero(unk[0] < 3 * m)) // 3
        if not isinstance(qc, np.ndarray):       # networks in the band (engine.reduced.network_band)
            pts = unk[:, :3 * n_pts:3].ravel() // 3
            q[pts] = qc.point_blocks(pts)
            sets = unk[:, 3 * n_pts:].ravel() - 3 * m
            if len(sets):
                q_sets[sets] = qc.set_variances(sets, m)
            continue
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
    inverse or its slot blocks. For a network of the border ``vc_inv`` holds its blocks of
    C^-1 already (engine.reduced.network_border.network_cofactors), or the band's cofactors
    (engine.reduced.network_band.BandCofactors), returned as they are."""
    both = both_orientations(structure, z)
    out = []
    for k, g in enumerate(structure.cluster_groups):
        if g.border:        # C^-1's blocks, or the band's (engine.reduced.network_band.BandCofactors)
            out.append(vc_inv[k])
            continue
        qc = vc_inv[k].copy()
        if g.n:
            y = np.matmul(WC[k], vc_inv[k][:, None])                                # (P,n,6,u)
            qc = cofactors_from_inverse(vc_inv[k], y, inverse_times_couplings(structure, both, g, y))
        out.append(qc)
    return out


def full_covariance(structure, solve, normals, inverses, fixed, photos, points, ray_photo):
    """The full cofactor matrix of the unknowns of the chosen ``photos`` (6 each: X, Y, Z in the
    centre's level axes, omega, phi, kappa) and ``points`` (3 each: east, north, up), in that
    order. From one multiple-right-hand-side solve with the factorized reduced system
    (``solve(b)`` = S^-1 b for ordered b: a factor's solve, or a sequential block's):
        Q_JJ = E_J' S^-1 E_J,   Q_JP = -E_J' S^-1 Y_P,   Q_PP = diag(V_p^-1) + Y_P' S^-1 Y_P,
    Y_p = W_p V_p^-1 (the point's rays' couplings): :func:`cofactors_by_solve` of the columns
    [-E_J, Y_P] with the block diagonal [0, V_P^-1]. Points of geodetic networks are not
    supported here (ValueError); fixed components have zero rows and columns."""
    photos = np.asarray(photos, dtype=np.int64)
    points = np.asarray(points, dtype=np.int64)
    v_inv = inverses[0]
    n = structure.n_photos
    if structure.clusters is not None and np.any(structure.clusters.of_point[points] >= 0):
        raise ValueError("points tied by geodetic observations are not supported in the covariance export")
    k = 6 * len(photos)
    cols = k + 3 * len(points)
    E = np.zeros((n, 6, cols))
    for a, j in enumerate(photos):
        E[j, :, 6 * a:6 * a + 6] = -np.eye(6)
    diag = np.zeros((1, cols, cols))
    ray_point = structure.ray_point
    for b, p in enumerate(points):
        mine = np.flatnonzero(ray_point == p)
        y = np.matmul(normals.W[mine], v_inv[p])                     # (r, 6, 3)
        sl = slice(k + 3 * b, k + 3 * b + 3)
        np.add.at(E[:, :, sl], ray_photo[mine], y)
        diag[0, sl, sl] = v_inv[p]
    q = cofactors_by_solve(structure, solve, E, diag, cols)[0][0]
    # fixed components: no unknowns
    f = np.r_[np.zeros(k, dtype=bool), fixed[points].ravel()]
    q[f, :] = 0.0
    q[:, f] = 0.0
    return 0.5 * (q + q.T)
