"""seqadjust:updateadjustment - switch observations of an adjusted block on or off sequentially."""
import os
import time

from qgis.core import (QgsCoordinateReferenceSystem, QgsProcessingException,
                       QgsProcessingOutputNumber, QgsProcessingOutputString,
                       QgsProcessingParameterBoolean, QgsProcessingParameterFeatureSource,
                       QgsProcessingParameterFile, QgsProcessingParameterNumber,
                       QgsProcessingParameterString)

from ..engine.sequential.extend import additions_from_tables
from ..engine.problem.keys import ActiveFlags, apply_keys, changes, flags_from_tables, parse_keys
from ..engine.solve.solver import SolverOptions
from ..engine.files.state_file import load_state, state_problem, state_settings
from ..engine.sequential.restore import restore
from ..engine.sequential.block import SequentialBlock
from .base import EngineFeedback, SeqAdjustAlgorithm, engine_errors, explained
from .block_adjustment import CONTROL_FIELDS, GEODETIC_FIELDS, MEASUREMENT_FIELDS, PHOTO_FIELDS
from .block_outputs import add_block_outputs, default_state, run_label, write_block_outputs, write_covariance, write_state
from .quality_parameters import QUALITY_HELP, add_quality_parameters, quality, quality_options
from ..layers.compat import FLAG_ADVANCED, NUMBER_INTEGER, SOURCE_VECTOR

# what an update reads from the edited layers: ids, values (checked; those of new rows taken),
# sigmas and kinds of new rows, the active flags
EDITED_FIELDS = {
    "PHOTOS": PHOTO_FIELDS,
    "MEASUREMENTS": MEASUREMENT_FIELDS,
    "CONTROL": CONTROL_FIELDS,
    "GEODETIC": [f for f in GEODETIC_FIELDS if f[0] in ("obs_id", "value", "active")]}

HELP = """<p>Switches observations of an adjusted block off or on and updates the solution and its
precision sequentially (a low-rank update of the factorized normal equations), without a new
adjustment from the approximations.</p>
<h3>Inputs</h3>
<ul><li><b>Adjustment state</b>: the state file written by <i>Bundle block adjustment</i> (or by
an earlier update). It holds every observation, so nothing else is needed.</li>
<li><b>Image measurements / Ground control / Geodetic observations</b> (optional): the input
layers as you edited them; their <i>active</i> fields decide what is switched (rows are matched by
photo_id/point_id, point_id and obs_id; values must be those of the adjustment). New rows of
image measurements (existing photos; existing or new points) and of control on measured points
join the adjustment by the same sequential update, in the units and with the default sigmas of
the adjustment. New geodetic observations need a new adjustment.</li>
<li><b>Photos</b> (optional): photos that the adjustment does not have join with their
measurements: oriented first by resection on the adjusted points (from the approximate
orientation given), then added to the factorized system (at least 3 adjusted points in each).</li>
<li><b>Switch off / Switch on</b>: observation keys, separated by commas or line breaks, as in
the <i>key</i> field of the residual layer: <code>photo_id/point_id</code> for an image
measurement, <code>GCP:point_id</code> for a control point, the <code>obs_id</code> of a
geodetic observation. They apply after the layers.</li>
<li><b>Relinearize</b>: Gauss-Newton iterations after the linear update (default 1), so that the
result equals a new adjustment; 0 gives the pure sequential linear update.</li>
<li><b>Drop undetermined points</b>: a removal that leaves a point undetermined is refused unless
this is set; then the point leaves the adjustment with its last observations.</li></ul>
<p>Outputs are those of the bundle block adjustment, with the frame, CRS, ellipse confidence and
enlargement of the state, and a new state for the next update. Geodetic observations are
switched sequentially too; changes that alter the geodetic networks themselves (an observation
joining two of them), control of network points, and additions to blocks with networks are
computed by a re-adjustment from the current solution; the log says which way each update
went.</p>"""


class UpdateAdjustmentAlgorithm(SeqAdjustAlgorithm):
    HELP_SECTION = "Sequential updates"

    def name(self):
        return "updateadjustment"

    def displayName(self):  # noqa: N802
        return self.tr("Update adjustment sequentially")

    def group(self):
        return self.tr("Photogrammetry")

    def groupId(self):  # noqa: N802
        return "photogrammetry"

    def shortDescription(self):  # noqa: N802
        return self.tr("Switches observations on or off and updates the adjusted block and its "
                       "precision without a new adjustment.")

    def shortHelpString(self):  # noqa: N802
        return self.help_html(HELP + QUALITY_HELP)

    def initAlgorithm(self, config=None):  # noqa: N802
        self.addParameter(QgsProcessingParameterFile(
            "STATE", self.tr("Adjustment state"), extension="seqstate"))
        for name, desc in (("PHOTOS", "Photos (new photos join with their approximate orientation)"),
                           ("MEASUREMENTS", "Image measurements (edited active field)"),
                           ("CONTROL", "Ground control (edited active field)"),
                           ("GEODETIC", "Geodetic observations (edited active field)")):
            self.addParameter(QgsProcessingParameterFeatureSource(
                name, self.tr(desc), [SOURCE_VECTOR], optional=True))
        self.addParameter(QgsProcessingParameterString(
            "DEACTIVATE", self.tr("Switch off (keys: photo_id/point_id, GCP:point_id, obs_id)"),
            multiLine=True, optional=True))
        self.addParameter(QgsProcessingParameterString(
            "ACTIVATE", self.tr("Switch on (keys)"), multiLine=True, optional=True))
        self.addParameter(explained(QgsProcessingParameterNumber(
            "RELINEARIZE", self.tr("Gauss-Newton iterations after the update (-1: auto)"),
            NUMBER_INTEGER, defaultValue=1, minValue=-1, maxValue=50),
            self.tr("-1: one, only when its first step would move an unknown by over 0.05 sigma")))
        p = QgsProcessingParameterBoolean(
            "DROP_UNDETERMINED", self.tr("Drop points left undetermined by a removal"), defaultValue=False)
        p.setFlags(p.flags() | FLAG_ADVANCED)
        self.addParameter(p)
        for key, fields in EDITED_FIELDS.items():
            self.add_fields(key, fields)
        add_quality_parameters(self)
        add_block_outputs(self)
        self.addOutput(QgsProcessingOutputString("UPDATE_METHOD", self.tr("How the update was computed")))
        for name, desc in (("SWITCHED_OFF", "Observations switched off"),
                           ("SWITCHED_ON", "Observations switched on"),
                           ("ADDED", "New observations added"),
                           ("ADDED_PHOTOS", "New photos added")):
            self.addOutput(QgsProcessingOutputNumber(name, self.tr(desc)))

    def default_outputs(self, plan):
        default_state(plan)

    def process(self, parameters, context, feedback):
        t0 = time.perf_counter()
        path = self.parameterAsFile(parameters, "STATE", context)
        if not path:
            raise QgsProcessingException(self.tr("STATE: no state file given"))
        data = engine_errors(lambda: load_state(path))
        settings = state_settings(data)
        problem = engine_errors(lambda: state_problem(data))
        flags = ActiveFlags.of(problem)
        tables = {key.lower(): self.read_table(parameters, context, feedback, key, [k for k, _ in fields],
                                               geometry_xyz=key in ("CONTROL", "PHOTOS"))
                  for key, fields in EDITED_FIELDS.items()}
        new_meas, new_ctrl = engine_errors(lambda: flags_from_tables(
            problem, flags, tables["measurements"], tables["control"], tables["geodetic"]))
        new_rays, new_control, new_photos = engine_errors(lambda: additions_from_tables(
            problem, settings, tables["measurements"], new_meas, tables["control"], new_ctrl,
            tables["photos"]))
        n_photos = 0 if new_photos is None else len(new_photos.ids)
        n_added = len(new_meas) + len(new_ctrl)
        if n_added or n_photos:
            feedback.pushInfo(self.tr("{} new photo(s), {} new image measurement(s) and {} new control "
                                      "point(s) in the layers: they join the adjustment").format(
                                          n_photos, len(new_meas), len(new_ctrl)))
        off = parse_keys(self.parameterAsString(parameters, "DEACTIVATE", context))
        on = parse_keys(self.parameterAsString(parameters, "ACTIVATE", context))
        both = sorted(set(off) & set(on))
        if both:
            raise QgsProcessingException(self.tr("Keys both to switch off and on: {}").format(", ".join(both[:10])))
        for keys, active, name, state in ((off, False, "DEACTIVATE", "off"), (on, True, "ACTIVATE", "on")):
            unchanged = engine_errors(lambda: apply_keys(problem, flags, keys, active, name))
            if unchanged:
                feedback.pushInfo(self.tr("{}: already {}, nothing to do: {}").format(
                    name, state, ", ".join(unchanged[:20]) + (" ..." if len(unchanged) > 20 else "")))
        todo = changes(problem, flags)
        n_off = sum(len(v) for k, v in todo.items() if k.endswith("_off"))
        n_on = sum(len(v) for k, v in todo.items() if k.endswith("_on"))
        feedback.pushInfo(self.tr("{} observation(s) to switch off, {} to switch on").format(n_off, n_on))
        feedback.setProgress(5)

        options = SolverOptions.from_settings(settings)
        fb = EngineFeedback(feedback, 5, 40)
        feedback.pushInfo(self.tr("Restoring the factorized adjustment from the state"))
        seq = engine_errors(lambda: restore(problem, data, options, fb.progress, fb.is_cancelled))
        fb.progress(1.0, self.tr("Restored: sigma0 = {:.4f}").format(seq.sigma0))
        t_restore = time.perf_counter()
        if n_added or n_photos:
            added = engine_errors(lambda: seq.add(rays=new_rays, control=new_control, photos=new_photos))
            feedback.pushInfo(self.tr("Additions: {}").format(added.method + (f" ({added.reason})"
                                                                             if added.reason else "")))
            if added.dropped_points:
                feedback.pushInfo(self.tr("New points not determined yet (seen in one photo), waiting "
                                          "outside the adjustment: {}").format(", ".join(added.dropped_points[:30])))
        if feedback.isCanceled():
            raise QgsProcessingException(self.tr("Cancelled"))
        relinearize = self.parameterAsInt(parameters, "RELINEARIZE", context)
        report = engine_errors(lambda: seq.update(
            **todo, relinearize="auto" if relinearize < 0 else relinearize,
            drop_undetermined=self.parameterAsBool(parameters, "DROP_UNDETERMINED", context)))
        t_update = time.perf_counter()
        feedback.setProgress(80)
        method = report.method + (f" ({report.reason})" if report.reason else "")
        feedback.pushInfo(self.tr("Update: {}, rank {}, {:.3f} s; {} relinearization iteration(s)").format(
            method, report.rank, report.seconds, report.relinearized))
        if report.step_in_sigmas is not None:
            feedback.pushInfo(self.tr("First Gauss-Newton step from the linear update: {:.3g} sigma at most").format(
                report.step_in_sigmas))
        for label, pts in (("left the adjustment", report.left_points),
                           ("dropped as undetermined", report.dropped_points)):
            if pts:
                feedback.pushInfo(self.tr("Points {}: {}").format(label, ", ".join(pts[:30])))
        result = seq.result()
        crs = QgsCoordinateReferenceSystem()
        if settings.get("crs_wkt"):
            crs = QgsCoordinateReferenceSystem.fromWkt(settings["crs_wkt"])
        confidence = float(settings.get("confidence", 0.95))
        scale = float(settings.get("ellipse_scale", 0.0))
        report_settings = [
            ("State", path), ("Frame", problem.frame.name), ("CRS", settings.get("crs_label", "")),
            ("Measurement units", settings.get("units", "")),
            ("Variance factor", options.variance_factor), ("Confidence of ellipse polygons", confidence),
            ("Switched off / on / added (photos)", f"{n_off} / {n_on} / {n_added} ({n_photos})"), ("Update", method),
            ("Rank of the update", report.rank), ("Relinearization iterations", report.relinearized)]
        wanted = quality_options(self, parameters, context)
        if not seq.statistics_current and (wanted.blunders != "off" or wanted.cross_validation):
            # additions without relinearization: the statistics need the new system factorized
            feedback.pushInfo(self.tr("Factorizing the system with the new observations for the statistics"))
            engine_errors(lambda: seq.relinearize("statistics", converge=True))
            result = seq.result()
        # the block to eliminate or cross-validate in: this one, or after variance components a
        # new one at their result; whichever it is, its state is the new state
        updated = result
        q = quality(self, parameters, context, feedback,
                    lambda r: seq if r is updated else SequentialBlock(seq.problem, r, options),
                    result, seq.problem, options)
        result = q.result
        if q.block is not None:
            seq = q.block
        elif q.vce is not None:
            seq = SequentialBlock(seq.problem, result, options)
        results = write_block_outputs(
            self, parameters, context, feedback, seq.problem, result, crs, confidence, scale,
            report_settings + q.settings, {"restoring the state (engine)": t_restore - t0,
                                           "sequential update (engine)": t_update - t_restore},
            title="SeqAdjust sequential update", quality_=q, solve=seq.solve,
            run=run_label(os.path.splitext(os.path.basename(path))[0] + " updated"))
        results.update(write_covariance(self, parameters, context, feedback, seq.problem, result, seq.solve))
        results.update(write_state(self, parameters, context, feedback, seq.problem, seq.state(), settings))
        feedback.pushInfo(self.tr("sigma0 = {:.4f}, degrees of freedom = {}").format(result.sigma0, result.dof))
        results.update({"UPDATE_METHOD": report.method, "SWITCHED_OFF": n_off, "SWITCHED_ON": n_on,
                        "ADDED": n_added, "ADDED_PHOTOS": n_photos})
        return results
