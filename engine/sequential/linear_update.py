"""The linear update of a sequential block: a :class:`Switch` of observations that stays inside
the base's structure, as one Woodbury correction of the reduced system.

The points whose observations change are formed anew (engine.sequential.points), before and
after; the networks' changes come from engine.sequential.networks; the change of their
contributions is one correction (engine.sequential.factor), which the photo cofactors follow;
then the changed blocks are committed, the photo corrections solved, the untouched points'
cofactors downdated and the changed ones recomputed (engine.sequential.cofactors).
"""
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError, UndeterminedError
from ..linearize.normals import PhotoLinearization, add_photo_observations
from ..reduced.schur import back_substitute_clusters
from . import networks
from .factor import Change, correction_columns
from .points import point_change, point_part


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
    step_in_sigmas: float = None     # RELINEARIZE "auto": the first Gauss-Newton step's largest |dx| / sigma


@dataclass(frozen=True)
class Switch:
    """Observations to switch (indices), only those whose flag changes."""
    rays_on: np.ndarray
    rays_off: np.ndarray
    control_on: np.ndarray
    control_off: np.ndarray
    geodetic_on: np.ndarray
    geodetic_off: np.ndarray
    gnss_on: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    gnss_off: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    imu_on: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    imu_off: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def photo_switches(self):
        """{kind: (on, off)} of the photos' observations that change."""
        return {k: (getattr(self, f"{k}_on"), getattr(self, f"{k}_off")) for k in ("gnss", "imu")
                if len(getattr(self, f"{k}_on")) or len(getattr(self, f"{k}_off"))}

    def apply(self, problem, undo=False):
        """Set the flags (or, with ``undo``, put them back as they were)."""
        on, off = (not undo), undo
        problem.rays.active[self.rays_on] = on
        problem.rays.active[self.rays_off] = off
        problem.control.active[self.control_on] = on
        problem.control.active[self.control_off] = off
        if problem.geodetic is not None:
            problem.geodetic.active[self.geodetic_on] = on
            problem.geodetic.active[self.geodetic_off] = off
        for kind, (turn_on, turn_off) in self.photo_switches().items():
            getattr(problem, kind).active[turn_on] = on
            getattr(problem, kind).active[turn_off] = off

    def points(self, problem):
        """Points whose rays or control rows change."""
        return np.unique(np.r_[problem.rays.point[np.r_[self.rays_on, self.rays_off].astype(int)],
                               problem.control.point[np.r_[self.control_on, self.control_off].astype(int)]]
                         ).astype(int)

    @classmethod
    def of(cls, prob, rays_on, rays_off, control_on, control_off, geodetic_on, geodetic_off,
           gnss_on=(), gnss_off=(), imu_on=(), imu_off=()):
        """The switch of the given indices, less those whose flag is as asked already."""
        photo = {}
        for kind, on, off in (("gnss", gnss_on, gnss_off), ("imu", imu_on, imu_off)):
            on, off = _idx(on), _idx(off)
            obs = getattr(prob, kind)
            if obs is None:
                if len(on) or len(off):
                    raise InputError("PHOTOS", f"the adjustment has no {kind.upper()} observations")
                continue
            photo[f"{kind}_on"], photo[f"{kind}_off"] = on[~obs.active[on]], off[obs.active[off]]
        rays_on, rays_off = _idx(rays_on), _idx(rays_off)
        control_on, control_off = _idx(control_on), _idx(control_off)
        geodetic_on, geodetic_off = _idx(geodetic_on), _idx(geodetic_off)
        if prob.geodetic is not None:
            geodetic_on = geodetic_on[~prob.geodetic.active[geodetic_on]]
            geodetic_off = geodetic_off[prob.geodetic.active[geodetic_off]]
        elif len(geodetic_on) or len(geodetic_off):
            raise InputError("GEODETIC", "the adjustment has no geodetic observations")
        return cls(rays_on[~prob.rays.active[rays_on]], rays_off[prob.rays.active[rays_off]],
                   control_on[~prob.control.active[control_on]], control_off[prob.control.active[control_off]],
                   geodetic_on, geodetic_off, **photo)


def apply_linear(block, sw, points, geodetic, report, drop_undetermined, extra_changes):
    """The Woodbury update of a switch that stays inside the base's structure."""
    prob = block.problem
    geodetic_changes, geodetic_lpl = geodetic
    net = points[block.in_cluster[points]]        # points of geodetic networks
    points = points[~block.in_cluster[points]]
    old = {p: _part(block, p) for p in np.r_[points, net]}
    photo_old = [photo_part(block, kind, np.r_[on, off]) for kind, (on, off) in sw.photo_switches().items()]
    flags_old = {kind: getattr(prob, kind).active.copy() for kind in sw.photo_switches()}
    sw.apply(prob)
    new = {p: _part(block, p) for p in np.r_[points, net]}
    photo_new = [photo_part(block, kind, np.r_[on, off]) for kind, (on, off) in sw.photo_switches().items()]
    try:
        updates = [networks.network_update(block, d)
                   for d in networks.network_deltas(block, geodetic_changes, net, old, new)]
        for p in points:
            if not new[p].empty and not new[p].determined:
                if not drop_undetermined:
                    raise UndeterminedError(
                        f"switching these observations off would leave point "
                        f"{prob.points.ids[p]} undetermined (its remaining observations do not "
                        "fix it); switch its other observations off too, or let it go with "
                        "them (drop undetermined points)")
                report.dropped_points.append(str(prob.points.ids[p]))
            elif new[p].empty and not old[p].empty:
                report.left_points.append(str(prob.points.ids[p]))
        photo_changes = [Change(np.array([j]), u1 - u0, (g1 - g0)[None])
                         for a, b in zip(photo_old, photo_new)
                         for j, u0, u1, g0, g1 in zip(a.photos, a.U, b.U, a.g_photo, b.g_photo)]
        changes = ([point_change(old[p], new[p]) for p in points]
                   + [u.change for u in updates if u.change is not None] + photo_changes + list(extra_changes))
        correction = _correct(block, changes, report)
    except Exception:
        sw.apply(prob, undo=True)
        raise
    networks.commit_networks(block, updates, geodetic_lpl, len(sw.geodetic_on) - len(sw.geodetic_off),
                             net, old, new)
    commit_points(block, points, old, new)
    if block.border is not None:
        block.border.change_points(block, points, old, new)
        for kind, (on, off) in sw.photo_switches().items():
            rows, obs = np.r_[on, off].astype(np.int64), getattr(prob, kind)
            change = (obs.active[rows].astype(float) - flags_old[kind][rows])[:, None] / obs.sigma[rows] ** 2
            block.border.change_photo_observations(block, kind, rows, change)
    for a, b in zip(photo_old, photo_new):
        block.normals.U[a.photos] += b.U - a.U
        block.normals.g_photo[a.photos] += b.g_photo - a.g_photo
        block.lpl += b.lpl - a.lpl
        block.n_obs += b.n_obs - a.n_obs
    block.dx_photo = block.structure.from_ordered(block.solve_photos())
    # the cofactors of every point are made anew by the refactorization that follows a long chain:
    # their downdate (the product of all points' couplings with the correction, rank columns) is
    # then skipped
    refactor_next = correction is not None and block.refactorizes_after()
    if correction is not None and not refactor_next:
        block.cofactors.downdate_untouched(block, correction)
    update_points(block)
    if not refactor_next:
        block.cofactors.recompute_points(block, points)
        networks.recompute_network_cofactors(block, updates)


@dataclass(frozen=True)
class PhotoPart:
    """The blocks that the observations of one kind (GNSS, IMU) give some photos, with their
    current active flags at the base linearization."""
    photos: np.ndarray       # (t,) photo indices
    U: np.ndarray            # (t, 6, 6) J' P J
    g_photo: np.ndarray      # (t, 6) J' P l
    lpl: float
    n_obs: int


def photo_part(block, kind, rows):
    """The :class:`PhotoPart` of the photos that the rows ``rows`` of the photos' observations
    ``kind`` belong to (engine.linearize.normals.add_photo_observations on those photos' rows)."""
    obs, lin = getattr(block.problem, kind), block.lin.photo_obs[kind]
    photos = np.unique(obs.photo[rows])
    mine = np.flatnonzero(np.isin(obs.photo, photos))
    weight = np.where(obs.active[mine, None], 1.0 / obs.sigma[mine] ** 2, 0.0)
    part = PhotoLinearization(np.searchsorted(photos, obs.photo[mine]), lin.residual[mine], lin.jacobian[mine],
                              weight)
    U, g = np.zeros((len(photos), 6, 6)), np.zeros((len(photos), 6))
    add_photo_observations(U, g, part)
    return PhotoPart(photos, U, g, float(np.sum(weight * part.residual ** 2)), int(np.count_nonzero(weight)))


def _part(block, p):
    return point_part(block.problem, block.lin, block.ray_weight, block.index, p)


def _correct(block, changes, report):
    """One Woodbury correction for the changes of points and networks; the photo
    cofactors (and the slot blocks of S^-1) follow it. None when nothing changed S."""
    if block.network_border is not None:      # S and the networks' C together
        return block.network_border.correct_photos(block, changes, report)
    st = block.structure
    U, lam, dr = correction_columns(changes, block.n, st)
    if U is None:
        block.rhs = block.rhs + st.to_ordered(dr)
        return None
    correction = block.factor.correct(U, lam, changes)
    block.rhs = block.rhs + st.to_ordered(dr)
    report.rank = len(lam)
    if not block.refactorizes_after():      # else the refactorization makes them anew
        block.cofactors.correct_photos(st, correction, block.n, not block.grown)
    return correction


def commit_points(block, points, old, new):
    """The changed points' blocks, couplings and counts into the block."""
    rays = block.problem.rays
    nm = block.normals
    for p in points:
        part = new[p]
        nm.W[block.index.rays_of(p)] = 0.0
        for prt, sign in ((old[p], -1.0), (part, 1.0)):
            if prt.determined and len(prt.rays):   # the photo blocks, for refactorizing
                np.add.at(nm.U, rays.photo[prt.rays], sign * prt.U)
                np.add.at(nm.g_photo, rays.photo[prt.rays], sign * prt.g_photo)
        # a point that is not determined takes no part: neither its observations nor its
        # unknowns count
        (lpl1, obs1, unk1), (lpl0, obs0, unk0) = part.counted(), old[p].counted()
        block.lpl += lpl1 - lpl0
        block.n_obs += obs1 - obs0
        block.n_unk += unk1 - unk0
        block.fixed[p] = part.fixed
        block.eliminated_cost -= float(nm.g_point[p] @ block.v_inv_g[p])
        block.v_inv_g[p] = 0.0
        if not part.takes_part:
            block.left[p] = True
            nm.V[p] = np.eye(3)
            block.v_inv[p] = np.eye(3)
            nm.g_point[p] = 0.0
            continue
        block.left[p] = False
        nm.W[part.rays] = part.W
        nm.V[p] = part.V
        nm.g_point[p] = part.g
        block.v_inv[p] = np.linalg.inv(part.V)
        block.v_inv_g[p] = block.v_inv[p] @ nm.g_point[p]
        block.eliminated_cost += float(nm.g_point[p] @ block.v_inv_g[p])
    changed = block.index.rays_of_all(points)
    block.couplings[changed] = np.matmul(nm.W[changed], block.v_inv[rays.point[changed]])
    block.coupling_operator.set_rays(changed, block.couplings[changed])


def update_points(block):
    """Point (and set) corrections from the photo corrections, and v'Pv."""
    st = block.structure
    x = st.to_ordered(block.dx_photo)
    # dx_p = V_p^-1 g_p - sum_a Y_a' dx_j(a): one sparse product (zero for networks' points: their
    # couplings and V_p^-1 g_p are), then the dense networks' corrections
    block.dx_point = block.v_inv_g - (block.coupling_operator @ x).reshape(block.m, 3)
    block.dx_sets = np.zeros(block.problem.n_sets)
    if st.cluster_groups:
        back_substitute_clusters(block.normals, block.vc_inv, block.dx_photo, st, block.dx_point, block.dx_sets)
    vpv = block.lpl - block.rhs @ x - block.eliminated_cost
    if block.border is not None:       # the global unknowns: - Y_p d_theta, and r_theta' d_theta
        block.dx_point -= block.border.point_correction()
        vpv -= block.border.r_t @ block.border.d_theta
    if block.network_border is not None:      # networks numbered apart: their dθ
        vpv = block.network_border.finish_points(block, vpv)
    block.dx_point[block.left] = 0.0
    block.vpv = float(vpv)


def _idx(values):
    return np.asarray(list(values) if not isinstance(values, np.ndarray) else values, dtype=np.int64).ravel()
