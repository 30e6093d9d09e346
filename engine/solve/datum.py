"""Datum check: does the control fix the seven parameters of a spatial similarity transform?

A block of photos and points is determined by its rays only up to a similarity transform
(3 shifts, 3 rotations, 1 scale). The control fixes it when the linearized transform, observed
through the controlled components, has rank 7, judged relative to the block: with the
coordinates scaled by the block's extent (rotations and scale act with that lever arm), a
singular value below WEAK times the largest counts as missing. That catches the near-singular
layouts that pass an exact rank test and end in a diverging adjustment: control on one line
(the rotation about it is fixed by a lever of a few metres at most, or by Earth curvature in a
geodetic frame), control in one spot of a large block, heights that all lie on a line.
"""
import numpy as np

from ..errors import DatumDefectError

WEAK = 1e-2
DATUM_NAMES = ("shift east", "shift north", "shift up", "rotation about east",
               "rotation about north", "rotation about up", "scale")


def _layout(xyz, extent):
    """What is wrong with a control layout, in words: on one line, or in one spot."""
    d = xyz[:, :2] - xyz[:, :2].mean(axis=0)
    s = np.linalg.svd(d, compute_uv=False) if len(d) > 1 else np.zeros(2)
    spread = float(np.abs(d).max()) if len(d) else 0.0
    if spread < WEAK * extent * 10:
        return f"lies in one spot (within {spread:.3g} m, in a block of {extent:.4g} m)"
    if len(s) > 1 and s[1] < 0.02 * s[0]:
        width = float(np.abs(d @ np.linalg.svd(d)[2][1]).max())
        return f"lies on one line (within {width:.3g} m of it, in a block of {extent:.4g} m)"
    return f"is badly placed for a block of {extent:.4g} m"


def similarity_jacobian(xyz):
    """(g, 3, 7): derivative of X' = X + t + r x X + s X at X by (t, r, s)."""
    g = len(xyz)
    jac = np.zeros((g, 3, 7))
    jac[:, :, :3] = np.eye(3)
    x, y, z = xyz.T
    zero = np.zeros(g)
    # r x X = [[0, z, -y], [-z, 0, x], [y, -x, 0]] @ r
    jac[:, :, 3:6] = np.stack([np.stack([zero, z, -y], -1), np.stack([-z, zero, x], -1),
                               np.stack([y, -x, zero], -1)], axis=-2)
    jac[:, :, 6] = xyz
    return jac


def check_datum(control_xyz, components, level, ids, extent=None):
    """Raise :class:`DatumDefectError` unless the controlled components fix all 7 parameters.

    control_xyz (g, 3) block frame; components (g, 3) bool, which level-frame components are
    controlled; level (g, 3, 3) block -> level rotation at each control point; ``extent``: the
    block's size (m; default the control's own spread), the lever arm of rotations and scale."""
    n_h = int(np.count_nonzero(components[:, 0] & components[:, 1]))
    n_v = int(np.count_nonzero(components[:, 2]))
    weak = ""
    if len(control_xyz):
        centre = control_xyz.mean(axis=0)
        spread = max(float(np.abs(control_xyz - centre).max()), 1e-9)
        scale = max(spread, float(extent or 0.0))
        jac = np.einsum("gij,gjk->gik", level, similarity_jacobian((control_xyz - centre) / scale))
        rows = jac[components]
    else:
        rows = np.zeros((0, 7))
    if len(rows) >= 7:
        _, s, vt = np.linalg.svd(rows, full_matrices=True)
        rank = int(np.sum(s > 1e-8 * s[0]))
        if rank >= 7 and s[6] < WEAK * s[0]:
            rank = int(np.sum(s >= WEAK * s[0]))
            weak = _layout(control_xyz, scale)
    else:
        rank = np.linalg.matrix_rank(rows) if len(rows) else 0
        _, _, vt = np.linalg.svd(rows if len(rows) else np.zeros((1, 7)), full_matrices=True)
    if rank >= 7:
        return
    # name the datum parameters the control leaves free (largest share of the null space)
    share = np.sqrt((vt[rank:] ** 2).sum(axis=0))
    free = [DATUM_NAMES[i] for i in np.argsort(-share) if share[i] > 0.3][: 7 - rank]
    if weak:
        raise DatumDefectError(
            f"Datum nearly singular: the active ground control {weak}, so it fixes "
            f"{', '.join(free)} only weakly (by a lever of less than {WEAK:.0%} of the block's extent); the "
            f"adjustment would not converge. Control: {', '.join(ids[:20])}. Add control points "
            "away from that line or spot, or switch the unsuited ones off.")
    raise DatumDefectError(
        f"Datum defect: the ground control fixes only {rank} of the 7 datum parameters of the "
        f"block; left undetermined: {', '.join(free)}. Active control: {n_h} point(s) with "
        f"horizontal and {n_v} with vertical coordinates ({', '.join(ids[:20]) or 'none'}). "
        "A block needs at least 2 horizontal control points and 3 vertical control points "
        "that are not on one line.")
