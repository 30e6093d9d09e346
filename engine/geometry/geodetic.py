"""Geodetic observation equations and their analytic Jacobians, vectorized per kind.

Every observation is referred to the level frame (east, north, up) at its station, given as
the rotation R_S from the block frame (rows e, n, u): a zenith angle measured 10 km from the
block centre uses that station's own normal. With d = (T + ht u_T) - (S + hi u_S) the vector
from instrument to target and (de, dn, du) = R_S d:
    slope_distance       |d|
    horizontal_distance  sqrt(de^2 + dn^2)
    zenith               atan2(sqrt(de^2 + dn^2), du)
    azimuth              atan2(de, dn)            (clockwise from north)
    direction            atan2(de, dn) - o_set    (o_set: the orientation unknown of the set)
    angle                az(S -> T) - az(S -> B)  (clockwise from backsight to target)
    height_difference    h_T - h_S                (ellipsoidal heights; up components here)
No deflection of the vertical, no refraction. The Jacobians here are those of the equations at
fixed level frames; how a station's level frame turns as the station moves (of the order of
1/R, 1e-7 rad per metre) is added where the observations are linearized for the adjustment
(engine.linearize.geodetic_block, from GeodeticFrame.frame_turn_rates).
"""
import numpy as np

KINDS = ("slope_distance", "horizontal_distance", "zenith", "azimuth", "direction", "angle",
         "height_difference", "coordinate_x", "coordinate_y", "coordinate_z", "vector_dx",
         "vector_dy", "vector_dz")
SLOPE, HDIST, ZENITH, AZIMUTH, DIRECTION, ANGLE, HDIFF = range(7)
# observed coordinates of a point and coordinate differences (e.g. GNSS vectors), along the
# axes of the frame's Cartesian system (local: east, north, up; geodetic: Earth-centred X, Y, Z)
COORDINATE_KINDS = (7, 8, 9)
VECTOR_KINDS = (10, 11, 12)
KIND_CODES = {name: i for i, name in enumerate(KINDS)}
ANGULAR = (ZENITH, AZIMUTH, DIRECTION, ANGLE)


def wrap(a):
    """Angles to (-pi, pi]."""
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def set_orientation(station, target, direction, level=None):
    """Orientation unknown of a direction set from its directions (k,) to known points: the
    circular mean o = atan2(mean sin(a - r), mean cos(a - r)) of azimuth a = atan2(de, dn) minus
    direction r. station, target (k, 3); ``level`` (k, 3, 3) block -> level frame at the
    station (None: the first two axes are east and north)."""
    return float(set_orientations(station, target, direction, np.zeros(len(direction), dtype=int), 1, level)[0])


def set_orientations(station, target, direction, set_index, n_sets, level=None):
    """The orientations (n_sets,) of many direction sets at once, each the circular mean
    atan2(sum sin(a - r), sum cos(a - r)) over its rows (set_index (k,)); 0 for a set without
    rows. station, target (k, 3) as :func:`set_orientation`."""
    d = np.asarray(target, dtype=float) - np.asarray(station, dtype=float)
    if level is not None:
        d = np.einsum("kij,kj->ki", level, d)
    diff = np.arctan2(d[:, 0], d[:, 1]) - direction
    return np.arctan2(np.bincount(set_index, np.sin(diff), n_sets), np.bincount(set_index, np.cos(diff), n_sets))


def _horizontal(level, d):
    """(de, dn, du) and the derivatives of the horizontal distance and azimuth by d."""
    loc = np.einsum("kij,kj->ki", level, d)
    de, dn = loc[:, 0], loc[:, 1]
    h2 = de ** 2 + dn ** 2
    h = np.sqrt(h2)
    e, n, u = level[:, 0], level[:, 1], level[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        dh = (de[:, None] * e + dn[:, None] * n) / h[:, None]          # d h / d d
        daz = (dn[:, None] * e - de[:, None] * n) / h2[:, None]        # d atan2(de, dn) / d d
    return loc, h, dh, daz, u


def predict(kind, station, target, backsight, level_s, up_s, up_t, hi, ht):
    """Predicted values (k,) and derivatives by the station, target and backsight positions
    (block frame, (k, 3) each) and by the set orientation (k,), for observations of one kind.

    station/target/backsight: (k, 3) block-frame points (backsight only for angles);
    level_s (k, 3, 3): block -> level frame at the station; up_s, up_t (k, 3): up unit vectors
    at station and target for the instrument and target heights hi, ht (k,)."""
    k = len(station)
    s = station + hi[:, None] * up_s
    t = target + ht[:, None] * up_t
    d = t - s
    j_s = np.zeros((k, 3))
    j_t = np.zeros((k, 3))
    j_b = np.zeros((k, 3))
    j_o = np.zeros(k)
    if kind == SLOPE:
        r = np.linalg.norm(d, axis=1)
        g = d / r[:, None]
        value, j_t, j_s = r, g, -g
    elif kind == HDIST:
        _, h, dh, _, _ = _horizontal(level_s, d)
        value, j_t, j_s = h, dh, -dh
    elif kind == ZENITH:
        loc, h, dh, _, u = _horizontal(level_s, d)
        du = loc[:, 2]
        r2 = h ** 2 + du ** 2
        # z = atan2(h, du): dz = (du dh - h d(du)) / r^2
        g = (du[:, None] * dh - h[:, None] * u) / r2[:, None]
        value, j_t, j_s = np.arctan2(h, du), g, -g
    elif kind in (AZIMUTH, DIRECTION):
        loc, _, _, daz, _ = _horizontal(level_s, d)
        value = np.mod(np.arctan2(loc[:, 0], loc[:, 1]), 2 * np.pi)
        j_t, j_s = daz, -daz
        if kind == DIRECTION:
            j_o = -np.ones(k)
    elif kind == ANGLE:
        loc_t, _, _, daz_t, _ = _horizontal(level_s, d)
        b = backsight - s   # the backsight signal stands on its mark
        loc_b, _, _, daz_b, _ = _horizontal(level_s, b)
        value = np.mod(np.arctan2(loc_t[:, 0], loc_t[:, 1]) - np.arctan2(loc_b[:, 0], loc_b[:, 1]),
                       2 * np.pi)
        j_t, j_b = daz_t, -daz_b
        j_s = -daz_t + daz_b
    elif kind == HDIFF:
        # heights along each point's own normal: dh = u_T . dT - u_S . dS (to first order)
        value = None   # computed by the caller from the frame's heights
        j_t, j_s = up_t, -up_s
    else:
        raise ValueError(f"unknown kind {kind}")
    return value, j_s, j_t, j_b, j_o
