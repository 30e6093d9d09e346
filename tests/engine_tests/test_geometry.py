"""Rotation matrices and collinearity Jacobians against independent computations."""
import numpy as np

from engine.geometry.collinearity import linearize_rays, project
from engine.geometry.rotation import angle_rates, angles_from_matrix, rotation_and_derivatives, rotation_matrix


def test_rotation_is_the_wolf_dewitt_product():
    w, p, k = np.radians([2.0, -3.0, 40.0])
    rw = np.array([[1, 0, 0], [0, np.cos(w), np.sin(w)], [0, -np.sin(w), np.cos(w)]])
    rp = np.array([[np.cos(p), 0, -np.sin(p)], [0, 1, 0], [np.sin(p), 0, np.cos(p)]])
    rk = np.array([[np.cos(k), np.sin(k), 0], [-np.sin(k), np.cos(k), 0], [0, 0, 1]])
    m = rotation_matrix(np.array([[w, p, k]]))[0]
    assert np.allclose(m, rk @ rp @ rw, atol=1e-15)
    # Wolf's closed form of m31 = sin(phi), m11 = cos(phi) cos(kappa)
    assert np.isclose(m[2, 0], np.sin(p)) and np.isclose(m[0, 0], np.cos(p) * np.cos(k))


def test_rotation_derivatives_and_inverse():
    rng = np.random.default_rng(3)
    a = rng.uniform(-1.2, 1.2, (20, 3))
    m, dm = rotation_and_derivatives(a)
    assert np.allclose(angles_from_matrix(m), a, atol=1e-12)
    h = 1e-6
    for i in range(3):
        ap, am = a.copy(), a.copy()
        ap[:, i] += h
        am[:, i] -= h
        fd = (rotation_matrix(ap) - rotation_matrix(am)) / (2 * h)
        assert np.abs(fd - dm[i]).max() < 1e-9


def test_collinearity_jacobians_by_central_differences():
    rng = np.random.default_rng(5)
    k = 25
    angles = rng.normal(0, 0.05, (k, 3))
    centre = rng.normal(0, 50, (k, 3)) + [0, 0, 1500.0]
    point = rng.normal(0, 300, (k, 3))
    focal = np.full(k, 153.0)
    x0 = np.full(k, 0.01)
    y0 = np.full(k, -0.02)
    # arbitrary orthonormal level rotations, as in a geodetic frame
    q1, _ = np.linalg.qr(rng.normal(size=(3, 3)) * 0.01 + np.eye(3))
    q2, _ = np.linalg.qr(rng.normal(size=(3, 3)) * 0.01 + np.eye(3))
    lp, lx = np.broadcast_to(q1, (k, 3, 3)), np.broadcast_to(q2, (k, 3, 3))

    def predict(c, a, x):
        m = rotation_matrix(a) @ lp
        return project(m, c, x, focal, x0, y0)[0]

    rays = np.arange(k)
    pred, jb, jc = linearize_rays(rays, rays, rotation_matrix(angles), angle_rates(angles), centre, point,
                                  focal, x0, y0, lp, lx)
    assert np.allclose(pred, predict(centre, angles, point))
    h = 1e-4
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        # corrections in level axes: X += R^T d
        dc = np.einsum("kji,j->ki", lp, e)
        fd = (predict(centre + dc, angles, point) - predict(centre - dc, angles, point)) / (2 * h)
        assert np.abs(fd - jb[:, :, i]).max() < 1e-8
        dx = np.einsum("kji,j->ki", lx, e)
        fd = (predict(centre, angles, point + dx) - predict(centre, angles, point - dx)) / (2 * h)
        assert np.abs(fd - jc[:, :, i]).max() < 1e-8
        ha = 1e-7
        da = np.zeros((k, 3))
        da[:, i] = ha
        fd = (predict(centre, angles + da, point) - predict(centre, angles - da, point)) / (2 * ha)
        assert np.abs(fd - jb[:, :, 3 + i]).max() < 1e-5 * np.abs(jb[:, :, 3 + i]).max()


def test_closed_form_eigenvalues_of_symmetric_3x3_match_lapack():
    """symmetric_eigenvalues3 against numpy's eigvalsh (LAPACK) on random positive
    semidefinite matrices, nearly singular ones (a condition number of 1e9), diagonal, zero
    and repeated eigenvalues: within 1e-13 of the largest eigenvalue."""
    from engine.geometry.small import symmetric_eigenvalues3
    rng = np.random.default_rng(2)
    x = rng.normal(size=(2000, 3, 5))
    y = rng.normal(size=(500, 3, 2))
    a = np.concatenate([x @ np.swapaxes(x, 1, 2), y @ np.swapaxes(y, 1, 2) + 1e-9 * np.eye(3),
                        np.stack([np.diag(rng.uniform(0, 5, 3)) for _ in range(50)]),
                        np.broadcast_to(2.0 * np.eye(3), (5, 3, 3)), np.zeros((3, 3, 3))])
    ev = np.linalg.eigvalsh(a)
    lo, hi = symmetric_eigenvalues3(a)
    scale = np.maximum(ev[:, -1], 1e-300)
    assert np.all(np.abs(lo - ev[:, 0]) <= 1e-13 * scale + 1e-300)
    assert np.all(np.abs(hi - ev[:, -1]) <= 1e-13 * scale + 1e-300)
