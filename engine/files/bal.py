"""Bundle Adjustment in the Large problems (``problem-<cameras>-<points>-pre.txt``; Agarwal,
Snavely, Seitz, Szeliski 2010, the format of its data page and of Ceres' BAL reader) to the
block's CAMERAS, PHOTOS and MEASUREMENTS tables, and the problem's own point approximations.

Conventions converted here (the edge): a header ``cameras points observations``; per
observation ``camera point x y`` in pixels about the image centre with y up; per camera nine
numbers, the Rodrigues vector R and translation t of X_cam = R X + t (the camera looking along
-z, y up: the photogrammetric camera, so that R is our M and the centre is -R't), f, k1, k2 with
the projection p = -P.xy / P.z, x = f (1 + k1 |p|² + k2 |p|⁴) p; per point three numbers. That
is engine.geometry.distortion's ``opencv`` model (radial terms only) with c = f ps and the
principal point at the centre; each camera is a camera of its own (BAL's intrinsics are per
image). The pixel positions are written with our corner origin: col = x + w/2, row = h/2 - y,
with w = h the smallest even size that holds the camera's observations. BAL has no ground
frame and no control: its problems fix no datum.
"""
import os

import numpy as np

from ..errors import InputError
from ..geometry.rotation import angles_from_matrix, rodrigues
from ..problem.tables import Table

MAX_FILE = 4 * 1024 ** 3


def read_bal(path, pixel_size=0.001, image_sigma=1.0):
    """(tables {cameras, photos, measurements}, points (m, 3) in the problem's frame) of the BAL
    problem at ``path`` (module docstring)."""
    name = os.path.basename(path)
    if not os.path.isfile(path):
        raise InputError(name, "does not exist")
    if os.path.getsize(path) > MAX_FILE:
        raise InputError(name, f"is larger than {MAX_FILE // 1024 ** 3} GB: refused")
    with open(path, encoding="ascii", errors="replace") as fh:
        head = fh.readline().split()
        try:
            n_cam, n_pt, n_obs = (int(v) for v in head)
        except ValueError:
            raise InputError(name, "line 1: the counts 'cameras points observations' expected") from None
        size = os.path.getsize(path)
        if min(n_cam, n_pt, n_obs) < 1 or 4 * n_obs + 9 * n_cam + 3 * n_pt > size // 2:
            raise InputError(name, f"line 1: counts {n_cam} {n_pt} {n_obs} do not fit a file of {size} bytes")
        try:
            values = np.array(fh.read().split()[:4 * n_obs + 9 * n_cam + 3 * n_pt], dtype=float)
        except ValueError:
            raise InputError(name, "a value is not a number") from None
    if values.size < 4 * n_obs + 9 * n_cam + 3 * n_pt:
        raise InputError(name, f"{values.size} values after the counts, {4 * n_obs + 9 * n_cam + 3 * n_pt} announced")
    if not np.isfinite(values).all():
        raise InputError(name, "a value is not finite")
    obs = values[:4 * n_obs].reshape(-1, 4)
    cam = values[4 * n_obs:4 * n_obs + 9 * n_cam].reshape(-1, 9)
    points = values[4 * n_obs + 9 * n_cam:].reshape(-1, 3)
    c, p = obs[:, 0].astype(np.int64), obs[:, 1].astype(np.int64)
    bad = np.flatnonzero((c != obs[:, 0]) | (p != obs[:, 1]) | (c < 0) | (c >= n_cam) | (p < 0) | (p >= n_pt))
    if len(bad):
        raise InputError(name, f"observation {bad[0] + 1}: camera {obs[bad[0], 0]:g} or point {obs[bad[0], 1]:g} "
                         "is not one of the problem's")
    if np.any(cam[:, 6] <= 0):
        raise InputError(name, f"camera {int(np.flatnonzero(cam[:, 6] <= 0)[0])}: the focal length must be positive")
    m = rodrigues(cam[:, :3])
    centres = -np.einsum("nji,nj->ni", m, cam[:, 3:6])
    angles = np.degrees(angles_from_matrix(m))
    half = np.zeros(n_cam)
    np.maximum.at(half, c, np.abs(obs[:, 2:]).max(axis=1))
    w = 2.0 * np.ceil(half + 1.0)
    ids = np.array([f"c{k}" for k in range(n_cam)], dtype=object)
    cameras = Table("CAMERAS", {
        "camera_id": ids, "focal_mm": cam[:, 6] * pixel_size, "x0_mm": np.zeros(n_cam), "y0_mm": np.zeros(n_cam),
        "width_px": w, "height_px": w, "pixel_size_mm": np.full(n_cam, float(pixel_size)),
        "distortion_model": np.array(["opencv"] * n_cam, dtype=object), "k1": cam[:, 7], "k2": cam[:, 8]})
    photos = Table("PHOTOS", {"photo_id": ids, "camera_id": ids, "X": centres[:, 0], "Y": centres[:, 1],
                              "Z": centres[:, 2], "omega": angles[:, 0], "phi": angles[:, 1], "kappa": angles[:, 2]})
    meas = Table("MEASUREMENTS", {
        "photo_id": ids[c], "point_id": np.array([f"p{v}" for v in p], dtype=object),
        "x": obs[:, 2] + w[c] / 2, "y": w[c] / 2 - obs[:, 3], "sigma": np.full(n_obs, float(image_sigma))})
    return {"cameras": cameras, "photos": photos, "measurements": meas}, points
