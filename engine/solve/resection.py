"""Space resection of photos on known points: the orientation of a photo that joins an adjusted
block, from its rays to the block's points held fixed (Gauss-Newton on the six orientation
unknowns of every such photo, the collinearity Jacobians of engine.linearize.normals.linearize)."""
from dataclasses import replace

import numpy as np

from ..errors import InputError
from ..linearize.normals import linearize
from ..problem.model import ControlObservations, ImageObservations

MIN_RAYS = 3


def resect_photos(problem, state, photos, rays, iterations=30, tolerance=1e-10):
    """Refined (centres (t, 3), angles (t, 3)) of ``photos`` (indices) from ``rays`` (indices of
    their measurements to points with a known position in ``state``, a BlockState covering
    every photo and point). A photo with fewer than 3 such rays is an InputError: it could not
    be oriented."""
    photos = np.asarray(photos, dtype=np.int64)
    rays = np.asarray(rays, dtype=np.int64)
    r = problem.rays
    count = np.bincount(r.photo[rays], minlength=len(problem.photos.ids))[photos]
    few = np.flatnonzero(count < MIN_RAYS)
    if len(few):
        raise InputError("MEASUREMENTS", f"new photo {problem.photos.ids[photos[few[0]]]} sees "
                         f"{int(count[few[0]])} point(s) of the block; at least {MIN_RAYS} are needed to "
                         "orient it")
    sub = replace(problem, rays=ImageObservations(r.photo[rays], r.point[rays], r.xy[rays], r.sigma[rays],
                                                  np.ones(len(rays), bool)),
                  control=ControlObservations(np.zeros(0, int), np.zeros(0, int), np.zeros((0, 3)),
                                              np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, bool)))
    w = 1.0 / r.sigma[rays] ** 2
    n = len(problem.photos.ids)
    st = state.copy()
    for _ in range(iterations):
        lin = linearize(sub, st, w, np.zeros((0, 3)), problem.frame)
        jw = lin.jac_photo * w[:, :, None]
        N = np.zeros((n, 6, 6))
        g = np.zeros((n, 6))
        np.add.at(N, r.photo[rays], np.matmul(np.swapaxes(jw, 1, 2), lin.jac_photo))
        np.add.at(g, r.photo[rays], np.einsum("kri,kr->ki", jw, lin.residual))
        dx = np.zeros((n, 6))
        dx[photos] = np.linalg.solve(N[photos], g[photos][:, :, None])[:, :, 0]
        st.centres += np.einsum("nji,nj->ni", lin.photo_level, dx[:, :3])
        st.angles += dx[:, 3:]
        step = max(np.abs(dx[photos, :3]).max() / max(np.abs(st.centres[photos]).max(), 1.0),
                   np.abs(dx[photos, 3:]).max())
        if step < tolerance:
            break
    return st.centres[photos], st.angles[photos]
