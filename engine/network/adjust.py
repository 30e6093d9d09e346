"""Adjustment of geodetic networks (no photos): distances, directions, angles, zenith angles,
azimuths and height differences between points, with direction-set orientation unknowns.

The normal equations are sparse (a point couples only to the points it observes); they are
factored by a sparse LU with a fill-reducing ordering, and the marginal covariance blocks of the
points come from solves on blocks of unit columns, never from a dense inverse. Point unknowns
are corrections in each point's level axes (east, north, up), as in the block adjustment.
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from ..errors import DatumDefectError, DivergenceError, InputError
from .approximate import approximate
from ..geometry.geodetic import set_orientation
from ..linearize.geodetic_block import linearize_geodetic, whitening


@dataclass
class NetworkResult:
    points: np.ndarray      # (m, 3) block frame
    point_cov: np.ndarray   # (m, 3, 3) level axes (zero for constant components)
    orientations: np.ndarray  # (sets,) rad
    orientation_sd: np.ndarray
    residual: np.ndarray    # (k,) observed - adjusted (rad or m)
    sigma0: float
    dof: int
    n_observations: int
    n_unknowns: int
    iterations: int
    variance_factor: float
    datum: str = ""
    defect: int = 0


def linearize(problem, x, orient):
    """Residuals (k,) and the sparse design matrix (k x u) at (x, orient); u unknowns are the
    adjusted point components in level axes, then one orientation per direction set (the
    columns of the block's geodetic design matrix that are unknowns here)."""
    level = problem.frame.level_rotations(x)
    resid, A = linearize_geodetic(problem.observations, x, orient, problem.frame, level)
    index = np.full(problem.unknown.shape, -1)
    index[problem.unknown] = np.arange(int(problem.unknown.sum()))
    cols = np.r_[np.flatnonzero(problem.unknown.ravel()), 3 * len(x) + np.arange(len(orient))]
    return resid, A[:, cols].tocsr(), index


def adjust_network(problem, max_iterations=20, tolerance=1e-10, variance_factor="a-posteriori"):
    """Gauss-Newton adjustment of a network with a fixed or weighted datum."""
    o = problem.observations
    if not len(o.kind):
        raise InputError("GEODETIC", "no observations to adjust")
    x = approximate(problem)
    n_sets = 0 if o.set_ids is None else len(o.set_ids)
    orient = np.zeros(n_sets)
    for s in range(n_sets):
        sel = np.flatnonzero(o.set_index == s)
        orient[s] = set_orientation(x[o.station[sel]], x[o.target[sel]], o.value[sel])
    white = whitening(o)
    w = o.active.astype(float)       # unit weights of the whitened rows
    prior = problem.prior_sigma
    scale = max(float(np.ptp(x[:, :2], axis=0).max()), 1.0)
    converged = False
    for it in range(1, max_iterations + 1):
        _, resid, index, N, g, system = _normal_system(problem, x, orient, white, w)
        dx = system.solve(g)
        level = problem.frame.level_rotations(x)
        d_level = np.zeros(x.shape)
        d_level[problem.unknown] = dx[:int(problem.unknown.sum())]
        x = x + np.einsum("mji,mj->mi", level, d_level)
        orient = orient + dx[int(problem.unknown.sum()):]
        step = max(float(np.abs(d_level).max(initial=0)) / scale,
                   float(np.abs(dx[int(problem.unknown.sum()):]).max(initial=0)))
        if step < tolerance:
            converged = True
            break
    if not converged:
        raise DivergenceError(f"The network adjustment did not converge in {max_iterations} "
                              "iterations: check the approximations and gross errors.")
    raw, resid, index, N, g, system = _normal_system(problem, x, orient, white, w)
    vtpv = float(np.sum(w * resid ** 2)) + _prior_vtpv(problem, x)
    n_obs = int(np.count_nonzero(w)) + int(np.count_nonzero(prior[problem.unknown]))
    n_unk = N.shape[0]
    dof = n_obs - n_unk + system.defect
    sigma0 = float(np.sqrt(vtpv / dof)) if dof > 0 else float("nan")
    factor = sigma0 ** 2 if variance_factor == "a-posteriori" and dof > 0 else 1.0
    q_pts, q_orient = _marginals(system.lu, index, system.size, n_sets, n_unk)
    return NetworkResult(x, factor * q_pts, orient, np.sqrt(factor * q_orient), raw, sigma0,
                         dof, n_obs, n_unk, it, factor, system.description, system.defect)


def _normal_system(problem, x, orient, white, w):
    """Linearize at (x, orient), whiten, form N = A'A and g = A'l with the coordinate priors,
    and set up the datum: (raw residuals, whitened residuals, index, N, g, DatumSystem)."""
    raw, A, index = linearize(problem, x, orient)
    resid, A = white @ raw, (white @ A).tocsr()
    N = (A.T @ sp.diags(w) @ A).tocsc()
    g = A.T @ (w * resid)
    N, g = _add_priors(N, g, problem, x, index)
    return raw, resid, index, N, g, DatumSystem(problem, x, A, w, N, index)


def _add_priors(N, g, problem, x, index):
    prior = problem.prior_sigma
    sel = problem.unknown & (prior > 0)
    if not sel.any():
        return N, g
    p = np.zeros(N.shape[0])
    p[index[sel]] = 1.0 / prior[sel] ** 2
    # the prior observes the given approximation (the point's input coordinates)
    given = problem.approx
    level = problem.frame.level_rotations(x)
    diff = np.einsum("mij,mj->mi", level, np.nan_to_num(given - x))
    g = g.copy()
    g[index[sel]] += p[index[sel]] * diff[sel]
    return (N + sp.diags(p)).tocsc(), g


def _prior_vtpv(problem, x):
    prior = problem.prior_sigma
    sel = problem.unknown & (prior > 0)
    if not sel.any():
        return 0.0
    level = problem.frame.level_rotations(x)
    diff = np.einsum("mij,mj->mi", level, np.nan_to_num(problem.approx - x))
    return float(np.sum((diff[sel] / prior[sel]) ** 2))


class DatumSystem:
    """The normal equations with their datum: plain when the control fixes the network, the
    bordered system [[N, H], [H', 0]] with the inner constraints H' x = 0 over the datum points
    when it does not (a free network: minimum trace over those points, Koch 1999, 3.4).

    The datum defect is found, not assumed: the columns of a spatial similarity transform (3
    shifts, 3 rotations, scale, with their effect on set orientations) that the weighted design
    matrix annihilates span the null space of N."""

    def __init__(self, problem, x, A, w, N, index):
        self.n = N.shape[0]
        null = _null_space(problem, x, A, w, index)
        self.defect = null.shape[1]
        if self.defect == 0:
            self.lu = _factor(N, problem, index)
            self.size = self.n
            self.description = "fixed or weighted points"
            return
        pts = problem.datum_points
        if pts is None or not pts.any():
            pts = problem.unknown.any(axis=1)
        sel = np.zeros(self.n, dtype=bool)
        cols = index[pts][problem.unknown[pts]]
        sel[cols] = True
        H = null * sel[:, None]
        if np.linalg.matrix_rank(H) < self.defect:
            raise DatumDefectError("The datum points of the free network do not fix its "
                                   f"{self.defect} datum parameters: choose more datum points.")
        K = sp.bmat([[N, sp.csc_matrix(H)], [sp.csc_matrix(H.T), None]], format="csc")
        try:
            self.lu = splu(K, permc_spec="MMD_AT_PLUS_A")
        except RuntimeError as exc:
            raise DatumDefectError("The free network has a further defect (a point without "
                                   "enough observations).") from exc
        self.size = K.shape[0]
        self.description = (f"free network, defect {self.defect}, minimum trace over "
                            f"{int(pts.sum())} point(s)")

    def solve(self, g):
        if self.size == self.n:
            return self.lu.solve(g)
        return self.lu.solve(np.r_[g, np.zeros(self.size - self.n)])[:self.n]


def _null_space(problem, x, A, w, index):
    """Orthonormal (u, d) basis of the datum directions that the observations leave free."""
    u = A.shape[1]
    n_sets = u - int(problem.unknown.sum())
    unk = problem.unknown
    c = x[unk.any(axis=1)].mean(axis=0) if unk.any() else np.zeros(3)
    spread = max(float(np.abs(x[unk.any(axis=1)] - c).max()), 1.0) if unk.any() else 1.0
    r = (x - c) / spread
    level = problem.frame.level_rotations(x)
    # block-frame displacements of each similarity parameter, then in level axes
    disp = np.zeros((len(x), 3, 7))
    disp[:, :, :3] = np.eye(3)
    zero = np.zeros(len(x))
    rx, ry, rz = r.T
    disp[:, :, 3] = np.stack([zero, -rz, ry], -1)      # rotation about east
    disp[:, :, 4] = np.stack([rz, zero, -rx], -1)      # about north
    disp[:, :, 5] = np.stack([-ry, rx, zero], -1)      # about up (counterclockwise)
    disp[:, :, 6] = r
    disp = np.einsum("mij,mjk->mik", level, disp)
    G = np.zeros((u, 7))
    G[index[unk]] = disp[unk]
    # a counterclockwise turn decreases every azimuth: the orientations follow it
    G[u - n_sets:, 5] = -1.0 / spread
    # an orthonormal basis of the similarity directions that move some unknown (columns that
    # move nothing, or depend on others, are not datum directions)
    q, r, _ = _qr_pivoted(G)
    keep = np.abs(np.diag(r)) > 1e-9 * max(np.abs(np.diag(r)).max(initial=0), 1e-300)
    q = q[:, :int(keep.sum())]
    if not q.shape[1]:
        return np.zeros((u, 0))
    AQ = (A @ q) * np.sqrt(w)[:, None]
    _, sv, vt = np.linalg.svd(AQ, full_matrices=True)
    sv = np.r_[sv, np.zeros(q.shape[1] - len(sv))]
    scale = np.sqrt(max(float((A.multiply(A) @ np.ones(u) * w).max()), 1e-300))
    free = vt[sv <= 1e-9 * scale]
    if not len(free):
        return np.zeros((u, 0))
    return q @ free.T


def _qr_pivoted(a):
    from scipy.linalg import qr
    return qr(a, mode="economic", pivoting=True)


def _factor(N, problem, index):
    try:
        lu = splu(N, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                  options={"SymmetricMode": True})
    except RuntimeError as exc:
        raise DatumDefectError(
            "The network is not determined (datum defect): fix or weight enough points "
            "(2D: 2 points, or 1 point and an azimuth; heights: 1 point; 3D: both). Free "
            "networks (inner constraints) are not supported yet.") from exc
    diag = np.abs(lu.U.diagonal())
    if diag.min() <= 1e-10 * diag.max():
        raise DatumDefectError(
            "The network is not determined (datum defect or a point without enough "
            "observations): fix or weight enough points. Free networks are not supported yet.")
    return lu


def _marginals(lu, index, n_unk, n_sets, n_params=None, chunk=256):
    """3x3 blocks of the cofactor matrix for every point and the orientation variances, by
    solves on chunks of unit columns (memory O(n x chunk)); ``n_unk`` is the size of the
    factored system (the bordered one for a free network), ``n_params`` that of the unknowns."""
    m = len(index)
    q = np.zeros((m, 3, 3))
    qo = np.zeros(n_sets)
    n_pt = (n_params if n_params is not None else n_unk) - n_sets
    pts = np.flatnonzero((index >= 0).any(axis=1))
    for a in range(0, len(pts), chunk // 3):
        group = pts[a:a + chunk // 3]
        cols = index[group]
        flat = cols[cols >= 0]
        e = np.zeros((n_unk, len(flat)))
        e[flat, np.arange(len(flat))] = 1.0
        x = lu.solve(e)
        # column of the solution that belongs to each unknown of the chunk
        colpos = np.full(n_unk, -1)
        colpos[flat] = np.arange(len(flat))
        ci, cj = cols[:, :, None], cols[:, None, :]                  # (P, 3, 1), (P, 1, 3)
        ok = (ci >= 0) & (cj >= 0)
        blocks = np.where(ok, x[np.maximum(ci, 0), colpos[np.maximum(cj, 0)]], 0.0)
        q[group] = blocks
    for a in range(0, n_sets, chunk):
        cols = np.arange(n_pt + a, min(n_pt + a + chunk, n_pt + n_sets))
        e = np.zeros((n_unk, len(cols)))
        e[cols, np.arange(len(cols))] = 1.0
        qo[a:a + len(cols)] = lu.solve(e)[cols, np.arange(len(cols))]
    return 0.5 * (q + np.swapaxes(q, 1, 2)), qo
