"""False alarms of error-free blocks by size (issue 13): for blocks of about 500, 5,000 and
50,000 tested components, many seeds each, the share of blocks with any observation test above
the critical value of the family-wise rule (Šidák, alpha 0.05 for the largest test) and of the
per-test rule (alpha 0.001 each), with the 99.9 % binomial interval of the family-wise share.

    /usr/bin/python3 benchmarks/bench_false_alarms.py [--seeds 200,100,30]

Results: benchmarks/results/false_alarms.json.
"""
import argparse
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

SIZES = {"500": dict(strips=2, photos_per_strip=5, points_per_photo=30),
         "5000": dict(strips=3, photos_per_strip=6, points_per_photo=140),
         "50000": dict(strips=6, photos_per_strip=12, points_per_photo=350)}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="200,100,30", help="seeds per size, in the order of SIZES")
    args = ap.parse_args()
    from scipy.stats import beta, norm
    from engine.problem.build import build_problem, tables_from_simulation
    from engine.quality.critical import count_of_tests, sidak_alpha
    from engine.quality.statistics import observation_statistics
    from engine.simulate import SimulationSpec, simulate_block
    from engine.solve.solver import SolverOptions, adjust
    out = {}
    for (name, size), seeds in zip(SIZES.items(), (int(s) for s in args.seeds.split(","))):
        t0 = time.perf_counter()
        family = per_test = 0
        tests = []
        for seed in range(1, seeds + 1):
            spec = SimulationSpec(seed=seed, crs="EPSG:32632", **size)
            t = tables_from_simulation(simulate_block(spec))
            p = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                              crs="EPSG:32632")
            r = adjust(p, SolverOptions(variance_factor="a-priori"))
            n = count_of_tests(p)
            a = sidak_alpha(0.05, n)
            st = observation_statistics(p, r, a, 0.8, tests_only=True)
            w = np.r_[np.abs(st.ray_w).ravel(), np.abs(st.control_w).ravel()]
            w = w[np.isfinite(w)]
            family += bool(w.max() > norm.ppf(1 - a / 2))
            per_test += bool(w.max() > norm.ppf(1 - 0.0005))
            tests.append(n)
        lo, hi = (beta.ppf(0.0005, family, seeds - family + 1) if family else 0.0,
                  beta.ppf(0.9995, family + 1, seeds - family))
        out[name] = {"seeds": seeds, "tested_components": int(np.mean(tests)), "familywise_flagged": family,
                     "familywise_share": family / seeds, "familywise_999_interval": [lo, hi],
                     "per_test_flagged": per_test, "per_test_share": per_test / seeds,
                     "seconds": time.perf_counter() - t0}
        print(name, json.dumps(out[name]), flush=True)
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "false_alarms.json"), "w") as fh:
        json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()
