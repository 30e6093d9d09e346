"""A dense textbook least-squares solution of the same linearized problem, for comparisons."""
import numpy as np


def dense_system(problem, lin, fixed, geodetic=None):
    """A (2k + 3g rows), weights, misclosures, and the dense normal equations N x = g of the
    rays and control at a linearization, unknowns ordered photos (6 each) then points (3 each)
    then direction-set orientations, fixed point components removed. ``geodetic``: (residual,
    A over 3m + sets, weight) of the geodetic observations."""
    n, m = len(problem.photos.ids), len(problem.points.ids)
    n_sets = problem.n_sets
    k = len(problem.rays.photo)
    g = len(problem.control.point)
    A = np.zeros((2 * k + 3 * g, 6 * n + 3 * m))
    p = np.zeros(2 * k + 3 * g)
    l = np.zeros(2 * k + 3 * g)
    rows = np.arange(k)
    for c in range(2):
        for i in range(6):
            A[2 * rows + c, 6 * problem.rays.photo + i] = lin.jac_photo[:, c, i]
        for i in range(3):
            A[2 * rows + c, 6 * n + 3 * problem.rays.point + i] = lin.jac_point[:, c, i]
    p[:2 * k] = lin.weight.ravel()
    l[:2 * k] = lin.residual.ravel()
    for c in range(3):
        r = 2 * k + 3 * np.arange(g) + c
        A[r, 6 * n + 3 * problem.control.point + c] = 1.0
        p[r] = lin.control_weight[:, c]
        l[r] = lin.control_residual[:, c]
    if n_sets:
        A = np.hstack([A, np.zeros((len(A), n_sets))])
    if geodetic is not None:
        g_res, g_A, g_w = geodetic
        rows = np.zeros((len(g_res), A.shape[1]))
        rows[:, 6 * n:] = g_A.toarray()
        A = np.vstack([A, rows])
        p = np.r_[p, g_w]
        l = np.r_[l, g_res]
    keep = np.ones(6 * n + 3 * m + n_sets, dtype=bool)
    keep[6 * n:6 * n + 3 * m] = ~fixed.ravel()
    A = A[:, keep]
    N = A.T @ (p[:, None] * A)
    return A, p, l, N, A.T @ (p * l), keep
