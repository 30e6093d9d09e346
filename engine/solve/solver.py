"""Gauss-Newton (Levenberg-Marquardt damped when a step fails) bundle block adjustment.

Each iteration linearizes all observations, forms the normal equations by blocks, eliminates
the points (3x3 blocks) to the reduced camera system, factors that banded system (photos in
reverse Cuthill-McKee or block-axis order, whichever is cheaper cut into block tridiagonal form;
block Cholesky), and back-substitutes the points.
After convergence the marginal covariances of every photo and point come from the selected
inverse of the same factorization.
"""
import time
from dataclasses import dataclass, replace
from typing import Callable, Optional

import numpy as np
import scipy.sparse as sp

from ..reduced.blocktridiag import SingularBlockError
from ..marginals.covariance import slot_blocks
from ..marginals.marginals import Marginals
from ..solve.datum import check_datum
from ..errors import CancelledError, DivergenceError, SingularSystemError
from ..linearize.kinds import GeodeticObservations, weights
from ..linearize.normals import form_normals, linearize, observation_counts
from ..problem.model import KIND_NAMES
from ..reduced.structure import ReducedStructure
from ..solve.results import BlockResult, IterationRecord
from ..linearize.geodetic_block import choose_routes, describe_routes, find_clusters
from ..reduced.schur import SingularClustersError, SingularPointsError, back_substitute, reduce_points
from ..problem.estimates import BlockState
from .initial import initial_state, snap_fixed_components
from ..problem.calibration import global_parameters, prior_cost
from ..reduced.border import (Border, BorderLayout, border_normals, factor_border, reduce_border,
                              solve_bordered)
from ..reduced.network_band import NetworkBandTerms, PhotoBlock, band_layout, factor_band, solve_band
from ..reduced.network_border import (NetworkColumns, NetworkTerms, factor_networks,
                                      reduce_networks, scatter_networks, solve_networks)


@dataclass
class SolverOptions:
    max_iterations: int = 20
    tolerance: float = 1e-9          # relative step (positions / mean ray length) and rad
    variance_factor: str = "a-posteriori"   # or "a-priori"
    covariances: bool = True
    require_convergence: bool = True   # False: stop after max_iterations without an error
    # how geodetic networks inside a block are eliminated: "automatic" (per network the cheaper
    # by estimate), "dense" (as one block, as a tie point), "border" (numbered apart after
    # the photos) or "band" (numbered into the photos' band); engine.linearize.geodetic_block.choose_routes
    network_route: str = "automatic"

    @classmethod
    def from_settings(cls, settings):
        """The options a state file's settings saved (engine.files.state_check validated them)."""
        return cls(max_iterations=int(settings.get("max_iterations", 20)),
                   variance_factor=settings.get("variance_factor", "a-posteriori"),
                   network_route=settings.get("network_route", "automatic"))


# relative rise of v'Pv taken as rounding when a step near the tolerance is rejected (adjust)
ROUNDING = 1e-9


def absent_points(problem, ray_w, ctrl_w, fixed):
    """(m,) bool: points that the active observations do not determine: none at all (rays,
    control, geodetic), or a single active ray without control or geodetic observations. They
    take no part in the adjustment (no unknowns, their observations not counted; NaN
    covariance), as if they had not been measured."""
    m = len(problem.points.ids)
    n_rays = np.bincount(problem.rays.point, weights=(ray_w > 0).any(axis=1), minlength=m)
    has = n_rays >= 2
    has |= np.bincount(problem.control.point, weights=(ctrl_w > 0).any(axis=1),
                       minlength=m)[:m] > 0
    has |= fixed.any(axis=1)
    g = problem.geodetic
    if g is not None and g.active.any():
        has[np.r_[g.station[g.active], g.target[g.active]]] = True
        b = g.active & (g.backsight >= 0)
        has[g.backsight[b]] = True
    return ~has


def apply_step(state, photo_level, point_level, dx_photo, dx_point, dx_sets, d_theta=None):
    """New state from corrections in level axes: X += R^T d for centres and points; the global
    unknowns (camera parameters) += d_theta."""
    new = state.copy()
    new.centres += np.einsum("nji,nj->ni", photo_level, dx_photo[:, :3])
    new.angles += dx_photo[:, 3:]
    new.points += np.einsum("mji,mj->mi", point_level, dx_point)
    new.orient = new.orient + dx_sets
    if d_theta is not None:
        new.theta = new.theta + d_theta
    return new


class GeodeticPart:
    """The geodetic part of the block: weights and its linearization at a state."""

    def __init__(self, problem):
        self.problem = problem
        if problem.geodetic is not None:
            # whitened rows (correlated groups too) with unit weights
            self.white = GeodeticObservations.weights(problem)
            self.w = problem.geodetic.active.astype(float)
        self._pattern = None

    def linearize(self, state, point_level):
        """(whitened residual, whitened design matrix, unit weights, raw residual, raw design
        matrix). The whitened matrix keeps the structural pattern of W A (an entry that is zero
        at this state stays an explicit zero), the same at every state: what the networks'
        sparse normals build their pattern on (engine.linearize.normals.border_normals)."""
        if self.problem.geodetic is None:
            return None
        resid, A = GeodeticObservations.linearize(self.problem, state, point_level)
        if self._pattern is None:
            a_ones, w_ones = A.copy(), abs(self.white).tocsr()
            a_ones.data[:] = 1.0
            self._pattern = (w_ones @ a_ones).tocoo()
        aw = (self.white @ A).tocoo()
        pat = self._pattern
        white_a = sp.csr_matrix((np.r_[aw.data, np.zeros(pat.nnz)], (np.r_[aw.row, pat.row], np.r_[aw.col, pat.col])),
                                shape=aw.shape)
        return self.white @ resid, white_a, self.w, resid, A

    def cost(self, lin):
        return 0.0 if lin is None else float(np.sum(lin[2] * lin[0] ** 2))


def _factor(problem, structure, normals, damping=0.0, factorize=True):
    """Reduce, factor (unless ``factorize`` is False: the network band factors S with its
    networks), and turn numerical failures into messages that name photos or points."""
    try:
        mat, rhs, v_inv = reduce_points(structure, normals, problem.rays.point, damping)
        return mat, rhs, v_inv, mat.cholesky() if factorize else None
    except SingularClustersError as exc:
        cl = structure.clusters
        names = [", ".join(str(problem.points.ids[p]) for p in np.flatnonzero(cl.of_point == c)[:8])
                 for c in exc.clusters[:5]]
        raise SingularSystemError(
            "Points connected by geodetic observations are not determined by their active "
            "observations (add rays, control or observations): " + "; ".join(names)) from exc
    except SingularPointsError as exc:
        ids = ", ".join(str(problem.points.ids[p]) for p in exc.points[:20])
        raise SingularSystemError(
            f"{len(exc.points)} point(s) are not determined by their active observations "
            f"(rays nearly parallel or missing): {ids}") from exc
    except SingularBlockError as exc:
        raise SingularSystemError(_singular_message(problem, structure, exc)) from exc


def _band_counts(layout):
    """(unknowns on the remainder, unknowns of stretches eliminated beside the photos) of a band
    layout, for the report (None, 0 without the band)."""
    if layout is None:
        return None, 0
    return len(layout.rest), 0 if layout.interior is None else layout.interior.size


def _singular_message(problem, structure, exc):
    first, last = structure.bounds[exc.block], structure.bounds[exc.block + 1]
    photos = structure.order[first:last]
    if exc.column is not None:
        photos = structure.order[first + exc.column // 6: first + exc.column // 6 + 1]
    ids = ", ".join(str(problem.photos.ids[j]) for j in photos[:10])
    return ("The normal equations are singular (the block is not determined) at photo(s) "
            f"{ids}: check that they share enough points with the rest of the block and that "
            "their approximate orientations are plausible.")


def _hints(problem, start, state, lin):
    """engine.solve.diagnostics.divergence_hints, capitalized for the end of a message."""
    from ..solve.diagnostics import divergence_hints
    try:
        text = divergence_hints(problem, start, state, getattr(lin, "residual", None))
    except Exception:   # noqa: BLE001 - a hint must never hide the error it explains
        return ""
    return (text[:1].upper() + text[1:] + ".") if text else ""


def datum_description(problem):
    ctrl = problem.control
    comp = ctrl.components()
    kinds = {}
    for code in np.unique(ctrl.kind[comp.any(axis=1)]):
        sel = (ctrl.kind == code) & comp.any(axis=1)
        fixed = np.all((ctrl.sigma[sel] <= 0) | ~comp[sel], axis=1)
        kinds[KIND_NAMES[code]] = (int(sel.sum()), int(fixed.sum()))
    parts = [f"{n} {k} ({f} fixed, {n - f} weighted)" for k, (n, f) in kinds.items()]
    return ("Datum: the ground control, " + (", ".join(parts) or "none")
            + f"; frame: {problem.frame.name}.")


@dataclass
class _Setup:
    """What the iterations need of a problem, computed once."""
    ray_w: np.ndarray
    ctrl_w: np.ndarray
    fixed: np.ndarray
    absent: np.ndarray
    state: BlockState
    geo: GeodeticPart
    clusters: object
    structure: ReducedStructure
    scale: float              # median ray length: positions' steps relative to it
    params: object = None     # engine.problem.calibration.GlobalParameters, when cameras are calibrated
    layout: object = None     # engine.reduced.border.BorderLayout of those
    columns: object = None    # engine.reduced.network_border.NetworkColumns of networks numbered apart
    column_names: list = None  # their names, for a singular border's message
    approximation_order: list = None   # how survey points without rays were approximated
    band: object = None       # engine.reduced.network_band.BandLayout when the networks are in the band


@dataclass
class _Iterated:
    """Where the Gauss-Newton iterations stopped."""
    state: BlockState
    lin: object
    glin: object
    normals: object
    cost: float
    history: list
    converged: bool
    factorized: Optional[tuple] = None       # the undamped factorization of ``normals``, if made
    linearized: Optional[BlockState] = None  # the state of ``lin``, when not ``state``
    moved: Optional["_Residuals"] = None     # the residuals at ``state``, when not ``lin``'s


def adjust(problem, options=None, progress: Optional[Callable] = None,
           is_cancelled: Optional[Callable] = None, start: Optional[BlockState] = None):
    """Adjust a :class:`BlockProblem`; returns a :class:`BlockResult`.

    ``progress(fraction, message)`` and ``is_cancelled()`` connect to the caller's feedback;
    cancellation is honoured between iterations. ``start``: a state to start from instead of
    the approximations (a warm start, e.g. after sequential updates).
    """
    options = options or SolverOptions()
    progress = progress or (lambda f, m: None)
    is_cancelled = is_cancelled or (lambda: False)
    timings = {}
    t0 = time.perf_counter()
    setup = _set_up(problem, start, options.network_route)
    timings["setup"] = time.perf_counter() - t0
    t_iter = time.perf_counter()
    done = _iterate(problem, options, setup, progress, is_cancelled)
    timings["iterations"] = time.perf_counter() - t_iter
    if not done.converged and options.require_convergence:
        last = done.history[-1]
        raise DivergenceError(
            f"The adjustment did not converge in {len(done.history)} iterations (last v'Pv "
            f"{done.cost:.6g}, last step {last.max_position_step:.3g} m / "
            f"{last.max_angle_step:.3g} rad): check the approximate orientations, "
            "gross errors in the measurements, or raise the iteration limit. "
            + _hints(problem, setup.state, done.state, done.lin))
    return _finish(problem, options, setup, done, timings, t0, progress)


def sequential_base(problem, result):
    """A result of networks numbered into the photos' band (engine.reduced.network_band) as the
    sequential engine starts from it: S factored alone at the result's normals (its Woodbury
    chain's base), the band's terms in place of the border's (their C^-1 solves through the
    band, engine.reduced.network_band.BandC: C itself is never formed), the covariances the
    band's (engine.sequential.network_border_update)."""
    _, _, _, factor = _factor(problem, result.structure, result.normals)
    return replace(result, factor=factor)


def weights_without(problem, absent, given=None):
    """The observations' weights and the fixed components (engine.linearize.kinds.weights, or
    ``given`` as it returned them) with the points ``absent`` (m,) out of the adjustment: no
    unknowns (held where they are), and their rays do not count."""
    ray_w, ctrl_w, fixed = weights(problem) if given is None else given
    fixed = fixed | absent[:, None]
    ray_w[absent[problem.rays.point]] = 0.0
    return ray_w, ctrl_w, fixed


def _set_up(problem, start, network_route="automatic"):
    """Weights, the points that take no part, the start state, the datum check, the geodetic
    clusters and the reduced system's structure."""
    frame = problem.frame
    rays = problem.rays
    given = weights(problem)
    absent = absent_points(problem, *given)
    ray_w, ctrl_w, fixed = weights_without(problem, absent, given)
    ctrl = problem.control
    comp = ctrl.components()
    used = comp.any(axis=1)
    order = []
    state = initial_state(problem, order) if start is None else start.copy()
    missing = np.isnan(state.points).any(axis=1)
    if start is not None and missing.any():   # points that had left: where their rays meet
        state.points[missing] = initial_state(problem).points[missing]
    if start is not None:
        snap_fixed_components(problem, state.points)
    gnss = problem.gnss is not None and problem.gnss.active.any()
    if (problem.geodetic is None or not problem.geodetic.active.any()) and not gnss:
        # with geodetic observations (distances give scale, azimuths orientation) or GNSS per
        # photo the datum can come from them too: then the factorization tells
        extent = float(np.ptp(np.r_[state.centres, state.points[~np.isnan(state.points).any(axis=1)]],
                              axis=0)[:2].max()) if len(state.centres) else None
        check_datum(ctrl.xyz[used], comp[used], frame.level_rotations(ctrl.xyz[used]),
                    [str(problem.points.ids[p]) for p in ctrl.point[used]], extent)
    clusters = (find_clusters(len(problem.points.ids), problem.geodetic, problem.n_sets)
                if problem.geodetic is not None else None)
    if clusters is not None and len(clusters.size):
        choose_routes(clusters, rays.photo, rays.point, len(problem.photos.ids), network_route)
    params = global_parameters(problem)
    if params is not None and clusters is not None and len(clusters.size):
        raise SingularSystemError(
            "Global unknowns (calibrated cameras, lever arms, boresights, GNSS corrections per "
            "strip) together with points tied by geodetic observations are not supported yet: "
            "adjust the network apart, or estimate them in a block without it.")
    structure = ReducedStructure(len(problem.photos.ids), rays.photo, rays.point,
                                 len(problem.points.ids), centres=state.centres, clusters=clusters)
    scale = float(np.median(np.linalg.norm(state.points[rays.point] - state.centres[rays.photo],
                                           axis=1)))
    layout = None if params is None else BorderLayout(
        params, rays.photo, rays.point, problem.photos.camera[rays.photo], len(problem.photos.ids),
        len(problem.points.ids))
    columns = names = None
    if structure.border_groups:
        columns = NetworkColumns.of(structure)
        set_ids = getattr(problem.geodetic, "set_ids", None)
        names = columns.names(problem.points.ids, set_ids, len(problem.points.ids))
    return _Setup(ray_w, ctrl_w, fixed, absent, state, GeodeticPart(problem), clusters, structure, scale,
                  params, layout, columns, names, order or None)


class _Normals:
    """The normal equations at a linearization: the blocks of photos and points
    (engine.linearize.normals.Normals) and, with calibrated cameras, the border's blocks."""

    def __init__(self, problem, setup, lin, glin, theta):
        self.blocks = form_normals(problem, lin, setup.fixed, setup.structure, glin)
        self.border = None
        self.cost = self.blocks.cost
        if setup.params is not None:
            self.border = border_normals(lin, setup.params, theta, setup.layout, setup.fixed, setup.structure)
            self.cost += self.border.cost


@dataclass
class _Step:
    """The corrections of a Gauss-Newton (damped) step."""
    dx_photo: np.ndarray
    dx_point: np.ndarray
    dx_sets: np.ndarray
    d_theta: Optional[np.ndarray] = None     # of the global unknowns, when there are some
    factorized: Optional[tuple] = None       # what _factorize gave (reused at the solution)


def _factorize(problem, setup, normals, damping, exact=True):
    """Reduce and factor the normal equations, with the border of the global unknowns when
    there is one (engine.reduced.border): (factor, inverses, rhs, reduced border, its
    factorization; the last two None without). ``exact`` False: networks numbered apart get
    what an iteration's step needs only (engine.reduced.network_border, conjugate gradients).
    Networks numbered into the band (engine.reduced.network_band): S is not factored alone; the
    factor is the band's photo block (PhotoBlock), the factorization its BandSolution."""
    banded = setup.clusters is not None and setup.clusters.band
    mat, rhs, v_inv, factor = _factor(problem, setup.structure, normals.blocks, damping, not banded)
    if banded:                         # networks numbered into the photos' band
        reduced = reduce_networks(setup.structure, normals.blocks, setup.columns, damping)
        if setup.band is None:        # the layout follows the sparsity, the same every iteration
            unknown = setup.columns.unknown
            point_of = np.where(unknown < 3 * len(problem.points.ids), unknown // 3, -1)
            setup.band = band_layout(setup.structure, reduced.S_x, reduced.S_t, point_of)
        try:
            solution = factor_band(mat, reduced, setup.band, setup.column_names)
        except SingularBlockError as exc:
            raise SingularSystemError(_singular_message(problem, setup.structure, exc)) from exc
        return PhotoBlock(solution), v_inv, rhs, reduced, solution
    if setup.columns is not None:      # geodetic networks numbered apart
        reduced = reduce_networks(setup.structure, normals.blocks, setup.columns, damping)
        return factor, v_inv, rhs, reduced, factor_networks(factor, reduced, setup.column_names, exact)
    if normals.border is None:
        return factor, v_inv, rhs, None, None
    reduced = reduce_border(setup.structure, normals.blocks, normals.border, v_inv[0], setup.layout, damping)
    return factor, v_inv, rhs, reduced, factor_border(factor.solve, reduced, setup.params.names)


def _step(problem, setup, normals, damping):
    """Reduce, factor and solve the normal equations (:func:`_factorize`), then
    back-substitute the points."""
    structure, rays = setup.structure, problem.rays
    factor, v_inv, rhs, reduced, solution = _factorize(problem, setup, normals, damping, exact=False)
    blocks = normals.blocks
    d_theta = d_net = None
    if setup.band is not None:
        dx, d_net = solve_band(reduced, rhs, solution)
    elif setup.columns is not None:
        dx, d_net = solve_networks(reduced, rhs, solution)
    elif normals.border is None:
        dx = factor.solve(rhs)
    else:
        dx, d_theta = solve_bordered(factor.solve, reduced, rhs, solution)
        gc = normals.border.V.shape[2]          # the points couple to the camera columns only
        blocks = replace(blocks, g_point=blocks.g_point - np.matmul(normals.border.V, d_theta[:gc]))
    dx_photo = structure.from_ordered(dx)
    dx_point, dx_sets = back_substitute(blocks, v_inv, dx_photo, rays.photo, structure, problem.n_sets)
    if d_net is not None:
        scatter_networks(setup.columns, d_net, dx_point, dx_sets)
    return _Step(dx_photo, dx_point, dx_sets, d_theta, (factor, v_inv, rhs, reduced, solution))


def _theta_step(problem, setup, normals, d_theta):
    """(position-like, angle-like) largest changes of the global unknowns: a camera parameter's
    |d theta| times its weighted RMS effect on the image coordinates (mm per unit) over the
    focal length (an angle); a lever arm or strip shift in m (a drift times the longest strip
    half-length), relative to the median ray length as the positions' steps; a boresight in rad."""
    if d_theta is None:
        return 0.0, 0.0
    params = setup.params
    nc = params.n_camera
    w = float(np.sum(setup.ray_w)) or 1.0
    effect = np.sqrt(np.maximum(np.diag(normals.border.N)[:nc], 0.0) / w)
    focal = problem.cameras.focal[params.camera]
    ang = float(np.max(np.abs(d_theta[:nc]) * effect / focal, initial=0.0))
    metres = np.r_[params.mount_column[:, :3].ravel(), params.strip_column[:, :3].ravel()]
    drifts = params.strip_column[:, 3:].ravel()
    rad = params.mount_column[:, 3:].ravel()
    span = float(np.abs(params.strip_time).max(initial=0.0))
    pos = max(float(np.abs(d_theta[metres[metres >= 0]]).max(initial=0.0)),
              float(np.abs(d_theta[drifts[drifts >= 0]]).max(initial=0.0)) * span) / setup.scale
    ang = max(ang, float(np.abs(d_theta[rad[rad >= 0]]).max(initial=0.0)))
    return pos, ang


def _iterate(problem, options, setup, progress, is_cancelled):
    """Gauss-Newton from the setup's state, Levenberg-Marquardt damped when a step does not
    lower v'Pv, to convergence or ``options.max_iterations``."""
    frame, rays = problem.frame, problem.rays
    ray_w, ctrl_w, fixed, structure, geo, scale = (setup.ray_w, setup.ctrl_w, setup.fixed, setup.structure,
                                                   setup.geo, setup.scale)
    state = setup.state
    params = setup.params
    history = []
    damping = 0.0
    factorized = linearized = moved = None
    lin = _linearize(problem, state, setup)
    glin = geo.linearize(state, lin.point_level)
    normals = _Normals(problem, setup, lin, glin, state.theta)
    cost = normals.cost
    if not np.isfinite(cost):
        raise DivergenceError("The residuals of the approximate orientations are not finite: "
                              "check for points behind a camera or approximations far off. "
                              + _hints(problem, state, state, None))
    converged = False
    try:
        for it in range(1, options.max_iterations + 1):
            if is_cancelled():
                raise CancelledError("Adjustment cancelled by the user.")
            step = _step(problem, setup, normals, damping)
            dx_photo, dx_point, dx_sets, d_theta = step.dx_photo, step.dx_point, step.dx_sets, step.d_theta
            theta_pos, theta_ang = _theta_step(problem, setup, normals, d_theta)
            pos_step = max(float(np.abs(dx_photo[:, :3]).max(initial=0)),
                           float(np.abs(dx_point).max(initial=0))) / scale
            pos_step = max(pos_step, theta_pos)
            ang_step = max(float(np.abs(dx_photo[:, 3:]).max(initial=0)),
                           float(np.abs(dx_sets).max(initial=0)), theta_ang)
            small = pos_step < options.tolerance and ang_step < options.tolerance
            exact = setup.columns is None or setup.band is not None     # not conjugate gradients'
            if small and damping == 0.0 and params is None and exact:
                # the undamped Gauss-Newton correction from here is below the tolerance (a relative
                # 1e-9 of the ray length): applied, it gives the solution; these normals and their
                # factorization stand for the covariances, without linearizing at a state that
                # differs from this one by less than the tolerance; the residuals follow the
                # correction to first order (as in the sequential engine's results)
                linearized = state
                state = apply_step(state, lin.photo_level, lin.point_level, dx_photo, dx_point, dx_sets, d_theta)
                moved = _moved_residuals(problem, lin, glin, geo, dx_photo, dx_point, dx_sets)
                cost = moved.cost
                history.append(IterationRecord(it, cost, damping, pos_step * scale, ang_step, True, final=True))
                converged, factorized = True, step.factorized
                break
            trial = apply_step(state, lin.photo_level, lin.point_level, dx_photo, dx_point, dx_sets, d_theta)
            trial_lin = _linearize(problem, trial, setup)
            trial_glin = geo.linearize(trial, trial_lin.point_level)
            trial_cost = trial_lin.cost() + geo.cost(trial_glin) + prior_cost(params, trial.theta)
            accepted = np.isfinite(trial_cost) and trial_cost <= cost * (1 + 1e-12)
            # an undamped Gauss-Newton step near the tolerance (within 1e3 times: 1e-6 of the ray
            # length, 1e-6 rad, far below any standard deviation) that does not lower v'Pv but
            # changes it only at the level at which v'Pv itself is computed (heights through PROJ:
            # about 1e-10 relative): the current state is the minimum
            settled = (damping == 0.0 and pos_step < 1e3 * options.tolerance
                       and ang_step < 1e3 * options.tolerance)
            if (small or settled) and np.isfinite(trial_cost) and not accepted and trial_cost <= cost * (1 + ROUNDING):
                # converged at the current state (repeating the step with more damping would not
                # change anything)
                history.append(IterationRecord(it, cost, damping, pos_step * scale, ang_step, False))
                converged = True
                break
            history.append(IterationRecord(it, trial_cost if accepted else cost, damping,
                                           pos_step * scale, ang_step, bool(accepted)))
            progress(min(0.9, it / options.max_iterations),
                     f"Iteration {it}: v'Pv = {trial_cost:.6g}" + ("" if accepted else " (rejected, damping)"))
            if accepted:
                stalled = abs(cost - trial_cost) <= 1e-14 * max(cost, 1e-300)
                state, lin, glin, cost = trial, trial_lin, trial_glin, trial_cost
                normals = _Normals(problem, setup, lin, glin, state.theta)
                damping = 0.0 if damping <= 1e-6 else damping / 10.0
                if small or stalled:
                    converged = True
                    break
            else:
                damping = 1e-4 if damping == 0.0 else damping * 10.0
                if damping > 1e8:
                    break
    except SingularSystemError as exc:
        raise SingularSystemError(f"{exc} {_hints(problem, setup.state, state, lin)}") from exc
    return _Iterated(state, lin, glin, normals, cost, history, converged, factorized, linearized, moved)


@dataclass
class _Residuals:
    """The residuals of every kind at the solution and their v'Pv."""
    ray: np.ndarray
    control: np.ndarray
    photo: Optional[dict]
    geodetic: Optional[np.ndarray]
    cost: float


def _moved_residuals(problem, lin, glin, geo, dx_photo, dx_point, dx_sets):
    """:class:`_Residuals` l - J dx of the observations after the last correction, to first
    order at the linearization ``lin`` (and ``glin`` of the geodetic part), and their v'Pv."""
    ray, control, photo = lin.residuals_after(dx_photo, dx_point, problem.rays.photo, problem.rays.point,
                                              problem.control.point)
    cost = float(np.sum(lin.weight * ray ** 2) + np.sum(lin.control_weight * control ** 2))
    for kind, obs in (lin.photo_obs or {}).items():
        cost += float(np.sum(obs.weight * photo[kind] ** 2))
    geodetic = None
    if glin is not None:
        dx = np.r_[dx_point.ravel(), dx_sets]
        geodetic = glin[3] - glin[4] @ dx
        cost += geo.cost((glin[0] - glin[1] @ dx, None, glin[2]))
    return _Residuals(ray, control, photo, geodetic, cost)


def _linearize(problem, state, setup):
    """The observations linearized at ``state`` (with the camera Jacobians when calibrating)."""
    return linearize(problem, state, setup.ray_w, setup.ctrl_w, problem.frame, setup.params)


def _finish(problem, options, setup, done, timings, t0, progress):
    """The factorization at the solution, the degrees of freedom, sigma0, the marginal
    covariances (engine.marginals.marginals) and the :class:`BlockResult`."""
    t_cov = time.perf_counter()
    structure, fixed, params = setup.structure, setup.fixed, setup.params
    # the iterations' factorization is the exact one, but for the border's conjugate gradients
    reuse = done.factorized is not None and not (setup.columns is not None and setup.band is None
                                                 and done.factorized[4].F is None)
    factor, v_inv, _, reduced, solution = done.factorized if reuse else _factorize(problem, setup, done.normals, 0.0)
    blocks = done.normals.blocks
    n_obs, n_unk = observation_counts(problem, setup.ray_w, setup.ctrl_w, fixed)
    if done.glin is not None:
        n_obs += int(np.count_nonzero(done.glin[2]))
        n_unk += problem.n_sets
    border = theta_cov = None
    if params is not None:
        n_unk += params.size
        n_obs += int(np.count_nonzero(params.prior_sigma > 0))
        border = Border(structure, solution, reduced, blocks.W, setup.layout).set_point_inverses(v_inv[0])
    dof = n_obs - n_unk
    sigma0 = float(np.sqrt(done.cost / dof)) if dof > 0 else float("nan")
    if options.variance_factor == "a-priori" or dof <= 0:
        factor_used, source = 1.0, "a-priori"
    else:
        factor_used, source = sigma0 ** 2, "a-posteriori"
    photo_cov = point_cov = orient_sd = None
    z = slots = network = None
    if options.covariances:
        if setup.band is not None:
            # networks numbered into the band: the photos' block of the full inverse from T's
            # selected inverse, the networks' entries where they are asked (engine.reduced.network_band)
            network = NetworkBandTerms(structure, solution, setup.columns)
            z = network.photo_inverse()
            slots = slot_blocks(structure, z)
            v_inv = (v_inv[0], [network.cofactors(k) if g.border else vc
                                for k, (g, vc) in enumerate(zip(structure.cluster_groups, v_inv[1]))])
        else:
            z = factor.selected_inverse()
        if setup.columns is not None and setup.band is None:
            # networks numbered apart: the photos' full covariance on the slots (S^-1 + G G'), and
            # the networks' blocks of C^-1 in place of V_C^-1 (engine.reduced.network_border)
            network = NetworkTerms(structure, solution, setup.columns, blocks.W, v_inv[0], problem.rays.photo)
            slots = slot_blocks(structure, network.add_to(z))
            q_net = network.cofactor_blocks
            v_inv = (v_inv[0], [q if q is not None else vc for q, vc in zip(q_net, v_inv[1])])
        marginals = Marginals(structure, blocks, v_inv, fixed, problem.n_sets, z if slots is None else slots,
                              border=border, network=network)
        photo_cov = factor_used * marginals.photos()
        q_pts, q_sets = marginals.points()
        point_cov = factor_used * q_pts
        point_cov[setup.absent] = np.nan
        orient_sd = np.sqrt(np.maximum(factor_used * q_sets, 0.0))
        if border is not None:
            theta_cov = factor_used * border.Q
    timings["covariance"] = time.perf_counter() - t_cov
    timings["total"] = time.perf_counter() - t0
    progress(1.0, f"Converged after {len(done.history)} iterations, sigma0 = {sigma0:.4g}")
    lin, glin = done.lin, done.glin
    res = done.moved or _Residuals(lin.residual, lin.control_residual,
                                   {name: obs.residual for name, obs in (lin.photo_obs or {}).items()} or None,
                                   None if glin is None else glin[3], done.cost)
    return BlockResult(
        state=done.state, photo_cov=photo_cov, point_cov=point_cov,
        ray_residual=res.ray, control_residual=res.control,
        sigma0=sigma0, dof=dof, n_observations=n_obs, n_unknowns=n_unk,
        variance_factor=factor_used, variance_factor_source=source, iterations=done.history,
        timings=timings, converged=done.converged, datum=datum_description(problem),
        structure=structure, linearization=lin, normals=blocks, factor=factor,
        selected_inverse=z, slot_inverse=slots, fixed=fixed, geodetic_residual=res.geodetic,
        orient_sd=orient_sd, clusters=setup.clusters, inverses=v_inv, absent=setup.absent,
        photo_residual=res.photo,
        params=params, theta_cov=theta_cov, border=border, linearized_state=done.linearized,
        network_border=network,
        network_routes=describe_routes(setup.clusters, *_band_counts(setup.band)),
        approximation_order=setup.approximation_order)
