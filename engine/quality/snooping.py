"""Data snooping (Baarda) by sequential elimination: the observation with the largest |w| above
the critical value z(1 - alpha/2) (alpha per test, or from the family-wise level:
engine.quality.critical) is switched off by a sequential update (no new adjustment),
the tests are computed again from the updated system, and so on until no test exceeds the
critical value or MAX_REJECTIONS; then the block is relinearized. An image measurement is
removed as a whole ray (its larger |w| of x and y is its test value), a control point with all
its components. A removal that would leave a point or photo undetermined is skipped (the next
largest is taken) and reported.
"""
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import norm

from ..errors import UndeterminedError
from ..quality.statistics import observation_statistics, ray_cofactors


SWITCH = {"image": "rays", "control": "control", "geodetic": "geodetic", "gnss": "gnss",
          "imu": "imu"}   # update() keywords


@dataclass
class Rejection:
    step: int
    kind: str            # "image", "control" or "geodetic"
    index: int           # into problem.rays / control / geodetic
    key: str
    w: float             # its test value when it was rejected
    also: tuple = ()     # rays rejected with it (the other ray of a point dropped whole)
    point: str = ""      # the point dropped, when a pair of rays could not be told apart
    inseparable: tuple = ()   # (key, rho) of the other suspects its test could not be told from

    @property
    def reason(self):
        if self.point:
            return (f"data snooping, step {self.step}: |w| = {abs(self.w):.2f}, point {self.point} "
                    "dropped with its two rays (a blunder in one of them cannot be located)")
        text = f"data snooping, step {self.step}: |w| = {abs(self.w):.2f}"
        if self.inseparable:
            text += "; not separable from " + ", ".join(f"{k} (rho {r:+.2f})" for k, r in self.inseparable) + \
                    ": the blunder may be in either"
        return text


@dataclass
class SnoopingReport:
    rejections: list = field(default_factory=list)   # the observations off at the end
    skipped: list = field(default_factory=list)      # (key, why) removals refused
    readmitted: list = field(default_factory=list)   # (Rejection, its re-test |w|, after step)
    inseparable: list = field(default_factory=list)  # (rejected key, other suspect's key, rho)
    stopped: str = ""
    critical_value: float = 0.0
    seconds: float = 0.0


def _key(problem, kind, i):
    """The observation's key (as the residual layer's), for one observation."""
    from ..problem.keys import control_keys_of, geodetic_keys_of, measurement_keys, photo_keys
    if kind == "image":
        r = problem.rays
        return str(measurement_keys(problem.photos.ids[r.photo[i:i + 1]], problem.points.ids[r.point[i:i + 1]])[0])
    if kind == "control":
        return str(control_keys_of(problem.points.ids[problem.control.point[i:i + 1]])[0])
    if kind in ("gnss", "imu"):
        return str(photo_keys(problem, kind)[i])
    return str(geodetic_keys_of(problem.geodetic.ids[i:i + 1])[0])


def tested_values(problem, stats):
    """[(kind, index array, |w| array)] of the active observations (NaN where not testable)."""
    rays, ctrl, geo = problem.rays, problem.control, problem.geodetic
    with np.errstate(invalid="ignore"):
        rw = np.nanmax(np.where(np.isfinite(stats.ray_w), np.abs(stats.ray_w), -np.inf), axis=1)
        cw = np.nanmax(np.where(np.isfinite(stats.control_w), np.abs(stats.control_w), -np.inf), axis=1)
    out = [("image", np.flatnonzero(rays.active), rw[rays.active]),
           ("control", np.flatnonzero(ctrl.active), cw[ctrl.active])]
    if geo is not None:
        act = np.flatnonzero(geo.active)
        out.append(("geodetic", act, np.abs(stats.geodetic_w[act])))
    for kind, st in (stats.photo or {}).items():     # a GNSS / IMU row as a whole
        act = np.flatnonzero(getattr(problem, kind).active)
        with np.errstate(invalid="ignore"):
            w = np.nanmax(np.where(np.isfinite(st["w"]), np.abs(st["w"]), -np.inf), axis=1)
        out.append((kind, act, w[act]))
    return out


def _pair_of(problem, kind, i):
    """The other ray of ``i``'s point when that point has exactly two active rays and no
    active control (then both rays have the same test and the blunder cannot be assigned to
    either), else None."""
    if kind != "image":
        return None
    rays, ctrl = problem.rays, problem.control
    p = rays.point[i]
    mine = np.flatnonzero(rays.active & (rays.point == p))
    if len(mine) != 2:
        return None
    rows = np.flatnonzero(ctrl.point == p)
    if len(rows) and (ctrl.components(rows) & (ctrl.sigma[rows] > 0) & ctrl.active[rows, None]).any():
        return None
    return int(mine[mine != i][0])


def _inseparable(prob, seq, stats, kind, i, candidates):
    """((key, rho), ...) of the other suspects (above the critical value) of ``i``'s point whose
    test is correlated with ``i``'s beyond RHO_SEPARABLE (engine.quality.separability)."""
    from .separability import RHO_SEPARABLE, correlations
    suspects = {(k, j) for _, k, j in candidates}
    if kind == "geodetic" and stats.geodetic_partner is not None:
        pairs = [("geodetic", int(stats.geodetic_partner[i]), float(stats.geodetic_rho[i]))]
    else:
        pairs = correlations(prob, seq.result(), stats, kind, i)
    return tuple((_key(prob, k, j), rho) for k, j, rho in pairs
                 if (k, j) in suspects and abs(rho) > RHO_SEPARABLE)


def _retest(stats, kind, i, problem):
    """The test value an observation switched off would have back in: for a ray, from its
    predicted residual v_o and cofactor Q_o = Q_ll + A Q A' (the ray's two coordinates
    together), v = Q_ll Q_o^-1 v_o and Q_vv = Q_ll Q_o^-1 Q_ll (the update of the solution by
    the ray), the larger |v_c| / sqrt(Q_vv,cc); for one-component observations that is the
    predicted |w| itself, and for control and GNSS/IMU components the predicted |w| of each (an
    approximation of their joint return). NaN when there is none."""
    if kind == "image":
        sig2 = problem.rays.sigma[i] ** 2
        qo = stats.ray_qvv[i]
        vo = stats.ray_w[i] * np.sqrt(np.diag(qo))        # the predicted residual back from w
        if not np.isfinite(vo).all():
            w = stats.ray_w[i]
        else:
            g = np.linalg.solve(qo, np.column_stack([vo, np.diag(sig2)]))
            v_in = sig2 * g[:, 0]
            q_in = sig2[:, None] * g[:, 1:]
            w = v_in / np.sqrt(np.diag(q_in))
    elif kind == "control":
        w = stats.control_w[i]
    elif kind == "geodetic":
        w = stats.geodetic_w[i:i + 1]
    else:
        w = stats.photo[kind]["w"][i]
    w = np.abs(np.asarray(w, dtype=float))
    return float(np.max(w[np.isfinite(w)])) if np.isfinite(w).any() else float("nan")


def _readmit(seq, prob, stats, report, readmitted_once):
    """Re-test the observations rejected so far and switch back on those whose predicted
    residual is no longer significant (each at most once, so the sequence ends); whether any
    was."""
    back = [(r, _retest(stats, r.kind, r.index, prob)) for r in report.rejections
            if not r.point and (r.kind, r.index) not in readmitted_once]
    back = [(r, t) for r, t in back if np.isfinite(t) and t <= report.critical_value]
    if not back:
        return False
    on = {}
    for r, _ in back:
        on.setdefault(f"{SWITCH[r.kind]}_on", []).append(r.index)
    seq.update(**on)
    for r, t in back:
        readmitted_once.add((r.kind, r.index))
        report.rejections.remove(r)
        report.readmitted.append((r, t, len(report.rejections) + len(report.readmitted)))
    return True


def data_snooping(seq, alpha=0.001, power=0.80, max_rejections=20, relinearize=True,
                  progress=None, is_cancelled=None, alpha_family=None, drop_pairs=True, reinsert=True):
    """Eliminate blunders from a :class:`engine.sequential.block.SequentialBlock` in place; returns
    the :class:`SnoopingReport`. ``alpha``: the per-test level; with ``alpha_family`` the level
    is the family-wise one's over the observations still active at each step
    (engine.quality.critical). ``drop_pairs``: a suspect ray of a point with two rays (and no
    control) takes its point out with both rays, as one rejection (else it is reported not
    removable). ``reinsert``: after each rejection the rejected ones are re-tested and those no
    longer significant switched back on (iterative data snooping with re-insertion: a good
    observation taken for a correlated neighbour's blunder comes back once the blunder is out).
    ``progress(fraction, message)``, ``is_cancelled()``."""
    from ..errors import CancelledError
    from .critical import count_of_tests, sidak_alpha
    t0 = time.perf_counter()
    report = SnoopingReport(critical_value=float(norm.ppf(1 - alpha / 2)))
    prob = seq.problem
    refused, readmitted_once = set(), set()
    # the rays' A Q A' kept current by the block's low-rank corrections instead of recomputed
    # from the S^-1 blocks at every step (not with geodetic networks: their couplings differ)
    track = not seq.structure.cluster_groups and seq.statistics_current
    if track:
        seq.track_ray_cofactors(ray_cofactors(prob, seq.result()))
    while True:
        if is_cancelled is not None and is_cancelled():
            raise CancelledError("Data snooping cancelled by the user.")
        if len(report.rejections) >= max_rejections:
            report.stopped = f"MAX_REJECTIONS ({max_rejections}) reached"
            break
        if alpha_family is not None:
            alpha = sidak_alpha(alpha_family, count_of_tests(prob))
            report.critical_value = float(norm.ppf(1 - alpha / 2))
        stats = observation_statistics(prob, seq.result(), alpha, power, tests_only=True,
                                       aqa=seq.ray_cofactors if track else None)
        if reinsert and _readmit(seq, prob, stats, report, readmitted_once):
            continue
        candidates = []
        for kind, idx, w in tested_values(prob, stats):
            ok = np.isfinite(w) & (w > report.critical_value)
            candidates += [(float(v), kind, int(i)) for v, i in zip(w[ok], idx[ok]) if (kind, int(i)) not in refused]
        if not candidates:
            report.stopped = "no test value above the critical value"
            break
        for v, kind, i in sorted(candidates, reverse=True):
            key = _key(prob, kind, i)
            other = _pair_of(prob, kind, i) if drop_pairs else None
            close = _inseparable(prob, seq, stats, kind, i, candidates) if other is None else ()
            try:
                if other is None:
                    seq.update(**{f"{SWITCH[kind]}_off": [i]})
                else:
                    seq.update(rays_off=[i, other], drop_undetermined=True)
            except UndeterminedError as exc:
                refused.add((kind, i))
                report.skipped.append((key, str(exc)))
                continue
            if other is None:
                report.rejections.append(Rejection(len(report.rejections) + 1, kind, i, key, v,
                                                   inseparable=close))
                report.inseparable += [(key, k, rho) for k, rho in close]
            else:
                refused.add((kind, other))
                report.rejections.append(Rejection(
                    len(report.rejections) + 1, kind, i, f"{key} + {_key(prob, kind, other)}", v,
                    also=(other,), point=str(prob.points.ids[prob.rays.point[i]])))
            if progress is not None:
                progress(min(0.9, len(report.rejections) / max_rejections),
                         f"Rejected {key} (|w| = {v:.2f})")
            break
        else:
            report.stopped = "the remaining suspects cannot be removed"
            break
    seq.track_ray_cofactors(None)
    if relinearize and report.rejections:
        # one Gauss-Newton iteration from the sequentially updated solution (which is within the
        # second order of the removals of the optimum): the final linearization and covariances
        seq.relinearize("after data snooping", 1)
    report.seconds = time.perf_counter() - t0
    return report


def rejected_rows(problem, report):
    """{residual row index: reason} of the rejections, rows in the residual layer's order
    (image measurements, control, geodetic observations, GNSS, IMU)."""
    k, g = len(problem.rays.photo), len(problem.control.point)
    q = 0 if problem.geodetic is None else len(problem.geodetic.ids)
    a = 0 if problem.gnss is None else len(problem.gnss.photo)
    offset = {"image": 0, "control": k, "geodetic": k + g, "gnss": k + g + q, "imu": k + g + q + a}
    return {offset[r.kind] + i: r.reason for r in report.rejections for i in (r.index,) + tuple(r.also)}
