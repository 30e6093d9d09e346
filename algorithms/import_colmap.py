"""seqadjust:importcolmap - a COLMAP sparse model to the block's tables, placed in the CRS."""
from qgis.core import (QgsCoordinateReferenceSystem, QgsProcessing, QgsProcessingOutputNumber,
                       QgsProcessingParameterCrs, QgsProcessingParameterFeatureSink,
                       QgsProcessingParameterFeatureSource, QgsProcessingParameterFile,
                       QgsProcessingParameterNumber)

from ..engine.files.colmap import import_colmap
from ..layers.compat import NUMBER_DOUBLE, SOURCE_VECTOR
from .base import ExchangeAlgorithm, engine_errors, explained, warn
from .block_tables import add_block_table_outputs, write_block_tables, write_placement
from ..layers.crs import crs_text

HELP = """<p>Reads a COLMAP sparse model (a folder with <code>cameras</code>, <code>images</code> and
<code>points3D</code>, as <code>.bin</code> or <code>.txt</code>) into the tables that <i>Bundle block
adjustment</i> reads: cameras (one per COLMAP camera), approximate photos and image measurements in
pixels (every 2D point with a 3D point seen in two or more registered images; ids
<code>p</code> and the POINT3D_ID).</p>
<p><b>Placing the model.</b> A COLMAP model lives in a frame of its own (arbitrary scale, rotation and
shift). Give REFERENCE_PHOTOS (photo_id = the image name, X Y Z: GNSS or known centres) and/or
CONTROL with CONTROL_MEASUREMENTS (photo_id, point_id, x, y in pixels, optional sigma): the control
points are intersected in the model from their measurements, and a similarity from the model to the
CRS is fitted to all pairs, robustly (pairs further than THRESHOLD, or than 3 times the median's
scale when THRESHOLD is 0, are left out and listed), in the local level frame, never on map
coordinates. Each reference's residual goes to OUTPUT_PLACEMENT (east, north, up, m). Without
references the model's own frame is a local frame. The control measurements join the image
measurements; give the same CONTROL to the adjustment.</p>
<p><b>Cameras.</b> SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV and FULL_OPENCV (without its
rational denominator) become the <i>opencv</i> lens model (fx != fy as the affinity b1); fisheye,
FOV and thin-prism models are refused by name. COLMAP has no pixel size: PIXEL_SIZE sets the mm scale
of focal lengths and image coordinates (the adjusted geometry does not depend on it). Pixel
coordinates keep COLMAP's origin at the top-left image corner: adjust with
<b>MEASUREMENT_UNITS = px</b>, and with FRAME = local when the model was not placed in a CRS.</p>"""


class ImportColmapAlgorithm(ExchangeAlgorithm):
    HELP_SECTION = "Projects of image-matching tools"

    def name(self):
        return "importcolmap"

    def displayName(self):  # noqa: N802
        return self.tr("Import COLMAP model")

    def shortDescription(self):  # noqa: N802
        return self.tr("Reads a COLMAP sparse model into cameras, photos and measurements, placed by references.")

    def shortHelpString(self):  # noqa: N802
        return self.help_html(HELP)

    def initAlgorithm(self, config=None):  # noqa: N802
        self.addParameter(QgsProcessingParameterFile("INPUT", self.tr("COLMAP model folder"),
                                                     behavior=QgsProcessingParameterFile.Folder))
        self.addParameter(QgsProcessingParameterNumber("PIXEL_SIZE", self.tr("Pixel size (mm)"), NUMBER_DOUBLE,
                                                       defaultValue=0.001, minValue=1e-6))
        self.addParameter(QgsProcessingParameterNumber("IMAGE_SIGMA", self.tr("Sigma of the image points (px)"),
                                                       NUMBER_DOUBLE, defaultValue=1.0, minValue=1e-6))
        for name, desc, types in (
                ("REFERENCE_PHOTOS", "Reference positions of photos (photo_id, X, Y, Z)", [QgsProcessing.TypeVector]),
                ("CONTROL", "Ground control (point_id, kind, X, Y, Z)", [QgsProcessing.TypeVector]),
                ("CONTROL_MEASUREMENTS", "Image measurements of the control (photo_id, point_id, x, y px)",
                 [QgsProcessing.TypeVector])):
            self.addParameter(QgsProcessingParameterFeatureSource(name, self.tr(desc), types, optional=True))
        self.addParameter(QgsProcessingParameterCrs(
            "CRS", self.tr("CRS of the references (empty: the layer's)"), optional=True))
        self.addParameter(explained(QgsProcessingParameterNumber(
            "THRESHOLD", self.tr("Largest residual of a reference kept (m; 0: automatic)"),
            NUMBER_DOUBLE, defaultValue=0.0, minValue=0.0), self.tr("In the placement of the model by its references")))
        add_block_table_outputs(self)
        self.addParameter(QgsProcessingParameterFeatureSink(
            "OUTPUT_PLACEMENT", self.tr("Residuals of the placement"), SOURCE_VECTOR, optional=True,
            createByDefault=True))
        self.addOutput(QgsProcessingOutputNumber("PLACEMENT_RMS", self.tr("RMS of the references kept (m)")))

    def process(self, parameters, context, feedback):
        folder = self.parameterAsFile(parameters, "INPUT", context)
        reference = self.read_table(parameters, context, feedback, "REFERENCE_PHOTOS", ["photo_id", "X", "Y", "Z"],
                                    geometry_xyz=True)
        control = self.read_table(parameters, context, feedback, "CONTROL", ["point_id", "kind", "X", "Y", "Z"],
                                  geometry_xyz=True)
        measured = self.read_table(parameters, context, feedback, "CONTROL_MEASUREMENTS",
                                   ["photo_id", "point_id", "x", "y", "sigma"])
        crs = self.crs_parameter(parameters, context, "CRS", "REFERENCE_PHOTOS" if reference is not None else "CONTROL")
        threshold = self.parameterAsDouble(parameters, "THRESHOLD", context)
        feedback.pushInfo(self.tr("Reading {}").format(folder))
        out = engine_errors(lambda: import_colmap(
            folder, self.parameterAsDouble(parameters, "PIXEL_SIZE", context),
            self.parameterAsDouble(parameters, "IMAGE_SIGMA", context), reference, control, measured,
            (crs.authid() or crs.toWkt()) if crs.isValid() else None, threshold or None))
        feedback.setProgress(50)
        t, placement = out.tables, out.placement
        out_crs = QgsCoordinateReferenceSystem(crs) if out.crs else QgsCoordinateReferenceSystem()
        results = {}
        rms = write_placement(self, results, placement, feedback)
        for note in out.notes:
            warn(feedback, note)
        write_block_tables(self, results, t, out_crs, feedback)
        results.update({"N_PHOTOS": t["photos"].n, "N_MEASUREMENTS": t["measurements"].n, "PLACEMENT_RMS": rms,
                        "CRS": crs_text(out_crs),
                        "FRAME": "geodetic" if out.crs else "local", "NOTES": "; ".join(out.notes)})
        return results
