"""Enum values that exist in QGIS 3.22 and stay valid in later 3.x (never plain ints: 3.36+
raise TypeError on them, 3.22 accepts them silently)."""
from qgis.core import (Qgis, QgsFeatureRequest, QgsFeatureSink, QgsProcessing, QgsProcessingUtils,
                       QgsProcessingParameterDefinition, QgsProcessingParameterField,
                       QgsProcessingParameterNumber, QgsVectorDataProvider, QgsWkbTypes)


def _pick(new, old):
    """``new`` as 'Enum.Value' under Qgis (3.26+), else the 3.22 scoped enum ``old``."""
    owner = Qgis
    try:
        for part in new.split("."):
            owner = getattr(owner, part)
        return owner
    except AttributeError:
        return old


FIELD_ANY = _pick("ProcessingFieldParameterDataType.Any", QgsProcessingParameterField.DataType.Any)
NUMBER_DOUBLE = _pick("ProcessingNumberParameterType.Double", QgsProcessingParameterNumber.Type.Double)
NUMBER_INTEGER = _pick("ProcessingNumberParameterType.Integer", QgsProcessingParameterNumber.Type.Integer)
FLAG_OPTIONAL = _pick("ProcessingParameterFlag.Optional", QgsProcessingParameterDefinition.Flag.FlagOptional)
FLAG_ADVANCED = _pick("ProcessingParameterFlag.Advanced", QgsProcessingParameterDefinition.Flag.FlagAdvanced)
SOURCE_VECTOR = _pick("ProcessingSourceType.Vector", QgsProcessing.SourceType.TypeVector)
SOURCE_ANY_GEOMETRY = _pick("ProcessingSourceType.VectorAnyGeometry", QgsProcessing.SourceType.TypeVectorAnyGeometry)
SOURCE_POINT = _pick("ProcessingSourceType.VectorPoint", QgsProcessing.SourceType.TypeVectorPoint)
SOURCE_POLYGON = _pick("ProcessingSourceType.VectorPolygon", QgsProcessing.SourceType.TypeVectorPolygon)
SOURCE_LINE = _pick("ProcessingSourceType.VectorLine", QgsProcessing.SourceType.TypeVectorLine)
WKB_POINTZ = _pick("WkbType.PointZ", QgsWkbTypes.Type.PointZ)
WKB_POLYGON = _pick("WkbType.Polygon", QgsWkbTypes.Type.Polygon)
WKB_NOGEOMETRY = _pick("WkbType.NoGeometry", QgsWkbTypes.Type.NoGeometry)
WKB_LINESTRING = _pick("WkbType.LineString", QgsWkbTypes.Type.LineString)
FAST_INSERT = QgsFeatureSink.Flag.FastInsert
REQUEST_NO_GEOMETRY = _pick("FeatureRequestFlag.NoGeometry", QgsFeatureRequest.Flag.NoGeometry)
GEOMETRY_POINT = _pick("GeometryType.Point", QgsWkbTypes.GeometryType.PointGeometry)
CAP_CHANGE_ATTRIBUTES = _pick("VectorProviderCapability.ChangeAttributeValues",
                              QgsVectorDataProvider.Capability.ChangeAttributeValues)
CAP_CHANGE_GEOMETRIES = _pick("VectorProviderCapability.ChangeGeometries",
                              QgsVectorDataProvider.Capability.ChangeGeometries)
CAP_ADD_FEATURES = _pick("VectorProviderCapability.AddFeatures", QgsVectorDataProvider.Capability.AddFeatures)
LAYER_HINT_VECTOR = _pick("ProcessingLayerHint.Vector", getattr(getattr(QgsProcessingUtils, "LayerHint", None), "Vector", None))
