"""seqadjust:blockadjustment - bundle block adjustment of photos, points and ground control."""
import time

import numpy as np
from qgis.core import (QgsProcessingException, QgsProcessingParameterCrs,
                       QgsProcessingParameterEnum, QgsProcessingParameterFeatureSource,
                       QgsProcessingParameterNumber)

from ..engine.geometry.distortion import COEFFICIENTS, GRUEN
from ..engine.problem.calibration import CALIBRATION_PARAMETERS, GNSS_CORRECTIONS
from ..engine.problem.build import MeasurementCheck, build_problem
from ..engine.linearize.geodetic_block import NETWORK_ROUTES
from ..engine.solve.solver import SolverOptions, adjust
from ..engine.sequential.block import SequentialBlock
from .base import VARIANCE_FACTORS, EngineFeedback, SeqAdjustAlgorithm, engine_errors, explained, warn
from .block_outputs import add_block_outputs, default_state, run_label, write_block_outputs, write_covariance, write_state
from .quality_parameters import QUALITY_HELP, add_quality_parameters, quality
from ..layers.compat import FLAG_ADVANCED, NUMBER_DOUBLE, NUMBER_INTEGER, SOURCE_VECTOR
from ..layers.crs import crs_text

FRAMES = ["geodetic", "local"]
UNITS = ["mm", "px"]

CAMERA_FIELDS = [("camera_id", "Camera id field"), ("focal_mm", "Focal length (mm) field"),
                 ("x0_mm", "Principal point x0 (mm) field"), ("y0_mm", "Principal point y0 (mm) field"),
                 ("width_px", "Image width (px) field"), ("height_px", "Image height (px) field"),
                 ("pixel_size_mm", "Pixel size (mm) field"),
                 ("distortion_model", "Lens distortion model field (brown or opencv)"),
                ("ap_model", "Additional parameters field (none, ebner12 or gruen44)"),
                ("ap_base", "Image base of the additional parameters (mm) field")] + [
                     (k, f"Lens distortion {k} field") for k in COEFFICIENTS if k not in GRUEN] + [
                     (f"lever_{c}", f"GNSS lever arm {c} (m, image axes) field") for c in "xyz"] + [
                     (f"boresight_{c}", f"IMU boresight {c} (deg, image axes) field") for c in "xyz"] + [
                     ("calibrate", "Camera parameters to calibrate field")] + [
                     (f"sigma_{k}", f"A-priori sigma of {k} (calibration) field")
                     for k in CALIBRATION_PARAMETERS if k not in GRUEN]
# Grün's 44 parameters and their a-priori sigmas: read from the fields of their names (g1 ..
# g44, sigma_g1 .. sigma_g44), without a field parameter each (88 more would bury the dialog)
CAMERA_NAMED_FIELDS = list(GRUEN) + [f"sigma_{k}" for k in GRUEN]
PHOTO_FIELDS = [("photo_id", "Photo id field"), ("camera_id", "Camera id field"),
                ("X", "Projection centre X field"), ("Y", "Projection centre Y field"),
                ("Z", "Projection centre Z field"), ("omega", "Omega (deg) field"),
                ("phi", "Phi (deg) field"), ("kappa", "Kappa (deg) field"),
                ("strip", "Strip (flight line) field"), ("gnss_X", "GNSS antenna X field"), ("gnss_Y", "GNSS antenna Y field"),
                ("gnss_Z", "GNSS antenna Z (ellipsoidal height) field"),
                ("sigma_gnss_xy", "GNSS sigma horizontal (m) field"), ("sigma_gnss_z", "GNSS sigma up (m) field"),
                ("gnss_active", "GNSS active field"), ("imu_omega", "IMU omega (deg) field"),
                ("imu_phi", "IMU phi (deg) field"), ("imu_kappa", "IMU kappa (deg) field"),
                ("sigma_imu", "IMU sigma (deg) field"), ("imu_active", "IMU active field")]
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
                   ("target_height", "Target height field"), ("active", "Active field"),
                   ("correlated", "Correlated flag field")]

HELP = """<p>Simultaneous least-squares adjustment of an aerial or close-range photogrammetric block:
image measurements, cameras, approximate photo orientations and ground control in, adjusted
points with error ellipses, adjusted photos with their precision, residuals and a report out.</p>
<h3>Inputs</h3>
<ul><li><b>Cameras</b>: camera_id, focal_mm, x0_mm, y0_mm (principal point about the image centre,
x right, y up); for measurements in pixels also width_px, height_px, pixel_size_mm. A calibrated
lens (optional): distortion_model <i>brown</i> (default; the correction model of Australis,
PhotoModeler, DBAT, with their signs: with x&#772; = (1 + as)(x - x0), y&#772; = y - y0 in mm,
r&sup2; = x&#772;&sup2; + y&#772;&sup2;, the measurement corrected to x&#772; + &Delta;x, y&#772; + &Delta;y with
&Delta;x = x&#772;(k1 r&sup2; + k2 r&#8308; + k3 r&#8310;) + p1(r&sup2; + 2x&#772;&sup2;) + 2 p2 x&#772;y&#772; + b1 x&#772; + b2 y&#772;,
&Delta;y = y&#772;(k1 r&sup2; + k2 r&#8308; + k3 r&#8310;) + 2 p1 x&#772;y&#772; + p2(r&sup2; + 2y&#772;&sup2;); k in mm^-2, mm^-4, mm^-6, p in
mm^-1, as DBAT's aspect) or <i>opencv</i> (the forward model of OpenCV, COLMAP, Metashape on
normalized coordinates, y down: k1 k2 k3 p1 p2 unitless, b1 b2 Metashape's affinity and skew in
mm), and k1, k2, k3, p1, p2, b1, b2, as (empty: 0). Film and large-format cameras: ap_model
<i>ebner12</i> with the image base ap_base (mm) adds Ebner's 12 additional parameters e1..e12
(the orthogonal set of a 3 x 3 point grid; with X2 = x&#772;&sup2; - 2b&sup2;/3, Y2 = y&#772;&sup2; - 2b&sup2;/3:
&Delta;x += e1 x&#772; + e2 y&#772; - 2 e3 X2 + e4 x&#772;y&#772; + e5 Y2 + e7 x&#772; Y2 + e9 y&#772; X2 + e11 X2 Y2,
&Delta;y += -e1 y&#772; + e2 x&#772; + e3 x&#772;y&#772; - 2 e4 Y2 + e6 X2 + e8 y&#772; X2 + e10 x&#772; Y2 + e12 X2 Y2).
ap_model <i>gruen44</i> with ap_base adds Grün's 44 parameters g1..g44 (the same construction on
a 5 x 5 grid: the products of the polynomials orthogonal on five points from -b to b, up to the
fourth degree in x and in y, less the six the exterior orientation absorbs; each g in mm; the
formulas are in the README), read from fields g1 .. g44 (and sigma_g1 .. sigma_g44).<br>
<b>Self-calibration</b>: calibrate lists the parameters of the camera to estimate with the block
(focal x0 y0 k1 k2 k3 p1 p2 b1 b2 as e1 .. e12 g1 .. g44, space separated; pp = x0 y0, radial = k1 k2 k3,
tangential = p1 p2, affinity = b1 b2, ebner = e1 .. e12, gruen = g1 .. g44, all = focal x0 y0 k1 k2 k3 p1 p2 b1 b2;
Grün's set holds k1, p1, p2 and the affinity itself: not with them);
sigma_focal, sigma_x0, ... give
a-priori standard deviations (weighted calibration; empty or 0: free). The given values are the
start (and the priors' values). Output Cameras lists every parameter with its standard deviation,
a t-test (lens coefficients against 0, focal length and principal point against the given
value) and its largest correlation; the report adds the correlation matrix.</li>
<li><b>Photos</b> (table or PointZ layer): photo_id, camera_id, X, Y, Z (approximate projection
centre; taken from the point geometry when the fields are absent), omega, phi, kappa in degrees
(approximate). GNSS and IMU per photo (optional; empty cells: none for that photo): gnss_X,
gnss_Y, gnss_Z (antenna in the CRS, ellipsoidal height) with sigma_gnss_xy, sigma_gnss_z (m);
imu_omega, imu_phi, imu_kappa (deg) with sigma_imu (deg); gnss_active, imu_active. The camera's
lever arm (CAMERAS lever_x, lever_y, lever_z, m) is the vector from the projection centre to the
antenna in the image axes (x, y along the image, z towards the projection side): antenna = X0 +
M' e. With GNSS on the photos the datum may come from them (four corner control points, or none).
Their keys are GNSS:photo_id and IMU:photo_id. <b>GNSS corrections</b>: <i>shift</i> estimates a
shift (east, north, up) of the antenna positions per strip (PHOTOS strip), <i>shift_drift</i> also
a drift per km along the strip (from its middle, towards its last photo), the classic
GNSS-supported aerotriangulation. The CAMERAS calibrate words <i>lever</i> and <i>boresight</i>
estimate the lever arm (with GNSS) and the boresight misalignment of the IMU (boresight_x/y/z,
degrees, the small rotations from the IMU to the camera about the image axes: M_camera =
(I + [b]x) M_imu). A strip shift and the lever arm are one offset per flight direction: estimate
one of them.</li>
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
<p><b>Adjustment state</b> (optional output, .seqstate): everything needed to continue with
<i>Update adjustment sequentially</i> or the SeqAdjust observations panel (switching observations
off and on, adding new ones) without adjusting again.</p>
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
the Confidence level and enlarged Ellipse scale times (0 = automatic: the median ellipse drawn at
most half as long as the median distance between neighbouring points, rounded down to 1, 2 or 5
x 10^n, so that neighbouring ellipses rarely touch). The residual layer draws image residuals
enlarged on the ground from the adjusted point (automatically: the median one at most 0.3 of that
distance), control residual vectors and geodetic observations from station to target (a CSV
output keeps the attributes only). The layers' names say the confidence and the enlargements.</p>"""


class BlockAdjustmentAlgorithm(SeqAdjustAlgorithm):
    HELP_SECTION = "Bundle block adjustment"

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
        return self.help_html(HELP + QUALITY_HELP)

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
        self.addParameter(QgsProcessingParameterEnum(
            "GNSS_CORRECTIONS", self.tr("GNSS corrections per strip (with GNSS on the photos)"),
            options=GNSS_CORRECTIONS, defaultValue=0))
        p = QgsProcessingParameterNumber("MAX_ITERATIONS", self.tr("Maximum iterations"),
                                         NUMBER_INTEGER, defaultValue=20, minValue=1, maxValue=200)
        p.setFlags(p.flags() | FLAG_ADVANCED)
        self.addParameter(p)
        p = explained(QgsProcessingParameterEnum(
            "NETWORK_ROUTE", self.tr("Geodetic networks inside the block: elimination"),
            options=list(NETWORK_ROUTES), defaultValue=0, optional=True),   # optional: models saved before it stay valid
            self.tr("automatic: per network the cheaper by estimate, large networks numbered into "
                    "the photos' band; dense: as one block, like a tie point; border: numbered apart "
                    "after the photos; band: numbered into the photos' band beside the photos that see "
                    "them (the few points that do not fit after it). The same solution either way; "
                    "the report says which"))
        p.setFlags(p.flags() | FLAG_ADVANCED)
        self.addParameter(p)
        self.add_fields("CAMERAS", CAMERA_FIELDS)
        self.add_fields("PHOTOS", PHOTO_FIELDS)
        self.add_fields("MEASUREMENTS", MEASUREMENT_FIELDS)
        self.add_fields("CONTROL", CONTROL_FIELDS)
        self.add_fields("GEODETIC", GEODETIC_FIELDS)
        add_quality_parameters(self)
        add_block_outputs(self)

    def _block_name(self, parameters, context):
        """The block's name in the layers' names: that of the photos layer."""
        source = self.parameterAsSource(parameters, "PHOTOS", context)
        return source.sourceName() if source is not None else ""

    def default_outputs(self, plan):
        default_state(plan)

    def process(self, parameters, context, feedback):
        t0 = time.perf_counter()
        frame = FRAMES[self.parameterAsEnum(parameters, "FRAME", context)]
        units = UNITS[self.parameterAsEnum(parameters, "MEASUREMENT_UNITS", context)]
        crs = self.crs_parameter(parameters, context, "CRS", "PHOTOS")
        if frame == "geodetic" and not crs.isValid():
            raise QgsProcessingException(self.tr(
                "The geodetic frame needs the CRS of the coordinates: set CRS, or give the photos "
                "layer a CRS, or choose the local frame for engineering coordinates."))
        feedback.pushInfo(self.tr("Reading tables"))
        tables = {
            "cameras": self.read_table(parameters, context, feedback, "CAMERAS",
                                      [k for k, _ in CAMERA_FIELDS] + CAMERA_NAMED_FIELDS),
            "photos": self.read_table(parameters, context, feedback, "PHOTOS", [k for k, _ in PHOTO_FIELDS],
                                      geometry_xyz=True)}
        photo_ids = engine_errors(lambda: tables["photos"].ids("photo_id")) if tables["photos"] else []
        checked = MeasurementCheck(photo_ids)
        tables.update({
            # each slice of measurements is checked as it is read: a bad row of a large table is
            # refused at once, not after reading (and holding) all of it
            "measurements": self.read_table(parameters, context, feedback, "MEASUREMENTS",
                                            [k for k, _ in MEASUREMENT_FIELDS],
                                            check=checked),
            "control": self.read_table(parameters, context, feedback, "CONTROL", [k for k, _ in CONTROL_FIELDS],
                                       geometry_xyz=True),
            "geodetic": self.read_table(parameters, context, feedback, "GEODETIC",
                                        [k for k, _ in GEODETIC_FIELDS]),
            "covariance": self.read_table(parameters, context, feedback, "COVARIANCE",
                                          ["obs_id_a", "obs_id_b", "value"]),
        })
        for key in ("cameras", "photos", "measurements"):
            if tables[key] is None:
                raise QgsProcessingException(self.tr("Input {} is missing").format(key.upper()))
        t_read = time.perf_counter()
        engine_crs = crs_text(crs) if frame == "geodetic" else None
        problem = engine_errors(lambda: build_problem(
            tables["cameras"], tables["photos"], tables["measurements"], tables["control"],
            frame=frame, crs=engine_crs, units=units,
            image_sigma=self.parameterAsDouble(parameters, "IMAGE_SIGMA", context),
            default_sigma_xy=self.parameterAsDouble(parameters, "DEFAULT_SIGMA_XY", context),
            default_sigma_z=self.parameterAsDouble(parameters, "DEFAULT_SIGMA_Z", context),
            geodetic=tables["geodetic"], covariance=tables["covariance"], measured=checked.columns(),
            gnss_corrections=GNSS_CORRECTIONS[self.parameterAsEnum(parameters, "GNSS_CORRECTIONS", context)]))
        for w in problem.warnings:
            warn(feedback, w)
        feedback.pushInfo(self.tr("{} photos, {} points, {} image measurements").format(
            len(problem.photos.ids), len(problem.points.ids), len(problem.rays.photo)))
        options = SolverOptions(
            max_iterations=self.parameterAsInt(parameters, "MAX_ITERATIONS", context),
            variance_factor=VARIANCE_FACTORS[self.parameterAsEnum(parameters, "VARIANCE_FACTOR", context)],
            network_route=NETWORK_ROUTES[self.parameterAsEnum(parameters, "NETWORK_ROUTE", context)])
        fb = EngineFeedback(feedback, 5, 80)
        result = engine_errors(lambda: adjust(problem, options, fb.progress, fb.is_cancelled))
        t_adj = time.perf_counter()

        confidence = self.parameterAsDouble(parameters, "CONFIDENCE", context)
        scale = self.parameterAsDouble(parameters, "ELLIPSE_SCALE", context)
        if feedback.isCanceled():
            raise QgsProcessingException(self.tr("Cancelled"))
        feedback.pushInfo(self.tr("Writing outputs"))
        report_settings = [
            ("Frame", frame), ("CRS", crs.authid() or crs.description() or "none"),
            ("Measurement units", units), ("Variance factor", options.variance_factor),
            ("GNSS corrections per strip", problem.gnss_corrections),
            ("Confidence of ellipse polygons", confidence), ("Maximum iterations", options.max_iterations)]
        q = quality(self, parameters, context, feedback, lambda r: SequentialBlock(problem, r, options),
                    result, problem, options)
        result = q.result
        t_stats = time.perf_counter()
        report_settings += q.settings
        results = write_block_outputs(self, parameters, context, feedback, problem, result, crs,
                                      confidence, scale, report_settings, {
                                          "reading tables (QGIS)": t_read - t0,
                                          "adjustment (engine)": t_adj - t_read,
                                          "statistics and blunder detection (engine)": t_stats - t_adj},
                                      quality_=q,
                                      solve=q.block.solve if q.block is not None else None,
                                      run=run_label(self._block_name(parameters, context)))
        results.update(write_covariance(self, parameters, context, feedback, problem, result,
                                        q.block.solve if q.block is not None else result.factor.solve))
        results.update(write_state(self, parameters, context, feedback, problem, result.state, {
            "frame": frame, "crs_wkt": crs.toWkt() if crs.isValid() else "",
            "crs_label": crs.authid() or crs.description() or "none", "units": units,
            "variance_factor": options.variance_factor, "max_iterations": options.max_iterations,
            "network_route": options.network_route,
            "confidence": confidence, "ellipse_scale": results["ELLIPSE_SCALE_USED"],
            "image_sigma": self.parameterAsDouble(parameters, "IMAGE_SIGMA", context),
            "default_sigma_xy": self.parameterAsDouble(parameters, "DEFAULT_SIGMA_XY", context),
            "default_sigma_z": self.parameterAsDouble(parameters, "DEFAULT_SIGMA_Z", context),
            "cameras_px": _pixel_geometry(tables["cameras"]) if units == "px" else {},
            "alpha": q.options.alpha, "test_rule": q.options.rule, "alpha_family": q.options.alpha_family,
            "alpha_used": q.alpha}))
        feedback.pushInfo(self.tr("sigma0 = {:.4f}, degrees of freedom = {}, {} iterations").format(
            result.sigma0, result.dof, len(result.iterations)))
        return results


def _pixel_geometry(cameras):
    """{camera_id: [width_px, height_px, pixel_size_mm]} for new pixel measurements in updates."""
    geom = np.stack([cameras.numbers(k) for k in ("width_px", "height_px", "pixel_size_mm")], -1)
    return {str(c): [float(v) for v in g] for c, g in zip(cameras.ids("camera_id"), geom)}
