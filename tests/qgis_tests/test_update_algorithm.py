"""seqadjust:updateadjustment through processing.run, the model builder and qgis_process, against
fresh blockadjustment runs with the same active observations (coordinates 0.1 mm, sigmas 0.1 %,
sigma0 1e-6 relative, the issue's bounds)."""
import csv
import json
import os

import pytest

from conftest import QGIS_PROCESS, layer_rows
from test_algorithms import ADJ_OUT, adjust, simulate


@pytest.fixture(scope="module")
def block(qgis_app, tmp_path_factory):
    import processing
    run = lambda a, p: processing.run(a, p)  # noqa: E731
    root = tmp_path_factory.mktemp("update")
    sim = simulate(run, root / "sim", STRIPS=2, PHOTOS_PER_STRIP=6, POINTS_PER_PHOTO=30, SEED=4,
                   CHECK_POINTS=4, CRS="EPSG:32632", CENTRE="500000,5200000 [EPSG:32632]")
    res = adjust(run, sim, root / "adj", OUTPUT_STATE=str(root / "adj" / "block.seqstate"))
    return root, sim, res


def _outputs(folder, state=True):
    folder.mkdir(parents=True, exist_ok=True)
    out = {k: str(folder / v) for k, v in ADJ_OUT.items()}
    if state:
        out["OUTPUT_STATE"] = str(folder / "next.seqstate")
    return out


def _read_csv(path):
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _write_csv(path, rows):
    """Rows as a CSV file, NULL values as empty cells (as QGIS writes them)."""
    def cell(v):
        return "" if v is None or (hasattr(v, "isNull") and v.isNull()) else v
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows([{k: cell(v) for k, v in r.items()} for r in rows])
    return str(path)


def _switchable(sim, n):
    """n image measurements of points seen in 4 or more photos (one per point)."""
    rows = _read_csv(sim["OUTPUT_MEASUREMENTS"])
    count = {}
    for r in rows:
        count[r["point_id"]] = count.get(r["point_id"], 0) + 1
    keys, seen = [], _control_ids(sim)
    for r in rows:
        if count[r["point_id"]] >= 4 and r["point_id"] not in seen:
            keys.append(f"{r['photo_id']}/{r['point_id']}")
            seen.add(r["point_id"])
    return keys[:n]


def _control_ids(sim):
    return {r["point_id"] for r in layer_rows(sim["OUTPUT_CONTROL"])[0]}


def _edited_measurements(sim, folder, off_keys):
    rows = _read_csv(sim["OUTPUT_MEASUREMENTS"])
    for r in rows:
        r["active"] = "false" if f"{r['photo_id']}/{r['point_id']}" in off_keys else "true"
    return _write_csv(folder / "measurements_edited.csv", rows)


def assert_same_block(a, b):
    """Two runs' outputs: points, photos and statistics equal within the issue's bounds."""
    assert a["DOF"] == b["DOF"]
    assert abs(a["SIGMA0"] / b["SIGMA0"] - 1) < 1e-6
    pa = {r["point_id"]: r for r in layer_rows(a["OUTPUT_POINTS"])[0]}
    pb = {r["point_id"]: r for r in layer_rows(b["OUTPUT_POINTS"])[0]}
    assert pa.keys() == pb.keys()
    for pid, r in pa.items():
        s = pb[pid]
        for k in ("X", "Y", "Z"):
            assert abs(r[k] - s[k]) < 1e-4, (pid, k)
        for k in ("sx", "sy", "sz"):
            assert abs(r[k] / s[k] - 1) < 1e-3, (pid, k)
    ha = {r["photo_id"]: r for r in layer_rows(a["OUTPUT_PHOTOS"])[0]}
    hb = {r["photo_id"]: r for r in layer_rows(b["OUTPUT_PHOTOS"])[0]}
    for pid, r in ha.items():
        assert abs(r["sZ"] / hb[pid]["sZ"] - 1) < 1e-3


def test_keys_off_equal_a_fresh_adjustment_and_back_on_return(run, block, tmp_path):
    root, sim, base = block
    keys = _switchable(sim, 3)
    control = [r for r in layer_rows(sim["OUTPUT_CONTROL"])[0] if r["kind"] == "full"]
    gcp = f"GCP:{control[0]['point_id']}"
    upd = run("seqadjust:updateadjustment", {
        "STATE": base["OUTPUT_STATE"], "DEACTIVATE": ",".join(keys) + "\n" + gcp,
        **_outputs(tmp_path / "upd")})
    assert upd["SWITCHED_OFF"] == 4 and upd["SWITCHED_ON"] == 0
    assert upd["UPDATE_METHOD"] == "sequential"
    # the same active set from the layers, adjusted from the approximations
    ctrl_rows = layer_rows(sim["OUTPUT_CONTROL"])[0]
    meas = _edited_measurements(sim, tmp_path, set(keys))
    from conftest import memory_layer
    fields = [k for k in ctrl_rows[0] if k != "_geom"]
    types = {str: "string", float: "double", int: "integer"}
    uri = "PointZ?crs=EPSG:32632&" + "&".join(
        f"field={k}:{types.get(type(ctrl_rows[0][k]), 'string')}" for k in fields) + "&field=active:string"
    ctrl = memory_layer(uri, [[r[k] for k in fields] + ["false" if r["point_id"] == gcp[4:] else "true"]
                              for r in ctrl_rows], [r["_geom"] for r in ctrl_rows])
    fresh = adjust(run, sim, tmp_path / "fresh", MEASUREMENTS=meas, CONTROL=ctrl)
    assert_same_block(upd, fresh)
    res = {r["key"]: r for r in _read_csv(upd["OUTPUT_RESIDUALS"])}
    assert all(res[k]["active"].lower() in ("0", "false") for k in keys + [gcp])
    # the control point switched off acts as a check point: its discrepancy in the points layer
    pt = next(r for r in layer_rows(upd["OUTPUT_POINTS"])[0] if r["point_id"] == gcp[4:])
    assert pt["dX"] is not None and abs(pt["dX"]) < 0.5
    # back on from the new state, RELINEARIZE -1 ("auto": kept linear, its step being tiny): the
    # first adjustment again
    back = run("seqadjust:updateadjustment", {
        "STATE": upd["OUTPUT_STATE"], "ACTIVATE": ";".join(keys + [gcp]), "RELINEARIZE": -1,
        **_outputs(tmp_path / "back")})
    assert back["SWITCHED_ON"] == 4
    assert_same_block(back, base)


def test_edited_layer_active_field_decides(run, block, tmp_path):
    root, sim, base = block
    keys = _switchable(sim, 5)
    meas = _edited_measurements(sim, tmp_path, set(keys))
    upd = run("seqadjust:updateadjustment", {"STATE": base["OUTPUT_STATE"], "MEASUREMENTS": meas,
                                              "RELINEARIZE": 0, **_outputs(tmp_path / "upd")})
    assert upd["SWITCHED_OFF"] == 5
    fresh = adjust(run, sim, tmp_path / "fresh", MEASUREMENTS=meas)
    assert_same_block(upd, fresh)


def test_bad_updates_are_refused_by_name_and_write_nothing(run, block, tmp_path):
    from qgis.core import QgsProcessingException
    root, sim, base = block
    out = _outputs(tmp_path / "bad")
    with pytest.raises(QgsProcessingException, match="DEACTIVATE.*'P9/nowhere'"):
        run("seqadjust:updateadjustment", {"STATE": base["OUTPUT_STATE"], "DEACTIVATE": "P9/nowhere", **out})
    rows = _read_csv(sim["OUTPUT_MEASUREMENTS"])
    rows[3]["x"] = str(float(rows[3]["x"]) + 0.01)
    edited = _write_csv(tmp_path / "m.csv", rows)
    with pytest.raises(QgsProcessingException, match="MEASUREMENTS, row .*field 'x'.*only switches"):
        run("seqadjust:updateadjustment", {"STATE": base["OUTPUT_STATE"], "MEASUREMENTS": edited, **out})
    # all rays of a point but one: the point would be undetermined
    rows = _read_csv(sim["OUTPUT_MEASUREMENTS"])
    control = _control_ids(sim)
    pid = next(r["point_id"] for r in rows if r["point_id"] not in control)
    mine = [f"{r['photo_id']}/{r['point_id']}" for r in rows if r["point_id"] == pid]
    with pytest.raises(QgsProcessingException, match=f"point {pid} undetermined"):
        run("seqadjust:updateadjustment", {"STATE": base["OUTPUT_STATE"],
                                           "DEACTIVATE": ",".join(mine[1:]), **out})
    (tmp_path / "junk.seqstate").write_bytes(b"PK junk")
    with pytest.raises(QgsProcessingException, match="STATE.*not a SeqAdjust state file"):
        run("seqadjust:updateadjustment", {"STATE": str(tmp_path / "junk.seqstate"), **out})
    assert not any(os.path.exists(p) for p in out.values())
    # with DROP_UNDETERMINED the point goes: absent from the points layer, its rays inactive
    ok = run("seqadjust:updateadjustment", {"STATE": base["OUTPUT_STATE"], "DROP_UNDETERMINED": True,
                                            "DEACTIVATE": ",".join(mine[1:]), **out})
    assert pid not in {r["point_id"] for r in layer_rows(ok["OUTPUT_POINTS"])[0]}
    assert len(layer_rows(ok["OUTPUT_POINTS"])[0]) == len(layer_rows(base["OUTPUT_POINTS"])[0]) - 1


def test_model_chains_adjustment_and_update(run, block, tmp_path):
    import processing
    from modelbuild import adjust_and_update_model
    root, sim, base = block
    keys = _switchable(sim, 2)
    model = adjust_and_update_model(sim)
    ok, errors = model.validate()
    assert ok, errors
    out = processing.run(model, {"off": ",".join(keys), "upd:points": str(tmp_path / "p.gpkg")})
    rows = {r["point_id"]: r for r in layer_rows(out["upd:points"])[0]}
    fresh = adjust(run, sim, tmp_path / "fresh", MEASUREMENTS=_edited_measurements(sim, tmp_path, set(keys)))
    for r in layer_rows(fresh["OUTPUT_POINTS"])[0]:
        assert abs(rows[r["point_id"]]["Z"] - r["Z"]) < 1e-4


def test_qgis_process_update(qgis_profile, block, tmp_path):
    import subprocess
    root, sim, base = block
    keys = _switchable(sim, 2)
    g = tmp_path / "upd.gpkg"
    p = subprocess.run([QGIS_PROCESS, "--json", "run", "seqadjust:updateadjustment", "--",
                        f"STATE={base['OUTPUT_STATE']}", f"DEACTIVATE={','.join(keys)}",
                        f"OUTPUT_POINTS={g}", f"OUTPUT_ELLIPSES={tmp_path / 'e.gpkg'}",
                        f"OUTPUT_PHOTOS={tmp_path / 'ph.gpkg'}", f"OUTPUT_RESIDUALS={tmp_path / 'r.csv'}",
                        f"OUTPUT_STATE={tmp_path / 'next.seqstate'}"],
                       env=qgis_profile, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)["results"]
    assert res["SWITCHED_OFF"] == 2 and os.path.exists(tmp_path / "next.seqstate")
    assert abs(res["SIGMA0"] - base["SIGMA0"]) < 0.05 * base["SIGMA0"] and res["DOF"] == base["DOF"] - 4


def test_new_rows_in_the_layers_join_the_adjustment(run, block, tmp_path):
    """A block adjusted without one point, one measurement and one control point; the full layers
    given to the update add them: the result equals a fresh adjustment of the full layers."""
    root, sim, base = block
    rows = _read_csv(sim["OUTPUT_MEASUREMENTS"])
    keys = _switchable(sim, 2)
    new_point = keys[0].split("/")[1]
    ctrl_rows = layer_rows(sim["OUTPUT_CONTROL"])[0]
    gcp = next(r["point_id"] for r in ctrl_rows if r["kind"] == "full")
    fewer = [r for r in rows if r["point_id"] != new_point and f"{r['photo_id']}/{r['point_id']}" != keys[1]]
    meas = _write_csv(tmp_path / "fewer.csv", fewer)
    ctrl = tmp_path / "control_fewer.csv"
    names = [k for k in ctrl_rows[0] if k != "_geom"]
    _write_csv(ctrl, [{**{k: r[k] for k in names}, "X": r["_geom"].constGet().x(),
                       "Y": r["_geom"].constGet().y(), "Z": r["_geom"].constGet().z()}
                      for r in ctrl_rows if r["point_id"] != gcp])
    small = adjust(run, sim, tmp_path / "small", MEASUREMENTS=meas, CONTROL=str(ctrl), CRS="EPSG:32632",
                   OUTPUT_STATE=str(tmp_path / "small.seqstate"))
    assert small["DOF"] < base["DOF"]
    upd = run("seqadjust:updateadjustment", {"STATE": small["OUTPUT_STATE"], "MEASUREMENTS": sim["OUTPUT_MEASUREMENTS"],
                                              "CONTROL": sim["OUTPUT_CONTROL"], **_outputs(tmp_path / "upd")})
    n_new = sum(r["point_id"] == new_point for r in rows) + 1
    assert upd["ADDED"] == n_new + 1
    assert_same_block(upd, base)
    # and the new state continues: the added measurement off again
    again = run("seqadjust:updateadjustment", {"STATE": upd["OUTPUT_STATE"], "DEACTIVATE": keys[1],
                                                "RELINEARIZE": 0, **_outputs(tmp_path / "again", state=False)})
    assert again["DOF"] == base["DOF"] - 2


def test_geodetic_observations_by_key_and_by_layer(run, tmp_path):
    """Geodetic observations switched by obs_id and through the GEODETIC layer's active field
    equal blockadjustment with the same active set, geodetic residuals included."""
    sim = simulate(run, tmp_path / "sim", CRS="EPSG:32633", CENTRE="820000,5500000 [EPSG:32633]",
                   N_SLOPE_DISTANCE=10, N_ZENITH=10, N_HEIGHT_DIFFERENCE=8, N_DIRECTION=4,
                   GEODETIC_POINTS=20, OUTPUT_GEODETIC=str(tmp_path / "sim" / "geodetic.csv"))
    base = adjust(run, sim, tmp_path / "adj", GEODETIC=sim["OUTPUT_GEODETIC"],
                  OUTPUT_STATE=str(tmp_path / "adj.seqstate"))
    geo = _read_csv(sim["OUTPUT_GEODETIC"])
    off = [g["obs_id"] for g in geo if g["kind"] in ("slope_distance", "height_difference")][:3]
    upd = run("seqadjust:updateadjustment", {"STATE": base["OUTPUT_STATE"], "DEACTIVATE": ",".join(off),
                                              **_outputs(tmp_path / "upd")})
    assert upd["SWITCHED_OFF"] == 3 and upd["UPDATE_METHOD"] == "sequential"
    for g in geo:
        g["active"] = "false" if g["obs_id"] in off else "true"
    edited = _write_csv(tmp_path / "geodetic_edited.csv", geo)
    fresh = adjust(run, sim, tmp_path / "fresh", GEODETIC=edited)
    assert_same_block(upd, fresh)
    by_layer = run("seqadjust:updateadjustment", {"STATE": base["OUTPUT_STATE"], "GEODETIC": edited,
                                                   **_outputs(tmp_path / "layer")})
    assert_same_block(by_layer, fresh)
    res = {r["key"]: r for r in _read_csv(upd["OUTPUT_RESIDUALS"])}
    ref = {r["key"]: r for r in _read_csv(fresh["OUTPUT_RESIDUALS"])}
    for g in geo:
        assert abs(float(res[g["obs_id"]]["residual"]) - float(ref[g["obs_id"]]["residual"])) < 1e-5


@pytest.mark.parametrize("route", [2, 3], ids=["border", "band"])
def test_a_traverse_of_150_points_across_the_block_is_adjusted_and_updated(run, tmp_path, route):
    """A traverse with levelling along 150 tie points of a 128-photo block (networks of more
    than 100 points were refused inside a block): blockadjustment with NETWORK_ROUTE border
    (or band) numbers it apart (into the photos' band) and says so in the report, and equals
    the automatic choice; its geodetic observations switched off by key without relinearization
    (a linear update of the border, said as the method) give the fresh adjustment without them;
    an image measurement of a traverse point switched off then is a linear update too."""
    from pathlib import Path
    sim = simulate(run, tmp_path / "sim", CRS="EPSG:32633", CENTRE="820000,5500000 [EPSG:32633]",
                   STRIPS=8, PHOTOS_PER_STRIP=16, POINTS_PER_PHOTO=30, GEODETIC_POINTS=15, GEODETIC_LINE=True,
                   N_SLOPE_DISTANCE=100000, N_ZENITH=100000, N_HEIGHT_DIFFERENCE=100000,
                   OUTPUT_GEODETIC=str(tmp_path / "sim" / "geodetic.csv"))
    geo = _read_csv(sim["OUTPUT_GEODETIC"])
    stations = {g["station"] for g in geo} | {g["target"] for g in geo}
    assert len(stations) > 140
    base = adjust(run, sim, tmp_path / "adj", GEODETIC=sim["OUTPUT_GEODETIC"], NETWORK_ROUTE=route,
                  OUTPUT_STATE=str(tmp_path / "adj.seqstate"))
    assert 0.85 < base["SIGMA0"] < 1.15
    report = Path(base["OUTPUT_REPORT"]).read_text(encoding="utf-8")
    said = ("numbered apart as the border of the reduced system" if route == 2
            else "numbered into the photos&#x27; band")
    assert f"{said} ({3 * len(stations)} unknowns" in report
    # the automatic choice (here: dense, by estimate) reaches the same adjustment
    auto = adjust(run, sim, tmp_path / "auto", GEODETIC=sim["OUTPUT_GEODETIC"])
    assert "Geodetic networks: 1; 1 " in Path(auto["OUTPUT_REPORT"]).read_text(encoding="utf-8")
    assert_same_block(auto, base)
    off = [g["obs_id"] for g in geo if g["kind"] == "height_difference"][10:13]
    upd = run("seqadjust:updateadjustment", {"STATE": base["OUTPUT_STATE"], "DEACTIVATE": ",".join(off),
                                              "RELINEARIZE": 0, **_outputs(tmp_path / "upd")})
    assert upd["SWITCHED_OFF"] == 3 and upd["UPDATE_METHOD"] == "sequential"
    for g in geo:
        g["active"] = "false" if g["obs_id"] in off else "true"
    fresh = adjust(run, sim, tmp_path / "fresh", GEODETIC=_write_csv(tmp_path / "geodetic_edited.csv", geo))
    assert_same_block(upd, fresh)
    rows = _read_csv(sim["OUTPUT_MEASUREMENTS"])
    seen = {}
    for r in rows:
        seen[r["point_id"]] = seen.get(r["point_id"], 0) + 1
    ray = next(r for r in rows if r["point_id"] in stations and seen[r["point_id"]] >= 4)
    again = run("seqadjust:updateadjustment", {"STATE": upd["OUTPUT_STATE"],
                                                "DEACTIVATE": f"{ray['photo_id']}/{ray['point_id']}",
                                                **_outputs(tmp_path / "again")})
    assert again["SWITCHED_OFF"] == 1 and again["UPDATE_METHOD"] == "sequential"


def test_new_photo_from_the_photos_layer_joins(run, block, tmp_path):
    """A block adjusted without one photo; the full PHOTOS and MEASUREMENTS layers given to the
    update add it (resection, then the bordered sequential update): equal to the full block."""
    root, sim, base = block
    photos = layer_rows(sim["OUTPUT_PHOTOS"])[0]
    gone = photos[4]["photo_id"]
    names = [k for k in photos[0] if k != "_geom"]
    ph_csv = _write_csv(tmp_path / "photos_fewer.csv", [
        {**{k: r[k] for k in names}, "X": r["_geom"].constGet().x(), "Y": r["_geom"].constGet().y(),
         "Z": r["_geom"].constGet().z()} for r in photos if r["photo_id"] != gone])
    rows = _read_csv(sim["OUTPUT_MEASUREMENTS"])
    meas = _write_csv(tmp_path / "meas_fewer.csv", [r for r in rows if r["photo_id"] != gone])
    small = adjust(run, sim, tmp_path / "small", PHOTOS=ph_csv, MEASUREMENTS=meas, CRS="EPSG:32632",
                   OUTPUT_STATE=str(tmp_path / "small.seqstate"))
    upd = run("seqadjust:updateadjustment", {"STATE": small["OUTPUT_STATE"], "PHOTOS": sim["OUTPUT_PHOTOS"],
                                              "MEASUREMENTS": sim["OUTPUT_MEASUREMENTS"],
                                              **_outputs(tmp_path / "upd")})
    assert upd["ADDED_PHOTOS"] == 1 and upd["ADDED"] >= sum(r["photo_id"] == gone for r in rows)
    assert_same_block(upd, base)
    assert gone in {r["photo_id"] for r in layer_rows(upd["OUTPUT_PHOTOS"])[0]}
