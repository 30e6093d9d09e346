"""The adjustment problem: typed arrays, indices resolved, everything in the block frame.

A :class:`BlockProblem` is built once from tables (see :mod:`engine.problem.build`) and never holds
user units: lengths in frame units (metres), image coordinates in mm, angles in radians.
Observation sets keep an ``active`` flag so that the sequential engine can toggle them.
"""
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ..geometry.distortion import COEFFICIENTS

# control kinds: which components of a control point enter the adjustment
KIND_TIE, KIND_FULL, KIND_HORIZONTAL, KIND_VERTICAL, KIND_CHECK, KIND_SURVEY = range(6)
# survey: a point determined by geodetic observations only (no image ray, no control)
KIND_NAMES = ("tie", "full", "horizontal", "vertical", "check", "survey")
KIND_CODES = {name: code for code, name in enumerate(KIND_NAMES)}
# control components (east, north, up) that each kind constrains
KIND_COMPONENTS = {
    KIND_FULL: (True, True, True),
    KIND_HORIZONTAL: (True, True, False),
    KIND_VERTICAL: (False, False, True),
}


@dataclass
class Cameras:
    ids: np.ndarray          # (c,) str
    focal: np.ndarray        # (c,) mm, principal distance
    x0: np.ndarray           # (c,) mm, principal point
    y0: np.ndarray           # (c,) mm
    model: np.ndarray = None       # (c,) int: engine.geometry.distortion.BROWN or OPENCV
    distortion: np.ndarray = None  # (c, 64) k1 k2 k3 p1 p2 b1 b2 as e1..e12 g1..g44 in the model's units; None: none
    lever: np.ndarray = None       # (c, 3) m: projection centre -> GNSS antenna, image-space axes
    calibrate: np.ndarray = None   # (c, 73) bool: parameters estimated (calibration.CALIBRATION_PARAMETERS)
    prior_sigma: np.ndarray = None  # (c, 73) a-priori sd of estimated parameters, 0: free
    boresight: np.ndarray = None   # (c, 3) rad: IMU -> camera, small rotations about the image axes
    ap_base: np.ndarray = None     # (c,) mm: the image base b of Ebner's or Grün's parameters, 0: none

    def ebner_base(self, cam):
        """(k,) the image base of the cameras ``cam`` for Ebner's or Grün's parameters, or None when no
        camera has them."""
        if self.ap_base is None or not np.any(self.ap_base > 0):
            return None
        return self.ap_base[cam]

    def distorts(self):
        """Whether any camera has a non-zero distortion coefficient."""
        return self.distortion is not None and bool(np.any(self.distortion != 0))

    def values(self):
        """(c, 67) every parameter of each camera in CAMERA_PARAMETERS order: focal, x0, y0
        (mm) and the lens coefficients (engine.geometry.distortion)."""
        lens = self.distortion if self.distortion is not None else np.zeros((len(self.ids), len(COEFFICIENTS)))
        return np.column_stack([self.focal, self.x0, self.y0, lens])

    def with_values(self, values):
        """The same cameras with the parameters ``values`` (c, 67)."""
        from dataclasses import replace
        model = self.model if self.model is not None else np.zeros(len(self.ids), dtype=int)
        return replace(self, focal=values[:, 0].copy(), x0=values[:, 1].copy(), y0=values[:, 2].copy(),
                       model=model, distortion=values[:, 3:].copy())


@dataclass
class Photos:
    ids: np.ndarray          # (n,) str
    camera: np.ndarray       # (n,) int index into Cameras
    centre: np.ndarray       # (n, 3) approximate projection centres, block frame
    angles: np.ndarray       # (n, 3) approximate omega, phi, kappa (rad), local level frame
    strip: np.ndarray = None  # (n,) str: the flight line (for the GNSS statistics per strip)


@dataclass
class Points:
    ids: np.ndarray          # (m,) str
    kind: np.ndarray         # (m,) int, KIND_*
    approx: Optional[np.ndarray] = None  # (m, 3) block frame, NaN where unknown


@dataclass
class ImageObservations:
    """Image coordinates of points in photos: one ray (2 observations) per row."""
    photo: np.ndarray        # (k,) int
    point: np.ndarray        # (k,) int
    xy: np.ndarray           # (k, 2) mm, principal-point frame (x right, y up)
    sigma: np.ndarray        # (k, 2) mm
    active: np.ndarray       # (k,) bool
    row: np.ndarray = None   # (k,) int, the input row each ray came from (for messages)
    input_xy: np.ndarray = None   # (k, 2) as given, in the input units (mm or px)

    def __post_init__(self):
        if self.row is None:
            self.row = np.arange(len(self.photo))


@dataclass
class ControlObservations:
    """Ground control: observed coordinates of points, per component in the point's local level
    frame (east, north, up). ``sigma`` 0 marks a fixed component."""
    point: np.ndarray        # (g,) int
    kind: np.ndarray         # (g,) int KIND_FULL/HORIZONTAL/VERTICAL/CHECK
    xyz: np.ndarray          # (g, 3) block frame
    input_xyz: np.ndarray    # (g, 3) as given, input CRS
    sigma: np.ndarray        # (g, 3) metres, east/north/up; 0 = fixed
    active: np.ndarray       # (g,) bool
    row: np.ndarray = None

    def __post_init__(self):
        if self.row is None:
            self.row = np.arange(len(self.point))

    def components(self, rows=None):
        """(g, 3) bool: which components each control point constrains (check points none);
        of the rows ``rows`` only when given."""
        kind, active = (self.kind, self.active) if rows is None else (self.kind[rows], self.active[rows])
        comp = np.zeros((len(kind), 3), dtype=bool)
        for code, mask in KIND_COMPONENTS.items():
            comp[kind == code] = mask
        return comp & active[:, None]


@dataclass
class GeodeticSet:
    """Geodetic observations, values in radians and metres, one row each."""
    ids: np.ndarray
    kind: np.ndarray        # int, geodetic.KINDS
    station: np.ndarray     # int point index
    target: np.ndarray
    backsight: np.ndarray   # int, -1 when not an angle
    value: np.ndarray
    sigma: np.ndarray
    set_index: np.ndarray   # int, -1 when not a direction
    hi: np.ndarray
    ht: np.ndarray
    active: np.ndarray
    set_ids: np.ndarray = None
    cov_groups: list = None   # [(indices (d,), covariance (d, d) in radians / metres)]


@dataclass
class PhotoObservations:
    """Observations of the photos themselves, one row per photo that has one: GNSS antenna
    positions (value: block frame, m; sigma along the level axes at the centre: east, north, up)
    or IMU attitudes (value: omega, phi, kappa in rad, in the photos' own convention; sigma in rad)."""
    photo: np.ndarray        # (q,) int index into Photos
    value: np.ndarray        # (q, 3)
    sigma: np.ndarray        # (q, 3) > 0
    active: np.ndarray       # (q,) bool
    input_value: np.ndarray = None   # (q, 3) as given: CRS coordinates, or degrees


@dataclass
class NetworkProblem:
    point_ids: np.ndarray
    approx: np.ndarray      # (m, 3) block frame, NaN where unknown
    unknown: np.ndarray     # (m, 3) bool: component adjusted
    prior_sigma: np.ndarray  # (m, 3) weighted coordinate priors (m), 0 = none
    observations: GeodeticSet
    frame: object
    datum_points: np.ndarray = None   # (m,) bool: points of the minimum-trace datum (free network)
    warnings: list = field(default_factory=list)


@dataclass
class BlockProblem:
    cameras: Cameras
    photos: Photos
    points: Points
    rays: ImageObservations
    control: ControlObservations
    frame: object
    warnings: list = field(default_factory=list)
    excluded_points: list = field(default_factory=list)
    geodetic: Optional[GeodeticSet] = None
    geodetic_units: Optional[np.ndarray] = None
    gnss: Optional[PhotoObservations] = None
    imu: Optional[PhotoObservations] = None
    gnss_corrections: str = "none"    # engine.problem.calibration.GNSS_CORRECTIONS: per strip

    @property
    def n_sets(self):
        g = self.geodetic
        return 0 if g is None or g.set_ids is None else len(g.set_ids)
