"""New points joining a converged block one after another (issue 15): the block built without
three tie points (each seen at least 6 times), then each added with its rays by
SequentialBlock.add, timed with the result; --profile prints cProfile of the first.

usage: /usr/bin/python3 benchmarks/profile_new_points.py [--case 20x50] [--profile]
"""
import argparse
import cProfile
import os
import pstats
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", default="20x50")
    ap.add_argument("--profile", action="store_true")
    args = ap.parse_args()
    import numpy as np
    from cases import spec
    from engine.problem.build import build_problem, tables_from_simulation
    from engine.problem.tables import Table
    from engine.sequential.block import SequentialBlock
    from engine.sequential.extend import NewRays
    from engine.simulate import simulate_block
    from engine.solve.solver import adjust
    t = tables_from_simulation(simulate_block(spec(args.case)))
    meas = t["measurements"]
    pids = meas.ids("point_id")
    control = set(t["control"].ids("point_id"))
    ids, counts = np.unique(pids, return_counts=True)
    new_pids = [i for i, c in zip(ids, counts) if c >= 6 and i not in control][:3]
    out = np.isin(pids, new_pids)
    rows = {k: np.asarray(v)[out] for k, v in meas.columns.items()}
    t["measurements"] = Table(meas.name, {k: np.asarray(v)[~out] for k, v in meas.columns.items()},
                              meas.rows[~out], meas.fields)
    problem = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                            crs="EPSG:32632")
    seq = SequentialBlock(problem, adjust(problem))
    for k, pid in enumerate(new_pids):
        sel = np.asarray(rows["point_id"]).astype(str) == pid
        xy = np.stack([np.asarray(rows["x"], float)[sel], np.asarray(rows["y"], float)[sel]], -1)
        new = NewRays(np.asarray(rows["photo_id"])[sel].astype(str), np.asarray(rows["point_id"])[sel].astype(str),
                      xy, np.full_like(xy, 0.005))
        prof = cProfile.Profile() if args.profile and k == int(os.environ.get("PROFILE_ADDITION", "0")) else None
        if prof:
            prof.enable()
        t0 = time.perf_counter()
        rep = seq.add(rays=new)
        seq.result()
        took = time.perf_counter() - t0
        if prof:
            prof.disable()
            pstats.Stats(prof).sort_stats(os.environ.get("SORT", "cumulative")).print_stats(30)
        print(f"point {pid}: {int(sel.sum())} rays, {took:.3f} s ({rep.method}, rank {rep.rank})", flush=True)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, os.path.dirname(HERE))
    sys.exit(main())
