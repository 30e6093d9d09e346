"""The model builder and the real qgis_process binary, on files, outputs checked by value."""
import json
import os
from pathlib import Path
import subprocess

import pytest

from conftest import QGIS_PROCESS, layer_rows
from modelbuild import simulate_and_adjust_model


def test_model_runs_saves_and_reloads(qgis_app, tmp_path):
    import processing
    from qgis.core import QgsProcessingModelAlgorithm
    model = simulate_and_adjust_model()
    ok, errors = model.validate()
    assert ok, errors
    out = processing.run(model, {"strips": 2, "adj:points": str(tmp_path / "a.gpkg")})
    rows, _ = layer_rows(out["adj:points"])
    assert len(rows) > 50 and sum(r["kind"] == "check" for r in rows) == 4
    path = str(tmp_path / "simulate_and_adjust.model3")
    assert model.toFile(path)
    again = QgsProcessingModelAlgorithm()
    assert again.fromFile(path)
    out2 = processing.run(again, {"strips": 2, "adj:points": str(tmp_path / "b.gpkg")})
    rows2, _ = layer_rows(out2["adj:points"])
    # same seed, same model: the same adjusted coordinates
    a = {r["point_id"]: r["X"] for r in rows}
    assert all(abs(a[r["point_id"]] - r["X"]) < 1e-9 for r in rows2)


def qgis_process(env, *args):
    return subprocess.run([QGIS_PROCESS, *args], env=env, capture_output=True, text=True, timeout=600)


def test_qgis_process_lists_and_describes(qgis_profile):
    p = qgis_process(qgis_profile, "--json", "help", "seqadjust:blockadjustment")
    assert p.returncode == 0, p.stderr
    info = json.loads(p.stdout)
    assert info["algorithm_details"]["id"] == "seqadjust:blockadjustment"
    assert "error ellipses" in info["algorithm_details"]["short_description"]
    assert {"CAMERAS", "PHOTOS", "MEASUREMENTS", "CONTROL", "FRAME", "OUTPUT_POINTS",
            "OUTPUT_REPORT"} <= set(info["parameters"])


def test_qgis_process_simulate_then_adjust(qgis_profile, tmp_path):
    sim = {k: str(tmp_path / f"{k.lower()}.{'csv' if k in ('OUTPUT_CAMERAS', 'OUTPUT_MEASUREMENTS') else 'gpkg'}")
           for k in ("OUTPUT_CAMERAS", "OUTPUT_PHOTOS", "OUTPUT_MEASUREMENTS", "OUTPUT_CONTROL",
                     "OUTPUT_TRUE_POINTS", "OUTPUT_TRUE_PHOTOS")}
    p = qgis_process(qgis_profile, "--json", "run", "seqadjust:simulateblock", "--", "STRIPS=2",
                     "PHOTOS_PER_STRIP=5", "POINTS_PER_PHOTO=25", "SEED=3", "CHECK_POINTS=5",
                     *[f"{k}={v}" for k, v in sim.items()])
    assert p.returncode == 0, p.stderr
    g = str(tmp_path / "block.gpkg")
    p = qgis_process(qgis_profile, "--json", "run", "seqadjust:blockadjustment", "--",
                     f"CAMERAS={sim['OUTPUT_CAMERAS']}", f"PHOTOS={sim['OUTPUT_PHOTOS']}",
                     f"MEASUREMENTS={sim['OUTPUT_MEASUREMENTS']}", f"CONTROL={sim['OUTPUT_CONTROL']}",
                     f"OUTPUT_POINTS=ogr:dbname='{g}' table=\"points\" (geom)",
                     f"OUTPUT_ELLIPSES=ogr:dbname='{g}' table=\"ellipses\" (geom)",
                     f"OUTPUT_PHOTOS=ogr:dbname='{g}' table=\"photos\" (geom)",
                     f"OUTPUT_RESIDUALS=ogr:dbname='{g}' table=\"residuals\"",
                     f"OUTPUT_REPORT={tmp_path / 'report.html'}")
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)["results"]
    assert 0.7 < res["SIGMA0"] < 1.3 and res["DOF"] > 100
    pts, lyr = layer_rows(g, "points")
    truth = {r["point_id"]: r for r in layer_rows(sim["OUTPUT_TRUE_POINTS"])[0]}
    assert lyr.crs().authid() == "EPSG:32632"
    worst = max(abs(float(r["Z"]) - float(truth[r["point_id"]]["Z"])) / float(r["sz"]) for r in pts)
    assert worst < 5.5
    assert f"{res['SIGMA0']:.4f}" in Path(tmp_path / "report.html").read_text(encoding="utf-8")
    assert len(layer_rows(g, "residuals")[0]) > len(pts)


def test_qgis_process_error_exit_and_message(qgis_profile, tmp_path):
    meas = tmp_path / "m.csv"
    meas.write_text("photo_id,point_id,x,y\nP1,A,1.0,2.0\nP1,B,xx,2.0\n")
    cams = tmp_path / "c.csv"
    cams.write_text("camera_id,focal_mm\nC,153\n")
    photos = tmp_path / "p.csv"
    photos.write_text("photo_id,camera_id,X,Y,Z,omega,phi,kappa\nP1,C,0,0,1000,0,0,0\n")
    p = qgis_process(qgis_profile, "run", "seqadjust:blockadjustment", "--", f"CAMERAS={cams}",
                     f"PHOTOS={photos}", f"MEASUREMENTS={meas}", "FRAME=1",
                     f"OUTPUT_POINTS={tmp_path / 'o.gpkg'}", "OUTPUT_ELLIPSES=TEMPORARY_OUTPUT",
                     "OUTPUT_PHOTOS=TEMPORARY_OUTPUT", "OUTPUT_RESIDUALS=TEMPORARY_OUTPUT")
    assert p.returncode == 1
    assert "MEASUREMENTS, row 2, field 'x': not a number: 'xx'" in p.stderr
    assert not os.path.exists(tmp_path / "o.gpkg")


def test_qgis_process_runs_a_saved_model(qgis_app, qgis_profile, tmp_path):
    path = str(tmp_path / "simulate_and_adjust.model3")
    assert simulate_and_adjust_model().toFile(path)
    out = str(tmp_path / "model_points.gpkg")
    p = qgis_process(qgis_profile, "--json", "run", path, "--", "strips=2", f"adj:points={out}")
    assert p.returncode == 0, p.stderr
    rows, _ = layer_rows(out)
    assert len(rows) > 50


def test_numpy_matrix_products_run_on_its_own_blas_in_qgis_process(qgis_profile):
    """qgis_process loads GSL's reference CBLAS globally (through libqgis_analysis); the plugin
    imports numpy so that its cblas_dgemm binds to the BLAS numpy depends on (OpenBLAS), not
    to libgslcblas (twice the covariance step's time when it did)."""
    env = dict(qgis_profile, LD_DEBUG="bindings")
    p = qgis_process(env, "help", "seqadjust:blockadjustment")
    assert p.returncode == 0, p.stderr[-2000:]
    lines = [line for line in p.stderr.splitlines()
             if "_multiarray_umath" in line and "symbol `cblas_dgemm'" in line]
    assert lines, "numpy was not loaded by the plugin"
    assert all("libgslcblas" not in line for line in lines), lines
