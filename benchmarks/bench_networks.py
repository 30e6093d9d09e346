"""Geodetic networks inside the 1000-photo block (issue 17): the adjustment with every
covariance with and without a traverse-and-levelling line through a share of the tie points,
by the automatic route and by each route forced (``--issue``: its networks by each route too);
the sequential block's set-up, a geodetic observation switched off, then
back on with three others off, then three image measurements of tie points off, then one of
three network points (each update timed alone), and the sequential result after.

usage: /usr/bin/python3 benchmarks/bench_networks.py [--line 0.02,0.04] [--routes automatic,dense,border,band] [--issue]
Each run in a fresh process (peak memory is the process's): the block of bench_engine's
"20x50" (290 points per photo), its line network from engine.simulate (geodetic_line: a
slope distance, a zenith angle and a height difference per leg). Results:
benchmarks/results/networks.json, printed as a markdown table.
"""
import argparse
import json
import os
import resource
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)


# the issue's check: a levelling line of 2,000 points and a traverse of 500 across the block
# (``--issue``), as shares of the block's points
LEVELLING, TRAVERSE = 2000, 500


def _issue_tables(s):
    """The block's tables with two line networks: levelling (height differences) through
    LEVELLING points, a traverse (slope distances, angles, zenith angles) through TRAVERSE
    others; the same block simulated twice (the lines drawn after it), the observations joined."""
    from dataclasses import replace
    import numpy as np
    from engine.problem.build import tables_from_simulation
    from engine.problem.tables import Table
    from engine.simulate import simulate_block
    base = simulate_block(s)
    total = len(base["true_points"]["point_id"])
    big = 10 ** 6
    lev = tables_from_simulation(simulate_block(replace(s, geodetic_points=LEVELLING / total, geodetic_line=True,
                                                        geodetic={"height_difference": big})))
    tra = tables_from_simulation(simulate_block(replace(s, geodetic_points=TRAVERSE / total, geodetic_line=True,
                                                        geodetic={"slope_distance": big, "angle": big,
                                                                  "zenith": big})))
    assert all(np.array_equal(lev["measurements"].columns[k], tra["measurements"].columns[k])
               for k in lev["measurements"].columns), "the same block"
    a, b = lev["geodetic"].columns, tra["geodetic"].columns
    b = dict(b, obs_id=np.array(["T" + str(i) for i in b["obs_id"]], dtype=object))
    lev["geodetic"] = Table("GEODETIC", {k: np.concatenate([a[k], b[k]]) for k in a})
    return lev


def network_tables(s, line=None):
    """The block's tables (spec ``s``) with the issue's two networks (:func:`_issue_tables`), or
    with one line through the share ``line`` of its points (a slope distance, a zenith angle and
    a height difference per leg)."""
    from dataclasses import replace
    from engine.problem.build import tables_from_simulation
    from engine.simulate import simulate_block
    if line is None:
        return _issue_tables(s)
    return tables_from_simulation(simulate_block(replace(
        s, geodetic_points=line, geodetic_line=True,
        geodetic={"slope_distance": 10 ** 6, "zenith": 10 ** 6, "height_difference": 10 ** 6})))


def worker(share, route):
    from cases import spec
    from engine.problem.build import build_problem, tables_from_simulation
    from engine.sequential.block import SequentialBlock
    from engine.simulate import simulate_block
    from engine.solve.solver import SolverOptions, adjust
    s = spec("20x50")
    if share:                # the issue's two networks (share < 0), or a line
        t = network_tables(s, share if share > 0 else None)
    else:
        t = tables_from_simulation(simulate_block(s))
    problem = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                            crs=s.crs, geodetic=t["geodetic"] if share != 0 else None)
    t0 = time.perf_counter()
    result = adjust(problem, SolverOptions(network_route=route))
    seconds = time.perf_counter() - t0
    out = dict(share=share, route=route, seconds=round(seconds, 2), iterations=len(result.iterations),
               sigma0=round(result.sigma0, 5), routes=result.network_routes,
               covariance_s=round(result.timings.get("covariance", 0.0), 2),
               geodetic=int(problem.geodetic.active.sum()) if problem.geodetic is not None else 0)
    if share != 0:
        t1 = time.perf_counter()
        seq = SequentialBlock(problem, result)        # from the band: S alone, C by the band's solves
        out["sequential_setup_s"] = round(time.perf_counter() - t1, 2)
        t1 = time.perf_counter()
        rep = seq.update(geodetic_off=[5])
        out["toggle_s"] = round(time.perf_counter() - t1, 3)
        out["toggle_method"] = rep.method
        t1 = time.perf_counter()
        rep = seq.update(geodetic_on=[5], geodetic_off=[7, 9, 11])
        out["toggle2_s"] = round(time.perf_counter() - t1, 3)
        out["toggle2_method"] = rep.method
        import numpy as np
        rays = problem.rays
        cnt = np.bincount(rays.point)
        tie = np.flatnonzero(~seq.in_cluster[rays.point] & (cnt[rays.point] >= 5))
        t1 = time.perf_counter()
        rep = seq.update(rays_off=tie[:3])
        out["rays_s"] = round(time.perf_counter() - t1, 3)
        out["rays_method"] = rep.method
        own = np.flatnonzero(seq.in_cluster[rays.point] & (cnt[rays.point] >= 5))
        own = own[np.unique(rays.point[own], return_index=True)[1]][:3]      # one ray of three points
        t1 = time.perf_counter()
        rep = seq.update(rays_off=own)
        out["network_rays_s"] = round(time.perf_counter() - t1, 3)
        out["network_rays_method"] = rep.method
        t1 = time.perf_counter()
        seq.result()
        out["result_s"] = round(time.perf_counter() - t1, 3)
    out["peak_gib"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20, 2)
    print(json.dumps(out))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--line", default="0.02,0.04")
    ap.add_argument("--routes", default="automatic,dense,border")
    ap.add_argument("--issue", action="store_true",
                    help=f"also the issue's levelling line of {LEVELLING} points and traverse of {TRAVERSE} (line share -1)")
    ap.add_argument("--worker", nargs=2)
    a = ap.parse_args()
    if a.worker:
        worker(float(a.worker[0]), a.worker[1])
        return
    rows = []
    runs = [(0.0, "automatic")] + [(float(f), r) for f in a.line.split(",") if f for r in a.routes.split(",")]
    if a.issue:
        runs += [(-1.0, r) for r in a.routes.split(",")]
    for share, route in runs:
        p = subprocess.run([sys.executable, __file__, "--worker", str(share), route],
                           capture_output=True, text=True)
        line = [x for x in p.stdout.splitlines() if x.startswith("{")]
        row = json.loads(line[-1]) if line else dict(share=share, route=route, failed=p.stderr.strip()[-300:])
        rows.append(row)
        print(json.dumps(row), flush=True)
    with open(os.path.join(HERE, "results", "networks.json"), "w") as fh:
        json.dump(dict(date=time.strftime("%Y-%m-%d"), runs=rows), fh, indent=1)
    print("| line share | route | routes chosen | adjust s | iterations | peak GiB | sequential set-up s | toggle s "
          "| toggle 2 s | rays s | network rays s | result s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['share']} | {r['route']} | {r.get('routes', r.get('failed', ''))} | {r.get('seconds', '')} | "
              f"{r.get('iterations', '')} | {r.get('peak_gib', '')} | {r.get('sequential_setup_s', '')} | "
              f"{r.get('toggle_s', '')} "
              f"({r.get('toggle_method', '')}) | {r.get('toggle2_s', '')} | {r.get('rays_s', '')} "
              f"({r.get('rays_method', '')}) | {r.get('network_rays_s', '')} ({r.get('network_rays_method', '')}) | "
              f"{r.get('result_s', '')} |")


if __name__ == "__main__":
    main()
