"""Block tridiagonal Cholesky, solve and selected inverse against dense numpy."""
import numpy as np
import pytest

from engine.reduced.blocktridiag import BlockTridiagonal, SingularBlockError


def _random(nb, m, seed):
    rng = np.random.default_rng(seed)
    size = nb * m
    band = m
    a = rng.normal(size=(size, size))
    a = a @ a.T
    i, j = np.indices((size, size))
    # keep entries within a band of width m, so that the matrix is block tridiagonal
    a[np.abs(i - j) > band - 1] = 0.0
    a += size * np.eye(size)
    return a


@pytest.mark.parametrize("nb,m", [(1, 6), (3, 6), (5, 12)])
def test_factor_solve_selected_inverse(nb, m):
    a = _random(nb, m, nb * m)
    bt = BlockTridiagonal.uniform(nb, m)
    for b in range(nb):
        bt.diag[b] = np.tril(a[b * m:(b + 1) * m, b * m:(b + 1) * m])   # lower part only
        if b < nb - 1:
            bt.sub[b] = a[(b + 1) * m:(b + 2) * m, b * m:(b + 1) * m]
    f = bt.cholesky()
    rhs = np.random.default_rng(1).normal(size=(nb * m, 3))
    assert np.allclose(f.solve(rhs), np.linalg.solve(a, rhs), rtol=1e-11, atol=1e-13)
    assert np.allclose(f.multiply(rhs), a @ rhs, rtol=1e-12, atol=1e-9)
    z = f.selected_inverse()
    inv = np.linalg.inv(a)
    for b in range(nb):
        assert np.allclose(z.diag[b], inv[b * m:(b + 1) * m, b * m:(b + 1) * m], rtol=1e-10, atol=1e-14)
        if b < nb - 1:
            assert np.allclose(z.sub[b], inv[(b + 1) * m:(b + 2) * m, b * m:(b + 1) * m],
                               rtol=1e-10, atol=1e-14)


def test_indefinite_matrix_names_its_block():
    bt = BlockTridiagonal.uniform(2, 3)
    bt.diag[0] = np.eye(3)
    bt.diag[1] = -np.eye(3)
    with pytest.raises(SingularBlockError) as err:
        bt.cholesky()
    assert err.value.block == 1


def test_blocks_of_different_sizes():
    sizes = [6, 18, 12, 30, 6]
    n = sum(sizes)
    edges = np.r_[0, np.cumsum(sizes)]
    rng = np.random.default_rng(7)
    a = rng.normal(size=(n, n))
    a = a @ a.T + n * np.eye(n)
    blk = np.searchsorted(edges, np.arange(n), side="right") - 1
    a[np.abs(blk[:, None] - blk[None, :]) > 1] = 0.0      # block tridiagonal
    bt = BlockTridiagonal(sizes)
    for b in range(len(sizes)):
        bt.diag[b] = np.tril(a[edges[b]:edges[b + 1], edges[b]:edges[b + 1]])
        if b < len(sizes) - 1:
            bt.sub[b] = a[edges[b + 1]:edges[b + 2], edges[b]:edges[b + 1]]
    f = bt.cholesky()
    rhs = rng.normal(size=n)
    assert np.allclose(f.solve(rhs), np.linalg.solve(a, rhs), rtol=1e-11, atol=1e-13)
    z = f.selected_inverse()
    inv = np.linalg.inv(a)
    for b in range(len(sizes)):
        assert np.allclose(z.diag[b], inv[edges[b]:edges[b + 1], edges[b]:edges[b + 1]], rtol=1e-10, atol=1e-14)
        if b < len(sizes) - 1:
            assert np.allclose(z.sub[b], inv[edges[b + 1]:edges[b + 2], edges[b]:edges[b + 1]],
                               rtol=1e-10, atol=1e-14)


def test_partition_keeps_every_coupling_within_neighbouring_blocks():
    from engine.reduced.ordering import _block_cost, partition_blocks
    rng = np.random.default_rng(3)
    for _ in range(100):
        n = int(rng.integers(1, 120))
        reach_to = np.maximum(np.arange(n) - rng.integers(0, 20, n) * (rng.random(n) < 0.3)
                              - rng.integers(0, 6, n), 0)
        bounds, cost = partition_blocks(reach_to)
        assert bounds[0] == 0 and bounds[-1] == n and np.all(np.diff(bounds) > 0)
        block = np.searchsorted(bounds, np.arange(n), side="right") - 1
        assert np.all(block - block[reach_to] <= 1)
        # never dearer than cutting uniformly at the band
        band = int((np.arange(n) - reach_to).max()) + 1
        uniform = np.r_[np.arange(0, n, band), n]
        sizes = 6.0 * np.diff(uniform)
        assert cost <= _block_cost(sizes, np.r_[0.0, sizes[:-1]]).sum() * (1 + 1e-12)


def test_forward_and_backward_solves_equal_dense_triangular_solves():
    """BlockCholesky.forward (columns that begin at different blocks, one all zero) and
    backward equal L^-1 b and L^-T b of the dense Cholesky factor of the same matrix."""
    rng = np.random.default_rng(1)
    sizes = np.array([12, 18, 6, 24, 12])
    T = BlockTridiagonal(sizes)
    n, b = int(sizes.sum()), np.r_[0, np.cumsum(sizes)]
    A = np.zeros((n, n))
    for i in range(len(sizes)):
        m = rng.normal(size=(sizes[i], sizes[i]))
        T.diag[i] = m @ m.T + 30 * np.eye(sizes[i])
        A[b[i]:b[i + 1], b[i]:b[i + 1]] = T.diag[i]
    for i in range(len(sizes) - 1):
        s = rng.normal(size=(sizes[i + 1], sizes[i]))
        T.sub[i] = s
        A[b[i + 1]:b[i + 2], b[i]:b[i + 1]] = s
        A[b[i]:b[i + 1], b[i + 1]:b[i + 2]] = s.T
    L, dense = T.cholesky(), np.linalg.cholesky(A)
    R = rng.normal(size=(n, 9))
    R[:30, 2] = R[:60, 5] = R[:12, 0] = R[:, 7] = 0.0
    assert np.abs(L.forward(R) - np.linalg.solve(dense, R)).max() < 1e-13
    y, yy = L.forward(R, gram=True)
    ref = np.linalg.solve(dense, R)
    assert np.abs(y - ref).max() < 1e-13 and np.abs(yy - ref.T @ ref).max() < 1e-12
    assert np.abs(L.backward(R) - np.linalg.solve(dense.T, R)).max() < 1e-13


def test_flat_index_reads_the_entry_of_the_dense_matrix():
    """flat_index(i, j) of every pair in the lower block triangle (blocks of different sizes)
    reads the entry (i, j) of the dense matrix the blocks stand for; a pair two blocks apart or
    above the band is refused."""
    sizes = np.array([3, 5, 2, 4])
    T = BlockTridiagonal(sizes)
    T.data[:] = np.random.default_rng(2).normal(size=T.data.shape)
    start = np.r_[0, np.cumsum(sizes)]
    dense = np.zeros((start[-1], start[-1]))
    for b in range(len(sizes)):
        dense[start[b]:start[b + 1], start[b]:start[b + 1]] = T.diag[b]
        if b < len(sizes) - 1:
            dense[start[b + 1]:start[b + 2], start[b]:start[b + 1]] = T.sub[b]
    blk = np.repeat(np.arange(len(sizes)), sizes)
    i, j = np.nonzero((blk[:, None] - blk[None, :] >= 0) & (blk[:, None] - blk[None, :] <= 1))
    assert np.array_equal(T.data[T.flat_index(i, j)], dense[i, j])
    with pytest.raises(ValueError):
        T.flat_index(np.array([start[2]]), np.array([0]))
    with pytest.raises(ValueError):
        T.flat_index(np.array([0]), np.array([start[1]]))
