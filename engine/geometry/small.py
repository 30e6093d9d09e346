"""Closed-form operations on batches of 3x3 matrices (faster than LAPACK calls per matrix)."""
import numpy as np


def inverse3(a):
    """Inverses of (m, 3, 3) matrices by the adjugate: A^-1 = adj(A) / det(A)."""
    a00, a01, a02 = a[:, 0, 0], a[:, 0, 1], a[:, 0, 2]
    a10, a11, a12 = a[:, 1, 0], a[:, 1, 1], a[:, 1, 2]
    a20, a21, a22 = a[:, 2, 0], a[:, 2, 1], a[:, 2, 2]
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    inv = np.empty_like(a)
    inv[:, 0, 0] = c00
    inv[:, 1, 0] = c01
    inv[:, 2, 0] = c02
    inv[:, 0, 1] = a02 * a21 - a01 * a22
    inv[:, 1, 1] = a00 * a22 - a02 * a20
    inv[:, 2, 1] = a01 * a20 - a00 * a21
    inv[:, 0, 2] = a01 * a12 - a02 * a11
    inv[:, 1, 2] = a02 * a10 - a00 * a12
    inv[:, 2, 2] = a00 * a11 - a01 * a10
    with np.errstate(divide="ignore", invalid="ignore"):
        inv /= det[:, None, None]
    return inv, det


def cholesky3(a):
    """Lower Cholesky factors of symmetric positive definite (m, 3, 3) matrices, closed form:
    l00 = sqrt(a00), l10 = a10/l00, l20 = a20/l00, l11 = sqrt(a11 - l10^2),
    l21 = (a21 - l20 l10)/l11, l22 = sqrt(a22 - l20^2 - l21^2). NaN where not positive."""
    with np.errstate(invalid="ignore", divide="ignore"):
        l00 = np.sqrt(a[:, 0, 0])
        l10 = a[:, 1, 0] / l00
        l20 = a[:, 2, 0] / l00
        l11 = np.sqrt(a[:, 1, 1] - l10 ** 2)
        l21 = (a[:, 2, 1] - l20 * l10) / l11
        l22 = np.sqrt(a[:, 2, 2] - l20 ** 2 - l21 ** 2)
    out = np.zeros_like(a)
    out[:, 0, 0], out[:, 1, 0], out[:, 2, 0] = l00, l10, l20
    out[:, 1, 1], out[:, 2, 1], out[:, 2, 2] = l11, l21, l22
    return out


def symmetric_eigenvalues3(a):
    """(smallest, largest) eigenvalues of symmetric (m, 3, 3) matrices, closed form (Smith,
    Eigenvalues of a symmetric 3x3 matrix, Comm. ACM 4(4), 1961): with q = tr(A)/3,
    p = sqrt(tr((A - qI)^2)/6), B = (A - qI)/p and phi = arccos(det(B)/2)/3, the eigenvalues are
    q + 2p cos(phi + 2 pi k/3), k = 0 (largest), 1 (smallest), 2. Their absolute error is about
    the rounding of the largest (a relative 1e-16 of it), enough to test a condition number."""
    a00, a11, a22 = a[:, 0, 0], a[:, 1, 1], a[:, 2, 2]
    a01, a02, a12 = a[:, 0, 1], a[:, 0, 2], a[:, 1, 2]
    q = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p = np.sqrt((b00 ** 2 + b11 ** 2 + b22 ** 2 + 2.0 * (a01 ** 2 + a02 ** 2 + a12 ** 2)) / 6.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        det_b = (b00 * (b11 * b22 - a12 ** 2) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02))
        r = np.where(p > 0, det_b / (2.0 * p ** 3), 0.0)
    phi = np.arccos(np.clip(r, -1.0, 1.0)) / 3.0
    largest = q + 2.0 * p * np.cos(phi)
    smallest = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    return smallest, largest
