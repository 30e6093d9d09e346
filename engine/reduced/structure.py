"""Structure of the reduced camera system: photo ordering, band, and where each block goes.

Built once per set of rays (it depends on which photos share points, not on the values) and
reused by every Gauss-Newton iteration, by the covariance step and by sequential updates.

Two layouts of the rays make the block sums dense batched products (BLAS) instead of loops:
* per photo: the rays of each photo, padded to the largest count (``photo_rays``);
* per point: points grouped by their number of rays n, so that the n rays of each point form
  a (6n x 3) matrix and one batched product gives all pairs of its rays (``groups``).
"""
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import reverse_cuthill_mckee

from ..reduced.blocktridiag import BlockTridiagonal, block_offsets
from .ordering import NODE, axis_orders, partition_blocks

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
    pair_rows: np.ndarray = field(init=False, repr=False)   # see pair_blocks

    def __post_init__(self):
        self.pair_rows = _pair_rows(self.pair_point, self.pair_a, self.pair_b, self.n)

    def pair_blocks(self, products):
        """The kept pairs' 6x6 blocks (q, 36) of the batched Schur products (P, 6n, 6n)."""
        return _take_pairs(products, self.pair_rows)


@dataclass
class ClusterGroup:
    """Clusters of geodetically connected points (engine.linearize.geodetic_block) that all are seen by
    n photos and have u unknowns: each is eliminated as one (u x u) block. Its coupling to
    the photos is one (6 x u) block per photo (the rays of all its points in that photo
    summed), so the Schur products are n x n photo blocks, not one per pair of rays."""
    n: int                   # photos per cluster
    u: int                   # unknowns per cluster
    clusters: np.ndarray     # (P,) cluster ids
    photos: np.ndarray       # (P, n) photo of each photo slot
    unknowns: np.ndarray     # (P, u) block unknown index of each local unknown
    pair_point: np.ndarray
    pair_a: np.ndarray
    pair_b: np.ndarray
    to_slots: object
    full_slot: np.ndarray
    full_trans: np.ndarray
    border: bool = False     # numbered apart as the border of the reduced system: not eliminated,
    #                          no pairs in S (engine.reduced.network_border)
    pair_rows: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        self.pair_rows = _pair_rows(self.pair_point, self.pair_a, self.pair_b, self.n)

    def pair_blocks(self, products):
        """The kept pairs' 6x6 blocks (q, 36) of the batched Schur products (P, 6n, 6n)."""
        return _take_pairs(products, self.pair_rows)


def _pair_rows(pair_point, pair_a, pair_b, n):
    """The rows of the (P n 6 n, 6) view of batched (P, 6n, 6n) products, laid out
    (point, ray a, row i, ray b, column j), that hold block (a, b) of each pair: six rows per
    pair, so that one gather of contiguous rows picks them (faster than numpy's indexing with
    slices between the index arrays)."""
    itype = np.int64 if len(pair_point) * 36 * max(n, 1) >= 2 ** 31 else np.int32
    first = (pair_point.astype(itype) * n + pair_a) * 6
    return ((first[:, None] + np.arange(6, dtype=itype)) * n + pair_b[:, None]).ravel()


def _take_pairs(products, rows):
    return np.take(products.reshape(-1, 6), rows, axis=0).reshape(-1, 36)


class ReducedStructure:
    """The layout of the reduced camera system of one problem: the photo ordering and its
    partition into diagonal blocks (block tridiagonal), the photo-pair slots the Schur products
    fill, the groups of points with the same number of rays (one batched product each), and
    the geodetic networks' groups with their couplings to photos. Built once per adjustment;
    every iteration, the covariances and the sequential engine use it."""

    def __init__(self, n_photos, ray_photo, ray_point, n_points, centres=None, clusters=None):
        """``centres`` (n, 3), optional: photo positions, to try orderings along the block's
        axes besides reverse Cuthill-McKee (a regular block across its strips is banded best).
        ``clusters`` (engine.linearize.geodetic_block.Clusters), optional: points eliminated together."""
        self.n_photos, self.n_points = n_photos, n_points
        ray_photo = np.asarray(ray_photo, dtype=np.int64)
        ray_point = np.asarray(ray_point, dtype=np.int64)
        self.n_rays = len(ray_photo)
        self.clusters = clusters
        self.ray_point = ray_point
        in_cluster = np.zeros(n_points, dtype=bool) if clusters is None else clusters.of_point >= 0
        self._choose_ordering(ray_photo, ray_point, in_cluster, centres)
        self._index_rays_by_photo(ray_photo)
        self._build_groups(ray_photo, ray_point, in_cluster)
        self._lay_out_clusters()

    def _choose_ordering(self, ray_photo, ray_point, in_cluster, centres):
        """The photo ordering (reverse Cuthill-McKee or along the block's axes) whose partition
        into diagonal blocks costs least, and that partition."""
        n_photos, n_points, clusters, k = self.n_photos, self.n_points, self.clusters, self.n_rays
        # a cluster couples every photo that sees one of its points: it is one "point" here
        owner = ray_point.copy()
        coupling = np.ones(k)
        if clusters is not None:
            owner = np.where(in_cluster[ray_point], n_points + clusters.of_point[ray_point], ray_point)
            # a network of the border couples no photos in S
            coupling[in_cluster[ray_point] & clusters.border[np.maximum(clusters.of_point[ray_point], 0)]] = 0.0
        n_owners = n_points + (len(clusters.size) if clusters is not None else 0)
        incidence = sp.csr_matrix((coupling, (ray_photo, owner)), shape=(n_photos, n_owners))
        incidence.eliminate_zeros()
        graph = (incidence @ incidence.T).tocsr()
        graph.data[:] = 1.0
        graph = (graph + sp.identity(n_photos, format="csr")).tocsr()
        coo = graph.tocoo()
        candidates = [np.asarray(reverse_cuthill_mckee(graph, symmetric_mode=True), dtype=np.int64)]
        if centres is not None and n_photos > 2:
            candidates += axis_orders(np.asarray(centres, dtype=float))
        best = None
        for order in candidates:
            pos = np.empty(n_photos, dtype=np.int64)
            pos[order] = np.arange(n_photos)
            hi, lo = np.maximum(pos[coo.row], pos[coo.col]), np.minimum(pos[coo.row], pos[coo.col])
            reach_to = np.arange(n_photos)
            np.minimum.at(reach_to, hi, lo)
            bounds, cost = partition_blocks(reach_to)
            if best is None or cost < best[3]:
                best = (order, pos, bounds, cost, int((hi - lo).max(initial=0)))
        order, pos, bounds, _, band = best
        self.order, self.pos, self.band = order, pos, band
        # diagonal blocks: photos bounds[b] .. bounds[b+1]-1 in ordering positions
        self.bounds = bounds
        self.nb = len(bounds) - 1
        self.block_of = np.repeat(np.arange(self.nb), np.diff(bounds))
        self.block_sizes = np.diff(bounds) * NODE
        self.size = n_photos * NODE
        self._diag_offset, self._sub_offset = block_offsets(self.block_sizes)

    def _index_rays_by_photo(self, ray_photo):
        """Rays per photo, padded with index k (a zero row appended by the users)."""
        k = self.n_rays
        by_photo = np.argsort(ray_photo, kind="stable")
        cnt = np.bincount(ray_photo, minlength=self.n_photos)
        start = np.r_[0, np.cumsum(cnt)[:-1]]
        kmax = int(cnt.max()) if k else 0
        slot = np.arange(kmax)[None, :]
        self.photo_rays = np.where(slot < cnt[:, None],
                                   by_photo[np.minimum(start[:, None] + slot, max(k - 1, 0))], k)

    def _build_groups(self, ray_photo, ray_point, in_cluster):
        """Points grouped by their number of rays (points of clusters are left to the
        clusters), the clusters' groups, and the photo-pair slots they all fill."""
        n_photos, n_points, clusters, pos = self.n_photos, self.n_points, self.clusters, self.pos
        by_point = np.argsort(ray_point, kind="stable")
        pcnt = np.bincount(ray_point, minlength=n_points)
        pstart = np.r_[0, np.cumsum(pcnt)[:-1]]
        pos_of_ray = pos[ray_photo]
        raw = []
        single = (pcnt > 0) & ~in_cluster
        for n in np.unique(pcnt[single]):
            pts_all = np.flatnonzero((pcnt == n) & single)
            step = max(1, int(GROUP_BUDGET // (36 * n * n)))
            for c0 in range(0, len(pts_all), step):
                pts = pts_all[c0:c0 + step]
                rays = by_point[pstart[pts][:, None] + np.arange(n)[None, :]]
                raw.append(("point", pts, rays, None) + _pairs(pos_of_ray[rays], n_photos))
        if clusters is not None and len(clusters.size):
            raw += self._cluster_items(clusters, ray_point, pos_of_ray, n_points, n_photos)
        diag_keys = np.arange(n_photos, dtype=np.int64) * (n_photos + 1)
        keys = np.unique(np.concatenate([diag_keys] + [r[7].ravel() for r in raw if r[0] != "border"]))
        self.slot_rows, self.slot_cols = keys // n_photos, keys % n_photos
        self.n_slots = len(keys)
        self.diag_slot = np.searchsorted(keys, pos * (n_photos + 1))
        self.slot_index = self._flat_indices(self.slot_rows, self.slot_cols)
        self.groups = []
        self.cluster_groups = []
        for kind, members, rays, extra, pi, ai, bi, full_keys, full_trans in raw:
            if kind == "border":     # no pairs in S: none kept, no slots
                pi = ai = bi = np.zeros(0, dtype=np.int64)
                full_keys = np.zeros(full_keys.shape, dtype=np.int64)
            full_slot = np.searchsorted(keys, full_keys)
            pair_slot = full_slot[pi, ai, bi]
            to_slots = sp.csr_matrix((np.ones(len(pi)), (pair_slot, np.arange(len(pi)))),
                                     shape=(self.n_slots, len(pi)))
            n = rays.shape[1]
            if kind == "point":
                self.groups.append(PointGroup(int(n), members, rays, pi, ai, bi, to_slots,
                                              full_slot, full_trans))
            else:
                self.cluster_groups.append(ClusterGroup(int(n), extra.shape[1], members, rays,
                                                        extra, pi, ai, bi, to_slots,
                                                        full_slot, full_trans, kind == "border"))
        self.singles = single

    def _lay_out_clusters(self):
        """Where each cluster lives (its group, its position), the product that sums all
        cluster pairs into slots, and the flat buffers of the cluster blocks."""
        clusters = self.clusters
        # all cluster pairs summed into slots by one product (one per group would fill a full
        # n_slots x 36 array each time)
        self.border_groups = [k for k, g in enumerate(self.cluster_groups) if g.border]
        if self.cluster_groups:
            slots = np.concatenate([g.full_slot[g.pair_point, g.pair_a, g.pair_b]
                                    for g in self.cluster_groups])
            self.cluster_to_slots = sp.csr_matrix(
                (np.ones(len(slots)), (slots, np.arange(len(slots)))), shape=(self.n_slots, len(slots)))
        # where each cluster lives: its group and its position in the group
        n_cl = 0 if clusters is None else len(clusters.size)
        self.cluster_group_of = np.full(n_cl, -1)
        self.cluster_pos_in = np.full(n_cl, -1)
        for k, g in enumerate(self.cluster_groups):
            self.cluster_group_of[g.clusters] = k
            self.cluster_pos_in[g.clusters] = np.arange(len(g.clusters))
        # one flat buffer for all cluster blocks (views per group): scatters are one bincount;
        # the border's networks have no dense blocks (engine.linearize.normals.border_normals)
        sizes_vc = [0 if g.border else len(g.clusters) * g.u * g.u for g in self.cluster_groups]
        sizes_gc = [len(g.clusters) * g.u for g in self.cluster_groups]
        self.vc_offset = np.r_[0, np.cumsum(sizes_vc)].astype(np.int64)
        self.gc_offset = np.r_[0, np.cumsum(sizes_gc)].astype(np.int64)
        self.group_u = np.array([g.u for g in self.cluster_groups], dtype=np.int64)
        sizes_wc = [0 if g.border else len(g.clusters) * g.n * NODE * g.u for g in self.cluster_groups]
        self.wc_offset = np.r_[0, np.cumsum(sizes_wc)].astype(np.int64)
        # the border's unknowns in column order (engine.reduced.network_border.NetworkColumns):
        # group by group, cluster by cluster, in each its local numbering
        self.border_unknowns = (np.concatenate([self.cluster_groups[k].unknowns.ravel() for k in self.border_groups])
                                if self.border_groups else np.zeros(0, dtype=np.int64))
        if self.cluster_groups:
            self.wc_index = self._cluster_coupling_index(clusters)

    def cluster_couplings(self, W):
        """Per cluster group the (P, n, 6, u) blocks W_jC of its photos: the (6 x 3) blocks of
        the rays of its points in photo j, placed at the points' unknowns (None for the border's
        groups: engine.linearize.normals.border_normals)."""
        rays = self.cluster_rays[self._dense_cluster_ray]
        flat = np.bincount(self.wc_index.ravel(), weights=W[rays].ravel(), minlength=self.wc_offset[-1])
        return [None if g.border else
                flat[self.wc_offset[k]:self.wc_offset[k + 1]].reshape(len(g.clusters), g.n, NODE, g.u)
                for k, g in enumerate(self.cluster_groups)]

    def _cluster_items(self, clusters, ray_point, pos_of_ray, n_points, n_photos):
        """Raw groups of clusters with the same numbers of photos, points and sets; sets
        self.cluster_rays and the photo slot of each of them (self._cluster_ray_slot)."""
        n_cl = len(clusters.size)
        ray_cluster = clusters.of_point[ray_point]
        rc = np.flatnonzero(ray_cluster >= 0)
        # the distinct (cluster, photo) pairs, photos in ordering position within a cluster
        key = ray_cluster[rc] * n_photos + pos_of_ray[rc]
        uniq, ray_pair = np.unique(key, return_inverse=True)
        pair_cluster, pair_pos = uniq // n_photos, uniq % n_photos
        n_ph = np.bincount(pair_cluster, minlength=n_cl)
        pstart = np.r_[0, np.cumsum(n_ph)[:-1]]
        self.cluster_rays = rc
        self._cluster_ray_slot = ray_pair - pstart[ray_cluster[rc]]
        uc = np.flatnonzero(clusters.unknown_cluster >= 0)
        uc = uc[np.lexsort((clusters.unknown_local[uc], clusters.unknown_cluster[uc]))]
        ustart = np.r_[0, np.cumsum(clusters.size)[:-1]]
        items = []
        # one layout per group: the same photos, points and sets (points first, then sets)
        shapes = np.stack([n_ph, clusters.n_points, clusters.n_sets, clusters.border], -1)
        for n, c, s, b in np.unique(shapes, axis=0):
            u = 3 * c + s
            members = np.flatnonzero((n_ph == n) & (clusters.n_points == c) & (clusters.n_sets == s)
                                     & (clusters.border == b))
            step = max(1, int(GROUP_BUDGET // max(36 * n * n, u * u, 1)))
            for c0 in range(0, len(members), step):
                cl = members[c0:c0 + step]
                pos = pair_pos[pstart[cl][:, None] + np.arange(n)[None, :]].reshape(len(cl), n)
                unknowns = uc[ustart[cl][:, None] + np.arange(u)[None, :]]
                items.append(("border" if b else "cluster", cl, self.order[pos], unknowns) + _pairs(pos, n_photos))
        return items

    def _cluster_coupling_index(self, clusters):
        """Flat index into the buffer of all (P, n, 6, u) coupling blocks of every element
        (6 x 3) of W for each ray of a dense cluster (not the border's): one bincount forms all
        of them."""
        cl = clusters.of_point[self.ray_point[self.cluster_rays]]
        k = self.cluster_group_of[cl]
        self._dense_cluster_ray = ~np.array([g.border for g in self.cluster_groups], dtype=bool)[k]
        rc = self.cluster_rays[self._dense_cluster_ray]
        cl, k = cl[self._dense_cluster_ray], k[self._dense_cluster_ray]
        n = np.array([g.n for g in self.cluster_groups], dtype=np.int64)[k]
        u = self.group_u[k]
        local = clusters.point_local[self.ray_point[rc]]
        slot = self._cluster_ray_slot[self._dense_cluster_ray]
        base = self.wc_offset[k] + (self.cluster_pos_in[cl] * n + slot) * 6 * u + local
        rows = np.arange(NODE)[None, :, None] * u[:, None, None]
        return base[:, None, None] + rows + np.arange(3)[None, None, :]

    def _flat_indices(self, prow, pcol):
        """(s, 36) flat indices into BlockTridiagonal.data of the 6x6 block at ordering
        positions (prow, pcol), prow >= pcol, in the lower band."""
        bi, bj = self.block_of[prow], self.block_of[pcol]
        if np.any((bi != bj) & (bi != bj + 1)):
            raise AssertionError("pair outside the block tridiagonal band")
        ri = (prow - self.bounds[bi]) * NODE
        rj = (pcol - self.bounds[bj]) * NODE
        stride = self.block_sizes[bj]     # columns of the diagonal (bi == bj) or sub block
        base = np.where(bi == bj, self._diag_offset[bi], self._sub_offset[bj]) + ri * stride + rj
        local = np.arange(NODE)[None, :, None] * stride[:, None, None] + np.arange(NODE)[None, None, :]
        return base[:, None] + local.reshape(len(base), -1)

    def add_blocks(self, mat, photos, D):
        """mat += D (6k, 6k) on the rows and columns of photos ``photos`` (k,): the blocks of
        its lower band scattered into the matrix's buffer (a change of a point's contribution
        to S, engine.sequential.factor.Change)."""
        pos = self.pos[np.asarray(photos, dtype=np.int64)]
        k = len(pos)
        a, b = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
        lower = pos[a] >= pos[b]
        a, b = a[lower], b[lower]
        blocks = np.asarray(D).reshape(k, NODE, k, NODE)[a, :, b, :]          # (pairs, 6, 6)
        np.add.at(mat.data, self._flat_indices(pos[a], pos[b]).ravel(), blocks.reshape(-1))

    def new_matrix(self):
        """An empty reduced matrix."""
        return BlockTridiagonal(self.block_sizes)

    def to_ordered(self, x):
        """(n_photos, 6, ...) in photo order -> vector in ordering positions."""
        out = np.zeros((self.n_photos, NODE) + x.shape[2:])
        out[self.pos] = x
        return out.reshape((self.size,) + x.shape[2:])

    def from_ordered(self, v):
        """Inverse of :meth:`to_ordered`."""
        v = v.reshape((self.n_photos, NODE) + v.shape[1:])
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

    def sum_per_point(self, values):
        """Sum of per-ray rows (k, ...) into (n_points, ...) by the groups of points with equal
        numbers of rays (points of geodetic networks: zero)."""
        out = np.zeros((self.n_points,) + values.shape[1:])
        for g in self.groups:
            out[g.points] = values[g.rays].sum(axis=1)
        return out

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
        if self.cluster_groups:   # rays of cluster points, summed per point
            rr = self.cluster_rays
            pts = self.ray_point[rr]
            m = self.n_points
            gram = np.matmul(np.swapaxes(rows[rr], 1, 2), rows[rr]).reshape(len(rr), -1)
            flat = pts[:, None] * (c * c) + np.arange(c * c)[None, :]
            out += np.bincount(flat.ravel(), weights=gram.ravel(), minlength=m * c * c).reshape(m, c, c)
            if rhs is not None:
                g_r = np.einsum("kri,kr->ki", rows[rr], rhs[rr])
                flat = pts[:, None] * c + np.arange(c)[None, :]
                vec += np.bincount(flat.ravel(), weights=g_r.ravel(), minlength=m * c).reshape(m, c)
        return out if rhs is None else (out, vec)


def _pairs(pr, n_photos):
    """Ray pairs (a, b) of each item that contribute to the lower band: a's photo later in
    the ordering than b's, or both in the same photo (a == b for a point; two points of a
    cluster can share a photo). Returns pi, ai, bi, the slot keys of every ordered pair and
    whether the slot holds the transposed block."""
    later = pr[:, :, None] > pr[:, None, :]
    same = pr[:, :, None] == pr[:, None, :]
    full_trans = pr[:, :, None] < pr[:, None, :]
    pi, ai, bi = np.nonzero(later | same)
    hi = np.maximum(pr[:, :, None], pr[:, None, :])
    lo = np.minimum(pr[:, :, None], pr[:, None, :])
    return pi, ai, bi, hi * n_photos + lo, full_trans
