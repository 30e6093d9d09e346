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
from scipy.linalg import LinAlgError, cho_factor, cho_solve

from ..errors import SingularSystemError

CHUNK = 200_000     # rays per batched product (bounds the (chunk, 6, g) temporaries)


@dataclass
class BorderNormals:
    """The normal-equation blocks of the global unknowns."""
    N: np.ndarray        # (g, g) E' P E + prior weights
    g: np.ndarray        # (g,) E' P l + prior terms
    U: np.ndarray        # (n, 6, g) photo couplings B' P E
    V: np.ndarray        # (m, 3, g) point couplings C' P E (zero rows at fixed components)
    cost: float          # the priors' share of v'Pv


def border_normals(lin, params, theta, ray_photo, ray_point, ray_camera, fixed, n_photos):
    """:class:`BorderNormals` from a linearization with its camera Jacobian E (k, 2, 11): the
    rays' E, mapped to the columns of theta (params.column of the ray's camera), summed as
    E' P E, B' P E per photo, C' P E per point and E' P l; the priors (params.prior_sigma > 0)
    add 1/sigma^2 on the diagonal and (start - theta)/sigma^2 to the right-hand side."""
    g = params.size
    m = len(fixed)
    col = params.column[ray_camera]                                   # (k, 11), -1: held
    held = col < 0
    sw = np.sqrt(lin.weight)
    E = lin.jac_camera * sw[:, :, None]
    E[np.broadcast_to(held[:, None, :], E.shape)] = 0.0
    B = lin.jac_photo * sw[:, :, None]
    C = lin.jac_point * sw[:, :, None]
    wl = lin.residual * sw
    dest = np.where(held, g, col)                                     # column g: dropped
    G = g + 1
    N = np.zeros(G * G)
    gt = np.zeros(G)
    U = np.zeros(n_photos * 6 * G)
    V = np.zeros(m * 3 * G)
    for a in range(0, len(col), CHUNK):
        s = slice(a, a + CHUNK)
        e, d = E[s], dest[s]
        N += np.bincount((d[:, :, None] * G + d[:, None, :]).ravel(),
                         weights=np.matmul(np.swapaxes(e, 1, 2), e).ravel(), minlength=G * G)
        gt += np.bincount(d.ravel(), weights=np.einsum("kri,kr->ki", e, wl[s]).ravel(), minlength=G)
        be = np.matmul(np.swapaxes(B[s], 1, 2), e)                    # (k, 6, 11)
        idx = (ray_photo[s][:, None, None] * 6 + np.arange(6)[None, :, None]) * G + d[:, None, :]
        U += np.bincount(idx.ravel(), weights=be.ravel(), minlength=U.size)
        ce = np.matmul(np.swapaxes(C[s], 1, 2), e)                    # (k, 3, 11)
        idx = (ray_point[s][:, None, None] * 3 + np.arange(3)[None, :, None]) * G + d[:, None, :]
        V += np.bincount(idx.ravel(), weights=ce.ravel(), minlength=V.size)
    N = N.reshape(G, G)[:g, :g]
    gt = gt[:g]
    U = U.reshape(n_photos, 6, G)[:, :, :g]
    V = V.reshape(m, 3, G)[:, :, :g]
    V[fixed] = 0.0
    weighted = params.prior_sigma > 0
    w = np.where(weighted, 1.0 / np.where(weighted, params.prior_sigma, 1.0) ** 2, 0.0)
    d = params.start - theta
    N[np.arange(g), np.arange(g)] += w
    gt += w * d
    return BorderNormals(N, gt, U, V, float(np.sum(w * d ** 2)))


@dataclass
class ReducedBorder:
    """The border after the points' elimination: S_xθ (ordered, 6n x g), S_θθ, r_θ, and the
    points' Y_θ = V^-1 V_θ (m, 3, g) for back-substitution and covariances."""
    S_x: np.ndarray
    S_t: np.ndarray
    r_t: np.ndarray
    Y: np.ndarray


def reduce_border(structure, normals, bn, v_inv, ray_photo, ray_point, damping=0.0):
    """:class:`ReducedBorder`: S_xθ = U_θ - W V^-1 V_θ (per ray W_jp Y_p summed per photo),
    S_θθ = N_θθ - V_θ' V^-1 V_θ, r_θ = g_θ - V_θ' V^-1 g_p; ``damping`` multiplies the
    diagonal of N_θθ by (1 + lambda) as the solver does the photos' and points'."""
    Y = np.matmul(v_inv, bn.V)                                        # (m, 3, g)
    g = bn.N.shape[0]
    n = structure.n_photos
    S_x = bn.U.reshape(-1).copy()
    for a in range(0, len(ray_photo), CHUNK):
        s = slice(a, a + CHUNK)
        wy = np.matmul(normals.W[s], Y[ray_point[s]])                 # (k, 6, g)
        idx = (ray_photo[s][:, None, None] * 6 + np.arange(6)[None, :, None]) * g + np.arange(g)
        S_x -= np.bincount(idx.ravel(), weights=wy.ravel(), minlength=S_x.size)
    S_t = bn.N - np.einsum("mia,mib->ab", bn.V, Y)
    if damping:
        S_t[np.arange(g), np.arange(g)] += damping * np.diag(bn.N)
    r_t = bn.g - np.einsum("mia,mi->a", Y, normals.g_point)
    return ReducedBorder(structure.to_ordered(S_x.reshape(n, 6, g)), S_t, r_t, Y)


@dataclass
class BorderSolution:
    """The factorized border: K = S^-1 S_xθ (ordered, 6n x g) and C = S_θθ - S_xθ' K
    (Jacobi-scaled Cholesky factor)."""
    K: np.ndarray
    scale: np.ndarray
    chol: tuple

    def inverse(self):
        """C^-1 (g x g): the cofactors of the global unknowns."""
        g = len(self.scale)
        return cho_solve(self.chol, np.eye(g)) / np.outer(self.scale, self.scale)

    def solve(self, b):
        """C^-1 b."""
        return cho_solve(self.chol, b / self.scale) / self.scale


def factor_border(solve, reduced, names):
    """:class:`BorderSolution` from ``solve(b)`` = S^-1 b (ordered; a factor's solve, or a
    sequential block's); a singular C names the parameters the block cannot determine."""
    K = solve(reduced.S_x)
    C = reduced.S_t - reduced.S_x.T @ K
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
        raise SingularSystemError(
            "The camera parameters to calibrate are not determined by the block (their normal "
            "equations are singular); most involved: " + ", ".join(names[i] for i in worst)
            + ". Calibrate fewer parameters, give them a-priori standard deviations, or add "
            "convergent or rotated photos.") from None
    return BorderSolution(K, scale, chol)


def solve_bordered(solve, reduced, rhs, solution):
    """(dx ordered (6n,), dθ (g,)) of the arrowhead system: dθ = C^-1 (r_θ - K' r),
    dx = S^-1 r - K dθ."""
    x0 = solve(rhs)
    d_theta = solution.solve(reduced.r_t - reduced.S_x.T @ x0)
    return x0 - solution.K @ d_theta, d_theta


class Border:
    """The rank-g covariance terms of the global unknowns (see the module docstring), from a
    factorized border. ``structure`` orders the photos; ``W`` (k, 6, 3) and the rays' photo and
    point give the points' H_p."""

    def __init__(self, structure, solution, reduced, W, ray_photo, ray_point, n_points):
        self.Q = solution.inverse()                                   # C^-1
        self.H_photo = structure.from_ordered(solution.K)             # (n, 6, g)
        g = self.Q.shape[0]
        wk = np.zeros(n_points * 3 * g)
        for a in range(0, len(ray_photo), CHUNK):
            s = slice(a, a + CHUNK)
            t = np.matmul(np.swapaxes(W[s], 1, 2), self.H_photo[ray_photo[s]])    # (k, 3, g)
            idx = (ray_point[s][:, None, None] * 3 + np.arange(3)[None, :, None]) * g + np.arange(g)
            wk += np.bincount(idx.ravel(), weights=t.ravel(), minlength=wk.size)
        # H_p = V_p^-1 (V_θp - sum_j W_jp' K_j) = Y_p - V_p^-1 (sum_j W_jp' K_j)
        self._wk = wk.reshape(n_points, 3, g)
        self._Y = reduced.Y
        self.H_point = None
        try:
            self._root = np.linalg.cholesky(self.Q)
        except np.linalg.LinAlgError:       # C^-1 of a determined border is positive definite
            w, v = np.linalg.eigh(self.Q)
            self._root = v * np.sqrt(np.maximum(w, 0.0))

    def set_point_inverses(self, v_inv):
        """H_p of every point, with its V_p^-1 (m, 3, 3)."""
        self.H_point = self._Y - np.matmul(v_inv, self._wk)
        return self

    def photo_terms(self):
        """(n, 6, 6) H_j C^-1 H_j' to add to the photos' cofactors."""
        G = np.matmul(self.H_photo, self._root)
        return np.matmul(G, np.swapaxes(G, 1, 2))

    def point_terms(self):
        """(m, 3, 3) H_p C^-1 H_p' to add to the points' cofactors."""
        G = np.matmul(self.H_point, self._root)
        return np.matmul(G, np.swapaxes(G, 1, 2))

    def cross_terms(self, ray_photo, ray_point):
        """(k, 6, 3) H_j C^-1 H_p' to add to the rays' photo-point cross cofactors."""
        out = np.empty((len(ray_photo), 6, 3))
        Gj = np.matmul(self.H_photo, self._root)
        Gp = np.matmul(self.H_point, self._root)
        for a in range(0, len(ray_photo), CHUNK):
            s = slice(a, a + CHUNK)
            out[s] = np.matmul(Gj[ray_photo[s]], np.swapaxes(Gp[ray_point[s]], 1, 2))
        return out

    def ray_terms(self, B, C, E, ray_photo, ray_point):
        """(k, 2, 2) what the camera parameters add to a ray's A Q A' beyond the photo, point and
        cross cofactors (each with its rank-g term already): with T = B H_j + C H_p,
            E C^-1 E' - T C^-1 E' - E C^-1 T'."""
        out = np.empty((len(ray_photo), 2, 2))
        for a in range(0, len(ray_photo), CHUNK):
            s = slice(a, a + CHUNK)
            t = np.matmul(B[s], self.H_photo[ray_photo[s]]) + np.matmul(C[s], self.H_point[ray_point[s]])
            eq = np.matmul(E[s], self.Q)                               # (k, 2, g)
            te = np.matmul(eq, np.swapaxes(t, 1, 2))                   # E Q T'
            out[s] = np.matmul(eq, np.swapaxes(E[s], 1, 2)) - te - np.swapaxes(te, 1, 2)
        return out
