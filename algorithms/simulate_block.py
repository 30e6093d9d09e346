"""seqadjust:simulateblock - a fictitious aerial block with its truth, for planning and tests."""
import numpy as np
from qgis.core import (QgsCoordinateReferenceSystem, QgsPointXY,
                       QgsProcessingException, QgsProcessingOutputNumber, QgsProcessingParameterBoolean,
                       QgsProcessingParameterCrs,
                       QgsProcessingParameterEnum, QgsProcessingParameterFeatureSink,
                       QgsProcessingParameterNumber, QgsProcessingParameterPoint, QgsProcessingParameterString)

from ..engine.geometry.distortion import COEFFICIENTS
from ..engine.simulate import CONTROL_LAYOUTS, SimulationSpec, simulate_block
from ..layers.compat import FLAG_ADVANCED, NUMBER_DOUBLE, NUMBER_INTEGER, SOURCE_POINT, SOURCE_VECTOR
from .base import SeqAdjustAlgorithm, explained
from .block_tables import CAMERA_SPEC, CONTROL_SPEC, MEAS_SPEC, PHOTO_OBS_SPEC, PHOTO_SPEC, write_table

FRAMES = ["geodetic", "local"]
DEFAULT_CRS = "EPSG:32632"

HELP = """<p>Makes a fictitious aerial block the way the classical simulated test blocks were made:
a regular grid of STRIPS x PHOTOS_PER_STRIP photos with the given forward and side overlap, flown at
FLYING_HEIGHT above terrain with relief, alternating flight direction; true orientations and points,
image coordinates from the collinearity equations plus Gaussian noise (IMAGE_NOISE), approximate
orientations with the given errors, and ground control by layout:
<b>corners-and-sides</b> (full control at the corners and side midpoints, vertical control at the
strip ends), <b>perimeter-every-2-bases</b> (full control around the block every two bases),
<b>none</b>. CHECK_POINTS interior points become check points.</p>
<p>The outputs are the tables that <i>Bundle block adjustment</i> reads (cameras, approximate
photos, image measurements in mm, control) plus the truth (true points, true photos), so that a
model (simulate, then adjust) shows what a block design delivers. With the geodetic frame the block
lies in CRS (a projected CRS) around CENTRE and is computed rigorously on the ellipsoid.</p>
<p>Geodetic observations (counts per kind, default none) are simulated between neighbouring points of
a random subset of the tie points (GEODETIC_POINTS percent), or with GEODETIC_LINE along one line
through them (a traverse or levelling line, each kind at most once per leg), from the truth with realistic noise:
3 mm + 2 ppm distances, 1 mgon angles and directions, 1 mm per sqrt(km) levelling; each direction set
gets two directions.</p>
<p>The lens (advanced): a principal point offset (PRINCIPAL_POINT_X/Y) and, with DISTORTION_MODEL
brown or opencv, the distortion K1 K2 K3 P1 P2 B1 B2 that the measurements carry (in the
units of that model, see <i>Bundle block adjustment</i>); the cameras table gives them, so that the
adjustment uses them as a calibrated lens. GNSS_SIGMA_XY (and _Z) > 0 puts a GNSS antenna position
on every photo (with the lever arm LEVER_X/Y/Z, m in the image axes), IMU_SIGMA > 0 an IMU
attitude: the photos table gets gnss_X/Y/Z, sigma_gnss_xy/z, imu_omega/phi/kappa, sigma_imu.</p>
<p>Self-calibration (advanced): FOCAL_ERROR puts the cameras table's focal length off the truth;
CALIBRATE (e.g. <i>focal x0 y0 k1 k2 p1 p2</i>) becomes the table's calibrate field, and the
parameters it names are written as 0 (unknown), so that <i>Bundle block adjustment</i> estimates
them. The true camera is the output True camera. GNSS_STRIP_SHIFT and GNSS_STRIP_DRIFT give every
strip a random GNSS shift and drift (estimate them with GNSS corrections shift_drift), BORESIGHT_X/Y/Z
the IMU a boresight misalignment (calibrate boresight).</p>"""

LENS_MODELS = ["none", "brown", "opencv"]
LENS = COEFFICIENTS[:8]          # what the simulator's parameters give (Ebner's not)
TRUE_POINT_SPEC = [("point_id", "str"), ("kind", "str"), ("X", "float"), ("Y", "float"),
                   ("Z", "float"), ("n_rays", "int")]
GEODETIC_SPEC = [("obs_id", "str"), ("kind", "str"), ("station", "str"), ("target", "str"),
                 ("backsight", "str"), ("value", "float"), ("sigma", "float"), ("unit", "str"),
                 ("sigma_ppm", "float"), ("set_id", "str"), ("instrument_height", "float"),
                 ("target_height", "float")]
GEODETIC_KINDS = ("slope_distance", "horizontal_distance", "zenith", "azimuth", "direction", "angle",
                  "height_difference")


class SimulateBlockAlgorithm(SeqAdjustAlgorithm):
    HELP_SECTION = "Simulate aerial block"

    def name(self):
        return "simulateblock"

    def displayName(self):  # noqa: N802
        return self.tr("Simulate aerial block")

    def group(self):
        return self.tr("Photogrammetry")

    def groupId(self):  # noqa: N802
        return "photogrammetry"

    def shortDescription(self):  # noqa: N802
        return self.tr("Makes a simulated aerial block (cameras, photos, measurements, control) "
                       "with its truth.")

    def shortHelpString(self):  # noqa: N802
        return self.help_html(HELP)

    def initAlgorithm(self, config=None):  # noqa: N802
        d = SimulationSpec()

        def number(name, desc, default, kind=NUMBER_DOUBLE, minimum=None, maximum=None, advanced=False):
            p = QgsProcessingParameterNumber(name, self.tr(desc), kind, defaultValue=default)
            if minimum is not None:
                p.setMinimum(minimum)
            if maximum is not None:
                p.setMaximum(maximum)
            if advanced:
                p.setFlags(p.flags() | FLAG_ADVANCED)
            self.addParameter(p)

        number("STRIPS", "Strips", d.strips, NUMBER_INTEGER, 1, 500)
        number("PHOTOS_PER_STRIP", "Photos per strip", d.photos_per_strip, NUMBER_INTEGER, 2, 2000)
        number("FORWARD_OVERLAP", "Forward overlap (%)", 100 * d.forward_overlap, minimum=1, maximum=90)
        number("SIDE_OVERLAP", "Side overlap (%)", 100 * d.side_overlap, minimum=0, maximum=90)
        number("FLYING_HEIGHT", "Flying height above terrain (m)", d.flying_height, minimum=1)
        number("FOCAL_LENGTH", "Focal length (mm)", d.focal_length, minimum=1)
        number("IMAGE_FORMAT", "Image format, square (mm)", d.image_format, minimum=1, advanced=True)
        number("IMAGE_NOISE", "Image noise, standard deviation (mm)", d.image_noise, minimum=0)
        number("POINTS_PER_PHOTO", "Points per photo (mean)", d.points_per_photo, NUMBER_INTEGER, 6, 100000)
        self.addParameter(QgsProcessingParameterEnum(
            "CONTROL_LAYOUT", self.tr("Control layout"), options=list(CONTROL_LAYOUTS), defaultValue=0))
        number("CONTROL_SIGMA_XY", "Control sigma XY (m)", d.control_sigma_xy, minimum=0)
        number("CONTROL_SIGMA_Z", "Control sigma Z (m)", d.control_sigma_z, minimum=0)
        number("CHECK_POINTS", "Check points", d.check_points, NUMBER_INTEGER, 0, 100000)
        number("APPROX_POSITION_ERROR", "Approximation error of positions (m)", d.approx_position_error, minimum=0)
        number("APPROX_ANGLE_ERROR", "Approximation error of angles (deg)", d.approx_angle_error, minimum=0)
        number("TERRAIN_HEIGHT", "Mean terrain height (m)", d.terrain_height, advanced=True)
        number("RELIEF", "Terrain relief amplitude (m)", d.relief, minimum=0, advanced=True)
        number("SEED", "Random seed", d.seed, NUMBER_INTEGER, 0)
        number("PRINCIPAL_POINT_X", "Principal point x0 (mm about the image centre)", 0.0, advanced=True)
        number("PRINCIPAL_POINT_Y", "Principal point y0 (mm about the image centre)", 0.0, advanced=True)
        p = QgsProcessingParameterEnum("DISTORTION_MODEL", self.tr("Lens distortion model"),
                                       options=LENS_MODELS, defaultValue=0)
        p.setFlags(p.flags() | FLAG_ADVANCED)
        self.addParameter(p)
        for name, unit in zip(LENS, ("mm^-2", "mm^-4", "mm^-6", "mm^-1", "mm^-1", "", "", "")):
            brown = f"brown: {unit}" if unit else "brown: unitless"
            other = "opencv: mm" if name.startswith("b") else "opencv: unitless"
            number(name.upper(), f"Lens {name} ({brown}; {other})", 0.0, advanced=True)
        number("FOCAL_ERROR", "Focal length error of the cameras table (mm)", 0.0, advanced=True)
        p = explained(QgsProcessingParameterString("CALIBRATE", self.tr("Camera parameters to calibrate"),
                                                   defaultValue="", optional=True),
                      self.tr("The cameras table's calibrate field; they start at 0"))
        p.setFlags(p.flags() | FLAG_ADVANCED)
        self.addParameter(p)
        number("GNSS_SIGMA_XY", "GNSS per photo: sigma horizontal (m; 0: no GNSS)", 0.0, minimum=0, advanced=True)
        number("GNSS_SIGMA_Z", "GNSS per photo: sigma up (m)", 0.0, minimum=0, advanced=True)
        for c in "XYZ":
            number(f"LEVER_{c}", f"GNSS lever arm {c.lower()} (m, image axes)", 0.0, advanced=True)
        number("IMU_SIGMA", "IMU per photo: sigma of the angles (deg; 0: no IMU)", 0.0, minimum=0, advanced=True)
        number("GNSS_STRIP_SHIFT", "GNSS per strip: sd of the true shift (m)", 0.0, minimum=0, advanced=True)
        number("GNSS_STRIP_DRIFT", "GNSS per strip: sd of the true drift (m per km)", 0.0, minimum=0, advanced=True)
        for c in "XYZ":
            number(f"BORESIGHT_{c}", f"IMU boresight {c.lower()} (deg, image axes)", 0.0, advanced=True)
        for kind in GEODETIC_KINDS:
            number(f"N_{kind.upper()}", f"Geodetic observations: {kind.replace('_', ' ')}s", 0,
                   NUMBER_INTEGER, 0, 100000)
        number("GEODETIC_POINTS", "Points carrying geodetic observations (%)", 100 * d.geodetic_points,
               minimum=0.1, maximum=100, advanced=True)
        p = QgsProcessingParameterBoolean("GEODETIC_LINE", self.tr("Geodetic observations along one line (a traverse)"),
                                          defaultValue=False, optional=True)   # optional: older models stay valid
        p.setFlags(p.flags() | FLAG_ADVANCED)
        self.addParameter(p)
        self.addParameter(QgsProcessingParameterEnum("FRAME", self.tr("Frame"), options=FRAMES, defaultValue=0))
        # optional: QGIS 3.22 rejects a missing non-optional CRS even when it has a default
        self.addParameter(QgsProcessingParameterCrs("CRS", self.tr("CRS (projected)"),
                                                    defaultValue=DEFAULT_CRS, optional=True))
        self.addParameter(QgsProcessingParameterPoint(
            "CENTRE", self.tr("Block centre (empty: 500000, 5000000 in the CRS)"), optional=True))
        for name, desc, kind in (("OUTPUT_CAMERAS", "Cameras", SOURCE_VECTOR),
                                 ("OUTPUT_PHOTOS", "Photos (approximate)", SOURCE_POINT),
                                 ("OUTPUT_MEASUREMENTS", "Image measurements", SOURCE_VECTOR),
                                 ("OUTPUT_CONTROL", "Ground control and check points", SOURCE_POINT),
                                 ("OUTPUT_TRUE_POINTS", "True points", SOURCE_POINT),
                                 ("OUTPUT_TRUE_PHOTOS", "True photos", SOURCE_POINT),
                                 ("OUTPUT_TRUE_CAMERA", "True camera", SOURCE_VECTOR)):
            truth = name.startswith("OUTPUT_TRUE")
            self.addParameter(QgsProcessingParameterFeatureSink(name, self.tr(desc), kind, optional=truth,
                                                                createByDefault=True))
        # optional: only blocks simulated with geodetic observations need it
        self.addParameter(QgsProcessingParameterFeatureSink(
            "OUTPUT_GEODETIC", self.tr("Geodetic observations"), SOURCE_VECTOR, optional=True,
            createByDefault=False))
        for name, desc in (("N_PHOTOS", "Photos"), ("N_POINTS", "Points"),
                           ("N_MEASUREMENTS", "Image measurements")):
            self.addOutput(QgsProcessingOutputNumber(name, self.tr(desc)))

    def process(self, parameters, context, feedback):
        frame = FRAMES[self.parameterAsEnum(parameters, "FRAME", context)]
        crs = self.crs_parameter(parameters, context, "CRS")
        if not crs.isValid():
            crs = QgsCoordinateReferenceSystem(DEFAULT_CRS)
        if frame == "geodetic" and (not crs.isValid() or crs.isGeographic()):
            raise QgsProcessingException(self.tr(
                "The simulated block is laid out on a map grid: give a projected CRS, or use the "
                "local frame."))
        centre = (self.parameterAsPoint(parameters, "CENTRE", context, crs)
                  if parameters.get("CENTRE") not in (None, "") else QgsPointXY(500000.0, 5000000.0))
        p = lambda n: self.parameterAsDouble(parameters, n, context)  # noqa: E731
        lens = LENS_MODELS[self.parameterAsEnum(parameters, "DISTORTION_MODEL", context)]
        i = lambda n: self.parameterAsInt(parameters, n, context)  # noqa: E731
        spec = SimulationSpec(
            strips=i("STRIPS"), photos_per_strip=i("PHOTOS_PER_STRIP"),
            forward_overlap=p("FORWARD_OVERLAP") / 100.0, side_overlap=p("SIDE_OVERLAP") / 100.0,
            flying_height=p("FLYING_HEIGHT"), focal_length=p("FOCAL_LENGTH"),
            image_format=p("IMAGE_FORMAT"), image_noise=p("IMAGE_NOISE"),
            points_per_photo=i("POINTS_PER_PHOTO"),
            control_layout=CONTROL_LAYOUTS[self.parameterAsEnum(parameters, "CONTROL_LAYOUT", context)],
            control_sigma_xy=p("CONTROL_SIGMA_XY"), control_sigma_z=p("CONTROL_SIGMA_Z"),
            check_points=i("CHECK_POINTS"), approx_position_error=p("APPROX_POSITION_ERROR"),
            approx_angle_error=p("APPROX_ANGLE_ERROR"), terrain_height=p("TERRAIN_HEIGHT"),
            relief=p("RELIEF"), seed=i("SEED"),
            crs=(crs.authid() or crs.toWkt()) if frame == "geodetic" else None,
            centre=(centre.x(), centre.y()),
            geodetic={k: i(f"N_{k.upper()}") for k in GEODETIC_KINDS},
            geodetic_points=p("GEODETIC_POINTS") / 100.0,
            geodetic_line=self.parameterAsBoolean(parameters, "GEODETIC_LINE", context),
            principal_point=(p("PRINCIPAL_POINT_X"), p("PRINCIPAL_POINT_Y")),
            distortion_model=lens if lens != "none" else "brown",
            distortion=None if lens == "none" else tuple(p(k.upper()) for k in LENS),
            gnss_sigma=(p("GNSS_SIGMA_XY"), p("GNSS_SIGMA_Z") or p("GNSS_SIGMA_XY")) if p("GNSS_SIGMA_XY") > 0 else None,
            lever_arm=(p("LEVER_X"), p("LEVER_Y"), p("LEVER_Z")),
            imu_sigma=p("IMU_SIGMA") if p("IMU_SIGMA") > 0 else None,
            focal_error=p("FOCAL_ERROR"),
            gnss_strip_shift=p("GNSS_STRIP_SHIFT"), gnss_strip_drift=p("GNSS_STRIP_DRIFT"),
            boresight=(p("BORESIGHT_X"), p("BORESIGHT_Y"), p("BORESIGHT_Z")),
            calibrate=(self.parameterAsString(parameters, "CALIBRATE", context) or "").strip() or None)
        feedback.pushInfo(self.tr("Simulating {} x {} photos").format(spec.strips, spec.photos_per_strip))
        try:
            sim = simulate_block(spec)
        except ValueError as exc:
            raise QgsProcessingException(str(exc)) from exc
        feedback.setProgress(40)
        out_crs = crs if crs.isValid() else QgsCoordinateReferenceSystem()
        results = {}

        def sink(name, spec_, columns, xyz=None):
            write_table(self, results, name, spec_, columns, feedback, xyz, out_crs)
        c, ph, m, g = sim["cameras"], sim["photos"], sim["measurements"], sim["control"]
        tp, tph = sim["true_points"], sim["true_photos"]
        lens_default = {"distortion_model": np.array([""], dtype=object), **{k: np.zeros(1) for k in COEFFICIENTS},
                        "lever_x": np.zeros(1), "lever_y": np.zeros(1), "lever_z": np.zeros(1),
                        "calibrate": np.array([""], dtype=object),
                        **{f"boresight_{a}": np.zeros(1) for a in "xyz"}}
        sink("OUTPUT_CAMERAS", CAMERA_SPEC, [c.get(k, lens_default.get(k)) for k, _ in CAMERA_SPEC])
        sink("OUTPUT_TRUE_CAMERA", CAMERA_SPEC,
             [sim["true_camera"].get(k, lens_default.get(k)) for k, _ in CAMERA_SPEC])
        xyz = lambda t: np.stack([t["X"], t["Y"], t["Z"]], -1)  # noqa: E731
        n_ph = len(ph["photo_id"])
        sink("OUTPUT_PHOTOS", PHOTO_SPEC + PHOTO_OBS_SPEC,
             [ph[k] for k, _ in PHOTO_SPEC] + [ph.get(k, np.full(n_ph, np.nan)) for k, _ in PHOTO_OBS_SPEC], xyz(ph))
        feedback.setProgress(50)
        sink("OUTPUT_MEASUREMENTS", MEAS_SPEC, [m[k] for k, _ in MEAS_SPEC])
        feedback.setProgress(85)
        sink("OUTPUT_CONTROL", CONTROL_SPEC, [g[k] for k, _ in CONTROL_SPEC], xyz(g))
        sink("OUTPUT_TRUE_POINTS", TRUE_POINT_SPEC, [tp[k] for k, _ in TRUE_POINT_SPEC], xyz(tp))
        sink("OUTPUT_TRUE_PHOTOS", PHOTO_SPEC, [tph[k] for k, _ in PHOTO_SPEC], xyz(tph))
        gd = sim["geodetic"]
        sink("OUTPUT_GEODETIC", GEODETIC_SPEC, [gd[k] for k, _ in GEODETIC_SPEC])
        results.update({"N_PHOTOS": len(ph["photo_id"]), "N_POINTS": len(tp["point_id"]),
                        "N_MEASUREMENTS": len(m["x"])})
        return results
