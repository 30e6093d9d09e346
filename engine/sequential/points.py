"""One point's part of the normal equations, formed anew for the points whose observations
change, and its contribution to the reduced camera system.

A point p with its active rays a contributes to S and r
    S_p = blockdiag_a(B_a' P_a B_a) - W_p V_p^-1 W_p',   r_p = (B_a' P_a l_a)_a - W_p V_p^-1 g_p
(W_p stacks W_a = B_a' P_a C_a; V_p = sum_a C_a' P_a C_a + control weights): the blocks with
engine.linearize.normals, the elimination with engine.reduced.schur.elimination.
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..linearize.kinds import ControlPoints
from ..linearize.normals import add_control, hold_fixed, whitened_rays
from ..reduced.schur import elimination
from .factor import Change
from .growable import appended, with_room


@dataclass(frozen=True)
class PointPart:
    """Normal-equation blocks of one point with its current active observations."""
    rays: np.ndarray          # its active rays
    photos: np.ndarray        # their photos
    U: np.ndarray             # (r, 6, 6) B' P B per ray
    W: np.ndarray             # (r, 6, 3) B' P C per ray
    g_photo: np.ndarray       # (r, 6) B' P l per ray
    V: np.ndarray             # (3, 3)
    g: np.ndarray             # (3,)
    lpl: float                # l'Pl of its observations
    n_obs: int
    fixed: np.ndarray         # (3,) components held fixed
    empty: bool               # no observation at all
    determined: bool          # V positive definite

    @property
    def takes_part(self):
        return not self.empty and self.determined

    def counted(self):
        """(l'Pl, observations, unknowns) it adds to the adjustment: none when it takes no part."""
        if not self.determined:
            return 0.0, 0, 0
        return self.lpl, self.n_obs, 3 - int(self.fixed.sum())


class ObservationIndex:
    """The rays and control rows of every point, as slices of sorted index arrays."""

    def __init__(self, problem, m):
        cnt = np.bincount(problem.rays.point, minlength=m)
        self.ray_start = np.r_[0, np.cumsum(cnt)].astype(np.int64)
        self.rays_by_point = np.argsort(problem.rays.point, kind="stable")
        ccnt = np.bincount(problem.control.point, minlength=m)
        self.ctrl_start = np.r_[0, np.cumsum(ccnt)].astype(np.int64)
        self.ctrl_by_point = np.argsort(problem.control.point, kind="stable")

    def rays_of(self, p):
        return self.rays_by_point[self.ray_start[p]:self.ray_start[p + 1]]

    def control_of(self, p):
        return self.ctrl_by_point[self.ctrl_start[p]:self.ctrl_start[p + 1]]

    def rays_of_all(self, points):
        return np.concatenate([self.rays_of(p) for p in points]) if len(points) else np.zeros(0, int)


def point_part(problem, lin, ray_weight, index, p):
    """The :class:`PointPart` of point p: its active rays (weights ``ray_weight`` (k, 2)) and
    control rows at the linearization ``lin``."""
    rays, ctrl = problem.rays, problem.control
    mine = index.rays_of(p)
    act = mine[rays.active[mine]]
    rb, rc, wr = whitened_rays(lin.jac_photo[act], lin.jac_point[act], lin.residual[act], ray_weight[act])
    U = np.matmul(np.swapaxes(rb, 1, 2), rb)
    W = np.matmul(np.swapaxes(rb, 1, 2), rc)
    g_photo = np.einsum("kri,kr->ki", rb, wr)
    V = np.einsum("kri,krj->ij", rc, rc)[None]
    g = np.einsum("kri,kr->i", rc, wr)[None]
    lpl = float(np.sum(wr ** 2))
    rows = index.control_of(p)
    weight, fix_rows = ControlPoints.weights(problem, rows)
    lpl += add_control(V, g, np.zeros(len(rows), dtype=np.int64), weight, lin.control_residual[rows])
    fixed = fix_rows.any(axis=0) if len(rows) else np.zeros(3, dtype=bool)
    hold_fixed(W, V, g, fixed[None], np.zeros(len(act), dtype=np.int64))
    n_obs = 2 * len(act) + int(np.count_nonzero(weight))
    empty = n_obs == 0 and not fixed.any()
    ev = np.linalg.eigvalsh(V[0])
    determined = not empty and ev[0] > 1e-9 * max(ev[-1], 1e-300)
    return PointPart(act, rays.photo[act], U, W, g_photo, V[0], g[0], lpl, n_obs, fixed, empty,
                     bool(determined))


def contribution(part):
    """(photos (k,), D (6k, 6k), r (6k,)) of a point to the reduced system (zero when it takes
    no part)."""
    photos, inv = np.unique(part.photos, return_inverse=True)
    k = len(photos)
    D = np.zeros((k, 6, k, 6))
    r = np.zeros((k, 6))
    if not part.takes_part:
        return photos, D.reshape(6 * k, 6 * k), r.ravel()
    v_inv = np.linalg.inv(part.V)
    Wp = np.zeros((k, 6, 3))
    np.add.at(Wp, inv, part.W)
    np.add.at(D, (inv, slice(None), inv), part.U)
    D = D.reshape(6 * k, 6 * k)
    np.add.at(r, inv, part.g_photo)
    zz, wg = elimination(Wp.reshape(6 * k, 3), np.linalg.cholesky(v_inv), part.g)
    return photos, D - zz, r.ravel() - wg


def point_change(old, new):
    """The :class:`Change` of a point's contribution from ``old`` to ``new`` (PointParts)."""
    ph0, d0, r0 = contribution(old)
    ph1, d1, r1 = contribution(new)
    photos = np.union1d(ph0, ph1)
    k = len(photos)
    D = np.zeros((6 * k, 6 * k))
    dr = np.zeros((k, 6))
    i0, i1 = np.searchsorted(photos, ph0), np.searchsorted(photos, ph1)
    j0 = (i0[:, None] * 6 + np.arange(6)).ravel()
    j1 = (i1[:, None] * 6 + np.arange(6)).ravel()
    D[np.ix_(j1, j1)] += d1
    D[np.ix_(j0, j0)] -= d0
    dr[i1] += r1.reshape(-1, 6)
    dr[i0] -= r0.reshape(-1, 6)
    return Change(photos, D, dr)


def _index_dtype(nnz, columns):
    """The index dtype scipy keeps for a CSR matrix of ``nnz`` entries and ``columns`` columns
    (int32 when they fit: it would convert them otherwise)."""
    return np.int32 if max(nnz, columns) < 2 ** 31 - 1 else np.int64


class CouplingOperator:
    """The sparse Y' (3m x 6n, columns in ordering positions) of the couplings Y_a = W_a V_p^-1
    of all rays: T = Y' K sums Y_a' K_j(a) over the rays of every point in one product, and
    dx_p = V_p^-1 g_p - (Y' dx)_p. Its data follow the rays, so that the blocks of changed rays
    are written in place."""

    def __init__(self, problem, structure, index, couplings, m, n):
        rays = problem.rays
        k = len(rays.photo)
        order = index.rays_by_point
        cnt = np.diff(index.ray_start)
        # entries of row (p, i): for each ray a of p (in order), c = 0..5
        ray_rank = np.empty(k, dtype=np.int64)
        ray_rank[order] = np.arange(k) - np.repeat(index.ray_start[:-1], cnt)
        row_start = np.r_[0, np.cumsum(np.repeat(6 * cnt, 3))].astype(np.int64)
        a = np.arange(k)[:, None, None]
        c = np.arange(6)[None, :, None]
        i = np.arange(3)[None, None, :]
        pos = row_start[3 * rays.point[a] + i] + 6 * ray_rank[a] + c               # (k, 6, 3)
        self.positions = with_room(pos)
        indices = np.empty(18 * k, dtype=np.int64)
        indices[pos.ravel()] = np.broadcast_to(6 * structure.pos[rays.photo][:, None, None] + c,
                                               pos.shape).ravel()
        data = np.empty(18 * k)
        data[pos.ravel()] = couplings.ravel()
        # with room for the rays of new points (with_new_points), in scipy's index dtype
        itype = _index_dtype(18 * k, 6 * n)
        self.matrix = sp.csr_matrix((with_room(data), with_room(indices.astype(itype)),
                                     with_room(row_start.astype(itype))), shape=(3 * m, 6 * n), copy=False)

    def with_new_points(self, problem, structure, index, couplings, m_old, m, n):
        """The operator after rays of new points only (points m_old.. m-1, each ray appended
        after the existing ones) joined: their rows appended to the CSR arrays, the existing
        entries where they were; None when other rays joined too (then build it anew)."""
        rays = problem.rays
        k_old = len(self.positions)
        new = np.arange(k_old, len(rays.photo))
        if n * 6 != self.matrix.shape[1] or not len(new) or rays.point[new].min() < m_old \
                or rays.point[:k_old].max(initial=-1) >= m_old:
            return None
        cnt = np.diff(index.ray_start)[m_old:m]                          # rays of each new point
        ray_rank = np.empty(len(new), dtype=np.int64)
        order = index.rays_by_point[index.ray_start[m_old]:] - k_old     # the new rays by point
        ray_rank[order] = np.arange(len(new)) - np.repeat(index.ray_start[m_old:m] - index.ray_start[m_old], cnt)
        nnz = self.matrix.indptr[-1]
        row_start = nnz + np.r_[0, np.cumsum(np.repeat(6 * cnt, 3))].astype(np.int64)
        a = np.arange(len(new))[:, None, None]
        c = np.arange(6)[None, :, None]
        i = np.arange(3)[None, None, :]
        pos = row_start[3 * (rays.point[new][:, None, None] - m_old) + i] + 6 * ray_rank[a] + c
        indices = np.empty(18 * len(new), dtype=np.int64)
        indices[pos.ravel() - nnz] = np.broadcast_to(6 * structure.pos[rays.photo[new]][:, None, None] + c,
                                                     pos.shape).ravel()
        data = np.empty(18 * len(new))
        data[pos.ravel() - nnz] = couplings[new].ravel()
        out = CouplingOperator.__new__(CouplingOperator)
        out.positions = appended(self.positions, pos)
        itype = _index_dtype(nnz + len(data), 6 * n)
        out.matrix = sp.csr_matrix((appended(self.matrix.data, data),
                                    appended(self.matrix.indices.astype(itype, copy=False), indices.astype(itype)),
                                    appended(self.matrix.indptr.astype(itype, copy=False), row_start[1:].astype(itype))),
                                   shape=(3 * m, 6 * n), copy=False)
        return out

    def set_rays(self, rays, couplings):
        """New couplings (r, 6, 3) of ``rays``."""
        self.matrix.data[self.positions[rays].ravel()] = couplings.ravel()

    def __matmul__(self, x):
        return self.matrix @ x
