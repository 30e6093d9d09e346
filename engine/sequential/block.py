"""Sequential updates of a block adjustment: observations switched off and on, new
observations, photos and points added, the solution and its precision updated without a new
factorization. The public API, in the spirit of ISAM2:

    block = SequentialBlock(problem, adjust(problem))
    block.update(rays_off=[...], geodetic_on=[...])      # by index, or block.switch(off=keys)
    block.add(rays=NewRays(...), photos=NewPhotos(...))  # new observations and unknowns
    block.result(), block.marginal(point=...), block.track_ray_cofactors(True)

Everything happens on the reduced camera system S (photos only, points eliminated). Every
image measurement and control point belongs to one point p (engine.sequential.points); a
geodetic network is one "point" too (engine.sequential.networks). Changing the observations of
some points changes S by the sum of their contributions' changes, applied as one Woodbury
correction (engine.sequential.factor) with its inertia check; the cofactors follow it
(engine.sequential.cofactors). The update is linear at the base linearization: photo
corrections dx = S+^-1 r+, points dx_p = V_p^-1 (g_p - W_p' dx), and
v'Pv = l'Pl - r' S^-1 r - sum_p g_p' V_p^-1 g_p (the minimum of the linearized problem).
Changes that alter the networks themselves (an observation joining two networks or a new point
to one), control of network points, new observations in a block with networks and fixed control
switched on away from the block's point are computed by a warm-started re-adjustment (said in
the report). In a block whose networks are numbered apart as the border of the reduced system
(engine.reduced.network_border), a switch is a Woodbury correction of S and of the border's C
(engine.sequential.network_border_update): geodetic observations among the border's unknowns,
the rays and control of the border's points, the observations of the other points (the same
exceptions for its dense networks). Growth (new points, photos) is engine.sequential.growth.
"""
import time
from dataclasses import replace

import numpy as np

from ..errors import UndeterminedError
from ..marginals.covariance import slot_blocks
from ..marginals.marginals import Marginals
from ..problem.model import KIND_COMPONENTS
from ..reduced.schur import eliminated_inverses, reduce_points, reduced_rhs
from ..solve.solver import SolverOptions, adjust, apply_step, sequential_base
from . import networks
from .border_update import BorderLost, SequentialBorder
from .cofactors import SequentialCofactors
from .factor import UpdatedFactor, WoodburyCorrection
from .growable import with_room
from .linear_update import Switch, UpdateReport, apply_linear, update_points
from .network_border_update import SequentialNetworkBorder
from .points import CouplingOperator, ObservationIndex

MAX_CHAIN_RANK = 120      # correction ranks kept before the reduced system is refactorized
DRIFT_TOL = 1e-8          # relative residual of the reduced normal equations that refactorizes


def _copies(blocks):
    """A list of per-group arrays copied (None entries kept: the border's), or None."""
    return [None if a is None else a.copy() for a in blocks] if blocks else None


def _at_least_one(relinearize):
    """Iterations of a re-adjustment that has to run anyway ("auto" counts as 1)."""
    return 1 if relinearize == "auto" else max(int(relinearize), 1)


class SequentialBlock:
    """A converged block adjustment that takes sequential updates.

    ``problem`` and ``result`` from :func:`engine.solve.solver.adjust`. The problem's active flags
    are updated in place as observations are switched (the problem then describes the current
    adjustment). The current normal blocks are ``normals`` (engine.linearize.normals.Normals),
    the current reduced system ``factor`` (:class:`engine.sequential.factor.UpdatedFactor`), the
    cofactors ``cofactors`` (:class:`engine.sequential.cofactors.SequentialCofactors`)."""

    def __init__(self, problem, result, options=None):
        self.options = options or SolverOptions()
        self._keys = None              # engine.problem.keys.key_index of the problem, when asked
        self._rebase(problem, result)

    # -- set-up at a base linearization ------------------------------------------------------
    def _rebase(self, problem, result):
        self.problem = problem
        if result.clusters is not None and result.clusters.band and result.network_border is not None:
            # networks numbered into the band: S's chain starts from S factored alone, C's from
            # the band's solves (engine.reduced.network_band.BandC)
            result = sequential_base(problem, result)
        moved = result.linearized_state is not None
        if moved:
            # the base is the linearization: the solver's last correction is then the first
            # linear solution S^-1 r below (the same state)
            result = replace(result, state=result.linearized_state, linearized_state=None)
        self.base = result
        lin = result.linearization
        # the arrays of rays and points with room for additions (engine.sequential.growable)
        self.lin = replace(lin, **{name: with_room(getattr(lin, name)) for name in (
            "point_level", "predicted", "residual", "jac_photo", "jac_point", "weight", "control_residual",
            "control_weight")})
        self.structure = st = result.structure
        nm = result.normals
        self.n, self.m = n, m = len(problem.photos.ids), len(problem.points.ids)
        rays = problem.rays
        self.ray_weight = 1.0 / rays.sigma ** 2
        self.normals = replace(nm, U=nm.U.copy(), V=with_room(nm.V), W=with_room(nm.W), g_photo=nm.g_photo.copy(),
                               g_point=with_room(nm.g_point), VC=_copies(nm.VC), gC=_copies(nm.gC),
                               WC=_copies(nm.WC))
        self.v_inv = with_room(result.inverses[0])
        # (the band's cofactors are not arrays: kept as they are, corrected by the result's terms)
        self.vc_inv = [a.copy() if isinstance(a, np.ndarray) else a for a in result.inverses[1]]
        self._geodetic_lin = None      # (A, residual) of the geodetic observations at the base
        self.fixed = with_room(result.fixed)
        # points whose parameters left (or never took part)
        self.left = with_room(result.absent if result.absent is not None else np.zeros(m, dtype=bool))
        self.in_cluster = with_room(result.clusters.of_point >= 0 if result.clusters is not None
                                    else np.zeros(m, dtype=bool))
        self.index = ObservationIndex(problem, m)
        self.grown = False          # observations appended since the base (structure is stale)
        self.factor = UpdatedFactor(result.factor, st.size)
        self._reduced = None        # S of self.factor's base, once a refactorization formed it
        z = result.slot_inverse if result.slot_inverse is not None else result.selected_inverse
        scale = result.variance_factor if result.variance_factor else 1.0
        q_photo, q_point = result.photo_cov / scale, result.point_cov / scale
        if result.border is not None:      # the chain keeps the cofactors of S^-1 current: no border terms
            q_photo, q_point = q_photo - result.border.photo_terms(), q_point - result.border.point_terms()
        self.cofactors = SequentialCofactors(
            q_photo, q_point,
            (result.orient_sd ** 2 / scale) if result.orient_sd is not None else np.zeros(0),
            None if z is None else slot_blocks(st, z).copy())
        self.rhs = reduced_rhs(st, self.normals, (self.v_inv, self.vc_inv), rays.point, st.singles & ~self.left)
        self.border = SequentialBorder(self, result) if result.params is not None else None
        # networks numbered apart, with the base's covariance terms (their C^-1) to correct
        self.network_border = (SequentialNetworkBorder(self, result) if st.border_groups
                               and result.network_border is not None and result.params is None else None)
        if self.network_border is not None and problem.geodetic is not None:
            self.geodetic_base()       # every switch of the networks reads it: formed with the base
        # networks numbered apart: the base is the converged adjustment itself (below), or its
        # linearization, the last correction the arrowhead's solution (the band's solver)
        from_base = not st.border_groups or (moved and self.network_border is not None)
        self.dx_photo = st.from_ordered(self.solve_photos()) if from_base else np.zeros((n, 6))
        # Y_a = W_a V_p^-1; points of networks go with their networks
        self.couplings = with_room(np.matmul(self.normals.W, self.v_inv[rays.point]))
        self.couplings[self.in_cluster[rays.point]] = 0.0
        self.coupling_operator = CouplingOperator(problem, st, self.index, self.couplings, m, n)
        self._point_constants()
        self.lpl = nm.cost                          # l'Pl of the active observations at the base
        if self.border is not None:                 # and of the priors of the global unknowns
            self.lpl += self.border.prior_lpl
        self.n_obs, self.n_unk = result.n_observations, result.n_unknowns
        update_points(self)
        if not from_base:
            # networks numbered apart (engine.reduced.network_border): the base is the converged
            # adjustment itself (the border's solver applies no last correction without
            # linearizing then: its steps are conjugate gradients'); the linear updates start
            # from it (engine.sequential.network_border_update)
            self.dx_photo, self.dx_point = np.zeros_like(self.dx_photo), np.zeros_like(self.dx_point)
            self.dx_sets = np.zeros_like(self.dx_sets)
            self.vpv = float(nm.cost)

    def _point_constants(self):
        """V_p^-1 g_p of the single points and the part of v'Pv that does not depend on the
        photos: sum g_p' V_p^-1 g_p (+ the networks')."""
        st, nm = self.structure, self.normals
        self.v_inv_g = np.matmul(self.v_inv, nm.g_point[:, :, None])[:, :, 0]
        self.v_inv_g[~(st.singles & ~self.left)] = 0.0
        self.eliminated_cost = float(np.sum(nm.g_point * self.v_inv_g))
        for k in range(len(st.cluster_groups)):
            if st.cluster_groups[k].border:
                continue
            self.eliminated_cost += float(np.einsum("pi,pij,pj->", nm.gC[k], self.vc_inv[k], nm.gC[k]))

    # -- the public API --------------------------------------------------------------------------
    def solve(self, b):
        """S^-1 b for the current reduced camera system (the factor and its chain of
        sequential corrections), b ordered as the reduced system, (6n,) or (6n, q)."""
        return self.factor.solve(b)

    def solve_photos(self):
        """The photos' corrections (ordered) of the current system: S^-1 r, or with global
        unknowns the arrowhead's (engine.sequential.border_update)."""
        if self.network_border is not None:
            return self.network_border.photos(self)
        if self.border is None:
            return self.solve(self.rhs)
        return self.border.solve(self)[0]

    def update(self, rays_on=(), rays_off=(), control_on=(), control_off=(), geodetic_on=(),
               geodetic_off=(), relinearize=0, drop_undetermined=False, extra_changes=(), gnss_on=(),
               gnss_off=(), imu_on=(), imu_off=()):
        """Switch observations on/off (indices into problem.rays / control / geodetic / gnss / imu) and
        update the solution and cofactors; returns an :class:`UpdateReport`. Removals that
        would leave the block or a point undetermined raise UndeterminedError with nothing
        changed (``drop_undetermined``: such points leave the adjustment instead)."""
        t0 = time.perf_counter()
        sw = Switch.of(self.problem, rays_on, rays_off, control_on, control_off, geodetic_on, geodetic_off,
                       gnss_on, gnss_off, imu_on, imu_off)
        report = UpdateReport(len(sw.rays_on), len(sw.rays_off), len(sw.control_on), len(sw.control_off),
                              len(sw.geodetic_on) + len(sw.geodetic_off))
        points = sw.points(self.problem)
        if self.structure.border_groups:
            return self._update_border_networks(sw, report, relinearize, t0, points, drop_undetermined)
        geodetic = (networks.geodetic_changes(self, sw.geodetic_on, sw.geodetic_off)
                    if report.geodetic_changed else ([], 0.0))
        reason = self._readjust_reason(sw, geodetic)
        if reason:
            return self._readjusting(sw, report, relinearize, t0, reason)
        try:
            apply_linear(self, sw, points, geodetic, report, drop_undetermined, extra_changes)
        except BorderLost as exc:     # the global unknowns lost: switch back
            self._switch_back(sw)
            raise UndeterminedError(f"{exc} The update was not applied.") from None
        self._refactor_if_needed(report, relinearize)
        report.seconds = time.perf_counter() - t0
        return report

    def _update_border_networks(self, sw, report, relinearize, t0, points, drop_undetermined):
        """:meth:`update` in a block whose networks are numbered apart, as linear updates
        (engine.sequential.network_border_update): geodetic observations among the border's
        unknowns first, then image measurements, control and photo observations (of the networks'
        points and of the others); a refused second part takes the first back. Geodetic
        observations reaching outside the networks, fixed control switched on away from the
        base and fixed components of a network's point changed are a warm re-adjustment."""
        nb = self.network_border
        photo_side = (len(sw.rays_on) + len(sw.rays_off) + len(sw.control_on) + len(sw.control_off)
                      or sw.photo_switches())
        change = None
        if nb is None:
            reason = ("a block whose networks are numbered apart, without their border's covariance terms "
                      "(adjusted without covariances, or with global unknowns)")
        elif photo_side and self._moves_fixed(sw.control_on):
            reason = "a fixed control point was switched on away from its given coordinates"
        else:
            reason = self._dense_network_reason(sw) if photo_side else ""
            if not reason and report.geodetic_changed:
                change = nb.switch(self, sw.geodetic_on, sw.geodetic_off)
                if change is None:
                    reason = "geodetic observations that involve points outside the networks numbered apart changed"
        if reason:
            return self._readjusting(sw, report, relinearize, t0, reason)
        geodetic = replace(sw, rays_on=sw.rays_on[:0], rays_off=sw.rays_off[:0], control_on=sw.control_on[:0],
                           control_off=sw.control_off[:0], gnss_on=sw.gnss_on[:0], gnss_off=sw.gnss_off[:0],
                           imu_on=sw.imu_on[:0], imu_off=sw.imu_off[:0])
        if change is not None:            # the geodetic observations first (UndeterminedError: nothing changed)
            rank = nb.apply(self, change)
            geodetic.apply(self.problem)
            self.lpl += change.dlpl
            self.n_obs += len(sw.geodetic_on) - len(sw.geodetic_off)
            update_points(self)
        if photo_side:
            others = replace(sw, geodetic_on=sw.geodetic_on[:0], geodetic_off=sw.geodetic_off[:0])
            try:
                reason = self._switch_border_points(others, points, report, drop_undetermined)
            except Exception:
                if change is not None:      # the geodetic switch taken back (one more correction)
                    self._geodetic_back(geodetic)
                raise
            if reason:           # fixed components of a network's point changed: nothing applied of them
                if change is not None:
                    self._geodetic_back(geodetic)
                return self._readjusting(sw, report, relinearize, t0, reason)
            report.rank += rank if change is not None else 0
        else:
            report.rank = rank if change is not None else 0
        self._refactor_if_needed(report, relinearize)
        report.seconds = time.perf_counter() - t0
        return report

    def _dense_network_reason(self, sw):
        """Why a switch of rays or control of the dense networks' points (in a block with networks
        numbered apart) cannot be a linear update ("" when it can), as for a block without."""
        prob = self.problem
        dense = self.in_cluster & ~self.network_border.is_border_point
        if dense[prob.control.point[np.r_[sw.control_on, sw.control_off].astype(int)]].any():
            return "control of points tied by geodetic observations changed"
        rays = np.r_[sw.rays_on, sw.rays_off].astype(int)
        if not networks.rays_in_network_photos(self, rays[dense[prob.rays.point[rays]]]):
            return "image measurements of network points in photos that did not see their network"
        return ""

    def _geodetic_back(self, geodetic):
        """Undo a geodetic switch applied by the networks' border (its inverse, one more correction)."""
        back = replace(geodetic, geodetic_on=geodetic.geodetic_off, geodetic_off=geodetic.geodetic_on)
        nb_change = self.network_border.switch(self, back.geodetic_on, back.geodetic_off)
        self.network_border.apply(self, nb_change)
        back.apply(self.problem)
        self.lpl += nb_change.dlpl
        self.n_obs += len(back.geodetic_on) - len(back.geodetic_off)
        update_points(self)

    def _readjusting(self, sw, report, relinearize, t0, reason):
        """:meth:`update` by a warm re-adjustment with the switch applied (``reason`` said in the
        report); the flags back as they were when it fails."""
        sw.apply(self.problem)
        try:
            self._readjust(reason, report, _at_least_one(relinearize), converge=True)
        except Exception:     # nothing applied: the flags as they were
            sw.apply(self.problem, undo=True)
            raise
        report.seconds = time.perf_counter() - t0
        return report

    def _switch_border_points(self, sw, points, report, drop_undetermined):
        """Image measurements, control and photo observations switched in a block with networks
        numbered apart: those of the networks' own points as one correction of the arrowhead
        (engine.sequential.network_border_update.correct_network_points), then the others as a
        linear update (engine.sequential.linear_update.apply_linear); when the second is refused
        the first is switched back. Returns a reason to re-adjust instead ("": done), with
        nothing changed."""
        from .linear_update import _part
        prob = self.problem
        border = self.network_border.is_border_point
        net = points[border[points]]
        if not len(net):
            apply_linear(self, sw, points, ([], 0.0), report, drop_undetermined, ())
            return ""
        mine_r = border[prob.rays.point]
        mine_c = border[prob.control.point]
        own = replace(sw, rays_on=sw.rays_on[mine_r[sw.rays_on]], rays_off=sw.rays_off[mine_r[sw.rays_off]],
                      control_on=sw.control_on[mine_c[sw.control_on]],
                      control_off=sw.control_off[mine_c[sw.control_off]],
                      geodetic_on=sw.geodetic_on[:0], geodetic_off=sw.geodetic_off[:0],
                      gnss_on=sw.gnss_on[:0], gnss_off=sw.gnss_off[:0], imu_on=sw.imu_on[:0], imu_off=sw.imu_off[:0])
        rest = replace(sw, rays_on=sw.rays_on[~mine_r[sw.rays_on]], rays_off=sw.rays_off[~mine_r[sw.rays_off]],
                       control_on=sw.control_on[~mine_c[sw.control_on]],
                       control_off=sw.control_off[~mine_c[sw.control_off]])
        old = {p: _part(self, p) for p in net}
        own.apply(prob)
        new = {p: _part(self, p) for p in net}
        if any((old[p].fixed != new[p].fixed).any() for p in net):
            own.apply(prob, undo=True)
            return "fixed components of a point of a network numbered apart changed"
        try:
            rank = self.network_border.correct_network_points(self, net, old, new)
        except Exception:
            own.apply(prob, undo=True)
            raise
        tie = points[~border[points]]           # and the dense networks' points
        if len(tie) or rest.photo_switches():
            try:
                apply_linear(self, rest, tie, ([], 0.0), report, drop_undetermined, ())
                report.rank += rank
            except Exception:     # the network points' switch taken back (one more correction)
                own.apply(prob, undo=True)
                self.network_border.correct_network_points(self, net, new, old)
                update_points(self)
                raise
        else:
            report.rank = rank
            update_points(self)
        return ""

    def _switch_back(self, sw):
        """Undo a switch that apply_linear committed (its inverse, as a linear update)."""
        back = Switch(sw.rays_off, sw.rays_on, sw.control_off, sw.control_on, sw.geodetic_off, sw.geodetic_on,
                      sw.gnss_off, sw.gnss_on, sw.imu_off, sw.imu_on)
        geodetic_back = ([], 0.0) if not len(sw.geodetic_on) + len(sw.geodetic_off) else \
            networks.geodetic_changes(self, back.geodetic_on, back.geodetic_off)
        apply_linear(self, back, back.points(self.problem), geodetic_back, UpdateReport(), True, ())
        if self.refactorizes_after():     # apply_linear left the cofactors to it
            self._refactor(UpdateReport(), "the chain of corrections after switching back")

    def switch(self, off=(), on=(), relinearize=1, drop_undetermined=False):
        """:meth:`update` by observation keys (engine.problem.keys): ``off`` switched off, ``on``
        on. Unknown keys: InputError, nothing changed."""
        from ..problem.keys import ActiveFlags, apply_keys, changes, key_index
        if self._keys is None:       # the keys change only when observations are added
            self._keys = key_index(self.problem)
        flags = ActiveFlags.of(self.problem)
        apply_keys(self.problem, flags, off, False, "DEACTIVATE", self._keys)
        apply_keys(self.problem, flags, on, True, "ACTIVATE", self._keys)
        return self.update(**changes(self.problem, flags), relinearize=relinearize,
                           drop_undetermined=drop_undetermined)

    def add(self, rays=None, control=None, photos=None, relinearize=0):
        """Observations that are not in the problem yet (engine.sequential.extend.NewRays,
        NewControl, NewPhotos): appended, linearized at the base, then switched on by
        :meth:`update`. New points join with their rays (a point they do not determine yet,
        e.g. seen in one photo, waits switched on but outside the adjustment:
        report.dropped_points); a new photo is first oriented by resection on the block's
        points, then joins the reduced system as a border whose placeholder its rays replace
        in the same Woodbury correction (refused, nothing added, if its rays do not determine
        it). Returns the :class:`UpdateReport`."""
        from .extend import extend_problem
        from .growth import grow, grow_photos, restore_snapshot, snapshot
        saved = snapshot(self)
        m_old = self.m
        new = extend_problem(self.problem, rays, control, photos)
        self._keys = None
        try:
            if self.structure.cluster_groups or self.border is not None:
                return self._add_by_readjusting(new, relinearize)
            extra = grow_photos(self, new.photos, new.rays) if len(new.photos) else []
            grow(self, m_old, new.rays, new.control)
            return self.update(rays_on=new.rays, control_on=new.control, relinearize=relinearize,
                               drop_undetermined=True, extra_changes=extra)
        except Exception:      # nothing added: the block and the problem as they were
            restore_snapshot(self, saved)
            raise

    def relinearize(self, reason, iterations=1, converge=False):
        """Gauss-Newton from the current state with the current active observations: one
        iteration (or ``iterations``), or to convergence with ``converge``; the system is
        factorized anew, so the statistics are current afterwards. An UpdateReport."""
        report = UpdateReport()
        self._readjust(reason, report, iterations, converge)
        return report

    def track_ray_cofactors(self, aqa):
        """Keep the rays' A Q A' (k, 2, 2) current through the updates from ``aqa`` (those of
        the current adjustment, engine.quality.statistics.ray_cofactors), or stop (None). Not
        with global unknowns or networks numbered apart (their border's terms change with every
        update): then the statistics recompute them from the result."""
        self.cofactors.rays = aqa if self.border is None and not self.structure.border_groups else None

    @property
    def ray_cofactors(self):
        """The tracked A Q A' of the rays (None when not tracked)."""
        return self.cofactors.rays

    def marginal(self, point=None, photo=None):
        """The covariance (scaled by the variance factor) of one point (3x3, level axes) or
        photo (6x6), by index."""
        factor = self._variance_factor()[0]
        q = self.cofactors.point[point] if point is not None else self.cofactors.photo[photo]
        if self.border is not None:
            terms = self.border.covariance_terms(self)
            q = q + (terms.point_terms()[point] if point is not None else terms.photo_terms()[photo])
        return factor * q

    def drift(self):
        """|S dx - r| / |r| (with global unknowns |S dx + S_xθ dθ - r| / |r|) of the photo
        corrections against the current reduced system: how far the chain of corrections has
        drifted from the system it stands for."""
        x = self.structure.to_ordered(self.dx_photo)
        scale = max(float(np.linalg.norm(self.rhs)), 1e-300)
        r = self.factor.multiply(x) - self.rhs
        if self.border is not None:       # the photos' rows of the arrowhead: S dx + S_xθ dθ = r
            r = r + self.border.S_x @ self.border.d_theta
        if self.network_border is not None:       # both rows of the networks' arrowhead
            r, b = self.network_border.residual(self, x)
            scale = max(float(np.linalg.norm(b)), 1e-300)
        return float(np.linalg.norm(r)) / scale

    # -- what cannot be a linear update ---------------------------------------------------------
    def _readjust_reason(self, sw, geodetic):
        """Why the change cannot be a linear update ("" when it can)."""
        prob = self.problem
        if geodetic is None:
            return ("geodetic observations that connect points of different networks (or new "
                    "points to one) changed")
        if self.in_cluster[prob.control.point[np.r_[sw.control_on, sw.control_off].astype(int)]].any():
            return "control of points tied by geodetic observations changed"
        net_rays = np.r_[sw.rays_on, sw.rays_off].astype(int)
        net_rays = net_rays[self.in_cluster[prob.rays.point[net_rays]]]
        if not networks.rays_in_network_photos(self, net_rays):
            return "image measurements of network points in photos that did not see their network"
        if self._moves_fixed(sw.control_on):
            return "a fixed control point was switched on away from its given coordinates"
        return ""

    def _moves_fixed(self, control_on):
        """Whether switching on ``control_on`` imposes fixed components (sigma 0) the base
        linearization does not satisfy: a fixed component is a jump, not a linear update."""
        ctrl = self.problem.control
        if not len(control_on):
            return False
        comp = np.array([KIND_COMPONENTS.get(k, (False,) * 3) for k in ctrl.kind[control_on]], dtype=bool)
        fix = comp & (ctrl.sigma[control_on] <= 0)
        return bool(np.any(np.abs(self.lin.control_residual[control_on][fix]) > 1e-9))

    # -- refactorizing and re-adjusting ------------------------------------------------------------
    def refactorizes_after(self):
        """Whether the update under way ends in a refactorization that makes every cofactor
        anew (the chain of corrections too long; not after additions, which re-adjust, and not
        while the rays' A Q A' are tracked, which the refactorization keeps as downdated)."""
        return self.factor.rank > MAX_CHAIN_RANK and not self.grown and self.cofactors.rays is None

    def _refactor_if_needed(self, report, relinearize):
        report.drift = self.drift()
        rank = self.factor.rank + (self.network_border.chain.rank if self.network_border is not None else 0)
        why = (f"{rank} accumulated correction ranks" if rank > MAX_CHAIN_RANK else
               f"accuracy: relative residual {report.drift:.1e} of the reduced normal equations"
               if report.drift > DRIFT_TOL else "")
        if why:
            if self.network_border is not None:      # C anew: the networks' border re-adjusted (warm)
                self._readjust(why + " of the networks numbered apart", report, _at_least_one(relinearize),
                               converge=True)
                relinearize = 0
            elif self.grown:     # the reduced structure does not know the new observations
                self._readjust(why + " after additions", report, _at_least_one(relinearize), converge=True)
                relinearize = 0
            else:
                self._refactor(report, why)
        if relinearize == "auto":      # only when its first step would move an unknown
            from .nonlinearity import AUTO_TOLERANCE, relinearization_step
            report.step_in_sigmas = relinearization_step(self)
            if report.step_in_sigmas is not None and report.step_in_sigmas <= AUTO_TOLERANCE:
                return
            relinearize = 1
        if relinearize:
            self._readjust(f"RELINEARIZE = {relinearize}", report, relinearize, converge=False)

    def _refactor(self, report, reason):
        """Reduced system factored anew for the current blocks (same linearization): S of the
        last factorization plus the blocks of every change since (each point's or network's
        change of its contribution, as the corrections applied them), or, the first time, S
        formed from all points (engine.reduced.schur.reduce_points)."""
        st = self.structure
        V = self.normals.V.copy()
        V[self.left] = np.eye(3)
        nm = replace(self.normals, V=V)
        if self._reduced is not None and all(isinstance(c, WoodburyCorrection) for c in self.factor.chain):
            mat = self._reduced.copy()
            for layer in self.factor.chain:
                for change in layer.changes:
                    st.add_blocks(mat, change.photos, change.D)
            inverses = eliminated_inverses(st, nm)
        else:
            mat, _, inverses = reduce_points(st, nm, self.problem.rays.point)
        factor = mat.cholesky()
        self._reduced = mat
        self.factor = UpdatedFactor(factor, st.size)
        z = factor.selected_inverse()
        marginals = Marginals(st, nm, inverses, self.fixed, self.problem.n_sets, z)
        q, q_sets = marginals.points()
        q[self.left] = np.nan
        self.cofactors = SequentialCofactors(marginals.photos(), q, q_sets, marginals.slots().copy(),
                                             self.cofactors.rays)
        # the current system's factorization: what statistics of the result need
        self.base = replace(self.base, normals=nm, selected_inverse=z, inverses=inverses, factor=factor,
                            slot_inverse=None)
        report.method = "refactorized"
        report.reason = reason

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
        prob.rays.active[new.rays] = True
        prob.control.active[new.control] = True
        self._readjust("new observations in a block with geodetic networks", report,
                       _at_least_one(relinearize), converge=True, start=start)
        report.seconds = time.perf_counter() - t0
        return report

    # -- geodetic observations at the base -----------------------------------------------------
    def geodetic_base(self):
        """(A, residual) of the geodetic observations at the base linearization (raw)."""
        if self._geodetic_lin is None:
            from ..linearize.kinds import GeodeticObservations
            resid, A = GeodeticObservations.linearize(self.problem, self.base.state, self.lin.point_level)
            self._geodetic_lin = (A.tocsr(), resid)
        return self._geodetic_lin

    def forget_geodetic_base(self):
        self._geodetic_lin = None

    # -- results -----------------------------------------------------------------------------------
    def state(self):
        lin = self.lin
        s = apply_step(self.base.state, lin.photo_level, lin.point_level, self.dx_photo,
                       self.dx_point, self.dx_sets, None if self.border is None else self.border.d_theta)
        s.points[self.left] = np.nan
        return s

    @property
    def statistics_current(self):
        """Whether :meth:`result` carries what the observation statistics need of the current
        system: the blocks of S^-1 at the photo-pair slots (downdated with every correction),
        the current normal blocks; not after additions (the structure does not know them)."""
        return self.cofactors.slots is not None and not self.grown

    @property
    def dof(self):
        return self.n_obs - self.n_unk

    @property
    def sigma0(self):
        return float(np.sqrt(max(self.vpv, 0.0) / self.dof)) if self.dof > 0 else float("nan")

    def _variance_factor(self):
        if self.options.variance_factor == "a-priori" or self.dof <= 0:
            return 1.0, "a-priori"
        return self.sigma0 ** 2, "a-posteriori"

    def result(self):
        """A :class:`BlockResult` of the current adjustment (for engine.files.output)."""
        lin, rays, cof = self.lin, self.problem.rays, self.cofactors
        ray_res, ctrl_res, photo_res = lin.residuals_after(self.dx_photo, self.dx_point, rays.photo, rays.point,
                                                          self.problem.control.point)
        factor, source = self._variance_factor()
        orient_sd = np.sqrt(np.maximum(factor * cof.sets, 0.0)) if len(cof.sets) else self.base.orient_sd
        geo_res = A = None
        if self.problem.geodetic is not None:
            A, resid = self.geodetic_base()
            geo_res = resid - A @ np.r_[self.dx_point.ravel(), self.dx_sets]
        covariances = dict(photo_cov=factor * cof.photo, point_cov=factor * cof.point)
        if self.border is not None:     # the global unknowns: their corrections and rank-g terms
            ray_e, photo_e = self.border.ray_corrections(self)
            ray_res = ray_res - ray_e
            for kind, e in photo_e.items():
                photo_res[kind] = photo_res[kind] - e
            terms = self.border.covariance_terms(self)
            covariances = dict(border=terms, theta_cov=factor * terms.Q,
                               photo_cov=factor * (cof.photo + terms.photo_terms()),
                               point_cov=factor * (cof.point + terms.point_terms()))
        return replace(
            self.base, state=self.state(), photo_residual=photo_res,
            ray_residual=ray_res, control_residual=ctrl_res, sigma0=self.sigma0, dof=self.dof,
            n_observations=self.n_obs, n_unknowns=self.n_unk, fixed=self.fixed.copy(),
            absent=self.left.copy(), normals=replace(self.normals),
            inverses=(self.v_inv, self.vc_inv if self.network_border is None
                      else self.network_border.cluster_inverses(self.structure, self.vc_inv)),
            slot_inverse=cof.slots if self.statistics_current else None,
            variance_factor=factor, variance_factor_source=source, orient_sd=orient_sd,
            geodetic_residual=geo_res, geodetic_design=A, **covariances,
            **({} if self.network_border is None else
               dict(network_border=self.network_border.result_terms(self))))

