"""Every output of one run made safe: checked before anything is computed, written under
temporary names, and moved into place only when the whole run succeeded.

What it promises (README, "Data safety"):

* No output may be an input: an output file (or GeoPackage file and layer) that is also an
  input of the run is refused naming both parameters, before anything is read or computed. A
  GeoPackage output over a whole file is refused when any input layer lives in that file.
* No file is lost to an output: a whole-file output onto an existing GeoPackage that holds
  other layers is written as its layer beside them, where QGIS would replace the file.
* No output is lost to another: two outputs into one GeoPackage without layer names are
  written as layers named after their role (points, ellipses, ...); two outputs onto one file of
  a single-layer format, or onto one GeoPackage layer, are refused naming both.
* Every destination is checked first: its folder exists, the path is not a folder, and a file
  can be created there (tried, not guessed: root passes permission checks).
* All or nothing: files are written under ``seqadjust-part-*`` names in their own folder and
  renamed into place (``os.replace``, atomic per file) only after the algorithm returned; a
  layer into an existing GeoPackage is copied in under a temporary name and renamed inside one
  SQLite transaction, so the file's other layers are never touched. A run that fails leaves no
  new file and no changed file. Destinations that are not files (memory layers, databases) are
  written directly, after everything was computed.
"""
import os
import secrets
import tempfile
from dataclasses import dataclass

from .atomic_files import merge_geopackage_layers, move_with_sidecars
from ..layers.crs import crs_text
from ..layers.compat import (FLAG_OPTIONAL, LAYER_HINT_VECTOR, WKB_LINESTRING, WKB_NOGEOMETRY, WKB_POINTZ,
                             WKB_POLYGON)
from qgis.core import (QgsDataSourceUri, QgsMapLayer, QgsProcessingContext, QgsProcessingException,
                       QgsProcessingFeatureSourceDefinition, QgsProcessingOutputLayerDefinition,
                       QgsProcessingUtils,
                       QgsProcessingParameterFeatureSink, QgsProcessingParameterFeatureSource,
                       QgsProcessingParameterFile, QgsProcessingParameterFileDestination,
                       QgsProcessingParameterRasterDestination,
                       QgsProcessingParameters, QgsProcessingParameterVectorLayer, QgsProperty,
                       QgsProviderRegistry)

# temporary names: no leading dot and no dot but the extension's (QGIS picks the driver from the
# "complete suffix", everything after the first dot)
PART_PREFIX = "seqadjust-part-"
# formats that hold several layers: an output there is a layer, not the whole file
CONTAINERS = (".gpkg", ".sqlite")
_WKB = {"pointz": WKB_POINTZ, "polygon": WKB_POLYGON, "line": WKB_LINESTRING, None: WKB_NOGEOMETRY}
FILE_IS_LAYER = (".shp", ".dbf", ".csv", ".tab", ".mif", ".xlsx", ".ods")


@dataclass
class _Output:
    key: str              # parameter name
    kind: str             # "sink" or "file"
    path: str = ""        # final file (real path), "" for a destination that is not a file
    layer: str = None     # layer inside a container file; None: the whole file
    dest: str = ""        # the destination as QGIS resolved it (direct destinations)
    temp: str = ""        # temporary file written instead of ``path``
    written: str = ""     # destination id QGIS gave the temporary output


def _role(key):
    """A layer name for an output parameter: OUTPUT_POINTS -> points."""
    name = key[len("OUTPUT_"):] if key.startswith("OUTPUT_") else key
    return name.lower()


def _real(path):
    return os.path.realpath(os.path.abspath(os.path.expanduser(path)))


def _is_container(path):
    return os.path.splitext(path)[1].lower() in CONTAINERS


def _layer_source(value, context):
    """(provider key, source) of an input value: a layer object, a layer already loaded (by id
    or name), or else the string itself as a file source (not loaded here: a large CSV would
    be read twice)."""
    if isinstance(value, QgsMapLayer):
        return value.providerType(), value.source()
    text = str(value)
    layer = QgsProcessingUtils.mapLayerFromString(text, context, False)
    if layer is not None:
        return layer.providerType(), layer.source()
    if text.startswith("file:") or "?delimiter" in text:
        return "delimitedtext", text
    return "ogr", text


def _first_layer(path):
    """Name of the first layer of an existing container (what a source without layer name
    opens), or None."""
    names = _layer_names(path)
    return names[0] if names else None


def _layer_names(path):
    """The layer names of an existing container ([] if it cannot be read)."""
    try:
        from osgeo import ogr
        ds = ogr.Open(path)
        return [ds.GetLayer(i).GetName() for i in range(ds.GetLayerCount())] if ds is not None else []
    except Exception:   # noqa: BLE001
        return []


def _same_layer(a, b):
    return (a or "").lower() == (b or "").lower()


class OutputPlan:
    """The outputs of one run of ``alg`` (see the module docstring). Use: ``check()`` before
    anything else, ``sink()`` / ``file()`` in place of parameterAsSink / parameterAsFileOutput,
    then ``commit(results)``; ``discard()`` in a finally clause removes what is left over."""

    def __init__(self, alg, parameters, context, feedback):
        self.alg, self.parameters, self.context, self.feedback = alg, parameters, context, feedback
        self.token = f"{os.getpid()}{secrets.token_hex(3)}"
        self.outputs = {}
        self.inputs = []           # (parameter, real path, layer or None)
        self._temps = {}           # final container path -> its shared temporary file
        self._styles = {}          # output -> (style name, layer properties), attached at the commit
        self._count = 0            # temporary files named so far

    # ---- checking ----------------------------------------------------------------------
    def check(self):
        """Resolve inputs and outputs and refuse every conflict or unusable destination."""
        for d in self.alg.parameterDefinitions():
            if isinstance(d, (QgsProcessingParameterFeatureSource, QgsProcessingParameterVectorLayer)):
                self._add_layer_input(d)
            elif isinstance(d, QgsProcessingParameterFile):
                path = self.alg.parameterAsFile(self.parameters, d.name(), self.context)
                if path:
                    self.inputs.append((d.name(), _real(path), None))
            elif isinstance(d, QgsProcessingParameterFeatureSink):
                self._add_sink(d)
            elif isinstance(d, QgsProcessingParameterFileDestination):
                path = self.alg.parameterAsFileOutput(self.parameters, d.name(), self.context)
                if path:
                    self.outputs[d.name()] = _Output(d.name(), "file", _real(path), dest=path)
            elif isinstance(d, QgsProcessingParameterRasterDestination):
                # a file; asked for with a project, QGIS loads it from its final path
                value = self.parameters.get(d.name())
                path = QgsProcessingParameters.parameterAsOutputLayer(d, value, self.context) if value else ""
                if path:
                    self.outputs[d.name()] = _Output(d.name(), "file", _real(path), dest=path)
        self.alg.default_outputs(self)
        for out in self.outputs.values():
            if out.path:
                self._check_destination(out)
                self._keep_other_layers(out)
        self._check_conflicts()
        for out in self.outputs.values():
            if out.path:
                self._plan_temp(out)

    def _add_layer_input(self, d):
        value = self.parameters.get(d.name())
        if isinstance(value, QgsProcessingFeatureSourceDefinition):
            value = value.source.staticValue()
        if value is None or value == "":
            return
        provider, source = _layer_source(value, self.context)
        if not source:
            return
        try:
            parts = QgsProviderRegistry.instance().decodeUri(provider, source)
        except Exception:   # noqa: BLE001
            parts = {}
        path = parts.get("path") or ""
        if not path:
            return
        name = parts.get("layerName") or None
        if _is_container(path) and name is None:
            name = _first_layer(path)
        self.inputs.append((d.name(), _real(path), name))

    def _add_sink(self, d):
        value = self.parameters.get(d.name())
        if value is None:
            return
        dest = QgsProcessingParameters.parameterAsOutputLayer(d, value, self.context)
        if not dest:
            return
        if dest.startswith("ogr:"):
            uri = QgsDataSourceUri(dest[4:])
            path, layer = uri.database(), uri.table() or None
        elif dest.startswith("memory:") or (":" in dest.split("/")[0] and len(dest.split(":")[0]) > 2):
            # memory layers and database providers (postgres:, spatialite:): not files
            self.outputs[d.name()] = _Output(d.name(), "sink", dest=dest)
            return
        else:
            path, layer = dest, None
            if not os.path.splitext(path)[1]:
                path += ".gpkg"   # what QGIS writes for a path without extension
        self.outputs[d.name()] = _Output(d.name(), "sink", _real(path), layer, dest=dest)

    def _refuse(self, message):
        raise QgsProcessingException(self.alg.tr(message))

    def _check_destination(self, out):
        folder = os.path.dirname(out.path)
        if os.path.isdir(out.path):
            self._refuse(f"{out.key}: {out.dest} is a folder; give a file name")
        if not os.path.isdir(folder):
            self._refuse(f"{out.key}: the folder {folder} does not exist (nothing was written)")
        try:
            fd, probe = tempfile.mkstemp(prefix=PART_PREFIX + "probe-", dir=folder)
            os.close(fd)
            os.remove(probe)
        except OSError as exc:
            self._refuse(f"{out.key}: cannot write into the folder {folder} ({exc.strerror or exc}); "
                         "nothing was written")
        if out.layer is not None and os.path.exists(out.path) and _first_layer(out.path) is None:
            from osgeo import ogr
            if ogr.Open(out.path) is None:
                self._refuse(f"{out.key}: {out.path} exists and is not a GeoPackage; a layer cannot "
                             "be added to it")

    def _keep_other_layers(self, out):
        """A whole-file output onto an existing GeoPackage that holds other layers would delete
        them (QGIS replaces the file): write it as the layer it would have been, beside them."""
        if out.kind != "sink" or out.layer is not None or not _is_container(out.path) \
                or not os.path.exists(out.path):
            return
        stem = os.path.splitext(os.path.basename(out.path))[0]
        others = [n for n in _layer_names(out.path) if n.lower() != stem.lower()]
        if others:
            out.layer = stem
            self.feedback.pushInfo(self.alg.tr(
                "{}: {} holds other layers ({}); the output is written as its layer '{}' and they "
                "are kept").format(out.key, out.path, ", ".join(others[:10]), stem))

    def _check_conflicts(self):
        for out in self.outputs.values():
            if not out.path:
                continue
            for name, path, layer in self.inputs:
                if path != out.path:
                    continue
                if out.layer is None or not _is_container(path) or layer is None or _same_layer(layer, out.layer):
                    what = f"layer '{out.layer}' of {path}" if out.layer and _is_container(path) else path
                    self._refuse(f"{out.key} would overwrite the input {name} ({what}): choose another "
                                 "output file or layer (inputs are never written)")
        by_file = {}
        for out in self.outputs.values():
            if out.path:
                by_file.setdefault(out.path, []).append(out)
        for path, group in by_file.items():
            if len(group) < 2:
                continue
            if not _is_container(path) or any(o.kind == "file" for o in group):
                self._refuse(f"{group[0].key} and {group[1].key} are both {path}: one would overwrite the "
                             "other; give each its own file (or layers of one GeoPackage)")
            renamed = []
            for o in group:
                if o.layer is None:
                    o.layer = _role(o.key)
                    renamed.append(f"{o.key} as layer '{o.layer}'")
            if renamed:
                self.feedback.pushInfo(self.alg.tr("Several outputs go to {}: written {}").format(
                    path, ", ".join(renamed)))
            for i, a in enumerate(group):
                for b in group[i + 1:]:
                    if _same_layer(a.layer, b.layer):
                        self._refuse(f"{a.key} and {b.key} are both layer '{a.layer}' of {path}: one "
                                     "would overwrite the other")

    def _plan_temp(self, out):
        folder = os.path.dirname(out.path)
        shared = out.kind == "sink" and _is_container(out.path) and out.layer is not None
        if shared and out.path in self._temps:
            out.temp = self._temps[out.path]      # layers of one GeoPackage: one temporary file
            return
        ext = os.path.splitext(out.path)[1].lower() if out.kind == "sink" else ".part"
        self._count += 1
        out.temp = os.path.join(folder, f"{PART_PREFIX}{self.token}-{self._count}{ext}")
        if shared:
            self._temps[out.path] = out.temp

    # ---- writing -----------------------------------------------------------------------
    def sink(self, key, fields, wkb, crs):
        """(sink, destination id) for sink parameter ``key``, as parameterAsSink gives them
        (None, None when the output was not asked for), writing to the temporary file."""
        out = self.outputs.get(key)
        if out is None:
            if not self.alg.parameterDefinition(key).flags() & FLAG_OPTIONAL:
                raise QgsProcessingException(self.alg.tr("{}: no destination given").format(key))
            return None, None
        params = self.parameters
        if out.path:
            params = dict(self.parameters)
            layer = out.layer or os.path.splitext(os.path.basename(out.path))[0]
            # the layer name the file would have had (GeoJSON and GML keep it inside); formats
            # whose layer is the file itself take the temporary file name
            if os.path.splitext(out.path)[1].lower() not in FILE_IS_LAYER:
                uri = QgsDataSourceUri()
                uri.setDatabase(out.temp)
                uri.setDataSource("", layer, "geom")
                target = "ogr:" + uri.uri()
            else:
                target = out.temp
            original = self.parameters.get(key)
            if isinstance(original, QgsProcessingOutputLayerDefinition):
                definition = QgsProcessingOutputLayerDefinition(QgsProperty.fromValue(target),
                                                                original.destinationProject)
                definition.destinationName = original.destinationName
                definition.createOptions = original.createOptions
                params[key] = definition
            else:
                params[key] = target
        sink, dest = self.alg.parameterAsSink(params, key, self.context, fields, wkb, crs)
        if sink is None:
            raise QgsProcessingException(self.alg.tr("{}: could not create the output {}").format(
                key, out.dest))
        # no reference kept: the caller's sink closes (flushes, builds its spatial index) as soon
        # as the caller drops it, before the next output opens the same GeoPackage
        out.written = dest
        return sink, dest

    def write_layer(self, key, spec, columns, geometries, crs, feedback, what):
        """Write output layer ``key`` (fields ``spec``, ``columns`` in its order, a
        layers.geometry.GeometryArray or None for a table, QgsCoordinateReferenceSystem ``crs``);
        returns its destination id, None when the output was not asked for. A layer of a
        GeoPackage file is written in bulk (layers.geopackage) into this run's temporary file,
        anything else through a QGIS feature sink."""
        from ..layers.features import make_fields, write_rows
        target = self._bulk_target(key)
        if target is None:
            fields = make_fields(spec)
            wkb = _WKB[geometries.kind if geometries is not None else None]
            sink, dest = self.sink(key, fields, wkb, crs)
            if sink is None:
                return None
            write_rows(sink, fields, columns, geometries, feedback, what)
            return dest
        from ..layers.geopackage import GeoPackageWriteError, write_layer
        path, layer = target
        try:
            write_layer(path, layer, spec, columns, geometries, crs_text(crs), feedback.isCanceled)
        except GeoPackageWriteError as exc:
            raise QgsProcessingException(self.alg.tr("{}: {}").format(key, exc)) from None
        if feedback.isCanceled():
            raise QgsProcessingException(self.alg.tr("Cancelled while writing {}").format(what))
        return self._bulk_written(key, f"{path}|layername={layer}")

    def _bulk_target(self, key):
        """(temporary GeoPackage, layer) for output ``key`` when it is a layer of a GeoPackage file
        with no creation options or field mapping of its own; None: write it through a sink."""
        out = self.outputs.get(key)
        if out is None or not out.path or os.path.splitext(out.path)[1].lower() != ".gpkg":
            return None
        original = self.parameters.get(key)
        if isinstance(original, QgsProcessingOutputLayerDefinition) and (
                original.createOptions or original.useRemapping()):
            return None
        return out.temp, out.layer or os.path.splitext(os.path.basename(out.path))[0]

    def _bulk_written(self, key, dest):
        """Record a layer written in bulk as parameterAsSink records a sink: its destination id,
        and the layer to load into the project on completion when the run was asked to."""
        out = self.outputs[key]
        out.written = dest
        original = self.parameters.get(key)
        if isinstance(original, QgsProcessingOutputLayerDefinition) and original.destinationProject is not None:
            name = original.destinationName or self.alg.parameterDefinition(key).description()
            self.context.addLayerToLoadOnCompletion(dest, QgsProcessingContext.LayerDetails(
                name, original.destinationProject, key, LAYER_HINT_VECTOR))
        return dest

    def default_beside(self, key, beside, extension):
        """File output ``key``, when not given, beside output ``beside`` (a file): the same folder
        and name with ``extension``; left out when that is an input or ``beside`` is no file."""
        out = self.outputs.get(beside)
        if key in self.outputs or out is None or not out.path:
            return
        path = os.path.join(os.path.dirname(out.path), os.path.splitext(os.path.basename(out.path))[0] + extension)
        if any(p == _real(path) for _, p, _ in self.inputs):
            return
        self.outputs[key] = _Output(key, "file", _real(path), dest=path)

    def wanted(self, key):
        """Whether output ``key`` was asked for."""
        return key in self.outputs

    def file(self, key):
        """The path to write file output ``key`` to ('' when not asked for)."""
        out = self.outputs.get(key)
        return out.temp if out is not None else ""

    def final(self, key):
        """Where output ``key`` will be once committed (for messages and layer tags)."""
        out = self.outputs.get(key)
        if out is None:
            return ""
        if out.kind == "file":
            return out.dest
        return self._final_dest(out)

    def _final_dest(self, out):
        if not out.path:
            return out.written or out.dest
        if _is_container(out.path):
            layer = out.layer or os.path.splitext(os.path.basename(out.path))[0]
            return out.path if out.layer is None else f"{out.path}|layername={layer}"
        return out.path

    # ---- committing --------------------------------------------------------------------
    def commit(self, results):
        """Move every temporary output into place; ``results`` with the final destinations."""
        import gc
        gc.collect()     # a writer still held in a reference cycle closes now, before its file moves
        moves = {}
        for out in self.outputs.values():
            if out.path and (out.written or out.kind == "file"):
                moves.setdefault((out.path, out.temp), []).append(out)
        # layers into existing GeoPackages first: the only step that can still fail on content
        merges = [(k, v) for k, v in moves.items() if v[0].kind == "sink" and v[0].layer is not None
                  and os.path.exists(k[0])]
        for (path, temp), outs in merges:
            merge_geopackage_layers(temp, path, [o.layer for o in outs])
        for (path, temp), outs in moves.items():
            if (path, temp) in dict(merges):
                continue
            if not os.path.exists(temp):
                if outs[0].kind == "file":
                    continue    # asked for, but the algorithm had nothing to write
                raise QgsProcessingException(self.alg.tr("{}: the output was not written").format(outs[0].key))
            move_with_sidecars(temp, path)
        loads = self.context.layersToLoadOnCompletion()
        changed = False
        out_results = dict(results)
        for out in self.outputs.values():
            final = self._final_dest(out) if out.kind == "sink" else out.dest
            # the layer to load is the final one: under the id the writer recorded, and under the
            # destination as given (parameterAsOutputLayer records an "ogr:dbname=..." one, which
            # QGIS cannot load and would report as not generated)
            for recorded in dict.fromkeys((out.written, out.dest if out.kind == "sink" and out.written else None)):
                if recorded and recorded in loads and recorded != final:
                    details = loads.pop(recorded)
                    loads.setdefault(final, details)
                    changed = True
            if out.key in out_results and out_results[out.key]:
                out_results[out.key] = final
        if changed:
            self.context.setLayersToLoadOnCompletion(loads)
        from .base import StylePostProcessor
        for key, (style, properties, name, visible_to, renderer) in self._styles.items():
            out = self.outputs.get(key)
            if out is not None and out_results.get(key):
                default = self.alg.parameterDefinition(key).description()
                StylePostProcessor.attach(self.context, out_results[key], style, properties, name, default,
                                          visible_to, renderer)
        self.outputs = {}
        return out_results

    def style(self, key, style_name, properties=None, name=None, visible_to=0.0, renderer=None):
        """Style output ``key`` with resources/styles/``style_name``.qml (and tag it with
        ``properties``) when it is loaded into a project: attached after the commit, under the
        final destination (a post-processor belongs to the layer details it is attached to).
        ``name``: the layer's name in the project, unless the run gave it one of its own;
        ``visible_to``: the smallest scale (denominator) at which it is drawn (0: all);
        ``renderer``: renderer(layer) for a raster output."""
        self._styles[key] = (style_name, properties, name, visible_to, renderer)

    def discard(self):
        """Remove every temporary file of this run that is still there."""
        import gc
        gc.collect()
        folders = {os.path.dirname(o.temp) for o in self.outputs.values() if o.temp}
        for folder in folders:
            try:
                names = os.listdir(folder)
            except OSError:
                continue
            for name in names:
                if name.startswith(f"{PART_PREFIX}{self.token}-"):
                    try:
                        os.remove(os.path.join(folder, name))
                    except OSError:
                        pass
