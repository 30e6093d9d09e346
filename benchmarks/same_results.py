"""Whether two versions of the engine give the same results: records the outputs of sequential
updates (rays, control, geodetic networks) and data snooping on the test blocks, then compares
two records. For redesigns that must not change results (issue 11):

    /usr/bin/python3 benchmarks/same_results.py record before.npz      # in the old work tree
    /usr/bin/python3 benchmarks/same_results.py record after.npz       # in this one
    /usr/bin/python3 benchmarks/same_results.py compare before.npz after.npz

Standardized residuals w of components with a redundancy near 0 are a ratio of two roundings:
they are reported apart, not counted in the worst relative difference.
"""
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def record(path):
    sys.path.insert(0, ROOT)
    sys.path.insert(0, os.path.join(ROOT, "tests", "engine_tests"))
    import test_sequential as ts
    from engine.quality.snooping import data_snooping
    from engine.quality.statistics import observation_statistics
    from engine.sequential.block import SequentialBlock
    from engine.solve.solver import adjust
    out = {}

    def rec(tag, seq):
        r = seq.result()
        out.update({tag + "/pts": r.state.points, tag + "/cen": r.state.centres, tag + "/pcov": r.point_cov,
                    tag + "/phcov": r.photo_cov, tag + "/s0": np.array([r.sigma0, r.dof]),
                    tag + "/rres": r.ray_residual})
        if seq.statistics_current:
            out[tag + "/w"] = observation_statistics(seq.problem, r, 0.001).ray_w
    t = ts.tables_from_simulation(ts.simulate_block(ts.SPEC))
    p = ts.fresh_problem(t)
    seq = SequentialBlock(p, adjust(p))
    rays = ts.well_observed_rays(p, 5)[::9][:12]
    seq.update(rays_off=rays[:4]); rec("a1", seq)
    seq.update(rays_off=rays[4:8], control_off=[0, 1]); rec("a2", seq)
    seq.update(rays_on=rays[:4], control_on=[0]); rec("a3", seq)
    seq.update(rays_off=rays[8:], relinearize=1); rec("a4", seq)
    tg = ts.tables_from_simulation(ts.simulate_block(ts.GEO_SPEC))
    p = ts.fresh_problem(tg, geodetic=True)
    seq = SequentialBlock(p, adjust(p))
    off = [int(np.flatnonzero(p.geodetic.kind == k)[0]) for k in np.unique(p.geodetic.kind)]
    seq.update(geodetic_off=off); rec("g1", seq)
    cnt = np.bincount(p.rays.point)
    net = np.flatnonzero(seq.in_cluster[p.rays.point] & (cnt[p.rays.point] >= 3))
    net_rays = net[np.unique(p.rays.point[net], return_index=True)[1]][:4]
    seq.update(rays_off=net_rays, geodetic_off=[off[0] + 1]); rec("g2", seq)
    seq.update(rays_on=net_rays, geodetic_on=off); rec("g3", seq)
    p = ts.fresh_problem(t)
    p.rays.xy[10] += 0.05
    p.rays.xy[200] -= 0.04
    seq = SequentialBlock(p, adjust(p))
    report = data_snooping(seq, 0.001, max_rejections=5)
    out["snoop/keys"] = np.array([str(r.key) for r in report.rejections])
    rec("s1", seq)
    np.savez(path, **out)
    print(f"{len(out)} arrays recorded in {path}")


def compare(path_a, path_b):
    a, b = np.load(path_a), np.load(path_b)
    if set(a.files) != set(b.files):
        sys.exit(f"different arrays: {sorted(set(a.files) ^ set(b.files))}")
    worst = 0.0
    for key in a.files:
        x, y = a[key], b[key]
        if x.dtype.kind in "US":
            if not np.array_equal(x, y):
                sys.exit(f"{key} differs: {x} / {y}")
            continue
        if key.endswith("/w"):
            ok = np.isfinite(x) & np.isfinite(y)
            print(f"{key}: {int((np.isnan(x) != np.isnan(y)).sum())} NaN differ, largest difference "
                  f"{np.abs(x[ok] - y[ok]).max(initial=0):.2g}")
            continue
        if not np.array_equal(np.isnan(x), np.isnan(y)):
            sys.exit(f"{key}: NaN at other places")
        ok = ~np.isnan(x)
        d = np.abs(x[ok] - y[ok]).max(initial=0) / max(np.abs(x[ok]).max(initial=0), 1e-300)
        worst = max(worst, d)
    print(f"worst relative difference of parameters, cofactors and residuals: {worst:.2g}")


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "record":
        record(sys.argv[2])
    elif len(sys.argv) == 4 and sys.argv[1] == "compare":
        compare(sys.argv[2], sys.argv[3])
    else:
        sys.exit(__doc__)
