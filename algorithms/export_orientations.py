"""seqadjust:exportorientations - adjusted photos and cameras for other tools."""
import numpy as np
from qgis.core import (QgsProcessing, QgsProcessingException, QgsProcessingParameterEnum,
                       QgsProcessingParameterFeatureSource, QgsProcessingParameterFileDestination)

from ..engine.files.exports import colmap_text, grid_angles, metashape_cameras_xml, metashape_reference_csv, opk_csv
from ..engine.geometry.frames import GeodeticFrame, LocalFrame
from .base import ExchangeAlgorithm, engine_errors
from .block_tables import CAMERA_SPEC

FORMATS = ["omega-phi-kappa CSV", "Metashape reference CSV", "Metashape cameras XML", "COLMAP text model"]
ANGLES = ["map grid (grid north)", "local level frame (true north)"]
CAMERA_KEYS = [k for k, _ in CAMERA_SPEC]
RENAMED = {"focal": "focal_mm", "x0": "x0_mm", "y0": "y0_mm"}

HELP = """<p>Writes adjusted photos (the photos output of <i>Bundle block adjustment</i> or <i>Update
adjustment</i>: photo_id, camera_id, X, Y, Z, omega, phi, kappa and their sigmas) and their
cameras for other tools. FORMAT:</p>
<ul><li><b>omega-phi-kappa CSV</b>: photo_id, X, Y, Z, omega, phi, kappa (degrees) and the sigmas, as
photogrammetric workstations read them; ANGLES in the map grid (grid north: the level frame turned
by the meridian convergence; the default) or in the local level frame (true north, the engine's).</li>
<li><b>Metashape reference CSV</b>: label, X, Y, Z, omega, phi, kappa (map grid) and the centres'
accuracies, for Metashape's Import Reference (rotation angles: omega, phi, kappa).</li>
<li><b>Metashape cameras XML</b>: sensors with their adjusted calibration and the cameras' transforms
(Agisoft XML; Import Cameras), Earth-centred for a CRS.</li>
<li><b>COLMAP text model</b>: OUTPUT is images.txt, with OUTPUT_CAMERAS_TXT and OUTPUT_POINTS_TXT beside
it: the known poses COLMAP's point_triangulator starts from, in the local level frame at the block
centre (stated in images.txt).</li></ul>
<p>CAMERAS: the cameras table of the adjustment; ADJUSTED_CAMERAS (optional): its cameras output
(one row per parameter) when it calibrated, whose values replace the table's. Metashape and COLMAP
model lenses forward: a camera with the brown correction model, Ebner's or Grün's parameters is
refused by name rather than approximated. Nothing is written unless every output can be.</p>"""


class ExportOrientationsAlgorithm(ExchangeAlgorithm):
    HELP_SECTION = "Adjusted results back to the tools"

    def name(self):
        return "exportorientations"

    def displayName(self):  # noqa: N802
        return self.tr("Export orientations")

    def shortDescription(self):  # noqa: N802
        return self.tr("Writes adjusted photos and cameras as omega-phi-kappa CSV, for Metashape or COLMAP.")

    def shortHelpString(self):  # noqa: N802
        return self.help_html(HELP)

    def initAlgorithm(self, config=None):  # noqa: N802
        self.addParameter(QgsProcessingParameterFeatureSource("PHOTOS", self.tr("Adjusted photos"),
                                                              [QgsProcessing.TypeVector]))
        self.addParameter(QgsProcessingParameterFeatureSource("CAMERAS", self.tr("Cameras"), [QgsProcessing.TypeVector]))
        self.addParameter(QgsProcessingParameterFeatureSource(
            "ADJUSTED_CAMERAS", self.tr("Adjusted cameras (the adjustment's cameras output)"),
            [QgsProcessing.TypeVector], optional=True))
        self.addParameter(QgsProcessingParameterEnum("FORMAT", self.tr("Format"), options=FORMATS, defaultValue=0))
        self.addParameter(QgsProcessingParameterEnum("ANGLES", self.tr("Angles of the CSV formats"), options=ANGLES,
                                                     defaultValue=0))
        self.addParameter(QgsProcessingParameterFileDestination("OUTPUT", self.tr("Output (CSV, XML, or COLMAP's images.txt)"),
                                                                fileFilter="CSV (*.csv);;XML (*.xml);;Text (*.txt)"))
        for name, desc in (("OUTPUT_CAMERAS_TXT", "COLMAP cameras.txt"), ("OUTPUT_POINTS_TXT", "COLMAP points3D.txt")):
            self.addParameter(QgsProcessingParameterFileDestination(name, self.tr(desc), fileFilter="Text (*.txt)",
                                                                    optional=True, createByDefault=False))

    def process(self, parameters, context, feedback):
        fmt = self.parameterAsEnum(parameters, "FORMAT", context)
        photos = self.read_table(parameters, context, feedback, "PHOTOS",
                                 ["photo_id", "camera_id", "X", "Y", "Z", "omega", "phi", "kappa",
                                  "sX", "sY", "sZ", "s_omega", "s_phi", "s_kappa"], geometry_xyz=True)
        crs = self.source_crs(parameters, context, "PHOTOS")
        ids = engine_errors(lambda: photos.ids("photo_id"))
        xyz = engine_errors(lambda: np.stack([photos.numbers(k) for k in "XYZ"], -1))
        angles = engine_errors(lambda: np.stack([photos.numbers(k) for k in ("omega", "phi", "kappa")], -1))
        sd = None
        if all(photos.has(k) for k in ("sX", "sY", "sZ", "s_omega", "s_phi", "s_kappa")):
            sd = engine_errors(lambda: np.stack([photos.numbers(k, default=np.nan) for k in
                                                 ("sX", "sY", "sZ", "s_omega", "s_phi", "s_kappa")], -1))
        geodetic = crs.isValid()        # the photos of a local adjustment carry no CRS
        frame = GeodeticFrame(crs.toWkt(), xyz.mean(axis=0)) if geodetic else LocalFrame()
        crs_name = crs.authid() or crs.description() if crs.isValid() else ""
        out = self.outputs.file("OUTPUT")
        if fmt in (0, 1):
            grid = self.parameterAsEnum(parameters, "ANGLES", context) == 0 or fmt == 1
            a = engine_errors(lambda: grid_angles(frame, xyz, angles)) if grid else angles
            text = opk_csv(ids, xyz, a, sd, crs_name, grid) if fmt == 0 else metashape_reference_csv(ids, xyz, a, sd, crs_name)
            with open(out, "w", encoding="utf-8") as fh:
                fh.write(text)
            return {"OUTPUT": out}
        cams = self._cameras(parameters, context, feedback)
        photo_cams = engine_errors(lambda: photos.ids("camera_id"))
        if fmt == 2:
            data = engine_errors(lambda: metashape_cameras_xml(cams, ids, photo_cams, frame, xyz, angles,
                                                               crs.toWkt() if geodetic else None))
            with open(out, "wb") as fh:
                fh.write(data)
            return {"OUTPUT": out}
        cam_out, pts_out = self.outputs.file("OUTPUT_CAMERAS_TXT"), self.outputs.file("OUTPUT_POINTS_TXT")
        if not cam_out or not pts_out:
            raise QgsProcessingException(self.tr("The COLMAP text model needs OUTPUT_CAMERAS_TXT and OUTPUT_POINTS_TXT "
                                                 "beside OUTPUT (images.txt): nothing was written"))
        note = ""
        if geodetic:
            lon, lat, h = frame.origin_lonlat()
            note = (f"SeqAdjust: world frame = east, north, up (m) at longitude {lon!r}, latitude {lat!r}, "
                    f"height {h!r} on the ellipsoid of {crs_name}")
        texts = engine_errors(lambda: colmap_text(cams, ids, photo_cams, frame, xyz, angles, note))
        for path, text in zip((cam_out, out, pts_out), texts):
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(text)
        return {"OUTPUT": out, "OUTPUT_CAMERAS_TXT": cam_out, "OUTPUT_POINTS_TXT": pts_out}

    def _cameras(self, parameters, context, feedback):
        """The CAMERAS table's columns, the adjusted values of ADJUSTED_CAMERAS in place."""
        table = self.read_table(parameters, context, feedback, "CAMERAS", CAMERA_KEYS)
        cams = {"camera_id": engine_errors(lambda: table.ids("camera_id"))}
        for k, kind in CAMERA_SPEC[1:]:
            if table.has(k):
                cams[k] = table.columns[k] if kind == "str" else engine_errors(
                    lambda k=k: table.numbers(k, default=np.nan))
        adjusted = self.read_table(parameters, context, feedback, "ADJUSTED_CAMERAS",
                                   ["camera_id", "parameter", "value"])
        if adjusted is not None and adjusted.n:
            cid, par = adjusted.ids("camera_id"), adjusted.ids("parameter")
            value = engine_errors(lambda: adjusted.numbers("value", default=np.nan))
            row = {c: i for i, c in enumerate(cams["camera_id"])}
            for c, p, v in zip(cid, par, value):
                key = RENAMED.get(p, p)
                if c in row and np.isfinite(v) and key in dict(CAMERA_SPEC):
                    cams.setdefault(key, np.zeros(len(row)))
                    cams[key] = np.array(cams[key], dtype=float)
                    cams[key][row[c]] = v
        return cams
