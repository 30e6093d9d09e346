"""seqadjust:blockadjustment - bundle block adjustment of photos, points and ground control."""
import time

import numpy as np
from qgis.core import (QgsCoordinateReferenceSystem, QgsProcessingException,
                       QgsProcessingOutputNumber, QgsProcessingParameterCrs,
                       QgsProcessingParameterEnum, QgsProcessingParameterFeatureSink,
                       QgsProcessingParameterFeatureSource, QgsProcessingParameterFileDestination,
                       QgsProcessingParameterNumber)

from ..engine.build import build_problem
from ..engine.output import (automatic_ellipse_scale, control_rows, ellipse_rings, geodetic_rows,
                             photo_rows, point_rows, residual_rows)
from ..engine.report import block_report
from ..engine.solver import SolverOptions, adjust
from .base import (VARIANCE_FACTORS, EngineFeedback, SeqAdjustAlgorithm, StylePostProcessor,
                   engine_errors, make_fields, points_z, polygons_from_rings, write_rows)
from .compat import (FLAG_ADVANCED, NUMBER_DOUBLE, NUMBER_INTEGER, SOURCE_POINT, SOURCE_POLYGON,
                     SOURCE_VECTOR, WKB_NOGEOMETRY,
                     WKB_POINTZ, WKB_POLYGON)

FRAMES = ["geodetic", "local"]
UNITS = ["mm", "px"]

CAMERA_FIELDS = [("camera_id", "Camera id field"), ("focal_mm", "Focal length (mm) field"),
                 ("x0_mm", "Principal point x0 (mm) field"), ("y0_mm", "Principal point y0 (mm) field"),
                 ("width_px", "Image width (px) field"), ("height_px", "Image height (px) field"),
                 ("pixel_size_mm", "Pixel size (mm) field")]
PHOTO_FIELDS = [("photo_id", "Photo id field"), ("camera_id", "Camera id field"),
                ("X", "Projection centre X field"), ("Y", "Projection centre Y field"),
                ("Z", "Projection centre Z field"), ("omega", "Omega (deg) field"),
                ("phi", "Phi (deg) field"), ("kappa", "Kappa (deg) field")]
MEASUREMENT_FIELDS = [("photo_id", "Photo id field"), ("point_id", "Point id field"),
                      ("x", "Image x field"), ("y", "Image y field"), ("sigma", "Sigma field"),
                      ("active", "Active field")]
CONTROL_FIELDS = [("point_id", "Point id field"), ("kind", "Kind field"), ("X", "X field"),
                  ("Y", "Y field"), ("Z", "Z field"), ("sigma_xy", "Sigma XY (m) field"),
                  ("sigma_z", "Sigma Z (m) field"), ("active", "Active field")]
GEODETIC_FIELDS = [("obs_id", "Observation id field"), ("kind", "Kind field"), ("station", "Station field"),
                   ("target", "Target field"), ("backsight", "Backsight field"), ("value", "Value field"),
                   ("sigma", "Sigma field"), ("unit", "Unit field"), ("sigma_ppm", "Sigma ppm field"),
                   ("set_id", "Direction set field"), ("instrument_height", "Instrument height field"),
                   ("target_height", "Target height field"), ("active", "Active field")]

POINT_SPEC = [("point_id", "str"), ("kind", "str"), ("X", "float"), ("Y", "float"), ("Z", "float"),
              ("sx", "float"), ("sy", "float"), ("sz", "float"), ("ellipse_a", "float"),
              ("ellipse_b", "float"), ("ellipse_azimuth", "float"), ("n_rays", "int"),
              ("dX", "float"), ("dY", "float"), ("dZ", "float")]
ELLIPSE_SPEC = [("point_id", "str"), ("kind", "str"), ("confidence", "float"), ("scale", "float"),
                ("a", "float"), ("b", "float"), ("azimuth", "float")]
PHOTO_SPEC = [("photo_id", "str"), ("camera_id", "str"), ("X", "float"), ("Y", "float"),
              ("Z", "float"), ("omega", "float"), ("phi", "float"), ("kappa", "float"),
              ("sX", "float"), ("sY", "float"), ("sZ", "float"), ("s_omega", "float"),
              ("s_phi", "float"), ("s_kappa", "float"), ("n_points", "int")]
RESIDUAL_SPEC = [("key", "str"), ("type", "str"), ("photo_id", "str"), ("point_id", "str"),
                 ("vx", "float"), ("vy", "float"), ("vE", "float"), ("vN", "float"),
                 ("vU", "float"), ("obs_id", "str"), ("kind", "str"), ("station", "str"),
                 ("target", "str"), ("residual", "float"), ("unit", "str"), ("active", "bool")]

HELP = """<p>Simultaneous least-squares adjustment of an aerial or close-range photogrammetric block:
image measurements, cameras, approximate photo orientations and ground control in, adjusted
points with error ellipses, adjusted photos with their precision, residuals and a report out.</p>
<h3>Inputs</h3>
<ul><li><b>Cameras</b>: camera_id, focal_mm, x0_mm, y0_mm (principal point about the image centre,
x right, y up); for measurements in pixels also width_px, height_px, pixel_size_mm.</li>
<li><b>Photos</b> (table or PointZ layer): photo_id, camera_id, X, Y, Z (approximate projection
centre; taken from the point geometry when the fields are absent), omega, phi, kappa in degrees
(approximate).</li>
<li><b>Image measurements</b>: photo_id, point_id, x, y (mm about the principal point frame, or
pixels with the origin at the top-left image corner and rows down), sigma (in the same units;
empty: Image sigma), active (optional, default true).</li>
<li><b>Ground control</b> (table or PointZ layer): point_id, kind (full, horizontal, vertical,
check), X, Y, Z, sigma_xy, sigma_z (m; 0 means fixed). Check points never enter the adjustment;
their adjusted coordinates are compared with the given ones (dX, dY, dZ = adjusted - given).</li>
<li><b>Geodetic observations</b> (optional): obs_id, kind (slope_distance, horizontal_distance,
zenith, azimuth, direction, angle, height_difference), station, target, backsight (angles), value,
sigma (unit of the value), unit (m; deg, gon, rad, dms = d.mmss), sigma_ppm (distances), set_id
(directions: one orientation unknown per set), instrument_height, target_height, active. They enter
the same simultaneous adjustment; every observation refers to its station's own ellipsoid normal.
Points with geodetic observations but no image ray are survey points.</li></ul>
<p>Field names are the defaults of the advanced field parameters: map your own columns there.
Tie point approximations are computed by forward intersection.</p>
<h3>Frame</h3>
<p><b>geodetic</b> (default): coordinates in the CRS (projected or geographic) with ellipsoidal
heights; the adjustment is computed rigorously in an Earth-centred / local level Cartesian frame,
so earth curvature and projection scale are not errors of the block. <b>local</b>: the coordinates
are an engineering Cartesian system (close range, a site grid; as DBAT and PhotoModeler).</p>
<h3>Conventions</h3>
<p>M = R_kappa R_phi R_omega (object to image; omega about X, phi about Y, kappa about Z; Wolf and
Dewitt), angles relative to the local level frame (east, north, up) at the projection centre;
x = x0 - c (M dX)_1/(M dX)_3, y = y0 - c (M dX)_2/(M dX)_3 with dX = point - projection centre.
Residuals v = adjusted - observed: vx, vy (mm) for image measurements, vE, vN, vU (m, along east,
north, up at the point) for control. Point sigmas along grid east, north, up (m); ellipse axes are
1-sigma semi-axes, azimuth in degrees clockwise from grid north; the ellipse polygons are drawn at
the Confidence level and enlarged Ellipse scale times (0 = automatic).</p>"""


class BlockAdjustmentAlgorithm(SeqAdjustAlgorithm):
    def name(self):
        return "blockadjustment"

    def displayName(self):  # noqa: N802
        return self.tr("Bundle block adjustment")

    def group(self):
        return self.tr("Photogrammetry")

    def groupId(self):  # noqa: N802
        return "photogrammetry"

    def shortDescription(self):  # noqa: N802
        return self.tr("Adjusts photos, points and ground control simultaneously; outputs points "
                       "with error ellipses, photos, residuals and a report.")

    def shortHelpString(self):  # noqa: N802
        return self.tr(HELP)

    def initAlgorithm(self, config=None):  # noqa: N802
        for name, desc, types, optional in (
                ("CAMERAS", "Cameras", [SOURCE_VECTOR], False),
                ("PHOTOS", "Photos (approximate orientations)", [SOURCE_VECTOR], False),
                ("MEASUREMENTS", "Image measurements", [SOURCE_VECTOR], False),
                ("CONTROL", "Ground control and check points", [SOURCE_VECTOR], True),
                ("GEODETIC", "Geodetic observations", [SOURCE_VECTOR], True),
                ("COVARIANCE", "Covariances of correlated geodetic observations", [SOURCE_VECTOR], True)):
            self.addParameter(QgsProcessingParameterFeatureSource(name, self.tr(desc), types,
                                                                  optional=optional))
        self.addParameter(QgsProcessingParameterCrs(
            "CRS", self.tr("CRS of the coordinates (empty: that of the photos layer)"), optional=True))
        self.addParameter(QgsProcessingParameterEnum("FRAME", self.tr("Computation frame"),
                                                     options=FRAMES, defaultValue=0))
        self.addParameter(QgsProcessingParameterEnum("MEASUREMENT_UNITS", self.tr("Measurement units"),
                                                     options=UNITS, defaultValue=0))
        self.addParameter(QgsProcessingParameterNumber(
            "IMAGE_SIGMA", self.tr("Image sigma where a measurement has none (mm)"), NUMBER_DOUBLE,
            defaultValue=0.005, minValue=1e-9))
        self.add_precision_parameters()
        for name, desc, default in (("DEFAULT_SIGMA_XY", "Control sigma XY where none is given (m, 0 = fixed)", 0.0),
                                    ("DEFAULT_SIGMA_Z", "Control sigma Z where none is given (m, 0 = fixed)", 0.0)):
            p = QgsProcessingParameterNumber(name, self.tr(desc), NUMBER_DOUBLE, defaultValue=default,
                                             minValue=0.0)
            p.setFlags(p.flags() | FLAG_ADVANCED)
            self.addParameter(p)
        p = QgsProcessingParameterNumber("MAX_ITERATIONS", self.tr("Maximum iterations"),
                                         NUMBER_INTEGER, defaultValue=20, minValue=1, maxValue=200)
        p.setFlags(p.flags() | FLAG_ADVANCED)
        self.addParameter(p)
        self.add_fields("CAMERAS", CAMERA_FIELDS)
        self.add_fields("PHOTOS", PHOTO_FIELDS)
        self.add_fields("MEASUREMENTS", MEASUREMENT_FIELDS)
        self.add_fields("CONTROL", CONTROL_FIELDS)
        self.add_fields("GEODETIC", GEODETIC_FIELDS)
        self.addParameter(QgsProcessingParameterFeatureSink(
            "OUTPUT_POINTS", self.tr("Adjusted points"), SOURCE_POINT))
        self.addParameter(QgsProcessingParameterFeatureSink(
            "OUTPUT_ELLIPSES", self.tr("Error ellipses"), SOURCE_POLYGON))
        self.addParameter(QgsProcessingParameterFeatureSink(
            "OUTPUT_PHOTOS", self.tr("Adjusted photos"), SOURCE_POINT))
        self.addParameter(QgsProcessingParameterFeatureSink(
            "OUTPUT_RESIDUALS", self.tr("Residuals"), SOURCE_VECTOR))
        self.addParameter(QgsProcessingParameterFileDestination(
            "OUTPUT_REPORT", self.tr("Report"), fileFilter="HTML files (*.html)", optional=True))
        for name, desc in (("SIGMA0", "A-posteriori sigma0"), ("DOF", "Degrees of freedom"),
                           ("ITERATIONS", "Iterations"), ("ELLIPSE_SCALE_USED", "Ellipse enlargement used")):
            self.addOutput(QgsProcessingOutputNumber(name, self.tr(desc)))

    def processAlgorithm(self, parameters, context, feedback):  # noqa: N802
        t0 = time.perf_counter()
        frame = FRAMES[self.parameterAsEnum(parameters, "FRAME", context)]
        units = UNITS[self.parameterAsEnum(parameters, "MEASUREMENT_UNITS", context)]
        crs = self.parameterAsCrs(parameters, "CRS", context)
        if not crs.isValid():
            crs = self.source_crs(parameters, context, "PHOTOS")
        if frame == "geodetic" and not crs.isValid():
            raise QgsProcessingException(self.tr(
                "The geodetic frame needs the CRS of the coordinates: set CRS, or give the photos "
                "layer a CRS, or choose the local frame for engineering coordinates."))
        feedback.pushInfo(self.tr("Reading tables"))
        tables = {
            "cameras": self.read_table(parameters, context, feedback, "CAMERAS", [k for k, _ in CAMERA_FIELDS]),
            "photos": self.read_table(parameters, context, feedback, "PHOTOS", [k for k, _ in PHOTO_FIELDS],
                                      geometry_xyz=True),
            "measurements": self.read_table(parameters, context, feedback, "MEASUREMENTS",
                                            [k for k, _ in MEASUREMENT_FIELDS]),
            "control": self.read_table(parameters, context, feedback, "CONTROL", [k for k, _ in CONTROL_FIELDS],
                                       geometry_xyz=True),
            "geodetic": self.read_table(parameters, context, feedback, "GEODETIC",
                                        [k for k, _ in GEODETIC_FIELDS]),
            "covariance": self.read_table(parameters, context, feedback, "COVARIANCE",
                                          ["obs_id_a", "obs_id_b", "value"]),
        }
        for key in ("cameras", "photos", "measurements"):
            if tables[key] is None:
                raise QgsProcessingException(self.tr("Input {} is missing").format(key.upper()))
        t_read = time.perf_counter()
        crs_text = _crs_for_engine(crs) if frame == "geodetic" else None
        problem = engine_errors(lambda: build_problem(
            tables["cameras"], tables["photos"], tables["measurements"], tables["control"],
            frame=frame, crs=crs_text, units=units,
            image_sigma=self.parameterAsDouble(parameters, "IMAGE_SIGMA", context),
            default_sigma_xy=self.parameterAsDouble(parameters, "DEFAULT_SIGMA_XY", context),
            default_sigma_z=self.parameterAsDouble(parameters, "DEFAULT_SIGMA_Z", context),
            geodetic=tables["geodetic"], covariance=tables["covariance"]))
        for w in problem.warnings:
            feedback.reportError(w, fatalError=False)
        feedback.pushInfo(self.tr("{} photos, {} points, {} image measurements").format(
            len(problem.photos.ids), len(problem.points.ids), len(problem.rays.photo)))
        options = SolverOptions(
            max_iterations=self.parameterAsInt(parameters, "MAX_ITERATIONS", context),
            variance_factor=VARIANCE_FACTORS[self.parameterAsEnum(parameters, "VARIANCE_FACTOR", context)])
        fb = EngineFeedback(feedback, 5, 80)
        result = engine_errors(lambda: adjust(problem, options, fb.progress, fb.is_cancelled))
        t_adj = time.perf_counter()

        points = point_rows(problem, result)
        photos = photo_rows(problem, result)
        residuals = residual_rows(problem, result)
        controls = control_rows(problem, result)
        confidence = self.parameterAsDouble(parameters, "CONFIDENCE", context)
        scale = self.parameterAsDouble(parameters, "ELLIPSE_SCALE", context)
        if scale <= 0:
            scale = automatic_ellipse_scale(result.state.points, points)
        rings = ellipse_rings(problem.frame, result.state.points, points, confidence, scale)
        if feedback.isCanceled():
            raise QgsProcessingException(self.tr("Cancelled"))

        feedback.pushInfo(self.tr("Writing outputs"))
        results = {}
        sink, results["OUTPUT_POINTS"] = self.parameterAsSink(
            parameters, "OUTPUT_POINTS", context, make_fields(POINT_SPEC), WKB_POINTZ, crs)
        write_rows(sink, make_fields(POINT_SPEC), [
            points.ids, points.kind, *points.xyz.T, *points.sigma.T, *points.ellipse.T,
            points.n_rays, *points.check_diff.T], points_z(points.xyz), feedback, "points")
        feedback.setProgress(85)
        sink, results["OUTPUT_ELLIPSES"] = self.parameterAsSink(
            parameters, "OUTPUT_ELLIPSES", context, make_fields(ELLIPSE_SPEC), WKB_POLYGON, crs)
        m = len(points.ids)
        write_rows(sink, make_fields(ELLIPSE_SPEC), [
            points.ids, points.kind, np.full(m, confidence), np.full(m, scale), *points.ellipse.T],
            polygons_from_rings(rings), feedback, "ellipses")
        feedback.setProgress(90)
        sink, results["OUTPUT_PHOTOS"] = self.parameterAsSink(
            parameters, "OUTPUT_PHOTOS", context, make_fields(PHOTO_SPEC), WKB_POINTZ, crs)
        write_rows(sink, make_fields(PHOTO_SPEC), [
            photos.ids, photos.camera, *photos.xyz.T, *photos.angles.T, *photos.sigma.T,
            photos.n_points], points_z(photos.xyz), feedback, "photos")
        sink, results["OUTPUT_RESIDUALS"] = self.parameterAsSink(
            parameters, "OUTPUT_RESIDUALS", context, make_fields(RESIDUAL_SPEC), WKB_NOGEOMETRY,
            QgsCoordinateReferenceSystem())
        geo = geodetic_rows(problem, result)
        k, g, q = len(residuals.key), len(controls.ids), len(geo["obs_id"])
        nan = np.full(k + g + q, np.nan)
        none = np.full(k + g + q, None, dtype=object)

        def col(image=None, control=None, geodetic=None, fill=nan):
            out = fill.copy()
            for sl, v in ((slice(0, k), image), (slice(k, k + g), control), (slice(k + g, None), geodetic)):
                if v is not None:
                    out[sl] = v
            return out
        write_rows(sink, make_fields(RESIDUAL_SPEC), [
            col(residuals.key, np.char.add("GCP:", controls.ids.astype(str)), geo["obs_id"], none),
            col(np.full(k, "image"), np.char.add("control ", controls.kind.astype(str)),
                np.full(q, "geodetic"), none),
            col(residuals.photo_id, None, None, none),
            col(residuals.point_id, controls.ids, None, none),
            col(residuals.v[:, 0]), col(residuals.v[:, 1]),
            col(None, controls.v[:, 0]), col(None, controls.v[:, 1]), col(None, controls.v[:, 2]),
            col(None, None, geo["obs_id"], none), col(None, None, geo["kind"], none),
            col(None, None, geo["station"], none), col(None, None, geo["target"], none),
            col(None, None, geo["residual"]), col(None, None, geo["unit"], none),
            col(residuals.active, controls.active, geo["active"], np.zeros(k + g + q, dtype=bool))],
            None, feedback, "residuals")
        feedback.setProgress(97)
        t_write = time.perf_counter()
        report_path = self.parameterAsFileOutput(parameters, "OUTPUT_REPORT", context)
        if report_path:
            settings = [("Frame", frame), ("CRS", crs.authid() or crs.description() or "none"),
                        ("Measurement units", units), ("Variance factor", options.variance_factor),
                        ("Confidence of ellipse polygons", confidence), ("Ellipse enlargement", scale),
                        ("Maximum iterations", options.max_iterations)]
            html = block_report(problem, result, points, photos, controls, settings, {
                "reading tables (QGIS)": t_read - t0, "adjustment (engine)": t_adj - t_read,
                "writing layers (QGIS)": t_write - t_adj})
            with open(report_path, "w", encoding="utf-8") as fh:
                fh.write(html)
            results["OUTPUT_REPORT"] = report_path
        for key, style in (("OUTPUT_POINTS", "points"), ("OUTPUT_ELLIPSES", "ellipses"),
                           ("OUTPUT_PHOTOS", "photos")):
            StylePostProcessor.attach(context, results[key], style)
        feedback.pushInfo(self.tr("sigma0 = {:.4f}, degrees of freedom = {}, {} iterations").format(
            result.sigma0, result.dof, len(result.iterations)))
        results.update({"SIGMA0": result.sigma0, "DOF": result.dof,
                        "ITERATIONS": len(result.iterations), "ELLIPSE_SCALE_USED": scale})
        return results


def _crs_for_engine(crs):
    """What pyproj gets: the authority id when there is one, else the WKT."""
    auth = crs.authid()
    if auth and ":" in auth and not auth.upper().startswith("USER"):
        return auth
    return crs.toWkt()
