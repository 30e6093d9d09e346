"""The seven-parameter similarity between two Cartesian point sets: y = s R x + t.

:func:`fit_similarity` is the closed-form least-squares solution of Umeyama (1991), "Least-squares
estimation of transformation parameters between two point patterns", IEEE PAMI 13(4): 376-380,
eq. 40-42, with weights: with the weighted centroids mx, my, the cross-covariance
S = sum w (y - my)(x - mx)' / sum w and its SVD U D V', R = U diag(1, 1, det(UV')) V',
s = trace(D diag(1, 1, det(UV'))) / (sum w |x - mx|² / sum w), t = my - s R mx.

:func:`robust_similarity` repeats it without the pairs whose residual exceeds a threshold (given,
or 3 times the median residual's normal-consistent scale, 1.4826 MAD), until the set of pairs
kept stops changing: a few gross pairs (a mismatched name, a photo with a wrong GNSS fix) do not
pull the fit.
"""
from dataclasses import dataclass

import numpy as np


@dataclass
class Similarity:
    scale: float
    rotation: np.ndarray          # (3, 3)
    shift: np.ndarray             # (3,)
    residuals: np.ndarray = None  # (n, 3) y - (s R x + t) of every pair
    used: np.ndarray = None       # (n,) pairs the fit kept

    def apply(self, x):
        return self.scale * np.asarray(x, dtype=float) @ self.rotation.T + self.shift


def fit_similarity(x, y, weights=None):
    """:class:`Similarity` of y = s R x + t in least squares (module docstring); x, y (n, 3),
    n >= 3 points not on one line."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    w = np.ones(len(x)) if weights is None else np.asarray(weights, dtype=float)
    if len(x) < 3 or np.count_nonzero(w > 0) < 3:
        raise ValueError("a similarity needs at least three points")
    w = w / w.sum()
    mx, my = w @ x, w @ y
    dx, dy = x - mx, y - my
    cov = (dy * w[:, None]).T @ dx
    u, d, vt = np.linalg.svd(cov)
    if d[1] <= 1e-12 * max(d[0], 1e-300):
        raise ValueError("the points lie on one line: the rotation about it is not determined")
    sign = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt)) or 1.0])
    rot = u @ sign @ vt
    var = float(w @ np.sum(dx ** 2, axis=1))
    scale = float(np.trace(np.diag(d) @ sign)) / var
    shift = my - scale * rot @ mx
    out = Similarity(scale, rot, shift)
    out.residuals = y - out.apply(x)
    out.used = w > 0
    return out


def robust_similarity(x, y, threshold=None, iterations=20):
    """:class:`Similarity` fitted to the pairs within ``threshold`` (m) of the fit, or within
    3 x 1.4826 x the median residual when none is given (module docstring); ``residuals`` of
    every pair, ``used`` the pairs kept."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    used = np.ones(len(x), dtype=bool)
    for _ in range(iterations):
        fit = fit_similarity(x[used], y[used])
        fit.residuals = y - fit.apply(x)
        r = np.linalg.norm(fit.residuals, axis=1)
        limit = threshold if threshold is not None else 3.0 * 1.4826 * float(np.median(r[used]))
        keep = r <= max(limit, 1e-9 * max(1.0, float(np.abs(y).max())))
        if keep.sum() < 3:
            break
        if np.array_equal(keep, used):
            break
        used = keep
    fit.used = used
    return fit


@dataclass
class Similarity2D:
    """y = a x + b in the plane, with x, y as complex numbers E + iN: a = scale * exp(-i rotation)."""
    a: complex
    b: complex
    residuals: np.ndarray = None  # (n,) |y - (a x + b)| of every pair

    def apply(self, x):
        z = self.a * (x[:, 0] + 1j * x[:, 1]) + self.b
        return np.stack([z.real, z.imag], axis=1)


def fit_similarity_2d(x, y):
    """:class:`Similarity2D` of y = a x + b in least squares, x, y (n, 2) east, north, n >= 2
    distinct points: with the centroids mx, my of the complex coordinates,
    a = sum conj(x - mx) (y - my) / sum |x - mx|², b = my - a mx (the 2D Helmert transformation;
    a proper similarity, never a reflection)."""
    zx = np.asarray(x, dtype=float) @ np.array([1.0, 1j])
    zy = np.asarray(y, dtype=float) @ np.array([1.0, 1j])
    mx, my = zx.mean(), zy.mean()
    var = float(np.sum(np.abs(zx - mx) ** 2))
    if len(zx) < 2 or var <= 1e-24 * max(1.0, float(np.abs(zx).max()) ** 2):
        raise ValueError("a plane similarity needs two distinct points")
    a = complex(np.sum(np.conj(zx - mx) * (zy - my)) / var)
    out = Similarity2D(a, complex(my - a * mx))
    out.residuals = np.abs(zy - (a * zx + out.b))
    return out
