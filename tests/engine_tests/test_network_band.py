"""Geodetic networks numbered into the photos' band (issue 17, engine.reduced.network_band): the
placement of the border's columns into band blocks, and the banded factorization of the
arrowhead with its remainder against a dense solution and inverse. The whole adjustment through
the band against the dense textbook solution is in test_network_border.py."""
import numpy as np
import pytest
import scipy.sparse as sp

from engine.reduced import network_band
from engine.reduced.blocktridiag import BlockTridiagonal
from engine.reduced.border import ReducedBorder
from engine.reduced.network_band import (NetworkBandTerms, band_layout, factor_band, place_columns,
                                         solve_band)
from engine.reduced.network_interior import select_interior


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


def assert_stretches_keep_the_band(stretch, block, block_of_row, E, V):
    """Every stretch's neighbours (the photo rows of its columns, the kept columns coupled to
    them) stand in two neighbouring band blocks, none on the remainder; no two stretches are
    coupled (engine.reduced.network_interior)."""
    Ec, Vc = sp.csc_matrix(E), sp.coo_matrix(V)
    for k in np.unique(stretch[stretch >= 0]):
        cols = np.flatnonzero(stretch == k)
        photo = block_of_row[np.unique(Ec[:, cols].indices)]
        near = Vc.col[np.isin(Vc.row, cols)]
        assert np.all(stretch[near][stretch[near] >= 0] == k)
        kept = near[stretch[near] < 0]
        assert np.all(block[kept] >= 0)
        blocks = np.r_[photo, block[kept]]
        assert not len(blocks) or blocks.max() - blocks.min() <= 1


def test_stretches_keep_the_band_on_a_constructed_chain():
    """On the chain, the stretches keep T block tridiagonal and take some columns (three or more,
    none next to the remainder's)."""
    block_of_row, nb, E, V = _chain()
    block = place_columns(block_of_row, nb, E, V)
    stretch = select_interior(block, block_of_row, E, V)
    assert_stretches_keep_the_band(stretch, block, block_of_row, E, V)
    assert (stretch >= 0).sum() >= 3 and np.all(stretch[block < 0] < 0)


def _arrowhead(rng, nb, E, V):
    """(S (BlockTridiagonal, 6 rows per block), S dense, E with random entries on the chain's
    pattern, V_C dense on its pattern): diagonally dominant, positive definite."""
    E = E.multiply(rng.normal(size=E.shape)).tocsr()
    n, g = E.shape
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
    return S, S_dense, E, 0.5 * (Vd + Vd.T) + 20 * np.eye(g)


@pytest.mark.parametrize("kept", [False, True], ids=["in a stretch", "kept in T"])
def test_a_singular_network_unknown_is_named(kept):
    """A network unknown with nothing on its diagonal (its couplings left, so the system is not
    positive definite): refused naming it, whether its stretch's V_K or T's factorization
    finds it."""
    from engine.errors import SingularSystemError
    rng = np.random.default_rng(7)
    block_of_row, nb, E, V = _chain()
    S, _, E, Vd = _arrowhead(rng, nb, E, V)
    structure = type("S", (), dict(nb=nb, block_sizes=np.full(nb, 6)))()
    layout = band_layout(structure, E, sp.csr_matrix(Vd))
    c = int(np.flatnonzero(layout.col_t >= 0)[0] if kept else layout.interior.cols[0])
    Vd[c, c] = 0.0
    V = sp.csr_matrix(Vd)
    layout = band_layout(structure, E, V)
    assert (layout.col_t[c] >= 0) == kept
    with pytest.raises(SingularSystemError, match=f"c{c}\\b"):
        factor_band(S, ReducedBorder(E, V, np.zeros(E.shape[1]), None), layout, [f"c{i}" for i in range(E.shape[1])])


@pytest.mark.parametrize("interior", [False, True], ids=["T and its remainder", "stretches eliminated first"])
def test_the_banded_arrowhead_and_its_remainder_equal_the_dense_solution_and_inverse(interior, monkeypatch):
    """T (photos and placed columns, block tridiagonal) with the remainder after it, and with
    stretches of the chain eliminated beside the photos first: the solution of the arrowhead
    [S E; E' V_C] and its inverse's entries on the pattern (T's band, between the remainder and
    T, among the remainder, a stretch with itself and its neighbours; every coupling of N among
    them) equal numpy's dense solve and inverse (1e-10)."""
    monkeypatch.setattr(network_band, "ELIMINATE_INTERIOR", interior)
    rng = np.random.default_rng(4)
    block_of_row, nb, E, V = _chain()
    S, S_dense, E, Vd = _arrowhead(rng, nb, E, V)
    n, g = E.shape
    V = sp.csr_matrix(Vd)
    reduced = ReducedBorder(E, V, rng.normal(size=g), None)
    block = place_columns(block_of_row, nb, E, V)
    structure = type("S", (), dict(nb=nb, block_sizes=np.full(nb, 6)))()
    layout = band_layout(structure, E, V)
    assert np.array_equal(layout.block, block) and len(layout.rest) == 2
    assert (layout.interior is not None and layout.interior.size >= 3) == interior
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
    i, j = np.meshgrid(np.arange(n + g), np.arange(n + g), indexing="ij")
    ok = terms.in_band(ext[i], ext[j])
    if not interior:               # T's band (same or neighbouring blocks) and the remainder's
        tb = np.r_[layout.t_block, np.full(len(layout.rest), -10)]
        bi, bj = tb[ext[i]], tb[ext[j]]
        assert np.array_equal(ok, (np.abs(bi - bj) <= 1) | (ext[i] >= layout.n) | (ext[j] >= layout.n))
    assert ok[N != 0].all() and ok.sum() > (0.5 if not interior else 0.3) * ok.size
    got = terms.inverse_at(ext[i][ok], ext[j][ok])
    assert np.abs(got - Q[ok]).max() < 1e-10 * np.abs(Q).max()
    # blocks of column triples as point pairs: near ones on the pattern, far ones by solves
    a = np.array([[1, 2, 3], [1, 2, 3], [5, 6, 7]])
    b = np.array([[2, 3, 4], [9, 10, 12], [8, 9, 10]])
    qaa, qbb, qab = terms.pair_blocks(terms.ext[a], terms.ext[b])
    assert not terms.in_band(*np.broadcast_arrays(terms.ext[a][1][:, None], terms.ext[b][1][None, :])).all()
    for got, (x, y) in ((qaa, (a, a)), (qbb, (b, b)), (qab, (a, b))):
        ref = Q[n + x[:, :, None], n + y[:, None, :]]
        assert np.abs(got - ref).max() < 1e-10 * np.abs(Q).max()
