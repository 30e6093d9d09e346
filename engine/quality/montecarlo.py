"""The Monte Carlo critical value of the largest |w| of a block (Lehmann 2012, J Geod 86:
"On the formulation of the alternative hypothesis for geodetic outlier detection", and Lehmann
2012, "Improved critical values for extreme normalized and studentized residuals in
Gauss-Markov models").

Under the null hypothesis the residuals are v = -Q_vv P e with e ~ N(0, Q_ll): the residuals of
adjusting pure noise. Each draw adjusts a noise vector with the block's own factorization (the
linear system at the solution: one reduced right-hand side, one solve of the band, one
back-substitution; no new factorization), standardizes its residuals with the block's
redundancy numbers, w_i = v_i / (sigma_i sqrt(r_i)), and keeps max |w| over the tested
components; the critical value is the (1 - alpha) quantile of those maxima, with its Monte
Carlo uncertainty from the order statistics. Unlike Šidák's, it accounts for the correlation
of the tests, so an error-free block shows a flag with probability alpha, not less. Draws go
in batches through the solves (several right-hand sides at once).

Covered: image measurements, control, GNSS and IMU; blocks with geodetic networks or global
unknowns (calibrated cameras, GNSS corrections) are refused (InputError) for now.
"""
import time
from dataclasses import replace

import numpy as np
from scipy.stats import norm

from ..errors import CancelledError, InputError
from ..linearize.normals import add_rows
from ..reduced.schur import back_substitute, reduced_rhs
from .statistics import R_MIN

BATCH_VALUES = 4e6      # doubles per per-ray array of a batch (bounds the batch's memory)


def _testable(r, active):
    return active & np.isfinite(r) & (r > R_MIN)


def monte_carlo_critical_value(problem, result, stats, alpha=0.05, draws=1000, seed=1,
                               progress=None, is_cancelled=None):
    """(critical value, (low, high) 95 % interval of it, seconds) of max |w| at family-wise
    ``alpha`` by ``draws`` noise adjustments (module docstring); ``stats``: the block's
    engine.quality.statistics.ObservationStatistics (its redundancy numbers)."""
    st = result.structure
    if st.cluster_groups or getattr(result, "params", None) is not None:
        raise InputError("BLUNDERS", "the Monte Carlo critical value is not available yet for blocks "
                         "with geodetic networks or estimated global unknowns (calibration, GNSS "
                         "corrections): use the family-wise (Šidák) rule")
    t0 = time.perf_counter()
    lin, nm, rays, ctrl = result.linearization, result.normals, problem.rays, problem.control
    k, m = len(rays.photo), len(problem.points.ids)
    used = rays.active & ~result.absent[rays.point] if result.absent is not None else rays.active
    sw = np.sqrt(lin.weight)                                          # (k, 2): 1/sigma, 0 when off
    b, c = lin.jac_photo * sw[:, :, None], lin.jac_point * sw[:, :, None]
    ray_test = _testable(stats.ray_r, used[:, None])
    ray_scale = np.where(ray_test, 1.0 / np.sqrt(np.where(ray_test, stats.ray_r, 1.0)), 0.0)
    cw = np.sqrt(lin.control_weight)                                  # (g, 3)
    ctrl_test = _testable(stats.control_r, (cw > 0))
    ctrl_scale = np.where(ctrl_test, 1.0 / np.sqrt(np.where(ctrl_test, stats.control_r, 1.0)), 0.0)
    photo = []
    for kind, obs in (lin.photo_obs or {}).items():
        w_ = np.sqrt(obs.weight)
        test = _testable(stats.photo[kind]["r"], w_ > 0)
        photo.append((obs, w_, np.where(test, 1.0 / np.sqrt(np.where(test, stats.photo[kind]["r"], 1.0)), 0.0)))
    fixed = result.fixed
    rng = np.random.default_rng(seed)
    batch = int(max(1, min(draws, BATCH_VALUES // max(2 * k, 1))))
    maxima = []
    while len(maxima) < draws:
        if is_cancelled is not None and is_cancelled():
            raise CancelledError("The Monte Carlo critical value was cancelled by the user.")
        q = min(batch, draws - len(maxima))
        # whitened noise z = P^1/2 e ~ N(0, I) on the observed components
        z = rng.standard_normal((k, 2, q)) * ((sw > 0) & used[:, None])[:, :, None]
        zc = rng.standard_normal(cw.shape + (q,)) * (cw > 0)[:, :, None]
        g_photo = st.sum_per_photo(np.einsum("kri,krq->kiq", b, z))             # A' P e
        g_point = st.sum_per_point(np.einsum("kri,krq->kiq", c, z))
        add_rows(g_point, ctrl.point, zc * cw[:, :, None])
        zp = []
        for obs, w_, _ in photo:
            zo = rng.standard_normal(w_.shape + (q,)) * (w_ > 0)[:, :, None]
            add_rows(g_photo, obs.photo, np.einsum("pri,prq->piq", obs.jacobian * w_[:, :, None], zo))
            zp.append(zo)
        g_point[fixed] = 0.0
        # dx = N^-1 A' P e by the block's factorization (engine.reduced.schur)
        noise = replace(nm, g_photo=g_photo, g_point=g_point)
        r = reduced_rhs(st, noise, result.inverses, rays.point, st.singles)
        dx_photo = st.from_ordered(result.factor.solve(r).reshape(-1, q))
        dx_point, _ = back_substitute(noise, result.inverses, dx_photo, rays.photo, st)
        # whitened residuals P^1/2 v = P^1/2 A dx - z, standardized by sqrt(r)
        v = np.einsum("kri,kiq->krq", b, dx_photo[rays.photo]) + np.einsum("kri,kiq->krq", c, dx_point[rays.point]) - z
        worst = np.abs(v * ray_scale[:, :, None]).reshape(-1, q).max(axis=0)
        if len(ctrl.point):
            vc = dx_point[ctrl.point] * cw[:, :, None] - zc
            worst = np.maximum(worst, np.abs(vc * ctrl_scale[:, :, None]).reshape(-1, q).max(axis=0, initial=0.0))
        for (obs, w_, scale), zo in zip(photo, zp):
            vo = np.einsum("pri,piq->prq", obs.jacobian, dx_photo[obs.photo]) * w_[:, :, None] - zo
            worst = np.maximum(worst, np.abs(vo * scale[:, :, None]).reshape(-1, q).max(axis=0, initial=0.0))
        maxima.extend(worst.tolist())
        if progress is not None:
            progress(len(maxima) / draws, f"Monte Carlo critical value: {len(maxima)} of {draws} draws")
    maxima = np.sort(np.asarray(maxima))
    n = len(maxima)
    j = (1 - alpha) * n
    half = norm.ppf(0.975) * np.sqrt(n * alpha * (1 - alpha))       # order statistics' 95 % band
    lo, hi = int(np.clip(np.floor(j - half), 0, n - 1)), int(np.clip(np.ceil(j + half), 0, n - 1))
    return float(np.quantile(maxima, 1 - alpha)), (float(maxima[lo]), float(maxima[hi])), time.perf_counter() - t0
