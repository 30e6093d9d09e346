"""Free stationing (resection) of one unknown station from its observations to known points.

The unknowns are the station's horizontal position (east, north) and the orientation of each of
its direction sets that reaches a known point. The observation equations, with the azimuth
az(P, T) = atan2(E_T - E_P, N_T - N_P) clockwise from north:

- direction r of set j to a known T:   az(P, T) - o_j = r
- horizontal distance d to a known T:  |T - P| = d
- angle a at P from a known B to T:    az(P, T) - az(P, B) = a
- azimuth a from P to a known T:       az(P, T) = a

solved by Gauss-Newton with the angular rows multiplied by the mean distance to the targets (so
that every row is in metres) and each step at most that distance long. Starts: the Helmert
transformation of the station's polar points (direction, distance) onto the known points when a
set has two or more known targets with distances (the classic free-station solution, exact for
error-free data); a scan of the orientation of the set with the most directions in 1 degree
steps, each orientation making every direction a line through its target on which the station
lies, the station the least-squares point of those lines (and of the azimuths' lines) in front
of every target, the orientation with the smallest sum of squared distances to the lines kept
(directions alone: the resection of Snellius-Pothenot, whose one solution away from the danger
circle this brackets); then the targets' centroid and eight points around it.
"""
from dataclasses import dataclass

import numpy as np

from ..geometry.geodetic import set_orientations, wrap
from ..geometry.similarity import fit_similarity_2d

DIRECTION_ROW, DISTANCE_ROW, ANGLE_ROW, AZIMUTH_ROW = range(4)


@dataclass
class StationRows:
    """The observations of one station to known points (q rows)."""
    kind: np.ndarray        # (q,) DIRECTION_ROW, DISTANCE_ROW, ANGLE_ROW or AZIMUTH_ROW
    target: np.ndarray      # (q, 2) known target (east, north)
    backsight: np.ndarray   # (q, 2) known backsight of an angle (NaN otherwise)
    value: np.ndarray       # (q,) rad or m
    set_index: np.ndarray   # (q,) 0..k-1 for directions, -1 otherwise


@dataclass
class FreeStation:
    position: np.ndarray    # (2,) east, north
    orientations: np.ndarray  # (k,) rad, one per direction set
    rms: float              # m, of the rows in metres at the solution
    redundancy: int


def _azimuth(p, t):
    """Azimuth atan2(dE, dN) from p (2,) to targets t (q, 2), and its derivatives by p (q, 2)."""
    d = t - p
    h2 = np.sum(d ** 2, axis=1)
    az = np.arctan2(d[:, 0], d[:, 1])
    return az, np.stack([-d[:, 1] / h2, d[:, 0] / h2], axis=1)


def _residuals(rows, k, u, scale):
    """Residuals (observed - computed, metres) and Jacobian (q, 2 + k) at u = (E, N, o_0.. o_k-1)."""
    p = u[:2]
    q = len(rows.kind)
    az, daz = _azimuth(p, rows.target)
    d = rows.target - p
    h = np.linalg.norm(d, axis=1)
    f = np.zeros(q)
    J = np.zeros((q, 2 + k))
    dirs = rows.kind == DIRECTION_ROW
    js = rows.set_index[dirs]
    f[dirs] = wrap(rows.value[dirs] - (az[dirs] - u[2 + js])) * scale
    J[dirs, :2] = daz[dirs] * scale
    J[np.flatnonzero(dirs), 2 + js] = -scale
    dist = rows.kind == DISTANCE_ROW
    f[dist] = rows.value[dist] - h[dist]
    J[dist, :2] = -d[dist] / h[dist, None]
    azi = rows.kind == AZIMUTH_ROW
    f[azi] = wrap(rows.value[azi] - az[azi]) * scale
    J[azi, :2] = daz[azi] * scale
    ang = rows.kind == ANGLE_ROW
    if ang.any():
        azb, dazb = _azimuth(p, rows.backsight[ang])
        f[ang] = wrap(rows.value[ang] - (az[ang] - azb)) * scale
        J[ang, :2] = (daz[ang] - dazb) * scale
    return f, J


def _orientations(rows, k, p):
    """Each set's orientation from a station position (geometry.geodetic.set_orientations)."""
    sel = rows.kind == DIRECTION_ROW
    target = rows.target[sel]
    return set_orientations(np.broadcast_to(p, target.shape), target, rows.value[sel], rows.set_index[sel], k)


def _helmert_start(rows, k):
    """Station position and orientation from the polar points of the set with the most known
    targets that have distances: the 2D similarity of (r, d) polar points onto the targets."""
    best = None
    for j in range(k):
        dirs = np.flatnonzero((rows.kind == DIRECTION_ROW) & (rows.set_index == j))
        dist = {tuple(rows.target[i]): rows.value[i] for i in np.flatnonzero(rows.kind == DISTANCE_ROW)}
        pairs = [(rows.value[i], dist[tuple(rows.target[i])], rows.target[i]) for i in dirs
                 if tuple(rows.target[i]) in dist]
        if len(pairs) >= 2 and (best is None or len(pairs) > len(best)):
            best = pairs
    if best is None:
        return None
    r = np.array([b[0] for b in best])
    d = np.array([b[1] for b in best])
    local = np.stack([d * np.sin(r), d * np.cos(r)], axis=1)
    fit = fit_similarity_2d(local, np.array([b[2] for b in best]))
    return fit.apply(np.zeros((1, 2)))[0]


def _scan_start(rows, n_sets):
    """Station position from the 1-degree scan of one set's orientation (module docstring): for
    each orientation o the least-squares point p of the lines through the targets t with the
    azimuths r + o (and the azimuth rows' lines), sum (I - d d') p = sum (I - d d') t."""
    counts = [int(np.sum((rows.kind == DIRECTION_ROW) & (rows.set_index == j))) for j in range(n_sets)]
    if not counts or max(counts) < 2:
        return None
    j = int(np.argmax(counts))
    dirs = (rows.kind == DIRECTION_ROW) & (rows.set_index == j)
    azi = rows.kind == AZIMUTH_ROW
    pts = np.r_[rows.target[dirs], rows.target[azi]]
    o = np.radians(np.arange(0.0, 360.0, 1.0))[:, None]
    az = np.c_[rows.value[dirs][None, :] + o, np.broadcast_to(rows.value[azi], (len(o), int(azi.sum())))]
    d = np.stack([np.sin(az), np.cos(az)], axis=-1)                       # (scan, q, 2)
    proj = np.eye(2) - d[..., :, None] * d[..., None, :]                  # (scan, q, 2, 2)
    a = proj.sum(axis=1)
    ok = np.abs(np.linalg.det(a)) > 1e-8 * np.einsum("sii->s", a) ** 2
    if not ok.any():
        return None
    p = np.full((len(o), 2), np.nan)
    p[ok] = np.linalg.solve(a[ok], np.einsum("sqij,qj->si", proj[ok], pts))
    cost = np.sum(np.einsum("sqij,sqj->sqi", proj, pts[None] - p[:, None]) ** 2, axis=(1, 2))
    ahead = np.all(np.einsum("sqi,sqi->sq", pts[None] - p[:, None], d) > 0, axis=1)
    cost[~(ok & ahead)] = np.inf
    k = int(np.argmin(cost))
    return p[k] if np.isfinite(cost[k]) else None


def solve_free_station(rows, n_sets, rms_limit=0.01, iterations=30):
    """:class:`FreeStation` of the rows (module docstring), or None when they do not determine
    the station: fewer rows than unknowns, fewer than two known targets, no start that converges
    with an rms of the rows under ``rms_limit`` times the mean distance to the targets, a
    singular geometry (the targets and the station on one circle or line), or two different
    solutions that both fit (a circle and a line cut twice: the data cannot tell them apart)."""
    q = len(rows.kind)
    n_unknowns = 2 + n_sets
    targets = np.unique(rows.target, axis=0)
    if q < n_unknowns or len(targets) < 2:
        return None
    if np.all(rows.kind == DISTANCE_ROW) and len(targets) < 3:
        return None       # two circles: two points, mirror images across the line of the targets
    centre = targets.mean(axis=0)
    scale = max(float(np.linalg.norm(targets - centre, axis=1).mean()), 1e-3)
    starts = []
    helmert = _helmert_start(rows, n_sets)
    if helmert is not None:
        starts.append(helmert)
    scanned = _scan_start(rows, n_sets)
    if scanned is not None:
        starts.append(scanned)
    ring = np.linspace(0.0, 2 * np.pi, 8, endpoint=False)
    starts += [centre] + list(centre + 2 * scale * np.stack([np.sin(ring), np.cos(ring)], axis=1))
    found = []
    for start in starts:
        u = np.r_[start, _orientations(rows, n_sets, start)]
        ok = False
        for _ in range(iterations):
            if np.min(np.linalg.norm(rows.target - u[:2], axis=1)) < 1e-6 * scale:
                break
            f, J = _residuals(rows, n_sets, u, scale)
            try:
                step, *_ = np.linalg.lstsq(J, f, rcond=None)
            except np.linalg.LinAlgError:
                break
            length = np.linalg.norm(step[:2])
            u = u + step * min(1.0, scale / length) if length > 0 else u + step
            if np.max(np.abs(step[:2])) < 1e-9 * scale:
                ok = True
                break
        if not ok:
            continue
        f, J = _residuals(rows, n_sets, u, scale)
        sv = np.linalg.svd(J, compute_uv=False)
        if sv[-1] < 1e-8 * sv[0]:
            continue
        rms = float(np.sqrt(np.mean(f ** 2)))
        if rms <= rms_limit * np.linalg.norm(rows.target - u[:2], axis=1).mean():
            found.append(FreeStation(u[:2].copy(), u[2:].copy(), rms, q - n_unknowns))
    if not found:
        return None
    best = min(found, key=lambda fs: fs.rms)
    if any(np.linalg.norm(fs.position - best.position) > 0.01 * scale for fs in found):
        return None
    return best
