"""The estimated parameters of a block, in the block frame."""
from dataclasses import dataclass

import numpy as np


@dataclass
class BlockState:
    centres: np.ndarray   # (n, 3) projection centres, block frame
    angles: np.ndarray    # (n, 3) omega, phi, kappa (rad) relative to each centre's level frame
    points: np.ndarray    # (m, 3) object points, block frame

    def copy(self):
        return BlockState(self.centres.copy(), self.angles.copy(), self.points.copy())
