"""seqadjust:importopensfm in a real QGIS, in OpenDroneMap's layout (opensfm/reconstruction.json,
gcp_list.txt in the project folder above it): a simulated UTM block comes back in its CRS with its
GCPs as control, and adjusts; the same through qgis_process, and a broken reconstruction refused
with nothing written."""
import os

import numpy as np

from conftest import layer_rows
from hostile import assert_ran, assert_refused, run as run_process
from opensfm_writer import write_reconstruction
from pixel_tables import simulated_tables

IMPORT_OUT = {"OUTPUT_CAMERAS": "cameras.csv", "OUTPUT_PHOTOS": "photos.gpkg",
              "OUTPUT_MEASUREMENTS": "measurements.csv", "OUTPUT_CONTROL": "control.gpkg"}
ADJ_OUT = {"OUTPUT_POINTS": "points.gpkg", "OUTPUT_ELLIPSES": "ellipses.gpkg", "OUTPUT_PHOTOS": "adj_photos.gpkg",
           "OUTPUT_RESIDUALS": "residuals.csv", "OUTPUT_REPORT": "report.html"}


def _project(tmp_path):
    t = simulated_tables("EPSG:32632", seed=12, affinity=False)
    write_reconstruction(tmp_path / "opensfm", t, "EPSG:32632")
    os.replace(tmp_path / "opensfm" / "gcp_list.txt", tmp_path / "gcp_list.txt")
    return t


def test_an_odm_project_imported_and_adjusted_in_qgis(run, tmp_path):
    t = _project(tmp_path)
    out_dir = tmp_path / "imp"
    out_dir.mkdir()
    imp = run("seqadjust:importopensfm", {"INPUT": str(tmp_path / "opensfm" / "reconstruction.json"), "PIXEL_SIZE": 0.012,
                                          "IMAGE_SIGMA": 0.4167, "GCP_IMAGE_SIGMA": 0.4167, "GCP_SIGMA_Z": 0.03,
                                          **{k: str(out_dir / v) for k, v in IMPORT_OUT.items()}})
    assert imp["CRS"] == "EPSG:32632" and imp["FRAME"] == "geodetic"
    assert imp["N_CONTROL"] == int(np.sum(t["control"]["kind"] == "full"))
    rows, layer = layer_rows(imp["OUTPUT_CONTROL"])
    assert layer.crs().authid() == "EPSG:32632" and len(rows) == imp["N_CONTROL"]
    adj = tmp_path / "adj"
    adj.mkdir()
    out = run("seqadjust:blockadjustment", {
        "CAMERAS": imp["OUTPUT_CAMERAS"], "PHOTOS": imp["OUTPUT_PHOTOS"], "MEASUREMENTS": imp["OUTPUT_MEASUREMENTS"],
        "CONTROL": imp["OUTPUT_CONTROL"], "MEASUREMENT_UNITS": 1, **{k: str(adj / v) for k, v in ADJ_OUT.items()}})
    assert 0.8 < out["SIGMA0"] < 1.25


def test_import_opensfm_through_qgis_process(qgis_profile, tmp_path):
    _project(tmp_path)
    args = [f"{k}={v}" for k, v in IMPORT_OUT.items()]
    done = run_process(qgis_profile, tmp_path, "seqadjust:importopensfm", "INPUT=opensfm/reconstruction.json",
                       "PIXEL_SIZE=0.012", *args)
    assert_ran(done)
    assert sorted(done.new) == sorted(IMPORT_OUT.values())
    for v in IMPORT_OUT.values():
        (tmp_path / v).unlink()
    (tmp_path / "opensfm" / "reconstruction.json").write_text("[{\"cameras\": ")
    refused = run_process(qgis_profile, tmp_path, "seqadjust:importopensfm", "INPUT=opensfm/reconstruction.json", *args)
    assert_refused(refused, "reconstruction.json", "not JSON")
