"""New observations appended to a problem (for sequential additions): photos, image
measurements of existing or new photos and points, and control on measured points. They are
appended switched off, so that the adjustment is unchanged until the sequential engine switches
them on.
"""
from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..errors import InputError
from ..problem.keys import measurement_keys
from ..problem.model import KIND_CHECK, KIND_TIE, KIND_FULL, KIND_HORIZONTAL, KIND_VERTICAL
from .growable import appended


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
class NewPhotos:
    """Photos to add: ids, camera ids, approximate projection centres (input CRS) and angles
    (omega, phi, kappa in rad, local level frame), as the PHOTOS table gives them."""
    ids: np.ndarray
    camera_ids: np.ndarray
    input_xyz: np.ndarray                 # (t, 3)
    angles: np.ndarray                    # (t, 3) rad
    row: Optional[np.ndarray] = None
    table: str = "PHOTOS"


@dataclass
class Appended:
    """Indices of what :func:`extend_problem` appended."""
    photos: np.ndarray
    rays: np.ndarray
    control: np.ndarray
    n_points: int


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


def extend_problem(problem, rays=None, control=None, photos=None):
    """Append ``photos`` (NewPhotos), ``rays`` (NewRays) and ``control`` (NewControl) to
    ``problem`` in place, the observations switched off; returns :class:`Appended` (new points
    and photos get the next indices). A photo that exists already or whose camera is unknown,
    a measurement in a photo that is in neither, a measurement or control point that exists
    already, or control on a point without rays is an InputError naming table and row; then
    nothing is appended."""
    ph_index = {str(p): i for i, p in enumerate(problem.photos.ids)}
    t = 0 if photos is None else len(photos.ids)
    if t:
        p_rows = _rows(photos, t)
        cam_index = {str(c): i for i, c in enumerate(problem.cameras.ids)}
        p_cam = np.empty(t, dtype=np.int64)
        for i, (pid, cid) in enumerate(zip(photos.ids, photos.camera_ids)):
            if str(pid) in ph_index:
                raise InputError(photos.table, f"photo {pid!r} exists already", row=p_rows[i],
                                 field="photo_id")
            if str(cid) not in cam_index:
                raise InputError(photos.table, f"unknown camera id {cid!r}", row=p_rows[i],
                                 field="camera_id")
            p_cam[i] = cam_index[str(cid)]
            ph_index[str(pid)] = len(problem.photos.ids) + i
        centres = problem.frame.to_frame(np.asarray(photos.input_xyz, dtype=float))
        if not np.isfinite(centres).all() or not np.isfinite(photos.angles).all():
            raise InputError(photos.table, "approximate orientations of new photos must be given",
                             row=p_rows[0])
    all_ids = np.r_[problem.photos.ids.astype(str), np.asarray(photos.ids if t else [], dtype=str)]
    pt_index = {p: i for i, p in enumerate(np.asarray(problem.points.ids).astype(str).tolist())}
    new_ids = []
    k = 0 if rays is None else len(rays.photo_ids)
    if k:
        rows = _rows(rays, k)
        photo = np.empty(k, dtype=np.int64)
        for i, p in enumerate(rays.photo_ids):
            j = ph_index.get(str(p))
            if j is None:
                raise InputError(rays.table, f"photo {p!r} is neither in the adjustment nor among "
                                 "the new photos (PHOTOS)", row=rows[i], field="photo_id")
            photo[i] = j
        point = np.empty(k, dtype=np.int64)
        for i, p in enumerate(rays.point_ids):
            p = str(p)
            if p not in pt_index:
                pt_index[p] = len(problem.points.ids) + len(new_ids)
                new_ids.append(p)
            point[i] = pt_index[p]
        # a measurement that exists already: the same (photo, point) pair, compared as numbers
        # (the keys of all measurements would be formed as text for every addition)
        n_ph = len(all_ids)
        code = point * n_ph + photo
        r = problem.rays
        old_code = r.point * n_ph + r.photo
        _, first = np.unique(code, return_index=True)
        dup = np.setdiff1d(np.arange(k), first)
        clash = np.flatnonzero(np.isin(code, old_code))
        bad = np.r_[dup, clash]
        if len(bad):
            i = int(bad.min())
            key = measurement_keys([str(all_ids[photo[i]])], [str(rays.point_ids[i])])[0]
            raise InputError(rays.table, f"image measurement {key} exists already", row=rows[i],
                             field="point_id")
    g = 0 if control is None else len(control.point_ids)
    if g:
        c_rows = _rows(control, g)
        c_point = np.empty(g, dtype=np.int64)
        have = set(problem.control.point.tolist())
        for i, p in enumerate(control.point_ids):
            j = pt_index.get(str(p))
            if j is None:
                raise InputError(control.table, f"control point {p!r} is not measured in any photo",
                                 row=c_rows[i], field="point_id")
            if j in have:
                raise InputError(control.table, f"control point {p!r} exists already", row=c_rows[i],
                                 field="point_id")
            c_point[i] = j
        kind = np.asarray(control.kind, dtype=int)
        bad = np.flatnonzero(~np.isin(kind, (KIND_FULL, KIND_HORIZONTAL, KIND_VERTICAL, KIND_CHECK)))
        if len(bad):
            raise InputError(control.table, "unknown control kind", row=c_rows[bad[0]], field="kind")
    # validated: append
    photo_idx = np.zeros(0, dtype=np.int64)
    if t:
        ph = problem.photos
        photo_idx = np.arange(len(ph.ids), len(ph.ids) + t)
        ph.ids = all_ids
        ph.camera = appended(ph.camera, p_cam)
        ph.centre = appended(ph.centre, centres)
        ph.angles = appended(ph.angles, np.asarray(photos.angles, dtype=float))
    ray_idx = np.zeros(0, dtype=np.int64)
    if k:
        r = problem.rays
        start = len(r.photo)
        r.photo = appended(r.photo, photo)
        r.point = appended(r.point, point)
        r.xy = appended(r.xy, np.asarray(rays.xy, dtype=float))
        r.sigma = appended(r.sigma, np.asarray(rays.sigma, dtype=float))
        r.active = appended(r.active, np.zeros(k, dtype=bool))
        r.row = appended(r.row, rows)
        if r.input_xy is not None:
            given = rays.input_xy if rays.input_xy is not None else rays.xy
            r.input_xy = appended(r.input_xy, np.asarray(given, dtype=float))
        ray_idx = np.arange(start, start + k)
    if new_ids:
        pts = problem.points
        problem.excluded_points = [p for p in problem.excluded_points if p not in set(new_ids)]
        pts.ids = appended(pts.ids.astype(str), np.array(new_ids, dtype=str))
        pts.kind = appended(pts.kind, np.full(len(new_ids), KIND_TIE))
        if pts.approx is not None:
            pts.approx = appended(pts.approx, np.full((len(new_ids), 3), np.nan))
    ctrl_idx = np.zeros(0, dtype=np.int64)
    if g:
        c = problem.control
        start = len(c.point)
        xyz = np.asarray(control.input_xyz, dtype=float)
        c.point = appended(c.point, c_point)
        c.kind = appended(c.kind, kind)
        c.xyz = appended(c.xyz, problem.frame.to_frame(xyz))
        c.input_xyz = appended(c.input_xyz, xyz)
        c.sigma = appended(c.sigma, np.asarray(control.sigma, dtype=float))
        c.active = appended(c.active, np.zeros(g, dtype=bool))
        c.row = appended(c.row, c_rows)
        ctrl_idx = np.arange(start, start + g)
        # the point's kind follows its control, as build_problem gives it
        tie = problem.points.kind[c_point] == KIND_TIE
        problem.points.kind[c_point[tie]] = kind[tie]
    return Appended(photo_idx, ray_idx, ctrl_idx, len(new_ids))


def additions_from_tables(problem, settings, measurements=None, meas_rows=(), control=None,
                          ctrl_rows=(), photos=None):
    """NewRays, NewControl and NewPhotos (or None) from rows of edited MEASUREMENTS / CONTROL
    tables and the photos of a PHOTOS table that the problem does not have, in the units and
    with the defaults of the adjustment (``settings`` of its state: units, image_sigma,
    cameras_px, default_sigma_xy/z)."""
    from ..problem.build import pixels_to_mm
    rays = ctrl = new_photos = None
    camera_of = {str(p): str(problem.cameras.ids[c]) for p, c in zip(problem.photos.ids, problem.photos.camera)}
    if photos is not None and photos.n:
        ids = photos.ids("photo_id")
        rows = np.flatnonzero(~np.isin(ids, problem.photos.ids.astype(str)))
        if len(rows):
            cams = photos.ids("camera_id")[rows]
            xyz = np.stack([photos.numbers(k)[rows] for k in ("X", "Y", "Z")], -1)
            ang = np.radians(np.stack([photos.numbers(k)[rows] for k in ("omega", "phi", "kappa")], -1))
            new_photos = NewPhotos(ids[rows], cams, xyz, ang, row=photos.rows[rows], table=photos.name)
            camera_of.update({str(p): str(c) for p, c in zip(ids[rows], cams)})
    meas_rows = np.asarray(meas_rows, dtype=np.int64)
    if measurements is not None and len(meas_rows):
        photo_ids = measurements.ids("photo_id")[meas_rows]
        x = measurements.numbers("x")[meas_rows]
        y = measurements.numbers("y")[meas_rows]
        sig = measurements.numbers("sigma", default=np.nan)[meas_rows]
        bad = np.flatnonzero(sig <= 0)
        if len(bad):
            raise measurements.error("sigma must be positive", meas_rows[bad[0]], "sigma")
        xy, s_mm = np.stack([x, y], -1), sig
        if settings.get("units") == "px":
            cams = settings.get("cameras_px", {})
            geom = np.full((len(meas_rows), 3), np.nan)
            for i, p in enumerate(photo_ids):
                c = camera_of.get(str(p))
                if c is not None:
                    geom[i] = cams.get(c, [np.nan] * 3)
            xs, ys = pixels_to_mm(x, y, geom[:, 0], geom[:, 1], geom[:, 2])
            xy, s_mm = np.stack([xs, ys], -1), sig * geom[:, 2]
        s_mm = np.where(np.isnan(s_mm), float(settings.get("image_sigma", 0.005)), s_mm)
        rays = NewRays(photo_ids, measurements.ids("point_id")[meas_rows], xy, np.stack([s_mm, s_mm], -1),
                       input_xy=np.stack([x, y], -1), row=measurements.rows[meas_rows],
                       table=measurements.name)
    ctrl_rows = np.asarray(ctrl_rows, dtype=np.int64)
    if control is not None and len(ctrl_rows):
        from ..problem.model import KIND_CODES
        names = ([str(k).strip().lower() for k in np.asarray(control.columns["kind"], dtype=object)[ctrl_rows]]
                 if control.has("kind") else ["full"] * len(ctrl_rows))
        kind = np.empty(len(ctrl_rows), dtype=int)
        for i, k in enumerate(names):
            if k not in ("full", "horizontal", "vertical", "check"):
                raise control.error(f"unknown kind {k!r}: use full, horizontal, vertical or check",
                                    ctrl_rows[i], "kind")
            kind[i] = KIND_CODES[k]
        xyz = np.stack([control.numbers(k)[ctrl_rows] for k in ("X", "Y", "Z")], -1)
        sxy = control.numbers("sigma_xy", default=float(settings.get("default_sigma_xy", 0.0)))[ctrl_rows]
        sz = control.numbers("sigma_z", default=float(settings.get("default_sigma_z", 0.0)))[ctrl_rows]
        ctrl = NewControl(control.ids("point_id")[ctrl_rows], kind, xyz, np.stack([sxy, sxy, sz], -1),
                          row=control.rows[ctrl_rows], table=control.name)
    return rays, ctrl, new_photos
