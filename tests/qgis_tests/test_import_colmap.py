"""seqadjust:importcolmap in a real QGIS: a simulated UTM block as a COLMAP model in a frame of its
own, placed by photo positions (one of them 50 m off) and by control measured in the images,
then adjusted with that control; the same import through qgis_process, and a model that is not
one refused with nothing written."""
import csv

import numpy as np

from colmap_writer import write_model
from conftest import layer_rows
from hostile import assert_ran, assert_refused, run as run_process
from pixel_tables import simulated_tables

IMPORT_OUT = {"OUTPUT_CAMERAS": "cameras.csv", "OUTPUT_PHOTOS": "photos.gpkg",
              "OUTPUT_MEASUREMENTS": "measurements.csv", "OUTPUT_PLACEMENT": "placement.csv"}
ADJ_OUT = {"OUTPUT_POINTS": "points.gpkg", "OUTPUT_ELLIPSES": "ellipses.gpkg", "OUTPUT_PHOTOS": "adj_photos.gpkg",
           "OUTPUT_RESIDUALS": "residuals.csv", "OUTPUT_REPORT": "report.html"}


def _csv(path, columns):
    keys = list(columns)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(keys)
        for row in zip(*(columns[k] for k in keys)):
            w.writerow([repr(float(v)) if isinstance(v, (float, np.floating)) else v for v in row])
    return str(path)


def _model(tmp_path):
    t = simulated_tables("EPSG:32632", seed=9, affinity=False)
    ctrl = t["control"]
    truth = dict(t["true_photos"], camera_id=t["photos"]["camera_id"])
    rot, _ = np.linalg.qr(np.random.default_rng(1).standard_normal((3, 3)))
    write_model(tmp_path / "model", dict(t, photos=truth), "bin", "EPSG:32632",
                (0.05, rot * np.sign(np.linalg.det(rot)), np.array([1.0, -2.0, 3.0])), skip_points=set(ctrl["point_id"]))
    m = t["measurements"]
    is_ctrl = np.isin(m["point_id"], ctrl["point_id"])
    ref = {k: np.array(t["true_photos"][k], dtype=float) for k in "XYZ"}
    ref["X"][2] += 50.0
    files = {
        "reference": _csv(tmp_path / "reference.csv", {"photo_id": t["true_photos"]["photo_id"], **ref}),
        "control": _csv(tmp_path / "control.csv", {k: ctrl[k] for k in ("point_id", "kind", "X", "Y", "Z", "sigma_xy", "sigma_z")}),
        "measured": _csv(tmp_path / "measured.csv", {"photo_id": m["photo_id"][is_ctrl], "point_id": m["point_id"][is_ctrl],
                                                      "x": m["x"][is_ctrl], "y": m["y"][is_ctrl],
                                                      "sigma": np.full(int(is_ctrl.sum()), 0.4167)})}
    return t, files


def test_a_colmap_model_placed_and_adjusted_in_qgis(run, tmp_path):
    t, files = _model(tmp_path)
    imp = run("seqadjust:importcolmap", {
        "INPUT": str(tmp_path / "model"), "PIXEL_SIZE": 0.012, "IMAGE_SIGMA": 0.4167,
        "REFERENCE_PHOTOS": files["reference"], "CONTROL": files["control"], "CONTROL_MEASUREMENTS": files["measured"],
        "CRS": "EPSG:32632", **{k: str(tmp_path / v) for k, v in IMPORT_OUT.items()}})
    assert imp["CRS"] == "EPSG:32632" and imp["FRAME"] == "geodetic"
    placement = {str(r["reference_id"]): r for r in layer_rows(imp["OUTPUT_PLACEMENT"])[0]}
    bad = str(t["true_photos"]["photo_id"][2])
    assert str(placement[bad]["used"]).lower() in ("false", "0") and abs(float(placement[bad]["dE"]) - 50.0) < 0.5  # reference - placed
    assert sum(1 for r in placement.values() if str(r["kind"]) == "control") == int(np.sum(t["control"]["kind"] == "full"))
    assert imp["PLACEMENT_RMS"] < 0.2
    photos, layer = layer_rows(imp["OUTPUT_PHOTOS"])
    assert layer.crs().authid() == "EPSG:32632"
    true_xyz = {str(p): np.array([t["true_photos"][k][j] for k in "XYZ"]) for j, p in enumerate(t["true_photos"]["photo_id"])}
    assert max(np.abs(np.array([float(r[k]) for k in "XYZ"]) - true_xyz[str(r["photo_id"])]).max() for r in photos) < 0.5
    folder = tmp_path / "adj"
    folder.mkdir()
    out = run("seqadjust:blockadjustment", {
        "CAMERAS": imp["OUTPUT_CAMERAS"], "PHOTOS": imp["OUTPUT_PHOTOS"], "MEASUREMENTS": imp["OUTPUT_MEASUREMENTS"],
        "CONTROL": files["control"], "MEASUREMENT_UNITS": 1, "CRS": "EPSG:32632",
        **{k: str(folder / v) for k, v in ADJ_OUT.items()}})
    assert 0.8 < out["SIGMA0"] < 1.25


def test_import_colmap_through_qgis_process(qgis_profile, tmp_path):
    _model(tmp_path)
    args = [f"{k}={v}" for k, v in IMPORT_OUT.items()]
    done = run_process(qgis_profile, tmp_path, "seqadjust:importcolmap", "INPUT=model", "PIXEL_SIZE=0.012",
                       "REFERENCE_PHOTOS=reference.csv", "CRS=EPSG:32632", *args)
    assert_ran(done)
    assert sorted(n for n in done.new) == sorted(IMPORT_OUT.values())
    (tmp_path / "empty").mkdir()
    for v in IMPORT_OUT.values():
        (tmp_path / v).unlink()
    refused = run_process(qgis_profile, tmp_path, "seqadjust:importcolmap", "INPUT=empty", *args)
    assert_refused(refused, "empty", "neither cameras.bin")
