"""Stretches of a network eliminated beside the photos before T is factored (issue 17).

In T = [S E_B; E_B' V_BB] (engine.reduced.network_band) a network column stands in the band
block beside the photos that see it. T's blocks grow by the columns they took, and the block
Cholesky pays for that width cubically. A stretch K of a network (points joined by its
observations: a levelling line's or a traverse's legs between two block boundaries) whose
neighbours N(K) -- the photos that see its points and the network columns joined to them that
are not in K -- all stand in two neighbouring band blocks can be eliminated first, as the
block's tie points are. With T ordered [K; the rest], V_K = T_KK and G_K = T_{N(K),K}:
    T' = T_rest - G_K V_K^-1 G_K',
a dense update of the (N(K) x N(K)) entries only. They lie in T's band (every pair of N(K) is in
one block or in two neighbours), so T' stays block tridiagonal, over the photos and the
stretches' separators, and its blocks are narrower. The right-hand side and the solution:
    r' = r_rest - G_K V_K^-1 r_K,     x_K = V_K^-1 (r_K - G_K' x_N).
The inverse (the marginals), with W_K = V_K^-1 G_K' (Schur complement / partitioned inverse):
    (N^-1)_KN = -W_K (N^-1)_NN,     (N^-1)_KK = V_K^-1 + W_K (N^-1)_NN W_K',
(N^-1)_NN on T''s band; the rest of N^-1 is that of T' with its remainder, unchanged.

The stretches are found once per layout (:func:`select_interior`), grown from seeds as long as
their neighbours stay within two neighbouring blocks; each step's elimination
(:func:`eliminate_interior`) is batched over stretches of equal size (numpy's stacked Cholesky
and products), with the entries' places precomputed.
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

FREE, INTERIOR, KEPT = 0, 1, 2


def select_interior(block, block_of_row, E, V_C, point_of=None):
    """(g,) the stretch of every border column (-1: kept in T). ``block`` (g,): the columns' band
    blocks (engine.reduced.network_band.place_columns, -1 the remainder); ``block_of_row``
    (6n,): the band block of every ordered photo row; ``point_of`` (g,), optional: a point's
    columns are one unit (they go together).

    A unit (a point's columns, a set's orientation) may be eliminated when all its columns and
    all its neighbours' stand in T (none on the remainder, whose couplings the elimination
    would fill). A stretch grows from a seed (units taken by band block, the fewest neighbours
    first) by its free neighbours while the band blocks of its photos and of its outer
    neighbours span at most two neighbouring blocks; its outer neighbours are then kept in T
    (a unit joined to two stretches would merge them)."""
    g = E.shape[1]
    uinv = units(point_of, g)
    nu = int(uinv.max()) + 1 if g else 0
    big = np.iinfo(np.int64).max
    lo, hi = photo_span(E, block_of_row, big)
    plo, phi = group_span(uinv, nu, lo, hi, big)
    blo, bhi = group_span(uinv, nu, block, block, big)
    Vc = sp.coo_matrix(V_C)
    a, b = uinv[Vc.row], uinv[Vc.col]
    key = np.unique(a[a != b] * np.int64(nu) + b[a != b])
    pairs = np.c_[key // max(nu, 1), key % max(nu, 1)]
    start = np.searchsorted(pairs[:, 0], np.arange(nu + 1))
    on_rest = blo < 0
    cand = ~on_rest & ((phi < 0) | (phi - plo <= 1))
    cand[a[on_rest[b]]] = False               # a neighbour on the remainder
    # plain Python values: the growth below visits every unit a few times
    nbrs = [set(pairs[start[k]:start[k + 1], 1].tolist()) for k in range(nu)]
    plo_, phi_, blo_, bhi_ = plo.tolist(), phi.tolist(), blo.tolist(), bhi.tolist()
    state = [FREE if c else KEPT for c in cand.tolist()]
    stretch = np.full(nu, -1, dtype=np.int64)
    count = 0
    for seed in np.lexsort((np.diff(start), blo)).tolist():
        if state[seed] != FREE:
            continue
        members, outer = {seed}, nbrs[seed]
        p_lo, p_hi = plo_[seed], phi_[seed]
        lo, hi = _span(p_lo, p_hi, outer, blo_, bhi_)
        if hi - lo > 1:
            state[seed] = KEPT
            continue
        grown = True
        while grown:
            grown = False
            for v in sorted(outer):
                if state[v] != FREE:
                    continue
                rest = (outer | nbrs[v]) - members
                rest.discard(v)
                q_lo, q_hi = min(p_lo, plo_[v]), max(p_hi, phi_[v])
                lo, hi = _span(q_lo, q_hi, rest, blo_, bhi_)
                if hi - lo <= 1:
                    members.add(v)
                    outer, p_lo, p_hi, grown = rest, q_lo, q_hi, True
        for v in members:
            state[v] = INTERIOR
        stretch[list(members)] = count
        for v in outer:
            state[v] = KEPT
        count += 1
    return stretch[uinv]


def photo_span(E, block_of_row, none):
    """(lo, hi) (g,): the lowest and highest band block of every column's photo rows in E
    (``none`` and -1 where no photo sees it), by reductions over CSC's column runs."""
    Ec = sp.csc_matrix(E)
    g = Ec.shape[1]
    lo, hi = np.full(g, none, dtype=np.int64), np.full(g, -1, dtype=np.int64)
    seen = np.flatnonzero(np.diff(Ec.indptr) > 0)
    if len(seen):
        blk = block_of_row[Ec.indices]
        lo[seen] = np.minimum.reduceat(blk, Ec.indptr[seen])
        hi[seen] = np.maximum.reduceat(blk, Ec.indptr[seen])
    return lo, hi


def group_span(group, n, lo, hi, big):
    """(lowest lo, highest hi) (n,) over the members of each group (``big``, -big for none)."""
    order = np.argsort(group, kind="stable")
    starts = np.searchsorted(group[order], np.arange(n))
    out_lo, out_hi = np.full(n, big, dtype=np.int64), np.full(n, -big, dtype=np.int64)
    has = starts < np.r_[starts[1:], len(group)]
    if has.any():
        out_lo[has] = np.minimum.reduceat(lo[order], starts[has])
        out_hi[has] = np.maximum.reduceat(hi[order], starts[has])
    return out_lo, out_hi


def units(point_of, g):
    """(g,) the unit of every border column: its point's (``point_of`` >= 0), else its own."""
    unit = np.arange(g) if point_of is None else np.where(point_of >= 0, point_of, -1 - np.arange(g))
    return np.unique(unit, return_inverse=True)[1]


def _span(lo, hi, outer, blo, bhi):
    """(lowest, highest) band block of photos lo .. hi (none: lo the largest integer, hi -1) and
    of the units ``outer``."""
    for v in outer:
        lo, hi = min(lo, blo[v]), max(hi, bhi[v])
    return lo, hi


@dataclass
class InteriorLayout:
    """The stretches eliminated beside the photos: ``cols`` (x,) their border columns in the
    eliminated order (stretch by stretch, in classes of equal size); ``classes``, one per
    stretch size k: (first position in ``cols``, number of stretches s, k, padded neighbour
    count p, neighbours (s, p) as T rows, -1 padding); ``pos`` (g,) every column's position in
    ``cols`` (-1 if kept); ``stretch`` (x,) the stretch of each eliminated column (its index in
    the concatenated classes) and ``local`` its place in it; ``key``/``key_at``: the sorted
    (stretch, T row) keys of every stretch's neighbours and their flat places in the (s, k, p)
    arrays' p axis; per stretch its size ``k_of``, padded neighbour count ``p_of`` and where it
    starts in the classes' concatenated (s, k, k) and (s, p, k) buffers (``v_base``,
    ``g_base``); T's ``row_t``, ``col_t`` and size ``n_t``; ``cache``: entries' places for one
    sparsity (:func:`_places`)."""
    cols: np.ndarray
    classes: list
    pos: np.ndarray
    stretch: np.ndarray
    local: np.ndarray
    key: np.ndarray
    key_at: np.ndarray
    k_of: np.ndarray
    p_of: np.ndarray
    v_base: np.ndarray
    g_base: np.ndarray
    row_t: np.ndarray
    col_t: np.ndarray
    n_t: int
    cache: tuple = None
    _gather: object = None

    @property
    def size(self):
        return len(self.cols)

    @property
    def gather(self):
        """(n_T x sum s p) sparse: every class's (s, p) neighbour slots summed onto their T rows
        (padding left out); the same for every factorization of this layout."""
        if self._gather is None:
            rows, cols, at = [], [], 0
            for first, s, k, p, nbr, st0 in self.classes:
                ok = np.flatnonzero(nbr.ravel() >= 0)
                rows.append(nbr.ravel()[ok])
                cols.append(at + ok)
                at += s * p
            r, c = np.concatenate(rows), np.concatenate(cols)
            self._gather = sp.csr_matrix((np.ones(len(r)), (r, c)), shape=(self.n_t, at))
        return self._gather


def interior_layout(stretch, E, V_C, row_t, col_t, n_t, point_of=None):
    """:class:`InteriorLayout` of the stretches (:func:`select_interior`) once T's rows are
    numbered (``row_t`` (6n,) of S's ordered rows, ``col_t`` (g,) of the kept columns, -1 for
    the others; ``n_t`` T's size). A stretch's neighbours are the six rows of every photo that
    sees one of its columns and every column of the kept units (``point_of``: as
    :func:`select_interior` takes it) its columns couple to: a unit's, not only the coupled
    columns (the buffers then hold any coupling between two joined points)."""
    cols_x = np.flatnonzero(stretch >= 0)
    if not len(cols_x):
        return None
    Ec = sp.csc_matrix(E)
    Vc = sp.coo_matrix(V_C)
    # every stretch's neighbours as T rows
    owner = np.repeat(np.arange(E.shape[1]), np.diff(Ec.indptr))
    sel = stretch[owner] >= 0
    photo_rows = (6 * (Ec.indices[sel] // 6))[:, None] + np.arange(6)
    n_st = np.repeat(stretch[owner[sel]], 6)
    n_row = row_t[photo_rows.ravel()]
    vsel = (stretch[Vc.row] >= 0) & (stretch[Vc.col] < 0)
    unit = units(point_of, E.shape[1])
    n_unit = int(unit.max()) + 1
    near = np.unique(stretch[Vc.row[vsel]] * np.int64(n_unit) + unit[Vc.col[vsel]])
    near = np.c_[near // n_unit, near % n_unit]
    by_unit = np.argsort(unit, kind="stable")
    u_start = np.searchsorted(unit[by_unit], np.arange(n_unit + 1))
    count = u_start[near[:, 1] + 1] - u_start[near[:, 1]]
    ends = np.cumsum(count)
    total = int(ends[-1]) if len(ends) else 0
    member = by_unit[np.repeat(u_start[near[:, 1]] - (ends - count), count) + np.arange(total)]   # their columns
    if np.any(col_t[member] < 0):
        raise AssertionError("a stretch coupled to the remainder")
    keys = np.unique(np.r_[n_st, np.repeat(near[:, 0], count)] * np.int64(n_t) + np.r_[n_row, col_t[member]])
    k_st, k_row = keys // n_t, keys % n_t
    n_stretch = int(stretch.max()) + 1
    n_nbr = np.bincount(k_st, minlength=n_stretch)
    n_cols = np.bincount(stretch[cols_x], minlength=n_stretch)
    # classes by stretch size; stretches renumbered class by class
    order = np.lexsort((np.arange(n_stretch), n_cols))
    new = np.empty(n_stretch, dtype=np.int64)
    new[order] = np.arange(n_stretch)
    st_new = np.where(stretch >= 0, new[np.maximum(stretch, 0)], -1)
    k_st = new[k_st]
    ko = np.lexsort((k_row, k_st))
    k_st, k_row = k_st[ko], k_row[ko]
    n_nbr, n_cols = n_nbr[order], n_cols[order]
    cols = cols_x[np.lexsort((cols_x, st_new[cols_x]))]
    local = np.arange(len(cols)) - np.r_[0, np.cumsum(n_cols)][st_new[cols]]
    pos = np.full(len(stretch), -1, dtype=np.int64)
    pos[cols] = np.arange(len(cols))
    classes = []
    rank = np.arange(len(k_st)) - np.r_[0, np.cumsum(n_nbr)][k_st]     # a neighbour's place in its stretch's
    k_of, p_of = n_cols.astype(np.int64), np.zeros(n_stretch, dtype=np.int64)
    v_base, g_base = np.zeros(n_stretch, dtype=np.int64), np.zeros(n_stretch, dtype=np.int64)
    first_col = v_at = g_at = 0
    for k in np.unique(n_cols):
        sts = np.flatnonzero(n_cols == k)
        s, k, p = len(sts), int(k), int(n_nbr[sts].max())
        nbr = np.full((s, p), -1, dtype=np.int64)
        mine = (k_st >= sts[0]) & (k_st <= sts[-1])
        nbr[k_st[mine] - sts[0], rank[mine]] = k_row[mine]
        classes.append((first_col, s, k, p, nbr, int(sts[0])))
        p_of[sts] = p
        v_base[sts] = v_at + np.arange(s) * k * k
        g_base[sts] = g_at + np.arange(s) * p * k
        first_col, v_at, g_at = first_col + s * k, v_at + s * k * k, g_at + s * p * k
    return InteriorLayout(cols, classes, pos, st_new[cols], local, k_st * np.int64(n_t) + k_row, rank,
                          k_of, p_of, v_base, g_base, row_t, col_t, n_t)


def _places(lay, E, V):
    """Where E's and V_C's entries (CSR, in their data order) go in the stacked (s, k, k) V_K and
    (s, p, k) G_K of the classes: (flat places in V_K's buffer, the entries), the same for G_K
    from E (a photo row of a stretch's column) and from V_C (a kept column coupled to a
    stretch's). The same sparsity gives the same places: cached on the layout."""
    key = (E.indptr, E.indices, V.indptr, V.indices)
    cached = lay.cache
    if cached is not None and all(np.array_equal(a, b) for a, b in zip(cached[0], key)):
        return cached[1]
    k_of, v_base, g_base = lay.k_of, lay.v_base, lay.g_base
    v_at = int(sum(s * k * k for _, s, k, _, _, _ in lay.classes))
    g_at = int(sum(s * p * k for _, s, k, p, _, _ in lay.classes))
    st_col = np.full(len(lay.pos), -1, dtype=np.int64)
    st_col[lay.cols] = lay.stretch
    loc = np.full(len(lay.pos), -1, dtype=np.int64)
    loc[lay.cols] = lay.local

    def g_place(st, t_row, col):
        at = np.searchsorted(lay.key, st * np.int64(lay.n_t) + t_row)
        if np.any(lay.key[np.minimum(at, len(lay.key) - 1)] != st * np.int64(lay.n_t) + t_row):
            raise AssertionError("a stretch's coupling outside its neighbours")
        return g_base[st] + lay.key_at[at] * k_of[st] + loc[col]

    vr = np.repeat(np.arange(V.shape[0]), np.diff(V.indptr))
    vc = V.indices
    inner = np.flatnonzero((st_col[vr] >= 0) & (st_col[vr] == st_col[vc]))
    v_flat = v_base[st_col[vr[inner]]] + loc[vr[inner]] * k_of[st_col[vr[inner]]] + loc[vc[inner]]
    if np.any((st_col[vr] >= 0) & (st_col[vc] >= 0) & (st_col[vr] != st_col[vc])):
        raise AssertionError("two stretches coupled")
    er = np.repeat(np.arange(E.shape[0]), np.diff(E.indptr))
    e_sel = np.flatnonzero(st_col[E.indices] >= 0)
    rows_t = lay.row_t[er[e_sel]]
    e_flat = g_place(st_col[E.indices[e_sel]], rows_t, E.indices[e_sel])
    outer = np.flatnonzero((st_col[vr] >= 0) & (st_col[vc] < 0))
    o_flat = g_place(st_col[vr[outer]], lay.col_t[vc[outer]], vr[outer])
    out = ((v_flat, inner), (e_flat, e_sel), (o_flat, outer), (v_at, g_at))
    lay.cache = (tuple(a.copy() for a in key), out)
    return out


class SingularStretch(Exception):
    """A stretch's V_K is not positive definite: ``cols`` its border columns."""

    def __init__(self, cols):
        self.cols = cols
        super().__init__("a network stretch's normal equations are singular")


def eliminate_interior(T, E, V, lay, scatter):
    """Eliminate the stretches from T (BlockTridiagonal, in place: T' = T - G_K V_K^-1 G_K' on
    every stretch's neighbours, module docstring, in T's lower triangle: the diagonal blocks'
    upper triangles are left, as T's Cholesky factorization does not read them) and return
    their :class:`InteriorFactor`.
    ``E``, ``V`` CSR: the border's E (ordered photo rows x g) and V_C; ``scatter``: T's flat
    places of the neighbours' pairs (:func:`neighbour_pairs`, unique, with the map of every
    pair's term to them). Each stretch is Jacobi-scaled, D V_K D = L L' with D = diag(V_K)^-1/2
    (sets' radians beside points' metres), and Y = L^-1 D G_K' gives the term G_K V_K^-1 G_K' =
    Y'Y by triangular solves only (no explicit inverse in the solves)."""
    (v_flat, v_sel), (e_flat, e_sel), (o_flat, o_sel), (v_size, g_size) = _places(lay, E, V)
    flat, inverse, pick = scatter
    vbuf = np.zeros(v_size)
    vbuf[v_flat] = V.data[v_sel]
    gbuf = np.zeros(g_size)
    gbuf[e_flat] = E.data[e_sel]
    gbuf[o_flat] = V.data[o_sel]
    v_at = g_at = 0
    factors, terms = [], []
    for first, s, k, p, nbr, st0 in lay.classes:
        vk = vbuf[v_at:v_at + s * k * k].reshape(s, k, k)
        gk = gbuf[g_at:g_at + s * p * k].reshape(s, p, k)
        v_at += s * k * k
        g_at += s * p * k
        diag = np.diagonal(vk, axis1=1, axis2=2)
        bad = ~np.all(diag > 0, axis=1)
        d = 1.0 / np.sqrt(np.where(diag > 0, diag, 1.0))
        try:
            if bad.any():
                raise np.linalg.LinAlgError
            low = np.linalg.cholesky(d[:, :, None] * vk * d[:, None, :])
        except np.linalg.LinAlgError:
            raise SingularStretch(lay.cols[first:first + s * k].reshape(s, k)[_failing(vk, d)]) from None
        y = np.linalg.solve(low, d[:, :, None] * gk.transpose(0, 2, 1))   # L^-1 D G_K'    (s, k, p)
        terms.append((y.transpose(0, 2, 1) @ y).ravel()[pick[len(terms)]])   # G_K V_K^-1 G_K' (s, p, p)
        factors.append((d, low, y))
    T.data[flat] -= np.bincount(inverse, weights=np.concatenate(terms), minlength=len(flat))
    return InteriorFactor(lay, factors)


def _failing(vk, d):
    """The first stretch of a stack whose scaled V_K has no Cholesky factor (for the message)."""
    for i in range(len(vk)):
        try:
            if np.all(d[i] > 0):
                np.linalg.cholesky(d[i][:, None] * vk[i] * d[i][None, :])
                continue
        except np.linalg.LinAlgError:
            pass
        return i
    return 0


def neighbour_pairs(lay, flat_of):
    """T's flat places (unique) of every stretch's neighbour pairs (a, b) with a >= b (T's lower
    triangle, which its Cholesky factorization reads), the map of each pair to them, and per
    class the pairs' places in its (s, p, p) terms: what :func:`eliminate_interior` scatters.
    ``flat_of(i, j)``: T's flat index of (i, j)."""
    flats, picks = [], []
    for first, s, k, p, nbr, st0 in lay.classes:
        a = np.broadcast_to(nbr[:, :, None], (s, p, p)).ravel()
        b = np.broadcast_to(nbr[:, None, :], (s, p, p)).ravel()
        ok = np.flatnonzero((b >= 0) & (a >= b))
        flats.append(flat_of(a[ok], b[ok]))
        picks.append(ok)
    flat, inverse = np.unique(np.concatenate(flats), return_inverse=True)
    return flat, inverse, picks


class InteriorFactor:
    """The eliminated stretches of one factorization: per class (D (s, k), L (s, k, k),
    Y = L^-1 D G_K' (s, k, p)) with D V_K D = L L' (:func:`eliminate_interior`); the right-hand
    side's reduction and the back-substitution by triangular solves (module docstring):
        G_K V_K^-1 r_K = Y' L^-1 D r_K,     x_K = D L^-T (L^-1 D r_K - Y x_N),
    and the inverse's entries at the stretches (:meth:`covariances`)."""

    def __init__(self, lay, factors):
        self.lay, self.factors = lay, factors
        self.q_kk = self.q_kn = None

    def forward(self, r_x):
        """Per class L^-1 D r_K (s, k, q) for r_x (x, q): what :meth:`reduce` and :meth:`back`
        take of the stretches' right-hand side."""
        out = []
        for (first, s, k, p, nbr, st0), (d, low, y) in zip(self.lay.classes, self.factors):
            out.append(np.linalg.solve(low, d[:, :, None] * r_x[first:first + s * k].reshape(s, k, -1)))
        return out

    def reduce(self, f):
        """G_K V_K^-1 r_K = Y' L^-1 D r_K summed onto T's rows (n_T, q), from f = :meth:`forward`
        (r_x): what the stretches take from the rest's right-hand side."""
        parts = [(y.transpose(0, 2, 1) @ fk).reshape(len(y) * y.shape[2], -1)
                 for (d, low, y), fk in zip(self.factors, f)]
        return self.lay.gather @ np.concatenate(parts)

    def back(self, f, x_t):
        """x_K = V_K^-1 (r_K - G_K' x_N) = D L^-T (L^-1 D r_K - Y x_N) (x, q), from f =
        :meth:`forward` (r_x) and the rest's solution x_t (n_T, q)."""
        out = np.empty((self.lay.size,) + f[0].shape[2:]) if f else np.empty((0, x_t.shape[1]))
        for (first, s, k, p, nbr, st0), (d, low, y), fk in zip(self.lay.classes, self.factors, f):
            xn = x_t[np.maximum(nbr, 0)]                                  # padding: Y's zero columns
            z = np.linalg.solve(low.transpose(0, 2, 1), fk - y @ xn)
            out[first:first + s * k] = (d[:, :, None] * z).reshape(s * k, -1)
        return out

    def covariances(self, band_values, scatter):
        """(N^-1)_KK (s, k, k) and (N^-1)_KN (s, k, p) per class from (N^-1)_NN: with
        W_K = V_K^-1 G_K' = D L^-T Y, -W_K Q_NN and V_K^-1 + W_K Q_NN W_K' (V_K^-1 = D L^-T L^-1 D).
        Q_NN is read where the elimination wrote: ``band_values(flat)`` gives the inverse at T's
        flat places (its selected inverse, in T's layout), ``scatter`` the neighbour pairs'
        places (:func:`neighbour_pairs`; the lower ones, mirrored)."""
        if self.q_kk is None:
            flat, inverse, picks = scatter
            values = band_values(flat)[inverse]
            self.q_kk, self.q_kn = [], []
            at = 0
            for (first, s, k, p, nbr, st0), (d, low, y), pick in zip(self.lay.classes, self.factors, picks):
                q_nn = np.zeros(s * p * p)
                q_nn[pick] = values[at:at + len(pick)]
                at += len(pick)
                q_nn = q_nn.reshape(s, p, p)
                q_nn = np.where(nbr[:, :, None] >= nbr[:, None, :], q_nn, q_nn.transpose(0, 2, 1))
                w = d[:, :, None] * np.linalg.solve(low.transpose(0, 2, 1), y)
                li = np.linalg.solve(low, np.broadcast_to(np.eye(k), (s, k, k)))
                v_inv = d[:, :, None] * (li.transpose(0, 2, 1) @ li) * d[:, None, :]
                q_kn = -(w @ q_nn)
                self.q_kn.append(q_kn)
                self.q_kk.append(v_inv - q_kn @ w.transpose(0, 2, 1))
        return self.q_kk, self.q_kn
