"""Readers for the published reference blocks under ../shared/reference-data (read in place)."""
import os
from pathlib import Path

import numpy as np

from engine.problem.tables import Table

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
REF = os.environ.get("SEQADJUST_REFERENCE_DATA",
                     os.path.join(os.path.dirname(REPO), "shared", "reference-data"))


def ref_path(*parts):
    return os.path.join(REF, *parts)


def helmert_approximation(image_xy, ground_xyz, focal):
    """Approximate exterior orientation of a near-vertical photo from control: a 2D similarity
    image -> ground (X = a x - b y + tx, Y = b x + a y + ty) gives the nadir point, kappa =
    atan2(b, a) and the scale; the height is mean Z + focal * scale. Returns centre, angles (rad)."""
    x, y = image_xy[:, 0], image_xy[:, 1]
    n = len(x)
    A = np.zeros((2 * n, 4))
    A[0::2] = np.stack([x, -y, np.ones(n), np.zeros(n)], -1)
    A[1::2] = np.stack([y, x, np.zeros(n), np.ones(n)], -1)
    l = ground_xyz[:, :2].ravel()
    a, b, tx, ty = np.linalg.lstsq(A, l, rcond=None)[0]
    scale = np.hypot(a, b)
    return (np.array([tx, ty, ground_xyz[:, 2].mean() + focal * scale]),
            np.array([0.0, 0.0, np.arctan2(b, a)]))


def _yaml_block(path):
    """The few YAML constructs of pyBundleBlock's files, read without a YAML dependency."""
    gcp, images, section, photo = {}, {}, None, None
    focal = None
    for raw in open(path, encoding="utf-8"):
        line = raw.split("#")[0].rstrip()
        if not line.strip():
            continue
        indent = len(line) - len(line.lstrip())
        key, _, val = line.strip().partition(":")
        if indent == 0:
            section = key.strip()
            continue
        if section == "Project" and key.strip() == "FocLen":
            focal = float(val)
        elif section == "GCP":
            gcp[key.strip()] = [float(v) for v in val.strip(" []").split(",")]
        elif section == "Image":
            if not val.strip():
                photo = key.strip()
                images[photo] = {}
            else:
                images[photo][key.strip()] = [float(v) for v in val.strip(" []").split(",")]
    return focal, gcp, images


def rc30_tables():
    """The two-photo RC-30 block (GCPs fixed, photo coordinates in mm, equal weights)."""
    focal, gcp, images = _yaml_block(ref_path("pybundleblock-rc30-two-photo",
                                              "Block_62_63_6TP_TLE2020.yml"))
    photo_ids, centres, angles = [], [], []
    m_photo, m_point, mx, my = [], [], [], []
    for pid, meas in images.items():
        ids = list(meas)
        xy = np.array([meas[i] for i in ids])
        ctrl = [i for i in ids if i in gcp]
        c, a = helmert_approximation(np.array([meas[i] for i in ctrl]) / 1000.0,
                                     np.array([gcp[i] for i in ctrl]), focal / 1000.0)
        photo_ids.append(pid)
        centres.append(c)
        angles.append(a)
        m_photo += [pid] * len(ids)
        m_point += ids
        mx += list(xy[:, 0])
        my += list(xy[:, 1])
    centres, angles = np.array(centres), np.degrees(np.array(angles))
    gids = list(gcp)
    g = np.array([gcp[i] for i in gids])
    return {
        "cameras": Table("CAMERAS", {"camera_id": np.array(["RC30"]), "focal_mm": np.array([focal])}),
        "photos": Table("PHOTOS", {"photo_id": np.array(photo_ids), "camera_id": np.array(["RC30"] * 2),
                                   "X": centres[:, 0], "Y": centres[:, 1], "Z": centres[:, 2],
                                   "omega": angles[:, 0], "phi": angles[:, 1], "kappa": angles[:, 2]}),
        "measurements": Table("MEASUREMENTS", {"photo_id": np.array(m_photo), "point_id": np.array(m_point),
                                               "x": np.array(mx), "y": np.array(my)}),
        "control": Table("CONTROL", {"point_id": np.array(gids), "kind": np.array(["full"] * len(gids)),
                                     "X": g[:, 0], "Y": g[:, 1], "Z": g[:, 2],
                                     "sigma_xy": np.zeros(len(gids)), "sigma_z": np.zeros(len(gids))}),
    }


SXB = ("dbat", "data", "script", "sxb")
SXB_CAMERA = dict(width_px=8858, height_px=12996, pixel_size_mm=0.006, focal_mm=123.9392,
                  pp_mm=(26.5770, 38.8110))
SXB_CHECK = ("351", "410")


def _csv_rows(path):
    rows = []
    for raw in open(path, encoding="utf-8"):
        if raw.startswith("#") or not raw.strip():
            continue
        rows.append([v.strip() for v in raw.split(",")])
    return rows


def sxb_tables(pixel_origin=0.0):
    """The SXB aerial block of DBAT's sxb.xml: 14 weighted control points, 351 and 410 as check
    points, mark points sigma 0.5 px and smart points 1.0 px. DBAT gives the principal point in
    mm from the top-left image corner with y down; our camera table takes it about the image
    centre with y up. ``pixel_origin`` is added to the pixel coordinates (0.5 when a
    convention puts pixel centres at integers)."""
    cam = SXB_CAMERA
    w, h, ps = cam["width_px"], cam["height_px"], cam["pixel_size_mm"]
    x0 = cam["pp_mm"][0] - 0.5 * w * ps
    y0 = 0.5 * h * ps - cam["pp_mm"][1]
    ctrl = _csv_rows(ref_path(*SXB, "reference", "sxb-control.txt"))
    ids = np.array([r[0] for r in ctrl])
    xyz = np.array([[float(v) for v in r[2:5]] for r in ctrl])
    sig = np.array([[float(v) for v in r[5:8]] for r in ctrl])
    kind = np.array(["check" if i in SXB_CHECK else "full" for i in ids])
    meas = []
    for name, sxy in (("markpts.txt", 0.5), ("smartpts.txt", 1.0)):
        for r in _csv_rows(ref_path(*SXB, "measurements", name)):
            meas.append((r[1], r[0], float(r[2]) + pixel_origin, float(r[3]) + pixel_origin, sxy))
    photo = np.array([m[0] for m in meas])
    point = np.array([m[1] for m in meas])
    px = np.array([[m[2], m[3]] for m in meas])
    sig_px = np.array([m[4] for m in meas])
    photo_ids = sorted(set(photo), key=int)
    centres, angles = [], []
    ctrl_index = {i: k for k, i in enumerate(ids)}
    for pid in photo_ids:
        sel = [k for k in range(len(meas)) if photo[k] == pid and point[k] in ctrl_index
               and kind[ctrl_index[point[k]]] == "full"]
        xy_mm = np.stack([(px[sel, 0] - 0.5 * w) * ps - x0, (0.5 * h - px[sel, 1]) * ps - y0], -1)
        c, a = helmert_approximation(xy_mm / 1000.0, xyz[[ctrl_index[point[k]] for k in sel]],
                                     cam["focal_mm"] / 1000.0)
        centres.append(c)
        angles.append(a)
    centres, angles = np.array(centres), np.degrees(np.array(angles))
    n = len(photo_ids)
    return {
        "cameras": Table("CAMERAS", {"camera_id": np.array(["SXB"]), "focal_mm": np.array([cam["focal_mm"]]),
                                     "x0_mm": np.array([x0]), "y0_mm": np.array([y0]),
                                     "width_px": np.array([w]), "height_px": np.array([h]),
                                     "pixel_size_mm": np.array([ps])}),
        "photos": Table("PHOTOS", {"photo_id": np.array(photo_ids), "camera_id": np.array(["SXB"] * n),
                                   "X": centres[:, 0], "Y": centres[:, 1], "Z": centres[:, 2],
                                   "omega": angles[:, 0], "phi": angles[:, 1], "kappa": angles[:, 2]}),
        "measurements": Table("MEASUREMENTS", {"photo_id": photo, "point_id": point, "x": px[:, 0],
                                               "y": px[:, 1], "sigma": sig_px}),
        "control": Table("CONTROL", {"point_id": ids, "kind": kind, "X": xyz[:, 0], "Y": xyz[:, 1],
                                     "Z": xyz[:, 2], "sigma_xy": sig[:, 0], "sigma_z": sig[:, 2]}),
    }


def _decimals(text):
    text = text.strip().rstrip("%")
    return len(text.split(".")[1]) if "." in text else 0


class Printed(float):
    """A number as printed in a report, carrying its printed precision (half a last digit)."""

    def __new__(cls, text):
        obj = super().__new__(cls, float(text))
        obj.tolerance = 0.5 * 10.0 ** (-_decimals(text))
        return obj


def assert_printed(actual, printed, what):
    """``actual`` equals the published ``printed`` (a :class:`Printed`) to half its last digit."""
    assert abs(actual - printed) <= printed.tolerance * 1.0001 + 1e-15, \
        f"{what}: {actual!r} vs published {float(printed)!r} (to {printed.tolerance:g})"


def assert_photos_printed(published, keys, centres, angles, sd, angle_digits=None):
    """Photos against a DBAT report's (``published`` from :func:`dbat_report`, ``keys`` its photo
    numbers in our order): centres (input CRS) within one unit of their last printed digit (DBAT
    stops at a relative change of 1e-6), their sigmas and the angles' sigmas to the printed
    digits; angles (deg; -180 and 180 are one angle) to the printed digits, or within
    ``angle_digits`` units of the last one."""
    for j, key in enumerate(keys):
        r = published[key]
        for k, name in enumerate(("Xc", "Yc", "Zc")):
            assert abs(centres[j, k] - r[name]) <= 2 * r[name].tolerance, f"photo {key} {name}"
            assert_printed(sd[j, k], r[name + "_sd"], f"photo {key} sigma {name}")
        for k, name in enumerate(("Omega", "Phi", "Kappa")):
            turn = (angles[j, k] - r[name] + 180.0) % 360.0 - 180.0
            if angle_digits is None:
                assert_printed(r[name] + turn, r[name], f"photo {key} {name}")
            else:
                assert abs(turn) <= 2 * angle_digits * r[name].tolerance, f"photo {key} {name}"
            assert_printed(np.degrees(sd[j, 3 + k]), r[name + "_sd"], f"photo {key} sigma {name}")


def dbat_report(path):
    """sigma0, per-photo EO (values and deviations) and the posterior control and check points
    of a DBAT result file (by DBAT's point number; "label": the points' labels where printed)."""
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    out = {"photos": {}, "ctrl": {}, "check": {}, "label": {}}
    photo = param = None
    section = None
    for i, line in enumerate(lines):
        s = line.strip()
        if s.startswith("Sigma0:"):
            out["sigma0"] = Printed(s.split(":")[1])
        elif s.startswith("Sigma0 (pixels):"):
            out["sigma0_px"] = Printed(s.split(":")[1])
        elif s.startswith("Redundancy"):
            out["dof"] = int(s.split()[-1])
        elif s.startswith("Photo ") and ":" in s and s.split()[1].rstrip(":").isdigit():
            photo = s.split()[1].rstrip(":")
            out["photos"][photo] = {}
        elif photo and s.rstrip(":") in ("Omega", "Phi", "Kappa", "Xc", "Yc", "Zc"):
            param = s.rstrip(":")
        elif photo and param and s.startswith("Value:"):
            out["photos"][photo][param] = Printed(s.split()[1])
        elif photo and param and s.startswith("Deviation:"):
            out["photos"][photo][param + "_sd"] = Printed(s.split()[1])
        elif s.startswith("Quality"):
            photo = param = None
        elif s.startswith("Ctrl measurements") or s.startswith("Control measurements"):
            section = "ctrl"
        elif s.startswith("Check measurements"):
            section = "check"
        elif s.startswith("Posterior"):
            sub = "post"
        elif s.startswith("Prior") or s.startswith("Diff"):
            sub = None
        elif section and s and s[0].isdigit() and "," in s and locals().get("sub") == "post":
            f = [v.strip() for v in s.split(",")]
            out[section][f[0]] = [Printed(v) for v in f[1:7]]
            if len(f) >= 9:                  # "..., rays, label" (DBAT's own numbering in f[0])
                out["label"][f[0]] = f[-1]
    return out


def rc30_published():
    """Adjusted EO, sigmas and tie points printed in pyBundleBlock's README (version c8a41f1)."""
    import re
    text = Path(ref_path("pybundleblock-rc30-two-photo", "README-c8a41f1.md")).read_text(encoding="utf-8")
    out = {}
    for name, value, unit, prec in re.findall(
            r"<tr><td>(\S+)\s*</td><td>(-?[\d.]+) (m|deg)\.?\s*</td><td>\+/-([\d.]+)", text):
        out[name] = (Printed(value), Printed(prec))
    return out


PRAGUE_CAM = ("dbat", "data", "prague2016", "cam")
CAMCAL = ("dbat", "data", "dbat")


def pm_export(path):
    """DBAT's PhotoModeler export (DBAT code/file/loadpm.m): the default camera (focal, principal
    point from the top-left corner with y down, format in mm, K1 K2 K3 P1 P2), the image size
    in pixels, per image its name and exterior orientation (X Y Z kappa phi omega, degrees),
    the object points and the marked points (image, point, column, row in pixels, sigmas)."""
    lines = [ln.split() for ln in Path(path).read_text(encoding="utf-8").splitlines()]
    head = lines[1]
    out = {"image_size": (int(head[2]), int(head[3])),
           "camera": [float(v) for v in lines[3]], "images": [], "points": {}, "marks": []}
    i = 5
    while i < len(lines) and len(lines[i]) == 2 and not lines[i][1].replace(".", "").isdigit():
        eo = [float(v) for v in lines[i + 1][1:]]
        out["images"].append((Path(lines[i][1]).name, eo))
        i += 6                  # name, EO, its sigmas, blank, camera, camera sigmas
    for tokens in lines[i:]:
        if len(tokens) == 7:
            out["points"][tokens[0]] = [float(v) for v in tokens[1:4]]
        elif len(tokens) == 6:
            out["marks"].append((int(tokens[0]), tokens[1], float(tokens[2]), float(tokens[3]),
                                 float(tokens[4])))
    return out


def camcal_tables(export, control, shift=(0.5, 0.5, 0.0), calibrate=None, fixed_control=False):
    """A PhotoModeler calibration-sheet project of DBAT as our tables. DBAT's camera model
    (code/bundle/cameramodel/res_euler_brown_3.m): pixels times the pixel height (square
    pixels; the aspect parameter takes up any difference), y reversed, principal point from the
    top-left corner: so the image coordinates here are mm from that corner, y up, and
    x0 = px, y0 = -py. Approximate orientations: PhotoModeler's own, in its frame shifted by
    ``shift`` onto the control (the unit square). ``calibrate``: the CAMERAS calibrate field."""
    pm = pm_export(export)
    w, h = pm["image_size"]
    f, px, py, fw, fh, k1, k2, k3, p1, p2 = pm["camera"]
    ps = fh / h
    cam = {"camera_id": np.array(["C4040Z"]), "focal_mm": np.array([f]), "x0_mm": np.array([px]),
           "y0_mm": np.array([-py]), "distortion_model": np.array(["brown"])}
    for name, v in zip(("k1", "k2", "k3", "p1", "p2"), (k1, k2, k3, p1, p2)):
        cam[name] = np.array([v])
    if calibrate:
        cam["calibrate"] = np.array([calibrate])
    names = [n for n, _ in pm["images"]]
    eo = np.array([e for _, e in pm["images"]])
    photo, point, xy, sig = [], [], [], []
    for img, pid, col, row, s in pm["marks"]:
        photo.append(names[img])
        point.append(pid)
        xy.append((col * ps, -row * ps))
        sig.append(s * ps)                # DBAT: the marks' sigmas are in pixels
    xy = np.array(xy)
    ctrl = _csv_rows(ref_path(*control))
    ids = np.array([r[0] for r in ctrl])
    xyz = np.array([[float(v) for v in r[2:5]] for r in ctrl])
    sigma = (np.zeros(len(ids)) if fixed_control or len(ctrl[0]) < 8
             else np.array([float(r[5]) for r in ctrl]))
    n = len(names)
    return {
        "cameras": Table("CAMERAS", cam),
        "photos": Table("PHOTOS", {"photo_id": np.array(names), "camera_id": np.array(["C4040Z"] * n),
                                   "X": eo[:, 0] + shift[0], "Y": eo[:, 1] + shift[1], "Z": eo[:, 2] + shift[2],
                                   "omega": eo[:, 5], "phi": eo[:, 4], "kappa": eo[:, 3]}),
        "measurements": Table("MEASUREMENTS", {"photo_id": np.array(photo), "point_id": np.array(point),
                                               "x": xy[:, 0], "y": xy[:, 1], "sigma": np.array(sig)}),
        "control": Table("CONTROL", {"point_id": ids, "kind": np.array(["full"] * len(ids)),
                                     "X": xyz[:, 0], "Y": xyz[:, 1], "Z": xyz[:, 2],
                                     "sigma_xy": sigma, "sigma_z": sigma}),
    }
