"""Coordinates that cannot be what the CRS says, refused before any adjustment.

Numbers in the wrong CRS (UTM eastings declared as degrees, degrees declared as a projected
CRS, a control X of 1e12) make the frames' transforms produce nonsense that only surfaces as a
failed eigen-decomposition far downstream. Each position is checked where it enters the engine:
the CRS must be projected or geographic (a geocentric CRS is not what the tables hold), the
coordinates must transform to finite longitude and latitude inside the CRS's area of use
(widened by AREA_MARGIN_DEG, since blocks legitimately run past a UTM zone's edge), and heights
must lie between MIN_HEIGHT and MAX_HEIGHT. In a local frame only magnitudes are checked.
"""
import numpy as np
from pyproj import CRS, Transformer


AREA_MARGIN_DEG = 3.0          # beyond the area of use: 3 degrees, about 330 km of latitude
MIN_HEIGHT = -12000.0          # m: below the deepest ocean floor
MAX_HEIGHT = 100000.0          # m: above any aircraft or balloon
MAX_LOCAL = 1e8                # m: a local engineering system is not larger than the Earth


def crs_problem(crs):
    """Why ``crs`` (pyproj input) cannot hold the tables' coordinates, or None."""
    try:
        c = CRS.from_user_input(crs)
    except Exception as exc:   # noqa: BLE001 - pyproj's CRSError and its kin
        return f"not a valid CRS ({exc})"
    if c.is_geocentric:
        return (f"{c.name} is geocentric (X, Y, Z from the Earth's centre); give coordinates in a "
                "projected or geographic CRS with ellipsoidal heights")
    if c.geodetic_crs is None:
        return f"{c.name} has no geodetic datum (an engineering CRS: use the local frame)"
    return None


def checked_crs(crs):
    """The pyproj CRS of ``crs`` for the geodetic frame, or an InputError of CRS saying why it
    cannot hold the tables' coordinates."""
    from ..errors import InputError
    if crs is None:
        raise InputError("CRS", "the geodetic frame needs the CRS of the coordinates")
    why = crs_problem(crs)
    if why:
        raise InputError("CRS", why)
    return CRS.from_user_input(crs)


def check_positions(crs, xyz, table, crs_label="", fields=("X", "Y", "Z")):
    """Raise an InputError naming table, row and field for the first implausible position of
    ``xyz`` (n, 3), the X, Y, Z of each row of ``table`` (engine.problem.tables.Table) in ``crs`` (a
    pyproj CRS; None: a local engineering system); NaN entries (unknown) pass. ``fields``: the
    table's names of the three columns."""
    xyz = np.asarray(xyz, dtype=float)
    if not len(xyz):
        return
    known = ~np.isnan(xyz)
    if crs is None:
        bad = np.argwhere(known & (np.abs(np.nan_to_num(xyz)) > MAX_LOCAL))
        if len(bad):
            i, c = bad[0]
            raise table.error(f"{xyz[i, c]!r} m is not a coordinate of a local engineering "
                              f"system (more than {MAX_LOCAL:.0e} m)", i, fields[c])
        return
    where = f" for CRS {crs_label or crs.name}"
    h = xyz[:, 2]
    bad = np.flatnonzero(~np.isnan(h) & ((h < MIN_HEIGHT) | (h > MAX_HEIGHT)))
    if len(bad):
        i = bad[0]
        raise table.error(f"height {h[i]!r} m is implausible{where} (heights are ellipsoidal "
                          f"metres, between {MIN_HEIGHT:.0f} and {MAX_HEIGHT:.0f})", i, fields[2])
    horiz = known[:, :2].all(axis=1)
    if not horiz.any():
        return
    idx = np.flatnonzero(horiz)
    if crs.is_geographic:
        lon, lat = xyz[idx, 0], xyz[idx, 1]
    else:
        to_ll = Transformer.from_crs(crs, crs.geodetic_crs, always_xy=True)
        with np.errstate(all="ignore"):
            lon, lat = to_ll.transform(xyz[idx, 0], xyz[idx, 1], errcheck=False)
        lon, lat = np.asarray(lon, dtype=float), np.asarray(lat, dtype=float)
    area = crs.area_of_use
    ok = np.isfinite(lon) & np.isfinite(lat) & (np.abs(lat) <= 90) & (np.abs(lon) <= 360)
    if area is not None:
        m = AREA_MARGIN_DEG
        west, east = area.west - m, area.east + m
        lon_ok = (lon >= west) & (lon <= east)
        if area.east < area.west:   # an area across the antimeridian
            lon_ok = (lon >= west) | (lon <= east)
        ok &= lon_ok & (lat >= area.south - m) & (lat <= area.north + m)
    bad = np.flatnonzero(~ok)
    if len(bad):
        i = idx[bad[0]]
        if area is not None:
            use = (f"its area of use is longitude {area.west:.1f} to {area.east:.1f}, latitude "
                   f"{area.south:.1f} to {area.north:.1f} degrees")
        else:
            use = "it has no area of use"
        got = ("outside any longitude and latitude" if not (np.isfinite(lon[bad[0]]) and np.isfinite(lat[bad[0]]))
               else f"longitude {lon[bad[0]]:.4g}, latitude {lat[bad[0]]:.4g}")
        raise table.error(f"{fields[0]}, {fields[1]} = {xyz[i, 0]!r}, {xyz[i, 1]!r} do not fit{where}: they "
                          f"are {got} and {use} (are the coordinates in another CRS?)", i, fields[0])
