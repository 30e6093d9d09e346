"""The problem saved as plain arrays (engine.files.problem_file) is the same problem: same fingerprint,
and its adjustment gives the same numbers as the original's, in both frames, with geodetic
observations and correlated groups."""
import numpy as np

from engine.problem.build import build_problem, tables_from_simulation
from engine.files.problem_file import problem_from_arrays, problem_to_arrays
from engine.simulate import SimulationSpec, simulate_block
from engine.solve.solver import adjust
from engine.files.state_file import fingerprint
from engine.problem.tables import Table

GEO_SPEC = SimulationSpec(strips=2, photos_per_strip=5, points_per_photo=30, seed=8, crs="EPSG:32632",
                          centre=(600000.0, 5100000.0),
                          geodetic={"slope_distance": 8, "zenith": 8, "direction": 8},
                          geodetic_points=0.15)


def _through_disk(problem, tmp_path):
    path = tmp_path / "p.npz"
    np.savez(path, **problem_to_arrays(problem))
    with np.load(path, allow_pickle=False) as f:
        return problem_from_arrays({k: f[k] for k in f.files})


def test_geodetic_problem_with_correlations_round_trips(tmp_path):
    t = tables_from_simulation(simulate_block(GEO_SPEC))
    ids = t["geodetic"].columns["obs_id"]
    sig = np.asarray(t["geodetic"].columns["sigma"], dtype=float)
    kinds = list(t["geodetic"].columns["kind"])
    dist = [i for i, k in enumerate(kinds) if k == "slope_distance"][:2]
    cov = Table("COVARIANCE", {"obs_id_a": [ids[dist[0]]], "obs_id_b": [ids[dist[1]]],
                               "value": [0.3 * sig[dist[0]] * sig[dist[1]]]})
    p = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                      crs="EPSG:32632", geodetic=t["geodetic"], covariance=cov)
    p.rays.active[::17] = False
    assert p.geodetic.cov_groups
    q = _through_disk(p, tmp_path)
    assert fingerprint(q) == fingerprint(p)
    assert np.array_equal(q.rays.active, p.rays.active)
    assert len(q.geodetic.cov_groups) == len(p.geodetic.cov_groups)
    a, b = adjust(p), adjust(q)
    assert a.dof == b.dof and abs(a.sigma0 - b.sigma0) < 1e-12 * a.sigma0
    assert np.allclose(a.state.points, b.state.points, atol=1e-9)
    assert np.allclose(p.frame.from_frame(a.state.points), q.frame.from_frame(b.state.points), atol=1e-6)


def test_local_problem_round_trips(tmp_path):
    t = tables_from_simulation(simulate_block(SimulationSpec(strips=2, photos_per_strip=4, seed=2)))
    p = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"])
    q = _through_disk(p, tmp_path)
    assert q.frame.name == "local" and np.array_equal(q.frame.origin, p.frame.origin)
    assert fingerprint(q) == fingerprint(p)
    a, b = adjust(p), adjust(q)
    assert abs(a.sigma0 - b.sigma0) < 1e-12 * a.sigma0
