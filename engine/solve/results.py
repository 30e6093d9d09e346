"""What an adjustment returns: estimates, precisions, residuals and the statistics around them.

Everything here is in engine units (block frame, radians, mm); :mod:`engine.files.output` turns it
into the input CRS and user units. The linearization, the normals and the factorization of the
final solution are kept so that sequential updates and statistics can reuse them.
"""
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np


@dataclass
class IterationRecord:
    iteration: int
    cost: float
    damping: float
    max_position_step: float
    max_angle_step: float
    accepted: bool
    final: bool = False       # the last correction, below the tolerance (applied without linearizing again)


@dataclass
class BlockResult:
    state: Any                       # BlockState at the solution
    photo_cov: np.ndarray            # (n, 6, 6) scaled covariance, level axes, rad for angles
    point_cov: np.ndarray            # (m, 3, 3) scaled covariance, level (E, N, U) axes
    ray_residual: np.ndarray         # (k, 2) observed - adjusted, mm
    control_residual: np.ndarray     # (g, 3) observed - adjusted, level axes, m
    sigma0: float                    # a-posteriori standard deviation of unit weight
    dof: int
    n_observations: int
    n_unknowns: int
    variance_factor: float           # what the cofactors were multiplied by
    variance_factor_source: str      # "a-posteriori" or "a-priori"
    iterations: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    converged: bool = True
    datum: str = ""
    # kept for sequential updates and statistics
    structure: Any = None
    linearization: Any = None
    normals: Any = None
    factor: Any = None
    selected_inverse: Any = None
    fixed: Optional[np.ndarray] = None
    geodetic_residual: Optional[np.ndarray] = None   # (k_g,) observed - adjusted (rad, m)
    orient_sd: Optional[np.ndarray] = None           # (n_sets,) rad
    clusters: Any = None
    absent: Optional[np.ndarray] = None   # (m,) points without active observations
    slot_inverse: Optional[np.ndarray] = None   # (n_slots, 6, 6) blocks of S^-1 at the
    #                                             structure's photo-pair slots (else from
    #                                             selected_inverse)
    inverses: Any = None            # (V_p^-1 (m, 3, 3), [V_C^-1 per cluster group]) of the factorization
    photo_residual: Optional[dict] = None   # {"gnss": (q, 3) m east/north/up, "imu": (q, 3) rad}: observed - adjusted
    params: Any = None              # engine.problem.calibration.GlobalParameters of the calibrated cameras
    theta_cov: Optional[np.ndarray] = None   # (g, g) scaled covariance of the camera parameters
    border: Any = None              # engine.reduced.border.Border: their rank-g covariance terms
    # the state at which linearization, normals and factor were formed, when not ``state``: the
    # last correction (below the tolerance) applied without linearizing again
    linearized_state: Any = None
    network_border: Any = None      # engine.reduced.network_border.NetworkTerms of networks numbered apart
    # the geodetic observations' design matrix (raw, sparse) of the linearization, when it is not
    # at ``base_state`` (a sequential block's result: its base's; engine.quality.statistics)
    geodetic_design: Any = None
    network_routes: str = ""        # how the geodetic networks were eliminated (for the report)
    # how survey points without rays or control got their approximations from the geodetic
    # observations (engine.network.approximate.Approximations.order), when the solver computed them
    approximation_order: Optional[list] = None

    @property
    def base_state(self):
        """The state of the linearization, the normals and the factorization."""
        return self.state if self.linearized_state is None else self.linearized_state
