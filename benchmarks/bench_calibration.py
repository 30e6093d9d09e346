"""Self-calibration with GNSS and IMU on the 1000-photo block (issue 12): one camera with its
10 parameters (focal x0 y0 k1 k2 k3 p1 p2 b1 b2) estimated, GNSS on every photo with a shift per
strip (20 strips: 60 more global unknowns), IMU on every photo; against the same block without
them (the plain block), the same block with GNSS and IMU but the camera held and no strip
shifts, and the calibrated block without the strip shifts, in the same run, alternating, each
to convergence with all covariances; then switching
one GNSS observation, one IMU observation and one image measurement off and on in the
calibrated block (linear updates with the border) and the result after each.

    /usr/bin/python3 benchmarks/bench_calibration.py [--repeat N]
"""
import argparse
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))

from cases import BUILD, spec  # noqa: E402
from engine.problem.build import build_problem, tables_from_simulation  # noqa: E402
from engine.sequential.block import SequentialBlock  # noqa: E402
from engine.simulate import simulate_block  # noqa: E402
from engine.solve.solver import adjust  # noqa: E402

# the calibrated block without the strip shifts (its 10 camera parameters the only global
# unknowns; the images' 0.3 m strip shifts then unmodelled, so its sigma0 is about 1.1)
CAMERA_ONLY = "20x50+gnss+calibration, no strip shifts"
CASES = ("20x50", "20x50+gnss", "20x50+gnss+calibration", CAMERA_ONLY)


def problem(name):
    base = "20x50+gnss+calibration" if name == CAMERA_ONLY else name
    build = {"gnss_corrections": "none"} if name == CAMERA_ONLY else BUILD.get(name, {})
    t = tables_from_simulation(simulate_block(spec(base)))
    return build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                         crs="EPSG:32632", **build)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    problems = {name: problem(name) for name in CASES}
    best = {name: float("inf") for name in CASES}
    results = {}
    for _ in range(args.repeat):
        for name in CASES:
            t0 = time.perf_counter()
            r = results[name] = adjust(problems[name])
            seconds = time.perf_counter() - t0
            best[name] = min(best[name], seconds)
            g = r.params.size if r.params is not None else 0
            print(f"{name}: {seconds:.2f} s, {len(r.iterations)} iterations, sigma0 {r.sigma0:.4f}, "
                  f"{g} global unknowns, " + ", ".join(f"{k} {v:.2f}" for k, v in r.timings.items()),
                  flush=True)
    seq = SequentialBlock(problems["20x50+gnss+calibration"], results["20x50+gnss+calibration"])
    p = problems["20x50+gnss+calibration"]
    ray = int(np.flatnonzero(np.bincount(p.rays.point)[p.rays.point] >= 5)[1000])
    ray_key = f"{p.photos.ids[p.rays.photo[ray]]}/{p.points.ids[p.rays.point[ray]]}"
    for key in ("GNSS:S10_025", "IMU:S10_025", ray_key):
        t0 = time.perf_counter()
        rep = seq.switch(off=[key], relinearize=0)
        t1 = time.perf_counter()
        seq.result()
        t2 = time.perf_counter()
        seq.switch(on=[key], relinearize=0)
        t3 = time.perf_counter()
        print(f"toggle {key} with the border: {rep.method}, off {t1 - t0:.3f} s, result {t2 - t1:.3f} s, "
              f"on {t3 - t2:.3f} s", flush=True)
    cal = best["20x50+gnss+calibration"]
    print(f"best of {args.repeat}: " + ", ".join(f"{k} {v:.2f} s" for k, v in best.items()))
    print(f"ratio to the plain block {cal / best['20x50']:.2f}, to the block with GNSS and IMU "
          f"{cal / best['20x50+gnss']:.2f}; without the strip shifts {best[CAMERA_ONLY] / best['20x50']:.2f}")


if __name__ == "__main__":
    main()
