"""seqadjust:networkadjustment - adjustment of a geodetic network (no photos)."""
import numpy as np
from qgis.core import (QgsCoordinateReferenceSystem, QgsProcessingException,
                       QgsProcessingOutputNumber, QgsProcessingParameterCrs,
                       QgsProcessingParameterEnum, QgsProcessingParameterFeatureSink,
                       QgsProcessingParameterFeatureSource, QgsProcessingParameterFileDestination)

from ..engine.geometry.geodetic import ANGULAR, KINDS
from ..engine.problem.geodetic_tables import build_network, from_radians
from ..engine.marginals.relative import distance_azimuth_precision
from ..engine.network.adjust import LINEARIZATIONS, adjust_network
from ..engine.problem.keys import parse_pairs
from ..engine.files.output import automatic_ellipse_scale, ellipse_rings, precision_rows
from ..engine.files.report import network_report
from ..layers.block_layers import ELLIPSE_SPEC, POINT_SPEC, RELATIVE_SPEC
from ..layers.features import make_fields, points_z, polygons_from_rings, write_rows
from .base import VARIANCE_FACTORS, SeqAdjustAlgorithm, engine_errors, explained, warn
from .block_adjustment import GEODETIC_FIELDS
from .block_outputs import add_relative_pairs_parameter, chosen_pairs
from ..layers.crs import crs_text
from ..layers.compat import (FLAG_ADVANCED, SOURCE_POINT, SOURCE_POLYGON, SOURCE_VECTOR, WKB_NOGEOMETRY,
                             WKB_POINTZ, WKB_POLYGON)

FRAMES = ["geodetic", "local", "automatic"]
FRAME_OPTIONS = ["geodetic (a CRS, rigorously in the Earth-centred frame)", "local (engineering coordinates)",
                 "automatic: local when the points have no CRS, else geodetic"]
POINT_FIELDS = [("point_id", "Point id field"), ("X", "X field"), ("Y", "Y field"), ("Z", "Z field"),
                ("fix", "Fixed coordinates field (x, y, z)"), ("adjust", "Adjusted coordinates field"),
                ("sigma_xy", "Sigma XY (m) field"), ("sigma_z", "Sigma Z (m) field"),
                ("datum", "Free-network datum point field")]
RESIDUAL_SPEC = [("obs_id", "str"), ("kind", "str"), ("station", "str"), ("target", "str"),
                 ("residual", "float"), ("unit", "str"), ("normalized", "float"), ("active", "bool")]
ORIENT_SPEC = [("set_id", "str"), ("orientation", "float"), ("sigma", "float"), ("unit", "str")]

HELP = """<p>Least-squares adjustment of a classical 1D/2D/3D survey network: slope and horizontal
distances, zenith angles, azimuths, directions in sets (one orientation unknown per set), angles
and height differences, with their sigmas.</p>
<h3>Inputs</h3>
<ul><li><b>Points</b>: point_id, X, Y, Z (empty: approximations are computed where possible),
fix (the fixed coordinates: xy, z, xyz), adjust (the adjusted ones; empty: those the observations
determine), sigma_xy, sigma_z (weighted coordinates), datum (points of a free network's
datum).</li>
<li><b>Geodetic observations</b>: obs_id, kind (slope_distance, horizontal_distance, zenith, azimuth,
direction, angle, height_difference; coordinate_x/y/z and vector_dx/dy/dz along the frame's
Cartesian axes: local east/north/up, geodetic Earth-centred), station, target, backsight (angles), value, sigma (in the unit
of the value), unit (m; deg, gon, rad or dms = d.mmss), sigma_ppm, set_id (directions),
instrument_height, target_height, active.</li>
<li><b>Covariances</b> (optional): obs_id_a, obs_id_b, value (in the product of the two units):
correlated observations, e.g. GNSS vectors or observed coordinates with their covariance matrix.</li></ul>
<h3>Datum</h3><p>Fixed or weighted points; without enough of them the network is adjusted as a free
network (inner constraints, minimum trace over the datum points or all points) and reported as
such.</p>
<h3>Frame</h3><p><b>geodetic</b>: coordinates in the CRS with ellipsoidal heights, every observation
referred to its station's own ellipsoid normal. <b>local</b>: a local engineering system with
parallel verticals (construction sites, gama-local).</p>
<h3>Approximations</h3><p>Points without coordinates get them from the observations: free
stations (resection on known points by directions, distances and angles), polar points,
intersections, vectors, levelling and zenith angles, and where those stop a local network
(also a trilateration by distances alone), pre-adjusted by least squares as a free network and
fitted onto the known points. The report lists the order in which they were found and how. A
coordinate marked adjusted that no observation involves is not adjusted (a warning names it).</p>
<h3>Linearization</h3><p><b>to convergence</b> (default): the iterations go on until the
corrections vanish; residuals, sigma0 and covariances at the solution. <b>as GNU Gama</b>: the
iterations end when Gama's test of linearization passes (adjusted distances, directions and
angles from the linearized residuals within 0.0005 mm of those from the adjusted coordinates, at
most 5 re-linearizations), with sigma0 and covariances of that last linearization, to reproduce
gama-local's results.</p>
<h3>Relative precision</h3><p>The relative error ellipses output holds one ellipse per pair of
points connected by an observation and per pair asked for in RELATIVE_PAIRS ("a, b; c, d"), at
the pair's midpoint, with the standard deviations of their distance (m) and azimuth (arc
seconds), from the covariance of the coordinate difference Q_aa + Q_bb - Q_ab - Q_ba. The
distance's is independent of the datum; in a free network the ellipse and the azimuth's refer to
the datum like the points'.</p>
<p>Residuals v = adjusted - observed, in the unit of the observation.</p>"""
LINEARIZATION_OPTIONS = ["to convergence", "as GNU Gama (its test of linearization)"]


class NetworkAdjustmentAlgorithm(SeqAdjustAlgorithm):
    HELP_SECTION = "Geodetic network adjustment"

    def name(self):
        return "networkadjustment"

    def displayName(self):  # noqa: N802
        return self.tr("Geodetic network adjustment")

    def group(self):
        return self.tr("Geodetic networks")

    def groupId(self):  # noqa: N802
        return "geodesy"

    def shortDescription(self):  # noqa: N802
        return self.tr("Adjusts a survey network of distances, angles, directions, zenith angles, "
                       "azimuths and height differences.")

    def shortHelpString(self):  # noqa: N802
        return self.help_html(HELP)

    def initAlgorithm(self, config=None):  # noqa: N802
        self.addParameter(QgsProcessingParameterFeatureSource("POINTS", self.tr("Points"), [SOURCE_VECTOR]))
        self.addParameter(QgsProcessingParameterFeatureSource("GEODETIC", self.tr("Geodetic observations"),
                                                              [SOURCE_VECTOR]))
        self.addParameter(QgsProcessingParameterFeatureSource(
            "COVARIANCE", self.tr("Covariances of correlated observations"), [SOURCE_VECTOR], optional=True))
        self.addParameter(QgsProcessingParameterEnum("FRAME", self.tr("Computation frame"),
                                                     options=FRAME_OPTIONS, defaultValue=2))
        self.addParameter(QgsProcessingParameterCrs(
            "CRS", self.tr("CRS of the coordinates (empty: that of the points layer)"), optional=True))
        self.add_precision_parameters()
        p = explained(QgsProcessingParameterEnum(
            "LINEARIZATION", self.tr("Linearization"), options=LINEARIZATION_OPTIONS, defaultValue=0,
            optional=True),    # optional: models saved before it stay valid
            self.tr("to convergence, or ended by GNU Gama's test of linearization (Gama's m0 and "
                    "covariances, to reproduce gama-local)"))
        p.setFlags(p.flags() | FLAG_ADVANCED)
        self.addParameter(p)
        self.add_fields("POINTS", POINT_FIELDS)
        self.add_fields("GEODETIC", GEODETIC_FIELDS)
        for name, desc, kind in (("OUTPUT_POINTS", "Adjusted points", SOURCE_POINT),
                                 ("OUTPUT_ELLIPSES", "Error ellipses", SOURCE_POLYGON),
                                 ("OUTPUT_ORIENTATIONS", "Direction set orientations", SOURCE_VECTOR),
                                 ("OUTPUT_RESIDUALS", "Residuals", SOURCE_VECTOR)):
            optional = name != "OUTPUT_POINTS"
            self.addParameter(QgsProcessingParameterFeatureSink(name, self.tr(desc), kind, optional=optional,
                                                                createByDefault=True))
        self.addParameter(explained(QgsProcessingParameterFeatureSink(
            "OUTPUT_RELATIVE_ELLIPSES", self.tr("Relative error ellipses"), SOURCE_POLYGON, optional=True,
            createByDefault=False), self.tr("Pairs connected by an observation and the pairs of "
                                            "RELATIVE_PAIRS, with the sd of distance and azimuth")))
        add_relative_pairs_parameter(self)
        self.addParameter(QgsProcessingParameterFileDestination(
            "OUTPUT_REPORT", self.tr("Report"), fileFilter="HTML files (*.html)", optional=True))
        for name, desc in (("SIGMA0", "A-posteriori sigma0"), ("DOF", "Degrees of freedom"),
                           ("DEFECT", "Datum defect")):
            self.addOutput(QgsProcessingOutputNumber(name, self.tr(desc)))

    def process(self, parameters, context, feedback):
        frame = FRAMES[self.parameterAsEnum(parameters, "FRAME", context)]
        crs = self.crs_parameter(parameters, context, "CRS", "POINTS")
        if frame == "automatic":      # what Gama users expect of coordinates without a CRS
            frame = "geodetic" if crs.isValid() else "local"
            feedback.pushInfo(self.tr("Computation frame: {}").format(frame))
        if frame == "geodetic" and not crs.isValid():
            raise QgsProcessingException(self.tr(
                "The geodetic frame needs the CRS of the coordinates: set CRS, give the points layer "
                "a CRS, or choose the local frame for a local engineering system."))
        points = self.read_table(parameters, context, feedback, "POINTS", [k for k, _ in POINT_FIELDS],
                                 geometry_xyz=True)
        geodetic = self.read_table(parameters, context, feedback, "GEODETIC", [k for k, _ in GEODETIC_FIELDS])
        covariance = self.read_table(parameters, context, feedback, "COVARIANCE",
                                     ["obs_id_a", "obs_id_b", "value"])
        problem = engine_errors(lambda: build_network(
            points, geodetic, frame=frame, crs=crs_text(crs) if frame == "geodetic" else None,
            covariance=covariance))
        feedback.setProgress(20)
        pairs, relation = self._pairs(parameters, context, problem)
        variance = VARIANCE_FACTORS[self.parameterAsEnum(parameters, "VARIANCE_FACTOR", context)]
        linearization = LINEARIZATIONS[self.parameterAsEnum(parameters, "LINEARIZATION", context)]
        result = engine_errors(lambda: adjust_network(problem, variance_factor=variance,
                                                      linearization=linearization, pairs=pairs))
        for w in problem.warnings + result.warnings:
            warn(feedback, w)
        if result.approximation_order:
            feedback.pushInfo(self.tr("Approximate coordinates computed for {} points (the report lists "
                                      "how)").format(len({p for p, _, _ in result.approximation_order})))
        feedback.pushInfo(self.tr("sigma0 = {:.4f}, degrees of freedom = {}, datum: {}").format(
            result.sigma0, result.dof, result.datum))
        feedback.setProgress(70)
        o = problem.observations
        fixed_any = ~(problem.unknown & ~result.left_out).any(axis=1)
        weighted = (problem.prior_sigma > 0).any(axis=1)
        kind = np.where(fixed_any, "fixed", np.where(weighted, "weighted", "survey"))
        n_obs = np.bincount(np.r_[o.station, o.target], minlength=len(problem.point_ids))
        rows = precision_rows(problem.frame, problem.point_ids, kind, result.points, result.point_cov, n_obs)
        confidence = self.parameterAsDouble(parameters, "CONFIDENCE", context)
        scale = self.parameterAsDouble(parameters, "ELLIPSE_SCALE", context)
        if scale <= 0:
            scale = automatic_ellipse_scale(result.points, rows, confidence)
        rings = ellipse_rings(rows, confidence, scale)
        angular = np.isin(o.kind, ANGULAR)
        v = np.where(angular, from_radians(-result.residual, problem.units), -result.residual)
        ids = problem.point_ids
        out_crs = crs if crs.isValid() else QgsCoordinateReferenceSystem()
        results = {}

        def sink(name, spec, wkb, columns, geoms=None, sink_crs=None):
            fields = make_fields(spec)
            s, dest = self.outputs.sink(name, fields, wkb, sink_crs or QgsCoordinateReferenceSystem())
            if s is None:
                return
            results[name] = dest
            write_rows(s, fields, columns, geoms, feedback, name)

        m = len(ids)
        sink("OUTPUT_POINTS", POINT_SPEC, WKB_POINTZ, [
            rows.ids, rows.kind, *rows.xyz.T, *rows.sigma.T, *rows.ellipse.T, rows.n_rays,
            *rows.check_diff.T], points_z(rows.xyz), out_crs)
        sink("OUTPUT_ELLIPSES", ELLIPSE_SPEC, WKB_POLYGON, [
            rows.ids, rows.kind, np.full(m, confidence), np.full(m, scale), *rows.ellipse.T],
            polygons_from_rings(rings), out_crs)
        n_sets = len(result.orientations)
        set_units = np.array(["gon"] * n_sets)
        for s in range(n_sets):
            members = np.flatnonzero(o.set_index == s)
            if len(members):
                set_units[s] = problem.units[members[0]]
        sink("OUTPUT_ORIENTATIONS", ORIENT_SPEC, WKB_NOGEOMETRY, [
            o.set_ids if o.set_ids is not None else np.zeros(0, dtype=str),
            from_radians(np.mod(result.orientations, 2 * np.pi), set_units),
            from_radians(result.orientation_sd, set_units), set_units])
        if pairs is not None:
            a, b = result.points[pairs[:, 0]], result.points[pairs[:, 1]]
            level = problem.frame.level_rotations(a)
            dist, s_dist, s_az = distance_azimuth_precision(level, a, b, result.pair_cov)
            rel = precision_rows(problem.frame, [f"{ids[p]}-{ids[q]}" for p, q in pairs],
                                 np.full(len(pairs), "relative"), 0.5 * (a + b), result.pair_cov,
                                 np.zeros(len(pairs), int))
            n = len(pairs)
            sink("OUTPUT_RELATIVE_ELLIPSES", RELATIVE_SPEC, WKB_POLYGON, [
                ids[pairs[:, 0]], ids[pairs[:, 1]], relation, dist, *rel.ellipse.T, s_dist,
                np.degrees(s_az) * 3600.0, np.full(n, confidence), np.full(n, scale)],
                polygons_from_rings(ellipse_rings(rel, confidence, scale)), out_crs)
        kinds = np.array([KINDS[k] for k in o.kind])
        sink("OUTPUT_RESIDUALS", RESIDUAL_SPEC, WKB_NOGEOMETRY, [
            o.ids, kinds, ids[o.station], ids[o.target], v, problem.units,
            np.abs(result.residual) / o.sigma, o.active])
        report_path = self.outputs.file("OUTPUT_REPORT")
        if report_path:
            html = network_report(problem, result, rows, (o.ids, kinds, ids[o.station], ids[o.target],
                                                          v, problem.units),
                                  [("Frame", frame), ("CRS", crs.authid() or "none"),
                                   ("Variance factor", variance), ("Linearization", linearization),
                                   ("Confidence", confidence),
                                   ("Ellipse enlargement", scale)])
            with open(report_path, "w", encoding="utf-8") as fh:
                fh.write(html)
            results["OUTPUT_REPORT"] = report_path
        for key, style in (("OUTPUT_POINTS", "points"), ("OUTPUT_ELLIPSES", "ellipses")):
            if key in results:
                self.outputs.style(key, style)
        results.update({"SIGMA0": result.sigma0, "DOF": result.dof, "DEFECT": result.defect})
        return results

    def _pairs(self, parameters, context, problem):
        """(pairs (P, 2) point indices, relation (P,)) for the relative ellipses: the pairs of
        RELATIVE_PAIRS ("chosen"), then those connected by an active observation with an adjusted
        point ("observed"); (None, None) when the output is not asked for."""
        chosen = engine_errors(lambda: parse_pairs(self.parameterAsString(parameters, "RELATIVE_PAIRS", context)))
        if not self.outputs.wanted("OUTPUT_RELATIVE_ELLIPSES"):
            if chosen:
                raise QgsProcessingException(self.tr(
                    "RELATIVE_PAIRS: the relative precision of the chosen pairs needs the relative error "
                    "ellipses output (OUTPUT_RELATIVE_ELLIPSES)"))
            return None, None
        c_pairs = chosen_pairs(self, chosen, problem.point_ids)
        o = problem.observations
        ends = np.stack([o.station, o.target], axis=1)[o.active]
        ends = np.unique(np.sort(ends, axis=1), axis=0)
        adjusted = problem.unknown.any(axis=1)
        ends = ends[(ends[:, 0] != ends[:, 1]) & adjusted[ends].any(axis=1)]
        known = {tuple(sorted(p)) for p in c_pairs.tolist()}
        ends = np.array([p for p in ends.tolist() if tuple(p) not in known], dtype=np.int64).reshape(-1, 2)
        pairs = np.r_[c_pairs, ends]
        relation = np.r_[np.full(len(c_pairs), "chosen"), np.full(len(ends), "observed")].astype(object)
        return pairs, relation
