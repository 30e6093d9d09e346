"""Switches in a block whose geodetic networks are numbered apart as the border of the reduced
system (engine.reduced.network_border): linear sequential updates of the arrowhead
    N = [S  E; E'  V_C],   C = V_C - E' S^-1 E,
kept as a Woodbury chain on S (the block's factor) and one on C over the base's Cholesky factor
of C (refined iteratively: C mixes metres and radians), with E and V_C current and sparse.

Every change of N is U diag(lam) U' on some rows (the low-rank factors of the change), and the
full inverse follows one Woodbury correction
    N+^-1 = N^-1 - Z M^-1 Z',   Z = N^-1 U,   M = diag(1/lam) + U' Z,
refused (UndeterminedError, nothing changed) when M's inertia is not lam's (Haynsworth: N+
would not be positive definite). Its θθ block C+^-1 = C^-1 - Z_θ M^-1 Z_θ' is the correction of
C's chain; S's chain takes the change's photo part. Three kinds of change:
    geodetic observations among the border's unknowns   U = [0; A' F]   (dP = F diag(lam) F')
    image measurements, control and photo observations   U = [U_s; 0]   (S's change after the
      of points outside the border                                       points' elimination)
    image measurements and control of the border's       U on the rays' photos and the points'
      own points                                          columns: S, E and V_C change together
Then, with K = S^-1 E (never formed: K v = S^-1 (E v), one banded solve),
    dθ = C+^-1 (g_C - K' r),   dx = S+^-1 (r - E dθ),
    v'Pv = l'Pl - sum_p g_p' V_p^-1 g_p - r' dx - g_C' dθ
(the minimum of the linearized problem), and every cofactor follows -Z M^-1 Z': photos and the
slots by Z_x, the border's points and sets by Z_θ, the other points through their couplings
(engine.sequential.cofactors.downdate_untouched with Z_x), the changed points anew by the
photos' full covariance (:meth:`SequentialNetworkBorder.full_solve`). Costs per switch: one or
two passes over C's factor (g^2 each), a few banded solves with q columns, the couplings'
sparse products; never C itself, nor K.
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import UndeterminedError
from ..reduced.network_border import reduce_networks, scatter_networks
from .clusters import weight_change
from .factor import Change, UpdatedFactor, WoodburyCorrection, correction_columns, low_rank_factors


REFINEMENTS = 3      # iterative refinements of a border solve at most
REFINED = 2e-12      # relative residual |C+ d - h| / |h| at which refinement stops
PAIR_CHUNK = 500     # point pairs per product of their relative terms


class _RefinedChain(UpdatedFactor):
    """The chain of corrections of C over its base factor (Cholesky, backward stable), whose
    solves are refined iteratively where needed (Wilkinson: d -= C+^-1 (C+ d - h), the product
    C+ d by ``c_times``): C mixes metres and radians (condition 1e9 and more), and the
    Woodbury corrections lose digits that a refinement wins back."""

    def __init__(self, factor, c_times):
        super().__init__(factor, len(factor.scale))
        self._c_times = c_times

    def solve(self, b):
        return self.refine(super().solve(b), b)

    def refine(self, d, b):
        """d refined as a solution of C+ d = b (the whole chain), until the residual reaches
        REFINED or stops falling by half (the floor of the product C+ d itself, through S's
        chain), at most REFINEMENTS times."""
        scale = max(float(np.linalg.norm(b)), 1e-300)
        last = np.inf
        for _ in range(REFINEMENTS):
            rho = self._c_times(d) - b
            size = float(np.linalg.norm(rho))
            if size <= REFINED * scale or size > 0.5 * last:
                break
            last = size
            d = d - super().solve(rho)
        return d


def _low_rank(U, lam):
    """U diag(lam) U' as a sparse matrix (U's rows nonzero only at the unknowns it involves)."""
    Us = sp.csr_matrix(U)
    return Us @ sp.diags(lam) @ Us.T


def _block_diagonal(blocks):
    """(k b, k b) block diagonal of (k, b, b) blocks."""
    k, b = blocks.shape[0], blocks.shape[1]
    out = np.zeros((k, b, k, b))
    out[np.arange(k), :, np.arange(k), :] = blocks
    return out.reshape(k * b, k * b)


@dataclass(frozen=True)
class BorderSwitch:
    """The change of the border's blocks by a switch of geodetic observations."""
    U: np.ndarray             # (g, q) dV_C = U diag(lam) U'
    lam: np.ndarray
    dg: np.ndarray            # (g,) change of g_C
    dlpl: float               # change of l'Pl
    points: np.ndarray        # the points the changed observations involve


class SequentialNetworkBorder:
    """The border networks of a sequential block (module docstring): from its base (a result
    with covariances: its ``network_border`` terms), C's chain, the current E, V_C and g_C, the
    full inverse's corrections since."""

    def __init__(self, block, result):
        st = block.structure
        self.terms = terms = result.network_border
        self.columns = terms.columns
        reduced = reduce_networks(st, block.normals, self.columns)
        self.E, self.V_C = reduced.S_x, reduced.S_t
        self.g_c = reduced.r_t.copy()
        g = self.columns.size
        self.chain = _RefinedChain(terms.factor, self.c_times)
        self.solve = block.solve                               # S^-1 of the block's current chain
        self.d_theta = np.zeros(g)
        self.column_of = np.full(3 * block.m + block.problem.n_sets, -1)
        self.column_of[self.columns.unknown] = np.arange(g)
        # the full inverse's corrections N+^-1 = N^-1 - Z M^-1 Z' ((Z_x, Z_θ, M^-1) each)
        self.full_corrections = []
        u = self.columns.unknown
        self.points = np.unique(u[u < 3 * block.m] // 3)
        self.is_border_point = np.zeros(block.m, dtype=bool)
        self.is_border_point[self.points] = True
        self.point_rows = terms.row[3 * self.points[:, None] + np.arange(3)]
        self.set_cols = np.flatnonzero(u >= 3 * block.m)

    # -- K = S^-1 E, never formed ----------------------------------------------------------------------
    def k_times(self, v):
        """K v = S^-1 (E v) (ordered rows) for v (g,) or (g, q)."""
        return self.solve(self.E @ v)

    def k_transpose_times(self, b):
        """K' b = E' S^-1 b for ordered b."""
        return self.E.T @ self.solve(b)

    # -- a switch --------------------------------------------------------------------------------
    def switch(self, block, on, off):
        """The :class:`BorderSwitch` of switching geodetic observations ``on`` / ``off`` (the
        flags of the problem are restored), or None when a changed observation involves an
        unknown outside the border (the structure changes: re-adjust)."""
        A, resid = block.geodetic_base()
        rows, dp = weight_change(block.problem.geodetic, on, off)
        g = self.columns.size
        if not len(rows):
            return BorderSwitch(np.zeros((g, 0)), np.zeros(0), np.zeros(g), 0.0, np.zeros(0, dtype=np.int64))
        dp = dp.toarray()
        a = A[rows].tocoo()
        col = self.column_of[a.col]
        if (col < 0).any():
            return None
        fixed = np.zeros(len(self.column_of), dtype=bool)
        fixed[:3 * block.m] = block.fixed.ravel()
        keep = ~fixed[a.col]                # fixed components take no change
        a_c = sp.csr_matrix((a.data[keep], (a.row[keep], col[keep])), shape=(len(rows), g))
        lr = resid[rows]
        F, lam = low_rank_factors(dp)
        U = np.asarray(a_c.T @ F)
        pts = np.unique(a.col[a.col < 3 * block.m] // 3)
        return BorderSwitch(U, lam, np.asarray(a_c.T @ (dp @ lr)).ravel(), float(lr @ dp @ lr), pts)

    def apply(self, block, change):
        """C -> C + U diag(lam) U' as one correction of the chain (UndeterminedError, nothing
        changed, when the networks would not be determined), then the solution and every
        cofactor (module docstring). Returns the rank."""
        if not len(change.lam):
            return 0
        # C^-1 [U, h] in one pass over C's factor (it is read once per pass, whatever the
        # columns), then C+^-1 h = y - Kc M^-1 U' y (Woodbury, y = C^-1 h), refined
        k_r = self.k_transpose_times(block.rhs)
        h = self.g_c + change.dg - k_r
        Y = self.chain.solve(np.column_stack([change.U, h]))
        try:
            corr = self.chain.correct(change.U, change.lam, K=Y[:, :-1])
        except UndeterminedError:
            raise UndeterminedError(self._undetermined(block, change.points)) from None
        self.g_c = self.g_c + change.dg
        self.V_C = (self.V_C + _low_rank(change.U, change.lam)).tocsr()
        y = Y[:, -1]
        self.d_theta = self.chain.refine(y - corr.K @ (corr.m_inv @ (change.U.T @ y)), h)
        block.dx_photo = block.structure.from_ordered(block.solve(block.rhs - self.E @ self.d_theta))
        # the full inverse's columns N^-1 [0; U] = [-K Kc; Kc]
        self._downdate(block, -self.k_times(corr.K), corr.K, corr.m_inv)
        return len(change.lam)

    def correct_photos(self, block, changes, report):
        """A change of S (points' and photos' own observations: engine.sequential.linear_update's
        changes, U diag(lam) U' = sum D) in a block with networks numbered apart: the full
        inverse's correction
            N+^-1 = N^-1 - Z M^-1 Z',  Z = N^-1 [U; 0] = [Ks + K C^-1 E' Ks; -C^-1 E' Ks],
            M = diag(1/lam) + U' Z_x   (Ks = S^-1 U),
        S's chain corrected by U diag(lam) U', C's by the θθ block C+^-1 = C^-1 - Z_θ M^-1 Z_θ';
        the photos' cofactors (and the slots) and the border's points follow (here), the untouched
        points too (the caller, with the returned correction). UndeterminedError, nothing
        changed, when N+ would not be positive definite. None when nothing changed S."""
        st = block.structure
        U, lam, dr = correction_columns(changes, block.n, st)
        if U is None:
            block.rhs = block.rhs + st.to_ordered(dr)
            return None
        zx, zt = self.arrowhead_solve(U, np.zeros((self.columns.size, len(lam))))
        m_inv = self._capacitance(block, lam, U.T @ zx, np.zeros(0, dtype=np.int64))
        block.factor.correct(U, lam, changes)           # S+ is positive definite with N+
        self.chain.chain.append(WoodburyCorrection(zt, m_inv, None, None))
        self.chain.rank += len(lam)
        block.rhs = block.rhs + st.to_ordered(dr)
        report.rank = len(lam)
        return self._downdate(block, zx, zt, m_inv, untouched=False)

    def _capacitance(self, block, lam, uz, points):
        """M^-1 of a full correction, M = diag(1/lam) + U' N^-1 U (``uz`` = U' N^-1 U), from its
        congruent, well-scaled form sign(lam) + |lam|^1/2 U' N^-1 U |lam|^1/2; UndeterminedError
        when N+ would not be positive definite (M's inertia against lam's, Haynsworth; the
        message names ``points``)."""
        sq = np.sqrt(np.abs(lam))
        ms = np.diag(np.sign(lam)) + sq[:, None] * uz * sq[None, :]
        ms = 0.5 * (ms + ms.T)
        ev = np.linalg.eigvalsh(ms)
        if np.count_nonzero(ev < 0) != np.count_nonzero(lam < 0) or (len(ev) and np.abs(ev).min() < 1e-9):
            raise UndeterminedError(self._undetermined(block, points) if len(points) else (
                "switching these observations off would leave the block or its geodetic networks "
                "numbered apart undetermined; the update was not applied"))
        return sq[:, None] * np.linalg.inv(ms) * sq[None, :]

    def _downdate(self, block, zx, zt, m_inv, untouched=True):
        """The cofactors after N+^-1 = N^-1 - Z M^-1 Z' (Z = [zx ordered; zt]): photos and slots,
        the border's points and sets, and (``untouched``) the other points through their
        couplings; the correction kept for the result's terms. Returns it (as a
        WoodburyCorrection with K = zx, for engine.sequential.cofactors)."""
        full = WoodburyCorrection(zx, m_inv, None, None)
        self.full_corrections.append((zx, zt, m_inv))
        cof = block.cofactors
        cof.correct_photos(block.structure, full, block.n, True)
        if untouched:
            cof.downdate_untouched(block, full)          # tie points and dense networks
        lam, F = full.eigen()
        ZF = zt @ F
        t = ZF[self.point_rows]                          # (P, 3, q)
        cof.point[self.points] -= np.einsum("pir,r,pjr->pij", t, lam, t)
        f = block.fixed[self.points]
        if f.any():
            q = cof.point[self.points]
            q[f[:, :, None] | f[:, None, :]] = 0.0
            cof.point[self.points] = q
        m3 = 3 * block.m
        cof.sets[self.columns.unknown[self.set_cols] - m3] -= np.einsum("sr,r,sr->s", ZF[self.set_cols], lam,
                                                                        ZF[self.set_cols])
        return full

    def correct_network_points(self, block, points, old, new):
        """The image measurements and control of the networks' own points ``points`` switched
        (their engine.sequential.points.PointPart before and after, ``old`` / ``new``): the
        arrowhead changes on those points' columns and their rays' photos by
            dN = [blockdiag dU_j   dW ]  = U diag(lam) U'   (eigenvectors of the dense change
                 [dW'              dV ]                       on the photos and points touched)
        (dW: the rays' B' P C into E, dV into V_C, dU into S), one correction of S by its photos'
        part and the full inverse's Woodbury correction N+^-1 = N^-1 - Z M^-1 Z' (Z = N^-1 U,
        M = diag(1/lam) + U' Z), whose θθ block C+^-1 = C^-1 - Z_θ M^-1 Z_θ' joins C's chain;
        UndeterminedError, nothing changed, when N+ would not be positive definite (M's inertia,
        Haynsworth). Returns the rank."""
        st, n, g = block.structure, block.n, self.columns.size
        photos = np.unique(np.concatenate([np.r_[old[p].photos, new[p].photos] for p in points]).astype(np.int64))
        k, P = len(photos), len(points)
        d_u = np.zeros((k, 6, 6))
        d_w = np.zeros((k, 6, P, 3))
        d_v = np.zeros((P, 3, 3))
        dg_photo, dg_point = np.zeros((k, 6)), np.zeros((P, 3))
        dlpl, dn = 0.0, 0
        for i, p in enumerate(points):
            for part, sign in ((old[p], -1.0), (new[p], 1.0)):
                slot = np.searchsorted(photos, part.photos)
                np.add.at(d_u, slot, sign * part.U)
                np.add.at(d_w[:, :, i], slot, sign * part.W)
                np.add.at(dg_photo, slot, sign * part.g_photo)
                d_v[i] += sign * part.V
                dg_point[i] += sign * part.g
                dlpl += sign * part.lpl
                dn += int(sign) * part.n_obs
        D = np.zeros((6 * k + 3 * P, 6 * k + 3 * P))
        D[:6 * k, :6 * k] = _block_diagonal(d_u)
        D[:6 * k, 6 * k:] = d_w.reshape(6 * k, 3 * P)
        D[6 * k:, :6 * k] = D[:6 * k, 6 * k:].T
        D[6 * k:, 6 * k:] = _block_diagonal(d_v)
        F, lam = low_rank_factors(D)
        if not len(lam):          # nothing that weighs changed
            return 0
        cols = self.terms.row[3 * np.asarray(points)[:, None] + np.arange(3)].ravel()
        ux = np.zeros((n, 6, len(lam)))
        ux[photos] = F[:6 * k].reshape(k, 6, -1)
        ux = st.to_ordered(ux)
        ut = np.zeros((g, len(lam)))
        ut[cols] = F[6 * k:]
        zx, zt = self.arrowhead_solve(ux, ut)
        m_inv = self._capacitance(block, lam, ux.T @ zx + ut.T @ zt, np.asarray(points))
        # S by the photos' part, C's chain by the full inverse's θθ block
        changes = [Change(photos, _block_diagonal(d_u), dg_photo)]
        U, lam_s, dr = correction_columns(changes, n, st)
        if U is not None:
            block.factor.correct(U, lam_s, changes)
        block.rhs = block.rhs + st.to_ordered(dr)
        self.chain.chain.append(WoodburyCorrection(zt, m_inv, None, None))
        self.chain.rank += len(lam)
        rows = (6 * st.pos[photos])[:, None] + np.arange(6)                 # (k, 6)
        d_e = sp.csr_matrix((d_w.ravel(), (np.broadcast_to(rows[:, :, None, None], d_w.shape).ravel(),
                                           np.broadcast_to(cols.reshape(P, 3)[None, None], d_w.shape).ravel())),
                            shape=self.E.shape)
        self.E = (self.E + d_e).tocsr()
        cc = cols.reshape(P, 3)
        self.V_C = (self.V_C + sp.csr_matrix((d_v.ravel(), (np.broadcast_to(cc[:, :, None], d_v.shape).ravel(),
                                                             np.broadcast_to(cc[:, None, :], d_v.shape).ravel())),
                                             shape=self.V_C.shape)).tocsr()
        self.g_c[cols] += dg_point.ravel()
        # the block's normal blocks (statistics, results) and counts
        nm = block.normals
        nm.U[photos] += d_u
        nm.g_photo[photos] += dg_photo
        for p in points:
            nm.W[block.index.rays_of(p)] = 0.0
            nm.W[new[p].rays] = new[p].W
            nm.V[p], nm.g_point[p] = new[p].V, new[p].g
        block.lpl += dlpl
        block.n_obs += dn
        self._downdate(block, zx, zt, m_inv)
        block.dx_photo = st.from_ordered(self.photos(block))
        return len(lam)

    def arrowhead_solve(self, bx, bt):
        """N^-1 [bx; bt] of the current arrowhead (bx ordered): t = C^-1 (bt - E' S^-1 bx),
        x = S^-1 (bx - E t)."""
        t = self.chain.solve(bt - self.k_transpose_times(bx))
        return self.solve(bx - self.E @ t), t

    def photos(self, block):
        """The photos' corrections (ordered) of the current arrowhead, dθ kept:
        dθ = C+^-1 (g_C - E' S+^-1 r), dx = S+^-1 (r - E dθ)."""
        self.d_theta = self.chain.solve(self.g_c - self.k_transpose_times(block.rhs))
        return block.solve(block.rhs - self.E @ self.d_theta)

    def full_solve(self, b):
        """The photos' rows of N+^-1 [b; 0] = S+^-1 b + K+ C+^-1 K+' b (ordered b (6n, q)): the
        photos' full covariance times b, for the cofactors of changed points."""
        x = self.solve(b)
        return x + self.solve(self.E @ self.chain.solve(self.E.T @ x))

    @staticmethod
    def _undetermined(block, points):
        ids = ", ".join(str(i) for i in block.problem.points.ids[points[:8]])
        return ("switching these observations off would leave the geodetic network numbered apart "
                f"undetermined (points {ids}); the update was not applied")

    def v_c_times(self, v):
        """V_C+ v (the current, sparse V_C) for v (g,) or (g, q)."""
        return self.V_C @ v

    def c_times(self, v):
        """C+ v = V_C+ v - E' S+^-1 E v for v (g,) or (g, q), with the current S (its chain): C is
        never formed."""
        return self.v_c_times(v) - self.k_transpose_times(self.E @ v)

    def finish_points(self, block, vpv):
        """The border's corrections into the points' and sets' (after back-substitution of the
        others), and v'Pv less g_C' dθ."""
        scatter_networks(self.columns, self.d_theta, block.dx_point, block.dx_sets)
        return vpv - float(self.g_c @ self.d_theta)

    def step(self, block, rhs, normals):
        """(dx ordered, dθ) of the current arrowhead for other right-hand sides: ``rhs`` of the
        photos (ordered) and the networks' g_C of ``normals`` (a relinearization's first step)."""
        g_c = reduce_networks(block.structure, normals, self.columns).r_t
        d_theta = self.chain.solve(g_c - self.k_transpose_times(rhs))
        return block.solve(rhs - self.E @ d_theta), d_theta

    def residual(self, block, x):
        """The arrowhead's residuals (S x + E dθ - r, E' x + V_C+ dθ - g_C+) of the current
        solution (x ordered): how far the chain of corrections has drifted."""
        r1 = block.factor.multiply(x) + self.E @ self.d_theta - block.rhs
        return np.r_[r1, self.E.T @ x + self.v_c_times(self.d_theta) - self.g_c], np.r_[block.rhs, self.g_c]

    # -- what the result carries ---------------------------------------------------------------------
    @property
    def corrected(self):
        return bool(self.full_corrections)

    def cluster_inverses(self, structure, vc_inv):
        """vc_inv with the border groups' blocks of C^-1 (= Q_θθ) corrected, -Z_θ M^-1 Z_θ' of each
        full correction (copies; others as given)."""
        if not self.corrected:
            return vc_inv
        out = list(vc_inv)
        for k, first in zip(self.columns.groups, self.columns.first):
            grp = structure.cluster_groups[k]
            if not isinstance(vc_inv[k], np.ndarray):   # the band's (engine.reduced.network_band.BandCofactors)
                out[k] = vc_inv[k].corrected([(zt, m_inv) for _, zt, m_inv in self.full_corrections])
                continue
            blocks = vc_inv[k].copy()
            for _, zt, m_inv in self.full_corrections:
                z = zt[first:first + blocks.shape[0] * grp.u].reshape(blocks.shape[0], grp.u, -1)
                blocks -= np.matmul(z @ m_inv, np.swapaxes(z, 1, 2))
            out[k] = blocks
        return out

    def result_terms(self, block):
        """The network terms of the current system for the result (the base's when nothing
        changed; the band's base terms take the relative covariances of tie points from the
        photos' full block, not from S^-1 as the sequential block's solve gives it: always formed
        anew then)."""
        if not self.corrected and not getattr(self.terms, "band", False):
            return self.terms
        return CorrectedNetworkTerms(self, block)

    def pair_terms(self, block, a, b):
        """(q, 3, 3) H_p C+^-1 H_q' of the point pairs (a[i], b[i]) at the current system, formed
        anew: H_p' = -E' S+^-1 Y_p for a tie point (Y_p its couplings W V^-1 per photo), -e_p at a
        network point's columns; C+^-1 by the chain (refined), in chunks of pairs."""
        st = block.structure
        pts, inv = np.unique(np.r_[a, b], return_inverse=True)
        g, P = self.columns.size, len(pts)
        rows = self.terms.row[3 * pts[:, None] + np.arange(3)]              # (P, 3)
        Ht = np.zeros((g, P, 3))
        net = np.flatnonzero(rows[:, 0] >= 0)
        Ht[rows[net], net[:, None], np.arange(3)] = -1.0
        tie = np.flatnonzero(rows[:, 0] < 0)
        if len(tie):
            rays = block.problem.rays
            mine = np.flatnonzero(np.isin(rays.point, pts[tie]) & rays.active)
            EY = np.zeros((block.n, 6, P, 3))
            np.add.at(EY, (rays.photo[mine], slice(None), np.searchsorted(pts, rays.point[mine])),
                      block.couplings[mine])
            SY = self.solve(st.to_ordered(EY.reshape(block.n, 6, 3 * P)))
            Ht[:, tie] = -(self.E.T @ SY).reshape(g, P, 3)[:, tie]
        Z = self.chain.solve(Ht.reshape(g, 3 * P)).reshape(g, P, 3)
        ia, ib = inv[:len(a)], inv[len(a):]
        out = np.zeros((len(a), 3, 3))
        for c in range(0, len(a), PAIR_CHUNK):
            sl = slice(c, c + PAIR_CHUNK)
            out[sl] = np.einsum("gqi,gqj->qij", Ht[:, ia[sl]], Z[:, ib[sl]])
        return out


class CorrectedNetworkTerms:
    """engine.reduced.network_border.NetworkTerms of the current system of a sequential block
    whose full inverse has since changed by -sum Z M^-1 Z' (SequentialNetworkBorder's full
    corrections): the rays' cross blocks Q_jp = base - Z_x,j M^-1 Z_θ,p', and the point pairs'
    H_p C+^-1 H_q' formed anew (valid while the block takes no further update: refused after)."""

    def __init__(self, border, block):
        self.border, self.block = border, block
        self.base = border.terms
        self.version = len(border.full_corrections)
        self.corrections = [(block.structure.from_ordered(zx), zt, m_inv) for zx, zt, m_inv in border.full_corrections]

    def cross_terms(self, ray_photo, ray_point):
        out = self.base.cross_terms(ray_photo, ray_point)
        mine = np.flatnonzero(self.base.row[3 * ray_point] >= 0)
        rows = self.base.row[3 * ray_point[mine][:, None] + np.arange(3)]
        for zxp, zt, m_inv in self.corrections:
            out[mine] -= np.einsum("kir,rs,kjs->kij", zxp[ray_photo[mine]], m_inv, zt[rows])
        return out

    def point_pair_terms(self, a, b):
        if self.block.network_border is not self.border or len(self.border.full_corrections) != self.version:
            raise ValueError("the sequential block has been updated since this result: take its result again")
        return self.border.pair_terms(self.block, np.asarray(a), np.asarray(b))
