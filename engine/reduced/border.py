"""Global unknowns (self-calibrated camera parameters) as the border of the reduced system.

With θ the g global unknowns the normal equations are, after the points are eliminated,
an arrowhead:
    [ S     S_xθ ] [dx]   [r  ]        S     = U - W V^-1 W'              (engine.reduced.schur)
    [ S_θx  S_θθ ] [dθ] = [r_θ],       S_xθ  = U_θ - W V^-1 V_θ,  S_θθ = N_θθ - V_θ' V^-1 V_θ,
                                       r_θ   = g_θ - V_θ' V^-1 g_p,
U_θ (photo x θ) and V_θ (point x θ) being the sums of B' P E and C' P E over the rays, N_θθ of
E' P E plus the priors (Triggs et al., Bundle adjustment - a modern synthesis, section 6.3:
the arrowhead of intrinsics; Granshaw 1980 for the photogrammetric form). S keeps its band and
its factorization; the border is eliminated last:
    K = S^-1 S_xθ (g solves),   C = S_θθ - S_xθ' K,   dθ = C^-1 (r_θ - K' r),   dx = S^-1 r - K dθ.
Covariances: with H = N_0^-1 N_xθ (N_0 the normal matrix of all other unknowns, whose
marginals engine.marginals.covariance gives), H = K for the photos and
H_p = V_p^-1 (V_θp - sum_j W_jp' K_j) for the points, the full cofactor matrix is
    Q = [[Q_0 + H C^-1 H', -H C^-1], [-C^-1 H', C^-1]]
(the inverse of a bordered matrix), a rank-g term on every block that :class:`Border` adds.
Nothing of size (unknowns)^2 is formed: K and H are (unknowns x g).
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.linalg import LinAlgError, cho_factor, cho_solve
from scipy.linalg.lapack import dlauum, dtrtri

from ..errors import SingularSystemError
from ..linearize.normals import RowPattern, add_rows

CHUNK = 50_000      # rays per batched product (bounds the per-ray temporaries)
GROUP_ROWS = 2e7    # doubles of the gathered K per batched product of a point group
SPARSE_COLUMNS = 24  # from this many columns on, point_couplings by one block-sparse product


@dataclass
class BorderNormals:
    """The normal-equation blocks of the global unknowns."""
    N: np.ndarray        # (g, g) E' P E + prior weights
    g: np.ndarray        # (g,) E' P l + prior terms
    U: np.ndarray        # (n, 6, g) photo couplings J' P J_θ of the photos' observations (those
    #                      of the rays, B' P E, are formed with their reduction: reduce_border)
    V: np.ndarray        # (m, 3, gc) point couplings C' P E with the camera parameters (the
    #                      first gc columns; the others couple to photos only), zero at fixed components
    cost: float          # the priors' share of v'Pv
    rows: tuple = None   # the rays' whitened Jacobians for reduce_border: P^1/2 B and P^1/2 C as
    #                      sparse (2k x 6n), (2k x 3m) (BorderLayout), P^1/2 E (2k, gc)


class BorderLayout:
    """Where the rays' camera Jacobians go, built once per problem: per camera with estimated
    parameters its rays, the local parameter indices (CAMERA_PARAMETERS) and their columns in
    theta; the sizes of the border; the sparsity of the rays' rows (:meth:`photo_rows`,
    :meth:`point_rows`)."""

    def __init__(self, params, ray_photo, ray_point, ray_camera, n_photos, n_points):
        self.g = params.size
        self.gc = params.n_camera
        self.n, self.m, self.k = n_photos, n_points, len(ray_photo)
        self.ray_photo, self.ray_point = ray_photo, ray_point
        self.cameras = []
        for c in np.unique(params.camera):
            local = np.flatnonzero(params.column[c] >= 0)
            rays = np.flatnonzero(ray_camera == c)
            if len(rays) == self.k:
                rays = slice(None)           # every ray: views, not copies
            self.cameras.append((rays, local, params.column[c, local]))
        self._photo_pattern = RowPattern(ray_photo, 2, 6, n_photos)
        self._point_pattern = RowPattern(ray_point, 2, 3, n_points)

    def photo_rows(self, b):
        """Sparse (2k x 6n) of the rays' rows b (k, 2, 6) by their photos' unknowns."""
        return self._photo_pattern.matrix(b)

    def point_rows(self, c):
        """Sparse (2k x 3m) of the rays' rows c (k, 2, 3) by their points' unknowns."""
        return self._point_pattern.matrix(c)


def border_normals(lin, params, theta, layout, fixed, structure):
    """:class:`BorderNormals` from a linearization with its camera Jacobian E (k, 2, 67): per
    camera, its rays' E at the estimated parameters' columns (whitened, kept for
    :func:`reduce_border`, which forms B' P E with its reduction), summed as E' P E, C' P E per
    point (the sparse product of the rays' point rows, BorderLayout.point_rows) and E' P l;
    the photos' observations' J_θ (GNSS, IMU) as J_θ' P J_θ, J' P J_θ per photo and J_θ' P l;
    the priors (params.prior_sigma > 0) add 1/sigma^2 on the diagonal and (start - theta)/sigma^2
    to the right-hand side."""
    g, n, m = layout.g, layout.n, layout.m
    N, gt = np.zeros((g, g)), np.zeros(g)
    U, V = np.zeros((n, 6, g)), np.zeros((m, 3, layout.gc))
    sw = np.sqrt(lin.weight)
    b, c = lin.jac_photo * sw[:, :, None], lin.jac_point * sw[:, :, None]
    gc = layout.gc
    e = np.zeros((layout.k, 2, gc))                                    # P^1/2 E, camera columns
    # E is parameter-major underneath (engine.geometry.distortion): its columns gathered there
    by_column = np.transpose(lin.jac_camera, (2, 1, 0))
    for rays, local, cols in layout.cameras:
        # a camera's columns are consecutive (engine.problem.calibration numbers them so)
        dest = slice(cols[0], cols[-1] + 1)
        if isinstance(rays, slice):            # every ray: in place, without gathering copies
            np.multiply(by_column[local].transpose(2, 1, 0), sw[:, :, None], out=e[:, :, dest])
        else:
            e[rays, :, dest] = by_column[local][:, :, rays].transpose(2, 1, 0) * sw[rays][:, :, None]
    e2 = e.reshape(2 * layout.k, gc)
    photo_rows, point_rows = layout.photo_rows(b), layout.point_rows(c)
    if gc:
        N[:gc, :gc] += e2.T @ e2
        gt[:gc] += e2.T @ (lin.residual * sw).ravel()
        V[:] = (point_rows.T @ e2).reshape(m, 3, gc)                    # C' P E per point
        V[~structure.singles] = 0.0        # points of geodetic networks are not eliminated alone
    for obs in (lin.photo_obs or {}).values():      # GNSS and IMU: lever arm, boresight, strips
        jw = obs.jac_theta * obs.weight[:, :, None]
        N += np.einsum("qri,qrj->ij", jw, obs.jac_theta)
        gt += np.einsum("qri,qr->i", jw, obs.residual)
        add_rows(U, obs.photo, np.einsum("qra,qri->qai", obs.jacobian, jw))
    V[fixed] = 0.0
    weighted = params.prior_sigma > 0
    pw = np.where(weighted, 1.0 / np.where(weighted, params.prior_sigma, 1.0) ** 2, 0.0)
    d = params.start - theta
    N[np.arange(g), np.arange(g)] += pw
    gt += pw * d
    return BorderNormals(N, gt, U, V, float(np.sum(pw * d ** 2)), (photo_rows, point_rows, e2))


@dataclass
class ReducedBorder:
    """The border after the points' elimination: S_xθ (ordered, 6n x g), S_θθ, r_θ, and the
    points' Y_θ = V^-1 V_θ (m, 3, gc) for back-substitution and covariances."""
    S_x: np.ndarray
    S_t: np.ndarray
    r_t: np.ndarray
    Y: np.ndarray


def reduce_border(structure, normals, bn, v_inv, layout, damping=0.0):
    """:class:`ReducedBorder`: S_xθ = U_θ - W V^-1 V_θ (per ray W_jp Y_p summed per photo),
    S_θθ = N_θθ - V_θ' V^-1 V_θ, r_θ = g_θ - V_θ' V^-1 g_p, the point terms on the camera
    columns only; ``damping`` multiplies the diagonal of N_θθ by (1 + lambda) as the solver
    does the photos' and points'."""
    Y = np.matmul(v_inv, bn.V)                                        # (m, 3, gc)
    g, gc, m = bn.N.shape[0], bn.V.shape[2], len(Y)
    S_x = bn.U.copy()
    if gc:
        # U_θ - sum_a W_a Y_p(a) per photo = sum_a (P^1/2 B_a)' P^1/2 (E_a - C_a Y_p(a)): two
        # sparse products of the rays' rows (BorderLayout), no per-ray gathers
        photo_rows, point_rows, e2 = bn.rows
        ecy = e2 - point_rows @ Y.reshape(3 * m, gc)
        S_x[:, :, :gc] += (photo_rows.T @ ecy).reshape(-1, 6, gc)
    S_t = bn.N.copy()
    S_t[:gc, :gc] -= bn.V.reshape(3 * m, gc).T @ Y.reshape(3 * m, gc)
    if damping:
        S_t[np.arange(g), np.arange(g)] += damping * np.diag(bn.N)
    r_t = bn.g.copy()
    r_t[:gc] -= Y.reshape(3 * m, gc).T @ normals.g_point.reshape(3 * m)
    return ReducedBorder(structure.to_ordered(S_x), S_t, r_t, Y)


@dataclass
class BorderSolution:
    """The factorized border: K = S^-1 S_xθ (ordered, 6n x g) and C = S_θθ - S_xθ' K
    (Jacobi-scaled Cholesky factor)."""
    K: np.ndarray
    scale: np.ndarray
    chol: tuple

    def inverse_and_root(self):
        """(C^-1, T) with T T' = C^-1 from the factor of the Jacobi-scaled C = D R R' D:
        T = D^-1 R^-T (upper triangular; R^-1 by LAPACK trtri) and C^-1 = D^-1 R^-T R^-1 D^-1
        (lauum), each g^3 / 3 flops: a third of the solves with the identity and no second
        Cholesky."""
        c, lower = self.chol
        r_inv, info = dtrtri(c if lower else c.T, lower=1)
        if info != 0:
            raise LinAlgError("the border's factor is singular")
        r_inv = np.tril(r_inv)
        q, info = dlauum(r_inv, lower=1)                   # lower triangle of R^-T R^-1
        if info != 0:
            raise LinAlgError("lauum failed")
        q = np.tril(q)
        q = q + np.tril(q, -1).T
        d = 1.0 / self.scale
        return q * np.outer(d, d), r_inv.T * d[:, None]

    def solve(self, b):
        """C^-1 b for b (g,) or (g, q)."""
        d = self.scale.reshape((-1,) + (1,) * (np.ndim(b) - 1))
        return cho_solve(self.chol, b / d, check_finite=False) / d


def factor_border(solve, reduced, names, K=None):
    """:class:`BorderSolution` from ``solve(b)`` = S^-1 b (ordered; a factor's solve, or a
    sequential block's), or from K = S^-1 S_xθ when known; a singular C names the parameters
    the block cannot determine."""
    K = solve(reduced.S_x) if K is None else K
    return BorderSolution(K, *scaled_cholesky(reduced.S_t - reduced.S_x.T @ K, names))


def scaled_cholesky(C, names, explain=None):
    """(scale, Cholesky factor) of the Jacobi-scaled C = S_θθ - S_xθ' S^-1 S_xθ; a singular C
    names the border unknowns most involved (in ``explain``, a message with {} for their names,
    when the border is not the global unknowns')."""
    C = 0.5 * (C + C.T)
    d = np.sqrt(np.abs(np.diag(C)))
    scale = np.where(d > 0, d, 1.0)
    try:
        chol = cho_factor(C / np.outer(scale, scale), lower=True, check_finite=False)
        if not np.all(np.isfinite(chol[0])) or np.min(np.abs(np.diag(chol[0]))) < 1e-7:
            raise LinAlgError("near singular")
    except LinAlgError:
        w, v = np.linalg.eigh(C / np.outer(scale, scale))
        worst = np.argsort(-np.abs(v[:, 0]))[:4]
        if explain is not None:
            raise SingularSystemError(explain.format(", ".join(names[i] for i in worst))) from None
        raise SingularSystemError(
            "The global unknowns (calibrated camera parameters, lever arms, boresights, GNSS "
            "corrections per strip) are not determined by the block (their normal equations are "
            "singular); most involved: " + ", ".join(names[i] for i in worst)
            + ". Calibrate fewer parameters or give them a-priori standard deviations (camera "
            "parameters: add convergent or rotated photos; a strip's corrections need GNSS on its "
            "photos; a lever arm and strip shifts are one offset per flight direction).") from None
    return scale, chol


def solve_bordered(solve, reduced, rhs, solution):
    """(dx ordered (6n,), dθ (g,)) of the arrowhead system: dθ = C^-1 (r_θ - K' r),
    dx = S^-1 r - K dθ."""
    x0 = solve(rhs)
    d_theta = solution.solve(reduced.r_t - reduced.S_x.T @ x0)
    return x0 - solution.K @ d_theta, d_theta


def point_couplings(structure, W, ray_photo, M):
    """(m, 3, q) sum over the rays a of every point of W_a' M_j(a), M (n, 6, q) per photo (the
    points of geodetic networks: zero): for many columns one block-sparse product (W' as a
    (3m x 6n) BSR matrix of 3x6 blocks, rays ordered by point), for few one batched product
    per group of points with the same number of rays over the (6 n_rays) stacked rows
    (gathering M per ray costs more than the sparse product from SPARSE_COLUMNS on)."""
    q = M.shape[2]
    m, n = structure.n_points, M.shape[0]
    if q >= SPARSE_COLUMNS:
        ray_point = structure.ray_point
        order = np.argsort(ray_point, kind="stable")
        blocks = np.swapaxes(W[order], 1, 2)
        if not structure.singles.all():
            blocks[~structure.singles[ray_point[order]]] = 0.0
        indptr = np.concatenate([[0], np.cumsum(np.bincount(ray_point, minlength=m))])
        A = sp.bsr_matrix((blocks, ray_photo[order], indptr), shape=(3 * m, 6 * n))
        return (A @ M.reshape(6 * n, q)).reshape(m, 3, q)
    out = np.zeros((m, 3, q))
    for grp in structure.groups:
        step = max(1, int(GROUP_ROWS // (6 * grp.n * max(q, 1))))
        for a in range(0, len(grp.points), step):
            rays = grp.rays[a:a + step]
            P = len(rays)
            w = W[rays].reshape(P, 6 * grp.n, 3)
            k = M[ray_photo[rays]].reshape(P, 6 * grp.n, q)
            out[grp.points[a:a + step]] = np.matmul(np.swapaxes(w, 1, 2), k)
    return out


class Border:
    """The rank-g covariance terms of the global unknowns (see the module docstring), from a
    factorized border. ``structure`` orders the photos; ``W`` (k, 6, 3) and the rays of the
    :class:`BorderLayout` give the points' H_p.

    With C^-1 = L L' (L = D^-1 R^-T from C's factor, BorderSolution.inverse_and_root) every
    term is a product of rooted rows: G = H L for the photos
    (``G_photo``) and points (``G_point``), E L for the rays' Jacobians by the global unknowns
    (:meth:`rooted`); H C^-1 H' = G G'. The points' G_p = Y_p L_c - V_p^-1 W_p'(K L), L_c the
    camera rows of L, so that the (3m x g) rows are never multiplied by L."""

    def __init__(self, structure, solution, reduced, W, layout, wk=None):
        self.solution, self.reduced, self.layout = solution, reduced, layout   # for solves with it later
        self.Q, self._root = solution.inverse_and_root()             # C^-1 and L
        self.G_photo = self.rooted(structure.from_ordered(solution.K))   # (n, 6, g)
        # sum_j W_jp' K_j L per point (from ``wk`` = sum_j W_jp' K_j when the sequential engine
        # kept it current)
        self._wkl = (point_couplings(structure, W, layout.ray_photo, self.G_photo) if wk is None
                     else self.rooted(wk))
        self._Y = reduced.Y                                           # camera columns only
        self.G_point = None

    def rooted(self, H):
        """H L (..., r, g) as one product of the stacked rows."""
        g = H.shape[-1]
        return (H.reshape(-1, g) @ self._root).reshape(H.shape)

    def set_point_inverses(self, v_inv):
        """G_p = H_p L of every point, with its V_p^-1 (m, 3, 3): H_p = Y_p - V_p^-1 sum_j W_jp' K_j."""
        gc = self._Y.shape[2]
        self.G_point = -np.matmul(v_inv, self._wkl)
        if gc:
            self.G_point += (self._Y.reshape(-1, gc) @ self._root[:gc]).reshape(self.G_point.shape)
        return self

    def photo_terms(self):
        """(n, 6, 6) H_j C^-1 H_j' to add to the photos' cofactors."""
        G = self.G_photo
        return np.matmul(G, np.swapaxes(G, 1, 2))

    def point_terms(self):
        """(m, 3, 3) H_p C^-1 H_p' to add to the points' cofactors (the six products of rows of
        G_p, summed over g: faster than a batched product of 3-row matrices)."""
        G = self.G_point
        out = np.empty((len(G), 3, 3))
        for i in range(3):
            for j in range(i, 3):
                out[:, i, j] = out[:, j, i] = np.einsum("mg,mg->m", G[:, i], G[:, j])
        return out

    def point_pair_terms(self, a, b):
        """(q, 3, 3) H_p C^-1 H_q' of the point pairs (a[i], b[i])."""
        return np.matmul(self.G_point[a], np.swapaxes(self.G_point[b], 1, 2))

    def cross_terms(self, ray_photo, ray_point):
        """(k, 6, 3) H_j C^-1 H_p' to add to the rays' photo-point cross cofactors."""
        out = np.empty((len(ray_photo), 6, 3))
        Gj, Gp = self.G_photo, self.G_point
        for a in range(0, len(ray_photo), CHUNK):
            s = slice(a, a + CHUNK)
            out[s] = np.matmul(Gj[ray_photo[s]], np.swapaxes(Gp[ray_point[s]], 1, 2))
        return out

    def point_ray_terms(self, E, ray_point):
        """(r, 3, 2) Q_pθ E' = -H_p C^-1 E' of rays with their Jacobians E (r, 2, g) by the
        global unknowns: how a ray moves its point through the global unknowns."""
        return -np.matmul(self.G_point[ray_point], np.swapaxes(self.rooted(E), 1, 2))

    def photo_observation_terms(self, J, Jt, photo):
        """(q, 3) the diagonal of what the global unknowns add to the A Q A' of the photos'
        observations (GNSS, IMU) beyond J Q_jj J' (Q_jj with its rank-g term): with T = J H_j,
            Jt C^-1 Jt' - T C^-1 Jt' - Jt C^-1 T'."""
        t = np.matmul(J, self.G_photo[photo])                         # (q, 3, g): T L
        jl = self.rooted(Jt)
        return np.einsum("qrg,qrg->qr", jl, jl) - 2.0 * np.einsum("qrg,qrg->qr", jl, t)

    def ray_terms(self, B, C, E_of, ray_photo, ray_point):
        """(k, 2, 2) what the global unknowns add to a ray's A Q A' beyond the photo, point and
        cross cofactors (each with its rank-g term already): with T = B H_j + C H_p and E the
        rays' Jacobians by the global unknowns (``E_of(rays)``, (r, 2, g), asked for chunks),
            E C^-1 E' - T C^-1 E' - E C^-1 T'."""
        out = np.empty((len(ray_photo), 2, 2))
        for a in range(0, len(ray_photo), CHUNK):
            s = slice(a, a + CHUNK)
            t = np.matmul(B[s], self.G_photo[ray_photo[s]]) + np.matmul(C[s], self.G_point[ray_point[s]])
            el = self.rooted(E_of(s))                                  # (k, 2, g): E L
            te = np.matmul(el, np.swapaxes(t, 1, 2))                   # E Q T'
            out[s] = np.matmul(el, np.swapaxes(el, 1, 2)) - te - np.swapaxes(te, 1, 2)
        return out
