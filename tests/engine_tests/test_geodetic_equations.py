"""Geodetic observation equations: values against textbook formulas, Jacobians against central
differences, with tilted station frames as in the geodetic frame."""
import numpy as np
import pytest

from engine.geometry.frames import enu_rotation
from engine.geometry.geodetic import (ANGLE, AZIMUTH, DIRECTION, HDIST, SLOPE, ZENITH, predict, wrap)

RNG = np.random.default_rng(8)
K = 20
STATION = RNG.normal(0, 500, (K, 3))
TARGET = STATION + RNG.normal(0, 300, (K, 3))
BACK = STATION + RNG.normal(0, 300, (K, 3))
LEVEL = enu_rotation(RNG.uniform(0, 1, K), RNG.uniform(0.5, 1.0, K))
UP_S = LEVEL[:, 2]
UP_T = LEVEL[:, 2]
HI = RNG.uniform(1.2, 1.7, K)
HT = RNG.uniform(0.0, 2.0, K)


def _value(kind, s, t, b):
    return predict(kind, s, t, b, LEVEL, UP_S, UP_T, HI, HT)[0]


def test_values_are_the_textbook_quantities():
    d = (TARGET + HT[:, None] * UP_T) - (STATION + HI[:, None] * UP_S)
    loc = np.einsum("kij,kj->ki", LEVEL, d)
    assert np.allclose(_value(SLOPE, STATION, TARGET, BACK), np.linalg.norm(d, axis=1))
    assert np.allclose(_value(HDIST, STATION, TARGET, BACK), np.hypot(loc[:, 0], loc[:, 1]))
    # zenith: cos z = du / |d|
    assert np.allclose(np.cos(_value(ZENITH, STATION, TARGET, BACK)), loc[:, 2] / np.linalg.norm(d, axis=1))
    az = _value(AZIMUTH, STATION, TARGET, BACK)
    assert np.allclose(np.sin(az) * np.hypot(loc[:, 0], loc[:, 1]), loc[:, 0])
    assert np.all((az >= 0) & (az < 2 * np.pi))


@pytest.mark.parametrize("kind", [SLOPE, HDIST, ZENITH, AZIMUTH, DIRECTION, ANGLE])
def test_jacobians_by_central_differences(kind):
    _, js, jt, jb, jo = predict(kind, STATION, TARGET, BACK, LEVEL, UP_S, UP_T, HI, HT)
    h = 1e-4
    for which, jac in (("s", js), ("t", jt), ("b", jb)):
        for c in range(3):
            e = np.zeros(3)
            e[c] = h
            args_p = [STATION, TARGET, BACK]
            args_m = [STATION, TARGET, BACK]
            i = "stb".index(which)
            args_p = [a + e if n == i else a for n, a in enumerate(args_p)]
            args_m = [a - e if n == i else a for n, a in enumerate(args_m)]
            fd = wrap(_value(kind, *args_p) - _value(kind, *args_m)) / (2 * h)
            assert np.abs(fd - jac[:, c]).max() < 1e-7 * max(1.0, np.abs(jac).max()), (which, c)
    if kind == DIRECTION:
        assert np.all(jo == -1.0)


def test_azimuth_in_the_geodetic_frame_agrees_with_the_geodesic_azimuth():
    """Independent: pyproj's geodesic forward azimuth on the ellipsoid. Over a few kilometres
    the normal-section azimuth at the station and the geodesic one agree to ~1e-8 rad."""
    from pyproj import Geod, Transformer
    from engine.geometry.frames import GeodeticFrame
    frame = GeodeticFrame("EPSG:32633", (840000.0, 5500000.0, 0.0))
    pts = np.array([[840000.0, 5500000.0, 0.0], [843500.0, 5502200.0, 0.0], [838000.0, 5496500.0, 0.0]])
    loc = frame.to_frame(pts)
    level = frame.level_rotations(loc)
    lon, lat = Transformer.from_crs("EPSG:32633", "EPSG:4326", always_xy=True).transform(pts[:, 0], pts[:, 1])
    geod = Geod(ellps="WGS84")
    for t in (1, 2):
        az = predict(AZIMUTH, loc[[0]], loc[[t]], loc[[0]], level[[0]], level[[0], 2], level[[t], 2],
                     np.zeros(1), np.zeros(1))[0][0]
        fwd, _, dist = geod.inv(lon[0], lat[0], lon[t], lat[t])
        assert abs(wrap(az - np.radians(fwd))) < 5e-8
        # and the zenith angle of a target on the ellipsoid dips below the horizon by ~ s / 2R
        z = predict(ZENITH, loc[[0]], loc[[t]], loc[[0]], level[[0]], level[[0], 2], level[[t], 2],
                    np.zeros(1), np.zeros(1))[0][0]
        assert abs((z - np.pi / 2) - dist / (2 * 6.38e6)) < 0.01 * dist / (2 * 6.38e6)
