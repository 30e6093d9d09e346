"""Variance component estimation per observation group (Förstner's iterative estimator).

For every group g (image measurements of one camera, control, each geodetic kind, GNSS, IMU) the
variance factor of its stated sigmas is estimated from its residuals and redundancy numbers,
    s_g^2 = v_g' P_g v_g / r_g,     r_g = sum of the group's redundancy numbers,
the group's sigmas are multiplied by s_g, the block is adjusted again (warm start), and so on
until every s_g is within TOLERANCE of 1. The product of the s_g of a group is its estimated
factor (stated sigma x factor = the sigma its residuals support); the final adjustment uses the
rescaled sigmas. sum_g r_g = dof, so that the overall sigma0 tends to 1.
"""
from dataclasses import dataclass, field

import numpy as np

from ..geometry.geodetic import KINDS as GEODETIC_KINDS
from ..solve.solver import adjust
from ..quality.statistics import observation_statistics

TOLERANCE = 0.01
MIN_REDUNDANCY = 2.0       # groups with less redundancy than this are not estimated


@dataclass
class VarianceComponents:
    groups: list = field(default_factory=list)       # names
    factors: np.ndarray = None                       # estimated sigma factors (cumulative)
    redundancy: np.ndarray = None                    # r_g at the end
    iterations: int = 0
    converged: bool = False
    history: list = field(default_factory=list)      # per iteration: the s_g of that step


def _groups(problem):
    """[(name, rays mask, control mask, geodetic mask, photo observation kind)] of the
    observation groups present (one of the four set)."""
    out = []
    cams = problem.photos.camera[problem.rays.photo]
    for c, cid in enumerate(problem.cameras.ids):
        m = cams == c
        if m.any():
            out.append((f"image measurements, camera {cid}", m, None, None, None))
    comp = problem.control.components() & (problem.control.sigma > 0)
    if comp.any():
        out.append(("control", None, comp.any(axis=1), None, None))
    g = problem.geodetic
    if g is not None:
        for k in np.unique(g.kind):
            out.append((f"geodetic {GEODETIC_KINDS[k]}", None, None, g.kind == k, None))
    for kind in ("gnss", "imu"):
        if getattr(problem, kind) is not None:
            out.append((kind.upper(), None, None, None, kind))
    return out


def _components(problem, result, stats, groups):
    """(v'Pv, r) of every group at ``result``."""
    rays, ctrl, geo = problem.rays, problem.control, problem.geodetic
    vpv_ray = np.where(rays.active, np.sum((result.ray_residual / rays.sigma) ** 2, axis=1), 0.0)
    comp = ctrl.components() & (ctrl.sigma > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        vpv_ctrl = np.sum(np.where(comp, (result.control_residual / np.where(comp, ctrl.sigma, 1.0)) ** 2, 0.0),
                          axis=1)
    r_ray = np.nansum(stats.ray_r, axis=1)
    r_ctrl = np.nansum(stats.control_r, axis=1)
    if geo is not None:
        from ..linearize.kinds import GeodeticObservations
        white = GeodeticObservations.weights(problem) @ result.geodetic_residual       # correlated groups whitened
        vpv_geo = np.where(geo.active, white ** 2, 0.0)
        r_geo = np.where(np.isfinite(stats.geodetic_r), stats.geodetic_r, 0.0)
    out = []
    for _, rm, cm, gm, pk in groups:
        if rm is not None:
            out.append((float(vpv_ray[rm].sum()), float(r_ray[rm].sum())))
        elif cm is not None:
            out.append((float(vpv_ctrl[cm].sum()), float(r_ctrl[cm].sum())))
        elif pk is not None:
            obs = getattr(problem, pk)
            vpv = np.sum(obs.active[:, None] * (result.photo_residual[pk] / obs.sigma) ** 2)
            out.append((float(vpv), float(np.nansum(stats.photo[pk]["r"]))))
        else:
            out.append((float(vpv_geo[gm].sum()), float(r_geo[gm].sum())))
    return out


def _rescale(problem, groups, s):
    for (_, rm, cm, gm, pk), f in zip(groups, s):
        if rm is not None:
            problem.rays.sigma[rm] *= f
        elif cm is not None:
            problem.control.sigma[cm] *= f
        elif pk is not None:
            getattr(problem, pk).sigma *= f
        else:
            g = problem.geodetic
            g.sigma[gm] *= f
            for n, (idx, cov) in enumerate(g.cov_groups or []):
                scale = np.where(gm[idx], f, 1.0)
                g.cov_groups[n] = (idx, cov * scale[:, None] * scale[None, :])


def estimate_variance_components(problem, result, options=None, max_iterations=10,
                                 progress=None, is_cancelled=None):
    """Estimate and apply the groups' variance factors (the problem's sigmas are rescaled in
    place); returns (final BlockResult, :class:`VarianceComponents`)."""
    from ..errors import CancelledError
    groups = _groups(problem)
    vc = VarianceComponents(groups=[g[0] for g in groups], factors=np.ones(len(groups)))
    for it in range(1, max_iterations + 1):
        if is_cancelled is not None and is_cancelled():
            raise CancelledError("Variance component estimation cancelled by the user.")
        stats = observation_statistics(problem, result)
        parts = _components(problem, result, stats, groups)
        r = np.array([p[1] for p in parts])
        s2 = np.array([p[0] / p[1] if p[1] >= MIN_REDUNDANCY else 1.0 for p in parts])
        s = np.sqrt(s2)
        vc.redundancy, vc.iterations = r, it - 1
        vc.history.append(s)
        if np.all(np.abs(s - 1) < TOLERANCE):
            vc.converged = True
            break
        vc.factors *= s
        _rescale(problem, groups, s)
        result = adjust(problem, options, start=result.state)
        vc.iterations = it
        if progress is not None:
            progress(it / max_iterations, "Variance components: " + ", ".join(
                f"{name} {f:.3f}" for name, f in zip(vc.groups, vc.factors)))
    return result, vc
