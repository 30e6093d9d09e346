"""From input tables (user units) to a validated :class:`BlockProblem` in the block frame.

This is the engine's edge for units: degrees become radians, pixels become millimetres in the
principal-point frame (x right, y up), CRS coordinates become block-frame Cartesian ones.
"""
import numpy as np

from ..errors import InputError
from ..geometry.distortion import BROWN, CAMERA_PARAMETERS, COEFFICIENTS, EBNER, GRUEN, MODELS
from .calibration import CALIBRATION_PARAMETERS, GNSS_CORRECTIONS, MOUNT_PARAMETERS
from ..geometry.frames import GeodeticFrame, LocalFrame
from ..problem.model import (KIND_CHECK, KIND_CODES, KIND_SURVEY, KIND_TIE, BlockProblem, Cameras,
                             ControlObservations, ImageObservations, PhotoObservations, Photos, Points)
from ..problem.tables import first_duplicate

GNSS_FIELDS = ("gnss_X", "gnss_Y", "gnss_Z")
IMU_FIELDS = ("imu_omega", "imu_phi", "imu_kappa")
LEVER_FIELDS = ("lever_x", "lever_y", "lever_z")
FAR_ANTENNA = 500.0      # m: an antenna this far from its photo's approximation is worth a warning

MIN_POINTS_PER_PHOTO = 3


def pixels_to_mm(col, row, width_px, height_px, pixel_size):
    """Pixel coordinates (origin at the top-left corner of the image, rows down) to mm
    about the image centre with y up: x = (col - w/2) s, y = (h/2 - row) s."""
    return (col - 0.5 * width_px) * pixel_size, (0.5 * height_px - row) * pixel_size


def measurement_columns(measurements, photo_ids):
    """The checks of each image measurement row on its own, and its columns: (photo ids, point
    ids, x, y, sigma (NaN: none given), active, photo index into ``photo_ids``). An unknown photo,
    a missing number, a sigma <= 0 is an InputError naming the row and field."""
    m_photo_ids = measurements.ids("photo_id")
    m_point_ids = measurements.ids("point_id")
    xs = measurements.numbers("x")
    ys = measurements.numbers("y")
    sig = measurements.numbers("sigma", default=np.nan)   # in the measurement units
    bad = np.flatnonzero(sig <= 0)
    if len(bad):
        raise measurements.error("sigma must be positive", bad[0], "sigma")
    active = measurements.booleans("active", default=True)
    photo_ids = np.asarray(photo_ids, dtype=str)
    order = np.argsort(photo_ids, kind="stable")
    pos = np.minimum(np.searchsorted(photo_ids[order], m_photo_ids), max(len(photo_ids) - 1, 0))
    found = (photo_ids[order][pos] == m_photo_ids) if len(photo_ids) else np.zeros(len(m_photo_ids), bool)
    bad = np.flatnonzero(~found)
    if len(bad):
        raise measurements.error(f"unknown photo id {m_photo_ids[bad[0]]!r} (not in PHOTOS)", bad[0],
                                 "photo_id")
    return m_photo_ids, m_point_ids, xs, ys, sig, active, order[pos]


class MeasurementCheck:
    """The checks of image measurement rows while a large table is read, slice by slice: each
    row on its own (:func:`measurement_columns`), and a point measured twice in a photo against
    every slice before, so that the first bad row is refused when it is read. Keys of earlier
    slices are kept as 64-bit hashes (8 bytes a row); a hash hit is confirmed on the ids."""

    def __init__(self, photo_ids):
        self.photo_ids = photo_ids
        self.hashes = np.zeros(0, dtype=np.int64)
        self.slices = []       # measurement_columns of each slice, for confirmation and columns()

    def __call__(self, part):
        cols = measurement_columns(part, self.photo_ids)
        ph, pt = cols[:2]
        h = np.fromiter((hash(k) for k in zip(ph.tolist(), pt.tolist())), dtype=np.int64, count=len(ph))
        dup = first_duplicate(h)
        if dup is not None:
            first = int(np.flatnonzero(h == h[dup])[0])
            if ph[first] == ph[dup] and pt[first] == pt[dup]:
                raise part.error(f"point {pt[dup]!r} is measured twice in photo {ph[dup]!r}", dup, "point_id")
        hit = np.flatnonzero(np.isin(h, self.hashes))
        for i in hit:
            for earlier in self.slices:
                if np.any((earlier[0] == ph[i]) & (earlier[1] == pt[i])):
                    raise part.error(f"point {pt[i]!r} is measured twice in photo {ph[i]!r}", i, "point_id")
        self.hashes = np.union1d(self.hashes, h)
        self.slices.append(cols)

    def columns(self):
        """What :func:`measurement_columns` gives for the whole table read so far (the slices
        checked, joined: build_problem need not check them again)."""
        if not self.slices:
            return None
        return tuple(np.concatenate([s[k] for s in self.slices]) for k in range(len(self.slices[0])))


def build_problem(cameras, photos, measurements, control=None, frame="local", crs=None,
                  units="mm", image_sigma=0.005, default_sigma_xy=0.0, default_sigma_z=0.0,
                  geodetic=None, covariance=None, measured=None, gnss_corrections="none"):
    """Validate the tables and build the problem.

    cameras/photos/measurements/control are :class:`engine.problem.tables.Table`; ``frame`` is
    "local" or "geodetic" (then ``crs`` is required); ``units`` "mm" or "px" for the
    measurements (the sigma field is in those units too); ``image_sigma`` (mm) is used where a
    measurement has no sigma. ``geodetic``: optional GEODETIC table (engine.problem.geodetic_tables):
    its points join the block, those without rays as survey points. ``measured``: the
    :func:`measurement_columns` of ``measurements`` already checked while reading
    (MeasurementCheck.columns), for the photo ids of ``photos``. ``gnss_corrections``: none,
    shift or shift_drift per strip of the GNSS antenna positions (engine.problem.calibration).
    """
    warnings = []
    cam_ids, focal, x0, y0, pixels, (lens_model, lens) = _camera_columns(cameras, units)
    ph_ids, ph_cam, ph_xyz, ph_ang = _photo_columns(photos, {c: i for i, c in enumerate(cam_ids)})
    if measured is None or len(measured[0]) != measurements.n:
        measured = measurement_columns(measurements, ph_ids)
    m_photo_ids, m_point_ids, xs, ys, sig, active, m_photo = measured
    given_xy = np.stack([xs, ys], axis=-1)
    if units == "px":
        w, h, ps = pixels
        c = ph_cam[m_photo]
        xs, ys = pixels_to_mm(xs, ys, w[c], h[c], ps[c])
        sig = sig * ps[c]
    sig = np.where(np.isnan(sig), image_sigma, sig)
    _, point_code = np.unique(m_point_ids, return_inverse=True)
    dup = first_duplicate(m_photo.astype(np.int64) * (int(point_code.max(initial=0)) + 1) + point_code)
    if dup is not None:
        raise measurements.error(
            f"point {m_point_ids[dup]!r} is measured twice in photo {m_photo_ids[dup]!r}", dup,
            "point_id")
    c_ids, c_kind, c_xyz, sxy, sz, c_active, c_rows = _control_columns(control, default_sigma_xy,
                                                                       default_sigma_z)
    pt_ids, pt_kind, keep, m_point, excluded = _select_points(m_point_ids, c_ids, c_kind, geodetic)
    if excluded:
        warnings.append(f"{len(excluded)} point(s) seen in fewer than 2 photos were excluded: "
                        + ", ".join(excluded[:50]) + (" ..." if len(excluded) > 50 else ""))
    renum = np.cumsum(keep) - 1
    sel = keep[m_point]
    pt_index = {p: i for i, p in enumerate(pt_ids)}

    # photos with too few points
    counts = np.bincount(m_photo[sel & active], minlength=len(ph_ids))
    few = np.flatnonzero(counts < MIN_POINTS_PER_PHOTO)
    if len(few):
        listing = ", ".join(f"{ph_ids[j]} ({counts[j]})" for j in few[:20])
        raise InputError("MEASUREMENTS", "photo(s) with fewer than "
                         f"{MIN_POINTS_PER_PHOTO} measured points cannot be oriented: {listing}")

    fr = block_frame(frame, crs, ph_xyz, c_xyz, photos, control if len(c_xyz) else None)
    gnss, imu = photo_observations(photos, fr, crs)
    if gnss is not None:
        far = np.linalg.norm(gnss.value - fr.to_frame(ph_xyz[gnss.photo]), axis=1) > FAR_ANTENNA
        if far.any():
            warnings.append(f"{int(far.sum())} GNSS antenna position(s) more than {FAR_ANTENNA:.0f} m from "
                            "the approximate projection centre (photos "
                            + ", ".join(str(i) for i in ph_ids[gnss.photo[far]][:10]) + "): check the "
                            "GNSS columns and their CRS")

    # control rows of measured points; unmeasured control is reported, not used
    c_point = np.array([pt_index.get(pid, -1) for pid in c_ids], dtype=int)
    unmeasured = [str(p) for p, i in zip(c_ids, c_point) if i < 0]
    if unmeasured:
        warnings.append(f"{len(unmeasured)} control/check point(s) are not measured in any photo "
                        "and were ignored: " + ", ".join(unmeasured[:50]))
    use = c_point >= 0
    order = np.argsort(m_photo[sel], kind="stable")
    r_idx = np.flatnonzero(sel)[order]
    rays = ImageObservations(photo=m_photo[r_idx], point=renum[m_point[r_idx]],
                             xy=np.stack([xs[r_idx], ys[r_idx]], axis=-1),
                             sigma=np.stack([sig[r_idx], sig[r_idx]], axis=-1),
                             active=active[r_idx], row=measurements.rows[r_idx],
                             input_xy=given_xy[r_idx])
    ctrl = ControlObservations(point=c_point[use], kind=c_kind[use],
                               xyz=fr.to_frame(c_xyz[use]) if use.any() else np.zeros((0, 3)),
                               input_xyz=c_xyz[use],
                               sigma=np.stack([sxy[use], sxy[use], sz[use]], axis=-1),
                               active=c_active[use], row=c_rows[use])
    geo = geo_units = None
    if geodetic is not None and geodetic.n:
        from ..problem.geodetic_tables import check_correlations_used, parse_covariance, parse_geodetic
        geo, geo_units = parse_geodetic(geodetic, pt_index, pt_ids)
        check_correlations_used(geodetic, covariance)
        geo.cov_groups = parse_covariance(covariance, geo, geo_units)
    calibrate, prior_sigma = _calibration_columns(cameras, lens_model)
    strips = _strips(photos)
    _check_global_unknowns(cameras, photos, calibrate, gnss, imu, strips, gnss_corrections)
    return BlockProblem(
        cameras=Cameras(cam_ids, focal, x0, y0, lens_model, lens, _lever_arms(cameras),
                        calibrate, prior_sigma, _boresights(cameras), _ap_base(cameras, lens_model, lens, calibrate)),
        photos=Photos(ph_ids, ph_cam, fr.to_frame(ph_xyz), ph_ang, strips),
        points=Points(pt_ids, pt_kind), rays=rays, control=ctrl, frame=fr,
        warnings=warnings, excluded_points=excluded, geodetic=geo, geodetic_units=geo_units,
        gnss=gnss, imu=imu, gnss_corrections=gnss_corrections)


def _check_global_unknowns(cameras, photos, calibrate, gnss, imu, strips, corrections):
    """The lever arm is estimated only with GNSS, the boresight only with IMU, corrections per
    strip only with GNSS and strips."""
    if corrections not in GNSS_CORRECTIONS:
        raise ValueError(f"GNSS corrections {corrections!r}: one of {', '.join(GNSS_CORRECTIONS)}")
    if corrections != "none":
        if gnss is None:
            raise photos.error(f"GNSS corrections per strip ({corrections}) need GNSS antenna positions",
                               0, "gnss_X")
        if strips is None or not any(str(s) for s in strips):
            raise photos.error(f"GNSS corrections per strip ({corrections}) need the strip of each photo",
                               0, "strip")
    if calibrate is None:
        return
    q = len(CAMERA_PARAMETERS)
    for block, obs, what in ((slice(q, q + 3), gnss, "the lever arm needs GNSS antenna positions"),
                             (slice(q + 3, q + 6), imu, "the boresight needs IMU attitudes")):
        bad = np.flatnonzero(calibrate[:, block].any(axis=1))
        if len(bad) and obs is None:
            raise cameras.error(f"{what} on the photos to be calibrated", bad[0], "calibrate")


class _Rows:
    """A table seen through a subset of its rows: errors name the table's own row."""

    def __init__(self, table, rows):
        self.table, self.rows = table, rows

    def error(self, message, i, field):
        return self.table.error(message, self.rows[i], field)


def _strips(photos):
    """(n,) the PHOTOS table's strip names ("" where a cell is empty), or None without the field."""
    if not photos.has("strip"):
        return None
    raw = np.asarray(photos.columns["strip"], dtype=object)
    return np.char.strip(np.where(np.equal(raw, None), "", raw).astype(str)) if len(raw) else np.zeros(0, str)


# what each CAMERAS `calibrate` word estimates (engine.problem.calibration.CALIBRATION_PARAMETERS)
CALIBRATE_WORDS = {**{name: (name,) for name in CALIBRATION_PARAMETERS},
                   "pp": ("x0", "y0"), "radial": ("k1", "k2", "k3"), "tangential": ("p1", "p2"),
                   "affinity": ("b1", "b2"),
                   "all": ("focal", "x0", "y0", "k1", "k2", "k3", "p1", "p2", "b1", "b2"),
                   "lever": MOUNT_PARAMETERS[:3], "boresight": MOUNT_PARAMETERS[3:], "ebner": EBNER,
                   "gruen": GRUEN}
# the additional-parameter sets (CAMERAS ap_model) and the parameters each holds
AP_MODELS = {"none": (), "ebner12": EBNER, "gruen44": GRUEN}
AP_NAMES = {"ebner12": "Ebner's parameters e1..e12", "gruen44": "Grün's parameters g1..g44"}
# what Grün's polynomials already hold (their fields lie in its span with the exterior
# orientation's): not estimated together with it
IN_GRUEN = ("k1", "p1", "p2", "b1", "b2", "as")
BORESIGHT_FIELDS = ("boresight_x", "boresight_y", "boresight_z")


def _calibration_columns(cameras, lens_model):
    """((c, 73) calibrate flags, (c, 73) prior sigmas, CALIBRATION_PARAMETERS order) of the
    CAMERAS table's ``calibrate`` field (space-separated parameter names or CALIBRATE_WORDS:
    `all` = focal x0 y0 k1 k2 k3 p1 p2 b1 b2, `lever`, `boresight`) and its optional
    ``sigma_<parameter>`` fields (a-priori standard deviations in the parameter's units, the
    boresight's in degrees: weighted calibration; empty or 0: free), or (None, None) without
    the field."""
    if not cameras.has("calibrate"):
        return None, None
    flags = np.zeros((cameras.n, len(CALIBRATION_PARAMETERS)), dtype=bool)
    for i, text in enumerate(cameras.columns["calibrate"]):
        for word in ("" if text is None else str(text)).replace(",", " ").lower().split():
            if word not in CALIBRATE_WORDS:
                raise cameras.error(f"unknown camera parameter {word!r} to calibrate: use "
                                    + ", ".join(CALIBRATE_WORDS), i, "calibrate")
            for name in CALIBRATE_WORDS[word]:
                flags[i, CALIBRATION_PARAMETERS.index(name)] = True
    opencv = (lens_model if lens_model is not None else np.zeros(cameras.n, int)) == MODELS["opencv"]
    bad = np.flatnonzero(opencv & flags[:, CAMERA_PARAMETERS.index("as")])
    if len(bad):
        raise cameras.error("the aspect parameter `as` belongs to the brown model; the opencv "
                            "model has b1 for it", bad[0], "calibrate")
    ebner = flags[:, [CAMERA_PARAMETERS.index(e) for e in EBNER]].any(axis=1)
    with_affinity = ebner & flags[:, [CAMERA_PARAMETERS.index(k) for k in ("b1", "b2", "as")]].any(axis=1)
    if with_affinity.any():
        raise cameras.error("Ebner's e1 and e2 hold the affinity: calibrate b1, b2 or as without them",
                            int(np.flatnonzero(with_affinity)[0]), "calibrate")
    gruen = flags[:, [CAMERA_PARAMETERS.index(g) for g in GRUEN]].any(axis=1)
    with_lens = gruen & flags[:, [CAMERA_PARAMETERS.index(k) for k in IN_GRUEN]].any(axis=1)
    if with_lens.any():
        raise cameras.error("Grün's g1..g44 already hold k1, p1, p2 and the affinity (b1, b2, as): "
                            "calibrate them without those (k2, k3 may be added)",
                            int(np.flatnonzero(with_lens)[0]), "calibrate")
    both = np.flatnonzero(flags[:, CAMERA_PARAMETERS.index("as")] & flags[:, CAMERA_PARAMETERS.index("b1")])
    if len(both):
        raise cameras.error("b1 and as scale x alike (to first order they are one parameter): "
                            "calibrate one of them", both[0], "calibrate")
    sigma = np.zeros(flags.shape)
    for k, name in enumerate(CALIBRATION_PARAMETERS):
        if cameras.has(f"sigma_{name}"):
            col = cameras.numbers(f"sigma_{name}", default=0.0)
            bad = np.flatnonzero(~(col >= 0))
            if len(bad):
                raise cameras.error("an a-priori standard deviation must be 0 (free) or positive",
                                    bad[0], f"sigma_{name}")
            sigma[:, k] = np.radians(col) if name.startswith("boresight") else col
    return flags, sigma


def _ap_base(cameras, lens_model, lens, calibrate):
    """(c,) the image base (mm) of the cameras whose ``ap_model`` is ebner12 or gruen44 (0 for
    the others), or None without the field; each set's parameters (given or calibrated) need
    their ap_model, its image base and the brown model."""
    n = cameras.n
    used = {}
    for key, names in AP_MODELS.items():
        if not names:
            continue
        mask = np.zeros(n, dtype=bool)
        if lens is not None:
            mask |= np.any(lens[:, [COEFFICIENTS.index(e) for e in names]] != 0, axis=1)
        if calibrate is not None:
            mask |= calibrate[:, [CAMERA_PARAMETERS.index(e) for e in names]].any(axis=1)
        used[key] = mask
    if not cameras.has("ap_model"):
        for key, mask in used.items():
            if mask.any():
                raise cameras.error(f"{AP_NAMES[key]} need ap_model {key} and ap_base (the image "
                                    "base, mm)", int(np.flatnonzero(mask)[0]), "ap_model")
        return None
    base = np.zeros(n)
    given = cameras.numbers("ap_base", default=np.nan) if cameras.has("ap_base") else np.full(n, np.nan)
    for i, name in enumerate(cameras.columns["ap_model"]):
        key = "none" if name is None or not str(name).strip() else str(name).strip().lower()
        if key not in AP_MODELS:
            raise cameras.error(f"unknown ap_model {name!r}: use " + ", ".join(AP_MODELS), i, "ap_model")
        for other, mask in used.items():
            if other != key and mask[i]:
                raise cameras.error(f"{AP_NAMES[other]} need ap_model {other}", i, "ap_model")
        if key == "none":
            continue
        if not given[i] > 0:
            raise cameras.error(f"{key} needs the image base ap_base (mm, > 0)", i, "ap_base")
        if lens_model is not None and lens_model[i] != BROWN:
            raise cameras.error(f"{AP_NAMES[key]} belong to the brown model", i, "ap_model")
        base[i] = given[i]
    return base


def _boresights(cameras):
    """(c, 3) boresight_x, boresight_y, boresight_z (CAMERAS, degrees) in rad, or None."""
    if not any(cameras.has(k) for k in BORESIGHT_FIELDS):
        return None
    return np.radians(np.stack([cameras.numbers(k, default=0.0) for k in BORESIGHT_FIELDS], axis=-1))


def _lever_arms(cameras):
    """(c, 3) lever_x, lever_y, lever_z (m, image-space axes) of the CAMERAS table, or None."""
    if not any(cameras.has(k) for k in LEVER_FIELDS):
        return None
    return np.stack([cameras.numbers(k, default=0.0) for k in LEVER_FIELDS], axis=-1)


def photo_observations(photos, frame, crs=None):
    """(GNSS, IMU) PhotoObservations of the PHOTOS table's gnss_X/Y/Z with sigma_gnss_xy,
    sigma_gnss_z (m) and imu_omega/phi/kappa with sigma_imu (deg), for the rows that give them
    (a row gives all three coordinates or none); None where the table has no such fields."""
    out = []
    for fields, sig_fields, unit in ((GNSS_FIELDS, ("sigma_gnss_xy", "sigma_gnss_xy", "sigma_gnss_z"), "m"),
                                     (IMU_FIELDS, ("sigma_imu",) * 3, "deg")):
        if not any(photos.has(k) for k in fields):
            out.append(None)
            continue
        value = np.stack([photos.numbers(k, default=np.nan) for k in fields], axis=-1)
        given = ~np.isnan(value)
        partial = np.flatnonzero(given.any(axis=1) & ~given.all(axis=1))
        if len(partial):
            i = partial[0]
            raise photos.error("give all three values or none", i, fields[int(np.flatnonzero(~given[i])[0])])
        rows = np.flatnonzero(given.all(axis=1))
        if not len(rows):       # the fields are there, empty: no such observations
            out.append(None)
            continue
        sigma = np.stack([photos.numbers(k, default=np.nan) for k in sig_fields], axis=-1)
        bad = rows[~(sigma[rows] > 0).all(axis=1)]
        if len(bad):
            i = bad[0]
            raise photos.error(f"a sigma > 0 ({unit}) is needed with {fields[0]}", i,
                               sig_fields[int(np.flatnonzero(~(sigma[i] > 0))[0])])
        active = photos.booleans("gnss_active" if unit == "m" else "imu_active", default=True)[rows]
        if unit == "m":
            from ..problem.plausibility import check_positions, checked_crs
            parsed = checked_crs(crs) if isinstance(frame, GeodeticFrame) else None
            check_positions(parsed, value[rows], _Rows(photos, rows), "" if parsed is None else parsed.name,
                            fields=GNSS_FIELDS)
            obs = PhotoObservations(rows, frame.to_frame(value[rows]) if len(rows) else np.zeros((0, 3)),
                                    sigma[rows], active, value[rows])
        else:
            obs = PhotoObservations(rows, np.radians(value[rows]), np.radians(sigma[rows]), active, value[rows])
        out.append(obs)
    return tuple(out)


def _camera_columns(cameras, units):
    """(ids, focal, x0, y0, (width, height, pixel size) for pixel measurements or None, the
    lens: :func:`_lens_columns`) of the CAMERAS table, checked."""
    cam_ids = cameras.ids("camera_id")
    dup = first_duplicate(cam_ids)
    if dup is not None:
        raise cameras.error(f"duplicate camera id {cam_ids[dup]!r}", dup, "camera_id")
    focal = cameras.numbers("focal_mm")
    bad = np.flatnonzero(focal <= 0)
    if len(bad):
        raise cameras.error("the focal length must be positive", bad[0], "focal_mm")
    x0 = cameras.numbers("x0_mm", default=0.0)
    y0 = cameras.numbers("y0_mm", default=0.0)
    pixels = None
    if units == "px":
        pixels = (cameras.numbers("width_px"), cameras.numbers("height_px"), cameras.numbers("pixel_size_mm"))
        for key, col in zip(("width_px", "height_px", "pixel_size_mm"), pixels):
            bad = np.flatnonzero(col <= 0)
            if len(bad):
                raise cameras.error("must be positive for measurements in pixels", bad[0], key)
    elif units != "mm":
        raise ValueError(f"unknown measurement units {units!r}")
    return cam_ids, focal, x0, y0, pixels, _lens_columns(cameras)


def _lens_columns(cameras):
    """(model (c,), coefficients (c, 8)) of the CAMERAS table's distortion_model and
    k1 k2 k3 p1 p2 b1 b2 as (engine.geometry.distortion; empty cells 0), or (None, None) when the
    table has none of those fields and calibrates nothing."""
    if not any(cameras.has(k) for k in ("distortion_model", "calibrate") + COEFFICIENTS):
        return None, None
    model = np.full(cameras.n, BROWN)
    if cameras.has("distortion_model"):
        for i, name in enumerate(cameras.columns["distortion_model"]):
            key = "brown" if name is None or not str(name).strip() else str(name).strip().lower()
            if key not in MODELS:
                raise cameras.error(f"unknown distortion model {name!r}: use brown or opencv", i,
                                    "distortion_model")
            model[i] = MODELS[key]
    coeff = np.stack([cameras.numbers(k, default=0.0) for k in COEFFICIENTS], axis=-1)
    return model, coeff


def _photo_columns(photos, cam_index):
    """(ids, camera index, centres (n, 3) in the input CRS, angles (n, 3) rad) of the PHOTOS
    table, checked."""
    ph_ids = photos.ids("photo_id")
    dup = first_duplicate(ph_ids)
    if dup is not None:
        raise photos.error(f"duplicate photo id {ph_ids[dup]!r}", dup, "photo_id")
    ph_cam = np.empty(len(ph_ids), dtype=int)
    for i, c in enumerate(photos.ids("camera_id")):
        if c not in cam_index:
            raise photos.error(f"unknown camera id {c!r} (not in CAMERAS)", i, "camera_id")
        ph_cam[i] = cam_index[c]
    ph_xyz = np.stack([photos.numbers(k) for k in ("X", "Y", "Z")], axis=-1)
    ph_ang = np.radians(np.stack([photos.numbers(k) for k in ("omega", "phi", "kappa")], axis=-1))
    return ph_ids, ph_cam, ph_xyz, ph_ang


def _control_columns(control, default_sigma_xy, default_sigma_z):
    """(ids, kinds, coordinates in the input CRS, sigma_xy, sigma_z, active, rows) of the
    CONTROL table (empty without one), checked."""
    if control is None or not control.n:
        return (np.zeros(0, dtype=str), np.zeros(0, dtype=int), np.zeros((0, 3)), np.zeros(0), np.zeros(0),
                np.zeros(0, dtype=bool), np.zeros(0, dtype=int))
    c_ids = control.ids("point_id")
    dup = first_duplicate(c_ids)
    if dup is not None:
        raise control.error(f"duplicate control point {c_ids[dup]!r}", dup, "point_id")
    kind_names = ([str(k).strip().lower() for k in control.columns["kind"]]
                  if control.has("kind") else ["full"] * control.n)
    c_kind = np.empty(control.n, dtype=int)
    for i, k in enumerate(kind_names):
        if k not in KIND_CODES or KIND_CODES[k] in (KIND_TIE, KIND_SURVEY):
            raise control.error(f"unknown kind {k!r}: use full, horizontal, vertical or check",
                                i, "kind")
        c_kind[i] = KIND_CODES[k]
    c_xyz = np.stack([control.numbers(k) for k in ("X", "Y", "Z")], axis=-1)
    sxy = control.numbers("sigma_xy", default=default_sigma_xy)
    sz = control.numbers("sigma_z", default=default_sigma_z)
    for key_, col in (("sigma_xy", sxy), ("sigma_z", sz)):
        bad = np.flatnonzero(col < 0)
        if len(bad):
            raise control.error("sigma must not be negative (0 means fixed)", bad[0], key_)
    return c_ids, c_kind, c_xyz, sxy, sz, control.booleans("active", default=True), control.rows


def _select_points(m_point_ids, c_ids, c_kind, geodetic):
    """(ids, kinds, keep (over all ids), index of every measurement's id, excluded ids): every
    id measured or in the GEODETIC table; points with fewer than 2 rays (1 for control) and no
    geodetic observation are excluded. The choice ignores the active flags, so that the problem
    (and the state file's fingerprint) is the same whichever observations are switched on;
    points that the active observations do not determine take no part in the adjustment
    (engine.solve.solver.absent_points)."""
    kind_of = {pid: k for pid, k in zip(c_ids, c_kind)}
    geo_ids = set()
    if geodetic is not None and geodetic.n:
        for key in ("station", "target", "backsight"):
            if geodetic.has(key):
                geo_ids |= {str(v).strip() for v in geodetic.columns[key] if v is not None and str(v).strip()}
    uniq = np.unique(np.r_[m_point_ids.astype(str), np.array(sorted(geo_ids), dtype=str)])
    m_point = np.searchsorted(uniq, m_point_ids.astype(str))
    n_rays = np.bincount(m_point, minlength=len(uniq))
    has_geodetic = np.isin(uniq, np.array(sorted(geo_ids), dtype=str))
    is_control = np.array([kind_of.get(pid, KIND_TIE) not in (KIND_TIE, KIND_CHECK)
                           for pid in uniq], dtype=bool)
    keep = (n_rays >= 2) | (is_control & (n_rays >= 1)) | has_geodetic
    excluded = [str(p) for p in uniq[~keep]]
    pt_ids = uniq[keep]
    pt_kind = np.array([kind_of.get(pid, KIND_TIE) for pid in pt_ids], dtype=int)
    pt_kind[(pt_kind == KIND_TIE) & (n_rays[keep] == 0)] = KIND_SURVEY
    return pt_ids, pt_kind, keep, m_point, excluded


def block_frame(frame, crs, ph_xyz, c_xyz, photos, control=None):
    """The block frame ("geodetic": the level frame at the photos' centre and the control's
    median height; "local": the input system shifted near the photos), after checking that the
    CRS can hold the tables' coordinates and that the photos and control fit it."""
    from ..problem.plausibility import check_positions, checked_crs
    if frame == "geodetic":
        parsed = checked_crs(crs)
        check_positions(parsed, ph_xyz, photos, parsed.name)
        if control is not None:
            check_positions(parsed, c_xyz, control, parsed.name)
        centre = np.r_[ph_xyz[:, :2].mean(axis=0), np.median(c_xyz[:, 2]) if len(c_xyz) else 0.0]
        return GeodeticFrame(crs, centre)
    if frame == "local":
        check_positions(None, ph_xyz, photos)
        if control is not None:
            check_positions(None, c_xyz, control)
        return LocalFrame(origin=np.round(ph_xyz.mean(axis=0) * [1, 1, 0]))
    raise ValueError(f"unknown frame {frame!r}")


def tables_from_simulation(sim):
    """The simulator's dicts as :class:`Table` objects (for tests and benchmarks)."""
    from ..problem.tables import Table
    return {name: Table(name.upper(), dict(cols)) for name, cols in sim.items()}
