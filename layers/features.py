"""Features from numpy columns: fields from a specification, rows written in slices, point,
polygon and line geometries built through WKB (from layers.geometry.GeometryArray)."""
import numpy as np
from qgis.core import QgsFeature, QgsField, QgsFields, QgsGeometry, QgsProcessingException
from qgis.PyQt.QtCore import QVariant

from .compat import FAST_INSERT
from .geometry import GeometryArray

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
    a layers.geometry.GeometryArray, a list of QgsGeometry, or None for tables. Converted and
    written in slices, so that only one slice of rows exists as Python objects at a time."""
    n = len(columns[0]) if columns else 0
    for a in range(0, n, chunk):
        batch = []
        rows = zip(*[python_column(np.asarray(c)[a:a + chunk]) for c in columns])
        geoms = (qgis_geometries(geometries, a, a + chunk) if isinstance(geometries, GeometryArray)
                 else geometries[a:a + chunk] if geometries is not None else None)
        for i, row in enumerate(rows):
            f = QgsFeature(fields)
            f.setAttributes(list(row))
            if geoms is not None:
                f.setGeometry(geoms[i])
            batch.append(f)
        _flush(sink, batch, what)
        if feedback is not None and feedback.isCanceled():
            raise QgsProcessingException("Cancelled while writing " + what)


def _flush(sink, batch, what):
    if batch and not sink.addFeatures(batch, FAST_INSERT):
        raise QgsProcessingException(f"Could not write {what}: {sink.lastError()}")
    batch.clear()


def qgis_geometries(geoms, start=0, stop=None):
    """QgsGeometry objects of rows ``start:stop`` of a GeometryArray, built from its WKB (an
    empty geometry where a row has none)."""
    sub = geoms.rows(start, stop)
    wkb = sub.wkb()
    present = sub.present().tolist()
    out = []
    for i, ok in enumerate(present):
        g = QgsGeometry()
        if ok:
            g.fromWkb(wkb[i].tobytes())
        out.append(g)
    return out


def points_z(xyz):
    return qgis_geometries(GeometryArray("pointz", xyz))


def polygons_from_rings(rings):
    """QgsGeometry polygons from closed rings (m, v, 2)."""
    return qgis_geometries(GeometryArray("polygon", rings))


def lines_from_segments(segments):
    """QgsGeometry two-point lines from (rows, 2, 2) coordinates (an empty geometry where a
    coordinate is not finite)."""
    return qgis_geometries(GeometryArray("line", segments))
