"""GNSS and IMU on every photo of the 1000-photo block (issue 12): the adjustment, and switching
one GNSS or IMU observation off and on sequentially, by key (as the Observations panel does) and
by index, each with the result the outputs are written from.

    /usr/bin/python3 benchmarks/bench_gnss.py
"""
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))

from cases import spec  # noqa: E402
from engine.problem.build import build_problem, tables_from_simulation  # noqa: E402
from engine.problem.keys import key_index  # noqa: E402
from engine.sequential.block import SequentialBlock  # noqa: E402
from engine.simulate import simulate_block  # noqa: E402
from engine.solve.solver import adjust  # noqa: E402


def main():
    t = tables_from_simulation(simulate_block(spec("20x50+gnss")))
    p = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                      crs="EPSG:32632")
    t0 = time.perf_counter()
    r = adjust(p)
    print(f"adjustment with GNSS and IMU on {len(p.gnss.photo)} photos: {time.perf_counter() - t0:.2f} s")
    seq = SequentialBlock(p, r)
    for key in ("GNSS:S10_025", "IMU:S10_025", "GNSS:S1_001"):
        t0 = time.perf_counter()
        rep = seq.switch(off=[key], relinearize=0)
        seq.result()
        t1 = time.perf_counter()
        seq.switch(on=[key], relinearize=0)
        seq.result()
        print(f"{key}: {rep.method}, rank {rep.rank}, off {t1 - t0:.3f} s, on {time.perf_counter() - t1:.3f} s")
    for kind in ("gnss", "imu"):
        t0 = time.perf_counter()
        seq.update(**{f"{kind}_off": [200]})
        seq.result()
        t1 = time.perf_counter()
        seq.update(**{f"{kind}_on": [200]})
        seq.result()
        print(f"{kind} by index: off {t1 - t0:.3f} s, on {time.perf_counter() - t1:.3f} s")
    t0 = time.perf_counter()
    key_index(p)
    print(f"the key index of {len(p.rays.photo)} image measurements: {time.perf_counter() - t0:.3f} s "
          "(once per block)")


if __name__ == "__main__":
    main()
