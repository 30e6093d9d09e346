"""The plugin object QGIS creates: registers the Processing provider (headless too)."""
from qgis.core import QgsApplication


class SeqAdjustPlugin:
    def __init__(self, iface):
        self.iface = iface
        self.provider = None   # kept: a collected provider makes model children unavailable

    def initProcessing(self):  # noqa: N802 (QGIS API name)
        """Called by qgis_process after classFactory(None), and by initGui: safe to call twice."""
        if self.provider is not None:
            return
        from .provider import SeqAdjustProvider
        self.provider = SeqAdjustProvider()
        QgsApplication.processingRegistry().addProvider(self.provider)

    def initGui(self):  # noqa: N802
        self.initProcessing()

    def unload(self):
        if self.provider is not None:
            QgsApplication.processingRegistry().removeProvider(self.provider)
            self.provider = None
