"""Separability of the largest test from its neighbours': the correlation of the w-tests of
two observations of the same point (Förstner 1983; Baarda's w-tests are correlated through
the residuals' cofactors, rho_ab = Q_vv,ab / sqrt(Q_vv,aa Q_vv,bb), Q_vv,ab = -A_a Q_xx A_b'
for two observations a, b).

For two rays a, b of a point p (photos j_a, j_b; rows [B C]) the cross term is
    A_a Q A_b' = B_a Q_jajb B_b' + B_a Q_jap C_b' + C_a Q_pjb B_b' + C_a Q_pp C_b',
and with the point's control c (rows I on p, in the level axes) A_a Q A_c' = B_a Q_jap + C_a Q_pp:
all from the blocks of S^-1 between the point's photos (on the band of the selected inverse),
as engine.marginals.covariance forms the point's own cofactors. Blocks with global unknowns
(their rank-g terms) are not covered yet: no correlations then.
"""
from dataclasses import replace

import numpy as np

from ..marginals.covariance import both_orientations, cofactors_from_inverse, inverse_times_couplings
from ..marginals.marginals import Marginals

RHO_SEPARABLE = 0.9     # |rho| above which two tests are reported as not separable


def _point_blocks(result, p):
    """(rays (n,), Z (n, n, 6, 6) photo blocks of S^-1, Q_jp (n, 6, 3), Q_pp (3, 3)) of point p,
    or None when it is not eliminated on its own (a point of a geodetic network)."""
    st = result.structure
    for g in st.groups:
        pos = np.flatnonzero(g.points == p)
        if len(pos):
            pos = pos[:1]
            break
    else:
        return None
    marg = Marginals.of_result(result)
    both = both_orientations(st, marg.z)
    v_inv = result.inverses[0][g.points[pos]]
    y = np.matmul(result.normals.W[g.rays[pos]], v_inv[:, None])          # (1, n, 6, 3)
    zy = inverse_times_couplings(st, both, replace(g, full_slot=g.full_slot[pos], full_trans=g.full_trans[pos]), y)
    z = both[g.full_slot[pos] + st.n_slots * g.full_trans[pos]][0]          # (n, n, 6, 6)
    q_pp = cofactors_from_inverse(v_inv, y, zy)[0]
    return g.rays[pos][0], z, -zy[0], 0.5 * (q_pp + q_pp.T)


def correlations(problem, result, stats, kind, i):
    """[(kind, index, rho)] of the tested component (the larger |w|) of observation ``i`` (an
    image measurement or a control row) with every tested component of the other active
    observations of its point (its rays and its control), the largest |rho| per observation."""
    if getattr(result, "border", None) is not None or kind not in ("image", "control"):
        return []
    rays, ctrl, lin = problem.rays, problem.control, result.linearization
    p = int(rays.point[i]) if kind == "image" else int(ctrl.point[i])
    blocks = _point_blocks(result, p)
    if blocks is None:
        return []
    point_rays, z, q_jp, q_pp = blocks
    B, C = lin.jac_photo[point_rays], lin.jac_point[point_rays]            # (n, 2, 6), (n, 2, 3)
    active = rays.active[point_rays]
    # cross cofactors A_a Q A_b' of the point's rays (n, n, 2, 2) and with its control (n, 2, 3)
    m_rr = (np.einsum("ari,abij,bsj->abrs", B, z, B) + np.einsum("ari,aij,bsj->abrs", B, q_jp, C)
            + np.einsum("ari,bji,bsj->abrs", C, q_jp, B) + np.einsum("ari,ij,bsj->abrs", C, q_pp, C))
    m_rc = np.einsum("ari,aij->arj", B, q_jp) + np.einsum("ari,ij->arj", C, q_pp)
    qvv_r = stats.ray_qvv[point_rays]                                        # (n, 2, 2)
    comp = ctrl.components() & (ctrl.sigma > 0) & ctrl.active[:, None]
    rows = [int(c) for c in np.flatnonzero((ctrl.point == p) & comp.any(axis=1))]
    # the residuals' cofactors of the point's tested components: rays' (r, comp), control's
    items = [("image", int(a), c, qvv_r[n, c, c]) for n, a in enumerate(point_rays) if active[n]
             for c in range(2) if np.isfinite(stats.ray_w[a, c])]
    items += [("control", c_row, c, ctrl.sigma[c_row, c] ** 2 - q_pp[c, c]) for c_row in rows
              for c in range(3) if comp[c_row, c] and np.isfinite(stats.control_w[c_row, c])]
    where = {int(a): n for n, a in enumerate(point_rays)}

    def cross(x, y):
        (kx, ix, cx, _), (ky, iy, cy, _) = x, y
        if kx == "image" and ky == "image":
            return -m_rr[where[ix], where[iy], cx, cy]
        if kx == "image":
            return -m_rc[where[ix], cx, cy]
        if ky == "image":
            return -m_rc[where[iy], cy, cx]
        return -q_pp[cx, cy] if ix != iy else np.nan
    w = stats.ray_w[i] if kind == "image" else stats.control_w[i]
    c_i = int(np.nanargmax(np.abs(w)))
    me = next((x for x in items if x[0] == kind and x[1] == i and x[2] == c_i), None)
    if me is None:
        return []
    best = {}
    for other in items:
        if (other[0], other[1]) == (kind, i):
            continue
        rho = cross(me, other) / np.sqrt(me[3] * other[3])
        key = (other[0], other[1])
        if np.isfinite(rho) and abs(rho) > abs(best.get(key, 0.0)):
            best[key] = float(rho)
    return [(k, j, rho) for (k, j), rho in best.items()]
