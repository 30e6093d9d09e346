"""The SeqAdjust Processing provider (id ``seqadjust``)."""
import os

from qgis.core import QgsProcessingProvider
from qgis.PyQt.QtGui import QIcon

ICON = os.path.join(os.path.dirname(os.path.dirname(__file__)), "resources", "icons", "seqadjust.svg")


class SeqAdjustProvider(QgsProcessingProvider):
    def id(self):
        return "seqadjust"

    def name(self):
        return "SeqAdjust"

    def longName(self):  # noqa: N802
        return "SeqAdjust - photogrammetric and geodetic adjustment"

    def icon(self):
        return QIcon(ICON)

    def svgIconPath(self):  # noqa: N802
        return ICON

    def loadAlgorithms(self):  # noqa: N802
        from ..algorithms.block_adjustment import BlockAdjustmentAlgorithm
        from ..algorithms.export_orientations import ExportOrientationsAlgorithm
        from ..algorithms.import_colmap import ImportColmapAlgorithm
        from ..algorithms.import_gama import ImportGamaAlgorithm
        from ..algorithms.import_metashape import ImportMetashapeAlgorithm
        from ..algorithms.import_opensfm import ImportOpenSfmAlgorithm
        from ..algorithms.network_adjustment import NetworkAdjustmentAlgorithm
        from ..algorithms.simulate_block import SimulateBlockAlgorithm
        from ..algorithms.update_adjustment import UpdateAdjustmentAlgorithm
        for alg in (SimulateBlockAlgorithm(), BlockAdjustmentAlgorithm(), UpdateAdjustmentAlgorithm(),
                    ImportGamaAlgorithm(), NetworkAdjustmentAlgorithm(), ImportMetashapeAlgorithm(),
                    ImportColmapAlgorithm(), ImportOpenSfmAlgorithm(), ExportOrientationsAlgorithm()):
            self.addAlgorithm(alg)
