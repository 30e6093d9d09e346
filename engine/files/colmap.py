"""COLMAP sparse models (``cameras``, ``images``, ``points3D`` as ``.txt`` or ``.bin``; COLMAP's
documentation, "Output Format", and its scripts/python/read_write_model.py for the binary
records) to the block's CAMERAS, PHOTOS and MEASUREMENTS tables.

Conventions converted here (the edge):

* Cameras. With pixel coordinates (col, row) whose origin is the image's top-left corner (the
  centre of the first pixel at 0.5, 0.5, as ours), normalized u = X/Z, v = Y/Z in the camera frame
  (x right, y down, looking along +z) and r² = u² + v², COLMAP projects
      SIMPLE_PINHOLE f cx cy; PINHOLE fx fy cx cy: col = fx u + cx, row = fy v + cy
      SIMPLE_RADIAL f cx cy k; RADIAL f cx cy k1 k2: u' = u (1 + k1 r² + k2 r⁴)
      OPENCV fx fy cx cy k1 k2 p1 p2: u' = u (1 + k1 r² + k2 r⁴) + 2 p1 u v + p2 (r² + 2u²),
          v' = v (1 + k1 r² + k2 r⁴) + p1 (r² + 2v²) + 2 p2 u v
      FULL_OPENCV fx fy cx cy k1 k2 p1 p2 k3 k4 k5 k6: the rational radial factor
          (1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶),
  which is engine.geometry.distortion's ``opencv`` model with c = fy ps, b1 = (fx - fy) ps,
  x0 = (cx - w/2) ps, y0 = (h/2 - cy) ps (mm, y up). FULL_OPENCV is taken when k4 = k5 = k6 = 0
  (then it is OPENCV with k3); the fisheye, FOV and thin-prism models have no counterpart and
  are refused, named. COLMAP has no pixel size: the one given (default 1 micrometre) sets the mm
  scale of focal lengths and image coordinates; the adjusted geometry does not depend on it.
* Images: the pose is world-to-camera, X_cam = R(q) X + t (q = qw qx qy qz, Hamilton), so the
  centre is -R't and the camera axes in the world are the columns of R'. The attitudes become
  omega, phi, kappa of the photogrammetric camera (y up, looking along -z) in the target frame.
* Observations: the 2D points with a 3D point, in the registered images; 3D points seen in fewer
  than two images are left out, counted. Point ids are ``p<POINT3D_ID>``.

The model frame is arbitrary (a similarity away from any ground frame) unless COLMAP's model
was geo-registered: engine.files.georeference places it. Files are untrusted: counts are
bounded by the file's size before anything is allocated, and a refusal names the file and the
line (text) or record (binary).
"""
import os
from collections import Counter
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..geometry.rotation import pose_of_world_to_camera, quaternion_matrix
from ..problem.tables import Table
from .georeference import ModelImport, place_block

MODELS = {0: ("SIMPLE_PINHOLE", 3), 1: ("PINHOLE", 4), 2: ("SIMPLE_RADIAL", 4), 3: ("RADIAL", 5),
          4: ("OPENCV", 8), 5: ("OPENCV_FISHEYE", 8), 6: ("FULL_OPENCV", 12), 7: ("FOV", 5),
          8: ("SIMPLE_RADIAL_FISHEYE", 4), 9: ("RADIAL_FISHEYE", 5), 10: ("THIN_PRISM_FISHEYE", 12),
          11: ("RAD_TAN_THIN_PRISM_FISHEYE", 16)}
BY_NAME = {name: (mid, n) for mid, (name, n) in MODELS.items()}
TAKEN = ("SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV", "FULL_OPENCV")
MAX_FILE = 4 * 1024 ** 3


@dataclass
class ColmapModel:
    """A sparse model as read: cameras {id: (model name, width, height, params)}, per image
    (id, name, camera id, R world -> camera, t), the observations (image index, point id, col,
    row) and the file set read ("txt" or "bin")."""
    cameras: dict
    images: list
    obs_image: np.ndarray
    obs_point: np.ndarray
    obs_xy: np.ndarray
    kind: str
    folder: str = ""


def read_colmap(folder):
    """:class:`ColmapModel` of the model in ``folder`` (the binary files when both are there,
    COLMAP's own exact doubles)."""
    name = os.path.basename(os.path.normpath(folder)) or folder
    if not os.path.isdir(folder):
        raise InputError(name, "is not a folder holding a COLMAP model (cameras, images, points3D)")
    for kind in ("bin", "txt"):
        paths = [os.path.join(folder, f"{f}.{kind}") for f in ("cameras", "images")]
        if all(os.path.isfile(p) for p in paths):
            break
    else:
        raise InputError(name, "holds neither cameras.bin and images.bin nor cameras.txt and images.txt")
    for p in paths:
        if os.path.getsize(p) > MAX_FILE:
            raise InputError(os.path.basename(p), f"is larger than {MAX_FILE // 1024 ** 3} GB: refused")
    if kind == "bin":
        cameras = _cameras_bin(paths[0])
        images, obs = _images_bin(paths[1])
    else:
        cameras = _cameras_txt(paths[0])
        images, obs = _images_txt(paths[1])
    for iid, iname, cid, _, _ in images:
        if cid not in cameras:
            raise InputError(f"images.{kind}", f"image {iid} ({iname}) names camera {cid}, which cameras.{kind} "
                             "does not have")
    dup = next((n for n, c in Counter(im[1] for im in images).items() if c > 1), None)
    if dup is not None:
        raise InputError(f"images.{kind}", f"two images are named {dup!r}: photo ids must be unique")
    return ColmapModel(cameras, images, obs[0], obs[1], obs[2], kind, folder)


def _camera(cid, model, width, height, params, where):
    if model not in BY_NAME:
        raise InputError(where, f"camera {cid}: unknown model {model!r}")
    if len(params) != BY_NAME[model][1]:
        raise InputError(where, f"camera {cid}: model {model} has {BY_NAME[model][1]} parameters, not {len(params)}")
    if not (width > 0 and height > 0) or not np.all(np.isfinite(params)):
        raise InputError(where, f"camera {cid}: the size must be positive and the parameters finite")
    return model, float(width), float(height), np.asarray(params, dtype=float)


def _lines(path):
    """(line number, words) of the data lines of a COLMAP text file."""
    with open(path, encoding="utf-8", errors="replace") as fh:
        for no, raw in enumerate(fh, start=1):
            s = raw.strip()
            if s.startswith("#"):
                continue
            yield no, s.split()


def _floats(words, where, no):
    try:
        return np.array(words, dtype=float)
    except ValueError:
        raise InputError(where, f"line {no}: a value is not a number") from None


def _cameras_txt(path):
    out = {}
    for no, w in _lines(path):
        if not w:
            continue
        if len(w) < 4:
            raise InputError("cameras.txt", f"line {no}: CAMERA_ID MODEL WIDTH HEIGHT PARAMS[] expected")
        nums = _floats([w[0], w[2], w[3]] + w[4:], "cameras.txt", no)
        out[int(nums[0])] = _camera(int(nums[0]), w[1], nums[1], nums[2], nums[3:], f"cameras.txt, line {no}")
    return out


def _images_txt(path):
    images, obs = [], ([], [], [])
    lines = list(_lines(path))
    k = 0
    while k < len(lines):
        no, w = lines[k]
        if not w:
            k += 1
            continue
        if len(w) < 10:
            raise InputError("images.txt", f"line {no}: IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME expected")
        nums = _floats(w[:9], "images.txt", no)
        name = " ".join(w[9:])
        pts_no, pts = lines[k + 1] if k + 1 < len(lines) else (no + 1, [])
        k += 2
        xyz = _floats(pts, "images.txt", pts_no)
        if xyz.size % 3:
            raise InputError("images.txt", f"line {pts_no}: the points of image {int(nums[0])} are not X Y POINT3D_ID triples")
        xyz = xyz.reshape(-1, 3)
        images.append(_image(int(nums[0]), name, int(nums[8]), nums[1:5], nums[5:8], f"images.txt, line {no}"))
        _observations(obs, len(images) - 1, xyz[:, :2], xyz[:, 2].astype(np.int64))
    return images, _stacked(obs)


def _stacked(obs):
    """The observations' (image, point, xy) arrays, empty ones of the right shapes."""
    if not obs[0]:
        return [np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros((0, 2))]
    return [np.concatenate(a) for a in obs]


def _image(iid, name, cid, q, t, where):
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(t))) or np.linalg.norm(q) == 0:
        raise InputError(where, f"image {iid} ({name}): the pose must be finite with a non-zero quaternion")
    return iid, name, cid, quaternion_matrix(np.asarray(q)[None])[0], np.asarray(t, dtype=float)


def _observations(obs, image, xy, point):
    keep = point != -1
    if keep.any():
        obs[0].append(np.full(int(keep.sum()), image, dtype=np.int64))
        obs[1].append(point[keep])
        obs[2].append(xy[keep].astype(float))


class _Binary:
    """A bounded reader of a COLMAP binary file: every count is checked against the bytes left."""

    def __init__(self, path):
        with open(path, "rb") as fh:
            self.data = fh.read()
        self.pos, self.name = 0, os.path.basename(path)

    def take(self, dtype, count, what):
        dtype = np.dtype(dtype)
        need = dtype.itemsize * count
        if count < 0 or self.pos + need > len(self.data):
            raise InputError(self.name, f"{what}: {count} records announced at byte {self.pos}, the file ends "
                             f"after {len(self.data) - self.pos} more bytes (cut short or not a COLMAP file)")
        out = np.frombuffer(self.data, dtype=dtype, count=count, offset=self.pos)
        self.pos += need
        return out

    def name_at(self, what):
        end = self.data.find(b"\x00", self.pos, self.pos + 65536)
        if end < 0:
            raise InputError(self.name, f"{what}: no end of the image name within 64 kB of byte {self.pos}")
        text = self.data[self.pos:end].decode("utf-8", "replace")
        self.pos = end + 1
        return text


def _cameras_bin(path):
    f = _Binary(path)
    n = int(f.take("<u8", 1, "number of cameras")[0])
    out = {}
    for k in range(n):
        head = f.take([("id", "<i4"), ("model", "<i4"), ("w", "<u8"), ("h", "<u8")], 1, f"camera record {k + 1}")[0]
        mid = int(head["model"])
        if mid not in MODELS:
            raise InputError(f.name, f"camera record {k + 1}: unknown model id {mid}")
        params = f.take("<f8", MODELS[mid][1], f"camera record {k + 1}")
        out[int(head["id"])] = _camera(int(head["id"]), MODELS[mid][0], head["w"], head["h"], params,
                                       f"{f.name}, camera record {k + 1}")
    return out


def _images_bin(path):
    f = _Binary(path)
    n = int(f.take("<u8", 1, "number of images")[0])
    images, obs = [], ([], [], [])
    pose = np.dtype([("id", "<i4"), ("q", "<f8", 4), ("t", "<f8", 3), ("camera", "<i4")])
    point = np.dtype([("xy", "<f8", 2), ("id", "<i8")])
    for k in range(n):
        head = f.take(pose, 1, f"image record {k + 1}")[0]
        name = f.name_at(f"image record {k + 1}")
        m = int(f.take("<u8", 1, f"image record {k + 1}")[0])
        pts = f.take(point, m, f"points of image record {k + 1}")
        images.append(_image(int(head["id"]), name, int(head["camera"]), head["q"], head["t"],
                             f"{f.name}, image record {k + 1}"))
        _observations(obs, len(images) - 1, pts["xy"], pts["id"].astype(np.int64))
    return images, _stacked(obs)


def camera_row(model, w, h, params, ps, where):
    """The CAMERAS row (mm, opencv model) of a COLMAP camera (module docstring)."""
    p = list(params)
    if model in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL"):
        fx = fy = p[0]
        cx, cy = p[1], p[2]
        k = p[3:] + [0.0] * (2 - len(p[3:]))
        k1, k2, k3, p1, p2 = k[0], k[1], 0.0, 0.0, 0.0
    elif model in ("PINHOLE", "OPENCV", "FULL_OPENCV"):
        fx, fy, cx, cy = p[:4]
        k1, k2, p1, p2 = (p[4:8] + [0.0] * 4)[:4]
        k3 = p[8] if model == "FULL_OPENCV" else 0.0
        if model == "FULL_OPENCV" and any(v != 0.0 for v in p[9:12]):
            raise InputError(where, "FULL_OPENCV with a rational radial denominator (k4, k5, k6 not zero) has no "
                             "counterpart here: recalibrate with OPENCV")
    else:
        raise InputError(where, f"camera model {model} has no photogrammetric counterpart here (taken: "
                         f"{', '.join(TAKEN)})")
    if not fy > 0:
        raise InputError(where, "the focal length must be positive")
    return {"focal_mm": fy * ps, "x0_mm": (cx - 0.5 * w) * ps, "y0_mm": (0.5 * h - cy) * ps,
            "width_px": w, "height_px": h, "pixel_size_mm": ps, "distortion_model": "opencv",
            "k1": k1, "k2": k2, "k3": k3, "p1": p1, "p2": p2, "b1": (fx - fy) * ps, "b2": 0.0}


def colmap_block(model, pixel_size=0.001, image_sigma=1.0):
    """(cameras Table, photo ids, camera ids, centres (n, 3), camera axes (n, 3, 3), measurements
    Table, notes) in the model frame; the axes' columns are the photogrammetric camera's x, y, z
    (y up, looking along -z) in the model frame."""
    if not pixel_size > 0:
        raise ValueError("the pixel size must be positive")
    ids = sorted(model.cameras)
    rows = [camera_row(*model.cameras[c][:3], list(model.cameras[c][3]), pixel_size,
                       f"cameras.{model.kind}, camera {c}") for c in ids]
    cameras = Table("CAMERAS", {"camera_id": np.array([str(c) for c in ids]),
                                **{k: np.array([r[k] for r in rows]) for k in rows[0]}})
    centres, axes = pose_of_world_to_camera(np.array([im[3] for im in model.images]).reshape(-1, 3, 3),
                                            np.array([im[4] for im in model.images]).reshape(-1, 3))
    names = np.array([im[1] for im in model.images], dtype=object)
    cams = np.array([str(im[2]) for im in model.images], dtype=object)
    notes = []
    point, image = model.obs_point, model.obs_image
    uniq, inverse, counts = np.unique(point, return_inverse=True, return_counts=True)
    pair = np.unique(np.stack([point, image]), axis=1).shape[1] if len(point) else 0
    if pair < len(point):
        raise InputError(f"images.{model.kind}", "a 3D point is observed twice in one image")
    keep = counts[inverse] >= 2
    if (counts < 2).any():
        notes.append(f"{int((counts < 2).sum())} 3D point(s) seen in one registered image only left out")
    meas = Table("MEASUREMENTS", {
        "photo_id": names[image[keep]], "point_id": np.char.add("p", point[keep].astype(str)).astype(object),
        "x": model.obs_xy[keep, 0], "y": model.obs_xy[keep, 1], "sigma": np.full(int(keep.sum()), float(image_sigma))})
    return cameras, names, cams, centres, axes, meas, notes


def import_colmap(folder, pixel_size=0.001, image_sigma=1.0, reference=None, control=None,
                  control_measurements=None, crs=None, threshold=None):
    """Read the model in ``folder`` and place it (engine.files.georeference) by the PHOTOS-like
    table ``reference`` (photo_id = image name, X Y Z in ``crs``) and/or the CONTROL table's full
    points (kind full; check points never place) measured in ``control_measurements`` (photo_id,
    point_id, x, y in pixels, optional sigma); those measurements join the MEASUREMENTS table."""
    model = read_colmap(folder)
    cameras, names, cams, centres, axes, meas, notes = colmap_block(model, pixel_size, image_sigma)
    tables, placement, crs = place_block(cameras, names, cams, centres, axes, meas, notes, reference, control,
                                         control_measurements, crs, threshold, image_sigma)
    return ModelImport(tables, placement, crs, notes, model.kind)
