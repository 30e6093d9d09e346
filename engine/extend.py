"""New observations appended to a problem (for sequential additions): image measurements of
existing photos, of existing or new points, and control on measured points. They are appended
switched off, so that the adjustment is unchanged until the sequential engine switches them on.
"""
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .errors import InputError
from .observation_keys import ray_keys
from .problem import KIND_CHECK, KIND_TIE, KIND_FULL, KIND_HORIZONTAL, KIND_VERTICAL


@dataclass
class NewRays:
    """Image measurements to add: ids, coordinates in mm (principal-point frame), sigmas (mm)."""
    photo_ids: np.ndarray
    point_ids: np.ndarray
    xy: np.ndarray                        # (k, 2) mm
    sigma: np.ndarray                     # (k, 2) mm
    input_xy: Optional[np.ndarray] = None  # (k, 2) as given
    row: Optional[np.ndarray] = None
    table: str = "MEASUREMENTS"


@dataclass
class NewControl:
    """Control to add on points of the block (existing or new): CRS coordinates as given."""
    point_ids: np.ndarray
    kind: np.ndarray                      # int KIND_FULL / HORIZONTAL / VERTICAL / CHECK
    input_xyz: np.ndarray                 # (g, 3) input CRS
    sigma: np.ndarray                     # (g, 3) m, east/north/up, 0 = fixed
    row: Optional[np.ndarray] = None
    table: str = "CONTROL"


def _rows(new, n):
    return np.arange(n) if new.row is None else np.asarray(new.row)


def extend_problem(problem, rays=None, control=None):
    """Append ``rays`` (NewRays) and ``control`` (NewControl) to ``problem`` in place, switched
    off. Returns (new ray indices, new control indices, number of new points); new points get
    the next indices. A photo that is not in the problem, a measurement or control point that
    exists already, or control on a point without rays is an InputError naming table and row."""
    ph_index = {str(p): i for i, p in enumerate(problem.photos.ids)}
    pt_index = {str(p): i for i, p in enumerate(problem.points.ids)}
    new_ids = []
    ray_idx = np.zeros(0, dtype=np.int64)
    if rays is not None and len(rays.photo_ids):
        k = len(rays.photo_ids)
        rows = _rows(rays, k)
        photo = np.empty(k, dtype=np.int64)
        for i, p in enumerate(rays.photo_ids):
            j = ph_index.get(str(p))
            if j is None:
                raise InputError(rays.table, f"photo {p!r} is not in the adjustment: a new photo needs "
                                 "a new bundle block adjustment", row=rows[i], field="photo_id")
            photo[i] = j
        point = np.empty(k, dtype=np.int64)
        for i, p in enumerate(rays.point_ids):
            p = str(p)
            if p not in pt_index:
                pt_index[p] = len(problem.points.ids) + len(new_ids)
                new_ids.append(p)
            point[i] = pt_index[p]
        existing = set(ray_keys(problem).tolist())
        keys = [f"{problem.photos.ids[j]}/{p}" for j, p in zip(photo, rays.point_ids)]
        for i, key in enumerate(keys):
            if key in existing or key in keys[:i]:
                raise InputError(rays.table, f"image measurement {key} exists already", row=rows[i],
                                 field="point_id")
        r = problem.rays
        start = len(r.photo)
        r.photo = np.r_[r.photo, photo]
        r.point = np.r_[r.point, point]
        r.xy = np.r_[r.xy, np.asarray(rays.xy, dtype=float)]
        r.sigma = np.r_[r.sigma, np.asarray(rays.sigma, dtype=float)]
        r.active = np.r_[r.active, np.zeros(k, dtype=bool)]
        r.row = np.r_[r.row, rows]
        if r.input_xy is not None:
            given = rays.input_xy if rays.input_xy is not None else rays.xy
            r.input_xy = np.r_[r.input_xy, np.asarray(given, dtype=float)]
        ray_idx = np.arange(start, start + k)
    if new_ids:
        pts = problem.points
        pts.ids = np.r_[pts.ids.astype(str), np.array(new_ids, dtype=str)]
        pts.kind = np.r_[pts.kind, np.full(len(new_ids), KIND_TIE)]
        if pts.approx is not None:
            pts.approx = np.r_[pts.approx, np.full((len(new_ids), 3), np.nan)]
    ctrl_idx = np.zeros(0, dtype=np.int64)
    if control is not None and len(control.point_ids):
        g = len(control.point_ids)
        rows = _rows(control, g)
        point = np.empty(g, dtype=np.int64)
        have = set(problem.control.point.tolist())
        for i, p in enumerate(control.point_ids):
            j = pt_index.get(str(p))
            if j is None:
                raise InputError(control.table, f"control point {p!r} is not measured in any photo",
                                 row=rows[i], field="point_id")
            if j in have:
                raise InputError(control.table, f"control point {p!r} exists already", row=rows[i],
                                 field="point_id")
            point[i] = j
        kind = np.asarray(control.kind, dtype=int)
        bad = np.flatnonzero(~np.isin(kind, (KIND_FULL, KIND_HORIZONTAL, KIND_VERTICAL, KIND_CHECK)))
        if len(bad):
            raise InputError(control.table, "unknown control kind", row=rows[bad[0]], field="kind")
        c = problem.control
        start = len(c.point)
        xyz = np.asarray(control.input_xyz, dtype=float)
        c.point = np.r_[c.point, point]
        c.kind = np.r_[c.kind, kind]
        c.xyz = np.r_[c.xyz, problem.frame.to_frame(xyz)]
        c.input_xyz = np.r_[c.input_xyz, xyz]
        c.sigma = np.r_[c.sigma, np.asarray(control.sigma, dtype=float)]
        c.active = np.r_[c.active, np.zeros(g, dtype=bool)]
        c.row = np.r_[c.row, rows]
        ctrl_idx = np.arange(start, start + g)
        promoted = point[kind != KIND_CHECK]
        problem.points.kind[promoted] = np.where(problem.points.kind[promoted] == KIND_TIE,
                                                 kind[kind != KIND_CHECK], problem.points.kind[promoted])
        checks = point[kind == KIND_CHECK]
        problem.points.kind[checks] = np.where(problem.points.kind[checks] == KIND_TIE, KIND_CHECK,
                                               problem.points.kind[checks])
    return ray_idx, ctrl_idx, len(new_ids)
