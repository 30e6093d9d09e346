"""Hostile inputs and outputs through the real qgis_process, as a new user would try them: for
each, the exit status, a message that names the parameter / table / row / field, no traceback,
no new file left behind and every input byte-identical (hashes of the whole project folder)."""
import csv
import os
import shutil
import zipfile

import pytest

from hostile import (BLOCK_ARGS, SMALL_OUTPUTS, assert_ran, assert_refused, block_folder, edit_csv,
                     run, with_args)

BLOCK = "seqadjust:blockadjustment"
UPDATE = "seqadjust:updateadjustment"
NETWORK = "seqadjust:networkadjustment"
GAMA = "seqadjust:importgama"
ARGS = BLOCK_ARGS + SMALL_OUTPUTS


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _write(path, rows, names=None):
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, names or list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)


@pytest.fixture
def project(tmp_path):
    return block_folder(tmp_path)


@pytest.fixture(scope="module")
def adjusted(qgis_profile, tmp_path_factory):
    """A project folder with a state and the residual table of the sample block."""
    folder = block_folder(tmp_path_factory.mktemp("adjusted"))
    out = run(qgis_profile, folder, BLOCK, *BLOCK_ARGS, "OUTPUT_POINTS=adj_points.gpkg",
              "OUTPUT_RESIDUALS=adj_residuals.csv", "OUTPUT_STATE=block.seqstate")
    assert_ran(out)
    return folder


@pytest.fixture
def state_project(adjusted, tmp_path):
    folder = tmp_path / "state"
    shutil.copytree(adjusted, folder)
    return folder


# ---- outputs: never onto an input, never lost, never half-written ---------------------------
@pytest.mark.parametrize("changes,words", [
    ({"OUTPUT_RESIDUALS": "measurements.csv"}, ["OUTPUT_RESIDUALS", "input MEASUREMENTS"]),
    ({"OUTPUT_POINTS": "./cameras.csv"}, ["OUTPUT_POINTS", "input CAMERAS"]),
    ({"OUTPUT_REPORT": "photos.csv"}, ["OUTPUT_REPORT", "input PHOTOS"]),
    ({"OUTPUT_RESIDUALS": "r.csv", "OUTPUT_PHOTOS": "r.csv"}, ["OUTPUT_PHOTOS", "OUTPUT_RESIDUALS", "both"]),
    ({"OUTPUT_REPORT": "same.html", "OUTPUT_STATE": "same.html"}, ["OUTPUT_REPORT", "OUTPUT_STATE", "both"]),
    ({"OUTPUT_STATE": "missing/folder/block.seqstate"}, ["OUTPUT_STATE", "does not exist"]),
    ({"OUTPUT_REPORT": "."}, ["OUTPUT_REPORT", "is a folder"]),
    ({"OUTPUT_POINTS": "missing/p.gpkg"}, ["OUTPUT_POINTS", "does not exist"]),
])
def test_outputs_are_checked_before_anything_is_written(qgis_profile, project, changes, words):
    assert_refused(run(qgis_profile, project, BLOCK, *with_args(ARGS, **changes)), *words)


def test_an_unwritable_folder_is_refused_first(qgis_profile, project, tmp_path):
    if os.geteuid() == 0:
        target = "/proc/seqadjust-report.html"       # root writes anywhere but here
    else:
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o555)
        target = str(locked / "report.html")
    assert_refused(run(qgis_profile, project, BLOCK, *with_args(ARGS, OUTPUT_REPORT=target)),
                   "OUTPUT_REPORT", "cannot write into the folder")


def test_a_late_failure_leaves_no_file(qgis_profile, project):
    """COVARIANCE_OF is checked after the layers are written (to temporary files): none stays."""
    out = run(qgis_profile, project, BLOCK, *ARGS, "OUTPUT_REPORT=r.html", "OUTPUT_STATE=s.seqstate",
              "COVARIANCE_OF=NOPE", "OUTPUT_COVARIANCE=cov.csv")
    assert_refused(out, "COVARIANCE_OF", "NOPE")


def test_a_bad_row_with_every_output_named_leaves_no_file(qgis_profile, project):
    edit_csv(project / "measurements.csv", 40, "x", "abc")
    out = run(qgis_profile, project, BLOCK, *ARGS, "OUTPUT_REPORT=r.html", "OUTPUT_STATE=s.seqstate")
    assert_refused(out, "MEASUREMENTS, row 41, field 'x'", "not a number")


def test_two_outputs_in_one_geopackage_become_two_layers(qgis_profile, project):
    from osgeo import ogr
    out = run(qgis_profile, project, BLOCK, *with_args(ARGS, OUTPUT_POINTS="same.gpkg", OUTPUT_ELLIPSES="same.gpkg"))
    assert_ran(out)
    ds = ogr.Open(str(project / "same.gpkg"))
    layers = {ds.GetLayer(i).GetName(): ds.GetLayer(i).GetFeatureCount() for i in range(ds.GetLayerCount())}
    assert set(layers) == {"points", "ellipses"} and layers["points"] == layers["ellipses"] > 100
    assert "as layer 'points'" in out.text


def test_layers_of_an_input_geopackage(qgis_profile, project):
    """An output layer that is an input layer is refused; another layer of the same GeoPackage
    is written beside it, the input layer's features untouched."""
    from osgeo import gdal, ogr
    gpkg = project / "block.gpkg"
    gdal.VectorTranslate(str(gpkg), str(project / "measurements.csv"), layerName="measurements",
                         options=["-oo", "AUTODETECT_TYPE=YES"])
    inputs = with_args(ARGS, MEASUREMENTS="block.gpkg|layername=measurements")
    same = f"ogr:dbname='{gpkg}' table=\"measurements\" (geom)"
    assert_refused(run(qgis_profile, project, BLOCK, *with_args(inputs, OUTPUT_POINTS=same)),
                   "OUTPUT_POINTS", "input MEASUREMENTS", "layer 'measurements'")
    ds = ogr.Open(str(gpkg))     # kept referenced: its layers die with it
    before = [f.items() for f in ds.GetLayerByName("measurements")]
    ds = None
    other = f"ogr:dbname='{gpkg}' table=\"points\" (geom)"
    out = run(qgis_profile, project, BLOCK, *with_args(inputs, OUTPUT_POINTS=other))
    assert out.returncode == 0 and "Traceback" not in out.text, out.text[-2000:]
    ds = ogr.Open(str(gpkg))
    assert [f.items() for f in ds.GetLayerByName("measurements")] == before
    assert ds.GetLayerByName("points").GetFeatureCount() > 100
    assert not [n for n in os.listdir(project) if "seqadjust-part" in n]


def test_a_geopackage_with_other_layers_is_not_replaced(qgis_profile, project):
    """QGIS replaces the whole file of a plain GeoPackage path; its other layers are kept."""
    from osgeo import gdal, ogr
    gpkg = project / "keep.gpkg"
    gdal.VectorTranslate(str(gpkg), str(project / "control.csv"), layerName="survey")
    ds = ogr.Open(str(gpkg))
    before = [f.items() for f in ds.GetLayerByName("survey")]
    ds = None
    out = run(qgis_profile, project, BLOCK, *with_args(ARGS, OUTPUT_POINTS="keep.gpkg"))
    assert out.returncode == 0 and "Traceback" not in out.text, out.text[-2000:]
    assert "they are kept" in out.text
    ds = ogr.Open(str(gpkg))
    assert [f.items() for f in ds.GetLayerByName("survey")] == before
    assert ds.GetLayerByName("keep").GetFeatureCount() > 100


def test_the_state_is_never_overwritten_by_a_report(qgis_profile, state_project):
    out = run(qgis_profile, state_project, UPDATE, "STATE=block.seqstate", "OUTPUT_POINTS=u.gpkg",
              "OUTPUT_REPORT=block.seqstate")
    assert_refused(out, "OUTPUT_REPORT", "input STATE")


# ---- keys: one observation each, whatever the ids hold ---------------------------------------
def test_colliding_and_comma_ids_switch_exactly_one_observation(qgis_profile, project):
    photos = _rows(project / "photos.csv")
    meas = _rows(project / "measurements.csv")
    rename_photo = {"S1_001": "S1/001", "S1_002": "S1"}
    for r in photos:
        r["photo_id"] = rename_photo.get(r["photo_id"], r["photo_id"])
    in_s1 = {r["point_id"] for r in meas if r["photo_id"] == "S1_002"}
    in_001 = {r["point_id"] for r in meas if r["photo_id"] == "S1_001"}
    assert "P13" in in_001
    from collections import Counter
    rays = Counter(r["point_id"] for r in meas)
    # a point of S1 only becomes 001/P13, one of S1/001 only gets a comma; with 3 rays or more,
    # so that one can be switched off
    moved = sorted(p for p in in_s1 - in_001 if rays[p] >= 3)[0]
    comma = sorted(p for p in in_001 - in_s1 - {"P13"} if rays[p] >= 3)[0]
    for r in meas:
        r["photo_id"] = rename_photo.get(r["photo_id"], r["photo_id"])
        r["point_id"] = {moved: "001/P13", comma: "a,b"}.get(r["point_id"], r["point_id"])
    _write(project / "photos.csv", photos)
    _write(project / "measurements.csv", meas)
    adj = run(qgis_profile, project, BLOCK, *BLOCK_ARGS, "OUTPUT_POINTS=p.gpkg",
              "OUTPUT_RESIDUALS=res.csv", "OUTPUT_STATE=s.seqstate")
    assert_ran(adj)
    keys = [r["key"] for r in _rows(project / "res.csv")]
    assert len(keys) == len(set(keys))
    assert {"S1%2F001/P13", "S1/001%2FP13", "S1%2F001/a%2Cb"} <= set(keys)
    # the unescaped key is ambiguous: refused naming both candidates
    refused = run(qgis_profile, project, UPDATE, "STATE=s.seqstate", "DEACTIVATE=S1/001/P13", "OUTPUT_POINTS=u.gpkg")
    assert_refused(refused, "DEACTIVATE", "S1%2F001/P13", "S1/001%2FP13")
    # the keys of the residual layer switch exactly their observations, a comma id included
    out = run(qgis_profile, project, UPDATE, "STATE=s.seqstate", "DEACTIVATE=S1/001%2FP13,S1%2F001/a%2Cb",
              "ACTIVATE=S1%2F001/P13", "OUTPUT_POINTS=u.gpkg", "OUTPUT_RESIDUALS=u.csv")
    assert_ran(out)
    assert "ACTIVATE: already on, nothing to do: S1%2F001/P13" in out.text
    off = sorted(r["key"] for r in _rows(project / "u.csv") if r["active"].lower() in ("false", "0"))
    assert off == ["S1%2F001/a%2Cb", "S1/001%2FP13"]


# ---- the state file ---------------------------------------------------------------------------
@pytest.mark.parametrize("damage", ["truncate", "foreign", "missing", "folder", "extra member"])
def test_damaged_state_files_are_refused(qgis_profile, state_project, damage):
    path = state_project / "block.seqstate"
    blob = path.read_bytes()
    state = "STATE=block.seqstate"
    if damage == "truncate":
        (state_project / "cut.seqstate").write_bytes(blob[: len(blob) // 2])
        state = "STATE=cut.seqstate"
    elif damage == "foreign":
        (state_project / "foreign.seqstate").write_bytes(b"PK\x03\x04 not a state at all")
        state = "STATE=foreign.seqstate"
    elif damage == "missing":
        state = "STATE=nothing-here.seqstate"
    elif damage == "folder":
        state = f"STATE={state_project}"
    else:
        shutil.copy(path, state_project / "extra.seqstate")
        with zipfile.ZipFile(state_project / "extra.seqstate", "a") as zf:
            zf.writestr("payload.pkl", b"cos\nsystem\n(S'echo owned'\ntR.")
        state = "STATE=extra.seqstate"
    out = run(qgis_profile, state_project, UPDATE, state, "OUTPUT_POINTS=u.gpkg", "OUTPUT_STATE=u.seqstate")
    assert_refused(out, "STATE")


# ---- coordinates, CRS, datum, divergence ---------------------------------------------------------
def _collinear(folder):
    r = {x["point_id"]: x for x in _rows(folder / "control.csv")}
    a, b, c = r["P40"], r["P266"], r["P14"]
    t = (float(c["X"]) - float(a["X"])) / (float(b["X"]) - float(a["X"]))
    c["Y"] = repr(float(a["Y"]) + t * (float(b["Y"]) - float(a["Y"])))
    _write(folder / "control.csv", [a, b, c])


def _photo_far(folder):
    rows = _rows(folder / "photos.csv")
    rows[7]["X"] = repr(float(rows[7]["X"]) + 10000)
    _write(folder / "photos.csv", rows)


def _radians(folder):
    rows = _rows(folder / "photos.csv")
    for r in rows:
        for k in ("omega", "phi"):
            r[k] = repr(float(r[k]) / 57.2958)
        r["kappa"] = repr(1.2 + float(r["kappa"]) / 57.2958)
    _write(folder / "photos.csv", rows)


def _z_zero(folder):
    rows = _rows(folder / "photos.csv")
    for r in rows:
        r["Z"] = "0"
    _write(folder / "photos.csv", rows)


@pytest.mark.parametrize("prep,changes,words", [
    (None, {"CRS": "EPSG:4326"}, ["PHOTOS, row 1, field 'X'", "do not fit", "WGS 84"]),
    (None, {"CRS": "EPSG:4978"}, ["CRS", "geocentric"]),
    (None, {"CRS": "EPSG:999999"}, ["CRS", "'EPSG:999999' is not a valid CRS"]),
    (None, {"CRS": "not a crs"}, ["CRS", "'not a crs' is not a valid CRS"]),
    (lambda f: edit_csv(f / "control.csv", 2, "X", "1e12"), {}, ["CONTROL, row 3, field 'X'", "UTM zone 32N"]),
    (lambda f: edit_csv(f / "photos.csv", 4, "Z", "150000"), {}, ["PHOTOS, row 5, field 'Z'", "height"]),
    (_collinear, {}, ["Datum nearly singular", "one line", "P40, P266, P14"]),
    (_photo_far, {}, ["did not converge", "S1_008", "far from all others"]),
    (_radians, {}, ["radians"]),
    (_z_zero, {}, ["at or below the ground", "Z is the ellipsoidal height"]),
])
def test_implausible_blocks_are_explained(qgis_profile, project, prep, changes, words):
    if prep is not None:
        prep(project)
    assert_refused(run(qgis_profile, project, BLOCK, *with_args(ARGS, **changes)), *words)


# ---- geodetic values ------------------------------------------------------------------------------
GEODETIC = [
    {"obs_id": "D1", "kind": "slope_distance", "station": "P40", "target": "P14", "value": "3370.1",
     "sigma": "0.003", "unit": "m"},
    {"obs_id": "Z1", "kind": "zenith", "station": "P40", "target": "P14", "value": "100.2",
     "sigma": "0.001", "unit": "gon"},
    {"obs_id": "R1", "kind": "direction", "station": "P40", "target": "P14", "value": "12.3015",
     "sigma": "0.0003", "unit": "dms"},
]


@pytest.mark.parametrize("row,field,value,words", [
    (0, "value", "0", ["GEODETIC, row 1, field 'value'", "distance must be positive"]),
    (0, "value", "-12.5", ["GEODETIC, row 1, field 'value'", "distance must be positive"]),
    (1, "value", "250", ["GEODETIC, row 2, field 'value'", "zenith angle"]),
    (2, "value", "12.6015", ["GEODETIC, row 3, field 'value'", "d.mmss"]),
    (2, "value", "12.3075", ["GEODETIC, row 3, field 'value'", "d.mmss"]),
    (0, "value", "nan", ["GEODETIC, row 1, field 'value'", "finite"]),
    (0, "sigma_ppm", "-2", ["GEODETIC, row 1, field 'sigma_ppm'"]),
])
def test_impossible_geodetic_values_are_refused(qgis_profile, project, row, field, value, words):
    rows = [dict(r) for r in GEODETIC]
    for r in rows:
        r.setdefault("sigma_ppm", "0")
    rows[row][field] = value
    _write(project / "geodetic.csv", rows)
    assert_refused(run(qgis_profile, project, BLOCK, *ARGS, "GEODETIC=geodetic.csv"), *words)


# ---- importgama -------------------------------------------------------------------------------------
GKF = """<?xml version="1.0" ?>
<gama-local>
<network axes-xy="ne">
<parameters sigma-apr="{sigma}" />
<points-observations distance-stdev="5">
<point id="A" x="0" y="0" fix="xy"/>
<point {second} x="{x}" y="0"/>
<obs from="A"><distance to="B" val="100.01"/></obs>
</points-observations>
</network>
</gama-local>
"""


@pytest.mark.parametrize("case,words", [
    ({"second": ""}, ["INPUT", "line 7", "<point>", "'id' is missing"]),
    ({"x": "ten"}, ["INPUT", "line 7", "not a number: 'ten'"]),
    ({"x": "nan"}, ["INPUT", "line 7", "not a finite number"]),
    ({"sigma": "ten"}, ["INPUT", "line 4", "<parameters>", "not a number"]),
    ({"file": "missing"}, ["INPUT"]),
    ({"file": "broken"}, ["INPUT", "line", "XML"]),
])
def test_bad_gama_files_name_the_line(qgis_profile, project, case, words):
    text = GKF.format(sigma=case.get("sigma", "10"), second=case.get("second", 'id="B"'), x=case.get("x", "100"))
    if case.get("file") == "broken":
        text = text[: len(text) // 2]
    if case.get("file") != "missing":
        (project / "net.gkf").write_text(text)
    out = run(qgis_profile, project, GAMA, "INPUT=net.gkf", "OUTPUT_POINTS=p.csv", "OUTPUT_GEODETIC=g.csv")
    assert_refused(out, *words)


# ---- runs that succeed: warnings are not errors, secondary outputs need no name ------------------
def test_warnings_of_a_good_run_are_not_errors(qgis_profile, project):
    rows = _rows(project / "measurements.csv")
    rows.append({**rows[0], "photo_id": "S1_003", "point_id": "LONELY"})     # seen once: excluded
    _write(project / "measurements.csv", rows)
    out = run(qgis_profile, project, BLOCK, *BLOCK_ARGS, "OUTPUT_POINTS=p.gpkg")
    assert_ran(out)
    assert "LONELY" in out.text and "ERROR" not in out.text
    # only the output that was named, and the state beside it (written by default)
    assert out.new == ["p.gpkg", "p.seqstate"]


def test_a_network_needs_only_its_points_output(qgis_profile, project):
    _write(project / "points.csv", [
        {"point_id": "A", "X": "1000", "Y": "1000", "Z": "100", "fix": "xyz"},
        {"point_id": "B", "X": "1100", "Y": "1000", "Z": "", "fix": ""},
        {"point_id": "C", "X": "1050", "Y": "1090", "Z": "", "fix": ""}])
    obs = []
    for i, (s, t, d, z) in enumerate((("A", "B", 100.0, 100.0), ("A", "C", 102.96, 100.0), ("B", "C", 102.96, 100.0),
                                      ("B", "A", 100.0, 100.0), ("C", "A", 102.96, 100.0))):
        obs.append({"obs_id": f"d{i}", "kind": "slope_distance", "station": s, "target": t, "value": d,
                    "sigma": 0.003, "unit": "m"})
        obs.append({"obs_id": f"z{i}", "kind": "zenith", "station": s, "target": t, "value": z,
                    "sigma": 0.001, "unit": "gon"})
    obs.append({"obs_id": "a0", "kind": "azimuth", "station": "A", "target": "B", "value": 100.0,
                "sigma": 0.001, "unit": "gon"})
    _write(project / "net.csv", obs)
    out = run(qgis_profile, project, NETWORK, "POINTS=points.csv", "GEODETIC=net.csv", "FRAME=1",
              "OUTPUT_POINTS=adjusted.csv")
    assert_ran(out)
    assert out.new == ["adjusted.csv"]


# ---- large garbage ----------------------------------------------------------------------------------
def test_large_garbage_is_refused_at_its_first_bad_row(qgis_profile, project):
    """200,000 rows: a point measured twice at rows 10 and 11, and a text in x at row 150,000.
    Reading all rows first would report row 150,000 (numbers are checked before repeats); the
    slice-by-slice check refuses the repeat of the first slice."""
    rows = _rows(project / "measurements.csv")
    base = rows[0]
    with open(project / "measurements.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, list(base.keys()))
        w.writeheader()
        for i in range(200000):
            r = dict(base, point_id=f"G{i}" if i != 10 else "G9")
            if i == 149998:
                r["x"] = "abc"
            w.writerow(r)
    out = run(qgis_profile, project, BLOCK, *ARGS)
    assert_refused(out, "MEASUREMENTS, row 11, field 'point_id'", "measured twice")
