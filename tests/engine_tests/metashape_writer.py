"""A small writer of Metashape projects (.psz, .psx) from the block's tables, for round-trip
tests of engine.files.metashape: it writes what Metashape's own files hold (doc.xml with
sensors, cameras, markers, the chunk transform and CRS; PLY tie point projections and
points), so that reading it back must give the tables it was written from. Independent of
the reader: its own inverse conversions, from Metashape's model as documented (the reader's
module docstring states the same model from the other side)."""
import os
import zipfile
import xml.etree.ElementTree as ET

import numpy as np

from engine.geometry.frames import enu_rotation
from engine.geometry.rotation import rotation_matrix

def _ply(columns, types):
    """Binary little-endian PLY bytes of a vertex element (columns: {name: array})."""
    names = list(columns)
    n = len(columns[names[0]])
    head = ["ply", "format binary_little_endian 1.0", f"element vertex {n}"]
    head += [f"property {types[k]} {k}" for k in names] + ["end_header"]
    codes = {"float": "f4", "int": "i4", "uint": "u4", "uchar": "u1"}
    rec = np.zeros(n, dtype=[(k, "<" + codes[types[k]]) for k in names])
    for k in names:
        rec[k] = columns[k]
    return ("\n".join(head) + "\n").encode("ascii") + rec.tobytes()


def _text(values):
    return " ".join(repr(float(v)) for v in np.ravel(values))


def project_files(tables, crs=None, chunk_transform=(1.0, np.eye(3), np.zeros(3)), extra=None):
    """{member name: bytes} of a one-chunk project in .psz form ("doc.xml" first) from the
    tables (CAMERAS in mm with the opencv model and width/height/pixel size, PHOTOS in degrees,
    MEASUREMENTS in pixels, CONTROL); the chunk transform (s, R, t) maps chunk coordinates to
    the reference frame: the CRS's Earth-centred coordinates when ``crs`` is given. ``extra``:
    {"unpinned": [(photo, point)], "disabled": [photo], "filtered": [point], "initial": {...},
    "gnss_off": [photo]}
    to write what the reader must leave out or choose."""
    extra = extra or {}
    cams, ph, meas, ctrl = tables["cameras"], tables["photos"], tables["measurements"], tables["control"]
    s, rot, t = chunk_transform
    doc = ET.Element("document", version="1.2.0")
    chunks = ET.SubElement(doc, "chunks", next_id="1", active_id="0")
    chunk = ET.SubElement(chunks, "chunk", id="0", label="Chunk 1", enabled="true")
    sensors = ET.SubElement(chunk, "sensors")
    sensor_of = {}
    for i, cid in enumerate(cams["camera_id"]):
        sensor_of[cid] = str(i)
        w, h, ps = cams["width_px"][i], cams["height_px"][i], cams["pixel_size_mm"][i]
        se = ET.SubElement(sensors, "sensor", id=str(i), label=str(cid), type="frame")
        ET.SubElement(se, "resolution", width=str(int(w)), height=str(int(h)))
        ET.SubElement(se, "property", name="pixel_width", value=repr(float(ps)))
        ET.SubElement(se, "property", name="pixel_height", value=repr(float(ps)))
        for cls, vals in (("initial", extra.get("initial", {})), ("adjusted", {})):
            get = lambda k: vals.get(k, cams[k][i])  # noqa: E731
            cal = ET.SubElement(se, "calibration", type="frame", **{"class": cls})
            ET.SubElement(cal, "resolution", width=str(int(w)), height=str(int(h)))
            # Metashape's model: f, cx, cy, b1, b2 in pixels; its P1 is our p2, its P2 our p1
            for key, value in (("f", get("focal_mm") / ps), ("cx", get("x0_mm") / ps), ("cy", -get("y0_mm") / ps),
                               ("b1", get("b1") / ps), ("b2", get("b2") / ps), ("k1", get("k1")),
                               ("k2", get("k2")), ("k3", get("k3")), ("p1", get("p2")), ("p2", get("p1"))):
                ET.SubElement(cal, key).text = repr(float(value))
    cameras = ET.SubElement(chunk, "cameras")
    xyz = np.stack([ph["X"], ph["Y"], ph["Z"]], -1).astype(float)
    m = rotation_matrix(np.radians(np.stack([ph["omega"], ph["phi"], ph["kappa"]], -1)))
    axes = np.swapaxes(m, 1, 2) @ np.diag([1.0, -1.0, -1.0])        # CV camera axes in the level frame
    if crs is not None:
        from pyproj import CRS, Transformer
        c = CRS.from_user_input(crs)         # on WGS 84: Earth-centred is EPSG:4978
        lon, lat, _ = Transformer.from_crs(c, c.geodetic_crs, always_xy=True).transform(*xyz.T)
        xyz = np.array(Transformer.from_crs(c, "EPSG:4978", always_xy=True).transform(*xyz.T)).T
        axes = np.swapaxes(enu_rotation(np.radians(lon), np.radians(lat)), 1, 2) @ axes
        ET.SubElement(chunk, "reference").text = c.to_wkt()
    centre_chunk = (xyz - t) @ rot / s
    axes_chunk = rot.T @ axes
    for j, pid in enumerate(ph["photo_id"]):
        mat = np.eye(4)
        mat[:3, :3], mat[:3, 3] = axes_chunk[j], centre_chunk[j]
        ce = ET.SubElement(cameras, "camera", id=str(j), label=str(pid), sensor_id=sensor_of[ph["camera_id"][j]],
                           enabled="false" if pid in extra.get("disabled", ()) else "true")
        ET.SubElement(ce, "transform").text = _text(mat)
        if "gnss_X" in ph and np.isfinite(ph["gnss_X"][j]):     # the camera's reference position (GNSS)
            ET.SubElement(ce, "reference", x=repr(float(ph["gnss_X"][j])), y=repr(float(ph["gnss_Y"][j])),
                          z=repr(float(ph["gnss_Z"][j])), sxy=repr(float(ph["sigma_gnss_xy"][j])),
                          sz=repr(float(ph["sigma_gnss_z"][j])),
                          enabled="false" if pid in extra.get("gnss_off", ()) else "true")
    markers = ET.SubElement(chunk, "markers")
    ctrl_ids = list(ctrl["point_id"])
    for k, pid in enumerate(ctrl_ids):
        mk = ET.SubElement(markers, "marker", id=str(k), label=str(pid))
        ET.SubElement(mk, "reference", x=repr(float(ctrl["X"][k])), y=repr(float(ctrl["Y"][k])),
                      z=repr(float(ctrl["Z"][k])), sxy=repr(float(ctrl["sigma_xy"][k])),
                      sz=repr(float(ctrl["sigma_z"][k])), enabled="false" if ctrl["kind"][k] == "check" else "true")
    frames = ET.SubElement(chunk, "frames")
    frame = ET.SubElement(frames, "frame", id="0")
    fm = ET.SubElement(frame, "markers")
    photo_index = {p: j for j, p in enumerate(ph["photo_id"])}
    is_ctrl = np.isin(meas["point_id"], ctrl_ids)
    unpinned = set(extra.get("unpinned", ()))
    for k, pid in enumerate(ctrl_ids):
        el = ET.SubElement(fm, "marker", marker_id=str(k))
        for r in np.flatnonzero(is_ctrl & (meas["point_id"] == pid)):
            ET.SubElement(el, "location", camera_id=str(photo_index[meas["photo_id"][r]]),
                          pinned="false" if (meas["photo_id"][r], pid) in unpinned else "true",
                          x=repr(float(meas["x"][r])), y=repr(float(meas["y"][r])))
    files = {}
    cloud = ET.SubElement(frame, "point_cloud")
    tie = ~is_ctrl
    tracks = {p: i for i, p in enumerate(sorted(set(meas["point_id"][tie])))}
    kept = np.array([i for p, i in tracks.items() if p not in extra.get("filtered", ())], dtype=np.int64)
    ET.SubElement(cloud, "tracks", path="tracks0.ply")
    ET.SubElement(cloud, "points", path="points0.ply")
    files["tracks0.ply"] = _ply({"red": np.zeros(len(tracks)), "green": np.zeros(len(tracks)),
                                 "blue": np.zeros(len(tracks))}, {"red": "uchar", "green": "uchar", "blue": "uchar"})
    files["points0.ply"] = _ply({"x": np.zeros(len(kept)), "y": np.zeros(len(kept)), "z": np.zeros(len(kept)),
                                 "id": kept}, {"x": "float", "y": "float", "z": "float", "id": "uint"})
    for j, pid in enumerate(ph["photo_id"]):
        rows = np.flatnonzero(tie & (meas["photo_id"] == pid))
        name = f"projections{j}.ply"
        ET.SubElement(cloud, "projections", camera_id=str(j), path=name)
        files[name] = _ply({"x": meas["x"][rows], "y": meas["y"][rows], "size": np.full(len(rows), 2.0),
                            "id": [tracks[p] for p in meas["point_id"][rows]]},
                           {"x": "float", "y": "float", "size": "float", "id": "int"})
    tr = ET.SubElement(chunk, "transform")
    ET.SubElement(tr, "rotation").text = _text(rot)
    ET.SubElement(tr, "translation").text = _text(t)
    ET.SubElement(tr, "scale").text = repr(float(s))
    settings = ET.SubElement(chunk, "settings")
    ET.SubElement(settings, "property", name="accuracy_tiepoints", value=repr(float(extra.get("tie_sigma", 1.0))))
    ET.SubElement(settings, "property", name="accuracy_projections", value=repr(float(extra.get("marker_sigma", 0.1))))
    ET.SubElement(settings, "property", name="accuracy_markers", value="0.005")
    return {"doc.xml": ET.tostring(doc, encoding="UTF-8", xml_declaration=True), **files}


def write_psz(path, files):
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in files.items():
            z.writestr(name, data)
    return path


def write_psx(path, files):
    """The same project as a .psx: ``<name>.psx`` beside ``<name>.files`` with project.zip,
    0/chunk.zip, 0/0/frame.zip and 0/0/point_cloud/point_cloud.zip (Metashape 1.x's layout)."""
    root = ET.fromstring(files["doc.xml"])
    chunk = root.find("chunks/chunk")
    frame = chunk.find("frames/frame")
    cloud = frame.find("point_cloud")
    base = os.path.splitext(path)[0] + ".files"
    os.makedirs(os.path.join(base, "0", "0", "point_cloud"), exist_ok=True)

    def zip_doc(zpath, element, members=()):
        with zipfile.ZipFile(zpath, "w") as z:
            z.writestr("doc.xml", ET.tostring(element, encoding="UTF-8", xml_declaration=True))
            for name in members:
                z.writestr(name, files[name])

    cloud_doc = ET.Element("point_cloud", version="1.2.0")
    for child in list(cloud):
        cloud_doc.append(child)
    zip_doc(os.path.join(base, "0", "0", "point_cloud", "point_cloud.zip"), cloud_doc,
            [c.get("path") for c in cloud_doc])
    frame.remove(cloud)
    frame_doc = ET.Element("frame", version="1.2.0")
    for child in list(frame):
        frame_doc.append(child)
    ET.SubElement(frame_doc, "point_cloud", path="point_cloud/point_cloud.zip")
    zip_doc(os.path.join(base, "0", "0", "frame.zip"), frame_doc)
    frames = chunk.find("frames")
    frames.remove(frame)
    ET.SubElement(frames, "frame", id="0", path="0/frame.zip")
    chunk_doc = ET.Element("chunk", version="1.2.0", label=chunk.get("label"), enabled="true")
    for child in list(chunk):
        chunk_doc.append(child)
    zip_doc(os.path.join(base, "0", "chunk.zip"), chunk_doc)
    project = ET.Element("document", version="1.2.0")
    ET.SubElement(ET.SubElement(project, "chunks", next_id="1", active_id="0"), "chunk", id="0",
                  path="0/chunk.zip")
    zip_doc(os.path.join(base, "project.zip"), project)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write('<?xml version="1.0" encoding="UTF-8"?>\n<document version="1.2.0" path="{projectname}.files/project.zip"/>\n')
    return path



def write_psz_of_psx(path, files):
    """The project as Metashape 1.5 and later archive it: a .psz holding the .psx layout, the
    project's doc.xml at the top and the chunk, frame and point cloud archives as members."""
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        write_psx(os.path.join(tmp, "p.psx"), files)
        base = os.path.join(tmp, "p.files")
        with zipfile.ZipFile(path, "w") as z:
            with zipfile.ZipFile(os.path.join(base, "project.zip")) as pz:
                z.writestr("doc.xml", pz.read("doc.xml"))
            for root, _, names in os.walk(base):
                for name in names:
                    full = os.path.join(root, name)
                    rel = os.path.relpath(full, base).replace(os.sep, "/")
                    if rel != "project.zip":
                        z.write(full, rel)
    return path
