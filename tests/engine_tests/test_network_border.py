"""Geodetic networks numbered apart as the border of the reduced system (issue 17): the same
solution and marginals as a dense textbook solution and as the dense-cluster route, a long
line of a few hundred points inside a block (refused before: networks of more than 100
points), its truth within the computed bounds, and the sequential engine on such a block."""
import numpy as np
import pytest
from scipy.stats import chi2

from dense import dense_system
from engine.linearize.geodetic_block import choose_routes, find_clusters
from engine.problem.build import build_problem, tables_from_simulation
from engine.quality.statistics import observation_statistics
from engine.errors import UndeterminedError
from engine.sequential.block import SequentialBlock
from engine.simulate import SimulationSpec, simulate_block
from engine.solve import solver as sv

EVERY_KIND = SimulationSpec(strips=3, photos_per_strip=6, seed=5, crs="EPSG:32633",
                            centre=(820000.0, 5500000.0), geodetic_points=0.3,
                            geodetic={"slope_distance": 6, "horizontal_distance": 4, "zenith": 6,
                                      "azimuth": 3, "direction": 3, "angle": 3, "height_difference": 5})
# a traverse and levelling line through a twentieth of the tie points: one network
LINE = SimulationSpec(strips=10, photos_per_strip=20, seed=3, crs="EPSG:32633",
                      centre=(500000.0, 5400000.0), geodetic_points=0.05, geodetic_line=True,
                      geodetic={"horizontal_distance": 10 ** 6, "height_difference": 10 ** 6,
                                "zenith": 10 ** 6})


def _tables(spec):
    sim = simulate_block(spec)
    return sim, tables_from_simulation(sim)


def _problem(t, spec):
    return build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                         crs=spec.crs, geodetic=t["geodetic"])


@pytest.fixture(scope="module")
def every_kind():
    return _tables(EVERY_KIND)[1]


@pytest.fixture(scope="module")
def line():
    return _tables(LINE)


def _some_border(clusters, *args, **kwargs):
    """Networks 0, 2, 4, ... numbered apart, the others dense: both routes in one block."""
    clusters.border = np.arange(len(clusters.size)) % 2 == 0
    return clusters


def _some_band(clusters, *args, **kwargs):
    """Networks 0, 2, 4, ... numbered into the photos' band, the others dense."""
    _some_border(clusters)
    clusters.band = True
    return clusters


def _with_remainder(monkeypatch):
    """The columns of every third point of the band on its remainder border (as if they did not
    fit the band; the other points may still form stretches)."""
    from engine.reduced import network_band
    place = network_band.place_columns

    def placed(block_of_row, nb, E, V_C, point_of):
        out = place(block_of_row, nb, E, V_C, point_of)
        out[np.isin(point_of, np.unique(point_of[point_of >= 0])[::3])] = -1
        return out
    monkeypatch.setattr(network_band, "place_columns", placed)


def _every_other_stretch(monkeypatch):
    """Every other stretch kept in T (its points then stand in the band beside the eliminated
    stretches' photos; stretches are never coupled, so the others' neighbours stay within two
    blocks): T with separators, stretches and both kinds of coupling."""
    from engine.reduced import network_band
    select = network_band.select_interior

    def selected(*args):
        out = select(*args)
        out[out % 2 == 1] = -1
        return np.where(out >= 0, np.unique(out, return_inverse=True)[1] - (out < 0).any(), -1)
    monkeypatch.setattr(network_band, "select_interior", selected)


def _fixed_network_points(t, count=3, spec=EVERY_KIND, every=1):
    """The tables with ``count`` points of the networks (every ``every``-th) also control, east
    and north fixed (a standard deviation of 0) and the height weighted, at their true places."""
    from engine.problem.tables import Table
    problem = _problem(t, spec)
    clusters = find_clusters(len(problem.points.ids), problem.geodetic, problem.n_sets)
    have = set(t["control"].columns["point_id"])
    ids = [i for i in problem.points.ids[clusters.of_point >= 0] if i not in have][::every][:count]
    sim = simulate_block(spec)["true_points"]
    at = [list(sim["point_id"]).index(i) for i in ids]
    c = t["control"].columns
    extra = dict(point_id=np.array(ids), kind=np.array(["full"] * count), X=sim["X"][at], Y=sim["Y"][at],
                 Z=sim["Z"][at], sigma_xy=np.zeros(count), sigma_z=np.full(count, 0.03))
    return dict(t, control=Table("CONTROL", {k: np.concatenate([c[k], extra[k]]) for k in c}))


@pytest.mark.parametrize("route,mixed,remainder,fixed,stretches", [
    ("border", False, False, False, False), ("border", True, False, False, False),
    ("band", False, False, False, True), ("band", False, False, False, False), ("band", False, False, False, "half"),
    ("band", True, False, False, True), ("band", False, True, False, True), ("band", False, True, True, True)],
    ids=["all border", "border and dense networks", "all in the band", "all in the band, no stretches",
         "every other stretch kept in the band", "band and dense networks", "band with a remainder",
         "band with fixed components"])
def test_border_step_and_cofactors_equal_dense(every_kind, route, mixed, remainder, fixed, stretches, monkeypatch):
    """One Gauss-Newton step and the cofactors through the border (or the networks numbered into
    the photos' band, with and without unknowns left on a remainder border, with fixed
    components of network points, with and without stretches of the networks eliminated beside
    the photos first) equal N^-1 g and N^-1 of the dense normal equations at the same
    linearization (1e-9), with every network numbered apart and with some of them dense (their
    blocks then see the border's term through the photos)."""
    from engine.reduced import network_band
    monkeypatch.setattr(network_band, "ELIMINATE_INTERIOR", bool(stretches))
    if stretches == "half":
        _every_other_stretch(monkeypatch)
    tables = _fixed_network_points(every_kind) if fixed else every_kind
    problem = _problem(tables, EVERY_KIND)
    start = sv.adjust(_problem(tables, EVERY_KIND), sv.SolverOptions(max_iterations=2,
                                                                   require_convergence=False)).state
    if mixed:
        monkeypatch.setattr(sv, "choose_routes", _some_band if route == "band" else _some_border)
    if remainder:
        _with_remainder(monkeypatch)
    setup = sv._set_up(problem, start, route)
    assert setup.columns is not None and setup.columns.size == int(setup.clusters.size[setup.clusters.border].sum())
    assert (~setup.clusters.border).any() == mixed
    lin = sv._linearize(problem, setup.state, setup)
    glin = setup.geo.linearize(setup.state, lin.point_level)
    normals = sv._Normals(problem, setup, lin, glin, setup.state.theta)
    step = sv._step(problem, setup, normals, 0.0)
    if route == "band":
        assert setup.band is not None and (len(setup.band.rest) > 20) == remainder
        assert (setup.band.interior is not None and setup.band.interior.size > 20) == bool(stretches)
        if stretches == "half":      # separators beside the stretches in T
            assert int((setup.band.col_t >= 0).sum()) > 20
    assert int(setup.fixed[setup.clusters.of_point >= 0].sum()) == (6 if fixed else 0)
    A, p, l, N, g, keep = dense_system(problem, lin, setup.fixed, glin[:3])
    x = np.linalg.solve(N, g)
    ours = np.r_[step.dx_photo.ravel(), step.dx_point.ravel(), step.dx_sets][keep]
    assert np.abs(ours - x).max() <= 1e-9 * np.abs(x).max()

    done = sv._Iterated(setup.state, lin, glin, normals, normals.cost, [], True, step.factorized)
    result = sv._finish(problem, sv.SolverOptions(variance_factor="a-priori"), setup, done, {}, 0.0,
                        lambda f, m: None)
    Q = np.zeros((len(keep), len(keep)))
    Q[np.ix_(keep, keep)] = np.linalg.inv(N)
    n, m = len(problem.photos.ids), len(problem.points.ids)
    ref_photo = np.stack([Q[6 * j:6 * j + 6, 6 * j:6 * j + 6] for j in range(n)])
    ref_point = np.stack([Q[6 * n + 3 * i:6 * n + 3 * i + 3, 6 * n + 3 * i:6 * n + 3 * i + 3] for i in range(m)])
    sd_photo = np.sqrt(np.einsum("nii->ni", ref_photo))
    sd_point = np.sqrt(np.einsum("mii->mi", ref_point))
    assert np.abs((result.photo_cov - ref_photo) / (sd_photo[:, :, None] * sd_photo[:, None, :])).max() < 1e-9
    net = setup.clusters.of_point >= 0
    assert net.sum() > 20
    assert _scaled(result.point_cov - ref_point, sd_point, sd_point) < 1e-9, "tie points and the networks' points"
    ref_sets = np.diag(Q)[-problem.n_sets:]
    assert np.abs(result.orient_sd ** 2 / ref_sets - 1).max() < 1e-9
    # the rays' photo-point cross blocks (the statistics' A Q A'): Q_jp of the dense inverse
    from engine.marginals.marginals import Marginals
    q_jp = Marginals.of_result(result, problem.n_sets).photo_point(problem.rays.photo)
    rays = np.flatnonzero(net[problem.rays.point])[:40]
    ref = np.stack([Q[6 * j:6 * j + 6, 6 * n + 3 * p_:6 * n + 3 * p_ + 3]
                    for j, p_ in zip(problem.rays.photo[rays], problem.rays.point[rays])])
    assert _scaled(q_jp[rays] - ref, sd_photo[problem.rays.photo[rays]], sd_point[problem.rays.point[rays]]) < 1e-9
    # relative covariances Q_aa + Q_bb - Q_ab - Q_ba of tie-point pairs (with the border's
    # H_a C^-1 H_b') and of pairs inside one network
    from engine.marginals.relative import chosen_pair_covariances
    tie = np.flatnonzero(~net & (np.bincount(problem.rays.point, minlength=m) >= 2))
    of = setup.clusters.of_point
    big = int(np.argmax(setup.clusters.n_points * setup.clusters.border))
    inside = np.flatnonzero(of == big)
    pairs = np.r_[np.stack([tie[:12], tie[-12:]], 1), np.stack([inside[:-1], inside[1:]], 1),
                  [[inside[0], inside[-1]]]]
    got = chosen_pair_covariances(problem, result, pairs, result.factor.solve)
    blk = lambda i, j: Q[6 * n + 3 * i:6 * n + 3 * i + 3, 6 * n + 3 * j:6 * n + 3 * j + 3]  # noqa: E731
    ref = np.stack([blk(a, a) + blk(b, b) - blk(a, b) - blk(b, a) for a, b in pairs])
    sd = np.sqrt(np.einsum("pii->pi", ref))
    assert _scaled(got - ref, sd, sd) < 1e-9


def _scaled(diff, sd_a, sd_b):
    """max |diff_ij| / (sd_a_i sd_b_j) of blocks (k, r, c); where a standard deviation is zero
    (a fixed component) the difference must be zero."""
    scale = sd_a[:, :, None] * sd_b[:, None, :]
    assert np.all(diff[scale == 0] == 0), "fixed components"
    return float(np.abs(diff[scale > 0] / scale[scale > 0]).max())


@pytest.mark.parametrize("route", ["border", "band"])
def test_routes_reach_the_same_minimum_and_statistics(every_kind, route):
    """The dense-cluster route and the border (or the band) give the same adjustment:
    coordinates, v'Pv, covariances and redundancy numbers (to the convergence tolerance)."""
    out = {}
    for name in ("dense", route):
        problem = _problem(every_kind, EVERY_KIND)
        result = sv.adjust(problem, sv.SolverOptions(network_route=name))
        out[name] = (result, observation_statistics(problem, result))
    (a, sa), (b, sb) = out["dense"], out[route]
    assert "dense blocks" in a.network_routes
    assert ("numbered into the photos' band" if route == "band" else "border") in b.network_routes
    assert np.abs(a.state.points - b.state.points).max() < 1e-7
    assert abs(a.sigma0 - b.sigma0) < 1e-8 * a.sigma0
    assert a.dof == b.dof
    assert np.nanmax(np.abs(a.point_cov - b.point_cov)) < 1e-7 * np.nanmax(np.abs(a.point_cov))
    assert np.abs(a.photo_cov - b.photo_cov).max() < 1e-7 * np.abs(a.photo_cov).max()
    for name in ("ray_r", "geodetic_r", "geodetic_external"):
        assert np.nanmax(np.abs(getattr(sa, name) - getattr(sb, name))) < 1e-6, name
    # each test's largest correlation with another of its network (its partner may be either of
    # two with the same |rho| of opposite signs)
    assert np.abs(np.abs(sa.geodetic_rho) - np.abs(sb.geodetic_rho)).max() < 1e-6


def test_the_lines_stretches_keep_the_band_and_its_points_whole(line):
    """The line through the 200-photo block: its stretches (most of its unknowns) keep T block
    tridiagonal (every stretch's photos and kept neighbours within two neighbouring blocks, no
    two stretches coupled, none next to the remainder), a point's three columns in one stretch
    or all kept, and the separators stand in T."""
    from engine.reduced.network_border import reduce_networks
    from test_network_band import assert_stretches_keep_the_band
    _, t = line
    problem = _problem(t, LINE)
    setup = sv._set_up(problem, None, "band")
    lin = sv._linearize(problem, setup.state, setup)
    normals = sv._Normals(problem, setup, lin, setup.geo.linearize(setup.state, lin.point_level), setup.state.theta)
    sv._step(problem, setup, normals, 0.0)
    lay = setup.band
    stretch = np.full(len(lay.block), -1)
    stretch[lay.interior.cols] = lay.interior.stretch
    reduced = reduce_networks(setup.structure, normals.blocks, setup.columns)
    block_of_row = np.repeat(np.arange(setup.structure.nb), lay.photo_sizes)
    assert_stretches_keep_the_band(stretch, lay.block, block_of_row, reduced.S_x, reduced.S_t)
    unknown = setup.columns.unknown
    pts = unknown < 3 * len(problem.points.ids)
    per_point = stretch[pts][np.argsort(unknown[pts])].reshape(-1, 3)
    assert np.all(per_point == per_point[:, :1])
    kept = int((lay.col_t >= 0).sum())
    assert lay.interior.size > 0.4 * len(lay.block) and kept > 0
    assert lay.interior.size + kept + len(lay.rest) == len(lay.block)


def test_fixed_components_of_a_lines_points_in_the_band_equal_the_border(line):
    """Points of the line with east and north fixed, spread along it (a fixed component couples
    to nothing: the band keeps it beside its point's other unknowns): the band's adjustment
    equals the border's (itself equal to the dense solution above), the fixed components zero."""
    _, t = line
    tables = _fixed_network_points(t, count=5, spec=LINE, every=15)
    out = {}
    for route in ("border", "band"):
        problem = _problem(tables, LINE)
        out[route] = sv.adjust(problem, sv.SolverOptions(network_route=route))
    a, b = out["border"], out["band"]
    assert "numbered into the photos' band" in b.network_routes
    assert int(b.fixed.sum()) == 10
    assert np.all(b.point_cov[b.fixed[:, :, None] | b.fixed[:, None, :]] == 0)
    assert abs(a.sigma0 - b.sigma0) < 1e-8 * a.sigma0
    assert np.abs(a.state.points - b.state.points).max() < 1e-7
    assert np.nanmax(np.abs(a.point_cov - b.point_cov)) < 1e-7 * np.nanmax(np.abs(a.point_cov))
    assert np.abs(a.photo_cov - b.photo_cov).max() < 1e-7 * np.abs(a.photo_cov).max()


@pytest.mark.parametrize("route", ["automatic", "border", "band"])
def test_a_long_line_inside_the_block_is_the_border_and_meets_its_truth(line, route):
    """A traverse with levelling through about a hundred points of a 200-photo block (more than
    the dense clusters' former limit of 100 points): numbered apart automatically (into the
    photos' band), and its points' errors against the truth follow their covariances
    (chi-square of 3 per point), by either way of numbering it apart."""
    sim, t = line
    problem = _problem(t, LINE)
    clusters = find_clusters(len(problem.points.ids), problem.geodetic, problem.n_sets)
    assert len(clusters.size) == 1 and clusters.n_points[0] > 80
    choose_routes(clusters, problem.rays.photo, problem.rays.point, len(problem.photos.ids))
    assert clusters.border.all(), "the cheaper route for a line across the block"
    result = sv.adjust(problem, sv.SolverOptions(network_route=route))
    assert ("numbered apart as the border" if route == "border" else "numbered into the photos' band") \
        in result.network_routes
    assert 0.9 < result.sigma0 < 1.1
    tp = sim["true_points"]
    idx = {p: i for i, p in enumerate(tp["point_id"])}
    net = np.flatnonzero(clusters.of_point >= 0)
    rows = np.array([idx[p] for p in problem.points.ids[net]])
    truth = problem.frame.to_frame(np.stack([tp["X"], tp["Y"], tp["Z"]], -1)[rows])
    err = result.state.points[net] - truth
    err = np.einsum("mij,mj->mi", result.linearization.point_level[net], err)
    q = np.einsum("mi,mij,mj->m", err, np.linalg.inv(result.point_cov[net]), err)
    assert q.sum() < chi2.ppf(0.999, 3 * len(net))
    assert q.sum() > chi2.ppf(0.001, 3 * len(net))


def _sequential_block(tables, route, mixed, monkeypatch):
    """(problem, SequentialBlock) of EVERY_KIND by ``route`` ("border" or "band"), with every
    other network dense when ``mixed``, a-priori variance factor."""
    if mixed:
        monkeypatch.setattr(sv, "choose_routes", _some_band if route == "band" else _some_border)
    problem = _problem(tables, EVERY_KIND)
    opts = sv.SolverOptions(network_route=route, variance_factor="a-priori")
    seq = SequentialBlock(problem, sv.adjust(problem, opts), opts)
    assert seq.structure.clusters.band == (route == "band")
    return problem, seq


def _border_observations(problem, clusters):
    """One active geodetic observation of every kind whose station lies in a network numbered apart."""
    geo = problem.geodetic
    mine = (clusters.border[np.maximum(clusters.of_point[geo.station], 0)] & (clusters.of_point[geo.station] >= 0)
            & geo.active)
    return [int(np.flatnonzero(mine & (geo.kind == k))[0]) for k in np.unique(geo.kind[mine])]


def _assert_equals_dense(seq):
    """The sequential block's solution, v'Pv and cofactors (photos, points, sets, the rays'
    photo-point cross blocks, relative covariances of pairs) against the dense textbook solution
    N^-1 g, N^-1 at its base linearization with its current active observations (1e-9)."""
    from engine.marginals.marginals import Marginals
    from engine.marginals.relative import chosen_pair_covariances
    from dataclasses import replace
    problem, base = seq.problem, seq.base
    lin = base.linearization
    lin = replace(lin, weight=lin.weight * problem.rays.active[:, None],
                  control_weight=lin.control_weight * problem.control.active[:, None])
    glin = sv.GeodeticPart(problem).linearize(base.state, lin.point_level)
    A, p, l, N, g, keep = dense_system(problem, lin, base.fixed, glin[:3])
    x = np.linalg.solve(N, g)
    ours = np.r_[seq.dx_photo.ravel(), seq.dx_point.ravel(), seq.dx_sets][keep]
    assert np.abs(ours - x).max() <= 1e-9 * np.abs(x).max()
    assert seq.vpv == pytest.approx(float(l @ (p * l) - g @ x), rel=1e-12)
    res = seq.result()
    assert res.dof == len(l[p > 0]) - int(keep.sum())
    Q = np.zeros((len(keep), len(keep)))
    Q[np.ix_(keep, keep)] = np.linalg.inv(N)
    n, m = len(problem.photos.ids), len(problem.points.ids)
    blk = lambda i, j: Q[6 * n + 3 * i:6 * n + 3 * i + 3, 6 * n + 3 * j:6 * n + 3 * j + 3]  # noqa: E731
    ref_photo = np.stack([Q[6 * j:6 * j + 6, 6 * j:6 * j + 6] for j in range(n)])
    ref_point = np.stack([blk(i, i) for i in range(m)])
    sd_photo = np.sqrt(np.einsum("nii->ni", ref_photo))
    sd_point = np.sqrt(np.einsum("mii->mi", ref_point))
    assert np.abs((res.photo_cov - ref_photo) / (sd_photo[:, :, None] * sd_photo[:, None, :])).max() < 1e-9
    assert np.abs((res.point_cov - ref_point) / (sd_point[:, :, None] * sd_point[:, None, :])).max() < 1e-9
    assert np.abs(res.orient_sd ** 2 / np.diag(Q)[-problem.n_sets:] - 1).max() < 1e-9
    rays = problem.rays
    q_jp = Marginals.of_result(res, problem.n_sets).photo_point(rays.photo)
    ref = np.stack([Q[6 * j:6 * j + 6, 6 * n + 3 * q:6 * n + 3 * q + 3] for j, q in zip(rays.photo, rays.point)])
    scale = sd_photo[rays.photo][:, :, None] * sd_point[rays.point][:, None, :]
    assert np.abs((q_jp - ref) / scale).max() < 1e-9
    cl = seq.structure.clusters
    tie = np.flatnonzero((cl.of_point < 0) & (np.bincount(rays.point, minlength=m) >= 2))
    inside = np.flatnonzero(cl.of_point == int(np.argmax(cl.n_points * cl.border)))
    pairs = np.r_[np.stack([tie[:12], tie[-12:]], 1), np.stack([inside[:-1], inside[1:]], 1)]
    # the rays' redundancy numbers r = 1 - p a Q a' (the statistics of the updated result)
    k = len(rays.photo)
    aq = A[:2 * k] @ Q[np.ix_(keep, keep)]
    ref_r = (1.0 - p[:2 * k] * np.einsum("ij,ij->i", aq, A[:2 * k])).reshape(k, 2)
    stats = observation_statistics(problem, res)
    act = rays.active
    assert np.abs(stats.ray_r[act] - ref_r[act]).max() < 1e-9
    # and the geodetic observations' (their whitened rows, the last of A; uncorrelated here), by
    # the design matrix of the base linearization: a Q a' sums some ten cofactors of 1e-9 each
    kg = len(problem.geodetic.ids)
    ag = A[-kg:] @ Q[np.ix_(keep, keep)]
    ref_g = 1.0 - np.einsum("ij,ij->i", ag, A[-kg:])
    on = problem.geodetic.active
    assert np.abs(stats.geodetic_r[on] - ref_g[on]).max() < 1e-8
    got = chosen_pair_covariances(problem, res, pairs, seq.solve)        # as updateadjustment does
    ref = np.stack([blk(a, a) + blk(b, b) - blk(a, b) - blk(b, a) for a, b in pairs])
    sd = np.sqrt(np.einsum("pii->pi", ref))
    assert np.abs((got - ref) / (sd[:, :, None] * sd[:, None, :])).max() < 1e-9


@pytest.mark.parametrize("route,mixed", [("border", False), ("border", True), ("band", False), ("band", True)],
                         ids=["all border", "border and dense networks", "all in the band", "band and dense networks"])
def test_geodetic_switches_in_the_border_are_a_linear_update_equal_to_dense(every_kind, route, mixed, monkeypatch):
    """Geodetic observations switched inside networks numbered apart (or into the band, C^-1 of
    the chain's base then by the band's solves): a Woodbury chain on the border's C^-1, equal
    to the dense solution and inverse at the base linearization (1e-9) after one correction and
    after a second (some back on, others off); the dense networks' points follow through the
    photos. Switching off every direction of a set is refused with nothing changed."""
    problem, seq = _sequential_block(every_kind, route, mixed, monkeypatch)
    off = _border_observations(problem, seq.structure.clusters)
    assert len(off) >= 6, "most kinds"
    rep = seq.update(geodetic_off=off)
    assert rep.method == "sequential" and rep.rank == len(off) and rep.drift < 1e-10
    _assert_equals_dense(seq)
    more = _border_observations(problem, seq.structure.clusters)
    rep = seq.update(geodetic_on=off[:3], geodetic_off=more[:2])
    assert rep.method == "sequential" and rep.rank == 5
    _assert_equals_dense(seq)
    geo = problem.geodetic
    cl = seq.structure.clusters
    in_border = cl.border[np.maximum(cl.of_point[geo.station], 0)] & geo.active
    s = int(np.bincount(geo.set_index[in_border & (geo.set_index >= 0)]).argmax())
    members = np.flatnonzero((geo.set_index == s) & geo.active)
    before = (seq.vpv, seq.result().point_cov.copy(), geo.active.copy())
    with pytest.raises(UndeterminedError, match="numbered apart undetermined"):
        seq.update(geodetic_off=members)
    assert seq.vpv == before[0] and np.array_equal(geo.active, before[2])
    assert np.array_equal(seq.result().point_cov, before[1], equal_nan=True)
    _assert_equals_dense(seq)
    if mixed:      # an observation of a dense network with one of the border: re-adjusted
        dense = np.flatnonzero(~cl.border[np.maximum(cl.of_point[geo.station], 0)] & (cl.of_point[geo.station] >= 0)
                               & geo.active)
        rep = seq.update(geodetic_off=[int(dense[0]), more[2]])
        assert rep.method == "re-adjusted" and "outside the networks numbered apart" in rep.reason


@pytest.mark.parametrize("route,mixed", [("border", False), ("border", True), ("band", False), ("band", True)],
                         ids=["all border", "border and dense networks", "all in the band", "band and dense networks"])
def test_image_measurements_in_a_border_block_are_a_linear_update_equal_to_dense(every_kind, route, mixed, monkeypatch):
    """Image measurements switched in a block whose networks are numbered apart: of points
    outside the networks (S and the border's C corrected together, C + E' Ks M^-1 Ks' E, the
    changed points' cofactors anew), of the networks' own points (S, E and V_C together: the
    full inverse's correction), of a dense network's point, both at once, with geodetic
    observations in the same switch
    (and that switch refused whole when its second part would leave a point undetermined), and
    weighted control of a network's point; equal to the dense solution and inverse (1e-9) after
    each; the same from a base numbered into the band."""
    problem, seq = _sequential_block(every_kind, route, mixed, monkeypatch)
    rays = problem.rays
    cnt = np.bincount(rays.point)
    free = np.flatnonzero(~seq.in_cluster[rays.point] & (cnt[rays.point] >= 4))
    off = free[np.unique(rays.point[free], return_index=True)[1]][:6]       # one ray of six points
    rep = seq.update(rays_off=off)
    assert rep.method == "sequential" and rep.rank > 0
    _assert_equals_dense(seq)
    rep = seq.update(geodetic_off=_border_observations(problem, seq.structure.clusters)[:3])
    assert rep.method == "sequential"
    _assert_equals_dense(seq)
    rep = seq.update(rays_on=off[:4])
    assert rep.method == "sequential"
    _assert_equals_dense(seq)
    # the networks' own points: their rays change S, E and V_C together
    border_pt = seq.in_cluster[rays.point] & seq.structure.clusters.border[
        np.maximum(seq.structure.clusters.of_point[rays.point], 0)]
    net = np.flatnonzero(border_pt & (cnt[rays.point] >= 4))
    net = net[np.unique(rays.point[net], return_index=True)[1]][:3]
    rep = seq.update(rays_off=net)
    assert rep.method == "sequential" and rep.rank > 0
    _assert_equals_dense(seq)
    # both kinds in one switch, and back
    rep = seq.update(rays_on=np.r_[net, off[4:]], rays_off=off[:2])
    assert rep.method == "sequential"
    _assert_equals_dense(seq)
    # geodetic observations with image measurements in one switch; one that would leave a point
    # undetermined takes the geodetic part back: the block as it was (to rounding)
    geo_off = _border_observations(problem, seq.structure.clusters)[:2]
    rep = seq.update(geodetic_off=geo_off, rays_off=off[2:4])
    assert rep.method == "sequential"
    _assert_equals_dense(seq)
    before = (seq.vpv, seq.result().point_cov.copy(), problem.geodetic.active.copy(), rays.active.copy())
    lone = np.flatnonzero(~seq.in_cluster & (cnt >= 2) & (np.bincount(rays.point, weights=rays.active) >= 2))[0]
    with pytest.raises(UndeterminedError, match="undetermined"):
        seq.update(geodetic_on=geo_off, rays_off=np.flatnonzero((rays.point == lone) & rays.active)[1:])
    assert np.array_equal(problem.geodetic.active, before[2]) and np.array_equal(rays.active, before[3])
    assert seq.vpv == pytest.approx(before[0], rel=1e-10)
    assert np.nanmax(np.abs(seq.result().point_cov - before[1])) < 1e-10 * np.nanmax(np.abs(before[1]))
    _assert_equals_dense(seq)
    if mixed:      # a ray of a dense network's point (in photos that see its network)
        dense_pt = seq.in_cluster[rays.point] & ~border_pt & (cnt[rays.point] >= 4)
        rep = seq.update(rays_off=np.flatnonzero(dense_pt)[:1])
        assert rep.method == "sequential"
        _assert_equals_dense(seq)
    ctrl = problem.control
    weighted = np.flatnonzero(seq.in_cluster[ctrl.point] & ctrl.active & (ctrl.sigma > 0).all(axis=1))
    if len(weighted):       # weighted control of a network's point
        rep = seq.update(control_off=weighted[:1])
        assert rep.method == "sequential"
        _assert_equals_dense(seq)


def test_sequential_switches_in_a_border_block_equal_the_fresh_result(line):
    """A sequential block on a line numbered apart: its result is the adjustment's; geodetic
    observations switched off are a linear update, and with RELINEARIZE "auto" its first
    Gauss-Newton step decides; image measurements of tie points and of the line's points are
    linear updates too; each equal to a fresh adjustment of the same observations."""
    _, t = line
    problem = _problem(t, LINE)
    result = sv.adjust(problem)
    seq = SequentialBlock(problem, result)
    same = seq.result()
    assert np.abs(same.state.points - result.state.points).max() == 0.0
    assert same.sigma0 == pytest.approx(result.sigma0, rel=1e-12)

    def fresh():
        p = _problem(t, LINE)
        p.geodetic.active[:] = problem.geodetic.active
        p.rays.active[:] = problem.rays.active
        ref = sv.adjust(p)
        got = seq.result()
        assert got.dof == ref.dof
        assert np.abs(got.state.points - ref.state.points).max() < 1e-4
        assert got.sigma0 == pytest.approx(ref.sigma0, rel=1e-6)
        sd, sd_ref = (np.sqrt(np.einsum("mii->mi", c)) for c in (got.point_cov, ref.point_cov))
        assert np.nanmax(np.abs(sd / sd_ref - 1)) < 1e-3
    rep = seq.update(geodetic_off=[3, 10])
    assert rep.method == "sequential" and rep.rank == 2
    fresh()
    rep = seq.update(geodetic_on=[3], relinearize="auto")
    assert rep.method == "sequential" and rep.step_in_sigmas is not None and rep.step_in_sigmas < 0.05
    fresh()
    cnt = np.bincount(problem.rays.point)
    tie = np.flatnonzero(~seq.in_cluster[problem.rays.point] & (cnt[problem.rays.point] >= 5))
    rep = seq.update(rays_off=tie[:3])
    assert rep.method == "sequential"
    fresh()
    net = np.flatnonzero(seq.in_cluster[problem.rays.point] & (cnt[problem.rays.point] >= 5))
    rep = seq.update(rays_off=net[:2])
    assert rep.method == "sequential"
    fresh()


def test_networks_too_large_for_memory_are_refused_by_name(line, monkeypatch):
    """With the memory bound at a few kB, the line's border, its dense block and its band are
    refused with a message that names the network's size and what to do (not a MemoryError
    later)."""
    from engine.errors import InputError
    from engine.linearize import geodetic_block
    _, t = line
    problem = _problem(t, LINE)
    monkeypatch.setattr(geodetic_block, "BORDER_BYTES", 4e3)
    for route, words in (("border", "their border would take"), ("dense", "too large to eliminate as one dense block")):
        clusters = find_clusters(len(problem.points.ids), problem.geodetic, problem.n_sets)
        with pytest.raises(InputError, match=words):
            choose_routes(clusters, problem.rays.photo, problem.rays.point, len(problem.photos.ids), route)
    for route in ("automatic", "band"):     # the band's size is known once its columns are placed
        with pytest.raises(InputError, match=r"258 unknowns \(\d+ of them outside the photos' band\): "
                                             r"their band would take"):
            sv.adjust(_problem(t, LINE), sv.SolverOptions(network_route=route))


@pytest.mark.parametrize("cg_iterations", [300, 1], ids=["conjugate gradients", "fallback to the exact factor"])
def test_an_iterations_step_by_conjugate_gradients_or_its_fallback_equals_dense(every_kind, cg_iterations,
                                                                                 monkeypatch):
    """The iterations' steps solve C dθ = b by conjugate gradients (no F, no C); one that does
    not reach its tolerance (here after a single iteration) is solved by the exact factorization:
    both equal N^-1 g of the dense normal equations."""
    import engine.reduced.network_border as nb
    monkeypatch.setattr(nb, "CG_MAX_ITERATIONS", cg_iterations)
    exact_calls = []
    forward = nb.factor_networks

    def spy(factor, reduced, names, exact=True):
        exact_calls.append(exact)
        return forward(factor, reduced, names, exact)

    monkeypatch.setattr(nb, "factor_networks", spy)
    monkeypatch.setattr(sv, "factor_networks", spy)
    problem = _problem(every_kind, EVERY_KIND)
    start = sv.adjust(_problem(every_kind, EVERY_KIND), sv.SolverOptions(max_iterations=1,
                                                                       require_convergence=False)).state
    setup = sv._set_up(problem, start, "border")
    lin = sv._linearize(problem, setup.state, setup)
    glin = setup.geo.linearize(setup.state, lin.point_level)
    normals = sv._Normals(problem, setup, lin, glin, setup.state.theta)
    exact_calls.clear()
    step = sv._step(problem, setup, normals, 0.0)
    assert step.factorized[4].F is None                       # the step's factorization has no F
    assert exact_calls == ([False] if cg_iterations > 1 else [False, True])
    A, p, l, N, g, keep = dense_system(problem, lin, setup.fixed, glin[:3])
    x = np.linalg.solve(N, g)
    ours = np.r_[step.dx_photo.ravel(), step.dx_point.ravel(), step.dx_sets][keep]
    assert np.abs(ours - x).max() <= 1e-9 * np.abs(x).max()


def test_the_borders_inverse_and_root_from_its_factor_equal_the_dense_inverse():
    # C^-1 and T (T T' = C^-1) by trtri and lauum from the Jacobi-scaled Cholesky factor, on a
    # badly scaled C (columns scaled over six decades)
    from engine.reduced.border import BorderSolution, scaled_cholesky
    rng = np.random.default_rng(17)
    a = rng.normal(size=(60, 60))
    d = 10.0 ** rng.uniform(-3, 3, 60)
    C = (a @ a.T + 60 * np.eye(60)) * np.outer(d, d)
    solution = BorderSolution(None, *scaled_cholesky(C, [str(i) for i in range(60)]))
    Q, T = solution.inverse_and_root()
    ref = np.linalg.inv(C)
    assert np.allclose(Q, ref, rtol=1e-10, atol=1e-12 * np.abs(ref).max())
    assert np.allclose(T @ T.T, ref, rtol=1e-10, atol=1e-12 * np.abs(ref).max())
    assert np.array_equal(Q, Q.T)
    assert not np.tril(T, -1).any()           # upper triangular: NetworkTerms multiplies by it with trmm
