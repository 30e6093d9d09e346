"""A small writer of COLMAP sparse models (text and binary) from the block's tables, for tests of
engine.files.colmap and engine.files.georeference: COLMAP's documented records, its camera
model OPENCV / FULL_OPENCV from our opencv lens, world-to-camera poses as quaternions (scipy's
Rotation, scalar last, reordered to COLMAP's w x y z), in a model frame that is a similarity
away from a Cartesian frame of the block (the local frame itself, or Earth-centred coordinates
by pyproj for a CRS): X_model = s R X_cartesian + t."""
import os
import struct

import numpy as np
from scipy.spatial.transform import Rotation

from engine.geometry.frames import enu_rotation
from engine.geometry.rotation import rotation_matrix

CV = np.diag([1.0, -1.0, -1.0])


def model_poses(photos, crs=None, similarity=(1.0, np.eye(3), np.zeros(3))):
    """(qvec (n, 4) w x y z, tvec (n, 3)) of the PHOTOS table's centres and attitudes (degrees,
    in the local level frame at each centre) in the model frame."""
    s, rot, t = similarity
    xyz = np.stack([photos["X"], photos["Y"], photos["Z"]], -1).astype(float)
    m = rotation_matrix(np.radians(np.stack([photos["omega"], photos["phi"], photos["kappa"]], -1)))
    if crs is not None:
        from pyproj import CRS, Transformer
        c = CRS.from_user_input(crs)
        lon, lat, _ = Transformer.from_crs(c, c.geodetic_crs, always_xy=True).transform(*xyz.T)
        xyz = np.array(Transformer.from_crs(c, "EPSG:4978", always_xy=True).transform(*xyz.T)).T
        m = m @ enu_rotation(np.radians(lon), np.radians(lat))     # Earth-centred -> image
    centre = s * xyz @ rot.T + t
    r = CV @ m @ rot.T                                             # model -> camera (x right, y down, +z ahead)
    tvec = -np.einsum("nij,nj->ni", r, centre)
    q = Rotation.from_matrix(r).as_quat()
    return np.concatenate([q[:, 3:], q[:, :3]], axis=1), tvec


def opencv_params(cameras, i):
    """FULL_OPENCV parameters (fx fy cx cy k1 k2 p1 p2 k3 k4 k5 k6) of camera row i (mm, opencv)."""
    c = {k: float(v[i]) for k, v in cameras.items() if k not in ("camera_id", "distortion_model")}
    ps, w, h = c["pixel_size_mm"], c["width_px"], c["height_px"]
    fy = c["focal_mm"] / ps
    fx = fy + c.get("b1", 0.0) / ps
    return [fx, fy, c["x0_mm"] / ps + 0.5 * w, 0.5 * h - c["y0_mm"] / ps, c["k1"], c["k2"], c["p1"], c["p2"],
            c["k3"], 0.0, 0.0, 0.0]


def write_model(folder, tables, kind="txt", crs=None, similarity=(1.0, np.eye(3), np.zeros(3)), skip_points=()):
    """cameras, images and points3D (.txt or .bin) in ``folder``: every measurement of a point not
    in ``skip_points`` becomes a 2D point with its 3D point (ids numbered from 1 in sorted order);
    returns {point id: POINT3D_ID}."""
    os.makedirs(folder, exist_ok=True)
    cams, ph, meas = tables["cameras"], tables["photos"], tables["measurements"]
    cam_no = {c: k + 1 for k, c in enumerate(cams["camera_id"])}
    ids = sorted(set(meas["point_id"]) - set(skip_points))
    point_no = {p: k + 1 for k, p in enumerate(ids)}
    qvec, tvec = model_poses(ph, crs, similarity)
    images = []
    for j, pid in enumerate(ph["photo_id"]):
        rows = np.flatnonzero((meas["photo_id"] == pid) & np.isin(meas["point_id"], ids))
        pts = [(float(meas["x"][r]), float(meas["y"][r]), point_no[meas["point_id"][r]]) for r in rows]
        images.append((j + 1, qvec[j], tvec[j], cam_no[ph["camera_id"][j]], str(pid), pts))
    tracks = {n: [] for n in point_no.values()}
    for iid, _, _, _, _, pts in images:
        for k, (_, _, n) in enumerate(pts):
            tracks[n].append((iid, k))
    if kind == "txt":
        with open(os.path.join(folder, "cameras.txt"), "w") as fh:
            fh.write("# Camera list with one line of data per camera:\n")
            for k, c in enumerate(cams["camera_id"]):
                fh.write(f"{cam_no[c]} FULL_OPENCV {int(cams['width_px'][k])} {int(cams['height_px'][k])} "
                         + " ".join(repr(v) for v in opencv_params(cams, k)) + "\n")
        with open(os.path.join(folder, "images.txt"), "w") as fh:
            fh.write("# Image list with two lines of data per image:\n")
            for iid, q, t, cid, name, pts in images:
                fh.write(f"{iid} " + " ".join(repr(float(v)) for v in (*q, *t)) + f" {cid} {name}\n")
                fh.write(" ".join(f"{x!r} {y!r} {n}" for x, y, n in pts) + " 1.0 2.0 -1\n")
        with open(os.path.join(folder, "points3D.txt"), "w") as fh:
            for n, tr in tracks.items():
                fh.write(f"{n} 0 0 0 128 128 128 0.5 " + " ".join(f"{i} {k}" for i, k in tr) + "\n")
        return point_no
    with open(os.path.join(folder, "cameras.bin"), "wb") as fh:
        fh.write(struct.pack("<Q", len(cams["camera_id"])))
        for k, c in enumerate(cams["camera_id"]):
            fh.write(struct.pack("<iiQQ", cam_no[c], 6, int(cams["width_px"][k]), int(cams["height_px"][k])))
            fh.write(struct.pack("<12d", *opencv_params(cams, k)))
    with open(os.path.join(folder, "images.bin"), "wb") as fh:
        fh.write(struct.pack("<Q", len(images)))
        for iid, q, t, cid, name, pts in images:
            fh.write(struct.pack("<i4d3di", iid, *q, *t, cid))
            fh.write(name.encode() + b"\x00")
            pts = pts + [(1.0, 2.0, -1)]
            fh.write(struct.pack("<Q", len(pts)))
            for x, y, n in pts:
                fh.write(struct.pack("<ddq", x, y, n))
    with open(os.path.join(folder, "points3D.bin"), "wb") as fh:
        fh.write(struct.pack("<Q", len(tracks)))
        for n, tr in tracks.items():
            fh.write(struct.pack("<Q3d3Bd", n, 0.0, 0.0, 0.0, 128, 128, 128, 0.5))
            fh.write(struct.pack("<Q", len(tr)))
            for i, k in tr:
                fh.write(struct.pack("<ii", i, k))
    return point_no
