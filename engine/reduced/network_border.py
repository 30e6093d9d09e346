"""Geodetic networks numbered apart: the border of the reduced camera system.

The seed paper's ordering: the unknowns of the networks chosen for the border
(engine.linearize.geodetic_block.choose_routes; their points and direction sets, u in all)
come after the photos. With the tie points eliminated the normal equations are the arrowhead
    [ S    E   ] [dx]   [r  ]        S = U - W V^-1 W'  (the tie points only: engine.reduced.schur)
    [ E'   V_C ] [dθ] = [g_C],       E = W_C, the networks' rays B' P C summed per photo,
V_C the networks' own normal blocks (their rays, control and geodetic observations). S keeps
its band (a network couples no photos in it), and the networks are eliminated last:
    K = S^-1 E,   C = V_C - E' K,   dθ = C^-1 (g_C - K' r),   dx = S^-1 r - K dθ
(engine.reduced.border: the same arrowhead as the global unknowns'). With S = L L' the
iterations need only F = L^-1 E (C = V_C - F'F, K' r = F' L^-1 r, dx = S^-1 (r - E dθ)): half a
solve per column, and less where E's columns begin late in the ordering (a network point is
seen by a few photos; engine.reduced.blocktridiag.BlockCholesky.forward); K = L^-T F is formed
for the covariances only.

The Gauss-Newton iterations before the solution need only the steps, not C itself: there
dθ solves C dθ = g_C - E' S^-1 r by conjugate gradients (Hestenes & Stiefel 1952, preconditioned
with the networks' own sparse V_C), each product C v = V_C v - E' S^-1 (E v) one banded solve,
O(n b) in place of F's O(n b g) and C's O(n g^2); the solution's factorization (covariances,
the last step) is the exact one above. A preconditioned solve that does not reach its
tolerance falls back to the exact factorization.

Covariances (the inverse of a bordered matrix), with C^-1 = L L' and G_j = K_j L:
    Q_θθ = C^-1 (the networks' blocks),   Q_jθ = -K_j C^-1 (photo j),
    Q_jk = [S^-1]_jk + G_j G_k'           (photos j, k),
so that the full photo covariance on the band of the selected inverse is that of S^-1 plus
G_j G_k' (:meth:`NetworkTerms.add_to`, dense products per band block): every marginal that follows
from the photos' (tie points V^-1 + Y' Q_photos Y, dense networks, the rays' cross blocks)
is then exact through the selected-inverse code, at (6n x band x g), never (tie points x g).
A pair of tie points' relative covariance adds H_p C^-1 H_q' with
H_p L = -V_p^-1 sum_j W_jp' G_j, formed for the asked points only.
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.linalg.blas import dtrmm
from scipy.sparse.linalg import splu

from .border import BorderSolution, ReducedBorder, scaled_cholesky

CG_TOLERANCE = 1e-12      # relative residual |b - C dθ| / |b| of an iteration's step
CG_MAX_ITERATIONS = 300


@dataclass
class NetworkColumns:
    """Where the border networks' unknowns go: for each border cluster group k (of
    structure.cluster_groups) its first column; every column's block unknown (3 p + c for a
    point component, 3 m + s for a set's orientation)."""
    groups: list             # indices into structure.cluster_groups
    first: np.ndarray        # (len(groups),) first column of each group's clusters (u each)
    unknown: np.ndarray      # (g,) block unknown index of every column
    size: int

    @classmethod
    def of(cls, structure):
        groups = list(structure.border_groups)
        sizes = [structure.cluster_groups[k].unknowns.size for k in groups]
        first = np.r_[0, np.cumsum(sizes)[:-1]].astype(np.int64) if groups else np.zeros(0, dtype=np.int64)
        unknown = structure.border_unknowns
        return cls(groups, first, unknown, len(unknown))

    def names(self, point_ids, set_ids, m):
        """A name for every column ("P17 east", "set S3 orientation")."""
        out = []
        for u in self.unknown:
            if u < 3 * m:
                out.append(f"{point_ids[u // 3]} {('east', 'north', 'up')[u % 3]}")
            else:
                out.append(f"set {set_ids[u - 3 * m] if set_ids is not None else u - 3 * m} orientation")
        return out


def reduce_networks(structure, normals, columns, damping=0.0):
    """:class:`engine.reduced.border.ReducedBorder` of the border networks: S_xθ = E (ordered,
    6n x g, sparse: a network point's column has the rows of the few photos that see it),
    S_θθ = V_C (block diagonal per network, sparse: a network's observations join few of its
    unknowns), both as engine.linearize.normals.border_normals formed them, and r_θ = g_C;
    ``damping`` multiplies the diagonal of V_C by (1 + lambda) as reduce_points does the
    photos' and points'."""
    g = columns.size
    r_t = np.zeros(g)
    for k, first in zip(columns.groups, columns.first):
        r_t[first:first + normals.gC[k].size] = normals.gC[k].ravel()
    E, S_t = normals.border
    if damping:                 # on the diagonal's entries: the same sparsity as undamped
        S_t = S_t.copy()
        S_t.setdiag(S_t.diagonal() * (1.0 + damping))
    return ReducedBorder(E, S_t, r_t, np.zeros((structure.n_points, 3, 0)))


@dataclass
class NetworkSolution(BorderSolution):
    """The factorized border of the networks: F = L^-1 S_xθ (ordered) with the photos' factor
    L, and C's scaled Cholesky factor; K = S^-1 S_xθ (:meth:`couplings`) when asked. For an
    iteration's step only (``exact`` False in :func:`factor_networks`): F and C absent, the
    preconditioner's factorization of V_C for conjugate gradients, with V_C sparse
    (``pre``: (splu, V_C))."""
    F: np.ndarray = None
    factor: object = None
    pre: object = None
    names: list = None

    def couplings(self):
        """K = L^-T F (ordered, 6n x g), formed once."""
        if self.K is None:
            self.K = self.factor.backward(self.F)
        return self.K


def factor_networks(factor, reduced, names, exact=True):
    """:class:`NetworkSolution` from the photos' factor (engine.reduced.blocktridiag.BlockCholesky);
    a singular C names the network unknowns the block cannot determine. ``exact`` False: for
    an iteration's step by conjugate gradients (module docstring), V_C's sparse factorization
    only (the exact one where V_C is singular, so that it names the unknowns)."""
    if not exact:
        try:
            v_c = reduced.S_t.tocsc()
            pre = splu(v_c, permc_spec="MMD_AT_PLUS_A")
            # the products of conjugate gradients with the sparse E (a network point's column
            # has the rows of a few photos) and V_C
            return NetworkSolution(None, None, None, None, factor, (pre, v_c), names)
        except RuntimeError:        # V_C singular: its exact factorization says where
            pass
    F, FF = factor.forward(reduced.S_x.toarray(), gram=True)
    scale, chol = scaled_cholesky(reduced.S_t.toarray() - FF, names, explain=(
        "The geodetic networks numbered apart are not determined by the block and their "
        "observations (their normal equations are singular); most involved: {}. Give the "
        "networks' points more observations or control."))
    return NetworkSolution(None, scale, chol, F, factor)


def solve_networks(reduced, rhs, solution):
    """(dx ordered (6n,), dθ (g,)) of the arrowhead: dθ = C^-1 (r_θ - F' L^-1 r),
    dx = S^-1 (r - S_xθ dθ)."""
    factor = solution.factor
    if solution.F is None:
        d_theta = _conjugate_gradients(reduced, rhs, solution)
        if d_theta is None:      # not to tolerance: the exact factorization
            return solve_networks(reduced, rhs, factor_networks(factor, reduced, solution.names))
    else:
        y = factor.forward(rhs[:, None])[:, 0]
        d_theta = solution.solve(reduced.r_t - solution.F.T @ y)
    return factor.solve(rhs - reduced.S_x @ d_theta), d_theta


def _conjugate_gradients(reduced, rhs, solution):
    """dθ of C dθ = r_θ - E' S^-1 r by preconditioned conjugate gradients (Hestenes & Stiefel
    1952: x += a p, r -= a C p, a = r'z / p'C p, z = M^-1 r, p = z + (r'z)_new / (r'z)_old p,
    M = V_C), C v = V_C v - E' S^-1 E v; None when CG_MAX_ITERATIONS do not reach CG_TOLERANCE
    or C shows itself not positive definite (p'Cp <= 0)."""
    solve = solution.factor.solve
    pre, v_c = solution.pre
    E = reduced.S_x

    def apply(v):
        return v_c @ v - E.T @ solve(E @ v)

    b = reduced.r_t - E.T @ solve(rhs)
    norm_b = float(np.linalg.norm(b))
    x = np.zeros_like(b)
    if norm_b == 0.0:
        return x
    r = b.copy()
    z = pre.solve(r)
    p = z.copy()
    rz = float(r @ z)
    for _ in range(CG_MAX_ITERATIONS):
        cp = apply(p)
        curvature = float(p @ cp)
        if not np.isfinite(curvature) or curvature <= 0.0:
            return None          # C not positive definite: the exact factorization says where
        a = rz / curvature
        x += a * p
        r -= a * cp
        if np.linalg.norm(r) <= CG_TOLERANCE * norm_b:
            return x
        z = pre.solve(r)
        rz, rz_old = float(r @ z), rz
        p = z + (rz / rz_old) * p
    return None


def scatter_networks(columns, d_theta, dx_point, dx_sets):
    """The networks' corrections dθ (g,) into the points' (m, 3) and sets' (s,) corrections,
    in place."""
    m3 = dx_point.size
    u = columns.unknown
    pt = u < m3
    dx_point.reshape(-1)[u[pt]] = d_theta[pt]
    dx_sets[u[~pt] - m3] = d_theta[~pt]


def network_cofactors(columns, structure, Q):
    """Per cluster group the (P, u, u) cofactor blocks of its networks, for the border groups
    (others None): the diagonal blocks of Q = C^-1."""
    out = [None] * len(structure.cluster_groups)
    for k, first in zip(columns.groups, columns.first):
        grp = structure.cluster_groups[k]
        P, u = len(grp.clusters), grp.u
        out[k] = np.stack([Q[first + i * u:first + (i + 1) * u, first + i * u:first + (i + 1) * u]
                           for i in range(P)])
    return out


class NetworkTerms:
    """The border networks' covariance terms (module docstring) from the factorized border:
    C^-1 = L L' with ``root`` L (upper triangular), its diagonal blocks per network
    ``cofactor_blocks`` (:func:`network_cofactors`), C's scaled Cholesky ``factor`` (its
    ``solve``), ``G_ordered`` = K L (ordered, 6n x g)
    and ``G_photo`` the same per photo (n, 6, g), ``row`` the column of every point unknown (-1
    outside the border); the photo-pair slot terms, the rays' cross blocks with the networks'
    points, and the relative terms of chosen point pairs."""

    CHUNK = 4000     # rays per batched product (bounds the (chunk, 6, g) gathers)

    def __init__(self, structure, solution, columns, W, v_inv, ray_photo):
        self.structure, self.columns = structure, columns
        Q, self.root = solution.inverse_and_root()                       # the root upper triangular
        self.cofactor_blocks = network_cofactors(columns, structure, Q)
        del Q
        # C's factor (not its inverse) for solves: backward stable where C^-1 b is not (C mixes
        # metres and radians); engine.sequential.network_border_update
        self.factor = BorderSolution(None, solution.scale, solution.chol)
        # G = K T as (T' K')' by BLAS trmm: half the flops of a full product
        self.G_ordered = dtrmm(1.0, self.root, solution.couplings().T, side=0, lower=0, trans_a=1).T
        self.G_photo = structure.from_ordered(self.G_ordered)              # (n, 6, g)
        m3 = 3 * structure.n_points
        self.row = np.full(m3, -1)                     # column of each network point unknown
        pt = np.flatnonzero(columns.unknown < m3)
        self.row[columns.unknown[pt]] = pt
        self._W, self._v_inv, self._ray_photo = W, v_inv, ray_photo

    def add_to(self, z):
        """A copy of the selected inverse ``z`` (engine.reduced.blocktridiag.BlockTridiagonal,
        ordered) with G G' added on its band: the diagonal blocks G_i G_i' and subdiagonal blocks
        G_{i+1} G_i' of the ordered rows of G, dense products per block of the band."""
        out = z.copy()
        G = self.G_ordered
        b = np.r_[0, np.cumsum(z.sizes)]
        for i in range(z.nb):
            gi = G[b[i]:b[i + 1]]
            out.diag[i] = out.diag[i] + gi @ gi.T
            if i < z.nb - 1:
                out.sub[i] = out.sub[i] + G[b[i + 1]:b[i + 2]] @ gi.T
        return out

    def _point_rows(self, points, by_column=None):
        """(len(points), 3, r) rows of ``by_column`` (g, r; default L) at the network points'
        columns (zero for points not in the border)."""
        rows = self.row[3 * np.asarray(points)[:, None] + np.arange(3)]
        return (self.root if by_column is None else by_column)[rows] * (rows >= 0)[:, :, None]

    def cross_terms(self, ray_photo, ray_point):
        """(k, 6, 3) Q_jp = -K_j C^-1 e_p of the rays of the networks' points (zero for the
        others: theirs come from the slots)."""
        out = np.zeros((len(ray_photo), 6, 3))
        mine = np.flatnonzero(self.row[3 * ray_point] >= 0)
        for c in range(0, len(mine), self.CHUNK):
            r = mine[c:c + self.CHUNK]
            out[r] = -np.matmul(self.G_photo[ray_photo[r]], np.swapaxes(self._point_rows(ray_point[r]), 1, 2))
        return out

    def point_pair_terms(self, a, b):
        """(q, 3, 3) H_p C^-1 H_q' of the point pairs (a[i], b[i]) (tie points or the networks'):
        H_p L = -V_p^-1 sum_j W_jp' G_j for a tie point, -L at its rows for a network point."""
        pts, inv = np.unique(np.r_[a, b], return_inverse=True)
        hl = self.h_times(pts, self.root, self.G_photo)
        return np.matmul(hl[inv[:len(a)]], np.swapaxes(hl[inv[len(a):]], 1, 2))

    def h_times(self, pts, by_column, by_photo):
        """(len(pts), 3, r) H_p X of the points ``pts`` (sorted, unique) for a matrix X (g, r) of
        the border's columns given as ``by_column`` = X and ``by_photo`` = K X per photo (n, 6, r):
        -X at a network point's rows, -V_p^-1 sum_j W_jp' (K X)_j for a tie point."""
        hl = -self._point_rows(pts, by_column)                            # network points
        tie = self.row[3 * pts] < 0
        ray_point = self.structure.ray_point
        rays = np.flatnonzero(np.isin(ray_point, pts[tie]))
        if len(rays):
            sums = np.zeros((len(pts), 3, by_photo.shape[2]))
            np.add.at(sums, np.searchsorted(pts, ray_point[rays]),
                      np.matmul(np.swapaxes(self._W[rays], 1, 2), by_photo[self._ray_photo[rays]]))
            hl[tie] = -np.matmul(self._v_inv[pts[tie]], sums[tie])
        return hl
