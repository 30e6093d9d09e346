"""The cofactors of a sequential block, kept current through every Woodbury correction
(engine.sequential.factor) without a new factorization:
    Q_j+ = Q_j - K_j M^-1 K_j'                                        (photos; S^-1 at the slots)
    Q_p+ = Q_p - T_p M^-1 T_p',  T_p = sum_a Y_a' K_j(a),  Y_a = W_a V_p^-1   (untouched points)
    Q_p+ = V_p^-1 + Y_p' S+^-1 Y_p                                     (points whose blocks changed)
and, when tracked (data snooping), the rays' A Q A', which changes by
-(B K_j - C T_p) M^-1 (B K_j - C T_p)' (recomputed from scratch for the changed points' rays).
"""
from dataclasses import dataclass

import numpy as np

from ..marginals.covariance import cofactors_by_solve, ray_cofactor


@dataclass
class SequentialCofactors:
    """Cofactor blocks (multiply by the variance factor) of the current adjustment."""
    photo: np.ndarray             # (n, 6, 6)
    point: np.ndarray             # (m, 3, 3), NaN for points that take no part
    sets: np.ndarray              # (sets,) direction-set orientations
    slots: np.ndarray = None      # (n_slots, 6, 6) blocks of S^-1 at the photo-pair slots
    rays: np.ndarray = None       # (k, 2, 2) A Q A' of the rays, when tracked

    def copy(self):
        return SequentialCofactors(*(None if a is None else a.copy()
                                     for a in (self.photo, self.point, self.sets, self.slots, self.rays)))

    def correct_photos(self, structure, correction, n, slots_current):
        """Q_j -= K_j M^-1 K_j', and the slot blocks of S^-1 the same way."""
        lam_m, F = correction.eigen()
        KF = correction.K @ F
        Kp = structure.from_ordered(KF)                                  # (n, 6, q)
        self.photo -= np.matmul(Kp * lam_m, np.swapaxes(Kp, 1, 2))
        if self.slots is not None and slots_current:
            kpos = KF.reshape(n, 6, -1)                                  # rows in ordering positions
            self.slots -= np.matmul(kpos[structure.slot_rows] * lam_m,
                                    np.swapaxes(kpos[structure.slot_cols], 1, 2))

    def downdate_untouched(self, block, correction):
        """Q_p -= T_p M^-1 T_p' for every point and network (the changed ones are recomputed
        after), and the rays' A Q A' when tracked."""
        st, m = block.structure, block.m
        lam, F = correction.eigen()
        KF = correction.K @ F
        G = (block.coupling_operator @ KF).reshape(m, 3, -1)             # T_p F
        self.point -= np.matmul(G * lam, np.swapaxes(G, 1, 2))
        Kp = st.from_ordered(KF)                                         # (n, 6, q)
        if self.rays is not None:
            rays, lin = block.problem.rays, block.lin
            g = (np.einsum("kij,kjq->kiq", lin.jac_photo, Kp[rays.photo])
                 - np.einsum("kij,kjq->kiq", lin.jac_point, G[rays.point]))
            self.rays -= np.einsum("kiq,q,kjq->kij", g, lam, g)
        for k, g in enumerate(st.cluster_groups):
            if not g.n or g.border:      # the border's cofactors: engine.sequential.network_border_update
                continue
            y = np.matmul(block.normals.WC[k], block.vc_inv[k][:, None])      # (P, n, 6, u)
            tc = np.einsum("pasu,pasq->puq", y, Kp[g.photos])                # (P, u, q)
            unk = g.unknowns
            n_pts = int(np.count_nonzero(unk[0] < 3 * m)) // 3
            for lp in range(0, 3 * n_pts, 3):
                t = tc[:, lp:lp + 3]
                self.point[unk[:, lp] // 3] -= np.einsum("piq,q,pjq->pij", t, lam, t)
            for ls in range(3 * n_pts, g.u):
                t = tc[:, ls]
                self.sets[unk[:, ls] - 3 * m] -= np.einsum("pq,q,pq->p", t, lam, t)

    def recompute_points(self, block, points):
        """Q_p = V_p^-1 + Y_p' S^-1 Y_p for the points whose own blocks changed (one solve with
        three right-hand sides per point), and their rays' A Q A' when tracked."""
        rays = block.problem.rays
        index = block.index
        live = [p for p in points if not block.left[p]]
        gone = [p for p in points if block.left[p]]
        self.point[gone] = np.nan
        if self.rays is not None and gone:
            self.rays[index.rays_of_all(gone)] = np.nan
        if not live:
            return
        E = np.zeros((block.n, 6, 3 * len(live)))
        for i, p in enumerate(live):
            mine = index.rays_of(p)
            mine = mine[rays.active[mine]]
            np.add.at(E[:, :, 3 * i:3 * i + 3], rays.photo[mine], block.couplings[mine])
        # the photos' full covariance: with networks numbered apart S^-1 + K C^-1 K'
        solve = block.solve if block.network_border is None else block.network_border.full_solve
        q, X = cofactors_by_solve(block.structure, solve, E, block.v_inv[live], 3)
        for i, p in enumerate(live):
            self.point[p] = q[i]
            if block.fixed[p].any():
                f = block.fixed[p]
                self.point[p][f[:, None] | f[None, :]] = 0.0
            if self.rays is not None:
                # Q_jp = -[S^-1 Y]_jp for the point's rays, then A Q A' from scratch
                mine = index.rays_of(p)
                lin = block.lin
                self.rays[mine] = ray_cofactor(lin.jac_photo[mine], lin.jac_point[mine],
                                               self.photo[rays.photo[mine]], self.point[p][None],
                                               -X[rays.photo[mine], :, 3 * i:3 * i + 3])
