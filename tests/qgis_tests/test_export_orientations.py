"""seqadjust:exportorientations in a real QGIS, after a simulated UTM block was adjusted: the
omega-phi-kappa CSV holds the adjusted photos (map-grid kappa off the level one by the meridian
convergence there), the Metashape cameras XML imports back through importmetashape to the same
photos, the COLMAP model reads as COLMAP text, and a COLMAP export without its companion files is
refused with nothing written."""
import csv

import numpy as np
import pytest

from conftest import layer_rows

SIM_OUT = ("OUTPUT_CAMERAS", "OUTPUT_PHOTOS", "OUTPUT_MEASUREMENTS", "OUTPUT_CONTROL", "OUTPUT_TRUE_POINTS",
           "OUTPUT_TRUE_PHOTOS")
ADJ_OUT = {"OUTPUT_POINTS": "points.gpkg", "OUTPUT_ELLIPSES": "ellipses.gpkg", "OUTPUT_PHOTOS": "adj_photos.gpkg",
           "OUTPUT_RESIDUALS": "residuals.csv", "OUTPUT_REPORT": "report.html"}


@pytest.fixture(scope="module")
def adjusted(qgis_app, tmp_path_factory):
    import processing
    root = tmp_path_factory.mktemp("export")
    p = {"STRIPS": 2, "PHOTOS_PER_STRIP": 5, "POINTS_PER_PHOTO": 25, "SEED": 3, "CRS": "EPSG:32632",
         "CENTRE": "690000,5300000 [EPSG:32632]", "DISTORTION_MODEL": 2, "K1": 0.01, "P1": 0.0004}
    for name in SIM_OUT:
        p[name] = str(root / f"{name.lower()[7:]}.{'csv' if name in ('OUTPUT_CAMERAS', 'OUTPUT_MEASUREMENTS') else 'gpkg'}")
    sim = processing.run("seqadjust:simulateblock", p)
    adj = processing.run("seqadjust:blockadjustment", {
        "CAMERAS": sim["OUTPUT_CAMERAS"], "PHOTOS": sim["OUTPUT_PHOTOS"], "MEASUREMENTS": sim["OUTPUT_MEASUREMENTS"],
        "CONTROL": sim["OUTPUT_CONTROL"], **{k: str(root / v) for k, v in ADJ_OUT.items()}})
    rows = {str(r["photo_id"]): r for r in layer_rows(adj["OUTPUT_PHOTOS"])[0]}
    return root, sim, adj, rows


def test_opk_csv_holds_the_adjusted_photos_in_the_map_grid(run, adjusted):
    root, sim, adj, rows = adjusted
    out = run("seqadjust:exportorientations", {"PHOTOS": adj["OUTPUT_PHOTOS"], "CAMERAS": sim["OUTPUT_CAMERAS"],
                                                "FORMAT": 0, "OUTPUT": str(root / "opk.csv")})
    with open(out["OUTPUT"], newline="") as fh:
        lines = fh.read().splitlines()
    assert "map grid" in lines[0] and "EPSG:32632" in lines[0]
    table = list(csv.DictReader(lines[1:]))
    assert len(table) == len(rows) == 10
    for r in table:
        a = rows[r["photo_id"]]
        for k in "XYZ":
            assert float(r[k]) == pytest.approx(float(a[k]), abs=1e-9)
        turn = (float(r["kappa"]) - float(a["kappa"]) + 180.0) % 360.0 - 180.0
        assert 1.4 < turn < 2.2       # the grid convergence near 11.5 E
        assert float(r["sX"]) == pytest.approx(float(a["sX"]))


def test_metashape_xml_imports_back_to_the_adjusted_photos(run, adjusted):
    root, sim, adj, rows = adjusted
    out = run("seqadjust:exportorientations", {"PHOTOS": adj["OUTPUT_PHOTOS"], "CAMERAS": sim["OUTPUT_CAMERAS"],
                                                "FORMAT": 2, "OUTPUT": str(root / "doc.xml")})
    back = run("seqadjust:importmetashape", {"INPUT": out["OUTPUT"], "OUTPUT_CAMERAS": str(root / "m_cameras.csv"),
                                              "OUTPUT_PHOTOS": str(root / "m_photos.gpkg"),
                                              "OUTPUT_MEASUREMENTS": str(root / "m_meas.csv"),
                                              "OUTPUT_CONTROL": str(root / "m_control.gpkg")})
    assert back["CRS"] == "EPSG:32632" and back["N_PHOTOS"] == 10
    for r in layer_rows(back["OUTPUT_PHOTOS"])[0]:
        a = rows[str(r["photo_id"])]
        assert np.allclose([float(r[k]) for k in "XYZ"], [float(a[k]) for k in "XYZ"], atol=1e-5, rtol=0)
        assert np.allclose([float(r[k]) for k in ("omega", "phi", "kappa")],
                           [float(a[k]) for k in ("omega", "phi", "kappa")], atol=1e-7, rtol=0)


def test_colmap_model_and_its_refusal(run, adjusted):
    from qgis.core import QgsProcessingException
    from seqadjust.engine.files.colmap import read_colmap
    root, sim, adj, rows = adjusted
    folder = root / "colmap"
    folder.mkdir()
    args = {"PHOTOS": adj["OUTPUT_PHOTOS"], "CAMERAS": sim["OUTPUT_CAMERAS"], "FORMAT": 3,
            "OUTPUT": str(folder / "images.txt")}
    with pytest.raises(QgsProcessingException, match="OUTPUT_CAMERAS_TXT"):
        run("seqadjust:exportorientations", args)
    assert list(folder.iterdir()) == []
    run("seqadjust:exportorientations", {**args, "OUTPUT_CAMERAS_TXT": str(folder / "cameras.txt"),
                                         "OUTPUT_POINTS_TXT": str(folder / "points3D.txt")})
    model = read_colmap(str(folder))
    assert len(model.images) == 10 and model.cameras[1][0] == "OPENCV"
    assert "latitude" in (folder / "images.txt").read_text()
