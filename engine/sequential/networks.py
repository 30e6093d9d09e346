"""Geodetic networks in the sequential engine: a network (cluster of points eliminated together,
engine.linearize.geodetic_block) is one "point" of the reduced system.

Geodetic observations switched inside it change its block VC by A' dP A
(engine.sequential.clusters); image measurements of its points change VC, its photo couplings
WC and the photos' own blocks. Its contribution -WC' VC^-1 WC changes accordingly
(engine.reduced.schur.elimination) and goes into the same Woodbury correction as the points'.
"""
from dataclasses import dataclass

import numpy as np

from ..errors import UndeterminedError
from ..marginals.covariance import cofactors_by_solve
from ..reduced.schur import elimination
from .factor import Change


@dataclass
class NetworkDelta:
    """The change of one network's blocks, accumulated over the observations switched."""
    group: int                # index into structure.cluster_groups
    pos: int                  # the network's position in its group
    dVC: np.ndarray           # (u, u)
    dgC: np.ndarray           # (u,)
    dWC: np.ndarray           # (n, 6, u) couplings to the group's photos
    dU: np.ndarray            # (n, 6, 6) the photos' own blocks
    dg_photo: np.ndarray      # (n, 6)
    lpl: float = 0.0
    n_obs: int = 0


@dataclass(frozen=True)
class NetworkUpdate:
    """The new blocks of a changed network and the change of its contribution."""
    delta: NetworkDelta
    VC: np.ndarray
    inverse: np.ndarray
    gC: np.ndarray
    WC: np.ndarray            # None for a network no photo sees
    change: Change            # None for a network no photo sees


def geodetic_changes(block, on, off):
    """engine.sequential.clusters.cluster_changes for the block, or None (re-adjust)."""
    from .clusters import cluster_changes
    st = block.structure
    if st.clusters is None or block.grown:
        return None
    A, resid = block.geodetic_base()
    fixed_unknown = np.zeros(len(st.clusters.unknown_cluster), dtype=bool)
    fixed_unknown[:3 * block.m] = block.fixed.ravel()
    return cluster_changes(block.problem.geodetic, on, off, A, resid, st, fixed_unknown)


def rays_in_network_photos(block, rays):
    """Whether every ray (of network points) is in a photo its network's block couples to."""
    st = block.structure
    cl = st.clusters
    for a in rays:
        c = cl.of_point[block.problem.rays.point[a]]
        g = st.cluster_groups[st.cluster_group_of[c]]
        if not g.n or block.problem.rays.photo[a] not in g.photos[st.cluster_pos_in[c]]:
            return False
    return True


def network_deltas(block, geodetic, net, old, new):
    """Per changed network its :class:`NetworkDelta`, from geodetic changes (ClusterChange) and
    from the image measurements of its points (old/new PointParts of the points ``net``)."""
    st = block.structure
    cl = st.clusters
    rays = block.problem.rays
    acc = {}

    def entry(c):
        if c not in acc:
            k, pos = int(st.cluster_group_of[c]), int(st.cluster_pos_in[c])
            g = st.cluster_groups[k]
            acc[c] = NetworkDelta(k, pos, np.zeros((g.u, g.u)), np.zeros(g.u), np.zeros((g.n, 6, g.u)),
                                  np.zeros((g.n, 6, 6)), np.zeros((g.n, 6)))
        return acc[c]
    for ch in geodetic:
        e = entry(int(st.cluster_groups[ch.group].clusters[ch.pos]))
        e.dVC += ch.dN
        e.dgC += ch.dg
    for p in net:
        e = entry(int(cl.of_point[p]))
        loc = cl.point_local[p] + np.arange(3)
        photos = st.cluster_groups[e.group].photos[e.pos]
        order = np.argsort(photos)
        for part, sign in ((old[p], -1.0), (new[p], 1.0)):
            e.dVC[np.ix_(loc, loc)] += sign * part.V
            e.dgC[loc] += sign * part.g
            e.lpl += sign * part.lpl
            e.n_obs += int(sign) * part.n_obs
            if len(part.rays):
                slot = order[np.searchsorted(photos[order], rays.photo[part.rays])]
                np.add.at(e.dWC, (slot, slice(None), slice(loc[0], loc[0] + 3)), sign * part.W)
                np.add.at(e.dU, slot, sign * part.U)
                np.add.at(e.dg_photo, slot, sign * part.g_photo)
    return list(acc.values())


def network_update(block, e):
    """The :class:`NetworkUpdate` of a :class:`NetworkDelta`: new VC, its inverse, gC, WC, and
    the change of the contribution, blockdiag(dU) - (WC' VC^-1 WC)_new + (WC' VC^-1 WC)_old;
    UndeterminedError when the network would not be determined."""
    k, pos = e.group, e.pos
    g = block.structure.cluster_groups[k]
    nm = block.normals
    vc_old, g_old = nm.VC[k][pos], nm.gC[k][pos]
    vc_new, g_new = vc_old + e.dVC, g_old + e.dgC
    ev = np.linalg.eigvalsh(0.5 * (vc_new + vc_new.T))
    if ev[0] <= 1e-9 * max(ev[-1], 1e-300):
        cl = block.structure.clusters
        ids = block.problem.points.ids[np.flatnonzero(cl.of_point == g.clusters[pos])]
        raise UndeterminedError(
            "switching these observations off would leave points "
            + ", ".join(str(i) for i in ids[:8]) + " (tied by geodetic observations) "
            "undetermined; the update was not applied")
    inv_old, inv_new = block.vc_inv[k][pos], np.linalg.inv(vc_new)
    if not g.n:
        return NetworkUpdate(e, vc_new, inv_new, g_new, None, None)
    wc_new = nm.WC[k][pos] + e.dWC
    wo, wn = nm.WC[k][pos].reshape(6 * g.n, g.u), wc_new.reshape(6 * g.n, g.u)
    zz_old, wg_old = elimination(wo, np.linalg.cholesky(inv_old), g_old)
    zz_new, wg_new = elimination(wn, np.linalg.cholesky(inv_new), g_new)
    D4 = (zz_old - zz_new).reshape(g.n, 6, g.n, 6)
    D4[np.arange(g.n), :, np.arange(g.n), :] += e.dU
    dr = (e.dg_photo.ravel() + wg_old - wg_new).reshape(g.n, 6)
    return NetworkUpdate(e, vc_new, inv_new, g_new, wc_new, Change(g.photos[pos], D4.reshape(6 * g.n, 6 * g.n), dr))


def commit_networks(block, updates, dlpl, dn_obs, net=(), old=None, new=None):
    """The changed networks' blocks into the block's normals, and the photo blocks and ray
    couplings of the network points ``net`` (for refactorizing)."""
    nm = block.normals
    rays = block.problem.rays
    for u in updates:
        k, pos = u.delta.group, u.delta.pos
        g_old, inv_old = nm.gC[k][pos], block.vc_inv[k][pos]
        block.eliminated_cost += float(u.gC @ u.inverse @ u.gC - g_old @ inv_old @ g_old)
        nm.VC[k][pos], block.vc_inv[k][pos], nm.gC[k][pos] = u.VC, u.inverse, u.gC
        if u.WC is not None:
            nm.WC[k][pos] = u.WC
        block.lpl += u.delta.lpl
        block.n_obs += u.delta.n_obs
    for p in net:
        nm.W[block.index.rays_of(p)] = 0.0
        nm.W[new[p].rays] = new[p].W
        for part, sign in ((old[p], -1.0), (new[p], 1.0)):
            if len(part.rays):
                np.add.at(nm.U, rays.photo[part.rays], sign * part.U)
                np.add.at(nm.g_photo, rays.photo[part.rays], sign * part.g_photo)
    block.lpl += dlpl
    block.n_obs += dn_obs


def recompute_network_cofactors(block, updates):
    """Q_c = VC^-1 + Y' S^-1 Y, Y = WC VC^-1 (per photo), for the changed networks, into the
    block's point and set cofactors."""
    st, m = block.structure, block.m
    cof = block.cofactors
    for u in updates:
        k, pos = u.delta.group, u.delta.pos
        g = st.cluster_groups[k]
        q = u.inverse.copy()
        if g.n:
            E = np.zeros((block.n, 6, g.u))
            E[g.photos[pos]] = block.normals.WC[k][pos] @ u.inverse
            # the photos' full covariance: with networks numbered apart S^-1 + K C^-1 K'
            solve = block.solve if block.network_border is None else block.network_border.full_solve
            q = cofactors_by_solve(st, solve, E, u.inverse[None], g.u)[0][0]
        unk = g.unknowns[pos]
        pt = np.flatnonzero(unk < 3 * m)
        for a in range(0, len(pt), 3):
            p = unk[pt[a]] // 3
            cof.point[p] = q[np.ix_(pt[a:a + 3], pt[a:a + 3])]
            if block.fixed[p].any():
                f = block.fixed[p]
                cof.point[p][f[:, None] | f[None, :]] = 0.0
        sets = np.flatnonzero(unk >= 3 * m)
        cof.sets[unk[sets] - 3 * m] = q[sets, sets]
