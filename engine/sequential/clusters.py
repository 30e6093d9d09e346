"""The change of the geodetic cluster blocks when geodetic observations are switched on or off.

With P = W'W the weight matrix of the active geodetic observations (W their whitening:
1/sigma, or L^-1 of a correlated group's covariance restricted to its active members) and A,
l the design matrix and residuals at the base linearization, switching observations changes
the cluster normals by
    dN = A' (P_new - P_old) A,   dg = A' (P_new - P_old) l,   d(l'Pl) = l' (P_new - P_old) l,
non-zero only on the rows of the changed observations and of their correlated groups. The
sequential engine then treats each changed cluster like a changed point (engine.sequential.block).
"""
from dataclasses import dataclass

import numpy as np

from ..linearize.geodetic_block import whitening


@dataclass
class ClusterChange:
    group: int               # index into structure.cluster_groups
    pos: int                 # cluster's position in the group
    dN: np.ndarray           # (u, u) local numbering
    dg: np.ndarray           # (u,)


def weight_matrix(obs):
    """P = W'W of the active observations (sparse k x k)."""
    w = whitening(obs)
    return (w.T @ w).tocsr()


def weight_change(obs, on, off):
    """(rows, dP) of switching ``on`` / ``off`` (indices; the flags of ``obs`` are restored):
    the observations whose weights change (with their correlated groups' members) and
    P_new - P_old on them (sparse, rows x rows)."""
    p_old = weight_matrix(obs)
    before = obs.active.copy()
    try:
        obs.active[on] = True
        obs.active[off] = False
        p_new = weight_matrix(obs)
    finally:
        obs.active[:] = before
    dp = (p_new - p_old).tocsr()
    dp.eliminate_zeros()
    rows = np.unique(dp.nonzero()[0])
    return rows, dp[rows][:, rows]


def cluster_changes(obs, on, off, A, resid, structure, fixed_unknown):
    """([ClusterChange], d(l'Pl)) of switching ``on`` / ``off`` (indices; the flags of ``obs``
    are restored) at the base (A, resid raw, not whitened). None when the change does not stay
    inside the base's clusters (an observation joining two clusters, or a point of none): the
    cluster structure itself changes then."""
    rows, dp = weight_change(obs, on, off)
    if not len(rows):
        return [], 0.0
    a = A[rows]
    lr = resid[rows]
    dn = (a.T @ dp @ a).tocoo()
    dg = a.T @ (dp @ lr)
    dlpl = float(lr @ (dp @ lr))
    cl = structure.clusters
    cols = np.unique(a.nonzero()[1])
    uc = cl.unknown_cluster[cols]
    if (uc < 0).any() or np.any(cl.unknown_cluster[dn.row] != cl.unknown_cluster[dn.col]):
        return None
    out = []
    for c in np.unique(uc):
        k, pos = int(structure.cluster_group_of[c]), int(structure.cluster_pos_in[c])
        u = int(structure.group_u[k])
        sel = cl.unknown_cluster[dn.row] == c
        block = np.zeros((u, u))
        np.add.at(block, (cl.unknown_local[dn.row[sel]], cl.unknown_local[dn.col[sel]]), dn.data[sel])
        vec = np.zeros(u)
        mine = cols[uc == c]
        vec[cl.unknown_local[mine]] = dg[mine]
        f = fixed_unknown[structure.cluster_groups[k].unknowns[pos]]
        block[f, :] = 0.0
        block[:, f] = 0.0
        vec[f] = 0.0
        out.append(ClusterChange(k, pos, block, vec))
    return out, dlpl
