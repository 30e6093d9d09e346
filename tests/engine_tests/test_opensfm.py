"""OpenSfM / OpenDroneMap reconstructions (engine.files.opensfm): a simulated UTM block written by
an independent writer (opensfm_writer) in a topocentric frame reads back equal to its tables
(cameras, photos in the CRS, tie points, GCPs with their pixel convention); without the reference
latitude and longitude its GCPs place it, and the imported block adjusts to its truth; every
camera type is taken or refused by name; malformed files are refused with the file and line or
key named."""
import json

import numpy as np
import pytest

from engine.errors import InputError
from engine.files.opensfm import camera_row, import_opensfm
from engine.geometry.rotation import rodrigues
from engine.problem.build import build_problem
from engine.solve.solver import adjust
from opensfm_writer import write_reconstruction
from pixel_tables import simulated_tables
from scipy.spatial.transform import Rotation


def _similarity(seed):
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    return 0.1, q * np.sign(np.linalg.det(q)), rng.normal(0, 5, 3)


def test_a_topocentric_reconstruction_reads_back_its_tables(tmp_path):
    t = simulated_tables("EPSG:32632", seed=3, affinity=False)
    t["cameras"]["b1"] = np.array([0.0017])
    track = write_reconstruction(tmp_path, t, "EPSG:32632")
    out = import_opensfm(str(tmp_path / "reconstruction.json"), str(tmp_path / "gcp_list.txt"), pixel_size=0.012,
                         image_sigma=0.4)
    assert out.crs == "EPSG:32632" and out.notes == []
    c = out.tables["cameras"].columns
    for k in ("focal_mm", "x0_mm", "y0_mm", "k1", "k2", "k3", "p1", "p2", "b1"):
        np.testing.assert_allclose(c[k], t["cameras"][k], rtol=1e-12, atol=1e-14, err_msg=k)
    ph = out.tables["photos"].columns
    order = [list(ph["photo_id"]).index(p) for p in t["photos"]["photo_id"]]
    for k in "XYZ":
        np.testing.assert_allclose(ph[k][order], t["photos"][k], rtol=0, atol=1e-5, err_msg=k)
    for k in ("omega", "phi", "kappa"):
        np.testing.assert_allclose(ph[k][order], t["photos"][k], rtol=0, atol=1e-8, err_msg=k)
    m, got = t["measurements"], out.tables["measurements"].columns
    ctrl = t["control"]
    full = set(ctrl["point_id"][ctrl["kind"] == "full"])
    want = {(a, f"t{track[b]}" if b in track else b): (x, y) for a, b, x, y in zip(m["photo_id"], m["point_id"], m["x"], m["y"])
            if b in track or b in full}
    have = {(a, b): (x, y) for a, b, x, y in zip(got["photo_id"], got["point_id"], got["x"], got["y"])}
    assert have.keys() == want.keys()
    assert max(np.abs(np.subtract(have[k], want[k])).max() for k in want) < 1e-8
    g = out.tables["control"].columns
    assert set(g["point_id"]) == full
    for k in "XYZ":
        want_xyz = {p: v for p, v in zip(ctrl["point_id"], ctrl[k])}
        assert all(abs(v - want_xyz[p]) < 1e-9 for p, v in zip(g["point_id"], g[k]))


def test_a_reconstruction_without_reference_is_placed_by_its_gcps_and_adjusts(tmp_path):
    t = simulated_tables("EPSG:32632", seed=5, affinity=False)
    truth = dict(t["true_photos"], camera_id=t["photos"]["camera_id"])
    write_reconstruction(tmp_path, dict(t, photos=truth), "EPSG:32632", topocentric=False, similarity=_similarity(2),
                         gcp_names=False)
    out = import_opensfm(str(tmp_path / "reconstruction.json"), str(tmp_path / "gcp_list.txt"), pixel_size=0.012,
                         image_sigma=0.4167, gcp_sigma_xy=0.02, gcp_sigma_z=0.03)
    assert out.placement is not None and set(out.placement.kinds) == {"control"}
    ph = out.tables["photos"].columns
    true_xyz = {p: np.array([t["true_photos"][k][j] for k in "XYZ"]) for j, p in enumerate(t["true_photos"]["photo_id"])}
    assert max(np.abs(np.array([ph[k][j] for k in "XYZ"]) - true_xyz[p]).max() for j, p in enumerate(ph["photo_id"])) < 1.0
    assert all(p.startswith("gcp") for p in out.tables["control"].columns["point_id"])
    tab = out.tables
    p = build_problem(tab["cameras"], tab["photos"], tab["measurements"], tab["control"], frame="geodetic",
                      crs="EPSG:32632", units="px")
    r = adjust(p)
    assert r.converged and 0.8 < r.sigma0 < 1.25


def test_rodrigues_equals_scipys_rotation_vectors():
    v = np.random.default_rng(1).normal(size=(20, 3))
    np.testing.assert_allclose(rodrigues(v), Rotation.from_rotvec(v).as_matrix(), atol=1e-14)
    np.testing.assert_allclose(rodrigues(np.zeros((1, 3)))[0], np.eye(3))


@pytest.mark.parametrize("cam,want", [
    ({"projection_type": "perspective", "width": 4000, "height": 3000, "focal": 0.85, "k1": -0.1, "k2": 0.01},
     dict(focal_mm=0.85 * 4000 * 0.001, x0_mm=0.0, k1=-0.1, k2=0.01, b1=0.0)),
    ({"projection_type": "brown", "width": 3000, "height": 4000, "focal_x": 0.86, "focal_y": 0.85, "c_x": 0.01,
      "c_y": -0.02, "k1": -0.1, "k2": 0.01, "k3": 0.001, "p1": 1e-4, "p2": 2e-4},
     dict(focal_mm=3.4, x0_mm=0.04, y0_mm=0.08, b1=0.04, k3=0.001, p1=1e-4, p2=2e-4)),
])
def test_camera_types_with_a_counterpart_are_taken(cam, want):
    row = camera_row(cam, 0.001, "reconstruction.json cameras['c']")
    for k, v in want.items():
        assert row[k] == pytest.approx(v, abs=1e-12), k


@pytest.mark.parametrize("kind", ["fisheye", "spherical", "dual", "fisheye_opencv"])
def test_camera_types_without_a_counterpart_are_refused(kind):
    with pytest.raises(InputError) as exc:
        camera_row({"projection_type": kind, "width": 10, "height": 10, "focal": 1}, 0.001, "reconstruction.json cameras['c']")
    assert kind in str(exc.value) and "cameras['c']" in str(exc.value)


def _refused(path, *words, **kw):
    with pytest.raises(InputError) as exc:
        import_opensfm(str(path), **kw)
    for w in words:
        assert w in str(exc.value), (w, str(exc.value))


def test_malformed_reconstructions_are_refused_by_name(tmp_path):
    t = simulated_tables("EPSG:32632", affinity=False)
    write_reconstruction(tmp_path, t, "EPSG:32632")
    rec = tmp_path / "reconstruction.json"
    good = rec.read_text()
    rec.write_text(good[: len(good) // 2])
    _refused(rec, "reconstruction.json", "not JSON")
    data = json.loads(good)
    shot = next(iter(data[0]["shots"]))
    data[0]["shots"][shot]["rotation"] = [1, "x", 3]
    rec.write_text(json.dumps(data))
    _refused(rec, f"shots['{shot}']", "three numbers")
    data = json.loads(good)
    del data[0]["shots"][shot]["camera"]
    rec.write_text(json.dumps(data))
    _refused(rec, f"shots['{shot}']", "'camera' is missing")
    rec.write_text(good)
    tracks = tmp_path / "tracks.csv"
    kept = tracks.read_text()
    lines = kept.splitlines()
    lines[3] = lines[3].replace("\t", " ")
    tracks.write_text("\n".join(lines) + "\n")
    _refused(rec, "tracks.csv", "line 4")
    tracks.write_text(kept)
    gcp = tmp_path / "gcp_list.txt"
    gcp.write_text("NOT A CRS\n1 2 3 4 5 S1_001\n")
    _refused(rec, "gcp_list.txt", "line 1", "not a CRS", gcp_list=str(gcp))
    gcp.write_text("EPSG:32632\n1 2 3 4 S1_001\n")
    _refused(rec, "gcp_list.txt", "line 2", gcp_list=str(gcp))
    rec.write_text("[" * 100000 + "]" * 100000)
    _refused(rec, "reconstruction.json", "not JSON")
