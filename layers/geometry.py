"""Geometries of an output layer as numpy arrays (points with Z, polygons of one closed ring,
two-point lines), their extents and their ISO WKB rows: built in bulk, turned into QGIS
geometries (features.qgis_geometries) or GeoPackage blobs (geopackage.py) only where written.
Pure numpy: no QGIS here."""
from dataclasses import dataclass

import numpy as np

# ISO WKB geometry type codes (OGC Simple Features 1.2.1, 8.2.3)
WKB_CODES = {"pointz": 1001, "polygon": 3, "line": 2}


@dataclass(frozen=True)
class GeometryArray:
    """``kind`` "pointz": coords (m, 3); "polygon": closed rings (m, v, 2); "line": (m, 2, 2).
    A row with a coordinate that is not finite has no geometry (NULL)."""
    kind: str
    coords: np.ndarray

    def __post_init__(self):
        if self.kind not in WKB_CODES:
            raise ValueError(f"unknown geometry kind {self.kind!r}")
        c = np.asarray(self.coords, dtype=float)
        if self.kind == "pointz":
            c = c.reshape(-1, 3)
        object.__setattr__(self, "coords", c)

    def __len__(self):
        return len(self.coords)

    def rows(self, start, stop):
        """The rows ``start:stop`` as a GeometryArray."""
        return GeometryArray(self.kind, self.coords[start:stop])

    def vertices(self):
        """(m, n, d): every row's vertices (a point is one vertex)."""
        c = self.coords
        return c[:, None, :] if self.kind == "pointz" else c

    def present(self):
        """(m,) bool: rows with a geometry (every coordinate finite)."""
        v = self.vertices()
        return np.isfinite(v).all(axis=(1, 2)) if v.shape[1] else np.zeros(len(v), dtype=bool)

    def bounds(self):
        """(m, 4) min x, max x, min y, max y of each row (NaN where absent)."""
        v = self.vertices()
        with np.errstate(invalid="ignore"):
            out = np.stack([v[:, :, 0].min(axis=1), v[:, :, 0].max(axis=1),
                            v[:, :, 1].min(axis=1), v[:, :, 1].max(axis=1)], axis=1)
        out[~self.present()] = np.nan
        return out

    def wkb(self):
        """(m, bytes) uint8: each row's little-endian ISO WKB (ISO 13249-3 / OGC SFA 8.2),
        all rows the same length (the bytes of absent rows are meaningless)."""
        m = len(self)
        code = WKB_CODES[self.kind]
        if self.kind == "pointz":
            head = np.zeros(m, dtype=[("order", "u1"), ("type", "<u4")])
        elif self.kind == "line":
            head = np.zeros(m, dtype=[("order", "u1"), ("type", "<u4"), ("npts", "<u4")])
            head["npts"] = self.coords.shape[1]
        else:
            head = np.zeros(m, dtype=[("order", "u1"), ("type", "<u4"), ("nrings", "<u4"), ("npts", "<u4")])
            head["nrings"] = 1
            head["npts"] = self.coords.shape[1]
        head["order"] = 1
        head["type"] = code
        width = int(np.prod(self.coords.shape[1:]))
        body = np.ascontiguousarray(self.coords, dtype="<f8").reshape(m, width).view(np.uint8)
        return np.concatenate([head.view(np.uint8).reshape(m, head.dtype.itemsize), body], axis=1)
