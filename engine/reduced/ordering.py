"""The photo ordering of the reduced camera system and its partition into diagonal blocks of
the cheapest block tridiagonal form (a cost model of the factorization in flops)."""
import numpy as np

NODE = 6               # unknowns per photo

# Cost model of the block tridiagonal factorization and selected inverse in flops, per block of
# m unknowns after one of m_prev: Cholesky m^3/3, the subdiagonal solve m m_prev^2 and its
# product m^2 m_prev, about as much again for the selected inverse; plus the per-block overhead
# of the LAPACK calls (about 60 microseconds, some 6e5 flops here).
BLOCK_OVERHEAD = 6e5


def _block_cost(m, m_prev):
    return 2.0 * (m ** 3 / 3.0 + m * m_prev ** 2 + m ** 2 * m_prev) + BLOCK_OVERHEAD


def partition_blocks(reach_to, max_sizes=32):
    """Diagonal blocks of the cheapest block tridiagonal form of a matrix whose row i (ordering
    position of a photo) couples down to column reach_to[i]: the rows of block k+1 may only
    reach into blocks k and k+1. Dynamic programming over (end of a block, its size), sizes
    up to the band (at most ``max_sizes`` distinct ones, so that the cost stays
    O(n max_sizes^2)); the last block takes whatever size remains. Returns (bounds (nb+1,) in
    photo positions, cost in flops)."""
    n = len(reach_to)
    reach_to = np.asarray(reach_to, dtype=np.int64)
    band = int((np.arange(n) - reach_to).max(initial=0)) + 1
    if n <= band:
        return np.array([0, n], dtype=np.int64), float(_block_cost(NODE * n, 0.0))
    sizes = np.unique(np.linspace(1, band, min(band, max_sizes)).round().astype(np.int64))
    w = sizes.astype(float) * NODE
    cost = _block_cost(w[:, None], w[None, :])        # (new size, previous size)
    f = np.full((n + 1, len(sizes)), np.inf)   # f[e, j]: cheapest partition of [0, e) whose
    back = np.full((n + 1, len(sizes)), -1)    # last block has size sizes[j]
    first = sizes < n
    f[sizes[first], np.flatnonzero(first)] = _block_cost(w[first], 0.0)
    tail = (np.inf, None)
    for e in range(1, n):
        fe = f[e]
        if not np.isfinite(fe).any():
            continue
        window = np.minimum.accumulate(reach_to[e:e + band])   # min reach of rows e .. e+s-1
        # the last block: [e, n), if it is not wider than the band
        if n - e <= band:
            allowed = sizes >= e - window[n - e - 1]
            c = np.where(allowed, fe + _block_cost(NODE * (n - e), w), np.inf)
            j = int(c.argmin())
            if c[j] < tail[0]:
                tail = (float(c[j]), (e, j))
        j_new = np.flatnonzero(sizes < n - e)
        if not len(j_new):
            continue
        lowest = window[sizes[j_new] - 1]
        # the previous block [e - s_prev, e) must contain that reach: s_prev >= e - lowest
        allowed = sizes[None, :] >= (e - lowest)[:, None]
        total = np.where(allowed, fe[None, :] + cost[j_new], np.inf)
        best = total.argmin(axis=1)
        val = total[np.arange(len(j_new)), best]
        ends = e + sizes[j_new]
        better = val < f[ends, j_new]
        f[ends[better], j_new[better]] = val[better]
        back[ends[better], j_new[better]] = best[better]
    total_cost, (e, j) = tail
    bounds = [n]
    while j >= 0:
        bounds.append(e)
        e, j = e - sizes[j], back[e, j]
    bounds.append(0)
    return np.array(bounds[::-1], dtype=np.int64), total_cost


def axis_orders(centres):
    """Photo orders along the principal axes of the projection centres (both directions of
    sorting: major axis first, then minor axis first)."""
    xy = centres[:, :2] - centres[:, :2].mean(axis=0)
    _, _, vt = np.linalg.svd(xy, full_matrices=False)
    major, minor = xy @ vt[0], xy @ vt[1]
    # quantize the secondary key so that photos of one strip line up
    spread = max(np.ptp(major), np.ptp(minor), 1e-9)
    q = spread / max(np.sqrt(len(centres)), 1.0) / 4.0
    return [np.lexsort((minor, np.round(major / q))), np.lexsort((major, np.round(minor / q)))]
