"""Relative precision of points connected by geodetic observations: the covariance of the
coordinate difference q - p,
    Q_rel = Q_pp + Q_qq - Q_pq - Q_qp,
from the full cofactor block of their network (engine.covariance.cluster_cofactors), in the
level axes (east, north, up; the two points' axes differ by 1e-7 rad per metre apart, far below
the precision of any such ellipse)."""
import numpy as np

from .covariance import cluster_cofactors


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
        q = qcs[g][pos[sel]]                                           # (s, u, u)
        unk = st.cluster_groups[g].unknowns[pos[sel]]
        q = np.where(fixed_unknown[unk][:, :, None] | fixed_unknown[unk][:, None, :], 0.0, q)
        r = np.arange(len(sel))[:, None, None]
        qaa = q[r, la[sel][:, :, None], la[sel][:, None, :]]
        qbb = q[r, lb[sel][:, :, None], lb[sel][:, None, :]]
        qab = q[r, la[sel][:, :, None], lb[sel][:, None, :]]
        out[sel] = qaa + qbb - qab - np.swapaxes(qab, 1, 2)
    return pairs, (result.variance_factor or 1.0) * out
