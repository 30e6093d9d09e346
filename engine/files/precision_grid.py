"""A precision map of a block: the points' horizontal and vertical standard deviations
interpolated onto a grid in the output CRS, for viewing the whole block at once (where single
ellipses are too small to read)."""
from dataclasses import dataclass

import numpy as np

MAX_CELLS = 4_000_000      # cells of the grid at most (the cell grows on very large blocks)


@dataclass
class PrecisionGrid:
    origin: tuple            # (x of the left edge, y of the top edge), CRS units
    cell: float              # CRS units
    bands: np.ndarray        # (2, rows, cols) float32: horizontal, vertical sd (m); NaN outside

    @property
    def shape(self):
        return self.bands.shape[1:]


def precision_grid(xy, sigma, cell=None):
    """The grid of ``sigma`` (m, 3: east, north, up standard deviations of each point) at the
    points ``xy`` (m, 2, CRS coordinates): band 1 the horizontal standard deviation
    sqrt(sE^2 + sN^2), band 2 the vertical sU, each interpolated linearly over the Delaunay
    triangles of the points (scipy.interpolate.griddata), NaN outside their convex hull. ``cell``
    (CRS units): by default the median distance between neighbouring points, so that the grid
    neither invents detail between points nor loses it; enlarged to keep MAX_CELLS."""
    from scipy.interpolate import griddata
    from scipy.spatial import cKDTree
    xy = np.asarray(xy, dtype=float)
    sigma = np.asarray(sigma, dtype=float)
    ok = np.isfinite(xy).all(axis=1) & np.isfinite(sigma).all(axis=1)
    xy, sigma = xy[ok], sigma[ok]
    unique, first = np.unique(xy, axis=0, return_index=True)
    if len(unique) < 3:
        raise ValueError("a precision map needs at least three points with precisions")
    xy, sigma = unique, sigma[first]
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    if cell is None:
        dist, _ = cKDTree(xy).query(xy, k=2)
        cell = float(np.median(dist[:, 1]))
    span = np.maximum(hi - lo, cell)
    cell = max(cell, float(np.sqrt(span[0] * span[1] / MAX_CELLS)))
    cols, rows = (np.ceil(span / cell).astype(int) + 1).tolist()
    left, top = lo[0] - 0.5 * cell, hi[1] + 0.5 * cell
    gx = left + (np.arange(cols) + 0.5) * cell
    gy = top - (np.arange(rows) + 0.5) * cell
    mx, my = np.meshgrid(gx, gy)
    values = np.stack([np.hypot(sigma[:, 0], sigma[:, 1]), sigma[:, 2]], axis=-1)
    grid = griddata(xy, values, (mx, my), method="linear")          # (rows, cols, 2)
    return PrecisionGrid((float(left), float(top)), float(cell), np.moveaxis(grid, -1, 0).astype(np.float32))
