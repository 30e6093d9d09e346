"""The Observations panel in a real QGIS (offscreen): it picks up the adjustment whose outputs are
loaded into the project, lists the observations, and a checkbox or the selected features switch
them in a background task; the loaded output layers then hold what updateadjustment computes for
the same switches (coordinates 0.1 mm, sigmas 0.1 %)."""
import time

import pytest

from conftest import layer_rows, planted_blunder
from test_algorithms import simulate
from test_update_algorithm import _switchable


def _wait(dock, what, timeout=120):
    from qgis.core import QgsApplication
    t0 = time.time()
    while not what():
        QgsApplication.processEvents()
        time.sleep(0.01)
        assert time.time() - t0 < timeout, "the panel's task did not finish"
    while dock.busy:
        QgsApplication.processEvents()


def _val(v):
    """A feature value, None for NULL (which may come as a null QVariant)."""
    from qgis.PyQt.QtCore import QVariant
    return None if v is None or (isinstance(v, QVariant) and v.isNull()) else v


def _features(layer, key):
    names = layer.fields().names()
    return {str(f[key]): {**{n: f[n] for n in names}, "_geom": f.geometry()} for f in layer.getFeatures()}


def _assert_layers_equal(layers, out):
    """The project's (panel-updated) layers against updateadjustment outputs."""
    pts = _features(layers["points"][0], "point_id")
    ref = {r["point_id"]: r for r in layer_rows(out["OUTPUT_POINTS"])[0]}
    live = {k: v for k, v in pts.items() if v["sx"] is not None}
    assert live.keys() == ref.keys()
    for pid, r in ref.items():
        for k in ("X", "Y", "Z"):
            assert abs(live[pid][k] - r[k]) < 1e-4, (pid, k)
        for k in ("sx", "sy", "sz", "ellipse_a"):
            assert abs(live[pid][k] / r[k] - 1) < 1e-3, (pid, k)
        assert abs(live[pid]["_geom"].constGet().z() - r["Z"]) < 1e-4
    ell = _features(layers["ellipses"][0], "point_id")
    for r in layer_rows(out["OUTPUT_ELLIPSES"])[0]:
        assert abs(ell[r["point_id"]]["_geom"].area() / r["_geom"].area() - 1) < 2e-3
    res = _features(layers["residuals"][0], "key")
    for r in layer_rows(out["OUTPUT_RESIDUALS"])[0]:
        assert bool(res[r["key"]]["active"]) == bool(r["active"]), r["key"]
        if _val(r["w"]) is not None:                 # the quality fields follow too
            assert abs(_val(res[r["key"]]["w"]) - r["w"]) < 1e-3, r["key"]
            assert res[r["key"]]["flag"] == r["flag"], r["key"]


@pytest.fixture
def loaded(qgis_app, tmp_path):
    """A simulated block adjusted with its outputs loaded into the project (as the Processing
    dialog does), and a panel that has picked it up."""
    import processing
    from qgis.core import QgsProcessingContext, QgsProcessingFeedback, QgsProject
    from seqadjust.plugin.observations_panel import ObservationsDock
    sim = simulate(lambda a, p: processing.run(a, p), tmp_path / "sim", STRIPS=2, PHOTOS_PER_STRIP=5,
                   POINTS_PER_PHOTO=25, SEED=6, CHECK_POINTS=3, CRS="EPSG:32632",
                   CENTRE="480000,5100000 [EPSG:32632]")
    project = QgsProject.instance()
    project.clear()
    dock = ObservationsDock(None)
    g = tmp_path / "adj.gpkg"
    params = {"CAMERAS": sim["OUTPUT_CAMERAS"], "PHOTOS": sim["OUTPUT_PHOTOS"],
              "MEASUREMENTS": sim["OUTPUT_MEASUREMENTS"], "CONTROL": sim["OUTPUT_CONTROL"],
              "OUTPUT_STATE": str(tmp_path / "adj.seqstate"), "OUTPUT_REPORT": str(tmp_path / "adj.html")}
    for key, table in (("OUTPUT_POINTS", "points"), ("OUTPUT_ELLIPSES", "ellipses"),
                       ("OUTPUT_PHOTOS", "photos"), ("OUTPUT_RESIDUALS", "residuals")):
        params[key] = f"ogr:dbname='{g}' table=\"{table}\" (geom)"
    ctx = QgsProcessingContext()
    ctx.setProject(project)
    base = processing.runAndLoadResults("seqadjust:blockadjustment", params,
                                        feedback=QgsProcessingFeedback(), context=ctx)
    _wait(dock, lambda: dock.session is not None)
    yield sim, dock, base, tmp_path
    dock.unload()
    project.clear()


def _update(tmp_path, state, name, off=(), on=()):
    import processing
    folder = tmp_path / name
    folder.mkdir()
    out = {k: str(folder / f"{k.lower()}.gpkg") for k in ("OUTPUT_POINTS", "OUTPUT_ELLIPSES",
                                                          "OUTPUT_PHOTOS", "OUTPUT_RESIDUALS")}
    return processing.run("seqadjust:updateadjustment", {"STATE": state, "DEACTIVATE": ",".join(off),
                                                          "ACTIVATE": ",".join(on), **out})


def test_panel_picks_up_the_adjustment_and_lists_its_observations(loaded):
    from qgis.PyQt.QtCore import Qt
    from seqadjust.plugin.observations_panel import SORT_ROLE
    sim, dock, base, _ = loaded
    assert {role: len(v) for role, v in dock.layers.items()} == {
        "points": 1, "ellipses": 1, "photos": 1, "residuals": 1}
    n_meas = len(layer_rows(sim["OUTPUT_MEASUREMENTS"])[0])
    n_ctrl = len(layer_rows(sim["OUTPUT_CONTROL"])[0])
    assert dock.model.rowCount() == n_meas + n_ctrl
    assert f"{base['SIGMA0']:.4f}" in dock.status.text()
    # sorted by |w| at first, as the residual layer's w
    ws = [dock.model.index(i, 5).data(SORT_ROLE) for i in range(5)]
    assert ws == sorted(ws, reverse=True)
    rows = layer_rows(base["OUTPUT_RESIDUALS"])[0]
    assert ws[0] == pytest.approx(max(abs(r["w"]) for r in rows if _val(r["w"]) is not None), rel=1e-9)
    # sorted by residual, largest first; the largest is the largest of the residual layer
    dock.table.sortByColumn(3, Qt.SortOrder.DescendingOrder)
    top = [dock.model.index(i, 3).data(SORT_ROLE) for i in range(5)]
    assert top == sorted(top, reverse=True)
    rows = layer_rows(base["OUTPUT_RESIDUALS"])[0]
    vmax = max((r["vx"] ** 2 + r["vy"] ** 2) ** 0.5 for r in rows if r["type"] == "image")
    assert top[0] >= vmax - 1e-12
    assert dock.model.index(0, 0).data(Qt.ItemDataRole.CheckStateRole) == Qt.CheckState.Checked


def test_checkbox_and_selected_features_update_the_layers_in_place(loaded):
    from qgis.PyQt.QtCore import Qt
    sim, dock, base, tmp_path = loaded
    keys = _switchable(sim, 3)
    # one checkbox
    dock.filter.setText(keys[0])
    assert dock.model.rowCount() == 1
    reports = []
    dock.updated.connect(reports.append)
    dock.model.setData(dock.model.index(0, 0), Qt.CheckState.Unchecked, Qt.ItemDataRole.CheckStateRole)
    assert dock.busy                       # in the background
    _wait(dock, lambda: reports)
    # the panel's default RELINEARIZE "auto": the linear update, kept (its next Gauss-Newton
    # step is far under 0.05 sigma)
    assert [(r.method, r.relinearized) for r in reports] == [("sequential", 0)]
    assert 0 <= reports[0].step_in_sigmas < 1e-3
    assert "next Gauss-Newton step" in dock.status.text()
    assert dock.model.index(0, 0).data(Qt.ItemDataRole.CheckStateRole) == Qt.CheckState.Unchecked
    _assert_layers_equal(dock.layers, _update(tmp_path, base["OUTPUT_STATE"], "one", off=keys[:1]))
    # selected features of the residual layer
    res = dock.layers["residuals"][0]
    res.selectByExpression(" OR ".join(f"\"key\" = '{k}'" for k in keys[1:]))
    assert res.selectedFeatureCount() == 2
    dock.relinearize.setValue(1)          # the linear update shown first, then one iteration
    dock.switch_selected(False, res)
    _wait(dock, lambda: len(reports) == 3)
    assert [r.relinearized for r in reports[1:]] == [0, 1]
    _assert_layers_equal(dock.layers, _update(tmp_path, base["OUTPUT_STATE"], "three", off=keys))
    # all back on: the first adjustment again
    res.selectByExpression(" OR ".join(f"\"key\" = '{k}'" for k in keys))
    dock.switch_selected(True, res)
    _wait(dock, lambda: len(reports) == 5)
    _assert_layers_equal(dock.layers, base)


def test_refused_switch_leaves_the_layers_as_they_were(loaded):
    sim, dock, base, tmp_path = loaded
    rows = layer_rows(sim["OUTPUT_MEASUREMENTS"])[0]
    control = {r["point_id"] for r in layer_rows(sim["OUTPUT_CONTROL"])[0]}
    count = {}
    for r in rows:
        count[r["point_id"]] = count.get(r["point_id"], 0) + 1
    pid = next(r["point_id"] for r in rows if r["point_id"] not in control and count[r["point_id"]] >= 3)
    mine = [f"{r['photo_id']}/{r['point_id']}" for r in rows if r["point_id"] == pid]
    errors = []
    dock.failed.connect(errors.append)
    dock.switch(off=mine[1:])
    _wait(dock, lambda: errors)
    assert f"point {pid} undetermined" in errors[0]
    _assert_layers_equal(dock.layers, base)
    # the panel still works afterwards
    reports = []
    dock.updated.connect(reports.append)
    dock.switch(off=mine[1:2])
    _wait(dock, lambda: reports)
    assert len(errors) == 1


def test_rows_and_features_select_each_other(loaded):
    """Rows selected in the table select their residual features on the map, and features
    selected on the map select their rows; a refusal leaves the status line's summary."""
    from qgis.PyQt.QtCore import QItemSelectionModel
    _, dock, _, _ = loaded
    layer = dock.layers["residuals"][0]
    flags = QItemSelectionModel.SelectionFlag.Select | QItemSelectionModel.SelectionFlag.Rows
    for r in (0, 3, 7):
        dock.table.selectionModel().select(dock.model.index(r, 0), flags)
    want = {dock.model.index(r, 1).data() for r in (0, 3, 7)}
    assert {str(f["key"]) for f in layer.selectedFeatures()} == want
    fids = sorted(f.id() for f in layer.getFeatures())[10:14]
    layer.selectByIds(fids)
    keys = {str(layer.getFeature(i)["key"]) for i in fids}
    rows = {i.row() for i in dock.table.selectionModel().selectedRows()}
    assert {dock.model.index(r, 1).data() for r in rows} == keys and len(rows) == len(keys)
    layer.removeSelection()
    assert not dock.table.selectionModel().selectedRows()
    # the key column takes the free width, and its tooltip the whole key
    from qgis.PyQt.QtCore import Qt
    from qgis.PyQt.QtWidgets import QHeaderView
    assert dock.table.horizontalHeader().sectionResizeMode(1) == QHeaderView.ResizeMode.Stretch
    assert dock.model.index(0, 1).data(Qt.ItemDataRole.ToolTipRole) == dock.model.index(0, 1).data()
    summary = dock.status.text()
    dock.switch_selected(False, layer)              # nothing selected: refused
    assert dock.status.text() == summary and "Select features" in dock.message.text()


def test_edits_mark_the_session_unsaved_renew_the_report_and_save_the_state(loaded):
    """After an edit in the panel the run's report says the edited adjustment (its sigma0), the
    panel says the state file does not hold the edits yet, and saving writes them: a state whose
    observation is off."""
    from engine.files.state_file import load_state, state_problem
    from engine.problem.keys import ray_keys
    _, dock, base, tmp_path = loaded
    report = tmp_path / "adj.html"
    before = report.read_text(encoding="utf-8")
    assert f"{base['SIGMA0']:.4f}" in dock.status.text() and not dock.windowTitle().endswith("*")
    key = next(dock.model.index(r, 1).data() for r in range(dock.model.rowCount())
               if dock.model.index(r, 2).data() == "image")
    reports = []
    dock.updated.connect(reports.append)
    dock.switch(off=[key])
    _wait(dock, lambda: reports)
    sigma0 = dock.session.result.sigma0
    after = report.read_text(encoding="utf-8")
    assert after != before and "after edits in the Observations panel" in after
    assert f"{sigma0:.4g}" in after and "Edits not yet saved in it" in after
    assert dock.windowTitle().endswith("*") and "edits not saved" in dock.status.text()
    # in the desktop a message above the map offers to save them, once
    from unittest.mock import MagicMock
    from qgis.gui import QgsMessageBar
    from qgis.PyQt.QtWidgets import QPushButton
    bar = QgsMessageBar()
    dock.iface = MagicMock()
    dock.iface.messageBar.return_value = bar
    dock._offer_saving()
    dock._offer_saving()
    buttons = [b.text() for b in bar.findChildren(QPushButton)]
    assert buttons.count("Save state...") == 1
    dock.iface = None
    saved = tmp_path / "edited.seqstate"
    dock.save_state(str(saved))
    assert not dock.windowTitle().endswith("*") and "edits not saved" not in dock.status.text()
    problem = state_problem(load_state(str(saved)))
    keys = list(ray_keys(problem))
    assert key in keys and not problem.rays.active[keys.index(key)]


def test_plugin_adds_the_panel_and_removes_it(qgis_app):
    from unittest.mock import MagicMock
    from qgis.PyQt.QtWidgets import QMainWindow
    from seqadjust.plugin.observations_panel import ObservationsDock
    from seqadjust.plugin.plugin import SeqAdjustPlugin
    window = QMainWindow()
    iface = MagicMock()                       # the QGIS window's interface (not in a test app)
    iface.mainWindow.return_value = window
    plugin = SeqAdjustPlugin(iface)
    plugin.initGui()
    assert isinstance(plugin.dock, ObservationsDock)
    # a tab beside the Processing toolbox (QGIS 3.14 and later), hidden until a run fills it
    iface.addTabifiedDockWidget.assert_called_once()
    area, dock, beside = iface.addTabifiedDockWidget.call_args[0]
    assert dock is plugin.dock and beside == ["ProcessingToolbox"] and not dock.isVisible()
    iface.addDockWidget.assert_not_called()
    assert plugin.action.isCheckable()
    plugin.unload()
    assert plugin.dock is None
    iface.removeDockWidget.assert_called_once()


def test_the_panel_fits_beside_the_map_of_a_small_screen(qgis_app):
    """On a 1366 x 768 screen the dock, at its narrowest, takes at most a third of the width (five
    buttons in one row took 729 px), with every button still there."""
    from qgis.PyQt.QtWidgets import QPushButton
    from seqadjust.plugin.observations_panel import ObservationsDock
    dock = ObservationsDock(None)
    assert dock.minimumSizeHint().width() <= 1366 // 3
    labels = {b.text() for b in dock.findChildren(QPushButton)}
    assert {"Load state...", "Save state...", "Selected off", "Selected on", "Eliminate blunders"} <= labels
    dock.deleteLater()


def test_eliminate_blunders_from_the_panel(qgis_app, tmp_path):
    """A 40 micrometre blunder planted in one measurement: the panel's data snooping rejects
    it in the background and the residual layer shows it rejected with its reason."""
    import processing
    from qgis.core import QgsProcessingContext, QgsProcessingFeedback, QgsProject
    from seqadjust.plugin.observations_panel import ObservationsDock
    sim = simulate(lambda a, p: processing.run(a, p), tmp_path / "sim", STRIPS=2, PHOTOS_PER_STRIP=5,
                   POINTS_PER_PHOTO=25, SEED=6, CHECK_POINTS=3, CRS="EPSG:32632",
                   CENTRE="480000,5100000 [EPSG:32632]", IMAGE_NOISE=0.003)
    path, key = planted_blunder(sim["OUTPUT_MEASUREMENTS"], tmp_path / "blunder.csv", 0.040, min_rays=4)
    project = QgsProject.instance()
    project.clear()
    dock = ObservationsDock(None)
    g = tmp_path / "adj.gpkg"
    params = {"CAMERAS": sim["OUTPUT_CAMERAS"], "PHOTOS": sim["OUTPUT_PHOTOS"], "MEASUREMENTS": path,
              "CONTROL": sim["OUTPUT_CONTROL"], "OUTPUT_STATE": str(tmp_path / "adj.seqstate")}
    for k, table in (("OUTPUT_POINTS", "points"), ("OUTPUT_ELLIPSES", "ellipses"),
                     ("OUTPUT_PHOTOS", "photos"), ("OUTPUT_RESIDUALS", "residuals")):
        params[k] = f"ogr:dbname='{g}' table=\"{table}\" (geom)"
    ctx = QgsProcessingContext()
    ctx.setProject(project)
    processing.runAndLoadResults("seqadjust:blockadjustment", params, feedback=QgsProcessingFeedback(), context=ctx)
    _wait(dock, lambda: dock.session is not None)
    reports = []
    dock.updated.connect(reports.append)
    dock.eliminate_blunders()
    assert dock.busy
    _wait(dock, lambda: reports)
    assert key in [r.key for r in dock.last_snooping.rejections]
    res = _features(dock.layers["residuals"][0], "key")
    assert res[key]["flag"] == "rejected" and "data snooping" in res[key]["reason"]
    assert not res[key]["active"]
    assert "data snooping" in dock.status.text()
    dock.unload()
    project.clear()


def test_geopackage_layers_are_rewritten_in_the_background(loaded, monkeypatch):
    """The loaded outputs are GeoPackage layers: the update task rewrites them in their file and
    the main thread only reloads them (no feature-by-feature provider writes); they then hold
    what updateadjustment computes."""
    import seqadjust.plugin.observations_panel as panel
    sim, dock, base, tmp_path = loaded
    main_thread_writes = []
    monkeypatch.setattr(panel, "sync_layer", lambda *a: main_thread_writes.append(a[1]) or "")
    keys = _switchable(sim, 2)
    reports = []
    dock.updated.connect(reports.append)
    dock.switch(off=keys)
    _wait(dock, lambda: reports)
    assert main_thread_writes == []
    _assert_layers_equal(dock.layers, _update(tmp_path, base["OUTPUT_STATE"], "bg", off=keys))
