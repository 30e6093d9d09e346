"""The algorithms through processing.run in a real QGIS, outputs checked by value."""
import hashlib
import os
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from conftest import layer_rows, memory_layer, planted_blunder

SIM_OUT = ("OUTPUT_CAMERAS", "OUTPUT_PHOTOS", "OUTPUT_MEASUREMENTS", "OUTPUT_CONTROL",
           "OUTPUT_TRUE_POINTS", "OUTPUT_TRUE_PHOTOS")
ADJ_OUT = {"OUTPUT_POINTS": "points.gpkg", "OUTPUT_ELLIPSES": "ellipses.gpkg",
           "OUTPUT_PHOTOS": "photos.gpkg", "OUTPUT_RESIDUALS": "residuals.csv",
           "OUTPUT_REPORT": "report.html"}


def simulate(run, folder, **params):
    folder.mkdir(parents=True, exist_ok=True)
    p = {"STRIPS": 3, "PHOTOS_PER_STRIP": 6, "POINTS_PER_PHOTO": 30, "SEED": 11}
    p.update(params)
    for name in SIM_OUT:
        ext = "csv" if name in ("OUTPUT_CAMERAS", "OUTPUT_MEASUREMENTS") else "gpkg"
        p[name] = str(folder / f"{name.lower()[7:]}.{ext}")
    return run("seqadjust:simulateblock", p)


def adjust(run, sim, folder, **params):
    folder.mkdir(parents=True, exist_ok=True)
    p = {"CAMERAS": sim["OUTPUT_CAMERAS"], "PHOTOS": sim["OUTPUT_PHOTOS"],
         "MEASUREMENTS": sim["OUTPUT_MEASUREMENTS"], "CONTROL": sim["OUTPUT_CONTROL"]}
    p.update({k: str(folder / v) for k, v in ADJ_OUT.items()})
    p.update(params)
    return run("seqadjust:blockadjustment", p)


def run_and_load(sim, outputs, feedback=None):
    """blockadjustment on the simulated block with ``outputs``, loaded into a cleared project as
    the Processing dialog loads them: (results, project)."""
    import processing
    from qgis.core import QgsProcessingContext, QgsProcessingFeedback, QgsProject
    project = QgsProject.instance()
    project.clear()
    ctx = QgsProcessingContext()
    ctx.setProject(project)
    params = {"CAMERAS": sim["OUTPUT_CAMERAS"], "PHOTOS": sim["OUTPUT_PHOTOS"],
              "MEASUREMENTS": sim["OUTPUT_MEASUREMENTS"], "CONTROL": sim["OUTPUT_CONTROL"], **outputs}
    out = processing.runAndLoadResults("seqadjust:blockadjustment", params,
                                       feedback=feedback or QgsProcessingFeedback(), context=ctx)
    return out, project


@pytest.fixture(scope="module")
def block(qgis_app, tmp_path_factory):
    import processing
    run = lambda a, p: processing.run(a, p)  # noqa: E731
    root = tmp_path_factory.mktemp("block")
    sim = simulate(run, root / "sim", CHECK_POINTS=12, CRS="EPSG:32632",
                   CENTRE="690000,5300000 [EPSG:32632]")
    res = adjust(run, sim, root / "adj")
    return sim, res


def _by_id(rows, key):
    return {str(r[key]): r for r in rows}


def test_points_against_truth_within_bounds(block):
    sim, res = block
    pts, lyr = layer_rows(res["OUTPUT_POINTS"])
    truth, _ = layer_rows(sim["OUTPUT_TRUE_POINTS"])
    truth = _by_id(truth, "point_id")
    assert lyr.crs().authid() == "EPSG:32632"
    assert len(pts) == len(truth)
    check = [r for r in pts if r["kind"] == "check"]
    assert len(check) == 12
    z2 = []
    for r in check:
        t = truth[str(r["point_id"])]
        for c, s in (("X", "sx"), ("Y", "sy"), ("Z", "sz")):
            z2.append(((float(r[c]) - float(t[c])) / float(r[s])) ** 2)
        # dX, dY, dZ = adjusted - given (given check coordinates are exact in the simulation)
        assert abs(float(r["dX"]) - (float(r["X"]) - float(t["X"]))) < 1e-6
        g = r["_geom"].constGet()
        assert abs(g.x() - float(r["X"])) < 1e-6 and abs(g.z() - float(r["Z"])) < 1e-6
    lo, hi = chi2.ppf([0.0005, 0.9995], len(z2))
    assert lo < sum(z2) < hi
    for r in pts:
        assert float(r["ellipse_a"]) >= float(r["ellipse_b"]) > 0
        assert 0 <= float(r["ellipse_azimuth"]) < 180
        assert int(r["n_rays"]) >= (1 if r["kind"] != "tie" else 2)


def test_sigma0_equals_weighted_residuals_of_the_output(block):
    """sigma0^2 = (sum over image rays of (v/sigma)^2 + control terms) / dof, recomputed from
    the residual and control layers."""
    sim, res = block
    rows, _ = layer_rows(res["OUTPUT_RESIDUALS"])
    meas, _ = layer_rows(sim["OUTPUT_MEASUREMENTS"])
    sig = {f"{m['photo_id']}/{m['point_id']}": float(m["sigma"]) for m in meas}
    ctrl, _ = layer_rows(sim["OUTPUT_CONTROL"])
    csig = {str(c["point_id"]): (float(c["sigma_xy"]), float(c["sigma_z"]), c["kind"]) for c in ctrl}
    vtpv = 0.0
    n_image = 0
    for r in rows:
        if r["type"] == "image":
            s = sig[str(r["key"])]
            vtpv += (float(r["vx"]) / s) ** 2 + (float(r["vy"]) / s) ** 2
            n_image += 1
        else:
            sxy, sz, kind = csig[str(r["point_id"])]
            if kind in ("full", "horizontal"):
                vtpv += (float(r["vE"]) / sxy) ** 2 + (float(r["vN"]) / sxy) ** 2
            if kind in ("full", "vertical"):
                vtpv += (float(r["vU"]) / sz) ** 2
    assert n_image == len(meas)
    assert res["SIGMA0"] ** 2 == pytest.approx(vtpv / res["DOF"], rel=1e-6)
    assert 0.8 < res["SIGMA0"] < 1.2


def test_photos_against_truth(block):
    sim, res = block
    photos, _ = layer_rows(res["OUTPUT_PHOTOS"])
    truth = _by_id(layer_rows(sim["OUTPUT_TRUE_PHOTOS"])[0], "photo_id")
    assert len(photos) == 18
    d2 = 0.0
    for p in photos:
        t = truth[str(p["photo_id"])]
        for c, s in (("omega", "s_omega"), ("phi", "s_phi"), ("kappa", "s_kappa")):
            diff = (float(p[c]) - float(t[c]) + 180) % 360 - 180
            d2 += (diff / float(p[s])) ** 2
        assert int(p["n_points"]) >= 3
    lo, hi = chi2.ppf([0.0005, 0.9995], 3 * len(photos))
    # photo angles of one block are correlated; this bound is loose but catches unit errors
    assert d2 < 3 * hi


def test_ellipses_are_polygons_around_their_points(block):
    sim, res = block
    ell, lyr = layer_rows(res["OUTPUT_ELLIPSES"])
    pts = _by_id(layer_rows(res["OUTPUT_POINTS"])[0], "point_id")
    k = np.sqrt(chi2.ppf(0.95, 2)) * res["ELLIPSE_SCALE_USED"]
    for e in ell[:50]:
        p = pts[str(e["point_id"])]
        g = e["_geom"]
        assert g.wkbType() == 3
        c = g.centroid().asPoint()
        assert abs(c.x() - float(p["X"])) < 1e-3 * k and abs(c.y() - float(p["Y"])) < 1e-3 * k
        # area of an ellipse: pi a b (scaled)
        assert g.area() == pytest.approx(np.pi * k ** 2 * float(e["a"]) * float(e["b"]), rel=0.01)


def test_report_has_the_figures(block):
    sim, res = block
    text = Path(res["OUTPUT_REPORT"]).read_text(encoding="utf-8")
    assert f"{res['SIGMA0']:.4f}" in text
    assert str(res["DOF"]) in text
    for heading in ("Check points", "Control point residuals", "Convergence", "Datum"):
        assert heading in text


def test_pixel_measurements_and_own_field_names_give_the_same_result(run, block, tmp_path):
    sim, res = block
    cams, _ = layer_rows(sim["OUTPUT_CAMERAS"])
    ps, w, h = float(cams[0]["pixel_size_mm"]), int(cams[0]["width_px"]), int(cams[0]["height_px"])
    meas, _ = layer_rows(sim["OUTPUT_MEASUREMENTS"])
    lyr = memory_layer("None?field=img:string&field=pt:string&field=col:double&field=row:double"
                       "&field=s_px:double",
                       [[m["photo_id"], m["point_id"], float(m["x"]) / ps + w / 2,
                         h / 2 - float(m["y"]) / ps, float(m["sigma"]) / ps] for m in meas])
    out = adjust(run, sim, tmp_path, MEASUREMENTS=lyr, MEASUREMENT_UNITS=1,
                 MEASUREMENTS_FIELD_photo_id="img", MEASUREMENTS_FIELD_point_id="pt",
                 MEASUREMENTS_FIELD_x="col", MEASUREMENTS_FIELD_y="row",
                 MEASUREMENTS_FIELD_sigma="s_px")
    assert out["SIGMA0"] == pytest.approx(res["SIGMA0"], rel=1e-9)
    a = _by_id(layer_rows(out["OUTPUT_POINTS"])[0], "point_id")
    b = _by_id(layer_rows(res["OUTPUT_POINTS"])[0], "point_id")
    for pid in list(a)[:100]:
        for c in ("X", "Y", "Z", "sx", "sz"):
            assert float(a[pid][c]) == pytest.approx(float(b[pid][c]), abs=1e-6)


def test_photos_from_point_geometry_alone(run, block, tmp_path):
    from qgis.core import QgsGeometry, QgsPoint
    sim, res = block
    photos, _ = layer_rows(sim["OUTPUT_PHOTOS"])
    lyr = memory_layer("PointZ?crs=EPSG:32632&field=photo_id:string&field=camera_id:string"
                       "&field=omega:double&field=phi:double&field=kappa:double",
                       [[p["photo_id"], p["camera_id"], p["omega"], p["phi"], p["kappa"]] for p in photos],
                       [QgsGeometry(QgsPoint(float(p["X"]), float(p["Y"]), float(p["Z"]))) for p in photos])
    out = adjust(run, sim, tmp_path, PHOTOS=lyr)
    assert out["SIGMA0"] == pytest.approx(res["SIGMA0"], rel=1e-9)


def _digest(paths):
    h = hashlib.sha256()
    for p in paths:
        h.update(open(p.split("|")[0], "rb").read())
    return h.hexdigest()


def test_bad_input_names_table_row_field_and_writes_nothing(run, block, tmp_path):
    from qgis.core import QgsProcessingException
    sim, _ = block
    meas, _ = layer_rows(sim["OUTPUT_MEASUREMENTS"])
    lyr = memory_layer("None?field=photo_id:string&field=point_id:string&field=x:double"
                       "&field=y:double&field=sigma:double",
                       [["GHOST" if i == 7 else m["photo_id"], m["point_id"], float(m["x"]),
                         float(m["y"]), float(m["sigma"])] for i, m in enumerate(meas)])
    fid = [f.id() for f in lyr.getFeatures()][7]
    inputs = [sim["OUTPUT_CAMERAS"], sim["OUTPUT_PHOTOS"], sim["OUTPUT_CONTROL"]]
    before = _digest(inputs)
    with pytest.raises(QgsProcessingException) as err:
        adjust(run, sim, tmp_path, MEASUREMENTS=lyr)
    msg = str(err.value)
    assert f"MEASUREMENTS, row {fid}, field 'photo_id': unknown photo id 'GHOST'" in msg
    assert not any(os.path.exists(tmp_path / v) for v in ADJ_OUT.values())
    assert _digest(inputs) == before


def test_datum_defect_is_a_processing_error(run, block, tmp_path):
    from qgis.core import QgsProcessingException
    sim, _ = block
    with pytest.raises(QgsProcessingException, match="Datum defect"):
        adjust(run, sim, tmp_path, CONTROL=None)


def test_dbat_sxb_block_through_the_algorithm(run, tmp_path):
    """The SXB block of DBAT in pixels, FRAME local: sigma0 and check points as DBAT prints."""
    from refdata import SXB, dbat_report, ref_path, sxb_tables
    if not os.path.isdir(ref_path()):
        pytest.skip("reference data not found")
    t = sxb_tables()

    def memory(table):
        keys = list(table.columns)
        text = ("camera_id", "photo_id", "point_id", "kind")
        spec = "&".join(f"field={k}:{'string' if k in text else 'double'}" for k in keys)
        return memory_layer(f"None?{spec}", [[v.item() if hasattr(v, "item") else v
                                              for v in (table.columns[k][i] for k in keys)]
                                             for i in range(table.n)])

    out = run("seqadjust:blockadjustment", {
        "CAMERAS": memory(t["cameras"]), "PHOTOS": memory(t["photos"]),
        "MEASUREMENTS": memory(t["measurements"]), "CONTROL": memory(t["control"]),
        "FRAME": 1, "MEASUREMENT_UNITS": 1,
        "OUTPUT_POINTS": str(tmp_path / "p.gpkg"), "OUTPUT_ELLIPSES": "TEMPORARY_OUTPUT",
        "OUTPUT_PHOTOS": str(tmp_path / "ph.gpkg"), "OUTPUT_RESIDUALS": "TEMPORARY_OUTPUT"})
    ref = dbat_report(ref_path(*SXB, "result", "report.txt"))
    assert out["DOF"] == ref["dof"]
    assert abs(out["SIGMA0"] - ref["sigma0"]) <= ref["sigma0"].tolerance
    pts = _by_id(layer_rows(out["OUTPUT_POINTS"])[0], "point_id")
    for pid, vals in ref["check"].items():
        for k, c in enumerate("XYZ"):
            assert abs(float(pts[pid][c]) - vals[k]) <= vals[k].tolerance + 1e-9
    photos = _by_id(layer_rows(out["OUTPUT_PHOTOS"])[0], "photo_id")
    for pid, r in ref["photos"].items():
        assert abs(float(photos[pid]["kappa"]) - r["Kappa"]) <= r["Kappa"].tolerance + 1e-9


def test_outputs_loaded_in_a_project_get_the_styles(qgis_app, block, tmp_path):
    sim, _ = block
    outputs = {k: str(tmp_path / v) for k, v in ADJ_OUT.items()}
    outputs["OUTPUT_RESIDUALS"] = str(tmp_path / "residuals.gpkg")       # lines (a CSV drops them)
    _, project = run_and_load(sim, outputs)
    layers = {lyr.source().split("|")[0]: lyr for lyr in project.mapLayers().values()}
    # the points by kind where the ellipses show, by horizontal precision zoomed out beyond
    pts = layers[str(tmp_path / "points.gpkg")]
    assert pts.renderer().type() == "RuleRenderer"
    near, far = pts.renderer().rootRule().children()
    ell = layers[str(tmp_path / "ellipses.gpkg")]
    assert near.label() == "by kind" and near.maximumScale() == 0
    assert near.minimumScale() == pytest.approx(ell.minimumScale()) and far.maximumScale() == near.minimumScale()
    assert {r.filterExpression().split("=")[-1].strip().strip("'") for r in near.children()} >= {"tie", "full"}
    assert all('"sx"' in r.filterExpression() for r in far.children()) and len(far.children()) >= 2
    photos = layers[str(tmp_path / "photos.gpkg")]
    assert photos.renderer().type() == "graduatedSymbol" and '"sX"' in photos.renderer().classAttribute()
    assert len(photos.renderer().ranges()) >= 2
    assert ell.renderer().symbol().symbolLayer(0).brushStyle() == 0   # Qt.NoBrush: outline only
    res = next(lyr for src, lyr in layers.items() if src.startswith(str(tmp_path / "residuals")))
    assert res.renderer().type() == "categorizedSymbol" and res.renderer().classAttribute() == "flag"
    project.clear()


def test_layers_of_one_geopackage_given_as_ogr_uris_load_once_each_without_a_warning(qgis_app, block, tmp_path):
    """The Processing dialog's "Save to GeoPackage" gives ogr:dbname=... table=... destinations:
    after the run each layer is loaded once from the GeoPackage, and Processing reports no layer
    as "not correctly generated" (the given URI is not a layer it can load)."""
    from qgis.core import QgsProcessingFeedback

    class Errors(QgsProcessingFeedback):
        def __init__(self):
            super().__init__()
            self.errors = []

        def reportError(self, error, fatalError=False):
            self.errors.append(error)
    sim, _ = block
    g = str(tmp_path / "adj.gpkg")
    tables = {"OUTPUT_POINTS": "points", "OUTPUT_ELLIPSES": "ellipses", "OUTPUT_PHOTOS": "photos",
              "OUTPUT_RESIDUALS": "residuals"}
    feedback = Errors()
    _, project = run_and_load(sim, {k: f"ogr:dbname='{g}' table=\"{t}\" (geom)" for k, t in tables.items()},
                              feedback)
    sources = sorted(lyr.source() for lyr in project.mapLayers().values())
    assert sources == sorted(f"{g}|layername={t}" for t in tables.values())
    assert all(lyr.featureCount() > 0 for lyr in project.mapLayers().values())
    assert not [e for e in feedback.errors if "not correctly generated" in e], feedback.errors
    project.clear()


def test_automatic_enlargement_follows_the_point_spacing_and_the_layer_names_say_it(qgis_app, block, tmp_path):
    """With the automatic enlargement the median 95 % ellipse is drawn at most half as long as the
    median distance between neighbouring points (computed here from the points layer, by brute
    force) and, rounded down to 1, 2 or 5 x 10^n, more than a fifth of it; the loaded layers'
    names say the confidence and the enlargements used, and the run (the photos layer's name)."""
    sim, _ = block
    out, project = run_and_load(sim, {"OUTPUT_POINTS": str(tmp_path / "points.gpkg"),
                                      "OUTPUT_ELLIPSES": str(tmp_path / "ellipses.gpkg"),
                                      "OUTPUT_RESIDUALS": str(tmp_path / "residuals.gpkg")})
    scale = out["ELLIPSE_SCALE_USED"]
    rows, _ = layer_rows(out["OUTPUT_POINTS"])
    xy = np.array([[r["X"], r["Y"]] for r in rows])
    d = np.linalg.norm(xy[:, None] - xy[None], axis=2)
    np.fill_diagonal(d, np.inf)
    spacing = np.median(d.min(axis=1))                   # UTM metres: within 0.1 % of the ground's
    drawn = 2 * np.sqrt(-2 * np.log(0.05)) * np.median([r["ellipse_a"] for r in rows]) * scale
    assert 0.5 * spacing / 2.5 * 0.999 < drawn <= 0.5 * spacing * 1.001
    assert f"{scale:.0f}"[0] in "125" and set(f"{scale:.0f}"[1:]) <= {"0"}
    names = sorted(lyr.name() for lyr in project.mapLayers().values())
    ell = [n for n in names if n.startswith("Error ellipses")]
    assert len(ell) == 1 and ell[0].startswith(f"Error ellipses 95 %, x{scale:.0f} (")
    res = [n for n in names if n.startswith("Residuals (images x")]
    assert len(res) == 1
    run = ell[0][ell[0].index("(") + 1:-1]
    assert run.split()[0] == os.path.splitext(os.path.basename(sim["OUTPUT_PHOTOS"]))[0]
    assert all(n.endswith(f"({run})") for n in names), names
    # ellipses and residual lines drawn down to the scale where neighbouring points are 1.5 mm
    # apart (rounded down to 1, 2, 5 x 10^n); the points at every scale
    raw = spacing / 0.0015
    e = 10 ** np.floor(np.log10(raw))
    expected = max(m * e for m in (1, 2, 5) if m * e <= raw)
    by_name = {lyr.name(): lyr for lyr in project.mapLayers().values()}
    for name in ell + res:
        lyr = by_name[name]
        assert lyr.hasScaleBasedVisibility() and lyr.minimumScale() == pytest.approx(expected, rel=2e-3)
    pts = next(lyr for n, lyr in by_name.items() if n.startswith("Adjusted points"))
    assert not pts.hasScaleBasedVisibility()
    # every flag of the residual layer has a colour of its own in the legend
    resid = by_name[res[0]]
    colours = [c.symbol().color().name() for c in resid.renderer().categories()]
    assert len(colours) == len(set(colours)) == 6
    project.clear()


def test_the_state_is_written_beside_the_points_when_not_given_and_never_over_an_input(run, block, tmp_path):
    """Without OUTPUT_STATE the adjustment writes its state beside the adjusted points
    (adj.gpkg -> adj.seqstate), a state the update reads; an update whose default would be its
    own input state leaves that file as it was and writes none."""
    from engine.files.state_file import load_state, state_problem
    sim, _ = block
    out = run("seqadjust:blockadjustment", {
        "CAMERAS": sim["OUTPUT_CAMERAS"], "PHOTOS": sim["OUTPUT_PHOTOS"], "MEASUREMENTS": sim["OUTPUT_MEASUREMENTS"],
        "CONTROL": sim["OUTPUT_CONTROL"], "OUTPUT_POINTS": str(tmp_path / "adj.gpkg")})
    state = tmp_path / "adj.seqstate"
    assert out["OUTPUT_STATE"] == str(state) and state.exists()
    assert len(state_problem(load_state(str(state))).points.ids) == len(layer_rows(out["OUTPUT_POINTS"])[0])
    before = hashlib.sha256(state.read_bytes()).hexdigest()
    upd = run("seqadjust:updateadjustment", {"STATE": str(state), "OUTPUT_POINTS": str(tmp_path / "adj.gpkg")})
    assert not upd.get("OUTPUT_STATE")
    assert hashlib.sha256(state.read_bytes()).hexdigest() == before
    upd = run("seqadjust:updateadjustment", {"STATE": str(state), "OUTPUT_POINTS": str(tmp_path / "upd.gpkg")})
    assert upd["OUTPUT_STATE"] == str(tmp_path / "upd.seqstate") and (tmp_path / "upd.seqstate").exists()


def test_block_with_geodetic_observations(run, tmp_path):
    """simulateblock with geodetic observations, adjusted with them: one residual row per
    geodetic observation in its unit, survey points, and sigma0 from all residuals."""
    sim = simulate(run, tmp_path / "sim", CRS="EPSG:32633", CENTRE="820000,5500000 [EPSG:32633]",
                   N_SLOPE_DISTANCE=10, N_ZENITH=10, N_HEIGHT_DIFFERENCE=8, N_DIRECTION=4,
                   N_AZIMUTH=4, N_ANGLE=4, N_HORIZONTAL_DISTANCE=6, GEODETIC_POINTS=20,
                   OUTPUT_GEODETIC=str(tmp_path / "sim" / "geodetic.csv"))
    res = adjust(run, sim, tmp_path / "adj", GEODETIC=sim["OUTPUT_GEODETIC"],
                 OUTPUT_RELATIVE_ELLIPSES=str(tmp_path / "adj" / "relative.gpkg"))
    geo, _ = layer_rows(sim["OUTPUT_GEODETIC"])
    # relative ellipses: the adjusted distance is at least as precise as its observation
    rel = {(r["point_a"], r["point_b"]): r for r in layer_rows(res["OUTPUT_RELATIVE_ELLIPSES"])[0]}
    assert len(rel) >= 10
    for g in geo:
        if g["kind"] == "slope_distance":
            r = rel.get(tuple(sorted((g["station"], g["target"]))))
            sigma = float(g["sigma"]) + float(g["sigma_ppm"] or 0) * 1e-6 * abs(float(g["value"]))
            assert r is not None and r["s_distance"] <= sigma * res["SIGMA0"] * 1.0001   # scaled by sigma0
            assert abs(r["distance"] - float(g["value"])) < 0.5       # slope distance vs chord
    rows, _ = layer_rows(res["OUTPUT_RESIDUALS"])
    grows = [r for r in rows if r["type"] == "geodetic"]
    assert len(grows) == len(geo) >= 46
    sig = {g["obs_id"]: float(g["sigma"]) + float(g["sigma_ppm"] or 0) * 1e-6 * abs(float(g["value"]))
           if g["kind"].endswith("distance") else float(g["sigma"]) for g in geo}
    assert all(r["unit"] in ("m", "gon") for r in grows)
    geo_vtpv = sum((float(r["residual"]) / sig[r["obs_id"]]) ** 2 for r in grows)
    meas, _ = layer_rows(sim["OUTPUT_MEASUREMENTS"])
    s = {f"{m['photo_id']}/{m['point_id']}": float(m["sigma"]) for m in meas}
    ctrl = {c["point_id"]: c for c in layer_rows(sim["OUTPUT_CONTROL"])[0]}
    vtpv = geo_vtpv
    for r in rows:
        if r["type"] == "image":
            vtpv += (float(r["vx"]) ** 2 + float(r["vy"]) ** 2) / s[r["key"]] ** 2
        elif r["type"].startswith("control") and r["type"] != "control check":
            c = ctrl[r["point_id"]]
            if c["kind"] in ("full", "horizontal"):
                vtpv += (float(r["vE"]) ** 2 + float(r["vN"]) ** 2) / float(c["sigma_xy"]) ** 2
            if c["kind"] in ("full", "vertical"):
                vtpv += float(r["vU"]) ** 2 / float(c["sigma_z"]) ** 2
    assert res["SIGMA0"] ** 2 == pytest.approx(vtpv / res["DOF"], rel=1e-6)
    assert geo_vtpv > 0
    report = Path(res["OUTPUT_REPORT"]).read_text(encoding="utf-8")
    assert "Geodetic observations" in report and "slope_distance" in report


def test_residual_layer_quality_fields_and_a_planted_blunder(run, block, tmp_path):
    """The residual layer's redundancy, w, tau, mdb, flag: a measurement made 40 micrometres
    wrong is flagged suspect with the largest |w|; the redundancy numbers sum to the degrees of
    freedom; the report has the global test."""
    sim, base = block
    rows, _ = layer_rows(base["OUTPUT_RESIDUALS"])
    assert {"redundancy", "w", "tau", "mdb", "test_2d", "flag"} <= set(rows[0])
    red = sum(float(r["redundancy"]) for r in rows if r["redundancy"] not in (None, "") and r["flag"] != "off")
    assert red == pytest.approx(base["DOF"], rel=1e-6)
    assert base["GLOBAL_TEST_PASSED"] == 1
    path, key = planted_blunder(sim["OUTPUT_MEASUREMENTS"], tmp_path / "blunder.csv", 0.040, min_rays=5)
    res = adjust(run, sim, tmp_path / "adj", MEASUREMENTS=path)
    out, _ = layer_rows(res["OUTPUT_RESIDUALS"])
    worst = max((r for r in out if r["w"] not in (None, "")), key=lambda r: abs(float(r["w"])))
    assert worst["key"] == key and worst["flag"] == "suspect" and res["SUSPECTS"] >= 1
    assert abs(float(worst["w"])) > 3.29
    report = Path(res["OUTPUT_REPORT"]).read_text(encoding="utf-8")
    assert "Global test" in report and key in report
    # eliminated by data snooping: rejected with its reason, inactive, the rest clean
    res2 = adjust(run, sim, tmp_path / "snoop", MEASUREMENTS=path, BLUNDERS=2)
    out2, _ = layer_rows(res2["OUTPUT_RESIDUALS"])
    row = next(r for r in out2 if r["key"] == key)
    assert row["flag"] == "rejected" and "data snooping" in row["reason"] and not row["active"] in (True, "1", "true")
    assert res2["REJECTED"] >= 1 and res2["DOF"] == res["DOF"] - 2 * res2["REJECTED"]
    report2 = Path(res2["OUTPUT_REPORT"]).read_text(encoding="utf-8")
    assert "Rejected observations" in report2


def test_variance_components_through_the_algorithm(run, tmp_path):
    """VARIANCE_COMPONENTS: a block whose image noise is twice its stated sigma gets an image
    factor of about 2 in the log and the report, and sigma0 about 1."""
    import csv
    sim = simulate(run, tmp_path / "sim", CRS="EPSG:32632", CENTRE="500000,5000000 [EPSG:32632]",
                   IMAGE_NOISE=0.010)
    with open(sim["OUTPUT_MEASUREMENTS"], newline="", encoding="utf-8") as fh:
        meas = list(csv.DictReader(fh))
    for m in meas:
        m["sigma"] = "0.005"
    path = tmp_path / "stated.csv"
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(meas[0]))
        w.writeheader()
        w.writerows(meas)
    res = adjust(run, sim, tmp_path / "adj", MEASUREMENTS=str(path), VARIANCE_COMPONENTS=True)
    assert abs(res["SIGMA0"] - 1) < 0.05
    report = Path(res["OUTPUT_REPORT"]).read_text(encoding="utf-8")
    assert "Variance components" in report
    import re
    f = float(re.search(r"camera CAM1</td><td>([0-9.]+)</td>", report).group(1))
    assert abs(f / 2 - 1) < 0.1


def test_control_cross_validation_output(run, block, tmp_path):
    """CROSS_VALIDATION: one row per active control point with discrepancies within a few of
    their predicted sigmas (simulated control), and a report section."""
    sim, _ = block
    out = str(tmp_path / "cv.csv")
    res = adjust(run, sim, tmp_path / "adj", CROSS_VALIDATION=True, OUTPUT_CROSS_VALIDATION=out)
    rows, _ = layer_rows(res["OUTPUT_CROSS_VALIDATION"])
    ctrl = [c for c in layer_rows(sim["OUTPUT_CONTROL"])[0] if c["kind"] != "check"]
    assert len(rows) == len(ctrl) and all(r["status"] == "ok" for r in rows)
    assert max(float(r["max_ratio"]) for r in rows) < 4.5
    assert "Control cross-validation" in Path(res["OUTPUT_REPORT"]).read_text(encoding="utf-8")


def test_covariance_export_agrees_with_the_layers(run, block, tmp_path):
    """OUTPUT_COVARIANCE of a photo and two points: its diagonal gives the photo layer's sX and
    s_omega and the point layer's sz; correlations are 1 on the diagonal and within [-1, 1]."""
    import csv
    sim, base = block
    pts = {r["point_id"]: r for r in layer_rows(base["OUTPUT_POINTS"])[0]}
    photos = {r["photo_id"]: r for r in layer_rows(base["OUTPUT_PHOTOS"])[0]}
    pid = sorted(pts)[:2]
    phid = sorted(photos)[3]
    out = str(tmp_path / "cov.csv")
    res = adjust(run, sim, tmp_path / "adj", COVARIANCE_OF=",".join([phid] + pid), OUTPUT_COVARIANCE=out)
    with open(res["OUTPUT_COVARIANCE"], newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == (6 + 3 * 2) ** 2
    diag = {r["row"]: float(r["covariance"]) for r in rows if r["row"] == r["column"]}
    assert abs(diag[f"{phid}:X"] ** 0.5 / photos[phid]["sX"] - 1) < 1e-6
    assert abs(diag[f"{phid}:omega"] ** 0.5 / photos[phid]["s_omega"] - 1) < 1e-6
    for p in pid:
        assert abs(diag[f"{p}:U"] ** 0.5 / pts[p]["sz"] - 1) < 1e-6
    corr = [float(r["correlation"]) for r in rows]
    assert all(-1 - 1e-9 <= c <= 1 + 1e-9 for c in corr)
    assert all(abs(float(r["correlation"]) - 1) < 1e-9 for r in rows if r["row"] == r["column"])


def _relative_from_export(path, a, b):
    """Q_aa + Q_bb - Q_ab - Q_ba (E, N, U) of points ``a`` and ``b`` from an OUTPUT_COVARIANCE CSV."""
    import csv
    with open(path, newline="", encoding="utf-8") as fh:
        cov = {(row["row"], row["column"]): float(row["covariance"]) for row in csv.DictReader(fh)}
    q = np.zeros((3, 3))
    for i, ci in enumerate("ENU"):
        for j, cj in enumerate("ENU"):
            q[i, j] = (cov[(f"{a}:{ci}", f"{a}:{cj}")] + cov[(f"{b}:{ci}", f"{b}:{cj}")]
                       - cov[(f"{a}:{ci}", f"{b}:{cj}")] - cov[(f"{b}:{ci}", f"{a}:{cj}")])
    return q


def test_relative_ellipses_of_neighbours_agree_with_the_covariance_export(run, block, tmp_path):
    """Relative ellipses of neighbours sharing photos; for one pair the standard deviation of
    the distance equals that from the exported full covariance of the two points."""
    sim, base = block
    rel_path = str(tmp_path / "rel.gpkg")
    res = adjust(run, sim, tmp_path / "a", OUTPUT_RELATIVE_ELLIPSES=rel_path)
    rel = [r for r in layer_rows(res["OUTPUT_RELATIVE_ELLIPSES"])[0] if r["relation"] == "photos"]
    assert len(rel) > 50
    r = rel[len(rel) // 2]
    a, b = r["point_a"], r["point_b"]
    res2 = adjust(run, sim, tmp_path / "b", COVARIANCE_OF=f"{a},{b}", OUTPUT_COVARIANCE=str(tmp_path / "c.csv"))
    q = _relative_from_export(res2["OUTPUT_COVARIANCE"], a, b)
    pts = {p["point_id"]: p for p in layer_rows(res["OUTPUT_POINTS"])[0]}
    d = np.array([pts[b]["X"] - pts[a]["X"], pts[b]["Y"] - pts[a]["Y"], pts[b]["Z"] - pts[a]["Z"]])
    u = d / np.linalg.norm(d)
    # the horizontal trace a^2 + b^2 does not depend on the axes (grid or level: they differ
    # by the meridian convergence, 1.8 degrees here)
    assert abs(np.sqrt(q[0, 0] + q[1, 1]) / np.hypot(r["a"], r["b"]) - 1) < 1e-6
    assert 0.9 < np.sqrt(u @ q @ u) / r["s_distance"] < 1.1


def _check_point_z2(sim, res):
    """(the adjusted points' rows, the squared normalized errors of the check points' X, Y, Z
    against the truth)."""
    pts, _ = layer_rows(res["OUTPUT_POINTS"])
    truth = _by_id(layer_rows(sim["OUTPUT_TRUE_POINTS"])[0], "point_id")
    return pts, [((float(r[c]) - float(truth[str(r["point_id"])][c])) / float(r[s])) ** 2
                 for r in pts if r["kind"] == "check" for c, s in (("X", "sx"), ("Y", "sy"), ("Z", "sz"))]


@pytest.mark.parametrize("model,lens", [
    (1, {"K1": 5e-7, "K2": -1e-11, "P1": 1e-6, "P2": -1e-6, "B1": 1e-4}),
    (2, {"K1": -0.1, "K2": 0.03, "K3": -0.005, "P1": 1e-3, "P2": -2e-3, "B1": 0.02, "B2": 0.01})])
def test_calibrated_lens_from_simulation_to_adjustment(run, tmp_path, model, lens):
    """simulateblock with a distorted lens and an offset principal point writes the lens into
    the cameras table; blockadjustment reads it: sigma0 within the chi-square bounds of its
    degrees of freedom, check points within those of their ellipses, the lens in the report."""
    sim = simulate(run, tmp_path / "sim", CHECK_POINTS=12, CRS="EPSG:32632", CENTRE="690000,5300000 [EPSG:32632]",
                   DISTORTION_MODEL=model, PRINCIPAL_POINT_X=0.012, PRINCIPAL_POINT_Y=-0.021, **lens)
    cams, _ = layer_rows(sim["OUTPUT_CAMERAS"])
    assert str(cams[0]["distortion_model"]) == ("brown", "opencv")[model - 1]
    assert abs(float(cams[0]["k1"]) - lens["K1"]) < 1e-15 and abs(float(cams[0]["x0_mm"]) - 0.012) < 1e-12
    res = adjust(run, sim, tmp_path / "adj")
    lo, hi = chi2.ppf([0.0005, 0.9995], res["DOF"])
    assert lo < res["SIGMA0"] ** 2 * res["DOF"] < hi
    pts, z2 = _check_point_z2(sim, res)
    lo, hi = chi2.ppf([0.0005, 0.9995], len(z2))
    assert len(z2) == 36 and lo < sum(z2) < hi
    report = Path(res["OUTPUT_REPORT"]).read_text(encoding="utf-8")
    assert ("brown: k1 5e-07" if model == 1 else "opencv: k1 -0.1") in report


def test_gnss_and_imu_from_simulation_to_adjustment(run, tmp_path):
    """simulateblock with GNSS (lever arm) and IMU on every photo and control in the corners only;
    blockadjustment: sigma0 within its chi-square bounds, check points within theirs, the photos
    layer with GNSS/IMU residuals, one residual row per GNSS and IMU observation with its key,
    redundancy and w, the GNSS section in the report."""
    sim = simulate(run, tmp_path / "sim", CHECK_POINTS=12, CRS="EPSG:32632", CENTRE="690000,5300000 [EPSG:32632]",
                   CONTROL_LAYOUT=3, GNSS_SIGMA_XY=0.05, GNSS_SIGMA_Z=0.08, LEVER_X=0.1, LEVER_Y=-0.2,
                   LEVER_Z=1.4, IMU_SIGMA=0.005)
    res = adjust(run, sim, tmp_path / "adj")
    lo, hi = chi2.ppf([0.0005, 0.9995], res["DOF"])
    assert lo < res["SIGMA0"] ** 2 * res["DOF"] < hi
    pts, z2 = _check_point_z2(sim, res)
    # one block's check points share its GNSS-borne shift and tilt: their errors are correlated,
    # so each component on its own (the chi-square of many blocks is the engine test's)
    assert len(z2) == 36 and max(z2) < 4.0 ** 2
    assert sum(1 for r in pts if r["kind"] == "full") == 4
    photos, _ = layer_rows(res["OUTPUT_PHOTOS"])
    assert len(photos) == 18 and all(abs(float(r["gnss_vU"])) < 0.5 and abs(float(r["imu_v_kappa"])) < 0.05
                                     for r in photos)
    rows, _ = layer_rows(res["OUTPUT_RESIDUALS"])
    gnss = [r for r in rows if r["type"] == "gnss"]
    imu = [r for r in rows if r["type"] == "imu"]
    assert len(gnss) == len(imu) == 18
    assert all(str(r["key"]).startswith("GNSS:") and 0 < float(r["redundancy"]) < 3 for r in gnss)
    assert all(str(r["key"]).startswith("IMU:") and str(r["unit"]) == "deg" for r in imu)
    assert abs(sum(float(r["redundancy"]) for r in rows if r["redundancy"] not in (None, "")
                   and r["redundancy"] == r["redundancy"]) - res["DOF"]) < 1e-3 * res["DOF"]
    report = Path(res["OUTPUT_REPORT"]).read_text(encoding="utf-8")
    assert "GNSS and IMU" in report and "GNSS residuals per strip" in report
    assert all(f"<td class='l'>S{s}</td><td>6</td>" in report for s in (1, 2, 3))


def test_self_calibration_from_simulation_to_adjustment(run, tmp_path):
    """simulateblock with a distorted lens, a principal point offset and a focal length error,
    CALIBRATE naming them; blockadjustment estimates them: every estimated parameter of the
    cameras output within 4 of its standard deviations of the true camera, sigma0 within its
    chi-square bounds, the report with the calibration and its correlation matrix; the state
    updated sequentially (one measurement off) keeps the calibration, two fewer dof."""
    sim = simulate(run, tmp_path / "sim", CHECK_POINTS=12, CRS="EPSG:32632", CENTRE="690000,5300000 [EPSG:32632]",
                   RELIEF=150, DISTORTION_MODEL=1, K1=1e-8, P1=1e-7, P2=-1e-7, PRINCIPAL_POINT_X=0.010,
                   PRINCIPAL_POINT_Y=-0.010, FOCAL_ERROR=0.020, CALIBRATE="focal x0 y0 k1 p1 p2",
                   OUTPUT_TRUE_CAMERA=str(tmp_path / "sim" / "true_camera.gpkg"))
    cams, _ = layer_rows(sim["OUTPUT_CAMERAS"])
    assert cams[0]["calibrate"] == "focal x0 y0 k1 p1 p2" and float(cams[0]["k1"]) == 0.0
    truth = layer_rows(sim["OUTPUT_TRUE_CAMERA"])[0][0]
    state = str(tmp_path / "adj.seqstate")
    res = adjust(run, sim, tmp_path / "adj", OUTPUT_CAMERAS=str(tmp_path / "cameras.csv"), OUTPUT_STATE=state)
    lo, hi = chi2.ppf([0.0005, 0.9995], res["DOF"])
    assert lo < res["SIGMA0"] ** 2 * res["DOF"] < hi
    rows, _ = layer_rows(res["OUTPUT_CAMERAS"])
    est = {r["parameter"]: r for r in rows if str(r["estimated"]).lower() in ("true", "1")}
    assert set(est) == {"focal", "x0", "y0", "k1", "p1", "p2"} and len(rows) == 17   # Ebner's rows only with ap_model ebner12
    column = {"focal": "focal_mm", "x0": "x0_mm", "y0": "y0_mm"}
    for name, r in est.items():
        assert abs(float(r["value"]) - float(truth[column.get(name, name)])) < 4 * float(r["sd"]), name
    report = Path(res["OUTPUT_REPORT"]).read_text(encoding="utf-8")
    assert "Cameras (self-calibrated)" in report and "Correlations of the camera parameters" in report
    many = {str(r["point_id"]) for r in layer_rows(res["OUTPUT_POINTS"])[0] if int(r["n_rays"]) >= 5}
    key = next(str(r["key"]) for r in layer_rows(res["OUTPUT_RESIDUALS"])[0]
               if r["type"] == "image" and str(r["point_id"]) in many)
    upd = run("seqadjust:updateadjustment", {"STATE": state, "DEACTIVATE": key,
                                             "OUTPUT_POINTS": str(tmp_path / "u.gpkg"),
                                             "OUTPUT_CAMERAS": str(tmp_path / "u_cameras.csv")})
    assert upd["DOF"] == res["DOF"] - 2
    urows = {r["parameter"]: r for r in layer_rows(upd["OUTPUT_CAMERAS"])[0]}
    for name, r in est.items():     # one measurement of 3000 moves a parameter by a fraction of its sd
        assert abs(float(urows[name]["value"]) - float(r["value"])) < 0.2 * float(r["sd"]), name


def test_gnss_strip_corrections_and_boresight_from_simulation_to_adjustment(run, tmp_path):
    """simulateblock with GNSS strip shifts and drifts and an IMU boresight; blockadjustment with
    GNSS_CORRECTIONS shift_drift and calibrate boresight: sigma0 within its chi-square bounds, the
    boresight of the cameras output within 4 sd of the truth, the strips' corrections in the
    report; without the corrections the global test fails."""
    sim = simulate(run, tmp_path / "sim", CHECK_POINTS=12, CRS="EPSG:32632", CENTRE="690000,5300000 [EPSG:32632]",
                   CONTROL_LAYOUT=3, GNSS_SIGMA_XY=0.05, GNSS_SIGMA_Z=0.08, LEVER_Z=1.4, IMU_SIGMA=0.005,
                   GNSS_STRIP_SHIFT=0.3, GNSS_STRIP_DRIFT=0.1, BORESIGHT_X=0.05, BORESIGHT_Y=-0.03,
                   BORESIGHT_Z=0.08, CALIBRATE="boresight",
                   OUTPUT_TRUE_CAMERA=str(tmp_path / "sim" / "true_camera.gpkg"))
    truth = layer_rows(sim["OUTPUT_TRUE_CAMERA"])[0][0]
    res = adjust(run, sim, tmp_path / "adj", GNSS_CORRECTIONS=2, OUTPUT_CAMERAS=str(tmp_path / "cameras.csv"))
    lo, hi = chi2.ppf([0.0005, 0.9995], res["DOF"])
    assert lo < res["SIGMA0"] ** 2 * res["DOF"] < hi
    rows = {r["parameter"]: r for r in layer_rows(res["OUTPUT_CAMERAS"])[0]}
    for c in "xyz":
        r = rows[f"boresight_{c}"]
        assert r["unit"] == "deg" and abs(float(r["value"]) - float(truth[f"boresight_{c}"])) < 4 * float(r["sd"])
    report = Path(res["OUTPUT_REPORT"]).read_text(encoding="utf-8")
    assert "GNSS corrections per strip (estimated)" in report and report.count("drift_U") == 3
    plain = adjust(run, sim, tmp_path / "plain", CAMERAS=sim["OUTPUT_TRUE_CAMERA"])
    assert plain["SIGMA0"] ** 2 * plain["DOF"] > chi2.ppf(0.9995, plain["DOF"])


@pytest.mark.parametrize("ap_model, base, letter, count", [("ebner12", "76", "e", 12), ("gruen44", "92", "g", 44)])
def test_additional_parameters_through_blockadjustment(run, tmp_path, ap_model, base, letter, count):
    """A cameras table with ap_model ebner12 or gruen44, ap_base and calibrate `focal x0 y0` and
    the set's parameters but its last (given in its field, held; the first with an a-priori
    sigma in sigma_<name>), on a block whose images carry no such errors: the cameras output
    lists the others estimated, each within 4 of its standard deviations of 0, the last held
    at its given value, the first with its prior; the report names them. (Grün's g1..g44 come
    from fields of their names, without a field parameter each.)"""
    import csv
    sim = simulate(run, tmp_path / "sim", CHECK_POINTS=12, CRS="EPSG:32632", CENTRE="690000,5300000 [EPSG:32632]",
                   RELIEF=150, POINTS_PER_PHOTO=40)
    with open(sim["OUTPUT_CAMERAS"], newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    names = [f"{letter}{i}" for i in range(1, count + 1)]
    given = "0.0001" if letter == "g" else "1e-12"
    for r in rows:
        r.update({"ap_model": ap_model, "ap_base": base, "calibrate": " ".join(["focal x0 y0"] + names[:-1]),
                  names[-1]: given, f"sigma_{names[0]}": "0.05"})
    path = tmp_path / "cameras_ap.csv"
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    res = adjust(run, sim, tmp_path / "adj", CAMERAS=str(path), OUTPUT_CAMERAS=str(tmp_path / "cameras.csv"))
    cams = {r["parameter"]: r for r in layer_rows(res["OUTPUT_CAMERAS"])[0]}
    estimated = [cams[n] for n in names[:-1]]
    assert all(str(r["estimated"]).lower() in ("true", "1") for r in estimated)
    assert all(abs(float(r["value"])) < 4 * float(r["sd"]) for r in estimated)
    held = cams[names[-1]]
    assert str(held["estimated"]).lower() in ("false", "0") and float(held["value"]) == float(given)
    assert float(cams[names[0]]["prior_sigma"]) == 0.05
    other = "g" if letter == "e" else "e"
    assert f"{other}1" not in cams      # the other set's rows are not listed
    assert f"CAM1:{names[-2]}" in Path(res["OUTPUT_REPORT"]).read_text(encoding="utf-8")


def test_family_wise_critical_values_through_blockadjustment(run, tmp_path):
    """blockadjustment's default TEST_RULE (family-wise) tests each observation at Šidák's level
    for ALPHA_FAMILY over the block's tested components: its report names the rule and the
    critical |w| (above the per-test 3.291 of alpha 0.001), the residual layer flags suspect
    the rows above it (or above the 2D critical value at the same level) and no other; TEST_RULE
    per test gives 3.291; the state carries the rule to updateadjustment."""
    from scipy.stats import chi2 as chi2_dist, norm
    sim = simulate(run, tmp_path / "sim", CHECK_POINTS=12, CRS="EPSG:32632", CENTRE="690000,5300000 [EPSG:32632]")
    state = str(tmp_path / "fam.seqstate")
    fam = adjust(run, sim, tmp_path / "fam", OUTPUT_STATE=state)
    per = adjust(run, sim, tmp_path / "per", TEST_RULE=1)
    text = Path(fam["OUTPUT_REPORT"]).read_text(encoding="utf-8")
    assert "family-wise (Šidák)" in text and "per test (Baarda)" in Path(per["OUTPUT_REPORT"]).read_text(encoding="utf-8")
    import re
    rows = layer_rows(fam["OUTPUT_RESIDUALS"])[0]
    a = float(re.search(r"Alpha \(each observation test\)</td><td>([^<]+)<", text).group(1))
    crit = float(re.search(r"Critical \|w\|</td><td>([^<]+)<", text).group(1))
    assert crit == pytest.approx(norm.ppf(1 - a / 2), abs=2e-3)
    # Šidák's level over the tested components: two per image measurement, the weighted
    # components of the control rows (full 3, vertical 1; check points none)
    comps = {"image": 2, "control full": 3, "control vertical": 1, "control planimetric": 2, "control check": 0}
    n = sum(comps[r["type"]] for r in rows if r["flag"] != "off")
    assert a == pytest.approx(1 - (1 - 0.05) ** (1 / n), rel=1e-3) and crit > 4.0
    # the 2D test has 2 degrees of freedom, or 1 for a ray with one redundant direction
    crit_1, crit_2 = chi2_dist.ppf(1 - a, 1), chi2_dist.ppf(1 - a, 2)
    def number(v):
        return None if v in (None, "") else float(v)
    tested = 0
    for r in rows:
        w, t2 = number(r["w"]), number(r["test_2d"])
        if r["flag"] in ("off", "check") or w is None:
            continue
        tested += 1
        if r["flag"] == "suspect":
            assert abs(w) > crit or (t2 is not None and t2 > crit_1), r
        else:
            assert abs(w) <= crit and (t2 is None or t2 <= crit_2), r
    assert tested > 450
    upd = run("seqadjust:updateadjustment", {"STATE": state, "OUTPUT_POINTS": str(tmp_path / "u.gpkg"),
                                             "OUTPUT_REPORT": str(tmp_path / "u.html")})
    assert "family-wise (Šidák)" in Path(upd["OUTPUT_REPORT"]).read_text(encoding="utf-8")


def test_monte_carlo_critical_value_through_blockadjustment(run, tmp_path):
    """TEST_RULE Monte Carlo with MC_DRAWS 500: the report gives the Monte Carlo critical value
    with its band and time, below Šidák's for the same block (the tests are correlated), and
    the per-test level of the report is the one whose critical |w| it is; updateadjustment
    from the state with the same rule draws the same value within the bands."""
    import re
    from scipy.stats import norm
    sim = simulate(run, tmp_path / "sim", CHECK_POINTS=12, CRS="EPSG:32632", CENTRE="690000,5300000 [EPSG:32632]")
    state = str(tmp_path / "mc.seqstate")
    mc = adjust(run, sim, tmp_path / "mc", TEST_RULE=2, MC_DRAWS=500, OUTPUT_STATE=state)
    fam = adjust(run, sim, tmp_path / "fam")
    text = Path(mc["OUTPUT_REPORT"]).read_text(encoding="utf-8")
    c, lo, hi = (float(x) for x in re.search(
        r"Monte Carlo critical value</td><td>([0-9.]+) \(95 %: ([0-9.]+) - ([0-9.]+);", text).groups())
    assert lo <= c <= hi
    a = float(re.search(r"Alpha \(each observation test\)</td><td>([^<]+)<", text).group(1))
    assert norm.ppf(1 - a / 2) == pytest.approx(c, abs=2e-3)
    sidak = float(re.search(r"Critical \|w\|</td><td>([^<]+)<",
                            Path(fam["OUTPUT_REPORT"]).read_text(encoding="utf-8")).group(1))
    assert 3.0 < c < sidak
    # updateadjustment draws its own through the sequential block's factorization: the same
    # block, the same value within the bands
    upd = run("seqadjust:updateadjustment", {"STATE": state, "OUTPUT_POINTS": str(tmp_path / "u.gpkg"),
                                             "OUTPUT_REPORT": str(tmp_path / "u.html"), "TEST_RULE": 2,
                                             "MC_DRAWS": 500})
    utext = Path(upd["OUTPUT_REPORT"]).read_text(encoding="utf-8")
    uc, ulo, uhi = (float(x) for x in re.search(
        r"Monte Carlo critical value</td><td>([0-9.]+) \(95 %: ([0-9.]+) - ([0-9.]+);", utext).groups())
    assert abs(uc - c) < (hi - lo) + (uhi - ulo)


def test_report_timings_show_the_solver_as_part_of_the_engine_step(block):
    """The report's timings: the solver's own steps follow the engine step they belong to, each
    no longer than it (the report said 'total 0.055 s' above 'adjustment (engine) 0.067 s')."""
    import re
    _, res = block
    with open(res["OUTPUT_REPORT"], encoding="utf-8") as fh:
        page = fh.read()
    table = page[page.index("<h2>Timings</h2>"):].split("</table>")[0]
    rows = [(re.sub("<[^>]+>", "", a).strip(), float(b)) for a, b in
            re.findall(r"<tr><td[^>]*>(.*?)</td><td[^>]*>([0-9.]+)</td></tr>", table)]
    labels = [r[0] for r in rows]
    engine = labels.index("adjustment (engine)")
    parts = [r for r in rows if r[0].startswith("... of which the solver")]
    assert len(parts) == 4 and labels[engine + 1:engine + 5] == [p[0] for p in parts]
    assert all(t <= rows[engine][1] + 1e-9 for _, t in parts)
    assert labels[0] == "reading tables (QGIS)" and labels[-1] == "writing layers (QGIS)"


def test_precision_map_is_a_georeferenced_raster_of_the_points_sigmas(qgis_app, block, tmp_path):
    """OUTPUT_PRECISION_MAP: a two-band GeoTIFF in the block's CRS whose cell at each adjusted
    point holds about that point's horizontal and vertical standard deviation (the median ratio
    within 10 %), no data away from the points, loaded with a colour ramp and a name that says it."""
    from osgeo import gdal
    from qgis.core import QgsRasterLayer
    sim, _ = block
    tif = tmp_path / "precision.tif"
    out, project = run_and_load(sim, {"OUTPUT_POINTS": str(tmp_path / "points.gpkg"), "OUTPUT_PRECISION_MAP": str(tif)})
    assert out["OUTPUT_PRECISION_MAP"] == str(tif)
    ds = gdal.Open(str(tif))
    assert ds.RasterCount == 2 and "32632" in ds.GetProjection()
    x0, dx, _, y0, _, dy = ds.GetGeoTransform()
    bands = [ds.GetRasterBand(b).ReadAsArray() for b in (1, 2)]
    rows, _ = layer_rows(out["OUTPUT_POINTS"])
    ratios_h, ratios_v = [], []
    for r in rows:
        i, j = int((r["Y"] - y0) / dy), int((r["X"] - x0) / dx)
        h, v = bands[0][i, j], bands[1][i, j]
        if np.isfinite(h):
            ratios_h.append(h / np.hypot(r["sx"], r["sy"]))
            ratios_v.append(v / r["sz"])
    assert len(ratios_h) > 0.8 * len(rows)
    assert abs(np.median(ratios_h) - 1) < 0.1 and abs(np.median(ratios_v) - 1) < 0.1
    assert not np.isfinite(bands[0][0, 0]) or not np.isfinite(bands[0][-1, -1])    # a corner beyond the hull
    layer = next(lyr for lyr in project.mapLayers().values() if isinstance(lyr, QgsRasterLayer))
    assert layer.renderer().type() == "singlebandpseudocolor" and layer.name().startswith("Precision map")
    project.clear()


def test_chosen_pairs_get_relative_precision_equal_to_the_covariance_export(run, block, tmp_path):
    """RELATIVE_PAIRS: two points far apart (no photo in common) get a relative ellipse whose
    horizontal size, distance and azimuth standard deviations equal those from the exported full
    covariance of the two points (the export in level axes, the distance and azimuth in the level
    frame of the first point: within the 1e-4 rad between the points' axes); a malformed pair is
    refused naming the parameter."""
    sim, base = block
    pts = layer_rows(base["OUTPUT_POINTS"])[0]
    ties = [p for p in pts if p["kind"] == "tie"]
    a = min(ties, key=lambda p: p["X"] + p["Y"])["point_id"]
    b = max(ties, key=lambda p: p["X"] + p["Y"])["point_id"]
    res = adjust(run, sim, tmp_path / "a", RELATIVE_PAIRS=f"{a}, {b}", OUTPUT_RELATIVE_ELLIPSES=str(tmp_path / "rel.gpkg"),
                 COVARIANCE_OF=f"{a},{b}", OUTPUT_COVARIANCE=str(tmp_path / "c.csv"))
    chosen = [r for r in layer_rows(res["OUTPUT_RELATIVE_ELLIPSES"])[0] if r["relation"] == "chosen"]
    assert len(chosen) == 1 and (chosen[0]["point_a"], chosen[0]["point_b"]) == (a, b)
    r = chosen[0]
    q = _relative_from_export(res["OUTPUT_COVARIANCE"], a, b)
    assert abs(np.sqrt(q[0, 0] + q[1, 1]) / np.hypot(r["a"], r["b"]) - 1) < 1e-6
    # the difference in the east-north-up axes at the first point, through the Earth-centred
    # frame (pyproj; the block's heights are ellipsoidal)
    from pyproj import Transformer
    by_id = {p["point_id"]: p for p in pts}
    to_geo = Transformer.from_crs("EPSG:32632", "EPSG:4979", always_xy=True)
    to_ecef = Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)
    lon, lat, h = to_geo.transform([by_id[p]["X"] for p in (a, b)], [by_id[p]["Y"] for p in (a, b)],
                                   [by_id[p]["Z"] for p in (a, b)])
    xyz = np.array(to_ecef.transform(lon, lat, h)).T
    lo, la = np.radians(lon[0]), np.radians(lat[0])
    enu = np.array([[-np.sin(lo), np.cos(lo), 0.0],
                    [-np.sin(la) * np.cos(lo), -np.sin(la) * np.sin(lo), np.cos(la)],
                    [np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)]])
    dl = enu @ (xyz[1] - xyz[0])
    u = dl / np.linalg.norm(dl)
    h2 = dl[0] ** 2 + dl[1] ** 2
    g = np.array([dl[1] / h2, -dl[0] / h2, 0.0])
    # the export's point covariances are each in its own point's axes, 1e-4 rad apart here
    assert abs(np.sqrt(u @ q @ u) / r["s_distance"] - 1) < 1e-3
    assert abs(np.degrees(np.sqrt(g @ q @ g)) * 3600 / r["s_azimuth"] - 1) < 1e-3
    from qgis.core import QgsProcessingException
    with pytest.raises(QgsProcessingException, match="RELATIVE_PAIRS"):
        adjust(run, sim, tmp_path / "bad", RELATIVE_PAIRS=f"{a}", OUTPUT_RELATIVE_ELLIPSES=str(tmp_path / "r2.gpkg"))
