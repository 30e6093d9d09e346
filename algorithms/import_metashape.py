"""seqadjust:importmetashape - an Agisoft Metashape / PhotoScan project to the block's tables."""
from qgis.core import (QgsCoordinateReferenceSystem, QgsProcessingParameterEnum, QgsProcessingParameterFile,
                       QgsProcessingParameterString)

from ..engine.files.metashape import CALIBRATIONS, read_metashape
from .base import ExchangeAlgorithm, engine_errors, warn
from .block_tables import add_block_table_outputs, write_block_tables
from ..layers.crs import crs_text

HELP = """<p>Reads one chunk of an Agisoft Metashape (or PhotoScan) project into the tables that
<i>Bundle block adjustment</i> reads: cameras (one per sensor), approximate photos (the aligned
cameras), image measurements (markers and tie points, in pixels) and ground control (the markers'
references), so that the project gets a rigorous adjustment with its control weighted, check
points apart and full precision and reliability.</p>
<p><b>INPUT</b>: a <code>.psz</code> archive, a <code>.psx</code> project (with its
<code>.files</code> folder beside it) or the <code>doc.xml</code> of an unpacked archive.
<b>CHUNK</b>: its label or number (empty: the active chunk). <b>CALIBRATION</b>: the sensors'
adjusted calibration (Metashape's own self-calibration; the initial one where a sensor has none)
or the initial one.</p>
<p>Conventions converted: Metashape's frame camera model is written as the <i>opencv</i> lens
model (its P1 and P2 exchanged to OpenCV's order; f, cx, cy, B1, B2 from pixels to mm; the
principal point about the image centre with y up); K4, P3, P4 and fisheye or spherical sensors
are refused. Pixel coordinates keep Metashape's origin at the top-left image corner: run the
adjustment with <b>MEASUREMENT_UNITS = px</b>. The camera transforms, through the chunk
transform, give the centres and omega-phi-kappa attitudes; a chunk in a CRS is converted from its
Earth-centred frame to the CRS (run the adjustment in the geodetic frame; the photos layer carries
the CRS), a chunk without one is a local engineering frame (run it with FRAME = local).</p>
<p>Camera reference positions (GNSS) become the photos' gnss_X/Y/Z with sigma_gnss_xy/z (their
accuracies, or the chunk's camera accuracy) and gnss_active (the reference's check box): GNSS
observations of the centres in the adjustment (lever arms from the cameras table, 0 here).</p>
<p>Weights: markers at the chunk's marker projection accuracy, tie points at its tie point
accuracy (pixels), control at each marker's reference accuracy (or the chunk's marker accuracy).
Unchecked marker references become check points. Left out, and counted in the log: disabled or
unaligned cameras, unpinned marker positions (projected by Metashape, not measured), tie points
filtered from the cloud or seen in one camera only. Tie point ids are <code>t</code> and
Metashape's track number.</p>"""


class ImportMetashapeAlgorithm(ExchangeAlgorithm):
    HELP_SECTION = "Projects of image-matching tools"

    def name(self):
        return "importmetashape"

    def displayName(self):  # noqa: N802
        return self.tr("Import Metashape project")

    def shortDescription(self):  # noqa: N802
        return self.tr("Reads a Metashape / PhotoScan chunk into cameras, photos, measurements and control.")

    def shortHelpString(self):  # noqa: N802
        return self.help_html(HELP)

    def initAlgorithm(self, config=None):  # noqa: N802
        self.addParameter(QgsProcessingParameterFile(
            "INPUT", self.tr("Metashape project (.psz, .psx or an unpacked doc.xml)"),
            fileFilter="Metashape projects (*.psz *.psx *.xml *.PSZ *.PSX *.XML)"))
        self.addParameter(QgsProcessingParameterString("CHUNK", self.tr("Chunk (label or number; empty: the active one)"),
                                                       optional=True))
        self.addParameter(QgsProcessingParameterEnum("CALIBRATION", self.tr("Sensor calibration"),
                                                     options=list(CALIBRATIONS), defaultValue=0))
        add_block_table_outputs(self, control="Ground control and check points")

    def process(self, parameters, context, feedback):
        path = self.parameterAsFile(parameters, "INPUT", context)
        chunk = (self.parameterAsString(parameters, "CHUNK", context) or "").strip() or None
        calibration = CALIBRATIONS[self.parameterAsEnum(parameters, "CALIBRATION", context)]
        feedback.pushInfo(self.tr("Reading {}").format(path))
        project = engine_errors(lambda: read_metashape(path, chunk, calibration))
        feedback.setProgress(50)
        t = project.tables
        crs = QgsCoordinateReferenceSystem.fromWkt(project.crs) if project.crs else QgsCoordinateReferenceSystem()
        frame = "geodetic" if project.crs else "local"
        feedback.pushInfo(self.tr("Chunk {!r}: {} photos, {} image measurements, {} control and check points; "
                                  "frame {} ({}); calibration {}").format(
            project.chunk, t["photos"].n, t["measurements"].n, t["control"].n, frame,
            crs.authid() or crs.description() or "no CRS",
            ", ".join(f"{k}: {v}" for k, v in project.calibration.items())))
        for note in project.notes:
            warn(feedback, note)
        results = {}
        write_block_tables(self, results, t, crs, feedback)
        results.update({"N_PHOTOS": t["photos"].n, "N_MEASUREMENTS": t["measurements"].n,
                        "N_CONTROL": t["control"].n, "CRS": crs_text(crs),
                        "FRAME": frame, "NOTES": "; ".join(project.notes)})
        return results
