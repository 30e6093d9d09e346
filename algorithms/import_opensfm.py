"""seqadjust:importopensfm - an OpenDroneMap / OpenSfM reconstruction to the block's tables."""
import os

from qgis.core import (QgsCoordinateReferenceSystem,
                       QgsProcessingParameterCrs, QgsProcessingParameterFeatureSink, QgsProcessingParameterFile,
                       QgsProcessingParameterNumber)

from ..engine.files.opensfm import import_opensfm
from ..layers.compat import NUMBER_DOUBLE, SOURCE_VECTOR
from .base import ExchangeAlgorithm, engine_errors, warn
from .block_tables import add_block_table_outputs, write_block_tables, write_placement
from ..layers.crs import crs_text

HELP = """<p>Reads an OpenDroneMap / OpenSfM reconstruction (<code>reconstruction.json</code> with
<code>tracks.csv</code> beside it, and <code>reference_lla.json</code> when the reconstruction was
made with GPS) and its ground control (<code>gcp_list.txt</code>; empty: the one beside the
reconstruction or in the folder above, as OpenDroneMap keeps it) into the tables that <i>Bundle block
adjustment</i> reads: cameras, approximate photos, image measurements in pixels (tie points
<code>t</code> and the track id, and the GCPs' image positions) and control (the GCPs, kind full,
with GCP_SIGMA_XY and GCP_SIGMA_Z).</p>
<p><b>The frame.</b> With a reference latitude, longitude and altitude the reconstruction is
topocentric (east, north, up there on WGS 84): the photos go to CRS (empty: the GCP list's CRS, else
the UTM zone of the reference) exactly, without a fit. Without one the GCPs place it (a similarity
fitted robustly in the local level frame; residuals in OUTPUT_PLACEMENT), or it stays in its own
local frame. OpenSfM takes the reference altitude (from the photos' GPS) as an ellipsoidal height.</p>
<p><b>Cameras.</b> perspective, simple_radial, radial and brown become the <i>opencv</i> lens model
(normalized focal lengths and principal point times the larger image dimension; focal_x != focal_y
as the affinity b1); fisheye, spherical and dual are refused by name. PIXEL_SIZE sets the mm scale.
Pixel positions have their origin at the top-left image corner (OpenSfM's GCP pixels, whose first
pixel's centre is 0, 0, are shifted by half a pixel): adjust with <b>MEASUREMENT_UNITS = px</b>.</p>"""


class ImportOpenSfmAlgorithm(ExchangeAlgorithm):
    HELP_SECTION = "Projects of image-matching tools"

    def name(self):
        return "importopensfm"

    def displayName(self):  # noqa: N802
        return self.tr("Import OpenDroneMap / OpenSfM reconstruction")

    def shortDescription(self):  # noqa: N802
        return self.tr("Reads an OpenSfM reconstruction and its GCP list into the block's tables.")

    def shortHelpString(self):  # noqa: N802
        return self.help_html(HELP)

    def initAlgorithm(self, config=None):  # noqa: N802
        self.addParameter(QgsProcessingParameterFile("INPUT", self.tr("reconstruction.json"), extension="json"))
        self.addParameter(QgsProcessingParameterFile("GCP_LIST", self.tr("GCP list (empty: gcp_list.txt beside it or above)"),
                                                     extension="txt", optional=True))
        for name, desc, value in (("PIXEL_SIZE", "Pixel size (mm)", 0.001),
                                  ("IMAGE_SIGMA", "Sigma of the tie points (px)", 1.0),
                                  ("GCP_IMAGE_SIGMA", "Sigma of the GCPs' image positions (px)", 0.5),
                                  ("GCP_SIGMA_XY", "Sigma of the GCPs' positions (m)", 0.02),
                                  ("GCP_SIGMA_Z", "Sigma of the GCPs' heights (m)", 0.04)):
            self.addParameter(QgsProcessingParameterNumber(name, self.tr(desc), NUMBER_DOUBLE, defaultValue=value,
                                                           minValue=1e-9))
        self.addParameter(QgsProcessingParameterCrs("CRS", self.tr("CRS of the photos (empty: the GCP list's or UTM)"),
                                                    optional=True))
        self.addParameter(QgsProcessingParameterNumber(
            "THRESHOLD", self.tr("Largest residual of a GCP kept in the placement (m; 0: automatic)"),
            NUMBER_DOUBLE, defaultValue=0.0, minValue=0.0))
        add_block_table_outputs(self, control="Ground control (the GCPs)")
        self.addParameter(QgsProcessingParameterFeatureSink(
            "OUTPUT_PLACEMENT", self.tr("Residuals of the placement"), SOURCE_VECTOR, optional=True,
            createByDefault=False))

    def process(self, parameters, context, feedback):
        path = self.parameterAsFile(parameters, "INPUT", context)
        gcp = self.parameterAsFile(parameters, "GCP_LIST", context) or None
        if gcp is None:
            here = os.path.dirname(os.path.abspath(path))
            for candidate in (os.path.join(here, "gcp_list.txt"), os.path.join(os.path.dirname(here), "gcp_list.txt")):
                if os.path.isfile(candidate):
                    gcp = candidate
                    feedback.pushInfo(self.tr("GCP list: {}").format(candidate))
                    break
        crs = self.crs_parameter(parameters, context, "CRS")
        d = lambda n: self.parameterAsDouble(parameters, n, context)  # noqa: E731
        out = engine_errors(lambda: import_opensfm(
            path, gcp, d("PIXEL_SIZE"), d("IMAGE_SIGMA"), d("GCP_SIGMA_XY"), d("GCP_SIGMA_Z"), d("GCP_IMAGE_SIGMA"),
            (crs.authid() or crs.toWkt()) if crs.isValid() else None, d("THRESHOLD") or None))
        feedback.setProgress(50)
        t, placement = out.tables, out.placement
        out_crs = QgsCoordinateReferenceSystem(out.crs) if out.crs else QgsCoordinateReferenceSystem()
        results = {}
        write_placement(self, results, placement, feedback, "GCPs")
        for note in out.notes:
            warn(feedback, note)
        write_block_tables(self, results, t, out_crs, feedback)
        results.update({"N_PHOTOS": t["photos"].n, "N_MEASUREMENTS": t["measurements"].n,
                        "N_CONTROL": t["control"].n if "control" in t else 0,
                        "CRS": crs_text(out_crs),
                        "FRAME": "geodetic" if out.crs else "local", "NOTES": "; ".join(out.notes)})
        return results
