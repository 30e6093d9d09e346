"""Adjustment of geodetic networks (no photos): distances, directions, angles, zenith angles,
azimuths and height differences between points, with direction-set orientation unknowns.

The normal equations are sparse (a point couples only to the points it observes); they are
factored by a sparse LU with a fill-reducing ordering, and the marginal covariance blocks of the
points come from solves on blocks of unit columns, never from a dense inverse. Point unknowns
are corrections in each point's level axes (east, north, up), as in the block adjustment.
"""
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from .errors import DatumDefectError, DivergenceError, InputError
from .geodetic import (ANGLE, ANGULAR, AZIMUTH, DIRECTION, HDIFF, HDIST, KINDS, SLOPE, ZENITH,
                       predict, wrap)


@dataclass
class GeodeticSet:
    """Geodetic observations, values in radians and metres, one row each."""
    ids: np.ndarray
    kind: np.ndarray        # int, geodetic.KINDS
    station: np.ndarray     # int point index
    target: np.ndarray
    backsight: np.ndarray   # int, -1 when not an angle
    value: np.ndarray
    sigma: np.ndarray
    set_index: np.ndarray   # int, -1 when not a direction
    hi: np.ndarray
    ht: np.ndarray
    active: np.ndarray
    set_ids: np.ndarray = None


@dataclass
class NetworkProblem:
    point_ids: np.ndarray
    approx: np.ndarray      # (m, 3) block frame, NaN where unknown
    unknown: np.ndarray     # (m, 3) bool: component adjusted
    prior_sigma: np.ndarray  # (m, 3) weighted coordinate priors (m), 0 = none
    observations: GeodeticSet
    frame: object
    warnings: list = field(default_factory=list)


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


def approximate(problem):
    """Approximate coordinates where missing: polar points from oriented stations (direction
    sets oriented on known targets, or azimuths) with horizontal or slope distances (and zenith
    angles for heights), heights from levelled height differences; repeated until nothing new.
    Returns the completed (m, 3) array; raises naming the points that stay unknown."""
    x = problem.approx.copy()
    o = problem.observations
    act = o.active
    need = problem.unknown | ~np.isnan(x)
    for _ in range(len(x) + 1):
        known_h = ~np.isnan(x[:, :2]).any(axis=1)
        known_z = ~np.isnan(x[:, 2])
        before = (known_h.sum(), known_z.sum())
        # orientation of every direction set from its known targets (circular mean)
        orient = {}
        for s in np.unique(o.set_index[(o.set_index >= 0) & act]):
            sel = np.flatnonzero((o.set_index == s) & act & known_h[o.target] & known_h[o.station])
            if len(sel):
                d = x[o.target[sel], :2] - x[o.station[sel], :2]
                az = np.arctan2(d[:, 0], d[:, 1])
                diff = az - o.value[sel]
                orient[s] = np.arctan2(np.sin(diff).mean(), np.cos(diff).mean())
        # horizontal distances available between each (station, target)
        dist = {}
        for i in np.flatnonzero(act & np.isin(o.kind, (HDIST, SLOPE))):
            key = (o.station[i], o.target[i])
            if o.kind[i] == HDIST or key not in dist:
                dist[key] = (o.kind[i], o.value[i])
        zen = {(o.station[i], o.target[i]): o.value[i] for i in np.flatnonzero(act & (o.kind == ZENITH))}
        for i in np.flatnonzero(act & np.isin(o.kind, (DIRECTION, AZIMUTH))):
            s, t = o.station[i], o.target[i]
            if not known_h[s] or known_h[t]:
                continue
            if o.kind[i] == DIRECTION and o.set_index[i] not in orient:
                continue
            az = o.value[i] + (orient[o.set_index[i]] if o.kind[i] == DIRECTION else 0.0)
            d = dist.get((s, t)) or dist.get((t, s))
            if d is None:
                continue
            kind, val = d
            z = zen.get((s, t))
            h = val if kind == HDIST else val * (np.sin(z) if z is not None else 1.0)
            x[t, 0] = x[s, 0] + h * np.sin(az)
            x[t, 1] = x[s, 1] + h * np.cos(az)
            known_h[t] = True
            if np.isnan(x[t, 2]) and known_z[s] and z is not None and kind == SLOPE:
                x[t, 2] = x[s, 2] + val * np.cos(z) + o.hi[i] - o.ht[i]
                known_z[t] = True
        for i in np.flatnonzero(act & (o.kind == HDIFF)):
            s, t = o.station[i], o.target[i]
            if known_z[s] and not known_z[t]:
                x[t, 2] = x[s, 2] + o.value[i]
                known_z[t] = True
            elif known_z[t] and not known_z[s]:
                x[s, 2] = x[t, 2] - o.value[i]
                known_z[s] = True
        if (known_h.sum(), known_z.sum()) == before:
            break
    # components that nobody adjusts or fixes (e.g. heights in a 2D network) do not matter
    horizontal_needed = problem.unknown[:, :2].any(axis=1) | np.isin(
        np.arange(len(x)), o.station[np.isin(o.kind, (SLOPE, HDIST, AZIMUTH, DIRECTION, ANGLE, ZENITH))])
    missing = [str(problem.point_ids[i]) for i in np.flatnonzero(
        (np.isnan(x[:, :2]).any(axis=1) & horizontal_needed) | (np.isnan(x[:, 2]) & problem.unknown[:, 2]))]
    if missing:
        raise InputError("POINTS", "no approximate coordinates could be computed for: "
                         + ", ".join(missing[:30]) + "; give approximations in the POINTS table")
    x[np.isnan(x)] = 0.0
    return x


def _heights(frame, pts):
    h = getattr(frame, "heights", None)
    return h(pts) if h is not None else pts[:, 2]


def linearize(problem, x, orient):
    """Residuals (k,) and the sparse design matrix (k x u) at (x, orient); u unknowns are the
    adjusted point components in level axes, then one orientation per direction set."""
    o = problem.observations
    frame = problem.frame
    level = frame.level_rotations(x)
    index = np.full(problem.unknown.shape, -1)
    index[problem.unknown] = np.arange(int(problem.unknown.sum()))
    n_pt = int(problem.unknown.sum())
    n_sets = 0 if o.set_ids is None else len(o.set_ids)
    k = len(o.kind)
    resid = np.zeros(k)
    rows, cols, vals = [], [], []
    for kind in np.unique(o.kind):
        sel = np.flatnonzero(o.kind == kind)
        s, t = o.station[sel], o.target[sel]
        b = np.where(o.backsight[sel] >= 0, o.backsight[sel], s)
        pred, js, jt, jb, jo = predict(kind, x[s], x[t], x[b], level[s], level[s, 2], level[t, 2],
                                       o.hi[sel], o.ht[sel])
        if kind == HDIFF:
            hts = _heights(frame, x)
            pred = hts[t] - hts[s] + o.ht[sel] * 0.0
        if kind == DIRECTION:
            pred = pred - orient[o.set_index[sel]]
        r = o.value[sel] - pred
        resid[sel] = wrap(r) if kind in ANGULAR else r
        for jac, pts in ((js, s), (jt, t), (jb, b if kind == ANGLE else None)):
            if pts is None:
                continue
            jl = np.einsum("kj,kij->ki", jac, level[pts])      # J R^T: by level components
            for c in range(3):
                ok = index[pts, c] >= 0
                rows.append(sel[ok])
                cols.append(index[pts[ok], c])
                vals.append(jl[ok, c])
        if kind == DIRECTION:
            rows.append(sel)
            cols.append(n_pt + o.set_index[sel])
            vals.append(jo)
    A = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(k, n_pt + n_sets))
    return resid, A, index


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
        d = x[o.target[sel], :2] - x[o.station[sel], :2]
        diff = np.arctan2(d[:, 0], d[:, 1]) - o.value[sel]
        orient[s] = np.arctan2(np.sin(diff).mean(), np.cos(diff).mean())
    w = np.where(o.active, 1.0 / o.sigma ** 2, 0.0)
    prior = problem.prior_sigma
    scale = max(float(np.ptp(x[:, :2], axis=0).max()), 1.0)
    converged = False
    for it in range(1, max_iterations + 1):
        resid, A, index = linearize(problem, x, orient)
        N = (A.T @ sp.diags(w) @ A).tocsc()
        g = A.T @ (w * resid)
        N, g = _add_priors(N, g, problem, x, index)
        lu = _factor(N, problem, index)
        dx = lu.solve(g)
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
    resid, A, index = linearize(problem, x, orient)
    N = (A.T @ sp.diags(w) @ A).tocsc()
    g = A.T @ (w * resid)
    N, g = _add_priors(N, g, problem, x, index)
    lu = _factor(N, problem, index)
    vtpv = float(np.sum(w * resid ** 2)) + _prior_vtpv(problem, x)
    n_obs = int(np.count_nonzero(w)) + int(np.count_nonzero(prior[problem.unknown]))
    n_unk = N.shape[0]
    dof = n_obs - n_unk
    sigma0 = float(np.sqrt(vtpv / dof)) if dof > 0 else float("nan")
    factor = sigma0 ** 2 if variance_factor == "a-posteriori" and dof > 0 else 1.0
    q_pts, q_orient = _marginals(lu, index, n_unk, n_sets)
    return NetworkResult(x, factor * q_pts, orient, np.sqrt(factor * q_orient), resid, sigma0,
                         dof, n_obs, n_unk, it, factor)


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


def _marginals(lu, index, n_unk, n_sets, chunk=256):
    """3x3 blocks of N^-1 for every point and the orientation variances, by solves on chunks of
    unit columns (memory O(n x chunk))."""
    m = len(index)
    q = np.zeros((m, 3, 3))
    qo = np.zeros(n_sets)
    n_pt = n_unk - n_sets
    pts = np.flatnonzero((index >= 0).any(axis=1))
    for a in range(0, len(pts), chunk // 3):
        group = pts[a:a + chunk // 3]
        cols = index[group]
        flat = cols[cols >= 0]
        e = np.zeros((n_unk, len(flat)))
        e[flat, np.arange(len(flat))] = 1.0
        x = lu.solve(e)
        pos = {c: i for i, c in enumerate(flat)}
        for p in group:
            for i in range(3):
                for j in range(3):
                    ci, cj = index[p, i], index[p, j]
                    if ci >= 0 and cj >= 0:
                        q[p, i, j] = x[ci, pos[cj]]
    for a in range(0, n_sets, chunk):
        cols = np.arange(n_pt + a, min(n_pt + a + chunk, n_unk))
        e = np.zeros((n_unk, len(cols)))
        e[cols, np.arange(len(cols))] = 1.0
        qo[a:a + len(cols)] = lu.solve(e)[cols, np.arange(len(cols))]
    return 0.5 * (q + np.swapaxes(q, 1, 2)), qo


def problem_from_gama(net, frame):
    """A NetworkProblem from engine.gama.GamaNetwork (values already in radians and metres)."""
    p = net.points
    ids = p["point_id"]
    index = {pid: i for i, pid in enumerate(ids)}
    o = net.observations
    for col in ("station", "target"):
        for i, pid in enumerate(o[col]):
            if pid not in index:
                raise InputError("GEODETIC", f"unknown point {pid!r}", row=i + 1, field=col)
    approx = np.stack([p["X"], p["Y"], p["Z"]], -1).astype(float)
    unknown = np.zeros((len(ids), 3), dtype=bool)
    unknown[:, :2] = (p["adj_xy"] & ~p["fix_xy"])[:, None]
    unknown[:, 2] = p["adj_z"] & ~p["fix_z"]
    kinds = np.array([KINDS.index(k) for k in o["kind"]], dtype=int)
    set_ids, set_index = np.unique(np.array([s if s is not None else "" for s in o["set_id"]],
                                            dtype=str), return_inverse=True)
    has = np.array([s is not None for s in o["set_id"]])
    valid = set_ids != ""
    remap = np.cumsum(valid) - 1
    set_index = np.where(has, remap[set_index], -1)
    obs = GeodeticSet(
        ids=o["obs_id"].astype(str), kind=kinds.astype(int),
        station=np.array([index[s] for s in o["station"]], dtype=int),
        target=np.array([index[t] for t in o["target"]], dtype=int),
        backsight=np.array([index[b] if b is not None else -1 for b in o["backsight"]], dtype=int),
        value=o["value"].astype(float), sigma=o["sigma"].astype(float),
        set_index=set_index.astype(int), hi=o["instrument_height"].astype(float),
        ht=o["target_height"].astype(float), active=np.ones(len(kinds), dtype=bool),
        set_ids=set_ids[valid])
    return NetworkProblem(ids, approx, unknown, np.zeros(approx.shape), obs, frame)
