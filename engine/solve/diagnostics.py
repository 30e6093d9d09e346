"""What to tell a user whose adjustment diverged or became singular: which photos and points
moved most from their approximations, which photos fit worst, and which input mistakes the
approximations themselves betray (angles in radians, projection centres on the ground, one photo
far from the others)."""
import numpy as np

TOP = 5


def _ids(ids, order, values, unit):
    return ", ".join(f"{ids[i]} ({values[i]:.3g} {unit})" for i in order)


def divergence_hints(problem, start, state, ray_residual=None):
    """One paragraph for the error message. ``start``: the BlockState the iterations began at
    (the approximations); ``state``: where they stopped; ``ray_residual``: (k, 2) image
    residuals (mm) at ``state``, if known."""
    parts = []
    ph_ids, pt_ids = problem.photos.ids, problem.points.ids
    with np.errstate(invalid="ignore", over="ignore"):
        moved = np.linalg.norm(state.centres - start.centres, axis=1)
        turned = np.degrees(np.abs(state.angles - start.angles).max(axis=1))
    moved = np.where(np.isfinite(moved), moved, np.inf)
    order = [i for i in np.argsort(-moved)[:TOP] if moved[i] > 0]
    if order:
        parts.append("photos that moved most from their approximations: "
                     + ", ".join(f"{ph_ids[i]} ({moved[i]:.3g} m, {turned[i]:.3g} deg)" for i in order))
    both = ~np.isnan(start.points).any(axis=1)
    if both.any():
        with np.errstate(invalid="ignore", over="ignore"):
            d = np.linalg.norm(state.points - start.points, axis=1)
        d = np.where(both, np.where(np.isfinite(d), d, np.inf), -1.0)
        order = [i for i in np.argsort(-d)[:TOP] if d[i] > 0]
        if order:
            parts.append("points that moved most: " + _ids(pt_ids, order, d, "m"))
    if ray_residual is not None and len(ray_residual):
        r = problem.rays
        with np.errstate(invalid="ignore", over="ignore"):
            sq = np.where(np.isfinite(ray_residual), ray_residual, 1e30) ** 2
        k = np.bincount(r.photo, minlength=len(ph_ids))
        rms = np.sqrt(np.bincount(r.photo, weights=sq.sum(axis=1), minlength=len(ph_ids)) / np.maximum(2 * k, 1))
        order = [i for i in np.argsort(-rms)[:TOP] if k[i]]
        parts.append("largest image residuals (RMS): " + _ids(ph_ids, order, rms, "mm"))
    checks = input_checks(problem, start)
    text = "; ".join(parts)
    if checks:
        text += ". Check: " + "; ".join(checks)
    return text


def input_checks(problem, start):
    """Mistakes the approximations show, in words (empty if none is seen)."""
    out = []
    ph = problem.photos
    deg = np.degrees(ph.angles)
    if len(deg) and np.abs(deg).max() <= 2 * np.pi + 1e-9 and np.abs(deg[:, 2]).max() > 0.05:
        out.append("every omega, phi and kappa lies within +-6.3: angles are read in degrees; if "
                   "they are radians, convert them (degrees = radians x 57.2958)")
    frame = problem.frame
    h_photo = frame.heights(start.centres)
    ground = problem.control.xyz if len(problem.control.xyz) else start.points
    ground = ground[~np.isnan(ground).any(axis=1)]
    if len(ground):
        h_ground = float(np.median(frame.heights(ground)))
        low = np.flatnonzero(h_photo <= h_ground + 1.0)
        if len(low):
            out.append(f"{len(low)} photo(s) have their projection centre at or below the ground "
                       f"(median point height {h_ground:.1f} m), e.g. "
                       + ", ".join(str(ph.ids[i]) for i in low[:TOP])
                       + ": Z is the ellipsoidal height of the projection centre")
    if len(start.centres) > 2:
        c = start.centres
        d = np.linalg.norm(c[:, None, :2] - c[None, :, :2], axis=-1) if len(c) <= 3000 else None
        if d is not None:
            np.fill_diagonal(d, np.inf)
            nearest = d.min(axis=1)
            typical = float(np.median(nearest))
            lonely = np.flatnonzero(nearest > 5 * typical + 1.0)
            if len(lonely):
                out.append("photo(s) far from all others (approximate X, Y): "
                           + ", ".join(f"{ph.ids[i]} ({nearest[i]:.4g} m from the nearest, typical "
                                       f"{typical:.4g} m)" for i in lonely[:TOP]))
    return out
