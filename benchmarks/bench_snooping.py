"""Data snooping with elimination on the 1000-photo block with 10 planted blunders, against one
adjustment of the same block in the same run (issue 5: at most 3 times).

usage: /usr/bin/python3 benchmarks/bench_snooping.py [--case 20x50] [--max-rejections 20]
       [--rule familywise|per-test|montecarlo] [--draws 1000]
Blunders of 1.5 to 3 times each measurement's MDB in x (at the tests' level of the rule, from an
adjustment of the clean block; image noise 5 micrometres) are added to x of measurements of 10
tie points seen 5 times or more. Timed: the adjustment
(from the approximations, with every covariance), the observation statistics once, and the data
snooping (sequential set-up, one statistics computation per step, the rejections as sequential
updates, the final relinearization to convergence); then the cross-validation of all control
points by sequential downdates, and the variance component estimation (iterated, each iteration
one statistics computation and one warm re-adjustment). Results: benchmarks/results/snooping.json
(the other rules: snooping-<rule>.json).
"""
import argparse
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", default="20x50")
    ap.add_argument("--max-rejections", type=int, default=20)
    ap.add_argument("--rule", choices=("familywise", "per-test", "montecarlo"), default="familywise",
                    help="critical values of the tests (engine.quality.critical, engine.quality.montecarlo)")
    ap.add_argument("--draws", type=int, default=1000, help="of the Monte Carlo critical value")
    args = ap.parse_args()
    from engine.quality.workflow import QualityOptions
    options = QualityOptions(rule=args.rule, mc_draws=args.draws)
    import numpy as np
    from cases import spec
    from engine.problem.build import build_problem, tables_from_simulation
    from engine.sequential.block import SequentialBlock
    from engine.simulate import simulate_block
    from engine.quality.snooping import data_snooping
    from engine.solve.solver import adjust
    from engine.quality.statistics import observation_statistics
    from engine.problem.tables import Table
    t = tables_from_simulation(simulate_block(spec(args.case)))
    meas = t["measurements"]
    cols = {k: np.asarray(v).copy() for k, v in meas.columns.items()}
    cols["x"] = cols["x"].astype(float)
    ids, counts = np.unique(cols["point_id"], return_counts=True)
    well = set(ids[counts >= 5]) - set(t["control"].ids("point_id"))
    rng = np.random.default_rng(7)
    rows = rng.choice(np.flatnonzero(np.isin(cols["point_id"], list(well))), 10, replace=False)
    # sizes of 1.5 to 3 times each ray's MDB in x at the rule's level, from the clean block
    clean = build_problem(t["cameras"], t["photos"], meas, t["control"], frame="geodetic", crs="EPSG:32632")
    clean_result = adjust(clean)
    critical, t_mc = None, 0.0
    if args.rule == "montecarlo":      # the clean block's, for the planted sizes
        from engine.quality.montecarlo import monte_carlo_critical_value
        critical = monte_carlo_critical_value(clean, clean_result, observation_statistics(
            clean, clean_result, tests_only=True), options.alpha_family, args.draws)[0]
    clean_stats = observation_statistics(clean, clean_result, options.test_alpha(clean, critical), options.power,
                                         tests_only=True)
    ray_of = {f"{clean.photos.ids[j]}/{clean.points.ids[q]}": a
              for a, (j, q) in enumerate(zip(clean.rays.photo, clean.rays.point))}
    mdb = clean_stats.ray_mdb[[ray_of[f"{cols['photo_id'][i]}/{cols['point_id'][i]}"] for i in rows], 0]
    sizes = np.linspace(1.5, 3.0, 10) * mdb
    cols["x"][rows] += sizes
    planted = {f"{cols['photo_id'][i]}/{cols['point_id'][i]}" for i in rows}
    t["measurements"] = Table(meas.name, cols, meas.rows, meas.fields)
    p = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                      crs="EPSG:32632")
    t0 = time.perf_counter()
    result = adjust(p)
    t_adjust = time.perf_counter() - t0
    t0 = time.perf_counter()
    observation_statistics(p, result)
    t_stats = time.perf_counter() - t0
    mc = None
    if args.rule == "montecarlo":      # timed: the block's own Monte Carlo critical value
        from engine.quality.montecarlo import monte_carlo_critical_value
        t0 = time.perf_counter()
        mc = monte_carlo_critical_value(p, result, observation_statistics(p, result, tests_only=True),
                                        options.alpha_family, args.draws)
        t_mc = time.perf_counter() - t0
        critical = mc[0]
    t0 = time.perf_counter()
    seq = SequentialBlock(p, result)
    rep = data_snooping(seq, options.test_alpha(p, critical), max_rejections=args.max_rejections,
                        alpha_family=options.alpha_family if args.rule == "familywise" else None)
    t_snoop = time.perf_counter() - t0
    keys = [r.key for r in rep.rejections]
    from engine.quality.cross_validation import cross_validate_control
    from engine.quality.vce import estimate_variance_components
    t0 = time.perf_counter()
    cv = cross_validate_control(seq)
    t_cv = time.perf_counter() - t0
    t0 = time.perf_counter()
    _, vce = estimate_variance_components(p, seq.result())
    t_vce = time.perf_counter() - t0
    out = {"case": args.case, "rule": args.rule, "critical_w": round(rep.critical_value, 3),
           "monte_carlo_s": t_mc, "monte_carlo_band": None if mc is None else [round(v, 3) for v in mc[1]],
           "draws": args.draws if mc is not None else 0,
           "photos": len(p.photos.ids), "measurements": len(p.rays.photo),
           "adjustment_s": t_adjust, "statistics_s": t_stats, "snooping_s": t_snoop,
           "ratio": t_snoop / t_adjust, "rejected": len(keys),
           "planted_found": len(planted & set(keys)), "planted": len(planted),
           "planted_mm": [round(float(v), 4) for v in sizes], "planted_mdb_mm": [round(float(v), 4) for v in mdb],
           "other_rejected": len(set(keys) - planted), "stopped": rep.stopped,
           "first_10_are_planted": set(keys[:10]) == planted,
           "w_of_others": [round(abs(r.w), 2) for r in rep.rejections if r.key not in planted],
           "cross_validation_s": t_cv, "control_points": len(cv.rows),
           "variance_components_s": t_vce, "vce_iterations": vce.iterations,
           "vce_factors": {g: round(float(f), 4) for g, f in zip(vce.groups, vce.factors)}}
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    name = "snooping.json" if args.rule == "familywise" else f"snooping-{args.rule}.json"
    with open(os.path.join(HERE, "results", name), "w") as fh:
        json.dump(out, fh, indent=2)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
