"""Rotation matrices of the omega-phi-kappa photogrammetric convention (Wolf/Dewitt).

M = R_kappa R_phi R_omega rotates object-space vectors into the image system; omega is about
X, phi about Y, kappa about Z. Also the conversions of the computer-vision poses other tools
write (quaternions, axis-angle vectors, world-to-camera poses), once for every importer and
export. All functions are vectorized over a leading axis.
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
    return rotation_and_rates(angles)[1]


def rotation_and_rates(angles):
    """(M (n, 3, 3), T (n, 3, 3) of :func:`angle_rates`) from one evaluation of M and its
    derivatives."""
    m, dm = rotation_and_derivatives(angles)
    t = np.empty((len(m), 3, 3))
    for a in range(3):
        s = -np.matmul(dm[a], np.swapaxes(m, 1, 2))
        t[:, :, a] = np.stack([s[:, 2, 1], s[:, 0, 2], s[:, 1, 0]], axis=-1)
    return m, t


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


# The computer-vision camera (x right, y down, looking along +z; COLMAP, OpenSfM, Metashape) and
# the photogrammetric one (x right, y up, looking along -z) differ by this axis flip, its own inverse.
CV_TO_PHOTO = np.diag([1.0, -1.0, -1.0])


def quaternion_matrix(q):
    """R (n, 3, 3) of quaternions q (n, 4) = (w, x, y, z), normalized, Hamilton convention (COLMAP's
    qvec2rotmat): R = [[1-2(y²+z²), 2(xy-wz), 2(xz+wy)], [2(xy+wz), 1-2(x²+z²), 2(yz-wx)],
    [2(xz-wy), 2(yz+wx), 1-2(x²+y²)]]."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def matrix_quaternions(r):
    """Unit quaternions (n, 4) = (w, x, y, z), w >= 0, of rotations r (n, 3, 3): the inverse of
    :func:`quaternion_matrix` (scipy's Rotation, whose quaternions are scalar-last)."""
    from scipy.spatial.transform import Rotation
    q = Rotation.from_matrix(r).as_quat()
    q = np.concatenate([q[:, 3:], q[:, :3]], axis=1)
    return q * np.where(q[:, :1] < 0, -1.0, 1.0)


def rodrigues(v):
    """R (n, 3, 3) of axis-angle vectors v (n, 3) (Rodrigues' formula): R = I + sin(a) K +
    (1 - cos(a)) K², K the cross-product matrix of the unit axis, a = |v|."""
    v = np.asarray(v, dtype=float).reshape(-1, 3)
    a = np.linalg.norm(v, axis=1)
    k = v / np.where(a > 0, a, 1.0)[:, None]
    kx = np.zeros((len(v), 3, 3))
    kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    kx -= np.swapaxes(kx, 1, 2)
    s, c = np.sin(a)[:, None, None], np.cos(a)[:, None, None]
    return np.eye(3)[None] + s * kx + (1 - c) * (kx @ kx)


def pose_of_world_to_camera(r, t):
    """(centres (n, 3), photogrammetric camera axes (n, 3, 3): columns x, y, z in the world) of
    computer-vision poses X_cam = R X + t (R (n, 3, 3), t (n, 3)): C = -R't, axes R' CV_TO_PHOTO."""
    r, t = np.asarray(r, dtype=float), np.asarray(t, dtype=float)
    return -np.einsum("nji,nj->ni", r, t), np.swapaxes(r, 1, 2) @ CV_TO_PHOTO
