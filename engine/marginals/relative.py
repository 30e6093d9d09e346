"""Relative precision of connected points (by geodetic observations, or as neighbours sharing
photos): the covariance of the coordinate difference q - p,
    Q_rel = Q_pp + Q_qq - Q_pq - Q_qp,
from the full cofactor block of their network (engine.marginals.covariance.cluster_cofactors), in the
level axes (east, north, up; the two points' axes differ by 1e-7 rad per metre apart, far below
the precision of any such ellipse)."""
import numpy as np

from ..marginals.covariance import cluster_cofactors


def difference_covariance(q_aa, q_bb, q_ab):
    """The covariance (..., 3, 3) of the difference b - a of two points from their blocks:
    Q_aa + Q_bb - Q_ab - Q_ba (the module docstring's Q_rel)."""
    return q_aa + q_bb - q_ab - np.swapaxes(q_ab, -1, -2)


def relative_covariances(problem, result):
    """(pairs (P, 2) point indices, covariances (P, 3, 3) scaled by the variance factor) of the
    point pairs connected by active geodetic observations (station - target)."""
    geo = problem.geodetic
    st = result.structure
    if geo is None or st.clusters is None or not geo.active.any():
        return np.zeros((0, 2), dtype=np.int64), np.zeros((0, 3, 3))
    pairs = np.stack([geo.station[geo.active], geo.target[geo.active]], axis=1)
    pairs = np.unique(np.sort(pairs, axis=1), axis=0)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    cl = st.clusters
    c = cl.of_point[pairs[:, 0]]
    pairs = pairs[(c >= 0) & (c == cl.of_point[pairs[:, 1]])]
    return pairs, cluster_pair_covariances(problem, result, pairs)


def cluster_pair_covariances(problem, result, pairs):
    """Relative covariances (P, 3, 3), scaled by the variance factor, of point pairs (P, 2) of
    one geodetic network each (both points in the same cluster), from the network's full
    cofactor block (its entries at the pairs' rows and columns; for a network in the band its
    entries where they are on the band, by solves where not: engine.reduced.network_band)."""
    st = result.structure
    cl = st.clusters
    if not len(pairs):
        return np.zeros((0, 3, 3))
    z = result.slot_inverse if result.slot_inverse is not None else result.selected_inverse
    qcs = cluster_cofactors(st, z, result.inverses[1], result.normals.WC)
    m = len(problem.points.ids)
    fixed_unknown = np.zeros(len(cl.unknown_cluster), dtype=bool)
    fixed_unknown[:3 * m] = result.fixed.ravel()
    out = np.zeros((len(pairs), 3, 3))
    c = cl.of_point[pairs[:, 0]]
    k = st.cluster_group_of[c]
    pos = st.cluster_pos_in[c]
    la = cl.point_local[pairs[:, 0]][:, None] + np.arange(3)
    lb = cl.point_local[pairs[:, 1]][:, None] + np.arange(3)
    for g in np.unique(k):
        sel = np.flatnonzero(k == g)
        qc, p_ = qcs[g], pos[sel]
        a_, b_ = la[sel], lb[sel]
        if not isinstance(qc, np.ndarray):  # networks in the band: their entries, not Q_c
            qaa, qbb, qab = qc.pair_blocks(p_, a_, b_)
        else:                               # the entries of the networks' blocks (P, u, u)
            r = p_[:, None, None]
            qaa = qc[r, a_[:, :, None], a_[:, None, :]]
            qbb = qc[r, b_[:, :, None], b_[:, None, :]]
            qab = qc[r, a_[:, :, None], b_[:, None, :]]
        unknowns = st.cluster_groups[g].unknowns
        fa, fb = fixed_unknown[unknowns[p_[:, None], a_]], fixed_unknown[unknowns[p_[:, None], b_]]
        qaa = np.where(fa[:, :, None] | fa[:, None, :], 0.0, qaa)
        qbb = np.where(fb[:, :, None] | fb[:, None, :], 0.0, qbb)
        qab = np.where(fa[:, :, None] | fb[:, None, :], 0.0, qab)
        out[sel] = difference_covariance(qaa, qbb, qab)
    return (result.variance_factor or 1.0) * out


def chosen_pair_covariances(problem, result, pairs, solve):
    """Relative covariances (P, 3, 3), scaled by the variance factor, of any point pairs (P, 2)
    (indices): pairs of points outside geodetic networks by :func:`photo_pair_covariances` (exact
    for any two such points, whether they share photos or not), pairs inside one network by
    :func:`cluster_pair_covariances`. A pair across networks, or between a network point and
    another point, is an InputError of RELATIVE_PAIRS (not computed yet)."""
    from ..errors import InputError
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    cl = result.structure.clusters
    of = cl.of_point if cl is not None else np.full(len(problem.points.ids), -1)
    a, b = of[pairs[:, 0]], of[pairs[:, 1]]
    single, same = (a < 0) & (b < 0), (a >= 0) & (a == b)
    bad = np.flatnonzero(~(single | same))
    if len(bad):
        ids = problem.points.ids
        p, q = pairs[bad[0]]
        raise InputError("RELATIVE_PAIRS", f"pair {ids[p]}, {ids[q]}: its points are in different geodetic "
                                           "networks, or one in a network: their relative precision is not "
                                           "computed yet")
    out = np.zeros((len(pairs), 3, 3))
    if single.any():
        out[single] = photo_pair_covariances(problem, result, pairs[single], solve)
    if same.any():
        out[same] = cluster_pair_covariances(problem, result, pairs[same])
    return out


def distance_azimuth_precision(level, points_a, points_b, cov):
    """Distance d = |b - a|, and the standard deviations of the distance and of the azimuth
    t = atan2(dE, dN) of b - a (rad) from the relative covariances (P, 3, 3) in the level axes
    ``level`` (P, 3, 3) of the first points: s_d^2 = u' Q u with u the unit vector of b - a,
    s_t^2 = g' Q g with g = (dN, -dE, 0) / h^2 (the gradient of atan2 by the difference)."""
    d = np.asarray(points_b, dtype=float) - np.asarray(points_a, dtype=float)
    dist = np.linalg.norm(d, axis=1)
    dl = np.einsum("kij,kj->ki", level, d)
    u = dl / np.maximum(dist, 1e-300)[:, None]
    s_dist = np.sqrt(np.maximum(np.einsum("ki,kij,kj->k", u, cov, u), 0.0))
    h2 = np.maximum(dl[:, 0] ** 2 + dl[:, 1] ** 2, 1e-300)
    grad = np.stack([dl[:, 1] / h2, -dl[:, 0] / h2, np.zeros(len(dl))], axis=-1)
    s_az = np.sqrt(np.maximum(np.einsum("ki,kij,kj->k", grad, cov, grad), 0.0))
    return dist, s_dist, s_az


MAX_PHOTO_PAIRS = 20000     # neighbour pairs of points sharing photos computed at most
CHUNK = 1500                # points per multiple-right-hand-side solve


def neighbour_pairs(problem, result, limit=MAX_PHOTO_PAIRS):
    """Pairs of points outside geodetic networks that share a photo: every such point with its
    nearest neighbour among the points of its photos (by block-frame position); at most
    ``limit`` pairs, the shortest first. Returns ((P, 2) indices, number found before the limit)."""
    from scipy.spatial import cKDTree
    st = result.structure
    rays = problem.rays
    m = len(problem.points.ids)
    single = ~result.absent if result.absent is not None else np.ones(m, bool)
    if st.clusters is not None:
        single &= st.clusters.of_point < 0
    act = rays.active & single[rays.point]
    cand = np.flatnonzero(np.bincount(rays.point[act], minlength=m) >= 2)
    if len(cand) < 2:
        return np.zeros((0, 2), dtype=np.int64), 0
    xy = result.state.points[cand, :2]
    tree = cKDTree(xy)
    _, nn = tree.query(xy, k=min(6, len(cand)))
    import scipy.sparse as sp
    inc = sp.csr_matrix((np.ones(int(act.sum())), (rays.point[act], rays.photo[act])),
                        shape=(m, len(problem.photos.ids)))
    pairs = []
    done = np.zeros(len(cand), dtype=bool)       # the nearest neighbour that shares a photo
    for col in range(1, nn.shape[1]):
        a, b = cand, cand[nn[:, col]]
        share = ~done & (np.asarray(inc[a].multiply(inc[b]).sum(axis=1)).ravel() > 0)
        pairs.append(np.stack([a[share], b[share]], axis=1))
        done |= share
        if done.all():
            break
    pairs = np.unique(np.sort(np.concatenate(pairs), axis=1), axis=0)
    found = len(pairs)
    if found > limit:
        d = np.linalg.norm(result.state.points[pairs[:, 0]] - result.state.points[pairs[:, 1]], axis=1)
        pairs = pairs[np.argsort(d, kind="stable")[:limit]]
    return pairs, found


def photo_pair_covariances(problem, result, pairs, solve):
    """Relative covariances (P, 3, 3) of point pairs outside geodetic networks, scaled by the
    variance factor: Q_pp + Q_qq - Q_pq - Q_qp with Q_pq = Y_p' S^-1 Y_q (Y = W V^-1 of the
    points' rays), S^-1 Y_q from multiple-right-hand-side solves (``solve``: S^-1 b for
    ordered b) in chunks of CHUNK points; with global unknowns (engine.reduced.border) or
    networks numbered apart (engine.reduced.network_border) Q_pq gains H_p C^-1 H_q'."""
    st = result.structure
    rays = problem.rays
    n = len(problem.photos.ids)
    v_inv = result.inverses[0]
    W = result.normals.W
    scale = result.variance_factor or 1.0
    q_pt = result.point_cov / scale
    act = rays.active
    order = np.argsort(rays.point, kind="stable")
    start = np.r_[0, np.cumsum(np.bincount(rays.point, minlength=len(problem.points.ids)))]
    out = np.zeros((len(pairs), 3, 3))
    qs = np.unique(pairs[:, 1])
    for c0 in range(0, len(qs), CHUNK):
        chunk = qs[c0:c0 + CHUNK]
        col = {int(q): i for i, q in enumerate(chunk)}
        E = np.zeros((n, 6, 3 * len(chunk)))
        for i, q in enumerate(chunk):
            mine = order[start[q]:start[q + 1]]
            mine = mine[act[mine]]
            np.add.at(E[:, :, 3 * i:3 * i + 3], rays.photo[mine], np.matmul(W[mine], v_inv[q]))
        Z = st.from_ordered(solve(st.to_ordered(E)))                       # (n, 6, 3c)
        sel = np.flatnonzero(np.isin(pairs[:, 1], chunk))
        # rays of each pair's first point, flattened
        p = pairs[sel, 0]
        cnt = start[p + 1] - start[p]
        pair_of = np.repeat(np.arange(len(sel)), cnt)
        ray = order[np.concatenate([np.arange(start[a], start[a + 1]) for a in p])] if len(p) else np.zeros(0, int)
        keep = act[ray]
        pair_of, ray = pair_of[keep], ray[keep]
        y = np.matmul(W[ray], v_inv[rays.point[ray]])                     # (r, 6, 3)
        cols = 3 * np.array([col[int(q)] for q in pairs[sel, 1]])[pair_of][:, None] + np.arange(3)
        zq = Z[rays.photo[ray][:, None], :, cols]                          # (r, 3, 6)
        qpq = np.zeros((len(sel), 3, 3))
        np.add.at(qpq, pair_of, np.einsum("rsi,rjs->rij", y, zq))
        a, b = pairs[sel, 0], pairs[sel, 1]
        for terms in (getattr(result, "border", None), getattr(result, "network_border", None)):
            if terms is not None:         # the global unknowns' or border networks' rank-g term H_p C^-1 H_q'
                qpq += terms.point_pair_terms(a, b)
        out[sel] = difference_covariance(q_pt[a], q_pt[b], qpq)
    return scale * out
