"""The Observations dock: the observations of the last adjustment with their residuals, a
checkbox each; switching them (one checkbox, or the selected features of a residual or
measurement layer) runs the sequential update in a background task and rewrites the output
layers in place."""
import os

import numpy as np
from qgis.core import Qgis, QgsApplication, QgsExpression, QgsMessageLog, QgsProject, QgsTask, QgsVectorLayer
from qgis.gui import QgsDockWidget
from qgis.PyQt.QtCore import (QAbstractTableModel, QItemSelection, QItemSelectionModel, QModelIndex, Qt, QTimer,
                              pyqtSignal)
from qgis.PyQt.QtWidgets import (QCheckBox, QFileDialog, QHBoxLayout, QHeaderView, QLabel, QLineEdit,
                                 QPushButton, QSpinBox, QTableView, QVBoxLayout, QWidget)

from ..layers.block_layers import STATE_FILTER, block_output_columns
from ..engine.errors import AdjustmentError
from ..engine.sequential.nonlinearity import AUTO_TOLERANCE
from ..engine.problem.keys import control_keys_of, geodetic_keys_of, measurement_keys
from ..layers.geopackage import GeoPackageWriteError
from .layer_sync import ROLES, file_targets, reload_layer, sync_layer, update_file_layer

SORT_ROLE = Qt.ItemDataRole.UserRole + 1
ROLE_PROPERTY = "seqadjust/role"
STATE_PROPERTY = "seqadjust/state"
REPORT_PROPERTY = "seqadjust/report"


class ObservationModel(QAbstractTableModel):
    """Rows of an engine.sequential.session.ObservationList, sorted and filtered by numpy (a
    QSortFilterProxyModel sorts through one Python call per comparison: seconds on a block of
    hundreds of thousands of observations); the checkbox asks for a switch (signal ``toggled``)
    instead of changing the row: the row changes when the update is done."""
    COLUMNS = ("Active", "Key", "Kind", "Residual", "Unit", "w", "Flag")
    toggled = pyqtSignal(str, bool)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.obs = None
        self.enabled = True
        self.order = np.zeros(0, dtype=np.int64)     # the observations shown, in their order
        self.sort_column, self.sort_order = 5, Qt.SortOrder.DescendingOrder
        self.filter_text = ""
        self._keys_lower = None

    def set_observations(self, obs):
        """Show ``obs`` (the same sort and filter as before)."""
        self.beginResetModel()
        self.obs = obs
        self._keys_lower = None          # made when a filter needs it
        self.order = self._arranged()
        self.endResetModel()

    def set_filter(self, text):
        """Show the observations whose key contains ``text`` (any case)."""
        self.beginResetModel()
        self.filter_text = text or ""
        self.order = self._arranged()
        self.endResetModel()

    def sort(self, column, order=Qt.SortOrder.AscendingOrder):
        self.layoutAboutToBeChanged.emit()
        self.sort_column, self.sort_order = column, order
        self.order = self._arranged()
        self.layoutChanged.emit()

    def _arranged(self):
        """The rows to show: those matching the filter, stably sorted by the sort column."""
        if self.obs is None:
            return np.zeros(0, dtype=np.int64)
        rows = np.arange(len(self.obs.key))
        if self.filter_text:
            if self._keys_lower is None:
                self._keys_lower = np.char.lower(np.asarray(self.obs.key).astype(str))
            rows = rows[np.char.find(self._keys_lower, self.filter_text.lower()) >= 0]
        keys = self._sort_keys(self.sort_column)[rows]
        descending = self.sort_order == Qt.SortOrder.DescendingOrder
        if keys.dtype.kind == "f":
            by = np.argsort(-keys if descending else keys, kind="stable")
        else:
            by = np.argsort(keys, kind="stable")
            by = by[::-1] if descending else by
        return rows[by]

    def _sort_keys(self, column):
        """One sort value per observation for ``column`` (numbers: |value|, NaN last)."""
        o = self.obs
        if column == 0:
            return np.asarray(o.active, dtype=float)
        if column in (3, 5):
            v = np.abs(np.asarray(o.residual if column == 3 else o.w, dtype=float))
            return np.where(np.isfinite(v), v, -1.0)
        values = {1: o.key, 2: o.kind, 4: o.unit, 6: o.flag}[column]
        if values is None:
            return np.zeros(len(o.key), dtype=str)
        return np.array(["" if v is None else str(v) for v in np.asarray(values, dtype=object).tolist()])

    def rowCount(self, parent=QModelIndex()):  # noqa: N802
        return 0 if parent.isValid() else len(self.order)

    def columnCount(self, parent=QModelIndex()):  # noqa: N802
        return len(self.COLUMNS)

    def headerData(self, section, orientation, role=Qt.ItemDataRole.DisplayRole):  # noqa: N802
        if orientation == Qt.Orientation.Horizontal and role == Qt.ItemDataRole.DisplayRole:
            return self.COLUMNS[section]
        return None

    def data(self, index, role=Qt.ItemDataRole.DisplayRole):
        if not index.isValid() or self.obs is None or index.row() >= len(self.order):
            return None
        i, c = int(self.order[index.row()]), index.column()
        o = self.obs
        if c == 0 and role == Qt.ItemDataRole.CheckStateRole:
            return Qt.CheckState.Checked if o.active[i] else Qt.CheckState.Unchecked
        if c == 0 and role == SORT_ROLE:
            return int(o.active[i])
        if c == 3 and role in (Qt.ItemDataRole.DisplayRole, SORT_ROLE):
            v = float(o.residual[i])
            if role == SORT_ROLE:
                return abs(v) if v == v else -1.0
            return "" if v != v else f"{v:.4g}"
        if c == 5 and role in (Qt.ItemDataRole.DisplayRole, SORT_ROLE):
            v = float(o.w[i])
            if role == SORT_ROLE:
                return abs(v) if v == v else -1.0
            return "" if v != v else f"{v:.2f}"
        if role in (Qt.ItemDataRole.DisplayRole, SORT_ROLE) and c in (1, 2, 4, 6):
            return str({1: o.key, 2: o.kind, 4: o.unit, 6: o.flag}[c][i] or "")
        if role == Qt.ItemDataRole.ToolTipRole and c == 1:       # the whole key, however narrow the column
            return str(o.key[i])
        return None

    def flags(self, index):
        f = Qt.ItemFlag.ItemIsEnabled | Qt.ItemFlag.ItemIsSelectable
        if index.column() == 0 and self.enabled:
            f |= Qt.ItemFlag.ItemIsUserCheckable
        return f

    def setData(self, index, value, role=Qt.ItemDataRole.EditRole):  # noqa: N802
        if index.column() != 0 or role != Qt.ItemDataRole.CheckStateRole or not self.enabled:
            return False
        self.toggled.emit(str(self.obs.key[int(self.order[index.row()])]), _checked(value))
        return False


def _checked(value):
    """A check state from a view (an enum member, or an int from older bindings)."""
    if isinstance(value, int) and not isinstance(value, Qt.CheckState):
        return value == 2
    return value == Qt.CheckState.Checked


class ObservationsDock(QgsDockWidget):
    """The panel. Works with and without an iface (tests drive it through its methods)."""
    updated = pyqtSignal(object)      # the UpdateReport of a finished update (None after loading)
    failed = pyqtSignal(str)

    def __init__(self, iface=None, parent=None):
        super().__init__(parent)
        self.iface = iface
        self.session = None
        self.layers = {}
        self._task = None
        self._pending_state = None
        self.last_snooping = None
        self.report_path = ""        # the report of the run whose layers the panel follows
        self._offered_for = None     # the session whose unsaved edits the message bar offered to save
        self.setObjectName("SeqAdjustObservations")
        self.setWindowTitle(self.tr("SeqAdjust observations"))
        body = QWidget(self)
        lay = QVBoxLayout(body)
        self.status = QLabel(self.tr("No adjustment: run the bundle block adjustment with an "
                                     "adjustment state output, or load a state file."))
        self.status.setWordWrap(True)
        lay.addWidget(self.status)
        # refusals and failures below the status, which keeps the adjustment's summary
        self.message = QLabel("")
        self.message.setWordWrap(True)
        self.message.setStyleSheet("color: #b00020")
        self.message.hide()
        lay.addWidget(self.message)
        # four short rows: the dock fits beside the map on a 1366 x 768 screen (about 330 px
        # wide), where five buttons in one row took 729 px
        self.load_button = QPushButton(self.tr("Load state..."))
        self.save_button = QPushButton(self.tr("Save state..."))
        self.off_button = QPushButton(self.tr("Selected off"))
        self.off_button.setToolTip(self.tr("Switch the observations of the selected features (or table rows) off"))
        self.on_button = QPushButton(self.tr("Selected on"))
        self.on_button.setToolTip(self.tr("Switch the observations of the selected features (or table rows) on"))
        self.snoop_button = QPushButton(self.tr("Eliminate blunders"))
        self.snoop_button.setToolTip(self.tr("Data snooping: switch off the observation with the largest "
                                             "|w| above the critical value, update, and again"))
        self.relinearize = QSpinBox()
        self.relinearize.setRange(-1, 20)
        self.relinearize.setSpecialValueText(self.tr("auto"))     # shown for -1
        self.relinearize.setValue(-1)
        self.relinearize.setToolTip(self.tr("Gauss-Newton iterations after each update, run after "
                                            "its linear result is shown (0: the linear sequential "
                                            "update only; auto: one, when its first step would move "
                                            "an unknown by over {} sigma)").format(AUTO_TOLERANCE))
        relinearize_label = QLabel(self.tr("Relinearize"))
        relinearize_label.setToolTip(self.relinearize.toolTip())
        self.drop = QCheckBox(self.tr("Drop undetermined"))
        self.drop.setToolTip(self.tr("Points an update leaves undetermined (too few active rays) leave "
                                     "the adjustment instead of refusing the update"))
        self.filter = QLineEdit()
        self.filter.setPlaceholderText(self.tr("Filter keys"))
        for widgets in ((self.load_button, self.save_button), (self.off_button, self.on_button),
                        (self.snoop_button, relinearize_label, self.relinearize), (self.drop, self.filter)):
            row = QHBoxLayout()
            for w in widgets:
                row.addWidget(w)
            lay.addLayout(row)
        self.model = ObservationModel(self)
        self.table = QTableView()
        self.table.setModel(self.model)
        self.table.setSortingEnabled(True)
        self.table.sortByColumn(5, Qt.SortOrder.DescendingOrder)      # largest |w| first
        self.table.setSelectionBehavior(QTableView.SelectionBehavior.SelectRows)
        # the key takes the width the other columns leave (it was cut at a fixed width)
        header = self.table.horizontalHeader()
        for column in range(len(ObservationModel.COLUMNS)):
            header.setSectionResizeMode(column, QHeaderView.ResizeMode.ResizeToContents)
        header.setSectionResizeMode(1, QHeaderView.ResizeMode.Stretch)
        lay.addWidget(self.table)
        self._syncing = False        # a selection being passed between the table and the map
        self._watched = []           # residual layers whose selection the table follows
        self.table.selectionModel().selectionChanged.connect(self._rows_selected)
        self.setWidget(body)
        self.filter.textChanged.connect(self.model.set_filter)
        self.model.toggled.connect(lambda key, on: self.switch([], [key]) if on else self.switch([key], []))
        self.load_button.clicked.connect(self._choose_state)
        self.save_button.clicked.connect(self._save_state)
        self.off_button.clicked.connect(lambda: self.switch_selected(False))
        self.on_button.clicked.connect(lambda: self.switch_selected(True))
        self.snoop_button.clicked.connect(self.eliminate_blunders)
        QgsProject.instance().layersAdded.connect(self._watch_layers)
        self._set_busy(False)

    # -- state -----------------------------------------------------------------------------------
    @property
    def busy(self):
        return self._task is not None

    def load_state(self, path):
        """Restore the adjustment of state file ``path`` (background task) and link the layers
        of the project that are its outputs."""
        from ..engine.sequential.session import AdjustmentSession
        targets = file_targets(self._find_layers(path))
        self._run(self.tr("SeqAdjust: restoring {}").format(os.path.basename(path)),
                  lambda task: self._with_content(AdjustmentSession(path), None, targets), self._loaded)

    def _loaded(self, payload):
        self.session = payload[0]
        self.layers = self._find_layers(self.session.path)
        reports = [str(lyr.customProperty(REPORT_PROPERTY) or "") for ls in self.layers.values() for lyr in ls]
        self.report_path = next((r for r in reports if r and os.path.exists(r)), "")
        self._follow_selection()
        self._show(*payload[1:])

    # -- selection between the table and the map ------------------------------------------------------
    def _residual_layers(self):
        return [lyr for lyr in self.layers.get("residuals", []) if "key" in lyr.fields().names()]

    def _follow_selection(self):
        """The table follows the selection of the residual layers (and they follow the table's)."""
        for layer in self._watched:
            try:
                layer.selectionChanged.disconnect(self._features_selected)
            except (TypeError, RuntimeError):
                pass
        self._watched = self._residual_layers()
        for layer in self._watched:
            layer.selectionChanged.connect(self._features_selected)

    def _rows_selected(self, *_):
        """Rows selected in the table: their features selected in the residual layers, the map
        zoomed to them."""
        if self._syncing or self.model.obs is None:
            return
        rows = sorted({i.row() for i in self.table.selectionModel().selectedRows()})
        keys = [str(self.model.obs.key[int(self.model.order[r])]) for r in rows if r < len(self.model.order)]
        self._syncing = True
        try:
            for layer in self._residual_layers():
                if keys:
                    layer.selectByExpression("\"key\" IN ({})".format(", ".join(QgsExpression.quotedString(k)
                                                                               for k in keys)))
                else:
                    layer.removeSelection()
                if keys and self.iface is not None and layer.selectedFeatureCount():
                    self.iface.mapCanvas().zoomToSelected(layer)
        finally:
            self._syncing = False

    def _features_selected(self, *_):
        """Features selected on the map (a residual layer): their rows selected in the table."""
        layer = self.sender()
        if self._syncing or self.model.obs is None or not isinstance(layer, QgsVectorLayer):
            return
        keys = feature_keys(layer, layer.selectedFeatures())
        shown = np.asarray(self.model.obs.key)[self.model.order]
        rows = np.flatnonzero(np.isin(shown.astype(str), np.asarray(keys, dtype=str))) if keys else []
        selection = QItemSelection()
        last = self.model.columnCount() - 1
        for r in rows:
            selection.select(self.model.index(int(r), 0), self.model.index(int(r), last))
        self._syncing = True
        try:
            self.table.selectionModel().select(
                selection, QItemSelectionModel.SelectionFlag.ClearAndSelect | QItemSelectionModel.SelectionFlag.Rows)
            if len(rows):
                self.table.scrollTo(self.model.index(int(rows[0]), 0))
        finally:
            self._syncing = False

    def switch(self, off=(), on=()):
        """Switch observations (keys) off / on: a sequential update in a background task."""
        if self.session is None:
            self._fail(self.tr("No adjustment loaded"))
            return
        if self.busy:
            self._fail(self.tr("An update is still running"))
            return
        off, on = list(off), list(on)
        relin, drop = self.relinearize.value(), self.drop.isChecked()
        session = self.session
        targets = file_targets(self.layers)
        report_file = self.report_path

        def work(task):
            # the linear update first, shown at once; Gauss-Newton iterations (RELINEARIZE) after it
            report = session.switch(off, on, relinearize=0, drop_undetermined=drop)
            if relin < 0 and report.method == "sequential":
                report.step_in_sigmas = session.relinearization_step()
            return self._with_content(session, report, targets, report_file)

        def done(payload):
            self._show(*payload[1:])
            rep = payload[2]
            step = rep.step_in_sigmas
            if rep.method == "sequential" and (relin > 0 or (relin < 0 and (step is None or step > AUTO_TOLERANCE))):
                self._refine(session, max(relin, 1), targets)
        self._run(self.tr("SeqAdjust: switching {} off, {} on").format(len(off), len(on)), work, done)

    def _refine(self, session, iterations, targets):
        """Gauss-Newton iterations from the linear update just shown, in the background; the
        layers and the table follow again when they are done."""
        report_file = self.report_path

        def work(task):
            return self._with_content(session, session.relinearize(iterations), targets, report_file)
        self._run(self.tr("SeqAdjust: relinearizing"), work, lambda payload: self._show(*payload[1:]),
                  status=self.status.text() + self.tr("; relinearizing..."))

    def eliminate_blunders(self):
        """Data snooping on the panel's adjustment in a background task; the layers follow."""
        if self.session is None or self.busy:
            self._fail(self.tr("No adjustment loaded") if self.session is None
                       else self.tr("An update is still running"))
            return
        session = self.session
        targets = file_targets(self.layers)
        report_file = self.report_path

        def work(task):
            report = session.snoop()
            self.last_snooping = report
            return self._with_content(session, None, targets, report_file)

        def done(payload):
            rep = self.last_snooping
            self._show(*payload[1:])
            self.status.setText(self.status.text() + self.tr("; data snooping: {} rejected ({})").format(
                len(rep.rejections), rep.stopped))
        self._run(self.tr("SeqAdjust: data snooping"), work, done)

    def switch_selected(self, active, layer=None):
        """Switch the observations of the selected features of ``layer`` (default: the active
        layer): a residual layer (field key), image measurements (photo_id, point_id), control
        (point_id) or geodetic observations (obs_id)."""
        if layer is None and self.iface is not None:
            layer = self.iface.activeLayer()
        if not isinstance(layer, QgsVectorLayer) or not layer.selectedFeatureCount():
            self._fail(self.tr("Select features of a residual, measurement, control or geodetic layer first"))
            return
        keys = feature_keys(layer, layer.selectedFeatures())
        if not keys:
            self._fail(self.tr("Layer {} has no key, photo_id/point_id, point_id or obs_id field").format(layer.name()))
            return
        self.switch([] if active else keys, keys if active else [])

    # -- background work ------------------------------------------------------------------------------
    def _with_content(self, session, report=None, targets=(), report_file=""):
        """(session, layer content, report, the ids of the layers written here, the observation
        list): the content computed in the task (statistics included), and the
        GeoPackage layers among ``targets`` (see file_targets) rewritten in their files here too,
        so that the main thread only reloads them and refreshes the table; a layer that could not
        be written here is written on the main thread. The run's report ``report_file`` is
        written anew after edits, so that it says what the layers show."""
        s = session.settings
        content, _ = block_output_columns(session.problem, session.result, float(s.get("confidence", 0.95)),
                                          float(s.get("ellipse_scale", 1.0)) or 1.0, session.quality_rows())
        written = set()
        for role, layer_id, path, name in targets:
            columns, geometries = content[role]
            try:
                update_file_layer(path, name, role, columns, geometries)
                written.add(layer_id)
            except GeoPackageWriteError as exc:
                QgsMessageLog.logMessage(f"{exc}; written through QGIS instead", "SeqAdjust")
        if report_file and session.unsaved:
            try:
                html = session.report_html(self.tr("SeqAdjust: {} after edits in the Observations panel").format(
                    os.path.basename(session.path)))
                with open(report_file + ".part", "w", encoding="utf-8") as fh:
                    fh.write(html)
                os.replace(report_file + ".part", report_file)
            except OSError as exc:
                QgsMessageLog.logMessage(f"{report_file}: the report could not be written anew: {exc}", "SeqAdjust")
        return session, content, report, written, session.observations()

    def _run(self, description, work, done, status=None):
        def finished(exception, result=None):
            self._task = None
            self._set_busy(False)
            if exception is not None:
                self._fail(str(exception) if isinstance(exception, AdjustmentError)
                           else self.tr("Update failed: {}").format(exception))
                return
            done(result)
        self._task = QgsTask.fromFunction(description, work, on_finished=finished)
        self._set_busy(True, status)
        QgsApplication.taskManager().addTask(self._task)

    def _set_busy(self, busy, status=None):
        self.model.enabled = not busy
        for b in (self.load_button, self.save_button, self.off_button, self.on_button, self.snoop_button):
            b.setEnabled(not busy)
        if busy:
            self.status.setText(status or self.tr("Updating..."))
            self.message.hide()

    def _show(self, content, report, written=None, observations=None):
        problems = []
        for role, layers in self.layers.items():
            columns, geometries = content[role]
            for layer in layers:
                if written is not None and layer.id() in written:
                    if layer.isEditable():      # editing began while the task wrote the file
                        problems.append(self.tr("layer {} is being edited: its file holds the update, "
                                                "reload it after the edits").format(layer.name()))
                    else:
                        reload_layer(layer)
                    continue
                msg = sync_layer(layer, role, columns, geometries)
                if msg:
                    problems.append(msg)
        self.model.set_observations(observations if observations is not None else self.session.observations())
        res = self.session.result
        text = self.tr("{}: sigma0 {:.4f}, {} degrees of freedom").format(
            os.path.basename(self.session.path), res.sigma0, res.dof)
        if report is not None:
            text += self.tr("; last update: {} ({:.3f} s)").format(report.method, report.seconds)
            if report.relinearized:
                text += self.tr(", {} Gauss-Newton iteration(s)").format(report.relinearized)
            if report.step_in_sigmas is not None:
                text += self.tr("; next Gauss-Newton step {:.2g} sigma").format(report.step_in_sigmas)
            for label, pts in (("left", report.left_points), ("dropped", report.dropped_points)):
                if pts:
                    text += self.tr("; points {}: {}").format(label, ", ".join(pts[:10]))
        if not any(self.layers.values()):
            text += self.tr(" (no output layers of this state in the project)")
        if self.session.unsaved:
            text += self.tr("; edits not saved in the state file (Save state...)")
            self._offer_saving()
        self.setWindowTitle(self.tr("SeqAdjust observations") + (" *" if self.session.unsaved else ""))
        self.status.setText(text + ("\n" + "\n".join(problems) if problems else ""))
        self.updated.emit(report)

    def _fail(self, message):
        self.message.setText(message)
        self.message.show()
        QgsMessageLog.logMessage(message, "SeqAdjust")
        if self.iface is not None:
            self.iface.messageBar().pushWarning("SeqAdjust", message)
        self.failed.emit(message)

    # -- layers of the project -------------------------------------------------------------------------
    def _find_layers(self, path):
        found = {role: [] for role in ROLES}
        target = os.path.abspath(path)
        for layer in QgsProject.instance().mapLayers().values():
            role = layer.customProperty(ROLE_PROPERTY)
            state = layer.customProperty(STATE_PROPERTY)
            if role in found and state and os.path.abspath(str(state)) == target:
                found[role].append(layer)
        return found

    def _watch_layers(self, layers):
        """Outputs are tagged after they join the project: watch their properties; the newest
        state tagged on a loaded output becomes the panel's adjustment."""
        for layer in layers:
            if isinstance(layer, QgsVectorLayer):
                layer.customPropertyChanged.connect(lambda key, lyr=layer: self._tagged(lyr, key))

    def _tagged(self, layer, key):
        if key != STATE_PROPERTY:
            return
        state = layer.customProperty(STATE_PROPERTY)
        if state and os.path.exists(str(state)) and (self.session is None or
                                                      os.path.abspath(str(state)) != os.path.abspath(self.session.path)):
            if self._pending_state is None:   # the other outputs of the run are tagged next
                QTimer.singleShot(0, self._load_pending)
            self._pending_state = str(state)

    def _load_pending(self):
        path, self._pending_state = self._pending_state, None
        if path and not self.busy:
            if self.iface is not None:
                self.show()
            self.load_state(path)

    def _choose_state(self):
        path, _ = QFileDialog.getOpenFileName(self, self.tr("Adjustment state"), "", STATE_FILTER)
        if path:
            self.load_state(path)

    def _offer_saving(self):
        """Once after the state was read or saved: a message above the map with a button that
        saves the edits."""
        if self.iface is None or self._offered_for is self.session:
            return
        self._offered_for = self.session
        bar = self.iface.messageBar()
        item = bar.createMessage(self.tr("SeqAdjust"), self.tr("{}: the edits are not in the state file yet").format(
            os.path.basename(self.session.path)))
        button = QPushButton(self.tr("Save state..."), item)
        button.clicked.connect(self._save_state)
        item.layout().addWidget(button)
        bar.pushWidget(item, Qgis.Info if hasattr(Qgis, "Info") else Qgis.MessageLevel.Info)

    def _save_state(self):
        if self.session is None:
            return
        path, _ = QFileDialog.getSaveFileName(self, self.tr("Save adjustment state"), self.session.path, STATE_FILTER)
        if path:
            self.save_state(path if path.endswith(".seqstate") else path + ".seqstate")

    def save_state(self, path):
        """Write the session's state to ``path`` (then the session's file): the edits are saved."""
        try:
            self.session.save(path)
        except (OSError, AdjustmentError) as exc:
            self._fail(self.tr("The state could not be saved: {}").format(exc))
            return
        self.setWindowTitle(self.tr("SeqAdjust observations"))
        self._offered_for = None
        text = self.status.text().replace(self.tr("; edits not saved in the state file (Save state...)"), "")
        self.status.setText(text + self.tr("; state saved to {}").format(os.path.basename(path)))

    def unload(self):
        try:
            QgsProject.instance().layersAdded.disconnect(self._watch_layers)
        except TypeError:
            pass
        self.layers = {}
        self._follow_selection()        # no layer followed any more


def feature_keys(layer, features):
    """Observation keys of ``features`` of ``layer``, from whichever id fields it has."""
    names = layer.fields().names()
    keys = []
    for f in features:
        if "key" in names and f["key"]:
            keys.append(str(f["key"]))
        elif "photo_id" in names and "point_id" in names and f["photo_id"] and f["point_id"]:
            keys.append(str(measurement_keys([str(f["photo_id"]).strip()], [str(f["point_id"]).strip()])[0]))
        elif "obs_id" in names and f["obs_id"]:
            keys.append(str(geodetic_keys_of([str(f["obs_id"]).strip()])[0]))
        elif "point_id" in names and f["point_id"]:
            keys.append(str(control_keys_of([str(f["point_id"]).strip()])[0]))
    return keys
