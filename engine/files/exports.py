"""Adjusted orientations and cameras written for other tools: an omega-phi-kappa CSV as
photogrammetric workstations read it, Metashape's reference CSV and its cameras XML, COLMAP's
text model. The inverse conversions of the importers (engine.files.metashape, colmap), so that
each export reads back through its importer to what was written (tested).

Angles. The engine's omega, phi, kappa refer to the local level frame (true east, north, up) at
each centre. Workstations, Metashape's reference and most CSV consumers take them in the map
grid: the level frame turned about the vertical by the meridian convergence gamma (grid north
at gamma clockwise from true north, engine.geometry.frames), M_grid = M_level G' with
G = [[cos g, -sin g, 0], [sin g, cos g, 0], [0, 0, 1]]. ``grid_angles`` converts; the CSV
exports say in their header which one they hold.

Cameras. Metashape and COLMAP model their lenses forward (the ``opencv`` model); a camera with
the ``brown`` correction model (or Ebner's, Grün's parameters or the aspect) has no exact
counterpart there and is refused by name rather than approximated.
"""
import xml.etree.ElementTree as ET

import numpy as np

from ..errors import InputError
from ..geometry.rotation import CV_TO_PHOTO, angles_from_matrix, matrix_quaternions, rotation_matrix

FORWARD_ONLY = ("k1", "k2", "k3", "p1", "p2", "b1", "b2")


def grid_angles(frame, xyz, angles_deg):
    """omega, phi, kappa (n, 3; degrees) in the map grid of ``frame`` from the local level ones
    at centres ``xyz`` (the frame's input coordinates): module docstring."""
    local = frame.to_frame(np.asarray(xyz, dtype=float))
    g = frame.grid_convergence(local)
    c, s = np.cos(g), np.sin(g)
    turn = np.zeros((len(g), 3, 3))
    turn[:, 0, 0], turn[:, 0, 1], turn[:, 1, 0], turn[:, 1, 1], turn[:, 2, 2] = c, -s, s, c, 1.0
    m = rotation_matrix(np.radians(np.asarray(angles_deg, dtype=float))) @ np.swapaxes(turn, 1, 2)
    return np.degrees(angles_from_matrix(m))


def _csv_number(v):
    return "" if v is None or not np.isfinite(v) else repr(float(v))


def opk_csv(ids, xyz, angles, sd=None, crs_name="", grid=True):
    """photo_id, X, Y, Z, omega, phi, kappa (degrees) [and their sigmas] as CSV text, with a
    comment line naming the CRS and the frame of the angles."""
    frame = "map grid (grid north)" if grid else "local level frame (true north)"
    lines = [f"# SeqAdjust adjusted orientations; CRS {crs_name or 'local'}; omega phi kappa in degrees "
             f"(Wolf's M = R_kappa R_phi R_omega, object to image) in the {frame}",
             "photo_id,X,Y,Z,omega,phi,kappa" + (",sX,sY,sZ,s_omega,s_phi,s_kappa" if sd is not None else "")]
    for k, pid in enumerate(ids):
        row = [str(pid)] + [_csv_number(v) for v in (*xyz[k], *angles[k])]
        if sd is not None:
            row += [_csv_number(v) for v in sd[k]]
        lines.append(",".join(row))
    return "\n".join(lines) + "\n"


def metashape_reference_csv(ids, xyz, angles, sd=None, crs_name=""):
    """Metashape's camera reference CSV (File > Import Reference: columns label, X, Y, Z, omega,
    phi, kappa, X, Y, Z accuracy, with rotation angles omega-phi-kappa), angles in the map grid."""
    lines = [f"# SeqAdjust adjusted cameras; CRS {crs_name or 'local'}; rotation: omega phi kappa (degrees, map grid)",
             "#Label,X,Y,Z,Omega,Phi,Kappa,X_accuracy,Y_accuracy,Z_accuracy"]
    for k, pid in enumerate(ids):
        acc = sd[k][:3] if sd is not None else (None, None, None)
        lines.append(",".join([str(pid)] + [_csv_number(v) for v in (*xyz[k], *angles[k], *acc)]))
    return "\n".join(lines) + "\n"


def _forward_camera(cams, i, where):
    """(fx, fy, cx, cy in pixels from the corner, k1 k2 k3 p1 p2 in OpenCV's order, b2 px)."""
    model = str(cams.get("distortion_model", [""] * (i + 1))[i] or "").strip().lower()
    lens = {k: float(cams[k][i]) if k in cams and np.isfinite(cams[k][i]) else 0.0 for k in FORWARD_ONLY}
    others = [k for k in cams if k not in FORWARD_ONLY and (k == "as" or k[:1] in "eg" and k[1:].isdigit())
              and np.isfinite(cams[k][i]) and cams[k][i] != 0.0]
    if model not in ("", "opencv") and any(lens[k] for k in FORWARD_ONLY):
        raise InputError(where, f"camera {cams['camera_id'][i]!r} has the {model} correction model: Metashape and "
                         "COLMAP take the forward (opencv) model only; calibrate it with distortion_model opencv")
    if others:
        raise InputError(where, f"camera {cams['camera_id'][i]!r} uses {', '.join(others)}, which the forward model "
                         "of Metashape and COLMAP does not have")
    ps, w, h = float(cams["pixel_size_mm"][i]), float(cams["width_px"][i]), float(cams["height_px"][i])
    f = float(cams["focal_mm"][i])
    x0 = float(cams["x0_mm"][i]) if "x0_mm" in cams and np.isfinite(cams["x0_mm"][i]) else 0.0
    y0 = float(cams["y0_mm"][i]) if "y0_mm" in cams and np.isfinite(cams["y0_mm"][i]) else 0.0
    return dict(fx=(f + lens["b1"]) / ps, fy=f / ps, cx=x0 / ps + w / 2, cy=h / 2 - y0 / ps, w=w, h=h,
                k1=lens["k1"], k2=lens["k2"], k3=lens["k3"], p1=lens["p1"], p2=lens["p2"], b2=lens["b2"] / ps)


def _axes(frame, xyz, angles_deg):
    """Earth-centred (or local) positions and the CV camera axes there (columns: x right, y down,
    z ahead) of centres and level-frame attitudes."""
    local = frame.to_frame(np.asarray(xyz, dtype=float))
    m_level = rotation_matrix(np.radians(np.asarray(angles_deg, dtype=float)))
    m_block = m_level @ frame.level_rotations(local)                      # block frame -> image
    return local, np.swapaxes(m_block, 1, 2) @ CV_TO_PHOTO


def metashape_cameras_xml(cams, photo_ids, photo_cams, frame, xyz, angles_deg, crs_wkt=None):
    """Metashape's cameras XML (File > Import > Import Cameras, Agisoft XML): one sensor per camera
    with its adjusted calibration, one camera per photo with its camera-to-chunk transform; the
    chunk frame is Earth-centred for a CRS (chunk transform identity, the CRS as reference), the
    local frame otherwise."""
    doc = ET.Element("document", version="1.5.0")                    # Agisoft XML: document/chunk
    chunk = ET.SubElement(doc, "chunk", label="SeqAdjust", enabled="1")
    sensors = ET.SubElement(chunk, "sensors")
    index = {}
    for i, cid in enumerate(cams["camera_id"]):
        index[str(cid)] = str(i)
        c = _forward_camera(cams, i, "CAMERAS")
        ps = float(cams["pixel_size_mm"][i])
        s = ET.SubElement(sensors, "sensor", id=str(i), label=str(cid), type="frame")
        ET.SubElement(s, "resolution", width=str(int(c["w"])), height=str(int(c["h"])))
        for name in ("pixel_width", "pixel_height"):
            ET.SubElement(s, "property", name=name, value=repr(ps))
        ET.SubElement(s, "property", name="focal_length", value=repr(c["fy"] * ps))
        cal = ET.SubElement(s, "calibration", type="frame", **{"class": "adjusted"})
        ET.SubElement(cal, "resolution", width=str(int(c["w"])), height=str(int(c["h"])))
        for key, value in (("f", c["fy"]), ("cx", c["cx"] - c["w"] / 2), ("cy", c["cy"] - c["h"] / 2),
                           ("b1", c["fx"] - c["fy"]), ("b2", c["b2"]), ("k1", c["k1"]), ("k2", c["k2"]),
                           ("k3", c["k3"]), ("p1", c["p2"]), ("p2", c["p1"])):   # Metashape's P1 is OpenCV's p2
            ET.SubElement(cal, key).text = repr(float(value))
    cameras = ET.SubElement(chunk, "cameras")
    local, axes = _axes(frame, xyz, angles_deg)
    rot, origin = frame.cartesian()          # Earth-centred for a CRS, the input system for a local frame
    pos, axes_out = local @ rot.T + origin, rot @ axes
    for j, pid in enumerate(photo_ids):
        if str(photo_cams[j]) not in index:
            raise InputError("PHOTOS", f"photo {pid!r} names camera {photo_cams[j]!r}, which CAMERAS does not have")
        mat = np.eye(4)
        mat[:3, :3], mat[:3, 3] = axes_out[j], pos[j]
        cam = ET.SubElement(cameras, "camera", id=str(j), label=str(pid), sensor_id=index[str(photo_cams[j])],
                            enabled="1")
        ET.SubElement(cam, "transform").text = " ".join(repr(float(v)) for v in mat.ravel())
    if crs_wkt:
        ET.SubElement(chunk, "reference").text = crs_wkt
    return ET.tostring(doc, encoding="UTF-8", xml_declaration=True)


def colmap_text(cams, photo_ids, photo_cams, frame, xyz, angles_deg, origin_note=""):
    """(cameras.txt, images.txt, points3D.txt) of the adjusted photos in the block frame (the local
    level frame at the block's centre for a CRS, stated in a comment; the local frame itself
    otherwise), with no 2D points: the known poses COLMAP's point_triangulator starts from."""
    index, cam_lines = {}, ["# Camera list with one line of data per camera:",
                            "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]"]
    for i, cid in enumerate(cams["camera_id"]):
        c = _forward_camera(cams, i, "CAMERAS")
        if c["b2"] != 0.0:
            raise InputError("CAMERAS", f"camera {cid!r} has the skew b2, which COLMAP's models do not have")
        index[str(cid)] = i + 1
        if c["k3"]:
            params = ("FULL_OPENCV", (c["fx"], c["fy"], c["cx"], c["cy"], c["k1"], c["k2"], c["p1"], c["p2"], c["k3"], 0, 0, 0))
        elif any(c[k] for k in ("k1", "k2", "p1", "p2")):
            params = ("OPENCV", (c["fx"], c["fy"], c["cx"], c["cy"], c["k1"], c["k2"], c["p1"], c["p2"]))
        else:
            params = ("PINHOLE", (c["fx"], c["fy"], c["cx"], c["cy"]))
        cam_lines.append(f"{i + 1} {params[0]} {int(c['w'])} {int(c['h'])} " + " ".join(repr(float(v)) for v in params[1]))
    local, axes = _axes(frame, xyz, angles_deg)
    r = np.swapaxes(axes, 1, 2)                                      # world -> camera
    t = -np.einsum("nij,nj->ni", r, local)
    q = matrix_quaternions(r)
    img = ["# Image list with two lines of data per image:",
           "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME", "#   POINTS2D[] as (X, Y, POINT3D_ID)"]
    if origin_note:
        img.append(f"# {origin_note}")
    for j, pid in enumerate(photo_ids):
        if str(photo_cams[j]) not in index:
            raise InputError("PHOTOS", f"photo {pid!r} names camera {photo_cams[j]!r}, which CAMERAS does not have")
        img.append(f"{j + 1} " + " ".join(repr(float(v)) for v in (*q[j], *t[j])) + f" {index[str(photo_cams[j])]} {pid}")
        img.append("")
    points = "# 3D point list with one line of data per point:\n#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[]\n"
    return "\n".join(cam_lines) + "\n", "\n".join(img) + "\n", points
