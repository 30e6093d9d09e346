"""A small writer of OpenSfM / OpenDroneMap reconstructions from the block's tables (a simulated
block in a projected CRS), for tests of engine.files.opensfm: reconstruction.json (brown cameras
in normalized units, shots as axis-angle world-to-camera poses), tracks.csv in normalized image
coordinates, gcp_list.txt in pixels with the first pixel's centre at 0, and the reference
latitude, longitude and altitude of a topocentric frame (pyproj to Earth-centred coordinates, the
east-north-up rotation there), or, without it, a frame a similarity away."""
import json
import os

import numpy as np
from pyproj import CRS, Transformer
from scipy.spatial.transform import Rotation

from engine.geometry.frames import enu_rotation
from engine.geometry.rotation import rotation_matrix

CV = np.diag([1.0, -1.0, -1.0])


def _ecef(crs, xyz):
    return np.array(Transformer.from_crs(crs, "EPSG:4978", always_xy=True).transform(*np.asarray(xyz, float).T)).T


def write_reconstruction(folder, tables, crs, topocentric=True, similarity=(1.0, np.eye(3), np.zeros(3)),
                         gcp=True, gcp_names=True):
    """The files in ``folder``; returns {point id: track id} of the tie points (the control points
    go to gcp_list.txt only)."""
    os.makedirs(folder, exist_ok=True)
    cams, ph, meas, ctrl = tables["cameras"], tables["photos"], tables["measurements"], tables["control"]
    c = CRS.from_user_input(crs)
    xyz = np.stack([ph["X"], ph["Y"], ph["Z"]], -1).astype(float)
    lon0, lat0 = Transformer.from_crs(c, c.geodetic_crs, always_xy=True).transform(xyz[:, 0].mean(), xyz[:, 1].mean())
    ref = {"latitude": lat0, "longitude": lon0, "altitude": 0.0}
    origin = np.array(Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True).transform(lon0, lat0, 0.0))
    enu0 = enu_rotation(np.radians(lon0), np.radians(lat0))[0]
    lon, lat = Transformer.from_crs(c, c.geodetic_crs, always_xy=True).transform(xyz[:, 0], xyz[:, 1])
    m = rotation_matrix(np.radians(np.stack([ph["omega"], ph["phi"], ph["kappa"]], -1))) @ \
        enu_rotation(np.radians(lon), np.radians(lat))                 # Earth-centred -> image
    s, rot, t = similarity
    centre = s * ((_ecef(c, xyz) - origin) @ enu0.T) @ rot.T + t      # topocentric, then the similarity
    r = CV @ m @ enu0.T @ rot.T                                        # world -> camera (y down, +z ahead)
    rotvec = Rotation.from_matrix(r).as_rotvec()
    trans = -np.einsum("nij,nj->ni", r, centre)
    cameras = {}
    for k, cid in enumerate(cams["camera_id"]):
        w, h, ps = float(cams["width_px"][k]), float(cams["height_px"][k]), float(cams["pixel_size_mm"][k])
        size = max(w, h)
        cameras[str(cid)] = {"projection_type": "brown", "width": w, "height": h,
                             "focal_x": (cams["focal_mm"][k] + cams["b1"][k]) / ps / size,
                             "focal_y": cams["focal_mm"][k] / ps / size,
                             "c_x": cams["x0_mm"][k] / ps / size, "c_y": -cams["y0_mm"][k] / ps / size,
                             **{key: float(cams[key][k]) for key in ("k1", "k2", "k3", "p1", "p2")}}
    shots = {str(pid): {"rotation": rotvec[j].tolist(), "translation": trans[j].tolist(), "camera": str(ph["camera_id"][j])}
             for j, pid in enumerate(ph["photo_id"])}
    is_ctrl = np.isin(meas["point_id"], ctrl["point_id"])
    tie = sorted(set(meas["point_id"][~is_ctrl]))
    track = {p: str(100 + k) for k, p in enumerate(tie)}
    rec = {"cameras": cameras, "shots": shots, "points": {track[p]: {"coordinates": [0.0, 0.0, 0.0]} for p in tie}}
    if topocentric:
        rec["reference_lla"] = ref
    with open(os.path.join(folder, "reconstruction.json"), "w") as fh:
        json.dump([rec], fh)
    size_of = {str(cid): (float(cams["width_px"][k]), float(cams["height_px"][k])) for k, cid in enumerate(cams["camera_id"])}
    cam_of = dict(zip(map(str, ph["photo_id"]), map(str, ph["camera_id"])))
    with open(os.path.join(folder, "tracks.csv"), "w") as fh:
        fh.write("OPENSFM_TRACKS_VERSION_v2\n")
        for k in np.flatnonzero(~is_ctrl):
            w, h = size_of[cam_of[str(meas["photo_id"][k])]]
            xn, yn = (meas["x"][k] - w / 2) / max(w, h), (meas["y"][k] - h / 2) / max(w, h)
            fh.write(f"{meas['photo_id'][k]}\t{track[meas['point_id'][k]]}\t{k}\t{xn!r}\t{yn!r}\t0.004\t128\t128\t128\t-1\t-1\n")
    if gcp:
        index = {p: i for i, p in enumerate(ctrl["point_id"])}
        with open(os.path.join(folder, "gcp_list.txt"), "w") as fh:
            fh.write(f"{crs}\n")
            for k in np.flatnonzero(is_ctrl):
                i = index[meas["point_id"][k]]
                if ctrl["kind"][i] != "full":       # a GCP list holds control only
                    continue
                name = f" {meas['point_id'][k]}" if gcp_names else ""
                fh.write(f"{ctrl['X'][i]!r} {ctrl['Y'][i]!r} {ctrl['Z'][i]!r} {meas['x'][k] - 0.5!r} "
                         f"{meas['y'][k] - 0.5!r} {meas['photo_id'][k]}{name}\n")
    return track
