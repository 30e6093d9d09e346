"""Features from numpy columns: fields from a specification, rows written in slices, point,
polygon and line geometries built through WKB."""
import numpy as np
from qgis.core import QgsFeature, QgsField, QgsFields, QgsGeometry, QgsPoint, QgsProcessingException
from qgis.PyQt.QtCore import QVariant

from .compat import FAST_INSERT

FIELD_TYPES = {"str": QVariant.String, "float": QVariant.Double, "int": QVariant.Int,
               "bool": QVariant.Bool}


def make_fields(spec):
    fields = QgsFields()
    for name, kind in spec:
        fields.append(QgsField(name, FIELD_TYPES[kind]))
    return fields


def python_column(col):
    """A column as a list of plain Python values (numpy scalars reach the QVariant as opaque
    Python objects, which file writers cannot convert); NaN becomes NULL."""
    arr = np.asarray(col)
    if arr.dtype.kind == "f":
        out = arr.tolist()
        if np.isnan(arr).any():
            out = [None if v != v else v for v in out]
        return out
    if arr.dtype.kind in "iub":
        return arr.tolist()
    return [None if v is None else str(v) for v in arr.tolist()]


def write_rows(sink, fields, columns, geometries=None, feedback=None, what="features", chunk=10000):
    """Add one feature per row: ``columns`` is a list of arrays in field order; ``geometries``
    a list of QgsGeometry (or None for tables). Converted and written in slices, so that only
    one slice of rows exists as Python objects at a time."""
    n = len(columns[0]) if columns else 0
    for a in range(0, n, chunk):
        batch = []
        rows = zip(*[python_column(np.asarray(c)[a:a + chunk]) for c in columns])
        for i, row in enumerate(rows, start=a):
            f = QgsFeature(fields)
            f.setAttributes(list(row))
            if geometries is not None:
                f.setGeometry(geometries[i])
            batch.append(f)
        _flush(sink, batch, what)
        if feedback is not None and feedback.isCanceled():
            raise QgsProcessingException("Cancelled while writing " + what)


def _flush(sink, batch, what):
    if batch and not sink.addFeatures(batch, FAST_INSERT):
        raise QgsProcessingException(f"Could not write {what}: {sink.lastError()}")
    batch.clear()


def points_z(xyz):
    return [QgsGeometry(QgsPoint(float(x), float(y), float(z))) for x, y, z in xyz]


def polygons_from_rings(rings):
    """QgsGeometry polygons from closed rings (m, v, 2), built through WKB in one numpy pass."""
    m, v, _ = rings.shape
    header = np.zeros(m, dtype=[("order", "u1"), ("type", "<u4"), ("nrings", "<u4"), ("npts", "<u4")])
    header["order"] = 1
    header["type"] = 3
    header["nrings"] = 1
    header["npts"] = v
    coords = np.ascontiguousarray(rings, dtype="<f8").reshape(m, -1)
    out = []
    hb = header.tobytes()
    hs = header.dtype.itemsize
    for i in range(m):
        g = QgsGeometry()
        g.fromWkb(hb[i * hs:(i + 1) * hs] + coords[i].tobytes())
        out.append(g)
    return out


def lines_from_segments(segments):
    """QgsGeometry two-point lines from (rows, 2, 2) coordinates through WKB (an empty geometry
    where a coordinate is not finite)."""
    seg = np.ascontiguousarray(segments, dtype="<f8")
    ok = np.isfinite(seg).all(axis=(1, 2))
    header = np.zeros(1, dtype=[("order", "u1"), ("type", "<u4"), ("npts", "<u4")])
    header["order"], header["type"], header["npts"] = 1, 2, 2
    hb = header.tobytes()
    out = []
    for i in range(len(seg)):
        g = QgsGeometry()
        if ok[i]:
            g.fromWkb(hb + seg[i].tobytes())
        out.append(g)
    return out
