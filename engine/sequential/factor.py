"""The reduced camera system S as it is updated: the base Cholesky factor and the chain of
corrections made since it was factored.

A change D of S on some photos, D = F L F' (eigen-decomposition, rank q) and U = E F (E puts
those photos' rows in place), is applied by Sherman-Morrison-Woodbury:
    S+^-1 = S^-1 - K M^-1 K',   K = S^-1 U,   M = L^-1 + U' K.
Adding observations has L > 0, removing them L < 0. S+ is positive definite iff M has as many
negative eigenvalues as L (Haynsworth inertia additivity): that is how a removal that would
leave photos undetermined is recognized. Photos that join are appended as a border with a
placeholder block C that their first correction removes again. S^-1 is never formed.
"""
from dataclasses import dataclass

import numpy as np

from ..errors import UndeterminedError

EIG_TOL = 1e-10           # eigenvalues of D below this (relative) are rounding


@dataclass(frozen=True)
class Change:
    """The change of one point's or network's contribution to the reduced system, on the
    photos it touches: D (6k, 6k) and the change of the right-hand side dr (k, 6)."""
    photos: np.ndarray
    D: np.ndarray
    dr: np.ndarray


@dataclass(frozen=True)
class WoodburyCorrection:
    """One correction S -> S + U diag(lam) U' (rows of U in ordering positions)."""
    K: np.ndarray             # S^-1 U before the correction
    m_inv: np.ndarray         # M^-1 (q, q)
    U: np.ndarray
    lam: np.ndarray
    changes: tuple = ()       # the Change blocks U diag(lam) U' stands for (to refactorize from)

    def eigen(self):
        """(lam_m, F) with M^-1 = F diag(lam_m) F': the downdates of cofactors use K F."""
        return np.linalg.eigh(0.5 * (self.m_inv + self.m_inv.T))


@dataclass(frozen=True)
class Border:
    """Photos appended to the ordering with the placeholder block C (block diagonal)."""
    c: np.ndarray
    c_inv: np.ndarray


class UpdatedFactor:
    """S of the current observations: ``factor`` (a Cholesky factor of the base system of
    ``size`` rows) and the corrections since, in the order they came."""

    def __init__(self, factor, size):
        self.base = factor
        self.size = size
        self.chain = []
        self.rank = 0

    def copy(self):
        new = UpdatedFactor(self.base, self.size)
        new.chain, new.rank = list(self.chain), self.rank
        return new

    def solve(self, b):
        """S^-1 b for ordered b (rows,) or (rows, q): the base factor, then every correction:
        x -= K M^-1 K' b; a border x = [x; C^-1 b_new]."""
        x = self.base.solve(b[:self.size])
        for layer in self.chain:
            if isinstance(layer, WoodburyCorrection):
                x = x - layer.K @ (layer.m_inv @ (layer.K.T @ b[:len(layer.K)]))
            else:
                x = np.concatenate([x, layer.c_inv @ b[len(x):len(x) + len(layer.c_inv)]])
        return x

    def multiply(self, x):
        """S x: the base factor's matrix, plus U L U' x of every correction, plus the
        placeholder blocks of the borders."""
        y = self.base.multiply(x[:self.size])
        for layer in self.chain:
            if isinstance(layer, WoodburyCorrection):
                lam = layer.lam.reshape((-1,) + (1,) * (np.ndim(x) - 1))     # x (n,) or (n, q)
                y = y + layer.U @ (lam * (layer.U.T @ x[:len(layer.U)]))
            else:
                y = np.concatenate([y, layer.c @ x[len(y):len(y) + len(layer.c)]])
        return y

    def add_border(self, c_block, t):
        """``t`` photos appended, each with the placeholder block ``c_block`` (6, 6)."""
        self.chain.append(Border(np.kron(np.eye(t), c_block), np.kron(np.eye(t), np.linalg.inv(c_block))))

    def correct(self, U, lam, changes=(), K=None):
        """Apply S -> S + U diag(lam) U' (the blocks of ``changes``; ``K`` = S^-1 U when the
        caller solved it already); the :class:`WoodburyCorrection`, or UndeterminedError (nothing
        changed) when S+ would not be positive definite."""
        K = self.solve(U) if K is None else K
        # M = L^-1 + U'K in the congruent, well-scaled form Ms = |L|^1/2 M |L|^1/2 =
        # sign(L) + |L|^1/2 U'K |L|^1/2 (same inertia; eigenvalues of order 1 whatever the
        # spread of L)
        sq = np.sqrt(np.abs(lam))
        Ms = np.diag(np.sign(lam)) + sq[:, None] * (U.T @ K) * sq[None, :]
        Ms = 0.5 * (Ms + Ms.T)
        mev = np.linalg.eigvalsh(Ms)
        if np.count_nonzero(mev < 0) != np.count_nonzero(lam < 0) or np.abs(mev).min() < 1e-9:
            raise UndeterminedError(
                "switching these observations off would leave the block undetermined (photos "
                "without enough rays, or the datum lost); the update was not applied")
        correction = WoodburyCorrection(K, sq[:, None] * np.linalg.inv(Ms) * sq[None, :], U, lam, tuple(changes))
        self.chain.append(correction)
        self.rank += len(lam)
        return correction


def low_rank_factors(D):
    """(U, lam) with U diag(lam) U' = D (symmetric) to rounding: the eigenvectors of the
    Jacobi-scaled D / (s s'), s_i = |D_ii|^1/2, whose eigenvalues carry more than rounding,
    scaled back (U = diag(s) F). The scaling matters: a photo's six unknowns mix metres and
    radians, and an eigenvalue small against the largest unscaled one may still be the whole
    change of an angle."""
    s = np.sqrt(np.abs(np.diag(D)))
    s = np.where(s > 0, s, 1.0)
    lam, F = np.linalg.eigh(0.5 * (D + D.T) / np.outer(s, s))
    keep = np.abs(lam) > EIG_TOL * max(np.abs(lam).max(initial=0.0), 1e-300)
    return s[:, None] * F[:, keep], lam[keep]


def correction_columns(changes, n, structure):
    """(U ordered (6n', q), lam (q,), dr (n, 6)) of a list of :class:`Change`: the eigenvectors
    of every D that carry more than rounding, put in place, and the summed right-hand sides."""
    cols, lams = [], []
    dr = np.zeros((n, 6))
    for change in changes:
        k = len(change.photos)
        np.add.at(dr, change.photos, change.dr)
        F, lam = low_rank_factors(change.D)
        if not len(lam):
            continue
        full = np.zeros((n, 6, len(lam)))
        full[change.photos] = F.reshape(k, 6, -1)
        cols.append(structure.to_ordered(full))
        lams.append(lam)
    if not cols:
        return None, None, dr
    return np.concatenate(cols, axis=1), np.concatenate(lams), dr
