"""The Monte Carlo critical value of the largest |w| of a block (Lehmann 2012, J Geod 86:
"On the formulation of the alternative hypothesis for geodetic outlier detection", and Lehmann
2012, "Improved critical values for extreme normalized and studentized residuals in
Gauss-Markov models").

Under the null hypothesis the residuals are v = -Q_vv P e with e ~ N(0, Q_ll): the residuals of
adjusting pure noise. Each draw adjusts a noise vector with the block's own factorization (the
linear system at the solution; no new factorization), standardizes its residuals with the
block's redundancy numbers, w_i = v_i / (sigma_i sqrt(r_i)), and keeps max |w| over the tested
components; the critical value is the (1 - alpha) quantile of those maxima, with its Monte
Carlo uncertainty from the order statistics. Unlike Šidák's, it accounts for the correlation
of the tests, so an error-free block shows a flag with probability alpha, not less.

The noise adjustment of whitened noise z = P^1/2 e ~ N(0, I), with the whitened rows
B = P^1/2 A_photo and C = P^1/2 A_point of every observation (rays, control, GNSS and IMU) as
sparse matrices, by the Schur complement of the points (Triggs et al. 2000, section 6.1):
    y = V^-1 C'z,  S dx_photo = B'(z - C y),  dx_point = y - V^-1 C'(B dx_photo),
    P^1/2 v = B dx_photo + C dx_point - z,
which is dx = N^-1 A'P e written with B'C = W, so that each product is one sparse product of
the rows with a batch of draws. With global unknowns θ (calibrated cameras, lever arms,
boresights, GNSS corrections per strip; rows E = P^1/2 A_θ, their priors as rows of their own)
the points are eliminated from both, and the arrowhead system is solved with the block's
factorized border (engine.reduced.border): r = B'u, r_θ = E'u with u = z - C y,
x0 = S^-1 r, dθ = C_θ^-1 (r_θ - S_xθ' x0), dx_photo = x0 - K dθ, and B dx + E dθ in place of
B dx above. Batches go through two threads (the sparse products and the
solves release the interpreter), each batch with its own random stream (spawned from the
seed in batch order), so that the result does not depend on the threads. The draws are in
single precision (the solve in double): on the 1000-photo block the maxima of the same noise
agree with double precision's to 3e-5 relative, a three-hundredth of the Monte Carlo error
of 1000 draws (about 1 %).

Geodetic networks: their observations are rows of the points' side (the network points'
coordinates and the direction sets' orientations, whitened by their sigmas), so that the points'
block V of the formulas above holds the networks' dense blocks V_C, applied by their inverses
(engine.reduced.schur's cluster elimination, batched); their w are those of independent
observations, v / (sigma sqrt(r)).

Covered: image measurements, control, GNSS and IMU, global unknowns, geodetic networks of
independent observations; correlated geodetic observations (a COVARIANCE table) and networks
numbered apart (engine.reduced.network_border) are refused (InputError) for now.
"""
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import scipy.sparse as sp
from scipy.stats import norm

from ..errors import CancelledError, InputError
from ..linearize.kinds import GeodeticObservations
from ..linearize.normals import RowPattern
from ..reduced.border import border_normals
from .statistics import R_MIN

BATCH_VALUES = 2e6      # values of one (components x draws) array of a batch: small batches stay in
#                         the caches and under glibc's mmap threshold, so that they reuse their memory
THREADS = 2
DRAW_TYPE = np.float32


def _scale(r, observed):
    """1 / sqrt(r) of the tested components (redundancy above R_MIN), 0 for the others: w = v
    scale for whitened residuals v."""
    test = observed & np.isfinite(r) & (r > R_MIN)
    return np.where(test, 1.0 / np.sqrt(np.where(test, r, 1.0)), 0.0)


def _rows(owner, values, count):
    return RowPattern(owner, values.shape[1], values.shape[2], count).matrix(values)


class _NoiseSystem:
    """The block's whitened rows, their tests' scales and the factorization, for the draws."""

    def __init__(self, problem, result, stats):
        st, lin, rays, ctrl = result.structure, result.linearization, problem.rays, problem.control
        n, m = len(problem.photos.ids), len(problem.points.ids)
        used = rays.active & ~result.absent[rays.point] if result.absent is not None else rays.active
        sw = np.sqrt(lin.weight) * used[:, None]                             # (k, 2): 1/sigma, 0 when off
        keep = ~result.fixed                                                 # fixed components: no unknowns
        b_parts = [_rows(rays.photo, lin.jac_photo * sw[:, :, None], n)]
        c_parts = [_rows(rays.point, lin.jac_point * sw[:, :, None] * keep[rays.point][:, None, :], m)]
        scales = [_scale(stats.ray_r, sw > 0)]
        observed = [sw > 0]
        cw = np.sqrt(lin.control_weight)                                     # (g, 3)
        if len(ctrl.point):
            b_parts.append(sp.csr_matrix((cw.size, 6 * n)))
            c_parts.append(_rows(ctrl.point, (cw * keep[ctrl.point])[:, :, None] * np.eye(3), m))
            scales.append(_scale(stats.control_r, cw > 0))
            observed.append(cw > 0)
        border = getattr(result, "border", None)
        e_parts = None
        if border is not None:
            g = result.params.size
            bn = border_normals(lin, result.params, result.base_state.theta, border.layout, result.fixed, st)
            e2 = bn.rows[2] * np.repeat(used, 2)[:, None]                  # (2k, gc), rays of absent points out
            e_parts = [sp.csr_matrix(e2, shape=(e2.shape[0], g))]
            if len(ctrl.point):
                e_parts.append(sp.csr_matrix((cw.size, g)))
        for kind, obs in (lin.photo_obs or {}).items():
            w_ = np.sqrt(obs.weight)
            r_ = stats.photo[kind]["r"]
            b_parts.append(_rows(obs.photo, obs.jacobian * w_[:, :, None], n))
            c_parts.append(sp.csr_matrix((w_.size, 3 * m)))
            if e_parts is not None:
                e_parts.append(sp.csr_matrix((obs.jac_theta * w_[:, :, None]).reshape(-1, g)) if obs.jac_theta is not None
                               else sp.csr_matrix((w_.size, g)))
            scales.append(_scale(r_, w_ > 0))
            observed.append(w_ > 0)
        n_local = 3 * m + problem.n_sets                  # the points' side: coordinates, set orientations
        if st.cluster_groups:
            geo = problem.geodetic
            _, A = GeodeticObservations.linearize(problem, result.state, lin.point_level)
            free = np.ones(n_local)
            free[:3 * m] = keep.ravel()
            A = (GeodeticObservations.weights(problem) @ A @ sp.diags(free)).tocsr()
            b_parts.append(sp.csr_matrix((A.shape[0], 6 * n)))
            c_parts.append(A)
            scales.append(_scale(stats.geodetic_r, geo.active))
            observed.append(np.asarray(geo.active, dtype=bool))
        if e_parts is not None:                           # the priors of θ: rows of their own, untested
            prior = result.params.prior_sigma > 0
            pw = np.where(prior, 1.0 / np.where(prior, result.params.prior_sigma, 1.0), 0.0)
            b_parts.append(sp.csr_matrix((g, 6 * n)))
            c_parts.append(sp.csr_matrix((g, 3 * m)))
            e_parts.append(sp.diags(pw, format="csr"))
            scales.append(np.zeros(g))
            observed.append(prior)
        seen = np.flatnonzero(np.concatenate([o.ravel() for o in observed]))    # rows without weight: none
        self.B = sp.vstack(b_parts, format="csr")[seen].astype(DRAW_TYPE)
        c_parts = [c if c.shape[1] == n_local else sp.hstack([c, sp.csr_matrix((c.shape[0], n_local - c.shape[1]))])
                   for c in c_parts]
        self.C = sp.vstack(c_parts, format="csr")[seen].astype(DRAW_TYPE)
        self.Bt, self.Ct = self.B.T.tocsr(), self.C.T.tocsr()
        self.E = self.Et = None
        if e_parts is not None:
            self.E = sp.vstack(e_parts, format="csr")[seen].astype(DRAW_TYPE)
            self.Et = self.E.T.tocsr()
            self.S_xt, self.K, self.Q = border.reduced.S_x, border.solution.K, border.Q
        self.scale = np.concatenate([s.ravel() for s in scales])[seen].astype(DRAW_TYPE)
        self.v_inv = result.inverses[0].astype(DRAW_TYPE)
        self.vc_inv = [q.astype(DRAW_TYPE) for q in (result.inverses[1] or [])]
        self.n_local = n_local
        self.structure, self.factor = st, result.factor
        self.n, self.m = n, m

    def _points_inverse(self, g):
        """V^-1 g (n_local, q) for the points' side: the points' 3x3 blocks, then the networks'
        dense blocks over their unknowns (the points of networks are not eliminated alone)."""
        m, q = self.m, g.shape[1]
        y = np.zeros_like(g)
        y[:3 * m] = np.matmul(self.v_inv, g[:3 * m].reshape(m, 3, q)).reshape(3 * m, q)
        for grp, vc_inv in zip(self.structure.cluster_groups, self.vc_inv):
            y[grp.unknowns] = np.matmul(vc_inv, g[grp.unknowns])
        return y

    def maxima(self, rng, q):
        """max |w| over the tested components of q draws."""
        return np.abs(self.standardized(rng, q)).max(axis=0)

    def standardized(self, rng, q):
        """w (observed components x q) of q draws of adjusted noise (module docstring); 0 for
        the components without a test."""
        n = self.n
        z = rng.standard_normal((len(self.scale), q), dtype=DRAW_TYPE)
        y = self._points_inverse(self.Ct @ z)
        u = self.C @ y
        np.subtract(z, u, out=u)
        r = (self.Bt @ u).reshape(n, 6, q)
        r_theta = None if self.E is None else self.Et @ u
        del u                                                            # its memory for v
        st = self.structure
        x = self.factor.solve(st.to_ordered(r)).reshape(-1, q)
        if r_theta is not None:                         # the arrowhead system (module docstring)
            d_theta = self.Q @ (r_theta - self.S_xt.T @ x)
            x = x - self.K @ d_theta
        dx_photo = st.from_ordered(x).astype(DRAW_TYPE)
        v = self.B @ dx_photo.reshape(6 * n, q)
        if r_theta is not None:
            v += self.E @ d_theta.astype(DRAW_TYPE)
        y -= self._points_inverse(self.Ct @ v)                            # dx of the points' side
        v += self.C @ y
        v -= z
        v *= self.scale[:, None]
        return v


def monte_carlo_critical_value(problem, result, stats, alpha=0.05, draws=1000, seed=1,
                               progress=None, is_cancelled=None):
    """(critical value, (low, high) 95 % interval of it, seconds) of max |w| at family-wise
    ``alpha`` by ``draws`` noise adjustments (module docstring); ``stats``: the block's
    engine.quality.statistics.ObservationStatistics (its redundancy numbers)."""
    st = result.structure
    if problem.geodetic is not None and (getattr(problem.geodetic, "cov_groups", None) or []):
        raise InputError("BLUNDERS", "the Monte Carlo critical value is not available yet for blocks "
                         "with correlated geodetic observations (a COVARIANCE table): use the "
                         "family-wise (Šidák) rule")
    if st.border_groups:
        raise InputError("BLUNDERS", "the Monte Carlo critical value is not available yet for blocks "
                         "whose geodetic networks are numbered apart (the border of the reduced "
                         "system): use the family-wise (Šidák) rule, or NETWORK_ROUTE dense")
    t0 = time.perf_counter()
    system = _NoiseSystem(problem, result, stats)
    batch = int(max(1, min(draws, BATCH_VALUES // max(len(system.scale), 1))))
    sizes = [min(batch, draws - s) for s in range(0, draws, batch)]
    streams = np.random.SeedSequence(seed).spawn(len(sizes))
    maxima = []
    with ThreadPoolExecutor(THREADS) as pool:
        pending = [pool.submit(system.maxima, np.random.default_rng(s), q) for s, q in zip(streams, sizes)]
        try:
            for f in pending:
                if is_cancelled is not None and is_cancelled():
                    raise CancelledError("The Monte Carlo critical value was cancelled by the user.")
                maxima.extend(f.result().tolist())
                if progress is not None:
                    progress(len(maxima) / draws, f"Monte Carlo critical value: {len(maxima)} of {draws} draws")
        finally:
            for f in pending:
                f.cancel()
    maxima = np.sort(np.asarray(maxima))
    n = len(maxima)
    j = (1 - alpha) * n
    half = norm.ppf(0.975) * np.sqrt(n * alpha * (1 - alpha))       # order statistics' 95 % band
    lo, hi = int(np.clip(np.floor(j - half), 0, n - 1)), int(np.clip(np.ceil(j + half), 0, n - 1))
    return float(np.quantile(maxima, 1 - alpha)), (float(maxima[lo]), float(maxima[hi])), time.perf_counter() - t0
