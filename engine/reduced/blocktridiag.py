"""Symmetric positive definite matrices stored as dense blocks on a block tridiagonal band.

The reduced camera system of a photogrammetric block, suitably ordered, is banded; cutting it
into diagonal blocks at least as wide as the band where they stand makes it block
tridiagonal. Its Cholesky factor keeps that structure, and so do the entries of the inverse
that the marginal covariances need (the Takahashi recurrence). Every step is a dense BLAS-3
operation on blocks, so the cost is O(n b^2) with n unknowns and bandwidth b.
"""
import numpy as np
from scipy.linalg import LinAlgError, cholesky, solve_triangular


class BlockTridiagonal:
    """Diagonal blocks (m_i x m_i, lower triangle used) and subdiagonal blocks (m_{i+1} x m_i)
    of sizes ``sizes`` (one per diagonal block; they may differ, so that the blocks follow a
    band that is wider in some places than in others), in one buffer so that entries can be
    scattered with precomputed flat indices."""

    def __init__(self, sizes):
        self.sizes = sizes = np.asarray(sizes, dtype=np.int64)
        self.nb = len(sizes)
        self.n = int(sizes.sum())
        self.diag_offset, self.sub_offset = block_offsets(sizes)
        self.data = np.zeros(int(self.sub_offset[-1]))
        self.diag = _Blocks([self.data[a:b].reshape(m, m) for a, b, m in
                             zip(self.diag_offset[:-1], self.diag_offset[1:], sizes)])
        self.sub = _Blocks([self.data[a:b].reshape(r, c) for a, b, r, c in
                            zip(self.sub_offset[:-1], self.sub_offset[1:], sizes[1:], sizes[:-1])])

    def flat_index(self, i, j):
        """Flat indices into ``data`` of the entries (i, j) (element rows and columns, equal
        shapes) of the lower block triangle: i's block the same as j's (a diagonal block's
        row-major entry) or the next (the subdiagonal block's). ValueError for a pair outside
        the band."""
        if not hasattr(self, "_start"):
            self._start = np.r_[0, np.cumsum(self.sizes)].astype(np.int64)
            self._block_of = np.repeat(np.arange(self.nb), self.sizes)
        bi, bj = self._block_of[i], self._block_of[j]
        if np.any((bi != bj) & (bi != bj + 1)):
            raise ValueError("an entry outside the block tridiagonal band (or above it)")
        base = np.where(bi == bj, self.diag_offset[bi], self.sub_offset[np.minimum(bj, self.nb - 1)])
        return base + (i - self._start[bi]) * self.sizes[bj] + (j - self._start[bj])

    def copy(self):
        out = BlockTridiagonal(self.sizes)
        out.data[:] = self.data
        return out

    @classmethod
    def uniform(cls, nb, m):
        return cls(np.full(nb, m))

    def cholesky(self):
        """Block Cholesky factor L (S = L L^T): L_ii = chol(D_i - L_{i,i-1} L_{i,i-1}^T),
        L_{i+1,i} = E_i L_ii^-T. Raises :class:`SingularBlockError` naming the failing block."""
        diag, sub = [], []
        carry = None
        for i in range(self.nb):
            d = self.diag[i] if carry is None else self.diag[i] - carry
            try:
                li = cholesky(d, lower=True, check_finite=False)
            except LinAlgError as exc:
                raise SingularBlockError(i, _failing_column(d)) from exc
            if not np.all(np.isfinite(li)):
                raise SingularBlockError(i, None)
            diag.append(li)
            if i < self.nb - 1:
                sub.append(solve_triangular(li, self.sub[i].T, lower=True, check_finite=False).T)
                carry = sub[i] @ sub[i].T
        return BlockCholesky(diag, sub)


def block_offsets(sizes):
    """Where the diagonal blocks (m_i x m_i) and the subdiagonal blocks (m_{i+1} x m_i) of a
    BlockTridiagonal with block sizes ``sizes`` start in its buffer: (nb + 1,) and (nb,)."""
    sizes = np.asarray(sizes, dtype=np.int64)
    diag = np.r_[0, np.cumsum(sizes ** 2)].astype(np.int64)
    sub = diag[-1] + np.r_[0, np.cumsum(sizes[1:] * sizes[:-1])].astype(np.int64)
    return diag, sub


class _Blocks:
    """The block views of a BlockTridiagonal: ``blocks[i] = a`` writes into the buffer."""

    def __init__(self, views):
        self._views = views

    def __getitem__(self, i):
        return self._views[i]

    def __setitem__(self, i, value):
        self._views[i][...] = value

    def __len__(self):
        return len(self._views)


class SingularBlockError(Exception):
    def __init__(self, block, column):
        self.block, self.column = block, column
        super().__init__(f"matrix not positive definite in diagonal block {block}")


def _failing_column(d):
    """First column at which an LDL^T pivot is not positive (for the error message)."""
    try:
        from scipy.linalg import ldl
        _, dd, _ = ldl(d, lower=True)
        bad = np.nonzero(np.diag(dd) <= 1e-12 * max(np.abs(np.diag(d)).max(), 1.0))[0]
        return int(bad[0]) if len(bad) else None
    except Exception:  # the message is best effort only
        return None


class BlockCholesky:
    """The factor L of a :class:`BlockTridiagonal` (lists of its diagonal and subdiagonal
    blocks), with solves and the selected inverse."""

    def __init__(self, diag, sub):
        self.diag, self.sub = diag, sub
        self.nb = len(diag)
        self.sizes = np.array([d.shape[0] for d in diag], dtype=np.int64)
        self.bounds = np.r_[0, np.cumsum(self.sizes)].astype(np.int64)

    def solve(self, rhs):
        """x with L L^T x = rhs; rhs (n,) or (n, q) for several right-hand sides."""
        b = np.asarray(rhs, dtype=float).reshape(self.bounds[-1], -1)
        blocks = [b[self.bounds[i]:self.bounds[i + 1]] for i in range(self.nb)]
        y = []
        for i in range(self.nb):
            r = blocks[i] if i == 0 else blocks[i] - self.sub[i - 1] @ y[i - 1]
            y.append(solve_triangular(self.diag[i], r, lower=True, check_finite=False))
        return self.backward(np.concatenate(y)).reshape(np.shape(rhs))

    def forward(self, rhs, gram=False, overwrite=False):
        """y = L^-1 rhs (n, q), and with ``gram`` also y' y (q, q). A column is zero above its
        first nonzero block and stays so in y: the columns are taken in the order of that block,
        block i solves only those that have begun, and the Gram product of each group of
        columns starts at its first row (for right-hand sides that start at different blocks,
        as the couplings of points seen by a few photos: about half the solve's work of all
        columns everywhere, a third of the Gram product's). Columns already in that order and
        ``overwrite``: y takes rhs's place (no copy of the n x q block)."""
        b = np.asarray(rhs, dtype=float)
        nz = np.zeros((self.nb, b.shape[1]), dtype=bool)
        for i in range(self.nb):
            nz[i] = np.any(b[self.bounds[i]:self.bounds[i + 1]] != 0.0, axis=0)
        first = np.where(nz.any(axis=0), np.argmax(nz, axis=0), self.nb)
        order = np.argsort(first, kind="stable")
        first = first[order]
        begun = np.searchsorted(first, np.arange(self.nb), side="right")     # columns begun by block i
        in_order = bool(np.all(order == np.arange(len(order))))
        if in_order:
            bp = b if overwrite and b.flags.writeable and b.dtype == float else b.copy()
        else:
            bp = b[:, order]                      # in that order: every block takes a leading slice
        # solved in place: block i's rows are read before they are solved, and a column's rows
        # above its first block (and in blocks before any column begins) are zero already
        y = bp
        done = 0
        for i in range(self.nb):
            c = int(begun[i])
            if c == 0:
                continue
            rows = slice(self.bounds[i], self.bounds[i + 1])
            r = bp[rows, :c]
            if done:
                r[:, :done] -= self.sub[i - 1] @ y[self.bounds[i - 1]:self.bounds[i], :done]
            y[rows, :c] = solve_triangular(self.diag[i], r, lower=True, check_finite=False)
            done = c
        if in_order:
            out = y
        else:
            out = np.empty_like(y)
            out[:, order] = y
        if not gram:
            return out
        q = y.shape[1]
        yy = np.zeros((q, q))
        edges = np.unique(np.r_[np.linspace(0, q, 9).astype(int), q])
        for a0, a1 in zip(edges[:-1], edges[1:]):    # groups of columns; rows above their first are zero
            r0 = self.bounds[first[a0]]
            yy[a0:a1, a0:] = y[r0:, a0:a1].T @ y[r0:, a0:]
            yy[a1:, a0:a1] = yy[a0:a1, a1:].T
        if in_order:
            return out, yy
        gram_out = np.empty_like(yy)
        gram_out[np.ix_(order, order)] = yy
        return out, gram_out

    def backward(self, y):
        """x = L^-T y (n, q): the second half of :meth:`solve`."""
        y = np.asarray(y, dtype=float)
        x = [None] * self.nb
        for i in range(self.nb - 1, -1, -1):
            yi = y[self.bounds[i]:self.bounds[i + 1]]
            r = yi if i == self.nb - 1 else yi - self.sub[i].T @ x[i + 1]
            x[i] = solve_triangular(self.diag[i], r, lower=True, trans="T", check_finite=False)
        return np.concatenate(x)

    def multiply(self, x):
        """S x = L (L^T x) for x (n,) or (n, q): the factored matrix times x (for checking a
        solution against it)."""
        b = np.asarray(x, dtype=float).reshape(self.bounds[-1], -1)
        xs = [b[self.bounds[i]:self.bounds[i + 1]] for i in range(self.nb)]
        # y = L^T x: y_i = L_ii^T x_i + L_{i+1,i}^T x_{i+1}
        y = [self.diag[i].T @ xs[i] + (self.sub[i].T @ xs[i + 1] if i < self.nb - 1 else 0.0)
             for i in range(self.nb)]
        # L y: (L y)_i = L_ii y_i + L_{i,i-1} y_{i-1}
        out = [self.diag[i] @ y[i] + (self.sub[i - 1] @ y[i - 1] if i > 0 else 0.0)
               for i in range(self.nb)]
        return np.concatenate(out).reshape(np.shape(x))

    def selected_inverse(self):
        """Blocks of S^-1 on the block tridiagonal band (Takahashi, Fagan & Chen 1973):
        Z_{i+1,i} = -Z_{i+1,i+1} L_{i+1,i} L_ii^-1,
        Z_ii = L_ii^-T L_ii^-1 - Z_{i+1,i}^T L_{i+1,i} L_ii^-1, from the last block upward."""
        z = BlockTridiagonal(self.sizes)
        for i in range(self.nb - 1, -1, -1):
            linv = solve_triangular(self.diag[i], np.eye(self.sizes[i]), lower=True, check_finite=False)
            zii = linv.T @ linv
            if i < self.nb - 1:
                g = self.sub[i] @ linv                     # L_{i+1,i} L_ii^-1
                z.sub[i] = -z.diag[i + 1] @ g
                zii -= z.sub[i].T @ g
            z.diag[i] = 0.5 * (zii + zii.T)
        return z
