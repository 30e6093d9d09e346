"""Geodetic observations switched inside the networks numbered apart as the border of the
reduced system (engine.reduced.network_border), as a linear sequential update.

A switch of geodetic observations that join only the border's unknowns changes the networks'
own block V_C by A' (P_new - P_old) A = U diag(lam) U' (U = A' F, dP = F diag(lam) F' on the
changed rows: engine.sequential.clusters' weight change, rank that of the rows) and g_C by
A' dP l; S, E = S_xθ and r stay. C = V_C - E' S^-1 E changes by the same U diag(lam) U', taken as
a Woodbury chain on C^-1 (engine.sequential.factor.UpdatedFactor over the base's factor of C,
with its inertia check: a removal that leaves the networks undetermined is refused; its
solves refined iteratively). With K = S^-1 E (never formed: K v = S^-1 (E v), one banded solve):
    dθ = C+^-1 (g_C+ - K' r),   dx = S^-1 r - K dθ,
    v'Pv = l'Pl - sum_p g_p' V_p^-1 g_p - r' dx - g_C+' dθ
(the minimum of the linearized problem), and every cofactor follows the rank-q change of C^-1,
-Kc M^-1 Kc' with Kc = C^-1 U before the correction (its K):
    photos (and S^-1 + G G' at the slots)   -X M^-1 X',   X = K Kc,
    tie points and dense networks            through their couplings, as after a correction
                                             of S (engine.sequential.cofactors.downdate_untouched
                                             with X in place of S^-1 U),
    the border's points and sets             -Kc_i M^-1 Kc_i'.
Costs per switch: one pass over C's factor (g^2) for Kc and y = C^-1 h together, a few banded
solves with q columns, the couplings' sparse products; never C itself, nor K.
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.linalg import solve_triangular

from ..errors import UndeterminedError
from ..reduced.network_border import reduce_networks, scatter_networks
from .clusters import weight_matrix
from .factor import EIG_TOL, UpdatedFactor, WoodburyCorrection


REFINEMENTS = 3      # iterative refinements of a border solve at most
REFINED = 1e-13      # relative residual |C+ d - h| / |h| at which refinement stops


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
        """d refined as a solution of C+ d = b (the whole chain)."""
        scale = max(float(np.linalg.norm(b)), 1e-300)
        for _ in range(REFINEMENTS):
            rho = self._c_times(d, len(self.chain)) - b
            if np.linalg.norm(rho) <= REFINED * scale:
                break
            d = d - super().solve(rho)
        return d


@dataclass(frozen=True)
class BorderSwitch:
    """The change of the border's blocks by a switch of geodetic observations."""
    U: np.ndarray             # (g, q) dV_C = U diag(lam) U'
    lam: np.ndarray
    dg: np.ndarray            # (g,) change of g_C
    dlpl: float               # change of l'Pl
    points: np.ndarray        # the points the changed observations involve


class SequentialNetworkBorder:
    """The border networks of a sequential block at its base (a result with covariances:
    its ``network_border`` terms) and the corrections of C since."""

    def __init__(self, block, result):
        st = block.structure
        self.terms = terms = result.network_border
        self.columns = terms.columns
        reduced = reduce_networks(st, block.normals, self.columns)
        self.E, self.V_C = reduced.S_x, reduced.S_t
        self.g_c = reduced.r_t.copy()
        g = self.columns.size
        self.chain = _RefinedChain(terms.factor, self.c_times)
        self.solve = block.solve
        self.s_r = block.solve(block.rhs)                      # S^-1 r (S and r stay)
        self.k_r = self.k_transpose_times(block.rhs)           # K' r
        self.d_theta = np.zeros(g)
        self.column_of = np.full(3 * block.m + block.problem.n_sets, -1)
        self.column_of[self.columns.unknown] = np.arange(g)
        self.photo_terms = []                                  # X = K Kc of every correction
        u = self.columns.unknown
        self.points = np.unique(u[u < 3 * block.m] // 3)
        self.point_rows = terms.row[3 * self.points[:, None] + np.arange(3)]
        self.set_cols = np.flatnonzero(u >= 3 * block.m)

    # -- K = S^-1 E = G L^-1 -------------------------------------------------------------------------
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
        obs = block.problem.geodetic
        A, resid = block.geodetic_base()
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
        g = self.columns.size
        if not len(rows):
            return BorderSwitch(np.zeros((g, 0)), np.zeros(0), np.zeros(g), 0.0, np.zeros(0, dtype=np.int64))
        dp = dp[rows][:, rows].toarray()
        a = A[rows].tocoo()
        col = self.column_of[a.col]
        if (col < 0).any():
            return None
        fixed = np.zeros(len(self.column_of), dtype=bool)
        fixed[:3 * block.m] = block.fixed.ravel()
        keep = ~fixed[a.col]                # fixed components take no change
        a_c = sp.csr_matrix((a.data[keep], (a.row[keep], col[keep])), shape=(len(rows), g))
        lr = resid[rows]
        lam, F = np.linalg.eigh(0.5 * (dp + dp.T))
        big = np.abs(lam) > EIG_TOL * max(np.abs(lam).max(initial=0.0), 1e-300)
        U = np.asarray(a_c.T @ F[:, big])
        pts = np.unique(a.col[a.col < 3 * block.m] // 3)
        return BorderSwitch(U, lam[big], np.asarray(a_c.T @ (dp @ lr)).ravel(), float(lr @ dp @ lr), pts)

    def apply(self, block, change):
        """C -> C + U diag(lam) U' as one correction of the chain (UndeterminedError, nothing
        changed, when the networks would not be determined), then the solution and every
        cofactor (module docstring). Returns the rank."""
        if not len(change.lam):
            return 0
        # C^-1 [U, h] in one pass over the dense C^-1 (it is read once per pass, whatever the
        # columns), then C+^-1 h = y - Kc M^-1 U' y (Woodbury, y = C^-1 h), refined
        h = self.g_c + change.dg - self.k_r
        Y = self.chain.solve(np.column_stack([change.U, h]))
        try:
            corr = self.chain.correct(change.U, change.lam, K=Y[:, :-1])
        except UndeterminedError:
            ids = ", ".join(str(i) for i in block.problem.points.ids[change.points[:8]])
            raise UndeterminedError(
                "switching these observations off would leave the geodetic network numbered apart "
                f"undetermined (points {ids}); the update was not applied") from None
        self.g_c = self.g_c + change.dg
        y = Y[:, -1]
        self.d_theta = self.chain.refine(y - corr.K @ (corr.m_inv @ (change.U.T @ y)), h)
        block.dx_photo = block.structure.from_ordered(self.s_r - self.k_times(self.d_theta))
        X = self.k_times(corr.K)
        self.photo_terms.append(X)
        projected = WoodburyCorrection(X, corr.m_inv, None, None)
        cof = block.cofactors
        cof.correct_photos(block.structure, projected, block.n, True)
        cof.downdate_untouched(block, projected)          # tie points and dense networks
        lam, F = corr.eigen()
        KF = corr.K @ F
        t = KF[self.point_rows]                           # (P, 3, q)
        cof.point[self.points] -= np.einsum("pir,r,pjr->pij", t, lam, t)
        f = block.fixed[self.points]
        if f.any():
            q = cof.point[self.points]
            q[f[:, :, None] | f[:, None, :]] = 0.0
            cof.point[self.points] = q
        m3 = 3 * block.m
        cof.sets[self.columns.unknown[self.set_cols] - m3] -= np.einsum("sr,r,sr->s", KF[self.set_cols], lam,
                                                                        KF[self.set_cols])
        return len(change.lam)

    def c_times(self, v, layers=None):
        """C v = V_C v + sum U diag(lam) U' v - E' S^-1 E v for v (g,) or (g, q), with the first
        ``layers`` corrections of the chain (all by default): C is never formed."""
        out = self.V_C @ v - self.k_transpose_times(self.E @ v)
        for layer in self.chain.chain[:layers]:
            lam = layer.lam.reshape((-1,) + (1,) * (np.ndim(v) - 1))
            out = out + layer.U @ (lam * (layer.U.T @ v))
        return out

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
        return block.solve(rhs) - self.k_times(d_theta), d_theta

    def residual(self, block, x):
        """The arrowhead's residuals (S x + E dθ - r, E' x + V_C+ dθ - g_C+) of the current
        solution (x ordered): how far the chain of corrections has drifted."""
        r1 = block.factor.multiply(x) + self.E @ self.d_theta - block.rhs
        vd = self.V_C @ self.d_theta
        for layer in self.chain.chain:
            vd = vd + layer.U @ (layer.lam * (layer.U.T @ self.d_theta))
        return np.r_[r1, self.E.T @ x + vd - self.g_c], np.r_[block.rhs, self.g_c]

    # -- what the result carries ---------------------------------------------------------------------
    @property
    def corrected(self):
        return bool(self.chain.chain)

    def cluster_inverses(self, structure, vc_inv):
        """vc_inv with the border groups' blocks of C^-1 corrected (copies; others as given)."""
        if not self.corrected:
            return vc_inv
        out = list(vc_inv)
        for k, first in zip(self.columns.groups, self.columns.first):
            grp = structure.cluster_groups[k]
            blocks = vc_inv[k].copy()
            for layer in self.chain.chain:
                lam, F = layer.eigen()
                KF = layer.K @ F
                kc = KF[first:first + blocks.shape[0] * grp.u].reshape(blocks.shape[0], grp.u, -1)
                blocks -= np.einsum("pir,r,pjr->pij", kc, lam, kc)
            out[k] = blocks
        return out

    def result_terms(self, structure):
        """The network terms of the current system for the result (the base's when nothing
        changed)."""
        if not self.corrected:
            return self.terms
        return CorrectedNetworkTerms(self.terms, structure, [(layer.K, layer.m_inv, X) for layer, X in
                                                             zip(self.chain.chain, self.photo_terms)])


class CorrectedNetworkTerms:
    """engine.reduced.network_border.NetworkTerms of a C whose inverse has since changed by
    -sum_i Kc_i M_i^-1 Kc_i' (``corrections``: (Kc (g, q), M^-1, X = K Kc ordered)):
        Q_jp = -K_j C+^-1 e_p = base + X_j M^-1 Kc_p',
        H_p C+^-1 H_q' = base - (H_p Kc) M^-1 (H_q Kc)'."""

    def __init__(self, base, structure, corrections):
        self.base, self.structure = base, structure
        self.corrections = [(kc, m_inv, structure.from_ordered(X)) for kc, m_inv, X in corrections]

    def cross_terms(self, ray_photo, ray_point):
        out = self.base.cross_terms(ray_photo, ray_point)
        mine = np.flatnonzero(self.base.row[3 * ray_point] >= 0)
        rows = self.base.row[3 * ray_point[mine][:, None] + np.arange(3)]
        for kc, m_inv, xp in self.corrections:
            out[mine] += np.einsum("kir,rs,kjs->kij", xp[ray_photo[mine]], m_inv, kc[rows])
        return out

    def point_pair_terms(self, a, b):
        out = self.base.point_pair_terms(a, b)
        pts, inv = np.unique(np.r_[a, b], return_inverse=True)
        for kc, m_inv, xp in self.corrections:
            h = self.base.h_times(pts, kc, xp)
            out -= np.einsum("qir,rs,qjs->qij", h[inv[:len(a)]], m_inv, h[inv[len(a):]])
        return out
