"""The issue's ratio (issue 17): the 1000-photo block with its 2,000 + 500 network points, adjusted
with all covariances, against the same block without the networks, in interleaved pairs (block,
networks, block, networks, ...), so that this machine's drifting speed falls on both alike. Each
adjustment in a fresh process, as qgis_process runs it: one process running both in turn slows
the block after the networks' run (its heap) and understates the ratio (about 1.2 against 1.3,
measured).

usage: QT_QPA_PLATFORM=offscreen /usr/bin/python3 benchmarks/bench_networks_ratio.py [--pairs 6]
Results: benchmarks/results/networks_ratio.json (every pair; the ratio of the fastest of each,
the median of the pairs' ratios, the ratio of the medians), printed.
"""
import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)


def worker(name):
    """One adjustment of ``name`` ("block" or "networks"): its seconds and report line as JSON."""
    import bench_networks
    from cases import spec
    from engine.problem.build import build_problem, tables_from_simulation
    from engine.simulate import simulate_block
    from engine.solve.solver import SolverOptions, adjust
    s = spec("20x50")
    t = bench_networks.network_tables(s) if name == "networks" else tables_from_simulation(simulate_block(s))
    problem = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                            crs=s.crs, geodetic=t["geodetic"] if name == "networks" else None)
    t0 = time.perf_counter()
    result = adjust(problem, SolverOptions())
    print(json.dumps(dict(seconds=round(time.perf_counter() - t0, 3), routes=result.network_routes)))


def main():
    import numpy as np
    ap = argparse.ArgumentParser()
    ap.add_argument("--pairs", type=int, default=6)
    ap.add_argument("--worker")
    a = ap.parse_args()
    if a.worker:
        worker(a.worker)
        return
    seconds = {"block": [], "networks": []}
    routes = ""
    for i in range(a.pairs):
        for name in ("block", "networks"):
            p = subprocess.run([sys.executable, __file__, "--worker", name], capture_output=True, text=True,
                               check=True)
            row = json.loads([x for x in p.stdout.splitlines() if x.startswith("{")][-1])
            seconds[name].append(row["seconds"])
            routes = row["routes"] or routes
        b, n = seconds["block"][-1], seconds["networks"][-1]
        print(f"pair {i + 1}: block {b:.2f} s, with the networks {n:.2f} s, ratio {n / b:.2f}", flush=True)
    b, n = np.array(seconds["block"]), np.array(seconds["networks"])
    out = dict(date=time.strftime("%Y-%m-%d"), routes=routes, seconds=seconds,
               ratio_of_fastest=round(float(n.min() / b.min()), 3),
               median_ratio_of_pairs=round(float(np.median(n / b)), 3),
               ratio_of_medians=round(float(np.median(n) / np.median(b)), 3))
    with open(os.path.join(HERE, "results", "networks_ratio.json"), "w") as fh:
        json.dump(out, fh, indent=1)
    print(f"fastest: block {b.min():.2f} s, with the networks {n.min():.2f} s, ratio {out['ratio_of_fastest']}; "
          f"median of the pairs' ratios {out['median_ratio_of_pairs']}; ratio of the medians {out['ratio_of_medians']}")
    print(routes)


if __name__ == "__main__":
    main()
