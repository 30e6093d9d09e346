"""Structure of the reduced camera system: photo ordering, band, and where each block goes.

Built once per set of rays (it depends on which photos share points, not on the values) and
reused by every Gauss-Newton iteration, by the covariance step and by sequential updates.

Two layouts of the rays make the block sums dense batched products (BLAS) instead of loops:
* per photo: the rays of each photo, padded to the largest count (``photo_rays``);
* per point: points grouped by their number of rays n, so that the n rays of each point form
  a (6n x 3) matrix and one batched product gives all pairs of its rays (``groups``).
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import reverse_cuthill_mckee

from .blocktridiag import BlockTridiagonal

NODE = 6               # unknowns per photo
GROUP_BUDGET = 4e6     # doubles per batched (6n x 6n) product, bounds memory for long tracks


@dataclass
class PointGroup:
    """Points that all have n rays (one chunk of them)."""
    n: int
    points: np.ndarray      # (P,)
    rays: np.ndarray        # (P, n) ray indices
    pair_point: np.ndarray  # (q,) pairs (a, b) of rays kept for the lower band: a == b, or
    pair_a: np.ndarray      #      photo of ray a later in the ordering than photo of ray b
    pair_b: np.ndarray
    to_slots: object        # sparse (n_slots x q): sums pair blocks into slots
    full_slot: np.ndarray   # (P, n, n) slot of block (a, b) of S, for every ordered pair
    full_trans: np.ndarray  # (P, n, n) True where that slot holds block (b, a)


class ReducedStructure:
    def __init__(self, n_photos, ray_photo, ray_point, n_points, centres=None):
        """``centres`` (n, 3), optional: photo positions, to try orderings along the block's
        axes besides reverse Cuthill-McKee (a regular block across its strips is banded best)."""
        self.n_photos, self.n_points = n_photos, n_points
        ray_photo = np.asarray(ray_photo, dtype=np.int64)
        ray_point = np.asarray(ray_point, dtype=np.int64)
        self.n_rays = k = len(ray_photo)
        incidence = sp.csr_matrix((np.ones(k), (ray_photo, ray_point)), shape=(n_photos, n_points))
        graph = (incidence @ incidence.T).tocsr()
        graph.data[:] = 1.0
        graph = (graph + sp.identity(n_photos, format="csr")).tocsr()
        coo = graph.tocoo()
        candidates = [np.asarray(reverse_cuthill_mckee(graph, symmetric_mode=True), dtype=np.int64)]
        if centres is not None and n_photos > 2:
            candidates += _axis_orders(np.asarray(centres, dtype=float))
        best = None
        for order in candidates:
            pos = np.empty(n_photos, dtype=np.int64)
            pos[order] = np.arange(n_photos)
            band = int(np.abs(pos[coo.row] - pos[coo.col]).max()) if coo.nnz else 0
            if best is None or band < best[2]:
                best = (order, pos, band)
        order, pos, band = best
        self.order, self.pos, self.band = order, pos, band
        self.photos_per_block = max(band, 1)
        self.nb = -(-n_photos // self.photos_per_block)
        self.m = self.photos_per_block * NODE
        self.size = self.nb * self.m

        # rays per photo, padded with index k (a zero row appended by the users)
        by_photo = np.argsort(ray_photo, kind="stable")
        cnt = np.bincount(ray_photo, minlength=n_photos)
        start = np.r_[0, np.cumsum(cnt)[:-1]]
        kmax = int(cnt.max()) if k else 0
        slot = np.arange(kmax)[None, :]
        self.photo_rays = np.where(slot < cnt[:, None],
                                   by_photo[np.minimum(start[:, None] + slot, max(k - 1, 0))], k)

        # rays per point, grouped by count
        by_point = np.argsort(ray_point, kind="stable")
        pcnt = np.bincount(ray_point, minlength=n_points)
        pstart = np.r_[0, np.cumsum(pcnt)[:-1]]
        pos_of_ray = pos[ray_photo]
        raw = []
        for n in np.unique(pcnt[pcnt > 0]):
            pts_all = np.flatnonzero(pcnt == n)
            step = max(1, int(GROUP_BUDGET // (36 * n * n)))
            for c0 in range(0, len(pts_all), step):
                pts = pts_all[c0:c0 + step]
                rays = by_point[pstart[pts][:, None] + np.arange(n)[None, :]]
                pr = pos_of_ray[rays]                                   # (P, n)
                later = pr[:, :, None] > pr[:, None, :]
                full_trans = pr[:, :, None] < pr[:, None, :]
                a_idx = np.arange(n)
                keep = later | (a_idx[:, None] == a_idx[None, :])[None]
                pi, ai, bi = np.nonzero(keep)
                hi = np.maximum(pr[:, :, None], pr[:, None, :])
                lo = np.minimum(pr[:, :, None], pr[:, None, :])
                raw.append((n, pts, rays, pi, ai, bi, hi * n_photos + lo, full_trans))
        diag_keys = np.arange(n_photos, dtype=np.int64) * (n_photos + 1)
        keys = np.unique(np.concatenate([diag_keys] + [r[6].ravel() for r in raw]))
        self.slot_rows, self.slot_cols = keys // n_photos, keys % n_photos
        self.n_slots = len(keys)
        self.diag_slot = np.searchsorted(keys, pos * (n_photos + 1))
        self.slot_index = self._flat_indices(self.slot_rows, self.slot_cols)
        self.groups = []
        for n, pts, rays, pi, ai, bi, full_keys, full_trans in raw:
            full_slot = np.searchsorted(keys, full_keys)
            pair_slot = full_slot[pi, ai, bi]
            to_slots = sp.csr_matrix((np.ones(len(pi)), (pair_slot, np.arange(len(pi)))),
                                     shape=(self.n_slots, len(pi)))
            self.groups.append(PointGroup(int(n), pts, rays, pi, ai, bi, to_slots, full_slot,
                                          full_trans))

    def _flat_indices(self, prow, pcol):
        """(s, 36) flat indices into BlockTridiagonal.data of the 6x6 block at ordering
        positions (prow, pcol), prow >= pcol, in the lower band."""
        bs, m, nb = self.photos_per_block, self.m, self.nb
        bi, bj = prow // bs, pcol // bs
        ri, rj = (prow % bs) * NODE, (pcol % bs) * NODE
        if np.any((bi != bj) & (bi != bj + 1)):
            raise AssertionError("pair outside the block tridiagonal band")
        base = np.where(bi == bj, bi * m * m, nb * m * m + bj * m * m) + ri * m + rj
        local = (np.arange(NODE)[:, None] * m + np.arange(NODE)[None, :]).ravel()
        return base[:, None] + local[None, :]

    def new_matrix(self):
        """An empty reduced matrix; padding rows past the last photo get a unit diagonal."""
        mat = BlockTridiagonal(self.nb, self.m)
        pad = np.arange(self.n_photos * NODE, self.size)
        if len(pad):
            local = pad - (self.nb - 1) * self.m
            mat.diag[-1][local, local] = 1.0
        return mat

    def to_ordered(self, x):
        """(n_photos, 6, ...) in photo order -> padded vector in ordering positions."""
        out = np.zeros((self.nb * self.photos_per_block, NODE) + x.shape[2:])
        out[self.pos] = x
        return out.reshape((self.size,) + x.shape[2:])

    def from_ordered(self, v):
        """Inverse of :meth:`to_ordered`."""
        v = v.reshape((self.nb * self.photos_per_block, NODE) + v.shape[1:])
        return v[self.pos]

    def sum_per_photo(self, values):
        """Sum of per-ray rows (k, ...) into (n_photos, ...) through the padded layout."""
        padded = np.concatenate([values, np.zeros((1,) + values.shape[1:])])
        return padded[self.photo_rays].sum(axis=1)

    def gram_per_photo(self, rows):
        """sum over the rays of each photo of R_a' R_a for per-ray rows (k, r, c): (n, c, c),
        as one batched product of the padded per-photo matrices."""
        k, r, c = rows.shape
        padded = np.concatenate([rows, np.zeros((1, r, c))])[self.photo_rays]
        padded = padded.reshape(self.n_photos, -1, c)
        return np.matmul(np.swapaxes(padded, 1, 2), padded)

    def gram_per_point(self, rows, rhs=None):
        """The same per point: (m, c, c), and optionally sum R_a' rhs_a (m, c)."""
        k, r, c = rows.shape
        out = np.zeros((self.n_points, c, c))
        vec = None if rhs is None else np.zeros((self.n_points, c))
        for g in self.groups:
            block = rows[g.rays].reshape(len(g.points), -1, c)
            out[g.points] = np.matmul(np.swapaxes(block, 1, 2), block)
            if rhs is not None:
                rb = rhs[g.rays].reshape(len(g.points), -1)
                vec[g.points] = np.einsum("pri,pr->pi", block, rb)
        return out if rhs is None else (out, vec)


def _axis_orders(centres):
    """Photo orders along the principal axes of the projection centres (both directions of
    sorting: major axis first, then minor axis first)."""
    xy = centres[:, :2] - centres[:, :2].mean(axis=0)
    _, _, vt = np.linalg.svd(xy, full_matrices=False)
    major, minor = xy @ vt[0], xy @ vt[1]
    # quantize the secondary key so that photos of one strip line up
    spread = max(np.ptp(major), np.ptp(minor), 1e-9)
    q = spread / max(np.sqrt(len(centres)), 1.0) / 4.0
    return [np.lexsort((minor, np.round(major / q))), np.lexsort((major, np.round(minor / q)))]
