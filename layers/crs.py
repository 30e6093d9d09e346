"""A QGIS CRS as text for pyproj and OGR."""


def crs_text(crs):
    """The authority id of ``crs`` (EPSG:32632; not QGIS's own USER: ids, which nothing outside
    the profile knows), else its WKT; '' when there is none (a local frame)."""
    if not crs.isValid():
        return ""
    auth = crs.authid()
    if auth and ":" in auth and not auth.upper().startswith("USER"):
        return auth
    return crs.toWkt()
