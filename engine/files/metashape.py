"""Agisoft Metashape (PhotoScan) projects to the block's CAMERAS, PHOTOS, MEASUREMENTS and CONTROL
tables: a ``.psz`` archive, a ``.psx`` project (its ``<name>.files`` folder of zips), or an
unpacked archive (a folder or its ``doc.xml``).

What is read, and the conventions converted here (the edge):

* Sensors (``type="frame"`` only): the resolution, the pixel size (``pixel_width``; without one
  1 micrometre is assumed, and said), the calibration of the class asked (``adjusted`` or
  ``initial``). Metashape's frame model (Agisoft Metashape User Manual, appendix "Camera
  models") is the forward model of engine.geometry.distortion ``opencv`` with P1 and P2 swapped:
  with normalized x, y (x right, y down) of the distortion-free point and r² = x² + y²,
      x' = x (1 + K1 r² + K2 r⁴ + K3 r⁶) + P1 (r² + 2x²) + 2 P2 x y
      y' = y (1 + K1 r² + K2 r⁴ + K3 r⁶) + P2 (r² + 2y²) + 2 P1 x y
      u = w/2 + cx + x' (f + B1) + y' B2,   v = h/2 + cy + y' f      (pixels)
  so that our p1 = P2, p2 = P1, c = f ps, b1 = B1 ps, b2 = B2 ps, x0 = cx ps, y0 = -cy ps (mm,
  y up). PhotoScan 1.2 wrote fx, fy and cx, cy from the image corner instead: c = fy ps,
  b1 = (fx - fy) ps, x0 = (cx - w/2) ps, y0 = (h/2 - cy) ps. Pixel coordinates have their origin
  at the image's top-left corner (the centre of the first pixel at 0.5, 0.5), as ours. K4 and
  P3, P4 have no counterpart: a sensor that uses them is refused, named.
* The document: a project's ``doc.xml`` (``chunks/chunk``) or Metashape's cameras export (Agisoft
  XML, ``document/chunk``).
* Cameras (enabled, with a transform; a label used twice, as two flights' files of the same name,
  gets its camera id appended): the 4 x 4 camera-to-chunk matrix (the camera looks
  along +z, x right, y down) and the chunk transform (X = s R x + t) to the reference frame: a
  local metric frame, or, when the chunk has a CRS, Earth-centred coordinates of the CRS's
  datum, converted to the CRS by pyproj; the attitudes become omega, phi, kappa of the
  photogrammetric camera (y up, looking along -z; engine.geometry.rotation) in the local level
  frame at each centre (engine.geometry.frames), in degrees.
* Camera references (GNSS positions of the camera centres, with sxy/sx sy/sz or the chunk's
  camera accuracy): the PHOTOS fields gnss_X/Y/Z, sigma_gnss_xy/z, and gnss_active as the
  reference's check box.
* Markers: their references (x y z, sxy or sx sy, sz; the chunk's marker accuracy where none is
  given) become CONTROL (kind full; a marker whose reference is unchecked: check), their pinned
  image positions MEASUREMENTS with the marker projection accuracy as sigma; markers without a
  reference are tie points. Unpinned (projected, not measured) positions are not observations
  and are left out, counted.
* Tie points: the projections of the points the tie point cloud still holds (after Metashape's
  filtering) in the enabled, aligned cameras, sigma the tie point accuracy; points seen in
  fewer than two of them are left out, counted. Their ids are ``t<track id>``.

Files are untrusted input: XML and PLY members are size-bounded before they are read, member
paths must stay inside the project, and every refusal names the file, element and field.
"""
import io
import os
from collections import Counter
import posixpath
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..geometry.frames import GeodeticFrame
from ..geometry.rotation import CV_TO_PHOTO, angles_from_matrix
from ..problem.tables import Table
from .ply import read_vertices

MAX_XML = 256 * 1024 ** 2          # bytes of one doc.xml
MAX_PLY = 2 * 1024 ** 3            # bytes of one PLY member
MARKER_PIXELS, TIE_PIXELS, MARKER_METRES, CAMERA_METRES = 0.5, 1.0, 0.005, 10.0   # Metashape's defaults
CALIBRATIONS = ("adjusted", "initial")


@dataclass
class MetashapeProject:
    """The tables of one chunk, its CRS (WKT; None: a local frame) and what was left out."""
    tables: dict
    crs: str = None
    chunk: str = ""
    calibration: dict = field(default_factory=dict)      # sensor label -> class used
    notes: list = field(default_factory=list)


class _Place:
    """Where a document's files are: a zip archive (its members), and for a .psx project the
    folder the archive lies in (the next archives are found from there, inside ``root``); in a
    .psz the next archives are members of the outermost one (``outer``), found from the folder
    ``inner`` this archive has there (Metashape 1.5 and later archive a whole .psx layout)."""

    def __init__(self, name, archive, folder=None, root=None, outer=None, inner=""):
        self.name, self.archive, self.folder, self.root = name, archive, folder, root
        self.outer, self.inner = outer or self, inner

    @staticmethod
    def open_zip(path, root):
        try:
            return _Place(os.path.basename(path), zipfile.ZipFile(path), os.path.dirname(path), root)
        except (OSError, zipfile.BadZipFile) as exc:
            raise InputError(os.path.basename(path), f"cannot be opened as a zip archive ({exc})") from None

    def read(self, member, limit):
        """The bytes of ``member``, refused beyond ``limit`` (what is read, not what the
        archive's directory claims)."""
        where = f"{self.name}: {member}"
        try:
            with self.archive.open(member.replace("\\", "/")) as fh:
                data = fh.read(limit + 1)
        except KeyError:
            raise InputError(where, "is named by the project but missing from it") from None
        except (OSError, zipfile.BadZipFile, RuntimeError) as exc:
            raise InputError(where, f"cannot be read ({exc})") from None
        if len(data) > limit:
            raise InputError(where, f"is larger than {limit // 1024 ** 2} MB: refused")
        return data

    def document(self, member="doc.xml"):
        return _parse(self.read(member, MAX_XML), f"{self.name}: {member}")

    def next_archive(self, path):
        """The archive at ``path`` relative to this one (.psx: chunk.zip -> frame.zip ->
        point_cloud.zip), kept inside the project folder."""
        if self.folder is None:                 # a .psz: members of itself, or archives inside it
            if not path.lower().endswith(".zip"):
                return self
            member = posixpath.normpath(posixpath.join(self.inner, path.replace("\\", "/")))
            if member.startswith("../") or member.startswith("/"):
                raise InputError(self.name, f"names {path!r}, outside the archive: refused")
            data = self.outer.read(member, MAX_PLY)
            try:
                nested = zipfile.ZipFile(io.BytesIO(data))
            except zipfile.BadZipFile as exc:
                raise InputError(f"{self.outer.name}: {member}", f"is not a zip archive ({exc})") from None
            return _Place(f"{self.outer.name}: {member}", nested, outer=self.outer, inner=posixpath.dirname(member))
        full = os.path.realpath(os.path.join(self.folder, path))
        if os.path.commonpath([full, self.root]) != self.root:
            raise InputError(self.name, f"names {path!r}, outside the project folder: refused")
        return _Place.open_zip(full, self.root)


def _parse(data, where):
    if b"<!DOCTYPE" in data[:65536] or b"<!ENTITY" in data[:65536]:
        # Metashape writes no DTD; entities are how hostile XML multiplies itself
        raise InputError(where, "declares a DTD or entities, which Metashape never writes: refused")
    try:
        return ET.fromstring(data)
    except ET.ParseError as exc:
        raise InputError(where, f"is not well-formed XML ({exc})") from None


def read_metashape(path, chunk=None, calibration="adjusted"):
    """:class:`MetashapeProject` of the chunk ``chunk`` (its label or index; default the active
    chunk, else the first) of the project at ``path`` (module docstring); ``calibration``:
    the sensors' ``adjusted`` calibration (the ``initial`` one where a sensor has none) or the
    ``initial`` one."""
    if calibration not in CALIBRATIONS:
        raise ValueError(f"calibration must be one of {CALIBRATIONS}")
    name = os.path.basename(os.path.normpath(path))
    if not os.path.exists(path):
        raise InputError(name, "does not exist")
    if os.path.isdir(path) or name.lower() == "doc.xml":
        folder = path if os.path.isdir(path) else os.path.dirname(path)
        place = _Place(name, _Folder(folder))
        root = place.document()
    elif name.lower().endswith(".psx"):
        files = os.path.realpath(os.path.splitext(path)[0] + ".files")
        if not os.path.isdir(files):
            raise InputError(name, f"its data folder {os.path.basename(files)} is missing (a .psx "
                             "project keeps its data beside it)")
        project = _Place.open_zip(os.path.join(files, "project.zip"), files)
        root = project.document()
        place = project
    else:
        place = _Place.open_zip(path, None)
        place.folder = None
        root = place.document()
    chunks = root.findall("chunks/chunk") or root.findall("chunk")   # a project's doc.xml, or Agisoft XML
    if not chunks:
        raise InputError(f"{place.name}: doc.xml", "has no chunk")
    element, label = _choose_chunk(root, chunks, chunk, place.name)
    if element.get("path"):                     # .psx: the chunk is an archive of its own
        place = place.next_archive(element.get("path"))
        element = place.document()
        label = element.get("label") or label
    return _read_chunk(place, element, label, calibration)


class _Folder:
    """An unpacked archive: the zip interface over a folder's files."""

    def __init__(self, folder):
        self.folder = os.path.realpath(folder)

    def open(self, member):
        full = os.path.realpath(os.path.join(self.folder, member))
        if os.path.commonpath([full, self.folder]) != self.folder:
            raise KeyError(member)
        try:
            return open(full, "rb")
        except FileNotFoundError:
            raise KeyError(member) from None


def _choose_chunk(root, chunks, wanted, where):
    labels = [c.get("label") or f"Chunk {c.get('id')}" for c in chunks]
    if wanted is None or str(wanted).strip() == "":
        active = root.find("chunks").get("active_id") if root.find("chunks") is not None else None
        ids = [c.get("id") for c in chunks]
        k = ids.index(active) if active in ids else 0
    elif str(wanted) in labels:
        k = labels.index(str(wanted))
    elif str(wanted).isdigit() and int(wanted) < len(chunks):
        k = int(wanted)
    else:
        raise InputError(f"{where}: doc.xml", f"has no chunk {wanted!r}; its chunks: {', '.join(labels)}")
    return chunks[k], labels[k]


def _read_chunk(place, chunk, label, calibration):
    where = f"{place.name}: doc.xml"
    notes = []
    sensors, used = _sensors(chunk, calibration, where, notes)
    scale, rot, shift = _chunk_transform(chunk, where)
    crs = _crs(chunk, where)
    photos = _cameras(chunk, sensors, where, notes)
    if not photos:
        raise InputError(where, f"chunk {label!r} has no enabled, aligned camera (with a transform)")
    settings = {p.get("name"): p.get("value") for p in chunk.findall("settings/property")}
    frame_place, frame = place, chunk.find("frames/frame")
    if len(chunk.findall("frames/frame")) > 1:
        notes.append(f"the chunk has {len(chunk.findall('frames/frame'))} frames (a 4D sequence): the first is read")
    if frame is not None and frame.get("path"):       # .psx: the frame is an archive of its own
        frame_place = place.next_archive(frame.get("path"))
        frame = frame_place.document()
    tables = _tables(chunk, frame, frame_place, sensors, photos, (scale, rot, shift), crs, settings, where, notes)
    return MetashapeProject(tables, crs, label, used, notes)


def _number(element, key, where, default=None):
    node = element.find(key)
    text = node.text if node is not None else element.get(key)
    if text is None:
        if default is None:
            raise InputError(where, "is missing", field=key)
        return default
    try:
        return float(text)
    except ValueError:
        raise InputError(where, f"{text!r} is not a number", field=key) from None


def _sensors(chunk, calibration, where, notes):
    """{sensor id: (label, width, height, pixel mm, camera table row)} and the class used per
    sensor (module docstring)."""
    out, used = {}, {}
    for s in chunk.findall("sensors/sensor"):
        sid, label = s.get("id"), s.get("label") or f"sensor {s.get('id')}"
        here = f"{where} <sensor id={sid}>"
        if (s.get("type") or "frame") != "frame":
            raise InputError(here, f"sensor {label!r} is of type {s.get('type')!r}: only frame cameras "
                             "have a model here (fisheye and spherical are not supported)")
        res = s.find("resolution")
        if res is None:
            raise InputError(here, "has no resolution")
        w, h = _number(res, "width", here), _number(res, "height", here)
        props = {p.get("name"): p.get("value") for p in s.findall("property")}
        ps = float(props.get("pixel_width") or 0.0)
        if ps <= 0:
            ps = 0.001
            notes.append(f"sensor {label!r} has no pixel size: 0.001 mm assumed (the geometry does not "
                         "depend on it; focal lengths and principal points in mm do)")
        if props.get("pixel_height") and abs(float(props["pixel_height"]) - ps) > 1e-9 * ps:
            raise InputError(here, "non-square pixels (pixel_width != pixel_height) are not supported",
                             field="pixel_height")
        cals = {c.get("class"): c for c in s.findall("calibration")}
        cal = cals.get(calibration) or cals.get("initial") or cals.get("adjusted")
        if cal is None:
            if props.get("focal_length") is None:
                raise InputError(here, "has neither a calibration nor a focal length")
            f_px, cls = float(props["focal_length"]) / ps, "focal length only"
            cal = ET.Element("calibration")
            ET.SubElement(cal, "f").text = repr(f_px)
        else:
            cls = cal.get("class")
        if cls != calibration:
            notes.append(f"sensor {label!r}: no {calibration} calibration, the {cls} one used")
        used[label] = cls
        out[sid] = (label, w, h, ps, _camera_row(cal, w, h, ps, f"{here} <calibration class={cls}>"))
    if not out:
        raise InputError(where, "has no sensor")
    return out, used


def _camera_row(cal, w, h, ps, where):
    """The CAMERAS row (mm, opencv model) of a Metashape calibration (module docstring)."""
    for key in ("k4", "p3", "p4"):
        if _number(cal, key, where, 0.0) != 0.0:
            raise InputError(where, f"{key.upper()} is not zero: Metashape's {key.upper()} has no counterpart "
                             "in the camera models here (calibrate without it)", field=key)
    if cal.find("f") is not None:
        f = _number(cal, "f", where)
        b1, b2 = _number(cal, "b1", where, 0.0), _number(cal, "b2", where, 0.0)
        x0, y0 = _number(cal, "cx", where, 0.0) * ps, -_number(cal, "cy", where, 0.0) * ps
    else:                                     # PhotoScan 1.2: fx, fy, cx, cy from the corner
        fx, f = _number(cal, "fx", where), _number(cal, "fy", where)
        b1, b2 = fx - f, _number(cal, "skew", where, 0.0)
        x0 = (_number(cal, "cx", where) - 0.5 * w) * ps
        y0 = (0.5 * h - _number(cal, "cy", where)) * ps
    if f <= 0:
        raise InputError(where, "the focal length must be positive", field="f")
    return {"focal_mm": f * ps, "x0_mm": x0, "y0_mm": y0, "k1": _number(cal, "k1", where, 0.0),
            "k2": _number(cal, "k2", where, 0.0), "k3": _number(cal, "k3", where, 0.0),
            "p1": _number(cal, "p2", where, 0.0), "p2": _number(cal, "p1", where, 0.0),
            "b1": b1 * ps, "b2": b2 * ps}


def _matrix(text, n, where, key):
    try:
        values = np.array([float(v) for v in (text or "").split()])
    except ValueError:
        raise InputError(where, "holds a value that is not a number", field=key) from None
    if values.size != n * n and not (n == 1 and values.size == 1):
        raise InputError(where, f"must hold {n * n} numbers, not {values.size}", field=key)
    if not np.isfinite(values).all():
        raise InputError(where, "holds a value that is not finite", field=key)
    return values.reshape(n, n)


def _chunk_transform(chunk, where):
    """(s, R, t) of X_reference = s R x_chunk + t; identity without a chunk transform."""
    t = chunk.find("transform")
    if t is None:
        return 1.0, np.eye(3), np.zeros(3)
    here = f"{where} <chunk transform>"
    if t.find("rotation") is None and t.find("matrix") is not None:     # newer: one 4 x 4 matrix
        m = _matrix(t.find("matrix").text, 4, here, "matrix")
        s = np.cbrt(np.linalg.det(m[:3, :3]))
        return s, m[:3, :3] / s, m[:3, 3]
    rot = _matrix(t.findtext("rotation"), 3, here, "rotation") if t.find("rotation") is not None else np.eye(3)
    shift = np.array([float(v) for v in t.findtext("translation", "0 0 0").split()])
    s = float(t.findtext("scale", "1"))
    if shift.size != 3 or not s > 0:
        raise InputError(here, "translation must hold 3 numbers and scale be positive")
    return s, rot, shift


def _crs(chunk, where):
    """The chunk's CRS as WKT, None for a local frame."""
    text = (chunk.findtext("reference") or "").strip()
    if not text or text.startswith("LOCAL_CS") or text.startswith("ENGCRS") or text.startswith("ENGINEERING"):
        return None
    from pyproj import CRS
    try:
        crs = CRS.from_user_input(text)
    except Exception as exc:       # pyproj raises CRSError and others for bad WKT
        raise InputError(f"{where} <reference>", f"is not a CRS pyproj reads ({exc})") from None
    if crs.is_compound or crs.is_vertical:
        raise InputError(f"{where} <reference>", f"the chunk's CRS {crs.name!r} has heights above a geoid: "
                         "the adjustment takes ellipsoidal heights; set the chunk to a CRS with "
                         "ellipsoidal heights (e.g. its horizontal CRS alone) and export again")
    return crs.to_wkt()


def _cameras(chunk, sensors, where, notes):
    """[(camera id, label, sensor id, 4 x 4 camera-to-chunk)] of the enabled aligned cameras."""
    out, skipped = [], []
    for c in chunk.findall("cameras/camera"):
        cid, label = c.get("id"), c.get("label") or f"camera {c.get('id')}"
        here = f"{where} <camera id={cid}>"
        if not _enabled(c) or c.find("transform") is None:
            skipped.append(label)
            continue
        if c.get("sensor_id") not in sensors:
            raise InputError(here, f"names sensor {c.get('sensor_id')!r}, which the chunk does not have",
                             field="sensor_id")
        out.append((cid, label, c.get("sensor_id"), _matrix(c.findtext("transform"), 4, here, "transform"),
                    _camera_reference(c.find("reference"), f"{here} <reference>")))
    if skipped:
        notes.append(f"{len(skipped)} camera(s) disabled or not aligned, left out: {', '.join(skipped[:10])}"
                     + (" ..." if len(skipped) > 10 else ""))
    twice = {lab for lab, k in Counter(p[1] for p in out).items() if k > 1}
    if twice:       # the same file name in two folders (two flights): the camera id tells them apart
        out = [(p[0], f"{p[1]} ({p[0]})" if p[1] in twice else p[1], *p[2:]) for p in out]
        notes.append(f"{len(twice)} camera label(s) used by several cameras, told apart by their camera id: "
                     + ", ".join(sorted(twice)[:5]))
    return out


def _enabled(element):
    """Metashape's check box of an element: ``enabled`` true/1 (the default) or false/0."""
    return element.get("enabled", "true").lower() not in ("false", "0")


def _reference_sigmas(ref, where):
    """(sxy, sz) of a reference (a marker's or a camera's): sxy, else the larger of sx and sy,
    else sxyz; sz, else sxyz; None where it gives none."""
    def first(*keys):
        key = next((k for k in keys if ref.get(k) is not None), None)
        return None if key is None else _number(ref, key, where)
    sxy = first("sxy")
    if sxy is None and ref.get("sx") is not None:
        sxy = max(first("sx"), first("sy", "sx"))
    return (first("sxyz") if sxy is None else sxy), first("sz", "sxyz")


def _camera_reference(ref, where):
    """(x, y, z, sxy or None, sz or None, enabled) of a camera's reference position (GNSS), or
    None without one."""
    if ref is None or any(ref.get(k) is None for k in "xyz"):
        return None
    return (*[_number(ref, k, where) for k in "xyz"], *_reference_sigmas(ref, where), _enabled(ref))


def _tables(chunk, frame, place, sensors, photos, transform, crs, settings, where, notes):
    scale, rot, shift = transform
    s_ids = list(sensors)
    cameras = Table("CAMERAS", {
        "camera_id": np.array([sensors[s][0] for s in s_ids]),
        "width_px": np.array([sensors[s][1] for s in s_ids]), "height_px": np.array([sensors[s][2] for s in s_ids]),
        "pixel_size_mm": np.array([sensors[s][3] for s in s_ids]),
        "distortion_model": np.array(["opencv"] * len(s_ids)),
        **{k: np.array([sensors[s][4][k] for s in s_ids]) for k in sensors[s_ids[0]][4]}})
    if len(set(cameras.columns["camera_id"])) < len(s_ids):
        cameras.columns["camera_id"] = np.array([f"{sensors[s][0]} ({s})" for s in s_ids])
    cam_of = dict(zip(s_ids, cameras.columns["camera_id"]))
    centre_chunk = np.array([p[3][:3, 3] for p in photos])
    axes_chunk = np.array([p[3][:3, :3] for p in photos])
    axes_chunk /= np.cbrt(np.linalg.det(axes_chunk))[:, None, None]
    centres = scale * centre_chunk @ rot.T + shift
    axes = rot @ axes_chunk                                  # camera (CV) axes in the reference frame
    if crs is not None:
        centres, axes = _to_crs(centres, axes, crs)
    m = CV_TO_PHOTO @ np.swapaxes(axes, 1, 2)                # object -> photogrammetric image axes
    angles = np.degrees(angles_from_matrix(m))
    photos_table = Table("PHOTOS", {
        "photo_id": np.array([p[1] for p in photos]), "camera_id": np.array([cam_of[p[2]] for p in photos]),
        "X": centres[:, 0], "Y": centres[:, 1], "Z": centres[:, 2],
        "omega": angles[:, 0], "phi": angles[:, 1], "kappa": angles[:, 2]})
    photo_of = {p[0]: p[1] for p in photos}
    acc = {k: float(settings[k]) for k in ("accuracy_projections", "accuracy_tiepoints", "accuracy_markers",
                                           "accuracy_cameras") if settings.get(k) not in (None, "")}
    refs = [p[4] for p in photos]
    if any(r is not None for r in refs):
        default = acc.get("accuracy_cameras", CAMERA_METRES)
        value = np.array([r[:3] if r is not None else (np.nan,) * 3 for r in refs], dtype=float)
        photos_table.columns.update({
            "gnss_X": value[:, 0], "gnss_Y": value[:, 1], "gnss_Z": value[:, 2],
            "sigma_gnss_xy": np.array([np.nan if r is None else (r[3] or default) for r in refs]),
            "sigma_gnss_z": np.array([np.nan if r is None else (r[4] or default) for r in refs]),
            "gnss_active": np.array([r is not None and r[5] for r in refs])})
        if "accuracy_cameras" not in acc and any(r is not None and (r[3] is None or r[4] is None) for r in refs):
            notes.append(f"camera reference positions without accuracy: Metashape's default {CAMERA_METRES} m used")
    control, marker_rows = _markers(chunk, frame, photo_of, acc.get("accuracy_markers", MARKER_METRES),
                                    acc.get("accuracy_projections", MARKER_PIXELS), where, notes)
    tie_rows = _tie_points(frame, place, photos, acc.get("accuracy_tiepoints", TIE_PIXELS), where, notes)
    rows = [np.concatenate(c) for c in zip(marker_rows, tie_rows)]
    measurements = Table("MEASUREMENTS", {"photo_id": rows[0], "point_id": rows[1], "x": rows[2].astype(float),
                                          "y": rows[3].astype(float), "sigma": rows[4].astype(float)})
    if "accuracy_projections" not in acc or "accuracy_tiepoints" not in acc:
        notes.append(f"the chunk gives no marker or tie point accuracy: Metashape's defaults "
                     f"({MARKER_PIXELS} px, {TIE_PIXELS} px) used")
    return {"cameras": cameras, "photos": photos_table, "measurements": measurements, "control": control}


def _to_crs(centres, axes, crs):
    """Earth-centred centres and camera axes -> CRS coordinates and axes in the local level
    frame (east, north, up) at each centre (engine.geometry.frames.GeodeticFrame, whose
    Earth-centred frame is the CRS ellipsoid's, as Metashape's chunk transform is)."""
    xyz, enu = GeodeticFrame(crs, np.zeros(3)).earth_centred_to_crs(centres)
    return xyz, enu @ axes


def _markers(chunk, frame, photo_of, sigma_m, sigma_px, where, notes):
    """CONTROL of the markers with references, and their pinned image positions as
    measurement rows (photo, point, x, y, sigma)."""
    labels, ids, kind, xyz, sxy, sz = {}, [], [], [], [], []
    for mk in chunk.findall("markers/marker"):
        mid, label = mk.get("id"), mk.get("label") or f"marker {mk.get('id')}"
        labels[mid] = label
        ref = mk.find("reference")
        if ref is None or ref.get("x") is None:
            continue
        here = f"{where} <marker id={mid}> <reference>"
        ids.append(label)
        kind.append("full" if _enabled(ref) else "check")
        xyz.append([_number(ref, k, here) for k in "xyz"])
        s_xy, s_z = _reference_sigmas(ref, here)
        sxy.append(sigma_m if s_xy is None else s_xy)
        sz.append(sigma_m if s_z is None else s_z)
    if len(set(labels.values())) < len(labels):
        raise InputError(where, "two markers share a label: point ids must be unique", field="label")
    xyz = np.array(xyz, dtype=float).reshape(-1, 3)
    control = Table("CONTROL", {"point_id": np.array(ids, dtype=object).astype(str), "kind": np.array(kind, dtype=str),
                                "X": xyz[:, 0], "Y": xyz[:, 1], "Z": xyz[:, 2],
                                "sigma_xy": np.array(sxy, dtype=float), "sigma_z": np.array(sz, dtype=float)})
    rows, unpinned = [], 0
    for mk in ([] if frame is None else frame.findall("markers/marker")):
        mid = mk.get("marker_id")
        for loc in mk.findall("location"):
            if loc.get("camera_id") not in photo_of or mid not in labels:
                continue
            if loc.get("pinned", "true").lower() in ("false", "0"):
                unpinned += 1
                continue
            here = f"{where} <marker marker_id={mid}> <location camera_id={loc.get('camera_id')}>"
            rows.append((photo_of[loc.get("camera_id")], labels[mid], _number(loc, "x", here),
                         _number(loc, "y", here), sigma_px))
    if unpinned:
        notes.append(f"{unpinned} unpinned marker position(s) (projected by Metashape, not measured) left out")
    cols = list(zip(*rows)) if rows else [[]] * 5
    return control, [np.array(c, dtype=object if k < 2 else float) for k, c in enumerate(cols)]


def _tie_points(frame, place, photos, sigma_px, where, notes):
    """Measurement rows of the tie points (module docstring)."""
    empty = [np.array([], dtype=object)] * 2 + [np.array([])] * 3
    if frame is None:
        notes.append("the chunk has no frame: no tie points")
        return empty
    cloud = frame.find("tie_points")
    if cloud is None:
        cloud = frame.find("point_cloud")
    if cloud is None:
        notes.append("the chunk has no tie point cloud: markers only")
        return empty
    if cloud.get("path"):                       # .psx: the cloud is an archive of its own
        place = place.next_archive(cloud.get("path"))
        cloud = place.document()
    points = cloud.find("points")
    keep = None
    if points is not None and points.get("path"):
        pts, names = read_vertices(place.read(points.get("path"), MAX_PLY), f"{place.name}: {points.get('path')}")
        if "id" not in names:
            raise InputError(f"{place.name}: {points.get('path')}", "has no id property")
        keep = pts["id"].astype(np.int64)
        if "valid" in names:
            keep = keep[pts["valid"] != 0]
    by_camera = {p.get("camera_id"): p.get("path") for p in cloud.findall("projections")}
    cams, ids, xs, ys = [], [], [], []
    for k, (cid, label, *_) in enumerate(photos):
        path = by_camera.get(cid)
        if path is None:
            continue
        what = f"{place.name}: {path}"
        v, names = read_vertices(place.read(path, MAX_PLY), what)
        track_key = "id" if "id" in names else "track_id"
        for key in ("x", "y", track_key):
            if key not in names:
                raise InputError(what, f"has no {key} property (of the point's track: id or track_id)")
        cams.append(np.full(len(v), k))
        ids.append(v[track_key].astype(np.int64))
        xs.append(v["x"].astype(float))
        ys.append(v["y"].astype(float))
    if not cams:
        notes.append("the tie point cloud has no projections in the aligned cameras")
        return empty
    cam, track, x, y = (np.concatenate(a) for a in (cams, ids, xs, ys))
    good = np.isfinite(x) & np.isfinite(y)
    if keep is not None:
        good &= np.isin(track, keep)
    dropped_filtered = int(np.count_nonzero(~good))
    cam, track, x, y = cam[good], track[good], x[good], y[good]
    pair = np.unique(np.stack([track, cam]), axis=1, return_index=True)[1]
    if len(pair) < len(track):
        raise InputError(f"{place.name}: projections", f"track {track[np.setdiff1d(np.arange(len(track)), pair)[0]]} "
                         "has two projections in one camera")
    tracks, counts = np.unique(track, return_counts=True)
    enough = np.isin(track, tracks[counts >= 2])
    single = int(np.count_nonzero(counts < 2))
    if dropped_filtered:
        notes.append(f"{dropped_filtered} tie point projection(s) of points no longer in the tie point cloud left out")
    if single:
        notes.append(f"{single} tie point(s) seen in one aligned camera only left out")
    labels = np.array([p[1] for p in photos], dtype=object)
    order = np.lexsort((track[enough], cam[enough]))
    return [labels[cam[enough]][order], np.char.add("t", track[enough].astype(str)).astype(object)[order],
            x[enough][order], y[enough][order], np.full(int(np.count_nonzero(enough)), sigma_px)]
