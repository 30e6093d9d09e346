"""Exports (engine.files.exports): the Metashape cameras XML and the COLMAP text model of a
simulated UTM block read back through their importers (whose conventions the real SXB project
and COLMAP's own library checked) to the same cameras, centres and attitudes; the map-grid
attitudes of the CSV exports against the grid bearing of the image axis computed with pyproj
alone; cameras the forward model cannot hold are refused by name."""
import numpy as np
import pytest
from pyproj import Transformer

from engine.errors import InputError
from engine.files.colmap import colmap_block, read_colmap
from engine.files.exports import colmap_text, grid_angles, metashape_cameras_xml, opk_csv
from engine.files.georeference import fit_placement, place_photos
from engine.files.metashape import read_metashape
from engine.geometry.frames import GeodeticFrame
from engine.geometry.rotation import rotation_matrix
from pixel_tables import simulated_tables


def _block():
    t = simulated_tables("EPSG:32632", seed=2)
    ph = t["photos"]
    xyz = np.stack([ph[k] for k in "XYZ"], -1).astype(float)
    angles = np.stack([ph[k] for k in ("omega", "phi", "kappa")], -1).astype(float)
    return t, xyz, angles, GeodeticFrame("EPSG:32632", xyz.mean(axis=0))


def test_metashape_cameras_xml_reads_back_through_the_importer(tmp_path):
    t, xyz, angles, frame = _block()
    xml = metashape_cameras_xml(t["cameras"], t["photos"]["photo_id"], t["photos"]["camera_id"], frame, xyz, angles,
                                frame.crs.to_wkt())
    (tmp_path / "doc.xml").write_bytes(xml)
    back = read_metashape(str(tmp_path / "doc.xml"))
    c = back.tables["cameras"].columns
    for k in ("focal_mm", "x0_mm", "y0_mm", "k1", "k2", "k3", "p1", "p2", "b1", "b2"):
        np.testing.assert_allclose(c[k], t["cameras"][k], rtol=1e-12, atol=1e-12, err_msg=k)  # mm
    ph = back.tables["photos"].columns
    np.testing.assert_allclose(np.stack([ph[k] for k in "XYZ"], -1), xyz, rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.stack([ph[k] for k in ("omega", "phi", "kappa")], -1), angles, rtol=0, atol=1e-8)


def test_colmap_text_reads_back_through_the_importer(tmp_path):
    t, xyz, angles, frame = _block()
    t["cameras"]["b2"] = np.zeros(1)
    texts = colmap_text(t["cameras"], t["photos"]["photo_id"], t["photos"]["camera_id"], frame, xyz, angles, "origin")
    for name, text in zip(("cameras.txt", "images.txt", "points3D.txt"), texts):
        (tmp_path / name).write_text(text)
    model = read_colmap(str(tmp_path))
    cameras, names, _, centres, axes, meas, _ = colmap_block(model, pixel_size=float(t["cameras"]["pixel_size_mm"][0]))
    for k in ("focal_mm", "x0_mm", "y0_mm", "k1", "k2", "k3", "p1", "p2", "b1"):
        np.testing.assert_allclose(cameras.columns[k], t["cameras"][k], rtol=1e-12, atol=1e-12, err_msg=k)  # mm
    assert meas.n == 0 and list(names) == list(t["photos"]["photo_id"])
    np.testing.assert_allclose(centres, frame.to_frame(xyz), rtol=0, atol=1e-6)
    placement = fit_placement(centres, xyz, list(names), ["photo"] * len(names), "EPSG:32632")
    back_xyz, back_angles = place_photos(placement, centres, axes)
    np.testing.assert_allclose(back_xyz, xyz, rtol=0, atol=1e-5)
    np.testing.assert_allclose(back_angles, angles, rtol=0, atol=1e-7)


def test_grid_attitudes_follow_the_grid_bearing_of_the_image_axes():
    """A photo 2.5 degrees of longitude east of UTM 32N's central meridian: the image x axis of
    its level-frame attitude, stepped 100 m along in east-north-up and converted to UTM by pyproj,
    has the grid bearing that the map-grid attitude gives it; they differ from the level ones by
    about the meridian convergence (about 1.8 degrees there)."""
    e, n = Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True).transform(11.5, 47.0)
    xyz = np.array([[e, n, 1500.0]])
    angles = np.array([[1.2, -0.8, 37.0]])
    frame = GeodeticFrame("EPSG:32632", xyz[0])
    grid = grid_angles(frame, xyz, angles)
    m_level = rotation_matrix(np.radians(angles))[0]
    step = 100.0 * m_level[0]                         # the image x axis in east, north, up
    lon, lat, h = 11.5, 47.0, 1500.0
    enu_to_geo = Transformer.from_pipeline(
        f"+proj=pipeline +step +proj=topocentric +inv +lon_0={lon} +lat_0={lat} +h_0={h} +ellps=WGS84 "
        "+step +proj=cart +inv +ellps=WGS84 +step +proj=unitconvert +xy_in=rad +xy_out=deg")
    lon2, lat2, _ = enu_to_geo.transform(*step)
    e2, n2 = Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True).transform(lon2, lat2)
    bearing = np.degrees(np.arctan2(e2 - e, n2 - n))
    m_grid = rotation_matrix(np.radians(grid))[0]
    want = np.degrees(np.arctan2(m_grid[0, 0], m_grid[0, 1]))
    assert abs((bearing - want + 180) % 360 - 180) < 2e-4
    assert 1.5 < abs(grid[0, 2] - angles[0, 2]) < 2.0
    text = opk_csv(["a"], xyz, grid, crs_name="EPSG:32632")
    assert "map grid" in text and text.splitlines()[1] == "photo_id,X,Y,Z,omega,phi,kappa"


def test_cameras_the_forward_model_cannot_hold_are_refused(tmp_path):
    t, xyz, angles, frame = _block()
    t["cameras"]["distortion_model"] = np.array(["brown"])
    with pytest.raises(InputError, match="brown correction model"):
        metashape_cameras_xml(t["cameras"], t["photos"]["photo_id"], t["photos"]["camera_id"], frame, xyz, angles)
    t["cameras"]["distortion_model"] = np.array(["opencv"])
    t["cameras"]["e3"] = np.array([0.001])
    with pytest.raises(InputError, match="e3"):
        colmap_text(t["cameras"], t["photos"]["photo_id"], t["photos"]["camera_id"], frame, xyz, angles)
