"""Quality statistics of an adjustment, from the factorized system (no dense inverse).

For an observation group i (a ray: 2 image coordinates; a control point: its weighted
components; weights P_i = Q_ll,i^-1) with design rows A_i, the cofactor of its residuals is
    Q_vv,i = Q_ll,i - A_i Q_xx A_i'          (active: it took part)
    Q_vv,i = Q_ll,i + A_i Q_xx A_i'          (inactive: the predicted residual of an
                                               observation left out, for testing it back in)
and per component (Baarda, Pope; Förstner's reliability):
    redundancy number   r = (Q_vv P)_ii
    standardized w      w = v / sqrt(Q_vv,ii)        (a-priori sigma0 = 1)
    Pope's tau          tau = w / s0                (a-posteriori)
    MDB                 nabla = delta0 sqrt(Q_ll,ii) / sqrt(r),   delta0 = z(1 - alpha/2) + z(power)
    2D test of a ray    T = v' Q_vv^-1 v            (chi-square with 2 dof; 1 dof with its
                                                 pseudo-inverse when Q_vv has rank 1: ray_test_2d)
For a ray a = (photo j, point p) with rows [B C]: A Q_xx A' = B Q_jj B' + C Q_pp C' + B Q_jp C'
+ (B Q_jp C')', and Q_jp = -[S^-1 W V^-1]_jp = -sum_j' Z_jj' W_j'p V_p^-1, whose blocks Z of
S^-1 are all on the band of the selected inverse (the photos that see a point are coupled).
External reliability: the shift of the ray's point caused by its MDB,
    nabla x_p = (Q_pj B' + Q_pp C') P_a e_c nabla_c   (metres, the larger of x and y);
for control Q_pp P e_c nabla_c; for a geodetic observation Q_c a' nabla / sigma^2 of its
network's points (the largest).
Global test: v'Pv against chi-square(dof) at ALPHA_GLOBAL, two-sided.
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.stats import chi2, norm

from ..problem.model import KIND_CHECK
from ..marginals.covariance import ray_cofactor
from ..marginals.marginals import Marginals
from ..problem.calibration import ray_columns


@dataclass
class ObservationStatistics:
    ray_qvv: np.ndarray        # (k, 2, 2) mm^2
    ray_r: np.ndarray          # (k, 2)
    ray_w: np.ndarray          # (k, 2)
    ray_tau: np.ndarray        # (k, 2)
    ray_t: np.ndarray          # (k,) 2D test value
    ray_mdb: np.ndarray        # (k, 2) mm
    ray_external: np.ndarray   # (k,) m
    control_r: np.ndarray      # (g, 3), NaN for components that are not observations
    control_w: np.ndarray
    control_tau: np.ndarray
    control_mdb: np.ndarray    # (g, 3) m
    control_external: np.ndarray   # (g,) m: shift of the point by the largest component's MDB
    geodetic_r: np.ndarray     # (k_g,), NaN where not computed (observations between networks)
    geodetic_w: np.ndarray
    geodetic_tau: np.ndarray
    geodetic_mdb: np.ndarray   # (k_g,) rad or m
    geodetic_external: np.ndarray   # (k_g,) m: the largest shift of a network point by the MDB
    dof: int
    vpv: float
    sigma0: float
    global_test: dict          # statistic, lower, upper, alpha, passed
    photo: dict = None         # {"gnss" | "imu": {"r", "w", "tau", "mdb": (q, 3)}} (m; rad)
    ray_t_dof: np.ndarray = None   # (k,) degrees of freedom of the 2D test: 2, 1 (one redundant
    #                                direction), 0 (none: no test)
    geodetic_partner: np.ndarray = None   # (k_g,) the most correlated test of its network, -1: none
    geodetic_rho: np.ndarray = None       # (k_g,) that correlation (engine.quality.separability)


def mdb_factor(alpha, power):
    """delta0 = z(1 - alpha/2) + z(power): the non-centrality of a one-dimensional w-test."""
    return float(norm.ppf(1 - alpha / 2) + norm.ppf(power))


def global_test(vpv, dof, alpha):
    """Two-sided chi-square test of v'Pv (a-priori sigma0 = 1) with dof degrees of freedom."""
    lower, upper = float(chi2.ppf(alpha / 2, dof)), float(chi2.ppf(1 - alpha / 2, dof))
    return {"statistic": float(vpv), "lower": lower, "upper": upper, "alpha": alpha,
            "passed": bool(lower <= vpv <= upper)}


def ray_cofactors(problem, result, q_jp=None):
    """(k, 2, 2) A_a Q_xx A_a' of every ray: B Q_jj B' + C Q_pp C' + B Q_jp C' + (B Q_jp C')'
    (NaN for rays whose Q_jp is not available); ``q_jp`` from
    engine.marginals.marginals.Marginals.photo_point."""
    lin = result.linearization
    rays = problem.rays
    scale = result.variance_factor or 1.0
    if q_jp is None:
        q_jp = Marginals.of_result(result).photo_point(rays.photo)
    aqa = ray_cofactor(lin.jac_photo, lin.jac_point, result.photo_cov[rays.photo] / scale,
                       result.point_cov[rays.point] / scale, q_jp)
    if getattr(result, "border", None) is not None:     # the global unknowns' own terms
        cam = problem.photos.camera[rays.photo]
        aqa = aqa + result.border.ray_terms(
            lin.jac_photo, lin.jac_point, lambda s: ray_columns(lin.jac_camera[s], result.params, cam[s]),
            rays.photo, rays.point)
    return aqa


# redundancy below which an observation component has no test (rounding, not redundancy)
R_MIN = 1e-6


def ray_test_2d(qvv, v, sigma, used):
    """(T (k,), dof (k,)) of the 2D test of each ray, T = v' Q_vv^+ v, by the eigenvalues of
    the ray's Q_vv normalized by its sigmas (its redundancy matrix, trace = r_x + r_y): both
    above R_MIN, chi-square with 2 dof; one, T = (e1' v)^2 / lambda1 with 1 dof (a ray of a
    point with two rays has one redundant direction, and the inverse of the other, a rounding
    error, would decide T); none, NaN (no test)."""
    s0, s1 = sigma[:, 0], sigma[:, 1]
    a, c = qvv[:, 0, 0] / s0 ** 2, qvv[:, 1, 1] / s1 ** 2
    b = 0.5 * (qvv[:, 0, 1] + qvv[:, 1, 0]) / (s0 * s1)
    x, y = v[:, 0] / s0, v[:, 1] / s1
    mean, half = 0.5 * (a + c), np.hypot(0.5 * (a - c), b)
    lam1, lam2 = mean + half, mean - half
    angle = 0.5 * np.arctan2(2 * b, a - c)
    e1 = np.cos(angle) * x + np.sin(angle) * y                   # along the larger eigenvalue
    e2 = -np.sin(angle) * x + np.cos(angle) * y
    with np.errstate(invalid="ignore", divide="ignore"):
        two = e1 ** 2 / lam1 + e2 ** 2 / lam2
        one = e1 ** 2 / lam1
    # a ray switched off: Q_vv = Q_ll + A Q A', always of full rank
    full = ~used | (lam2 > R_MIN)
    single = ~full & (lam1 > R_MIN)
    t = np.where(full, two, np.where(single, one, np.nan))
    return t, np.where(full, 2, np.where(single, 1, 0))


def observation_statistics(problem, result, alpha=0.001, power=0.80, alpha_global=0.05,
                           tests_only=False, aqa=None):
    """:class:`ObservationStatistics` of a converged :class:`BlockResult` (with covariances).
    ``tests_only``: without the external reliability of the rays (NaN), the costliest part
    that data snooping does not need at each step; ``aqa``: the rays' A Q_xx A' when known
    (:func:`ray_cofactors`, or kept current by a SequentialBlock), with ``tests_only``."""
    lin = result.linearization
    rays, ctrl = problem.rays, problem.control
    scale = result.variance_factor or 1.0
    q_point = result.point_cov / scale
    B, C = lin.jac_photo, lin.jac_point                                  # (k, 2, 6), (k, 2, 3)
    if aqa is None or not tests_only:
        q_jp = Marginals.of_result(result).photo_point(rays.photo)
        aqa = ray_cofactors(problem, result, q_jp)
        ok = np.isfinite(q_jp).all(axis=(1, 2))
    else:
        ok = np.isfinite(aqa).all(axis=(1, 2))
    qll = np.zeros((len(rays.photo), 2, 2))
    qll[:, 0, 0], qll[:, 1, 1] = rays.sigma[:, 0] ** 2, rays.sigma[:, 1] ** 2
    used = rays.active & ~result.absent[rays.point] if result.absent is not None else rays.active.copy()
    qvv = np.where(used[:, None, None], qll - aqa, qll + aqa)
    v = -result.ray_residual                                             # adjusted - observed
    s0 = result.sigma0 if result.dof > 0 else np.nan
    d0 = mdb_factor(alpha, power)
    qvv_d = np.einsum("kii->ki", qvv)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(used[:, None], qvv_d / rays.sigma ** 2, np.nan)
        # a component without redundancy (to rounding: a point left with two rays has none in
        # x) has no test: w NaN, MDB infinite, not the quotient of two rounding errors
        untestable = used[:, None] & ~(r > R_MIN)
        w = np.where(untestable, np.nan, v / np.sqrt(qvv_d))
        t, t_dof = ray_test_2d(qvv, v, rays.sigma, used)
        mdb = np.where(untestable, np.inf, d0 * rays.sigma / np.sqrt(r))
        external = np.full(len(rays.photo), np.nan)
        if not tests_only:
            # shift of the point by the MDB of each coordinate: (Q_pj B' + Q_pp C') P e_c nabla_c
            g = (np.matmul(np.swapaxes(q_jp, 1, 2), np.swapaxes(B, 1, 2))
                 + np.matmul(q_point[rays.point], np.swapaxes(C, 1, 2)))     # (k, 3, 2)
            border = getattr(result, "border", None)
            if border is not None:     # and through the global unknowns: Q_pθ E' = -H_p C^-1 E'
                cam = problem.photos.camera[rays.photo]
                for a in range(0, len(rays.photo), 50_000):
                    s = slice(a, a + 50_000)
                    E = ray_columns(lin.jac_camera[s], result.params, cam[s])
                    g[s] += border.point_ray_terms(E, rays.point[s])
            shift = g * (np.where(untestable, np.nan, mdb) / rays.sigma ** 2)[:, None, :]
            norms = np.linalg.norm(shift, axis=1)
            external = np.where(np.isfinite(norms).any(axis=1),
                                np.where(np.isfinite(norms), norms, -np.inf).max(axis=1), np.nan)
    for a in (r, w, mdb):
        a[~ok] = np.nan
    t[~ok], external[~ok] = np.nan, np.nan

    # control: the point's components in its level frame, weighted ones only
    comp = ctrl.components() & (ctrl.sigma > 0)
    qpp = np.einsum("gii->gi", q_point[ctrl.point])
    sig2 = ctrl.sigma ** 2
    c_used = comp & ctrl.active[:, None]
    c_qvv = np.where(c_used, sig2 - qpp, sig2 + qpp)
    cv = -result.control_residual
    with np.errstate(invalid="ignore", divide="ignore"):
        c_r = np.where(c_used, c_qvv / np.where(sig2 > 0, sig2, np.nan), np.nan)
        # a component without redundancy (the point fixed by this control alone) has no test
        c_untestable = c_used & ~(c_r > R_MIN)
        c_w = np.where(comp & ~c_untestable, cv / np.sqrt(c_qvv), np.nan)
        c_mdb = np.where(c_untestable, np.inf, np.where(c_used, d0 * ctrl.sigma / np.sqrt(c_r), np.nan))
        # the point moves by Q_pp P e_c nabla_c for a bias nabla_c in component c
        c_shift = np.linalg.norm(q_point[ctrl.point] * (np.where(c_untestable, np.nan, c_mdb) / sig2)[:, None, :],
                                 axis=1)
        c_ext = np.nanmax(np.where(np.isfinite(c_shift), c_shift, -np.inf), axis=1)
        c_ext[~np.isfinite(c_ext)] = np.nan
    g_r, g_w, g_mdb, g_ext, g_partner, g_rho = _geodetic(problem, result, d0)
    photo = _photo_observations(problem, result, d0, s0)
    vpv = float(result.sigma0 ** 2 * result.dof) if result.dof > 0 else 0.0
    return ObservationStatistics(
        geodetic_r=g_r, geodetic_w=g_w, geodetic_tau=g_w / s0, geodetic_mdb=g_mdb, geodetic_external=g_ext,
        ray_qvv=qvv, ray_r=r, ray_w=w, ray_tau=w / s0, ray_t=t, ray_t_dof=t_dof, ray_mdb=mdb,
        ray_external=external,
        control_r=c_r, control_w=c_w, control_tau=c_w / s0, control_mdb=c_mdb,
        control_external=c_ext, dof=result.dof,
        vpv=vpv, sigma0=result.sigma0, global_test=global_test(vpv, result.dof, alpha_global),
        photo=photo, geodetic_partner=g_partner, geodetic_rho=g_rho)


def _photo_observations(problem, result, d0, s0):
    """r, w, tau and MDB of every component of the photos' observations (GNSS, IMU): they
    depend on their photo only, so Q_vv = Q_ll -/+ J Q_jj J' (active / switched off) with Q_jj
    the photo's cofactor block and J the observation's Jacobian by the photo."""
    lin = result.linearization
    if not lin.photo_obs:
        return None
    scale = result.variance_factor or 1.0
    out = {}
    for kind, obs in lin.photo_obs.items():
        rows = getattr(problem, kind)
        # the diagonal of J Q_jj J' only
        jq = np.matmul(obs.jacobian, result.photo_cov[rows.photo] / scale)
        q = np.einsum("kil,kil->ki", jq, obs.jacobian)
        if getattr(result, "border", None) is not None and obs.jac_theta is not None:
            q = q + result.border.photo_observation_terms(obs.jacobian, obs.jac_theta, rows.photo)
        qll = rows.sigma ** 2
        qvv = np.where(rows.active[:, None], qll - q, qll + q)
        v = -result.photo_residual[kind]
        with np.errstate(invalid="ignore", divide="ignore"):
            r = np.where(rows.active[:, None], qvv / qll, np.nan)
            w = v / np.sqrt(qvv)
            out[kind] = {"r": r, "w": w, "tau": w / s0, "mdb": d0 * rows.sigma / np.sqrt(r)}
    return out


def _geodetic(problem, result, d0):
    """(r, w, MDB, external reliability) of the geodetic observations, network by network:
    Q_vv = Q_ll -/+ A Q_c A' with Q_c the network's full cofactor block and Q_ll its
    observations' covariance (correlated groups included; r_i = (Q_vv P)_ii with P the inverse
    of the active ones'; the external reliability with the observation's own weight)."""
    from ..marginals.covariance import cluster_cofactors
    from ..linearize.kinds import GeodeticObservations
    obs = problem.geodetic
    k = 0 if obs is None else len(obs.ids)
    r, w, mdb, ext = np.full(k, np.nan), np.full(k, np.nan), np.full(k, np.nan), np.full(k, np.nan)
    partner, partner_rho = np.full(k, -1), np.zeros(k)
    st = result.structure
    if not k or st.clusters is None:
        return r, w, mdb, ext, partner, partner_rho
    cl, m = st.clusters, len(problem.points.ids)
    # the design matrix of the linearization the cofactors belong to (a sequential block's base)
    A = getattr(result, "geodetic_design", None)
    if A is None:
        _, A = GeodeticObservations.linearize(problem, result.base_state, result.linearization.point_level)
    fixed_unknown = np.zeros(A.shape[1], dtype=bool)
    fixed_unknown[:3 * m] = result.fixed.ravel()
    A = A.tocoo()
    keep = ~fixed_unknown[A.col] & (A.data != 0)
    row, col, val = A.row[keep], A.col[keep], A.data[keep]
    cc = cl.unknown_cluster[col]
    lo, hi = np.full(k, np.iinfo(np.int64).max), np.full(k, -1)
    np.minimum.at(lo, row, cc)
    np.maximum.at(hi, row, cc)
    of_obs = np.where((lo == hi) & (hi >= 0), hi, -1)          # all its unknowns in one network
    # covariance pairs (i, j, c_ij) of the correlated groups
    groups = getattr(obs, "cov_groups", None) or []
    pi = np.concatenate([np.repeat(idx, len(idx)) for idx, _ in groups] + [np.zeros(0, np.int64)])
    pj = np.concatenate([np.tile(idx, len(idx)) for idx, _ in groups] + [np.zeros(0, np.int64)])
    pv = np.concatenate([cov.ravel() for _, cov in groups] + [np.zeros(0)])
    z = result.slot_inverse if result.slot_inverse is not None else result.selected_inverse
    qcs = cluster_cofactors(st, z, result.inverses[1], result.normals.WC)
    v = -result.geodetic_residual
    # observations by network, their positions inside it, and the design entries by network
    order = np.argsort(of_obs, kind="stable")
    bounds = np.searchsorted(of_obs[order], np.arange(-1, len(cl.size) + 1))
    slot = np.empty(k, dtype=np.int64)
    slot[order] = np.arange(k) - np.repeat(bounds[:-1], np.diff(bounds))
    e_order = np.argsort(of_obs[row], kind="stable")
    e_bounds = np.searchsorted(of_obs[row][e_order], np.arange(-1, len(cl.size) + 1))
    for c in range(len(cl.size)):
        rows = order[bounds[c + 1]:bounds[c + 2]]
        if not len(rows):
            continue
        kk, pos = int(st.cluster_group_of[c]), int(st.cluster_pos_in[c])
        u = int(st.group_u[kk])
        e = e_order[e_bounds[c + 1]:e_bounds[c + 2]]
        # the design rows (a few entries each: sparse; duplicates summed)
        a = sp.csr_matrix((val[e], (slot[row[e]], cl.unknown_local[col[e]])), shape=(len(rows), u))
        # a Q_c: by solves with a' when the network is in the band (its Q_c is not formed),
        # else from the network's cofactor block; once, for a Q_c a' (symmetric) and the shifts
        qc = qcs[kk]
        aq = np.asarray(a @ qc[pos]) if isinstance(qc, np.ndarray) else qc.left_product(pos, a)
        aqa = np.asarray(a @ aq.T).T
        q = np.diag(obs.sigma[rows] ** 2)
        mine = (of_obs[pi] == c) & (of_obs[pj] == c)
        q[slot[pi[mine]], slot[pj[mine]]] = pv[mine]
        act = obs.active[rows]
        qvv = np.where(act[:, None] & act[None, :], q - aqa, 0.0)
        qvv[np.diag_indices(len(rows))] = np.where(act, np.diag(q - aqa), np.diag(q + aqa))
        with np.errstate(invalid="ignore", divide="ignore"):
            rr = np.full(len(rows), np.nan)
            if mine.any():        # correlated groups: r = diag(Q_vv P) with P = Q_ll^-1
                p_act = np.linalg.inv(q[np.ix_(act, act)]) if act.any() else np.zeros((0, 0))
                rr[act] = np.einsum("ij,ji->i", qvv[np.ix_(act, act)], p_act)
            else:                 # P diagonal: the same, without inverting Q_ll
                rr[act] = np.diag(qvv)[act] / np.diag(q)[act]
            r[rows] = rr
            w[rows] = v[rows] / np.sqrt(np.diag(qvv))
            mdb[rows] = d0 * obs.sigma[rows] / np.sqrt(rr)
            # the network's points move by Q_c a_i' nabla_i / sigma_i^2 (its points' unknowns
            # come first in the local numbering, three each)
            shift = aq * (mdb[rows] / obs.sigma[rows] ** 2)[:, None]
            n_pts = int(np.count_nonzero(st.cluster_groups[kk].unknowns[pos] < 3 * m)) // 3
            tri = shift[:, :3 * n_pts].reshape(len(rows), n_pts, 3)
            ext[rows] = np.linalg.norm(tri, axis=2).max(axis=1) if n_pts else np.nan
            # each observation's most correlated test in its network (separability)
            d = np.sqrt(np.abs(np.diag(qvv)))
            rho = qvv / np.outer(d, d)
        rho[~(act[:, None] & act[None, :])] = 0.0
        np.fill_diagonal(rho, 0.0)
        rho[~np.isfinite(rho)] = 0.0
        if len(rows) > 1:
            j = np.argmax(np.abs(rho), axis=1)
            partner[rows] = np.where(rho[np.arange(len(rows)), j] != 0, rows[j], -1)
            partner_rho[rows] = rho[np.arange(len(rows)), j]
    return r, w, mdb, ext, partner, partner_rho


def observation_rows(problem, stats, alpha=0.001, rejected=None):
    """Per residual row (image measurements, then control, then geodetic observations, as the
    residual layer lists them): redundancy (of a ray or control point: the sum over its
    components, so that the rows sum to the degrees of freedom), w, tau and MDB (mm for image
    measurements, m for control, the observation's unit for geodetic ones) of its component
    with the largest |w|, the 2D test of rays, the external reliability (m: how far the
    observation's MDB would move its point, the farthest moved point of a network for a
    geodetic observation), and the flag "ok",
    "suspect" (|w| or the 2D test above its critical value at ``alpha``), "off", "check" or
    "rejected" (``rejected``: {row: reason} from engine.quality.snooping.rejected_rows, the reason in
    "reason")."""
    from ..geometry.geodetic import ANGULAR
    from ..problem.geodetic_tables import from_radians
    crit_w = float(norm.ppf(1 - alpha / 2))

    def worst(w, *others):
        # |w| equal to 1e-6 relative (a point on two rays has w_x = -w_y exactly) pick the
        # first component, whatever the rounding of the last digits
        with np.errstate(invalid="ignore"):
            a = np.where(np.isfinite(w), np.abs(w), -1.0)
            a = np.round(a / np.maximum(a.max(axis=1, keepdims=True), 1e-300), 6)
        i = np.argmax(a, axis=1)[:, None]
        return [np.take_along_axis(x, i, axis=1)[:, 0] for x in (w,) + others]

    rays, ctrl, geo = problem.rays, problem.control, problem.geodetic
    rw, rtau, r_mdb = worst(stats.ray_w, stats.ray_tau, stats.ray_mdb)
    r_red = stats.ray_r.sum(axis=1)                 # trace(Q_vv P) of the ray: NaN if not used
    cw, ctau, cm = worst(stats.control_w, stats.control_tau, stats.control_mdb)
    observed = np.isfinite(stats.control_r)
    cr = np.where(observed.any(axis=1), np.where(observed, stats.control_r, 0.0).sum(axis=1), np.nan)
    k_g = 0 if geo is None else len(geo.ids)
    g_mdb = stats.geodetic_mdb.copy()
    if k_g:
        ang = np.isin(geo.kind, ANGULAR)
        g_mdb[ang] = from_radians(g_mdb[ang], problem.geodetic_units[ang])
    ph_red, ph_w, ph_tau, ph_mdb, ph_active = [], [], [], [], []
    for kind, st in (stats.photo or {}).items():      # GNSS (m), IMU (deg in the layer)
        pw, ptau, pm = worst(st["w"], st["tau"], st["mdb"])
        ph_red.append(np.where(np.isfinite(st["r"]).any(axis=1), np.nansum(st["r"], axis=1), np.nan))
        ph_w.append(pw)
        ph_tau.append(ptau)
        ph_mdb.append(np.degrees(pm) if kind == "imu" else pm)
        ph_active.append(getattr(problem, kind).active)
    n_ph = sum(len(a) for a in ph_active)
    out = {
        "redundancy": np.r_[r_red, cr, stats.geodetic_r, *ph_red],
        "w": np.r_[rw, cw, stats.geodetic_w, *ph_w],
        "tau": np.r_[rtau, ctau, stats.geodetic_tau, *ph_tau],
        "mdb": np.r_[r_mdb, cm, g_mdb, *ph_mdb],
        "test_2d": np.r_[stats.ray_t, np.full(len(ctrl.point) + k_g + n_ph, np.nan)],
        "external": np.r_[stats.ray_external, stats.control_external, stats.geodetic_external,
                          np.full(n_ph, np.nan)],
    }
    active = np.r_[rays.active, ctrl.active, geo.active if k_g else np.zeros(0, bool), *ph_active]
    # the 2D test at its own degrees of freedom (engine.quality.statistics.ray_test_2d)
    t_dof = stats.ray_t_dof if stats.ray_t_dof is not None else np.full(len(rays.photo), 2)
    crit_2d = np.r_[np.where(t_dof > 0, chi2.ppf(1 - alpha, np.maximum(t_dof, 1)), np.nan),
                    np.full(len(ctrl.point) + k_g + n_ph, np.nan)]
    with np.errstate(invalid="ignore"):
        suspect = (np.abs(out["w"]) > crit_w) | (out["test_2d"] > crit_2d)
    check = np.r_[np.zeros(len(rays.photo), bool), ctrl.kind == KIND_CHECK, np.zeros(k_g + n_ph, bool)]
    out["flag"] = np.where(check, "check", np.where(~active, "off", np.where(suspect, "suspect", "ok"))
                           ).astype(object)
    out["reason"] = np.full(len(active), None, dtype=object)
    _reasons_of_rays(problem, stats, out)
    for i, why in (rejected or {}).items():
        out["flag"][i] = "rejected"
        out["reason"][i] = why
    return out


def _reasons_of_rays(problem, stats, out):
    """Why an image measurement keeps its flag where the numbers alone do not say it: a ray
    of a point left with two rays (their tests are the same, so a blunder cannot be assigned
    to one: data snooping drops the point), a ray without redundancy (no test)."""
    from ..problem.keys import measurement_keys
    rays = problem.rays
    active = rays.active.copy()
    n_rays = np.bincount(rays.point[active], minlength=len(problem.points.ids))
    controlled = np.zeros(len(problem.points.ids), dtype=bool)
    ctrl = problem.control
    if len(ctrl.point):
        comp = ctrl.components() & (ctrl.sigma > 0) & ctrl.active[:, None]
        controlled[ctrl.point[comp.any(axis=1)]] = True
    k = len(rays.photo)
    untestable = active & ~np.isfinite(stats.ray_w).any(axis=1) & np.isfinite(stats.ray_r).all(axis=1)
    out["reason"][:k][untestable] = ("not testable: no redundancy (its point has too few other "
                                     "observations)")
    c_observed = np.isfinite(stats.control_r)
    c_untestable = ctrl.active & c_observed.any(axis=1) & ~np.isfinite(stats.control_w).any(axis=1)
    out["reason"][k:k + len(ctrl.point)][c_untestable] = (
        "not testable: no redundancy (its point is fixed by this control alone)")
    pair = active & (n_rays[rays.point] == 2) & ~controlled[rays.point] & (out["flag"][:k] == "suspect")
    for i in np.flatnonzero(pair):
        other = np.flatnonzero(active & (rays.point == rays.point[i]))
        other = other[other != i]
        key = measurement_keys(problem.photos.ids[rays.photo[other]], problem.points.ids[rays.point[other]])[0]
        out["reason"][i] = (f"cannot be told from {key}: point {problem.points.ids[rays.point[i]]} has two "
                            "rays, whose tests are the same (eliminate drops the point)")


def all_w(problem, stats):
    """Every active component's w (both coordinates of the rays, the control components, the
    geodetic observations): what the histogram of the report shows."""
    geo = problem.geodetic
    parts = [stats.ray_w[problem.rays.active].ravel(), stats.control_w[problem.control.active].ravel()]
    if geo is not None:
        parts.append(stats.geodetic_w[geo.active])
    for kind, st in (stats.photo or {}).items():
        parts.append(st["w"][getattr(problem, kind).active].ravel())
    w = np.concatenate(parts)
    return w[np.isfinite(w)]
