"""Geodetic networks numbered apart: the border of the reduced camera system.

The seed paper's ordering: the unknowns of the networks chosen for the border
(engine.linearize.geodetic_block.choose_routes; their points and direction sets, u in all)
come after the photos. With the tie points eliminated the normal equations are the arrowhead
    [ S    E   ] [dx]   [r  ]        S = U - W V^-1 W'  (the tie points only: engine.reduced.schur)
    [ E'   V_C ] [dθ] = [g_C],       E = W_C, the networks' rays B' P C summed per photo,
V_C the networks' own normal blocks (their rays, control and geodetic observations). S keeps
its band (a network couples no photos in it), and the networks are eliminated last:
    K = S^-1 E,   C = V_C - E' K,   dθ = C^-1 (g_C - K' r),   dx = S^-1 r - K dθ
(engine.reduced.border: the same arrowhead as the global unknowns'). Covariances, with
C^-1 = L L': the networks' unknowns Q_θθ = C^-1; a photo's Q_jj = [S^-1]_jj + K_j C^-1 K_j';
a tie point's Q_pp = Q0_pp + H_p C^-1 H_p', H_p = -V_p^-1 sum_j W_jp' K_j; the cross blocks
-K_j C^-1 and -H_p C^-1 (the inverse of a bordered matrix). With G = H L every one is G G':
a network point's G is -L at its rows, so that the rank-u terms of :class:`NetworkTerms` are
exact for every block the marginals ask for.
"""
from dataclasses import dataclass

import numpy as np

from .border import Border, ReducedBorder, factor_border


@dataclass
class NetworkColumns:
    """Where the border networks' unknowns go: for each border cluster group k (of
    structure.cluster_groups) its first column; every column's block unknown (3 p + c for a
    point component, 3 m + s for a set's orientation)."""
    groups: list             # indices into structure.cluster_groups
    first: np.ndarray        # (len(groups),) first column of each group's clusters (u each)
    unknown: np.ndarray      # (g,) block unknown index of every column
    size: int

    @classmethod
    def of(cls, structure):
        groups = list(structure.border_groups)
        first, unknown, col = [], [], 0
        for k in groups:
            g = structure.cluster_groups[k]
            first.append(col)
            unknown.append(g.unknowns.ravel())
            col += g.unknowns.size
        unknown = np.concatenate(unknown) if unknown else np.zeros(0, dtype=np.int64)
        return cls(groups, np.array(first, dtype=np.int64), unknown, col)

    def names(self, point_ids, set_ids, m):
        """A name for every column ("P17 east", "set S3 orientation")."""
        out = []
        for u in self.unknown:
            if u < 3 * m:
                out.append(f"{point_ids[u // 3]} {('east', 'north', 'up')[u % 3]}")
            else:
                out.append(f"set {set_ids[u - 3 * m] if set_ids is not None else u - 3 * m} orientation")
        return out


def reduce_networks(structure, normals, columns, damping=0.0):
    """:class:`engine.reduced.border.ReducedBorder` of the border networks: S_xθ = E (ordered,
    6n x g), S_θθ = V_C (block diagonal per network), r_θ = g_C; ``damping`` multiplies the
    diagonal of V_C by (1 + lambda) as reduce_points does the photos' and points'."""
    n, g = structure.n_photos, columns.size
    S_x = np.zeros((n, 6, g))
    S_t = np.zeros((g, g))
    r_t = np.zeros(g)
    for k, first in zip(columns.groups, columns.first):
        grp = structure.cluster_groups[k]
        P, u = len(grp.clusters), grp.u
        cols = first + np.arange(P * u).reshape(P, u)
        vc = normals.VC[k]
        for i in range(P):        # one block per network (a handful): no per-observation loop
            S_t[np.ix_(cols[i], cols[i])] = vc[i]
            # a cluster's photo slots are distinct photos: one fancy-indexed assignment
            S_x[grp.photos[i][:, None], :, cols[i][None, :]] = np.swapaxes(normals.WC[k][i], 1, 2)
        r_t[cols.ravel()] = normals.gC[k].ravel()
    if damping:
        S_t[np.arange(g), np.arange(g)] *= 1.0 + damping
    return ReducedBorder(structure.to_ordered(S_x), S_t, r_t, np.zeros((structure.n_points, 3, 0)))


def factor_networks(solve, reduced, names):
    """The factorized border (engine.reduced.border.BorderSolution) of the networks; a singular
    C names the network unknowns the block cannot determine."""
    return factor_border(solve, reduced, names, explain=(
        "The geodetic networks numbered apart are not determined by the block and their "
        "observations (their normal equations are singular); most involved: {}. Give the "
        "networks' points more observations or control."))


def scatter_networks(columns, d_theta, dx_point, dx_sets):
    """The networks' corrections dθ (g,) into the points' (m, 3) and sets' (s,) corrections,
    in place."""
    m3 = dx_point.size
    u = columns.unknown
    pt = u < m3
    dx_point.reshape(-1)[u[pt]] = d_theta[pt]
    dx_sets[u[~pt] - m3] = d_theta[~pt]


def network_cofactors(columns, structure, Q):
    """Per cluster group the (P, u, u) cofactor blocks of its networks, for the border groups
    (others None): the diagonal blocks of Q = C^-1."""
    out = [None] * len(structure.cluster_groups)
    for k, first in zip(columns.groups, columns.first):
        grp = structure.cluster_groups[k]
        P, u = len(grp.clusters), grp.u
        out[k] = np.stack([Q[first + i * u:first + (i + 1) * u, first + i * u:first + (i + 1) * u]
                           for i in range(P)])
    return out


class _RayPhotos:
    """What :class:`engine.reduced.border.Border` asks of a layout: the rays' photos."""

    def __init__(self, ray_photo):
        self.ray_photo = ray_photo


class NetworkTerms(Border):
    """The rank-u covariance terms of the border networks (see the module docstring): those of
    the photos and of the tie points (Border's), and of the networks' own points, whose G rows
    are -L at their columns, so that their marginal blocks (the base gives them zero), their
    cross blocks with photos and their pairs are all G G'."""

    def __init__(self, structure, solution, reduced, W, ray_photo, columns, v_inv):
        super().__init__(structure, solution, reduced, W, _RayPhotos(ray_photo))
        self.columns = columns
        self.set_point_inverses(v_inv)
        m3 = 3 * structure.n_points
        pt = np.flatnonzero(columns.unknown < m3)
        self.G_point.reshape(m3, -1)[columns.unknown[pt]] = -self._root[pt]
