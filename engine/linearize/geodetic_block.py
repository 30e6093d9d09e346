"""Geodetic observations inside the bundle block adjustment.

Points connected by geodetic observations (and the orientation unknowns of their direction
sets) form *clusters* (networks). A network takes one of two routes, whichever is estimated
to cost less (:func:`choose_routes`):

* eliminated like a tie point, as one dense block of u = 3 c + s unknowns (c points, s sets):
  exact, and the reduced camera system keeps its band as long as the photos seeing the network
  are neighbours. A network seen by photos far apart in the ordering would fill S between them;
* numbered apart, after the photos, as a border of the reduced system (the seed paper's
  ordering; engine.reduced.network_border): S keeps its band, and the network's unknowns are
  eliminated last, from the arrowhead [S E; E' V_C];
* the same arrowhead with the network's unknowns numbered into the photos' band, each beside
  the photos that see it (route "band", engine.reduced.network_band): one block tridiagonal
  factorization, the few unknowns that do not fit left on a small border.
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import InputError
from ..geometry.geodetic import (ANGLE, ANGULAR, AZIMUTH, COORDINATE_KINDS, DIRECTION, HDIFF, HDIST,
                       VECTOR_KINDS, ZENITH, predict, wrap)

# bytes of the border's dense blocks (network unknowns x photos' unknowns, network unknowns
# squared) that a block may take: a network larger than that is refused with the sizes named
BORDER_BYTES = 12e9
# how the networks inside a block are eliminated (choose_routes); the first is the default
NETWORK_ROUTES = ("automatic", "dense", "border", "band")
# observations that depend on the station's level frame (not slope distances or heights)
FRAME_KINDS = (HDIST, ZENITH, AZIMUTH, DIRECTION, ANGLE)


@dataclass
class Clusters:
    """Which points and sets form each cluster, and the cluster-local unknown numbering."""
    of_point: np.ndarray       # (m,) cluster id, -1 for points without geodetic observations
    size: np.ndarray           # (n_clusters,) unknowns u of each cluster
    # for every block unknown index (3 p + c for points, 3 m + s for sets) in a cluster:
    unknown_cluster: np.ndarray   # (3m + n_sets,) cluster id or -1
    unknown_local: np.ndarray     # (3m + n_sets,) position inside the cluster
    point_local: np.ndarray    # (m,) position of the point's first unknown in its cluster
    n_points: np.ndarray       # (n_clusters,) points of each cluster
    n_sets: np.ndarray         # (n_clusters,) direction sets of each cluster
    border: np.ndarray = None  # (n_clusters,) True: numbered apart as the border (choose_routes)
    band: bool = False         # the border's networks numbered into the photos' band (route "band")

    def __post_init__(self):
        if self.border is None:
            self.border = np.zeros(len(self.size), dtype=bool)


def find_clusters(n_points, obs, n_sets):
    """Connected components of the points linked by active geodetic observations; each set's
    orientation joins the cluster of its station."""
    act = obs.active
    pairs = [np.stack([obs.station[act], obs.target[act]], -1)]
    b = act & (obs.backsight >= 0)
    pairs.append(np.stack([obs.station[b], obs.backsight[b]], -1))
    for idx, _ in (getattr(obs, "cov_groups", None) or []):
        # correlated observations are one unit: all their points in one cluster
        pts = np.unique(np.r_[obs.station[idx], obs.target[idx]])
        pairs.append(np.stack([np.full(len(pts), pts[0]), pts], -1))
    pairs = np.concatenate(pairs)
    involved = np.zeros(n_points, dtype=bool)
    involved[pairs.ravel()] = True
    g = sp.csr_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n_points, n_points))
    _, label = connected_components(g, directed=False)
    ids, of_point = np.unique(np.where(involved, label, -1), return_inverse=True)
    of_point = of_point - (1 if ids[0] == -1 else 0)
    of_point[~involved] = -1
    n_clusters = int(of_point.max()) + 1 if involved.any() else 0
    set_station = np.full(n_sets, -1)
    d = obs.set_index >= 0
    set_station[obs.set_index[d]] = obs.station[d]
    set_cluster = of_point[set_station] if n_sets else np.zeros(0, dtype=int)
    n_pts = np.bincount(of_point[involved], minlength=n_clusters)
    n_st = np.bincount(set_cluster[set_cluster >= 0], minlength=n_clusters) if n_sets else np.zeros(n_clusters, dtype=int)
    size = 3 * n_pts + n_st
    unknown_cluster = np.full(3 * n_points + n_sets, -1)
    unknown_local = np.full(3 * n_points + n_sets, -1)
    point_local = np.full(n_points, -1)
    # points first (3 each, in point order), then the cluster's sets
    order = np.argsort(of_point, kind="stable")
    order = order[of_point[order] >= 0]
    rank = np.zeros(n_points, dtype=int)
    start = np.searchsorted(of_point[order], np.arange(n_clusters))
    rank[order] = np.arange(len(order)) - start[of_point[order]]
    point_local[order] = 3 * rank[order]
    for c in range(3):
        unknown_cluster[3 * order + c] = of_point[order]
        unknown_local[3 * order + c] = 3 * rank[order] + c
    if n_sets:
        s_order = np.argsort(set_cluster, kind="stable")
        s_order = s_order[set_cluster[s_order] >= 0]
        s_start = np.searchsorted(set_cluster[s_order], np.arange(n_clusters))
        s_rank = np.arange(len(s_order)) - s_start[set_cluster[s_order]]
        unknown_cluster[3 * n_points + s_order] = set_cluster[s_order]
        unknown_local[3 * n_points + s_order] = 3 * n_pts[set_cluster[s_order]] + s_rank
    return Clusters(of_point, size, unknown_cluster, unknown_local, point_local, n_pts, n_st)


def route_costs(clusters, ray_photo, ray_point, n_photos):
    """Estimated flops (dense, border) of each network's two routes, and the bytes of the
    dense route's largest temporary. Dense: its u x u inverse, the fill of S among the n_c
    photos that see it, (6 n_c)^3 / 3 when they are not neighbours (an upper bound: photos of
    one neighbourhood fill nothing outside the band), and its marginals' S^-1 Y over those
    photos, 36 n_c^2 u (an (n_c, n_c, 6, u) temporary). Border: its share of K = S^-1 E,
    2 (6 n) b u with the band b estimated as 12 sqrt(n) (two strips' overlap of a regular
    block), of C = V_C - E' K, 6 n_c u^2, and of C's Cholesky factor, u^3 / 3."""
    of_ray = clusters.of_point[ray_point]
    seen = of_ray >= 0
    n_cl = len(clusters.size)
    pairs = np.unique(of_ray[seen].astype(np.int64) * max(n_photos, 1) + ray_photo[seen])
    n_c = np.bincount(pairs // max(n_photos, 1), minlength=n_cl).astype(float)
    u = clusters.size.astype(float)
    dense = u ** 3 + (6.0 * n_c) ** 3 / 3.0 + 36.0 * n_c ** 2 * u
    band = 12.0 * np.sqrt(max(n_photos, 1))
    border = 2.0 * 6.0 * n_photos * band * u + 6.0 * n_c * u ** 2 + u ** 3 / 3.0
    return dense, border, 8.0 * 6.0 * n_c ** 2 * u


def choose_routes(clusters, ray_photo, ray_point, n_photos, route="automatic"):
    """Set ``clusters.border``: per network the route of lower estimated cost (:func:`route_costs`),
    or every network "dense", "border" or "band" as asked; ``clusters.band``: the border's
    networks numbered into the photos' band (automatic and "band"; the border's cost estimate
    stands for the band's, an upper bound). Networks that no photo sees are eliminated dense
    (they couple to nothing). A network whose dense route would take more than BORDER_BYTES
    goes to the border; refuses a border whose dense blocks (6 n x u and u x u doubles with
    their temporaries) would exceed BORDER_BYTES."""
    if route not in NETWORK_ROUTES:
        raise ValueError(f"unknown network route {route!r}")
    dense, border, dense_bytes = route_costs(clusters, ray_photo, ray_point, n_photos)
    seen = np.bincount(clusters.of_point[ray_point][clusters.of_point[ray_point] >= 0],
                       minlength=len(clusters.size)) > 0
    too_big = dense_bytes > BORDER_BYTES       # the dense route's marginals would not fit
    if route == "automatic":
        clusters.border = seen & ((border < dense) | too_big)
    else:
        clusters.border = seen & (route in ("border", "band"))
    # numbered apart, into the photos' band: the border's arrowhead, factored block tridiagonal
    # with the few unknowns that do not fit the band after it (never dearer than the border)
    clusters.band = route in ("automatic", "band") and bool(clusters.border.any())
    if (too_big & ~clusters.border).any():
        c = int(np.flatnonzero(too_big & ~clusters.border)[0])
        raise InputError("GEODETIC", f"a geodetic network of {int(clusters.n_points[c])} points seen by "
                         "many photos is too large to eliminate as one dense block "
                         f"({dense_bytes[c] / 2 ** 30:.1f} GiB): choose the automatic or border route")
    g = int(clusters.size[clusters.border].sum())
    # the (6n x g) blocks F, K = S^-1 S_xθ, G = K L with the solves' temporaries (the peak less
    # the block's own was 5 to 7 of them at 413 to 1652 points in the 1000-photo block, measured:
    # benchmarks/README; 8 taken) and the (g x g) C, its factor, C^-1, L and temporaries
    need = 8.0 * g * (8 * 6 * n_photos + 8 * g)
    if need > BORDER_BYTES and not clusters.band:
        raise InputError("GEODETIC", f"the geodetic networks inside this block have {g} unknowns "
                         f"({int(clusters.n_points[clusters.border].sum())} points) seen by its "
                         f"{n_photos} photos: their border would take {need / 2 ** 30:.1f} GiB; adjust "
                         "the networks with seqadjust:networkadjustment, or split them")
    return clusters


def describe_routes(clusters, remainder=None, interior=0):
    """One sentence for the report: how the networks were eliminated (``remainder``: the
    unknowns the band route left on a border; ``interior``: those it eliminated beside the
    photos before the band's factorization)."""
    if clusters is None or not len(clusters.size):
        return ""
    b = clusters.border
    parts = []
    if (~b).any():
        parts.append(f"{int((~b).sum())} eliminated as dense blocks (largest "
                     f"{int(clusters.n_points[~b].max())} points)")
    if b.any() and clusters.band:
        parts.append(f"{int(b.sum())} numbered into the photos' band ({int(clusters.size[b].sum())} unknowns, "
                     f"{int(clusters.n_points[b].sum())} points; {int(interior)} unknowns of stretches "
                     f"eliminated beside the photos first, {int(remainder or 0)} that do not fit the band "
                     "numbered apart after it)")
    elif b.any():
        parts.append(f"{int(b.sum())} numbered apart as the border of the reduced system "
                     f"({int(clusters.size[b].sum())} unknowns, {int(clusters.n_points[b].sum())} points)")
    return f"Geodetic networks: {len(b)}; " + ", ".join(parts) + "."


def linearize_geodetic(obs, points, orient, frame, point_level):
    """Residuals (k,) observed - predicted and the sparse design matrix (k x (3m + n_sets)) of
    the geodetic observations at the block state: columns 3 p + c are corrections of point p
    in its level axes, 3 m + s the orientation of set s."""
    m = len(points)
    n_sets = len(orient)
    k = len(obs.kind)
    resid = np.zeros(k)
    rows, cols, vals = [], [], []
    up = point_level[:, 2]
    heights = None
    rc, oc = frame.cartesian()
    rates = None
    for kind in np.unique(obs.kind):
        sel = np.flatnonzero(obs.kind == kind)
        s, t = obs.station[sel], obs.target[sel]
        if kind in COORDINATE_KINDS or kind in VECTOR_KINDS:
            # x_c = R x_block + o: a coordinate, or a difference target - station, component c
            c = (kind - COORDINATE_KINDS[0]) % 3
            row = rc[c]
            if kind in COORDINATE_KINDS:
                pred = points[s] @ row + oc[c]
                parts = ((row, s),)
            else:
                pred = (points[t] - points[s]) @ row
                parts = ((row, t), (-row, s))
            resid[sel] = obs.value[sel] - pred
            for jac, pts in parts:
                jl = np.einsum("j,kij->ki", jac, point_level[pts])
                for cc in range(3):
                    rows.append(sel)
                    cols.append(3 * pts + cc)
                    vals.append(jl[:, cc])
            continue
        b = np.where(obs.backsight[sel] >= 0, obs.backsight[sel], s)
        pred, js, jt, jb, jo = predict(kind, points[s], points[t], points[b], point_level[s], up[s],
                                       up[t], obs.hi[sel], obs.ht[sel])
        if kind == HDIFF:
            if heights is None:
                # ellipsoidal heights of the levelled points only (one pyproj call for them)
                used = np.unique(np.r_[s, t])
                heights = np.zeros(len(points))
                heights[used] = frame.heights(points[used])
            pred = heights[t] - heights[s]
        if kind == DIRECTION:
            pred = pred - orient[obs.set_index[sel]]
        r = obs.value[sel] - pred
        resid[sel] = wrap(r) if kind in ANGULAR else r
        turn = None
        if kind in FRAME_KINDS:
            if rates is None:
                # turn rates of the stations only (one pyproj call for all of them)
                stations = np.unique(obs.station[np.isin(obs.kind, FRAME_KINDS)])
                rates = np.zeros((len(points), 2, 3))
                rates[stations] = frame.frame_turn_rates(points[stations])
            turn = _frame_turn_terms(kind, points, point_level, up, obs, sel, s, t, b, jt, jb, rates)
        for which, (jac, pts) in enumerate(((js, s), (jt, t)) + (((jb, b),) if kind == ANGLE else ())):
            jl = np.einsum("kj,kij->ki", jac, point_level[pts])
            if which == 0 and turn is not None:
                jl[:, :2] += turn
            for c in range(3):
                rows.append(sel)
                cols.append(3 * pts + c)
                vals.append(jl[:, c])
        if kind == DIRECTION:
            rows.append(sel)
            cols.append(3 * m + obs.set_index[sel])
            vals.append(jo)
    if not rows:
        return resid, sp.csr_matrix((k, 3 * m + n_sets))
    A = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(k, 3 * m + n_sets))
    return resid, A


def whitening(obs):
    """Sparse W (k x k) with W C W' = I for the observations' covariance C: 1/sigma for
    independent observations, L^-1 (C = L L') for each correlated group (obs.cov_groups).
    Whitened rows W A, W l then carry unit weights."""
    k = len(obs.kind)
    diag = np.where(obs.active, 1.0 / obs.sigma, 0.0)
    groups = getattr(obs, "cov_groups", None) or []
    if not groups:
        return sp.diags(diag).tocsr()
    rows, cols, vals = [np.arange(k)], [np.arange(k)], [diag]
    in_group = np.zeros(k, dtype=bool)
    for idx, cov in groups:
        act = obs.active[idx]
        idx, cov = idx[act], cov[np.ix_(act, act)]
        if not len(idx):
            continue
        in_group[idx] = True
        try:
            linv = np.linalg.inv(np.linalg.cholesky(cov))
        except np.linalg.LinAlgError:
            raise InputError("COVARIANCE", "the covariance matrix of observations "
                             + ", ".join(str(obs.ids[i]) for i in idx[:6])
                             + " is not positive definite") from None
        r, c = np.meshgrid(idx, idx, indexing="ij")
        rows.append(r.ravel())
        cols.append(c.ravel())
        vals.append(linv.ravel())
    vals[0] = np.where(in_group, 0.0, diag)
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(k, k))


def _frame_turn_terms(kind, points, point_level, up, obs, sel, s, t, b, jt, jb, rates):
    """(k, 2): the part of the derivative by the station's east and north corrections that
    comes from its level frame turning as it moves. An observation f(loc), loc = R_S d, changes
    by df/dloc . (-(w x loc)) for the frame's rotation vector w (rates, in the station's axes);
    df/dloc = (df/dd) R_S' is the target derivative, and for angles the backsight's too."""
    level = point_level[s]
    w = rates[s]                                                   # (k, 2, 3)
    hi, ht = obs.hi[sel], obs.ht[sel]
    st = points[s] + hi[:, None] * up[s]
    vectors = [(jt, points[t] + ht[:, None] * up[t] - st)]
    if kind == ANGLE:
        vectors.append((jb, points[b] - st))
    out = np.zeros((len(s), 2))
    for jac, d in vectors:
        loc = np.einsum("kij,kj->ki", level, d)
        grad = np.einsum("kj,kij->ki", jac, level)                 # df/dloc
        dloc = -np.cross(w, loc[:, None, :])                       # (k, 2, 3)
        out += np.einsum("ki,kci->kc", grad, dloc)
    return out
