"""The estimated parameters of a block, in the block frame."""
from dataclasses import dataclass, field

import numpy as np


@dataclass
class BlockState:
    centres: np.ndarray   # (n, 3) projection centres, block frame
    angles: np.ndarray    # (n, 3) omega, phi, kappa (rad) relative to each centre's level frame
    points: np.ndarray    # (m, 3) object points, block frame
    orient: np.ndarray = field(default_factory=lambda: np.zeros(0))  # direction set orientations
    theta: np.ndarray = field(default_factory=lambda: np.zeros(0))   # global unknowns
    #                                           (engine.problem.calibration.GlobalParameters)

    def copy(self):
        return BlockState(self.centres.copy(), self.angles.copy(), self.points.copy(),
                          self.orient.copy(), self.theta.copy())
