"""seqadjust:importmetashape in a real QGIS: DBAT's SXB PhotoScan project imported and adjusted
through the toolbox algorithms reproduces DBAT's published adjustment; a simulated block in a
CRS comes back in its CRS; the same through qgis_process as a user runs it, and a broken
project refused with the input named and nothing written."""
import os
import shutil

import numpy as np
import pytest

from conftest import layer_rows
from hostile import assert_ran, assert_refused, run as run_process
from metashape_writer import project_files, write_psx
from pixel_tables import simulated_tables
from refdata import dbat_report, ref_path

SXB = ref_path("dbat", "data", "prague2016", "sxb", "psprojects")
IMPORT_OUT = {"OUTPUT_CAMERAS": "cameras.csv", "OUTPUT_PHOTOS": "photos.gpkg",
              "OUTPUT_MEASUREMENTS": "measurements.csv", "OUTPUT_CONTROL": "control.gpkg"}
ADJ_OUT = {"OUTPUT_POINTS": "points.gpkg", "OUTPUT_ELLIPSES": "ellipses.gpkg", "OUTPUT_PHOTOS": "adj_photos.gpkg",
           "OUTPUT_RESIDUALS": "residuals.csv", "OUTPUT_REPORT": "report.html"}


def _import(run, path, folder, **params):
    folder.mkdir(parents=True, exist_ok=True)
    p = {"INPUT": str(path), **{k: str(folder / v) for k, v in IMPORT_OUT.items()}, **params}
    return run("seqadjust:importmetashape", p)


def _adjust(run, imp, folder, **params):
    folder.mkdir(parents=True, exist_ok=True)
    p = {"CAMERAS": imp["OUTPUT_CAMERAS"], "PHOTOS": imp["OUTPUT_PHOTOS"], "MEASUREMENTS": imp["OUTPUT_MEASUREMENTS"],
         "CONTROL": imp["OUTPUT_CONTROL"], "MEASUREMENT_UNITS": 1,
         **{k: str(folder / v) for k, v in ADJ_OUT.items()}, **params}
    return run("seqadjust:blockadjustment", p)


@pytest.mark.skipif(not os.path.isdir(SXB), reason="reference data not found")
def test_sxb_imported_and_adjusted_in_qgis_reproduces_dbat(run, tmp_path):
    imp = _import(run, os.path.join(SXB, "sxb.psz"), tmp_path / "imp")
    assert (imp["N_PHOTOS"], imp["N_MEASUREMENTS"], imp["N_CONTROL"]) == (5, 4066, 16)
    assert imp["FRAME"] == "local" and imp["CRS"] == ""
    out = _adjust(run, imp, tmp_path / "adj", FRAME=1)
    ref = dbat_report(os.path.join(SXB, "sxb-dbatreport.txt"))
    assert out["DOF"] == ref["dof"] == 4604
    assert abs(out["SIGMA0"] - ref["sigma0"]) <= ref["sigma0"].tolerance
    photos = {str(r["photo_id"]): r for r in layer_rows(out["OUTPUT_PHOTOS"])[0]}
    for key, label in zip("12345", ("8811.jpg", "8936.jpg", "8937.jpg", "8938.jpg", "9111.jpg")):
        for ours, theirs in (("X", "Xc"), ("Y", "Yc"), ("Z", "Zc")):
            want = ref["photos"][key][theirs]
            assert abs(float(photos[label][ours]) - want) <= 2 * want.tolerance, (label, ours)
    points = {str(r["point_id"]): r for r in layer_rows(out["OUTPUT_POINTS"])[0]}
    for number, vals in ref["ctrl"].items():
        r = points[ref["label"][number]]
        for k, c in enumerate("XYZ"):
            assert abs(float(r[c]) - vals[k]) <= vals[k].tolerance * 1.0001, (ref["label"][number], c)


def test_a_block_in_a_crs_comes_back_in_its_crs(run, tmp_path):
    """A simulated UTM block with GNSS written as a .psx (Earth-centred chunk, the cameras'
    reference positions): the photos and control layers carry EPSG:32632, the photos their GNSS
    fields, the centres equal the written ones, and the adjustment in the geodetic frame takes
    the CRS from the photos layer and converges with a sigma0 near 1."""
    t = simulated_tables("EPSG:32632", seed=6, affinity=False, gnss_sigma=(0.05, 0.08))
    files = project_files(t, crs="EPSG:32632", chunk_transform=(10.0, np.eye(3), np.array([4.2e6, 0.75e6, 4.7e6])),
                          extra={"tie_sigma": 0.005 / 0.012, "marker_sigma": 0.005 / 0.012})
    path = write_psx(str(tmp_path / "block.psx"), files)
    imp = _import(run, path, tmp_path / "imp")
    assert imp["CRS"] == "EPSG:32632" and imp["FRAME"] == "geodetic"
    rows, layer = layer_rows(imp["OUTPUT_PHOTOS"])
    assert layer.crs().authid() == "EPSG:32632"
    assert {"gnss_X", "sigma_gnss_xy", "gnss_active"} <= set(layer.fields().names())   # the cameras' references
    got = {str(r["photo_id"]): (float(r["X"]), float(r["Y"]), float(r["Z"])) for r in rows}
    for j, pid in enumerate(t["photos"]["photo_id"]):
        assert np.allclose(got[pid], [t["photos"][k][j] for k in "XYZ"], atol=2e-6, rtol=0)
    out = _adjust(run, imp, tmp_path / "adj")
    assert 0.8 < out["SIGMA0"] < 1.25


@pytest.mark.skipif(not os.path.isdir(SXB), reason="reference data not found")
def test_import_through_qgis_process_and_a_broken_project_refused(qgis_profile, tmp_path):
    folder = tmp_path / "project"
    folder.mkdir()
    shutil.copy(os.path.join(SXB, "sxb.psz"), folder / "sxb.psz")
    args = [f"{k}={v}" for k, v in IMPORT_OUT.items()]
    done = run_process(qgis_profile, folder, "seqadjust:importmetashape", "INPUT=sxb.psz", *args)
    assert_ran(done)
    assert sorted(done.new) == sorted(IMPORT_OUT.values())
    assert "N_MEASUREMENTS:\t4066" in done.stdout or "N_MEASUREMENTS: 4066" in done.stdout, done.stdout[-2000:]
    broken = folder / "broken.psz"
    broken.write_bytes((folder / "sxb.psz").read_bytes()[:5000])
    for v in IMPORT_OUT.values():
        os.remove(folder / v)
    refused = run_process(qgis_profile, folder, "seqadjust:importmetashape", "INPUT=broken.psz", *args)
    assert_refused(refused, "broken.psz", "zip archive")


MODEL = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                     "resources", "models", "import_adjust_update_export.model3")


@pytest.mark.skipif(not os.path.isdir(SXB), reason="reference data not found")
def test_the_shipped_model_imports_adjusts_updates_and_exports(qgis_app, qgis_profile, tmp_path):
    """resources/models/import_adjust_update_export.model3 on the SXB project, as the model
    designer runs it (processing.run) and headless (qgis_process run model3): the report, the
    points after switching one marker measurement off, and the orientations CSV of the updated
    photos; the update moved the photo of the switched-off measurement, and both runs agree."""
    import csv
    import subprocess
    import processing
    from qgis.core import QgsProcessingModelAlgorithm
    from conftest import QGIS_PROCESS
    model = QgsProcessingModelAlgorithm()
    assert model.fromFile(MODEL)
    ok, errors = model.validate()
    assert ok, errors
    params = {"project": os.path.join(SXB, "sxb.psz"), "frame": 1, "off": "8811.jpg/216"}
    out = processing.run(model, {**params, "adj:report": str(tmp_path / "report.html"),
                                 "adj:state": str(tmp_path / "block.seqstate"),
                                 "upd:points": str(tmp_path / "points.gpkg"), "exp:orientations": str(tmp_path / "opk.csv")})
    assert "sigma0" in (tmp_path / "report.html").read_text(encoding="utf-8").lower()
    rows, _ = layer_rows(out["upd:points"])
    assert len(rows) == 1182
    with open(tmp_path / "opk.csv", newline="") as fh:
        opk = list(csv.DictReader(fh.read().splitlines()[1:]))
    assert [r["photo_id"] for r in opk] == ["8811.jpg", "8936.jpg", "8937.jpg", "8938.jpg", "9111.jpg"]
    ref = dbat_report(os.path.join(SXB, "sxb-dbatreport.txt"))["photos"]["1"]
    moved = abs(float(opk[0]["X"]) - ref["Xc"])
    assert 2 * ref["Xc"].tolerance < moved < 0.5       # one marker ray fewer: photo 1 moves, a little
    headless = tmp_path / "headless"
    headless.mkdir()
    p = subprocess.run([QGIS_PROCESS, "--json", "run", MODEL, "--", f"project={params['project']}", "frame=1",
                        "off=8811.jpg/216", f"adj:report={headless / 'report.html'}", f"adj:state={headless / 'b.seqstate'}",
                        f"upd:points={headless / 'points.gpkg'}", f"exp:orientations={headless / 'opk.csv'}"],
                       env=qgis_profile, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    with open(headless / "opk.csv", newline="") as fh:
        again = list(csv.DictReader(fh.read().splitlines()[1:]))
    assert [r["photo_id"] for r in again] == [r["photo_id"] for r in opk]
    for a, b in zip(opk, again):         # the same to rounding (another process, other summation order)
        assert all(abs(float(a[k]) - float(b[k])) < 1e-6 for k in ("X", "Y", "Z", "omega", "phi", "kappa"))
