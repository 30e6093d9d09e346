"""Rotation matrices of the omega-phi-kappa photogrammetric convention (Wolf/Dewitt).

M = R_kappa R_phi R_omega rotates object-space vectors into the image system; omega is about
X, phi about Y, kappa about Z. All functions are vectorized over a leading axis.
"""
import numpy as np


def _axis_rotations(angles):
    """R_omega, R_phi, R_kappa and their derivatives for angles (n, 3) = (omega, phi, kappa).

    Implements Wolf, Dewitt & Wilkinson, Elements of Photogrammetry, eq. C-33:
    R_omega = [[1,0,0],[0,cw,sw],[0,-sw,cw]], R_phi = [[cp,0,-sp],[0,1,0],[sp,0,cp]],
    R_kappa = [[ck,sk,0],[-sk,ck,0],[0,0,1]].
    """
    angles = np.asarray(angles, dtype=float)
    n = angles.shape[0]
    c = np.cos(angles)
    s = np.sin(angles)
    zero = np.zeros(n)
    one = np.ones(n)

    def stack(rows):
        return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)

    cw, cp, ck = c.T
    sw, sp, sk = s.T
    r_w = stack([[one, zero, zero], [zero, cw, sw], [zero, -sw, cw]])
    r_p = stack([[cp, zero, -sp], [zero, one, zero], [sp, zero, cp]])
    r_k = stack([[ck, sk, zero], [-sk, ck, zero], [zero, zero, one]])
    d_w = stack([[zero, zero, zero], [zero, -sw, cw], [zero, -cw, -sw]])
    d_p = stack([[-sp, zero, -cp], [zero, zero, zero], [cp, zero, -sp]])
    d_k = stack([[-sk, ck, zero], [-ck, -sk, zero], [zero, zero, zero]])
    return (r_w, r_p, r_k), (d_w, d_p, d_k)


def rotation_matrix(angles):
    """M = R_kappa R_phi R_omega for angles (n, 3) in radians; returns (n, 3, 3)."""
    (r_w, r_p, r_k), _ = _axis_rotations(angles)
    return r_k @ r_p @ r_w


def rotation_and_derivatives(angles):
    """M and (dM/domega, dM/dphi, dM/dkappa), each (n, 3, 3), by the product rule on M."""
    (r_w, r_p, r_k), (d_w, d_p, d_k) = _axis_rotations(angles)
    m = r_k @ r_p @ r_w
    return m, (r_k @ r_p @ d_w, r_k @ d_p @ r_w, d_k @ r_p @ r_w)


def angle_rates(angles):
    """T (n, 3, 3): the small rotation about the image axes that changes of (omega, phi, kappa)
    give, dM = -[T da]x M (from dM/da M' = -[t_a]x, column a of T = t_a, the axial vector of
    -dM/da M' : (S32, S13, S21) of S = -dM/da M')."""
    m, dm = rotation_and_derivatives(angles)
    t = np.empty((len(m), 3, 3))
    for a in range(3):
        s = -np.matmul(dm[a], np.swapaxes(m, 1, 2))
        t[:, :, a] = np.stack([s[:, 2, 1], s[:, 0, 2], s[:, 1, 0]], axis=-1)
    return t


def small_rotation(b):
    """exp([b]x) (n, 3, 3) of rotation vectors b (n, 3) (Rodrigues' formula)."""
    b = np.atleast_2d(np.asarray(b, dtype=float))
    theta = np.linalg.norm(b, axis=1)
    k = np.zeros((len(b), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -b[:, 2], b[:, 1], -b[:, 0]
    k = k - np.swapaxes(k, 1, 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(theta > 0, np.sin(theta) / theta, 1.0)
        c = np.where(theta > 0, (1 - np.cos(theta)) / theta ** 2, 0.5)
    return np.eye(3) + s[:, None, None] * k + c[:, None, None] * np.matmul(k, k)


def angles_from_matrix(m):
    """Inverse of :func:`rotation_matrix`: (omega, phi, kappa) from M (n, 3, 3).

    From M = R_kappa R_phi R_omega: m31 = sin(phi), m32 = -sin(omega) cos(phi),
    m33 = cos(omega) cos(phi), m21 = -sin(kappa) cos(phi), m11 = cos(kappa) cos(phi)
    (Wolf eq. C-33 with 1-based indices). Valid for |phi| < 90 degrees.
    """
    m = np.asarray(m, dtype=float)
    phi = np.arcsin(np.clip(m[:, 2, 0], -1.0, 1.0))
    omega = np.arctan2(-m[:, 2, 1], m[:, 2, 2])
    kappa = np.arctan2(-m[:, 1, 0], m[:, 0, 0])
    return np.stack([omega, phi, kappa], axis=-1)
