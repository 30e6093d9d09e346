"""Where a draw of the Monte Carlo critical value goes (engine.quality.montecarlo), on the
1000-photo block: drawing the noise alone, one batch of adjusted noise in one thread, and the
whole critical value in one and in two threads.

usage: /usr/bin/python3 benchmarks/profile_montecarlo.py [--case 20x50] [--draws 200]
"""
import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", default="20x50")
    ap.add_argument("--draws", type=int, default=200)
    args = ap.parse_args()
    import numpy as np
    from cases import spec
    from engine.problem.build import build_problem, tables_from_simulation
    from engine.quality import montecarlo
    from engine.quality.statistics import observation_statistics
    from engine.simulate import simulate_block
    from engine.solve.solver import adjust
    t = tables_from_simulation(simulate_block(spec(args.case)))
    p = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic", crs="EPSG:32632")
    r = adjust(p)
    st = observation_statistics(p, r, tests_only=True)
    system = montecarlo._NoiseSystem(p, r, st)
    rows = len(system.scale)
    q = int(max(1, montecarlo.BATCH_VALUES // rows))
    rng = np.random.default_rng(1)
    batches = max(1, args.draws // q)
    t0 = time.perf_counter()
    for _ in range(batches):
        rng.standard_normal((rows, q), dtype=montecarlo.DRAW_TYPE)
    t_noise = (time.perf_counter() - t0) / (batches * q)
    t0 = time.perf_counter()
    for _ in range(batches):
        system.maxima(rng, q)
    t_draw = (time.perf_counter() - t0) / (batches * q)
    print(f"{rows} components, batches of {q} draws")
    print(f"the noise alone: {1000 * t_noise:.1f} ms a draw; a draw adjusted, one thread: {1000 * t_draw:.1f} ms")
    for threads in (1, 2):
        montecarlo.THREADS = threads
        c, band, s = montecarlo.monte_carlo_critical_value(p, r, st, 0.05, args.draws)
        print(f"{threads} thread(s): {1000 * s / args.draws:.1f} ms a draw, critical value {c:.3f} "
              f"(95 % {band[0]:.3f} - {band[1]:.3f})")


if __name__ == "__main__":
    main()
