"""Data snooping by sequential elimination (engine.quality.snooping) on simulated blocks with gross
errors put into known observations: all found and eliminated, no good observation rejected at
alpha 0.001, the final result equal to a clean adjustment without them, and the same rejections
as repeated full adjustments."""
import numpy as np
import pytest
from scipy.stats import norm

from engine.problem.build import build_problem, tables_from_simulation
from engine.problem.keys import control_keys, ray_keys
from engine.sequential.block import SequentialBlock
from engine.simulate import SimulationSpec, simulate_block
from engine.quality.snooping import data_snooping
from engine.solve.solver import adjust
from engine.quality.statistics import observation_statistics
from engine.problem.tables import Table

# image noise 3 micrometres: the smallest MDB of this block is then about 14 micrometres, so
# that blunders of 20 to 50 micrometres are detectable (at 5 micrometres it is 24: a 20
# micrometre blunder would be below it). The seed is one whose clean block has no |w| above
# the critical value (checked below): with some 3,600 tests at alpha 0.001 a false alarm is
# otherwise expected about every third block.
SPEC = SimulationSpec(strips=3, photos_per_strip=6, points_per_photo=40, seed=22, crs="EPSG:32632",
                      centre=(500000.0, 5000000.0), image_noise=0.003)


def _planted(t, image=(0.020, 0.035, 0.050), control_m=1.0):
    """Tables with image blunders (mm, added to x of measurements of points seen 5+ times) and
    one control point moved by ``control_m`` in X; returns (tables, planted keys)."""
    t = dict(t)
    meas = t["measurements"]
    cols = {k: np.asarray(v).copy() for k, v in meas.columns.items()}
    cols["x"] = cols["x"].astype(float)
    ids, counts = np.unique(cols["point_id"], return_counts=True)
    well = set(ids[counts >= 5])
    ctrl_ids = set(t["control"].ids("point_id"))
    keys, used_points = [], set()
    for i, pid in enumerate(cols["point_id"]):
        if len(keys) == len(image):
            break
        if pid in well and pid not in ctrl_ids and pid not in used_points:
            cols["x"][i] += image[len(keys)]
            keys.append(f"{cols['photo_id'][i]}/{pid}")
            used_points.add(pid)
    t["measurements"] = Table(meas.name, cols, meas.rows, meas.fields)
    c = t["control"]
    ccols = {k: np.asarray(v, dtype=object).copy() for k, v in c.columns.items()}
    j = next(i for i, k in enumerate(ccols["kind"]) if k == "full")
    ccols["X"][j] = float(ccols["X"][j]) + control_m
    keys.append(f"GCP:{ccols['point_id'][j]}")
    t["control"] = Table(c.name, ccols, c.rows, c.fields)
    return t, keys


def _problem(t):
    return build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                         crs="EPSG:32632")


def _keys(p):
    return np.r_[ray_keys(p), control_keys(p)]


def test_planted_blunders_are_found_and_the_result_equals_the_clean_block():
    clean = tables_from_simulation(simulate_block(SPEC))
    c = _problem(clean)
    st = observation_statistics(c, adjust(c))
    crit = norm.ppf(1 - 0.001 / 2)
    assert np.nanmax(np.abs(st.ray_w)) < crit and np.nanmax(np.abs(st.control_w)) < crit   # precondition
    assert np.nanmin(st.ray_mdb) < 0.020
    t, planted = _planted(clean)
    p = _problem(t)
    seq = SequentialBlock(p, adjust(p))
    rep = data_snooping(seq, alpha=0.001)
    assert sorted(r.key for r in rep.rejections) == sorted(planted)
    assert "no test value" in rep.stopped
    # the clean tables without the planted observations, adjusted from scratch
    q = _problem(clean)
    keys = _keys(q)
    off = np.isin(keys, planted)
    q.rays.active[off[:len(q.rays.photo)]] = False
    q.control.active[off[len(q.rays.photo):]] = False
    ref = adjust(q)
    res = seq.result()
    # every observation but the planted ones is the same in both: same solution
    assert res.dof == ref.dof
    good = ~np.isin(p.points.ids, [k.split("/")[-1].replace("GCP:", "") for k in planted])
    assert np.abs(res.state.points[good] - ref.state.points[good]).max() < 1e-4
    sd = np.sqrt(np.einsum("mii->mi", res.point_cov[good]))
    sd_ref = np.sqrt(np.einsum("mii->mi", ref.point_cov[good]))
    assert np.abs(sd / sd_ref - 1).max() < 1e-3
    # and no remaining test above the critical value
    st = observation_statistics(p, res)
    assert np.nanmax(np.abs(st.ray_w[p.rays.active])) < norm.ppf(1 - 0.0005)


def test_rejections_equal_repeated_full_adjustments():
    t, planted = _planted(tables_from_simulation(simulate_block(SPEC)), image=(0.025, 0.045), control_m=0.3)
    p = _problem(t)
    seq = SequentialBlock(p, adjust(p))
    rep = data_snooping(seq, alpha=0.001)
    # the textbook way: adjust, test, remove the largest, adjust again ...
    q = _problem(t)
    keys = _keys(q)
    crit = norm.ppf(1 - 0.001 / 2)
    seen = []
    for _ in range(10):
        res = adjust(q)
        st = observation_statistics(q, res)
        both = np.r_[np.where(q.rays.active[:, None] & np.isfinite(st.ray_w), np.abs(st.ray_w), -1.0),
                     np.where(q.control.active[:, None] & np.isfinite(st.control_w[:, :2]),
                              np.abs(st.control_w[:, :2]), -1.0)]
        w = np.r_[both[:len(q.rays.photo)].max(axis=1), np.maximum(
            both[len(q.rays.photo):].max(axis=1),
            np.where(q.control.active & np.isfinite(st.control_w[:, 2]), np.abs(st.control_w[:, 2]), -1.0))]
        i = int(np.argmax(w))
        if w[i] <= crit:
            break
        seen.append(str(keys[i]))
        if i < len(q.rays.photo):
            q.rays.active[i] = False
        else:
            q.control.active[i - len(q.rays.photo)] = False
    assert [r.key for r in rep.rejections] == seen
    assert sorted(seen) == sorted(planted)


def test_a_distance_off_by_5_cm_is_found_in_a_block_with_geodetic_observations():
    spec = SimulationSpec(strips=2, photos_per_strip=6, points_per_photo=30, seed=5, crs="EPSG:32632",
                          centre=(600000.0, 5100000.0), image_noise=0.003,
                          geodetic={"slope_distance": 12, "zenith": 10, "height_difference": 8},
                          geodetic_points=0.15)
    clean = tables_from_simulation(simulate_block(spec))
    t = dict(clean)
    g = t["geodetic"]
    cols = {k: np.asarray(v, dtype=object).copy() for k, v in g.columns.items()}
    i = next(n for n, k in enumerate(cols["kind"]) if k == "slope_distance")
    cols["value"][i] = float(cols["value"][i]) + 0.05
    t["geodetic"] = Table(g.name, cols, g.rows, g.fields)

    def problem(tables):
        return build_problem(tables["cameras"], tables["photos"], tables["measurements"], tables["control"],
                             frame="geodetic", crs="EPSG:32632", geodetic=tables["geodetic"])
    p = problem(t)
    seq = SequentialBlock(p, adjust(p))
    rep = data_snooping(seq)
    assert [r.key for r in rep.rejections] == [str(cols["obs_id"][i])]      # it, and nothing else
    assert rep.rejections[0].kind == "geodetic" and not p.geodetic.active[i]
    q = problem(clean)
    q.geodetic.active[i] = False
    ref = adjust(q)
    res = seq.result()
    assert res.dof == ref.dof
    assert np.abs(res.state.points - ref.state.points).max() < 1e-4


def test_after_elimination_every_row_equals_a_fresh_adjustment_without_the_rejected():
    """Blunders in three rays, one control point and one ray of a tie point seen twice (in x,
    its one redundant direction, about 3 of its MDBs); BLUNDERS
    eliminate with the defaults (family-wise critical value): the planted ones are rejected and
    nothing else, the point of two rays dropped with both its rays as one rejection (the two
    rays have the same test: the blunder cannot be placed in one); then every row of the
    residual table (redundancy, w, tau, MDB, 2D test, external reliability, flag, reason) equals
    that of a fresh adjustment of the block without the rejected observations."""
    from engine.quality.snooping import rejected_rows
    from engine.quality.statistics import observation_rows
    from engine.quality.workflow import QualityOptions, assess_quality
    clean = tables_from_simulation(simulate_block(SPEC))
    t, planted = _planted(clean, image=(0.030, 0.045, 0.060))
    meas = t["measurements"]
    cols = {k: np.asarray(v).copy() for k, v in meas.columns.items()}
    ids, counts = np.unique(cols["point_id"], return_counts=True)
    controls = set(t["control"].ids("point_id"))
    i2 = next(i for i, pid in enumerate(cols["point_id"]) if pid in set(ids[counts == 2]) - controls)
    cols["x"] = cols["x"].astype(float)
    cols["x"][i2] += 0.080      # along the strips: the redundant direction of a point seen twice
    t["measurements"] = Table(meas.name, cols, meas.rows, meas.fields)
    pair_point = str(cols["point_id"][i2])
    p = _problem(t)
    q = assess_quality(p, adjust(p), QualityOptions(blunders="eliminate"), lambda r: SequentialBlock(p, r))
    rejected = q.snooping.rejections
    dropped = [r for r in rejected if r.point]
    assert len(dropped) == 1 and dropped[0].point == pair_point and len(dropped[0].also) == 1
    assert sorted(r.key for r in rejected if not r.point) == sorted(planted)
    assert "no test value" in q.snooping.stopped
    rows = observation_rows(p, q.stats, q.alpha, rejected_rows(p, q.snooping))
    # the fresh adjustment without them
    f = _problem(t)
    off_rays = [r.index for r in rejected if r.kind == "image"] + [j for r in rejected for j in r.also]
    f.rays.active[off_rays] = False
    f.control.active[[r.index for r in rejected if r.kind == "control"]] = False
    fr = adjust(f)
    fresh = observation_rows(f, observation_statistics(f, fr, q.alpha), q.alpha, rejected_rows(f, q.snooping))
    assert np.isin(pair_point, f.points.ids[fr.absent])
    for name in ("redundancy", "w", "tau", "mdb", "test_2d", "external"):
        a, b = rows[name].astype(float), fresh[name].astype(float)
        assert np.array_equal(np.isfinite(a), np.isfinite(b)), name
        both = np.isfinite(a)
        np.testing.assert_allclose(a[both], b[both], rtol=1e-5, atol=1e-9, err_msg=name)
    assert list(rows["flag"]) == list(fresh["flag"])
    assert list(rows["reason"]) == list(fresh["reason"])
    # the two rays of the dropped point carry the reason
    k = np.flatnonzero(np.isin(np.arange(len(p.rays.photo)), [dropped[0].index, dropped[0].also[0]]))
    assert all("dropped with its two rays" in rows["reason"][i] for i in k)


def test_blunders_of_one_and_a_half_to_three_mdb_are_all_found_over_many_blocks():
    """60 blocks (3 x 6 photos, image noise 3 micrometres), each with blunders of 1.5 to 3 of
    their MDBs (at the family-wise level, from the clean block) in three rays of points seen
    exactly four times (their rays' tests are correlated with their neighbours' in the same
    strip) and in the height of a control point seen four times or more; BLUNDERS
    eliminate with the defaults:
    every planted blunder is found in every block; a block with a further rejection is a false
    alarm of the clean remainder, which the family-wise level allows in 5 % of blocks at most
    (binomial bound); in the others the result equals the clean adjustment without exactly the
    planted observations."""
    from scipy.stats import binom
    from engine.quality.workflow import QualityOptions, assess_quality
    seeds, extra = 60, 0
    opts = QualityOptions(blunders="eliminate")
    for seed in range(1, seeds + 1):
        spec = SimulationSpec(strips=3, photos_per_strip=6, points_per_photo=40, seed=seed,
                              crs="EPSG:32632", image_noise=0.003)
        clean_t = tables_from_simulation(simulate_block(spec))
        c = _problem(clean_t)
        st = observation_statistics(c, adjust(c), opts.test_alpha(c), 0.8, tests_only=True)
        rng = np.random.default_rng(seed)
        n_rays = np.bincount(c.rays.point, minlength=len(c.points.ids))
        in_control = np.zeros(len(c.points.ids), bool)
        in_control[c.control.point] = True
        four = np.flatnonzero((n_rays[c.rays.point] == 4) & ~in_control[c.rays.point])
        chosen, seen = [], set()
        for a in rng.permutation(four):
            if c.rays.point[a] not in seen:
                seen.add(c.rays.point[a])
                chosen.append(int(a))
            if len(chosen) == 3:
                break
        t = dict(clean_t)
        meas = t["measurements"]
        cols = {k: np.asarray(v).copy() for k, v in meas.columns.items()}
        row_of = {f"{a}/{b}": i for i, (a, b) in enumerate(zip(cols["photo_id"], cols["point_id"]))}
        keys = ray_keys(c)
        planted = []
        for a in chosen:
            comp = int(rng.integers(2))
            name = "xy"[comp]
            cols[name] = cols[name].astype(float)
            cols[name][row_of[str(keys[a])]] += rng.uniform(1.5, 3.0) * st.ray_mdb[a, comp] * rng.choice([-1, 1])
            planted.append(str(keys[a]))
        t["measurements"] = Table(meas.name, cols, meas.rows, meas.fields)
        ctrl = t["control"]
        ccols = {k: np.asarray(v, dtype=object).copy() for k, v in ctrl.columns.items()}
        # a height control point seen four times or more (the block's corners, seen twice or
        # three times, cannot be told from their rays: that separability is left to do)
        seen4 = set(c.points.ids[n_rays >= 4])
        j = next(i for i, (kind, pid) in enumerate(zip(ccols["kind"], ccols["point_id"]))
                 if kind in ("full", "vertical") and pid in seen4)
        g = int(np.flatnonzero(c.points.ids[c.control.point] == ccols["point_id"][j])[0])
        ccols["Z"][j] = float(ccols["Z"][j]) + rng.uniform(1.5, 3.0) * st.control_mdb[g, 2]
        planted.append(f"GCP:{ccols['point_id'][j]}")
        t["control"] = Table(ctrl.name, ccols, ctrl.rows, ctrl.fields)
        p = _problem(t)
        q = assess_quality(p, adjust(p), opts, lambda r: SequentialBlock(p, r))
        rejected = {r.key for r in q.snooping.rejections}
        assert set(planted) <= rejected, (seed, set(planted) - rejected)
        if rejected != set(planted):
            extra += 1
            continue
        ref = _problem(clean_t)
        off = np.isin(_keys(ref), planted)
        ref.rays.active[off[:len(ref.rays.photo)]] = False
        ref.control.active[off[len(ref.rays.photo):]] = False
        r_ref, res = adjust(ref), q.result
        # in the CRS: the two problems' frames are centred on their own (differing) inputs
        diff = p.frame.from_frame(res.state.points) - ref.frame.from_frame(r_ref.state.points)
        assert res.dof == r_ref.dof and np.abs(diff).max() < 1e-4, seed
    assert extra <= binom.ppf(0.999, seeds, 0.05), extra


def test_the_re_test_of_a_rejected_ray_is_its_test_back_in():
    """Re-insertion compares a rejected ray's test with the critical value: computed from its
    predicted residual and cofactor while it is off (v = Q_ll Q_o^-1 v_o, Q_vv = Q_ll Q_o^-1 Q_ll),
    it equals the larger |w| the ray has once switched back on (a linear update both ways), for
    rays with blunders and without; a per-coordinate predicted |w| would not."""
    from engine.quality.snooping import _retest
    t, planted = _planted(tables_from_simulation(simulate_block(SPEC)), image=(0.030,), control_m=0.3)
    p = _problem(t)
    seq = SequentialBlock(p, adjust(p))
    keys = list(ray_keys(p))
    n_rays = np.bincount(p.rays.point)
    many = [int(a) for a in np.flatnonzero(n_rays[p.rays.point] >= 4)]
    differs = 0
    for i in [keys.index(planted[0])] + many[5:200:60]:
        seq.update(rays_off=[i])
        off = observation_statistics(p, seq.result(), 0.001, tests_only=True)
        predicted = _retest(off, "image", i, p)
        seq.update(rays_on=[i])
        on = observation_statistics(p, seq.result(), 0.001, tests_only=True)
        back = float(np.nanmax(np.abs(on.ray_w[i])))
        assert predicted == pytest.approx(back, rel=1e-6), (i, predicted, back)
        differs += abs(float(np.nanmax(np.abs(off.ray_w[i]))) - back) > 1e-3 * back
    assert differs >= 1


def test_a_blunder_that_cannot_be_separated_is_reported_with_its_correlation():
    """A height blunder of 2.1 MDB on a control point at the block's corner, seen in two
    photos: its Z test and the x-parallax test of one of its rays are correlated beyond 0.9
    (dense-checked in test_separability.py), so data snooping cannot know which holds the
    blunder; it rejects one and reports the other with rho, in the report and in the rejected
    row's reason."""
    from engine.quality.snooping import rejected_rows
    from engine.quality.statistics import observation_rows
    from engine.quality.workflow import QualityOptions, assess_quality
    spec = SimulationSpec(strips=3, photos_per_strip=6, points_per_photo=40, seed=25, crs="EPSG:32632",
                          image_noise=0.003)
    t = tables_from_simulation(simulate_block(spec))
    c = _problem(t)
    opts = QualityOptions(blunders="eliminate")
    st = observation_statistics(c, adjust(c), opts.test_alpha(c), 0.8, tests_only=True)
    ctrl = t["control"]
    ccols = {k: np.asarray(v, dtype=object).copy() for k, v in ctrl.columns.items()}
    j = next(i for i, kind in enumerate(ccols["kind"]) if kind == "full")
    pid = str(ccols["point_id"][j])
    g = int(np.flatnonzero(c.points.ids[c.control.point] == pid)[0])
    assert np.count_nonzero(c.rays.point == c.control.point[g]) == 2
    ccols["Z"][j] = float(ccols["Z"][j]) + 2.1 * st.control_mdb[g, 2]
    t["control"] = Table(ctrl.name, ccols, ctrl.rows, ctrl.fields)
    p = _problem(t)
    q = assess_quality(p, adjust(p), opts, lambda r: SequentialBlock(p, r))
    first = q.snooping.rejections[0]
    assert first.key == f"GCP:{pid}" or first.key.endswith(f"/{pid}")
    assert len(q.snooping.inseparable) >= 1
    a, b, rho = q.snooping.inseparable[0]
    assert a == first.key and abs(rho) > 0.9 and (b == f"GCP:{pid}" or b.endswith(f"/{pid}")) and a != b
    rows = observation_rows(p, q.stats, q.alpha, rejected_rows(p, q.snooping))
    keys = _keys(p)
    assert "not separable from " + b in rows["reason"][list(keys).index(first.key)]


def test_geodetic_blunders_are_found_or_reported_with_their_inseparable_partner():
    """40 blocks with distances, zenith angles and height differences, a blunder of 1.5 to 3
    of its MDB (at the family-wise level) in one geodetic observation with redundancy above
    0.3: it is rejected, or the observation rejected in its place is reported not separable
    from it (two measurements of one quantity have the same test, |rho| near 1); further
    rejections stay within the family-wise rate."""
    from scipy.stats import binom
    from engine.geometry.geodetic import ANGULAR
    from engine.problem.geodetic_tables import from_radians
    from engine.quality.workflow import QualityOptions, assess_quality

    def problem(tb):
        return build_problem(tb["cameras"], tb["photos"], tb["measurements"], tb["control"],
                             frame="geodetic", crs="EPSG:32632", geodetic=tb["geodetic"])
    seeds, extra, inseparable = 40, 0, 0
    opts = QualityOptions(blunders="eliminate")
    for seed in range(1, seeds + 1):
        spec = SimulationSpec(strips=2, photos_per_strip=6, points_per_photo=30, seed=seed, crs="EPSG:32632",
                              image_noise=0.003, geodetic={"slope_distance": 12, "zenith": 10,
                                                           "height_difference": 8}, geodetic_points=0.15)
        clean = tables_from_simulation(simulate_block(spec))
        c = problem(clean)
        st = observation_statistics(c, adjust(c), opts.test_alpha(c), 0.8, tests_only=True)
        rng = np.random.default_rng(seed)
        g = clean["geodetic"]
        cols = {k: np.asarray(v, dtype=object).copy() for k, v in g.columns.items()}
        i = int(rng.choice(np.flatnonzero(np.isfinite(st.geodetic_mdb) & (st.geodetic_r > 0.3))))
        mdb = st.geodetic_mdb[i]
        if c.geodetic.kind[i] in ANGULAR:       # the MDB in the table's unit of the observation
            mdb = float(from_radians(np.array([mdb]), c.geodetic_units[i:i + 1])[0])
        cols["value"][i] = float(cols["value"][i]) + rng.uniform(1.5, 3.0) * mdb * rng.choice([-1, 1])
        t = dict(clean)
        t["geodetic"] = Table(g.name, cols, g.rows, g.fields)
        p = problem(t)
        q = assess_quality(p, adjust(p), opts, lambda r: SequentialBlock(p, r))
        want = str(cols["obs_id"][i])
        keys = [r.key for r in q.snooping.rejections]
        partners = {(a, b) for a, b, rho in q.snooping.inseparable if abs(rho) > 0.9}
        if want not in keys:
            assert any(b == want for _, b in partners), (seed, want, keys, q.snooping.inseparable)
            inseparable += 1
        explained = {want} | {a for a, b in partners if b == want}
        extra += any(k not in explained for k in keys)
    assert inseparable < seeds // 4
    assert extra <= binom.ppf(0.999, seeds, 0.05), extra
