"""The plugin object QGIS creates: registers the Processing provider (headless too) and, in the
desktop, the Observations panel."""
from qgis.core import QgsApplication


class SeqAdjustPlugin:
    def __init__(self, iface):
        self.iface = iface
        self.provider = None   # kept: a collected provider makes model children unavailable
        self.dock = None
        self.action = None

    def initProcessing(self):  # noqa: N802 (QGIS API name)
        """Called by qgis_process after classFactory(None), and by initGui: safe to call twice."""
        if self.provider is not None:
            return
        if QgsApplication.processingRegistry().providerById("seqadjust") is not None:
            return   # registered by another instance (QGIS would refuse and delete a second one)
        from .provider import SeqAdjustProvider
        self.provider = SeqAdjustProvider()
        QgsApplication.processingRegistry().addProvider(self.provider)

    def initGui(self):  # noqa: N802
        self.initProcessing()
        if self.iface is None:
            return
        from qgis.PyQt.QtCore import Qt
        from qgis.PyQt.QtGui import QIcon
        from qgis.PyQt.QtWidgets import QAction
        from ..layers.resources import ICON
        from .observations_panel import ObservationsDock
        self.dock = ObservationsDock(self.iface, self.iface.mainWindow())
        # a tab beside the Processing toolbox, where the run that fills it starts
        if hasattr(self.iface, "addTabifiedDockWidget"):
            self.iface.addTabifiedDockWidget(Qt.DockWidgetArea.RightDockWidgetArea, self.dock, ["ProcessingToolbox"])
        else:
            self.iface.addDockWidget(Qt.DockWidgetArea.RightDockWidgetArea, self.dock)
        self.dock.hide()
        self.action = QAction(QIcon(ICON), "SeqAdjust observations", self.iface.mainWindow())
        self.action.setCheckable(True)
        self.dock.setToggleVisibilityAction(self.action)
        self.iface.addPluginToVectorMenu("SeqAdjust", self.action)

    def unload(self):
        if self.dock is not None:
            self.dock.unload()
            self.iface.removePluginVectorMenu("SeqAdjust", self.action)
            self.iface.removeDockWidget(self.dock)
            self.dock.deleteLater()
            self.dock = self.action = None
        if self.provider is not None:
            QgsApplication.processingRegistry().removeProvider(self.provider)
            self.provider = None
