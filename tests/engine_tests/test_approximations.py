"""Approximate coordinates of network points (engine.network.approximate, free_station): simulated
networks with exact observations computed here from their known truth (plane formulas), so that
every approximation must equal the truth; the order the points are found in; ambiguous and
undetermined cases refused; components that no observation involves left out as Gama does."""
import numpy as np
import pytest

from engine.errors import InputError
from engine.geometry.frames import LocalFrame
from engine.geometry.geodetic import KIND_CODES
from engine.geometry.similarity import fit_similarity_2d
from engine.network.adjust import adjust_network, unobserved_components
from engine.network.approximate import approximate
from engine.network.free_station import (DIRECTION_ROW, DISTANCE_ROW, StationRows,
                                         solve_free_station)
from engine.problem.model import GeodeticSet, NetworkProblem

RNG = np.random.default_rng(20261223)


def _az(a, b):
    d = b - a
    return np.arctan2(d[0], d[1])


class Net:
    """Observations built from true coordinates (m, 3), exact unless noise is asked for."""

    def __init__(self, truth):
        self.truth = np.asarray(truth, dtype=float)
        self.rows = []
        self.sets = []
        self.orient = {}

    def direction_set(self, station, targets, slope=False, zenith=False, hdist=False):
        s = len(self.sets)
        self.sets.append(f"set{s}")
        o = self.orient[s] = RNG.uniform(0, 2 * np.pi)
        p = self.truth[station]
        for t in targets:
            q = self.truth[t]
            self.rows.append(("direction", station, t, np.mod(_az(p, q) - o, 2 * np.pi), 1e-5, s, -1))
            d = q - p
            h = np.hypot(d[0], d[1])
            if slope:
                self.rows.append(("slope_distance", station, t, np.linalg.norm(d), 1e-3, -1, -1))
            if hdist:
                self.rows.append(("horizontal_distance", station, t, h, 1e-3, -1, -1))
            if zenith:
                self.rows.append(("zenith", station, t, np.arctan2(h, d[2]), 1e-5, -1, -1))

    def angle(self, station, back, target):
        p = self.truth[station]
        a = np.mod(_az(p, self.truth[target]) - _az(p, self.truth[back]), 2 * np.pi)
        self.rows.append(("angle", station, target, a, 1e-5, -1, back))

    def distance(self, a, b):
        d = self.truth[b] - self.truth[a]
        self.rows.append(("horizontal_distance", a, b, np.hypot(d[0], d[1]), 1e-3, -1, -1))

    def vector(self, a, b):
        d = self.truth[b] - self.truth[a]
        for c, name in enumerate(("vector_dx", "vector_dy", "vector_dz")):
            self.rows.append((name, a, b, d[c], 1e-3, -1, -1))

    def problem(self, known, known_z=None, unknown_z=True):
        m = len(self.truth)
        known = np.asarray(known, dtype=bool)
        known_z = known if known_z is None else np.asarray(known_z, dtype=bool)
        approx = self.truth.copy()
        approx[~known, :2] = np.nan
        approx[~known_z, 2] = np.nan
        unknown = np.zeros((m, 3), dtype=bool)
        unknown[:, :2] = ~known[:, None]
        unknown[:, 2] = ~known_z & unknown_z
        k = len(self.rows)
        col = list(zip(*self.rows))
        obs = GeodeticSet(
            ids=np.array([str(i) for i in range(k)]),
            kind=np.array([KIND_CODES[c] for c in col[0]]), station=np.array(col[1]),
            target=np.array(col[2]), backsight=np.array(col[6]), value=np.array(col[3], dtype=float),
            sigma=np.array(col[4], dtype=float), set_index=np.array(col[5]), hi=np.zeros(k),
            ht=np.zeros(k), active=np.ones(k, dtype=bool),
            set_ids=np.array(self.sets) if self.sets else None)
        return NetworkProblem(np.array([f"P{i}" for i in range(m)]), approx, unknown,
                              np.zeros((m, 3)), obs, LocalFrame())


def _points(m, spread=500.0, height=50.0):
    xy = RNG.uniform(-spread, spread, (m, 2))
    return np.c_[xy, RNG.uniform(0, height, m)]


# ---- the free-station solution -------------------------------------------------------------

def _rows(station, targets, orient, with_distances):
    kind, tgt, val, sets = [], [], [], []
    for t in targets:
        kind.append(DIRECTION_ROW), tgt.append(t), sets.append(0)
        val.append(np.mod(_az(station, t) - orient, 2 * np.pi))
        if with_distances:
            kind.append(DISTANCE_ROW), tgt.append(t), sets.append(-1)
            val.append(np.hypot(*(t - station)))
    q = len(kind)
    return StationRows(np.array(kind), np.array(tgt), np.full((q, 2), np.nan), np.array(val),
                       np.array(sets))


@pytest.mark.parametrize("n_targets, with_distances", [(2, True), (5, True), (3, False), (6, False)])
def test_a_free_station_is_its_true_position_and_orientation(n_targets, with_distances):
    for _ in range(20):
        station = RNG.uniform(-100, 100, 2)
        targets = station + RNG.uniform(-400, 400, (n_targets, 2))
        orient = RNG.uniform(0, 2 * np.pi)
        fs = solve_free_station(_rows(station, targets, orient, with_distances), 1)
        if fs is None:
            # three directions alone with the station on the targets' circle: undetermined
            assert not with_distances and n_targets == 3
            continue
        assert np.allclose(fs.position, station, atol=1e-7)
        assert abs(np.angle(np.exp(1j * (fs.orientations[0] - orient)))) < 1e-9
        assert fs.redundancy == len(_rows(station, targets, orient, with_distances).kind) - 3


def test_two_distances_alone_do_not_determine_a_point():
    # the two circles cut twice: both fit, the data cannot choose
    targets = np.array([[0.0, 0.0], [100.0, 0.0]])
    p = np.array([40.0, 70.0])
    rows = StationRows(np.array([DISTANCE_ROW, DISTANCE_ROW]), targets, np.full((2, 2), np.nan),
                       np.linalg.norm(targets - p, axis=1), np.array([-1, -1]))
    assert solve_free_station(rows, 0) is None


def test_too_few_rows_are_no_solution():
    station = np.array([0.0, 0.0])
    targets = np.array([[100.0, 10.0], [-50.0, 80.0]])
    assert solve_free_station(_rows(station, targets, 0.3, False), 1) is None


def test_the_plane_similarity_is_proper_and_exact():
    x = RNG.uniform(-100, 100, (6, 2))
    a = 1.7 * np.exp(1j * 0.8)
    z = a * (x[:, 0] + 1j * x[:, 1]) + (30 - 40j)
    y = np.c_[z.real, z.imag]
    fit = fit_similarity_2d(x, y)
    assert abs(fit.a - a) < 1e-12 and abs(fit.b - (30 - 40j)) < 1e-9
    assert fit.residuals.max() < 1e-9
    mirror = y * np.array([-1.0, 1.0])
    assert fit_similarity_2d(x, mirror).residuals.max() > 1.0    # never a reflection
    with pytest.raises(ValueError):
        fit_similarity_2d(x[:1], y[:1])


# ---- approximations of whole networks ------------------------------------------------------

def _check(problem, truth, horizontal=True, heights=True):
    a = approximate(problem)
    found = ~np.isnan(problem.approx)
    if horizontal:
        assert np.allclose(a.x[:, :2], truth[:, :2], atol=1e-6)
    if heights:
        assert np.allclose(a.x[:, 2], truth[:, 2], atol=1e-6)
    comps = {(p, c) for p, c, _ in a.order}
    assert len(comps) == len(a.order)                  # each point and component found once
    for p in range(len(truth)):
        if not found[p, :2].all() and horizontal:
            assert (p, "horizontal") in comps
    return a


def test_free_stations_on_known_points_then_polar_points_and_heights():
    # two unknown stations each seeing four of eight known points and six unknown ones
    truth = _points(16)
    net = Net(truth)
    net.direction_set(8, [0, 1, 2, 3, 10, 11, 12], slope=True, zenith=True)
    net.direction_set(9, [4, 5, 6, 7, 13, 14, 15], slope=True, zenith=True)
    known = np.arange(16) < 8
    a = _check(net.problem(known), truth)
    how = dict(((p, c), h) for p, c, h in a.order)
    assert how[(8, "horizontal")].startswith("free station on 4 known points")
    assert how[(10, "horizontal")].startswith("polar from P8")
    assert "zenith angle, slope distance" in how[(10, "height")]
    # the order: a station before the points found from it
    first = {pc: i for i, pc in enumerate((p, c) for p, c, _ in a.order)}
    assert first[(8, "horizontal")] < first[(10, "horizontal")]


def test_a_resection_from_directions_alone():
    truth = _points(5)
    truth[4, :2] = truth[:4, :2].mean(axis=0) + 10.0     # inside the known points: well away from their circle
    net = Net(truth)
    net.direction_set(4, [0, 1, 2, 3])
    a = _check(net.problem(np.arange(5) < 4, unknown_z=False), truth, heights=False)
    assert a.order[0][2] == "free station on 4 known points"


def _angle_chain(m):
    """A chain of m points zigzagging 120 m on, every angle of its triangles measured."""
    truth = np.c_[np.arange(m) * 120.0 + RNG.uniform(-10, 10, m),
                  np.where(np.arange(m) % 2, 100.0, 0.0) + RNG.uniform(-10, 10, m), np.zeros(m)]
    net = Net(truth)
    for i in range(m - 2):
        a, b, c = i, i + 1, i + 2
        net.angle(a, b, c), net.angle(b, c, a), net.angle(c, a, b)
    return truth, net


def test_a_triangulation_by_angles_from_two_known_points():
    # a chain of triangles measured by angles only, two known points at one end and a single
    # distance nowhere near them: intersections along the chain from the two known points (and
    # free stations on a ray and an angle)
    m = 10
    truth, net = _angle_chain(m)
    net.distance(m - 2, m - 1)
    known = np.zeros(m, dtype=bool)
    known[[0, 1]] = True
    a = _check(net.problem(known, unknown_z=False), truth, heights=False)
    assert all(c == "horizontal" and h.startswith(("intersection of rays", "free station"))
               for _, c, h in a.order)


def test_a_noisy_local_network_is_pre_adjusted_to_the_least_squares_solution():
    # angles with 3 cc of noise along a chain of triangles, its two end points known (the minimum
    # datum of an angle network: translation, rotation, scale; no triangle has two known points,
    # so that nothing follows from them directly): the chain propagated in a local frame drifts,
    # pre-adjusted as a free network and fitted onto the two points it is the least-squares
    # solution itself
    m = 14
    truth, net = _angle_chain(m)
    noise = RNG.normal(0.0, 3e-4 * np.pi / 200, len(net.rows))
    net.rows = [r[:3] + (r[3] + e, 3e-4 * np.pi / 200) + r[5:] for r, e in zip(net.rows, noise)]
    known = np.zeros(m, dtype=bool)
    known[[0, m - 1]] = True
    problem = net.problem(known, unknown_z=False)
    a = approximate(problem)
    assert len(a.order) == m - 2 and all("pre-adjusted" in h for _, _, h in a.order)
    res = adjust_network(problem)
    assert np.abs(a.x[:, :2] - res.points[:, :2]).max() < 1e-6
    assert np.abs(res.points[:, :2] - truth[:, :2]).max() > 1e-4      # the noise shows in the solution


def test_a_network_with_unoriented_sets_at_the_known_points():
    # the known points see only unknown points (their sets cannot be oriented) and no unknown
    # station sees both: a local network from an unknown part, fitted onto the known points
    truth = _points(7)
    net = Net(truth)
    net.direction_set(0, [2, 3], hdist=True)
    net.direction_set(2, [0, 3, 4], hdist=True)
    net.direction_set(4, [2, 3, 5], hdist=True)
    net.direction_set(5, [4, 1, 6], hdist=True)
    net.direction_set(1, [5, 6], hdist=True)
    known = np.zeros(7, dtype=bool)
    known[[0, 1]] = True
    a = _check(net.problem(known, unknown_z=False), truth, heights=False)
    assert any("local network" in h for _, _, h in a.order)


@pytest.mark.parametrize("seed", range(5))
def test_a_trilateration_without_approximations(seed):
    # distances alone; each unknown point has distances to at most two known points, so that
    # nothing follows from the known points directly: a local network whose third point is put
    # on one side, the side decided by the fit onto the three known points
    rng = np.random.default_rng(seed)
    truth = np.c_[rng.uniform(-400, 400, (9, 2)), np.zeros(9)]
    net = Net(truth)
    for i in range(3, 9):
        for j in range(i + 1, 9):
            net.distance(i, j)
    for k, targets in ((0, (3, 4, 5)), (1, (5, 6, 7)), (2, (7, 8, 3))):
        for t in targets:
            net.distance(k, t)
    known = np.arange(9) < 3
    a = _check(net.problem(known, unknown_z=False), truth, heights=False)
    assert all("local network" in h for _, _, h in a.order)


def test_vectors_from_either_end_and_heights_from_zenith_angles_alone():
    truth = _points(6)
    net = Net(truth)
    net.vector(0, 1), net.vector(2, 1), net.vector(3, 2)    # 2 and 3 from the vector's far end
    net.direction_set(0, [1, 4], zenith=True)
    net.direction_set(1, [0, 4], zenith=True)             # 4: intersection, height from its zenith
    known = np.zeros(6, dtype=bool)
    known[0] = True
    truth[5] = np.nan                                     # 5 takes no part
    problem = net.problem(known)
    problem.unknown[5] = False
    a = approximate(problem)
    assert np.allclose(a.x[:5], truth[:5], atol=1e-6)
    how = {(p, c): h for p, c, h in a.order}
    assert how[(2, "east")] == "vector to P1" and how[(3, "north")] == "vector to P2"
    assert how[(4, "horizontal")] == "intersection of rays from P0, P1"
    assert how[(4, "height")].endswith("(zenith angle, coordinates)")


def test_points_that_cannot_be_reached_are_named():
    truth = _points(4)
    net = Net(truth)
    net.direction_set(0, [1, 2])
    known = np.array([True, True, False, False])
    problem = net.problem(known, unknown_z=False)
    problem.unknown[3] = [True, True, False]
    with pytest.raises(InputError) as err:
        approximate(problem)
    assert "P2, P3" in str(err.value)


def test_a_height_no_observation_involves_is_left_out_and_said():
    # point 3: known position, adjusted height, directions only: no observation determines the
    # height (Gama leaves such a component out, zoltan-test_3d)
    truth = _points(5)
    net = Net(truth)
    net.direction_set(4, [0, 1, 2, 3], slope=True, zenith=True)
    net.rows = [r for r in net.rows if r[0] == "direction" or r[2] != 3]
    known = np.arange(5) < 4
    problem = net.problem(known, known_z=np.arange(5) < 3)
    assert unobserved_components(problem)[3].tolist() == [False, False, True]
    res = adjust_network(problem, variance_factor="a-priori")
    assert res.left_out[3, 2] and "P3 (height)" in res.warnings[0]
    assert np.allclose(res.points[4], truth[4], atol=1e-6)
    assert res.point_cov[3, 2, 2] == 0.0


def test_a_levelling_line_in_any_order_is_levelled_from_its_known_end():
    # 300 height differences along a line, recorded in random order, the first point's height
    # known: every other point is levelled from its neighbour on the line (exact data: its
    # height exact), each once, in the order of the line
    n = 300
    h = np.cumsum(RNG.normal(0.0, 1.0, n))
    st = RNG.permutation(n - 1)
    k = n - 1
    obs = GeodeticSet(np.array([f"h{i}" for i in range(k)]), np.full(k, KIND_CODES["height_difference"]),
                      st, st + 1, np.full(k, -1), h[st + 1] - h[st], np.full(k, 0.001), np.full(k, -1),
                      np.zeros(k), np.zeros(k), np.ones(k, dtype=bool))
    x = np.zeros((n, 3))
    x[1:, 2] = np.nan
    x[0, 2] = h[0]
    unknown = np.zeros((n, 3), dtype=bool)
    unknown[1:, 2] = True
    ids = np.array([f"L{i}" for i in range(n)])
    a = approximate(NetworkProblem(ids, x, unknown, np.zeros((n, 3)), obs, LocalFrame()))
    assert np.abs(a.x[:, 2] - h).max() < 1e-9
    assert [p for p, _, _ in a.order] == list(range(1, n))
    assert all(c == "height" and how == f"levelled from L{p - 1}" for p, c, how in a.order)
