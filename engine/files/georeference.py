"""A model from an arbitrary frame (COLMAP, OpenSfM without GPS) placed in the block's frame.

The similarity from model coordinates to the block frame (engine.geometry.similarity, fitted
robustly) comes from reference positions of photos (GNSS, or any known centres: photo id and
X Y Z in the CRS) and/or control points measured in the images: those are intersected in the
model from their measurements (the model's poses and lenses, engine.solve.intersection) and
paired with their coordinates. Both are converted to the block frame first (the local level
frame at their centre for a CRS, engine.geometry.frames): the fit never treats map-projection
coordinates as Cartesian. The photos then get centres in the CRS and attitudes in the local
level frame at each centre; every reference keeps its residual (east, north, up in m).
"""
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..geometry.collinearity import ray_directions
from ..geometry.distortion import MODELS, distortion_free, lens_coefficients
from ..geometry.frames import GeodeticFrame, LocalFrame
from ..geometry.rotation import angles_from_matrix
from ..geometry.similarity import robust_similarity
from ..problem.build import pixels_to_mm
from ..problem.tables import Table
from ..solve.intersection import intersect_rays

LENS = ("k1", "k2", "k3", "p1", "p2", "b1", "b2")


@dataclass
class Placement:
    """The similarity model -> block frame, the frame (its CRS: ``frame.crs_input``), and per
    reference its id, kind ("photo" or "control"), residual (n, 3) east/north/up in m and
    whether the robust fit kept it."""
    similarity: object
    frame: object
    ids: list
    kinds: list
    residuals: np.ndarray
    used: np.ndarray


@dataclass
class ModelImport:
    """The tables of an imported model (CAMERAS, PHOTOS, MEASUREMENTS, and CONTROL where the
    files hold it), its placement
    (engine.files.georeference.Placement; None: the model's own frame), the CRS (None: local)
    and what was left out."""
    tables: dict
    placement: object
    crs: str
    notes: list
    kind: str


def control_in_model(cameras, photo_camera, centres, axes, ray_photo, ray_xy_px, ray_point, n_points):
    """Model coordinates (n_points, 3; NaN where fewer than two rays) of points measured in the
    images (pixels ``ray_xy_px`` (k, 2) in photos ``ray_photo``, grouped by ``ray_point``), from
    the model's centres and camera axes (columns: photogrammetric x, y, z) and the CAMERAS table
    (mm, opencv lens)."""
    c = cameras.columns
    cam = photo_camera[ray_photo]
    x, y = pixels_to_mm(ray_xy_px[:, 0], ray_xy_px[:, 1], c["width_px"][cam], c["height_px"][cam],
                        c["pixel_size_mm"][cam])
    per_camera = np.stack([lens_coefficients([c[k][i] for k in LENS]) for i in range(cameras.n)])
    coeff = per_camera[cam]
    model = np.array([MODELS[str(m)] for m in c["distortion_model"]], dtype=int)[cam]
    focal, x0, y0 = c["focal_mm"][cam], c["x0_mm"][cam], c["y0_mm"][cam]
    xy = distortion_free(np.stack([x, y], -1), model, focal, x0, y0, coeff)
    d = ray_directions(np.swapaxes(axes[ray_photo], 1, 2), xy, focal, x0, y0)
    return intersect_rays(ray_point, d, centres[ray_photo], n_points)


def fit_placement(model_xyz, ref_xyz, ids, kinds, crs=None, threshold=None):
    """:class:`Placement` from pairs of model coordinates and reference coordinates (in ``crs``,
    or a local engineering frame when None); at least three pairs not on one line."""
    model_xyz, ref_xyz = np.asarray(model_xyz, dtype=float), np.asarray(ref_xyz, dtype=float)
    good = np.all(np.isfinite(model_xyz), axis=1) & np.all(np.isfinite(ref_xyz), axis=1)
    if good.sum() < 3:
        raise InputError("REFERENCE", f"{int(good.sum())} usable reference position(s): placing the model "
                         "needs three or more (photo positions or control points measured in two or more images)")
    frame = GeodeticFrame(crs, np.mean(ref_xyz[good], axis=0)) if crs else LocalFrame()
    target = frame.to_frame(ref_xyz[good])
    try:
        sim = robust_similarity(model_xyz[good], target, threshold)
    except ValueError as exc:
        raise InputError("REFERENCE", f"the reference positions cannot place the model: {exc}") from None
    residuals = np.full(ref_xyz.shape, np.nan)
    level = frame.level_rotations(sim.apply(model_xyz[good]))
    residuals[good] = np.einsum("nij,nj->ni", level, target - sim.apply(model_xyz[good]))
    used = np.zeros(len(ref_xyz), dtype=bool)
    used[np.flatnonzero(good)[sim.used]] = True
    return Placement(sim, frame, list(ids), list(kinds), residuals, used)


def place_photos(placement, centres, axes):
    """(centres (n, 3) in the placement's CRS or local frame, omega-phi-kappa (n, 3) in degrees
    in the local level frame at each centre) of model centres and camera axes."""
    sim, frame = placement.similarity, placement.frame
    block = sim.apply(centres)
    level_axes = frame.level_rotations(block) @ (sim.rotation @ axes)
    return frame.from_frame(block), np.degrees(angles_from_matrix(np.swapaxes(level_axes, 1, 2)))


def unplaced(centres, axes):
    """The model's own frame as a local frame (no reference): its centres and the attitudes of
    its axes."""
    return np.asarray(centres, dtype=float), np.degrees(angles_from_matrix(np.swapaxes(axes, 1, 2)))


def place_block(cameras, names, cams, centres, axes, meas, notes, reference=None, control=None,
                control_measurements=None, crs=None, threshold=None, image_sigma=1.0):
    """(CAMERAS, PHOTOS, MEASUREMENTS tables, :class:`Placement` or None, CRS or None) of a model
    (its cameras, photo names and camera ids, centres and axes in the model frame, its
    measurements) placed by the PHOTOS-like table ``reference`` (photo_id = image name, X Y Z in
    ``crs``) and/or the CONTROL table's full points (check points never place) measured in
    ``control_measurements`` (photo_id, point_id, x, y in pixels, optional sigma, default
    ``image_sigma``), which join the measurements; ``notes`` gets what was left out."""
    photo_index = {n: k for k, n in enumerate(names)}
    model_xyz, ref_xyz, ref_ids, kinds = [], [], [], []
    if reference is not None and reference.n:
        ids = reference.ids("photo_id")
        xyz = np.stack([reference.numbers(k) for k in "XYZ"], -1)
        known = np.array([i in photo_index for i in ids])
        if not known.any():
            raise InputError(reference.name, "no photo_id is the name of an image of the model (e.g. "
                             f"{names[0]!r})", field=reference.field_name("photo_id"))
        if (~known).any():
            notes.append(f"{int((~known).sum())} reference photo(s) not in the model left out")
        model_xyz.append(centres[[photo_index[i] for i in ids[known]]])
        ref_xyz.append(xyz[known])
        ref_ids += list(ids[known])
        kinds += ["photo"] * int(known.sum())
    extra = None
    if control_measurements is not None and control_measurements.n:
        cm = control_measurements
        photo = cm.ids("photo_id")
        unknown = np.flatnonzero(~np.isin(photo, names))
        if len(unknown):
            raise cm.error(f"photo {photo[unknown[0]]!r} is not an image of the model", unknown[0], "photo_id")
        point = cm.ids("point_id")
        xy = np.stack([cm.numbers("x"), cm.numbers("y")], -1)
        sigma = cm.numbers("sigma", default=float(image_sigma)) if cm.has("sigma") else np.full(cm.n, float(image_sigma))
        extra = Table("MEASUREMENTS", {"photo_id": photo.astype(object), "point_id": point.astype(object),
                                       "x": xy[:, 0], "y": xy[:, 1], "sigma": sigma})
        if control is not None and control.n:
            cid = control.ids("point_id")
            kind = np.array([str(k).strip().lower() for k in control.columns["kind"]]) if control.has("kind") \
                else np.full(control.n, "full")
            full = cid[kind == "full"]
            pts = sorted(set(point) & set(full))
            if pts:
                sel = np.isin(point, pts)
                cam_index = {c: k for k, c in enumerate(cameras.columns["camera_id"])}
                photo_cam = np.array([cam_index[c] for c in cams])
                in_model = control_in_model(cameras, photo_cam, centres, axes,
                                            np.array([photo_index[p] for p in photo[sel]]), xy[sel],
                                            np.array([pts.index(p) for p in point[sel]]), len(pts))
                row = {p: k for k, p in enumerate(cid)}
                cxyz = np.stack([control.numbers(k) for k in "XYZ"], -1)
                model_xyz.append(in_model)
                ref_xyz.append(cxyz[[row[p] for p in pts]])
                ref_ids += pts
                kinds += ["control"] * len(pts)
    if model_xyz:
        placement = fit_placement(np.concatenate(model_xyz), np.concatenate(ref_xyz), ref_ids, kinds, crs, threshold)
        xyz, angles = place_photos(placement, centres, axes)
        dropped = [i for i, u in zip(ref_ids, placement.used) if not u]
        if dropped:
            notes.append(f"{len(dropped)} reference(s) left out of the placement as gross: {', '.join(map(str, dropped[:10]))}")
    else:
        placement, crs = None, None
        xyz, angles = unplaced(centres, axes)
        notes.append("no reference positions: the model's own frame (arbitrary scale and orientation) as a "
                     "local frame; give photo positions or measured control to place it")
    photos = Table("PHOTOS", {"photo_id": names, "camera_id": cams, "X": xyz[:, 0], "Y": xyz[:, 1], "Z": xyz[:, 2],
                              "omega": angles[:, 0], "phi": angles[:, 1], "kappa": angles[:, 2]})
    if extra is not None:
        meas = Table("MEASUREMENTS", {k: np.concatenate([meas.columns[k], extra.columns[k]]) for k in meas.columns})
    return {"cameras": cameras, "photos": photos, "measurements": meas}, placement, crs
