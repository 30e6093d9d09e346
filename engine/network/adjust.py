"""Adjustment of geodetic networks (no photos): distances, directions, angles, zenith angles,
azimuths and height differences between points, with direction-set orientation unknowns.

The normal equations are sparse (a point couples only to the points it observes); they are
factored by a sparse LU with a fill-reducing ordering, and the marginal covariance blocks of the
points come from solves on blocks of unit columns, never from a dense inverse. Point unknowns
are corrections in each point's level axes (east, north, up), as in the block adjustment.
"""
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from ..errors import DatumDefectError, DivergenceError, InputError
from .approximate import approximate
from ..geometry.geodetic import (ANGLE, AZIMUTH, COORDINATE_KINDS, DIRECTION, HDIFF, HDIST, SLOPE,
                                 VECTOR_KINDS, ZENITH, set_orientations, wrap)
from ..linearize.geodetic_block import linearize_geodetic, whitening
from ..marginals.relative import difference_covariance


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
    approximation_order: list = None  # approximate.Approximations.order: how each point was found
    left_out: np.ndarray = None  # (m, 3) bool: components marked unknown that no observation involves
    warnings: list = None
    pair_cov: np.ndarray = None  # (P, 3, 3) relative covariances of the asked pairs (level axes)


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


# How the iterations end: "converged" (until the corrections vanish; the residuals, sigma0 and
# covariances at the solution) or "gama" (GNU Gama's convention, below)
LINEARIZATIONS = ("converged", "gama")
GAMA_LINEARIZATION_TEST = 5e-7   # m: Gama's largest positional linearization error (0.0005 mm)
GAMA_REFINEMENTS = 5             # Gama's default max-linearization-iterations


def adjust_network(problem, max_iterations=20, tolerance=1e-10, variance_factor="a-posteriori",
                   linearization="converged", pairs=None):
    """Gauss-Newton adjustment of a network with a fixed or weighted datum; with ``pairs``
    (P, 2) point indices also their relative covariances Q_aa + Q_bb - Q_ab - Q_ba
    (``pair_cov``, from solves on the factored normal equations).

    ``linearization="gama"`` ends the iterations as GNU Gama's gama-local does
    (local/test_linearization_visitor.cpp): after each solution, the adjusted horizontal and
    slope distances, directions and angles computed from the linearized residuals are compared
    with those computed from the adjusted coordinates, as a positional difference (distance;
    angle times the distance); the network is linearized again at the adjusted coordinates only
    while the largest difference is 0.0005 mm or more, at most 5 times; the residuals, m0 and
    covariances are those of the last linearization (m0 from the linearized residuals,
    v'Pv = l'Pl - g'dx). (Gama's source also never repeats a free network whose adjusted points
    are all datum points; its stored results of such networks, Wolf_DistanceDirectionAngle_free,
    are those of repeated linearizations, and so is this.)"""
    if linearization not in LINEARIZATIONS:
        raise InputError("LINEARIZATION", f"unknown linearization {linearization!r}; one of "
                         + ", ".join(LINEARIZATIONS))
    o = problem.observations
    if not len(o.kind):
        raise InputError("GEODETIC", "no observations to adjust")
    left_out = unobserved_components(problem)
    warnings = []
    if left_out.any():
        names = [f"{problem.point_ids[i]} ({'height' if c == 2 else 'horizontal'})"
                 for i, c in zip(*np.nonzero(left_out)) if c != 1]
        warnings.append("not adjusted, no observation involves them (as Gama leaves them out): "
                        + ", ".join(names[:20]) + (", ..." if len(names) > 20 else ""))
        problem = replace(problem, unknown=problem.unknown & ~left_out)
    approximations = approximate(problem)
    x = approximations.x
    n_sets = 0 if o.set_ids is None else len(o.set_ids)
    rows = np.flatnonzero(o.set_index >= 0)
    orient = set_orientations(x[o.station[rows]], x[o.target[rows]], o.value[rows], o.set_index[rows], n_sets)
    white = whitening(o)
    w = o.active.astype(float)       # unit weights of the whitened rows
    prior = problem.prior_sigma
    scale = max(float(np.ptp(x[:, :2], axis=0).max()), 1.0)
    if linearization == "gama":
        x, orient, raw, vtpv, index, N, system, it = _gama_iterations(problem, x, orient, white, w)
    else:
        converged = False
        for it in range(1, max_iterations + 1):
            _, resid, index, N, g, system, _ = _normal_system(problem, x, orient, white, w)
            dx = system.solve(g)
            x, orient, step = _step(problem, x, orient, dx, scale)
            if step < tolerance:
                converged = True
                break
        if not converged:
            raise DivergenceError(f"The network adjustment did not converge in {max_iterations} "
                                  "iterations: check the approximations and gross errors.")
        raw, resid, index, N, g, system, _ = _normal_system(problem, x, orient, white, w)
        vtpv = float(np.sum(w * resid ** 2)) + _prior_vtpv(problem, x)
    n_obs = int(np.count_nonzero(w)) + int(np.count_nonzero(prior[problem.unknown]))
    n_unk = N.shape[0]
    dof = n_obs - n_unk + system.defect
    sigma0 = float(np.sqrt(vtpv / dof)) if dof > 0 else float("nan")
    factor = sigma0 ** 2 if variance_factor == "a-posteriori" and dof > 0 else 1.0
    q_pts, q_orient, q_ab = _marginals(system.lu, index, system.size, n_sets, n_unk, pairs=pairs)
    pair_cov = None
    if pairs is not None:
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        pair_cov = factor * difference_covariance(q_pts[pairs[:, 0]], q_pts[pairs[:, 1]], q_ab)
    return NetworkResult(x, factor * q_pts, orient, np.sqrt(factor * q_orient), raw, sigma0,
                         dof, n_obs, n_unk, it, factor, system.description, system.defect,
                         approximations.order, left_out, warnings, pair_cov)


def _step(problem, x, orient, dx, scale):
    """(x, orient) corrected by dx (point corrections in level axes, then orientations), and the
    step's size: the largest point correction over the network's extent, or orientation change."""
    n_pts = int(problem.unknown.sum())
    level = problem.frame.level_rotations(x)
    d_level = np.zeros(x.shape)
    d_level[problem.unknown] = dx[:n_pts]
    step = max(float(np.abs(d_level).max(initial=0)) / scale, float(np.abs(dx[n_pts:]).max(initial=0)))
    return x + np.einsum("mji,mj->mi", level, d_level), orient + dx[n_pts:], step


def _gama_iterations(problem, x, orient, white, w):
    """Iterations ended by Gama's test of linearization (adjust_network): the adjusted
    coordinates, orientations, linearized raw residuals, linearized v'Pv, and the index, normal
    matrix and system of the last linearization."""
    for it in range(1, GAMA_REFINEMENTS + 2):
        raw, resid, index, N, g, system, A = _normal_system(problem, x, orient, white, w)
        dx = system.solve(g)
        linear = raw - A @ dx                       # observed - adjusted, to first order
        vtpv = float(np.sum(w * resid ** 2)) + _prior_vtpv(problem, x) - float(g @ dx)
        x_new, orient_new, _ = _step(problem, x, orient, dx, 1.0)
        again = (it <= GAMA_REFINEMENTS
                 and _linearization_error(problem, x_new, orient_new, linear) >= GAMA_LINEARIZATION_TEST)
        x, orient = x_new, orient_new
        if not again:
            return x, orient, linear, vtpv, index, N, system, it


def _linearization_error(problem, x, orient, linear):
    """Gama's test quantity: the largest difference between the adjusted horizontal and slope
    distances, directions and angles from the linearized residuals and from the adjusted
    coordinates x, as a position (m): distance differences as they are, direction differences
    times the distance, angle differences times the longer of the two sides."""
    o = problem.observations
    raw, _, _ = linearize(problem, x, orient)
    diff = linear - raw                              # both observed minus adjusted
    diff = np.abs(np.where(np.isin(o.kind, (DIRECTION, ANGLE)), wrap(diff), diff))
    d = x[o.target, :2] - x[o.station, :2]
    dist = np.hypot(d[:, 0], d[:, 1])
    back = x[np.maximum(o.backsight, 0), :2] - x[o.station, :2]
    pos = np.where(np.isin(o.kind, (HDIST, SLOPE)), diff, 0.0)
    pos = np.where(o.kind == DIRECTION, diff * dist, pos)
    pos = np.where(o.kind == ANGLE, diff * np.maximum(dist, np.hypot(back[:, 0], back[:, 1])), pos)
    return float(np.max(pos[o.active], initial=0.0))


def unobserved_components(problem):
    """(m, 3) bool: the point components marked unknown that no active observation involves:
    horizontal ones without a distance, direction, angle, azimuth or zenith angle at the point
    or a coordinate or vector along a horizontal axis; heights without a slope distance, zenith
    angle, height difference or coordinate or vector along a vertical axis. Such a component is
    not adjustable (a zero column of the design matrix), whatever its flag says."""
    o = problem.observations
    m = len(problem.point_ids)
    rc, _ = problem.frame.cartesian()
    touches = np.zeros((len(o.kind), 3), dtype=bool)      # row -> (east, north, up) involved
    touches[np.isin(o.kind, (SLOPE, HDIST, ZENITH, AZIMUTH, DIRECTION, ANGLE)), :2] = True
    touches[np.isin(o.kind, (SLOPE, ZENITH, HDIFF)), 2] = True
    axis_kinds = np.isin(o.kind, COORDINATE_KINDS + VECTOR_KINDS)
    axis = (o.kind[axis_kinds] - COORDINATE_KINDS[0]) % 3
    touches[axis_kinds] = np.abs(rc[axis]) > 1e-12        # the block axes each Cartesian axis has
    observed = np.zeros((m, 3), dtype=bool)
    act = o.active
    for ends in (o.station, o.target, o.backsight):
        sel = act & (ends >= 0)
        np.logical_or.at(observed, ends[sel], touches[sel])
    observed[:, :2] = observed[:, :2].any(axis=1)[:, None]
    return problem.unknown & ~observed


def _normal_system(problem, x, orient, white, w):
    """Linearize at (x, orient), whiten, form N = A'A and g = A'l with the coordinate priors,
    and set up the datum: (raw residuals, whitened residuals, index, N, g, DatumSystem, raw
    design matrix)."""
    raw, A_raw, index = linearize(problem, x, orient)
    resid, A = white @ raw, (white @ A_raw).tocsr()
    N = (A.T @ sp.diags(w) @ A).tocsc()
    g = A.T @ (w * resid)
    N, g = _add_priors(N, g, problem, x, index)
    return raw, resid, index, N, g, DatumSystem(problem, x, A, w, N, index), A_raw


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


def _marginals(lu, index, n_unk, n_sets, n_params=None, chunk=256, pairs=None):
    """3x3 blocks of the cofactor matrix for every point and the orientation variances, by
    solves on chunks of unit columns (memory O(n x chunk)); ``n_unk`` is the size of the
    factored system (the bordered one for a free network: its inverse's first block is the
    datum's cofactor matrix), ``n_params`` that of the unknowns. With ``pairs`` (P, 2) point
    indices also the cross blocks Q_ab (P, 3, 3), from the same solves (the columns of b)."""
    m = len(index)
    q = np.zeros((m, 3, 3))
    qo = np.zeros(n_sets)
    pairs = np.zeros((0, 2), dtype=np.int64) if pairs is None else np.asarray(pairs, dtype=np.int64)
    q_ab = np.zeros((len(pairs), 3, 3))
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
        sel = np.flatnonzero(np.isin(pairs[:, 1], group))
        if len(sel):
            ri, cj = index[pairs[sel, 0]][:, :, None], index[pairs[sel, 1]][:, None, :]
            ok = (ri >= 0) & (cj >= 0)
            q_ab[sel] = np.where(ok, x[np.maximum(ri, 0), colpos[np.maximum(cj, 0)]], 0.0)
    for a in range(0, n_sets, chunk):
        cols = np.arange(n_pt + a, min(n_pt + a + chunk, n_pt + n_sets))
        e = np.zeros((n_unk, len(cols)))
        e[cols, np.arange(len(cols))] = 1.0
        qo[a:a + len(cols)] = lu.solve(e)[cols, np.arange(len(cols))]
    return 0.5 * (q + np.swapaxes(q, 1, 2)), qo, q_ab
