"""Leave-one-out cross-validation of the ground control by sequential downdates.

For every active control point c: switch it off (a sequential update of the factorized system,
no relinearization), read the position and cofactor the block gives the point without it,
switch it on again. The discrepancy given - predicted in the point's level frame (east, north,
up) is compared with its predicted standard deviation sqrt(s0^2 Q_pp + sigma_c^2) (the block's
precision of the point without c, and the control's own sigma). A control point the datum
cannot do without (switching it off leaves the block undetermined) is reported as such.
"""
from dataclasses import dataclass

import numpy as np

from ..problem.model import KIND_COMPONENTS, KIND_NAMES
from ..errors import UndeterminedError


@dataclass
class CrossValidation:
    ids: np.ndarray          # (g,) point ids of the control rows tested
    kind: np.ndarray         # (g,) str
    rows: np.ndarray         # (g,) control row indices
    d: np.ndarray            # (g, 3) given - predicted, east/north/up (m); NaN: not constrained
    sigma: np.ndarray        # (g, 3) predicted standard deviation of d (m)
    status: np.ndarray       # (g,) "ok" or why not tested


def cross_validate_control(seq, progress=None, is_cancelled=None):
    """:class:`CrossValidation` of every active control point of ``seq`` (a SequentialBlock;
    left as it was)."""
    from ..errors import CancelledError
    prob = seq.problem
    ctrl = prob.control
    rows = np.flatnonzero(ctrl.active & np.isin(ctrl.kind, list(KIND_COMPONENTS)))
    g = len(rows)
    d = np.full((g, 3), np.nan)
    sig = np.full((g, 3), np.nan)
    status = np.full(g, "ok", dtype=object)
    for n, c in enumerate(rows):
        if is_cancelled is not None and is_cancelled():
            raise CancelledError("Cross-validation cancelled by the user.")
        try:
            seq.update(control_off=[c])
        except UndeterminedError:
            status[n] = "needed for the datum"
            continue
        res = seq.result()
        p = ctrl.point[c]
        level = prob.frame.level_rotations(res.state.points[[p]])[0]
        comp = np.array(KIND_COMPONENTS[ctrl.kind[c]])
        diff = level @ (ctrl.xyz[c] - res.state.points[p])
        d[n] = np.where(comp, diff, np.nan)
        var = np.einsum("ii->i", res.point_cov[p]) + ctrl.sigma[c] ** 2
        sig[n] = np.where(comp, np.sqrt(np.maximum(var, 0.0)), np.nan)
        seq.update(control_on=[c])
        if progress is not None:
            progress((n + 1) / g, f"Cross-validation of {prob.points.ids[p]}")
    return CrossValidation(prob.points.ids[ctrl.point[rows]], np.array([KIND_NAMES[k] for k in ctrl.kind[rows]]),
                           rows, d, sig, status)
