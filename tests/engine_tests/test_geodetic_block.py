"""A 20 km block far from the central meridian, control only at its corners, geodetic
observations inside: the rigorous frame fits them at their sigma and finds the truth within
the computed bounds; treating the map grid as Cartesian misses by decimetres."""
import numpy as np
import pytest
from scipy.stats import chi2

from engine.problem.build import build_problem, tables_from_simulation
from engine.geometry.geodetic import KIND_CODES
from engine.simulate import SimulationSpec, simulate_block
from engine.solve.solver import SolverOptions, adjust

GEODETIC = {"slope_distance": 40, "horizontal_distance": 20, "zenith": 40, "azimuth": 15,
            "direction": 10, "angle": 10, "height_difference": 30}


@pytest.fixture(scope="module")
def block():
    # 340 km east of the central meridian of UTM 33: grid scale about 1 + 1.4e-3
    spec = SimulationSpec(strips=7, photos_per_strip=12, flying_height=3000.0, points_per_photo=40,
                          control_layout="corners", check_points=25, crs="EPSG:32633",
                          centre=(840000.0, 5500000.0), geodetic=GEODETIC, geodetic_points=0.06,
                          seed=20)
    sim = simulate_block(spec)
    t = tables_from_simulation(sim)
    return sim, t, spec


def _adjust(t, frame, spec):
    problem = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame=frame,
                            crs=spec.crs, geodetic=t["geodetic"])
    return problem, adjust(problem, SolverOptions(variance_factor="a-priori"))


def test_block_is_20_km_wide(block):
    sim, t, spec = block
    x, y = sim["true_points"]["X"], sim["true_points"]["Y"]
    assert np.ptp(x) > 19000 and np.ptp(y) > 19000


def test_rigorous_frame_fits_geodetic_observations_at_their_sigma(block):
    sim, t, spec = block
    problem, result = _adjust(t, "geodetic", spec)
    lo, hi = chi2.ppf([0.0005, 0.9995], result.dof)
    assert lo < result.sigma0 ** 2 * result.dof < hi
    g = problem.geodetic
    z = result.geodetic_residual / g.sigma
    for kind in ("slope_distance", "horizontal_distance", "zenith", "height_difference"):
        sel = g.kind == KIND_CODES[kind]
        assert sel.sum() >= 10
        # residuals are a part of the observation error (redundancy < 1): at most their sigma
        assert np.sqrt(np.mean(z[sel] ** 2)) < 1.2, kind
        assert np.abs(z[sel]).max() < 4.5, kind


def test_check_points_within_their_computed_bounds(block):
    sim, t, spec = block
    problem, result = _adjust(t, "geodetic", spec)
    tp = sim["true_points"]
    idx = {p: i for i, p in enumerate(tp["point_id"])}
    check = np.flatnonzero(problem.points.kind == 4)
    assert len(check) == 25
    rows = np.array([idx[p] for p in problem.points.ids[check]])
    truth = problem.frame.to_frame(np.stack([tp["X"], tp["Y"], tp["Z"]], -1)[rows])
    err = np.einsum("mij,mj->mi", result.linearization.point_level[check],
                    result.state.points[check] - truth)
    z = err / np.sqrt(np.einsum("mii->mi", result.point_cov[check]))
    assert np.abs(z).max() < 4.0


def test_map_grid_taken_as_cartesian_misses_by_decimetres(block):
    sim, t, spec = block
    problem, result = _adjust(t, "local", spec)
    g = problem.geodetic
    dist = np.isin(g.kind, (KIND_CODES["slope_distance"], KIND_CODES["horizontal_distance"]))
    # grid distances are longer than true ones by the scale factor (1.4 mm per metre here)
    assert np.abs(result.geodetic_residual[dist]).max() > 0.10
    assert result.sigma0 > 3.0


def test_pure_survey_point_without_rays():
    from engine.geometry.geodetic import predict
    from engine.problem.model import KIND_SURVEY
    from engine.problem.tables import Table
    spec = SimulationSpec(strips=2, photos_per_strip=6, points_per_photo=30, crs="EPSG:32633",
                          centre=(700000.0, 5400000.0), seed=4)
    sim = simulate_block(spec)
    t = tables_from_simulation(sim)
    tp = sim["true_points"]
    tie = np.flatnonzero((tp["kind"] == "tie") & (tp["n_rays"] >= 4))[:2]
    from engine.geometry.frames import GeodeticFrame
    frame = GeodeticFrame(spec.crs, (700000.0, 5400000.0, 0.0))
    sv = np.array([tp["X"][tie[0]] + 120.0, tp["Y"][tie[0]] - 80.0, tp["Z"][tie[0]] + 3.0])
    pts = np.vstack([np.stack([tp["X"][tie], tp["Y"][tie], tp["Z"][tie]], -1), sv])
    loc = frame.to_frame(pts)
    lev = frame.level_rotations(loc)
    rows = []
    for s in (0, 1):
        args = (loc[[s]], loc[[2]], loc[[s]], lev[[s]], lev[[s], 2], lev[[2], 2], np.zeros(1), np.zeros(1))
        for kind, code, sigma, unit, scale in (("slope_distance", 0, 0.003, "m", 1.0),
                                               ("zenith", 2, 0.001, "gon", 200 / np.pi),
                                               ("azimuth", 3, 0.001, "gon", 200 / np.pi)):
            rows.append((f"{kind}{s}", kind, tp["point_id"][tie[s]], "SV1", predict(code, *args)[0][0] * scale,
                         sigma, unit))
    geo = Table("GEODETIC", {k: np.array([r[i] for r in rows], dtype=object) for i, k in enumerate(
        ("obs_id", "kind", "station", "target", "value", "sigma", "unit"))})
    problem = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                            crs=spec.crs, geodetic=geo)
    i = list(problem.points.ids).index("SV1")
    assert problem.points.kind[i] == KIND_SURVEY
    result = adjust(problem)
    est = problem.frame.from_frame(result.state.points[[i]])[0]
    # error-free observations: the survey point follows its stations (within their precision)
    sd = np.sqrt(np.diag(result.point_cov[i]))
    assert np.all(np.abs(est - sv) < 4 * sd + 1e-3)
    # how it got its approximation (polar from a station with distance, azimuth, zenith angle),
    # and the report's table of it
    assert [p for p, _, _ in result.approximation_order] == [i] * len(result.approximation_order)
    assert {c for _, c, _ in result.approximation_order} >= {"horizontal", "height"}
    from engine.files.output import control_rows, photo_rows, point_rows
    from engine.files.report import block_report
    html = block_report(problem, result, point_rows(problem, result), photo_rows(problem, result),
                        control_rows(problem, result), [])
    assert "Approximate coordinates" in html and "SV1" in html.split("Approximate coordinates")[1]
