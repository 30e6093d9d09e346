"""The block's input tables as the Processing algorithms write them, so that Bundle block
adjustment reads them as they are: their fields, one writer for a table, and the outputs every
importer of a project shares (the four tables, the placement of a model)."""
import numpy as np
from qgis.core import (QgsCoordinateReferenceSystem, QgsProcessingOutputNumber, QgsProcessingOutputString,
                       QgsProcessingParameterFeatureSink)

from ..engine.geometry.distortion import COEFFICIENTS, GRUEN
from ..layers.compat import SOURCE_POINT, SOURCE_VECTOR, WKB_NOGEOMETRY, WKB_POINTZ
from ..layers.features import make_fields, points_z, write_rows

CAMERA_SPEC = [("camera_id", "str"), ("focal_mm", "float"), ("x0_mm", "float"), ("y0_mm", "float"),
               ("width_px", "int"), ("height_px", "int"), ("pixel_size_mm", "float"),
               ("distortion_model", "str")] + [(k, "float") for k in COEFFICIENTS if k not in GRUEN] + [
                   ("lever_x", "float"), ("lever_y", "float"), ("lever_z", "float"),
                   ("boresight_x", "float"), ("boresight_y", "float"), ("boresight_z", "float"), ("calibrate", "str")]
PHOTO_SPEC = [("photo_id", "str"), ("camera_id", "str"), ("X", "float"), ("Y", "float"),
              ("Z", "float"), ("omega", "float"), ("phi", "float"), ("kappa", "float")]
PHOTO_OBS_SPEC = [("strip", "str"), ("gnss_X", "float"), ("gnss_Y", "float"), ("gnss_Z", "float"), ("sigma_gnss_xy", "float"),
                  ("sigma_gnss_z", "float"), ("imu_omega", "float"), ("imu_phi", "float"),
                  ("imu_kappa", "float"), ("sigma_imu", "float")]
GNSS_SPEC = [("gnss_X", "float"), ("gnss_Y", "float"), ("gnss_Z", "float"), ("sigma_gnss_xy", "float"),
             ("sigma_gnss_z", "float"), ("gnss_active", "bool")]
MEAS_SPEC = [("photo_id", "str"), ("point_id", "str"), ("x", "float"), ("y", "float"),
             ("sigma", "float"), ("active", "bool")]
CONTROL_SPEC = [("point_id", "str"), ("kind", "str"), ("X", "float"), ("Y", "float"), ("Z", "float"),
                ("sigma_xy", "float"), ("sigma_z", "float")]
PLACEMENT_SPEC = [("reference_id", "str"), ("kind", "str"), ("dE", "float"), ("dN", "float"), ("dU", "float"),
                  ("used", "bool")]
EMPTY = {"str": "", "float": np.nan, "int": 0, "bool": True}   # a field the table does not have


def spec_columns(spec, columns, n, defaults=None):
    """``columns`` ({field: array}) in the order of ``spec``, the fields it lacks filled with
    ``defaults`` or their type's EMPTY value (n rows)."""
    defaults = defaults or {}
    out = []
    for key, kind in spec:
        if key in columns:
            out.append(columns[key])
        else:
            value = defaults.get(key, EMPTY[kind])
            out.append(np.full(n, value, dtype=object if kind == "str" else None))
    return out


def write_table(alg, results, name, spec, columns, feedback, xyz=None, crs=None):
    """The table ``columns`` (in ``spec`` order) to the sink ``name`` of ``alg.outputs``, as
    points (``xyz`` (n, 3), in ``crs``) or without geometry; skipped when the output was not
    asked for (optional outputs)."""
    fields = make_fields(spec)
    sink, dest = alg.outputs.sink(name, fields, WKB_POINTZ if xyz is not None else WKB_NOGEOMETRY,
                                  crs if xyz is not None and crs is not None else QgsCoordinateReferenceSystem())
    if sink is None:
        return
    results[name] = dest
    write_rows(sink, fields, columns, points_z(xyz) if xyz is not None else None, feedback, name)


def write_placement(alg, results, placement, feedback, what="references"):
    """The placement of an imported model (engine.files.georeference.Placement) said in the log
    and written to OUTPUT_PLACEMENT (one row per reference: its residual east, north, up and
    whether the fit kept it); returns the RMS of the kept ones (m), NaN without references."""
    if placement is None or not len(placement.ids):
        return float("nan")
    r = placement.residuals
    rms = float(np.sqrt(np.mean(np.sum(r[placement.used] ** 2, axis=1))))
    feedback.pushInfo(alg.tr("Placed by {} of {} {} (scale {:.6g}): RMS {:.3f} m").format(
        int(placement.used.sum()), len(placement.ids), what, placement.similarity.scale, rms))
    write_table(alg, results, "OUTPUT_PLACEMENT", PLACEMENT_SPEC,
                [np.array(placement.ids, dtype=object), np.array(placement.kinds, dtype=object),
                 r[:, 0], r[:, 1], r[:, 2], placement.used], feedback)
    return rms


def add_block_table_outputs(alg, control=None):
    """The sinks of an importer: cameras, approximate photos, image measurements (pixels) and,
    with ``control`` (its description), the control points; and its outputs N_PHOTOS,
    N_MEASUREMENTS (N_CONTROL), CRS, FRAME and NOTES."""
    outputs = [("OUTPUT_CAMERAS", "Cameras", SOURCE_VECTOR), ("OUTPUT_PHOTOS", "Photos (approximate)", SOURCE_POINT),
               ("OUTPUT_MEASUREMENTS", "Image measurements (px)", SOURCE_VECTOR)]
    numbers = [("N_PHOTOS", "Photos"), ("N_MEASUREMENTS", "Image measurements")]
    if control:
        outputs.append(("OUTPUT_CONTROL", control, SOURCE_POINT))
        numbers.append(("N_CONTROL", "Control points"))
    for name, desc, kind in outputs:
        alg.addParameter(QgsProcessingParameterFeatureSink(name, alg.tr(desc), kind))
    for name, desc in numbers:
        alg.addOutput(QgsProcessingOutputNumber(name, alg.tr(desc)))
    for name, desc in (("CRS", "CRS of the photos (empty: a local frame)"),
                       ("FRAME", "Frame to adjust in (geodetic or local)"), ("NOTES", "What was left out")):
        alg.addOutput(QgsProcessingOutputString(name, alg.tr(desc)))


def write_block_tables(alg, results, tables, crs, feedback):
    """The engine tables ``tables`` (cameras, photos, measurements, and control when the
    algorithm has OUTPUT_CONTROL: empty where the project has none) to their sinks; the photos
    with their GNSS fields when they have them, photos and control as points in ``crs``."""
    def xyz(table):
        return np.stack([table.columns[k] for k in "XYZ"], -1) if table.n else np.zeros((0, 3))

    photos = tables["photos"]
    photo_spec = PHOTO_SPEC + (GNSS_SPEC if photos.has("gnss_X") else [])
    parts = [("OUTPUT_CAMERAS", CAMERA_SPEC, tables["cameras"], False), ("OUTPUT_PHOTOS", photo_spec, photos, True),
             ("OUTPUT_MEASUREMENTS", MEAS_SPEC, tables["measurements"], False)]
    if alg.parameterDefinition("OUTPUT_CONTROL") is not None:
        parts.append(("OUTPUT_CONTROL", CONTROL_SPEC, tables.get("control"), True))
    for k, (name, spec, table, points) in enumerate(parts):
        n = 0 if table is None else table.n
        columns = spec_columns(spec, {} if table is None else table.columns, n)
        write_table(alg, results, name, spec, columns, feedback,
                    (xyz(table) if table is not None else np.zeros((0, 3))) if points else None, crs)
        feedback.setProgress(50 + 50 * (k + 1) / len(parts))
