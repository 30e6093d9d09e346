"""OpenSfM / OpenDroneMap reconstructions (``reconstruction.json``, ``tracks.csv``, the optional
``gcp_list.txt`` and ``reference_lla.json``; OpenSfM's doc/source/dataset.rst and
geometry.rst) to the block's CAMERAS, PHOTOS, MEASUREMENTS and CONTROL tables.

Conventions converted here (the edge):

* Normalized image coordinates: origin at the image centre, x right, y down, the larger image
  dimension s = max(w, h) is 1; a pixel position with its origin at the top-left corner (ours)
  is n s + (w/2, h/2). ``gcp_list.txt`` gives pixels with the centre of the first pixel at
  (0, 0) (OpenSfM adds 0.5 when it normalizes them): we add 0.5.
* Cameras: ``perspective`` (focal, k1, k2: x_n = f u (1 + k1 r² + k2 r⁴), u = X/Z), ``simple_radial``
  (focal_x, focal_y, c_x, c_y, k1), ``radial`` (with k2) and ``brown`` (focal_x, focal_y, c_x, c_y,
  k1, k2, k3, p1, p2 in OpenCV's order: x_n = f_x x_d + c_x) are engine.geometry.distortion's
  ``opencv`` model with c = f_y s ps, b1 = (f_x - f_y) s ps, x0 = c_x s ps, y0 = -c_y s ps (mm,
  y up); fisheye, spherical and dual cameras are refused by name.
* Shots: ``rotation`` an axis-angle vector (Rodrigues) and ``translation`` of the world-to-camera
  pose X_cam = R X + t (camera looking along +z, y down), as COLMAP's.
* The frame: with ``reference_lla`` the reconstruction is topocentric, exactly east, north, up
  at that latitude, longitude and altitude on WGS 84 (OpenSfM's geo.py), which is the block
  frame of engine.geometry.frames.GeodeticFrame centred there: the photos go to the CRS asked
  (default: the GCP list's CRS, else the UTM zone of the reference) without any fit. Without it
  the model is placed by its GCPs (engine.files.georeference), or left in its own local frame.
* GCPs: ``geo_x geo_y geo_z im_x im_y image [name]`` under a first line naming the CRS (``WGS84``:
  longitude, latitude, ellipsoidal height; ``EPSG:<code>``; a proj string). Each GCP (by name, or
  by its coordinates when unnamed) becomes a CONTROL row (kind full, the sigmas given) and its
  image positions MEASUREMENTS rows.
* Observations: the track positions in the reconstruction's shots of the tracks it triangulated,
  seen in two or more of them; ids ``t<track id>``.

Files are untrusted: sizes are bounded before reading, and refusals name the file, the line or
the JSON key.
"""
import json
import os

import numpy as np

from ..errors import InputError
from ..geometry.frames import GeodeticFrame
from ..geometry.rotation import pose_of_world_to_camera, rodrigues
from ..geometry.similarity import Similarity
from ..problem.tables import Table
from .georeference import ModelImport, Placement, place_block, place_photos

MAX_JSON = 1024 ** 3
MAX_TRACKS = 4 * 1024 ** 3
TAKEN = ("perspective", "simple_radial", "radial", "brown")


def _load_json(path, name):
    if os.path.getsize(path) > MAX_JSON:
        raise InputError(name, f"is larger than {MAX_JSON // 1024 ** 2} MB: refused")
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except (ValueError, RecursionError) as exc:
        raise InputError(name, f"is not JSON OpenSfM writes ({exc})") from None


def _key(d, key, where):
    if not isinstance(d, dict) or key not in d:
        raise InputError(where, f"key {key!r} is missing")
    return d[key]


def _num(d, key, where, default=None):
    v = d.get(key, default) if isinstance(d, dict) else default
    if v is None:
        raise InputError(where, f"key {key!r} is missing")
    try:
        out = float(v)
    except (TypeError, ValueError):
        raise InputError(where, f"key {key!r}: {v!r} is not a number") from None
    if not np.isfinite(out):
        raise InputError(where, f"key {key!r}: {v!r} is not finite")
    return out


def camera_row(cam, ps, where):
    """The CAMERAS row (mm, opencv) of an OpenSfM camera (module docstring)."""
    kind = str(cam.get("projection_type", "perspective"))
    if kind not in TAKEN:
        raise InputError(where, f"projection type {kind!r} has no photogrammetric counterpart here (taken: "
                         f"{', '.join(TAKEN)})")
    w, h = _num(cam, "width", where), _num(cam, "height", where)
    if not (w > 0 and h > 0):
        raise InputError(where, "width and height must be positive")
    s = max(w, h)
    if kind == "perspective":
        fx = fy = _num(cam, "focal", where)
        cx = cy = 0.0
    else:
        fx, fy = _num(cam, "focal_x", where), _num(cam, "focal_y", where)
        cx, cy = _num(cam, "c_x", where, 0.0), _num(cam, "c_y", where, 0.0)
    if not fy > 0:
        raise InputError(where, "the focal length must be positive")
    k = {n: _num(cam, n, where, 0.0) for n in ("k1", "k2", "k3", "p1", "p2")}
    return {"focal_mm": fy * s * ps, "x0_mm": cx * s * ps, "y0_mm": -cy * s * ps, "width_px": w, "height_px": h,
            "pixel_size_mm": ps, "distortion_model": "opencv", **k, "b1": (fx - fy) * s * ps, "b2": 0.0}


def _tracks(path, shots, points):
    """(shot names, track ids, normalized x y) of ``tracks.csv`` rows in ``shots`` of ``points``."""
    name = os.path.basename(path)
    if os.path.getsize(path) > MAX_TRACKS:
        raise InputError(name, f"is larger than {MAX_TRACKS // 1024 ** 3} GB: refused")
    with open(path, encoding="utf-8", errors="replace") as fh:
        first = fh.readline()
        start = 1
        if not first.startswith("OPENSFM_TRACKS_VERSION"):
            fh.seek(0)
            start = 0
        rows = [line.rstrip("\n").split("\t") for line in fh if line.strip()]
    bad = next((i for i, r in enumerate(rows) if len(r) < 5), None)
    if bad is not None:
        raise InputError(name, f"line {bad + start + 1}: image, track_id, feature_id, x, y (tab-separated) expected")
    image = np.array([r[0] for r in rows], dtype=object)
    track = np.array([r[1] for r in rows], dtype=object)
    try:
        xy = np.array([(r[3], r[4]) for r in rows], dtype=float).reshape(-1, 2)
    except ValueError:
        line = next(i for i, r in enumerate(rows) if not _is_number(r[3]) or not _is_number(r[4]))
        raise InputError(name, f"line {line + start + 1}: x or y is not a number") from None
    keep = np.isin(image, list(shots)) & np.isin(track, list(points)) & np.all(np.isfinite(xy), axis=1)
    return image[keep], track[keep], xy[keep]


def _is_number(text):
    try:
        float(text)
        return True
    except ValueError:
        return False


def read_gcp_list(path):
    """(CRS text for pyproj, rows [(name or None, X, Y, Z, px, py, image)]) of an OpenDroneMap
    ``gcp_list.txt`` (pixels as given, centre of the first pixel at 0, 0)."""
    name = os.path.basename(path)
    if os.path.getsize(path) > 256 * 1024 ** 2:
        raise InputError(name, "is larger than 256 MB: refused")
    with open(path, encoding="utf-8", errors="replace") as fh:
        lines = fh.read().splitlines()
    body = [(no, s.strip()) for no, s in enumerate(lines, start=1) if s.strip() and not s.strip().startswith("#")]
    if not body:
        raise InputError(name, "is empty: its first line names the CRS")
    head = body[0][1]
    crs = "EPSG:4326" if head.upper() in ("WGS84", "WGS 84", "EPSG:4326") else head
    from pyproj import CRS
    try:
        CRS.from_user_input(crs)
    except Exception:         # pyproj raises CRSError and others
        raise InputError(name, f"line {body[0][0]}: {head!r} is not a CRS (WGS84, EPSG:<code> or a proj string)") from None
    rows = []
    for no, s in body[1:]:
        w = s.split()
        if len(w) < 6:
            raise InputError(name, f"line {no}: geo_x geo_y geo_z im_x im_y image_name [gcp_name] expected")
        try:
            x, y, z, px, py = (float(v) for v in w[:5])
        except ValueError:
            raise InputError(name, f"line {no}: a coordinate is not a number") from None
        if not np.all(np.isfinite([x, y, z, px, py])):
            raise InputError(name, f"line {no}: a coordinate is not finite")
        rows.append((w[6] if len(w) > 6 else None, x, y, z, px, py, w[5]))
    return crs, rows


def _gcp_tables(rows, sigma_xy, sigma_z, image_sigma):
    """CONTROL and control MEASUREMENTS tables of gcp rows (names, or gcp<k> by coordinates)."""
    ids, coords = {}, {}
    for name, x, y, z, _, _, _ in rows:
        key = name if name is not None else (x, y, z)
        if key not in ids:
            ids[key] = name if name is not None else f"gcp{len(ids) + 1}"
            coords[ids[key]] = (x, y, z)
        elif name is not None and np.max(np.abs(np.subtract(coords[name], (x, y, z)))) > 1e-6:
            raise InputError("gcp_list.txt", f"GCP {name!r} is given with two different coordinates")
    point = [ids[r[0] if r[0] is not None else (r[1], r[2], r[3])] for r in rows]
    names = list(coords)
    xyz = np.array([coords[n] for n in names], dtype=float).reshape(-1, 3)
    control = Table("CONTROL", {"point_id": np.array(names, dtype=object), "kind": np.array(["full"] * len(names), dtype=object),
                                "X": xyz[:, 0], "Y": xyz[:, 1], "Z": xyz[:, 2],
                                "sigma_xy": np.full(len(names), float(sigma_xy)), "sigma_z": np.full(len(names), float(sigma_z))})
    meas = Table("CONTROL_MEASUREMENTS", {
        "photo_id": np.array([r[6] for r in rows], dtype=object), "point_id": np.array(point, dtype=object),
        "x": np.array([r[4] + 0.5 for r in rows]), "y": np.array([r[5] + 0.5 for r in rows]),
        "sigma": np.full(len(rows), float(image_sigma))})
    return control, meas


def _utm_of(lon, lat):
    zone = int((lon + 180.0) // 6.0) % 60 + 1
    return f"EPSG:{32600 + zone if lat >= 0 else 32700 + zone}"


def import_opensfm(path, gcp_list=None, pixel_size=0.001, image_sigma=1.0, gcp_sigma_xy=0.02, gcp_sigma_z=0.04,
                   gcp_image_sigma=None, crs=None, threshold=None, reconstruction=0):
    """:class:`engine.files.georeference.ModelImport` of ``reconstruction.json`` at ``path`` (with
    ``tracks.csv`` and ``reference_lla.json`` beside it; ``gcp_list``: a gcp_list.txt or None),
    module docstring; ``crs``: of the photos (default the GCP list's, else the reference's UTM)."""
    name = os.path.basename(path)
    if not os.path.isfile(path):
        raise InputError(name, "does not exist")
    data = _load_json(path, name)
    if not isinstance(data, list) or not data:
        raise InputError(name, "holds no reconstruction (a JSON list of reconstructions is expected)")
    if not 0 <= reconstruction < len(data):
        raise InputError(name, f"has {len(data)} reconstruction(s), not a number {reconstruction + 1}")
    rec = data[reconstruction]
    notes = [f"{len(data)} reconstructions in the file: number {reconstruction + 1} read"] if len(data) > 1 else []
    where = f"{name} [{reconstruction}]"
    cams_json, shots_json = _key(rec, "cameras", where), _key(rec, "shots", where)
    if not isinstance(cams_json, dict) or not isinstance(shots_json, dict) or not shots_json:
        raise InputError(where, "'cameras' and 'shots' must be non-empty objects")
    cam_ids = sorted(cams_json)
    rows = [camera_row(cams_json[c], pixel_size, f"{where} cameras[{c!r}]") for c in cam_ids]
    cameras = Table("CAMERAS", {"camera_id": np.array(cam_ids, dtype=object), **{k: np.array([r[k] for r in rows]) for k in rows[0]}})
    names = np.array(sorted(shots_json), dtype=object)
    rot, trans, cams = [], [], []
    for n in names:
        shot, here = shots_json[n], f"{where} shots[{n!r}]"
        r, t = _key(shot, "rotation", here), _key(shot, "translation", here)
        try:
            r, t = np.array(r, dtype=float).reshape(3), np.array(t, dtype=float).reshape(3)
        except (TypeError, ValueError):
            raise InputError(here, "rotation and translation must be three numbers each") from None
        if not (np.isfinite(r).all() and np.isfinite(t).all()):
            raise InputError(here, "rotation and translation must be finite")
        if _key(shot, "camera", here) not in cams_json:
            raise InputError(here, f"camera {shot['camera']!r} is not in 'cameras'")
        rot.append(r)
        trans.append(t)
        cams.append(shot["camera"])
    centres, axes = pose_of_world_to_camera(rodrigues(np.array(rot)), np.array(trans))
    cams = np.array(cams, dtype=object)
    folder = os.path.dirname(os.path.abspath(path))
    tracks_path = os.path.join(folder, "tracks.csv")
    if not os.path.isfile(tracks_path):
        raise InputError(name, "has no tracks.csv beside it (the image positions of the tie points)")
    image, track, xy_n = _tracks(tracks_path, set(names), set(map(str, rec.get("points", {}))))
    sizes = {c: (r["width_px"], r["height_px"]) for c, r in zip(cam_ids, rows)}
    cam_of = dict(zip(names, cams))
    wh = np.array([sizes[cam_of[i]] for i in image], dtype=float).reshape(-1, 2)
    px = xy_n * wh.max(axis=1, keepdims=True) + wh / 2
    tid, inverse, counts = np.unique(track, return_inverse=True, return_counts=True)
    keep = counts[inverse] >= 2
    if (counts < 2).any():
        notes.append(f"{int((counts < 2).sum())} track(s) seen in one shot only left out")
    meas = Table("MEASUREMENTS", {"photo_id": image[keep], "point_id": np.array(["t" + str(v) for v in track[keep]], dtype=object),
                                  "x": px[keep, 0], "y": px[keep, 1], "sigma": np.full(int(keep.sum()), float(image_sigma))})
    control = control_meas = None
    gcp_crs = None
    if gcp_list is not None:
        gcp_crs, grows = read_gcp_list(gcp_list)
        unknown = [r[6] for r in grows if r[6] not in cam_of]
        if unknown:
            notes.append(f"{len(unknown)} GCP observation(s) in images not in the reconstruction left out")
        grows = [r for r in grows if r[6] in cam_of]
        control, control_meas = _gcp_tables(grows, gcp_sigma_xy, gcp_sigma_z,
                                            image_sigma if gcp_image_sigma is None else gcp_image_sigma)
    lla = rec.get("reference_lla")
    lla_path = os.path.join(folder, "reference_lla.json")
    if lla is None and os.path.isfile(lla_path):
        lla = _load_json(lla_path, "reference_lla.json")
    if lla is not None:
        lat, lon, alt = (_num(lla, k, "reference_lla") for k in ("latitude", "longitude", "altitude"))
        out_crs = crs or gcp_crs or _utm_of(lon, lat)
        from pyproj import Transformer
        e, n_, h = Transformer.from_crs("EPSG:4979", out_crs, always_xy=True).transform(lon, lat, alt)
        frame = GeodeticFrame(out_crs, (e, n_, h))
        placement = Placement(Similarity(1.0, np.eye(3), np.zeros(3)), frame, [], [], np.zeros((0, 3)), np.zeros(0, bool))
        xyz, angles = place_photos(placement, centres, axes)
        photos = Table("PHOTOS", {"photo_id": names, "camera_id": cams, "X": xyz[:, 0], "Y": xyz[:, 1], "Z": xyz[:, 2],
                                  "omega": angles[:, 0], "phi": angles[:, 1], "kappa": angles[:, 2]})
        if control_meas is not None:
            meas = Table("MEASUREMENTS", {k: np.concatenate([meas.columns[k], control_meas.columns[k]]) for k in meas.columns})
            if gcp_crs is not None and out_crs != gcp_crs:
                control = _control_in(control, gcp_crs, out_crs)
        tables = {"cameras": cameras, "photos": photos, "measurements": meas}
    else:
        out_crs = crs or gcp_crs
        if control is not None and out_crs != gcp_crs:
            control = _control_in(control, gcp_crs, out_crs)
        tables, placement, out_crs = place_block(cameras, names, cams, centres, axes, meas, notes, None, control,
                                                 control_meas, out_crs, threshold, image_sigma)
    if control is not None:
        tables["control"] = control
    return ModelImport(tables, placement, out_crs, notes, "opensfm")


def _control_in(control, source, target):
    """The CONTROL table's coordinates from CRS ``source`` to ``target`` (pyproj)."""
    from pyproj import Transformer
    c = control.columns
    x, y, z = Transformer.from_crs(source, target, always_xy=True).transform(c["X"], c["Y"], c["Z"])
    return Table("CONTROL", dict(c, X=np.asarray(x, dtype=float), Y=np.asarray(y, dtype=float), Z=np.asarray(z, dtype=float)))
