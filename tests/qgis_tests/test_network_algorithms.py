"""importgama and networkadjustment through processing.run and qgis_process, checked against
Gama's stored results."""
import json
import os
from pathlib import Path
import subprocess

import numpy as np
import pytest

from conftest import QGIS_PROCESS, layer_rows, memory_layer
from refdata import ref_path

GAMA = ref_path("gnu-gama", "gama-local")
pytestmark = pytest.mark.skipif(not os.path.isdir(GAMA), reason="reference data not found")


def _expected(name):
    from seqadjust.engine.files.gama import AXES, read_gama
    from seqadjust.engine.files.gama_result import read_gama_result
    net = read_gama(os.path.join(GAMA, name + ".gkf"))
    return np.array(AXES[net.axes], dtype=float), read_gama_result(os.path.join(GAMA, name + ".xml"))


@pytest.mark.parametrize("name", ["gama-local", "mikhail-7.4", "krumm/2D/Ghilani16_2_DistanceAngleAzimuth_fix",
                                  "krumm/3D/Wolf_3D_DistanceVerticalAngle_fix", "jezerka-dir"])
def test_import_then_adjust_reproduces_gama(run, tmp_path, name):
    imp = run("seqadjust:importgama", {"INPUT": os.path.join(GAMA, name + ".gkf"),
                                        "OUTPUT_POINTS": str(tmp_path / "points.csv"),
                                        "OUTPUT_GEODETIC": str(tmp_path / "geodetic.csv")})
    assert imp["UNSUPPORTED"] == ""
    # FRAME not given: automatic, the local frame for points without a CRS (as gama-local)
    out = run("seqadjust:networkadjustment", {
        "POINTS": imp["OUTPUT_POINTS"], "GEODETIC": imp["OUTPUT_GEODETIC"],
        "OUTPUT_POINTS": str(tmp_path / "adj.gpkg"), "OUTPUT_ELLIPSES": str(tmp_path / "ell.gpkg"),
        "OUTPUT_ORIENTATIONS": str(tmp_path / "or.csv"), "OUTPUT_RESIDUALS": str(tmp_path / "res.csv"),
        "OUTPUT_REPORT": str(tmp_path / "report.html")})
    m, ref = _expected(name)
    assert out["DOF"] == int(ref["degrees-of-freedom"])
    pts = {r["point_id"]: r for r in layer_rows(out["OUTPUT_POINTS"])[0]}
    for k, (pid, c) in enumerate(ref["order"]):
        r = pts[pid]
        if c in "xy":
            axis = m[:, "xy".index(c)]
            value = axis @ np.array([float(r["X"]), float(r["Y"])])
            # the axes are aligned with east/north: the sigma of x is that of X or Y
            sd = float(r["sx"]) if abs(axis[0]) > 0.5 else float(r["sy"])
        else:
            value, sd = float(r["Z"]), float(r["sz"])
        assert abs(value - ref["points"][pid][c]) < 1e-4, (pid, c)
        assert sd * 1000 == pytest.approx(np.sqrt(ref["cov_diag"][k]), rel=0.01)
    res = layer_rows(out["OUTPUT_RESIDUALS"])[0]
    assert len(res) == int(imp["N_OBSERVATIONS"])
    assert {r["unit"] for r in res} <= {"gon", "m"}
    assert "Datum" in Path(out["OUTPUT_REPORT"]).read_text(encoding="utf-8")


def test_vectors_with_covariance_are_imported(run, tmp_path):
    from qgis.core import QgsProcessingException
    args = {"INPUT": os.path.join(GAMA, "bug", "tst-tetrahedron-1.gkf"),
            "OUTPUT_POINTS": str(tmp_path / "p.csv"), "OUTPUT_GEODETIC": str(tmp_path / "g.csv")}
    # without OUTPUT_COVARIANCE the covariances would be lost: refused, nothing written
    with pytest.raises(QgsProcessingException, match="OUTPUT_COVARIANCE"):
        run("seqadjust:importgama", args)
    assert sorted(os.listdir(tmp_path)) == []
    imp = run("seqadjust:importgama", {**args, "OUTPUT_COVARIANCE": str(tmp_path / "c.csv")})
    # vectors with their covariance are imported now; what remains unsupported is reported
    assert imp["UNSUPPORTED"] == ""
    assert imp["N_OBSERVATIONS"] > 0
    # the correlated rows are marked, and adjusting them without the covariances is refused
    from seqadjust.engine.errors import InputError  # noqa: F401 - the engine's message reaches QGIS
    with pytest.raises(QgsProcessingException, match="GEODETIC, row .*field 'correlated'.*COVARIANCE"):
        run("seqadjust:networkadjustment", {"POINTS": imp["OUTPUT_POINTS"], "GEODETIC": imp["OUTPUT_GEODETIC"],
                                            "FRAME": 1, "OUTPUT_POINTS": str(tmp_path / "adj.csv")})
    assert not os.path.exists(tmp_path / "adj.csv")
    net = run("seqadjust:networkadjustment", {"POINTS": imp["OUTPUT_POINTS"], "GEODETIC": imp["OUTPUT_GEODETIC"],
                                              "COVARIANCE": imp["OUTPUT_COVARIANCE"], "FRAME": 1,
                                              "OUTPUT_POINTS": str(tmp_path / "adj.csv")})
    assert os.path.exists(tmp_path / "adj.csv") and net["DOF"] >= 0


def test_geodetic_frame_network_in_a_crs(run, tmp_path):
    """A small traverse in UTM far from the central meridian, adjusted rigorously: with
    error-free observations computed from known coordinates the adjustment returns them."""
    from seqadjust.engine.geometry.frames import GeodeticFrame
    from seqadjust.engine.geometry.geodetic import predict, HDIST, AZIMUTH, ZENITH, SLOPE
    frame = GeodeticFrame("EPSG:32633", (840000.0, 5500000.0, 300.0))
    truth = np.array([[840000.0, 5500000.0, 300.0], [841500.0, 5500800.0, 320.0],
                      [843100.0, 5499900.0, 290.0], [842000.0, 5498500.0, 350.0]])
    loc = frame.to_frame(truth)
    level = frame.level_rotations(loc)
    obs = []
    for s, t in ((0, 1), (1, 2), (2, 3), (3, 0), (0, 2), (1, 3)):
        args = (loc[[s]], loc[[t]], loc[[s]], level[[s]], level[[s], 2], level[[t], 2], np.zeros(1), np.zeros(1))
        for kind, name in ((SLOPE, "slope_distance"), (ZENITH, "zenith"), (AZIMUTH, "azimuth")):
            val = predict(kind, *args)[0][0]
            unit, sigma = ("m", 0.003) if kind == SLOPE else ("gon", 0.0005)
            obs.append((name, str(s), str(t), val if kind == SLOPE else val * 200 / np.pi, sigma, unit))
    # point 0 fixed; the others start 20 m off
    pts = memory_layer("None?field=point_id:string&field=X:double&field=Y:double&field=Z:double"
                       "&field=fix:string",
                       [[str(i), float(x) + (0 if i == 0 else 20.0), float(y) - (0 if i == 0 else 15.0),
                         float(z), "xyz" if i == 0 else ""] for i, (x, y, z) in enumerate(truth)])
    geo = memory_layer("None?field=obs_id:string&field=kind:string&field=station:string"
                       "&field=target:string&field=value:double&field=sigma:double&field=unit:string",
                       [[str(i), kind, s, t, float(val), sigma, unit]
                        for i, (kind, s, t, val, sigma, unit) in enumerate(obs)])
    out = run("seqadjust:networkadjustment", {
        "POINTS": pts, "GEODETIC": geo, "FRAME": 0, "CRS": "EPSG:32633",
        "OUTPUT_POINTS": str(tmp_path / "a.gpkg"), "OUTPUT_ELLIPSES": "TEMPORARY_OUTPUT",
        "OUTPUT_ORIENTATIONS": "TEMPORARY_OUTPUT", "OUTPUT_RESIDUALS": "TEMPORARY_OUTPUT"})
    rows = {r["point_id"]: r for r in layer_rows(out["OUTPUT_POINTS"])[0]}
    for i, (x, y, z) in enumerate(truth):
        r = rows[str(i)]
        assert abs(float(r["X"]) - x) < 1e-4 and abs(float(r["Y"]) - y) < 1e-4 and abs(float(r["Z"]) - z) < 1e-4
    assert out["SIGMA0"] < 1e-3


def test_qgis_process_import_and_adjust(qgis_profile, tmp_path):
    gkf = os.path.join(GAMA, "gama-local.gkf")
    p = subprocess.run([QGIS_PROCESS, "--json", "run", "seqadjust:importgama", "--", f"INPUT={gkf}",
                        f"OUTPUT_POINTS={tmp_path / 'p.csv'}", f"OUTPUT_GEODETIC={tmp_path / 'g.csv'}"],
                       env=qgis_profile, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    p = subprocess.run([QGIS_PROCESS, "--json", "run", "seqadjust:networkadjustment", "--",
                        f"POINTS={tmp_path / 'p.csv'}", f"GEODETIC={tmp_path / 'g.csv'}", "FRAME=1",
                        f"OUTPUT_POINTS={tmp_path / 'a.gpkg'}", "OUTPUT_ELLIPSES=TEMPORARY_OUTPUT",
                        "OUTPUT_ORIENTATIONS=TEMPORARY_OUTPUT", f"OUTPUT_RESIDUALS={tmp_path / 'r.csv'}"],
                       env=qgis_profile, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)["results"]
    m, ref = _expected("gama-local")
    assert res["DOF"] == 37
    assert res["SIGMA0"] * 10.0 == pytest.approx(ref["aposteriori"], rel=1e-5)


def test_correlated_angles_are_imported_and_adjusted_as_gama_does(run, tmp_path):
    """jezerka-ang: angles whose sets carry a <cov-mat> (each angle the difference of two
    directions) are imported with their covariances, and the adjustment reproduces Gama's
    degrees of freedom, m0 and coordinates."""
    imp = run("seqadjust:importgama", {"INPUT": os.path.join(GAMA, "jezerka-ang.gkf"),
                                        "OUTPUT_POINTS": str(tmp_path / "p.csv"),
                                        "OUTPUT_GEODETIC": str(tmp_path / "g.csv"),
                                        "OUTPUT_COVARIANCE": str(tmp_path / "c.csv")})
    assert imp["UNSUPPORTED"] == ""
    out = run("seqadjust:networkadjustment", {"POINTS": imp["OUTPUT_POINTS"], "GEODETIC": imp["OUTPUT_GEODETIC"],
                                              "COVARIANCE": imp["OUTPUT_COVARIANCE"],
                                              "OUTPUT_POINTS": str(tmp_path / "adj.gpkg")})
    m, ref = _expected("jezerka-ang")
    assert out["DOF"] == int(ref["degrees-of-freedom"])
    assert out["SIGMA0"] * ref["apriori"] == pytest.approx(ref["aposteriori"], rel=1e-4)     # Gama: m0 in sigma-apr units
    pts = {r["point_id"]: r for r in layer_rows(out["OUTPUT_POINTS"])[0]}
    for pid, c in ref["order"]:
        axis = m[:, "xy".index(c)]
        assert abs(axis @ np.array([float(pts[pid]["X"]), float(pts[pid]["Y"])]) - ref["points"][pid][c]) < 1e-4


def _import_and_adjust(run, tmp_path, name, **extra):
    imp = run("seqadjust:importgama", {"INPUT": os.path.join(GAMA, name + ".gkf"),
                                        "OUTPUT_POINTS": str(tmp_path / "points.csv"),
                                        "OUTPUT_GEODETIC": str(tmp_path / "geodetic.csv")})
    out = run("seqadjust:networkadjustment", {
        "POINTS": imp["OUTPUT_POINTS"], "GEODETIC": imp["OUTPUT_GEODETIC"],
        "OUTPUT_POINTS": str(tmp_path / "adj.gpkg"), "OUTPUT_REPORT": str(tmp_path / "report.html"),
        **extra})
    return imp, out


def _coordinates_match(name, out):
    m, ref = _expected(name)
    pts = {r["point_id"]: r for r in layer_rows(out["OUTPUT_POINTS"])[0]}
    for pid, c in ref["order"]:
        r = pts[pid]
        value = (m[:, "xy".index(c)] @ np.array([float(r["X"]), float(r["Y"])])) if c in "xy" else float(r["Z"])
        assert abs(value - ref["points"][pid][c]) < 1e-4, (pid, c)
    return ref


def test_free_stations_get_approximations_and_the_report_says_how(run, tmp_path):
    # barta phase 1: two free stations without coordinates, each on 18 known points
    imp, out = _import_and_adjust(run, tmp_path, "ctu/2020-barta-phase_1-1TK")
    ref = _coordinates_match("ctu/2020-barta-phase_1-1TK", out)
    assert out["DOF"] == int(ref["degrees-of-freedom"])
    report = Path(out["OUTPUT_REPORT"]).read_text(encoding="utf-8")
    assert "Approximate coordinates" in report
    assert report.count("free station on 18 known points") == 2


def test_observations_to_undeclared_points_are_left_out_and_said(run, tmp_path):
    imp, out = _import_and_adjust(run, tmp_path, "ctu/2021-talapkova")
    assert "direction 1014 -> 3021: point '3021' is not declared" in imp["UNSUPPORTED"]
    ref = _coordinates_match("ctu/2021-talapkova", out)
    assert out["DOF"] == int(ref["degrees-of-freedom"])
    assert out["SIGMA0"] * 1.0 == pytest.approx(ref["aposteriori"], rel=1e-4)


def test_gamas_linearization_reproduces_gamas_m0(run, tmp_path):
    # Carosio: Gama stops after one linearization and takes m0 from its linearized residuals
    name = "krumm/2D/Carosio_DistanceDirection_fix"
    m, ref = _expected(name)
    _, converged = _import_and_adjust(run, tmp_path, name)
    (tmp_path / "g").mkdir()
    _, as_gama = _import_and_adjust(run, tmp_path / "g", name, LINEARIZATION=1)
    apriori = ref["apriori"]
    assert as_gama["SIGMA0"] * apriori == pytest.approx(ref["aposteriori"], rel=1e-6)
    assert abs(converged["SIGMA0"] * apriori / ref["aposteriori"] - 1) > 3e-4
    _coordinates_match(name, as_gama)
    assert "<td>converged</td>" in Path(converged["OUTPUT_REPORT"]).read_text(encoding="utf-8")
    assert "<td>gama</td>" in Path(as_gama["OUTPUT_REPORT"]).read_text(encoding="utf-8")


def test_relative_precision_of_chosen_and_observed_pairs(run, tmp_path):
    # gama-local: the chosen pair 403, 418 is not observed directly; the standard deviation of its
    # distance against the dense textbook inverse of the normal equations (engine, Gama file)
    from seqadjust.engine.files.gama import read_gama
    from seqadjust.engine.geometry.frames import LocalFrame
    from seqadjust.engine.linearize.geodetic_block import whitening
    from seqadjust.engine.network.adjust import adjust_network, linearize
    from seqadjust.engine.network.from_gama import problem_from_gama
    imp, out = _import_and_adjust(run, tmp_path, "gama-local", RELATIVE_PAIRS="403, 418",
                                  OUTPUT_RELATIVE_ELLIPSES=str(tmp_path / "rel.gpkg"))
    rows = layer_rows(out["OUTPUT_RELATIVE_ELLIPSES"])[0]
    chosen = [r for r in rows if r["relation"] == "chosen"]
    assert [(r["point_a"], r["point_b"]) for r in chosen] == [("403", "418")]
    observed = [r for r in rows if r["relation"] == "observed"]
    assert len(observed) > 20 and all(float(r["s_distance"]) > 0 for r in observed)
    problem = problem_from_gama(read_gama(os.path.join(GAMA, "gama-local.gkf")), LocalFrame())
    res = adjust_network(problem)
    _, A, index = linearize(problem, res.points, res.orientations)
    wa = (whitening(problem.observations) @ A).toarray()
    q = np.linalg.inv(wa.T @ wa) * res.variance_factor
    ids = list(problem.point_ids)
    a, b = ids.index("403"), ids.index("418")
    d = res.points[b] - res.points[a]
    u = d[:2] / np.linalg.norm(d[:2])
    ja, jb = index[a, :2], index[b, :2]
    qd = q[np.ix_(ja, ja)] + q[np.ix_(jb, jb)] - q[np.ix_(ja, jb)] - q[np.ix_(jb, ja)]
    assert float(chosen[0]["s_distance"]) == pytest.approx(np.sqrt(u @ qd @ u), rel=1e-8)
    assert float(chosen[0]["distance"]) == pytest.approx(np.linalg.norm(d), rel=1e-12)


def test_chosen_pairs_without_the_relative_output_are_refused(run, tmp_path):
    from qgis.core import QgsProcessingException
    with pytest.raises(QgsProcessingException, match="OUTPUT_RELATIVE_ELLIPSES"):
        _import_and_adjust(run, tmp_path, "gama-local", RELATIVE_PAIRS="403, 418")
    (tmp_path / "b").mkdir()
    with pytest.raises(QgsProcessingException, match="RELATIVE_PAIRS: no point 9999"):
        _import_and_adjust(run, tmp_path / "b", "gama-local", RELATIVE_PAIRS="403, 9999",
                           OUTPUT_RELATIVE_ELLIPSES=str(tmp_path / "b" / "rel.gpkg"))
