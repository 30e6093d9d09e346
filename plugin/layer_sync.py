"""The output layers of an adjustment rewritten in place after a sequential update: features
matched by their id field, attributes and geometries changed in the file itself (so that the map
shows the new ellipses at once), features of returning points added, those of points that left
emptied. GeoPackage layers are rewritten in bulk by SQLite, in the panel's background task
(update_file_layer), then only reloaded on the main thread (reload_layer); other layers through
their data provider on the main thread (sync_layer)."""
from qgis.core import QgsFeature, QgsFeatureRequest, QgsGeometry

from ..layers.block_layers import ELLIPSE_SPEC, PHOTO_SPEC, POINT_SPEC, RESIDUAL_SPEC
from ..layers.features import python_column, qgis_geometries
from ..layers.geopackage import update_layer
from ..layers.geometry import GeometryArray
from ..layers.compat import (CAP_ADD_FEATURES, CAP_CHANGE_ATTRIBUTES, CAP_CHANGE_GEOMETRIES,
                                  REQUEST_NO_GEOMETRY)

# role -> (field spec, id field, whether a feature of an id no longer in the adjustment keeps its
# geometry)
ROLES = {"points": (POINT_SPEC, "point_id", True), "ellipses": (ELLIPSE_SPEC, "point_id", False),
         "photos": (PHOTO_SPEC, "photo_id", True), "residuals": (RESIDUAL_SPEC, "key", True)}


def sync_layer(layer, role, columns, geometries):
    """Rewrite ``layer`` (an output of ``role``) to hold ``columns``; returns an error text or ''."""
    spec, id_field, keep_geometry = ROLES[role]
    provider = layer.dataProvider()
    caps = provider.capabilities()
    if not caps & CAP_CHANGE_ATTRIBUTES:
        return f"layer {layer.name()} cannot be changed in place ({provider.name()})"
    if layer.isEditable():
        return f"layer {layer.name()} is being edited: not updated"
    names = [n for n, _ in spec]
    index = {n: layer.fields().indexOf(n) for n in names}
    if index[id_field] < 0:
        return f"layer {layer.name()} has no field {id_field}"
    request = QgsFeatureRequest().setFlags(REQUEST_NO_GEOMETRY)
    fid_of = {str(f[id_field]): f.id() for f in layer.getFeatures(request)}
    values = [python_column(c) for c in columns]
    if isinstance(geometries, GeometryArray):
        geometries = qgis_geometries(geometries)
    ids = values[names.index(id_field)]
    attrs, geoms, new = {}, {}, []
    for i, key in enumerate(ids):
        row = {index[n]: values[j][i] for j, n in enumerate(names) if index[n] >= 0}
        fid = fid_of.pop(key, None)
        if fid is None:
            f = QgsFeature(layer.fields())
            for k, v in row.items():
                f.setAttribute(k, v)
            if geometries is not None:
                f.setGeometry(geometries[i])
            new.append(f)
            continue
        attrs[fid] = row
        if geometries is not None:
            geoms[fid] = geometries[i]
    # ids that are no longer in the adjustment (points that left): values emptied
    keep = {index[n] for n in (id_field, *KEEP_FIELDS) if n in index}
    for fid in fid_of.values():
        attrs[fid] = {i: None for i in index.values() if i >= 0 and i not in keep}
        if not keep_geometry and geometries is not None:
            geoms[fid] = QgsGeometry()
    ok = provider.changeAttributeValues(attrs)
    if geoms and caps & CAP_CHANGE_GEOMETRIES:
        ok = provider.changeGeometryValues(geoms) and ok
    if new and caps & CAP_ADD_FEATURES:
        ok = provider.addFeatures(new)[0] and ok
    layer.triggerRepaint()
    return "" if ok else f"layer {layer.name()}: the provider refused some changes"


# fields a feature whose id left the adjustment keeps (besides its id)
KEEP_FIELDS = ("kind", "point_id", "photo_id", "key", "type")
# fields that do not change for a given id, not rewritten by an update (their rows are never
# emptied, or the fields are kept when they are)
STATIC = {"points": ("point_id", "kind"), "ellipses": ("point_id", "kind"), "photos": ("photo_id", "camera_id"),
          "residuals": ("key", "type", "photo_id", "point_id", "obs_id", "kind", "station", "target", "unit")}


def file_targets(layers):
    """[(role, layer id, GeoPackage path, layer name)] of the layers in ``layers`` ({role:
    [QgsVectorLayer]}) that can be rewritten in their file off the main thread: GeoPackage
    layers of the OGR provider, not being edited, without a subset string. Decided on the main
    thread (layer objects are not for other threads)."""
    from qgis.core import QgsProviderRegistry
    out = []
    for role, group in layers.items():
        for layer in group:
            if layer.providerType() != "ogr" or layer.isEditable() or layer.subsetString():
                continue
            parts = QgsProviderRegistry.instance().decodeUri("ogr", layer.source())
            path, name = parts.get("path") or "", parts.get("layerName") or ""
            if path.lower().endswith(".gpkg") and name:
                out.append((role, layer.id(), path, name))
    return out


def update_file_layer(path, name, role, columns, geometries):
    """Rewrite GeoPackage layer ``name`` (an output of ``role``) in its file: as sync_layer, in
    bulk (layers.geopackage.update_layer). Safe off the main thread."""
    spec, id_field, keep_geometry = ROLES[role]
    return update_layer(path, name, spec, id_field, columns, geometries, KEEP_FIELDS, keep_geometry, STATIC[role])


def reload_layer(layer):
    """Show what was written into ``layer``'s file by another connection."""
    layer.dataProvider().reloadData()
    layer.triggerRepaint()
