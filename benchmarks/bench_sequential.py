"""Speed of sequential updates (engine.sequential.block) against a full adjustment of the same block.

usage: /usr/bin/python3 benchmarks/bench_sequential.py [--cases 10x10,15x20,20x50] [--repeat 3]
Each block runs in a fresh process: the full adjustment (from the approximations, with every
covariance, as in bench_engine), then toggles on the converged block, each timed with the
updated solution and the cofactors of every point and photo (the ellipses) and the result
object the outputs are written from: one image measurement off and on again, one weighted
control point off and on, and q = 1, 10, 100 image measurements off and on (best of --repeat);
then a new point with its rays added to the block (once: the block is built without it); on
blocks with geodetic observations (20x50+geodetic) also 1 and 10 of those off and on.
Results: benchmarks/results/sequential.json, printed as a markdown table.
"""
import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)


def worker(case, repeat):
    import numpy as np
    from cases import spec
    from engine.problem.build import build_problem, tables_from_simulation
    from engine.sequential.block import SequentialBlock
    from engine.simulate import simulate_block
    from engine.solve.solver import adjust
    from engine.sequential.extend import NewRays
    from engine.problem.tables import Table
    t = tables_from_simulation(simulate_block(spec(case)))
    # one tie point left out of the block, to be added at the end
    meas = t["measurements"]
    pids = meas.ids("point_id")
    control = set(t["control"].ids("point_id"))
    ids, counts = np.unique(pids, return_counts=True)
    new_pid = next(i for i, c in zip(ids, counts) if c >= 6 and i not in control)
    out_rows = pids == new_pid
    new_rows = {k: np.asarray(v)[out_rows] for k, v in meas.columns.items()}
    t["measurements"] = Table(meas.name, {k: np.asarray(v)[~out_rows] for k, v in meas.columns.items()},
                              meas.rows[~out_rows], meas.fields)
    problem = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"],
                            frame="geodetic", crs="EPSG:32632", geodetic=t.get("geodetic"))
    t0 = time.perf_counter()
    result = adjust(problem)
    full = time.perf_counter() - t0
    t0 = time.perf_counter()
    seq = SequentialBlock(problem, result)
    setup = time.perf_counter() - t0
    rng = np.random.default_rng(1)
    cnt = np.bincount(problem.rays.point)
    candidates = np.flatnonzero(cnt[problem.rays.point] >= 4)
    weighted = np.flatnonzero((problem.control.sigma > 0).all(axis=1))

    def timed(**kw):
        t0 = time.perf_counter()
        rep = seq.update(**kw)
        seq.result()
        return time.perf_counter() - t0, rep

    def round_trips(kind, pool, q):
        """Best of ``repeat`` off/on round trips of q random observations of ``kind``."""
        best_off = best_on = np.inf
        for _ in range(repeat):
            chosen = rng.choice(pool, q, replace=False)
            a, rep = timed(**{f"{kind}_off": chosen})
            b, rep_on = timed(**{f"{kind}_on": chosen})
            best_off, best_on = min(best_off, a), min(best_on, b)
        return {"off_s": best_off, "on_s": best_on, "rank": rep.rank,
                "method": rep.method if rep.method == rep_on.method else f"{rep.method}/{rep_on.method}"}

    out = {"photos": len(problem.photos.ids), "points": len(problem.points.ids),
           "measurements": len(problem.rays.photo), "full_adjustment_s": full, "setup_s": setup}
    for q in (1, 10, 100):
        out[f"rays_{q}"] = round_trips("rays", candidates, q)
    out["control_1"] = round_trips("control", weighted, 1)
    if problem.geodetic is not None:
        for q in (1, 10):
            out[f"geodetic_{q}"] = round_trips("geodetic", np.arange(len(problem.geodetic.ids)), q)
    # after all the round trips the block must be where it started
    res = seq.result()
    out["round_trip_max_point_m"] = float(np.nanmax(np.abs(res.state.points - result.state.points)))
    out["round_trip_sigma0_rel"] = abs(res.sigma0 / result.sigma0 - 1)
    xy = np.stack([np.asarray(new_rows["x"], float), np.asarray(new_rows["y"], float)], -1)
    sig = np.full_like(xy, 0.005)
    t0 = time.perf_counter()
    rep = seq.add(rays=NewRays(np.asarray(new_rows["photo_id"]).astype(str),
                               np.asarray(new_rows["point_id"]).astype(str), xy, sig))
    seq.result()
    out["add_point"] = {"s": time.perf_counter() - t0, "rays": int(out_rows.sum()), "rank": rep.rank,
                        "method": rep.method}
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", default="10x10,15x20,20x50")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--worker")
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(args.worker, args.repeat)))
        return
    results = {}
    for case in args.cases.split(","):
        p = subprocess.run([sys.executable, os.path.abspath(__file__), "--worker", case,
                            "--repeat", str(args.repeat)], capture_output=True, text=True, check=True)
        results[case] = json.loads(p.stdout.strip().splitlines()[-1])
        print(case, "done", file=sys.stderr)
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    path = os.path.join(HERE, "results", "sequential.json")
    recorded = {}
    if os.path.exists(path):          # other blocks' figures stay
        with open(path) as fh:
            recorded = json.load(fh)
    recorded.update(results)
    with open(path, "w") as fh:
        json.dump(recorded, fh, indent=2)
    print("| block | photos | full adjustment (s) | 1 ray off / on (s) | speed-up | 1 control point off / on (s) | 10 rays off / on (s) | 100 rays off / on (s) | new point with its rays (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for case, r in results.items():
        one = max(r["rays_1"]["off_s"], r["rays_1"]["on_s"])
        print(f"| {case} | {r['photos']} | {r['full_adjustment_s']:.2f} | "
              f"{r['rays_1']['off_s']:.3f} / {r['rays_1']['on_s']:.3f} | {r['full_adjustment_s'] / one:.0f} | "
              f"{r['control_1']['off_s']:.3f} / {r['control_1']['on_s']:.3f} | "
              f"{r['rays_10']['off_s']:.3f} / {r['rays_10']['on_s']:.3f} | "
              f"{r['rays_100']['off_s']:.3f} / {r['rays_100']['on_s']:.3f} ({r['rays_100']['method']}) | "
              f"{r['add_point']['s']:.3f} ({r['add_point']['rays']} rays) |")
    geo = {c: r for c, r in results.items() if "geodetic_1" in r}
    if geo:
        print()
        print("| block | full adjustment (s) | 1 geodetic observation off / on (s) | speed-up | 10 off / on (s) |")
        print("|---|---|---|---|---|")
        for case, r in geo.items():
            g1, g10 = r["geodetic_1"], r["geodetic_10"]
            one = max(g1["off_s"], g1["on_s"])
            print(f"| {case} | {r['full_adjustment_s']:.2f} | {g1['off_s']:.3f} / {g1['on_s']:.3f} "
                  f"({g1['method']}) | {r['full_adjustment_s'] / one:.0f} | "
                  f"{g10['off_s']:.3f} / {g10['on_s']:.3f} ({g10['method']}) |")


if __name__ == "__main__":
    main()
