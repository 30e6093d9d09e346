"""An adjustment restored from its state file, switched observation by observation (the
interactive use behind the Observations panel): keys, the list of observations with their
residuals, updates, saving the state again."""
import time
from dataclasses import dataclass, replace

import numpy as np

from ..geometry.geodetic import KINDS as GEODETIC_KINDS
from ..problem.keys import control_keys, geodetic_keys, photo_keys, ray_keys
from ..problem.model import KIND_CHECK, KIND_NAMES
from ..errors import InputError
from ..quality.critical import TEST_RULES
from ..quality.workflow import QualityOptions
from ..solve.solver import SolverOptions
from ..files.state_file import load_state, save_state, state_problem, state_settings
from .restore import restore


@dataclass
class ObservationList:
    """One row per observation: key, kind, residual size and its unit, active flag."""
    key: np.ndarray
    kind: np.ndarray
    residual: np.ndarray      # image: |v| (mm); control: |v| (m); geodetic: v in its unit
    unit: np.ndarray
    active: np.ndarray
    w: np.ndarray = None      # standardized residual (largest |w| of a ray / control point)
    flag: np.ndarray = None


class AdjustmentSession:
    """A :class:`engine.sequential.block.SequentialBlock` restored from ``path``."""

    def __init__(self, path):
        data = load_state(path)
        self.path = path
        self.settings = state_settings(data)
        problem = state_problem(data)
        self.options = SolverOptions.from_settings(self.settings)
        self.block = restore(problem, data, self.options)
        self._result = self.block.result()
        self._rows = self._stats = None
        # the levels of the tests: the state's rule and levels (a state written before the
        # family-wise rule has its per-test ALPHA only), the defaults otherwise
        rule = self.settings.get("test_rule", "per-test" if "alpha" in self.settings else "familywise")
        if rule not in TEST_RULES:
            raise InputError("STATE", f"settings: test_rule {rule!r}: one of {', '.join(TEST_RULES)}")
        alpha = float(self.settings.get("alpha", 0.001))
        if rule == "montecarlo":    # the panel keeps the level the Monte Carlo value gave
            rule, alpha = "per-test", float(self.settings.get("alpha_used", alpha))
        self.quality = QualityOptions(alpha=alpha, rule=rule,
                                      alpha_family=float(self.settings.get("alpha_family", 0.05)))
        self.rejected = {}          # residual row -> reason, of data snooping in this session
        self.unsaved = False        # edits since the state was read or saved

    def _active_row(self, i):
        """The active flag of residual row i (rays, control, geodetic, GNSS, IMU)."""
        p = self.problem
        for obs in (p.rays, p.control, p.geodetic, p.gnss, p.imu):
            n = 0 if obs is None else len(obs.active)
            if i < n:
                return bool(obs.active[i])
            i -= n
        raise IndexError("no such residual row")

    @property
    def problem(self):
        return self.block.problem

    @property
    def result(self):
        """The BlockResult of the current adjustment (after the last update)."""
        return self._result

    def observations(self):
        """The :class:`ObservationList` of the current adjustment."""
        p, res = self.problem, self._result
        k, g = len(p.rays.photo), len(p.control.point)
        image = np.linalg.norm(res.ray_residual, axis=1)
        control = np.linalg.norm(res.control_residual, axis=1)
        control[p.control.kind == KIND_CHECK] = np.nan   # not an observation
        keys = [ray_keys(p), control_keys(p)]
        kinds = [np.full(k, "image"), np.array(["control " + KIND_NAMES[c] for c in p.control.kind], dtype=str)]
        resid = [image, control]
        units = [np.full(k, "mm"), np.full(g, "m")]
        active = [p.rays.active, p.control.active]
        geo = p.geodetic
        if geo is not None:
            from ..files.output import geodetic_rows
            rows = geodetic_rows(p, res)
            keys.append(geodetic_keys(p))
            kinds.append(np.array([GEODETIC_KINDS[c] for c in geo.kind], dtype=str))
            resid.append(np.asarray(rows["residual"], dtype=float))
            units.append(np.asarray(rows["unit"], dtype=str))
            active.append(geo.active)
        for kind, unit, to_unit in (("gnss", "m", 1.0), ("imu", "deg", 180.0 / np.pi)):
            obs = getattr(p, kind)
            if obs is None:
                continue
            keys.append(photo_keys(p, kind))
            kinds.append(np.full(len(obs.photo), kind))
            resid.append(to_unit * np.linalg.norm(res.photo_residual[kind], axis=1))
            units.append(np.full(len(obs.photo), unit))
            active.append(obs.active)
        out = ObservationList(*(np.concatenate([np.asarray(a) for a in part]).astype(t) for part, t in (
            (keys, str), (kinds, str), (resid, float), (units, str), (active, bool))))
        rows = self.quality_rows()
        n = len(out.key)
        out.w = rows["w"] if rows is not None else np.full(n, np.nan)
        out.flag = rows["flag"] if rows is not None else np.full(n, "", dtype=object)
        return out

    def quality_rows(self):
        """engine.quality.statistics.observation_rows of the current adjustment (None when the
        statistics cannot be had without a new factorization: after additions)."""
        if not self.block.statistics_current:
            return None
        if self._rows is None:
            from ..quality.statistics import observation_rows, observation_statistics
            alpha = self.quality.test_alpha(self.problem)
            if self._stats is None:
                self._stats = observation_statistics(self.problem, self._result, alpha,
                                                     self.quality.power, self.quality.alpha_global)
            # rejected by data snooping and not switched on again since
            rejected = {i: why for i, why in self.rejected.items() if not self._active_row(i)}
            self._rows = observation_rows(self.problem, self._stats, alpha, rejected)
        return self._rows

    def switch(self, off=(), on=(), relinearize=1, drop_undetermined=False):
        """Switch the observations with keys ``off`` off and ``on`` on; an
        :class:`engine.sequential.block.UpdateReport`. Unknown keys: InputError; refused removals:
        UndeterminedError, nothing changed."""
        report = self.block.switch(off, on, relinearize=relinearize, drop_undetermined=drop_undetermined)
        self._result = self.block.result()
        self._rows = self._stats = None
        self.unsaved = True
        return report

    def relinearize(self, iterations=1):
        """Gauss-Newton iterations (a new factorization) from the current state: what
        ``switch``'s ``relinearize`` does, on its own (the panel shows the linear update first,
        then this); an UpdateReport."""
        t0 = time.perf_counter()
        report = self.block.relinearize(f"RELINEARIZE = {iterations}", iterations)
        report.seconds = time.perf_counter() - t0
        self._result = self.block.result()
        self._rows = self._stats = None
        self.unsaved = True
        return report

    def relinearization_step(self):
        """The first Gauss-Newton step a relinearization would take from the current solution,
        in standard deviations (engine.sequential.nonlinearity; None where not available)."""
        from .nonlinearity import relinearization_step
        return relinearization_step(self.block)

    def snoop(self, max_rejections=20):
        """Data snooping on the current adjustment (the engine's quality workflow,
        engine.quality.workflow), at the state's ALPHA; the
        :class:`engine.quality.snooping.SnoopingReport`."""
        from ..quality.snooping import rejected_rows
        from ..quality.workflow import assess_quality
        opts = replace(self.quality, blunders="eliminate", max_rejections=max_rejections)
        out = assess_quality(self.problem, self._result, opts, lambda result: self.block)
        self.rejected.update(rejected_rows(self.problem, out.snooping))
        self._result, self._stats, self._rows = out.result, out.stats, None
        self.unsaved = True
        return out.snooping

    def save(self, path):
        """Write the current state (for updateadjustment or a later session); the session is then
        that file's."""
        save_state(path, self.problem, self.block.state(), self.settings)
        self.path, self.unsaved = path, False

    def report_html(self, title):
        """The report (engine.files.report.block_report) of the current adjustment: the same
        sections as the adjustment's report, its statistics when they are current."""
        from ..files.output import control_rows, photo_rows, point_rows, residual_vectors
        from ..files.report import block_report, figures_section, statistics_sections
        from ..quality.statistics import all_w
        problem, result = self.problem, self._result
        points, photos, controls = point_rows(problem, result), photo_rows(problem, result), control_rows(problem, result)
        rows = self.quality_rows()
        extra = [] if rows is None else statistics_sections(problem, self._stats, rows,
                                                             self.quality.test_alpha(problem))
        segments, r_scale = residual_vectors(problem, result, 0.0, points)
        vectors = segments[:len(problem.rays.photo)][problem.rays.active]
        scale = float(self.settings.get("ellipse_scale", 1.0)) or 1.0
        extra.append(figures_section(problem, points, photos, controls,
                                     all_w(problem, self._stats) if rows is not None else [], scale, vectors,
                                     r_scale))
        settings = [("State file", self.path), ("Edits not yet saved in it", "yes" if self.unsaved else "no"),
                    ("Ellipse enlargement", scale)]
        return block_report(problem, result, points, photos, controls, settings, {}, title=title, extra=extra)
