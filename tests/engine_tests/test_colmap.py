"""COLMAP sparse models (engine.files.colmap) and their placement in the block's frame
(engine.files.georeference): simulated blocks written by an independent writer (colmap_writer,
text and binary, in a model frame a random similarity away) read back equal to their tables
once placed by their photos' positions; placed by control points measured in the images, the
imported block adjusts to its truth within its statistical bounds; a gross reference is
dropped by the robust fit and reported; every COLMAP camera model is taken or refused by name;
malformed and hostile files are refused with the file and line or record named."""
import os

import numpy as np
import pytest
from scipy.stats import chi2

from colmap_writer import write_model
from engine.errors import InputError
from engine.files.colmap import camera_row, colmap_block, import_colmap, read_colmap
from engine.files.georeference import fit_placement, place_photos
from engine.geometry.similarity import fit_similarity
from engine.problem.build import build_problem
from engine.problem.tables import Table
from engine.solve.solver import adjust
from pixel_tables import simulated_tables


def _random_similarity(seed, scale=0.02):
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    return scale, q * np.sign(np.linalg.det(q)), rng.normal(0, 5, 3)


def _import(folder, photos=None, crs=None):
    """The model read and, with reference ``photos`` (their own positions), placed."""
    model = read_colmap(folder)
    cameras, names, cams, centres, axes, meas, notes = colmap_block(model, pixel_size=0.012, image_sigma=0.4)
    placement = None
    if photos is not None:
        index = {p: k for k, p in enumerate(photos["photo_id"])}
        ref = np.array([[photos[c][index[n]] for c in "XYZ"] for n in names])
        placement = fit_placement(centres, ref, list(names), ["photo"] * len(names), crs)
        xyz, angles = place_photos(placement, centres, axes)
    return model, cameras, names, cams, xyz, angles, meas, notes, placement


@pytest.mark.parametrize("kind,crs", [("txt", None), ("bin", None), ("bin", "EPSG:32632")])
def test_a_model_placed_by_its_photo_positions_reads_back_its_tables(tmp_path, kind, crs):
    """The simulated block (camera with fx != fy, the OpenCV lens with k3 as FULL_OPENCV) in a
    model frame of scale 0.02, a random rotation and shift (of the local frame, or of Earth-centred
    coordinates for UTM 32N): read, placed by the photos' own positions, the cameras, centres,
    attitudes and measurements equal the tables written; the placement's residuals vanish."""
    t = simulated_tables(crs, affinity=False)
    t["cameras"]["b1"] = np.array([0.0023])
    write_model(tmp_path, t, kind, crs, _random_similarity(3))
    model, cameras, names, _, xyz, angles, meas, notes, placement = _import(tmp_path, t["photos"], crs)
    assert model.kind == kind and notes == []
    c = cameras.columns
    for k in ("focal_mm", "x0_mm", "y0_mm", "k1", "k2", "k3", "p1", "p2", "b1"):
        np.testing.assert_allclose(c[k], t["cameras"][k], rtol=1e-12, atol=1e-14, err_msg=k)
    assert list(names) == list(t["photos"]["photo_id"])
    np.testing.assert_allclose(xyz, np.stack([t["photos"][k] for k in "XYZ"], -1), rtol=0, atol=2e-6)
    np.testing.assert_allclose(angles, np.stack([t["photos"][k] for k in ("omega", "phi", "kappa")], -1),
                               rtol=0, atol=1e-7)
    assert np.abs(placement.residuals).max() < 2e-6 and placement.used.all()
    ids = sorted(set(t["measurements"]["point_id"]))
    number = {p: f"p{k + 1}" for k, p in enumerate(ids)}
    m = t["measurements"]
    want = {(a, number[b]): (x, y) for a, b, x, y in zip(m["photo_id"], m["point_id"], m["x"], m["y"])}
    got = {(a, b): (x, y) for a, b, x, y in zip(*(meas.columns[k] for k in ("photo_id", "point_id", "x", "y")))}
    assert got == want


def test_a_model_placed_by_control_adjusts_to_its_truth(tmp_path):
    """The true photos in a model frame (scale 0.02, random rotation and shift), the control
    points kept out of the model and measured in the images: intersected in the model, they
    place it (UTM 32N, a robust similarity in the local level frame); the imported block with
    its control then adjusts, and its check points agree with their truth within chi-square
    bounds, as the simulated block itself does."""
    t = simulated_tables("EPSG:32632", seed=8, affinity=False)
    ctrl = t["control"]
    truth = dict(t["true_photos"], camera_id=t["photos"]["camera_id"])
    write_model(tmp_path, dict(t, photos=truth), "bin", "EPSG:32632", _random_similarity(5),
                skip_points=set(ctrl["point_id"]))
    m = t["measurements"]
    is_ctrl = np.isin(m["point_id"], ctrl["point_id"])
    measured = Table("CONTROL_MEASUREMENTS", {k: m[k][is_ctrl] for k in ("photo_id", "point_id", "x", "y")})
    control = Table("CONTROL", dict(ctrl))
    imported = import_colmap(str(tmp_path), 0.012, 0.4167, control=control, control_measurements=measured,
                             crs="EPSG:32632")
    placement = imported.placement
    assert set(placement.kinds) == {"control"} and len(placement.ids) == int(np.sum(ctrl["kind"] == "full"))
    rms = np.sqrt(np.nanmean(placement.residuals ** 2, axis=0))
    assert rms[0] < 0.1 and rms[2] < 0.3, rms        # control sigma 0.02/0.03 m plus the intersection
    photos, all_meas = imported.tables["photos"], imported.tables["measurements"]
    xyz = np.stack([photos.columns[k] for k in "XYZ"], -1)
    true_xyz = np.stack([t["true_photos"][k] for k in "XYZ"], -1)
    assert np.abs(xyz - true_xyz).max() < 1.0
    assert all_meas.n == len(m["x"])
    cameras = imported.tables["cameras"]
    p = build_problem(cameras, photos, all_meas, control, frame="geodetic", crs="EPSG:32632", units="px")
    r = adjust(p)
    assert r.converged and 0.8 < r.sigma0 < 1.25
    ids = list(p.points.ids)
    xyz_pts = p.frame.from_frame(r.state.points)
    tp = t["true_points"]
    z2 = []
    for pid in ctrl["point_id"][ctrl["kind"] == "check"]:
        i, k = ids.index(pid), list(tp["point_id"]).index(pid)
        d = p.frame.level_rotations(r.state.points[i:i + 1])[0] @ (
            r.state.points[i] - p.frame.to_frame(np.array([[tp[c][k] for c in "XYZ"]]))[0])
        cov = p.frame.level_rotations(r.state.points[i:i + 1])[0] @ r.point_cov[i] @ \
            p.frame.level_rotations(r.state.points[i:i + 1])[0].T
        z2.append(float(d @ np.linalg.solve(cov, d)))
    assert len(z2) == 2 and np.isfinite(xyz_pts).all()
    assert sum(z2) < chi2.ppf(0.999, 3 * len(z2)), z2


def test_a_gross_photo_position_is_dropped_and_reported(tmp_path):
    """One photo's reference position 50 m off (a bad GNSS fix): the robust fit leaves it out,
    reports its residual, and places the others as if it were not there."""
    t = simulated_tables(affinity=False)
    write_model(tmp_path, t, "txt", None, _random_similarity(7))
    model = read_colmap(tmp_path)
    _, names, _, centres, axes, _, _ = colmap_block(model, pixel_size=0.012)
    ref = np.stack([t["photos"][k] for k in "XYZ"], -1).astype(float)
    ref[3] += (30.0, -40.0, 0.0)
    placement = fit_placement(centres, ref, list(names), ["photo"] * len(names))
    assert not placement.used[3] and placement.used.sum() == len(names) - 1
    assert abs(np.linalg.norm(placement.residuals[3]) - 50.0) < 1e-3
    xyz, _ = place_photos(placement, centres, axes)
    np.testing.assert_allclose(np.delete(xyz, 3, 0), np.delete(ref, 3, 0), atol=2e-6, rtol=0)


def test_the_similarity_fit_equals_umeyamas_on_a_known_transform():
    """Umeyama's closed form recovers a known similarity exactly, and a reflection is never
    returned for points whose best orthogonal map is one (the det correction)."""
    rng = np.random.default_rng(2)
    x = rng.normal(size=(12, 3))
    s, r, t = 3.5, *_random_similarity(4)[1:]
    fit = fit_similarity(x, s * x @ r.T + t)
    assert abs(fit.scale - s) < 1e-12 and np.abs(fit.rotation - r).max() < 1e-12 and np.abs(fit.shift - t).max() < 1e-11
    mirrored = x * np.array([1.0, 1.0, -1.0])
    fit = fit_similarity(x, mirrored)
    assert np.linalg.det(fit.rotation) > 0


@pytest.mark.parametrize("model,params,want", [
    ("SIMPLE_PINHOLE", [2000.0, 1010.0, 740.0], dict(focal_mm=2.0, x0_mm=0.01, y0_mm=0.01, b1=0.0)),  # rows down: cy above the centre
    ("PINHOLE", [2010.0, 2000.0, 1000.0, 750.0], dict(focal_mm=2.0, x0_mm=0.0, y0_mm=0.0, b1=0.01)),
    ("SIMPLE_RADIAL", [2000.0, 1000.0, 750.0, -0.03], dict(focal_mm=2.0, k1=-0.03, k2=0.0)),
    ("RADIAL", [2000.0, 1000.0, 750.0, -0.03, 0.004], dict(k1=-0.03, k2=0.004)),
    ("OPENCV", [2000.0, 2000.0, 1000.0, 750.0, -0.03, 0.004, 1e-4, -2e-4], dict(k1=-0.03, p1=1e-4, p2=-2e-4, k3=0.0)),
    ("FULL_OPENCV", [2000.0, 2000.0, 1000.0, 750.0, -0.03, 0.004, 1e-4, -2e-4, 5e-4, 0, 0, 0], dict(k3=5e-4)),
])
def test_every_colmap_model_with_a_counterpart_is_taken(model, params, want):
    row = camera_row(model, 2000.0, 1500.0, params, 0.001, "cameras.txt, camera 1")
    assert row["distortion_model"] == "opencv"
    for k, v in want.items():
        assert row[k] == pytest.approx(v, abs=1e-12), k


@pytest.mark.parametrize("model,params,words", [
    ("OPENCV_FISHEYE", [2000.0, 2000.0, 1000.0, 750.0, 0, 0, 0, 0], ["OPENCV_FISHEYE", "no photogrammetric counterpart"]),
    ("FOV", [2000.0, 2000.0, 1000.0, 750.0, 0.9], ["FOV"]),
    ("FULL_OPENCV", [2000.0, 2000.0, 1000.0, 750.0, 0, 0, 0, 0, 0, 1e-3, 0, 0], ["k4, k5, k6"]),
])
def test_models_without_a_counterpart_are_refused_by_name(model, params, words):
    with pytest.raises(InputError) as exc:
        camera_row(model, 2000.0, 1500.0, params, 0.001, "cameras.txt, camera 1")
    for w in words + ["cameras.txt, camera 1"]:
        assert w in str(exc.value)


def _refused(folder, *words):
    with pytest.raises(InputError) as exc:
        read_colmap(str(folder))
    for w in words:
        assert w in str(exc.value), (w, str(exc.value))


def test_malformed_and_hostile_models_are_refused_by_name(tmp_path):
    t = simulated_tables(affinity=False)
    good = tmp_path / "good"
    write_model(good, t, "bin")
    data = (good / "images.bin").read_bytes()
    cut = tmp_path / "cut"
    write_model(cut, t, "bin")
    (cut / "images.bin").write_bytes(data[: len(data) // 2])
    _refused(cut, "images.bin", "cut short")
    huge = tmp_path / "huge"
    write_model(huge, t, "bin")
    (huge / "images.bin").write_bytes((2 ** 62).to_bytes(8, "little") + data[8:])
    _refused(huge, "images.bin", "records announced")
    text = tmp_path / "text"
    write_model(text, t, "txt")
    lines = (text / "cameras.txt").read_text().splitlines()
    (text / "cameras.txt").write_text("\n".join(lines[:1] + [lines[1].replace("FULL_OPENCV", "FULL_OPENCV x")]) + "\n")
    _refused(text, "cameras.txt", "line 2")
    (text / "cameras.txt").write_text("1 KANNALA 10 10 1 2 3\n")
    _refused(text, "cameras.txt, line 1", "unknown model 'KANNALA'")
    write_model(text, t, "txt")
    images = (text / "images.txt").read_text().splitlines()
    images[1] = images[1].replace(" 1 S1_001", " 7 S1_001")
    (text / "images.txt").write_text("\n".join(images) + "\n")
    _refused(text, "images.txt", "names camera 7")
    _refused(tmp_path / "nothing", "is not a folder")
    os.makedirs(tmp_path / "empty")
    _refused(tmp_path / "empty", "neither cameras.bin")


def test_a_binary_model_written_by_colmap_itself_reads_as_its_text():
    """data/colmap_pycolmap: a text model and the binary COLMAP's own library (pycolmap 4.2.1)
    wrote from it, with COLMAP 3.12's rigs and frames beside: the same cameras, poses and
    observations, bit for bit."""
    here = os.path.join(os.path.dirname(__file__), "data", "colmap_pycolmap")
    a, b = read_colmap(os.path.join(here, "txt")), read_colmap(os.path.join(here, "bin"))
    assert (a.kind, b.kind) == ("txt", "bin") and len(a.images) == len(b.images) == 10
    assert {k: v[0] for k, v in a.cameras.items()} == {k: v[0] for k, v in b.cameras.items()} == {1: "FULL_OPENCV"}
    np.testing.assert_array_equal(a.cameras[1][3], b.cameras[1][3])
    by_name = {im[1]: im for im in b.images}
    for im in a.images:
        np.testing.assert_allclose(by_name[im[1]][3], im[3], rtol=0, atol=1e-15)
        np.testing.assert_array_equal(by_name[im[1]][4], im[4])

    def observations(m):
        return sorted(zip([m.images[i][1] for i in m.obs_image], m.obs_point, *m.obs_xy.T))
    assert observations(a) == observations(b) and len(observations(a)) == 189
