"""Symmetric positive definite matrices stored as dense blocks on a block tridiagonal band.

The reduced camera system of a photogrammetric block, ordered by reverse Cuthill-McKee, is
banded; cutting it into diagonal blocks at least as wide as the band makes it block
tridiagonal. Its Cholesky factor keeps that structure, and so do the entries of the inverse
that the marginal covariances need (the Takahashi recurrence). Every step is a dense BLAS-3
operation on blocks, so the cost is O(n b^2) with n unknowns and bandwidth b.
"""
import numpy as np
from scipy.linalg import LinAlgError, cholesky, solve_triangular


class BlockTridiagonal:
    """nb diagonal blocks (m x m, lower triangle used) and nb-1 subdiagonal blocks, in one buffer
    so that entries can be scattered with precomputed flat indices."""

    def __init__(self, nb, m):
        self.nb, self.m = nb, m
        self.data = np.zeros(nb * m * m + max(nb - 1, 0) * m * m)
        self.diag = self.data[: nb * m * m].reshape(nb, m, m)
        self.sub = self.data[nb * m * m:].reshape(max(nb - 1, 0), m, m)

    def cholesky(self):
        """Block Cholesky factor L (S = L L^T): L_ii = chol(D_i - L_{i,i-1} L_{i,i-1}^T),
        L_{i+1,i} = E_i L_ii^-T. Raises :class:`SingularBlockError` naming the failing block."""
        diag = np.empty_like(self.diag)
        sub = np.empty_like(self.sub)
        carry = None
        for i in range(self.nb):
            d = self.diag[i] if carry is None else self.diag[i] - carry
            try:
                diag[i] = cholesky(d, lower=True, check_finite=False)
            except LinAlgError as exc:
                raise SingularBlockError(i, _failing_column(d)) from exc
            if not np.all(np.isfinite(diag[i])):
                raise SingularBlockError(i, None)
            if i < self.nb - 1:
                sub[i] = solve_triangular(diag[i], self.sub[i].T, lower=True,
                                          check_finite=False).T
                carry = sub[i] @ sub[i].T
        return BlockCholesky(diag, sub)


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
    """The factor L of a :class:`BlockTridiagonal`, with solves and the selected inverse."""

    def __init__(self, diag, sub):
        self.diag, self.sub = diag, sub
        self.nb, self.m = diag.shape[0], diag.shape[1]

    def solve(self, rhs):
        """x with L L^T x = rhs; rhs (nb*m,) or (nb*m, q) for several right-hand sides."""
        b = np.asarray(rhs, dtype=float).reshape(self.nb, self.m, -1)
        y = np.empty_like(b)
        for i in range(self.nb):
            r = b[i] if i == 0 else b[i] - self.sub[i - 1] @ y[i - 1]
            y[i] = solve_triangular(self.diag[i], r, lower=True, check_finite=False)
        x = np.empty_like(b)
        for i in range(self.nb - 1, -1, -1):
            r = y[i] if i == self.nb - 1 else y[i] - self.sub[i].T @ x[i + 1]
            x[i] = solve_triangular(self.diag[i], r, lower=True, trans="T", check_finite=False)
        return x.reshape(np.shape(rhs))

    def selected_inverse(self):
        """Blocks of S^-1 on the block tridiagonal band (Takahashi, Fagan & Chen 1973):
        Z_{i+1,i} = -Z_{i+1,i+1} L_{i+1,i} L_ii^-1,
        Z_ii = L_ii^-T L_ii^-1 - Z_{i+1,i}^T L_{i+1,i} L_ii^-1, from the last block upward."""
        z = BlockTridiagonal(self.nb, self.m)
        eye = np.eye(self.m)
        for i in range(self.nb - 1, -1, -1):
            linv = solve_triangular(self.diag[i], eye, lower=True, check_finite=False)
            zii = linv.T @ linv
            if i < self.nb - 1:
                g = self.sub[i] @ linv                     # L_{i+1,i} L_ii^-1
                z.sub[i] = -z.diag[i + 1] @ g
                zii -= z.sub[i].T @ g
            z.diag[i] = 0.5 * (zii + zii.T)
        return z
