"""Sequential updates of a block adjustment: observations switched off and on, the solution and
its precision updated without a new factorization.

Everything happens on the reduced camera system S (photos only, points eliminated). Every
image measurement and control point belongs to one point p, and p contributes to S and r
    S_p = blockdiag_a(B_a' P_a B_a) - W_p V_p^-1 W_p',   r_p = (B_a' P_a l_a)_a - W_p V_p^-1 g_p
over its active rays a (W_p stacks W_a = B_a' P_a C_a; V_p = sum_a C_a' P_a C_a + control
weights). Changing the observations of some points changes S by D = sum_p (S_p,new - S_p,old)
on the photos they touch; with D_p = F L F' (eigen-decomposition, rank q) and U = E F (E puts
those photos' rows in place), Sherman-Morrison-Woodbury gives
    S+^-1 = S^-1 - K M^-1 K',   K = S^-1 U,   M = L^-1 + U' K.
Adding observations has L > 0, removing them L < 0 (Pg -> -Pg). S+ is positive definite iff M
has as many negative eigenvalues as L (Haynsworth inertia additivity): that is how a removal
that would leave photos undetermined is recognized. S^-1 is never formed: K comes from solves
with the base Cholesky factor and the chain of earlier corrections.
The update is linear at the base linearization. Photo corrections dx = S+^-1 r+; points
dx_p = V_p^-1 (g_p - W_p' dx) for all points. Cofactors:
    Q_j+ = Q_j - K_j M^-1 K_j'                                         (photos)
    Q_p+ = Q_p - T_p M^-1 T_p',  T_p = sum_a Y_a' K_j(a),  Y_a = W_a V_p^-1   (untouched points)
    Q_p+ = V_p^-1 + Y_p' S+^-1 Y_p                                      (points whose observations changed)
and v'Pv = l'Pl - r' S^-1 r - sum_p g_p' V_p^-1 g_p (the minimum of the linearized problem).
A geodetic network (cluster of points eliminated together, engine.linearize.geodetic_block) is one
"point" here: geodetic observations switched inside it change its block VC by A' dP A
(engine.sequential.clusters), image measurements of its points change VC, its photo couplings
WC and the photos' own blocks; its contribution -WC' VC^-1 WC changes accordingly and goes into
the same Woodbury correction. Changes that alter the networks themselves (an observation
joining two networks or a new point to one), control of network points, and new observations
in a block with networks are computed by a warm-started re-adjustment (said in the report).
New observations (engine.sequential.extend) join elsewhere by the same correction (:meth:`add`).
"""
import copy
import time
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sp

from ..marginals.covariance import photo_cofactors, point_cofactors, slot_blocks
from ..errors import InputError, UndeterminedError
from ..problem.model import KIND_COMPONENTS, KIND_FULL
from ..reduced.schur import back_substitute, reduce_points, reduced_rhs
from ..solve.solver import SolverOptions, _apply_step, adjust

MAX_CHAIN_RANK = 120      # corrections kept before the reduced system is refactorized
DRIFT_TOL = 1e-8          # relative residual of the reduced normal equations that refactorizes
EIG_TOL = 1e-10           # eigenvalues of D below this (relative) are rounding


@dataclass
class UpdateReport:
    """What one sequential update did."""
    rays_on: int = 0
    rays_off: int = 0
    control_on: int = 0
    control_off: int = 0
    geodetic_changed: int = 0
    rank: int = 0                    # rank of the Woodbury correction
    method: str = "sequential"       # "sequential", "refactorized" or "re-adjusted"
    reason: str = ""
    dropped_points: list = field(default_factory=list)
    left_points: list = field(default_factory=list)
    seconds: float = 0.0
    relinearized: int = 0
    drift: float = 0.0               # |S dx - r| / |r| after the update (before refactorizing)


class SequentialBlock:
    """A converged block adjustment that takes sequential updates.

    ``problem`` and ``result`` from :func:`engine.solve.solver.adjust`. The problem's active flags
    are updated in place as observations are switched (the problem then describes the
    current adjustment)."""

    def __init__(self, problem, result, options=None):
        self.options = options or SolverOptions()
        self._rebase(problem, result)

    # -- set-up at a base linearization ------------------------------------------------------
    def _rebase(self, problem, result):
        self.problem = problem
        self.base = result
        self.lin = lin = result.linearization
        self.structure = st = result.structure
        nm = result.normals
        n, m = len(problem.photos.ids), len(problem.points.ids)
        self.n, self.m = n, m
        rays = problem.rays
        self.ray_w = 1.0 / rays.sigma ** 2
        self.W = nm.W.copy()
        self.U = nm.U.copy()
        self.g_photo = nm.g_photo.copy()
        self.g_point = nm.g_point.copy()
        self.V = nm.V.copy()
        self.v_inv = result.inverses[0].copy()
        self.vc_inv = [a.copy() for a in result.inverses[1]]
        self.VC = [a.copy() for a in nm.VC] if nm.VC is not None else []
        self.gC = [a.copy() for a in nm.gC] if nm.gC is not None else []
        self.WC = [a.copy() for a in nm.WC] if nm.WC is not None else []
        self._geodetic_lin = None      # (A, residual) of the geodetic observations at the base
        self.ray_aqa = None            # (k, 2, 2) A Q A' of the rays, kept current when set
        self.fixed = result.fixed.copy()
        # points whose parameters left (or never took part)
        self.left = (result.absent.copy() if result.absent is not None else np.zeros(m, dtype=bool))
        self.in_cluster = (result.clusters.of_point >= 0 if result.clusters is not None
                           else np.zeros(m, dtype=bool))
        self._index_observations()
        self.grown = False          # observations appended since the base (structure is stale)
        self.factor = result.factor
        self.factor_size = st.size
        self.chain = []
        self.chain_rank = 0
        z = result.slot_inverse if result.slot_inverse is not None else result.selected_inverse
        self.z_slots = None if z is None else slot_blocks(st, z).copy()
        self.r = self._reduced_rhs()
        self.dx_photo = st.from_ordered(self._solve(self.r))
        self.Y = np.matmul(self.W, self.v_inv[rays.point])
        self.Y[self.in_cluster[rays.point]] = 0.0      # those points go with their clusters
        self._build_y_operator()
        self._point_constants()
        scale = result.variance_factor if result.variance_factor else 1.0
        self.q_photo = result.photo_cov / scale
        self.q_point = result.point_cov / scale
        self.q_sets = (result.orient_sd ** 2 / scale) if result.orient_sd is not None else np.zeros(0)
        self.lpl = nm.cost                          # l'Pl of the active observations at the base
        self.n_obs, self.n_unk = result.n_observations, result.n_unknowns
        self._update_points()

    def _index_observations(self):
        """The rays and control rows of every point, as slices of sorted index arrays."""
        prob, m = self.problem, self.m
        cnt = np.bincount(prob.rays.point, minlength=m)
        self._ray_start = np.r_[0, np.cumsum(cnt)].astype(np.int64)
        self._rays_by_point = np.argsort(prob.rays.point, kind="stable")
        ccnt = np.bincount(prob.control.point, minlength=m)
        self._ctrl_start = np.r_[0, np.cumsum(ccnt)].astype(np.int64)
        self._ctrl_by_point = np.argsort(prob.control.point, kind="stable")

    def _build_y_operator(self):
        """Sparse Y' (3m x 6n, columns in ordering positions): T = Y' K sums Y_a' K_j(a) over
        the rays of every point in one sparse product. Its data follow the rays, so that the
        blocks of changed rays are written in place."""
        rays = self.problem.rays
        k = len(rays.photo)
        order = self._rays_by_point
        cnt = np.diff(self._ray_start)
        # entries of row (p, i): for each ray a of p (in order), c = 0..5
        ray_rank = np.empty(k, dtype=np.int64)
        ray_rank[order] = np.arange(k) - np.repeat(self._ray_start[:-1], cnt)
        row_len = 6 * cnt                                             # per row of point p
        row_start = np.r_[0, np.cumsum(np.repeat(row_len, 3))].astype(np.int64)
        a = np.arange(k)[:, None, None]
        c = np.arange(6)[None, :, None]
        i = np.arange(3)[None, None, :]
        p = rays.point[a]
        pos = row_start[3 * p + i] + 6 * ray_rank[a] + c               # (k, 6, 3)
        self._y_pos = pos
        indices = np.empty(18 * k, dtype=np.int64)
        indices[pos.ravel()] = np.broadcast_to(6 * self.structure.pos[rays.photo][:, None, None] + c,
                                               pos.shape).ravel()
        data = np.empty(18 * k)
        data[pos.ravel()] = self.Y.ravel()
        self._yt = sp.csr_matrix((data, indices, row_start), shape=(3 * self.m, 6 * self.n))

    def _reduced_rhs(self):
        """r = g_photo - sum W V^-1 g_p (and the clusters' part), ordered."""
        nm = replace(self.base.normals, W=self.W, g_photo=self.g_photo, g_point=self.g_point)
        return reduced_rhs(self.structure, nm, (self.v_inv, self.vc_inv), self.problem.rays.point,
                           self.structure.singles & ~self.left)

    def _solve(self, b):
        """S_current^-1 b for ordered b (6n,) or (6n, q): the base factor, then the chain of
        corrections in the order they came: Woodbury (K, M^-1), x -= K M^-1 K' b; and borders
        (photos that joined, appended in the ordering with a diagonal placeholder block C that
        their first Woodbury correction removes), x = [x; C^-1 b_new]."""
        x = self.factor.solve(b[:self.factor_size])
        for layer in self.chain:
            if layer[0] == "woodbury":
                _, K, minv, _, _ = layer
                x = x - K @ (minv @ (K.T @ b[:len(K)]))
            else:
                _, c_inv, _ = layer
                x = np.concatenate([x, c_inv @ b[len(x):len(x) + len(c_inv)]])
        return x

    def _multiply(self, x):
        """S_current x: the base factor's matrix, plus U L U' x of every correction, plus the
        placeholder blocks of the borders."""
        y = self.factor.multiply(x[:self.factor_size])
        for layer in self.chain:
            if layer[0] == "woodbury":
                _, _, _, U, lam = layer
                y = y + U @ (lam * (U.T @ x[:len(U)]))
            else:
                _, _, c = layer
                y = np.concatenate([y, c @ x[len(y):len(y) + len(c)]])
        return y

    # -- observations of a point ---------------------------------------------------------------
    def _rays_of(self, p):
        return self._rays_by_point[self._ray_start[p]:self._ray_start[p + 1]]

    def _point_part(self, p):
        """Normal-equation blocks of point p with its current active observations."""
        lin, rays, ctrl = self.lin, self.problem.rays, self.problem.control
        all_rays = self._rays_of(p)
        act = all_rays[rays.active[all_rays]]
        sw = np.sqrt(self.ray_w[act])
        rb = lin.jac_photo[act] * sw[:, :, None]
        rc = lin.jac_point[act] * sw[:, :, None]
        wr = sw * lin.residual[act]
        U = np.matmul(np.swapaxes(rb, 1, 2), rb)
        Wa = np.matmul(np.swapaxes(rb, 1, 2), rc)
        gph = np.einsum("kri,kr->ki", rb, wr)
        V = np.einsum("kri,krj->ij", rc, rc)
        g = np.einsum("kri,kr->i", rc, wr)
        lpl = float(np.sum(wr ** 2))
        n_obs = 2 * len(act)
        fixed = np.zeros(3, dtype=bool)
        rows = self._ctrl_by_point[self._ctrl_start[p]:self._ctrl_start[p + 1]]
        for c in rows:
            if not ctrl.active[c] or ctrl.kind[c] not in KIND_COMPONENTS:
                continue
            comp = np.array(KIND_COMPONENTS[ctrl.kind[c]])
            fix = comp & (ctrl.sigma[c] <= 0)
            wgt = comp & (ctrl.sigma[c] > 0)
            w = np.where(wgt, 1.0 / np.where(wgt, ctrl.sigma[c], 1.0) ** 2, 0.0)
            V[np.arange(3), np.arange(3)] += w
            g += w * lin.control_residual[c]
            lpl += float(np.sum(w * lin.control_residual[c] ** 2))
            n_obs += int(wgt.sum())
            fixed |= fix
        if fixed.any():
            Wa[:, :, fixed] = 0.0
            V[fixed, :] = 0.0
            V[:, fixed] = 0.0
            V[fixed, fixed] = 1.0
            g[fixed] = 0.0
        empty = n_obs == 0 and not fixed.any()
        ev = np.linalg.eigvalsh(V)
        determined = not empty and ev[0] > 1e-9 * max(ev[-1], 1e-300)
        return dict(rays=act, photos=rays.photo[act], U=U, W=Wa, gph=gph, V=V, g=g, lpl=lpl,
                    n_obs=n_obs, fixed=fixed, empty=empty, determined=determined)

    def _contribution(self, part):
        """(photos (k,), D (6k, 6k), r (6k,)) of a point to the reduced system."""
        photos, inv = np.unique(part["photos"], return_inverse=True)
        k = len(photos)
        D = np.zeros((k, 6, k, 6))
        r = np.zeros((k, 6))
        if part["empty"] or not part["determined"]:
            return photos, D.reshape(6 * k, 6 * k), r.ravel()
        vinv = np.linalg.inv(part["V"])
        Wp = np.zeros((k, 6, 3))
        np.add.at(Wp, inv, part["W"])
        np.add.at(D, (inv, slice(None), inv), part["U"])
        D = D.reshape(6 * k, 6 * k)
        np.add.at(r, inv, part["gph"])
        Wf = Wp.reshape(6 * k, 3)
        D -= Wf @ vinv @ Wf.T
        return photos, D, r.ravel() - Wf @ (vinv @ part["g"])

    # -- the update ------------------------------------------------------------------------------
    def update(self, rays_on=(), rays_off=(), control_on=(), control_off=(), geodetic_on=(),
               geodetic_off=(), relinearize=0, drop_undetermined=False, _extra_items=()):
        """Switch observations on/off (indices into problem.rays / control / geodetic) and
        update the solution and cofactors; returns an :class:`UpdateReport`."""
        t0 = time.perf_counter()
        prob = self.problem
        rays_on, rays_off = _idx(rays_on), _idx(rays_off)
        control_on, control_off = _idx(control_on), _idx(control_off)
        geodetic_on, geodetic_off = _idx(geodetic_on), _idx(geodetic_off)
        rays_on = rays_on[~prob.rays.active[rays_on]]
        rays_off = rays_off[prob.rays.active[rays_off]]
        control_on = control_on[~prob.control.active[control_on]]
        control_off = control_off[prob.control.active[control_off]]
        report = UpdateReport(len(rays_on), len(rays_off), len(control_on), len(control_off))
        if prob.geodetic is not None:
            geodetic_on = geodetic_on[~prob.geodetic.active[geodetic_on]]
            geodetic_off = geodetic_off[prob.geodetic.active[geodetic_off]]
            report.geodetic_changed = len(geodetic_on) + len(geodetic_off)
        elif len(geodetic_on) or len(geodetic_off):
            raise InputError("GEODETIC", "the adjustment has no geodetic observations")
        points = np.unique(np.r_[prob.rays.point[np.r_[rays_on, rays_off].astype(int)],
                                 prob.control.point[np.r_[control_on, control_off].astype(int)]]
                           ).astype(int)
        changes = self._cluster_changes(geodetic_on, geodetic_off) if report.geodetic_changed else ([], 0.0)
        net = points[self.in_cluster[points]]        # points of geodetic networks
        points = points[~self.in_cluster[points]]
        net_rays = np.r_[rays_on, rays_off].astype(int)
        net_rays = net_rays[self.in_cluster[prob.rays.point[net_rays]]]
        reason = ("geodetic observations that connect points of different networks (or new points "
                  "to one) changed" if changes is None else
                  "control of points tied by geodetic observations changed"
                  if self.in_cluster[prob.control.point[np.r_[control_on, control_off].astype(int)]].any() else
                  "image measurements of network points in photos that did not see their network"
                  if not self._rays_in_network_photos(net_rays) else
                  "a fixed control point was switched on away from its given coordinates"
                  if self._moves_fixed(control_on) else "")
        if reason:
            self._set_flags(rays_on, rays_off, control_on, control_off, geodetic_on, geodetic_off)
            try:
                self._readjust(reason, report, max(relinearize, 1), converge=True)
            except Exception:     # nothing applied: the flags as they were
                self._set_flags(rays_off, rays_on, control_off, control_on, geodetic_off, geodetic_on)
                raise
            report.seconds = time.perf_counter() - t0
            return report
        cluster_changes, geo_lpl = changes
        old = {p: self._point_part(p) for p in np.r_[points, net]}
        self._set_flags(rays_on, rays_off, control_on, control_off, geodetic_on, geodetic_off)
        new = {p: self._point_part(p) for p in np.r_[points, net]}
        try:
            clusters = [self._cluster_part(acc) for acc in
                        self._network_changes(cluster_changes, net, old, new)]
            for p in points:
                if not new[p]["empty"] and not new[p]["determined"]:
                    if not drop_undetermined:
                        raise UndeterminedError(
                            f"switching these observations off would leave point "
                            f"{prob.points.ids[p]} undetermined (its remaining observations do not "
                            "fix it); switch its other observations off too, or let it go with "
                            "them (drop undetermined points)")
                    report.dropped_points.append(str(prob.points.ids[p]))
                elif new[p]["empty"] and not old[p]["empty"]:
                    report.left_points.append(str(prob.points.ids[p]))
            items = (self._point_items(points, old, new) + [c["item"] for c in clusters if c["item"]]
                     + list(_extra_items))
            self._woodbury(items, report)
        except Exception:
            self._set_flags(rays_off, rays_on, control_off, control_on, geodetic_off, geodetic_on)
            raise
        self._commit_clusters(clusters, geo_lpl, len(geodetic_on) - len(geodetic_off), net, old, new)
        self._commit_points(points, old, new, clusters)
        report.drift = self._drift()
        why = (f"{self.chain_rank} accumulated correction ranks" if self.chain_rank > MAX_CHAIN_RANK else
               f"accuracy: relative residual {report.drift:.1e} of the reduced normal equations"
               if report.drift > DRIFT_TOL else "")
        if why:
            if self.grown:     # the reduced structure does not know the new observations
                self._readjust(why + " after additions", report, max(relinearize, 1), converge=True)
                relinearize = 0
            else:
                self._refactor(report, why)
        if relinearize:
            self._readjust(f"RELINEARIZE = {relinearize}", report, relinearize, converge=False)
        report.seconds = time.perf_counter() - t0
        return report

    def add(self, rays=None, control=None, photos=None, relinearize=0):
        """Observations that are not in the problem yet (engine.sequential.extend.NewRays, NewControl,
        NewPhotos): appended, linearized at the base, then switched on by :meth:`update`.
        New points join with their rays (a point they do not determine yet, e.g. seen in one
        photo, waits switched on but outside the adjustment: report.dropped_points); a new photo
        is first oriented by resection on the block's points, then joins the reduced system as
        a border whose placeholder its rays replace in the same Woodbury correction (refused,
        nothing added, if its rays do not determine it). Returns the :class:`UpdateReport`."""
        from ..sequential.extend import extend_problem
        prob = self.problem
        saved = dict(self.__dict__, chain=list(self.chain))
        saved_problem = {name: dict(vars(getattr(prob, name)))
                         for name in ("photos", "points", "rays", "control")}
        saved_kind = prob.points.kind.copy()
        saved_excluded = list(prob.excluded_points)
        m_old = self.m
        new = extend_problem(prob, rays, control, photos)
        try:
            if self.structure.cluster_groups:
                return self._add_by_readjusting(new, relinearize)
            extra = self._grow_photos(new.photos, new.rays) if len(new.photos) else []
            self._grow(m_old, new.rays, new.control)
            return self.update(rays_on=new.rays, control_on=new.control, relinearize=relinearize,
                               drop_undetermined=True, _extra_items=extra)
        except Exception:      # nothing added: the block and the problem as they were
            self.__dict__.clear()
            self.__dict__.update(saved)
            for name, fields_ in saved_problem.items():
                vars(getattr(prob, name)).update(fields_)
            prob.points.kind = saved_kind
            prob.excluded_points = saved_excluded
            raise

    def _add_by_readjusting(self, new, relinearize):
        """Additions in a block with geodetic networks: the networks' eliminations follow the
        block's structure, which does not know the new observations: a warm re-adjustment."""
        t0 = time.perf_counter()
        prob = self.problem
        report = UpdateReport(rays_on=len(new.rays), control_on=len(new.control))
        start = self.state()
        start.points = np.r_[start.points, np.full((new.n_points, 3), np.nan)]
        start.centres = np.r_[start.centres, prob.photos.centre[new.photos]]
        start.angles = np.r_[start.angles, prob.photos.angles[new.photos]]
        self._set_flags(new.rays, [], new.control, [], [], [])
        self._readjust("new observations in a block with geodetic networks", report,
                       max(relinearize, 1), converge=True, start=start)
        report.seconds = time.perf_counter() - t0
        return report

    def _grow_photos(self, photos, ray_idx):
        """New photos: oriented by resection on the block's current points, appended to the
        ordering as a border with the placeholder block C (the median of the photos' diagonal
        normal blocks: the same scale); returns the Woodbury items that remove C again."""
        from ..solve.resection import resect_photos
        prob = self.problem
        t = len(photos)
        cur = self.state()
        n_old = self.n
        # resection on points with a position now (not new, not left)
        known = ray_idx[(prob.rays.point[ray_idx] < self.m) & np.isin(prob.rays.photo[ray_idx], photos)]
        known = known[~self.left[prob.rays.point[known]]]
        cur.centres = np.r_[cur.centres, prob.photos.centre[photos]]
        cur.angles = np.r_[cur.angles, prob.photos.angles[photos]]
        cur.points = np.where(np.isnan(cur.points), 0.0, cur.points)
        centres, angles = resect_photos(prob, cur, photos, known)
        base = self.base.state.copy()
        base.centres = np.r_[base.centres, centres]
        base.angles = np.r_[base.angles, angles]
        level = prob.frame.level_rotations(centres)
        self.lin = replace(self.lin, photo_level=np.r_[self.lin.photo_level, level])
        self.base = replace(self.base, state=base, linearization=self.lin)
        diag = np.median(np.einsum("nii->ni", self.U[:n_old]), axis=0)
        c_block = np.diag(diag)
        self.n = n = n_old + t
        st = copy.copy(self.structure)
        st.n_photos, st.size = n, 6 * n
        st.pos = np.r_[st.pos, len(st.pos) + np.arange(t)]
        self.structure = st
        self.chain = self.chain + [("border", np.kron(np.eye(t), np.linalg.inv(c_block)),
                                    np.kron(np.eye(t), c_block))]
        self.r = np.r_[self.r, np.zeros(6 * t)]
        self.dx_photo = np.r_[self.dx_photo, np.zeros((t, 6))]
        self.U = np.r_[self.U, np.zeros((t, 6, 6))]
        self.g_photo = np.r_[self.g_photo, np.zeros((t, 6))]
        self.q_photo = np.r_[self.q_photo, np.broadcast_to(np.linalg.inv(c_block), (t, 6, 6))]
        self.n_unk += 6 * t
        self.grown = True
        return [(np.array([j]), -c_block, np.zeros((1, 6))) for j in photos]

    def _grow(self, m_old, ray_idx, ctrl_idx):
        """Arrays of the block extended by appended rays, control rows and points."""
        from ..solve.intersection import intersect_points, intersect_with_height
        from ..linearize.normals import linearize
        from ..problem.model import ControlObservations, ImageObservations
        prob, lin = self.problem, self.lin
        self.m = m = len(prob.points.ids)
        n_new = m - m_old
        base = self.base.state.copy()
        if n_new:
            cur = self.state()
            mask = np.zeros(len(prob.rays.photo), dtype=bool)
            mask[ray_idx] = True
            approx = intersect_points(prob, cur.centres, cur.angles, mask, prob.frame)[m_old:]
            lost = np.flatnonzero(np.isnan(approx).any(axis=1))
            if len(lost):    # seen once: on its ray at the block's median height
                first = np.full(m, -1)
                first[prob.rays.point[ray_idx][::-1]] = ray_idx[::-1]
                up = float(np.nanmedian(base.points[:, 2]))
                approx[lost] = intersect_with_height(prob, cur.centres, cur.angles,
                                                     first[m_old + lost], up, prob.frame)
            ctrl = prob.control
            on_new = ctrl_idx[(ctrl.point[ctrl_idx] >= m_old) & (ctrl.kind[ctrl_idx] == KIND_FULL)]
            approx[ctrl.point[on_new] - m_old] = ctrl.xyz[on_new]
            base.points = np.r_[base.points, approx]
        r = prob.rays
        sub = replace(prob, rays=ImageObservations(r.photo[ray_idx], r.point[ray_idx], r.xy[ray_idx],
                                                   r.sigma[ray_idx], np.ones(len(ray_idx), bool)),
                      control=ControlObservations(np.zeros(0, int), np.zeros(0, int), np.zeros((0, 3)),
                                                  np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, bool)))
        new = linearize(sub, base, np.ones((len(ray_idx), 2)), np.zeros((0, 3)), prob.frame)
        point_level = np.r_[lin.point_level, new.point_level[m_old:]]
        c = prob.control
        ctrl_res = np.einsum("gij,gj->gi", point_level[c.point[ctrl_idx]],
                             c.xyz[ctrl_idx] - base.points[c.point[ctrl_idx]])
        self.lin = lin = replace(
            lin, point_level=point_level, predicted=np.r_[lin.predicted, new.predicted],
            residual=np.r_[lin.residual, new.residual], jac_photo=np.r_[lin.jac_photo, new.jac_photo],
            jac_point=np.r_[lin.jac_point, new.jac_point],
            weight=np.r_[lin.weight, np.zeros((len(ray_idx), 2))],
            control_residual=np.r_[lin.control_residual, ctrl_res],
            control_weight=np.r_[lin.control_weight, np.zeros((len(ctrl_idx), 3))])
        self.base = replace(self.base, state=base, linearization=lin)
        k_new = len(ray_idx)
        self.ray_w = 1.0 / r.sigma ** 2
        self.W = np.r_[self.W, np.zeros((k_new, 6, 3))]
        self.Y = np.r_[self.Y, np.zeros((k_new, 6, 3))]
        eye = np.broadcast_to(np.eye(3), (n_new, 3, 3))
        self.V, self.v_inv = np.r_[self.V, eye], np.r_[self.v_inv, eye]
        self.g_point = np.r_[self.g_point, np.zeros((n_new, 3))]
        self.vg = np.r_[self.vg, np.zeros((n_new, 3))]
        self.left = np.r_[self.left, np.ones(n_new, dtype=bool)]
        self.fixed = np.r_[self.fixed, np.zeros((n_new, 3), dtype=bool)]
        self.in_cluster = np.r_[self.in_cluster, np.zeros(n_new, dtype=bool)]
        self.q_point = np.r_[self.q_point, np.full((n_new, 3, 3), np.nan)]
        self.dx_point = np.r_[self.dx_point, np.zeros((n_new, 3))]
        self._index_observations()
        self._build_y_operator()
        self._geodetic_lin = None
        self.grown = True

    def _moves_fixed(self, control_on):
        """Whether switching on ``control_on`` imposes fixed components (sigma 0) the base
        linearization does not satisfy: a fixed component is a jump, not a linear update."""
        ctrl = self.problem.control
        if not len(control_on):
            return False
        comp = np.array([KIND_COMPONENTS.get(k, (False,) * 3) for k in ctrl.kind[control_on]], dtype=bool)
        fix = comp & (ctrl.sigma[control_on] <= 0)
        return bool(np.any(np.abs(self.lin.control_residual[control_on][fix]) > 1e-9))

    def _set_flags(self, rays_on, rays_off, control_on, control_off, geodetic_on, geodetic_off):
        prob = self.problem
        prob.rays.active[rays_on] = True
        prob.rays.active[rays_off] = False
        prob.control.active[control_on] = True
        prob.control.active[control_off] = False
        if prob.geodetic is not None:
            prob.geodetic.active[geodetic_on] = True
            prob.geodetic.active[geodetic_off] = False

    def _drift(self):
        """|S dx - r| / |r| of the photo corrections against the current reduced system: how
        far the chain of corrections has drifted from the system it stands for."""
        x = self.structure.to_ordered(self.dx_photo)
        scale = max(float(np.linalg.norm(self.r)), 1e-300)
        return float(np.linalg.norm(self._multiply(x) - self.r)) / scale

    def _point_items(self, points, old, new):
        """(photos, D, dr) of the change of every point's contribution to the reduced system."""
        items = []
        for p in points:
            ph0, d0, r0 = self._contribution(old[p])
            ph1, d1, r1 = self._contribution(new[p])
            photos = np.union1d(ph0, ph1)
            k = len(photos)
            D = np.zeros((6 * k, 6 * k))
            dr = np.zeros((k, 6))
            i0, i1 = np.searchsorted(photos, ph0), np.searchsorted(photos, ph1)
            j0 = (i0[:, None] * 6 + np.arange(6)).ravel()
            j1 = (i1[:, None] * 6 + np.arange(6)).ravel()
            D[np.ix_(j1, j1)] += d1
            D[np.ix_(j0, j0)] -= d0
            dr[i1] += r1.reshape(-1, 6)
            dr[i0] -= r0.reshape(-1, 6)
            items.append((photos, D, dr))
        return items

    def _woodbury(self, items, report):
        """One Woodbury correction for the changes (photos, D, dr) of points and clusters."""
        st = self.structure
        cols, lams = [], []
        dr = np.zeros((self.n, 6))
        for photos, D, d in items:
            k = len(photos)
            np.add.at(dr, photos, d)
            lam, F = np.linalg.eigh(0.5 * (D + D.T))
            keep = np.abs(lam) > EIG_TOL * max(np.abs(lam).max(initial=0.0), 1e-300)
            if not keep.any():
                continue
            Ufull = np.zeros((self.n, 6, int(keep.sum())))
            Ufull[photos] = F[:, keep].reshape(k, 6, -1)
            cols.append(st.to_ordered(Ufull))
            lams.append(lam[keep])
        self.r = self.r + st.to_ordered(dr)
        if not cols:
            return
        Uo = np.concatenate(cols, axis=1)
        lam = np.concatenate(lams)
        K = self._solve(Uo)
        # M = L^-1 + U'K in the congruent, well-scaled form Ms = |L|^1/2 M |L|^1/2 =
        # sign(L) + |L|^1/2 U'K |L|^1/2 (same inertia; eigenvalues of order 1 whatever the
        # spread of L): S+ is positive definite iff Ms has as many negative eigenvalues as L
        sq = np.sqrt(np.abs(lam))
        Ms = np.diag(np.sign(lam)) + sq[:, None] * (Uo.T @ K) * sq[None, :]
        Ms = 0.5 * (Ms + Ms.T)
        mev = np.linalg.eigvalsh(Ms)
        if np.count_nonzero(mev < 0) != np.count_nonzero(lam < 0) or np.abs(mev).min() < 1e-9:
            self.r = self.r - st.to_ordered(dr)
            raise UndeterminedError(
                "switching these observations off would leave the block undetermined (photos "
                "without enough rays, or the datum lost); the update was not applied")
        minv = sq[:, None] * np.linalg.inv(Ms) * sq[None, :]
        self.chain.append(("woodbury", K, minv, Uo, lam))
        self.chain_rank += len(lam)
        report.rank = len(lam)
        # photo cofactors: Q_j -= K_j M^-1 K_j', and the blocks of S^-1 at the photo-pair
        # slots (what the observation statistics need) the same way
        lam_m, F = np.linalg.eigh(0.5 * (minv + minv.T))
        Kp = st.from_ordered(K @ F)                                # (n, 6, q)
        self.q_photo -= np.matmul(Kp * lam_m, np.swapaxes(Kp, 1, 2))
        if self.z_slots is not None and not self.grown:
            kpos = (K @ F).reshape(self.n, 6, -1)                  # rows in ordering positions
            self.z_slots -= np.matmul(kpos[st.slot_rows] * lam_m, np.swapaxes(kpos[st.slot_cols], 1, 2))
        self._k_minv = (K, minv)

    def _commit_points(self, points, old, new, clusters=()):
        """Point blocks of the changed points, then solution and cofactors of all points (and
        of the changed clusters, whose blocks :meth:`_commit_clusters` has set)."""
        rays = self.problem.rays
        for p in points:
            part = new[p]
            mine = self._rays_of(p)
            self.W[mine] = 0.0
            for prt, sign in ((old[p], -1.0), (part, 1.0)):
                if prt["determined"] and len(prt["rays"]):   # the photo blocks, for refactorizing
                    np.add.at(self.U, rays.photo[prt["rays"]], sign * prt["U"])
                    np.add.at(self.g_photo, rays.photo[prt["rays"]], sign * prt["gph"])
            # a point that is not determined takes no part: neither its observations nor its
            # unknowns count
            self.lpl += _counted(part, "lpl") - _counted(old[p], "lpl")
            self.n_obs += _counted(part, "n_obs") - _counted(old[p], "n_obs")
            self.n_unk += _unknowns(part) - _unknowns(old[p])
            self.fixed[p] = part["fixed"]
            self.gvg -= float(self.g_point[p] @ self.vg[p])
            self.vg[p] = 0.0
            if part["empty"] or not part["determined"]:
                self.left[p] = True
                self.V[p] = np.eye(3)
                self.v_inv[p] = np.eye(3)
                self.g_point[p] = 0.0
                continue
            self.left[p] = False
            self.W[part["rays"]] = part["W"]
            self.V[p] = part["V"]
            self.g_point[p] = part["g"]
            self.v_inv[p] = np.linalg.inv(part["V"])
            self.vg[p] = self.v_inv[p] @ self.g_point[p]
            self.gvg += float(self.g_point[p] @ self.vg[p])
        changed = self._all_rays(points)
        self.Y[changed] = np.matmul(self.W[changed], self.v_inv[rays.point[changed]])
        self._yt.data[self._y_pos[changed].ravel()] = self.Y[changed].ravel()
        self.dx_photo = self.structure.from_ordered(self._solve(self.r))
        if hasattr(self, "_k_minv"):
            K, minv = self._k_minv
            del self._k_minv
            self._downdate_untouched(K, minv)
        self._update_points()
        self._recompute_touched(points)
        self._recompute_clusters(clusters)

    # -- geodetic clusters ---------------------------------------------------------------------
    def _geodetic_base(self):
        """(A, residual) of the geodetic observations at the base linearization (raw)."""
        if self._geodetic_lin is None:
            from ..linearize.geodetic_block import linearize_geodetic
            s = self.base.state
            resid, A = linearize_geodetic(self.problem.geodetic, s.points, s.orient, self.problem.frame,
                                          self.lin.point_level)
            self._geodetic_lin = (A.tocsr(), resid)
        return self._geodetic_lin

    def _cluster_changes(self, on, off):
        """engine.sequential.clusters.cluster_changes for this block, or None (re-adjust)."""
        from ..sequential.clusters import cluster_changes
        st = self.structure
        if st.clusters is None or self.grown:
            return None
        A, resid = self._geodetic_base()
        fixed_unknown = np.zeros(len(st.clusters.unknown_cluster), dtype=bool)
        fixed_unknown[:3 * self.m] = self.fixed.ravel()
        return cluster_changes(self.problem.geodetic, on, off, A, resid, st, fixed_unknown)

    def _rays_in_network_photos(self, rays):
        """Whether every ray (of network points) is in a photo its network's block couples to."""
        st = self.structure
        cl = st.clusters
        for a in rays:
            c = cl.of_point[self.problem.rays.point[a]]
            g = st.cluster_groups[st.cluster_group_of[c]]
            if not g.n or self.problem.rays.photo[a] not in g.photos[st.cluster_pos_in[c]]:
                return False
        return True

    def _network_changes(self, geodetic, net, old, new):
        """Per changed network: the change of its block (dVC, dgC), of its photo couplings
        (dWC) and of the photos' own blocks (dU, dgph), from geodetic changes (ClusterChange)
        and from the image measurements of its points (old/new parts of ``net``)."""
        st = self.structure
        cl, m = st.clusters, self.m
        rays = self.problem.rays
        acc = {}

        def entry(c):
            if c not in acc:
                k, pos = int(st.cluster_group_of[c]), int(st.cluster_pos_in[c])
                g = st.cluster_groups[k]
                acc[c] = dict(k=k, pos=pos, dVC=np.zeros((g.u, g.u)), dgC=np.zeros(g.u),
                              dWC=np.zeros((g.n, 6, g.u)), dU=np.zeros((g.n, 6, 6)),
                              dgph=np.zeros((g.n, 6)), lpl=0.0, n_obs=0)
            return acc[c]
        for ch in geodetic:
            e = entry(int(st.cluster_groups[ch.group].clusters[ch.pos]))
            e["dVC"] += ch.dN
            e["dgC"] += ch.dg
        for p in net:
            e = entry(int(cl.of_point[p]))
            loc = cl.point_local[p] + np.arange(3)
            photos = st.cluster_groups[e["k"]].photos[e["pos"]]
            order = np.argsort(photos)
            for part, sign in ((old[p], -1.0), (new[p], 1.0)):
                e["dVC"][np.ix_(loc, loc)] += sign * part["V"]
                e["dgC"][loc] += sign * part["g"]
                e["lpl"] += sign * part["lpl"]
                e["n_obs"] += int(sign) * part["n_obs"]
                slot = order[np.searchsorted(photos[order], rays.photo[part["rays"]])] if len(photos) else []
                if len(part["rays"]):
                    np.add.at(e["dWC"], (slot, slice(None), slice(loc[0], loc[0] + 3)), sign * part["W"])
                    np.add.at(e["dU"], slot, sign * part["U"])
                    np.add.at(e["dgph"], slot, sign * part["gph"])
        return list(acc.values())

    def _cluster_part(self, e):
        """New blocks of a changed network and the change of its contribution to the reduced
        system, (photos, D, dr): the photos' own blocks dU, and
        -WC' VC^-1 WC, -WC' VC^-1 gC (old -> new)."""
        k, pos = e["k"], e["pos"]
        g = self.structure.cluster_groups[k]
        vc_old, g_old = self.VC[k][pos], self.gC[k][pos]
        vc_new, g_new = vc_old + e["dVC"], g_old + e["dgC"]
        ev = np.linalg.eigvalsh(0.5 * (vc_new + vc_new.T))
        if ev[0] <= 1e-9 * max(ev[-1], 1e-300):
            cl = self.structure.clusters
            ids = self.problem.points.ids[np.flatnonzero(cl.of_point == g.clusters[pos])]
            raise UndeterminedError(
                "switching these observations off would leave points "
                + ", ".join(str(i) for i in ids[:8]) + " (tied by geodetic observations) "
                "undetermined; the update was not applied")
        inv_old, inv_new = self.vc_inv[k][pos], np.linalg.inv(vc_new)
        item, wc_new = None, None
        if g.n:
            wc_old = self.WC[k][pos]
            wc_new = wc_old + e["dWC"]
            wo, wn = wc_old.reshape(6 * g.n, g.u), wc_new.reshape(6 * g.n, g.u)
            D = wo @ inv_old @ wo.T - wn @ inv_new @ wn.T
            D4 = D.reshape(g.n, 6, g.n, 6)
            D4[np.arange(g.n), :, np.arange(g.n), :] += e["dU"]
            dr = (e["dgph"].ravel() + wo @ (inv_old @ g_old) - wn @ (inv_new @ g_new)).reshape(g.n, 6)
            item = (g.photos[pos], D, dr)
        return dict(e=e, VC=vc_new, inv=inv_new, gC=g_new, WC=wc_new, item=item)

    def _commit_clusters(self, clusters, dlpl, dn_obs, net=(), old=None, new=None):
        rays = self.problem.rays
        for c in clusters:
            k, pos = c["e"]["k"], c["e"]["pos"]
            g_old, inv_old = self.gC[k][pos], self.vc_inv[k][pos]
            self.gvg += float(c["gC"] @ c["inv"] @ c["gC"] - g_old @ inv_old @ g_old)
            self.VC[k][pos], self.vc_inv[k][pos], self.gC[k][pos] = c["VC"], c["inv"], c["gC"]
            if c["WC"] is not None:
                self.WC[k][pos] = c["WC"]
            self.lpl += c["e"]["lpl"]
            self.n_obs += c["e"]["n_obs"]
        for p in net:          # the photos' own blocks and the rays' couplings, for refactorizing
            mine = self._rays_of(p)
            self.W[mine] = 0.0
            self.W[new[p]["rays"]] = new[p]["W"]
            for part, sign in ((old[p], -1.0), (new[p], 1.0)):
                if len(part["rays"]):
                    np.add.at(self.U, rays.photo[part["rays"]], sign * part["U"])
                    np.add.at(self.g_photo, rays.photo[part["rays"]], sign * part["gph"])
        self.lpl += dlpl
        self.n_obs += dn_obs

    def _recompute_clusters(self, clusters):
        """Q_c = VC^-1 + Y' S^-1 Y, Y = WC VC^-1 (per photo), for the changed clusters."""
        st, m = self.structure, self.m
        for c in clusters:
            k, pos = c["e"]["k"], c["e"]["pos"]
            g = st.cluster_groups[k]
            q = c["inv"].copy()
            if g.n:
                y = self.WC[k][pos] @ c["inv"]                               # (n, 6, u)
                E = np.zeros((self.n, 6, g.u))
                E[g.photos[pos]] = y
                X = st.from_ordered(self._solve(st.to_ordered(E)))
                q += np.einsum("nia,nib->ab", E, X)
            unk = g.unknowns[pos]
            pt = np.flatnonzero(unk < 3 * m)
            for a in range(0, len(pt), 3):
                p = unk[pt[a]] // 3
                self.q_point[p] = q[np.ix_(pt[a:a + 3], pt[a:a + 3])]
                if self.fixed[p].any():
                    f = self.fixed[p]
                    self.q_point[p][f[:, None] | f[None, :]] = 0.0
            sets = np.flatnonzero(unk >= 3 * m)
            self.q_sets[unk[sets] - 3 * m] = q[sets, sets]

    def _all_rays(self, points):
        return np.concatenate([self._rays_of(p) for p in points]) if len(points) else np.zeros(0, int)

    def _downdate_untouched(self, K, minv):
        """Q_p -= T_p M^-1 T_p' for every point (the changed ones are recomputed after)."""
        st = self.structure
        lam, F = np.linalg.eigh(0.5 * (minv + minv.T))
        G = (self._yt @ (K @ F)).reshape(self.m, 3, -1)                  # T_p F
        self.q_point -= np.matmul(G * lam, np.swapaxes(G, 1, 2))
        if self.ray_aqa is not None:
            # A Q A' of a ray (j, p) changes by -(B K_j - C T_p) M^-1 (B K_j - C T_p)' (the
            # rays of changed points are recomputed after)
            rays, lin = self.problem.rays, self.lin
            kp = st.from_ordered(K @ F)                                  # (n, 6, q)
            g = (np.einsum("kij,kjq->kiq", lin.jac_photo, kp[rays.photo])
                 - np.einsum("kij,kjq->kiq", lin.jac_point, G[rays.point]))
            self.ray_aqa -= np.einsum("kiq,q,kjq->kij", g, lam, g)
        if not st.cluster_groups:
            return
        m = self.m
        Kp = st.from_ordered(K @ F)
        for k, g in enumerate(st.cluster_groups):
            if not g.n:
                continue
            y = np.matmul(self.WC[k], self.vc_inv[k][:, None])              # (P, n, 6, u)
            tc = np.einsum("pasu,pasq->puq", y, Kp[g.photos])              # (P, u, q)
            unk = g.unknowns
            n_pts = int(np.count_nonzero(unk[0] < 3 * m)) // 3
            for lp in range(0, 3 * n_pts, 3):
                t = tc[:, lp:lp + 3]
                self.q_point[unk[:, lp] // 3] -= np.einsum("piq,q,pjq->pij", t, lam, t)
            for ls in range(3 * n_pts, g.u):
                t = tc[:, ls]
                self.q_sets[unk[:, ls] - 3 * m] -= np.einsum("pq,q,pq->p", t, lam, t)

    def _recompute_touched(self, points):
        """Q_p = V_p^-1 + Y_p' S^-1 Y_p for the points whose own blocks changed (one solve
        with three right-hand sides per point)."""
        rays = self.problem.rays
        st = self.structure
        live = [p for p in points if not self.left[p]]
        self.q_point[[p for p in points if self.left[p]]] = np.nan
        if self.ray_aqa is not None:
            for p in points:
                if self.left[p]:
                    self.ray_aqa[self._rays_of(p)] = np.nan
        if not live:
            return
        E = np.zeros((self.n, 6, 3 * len(live)))
        for i, p in enumerate(live):
            mine = self._rays_of(p)
            mine = mine[rays.active[mine]]
            np.add.at(E[:, :, 3 * i:3 * i + 3], rays.photo[mine], self.Y[mine])
        X = st.from_ordered(self._solve(st.to_ordered(E)))               # (n, 6, 3t)
        for i, p in enumerate(live):
            e, x = E[:, :, 3 * i:3 * i + 3], X[:, :, 3 * i:3 * i + 3]
            self.q_point[p] = self.v_inv[p] + np.einsum("nia,nib->ab", e, x)
            if self.fixed[p].any():
                f = self.fixed[p]
                self.q_point[p][f[:, None] | f[None, :]] = 0.0
            if self.ray_aqa is not None:
                # Q_jp = -[S^-1 Y]_jp for the point's rays, then A Q A' from scratch
                mine = self._rays_of(p)
                lin = self.lin
                qjp = -x[rays.photo[mine]]                               # (r, 6, 3)
                B, C = lin.jac_photo[mine], lin.jac_point[mine]
                cross = B @ qjp @ np.swapaxes(C, 1, 2)
                self.ray_aqa[mine] = (B @ self.q_photo[rays.photo[mine]] @ np.swapaxes(B, 1, 2)
                                      + C @ self.q_point[p] @ np.swapaxes(C, 1, 2)
                                      + cross + np.swapaxes(cross, 1, 2))

    def _point_constants(self):
        """V_p^-1 g_p of the single points and the terms of v'Pv that do not depend on the
        photos: sum g_p' V_p^-1 g_p (+ the clusters')."""
        st = self.structure
        single = st.singles & ~self.left
        self.vg = np.matmul(self.v_inv, self.g_point[:, :, None])[:, :, 0]
        self.vg[~single] = 0.0
        self.gvg = float(np.sum(self.g_point * self.vg))
        for k, g in enumerate(st.cluster_groups):
            self.gvg += float(np.einsum("pi,pij,pj->", self.gC[k], self.vc_inv[k], self.gC[k]))

    def _update_points(self):
        """Point (and set) corrections from the photo corrections, and v'Pv."""
        st = self.structure
        rays = self.problem.rays
        x = st.to_ordered(self.dx_photo)
        if st.cluster_groups:
            nm = replace(self.base.normals, W=self.W, g_point=self.g_point, gC=self.gC, WC=self.WC)
            self.dx_point, self.dx_sets = back_substitute(nm, (self.v_inv, self.vc_inv), self.dx_photo,
                                                          rays.photo, st, self.problem.n_sets)
        else:
            # dx_p = V_p^-1 g_p - sum_a Y_a' dx_j(a): one sparse product
            self.dx_point = self.vg - (self._yt @ x).reshape(self.m, 3)
            self.dx_sets = np.zeros(self.problem.n_sets)
        self.dx_point[self.left] = 0.0
        self.vpv = float(self.lpl - self.r @ x - self.gvg)

    def _refactor(self, report, reason):
        """Reduced system formed and factored anew from the current blocks (same linearization)."""
        st = self.structure
        V = self.V.copy()
        V[self.left] = np.eye(3)
        nm = replace(self.base.normals, U=self.U, W=self.W, g_photo=self.g_photo,
                     g_point=self.g_point, V=V, VC=self.VC or None, gC=self.gC or None,
                     WC=self.WC or None)
        mat, rhs, inverses = reduce_points(st, nm, self.problem.rays.point)
        self.factor = mat.cholesky()
        self.factor_size = st.size
        self.chain, self.chain_rank = [], 0
        z = self.factor.selected_inverse()
        self.q_photo = photo_cofactors(st, z)
        q, q_sets = point_cofactors(st, z, inverses, nm, self.fixed, self.problem.n_sets)
        q[self.left] = np.nan
        self.q_point, self.q_sets = q, q_sets
        # the current system's factorization: what statistics of the result need
        self.base = replace(self.base, normals=nm, selected_inverse=z, inverses=inverses,
                            factor=self.factor, slot_inverse=None)
        self.z_slots = slot_blocks(st, z).copy()
        report.method = "refactorized"
        report.reason = reason

    def relinearize(self, reason, iterations=1, converge=False):
        """Gauss-Newton from the current state with the current active observations: one
        iteration (or ``iterations``), or to convergence with ``converge``; the system is
        factorized anew, so the statistics are current afterwards. An UpdateReport."""
        report = UpdateReport()
        self._readjust(reason, report, iterations, converge)
        return report

    def solve(self, b):
        """S^-1 b for the current reduced camera system (the factor and its chain of
        sequential corrections), b ordered as the reduced system, (6n,) or (6n, q)."""
        return self._solve(b)

    def _readjust(self, reason, report, iterations, converge, start=None):
        """Gauss-Newton from the current state (or ``start``) with the current active
        observations."""
        opts = replace(self.options, max_iterations=max(int(iterations), 1) if not converge
                       else self.options.max_iterations, require_convergence=converge)
        result = adjust(self.problem, opts, start=self.state() if start is None else start)
        self._rebase(self.problem, result)
        report.method = "re-adjusted" if converge else report.method
        report.reason = (report.reason + "; " if report.reason else "") + reason
        report.relinearized = len(result.iterations)

    # -- results -----------------------------------------------------------------------------------
    def state(self):
        lin = self.lin
        s = _apply_step(self.base.state, lin.photo_level, lin.point_level, self.dx_photo,
                        self.dx_point, self.dx_sets)
        s.points[self.left] = np.nan
        return s

    @property
    def statistics_current(self):
        """Whether :meth:`result` carries what the observation statistics need of the current
        system: the blocks of S^-1 at the photo-pair slots (downdated with every correction),
        the current normal blocks; not after additions (the structure does not know them)."""
        return self.z_slots is not None and not self.grown

    @property
    def dof(self):
        return self.n_obs - self.n_unk

    @property
    def sigma0(self):
        return float(np.sqrt(max(self.vpv, 0.0) / self.dof)) if self.dof > 0 else float("nan")

    def result(self):
        """A :class:`BlockResult` of the current adjustment (for engine.files.output)."""
        lin = self.lin
        rays = self.problem.rays
        dxp = self.dx_photo[rays.photo]
        dxq = self.dx_point[rays.point]
        ray_res = (lin.residual - np.einsum("kij,kj->ki", lin.jac_photo, dxp)
                   - np.einsum("kij,kj->ki", lin.jac_point, dxq))
        ctrl_res = lin.control_residual - self.dx_point[self.problem.control.point]
        if self.options.variance_factor == "a-priori" or self.dof <= 0:
            factor, source = 1.0, "a-priori"
        else:
            factor, source = self.sigma0 ** 2, "a-posteriori"
        orient_sd = np.sqrt(np.maximum(factor * self.q_sets, 0.0)) if len(self.q_sets) else self.base.orient_sd
        geo_res = None
        if self.problem.geodetic is not None:
            A, resid = self._geodetic_base()
            geo_res = resid - A @ np.r_[self.dx_point.ravel(), self.dx_sets]
        return replace(
            self.base, state=self.state(), photo_cov=factor * self.q_photo,
            point_cov=factor * self.q_point, ray_residual=ray_res, control_residual=ctrl_res,
            sigma0=self.sigma0, dof=self.dof, n_observations=self.n_obs, n_unknowns=self.n_unk,
            fixed=self.fixed.copy(), absent=self.left.copy(),
            normals=replace(self.base.normals, U=self.U, W=self.W, g_photo=self.g_photo,
                            g_point=self.g_point, V=self.V, VC=self.VC or None, gC=self.gC or None,
                            WC=self.WC or None),
            inverses=(self.v_inv, self.vc_inv),
            slot_inverse=self.z_slots if self.statistics_current else None,
            variance_factor=factor, variance_factor_source=source, orient_sd=orient_sd,
            geodetic_residual=geo_res)


def _counted(part, key):
    return part[key] if part["determined"] else 0


def _unknowns(part):
    return 3 - int(part["fixed"].sum()) if part["determined"] else 0


def _idx(values):
    return np.asarray(list(values) if not isinstance(values, np.ndarray) else values, dtype=np.int64).ravel()
