"""Columns of a file layer read in bulk through OGR's Arrow stream (numpy arrays per batch) in
place of one QgsFeature per row: for a plain file layer (provider "ogr": CSV, GeoPackage,
shapefile...) read whole, with no subset string, selection, limit or filter of the
parameter, and no geometry wanted. The values are those QGIS reads from the same file: its
OGR provider's feature ids and field values (CSV fields are text in both)."""
from qgis.core import QgsProcessingFeatureSourceDefinition, QgsProviderRegistry, QgsVectorLayer

# field types read in bulk; any other (dates, booleans, binary, lists) is left to QGIS
_TYPES = ("String", "Real", "Integer", "Integer64")


def bulk_reader(value, layer, names):
    """A reader of fields ``names`` of ``layer`` (the parameter's ``value`` as given) when the
    layer can be read in bulk, else None. The reader yields (feature ids, {field: array})
    batches of at most ``chunk`` rows."""
    if not isinstance(layer, QgsVectorLayer) or layer.providerType() != "ogr" or layer.subsetString():
        return None
    if isinstance(value, QgsProcessingFeatureSourceDefinition):
        limit = getattr(value, "featureLimit", -1)
        if value.selectedFeaturesOnly or (limit is not None and limit >= 0) or getattr(value, "filterExpression", ""):
            return None
    parts = QgsProviderRegistry.instance().decodeUri("ogr", layer.source())
    path = parts.get("path") or ""
    if not path or parts.get("openOptions") or parts.get("subset"):
        return None
    if layer.dataProvider().encoding().replace("-", "").lower() not in ("utf8", ""):
        return None      # text QGIS recodes from the layer's own encoding
    try:
        from osgeo import gdal, ogr
        gdal.UseExceptions()
        ds = gdal.OpenEx(path, gdal.OF_VECTOR | gdal.OF_READONLY)
        if parts.get("layerName"):
            lyr = ds.GetLayerByName(parts["layerName"])
        else:
            lyr = ds.GetLayer(int(parts.get("layerId") or 0))
        if lyr is None or not hasattr(lyr, "GetArrowStreamAsNumPy"):
            return None
        defn = lyr.GetLayerDefn()
        types = {defn.GetFieldDefn(i).GetName(): ogr.GetFieldTypeName(defn.GetFieldDefn(i).GetType())
                 for i in range(defn.GetFieldCount())}
    except RuntimeError:
        return None
    if any(types.get(n) not in _TYPES for n in names):
        return None
    fid_column = lyr.GetFIDColumn() or "OGC_FID"

    def read(chunk):
        lyr.SetIgnoredFields([n for n in types if n not in names] + ["OGR_GEOMETRY", "OGR_STYLE"])
        lyr.ResetReading()
        stream = lyr.GetArrowStreamAsNumPy(options=["INCLUDE_FID=YES", f"MAX_FEATURES_IN_BATCH={int(chunk)}"])
        for batch in stream:
            yield batch[fid_column].astype("int64"), {n: _column(batch[n]) for n in names}
        reader.dataset = None

    reader = _Reader(read, ds)
    return reader


class _Reader:
    """Keeps the dataset open while its batches are read."""

    def __init__(self, read, dataset):
        self.read = read
        self.dataset = dataset


def _column(values):
    """An OGR Arrow column as the plain values QGIS gives: text decoded from UTF-8, numbers as
    numbers, NULL (masked) cells None."""
    import numpy as np
    mask = np.ma.getmaskarray(values) if np.ma.isMaskedArray(values) else None
    data = np.ma.getdata(values)
    if data.dtype.kind == "S":
        # ASCII (most ids and numbers as text) converts in one C pass; other UTF-8 element-wise
        ascii_only = data.size == 0 or bool((np.ascontiguousarray(data).view(np.uint8) < 128).all())
        data = data.astype(str) if ascii_only else np.char.decode(data, "utf-8")
    elif data.dtype.kind == "O":
        data = np.array([v.decode("utf-8") if isinstance(v, bytes) else v for v in data.tolist()], dtype=object)
    elif data.dtype.kind in "iu":
        data = data.astype(np.int64)
    if mask is not None and mask.any():
        data = data.astype(object)
        data[mask] = None
    return data
