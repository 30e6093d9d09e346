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
    2D test of a ray    T = v' Q_vv^-1 v            (chi-square with 2 dof)
For a ray a = (photo j, point p) with rows [B C]: A Q_xx A' = B Q_jj B' + C Q_pp C' + B Q_jp C'
+ (B Q_jp C')', and Q_jp = -[S^-1 W V^-1]_jp = -sum_j' Z_jj' W_j'p V_p^-1, whose blocks Z of
S^-1 are all on the band of the selected inverse (the photos that see a point are coupled).
External reliability: the shift of the ray's point caused by its MDB,
    nabla x_p = (Q_pj B' + Q_pp C') P_a e_c nabla_c   (metres, the larger of x and y).
Global test: v'Pv against chi-square(dof) at ALPHA_GLOBAL, two-sided.
"""
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2, norm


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
    dof: int
    vpv: float
    sigma0: float
    global_test: dict          # statistic, lower, upper, alpha, passed


def mdb_factor(alpha, power):
    """delta0 = z(1 - alpha/2) + z(power): the non-centrality of a one-dimensional w-test."""
    return float(norm.ppf(1 - alpha / 2) + norm.ppf(power))


def global_test(vpv, dof, alpha):
    """Two-sided chi-square test of v'Pv (a-priori sigma0 = 1) with dof degrees of freedom."""
    lower, upper = float(chi2.ppf(alpha / 2, dof)), float(chi2.ppf(1 - alpha / 2, dof))
    return {"statistic": float(vpv), "lower": lower, "upper": upper, "alpha": alpha,
            "passed": bool(lower <= vpv <= upper)}


def photo_point_cross(structure, z, normals, inverses):
    """(k, 6, 3) Q_jp of every ray's photo and point: -sum_j' Z_jj' W_j'p V_p^-1 (single points;
    rays of points in geodetic networks get NaN)."""
    v_inv = inverses[0]
    W = normals.W
    out = np.full(W.shape, np.nan)
    zs = z.data[structure.slot_index].reshape(-1, 6, 6)
    both = np.concatenate([zs, np.swapaxes(zs, 1, 2)])
    for g in structure.groups:
        y = np.matmul(W[g.rays], v_inv[g.points][:, None])              # (P, n, 6, 3)
        blocks = both[g.full_slot + structure.n_slots * g.full_trans]    # (P, n, n, 6, 6)
        out[g.rays] = -np.matmul(blocks, y[:, None]).sum(axis=2)
    return out


def observation_statistics(problem, result, alpha=0.001, power=0.80, alpha_global=0.05):
    """:class:`ObservationStatistics` of a converged :class:`BlockResult` (with covariances)."""
    lin, st = result.linearization, result.structure
    rays, ctrl = problem.rays, problem.control
    scale = result.variance_factor or 1.0
    q_photo = result.photo_cov / scale
    q_point = result.point_cov / scale
    q_jp = photo_point_cross(st, result.selected_inverse, result.normals, result.inverses)
    B, C = lin.jac_photo, lin.jac_point                                  # (k, 2, 6), (k, 2, 3)
    bq = np.matmul(B, q_jp)                                              # (k, 2, 3)
    cross = np.matmul(bq, np.swapaxes(C, 1, 2))
    aqa = (np.matmul(np.matmul(B, q_photo[rays.photo]), np.swapaxes(B, 1, 2))
           + np.matmul(np.matmul(C, q_point[rays.point]), np.swapaxes(C, 1, 2))
           + cross + np.swapaxes(cross, 1, 2))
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
        w = v / np.sqrt(qvv_d)
        det = qvv[:, 0, 0] * qvv[:, 1, 1] - qvv[:, 0, 1] * qvv[:, 1, 0]     # 2x2, explicitly
        t = (qvv[:, 1, 1] * v[:, 0] ** 2 - 2 * qvv[:, 0, 1] * v[:, 0] * v[:, 1]
             + qvv[:, 0, 0] * v[:, 1] ** 2) / det
        mdb = d0 * rays.sigma / np.sqrt(r)
        # shift of the point by the MDB of each coordinate: (Q_pj B' + Q_pp C') P e_c nabla_c
        g = (np.matmul(np.swapaxes(q_jp, 1, 2), np.swapaxes(B, 1, 2))
             + np.matmul(q_point[rays.point], np.swapaxes(C, 1, 2)))     # (k, 3, 2)
        shift = g * (mdb / rays.sigma ** 2)[:, None, :]
        external = np.linalg.norm(shift, axis=1).max(axis=1)
    ok = np.isfinite(q_jp).all(axis=(1, 2))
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
        c_w = np.where(comp, cv / np.sqrt(c_qvv), np.nan)
        c_mdb = np.where(c_used, d0 * ctrl.sigma / np.sqrt(c_r), np.nan)
    vpv = float(result.sigma0 ** 2 * result.dof) if result.dof > 0 else 0.0
    return ObservationStatistics(
        ray_qvv=qvv, ray_r=r, ray_w=w, ray_tau=w / s0, ray_t=t, ray_mdb=mdb, ray_external=external,
        control_r=c_r, control_w=c_w, control_tau=c_w / s0, control_mdb=c_mdb, dof=result.dof,
        vpv=vpv, sigma0=result.sigma0, global_test=global_test(vpv, result.dof, alpha_global))
