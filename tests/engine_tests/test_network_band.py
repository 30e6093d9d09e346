"""Geodetic networks numbered into the photos' band (issue 17, engine.reduced.network_band): the
placement of the border's columns into band blocks, and the banded factorization of the
arrowhead with its remainder against a dense solution and inverse. The whole adjustment through
the band against the dense textbook solution is in test_network_border.py."""
import numpy as np
import scipy.sparse as sp

from engine.reduced.blocktridiag import BlockTridiagonal
from engine.reduced.border import ReducedBorder
from engine.reduced.network_band import (NetworkBandTerms, band_layout, factor_band, place_columns,
                                         solve_band)


def _chain(nb=6, rows_per_block=6):
    """Columns 0..11 in a chain (V_C couples c and c + 1), column c seen by a row of block c // 2;
    column 12 seen by blocks 0 and 3 (cannot stand beside both); column 13 seen by no photo,
    coupled to columns 4 and 5; columns 0 and 11 coupled too (blocks 0 and 5)."""
    g = 14
    block_of_row = np.repeat(np.arange(nb), rows_per_block)
    e_rows = [rows_per_block * (c // 2) for c in range(12)] + [0, 3 * rows_per_block]
    e_cols = list(range(12)) + [12, 12]
    E = sp.csr_matrix((np.ones(len(e_rows)), (e_rows, e_cols)), shape=(nb * rows_per_block, g))
    pairs = [(c, c + 1) for c in range(11)] + [(13, 4), (13, 5), (0, 11)]
    a, b = np.array(pairs).T
    V = sp.csr_matrix((np.ones(2 * len(a)), (np.r_[a, b], np.r_[b, a])), shape=(g, g)) + sp.identity(g)
    return block_of_row, nb, E, V.tocsr()


def test_columns_are_placed_beside_their_photos_and_neighbours():
    """Every placed column stands within one block of every photo row and every placed column it
    couples to; the column whose photos span four blocks and one end of the coupling across the
    block go to the remainder, nothing else; the column no photo sees joins its neighbours."""
    block_of_row, nb, E, V = _chain()
    out = place_columns(block_of_row, nb, E, V)
    rest = set(np.flatnonzero(out < 0).tolist())
    assert 12 in rest and len(rest) == 2 and len(rest & {0, 11}) == 1
    coo = E.tocoo()
    placed = out[coo.col] >= 0
    assert np.all(np.abs(out[coo.col[placed]] - block_of_row[coo.row[placed]]) <= 1)
    vc = V.tocoo()
    both = (out[vc.row] >= 0) & (out[vc.col] >= 0)
    assert np.all(np.abs(out[vc.row[both]] - out[vc.col[both]]) <= 1)
    assert out[13] == 2


def test_the_banded_arrowhead_and_its_remainder_equal_the_dense_solution_and_inverse():
    """T (photos and placed columns, block tridiagonal) with the remainder after it: the solution
    of the arrowhead [S E; E' V_C] and its inverse's entries on T's band, between the remainder
    and T, and among the remainder equal numpy's dense solve and inverse (1e-10)."""
    rng = np.random.default_rng(4)
    block_of_row, nb, E, V = _chain()
    E = E.multiply(rng.normal(size=E.shape)).tocsr()
    n, g = E.shape
    # S block tridiagonal (6 rows per block), diagonally dominant
    S_dense = np.zeros((n, n))
    for b in range(nb):
        r = slice(6 * b, 6 * b + 6)
        S_dense[r, r] = rng.normal(size=(6, 6))
        if b < nb - 1:
            S_dense[6 * b + 6:6 * b + 12, r] = rng.normal(size=(6, 6))
    S_dense = np.tril(S_dense) + np.tril(S_dense, -1).T + 40 * np.eye(n)
    S = BlockTridiagonal(np.full(nb, 6))
    for b in range(nb):
        S.diag[b] = S_dense[6 * b:6 * b + 6, 6 * b:6 * b + 6]
        if b < nb - 1:
            S.sub[b] = S_dense[6 * b + 6:6 * b + 12, 6 * b:6 * b + 6]
    Vd = V.toarray() * rng.normal(size=(g, g))
    Vd = 0.5 * (Vd + Vd.T) + 20 * np.eye(g)
    V = sp.csr_matrix(Vd)
    reduced = ReducedBorder(E, V, rng.normal(size=g), None)
    block = place_columns(block_of_row, nb, E, V)
    structure = type("S", (), dict(nb=nb, block_sizes=np.full(nb, 6)))()
    layout = band_layout(structure, E, V)
    assert np.array_equal(layout.block, block) and len(layout.rest) == 2
    solution = factor_band(S, reduced, layout, [f"c{i}" for i in range(g)])
    N = np.block([[S_dense, E.toarray()], [E.toarray().T, Vd]])
    rhs = rng.normal(size=n)
    dx, dt = solve_band(reduced, rhs, solution)
    ref = np.linalg.solve(N, np.r_[rhs, reduced.r_t])
    assert np.abs(np.r_[dx, dt] - ref).max() < 1e-10 * np.abs(ref).max()
    # the inverse at every pair the layout can give: T's band, T-remainder, remainder-remainder
    cols = type("C", (), dict(unknown=np.arange(g) + 10 ** 6))()
    terms = NetworkBandTerms(type("S", (), dict(n_points=0))(), solution, cols)
    Q = np.linalg.inv(N)
    ext = np.r_[layout.row_t, terms.ext]                        # every unknown's extended index
    tb = np.r_[layout.t_block, np.full(len(layout.rest), -10)]  # band block (the remainder apart)
    i, j = np.meshgrid(np.arange(n + g), np.arange(n + g), indexing="ij")
    bi, bj = tb[ext[i]], tb[ext[j]]
    ok = (np.abs(bi - bj) <= 1) | (ext[i] >= layout.n) | (ext[j] >= layout.n)
    got = terms.inverse_at(ext[i][ok], ext[j][ok])
    assert ok.sum() > 0.5 * ok.size
    assert np.abs(got - Q[ok]).max() < 1e-10 * np.abs(Q).max()
    # blocks of column triples as point pairs: near ones on the pattern, far ones by solves
    a = np.array([[1, 2, 3], [1, 2, 3], [5, 6, 7]])
    b = np.array([[2, 3, 4], [9, 10, 12], [8, 9, 10]])
    qaa, qbb, qab = terms.pair_blocks(terms.ext[a], terms.ext[b])
    assert not terms.in_band(*np.broadcast_arrays(terms.ext[a][1][:, None], terms.ext[b][1][None, :])).all()
    for got, (x, y) in ((qaa, (a, a)), (qbb, (b, b)), (qab, (a, b))):
        ref = Q[n + x[:, :, None], n + y[:, None, :]]
        assert np.abs(got - ref).max() < 1e-10 * np.abs(Q).max()
