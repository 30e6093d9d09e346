"""What every SeqAdjust algorithm shares: field parameters, reading sources into engine tables,
feedback, errors, sinks and styles. Algorithms stay thin: parse, call the engine, write."""
import os

import numpy as np
from qgis.core import (QgsCoordinateReferenceSystem, QgsFeature, QgsFeatureRequest, QgsProcessingAlgorithm,
                       QgsProcessingException, QgsProcessingLayerPostProcessorInterface,
                       QgsProcessingParameterField, QgsRasterLayer, QgsVectorLayer, QgsWkbTypes)
from qgis.PyQt.QtCore import QCoreApplication, QVariant

from ..engine.errors import AdjustmentError, CancelledError
from ..engine.problem.tables import Table
from ..layers.compat import FIELD_ANY, FLAG_ADVANCED, GEOMETRY_POINT, REQUEST_NO_GEOMETRY
from ..layers.resources import ICON, STYLES
from .destinations import OutputPlan
from .ogr_columns import bulk_reader

VARIANCE_FACTORS = ["a-posteriori", "a-priori"]


class SeqAdjustAlgorithm(QgsProcessingAlgorithm):
    """Base class: translation, instances, icon, shared helpers, and the safety of every run.

    Subclasses implement :meth:`process` (not processAlgorithm) and write their outputs through
    ``self.outputs`` (an :class:`algorithms.destinations.OutputPlan`): every destination is
    checked against the inputs and each other before anything is read, and nothing is moved into
    place until the whole run has succeeded."""
    outputs = None
    HELP_SECTION = ""     # the heading of the algorithm's section of the README

    def processAlgorithm(self, parameters, context, feedback):  # noqa: N802
        plan = OutputPlan(self, parameters, context, feedback)
        self.outputs = plan
        try:
            plan.check()
            results = self.process(parameters, context, feedback)
            if feedback.isCanceled():
                raise QgsProcessingException(self.tr("Cancelled: nothing was written"))
            return plan.commit(results)
        except QgsProcessingException:
            raise
        except Exception as exc:  # noqa: BLE001 - whatever it is, the user gets a message, not a traceback
            raise QgsProcessingException(self.tr("{} failed, nothing was written: {}: {}").format(
                self.displayName(), type(exc).__name__, exc)) from exc
        finally:
            plan.discard()
            self.outputs = None

    def process(self, parameters, context, feedback):
        """The algorithm's work; returns the results dict (as processAlgorithm would)."""
        raise NotImplementedError

    def default_outputs(self, plan):
        """Outputs written by default where the parameters do not name them (before the checks of
        the :class:`OutputPlan` ``plan``, through its ``default_beside``): none here."""

    def tr(self, text):
        return QCoreApplication.translate("SeqAdjust", text)

    def addParameter(self, definition, createOutput=True):  # noqa: N802
        """Every parameter's tooltip gives its name, what scripts and qgis_process call it (after
        the explanation :func:`explained` gave it)."""
        if hasattr(definition, "setHelp"):
            named = self.tr("parameter {}").format(definition.name())
            definition.setHelp(f"{definition.help()} ({named})" if definition.help() else named[:1].upper() + named[1:])
        return super().addParameter(definition, createOutput)

    def help_html(self, text):
        """The help string (HTML) translated, its lines joined: QGIS's algorithm dialog makes every
        line of a help string a paragraph of its own, so the HTML's own <p>, <h3> and <ul> alone
        must make them."""
        return " ".join(line.strip() for line in self.tr(text).splitlines() if line.strip())

    def helpUrl(self):  # noqa: N802
        """The README's section of the algorithm as an HTML page (layers.help_pages)."""
        if not self.HELP_SECTION:
            return ""
        from qgis.core import QgsProcessingUtils
        from qgis.PyQt.QtCore import QUrl
        from ..layers.help_pages import help_page
        path = help_page(self.HELP_SECTION, QgsProcessingUtils.tempFolder())
        return QUrl.fromLocalFile(path).toString() if path else ""

    def createInstance(self):  # noqa: N802
        return type(self)()

    def icon(self):
        from qgis.PyQt.QtGui import QIcon
        return QIcon(ICON)

    # ---- parameters -------------------------------------------------------------------
    def add_fields(self, parent, specs):
        """One optional field parameter per (canonical name, description), default = the name,
        advanced so that the dialog stays short: users map their own columns when needed. The
        label names the table ("Image measurements: point id field"): the advanced parameters of
        several tables stand in one list."""
        table = self.parameterDefinition(parent).description().split(" (")[0]
        for key, description in specs:
            description = self.tr(description)
            label = "{}: {}".format(table, description[:1].lower() + description[1:])
            p = QgsProcessingParameterField(field_param(parent, key), label,
                                            defaultValue=key, parentLayerParameterName=parent,
                                            type=FIELD_ANY, optional=True)
            p.setFlags(p.flags() | FLAG_ADVANCED)
            self.addParameter(p)

    def add_precision_parameters(self):
        """VARIANCE_FACTOR, CONFIDENCE and ELLIPSE_SCALE, as every adjustment offers them."""
        from qgis.core import QgsProcessingParameterEnum, QgsProcessingParameterNumber
        from ..layers.compat import NUMBER_DOUBLE
        self.addParameter(QgsProcessingParameterEnum(
            "VARIANCE_FACTOR", self.tr("Scale precisions by the variance factor"),
            options=VARIANCE_FACTORS, defaultValue=0))
        self.addParameter(QgsProcessingParameterNumber(
            "CONFIDENCE", self.tr("Confidence level of the ellipse polygons"), NUMBER_DOUBLE,
            defaultValue=0.95, minValue=0.01, maxValue=0.9999))
        self.addParameter(QgsProcessingParameterNumber(
            "ELLIPSE_SCALE", self.tr("Ellipse enlargement (0 = automatic)"), NUMBER_DOUBLE,
            defaultValue=0.0, minValue=0.0))

    # ---- reading ------------------------------------------------------------------------
    def read_table(self, parameters, context, feedback, parent, keys, geometry_xyz=False, check=None):
        """Read source ``parent`` into an engine :class:`Table` of the canonical ``keys``.

        A key whose field is not in the source is left out (the engine then applies its
        default or reports the missing field). With ``geometry_xyz``, X/Y/Z come from point
        geometries where those fields are absent. Rows are read in slices of READ_CHUNK;
        ``check(table)`` (an engine check of rows on their own) sees each slice as it comes,
        so a bad row is refused without reading, or holding, the rest of a large source."""
        source = self.parameterAsSource(parameters, parent, context)
        if source is None:
            return None
        names = source.fields().names()
        mapping, missing = {}, []
        for key in keys:
            field = self.parameterAsString(parameters, field_param(parent, key), context) or key
            if field in names:
                mapping[key] = field
            else:
                missing.append((key, field))
        use_geom = {}
        if geometry_xyz and QgsWkbTypes.geometryType(source.wkbType()) == GEOMETRY_POINT:
            for i, key in enumerate(("X", "Y", "Z")):
                if key in keys and key not in mapping:
                    use_geom[key] = i
        index = {key: names.index(f) for key, f in mapping.items()}
        fields = dict(mapping)
        fields.update({k: f"geometry {k.lower()}" for k in use_geom})
        for key, field in missing:
            fields.setdefault(key, field)
        if not use_geom:
            reader = bulk_reader(parameters.get(parent), self.parameterAsVectorLayer(parameters, parent, context),
                                 sorted(set(mapping.values())))
            if reader is not None:
                return self._read_bulk(reader, parent, mapping, fields, feedback, check)
        request = QgsFeatureRequest()
        if not use_geom:
            request.setFlags(REQUEST_NO_GEOMETRY)
        request.setSubsetOfAttributes(sorted(set(index.values())))
        parts = {key: [] for key in list(index) + list(use_geom)}
        row_parts, attrs, fids, geoms = [], [], [], []

        def flush():
            if not fids:
                return
            by_field = list(zip(*attrs)) if attrs and attrs[0] else []
            part = {key: _object_column(by_field[i]) for key, i in index.items()}
            for key, i in use_geom.items():
                part[key] = _object_column([g[i] for g in geoms])
            rows = np.array(fids, dtype=np.int64)
            if check is not None:
                engine_errors(lambda: check(Table(parent, part, rows=rows, fields=fields)))
            for key, col in part.items():
                parts[key].append(col)
            row_parts.append(rows)
            attrs.clear()
            fids.clear()
            geoms.clear()

        f = QgsFeature()
        it = source.getFeatures(request)
        while it.nextFeature(f):       # one feature object reused: no wrapper per row
            attrs.append(f.attributes())
            fids.append(f.id())
            if use_geom:
                geoms.append(_point_xyz(f.geometry()))
            if len(fids) >= READ_CHUNK:
                flush()
                if feedback.isCanceled():
                    raise QgsProcessingException(self.tr("Cancelled while reading {}").format(parent))
        flush()
        return _table(parent, parts, row_parts, fields, feedback)

    def _read_bulk(self, reader, parent, mapping, fields, feedback, check):
        """read_table's rows from a bulk reader (algorithms.ogr_columns): slices of numpy columns."""
        parts = {key: [] for key in mapping}
        row_parts = []
        try:
            for fids, batch in reader.read(READ_CHUNK):
                part = {key: batch[f] for key, f in mapping.items()}
                if check is not None:
                    engine_errors(lambda: check(Table(parent, part, rows=fids, fields=fields)))
                for key, col in part.items():
                    parts[key].append(col)
                row_parts.append(fids)
                if feedback.isCanceled():
                    raise QgsProcessingException(self.tr("Cancelled while reading {}").format(parent))
        except UnicodeDecodeError as exc:
            raise QgsProcessingException(self.tr(
                "{}: the file's text is not UTF-8 ({}); give the layer its encoding (layer "
                "properties, Source) or save it as UTF-8").format(parent, exc.reason)) from None
        return _table(parent, parts, row_parts, fields, feedback)

    def crs_parameter(self, parameters, context, name="CRS", fallback=None):
        """The CRS parameter ``name``; empty: that of source ``fallback`` (invalid if none). A
        value that was given but is not a CRS is refused, not silently dropped."""
        crs = self.parameterAsCrs(parameters, name, context)
        value = parameters.get(name)
        if isinstance(value, QgsCoordinateReferenceSystem):
            given = value.isValid()
            value = value.authid() or value.toWkt()
        else:
            given = value is not None and str(value).strip() != ""
        if given and not crs.isValid():
            raise QgsProcessingException(self.tr(
                "{}: {!r} is not a valid CRS (give an authority id such as EPSG:32632, or a WKT "
                "definition)").format(name, str(value)))
        if not crs.isValid() and fallback:
            crs = self.source_crs(parameters, context, fallback)
        return crs

    def source_crs(self, parameters, context, parent):
        source = self.parameterAsSource(parameters, parent, context)
        return source.sourceCrs() if source is not None else QgsCoordinateReferenceSystem()


class ExchangeAlgorithm(SeqAdjustAlgorithm):
    """An importer or exporter of other tools' projects: the toolbox group they share."""

    def group(self):
        return self.tr("Import and export")

    def groupId(self):  # noqa: N802
        return "exchange"


def explained(definition, text):
    """``definition`` with ``text`` as its help (the dialog's tooltip): what a short label leaves out."""
    definition.setHelp(text)
    return definition


def field_param(parent, key):
    """Name of the field parameter of ``key`` in source ``parent``, e.g. PHOTOS_FIELD_photo_id."""
    return f"{parent}_FIELD_{key}"


READ_CHUNK = 50000


def _table(parent, parts, row_parts, fields, feedback):
    """The Table of the slices read (columns' slices, feature ids' slices)."""
    rows = np.concatenate(row_parts) if row_parts else np.zeros(0, dtype=np.int64)
    feedback.pushDebugInfo(f"{parent}: {len(rows)} rows read")
    return Table(parent, {k: (_concatenate(v) if v else np.zeros(0, dtype=object))
                          for k, v in parts.items()}, rows=rows, fields=fields)


def _point_xyz(g):
    """(x, y, z or None) of a single point geometry, (None, None, None) otherwise."""
    p = g.constGet() if not g.isNull() else None
    if p is None or g.isMultipart():
        return (None, None, None)
    return (p.x(), p.y(), p.z() if p.is3D() else None)


def _object_column(values):
    """An array of plain Python values (QGIS NULL QVariants become None); a slice of real
    numbers only (type float) becomes a float64 array, a slice of short texts only a fixed-width
    string array: a fraction of the memory of Python objects."""
    if values:
        kinds = {type(v) for v in values}
        if kinds == {float}:
            return np.array(values, dtype=np.float64)
        if kinds == {str} and max(map(len, values)) <= 64:
            return np.array(values, dtype=str)
    out = np.empty(len(values), dtype=object)
    out[:] = values
    special = np.fromiter((type(v) is QVariant for v in values), dtype=bool, count=len(values))
    if special.any():
        out[special] = [_python_value(v) for v in out[special]]
    return out


def _concatenate(parts):
    """The slices of one column as one array (object if the slices differ in type)."""
    if all(p.dtype == parts[0].dtype for p in parts) or all(p.dtype.kind == "U" for p in parts):
        return np.concatenate(parts)
    return np.concatenate([p.astype(object) for p in parts])


def _python_value(v):
    if v is None:
        return None
    if isinstance(v, QVariant):
        return None if v.isNull() else v.value()
    return v


def warn(feedback, text):
    """A warning of a run that goes on: pushWarning where QGIS has it (3.28+), else an info line
    marked "Warning:"; never reportError, which qgis_process prints as ERROR."""
    if hasattr(feedback, "pushWarning"):
        feedback.pushWarning(text)
    else:
        feedback.pushInfo("Warning: " + text)


def engine_errors(func):
    """Run engine code, turning its typed errors into QgsProcessingException."""
    try:
        return func()
    except CancelledError as exc:
        raise QgsProcessingException(str(exc)) from exc
    except AdjustmentError as exc:
        raise QgsProcessingException(str(exc)) from exc


class EngineFeedback:
    """Adapts QgsProcessingFeedback to the engine's progress/cancel callbacks over a range of
    the progress bar."""

    def __init__(self, feedback, start=0.0, stop=100.0):
        self.feedback, self.start, self.stop = feedback, start, stop

    def progress(self, fraction, message):
        self.feedback.setProgress(self.start + (self.stop - self.start) * fraction)
        self.feedback.pushInfo(message)

    def is_cancelled(self):
        return self.feedback.isCanceled()


class StylePostProcessor(QgsProcessingLayerPostProcessorInterface):
    """Applies a QML style from resources/styles to an output loaded into the project, and
    tags it with custom properties (the Observations panel finds an adjustment's layers by
    them)."""
    _keep = []   # post-processors must outlive processAlgorithm

    def __init__(self, qml, properties=None, name=None, default_name=None, visible_to=0.0, renderer=None):
        super().__init__()
        self.qml = qml
        self.properties = properties or {}
        self.name, self.default_name = name, default_name
        self.visible_to = visible_to
        self.renderer = renderer

    def postProcessLayer(self, layer, context, feedback):  # noqa: N802
        if self.renderer is not None and isinstance(layer, QgsRasterLayer):
            layer.setRenderer(self.renderer(layer))
            if self.name and layer.name() in (self.default_name, ""):
                layer.setName(self.name)
            layer.triggerRepaint()
            return
        if not isinstance(layer, QgsVectorLayer):
            return
        if self.qml and os.path.exists(self.qml):
            layer.loadNamedStyle(self.qml)
        if self.renderer is not None:       # built on the style's symbols
            layer.setRenderer(self.renderer(layer))
        layer.triggerRepaint()
        for key, value in self.properties.items():   # after the style: a QML replaces them
            layer.setCustomProperty(key, value)
        # the name that says the run, unless the user (or a model) named the layer
        if self.name and layer.name() in (self.default_name, ""):
            layer.setName(self.name)
        if self.visible_to > 0:        # drawn only where it can be read (scale denominator)
            layer.setScaleBasedVisibility(True)
            layer.setMinimumScale(self.visible_to)
            layer.setMaximumScale(0.0)

    @classmethod
    def attach(cls, context, dest_id, style_name, properties=None, name=None, default_name=None,
               visible_to=0.0, renderer=None):
        """Style ``style_name`` (None: no style), ``properties``, the layer ``name`` (given when
        the layer would have ``default_name``, the output's description) and the smallest scale
        ``visible_to`` (a denominator; 0: every scale) for output ``dest_id``."""
        if dest_id and context.willLoadLayerOnCompletion(dest_id):
            qml = os.path.join(STYLES, style_name + ".qml") if style_name else None
            proc = cls(qml, properties, name, default_name, visible_to, renderer)
            cls._keep.append(proc)
            context.layerToLoadOnCompletionDetails(dest_id).setPostProcessor(proc)
