"""The precision map's grid against exact values: a linear interpolation reproduces a precision
that varies linearly over the block, and leaves the outside of the points' hull empty."""
import numpy as np
import pytest

from engine.files.precision_grid import MAX_CELLS, precision_grid


def test_a_linear_field_is_reproduced_inside_the_hull_and_nothing_outside():
    rng = np.random.default_rng(3)
    xy = rng.uniform(0, 1000, (800, 2)) + [500000.0, 5000000.0]
    s_e = 0.01 + 2e-5 * (xy[:, 0] - 500000.0)
    s_n = 0.02 + 1e-5 * (xy[:, 1] - 5000000.0)
    s_u = 0.03 + 3e-5 * (xy[:, 0] - 500000.0) + 1e-5 * (xy[:, 1] - 5000000.0)
    grid = precision_grid(xy, np.c_[s_e, s_n, s_u])
    rows, cols = grid.shape
    gx = grid.origin[0] + (np.arange(cols) + 0.5) * grid.cell
    gy = grid.origin[1] - (np.arange(rows) + 0.5) * grid.cell
    mx, my = np.meshgrid(gx - 500000.0, gy - 5000000.0)
    inside = np.isfinite(grid.bands[1])
    # the vertical band is linear in x, y: reproduced exactly (to float32) inside the hull
    assert inside.mean() > 0.8
    expect_u = 0.03 + 3e-5 * mx + 1e-5 * my
    assert np.abs(grid.bands[1][inside] - expect_u[inside]).max() < 1e-6
    # the horizontal band is the interpolated hypot: between the values of its triangle's corners
    h = np.hypot(s_e, s_n)
    assert np.nanmin(grid.bands[0]) >= h.min() - 1e-6 and np.nanmax(grid.bands[0]) <= h.max() + 1e-6
    # a cell far outside the points' hull is empty: the corners of the grid beyond the points
    corner = (mx < 0) & (my < 0)
    assert not np.isfinite(grid.bands[0][corner]).any()
    # the cell is the median nearest-neighbour distance
    d = np.linalg.norm(xy[:, None] - xy[None], axis=2)
    np.fill_diagonal(d, np.inf)
    assert grid.cell == pytest.approx(np.median(d.min(axis=1)), rel=1e-9)


def test_a_huge_block_keeps_the_cell_count_bounded():
    rng = np.random.default_rng(4)
    xy = np.r_[rng.uniform(0, 1, (50, 2)), [[0.0, 0.0], [1e6, 1e6]]]
    grid = precision_grid(xy, np.full((len(xy), 3), 0.01))
    assert grid.shape[0] * grid.shape[1] <= MAX_CELLS * 1.01


def test_too_few_points_are_refused():
    with pytest.raises(ValueError):
        precision_grid(np.zeros((2, 2)), np.ones((2, 3)))
