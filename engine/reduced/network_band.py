"""Geodetic networks numbered into the photos' band.

The networks numbered apart (engine.reduced.network_border) give the arrowhead
    [ S    E   ] [dx]   [r  ]
    [ E'   V_C ] [dθ] = [g_C]
whose border C = V_C - E' S^-1 E is dense (g x g) although E and V_C are sparse: the dense
route costs O(n b g + n_c g^2 + g^3). But S is block tridiagonal over band blocks of photos
(engine.reduced.structure), a network point is seen by photos of one block or of two
neighbours, and a geodetic observation mostly joins points of one block or of neighbours.
Each border column c placed into a band block b(c), beside that block's photos, so that every
entry of E (to a photo of block b') and of V_C (to a column of block b(c')) has
|b(c) - b'| <= 1, keeps the whole matrix block tridiagonal:
    T = [S E_B; E_B' V_BB]  with the rows of block b: its photos, then its columns,
and its Cholesky factor and the selected inverse on its band (engine.reduced.blocktridiag)
cost O(n_T m^2) with blocks m wider by the columns they took, in place of dense (6n x g) and
(g x g) products. The columns that cannot be placed (an observation between points far apart in
the ordering, a point whose photos span more than two neighbouring blocks) stay a small border
R after T, the arrowhead of engine.reduced.border; with T = L L' and F = L^-1 E_R (a forward
solve only, of columns that begin where their couplings do):
    C = V_RR - F'F,   dθ_R = C^-1 (r_R - F' L^-1 r_T),   x_T = L^-T (L^-1 r_T - F dθ_R),
and with K = T^-1 E_R = L^-T F the inverse is [[T^-1 + K C^-1 K', -K C^-1], [-C^-1 K', C^-1]]:
on T's band the selected inverse plus the rank-r term (M K' with M = K C^-1), the remainder's
blocks dense (r x r). An entry of the inverse outside T's band (two points of a network far
apart) is not on that pattern: what needs it solves with its columns (the statistics' a Q_c,
:meth:`BandCofactors.left_product`; a far pair, :meth:`NetworkBandTerms.pair_blocks`); a
network's whole (u x u) cofactor block is never formed.

Before T is factored, the stretches of the networks whose neighbours stand in two neighbouring
blocks (most of a line's points between block boundaries) are eliminated beside the photos, as
the block's tie points are (engine.reduced.network_interior): T then holds the photos and the
stretches' separators only, its blocks barely wider than S's, and a vector in the extended order
has the stretches' unknowns after T's rows and the remainder's.
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import InputError
from ..linearize import geodetic_block
from .blocktridiag import BlockTridiagonal, SingularBlockError
from .border import BorderSolution, scaled_cholesky
from .network_interior import (SingularStretch, eliminate_interior, interior_layout, neighbour_pairs,
                               photo_span, select_interior)

PLACEMENT_SWEEPS = 4     # passes of moving conflicting columns to a better block
SOLVE_CHUNK = 512        # right-hand sides per solve with a network's columns
ELIMINATE_INTERIOR = True   # stretches of the networks eliminated beside the photos (network_interior)


@dataclass
class BandLayout:
    """Where the border's columns go in T: ``block`` (g,) the band block of every column (-1:
    the remainder R, ``rest``); T's block ``sizes`` and ``start`` (nb + 1,); the T index of every
    ordered row of S (``row_t``, 6n) and of every column (``col_t``, g; -1 for the remainder);
    ``photo_sizes`` S's block sizes; ``interior`` the stretches eliminated beside the photos
    before T is factored (engine.reduced.network_interior.InteriorLayout; col_t -1 for them;
    None without). A vector in T's order (the extended order) has T's rows, then the
    remainder's, then the stretches' (``interior.cols``)."""
    block: np.ndarray
    rest: np.ndarray
    sizes: np.ndarray
    start: np.ndarray
    row_t: np.ndarray
    col_t: np.ndarray
    photo_sizes: np.ndarray
    interior: object = None
    cache: tuple = None      # engine entries' places in T for one sparsity (_placement)
    scatter: tuple = None    # the stretches' neighbour pairs' places in T (neighbour_pairs)
    buffer: object = None    # T's BlockTridiagonal, refilled every iteration (assemble_band)
    dirty: tuple = None      # the buffer's flat places written outside S's blocks last time

    @property
    def n(self):
        return int(self.start[-1])

    @property
    def n_ext(self):
        """Length of the extended order: T's rows, the remainder, the stretches."""
        return self.n + len(self.rest) + (0 if self.interior is None else self.interior.size)

    @property
    def t_block(self):
        """(n_T,) the band block of every row of T."""
        return np.repeat(np.arange(len(self.sizes)), self.sizes)


def place_columns(block_of_row, nb, E, V_C, point_of=None):
    """(g,) the band block of every border column, -1 for the remainder (module docstring): a
    column seen by photos of blocks lo .. hi may stand in hi - 1 .. lo + 1; columns no photo
    sees (a point without rays, a set's orientation) take the mean block of their placed
    neighbours in V_C, spread outward; then the columns whose couplings in V_C span more than a
    neighbour move, a column at a time, to the allowed block with the fewest such conflicts
    (PLACEMENT_SWEEPS passes; between equals, the one nearer its neighbours); the columns with
    the most conflicts left go to the remainder until none is left. ``block_of_row`` (6n,):
    band block of every ordered row of S; ``point_of`` (g,), optional: the point of every column
    (-1 for a set's), whose columns are kept together (a fixed component couples to nothing)."""
    g = E.shape[1]
    lo, hi = photo_span(E, block_of_row, nb)
    seen = hi >= 0
    low = np.where(seen, np.maximum(hi - 1, 0), 0)
    high = np.where(seen, np.minimum(lo + 1, nb - 1), nb - 1)
    out = np.full(g, -1, dtype=np.int64)
    out[seen] = np.clip((lo[seen] + hi[seen]) // 2, low[seen], high[seen])
    adj = sp.csr_matrix(V_C, copy=True)
    if point_of is not None:           # a point's columns as if coupled
        mine = np.flatnonzero(point_of >= 0)
        order = mine[np.argsort(point_of[mine], kind="stable")]
        same = point_of[order[1:]] == point_of[order[:-1]]
        a_, b_ = order[:-1][same], order[1:][same]
        adj = adj + sp.csr_matrix((np.ones(len(a_)), (a_, b_)), shape=adj.shape)
    adj = adj.tocoo()
    off = adj.row != adj.col                 # the couplings, not a column with itself
    adj = sp.csr_matrix((np.ones(int(off.sum())), (adj.row[off], adj.col[off])), shape=adj.shape)
    adj = ((adj + adj.T) > 0).astype(float).tocsr()
    free = ~seen
    while free.any():          # unseen columns from their placed neighbours, outward
        placed = (out >= 0).astype(float)
        count = adj @ placed
        total = adj @ np.where(out >= 0, out, 0).astype(float)
        now = free & (count > 0)
        if not now.any():
            out[free] = 0          # a component no photo sees: it couples to nothing placed
            break
        out[now] = np.rint(total[now] / count[now]).astype(np.int64)
        free &= ~now
    unplaceable = low > high
    out[unplaceable] = -1
    coo = sp.triu(adj, k=1).tocoo()
    a, b = coo.row.astype(np.int64), coo.col.astype(np.int64)
    indptr, indices = adj.indptr, adj.indices

    def conflicts():
        bad = (out[a] >= 0) & (out[b] >= 0) & (np.abs(out[a] - out[b]) > 1)
        return np.bincount(np.r_[a[bad], b[bad]], minlength=g)

    for _ in range(PLACEMENT_SWEEPS):
        count = conflicts()
        moving = np.flatnonzero(count > 0)
        if not len(moving):
            break
        for c in moving:      # only the conflicting columns: a few per cent of them
            nbr = out[indices[indptr[c]:indptr[c + 1]]]
            nbr = nbr[nbr >= 0]
            cand = np.arange(low[c], high[c] + 1)
            gap = np.maximum(np.abs(cand[:, None] - nbr[None, :]) - 1, 0)
            # fewest conflicts, then the smallest gaps: the two ends of a long coupling move
            # towards each other on successive sweeps
            cost = (gap > 0).sum(axis=1) + 1e-3 * gap.sum(axis=1)
            out[c] = cand[int(cost.argmin())]
    bad = (out[a] >= 0) & (out[b] >= 0) & (np.abs(out[a] - out[b]) > 1)
    ba, bb = a[bad], b[bad]
    count = np.bincount(np.r_[ba, bb], minlength=g)
    while count.any():       # a column moved to the remainder takes its conflicts with it
        worst = int(count.argmax())
        out[worst] = -1
        mine = (ba == worst) | (bb == worst)
        count -= np.bincount(np.r_[ba[mine], bb[mine]], minlength=g)
        ba, bb = ba[~mine], bb[~mine]
    return out


def band_layout(structure, E, V_C, point_of=None):
    """:class:`BandLayout` of the border columns for the reduced structure's band blocks
    (``point_of``: as :func:`place_columns` takes it)."""
    nb = structure.nb
    photo_sizes = structure.block_sizes.astype(np.int64)
    block_of_row = np.repeat(np.arange(nb), photo_sizes)
    block = place_columns(block_of_row, nb, E, V_C, point_of)
    stretch = (select_interior(block, block_of_row, E, V_C, point_of) if ELIMINATE_INTERIOR
               else np.full(len(block), -1, dtype=np.int64))
    band = (block >= 0) & (stretch < 0)
    per_block = np.bincount(block[band], minlength=nb)
    sizes = photo_sizes + per_block
    start = np.r_[0, np.cumsum(sizes)].astype(np.int64)
    photo_start = np.r_[0, np.cumsum(photo_sizes)].astype(np.int64)
    row_t = np.arange(int(photo_sizes.sum())) - photo_start[block_of_row] + start[block_of_row]
    col_t = np.full(len(block), -1, dtype=np.int64)
    cols = np.flatnonzero(band)
    cols = cols[np.argsort(block[cols], kind="stable")]
    first = np.r_[0, np.cumsum(per_block)[:-1]]
    rank = np.arange(len(cols)) - first[block[cols]]
    col_t[cols] = start[block[cols]] + photo_sizes[block[cols]] + rank
    interior = interior_layout(stretch, E, V_C, row_t, col_t, int(start[-1]), point_of)
    rest = np.flatnonzero(block < 0)
    rest = rest[np.argsort(_first_blocks(rest, E, V_C, block_of_row, block, band, nb), kind="stable")]
    layout = BandLayout(block, rest, sizes, start, row_t, col_t, photo_sizes, interior)
    need = band_bytes(layout)
    if need > geodetic_block.BORDER_BYTES:
        raise InputError("GEODETIC", f"the geodetic networks inside this block have {len(block)} unknowns "
                         f"({len(layout.rest)} of them outside the photos' band): their band would take "
                         f"{need / 2 ** 30:.1f} GiB; adjust the networks with seqadjust:networkadjustment, "
                         "or split them")
    return layout


def _first_blocks(rest, E, V_C, block_of_row, block, band, nb):
    """(r,) the first band block each remainder column couples to (its photos', its placed
    neighbours'; nb for none): the remainder taken in that order, F = L^-1 E_R is solved in
    place (engine.reduced.blocktridiag.BlockCholesky.forward)."""
    first = photo_span(E, block_of_row, nb)[0][rest]
    V = sp.coo_matrix(V_C)
    at = np.full(len(block), -1, dtype=np.int64)
    at[rest] = np.arange(len(rest))
    mine = (at[V.col] >= 0) & band[V.row]
    np.minimum.at(first, at[V.col[mine]], block[V.row[mine]])
    return first


def band_bytes(layout):
    """Bytes of the band's arrays: T, its factor and its selected inverse (diagonal and
    subdiagonal blocks), the remainder's F, K, M (n_T x r) and C, its factor and C^-1, and the
    stretches' V_K^-1, W_K, their terms and covariances (s k^2, s k p, s p^2 each)."""
    m = layout.sizes.astype(float)
    blocks = float(np.sum(m ** 2) + np.sum(m[1:] * m[:-1]))
    r = float(len(layout.rest))
    stretches = 0.0
    if layout.interior is not None:
        stretches = float(sum(s * (2 * k * k + 3 * k * p + 2 * p * p)
                              for _, s, k, p, _, _ in layout.interior.classes))
    return 8.0 * (3 * blocks + 3 * layout.n * r + 3 * r * r + stretches)


def _placement(layout, T, E, V):
    """Where E's and V_C's entries (CSR, in their data order) go in T's buffer: (flat indices,
    the entries they take) for E at (column, photo row) and at (photo row, column), for V_C at
    (column, column), each only where it falls in the lower block triangle (both in a diagonal
    block). The same sparsity gives the same placement: cached on the layout."""
    key = (E.indptr, E.indices, V.indptr, V.indices)
    cached = layout.cache
    if cached is not None and all(np.array_equal(a, b) for a, b in zip(cached[0], key)):
        return cached[1]
    tb = layout.t_block
    er = layout.row_t[np.repeat(np.arange(E.shape[0]), np.diff(E.indptr))]
    ec = layout.col_t[E.indices]
    e_band = np.flatnonzero(ec >= 0)
    ri, ci = er[e_band], ec[e_band]
    vr = layout.col_t[np.repeat(np.arange(V.shape[0]), np.diff(V.indptr))]
    vc = layout.col_t[V.indices]
    v_band = np.flatnonzero((vr >= 0) & (vc >= 0))
    out = []
    for sel, i, j in ((e_band, ri, ci), (e_band, ci, ri), (v_band, vr[v_band], vc[v_band])):
        lower = tb[i] >= tb[j]
        out.append((T.flat_index(i[lower], j[lower]), sel[lower]))
    layout.cache = (tuple(a.copy() for a in key), out)
    return out


def assemble_band(S, reduced, layout):
    """T from the photos' reduced matrix ``S`` (BlockTridiagonal) and the border's
    ReducedBorder (E = S_x, V_C = S_t): S's blocks copied into T's, E's and V_C's entries
    among the placed columns put in place (each position is taken once). The stretches are not
    in it (:func:`factor_band` eliminates them into it). T's buffer is the layout's, filled anew
    at every call (tens of MB: a fresh one costs its pages' first touch every iteration, zeroing
    all of it a pass over memory): S's blocks overwrite their part, and the places written
    outside them last time (``layout.dirty``: E's and V_C's, the stretches') are zeroed first.
    It is a work array, read by its factorization only."""
    if layout.buffer is None:
        layout.buffer = BlockTridiagonal(layout.sizes)
    T = layout.buffer
    for places in layout.dirty or ():
        T.data[places] = 0.0
    ps = layout.photo_sizes
    for b in range(T.nb):
        T.diag[b][:ps[b], :ps[b]] = S.diag[b]
        if b < T.nb - 1:
            T.sub[b][:ps[b + 1], :ps[b]] = S.sub[b]
    E, V = sp.csr_matrix(reduced.S_x), sp.csr_matrix(reduced.S_t)
    (f1, s1), (f2, s2), (f3, s3) = _placement(layout, T, E, V)
    T.data[f1] = E.data[s1]
    T.data[f2] = E.data[s2]
    T.data[f3] = V.data[s3]
    layout.dirty = (f1, f2, f3)
    return T


def remainder_couplings(reduced, layout):
    """(E_R (n_T x r) sparse: the remainder's couplings to T's rows (photos and placed columns),
    V_RR (r x r) dense)."""
    rest = layout.rest
    E = reduced.S_x.tocsc()[:, rest].tocoo()
    V = reduced.S_t.tocsc()[:, rest].tocoo()
    vt = layout.col_t[V.row]
    keep = vt >= 0
    rows = np.r_[layout.row_t[E.row], vt[keep]]
    cols = np.r_[E.col, V.col[keep]]
    E_R = sp.csr_matrix((np.r_[E.data, V.data[keep]], (rows, cols)), shape=(layout.n, len(rest)))
    V_RR = reduced.S_t.tocsr()[rest][:, rest].toarray()
    return E_R, V_RR


@dataclass
class BandSolution:
    """The factorized network band: T's factor (engine.reduced.blocktridiag.BlockCholesky), the
    layout, and for the remainder its couplings E_R, F = L^-1 E_R with T = L L' and C's
    factorization (``rest``, a BorderSolution; None without a remainder)."""
    layout: BandLayout
    factor: object
    E_R: object = None
    F: np.ndarray = None
    rest: BorderSolution = None
    interior: object = None       # the stretches' InteriorFactor (engine.reduced.network_interior)
    _K: np.ndarray = None

    def couplings(self):
        """K = T^-1 E_R = L^-T F (n_T x r), formed once (for the covariances)."""
        if self._K is None:
            self._K = self.factor.backward(self.F)
        return self._K

    def solve_t(self, rhs_t):
        """x of the whole system (T, the remainder and the stretches) for the right-hand side
        (n_ext,) or (n_ext, q) in the extended order: the stretches' part taken from T's rows
        (r_T - G_K V_K^-1 r_K), then y = L^-1 r_T, dθ_R = C^-1 (r_R - F' y),
        x_T = L^-T (y - F dθ_R), then the stretches' x_K = V_K^-1 (r_K - G_K' x_N)."""
        rhs_t = np.asarray(rhs_t, dtype=float)
        if self.interior is None:
            return self._solve_rest(rhs_t)
        n, r = self.layout.n, len(self.layout.rest)
        flat = rhs_t.reshape(len(rhs_t), -1)
        rest = flat[:n + r].copy()
        f = self.interior.forward(flat[n + r:])
        rest[:n] -= self.interior.reduce(f)
        x_rest = self._solve_rest(rest)
        return np.concatenate([x_rest, self.interior.back(f, x_rest[:n])]).reshape(rhs_t.shape)

    def _solve_rest(self, rhs_t):
        """x of T and the remainder (n_T + r, ...)."""
        n = self.layout.n
        top = rhs_t[:n]
        if self.rest is None:
            return self.factor.solve(top)
        y = self.factor.forward(top.reshape(n, -1)).reshape(top.shape)
        d_rest = self.rest.solve(rhs_t[n:] - self.F.T @ y)
        x0 = self.factor.backward((y - self.F @ d_rest).reshape(n, -1)).reshape(top.shape)
        return np.concatenate([x0, d_rest])

    def to_t(self, rhs, r_theta):
        """The right-hand side in T's order: ordered photo rows ``rhs`` (6n, ...) and the border's
        columns ``r_theta`` (g, ...)."""
        lay = self.layout
        out = np.zeros((lay.n_ext,) + np.shape(rhs)[1:])
        out[lay.row_t] = rhs
        band = lay.col_t >= 0
        out[lay.col_t[band]] = r_theta[band]
        r = len(lay.rest)
        out[lay.n:lay.n + r] = r_theta[lay.rest]
        if lay.interior is not None:
            out[lay.n + r:] = r_theta[lay.interior.cols]
        return out

    def from_t(self, x):
        """(photo rows ordered (6n, ...), border columns (g, ...)) of a vector in T's order."""
        lay = self.layout
        theta = np.zeros((len(lay.block),) + np.shape(x)[1:])
        band = lay.col_t >= 0
        theta[band] = x[lay.col_t[band]]
        r = len(lay.rest)
        theta[lay.rest] = x[lay.n:lay.n + r]
        if lay.interior is not None:
            theta[lay.interior.cols] = x[lay.n + r:]
        return x[lay.row_t], theta

    def photo_solve(self, b):
        """The photo rows of N^-1 [b; 0] for ordered photo rows b (6n,) or (6n, q): the photos'
        block of the full inverse times b (the solve of the relative covariances of tie points;
        engine.marginals.relative)."""
        g = len(self.layout.block)
        return self.from_t(self.solve_t(self.to_t(b, np.zeros((g,) + np.shape(b)[1:]))))[0]


class PhotoBlock:
    """The photos' block of the full inverse as a factor's ``solve`` (what a result's
    ``factor`` offers its users when the networks are in the band: engine.marginals)."""

    def __init__(self, solution):
        self.solution = solution

    def solve(self, b):
        return self.solution.photo_solve(b)


def factor_band(S, reduced, layout, names):
    """:class:`BandSolution` of T (assemble_band) and the remainder; a singular T or C names the
    network unknowns (``names``) or raises SingularBlockError at a photo block."""
    T = assemble_band(S, reduced, layout)
    interior = None
    if layout.interior is not None:
        if layout.scatter is None:       # the stretches' neighbour pairs: the same every iteration
            layout.scatter = neighbour_pairs(layout.interior, T.flat_index)
        layout.dirty += (layout.scatter[0],)
        try:
            interior = eliminate_interior(T, sp.csr_matrix(reduced.S_x), sp.csr_matrix(reduced.S_t),
                                          layout.interior, layout.scatter)
        except SingularStretch as exc:
            raise _singular(names, exc.cols) from exc
    try:
        factor = T.cholesky()
    except SingularBlockError as exc:
        b = exc.block
        ps = int(layout.photo_sizes[b])
        if exc.column is not None and exc.column >= ps:      # a network column failed
            cols = np.flatnonzero(layout.col_t == layout.start[b] + exc.column)
            raise _singular(names, cols) from exc
        raise SingularBlockError(b, exc.column) from exc
    if not len(layout.rest):
        return BandSolution(layout, factor, interior=interior)
    E_R, V_RR = remainder_couplings(reduced, layout)
    F, FF = factor.forward(E_R.toarray(), gram=True, overwrite=True)
    scale, chol = scaled_cholesky(V_RR - FF, [names[c] for c in layout.rest], explain=EXPLAIN)
    return BandSolution(layout, factor, E_R, F, BorderSolution(None, scale, chol), interior)


EXPLAIN = ("The geodetic networks numbered into the band are not determined by the block and their "
           "observations (their normal equations are singular); most involved: {}. Give the "
           "networks' points more observations or control.")


def _singular(names, cols):
    from ..errors import SingularSystemError
    return SingularSystemError(EXPLAIN.format(", ".join(names[c] for c in cols[:4]) or "?"))


def solve_band(reduced, rhs, solution):
    """(dx ordered (6n,), dθ (g,)) of the arrowhead [S E; E' V_C] through T and the remainder."""
    x = solution.solve_t(solution.to_t(rhs, reduced.r_t))
    return solution.from_t(x)


class BandC:
    """C^-1 = (N^-1)_θθ of the band's arrowhead as a factor's ``solve`` (C = V_C - E' S^-1 E,
    the border's Schur complement, never formed): the θ rows of N^-1 [0; b] through T and the
    remainder. The sequential engine's chain on C starts from it
    (engine.sequential.network_border_update); ``scale`` gives its size."""

    def __init__(self, solution):
        self.solution = solution
        self.scale = np.ones(len(solution.layout.block))

    def solve(self, b):
        sol = self.solution
        zero = np.zeros((len(sol.layout.row_t),) + np.shape(b)[1:])
        return sol.from_t(sol.solve_t(sol.to_t(zero, np.asarray(b, dtype=float))))[1]


class NetworkBandTerms:
    """The full inverse of a factorized network band, on the patterns its users read: T's
    selected inverse with the remainder's rank-r term (``z``, BlockTridiagonal in T's sizes),
    the remainder's C^-1 (``q_rest``) and M = K C^-1 (n_T x r), the stretches' (N^-1)_KK and
    (N^-1)_KN (``q_kk``, ``q_kn``, engine.reduced.network_interior). :meth:`inverse_at` gives
    any entry of the inverse within T's band, in the remainder's rows or at a stretch with its
    own columns and neighbours; :meth:`photo_inverse` the
    photos' part in S's layout (the slots of the marginals); :meth:`point_blocks`, :meth:`cross_terms`,
    :meth:`pair_blocks` the networks' point blocks, the rays' photo-point cross blocks and
    point pairs' blocks (by solves where off the pattern); ``factor`` C^-1's solves
    (:class:`BandC`) and ``row``, ``columns`` as the sequential engine takes the border's terms."""

    band = True     # the network terms of the band (not the border's NetworkTerms)

    def __init__(self, structure, solution, columns):
        self.structure, self.solution, self.columns = structure, solution, columns
        self.factor = BandC(solution)
        lay = self.layout = solution.layout
        self.z = solution.factor.selected_inverse()
        self.q_rest = self.M = None
        if solution.rest is not None:
            self.q_rest, _ = solution.rest.inverse_and_root()
            K = solution.couplings()
            self.M = K @ self.q_rest
            tb = np.r_[0, np.cumsum(lay.sizes)]
            for i in range(self.z.nb):        # + K C^-1 K' on the band, dense per block
                mi, ki = self.M[tb[i]:tb[i + 1]], K[tb[i]:tb[i + 1]]
                term = mi @ ki.T                      # K_i C^-1 K_i', symmetric to rounding
                self.z.diag[i] += 0.5 * (term + term.T)
                if i < self.z.nb - 1:
                    self.z.sub[i] += self.M[tb[i + 1]:tb[i + 2]] @ ki.T
        m3 = 3 * structure.n_points
        self.row = np.full(m3, -1)                       # column of each network point unknown
        pt = np.flatnonzero(columns.unknown < m3)
        self.row[columns.unknown[pt]] = pt
        # every column's index in the extended order: T's rows, the remainder, the stretches
        self.ext = lay.col_t.copy()
        self.ext[lay.rest] = lay.n + np.arange(len(lay.rest))
        self.n_tr = lay.n + len(lay.rest)
        if lay.interior is not None:
            self.ext[lay.interior.cols] = self.n_tr + np.arange(lay.interior.size)
            q_kk, q_kn = solution.interior.covariances(lambda f: self.z.data[f], lay.scatter)
            self.q_kk = np.concatenate([q.ravel() for q in q_kk])
            self.q_kn = np.concatenate([q.ravel() for q in q_kn])

    def inverse_at(self, i, j):
        """Entries (N^-1)_ij at extended indices (T's rows, the remainder's n_T + k, the
        stretches' n_T + r + k) of equal shape; a pair of T's rows must lie within its band (same
        or neighbouring blocks), a stretch's partner must be of its stretch or its neighbours
        (:meth:`in_band`)."""
        i, j = np.broadcast_arrays(np.asarray(i, dtype=np.int64), np.asarray(j, dtype=np.int64))
        shape = i.shape
        i, j = i.ravel(), j.ravel()
        x = (i >= self.n_tr) | (j >= self.n_tr)
        if not x.any():
            return self._inverse_tr(i, j).reshape(shape)
        out = np.empty(len(i))
        out[~x] = self._inverse_tr(i[~x], j[~x])
        at, ok = self._stretch_places(i[x], j[x])
        if not ok.all():
            raise ValueError("an entry of the inverse outside a stretch and its neighbours")
        out[x] = at
        return out.reshape(shape)

    def _stretch_places(self, i, j):
        """(entries, found) of the inverse at pairs with a stretch's column (i or j >= n_T + r):
        (N^-1)_KK of one stretch, (N^-1)_KN with one of its neighbours (T rows)."""
        lay = self.layout.interior
        first = i >= self.n_tr
        a = np.where(first, i, j) - self.n_tr           # the stretch's column
        b = np.where(first, j, i)                       # its partner
        st, la = lay.stretch[a], lay.local[a]
        out = np.zeros(len(a))
        same = b >= self.n_tr
        lb = lay.local[np.where(same, b - self.n_tr, 0)]
        ok = same & (lay.stretch[np.where(same, b - self.n_tr, 0)] == st)
        out[ok] = self.q_kk[lay.v_base[st[ok]] + la[ok] * lay.k_of[st[ok]] + lb[ok]]
        nb_ = ~same & (b < self.layout.n)
        key = st[nb_] * np.int64(lay.n_t) + b[nb_]
        at = np.minimum(np.searchsorted(lay.key, key), len(lay.key) - 1)
        hit = lay.key[at] == key
        rows = np.flatnonzero(nb_)[hit]
        out[rows] = self.q_kn[lay.g_base[st[rows]] + la[rows] * lay.p_of[st[rows]] + lay.key_at[at[hit]]]
        ok[rows] = True
        return out, ok

    def _inverse_tr(self, i, j):
        """Entries of the inverse at extended indices of T's rows and the remainder's."""
        i, j = np.broadcast_arrays(np.asarray(i, dtype=np.int64), np.asarray(j, dtype=np.int64))
        shape = i.shape
        i, j = i.ravel(), j.ravel()
        n = self.layout.n
        out = np.empty(len(i))
        tt = (i < n) & (j < n)
        out[tt] = self.z.data[self.z.flat_index(np.maximum(i[tt], j[tt]), np.minimum(i[tt], j[tt]))]
        rr = (i >= n) & (j >= n)
        if rr.any():
            out[rr] = self.q_rest[i[rr] - n, j[rr] - n]
        tr = ~tt & ~rr
        if tr.any():
            t, r = np.where(i[tr] < n, i[tr], j[tr]), np.where(i[tr] < n, j[tr], i[tr]) - n
            out[tr] = -self.M[t, r]
        return out.reshape(shape)

    def photo_inverse(self):
        """The photos' block of the full inverse on S's band (BlockTridiagonal in S's sizes): the
        photo rows of T's blocks (with the remainder's term)."""
        ps = self.layout.photo_sizes
        out = BlockTridiagonal(ps)
        for b in range(out.nb):
            out.diag[b] = self.z.diag[b][:ps[b], :ps[b]]
            if b < out.nb - 1:
                out.sub[b] = self.z.sub[b][:ps[b + 1], :ps[b]]
        return out

    def point_blocks(self, points):
        """(len(points), 3, 3) cofactors of network points (their columns in the border)."""
        rows = self.ext[self.point_columns(points)]
        return self.inverse_at(rows[:, :, None], rows[:, None, :])

    def point_columns(self, points):
        """(len(points), 3) the border columns of network points."""
        return self.row[3 * np.asarray(points)[:, None] + np.arange(3)]

    def set_columns(self, sets, m):
        """(len(sets),) the border columns of direction sets' orientations."""
        unknown = self.columns.unknown
        order = np.argsort(unknown)
        return order[np.searchsorted(unknown[order], 3 * m + np.asarray(sets, dtype=np.int64))]

    def set_variances(self, sets, m):
        """(len(sets),) cofactors of direction-set orientations of the border."""
        e = self.ext[self.set_columns(sets, m)]
        return self.inverse_at(e, e)

    def cross_terms(self, ray_photo, ray_point):
        """(k, 6, 3) Q_jp of the rays of the networks' points (zero for the others: theirs come
        from the slots): entries of the inverse between the photo's rows and the point's columns."""
        out = np.zeros((len(ray_photo), 6, 3))
        mine = np.flatnonzero(self.row[3 * ray_point] >= 0)
        if not len(mine):
            return out
        st = self.structure
        prow = self.layout.row_t[(6 * st.pos[ray_photo[mine]])[:, None] + np.arange(6)]      # (r, 6)
        pcol = self.ext[self.row[(3 * ray_point[mine])[:, None] + np.arange(3)]]            # (r, 3)
        out[mine] = self.inverse_at(prow[:, :, None], pcol[:, None, :])
        return out

    def in_band(self, i, j):
        """Whether the inverse's entries at extended indices i, j (equal shapes) are on the
        pattern :meth:`inverse_at` reads: T's rows of the same or neighbouring blocks, a
        remainder's, a stretch's with its stretch or its neighbours."""
        n = self.layout.n
        tb = self.layout.t_block
        both = (i < n) & (j < n)
        near = np.ones(np.shape(i), dtype=bool)
        near[both] = np.abs(tb[i[both]] - tb[j[both]]) <= 1
        x = (i >= self.n_tr) | (j >= self.n_tr)
        if x.any():
            near[x] = self._stretch_places(i[x], j[x])[1]
        return near

    def pair_blocks(self, ea, eb):
        """(Q_aa, Q_bb, Q_ab), each (s, 3, 3), of point pairs given by the extended indices of
        their columns ``ea``, ``eb`` (s, 3): on the pattern where they are (a point with itself,
        points of one observation), else from N^-1 at the second's columns by solves
        (:meth:`blocks_at`)."""
        return self.blocks_at(ea, ea), self.blocks_at(eb, eb), self.blocks_at(ea, eb)

    def blocks_at(self, ea, eb):
        """(s, 3, 3) blocks of the inverse between the columns ``ea`` and ``eb`` (s, 3, extended
        indices): on the pattern where a block is wholly on it, else N^-1 at b's columns by
        solves (SOLVE_CHUNK blocks at a time), read at a's."""
        near = self.in_band(*np.broadcast_arrays(ea[:, :, None], eb[:, None, :])).all(axis=(1, 2))
        out = np.zeros((len(ea), 3, 3))
        if near.any():
            out[near] = self.inverse_at(ea[near][:, :, None], eb[near][:, None, :])
        far = np.flatnonzero(~near)
        n_ext = self.layout.n_ext
        for c0 in range(0, len(far), SOLVE_CHUNK):
            f = far[c0:c0 + SOLVE_CHUNK]
            rhs = np.zeros((n_ext, 3 * len(f)))
            rhs[eb[f].ravel(), np.arange(3 * len(f))] = 1.0
            x = self.solution.solve_t(rhs).reshape(n_ext, len(f), 3)
            out[f] = x[ea[f][:, :, None], np.arange(len(f))[:, None, None], np.arange(3)[None, None, :]]
        return out

    def point_pair_terms(self, a, b):
        """No rank term: the relative covariances of tie points come from the full photo block
        (their ``solve`` is :meth:`BandSolution.photo_solve`)."""
        return np.zeros((len(a), 3, 3))

    def cofactors(self, k):
        """The networks' cofactors of cluster group k as the results' users ask them
        (:class:`BandCofactors`)."""
        return BandCofactors(self, k)


class BandCofactors:
    """The cofactor blocks (P, u, u) of the networks of one cluster group numbered into the band,
    in place of the dense array of the other routes (a result's ``inverses[1][k]``): the marginals
    take the points' blocks and the sets' variances (:meth:`point_blocks`, :meth:`set_variances`,
    entries on T's band), the statistics a Q_c (:meth:`left_product`), the relative covariances
    the pairs' blocks (:meth:`pair_blocks`); the whole (u x u) block is not formed (it is not an
    array: indexing it is an error). ``corrections``: the sequential engine's full-inverse
    corrections since the base, (Z_θ (g, q), M^-1) each, Q = Q_base - sum Z_θ M^-1 Z_θ'
    (engine.sequential.network_border_update)."""

    def __init__(self, terms, k, corrections=()):
        self.terms, self.k, self.corrections = terms, k, tuple(corrections)
        grp = terms.structure.cluster_groups[k]
        self.shape = (len(grp.clusters), grp.u, grp.u)
        cols = terms.columns
        self.first = int(cols.first[cols.groups.index(k)])

    def corrected(self, corrections):
        """The same cofactors after the corrections (Z_θ, M^-1) (a sequential block's)."""
        return BandCofactors(self.terms, self.k, corrections)

    def _less(self, q, ci, cj):
        """q (s, a, b) less the corrections' Z_θ M^-1 Z_θ' at border columns ci (s, a), cj (s, b)."""
        for zt, m_inv in self.corrections:
            q = q - np.einsum("sar,rt,sbt->sab", zt[ci], m_inv, zt[cj])
        return q

    def _local(self, pos, local):
        return self.first + np.asarray(pos)[:, None] * self.shape[2] + local

    def point_blocks(self, points):
        c = self.terms.point_columns(points)
        return self._less(self.terms.point_blocks(points), c, c)

    def set_variances(self, sets, m):
        c = self.terms.set_columns(sets, m)[:, None]
        return self._less(self.terms.set_variances(sets, m)[:, None, None], c, c)[:, 0, 0]

    def pair_blocks(self, pos, la, lb):
        """(Q_aa, Q_bb, Q_ab), each (s, 3, 3), of point pairs of networks ``pos`` (s,) of the group
        with local first unknowns la, lb (s, 3) (NetworkBandTerms.pair_blocks)."""
        ca, cb = self._local(pos, la), self._local(pos, lb)
        ext = self.terms.ext
        qaa, qbb, qab = self.terms.pair_blocks(ext[ca], ext[cb])
        return self._less(qaa, ca, ca), self._less(qbb, cb, cb), self._less(qab, ca, cb)

    def left_product(self, pos, a):
        """a Q_c (rows, u) for rows ``a`` (rows, u; sparse) in the local numbering of network ``pos`` of
        the group: N^-1 [0; a'] by solves (SOLVE_CHUNK rows at a time), read at the network's
        columns; for the statistics of its observations (u x u is not formed)."""
        terms = self.terms
        u = self.shape[2]
        cols = self.first + pos * u + np.arange(u)
        ext = terms.ext[cols]
        n_ext = terms.layout.n_ext
        out = np.empty(a.shape)
        for c0 in range(0, a.shape[0], SOLVE_CHUNK):
            chunk = a[c0:c0 + SOLVE_CHUNK]
            rhs = np.zeros((n_ext, chunk.shape[0]))
            rhs[ext] = chunk.T.toarray()
            out[c0:c0 + chunk.shape[0]] = terms.solution.solve_t(rhs)[ext].T
        for zt, m_inv in self.corrections:
            z = zt[cols]
            out -= np.asarray(a @ z) @ m_inv @ z.T
        return out
