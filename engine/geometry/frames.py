"""Computation frames: where coordinates become Cartesian.

The engine never treats map-projection coordinates as Cartesian. Every frame maps the user's
coordinates (E, N, h or X, Y, Z) to a Cartesian *block frame* and back, and gives for each
position the rotation from the block frame to the local level frame (east, north, up) there,
which is what photo attitudes, control sigmas and output precisions refer to.

* :class:`LocalFrame`: the coordinates already are a Cartesian engineering system with parallel
  verticals (close range, a site grid, DBAT/PhotoModeler); identity maps.
* :class:`GeodeticFrame`: the coordinates are in a CRS (projected or geographic) with
  ellipsoidal heights; the block frame is the local level frame at the block centre, a rigid
  rotation and shift of the Earth-centred Cartesian frame (pyproj ``+proj=cart``), so it is exact.
"""
import numpy as np
from pyproj import CRS, Transformer
from pyproj.enums import TransformDirection


def enu_rotation(lon, lat):
    """Rows east, north, up at geodetic (lon, lat) in radians: R with enu = R @ d_ecef.

    e = (-sin l, cos l, 0), n = (-sin p cos l, -sin p sin l, cos p),
    u = (cos p cos l, cos p sin l, sin p) (e.g. Hofmann-Wellenhof, GNSS, eq. 10.15).
    """
    lon = np.atleast_1d(np.asarray(lon, dtype=float))
    lat = np.atleast_1d(np.asarray(lat, dtype=float))
    sl, cl = np.sin(lon), np.cos(lon)
    sp, cp = np.sin(lat), np.cos(lat)
    zero = np.zeros_like(lon)
    e = np.stack([-sl, cl, zero], axis=-1)
    n = np.stack([-sp * cl, -sp * sl, cp], axis=-1)
    u = np.stack([cp * cl, cp * sl, sp], axis=-1)
    return np.stack([e, n, u], axis=-2)


class LocalFrame:
    """Cartesian engineering coordinates: the block frame is the input system itself."""

    name = "local"

    def __init__(self, origin=None):
        # Shifting to an origin near the block keeps the normal equations well scaled.
        self.origin = np.zeros(3) if origin is None else np.asarray(origin, dtype=float)

    def to_frame(self, xyz):
        return np.asarray(xyz, dtype=float) - self.origin

    def from_frame(self, local):
        return np.asarray(local, dtype=float) + self.origin

    def level_rotations(self, local):
        """Block frame -> local level frame at each position: the identity here."""
        return np.broadcast_to(np.eye(3), (len(local), 3, 3)).copy()

    def grid_convergence(self, local):
        """Angle from geodetic north to grid north (rad), zero for an engineering system."""
        return np.zeros(len(local))

    def grid_jacobian(self, local):
        """d(x, y)/d(east, north): the identity for an engineering system."""
        return np.broadcast_to(np.eye(2), (len(local), 2, 2)).copy()

    def grid_axes(self, local):
        """(grid Jacobian, grid convergence) at each position: the identity and zero here."""
        return self.grid_jacobian(local), self.grid_convergence(local)

    def frame_turn_rates(self, local):
        """(m, 2, 3): how the level frame turns per metre moved east / north (zero here:
        parallel verticals)."""
        return np.zeros((len(local), 2, 3))

    def description(self):
        """What rebuilds this frame: ``frame_from_description(frame.description())``."""
        return {"name": self.name, "origin": [float(v) for v in self.origin]}

    def cartesian(self):
        """(R, o): the frame's Cartesian coordinates are x = R x_block + o (here the input system)."""
        return np.eye(3), self.origin.copy()

    def heights(self, local):
        """Heights of block-frame positions: the up coordinate (parallel verticals)."""
        return np.asarray(local, dtype=float)[:, 2] + self.origin[2]

    def ground_differences(self, xyz_a, xyz_b):
        """Differences a - b of input coordinates, in metres along grid east, north, up."""
        return np.asarray(xyz_a, dtype=float) - np.asarray(xyz_b, dtype=float)


class GeodeticFrame:
    """A CRS with ellipsoidal heights, computed rigorously in an Earth-centred frame."""

    name = "geodetic"

    def __init__(self, crs, centre_xyz):
        """``crs``: anything pyproj.CRS accepts (WKT, 'EPSG:xxxx'); ``centre_xyz``: one position
        in that CRS near the block, whose local level frame becomes the block frame."""
        self.crs_input = crs if isinstance(crs, str) else CRS.from_user_input(crs).to_wkt()
        self.centre_input = [float(v) for v in np.ravel(centre_xyz)]
        self.crs = CRS.from_user_input(crs)
        geodetic = self.crs.geodetic_crs
        if geodetic is None:
            raise ValueError(f"CRS {self.crs.name} has no geodetic datum")
        ellipsoid = self.crs.ellipsoid
        self._to_lonlat = Transformer.from_crs(self.crs, geodetic, always_xy=True)
        self._cart = Transformer.from_pipeline(
            "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
            f"+step +proj=cart +a={ellipsoid.semi_major_metre!r} +rf={ellipsoid.inverse_flattening!r}"
            if ellipsoid.inverse_flattening > 0 else
            "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
            f"+step +proj=cart +R={ellipsoid.semi_major_metre!r}")
        self.is_geographic = self.crs.is_geographic
        centre = np.asarray(centre_xyz, dtype=float).reshape(1, 3)
        lon0, lat0, _ = self._lonlat(centre)
        self.origin_ecef = self._ecef(centre)[0]
        self.rotation = enu_rotation(np.radians(lon0), np.radians(lat0))[0]

    def description(self):
        """What rebuilds this frame: ``frame_from_description(frame.description())``."""
        return {"name": self.name, "crs": self.crs_input, "centre": self.centre_input}

    def origin_lonlat(self):
        """(longitude, latitude in degrees, ellipsoidal height in m) of the block frame's origin."""
        lon, lat, h = self._lonlat(np.array([self.centre_input]))
        return float(lon[0]), float(lat[0]), float(h[0])

    def _lonlat(self, xyz):
        xyz = np.asarray(xyz, dtype=float)
        if self.is_geographic:
            lon, lat = xyz[:, 0], xyz[:, 1]
        else:
            lon, lat = self._to_lonlat.transform(xyz[:, 0], xyz[:, 1])
        return np.asarray(lon, dtype=float), np.asarray(lat, dtype=float), xyz[:, 2]

    def _ecef(self, xyz):
        lon, lat, h = self._lonlat(xyz)
        x, y, z = self._cart.transform(lon, lat, h)
        return np.stack([x, y, z], axis=-1)

    def _ecef_to_lonlat(self, ecef):
        lon, lat, h = self._cart.transform(ecef[:, 0], ecef[:, 1], ecef[:, 2],
                                           direction=TransformDirection.INVERSE)
        return np.asarray(lon), np.asarray(lat), np.asarray(h)

    def to_frame(self, xyz):
        """CRS coordinates (E, N, h) -> block frame: R0 (X_ecef - X0_ecef)."""
        xyz = np.atleast_2d(np.asarray(xyz, dtype=float))
        return (self._ecef(xyz) - self.origin_ecef) @ self.rotation.T

    def from_frame(self, local):
        """Block frame -> CRS coordinates (E, N, h): the exact inverse of :meth:`to_frame`."""
        local = np.atleast_2d(np.asarray(local, dtype=float))
        return self.earth_centred_to_crs(local @ self.rotation + self.origin_ecef)[0]

    def earth_centred_to_crs(self, ecef):
        """(CRS coordinates (n, 3), Earth-centred -> east-north-up rotations (n, 3, 3)) of
        Earth-centred positions (n, 3) on the CRS's ellipsoid."""
        lon, lat, h = self._ecef_to_lonlat(np.atleast_2d(np.asarray(ecef, dtype=float)))
        enu = enu_rotation(np.radians(lon), np.radians(lat))
        if self.is_geographic:
            return np.stack([lon, lat, h], axis=-1), enu
        e, n = self._to_lonlat.transform(lon, lat, direction=TransformDirection.INVERSE)
        return np.stack([np.asarray(e), np.asarray(n), h], axis=-1), enu

    def level_rotations(self, local):
        """Block frame -> local level (east, north, up) at each position: R_enu(p) R0^T."""
        local = np.atleast_2d(np.asarray(local, dtype=float))
        ecef = local @ self.rotation + self.origin_ecef
        lon, lat, _ = self._ecef_to_lonlat(ecef)
        return enu_rotation(np.radians(lon), np.radians(lat)) @ self.rotation.T

    def grid_jacobian(self, local):
        """(m, 2, 2): derivatives of the CRS coordinates (x, y) by east and north metres of the
        local level frame at each position, by central differences over +-0.5 m (CRS units per
        metre; degrees per metre for a geographic CRS)."""
        local = np.atleast_2d(np.asarray(local, dtype=float))
        level = self.level_rotations(local)
        jac = np.empty((len(local), 2, 2))
        for axis in range(2):
            step = 0.5 * level[:, axis, :]
            plus = self.from_frame(local + step)[:, :2]
            minus = self.from_frame(local - step)[:, :2]
            jac[:, :, axis] = plus - minus
        return jac

    def grid_convergence(self, local):
        """Meridian convergence: the angle from geodetic north to grid north (rad, clockwise),
        from the grid bearing of the north axis: -atan2(dx/dn, dy/dn)."""
        if self.is_geographic:
            return np.zeros(len(np.atleast_2d(local)))
        return self.grid_axes(local)[1]

    def grid_axes(self, local):
        """(grid Jacobian (m, 2, 2), meridian convergence (m,)) at each position from one
        evaluation of the Jacobian (see grid_jacobian and grid_convergence)."""
        jac = self.grid_jacobian(local)
        if self.is_geographic:
            return jac, np.zeros(len(jac))
        return jac, -np.arctan2(jac[:, 0, 1], jac[:, 1, 1])

    def frame_turn_rates(self, local):
        """(m, 2, 3): rotation vectors (rad per metre, in each point's own east-north-up axes)
        by which the local level frame turns when the point moves one metre east, or north.
        East: about the Earth's axis (0, cos p, sin p) by 1 / ((N + h) cos p); north: about the
        east axis by -1 / (M + h), with the prime vertical and meridian radii N and M."""
        local = np.atleast_2d(np.asarray(local, dtype=float))
        _, lat, h = self._ecef_to_lonlat(local @ self.rotation + self.origin_ecef)
        p = np.radians(lat)
        a = self.crs.ellipsoid.semi_major_metre
        inv_f = self.crs.ellipsoid.inverse_flattening
        e2 = 0.0 if not inv_f else (2.0 - 1.0 / inv_f) / inv_f
        w = np.sqrt(1.0 - e2 * np.sin(p) ** 2)
        n_rad = a / w
        m_rad = a * (1.0 - e2) / w ** 3
        out = np.zeros((len(local), 2, 3))
        out[:, 0, 1] = np.cos(p) / ((n_rad + h) * np.cos(p))
        out[:, 0, 2] = np.sin(p) / ((n_rad + h) * np.cos(p))
        out[:, 1, 0] = -1.0 / (m_rad + h)
        return out

    def cartesian(self):
        """(R, o): Earth-centred coordinates are x = R x_block + o."""
        return self.rotation.T.copy(), self.origin_ecef.copy()

    def heights(self, local):
        """Ellipsoidal heights of block-frame positions."""
        local = np.atleast_2d(np.asarray(local, dtype=float))
        return self._ecef_to_lonlat(local @ self.rotation + self.origin_ecef)[2]

    def ground_differences(self, xyz_a, xyz_b):
        """Differences a - b in metres along grid east, north, up (CRS units if projected)."""
        xyz_a = np.atleast_2d(np.asarray(xyz_a, dtype=float))
        xyz_b = np.atleast_2d(np.asarray(xyz_b, dtype=float))
        if not self.is_geographic:
            return xyz_a - xyz_b
        la, lb = self.to_frame(xyz_a), self.to_frame(xyz_b)
        rot = self.level_rotations(lb)
        return np.einsum("nij,nj->ni", rot, la - lb)


def frame_from_description(desc):
    """The frame a :meth:`description` describes (LocalFrame or GeodeticFrame)."""
    if desc.get("name") == "local":
        return LocalFrame(np.asarray(desc["origin"], dtype=float))
    if desc.get("name") == "geodetic":
        return GeodeticFrame(desc["crs"], desc["centre"])
    raise ValueError(f"unknown frame description {desc!r}")
