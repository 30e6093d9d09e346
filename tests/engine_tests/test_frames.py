"""The geodetic frame against independent pyproj paths."""
import numpy as np
from pyproj import Proj, Transformer

from engine.geometry.frames import GeodeticFrame, LocalFrame


def test_block_frame_is_a_rigid_transform_of_wgs84_ecef():
    frame = GeodeticFrame("EPSG:32633", (750000.0, 5500000.0, 300.0))
    pts = np.array([[740000.0, 5490000.0, 120.0], [760000.0, 5510000.0, 2500.0],
                    [755000.0, 5495000.0, -20.0]])
    local = frame.to_frame(pts)
    # independent: pyproj's own CRS-to-geocentric transformation (EPSG:4978, same ellipsoid)
    t = Transformer.from_crs("EPSG:32633", "EPSG:4978", always_xy=True)
    ecef = np.stack(t.transform(pts[:, 0], pts[:, 1], pts[:, 2]), axis=-1)
    # distances are preserved exactly by a rigid transform
    for i in range(3):
        for j in range(i):
            assert abs(np.linalg.norm(local[i] - local[j]) - np.linalg.norm(ecef[i] - ecef[j])) < 1e-6
    assert np.abs(frame.from_frame(local) - pts).max() < 1e-6


def test_level_rotation_up_axis_is_the_ellipsoid_normal():
    frame = GeodeticFrame("EPSG:4326", (15.0, 50.0, 0.0))
    pts = np.array([[15.3, 50.2, 100.0]])
    local = frame.to_frame(pts)
    up = frame.level_rotations(local)[0][2]
    above = frame.to_frame(pts + [0, 0, 10.0])
    assert np.allclose((above - local)[0] / 10.0, up, atol=1e-9)


def test_grid_convergence_matches_pyproj_factors():
    frame = GeodeticFrame("EPSG:32633", (700000.0, 5500000.0, 0.0))
    pts = np.array([[700000.0, 5500000.0, 0.0], [300000.0, 5200000.0, 0.0]])
    gamma = frame.grid_convergence(frame.to_frame(pts))
    lon, lat = Transformer.from_crs("EPSG:32633", "EPSG:4326", always_xy=True).transform(pts[:, 0], pts[:, 1])
    f = Proj("EPSG:32633").get_factors(lon, lat)
    # east of the central meridian in the north, grid north is clockwise from true north
    assert gamma[0] > 0 > gamma[1]
    assert np.allclose(np.abs(np.degrees(gamma)), np.abs(f.meridian_convergence), atol=1e-6)


def test_local_frame_is_identity():
    frame = LocalFrame(origin=[10.0, 20.0, 0.0])
    x = np.array([[11.0, 22.0, 3.0]])
    assert np.allclose(frame.from_frame(frame.to_frame(x)), x)
    assert np.allclose(frame.level_rotations(frame.to_frame(x)), np.eye(3))
