"""Linearization of all observations and the normal equations by blocks.

Per ray (j, p) the Jacobian blocks B_jp (2x6) and C_jp (2x3) (Triggs et al., Bundle adjustment
- a modern synthesis, section 6.1); U_j = sum_p B' P B (6x6), V_p = sum_j C' P C (3x3),
W_jp = B' P C (6x3), g = A' P l; control priors add diag(1/sigma^2) to V_p in the point's level
axes; fixed components lose their unknowns. Nothing of size (all unknowns)^2 is formed.

Residuals, Jacobians and weights come from the observation kinds (engine.linearize.kinds). The
pieces every normal-equation assembly uses (the adjustment here, the sequential engine for one
point at a time) are written once: :func:`whitened_rays`, :func:`add_control`, :func:`hold_fixed`.
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .kinds import PHOTO_KINDS, ControlPoints, ImageMeasurements


@dataclass
class Linearization:
    """Everything observation-level at one linearization point (kept for sequential updates
    and statistics)."""
    photo_level: np.ndarray     # (n, 3, 3) block -> level frame at each centre
    point_level: np.ndarray     # (m, 3, 3) block -> level frame at each point
    predicted: np.ndarray       # (k, 2) mm
    residual: np.ndarray        # (k, 2) observed - predicted, mm
    jac_photo: np.ndarray       # (k, 2, 6)
    jac_point: np.ndarray       # (k, 2, 3)
    weight: np.ndarray          # (k, 2) 1/sigma^2, 0 for inactive rays
    control_residual: np.ndarray  # (g, 3) observed - current, level axes at the point, m
    control_weight: np.ndarray    # (g, 3) 1/sigma^2 of weighted active components, else 0
    photo_obs: dict = None        # {"gnss" | "imu": PhotoLinearization} of the problem's photo observations
    jac_camera: np.ndarray = None  # (k, 2, 11) by the ray's camera parameters, when some are estimated

    def cost(self):
        """v'Pv of the image, control and photo observations at this linearization (the
        geodetic part is the caller's)."""
        total = float(np.sum(self.weight * self.residual ** 2)
                      + np.sum(self.control_weight * self.control_residual ** 2))
        for obs in (self.photo_obs or {}).values():
            total += float(np.sum(obs.weight * obs.residual ** 2))
        return total

    def residuals_after(self, dx_photo, dx_point, ray_photo, ray_point, control_point):
        """(rays (k, 2), control (g, 3), {kind: photo observations (q, 3)} or None): the residuals
        l - J dx after corrections dx_photo (n, 6), dx_point (m, 3) of the photos and points, to
        first order at this linearization (its Jacobians)."""
        ray = (self.residual - np.matmul(self.jac_photo, np.take(dx_photo, ray_photo, axis=0)[:, :, None])[:, :, 0]
               - np.matmul(self.jac_point, np.take(dx_point, ray_point, axis=0)[:, :, None])[:, :, 0])
        control = self.control_residual - dx_point[control_point]
        photo = {kind: obs.residual - np.matmul(obs.jacobian, dx_photo[obs.photo][:, :, None])[:, :, 0]
                 for kind, obs in (self.photo_obs or {}).items()} or None
        return ray, control, photo


@dataclass
class PhotoLinearization:
    """Observations of photos (GNSS, IMU) at one linearization point."""
    photo: np.ndarray        # (q,) photo index
    residual: np.ndarray     # (q, 3)
    jacobian: np.ndarray     # (q, 3, 6) by the photo's corrections
    weight: np.ndarray       # (q, 3) 1/sigma^2, 0 for rows switched off
    jac_theta: np.ndarray = None  # (q, 3, g) by the global unknowns (lever arm, boresight, strips)


@dataclass
class Normals:
    U: np.ndarray       # (n, 6, 6)
    V: np.ndarray       # (m, 3, 3)
    W: np.ndarray       # (k, 6, 3)
    g_photo: np.ndarray  # (n, 6)
    g_point: np.ndarray  # (m, 3)
    cost: float          # v' P v at the linearization point
    VC: list = None      # per cluster group: (P, u, u) normal blocks of the clusters (None: the border's)
    gC: list = None      # per cluster group: (P, u)
    WC: list = None      # per cluster group: (P, n, 6, u) photo-cluster coupling blocks (None: the border's)
    border: tuple = None  # networks numbered apart: (E (6n x g, ordered rows), V_C (g x g)), sparse


def whitened_rays(jac_photo, jac_point, residual, weight):
    """The rays' rows whitened by their weights P = diag(weight): (P^1/2 B, P^1/2 C, P^1/2 l), so
    that the normal blocks are plain Gram products of them."""
    sw = np.sqrt(weight)
    return jac_photo * sw[:, :, None], jac_point * sw[:, :, None], sw * residual


def add_control(V, g_point, point, weight, residual):
    """Control priors on the points' own level-frame components: V_p += diag(w), g_p += w l;
    returns their share w l^2 of v'Pv. ``point`` (g,) indexes V (m, 3, 3) and g_point (m, 3)."""
    i3 = np.arange(3)
    np.add.at(V, (point[:, None], i3[None, :], i3[None, :]), weight)
    np.add.at(g_point, point, weight * residual)
    return float(np.sum(weight * residual ** 2))


def hold_fixed(W, V, g_point, fixed, ray_point):
    """Fixed point components (m, 3) lose their unknowns, in place: no coupling to the photos
    (W of their rays, ``ray_point`` (k,)), unit diagonal and no other entry in V, zero g."""
    if not fixed.any():
        return
    rays = np.flatnonzero(fixed.any(axis=1)[ray_point])
    W[rays] *= ~fixed[ray_point[rays]][:, None, :]
    V[fixed[:, :, None] | fixed[:, None, :]] = 0.0
    idx = np.nonzero(fixed)
    V[idx[0], idx[1], idx[1]] = 1.0
    g_point[fixed] = 0.0


def add_rows(target, index, values):
    """target[index] += values, the rows of repeated indices summed: by one fancy-indexed sum
    when no index repeats (numpy's np.add.at, element by element, costs many times more)."""
    index = np.asarray(index)
    if len(index) and np.bincount(index).max() > 1:
        np.add.at(target, index, values)
    else:
        target[index] += values


class RowPattern:
    """The sparsity of rows grouped by owner: row (a, r) of the p x r rows holds its w values at
    the w columns of its owner (a photo's six unknowns, a point's three), as a CSR matrix
    (p r x w count) in the rows' own order, so that the data are the (p, r, w) Jacobian rows as
    they are, without gathering. Built once, applied to new values by :meth:`matrix`."""

    def __init__(self, owner, rows, width, count):
        p = len(owner)
        big = max(p * rows * width + 1, width * count) >= 2 ** 31
        itype = np.int64 if big else np.int32
        self.cols = np.broadcast_to((width * np.asarray(owner, dtype=itype))[:, None, None]
                                    + np.arange(width, dtype=itype), (p, rows, width)).ravel()
        self.ptr = np.arange(0, p * rows * width + 1, width, dtype=itype)
        self.shape = (p * rows, width * count)

    def matrix(self, values):
        """Sparse (p r x w count) of ``values`` (p, r, w)."""
        return sp.csr_matrix((np.asarray(values).reshape(-1), self.cols, self.ptr), shape=self.shape)


def sum_by(index, values, n):  # used where no layout is at hand (intersection)
    """Sum of rows of ``values`` (k, ...) grouped by ``index`` (k,) into (n, ...)."""
    flat = values.reshape(len(values), -1)
    out = np.empty((n, flat.shape[1]))
    for c in range(flat.shape[1]):
        out[:, c] = np.bincount(index, weights=flat[:, c], minlength=n)
    return out.reshape((n,) + values.shape[1:])


def linearize(problem, state, ray_weight, control_weight, frame, params=None):
    """Linearize the image and control observations at ``state`` (engine.linearize.kinds).

    ray_weight (k, 2) and control_weight (g, 3) already carry the active flags (0 = off);
    ``params``: the estimated camera parameters (engine.problem.calibration), if any."""
    photo_level = frame.level_rotations(state.centres)
    point_level = frame.level_rotations(state.points)
    predicted, residual, jac_photo, jac_point, jac_camera = ImageMeasurements.linearize(
        problem, state, photo_level, point_level, frame, params)
    control_residual = ControlPoints.linearize(problem, state, point_level)
    photo_obs = {}
    for name, kind in PHOTO_KINDS.items():
        if getattr(problem, name, None) is not None:
            r, jac, jt = kind.linearize(problem, state, photo_level, params)
            photo_obs[name] = PhotoLinearization(getattr(problem, name).photo, r, jac, kind.weights(problem), jt)
    return Linearization(photo_level, point_level, predicted, residual, jac_photo, jac_point,
                         ray_weight, control_residual, control_weight, photo_obs or None, jac_camera)


def add_photo_observations(U, g_photo, obs):
    """Observations of photos into their own blocks: U_j += J' P J, g_j += J' P l (J by the
    photo's six corrections)."""
    jw = obs.jacobian * obs.weight[:, :, None]
    add_rows(U, obs.photo, np.matmul(np.swapaxes(jw, 1, 2), obs.jacobian))
    add_rows(g_photo, obs.photo, np.einsum("kri,kr->ki", jw, obs.residual))


def form_normals(problem, lin, fixed, structure, geodetic=None):
    """Normal equation blocks from a :class:`Linearization`; ``fixed`` (m, 3) marks point
    components held fixed (their unknowns are removed: unit diagonal, zero coupling).

    U and V are Gram matrices of the weighted Jacobian rows of each photo / point, formed as
    batched products over the layouts of ``structure``. ``geodetic``: (residual, A, weight) of
    the geodetic observations (engine.linearize.geodetic_block), which go into the cluster blocks."""
    # the whitened rows with the whitened residual as one more column: [B l]' [B l] holds U and
    # g of a photo in one Gram product, [C l]' [C l] V and g of a point
    sw = np.sqrt(lin.weight)[:, :, None]
    rows_b = np.concatenate([lin.jac_photo, lin.residual[:, :, None]], axis=2)
    rows_b *= sw
    rows_c = np.concatenate([lin.jac_point, lin.residual[:, :, None]], axis=2)
    rows_c *= sw
    gram_b = structure.gram_per_photo(rows_b)
    U, g_photo = np.ascontiguousarray(gram_b[:, :6, :6]), np.ascontiguousarray(gram_b[:, :6, 6])
    gram_c = structure.gram_per_point(rows_c)
    V, g_point = np.ascontiguousarray(gram_c[:, :3, :3]), np.ascontiguousarray(gram_c[:, :3, 3])
    W = np.matmul(np.swapaxes(rows_b[:, :, :6], 1, 2), rows_c[:, :, :3])
    for obs in (lin.photo_obs or {}).values():
        add_photo_observations(U, g_photo, obs)
    add_control(V, g_point, problem.control.point, lin.control_weight, lin.control_residual)
    hold_fixed(W, V, g_point, fixed, problem.rays.point)
    cost = lin.cost()        # v'Pv as every trial step of the solver measures it
    VC = gC = WC = border = None
    if structure.cluster_groups:
        VC, gC, gcost = _cluster_normals(structure, V, g_point, fixed, geodetic, len(V))
        WC = structure.cluster_couplings(W)
        cost += gcost
        if structure.border_groups:
            border = border_normals(structure, V, W, fixed, geodetic, problem.rays.photo, problem.rays.point)
    return Normals(U, V, W, g_photo, g_point, cost, VC, gC, WC, border)


def border_normals(structure, V, W, fixed, geodetic, ray_photo, ray_point):
    """The sparse blocks of the networks numbered apart (engine.reduced.network_border), in the
    border's column order (structure.border_unknowns): E = S_xθ (6n x g, rows in ordering
    positions), the (6 x 3) W of each ray of a network point at its photo's rows and the point's
    columns; V_C (g x g), the points' own 3x3 blocks V (rays and control) plus the geodetic
    normal equations A' P A among the border's unknowns; fixed components with a unit diagonal
    and no other entry (as hold_fixed does for V and W)."""
    unk = structure.border_unknowns
    g, m = len(unk), len(V)
    n_unknowns = len(structure.clusters.unknown_cluster)
    col = np.full(n_unknowns, -1)
    col[unk] = np.arange(g)
    point_col = col[:3 * m].reshape(m, 3)
    E = _border_couplings(structure, W, fixed, point_col, ray_photo, ray_point, g)
    # V_C: the points' blocks, then the geodetic normals
    pts = np.flatnonzero(point_col[:, 0] >= 0)
    pc = point_col[pts]
    r_, c_, v_ = [np.broadcast_to(pc[:, :, None], (len(pts), 3, 3)).ravel()], \
        [np.broadcast_to(pc[:, None, :], (len(pts), 3, 3)).ravel()], [V[pts].ravel()]
    if geodetic is not None:
        resid, A, wt = geodetic[:3]
        Ng = (A.T @ sp.diags(wt) @ A).tocoo()
        # with A'A's structural pattern (A's entries whatever their values, zeros among them):
        # V_C's sparsity is then the same at every linearization (a product of entries that
        # vanish at one state, 1e-27 at the next, would change it), as the band's layout and
        # its cached places take it (engine.reduced.network_band)
        Sg = _structural_gram(structure, A)
        for part, vals in ((Ng, Ng.data), (Sg, np.zeros(Sg.nnz))):
            rc, cc = col[part.row], col[part.col]
            ok = (rc >= 0) & (cc >= 0)
            r_.append(rc[ok]), c_.append(cc[ok]), v_.append(vals[ok])
    rows, cols, vals = np.concatenate(r_), np.concatenate(c_), np.concatenate(v_)
    f = np.zeros(n_unknowns, dtype=bool)
    f[:3 * m] = fixed.ravel()
    fb = f[unk]
    if fb.any():          # a fixed component couples to nothing, with a unit diagonal
        keep = ~(fb[rows] | fb[cols])
        fc = np.flatnonzero(fb)
        rows, cols, vals = np.r_[rows[keep], fc], np.r_[cols[keep], fc], np.r_[vals[keep], np.ones(len(fc))]
    return E, sp.csr_matrix((vals, (rows, cols)), shape=(g, g))


def _border_couplings(structure, W, fixed, point_col, ray_photo, ray_point, g):
    """E (6n x g, CSR): the (6 x 3) W of each ray of a border point at its photo's rows (ordering
    positions) and the point's columns, a fixed component's column left out (by mask: the
    pattern does not follow the values). The pattern and the order of W's entries in it are the
    same for the same rays and fixed components: kept on ``structure`` and reused (a CSR built
    from 300,000 entries every iteration otherwise)."""
    cached = getattr(structure, "_border_couplings", None)
    fixed_key = fixed.tobytes()
    if cached is None or cached[0] != fixed_key or not (np.array_equal(cached[1], ray_photo)
                                                        and np.array_equal(cached[2], ray_point)):
        rays = np.flatnonzero(point_col[ray_point, 0] >= 0)
        shape = (len(rays), 6, 3)
        rows = np.broadcast_to((6 * structure.pos[ray_photo[rays]])[:, None, None] + np.arange(6)[None, :, None],
                               shape).ravel()
        cols = np.broadcast_to(point_col[ray_point[rays]][:, None, :], shape).ravel()
        keep = np.flatnonzero(~np.broadcast_to(fixed[ray_point[rays]][:, None, :], shape).ravel())
        at = sp.csr_matrix((np.arange(1, len(keep) + 1, dtype=float), (rows[keep], cols[keep])),
                           shape=(6 * structure.n_photos, g))
        # a point measured twice in one photo sums two entries into one: no order then
        order = (at.data - 1).astype(np.int64) if at.nnz == len(keep) else None
        cached = (fixed_key, np.array(ray_photo), np.array(ray_point), rays, keep, order, at, rows, cols)
        structure._border_couplings = cached
    rays, keep, order, at, rows, cols = cached[3:]
    data = W[rays].ravel()[keep]
    if order is None:
        return sp.csr_matrix((data, (rows[keep], cols[keep])), shape=at.shape)
    return sp.csr_matrix((data[order], at.indices, at.indptr), shape=at.shape)


def _structural_gram(structure, A):
    """A'A's pattern (COO, entries 1) of the geodetic design's pattern, the same at every
    linearization: kept on ``structure`` for the same pattern."""
    cached = getattr(structure, "_structural_gram", None)
    if cached is None or not (np.array_equal(cached[0], A.indptr) and np.array_equal(cached[1], A.indices)):
        ones = A.copy()
        ones.data[:] = 1.0
        cached = (A.indptr.copy(), A.indices.copy(), (ones.T @ ones).tocoo())
        structure._structural_gram = cached
    return cached[2]


def _cluster_normals(structure, V, g_point, fixed, geodetic, m):
    """Dense normal blocks of every cluster: the points' own 3x3 blocks (rays and control)
    plus the geodetic normal equations A' P A, in the clusters' local numbering."""
    cl = structure.clusters
    gcost = 0.0
    dense_group = np.array([not g.border for g in structure.cluster_groups], dtype=bool)
    if geodetic is not None:
        resid, A, w = geodetic[:3]
        # A'PA for the dense groups only (the border's: border_normals)
        Ng = (A.T @ sp.diags(w) @ A).tocoo() if dense_group.any() else None
        gg = A.T @ (w * resid)
        gcost = float(np.sum(w * resid ** 2))
    group_of, pos_in = structure.cluster_group_of, structure.cluster_pos_in
    vc_flat = np.zeros(structure.vc_offset[-1])
    gc_flat = np.zeros(structure.gc_offset[-1])
    VC, gC = [], []
    for k, g in enumerate(structure.cluster_groups):
        P, u = len(g.clusters), g.u
        unk = g.unknowns
        is_pt = unk < 3 * m
        p = np.where(is_pt, unk // 3, 0)
        c = np.where(is_pt, unk % 3, 0)
        vec = gc_flat[structure.gc_offset[k]:structure.gc_offset[k + 1]].reshape(P, u)
        vec[...] = np.where(is_pt, g_point[p, c], 0.0)
        gC.append(vec)
        if g.border:          # sparse: border_normals
            VC.append(None)
            continue
        same = is_pt[:, :, None] & is_pt[:, None, :] & (p[:, :, None] == p[:, None, :])
        blk = vc_flat[structure.vc_offset[k]:structure.vc_offset[k + 1]].reshape(P, u, u)
        blk[...] = V[p[:, :, None], c[:, :, None], c[:, None, :]] * same
        VC.append(blk)
    if geodetic is not None and Ng is not None and Ng.nnz:
        rc = cl.unknown_cluster[Ng.row]
        ok = rc >= 0
        ok[ok] = dense_group[group_of[rc[ok]]]
        k = group_of[rc[ok]]
        u = structure.group_u[k]
        flat = (structure.vc_offset[k] + pos_in[rc[ok]] * u * u
                + cl.unknown_local[Ng.row[ok]] * u + cl.unknown_local[Ng.col[ok]])
        vc_flat += np.bincount(flat, weights=Ng.data[ok], minlength=len(vc_flat))
    if geodetic is not None:
        nz = np.flatnonzero(gg)
        uc = cl.unknown_cluster[nz]
        ok = uc >= 0
        k = group_of[uc[ok]]
        flat = structure.gc_offset[k] + pos_in[uc[ok]] * structure.group_u[k] + cl.unknown_local[nz[ok]]
        gc_flat += np.bincount(flat, weights=gg[nz[ok]], minlength=len(gc_flat))
    # fixed components of cluster points: unit diagonal, no coupling
    fixed_unknown = np.zeros(len(cl.unknown_cluster), dtype=bool)
    fixed_unknown[:3 * m] = fixed.ravel()
    for k, g in enumerate(structure.cluster_groups):
        f = fixed_unknown[g.unknowns]
        if f.any():
            gC[k][f] = 0.0
            if VC[k] is not None:
                VC[k][f[:, :, None] | f[:, None, :]] = 0.0
                pi, li = np.nonzero(f)
                VC[k][pi, li, li] = 1.0
    return VC, gC, gcost


def observation_counts(problem, ray_weight, control_weight, fixed):
    """(observations, unknowns) of the active problem, for the degrees of freedom."""
    n_obs = int(np.count_nonzero(ray_weight)) + int(np.count_nonzero(control_weight))
    for name, kind in PHOTO_KINDS.items():
        if getattr(problem, name, None) is not None:
            n_obs += int(np.count_nonzero(kind.weights(problem)))
    n_unk = 6 * len(problem.photos.ids) + 3 * len(problem.points.ids) - int(fixed.sum())
    return n_obs, n_unk
