"""The border of the global unknowns (calibrated cameras, mounts, GNSS strip corrections) in a
sequential block (engine.reduced.border for the batch).

The reduced camera system S is updated by its Woodbury chain as without a border; the border
blocks S_xθ (ordered, 6n x g), S_θθ and r_θ are kept as sums of the contributions of the
points and of the photos' observations, and a switch replaces the contributions of what it
changed: for a point p with its active rays a (camera columns only; E_a its rays' Jacobians
by the camera parameters, Y_p = V_p^-1 V_θp),
    S_xθ,j += B_a' P E_a - W_a Y_p (per ray, photo j(a)),   S_θθ += E' P E - V_θp' Y_p,
    r_θ += E' P l - Y_p' g_p,
and for a GNSS or IMU row (J by its photo, J_θ by the global unknowns, weight change dP)
    S_xθ,j += J' dP J_θ,   S_θθ += J_θ' dP J_θ,   r_θ += J_θ' dP l.
The solution is then the arrowhead's (engine.reduced.border.solve_bordered) with K = S^-1 S_xθ
kept current: a correction S+^-1 = S^-1 - K_c M^-1 K_c' of the chain takes K to
K - K_c M^-1 (K_c' S_xθ), and only the columns of S_xθ that a switch changed are solved anew
(a point's: the camera columns; a GNSS row's: its strip's), not all g. The cofactors the chain
keeps current are those of S^-1 (without the border); the border's rank-g terms are added when
a result is asked for, with the points' sums W' K kept current through the same low-rank
changes of K.
"""
import numpy as np

from ..errors import SingularSystemError
from ..linearize.normals import add_rows
from ..problem.calibration import ray_columns
from ..reduced.border import (Border, BorderLayout, ReducedBorder, border_normals, factor_border,
                              point_couplings, reduce_border, solve_bordered)


MAX_PENDING = 40      # changes of K kept for the covariance terms before they are formed anew


class BorderLost(SingularSystemError):
    """A switch left the global unknowns undetermined (after it was committed)."""


class SequentialBorder:
    """The border of a sequential block at its base linearization and its current blocks."""

    def __init__(self, block, result):
        problem = block.problem
        rays = problem.rays
        self.params = params = result.params
        self.layout = BorderLayout(params, rays.photo, rays.point, problem.photos.camera[rays.photo],
                                   block.n, block.m)
        bn = border_normals(block.lin, params, block.base.state.theta, self.layout, result.fixed,
                            block.structure)
        red = reduce_border(block.structure, block.normals, bn, block.v_inv, self.layout)
        self.prior_lpl = bn.cost
        self.V = bn.V                   # (m, 3, gc) the points' couplings to the camera columns
        self.S_x, self.S_t, self.r_t, self.Y = red.S_x, red.S_t, red.r_t, red.Y
        self.gc = bn.V.shape[2]
        self.d_theta = np.zeros(params.size)
        self.solution = None
        self._dSx = np.zeros_like(self.S_x)    # the switches' change of S_xθ since K was current
        self._K = None                         # S^-1 S_xθ for the factor and chain length in _K_of
        self._K_of = (None, 0)
        # sum_a W_a' K_j(a) per point for the covariance terms, kept current through the changes
        # of K (low-rank: the chain's corrections M F, the switches' solved columns) and of W
        # (the changed points, formed anew) since it was formed
        self._wk = None
        self._wk_pending = ([], [], set())

    def reduced(self):
        """The current border blocks as a :class:`engine.reduced.border.ReducedBorder`."""
        return ReducedBorder(self.S_x, self.S_t, self.r_t, self.Y)

    # -- contributions ---------------------------------------------------------------------
    def point_terms(self, block, part):
        """(photos (r,), S_xθ rows per ray (r, 6, gc), S_θθ (gc, gc), r_θ (gc,), V_θp (3, gc),
        Y_p (3, gc)) of a point's :class:`engine.sequential.points.PointPart` (nothing when it
        takes no part)."""
        gc = self.gc
        if not part.takes_part or not len(part.rays) or not gc:
            return (np.zeros(0, dtype=np.int64), np.zeros((0, 6, gc)), np.zeros((gc, gc)), np.zeros(gc),
                    np.zeros((3, gc)), np.zeros((3, gc)))
        lin, problem, rays = block.lin, block.problem, part.rays
        sw = np.sqrt(block.ray_weight[rays])[:, :, None]
        E = ray_columns(lin.jac_camera[rays], self.params, problem.photos.camera[problem.rays.photo[rays]])
        E = E[:, :, :gc] * sw
        b, c = lin.jac_photo[rays] * sw, lin.jac_point[rays] * sw
        wl = lin.residual[rays] * sw[:, :, 0]
        u = np.matmul(np.swapaxes(b, 1, 2), E)                            # (r, 6, gc)
        v = np.einsum("rki,rkq->iq", c, E)
        v[part.fixed] = 0.0
        y = np.linalg.solve(part.V, v)
        rows = u - np.matmul(part.W, y)
        n = np.einsum("rkp,rkq->pq", E, E) - v.T @ y
        rt = np.einsum("rkp,rk->p", E, wl) - y.T @ part.g
        return part.photos, rows, n, rt, v, y

    def change_points(self, block, points, old, new):
        """Replace the contributions of the changed ``points`` (their old and new PointParts)."""
        self._wk_pending[2].update(int(p) for p in points)     # their W changed
        if not self.gc or not len(points):
            return
        delta = np.zeros((block.n, 6, self.gc))
        for p in points:
            for part, sign in ((old[p], -1.0), (new[p], 1.0)):
                photos, rows, n, rt, v, y = self.point_terms(block, part)
                add_rows(delta, photos, sign * rows)
                self.S_t[:self.gc, :self.gc] += sign * n
                self.r_t[:self.gc] += sign * rt
            self.V[p], self.Y[p] = v, y          # the new part's, the last of the loop
        self._dSx[:, :self.gc] += block.structure.to_ordered(delta)

    def change_photo_observations(self, block, kind, rows, weight_change):
        """The contributions of the rows ``rows`` of the photos' observations ``kind`` with
        their weights changed by ``weight_change`` (q, 3)."""
        obs = block.lin.photo_obs[kind]
        jt = obs.jac_theta[rows] * weight_change[:, :, None]
        delta = np.zeros((block.n, 6, self.params.size))
        add_rows(delta, obs.photo[rows], np.einsum("qra,qri->qai", obs.jacobian[rows], jt))
        self._dSx += block.structure.to_ordered(delta)
        self.S_t += np.einsum("qri,qrj->ij", jt, obs.jac_theta[rows])
        self.r_t += np.einsum("qri,qr->i", jt, obs.residual[rows])

    # -- solution and covariances ----------------------------------------------------------------
    def solve(self, block):
        """(dx ordered, d_theta) of the current arrowhead system; raises SingularSystemError
        when the global unknowns are no longer determined."""
        K = self._current_K(block)
        red = self.reduced()
        try:
            self.solution = factor_border(block.solve, red, self.params.names, K)
        except SingularSystemError as exc:
            raise BorderLost(str(exc)) from None
        dx, self.d_theta = solve_bordered(block.solve, red, block.rhs, self.solution)
        return dx, self.d_theta

    def _current_K(self, block):
        """K = S^-1 S_xθ of the current chain and S_xθ (the pending changes taken in)."""
        factor = block.factor
        base, done = self._K_of
        if self._K is None or base is not factor or done > len(factor.chain):
            self.S_x += self._dSx
            self._dSx[:] = 0.0
            self._K = block.solve(self.S_x)                     # from scratch: all g columns
            self._wk = None
        else:
            low_rank, columns, _ = self._wk_pending
            for layer in factor.chain[done:]:                   # the corrections since
                F = layer.m_inv @ (layer.K.T @ self.S_x)
                self._K = self._K - layer.K @ F
                low_rank.append((layer.K, -F))
            changed = np.flatnonzero(np.any(self._dSx != 0.0, axis=0))
            if len(changed):
                X = block.solve(self._dSx[:, changed])
                self._K[:, changed] += X
                columns.append((changed, X))
                self.S_x[:, changed] += self._dSx[:, changed]
                self._dSx[:, changed] = 0.0
            if len(low_rank) + len(columns) > MAX_PENDING:     # many updates without a result
                self._wk, self._wk_pending = None, ([], [], set())
        self._K_of = (factor, len(factor.chain))
        return self._K

    def point_correction(self):
        """(m, 3) Y_p d_theta: what the global unknowns take off the points' corrections."""
        return np.matmul(self.Y, self.d_theta[:self.gc])

    def covariance_terms(self, block):
        """The :class:`engine.reduced.border.Border` of the current system (its rank-g terms),
        with sum_a W_a' K_j(a) per point brought up to date by the changes since it was formed
        (engine.reduced.border.point_couplings of the low-rank and column changes of K; the
        points whose W changed formed anew) instead of formed anew for all g columns."""
        st, W, ray_photo = block.structure, block.normals.W, block.problem.rays.photo
        low_rank, columns, points = self._wk_pending
        if self._wk is None:
            self._wk = point_couplings(st, W, ray_photo, st.from_ordered(self._K))
        else:
            for M, F in low_rank:
                self._wk += np.matmul(point_couplings(st, W, ray_photo, st.from_ordered(M)), F)
            for changed, X in columns:
                self._wk[:, :, changed] += point_couplings(st, W, ray_photo, st.from_ordered(X))
            if points:
                pts = np.array(sorted(points), dtype=np.int64)
                rays = block.index.rays_of_all(pts)
                k_photo = st.from_ordered(self._K)
                fresh = np.zeros((block.m, 3, self.params.size))
                np.add.at(fresh, block.problem.rays.point[rays],
                          np.matmul(np.swapaxes(W[rays], 1, 2), k_photo[ray_photo[rays]]))
                self._wk[pts] = fresh[pts]
        self._wk_pending = ([], [], set())
        return Border(st, self.solution, self.reduced(), W, self.layout, self._wk).set_point_inverses(block.v_inv)

    def ray_corrections(self, block):
        """(k, 2) E d_theta of the rays and {kind: (q, 3) J_θ d_theta} of the photos' observations:
        what the global unknowns add to the predicted observations."""
        lin, problem = block.lin, block.problem
        photo = {kind: np.einsum("qri,i->qr", obs.jac_theta, self.d_theta)
                 for kind, obs in (lin.photo_obs or {}).items() if obs.jac_theta is not None}
        column = self.params.column
        local = np.where(column >= 0, self.d_theta[np.maximum(column, 0)], 0.0)     # (c, 67)
        # the estimated columns only, gathered parameter-major (engine.geometry.distortion)
        cols = np.flatnonzero((column >= 0).any(axis=0))
        by_column = np.transpose(lin.jac_camera, (2, 1, 0))[cols]                   # (q, 2, k)
        if len(column) == 1:
            return np.einsum("qrk,q->kr", by_column, local[0, cols]), photo
        cam = problem.photos.camera[problem.rays.photo]
        return np.einsum("qrk,kq->kr", by_column, local[cam][:, cols]), photo
