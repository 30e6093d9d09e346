"""Ceres (through pycolmap, sparse Schur) on the same simulated block, for the solve-time
comparison only: pycolmap is not a dependency of the plugin (benchmarks/setup-peers.sh installs
it into benchmarks/.venv).

The block is handed over in SeqAdjust's block frame (Cartesian, metres) with the same
approximations (the given photo approximations, points by forward intersection), the image
coordinates in pixels of the simulated camera, all observations with the same weight. Control
points with full control are held constant (pycolmap has no weighted point prior without a
custom cost) and vertical control is left free, so the problem is the same size with a slightly
different datum. Ceres gives no marginal
covariances here: its time is solve only.
"""
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

# Ceres' stopping rules (CERES_TOLERANCES). "fair": stops where the minimum is reached (the same
# image v'Pv as SeqAdjust's to 1e-4 relative, in 9 iterations on 20x50); "colmap": COLMAP's
# bundle adjustment defaults (function tolerance 0: it iterates on, 38 iterations, for nothing)
TOLERANCES = {
    "fair": {"function_tolerance": 1e-6, "gradient_tolerance": 1e-10, "parameter_tolerance": 1e-8},
    "colmap": {"function_tolerance": 0.0, "gradient_tolerance": 1e-4, "parameter_tolerance": 0.0},
}

# colmap's camera looks along +z with y down; ours along -z with y up
FLIP = np.diag([1.0, -1.0, -1.0])


def worker_ceres(case):
    import pycolmap
    from cases import spec
    from engine.problem.build import build_problem, tables_from_simulation
    from engine.geometry.rotation import rotation_matrix
    from engine.simulate import simulate_block
    from engine.solve.solver import initial_state
    sim = simulate_block(spec(case))
    t = tables_from_simulation(sim)
    problem = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"],
                            frame="geodetic", crs="EPSG:32632")
    state = initial_state(problem)
    cam = sim["cameras"]
    ps, w, h = float(cam["pixel_size_mm"][0]), int(cam["width_px"][0]), int(cam["height_px"][0])
    f_px = float(cam["focal_mm"][0]) / ps
    t0 = time.perf_counter()
    rec = pycolmap.Reconstruction()
    camera = pycolmap.Camera.create_from_model_name(1, "PINHOLE", f_px, w, h)
    camera.params = np.array([f_px, f_px, w / 2.0, h / 2.0])
    rec.add_camera_with_trivial_rig(camera)
    rays = problem.rays
    level = problem.frame.level_rotations(state.centres)
    m = rotation_matrix(state.angles) @ level
    px = np.stack([rays.xy[:, 0] / ps + w / 2.0, -rays.xy[:, 1] / ps + h / 2.0], -1)
    order = np.argsort(rays.photo, kind="stable")
    starts = np.searchsorted(rays.photo[order], np.arange(len(problem.photos.ids)))
    ends = np.searchsorted(rays.photo[order], np.arange(len(problem.photos.ids)), side="right")
    image_of_ray = np.empty(len(rays.photo), dtype=np.int64)
    index_in_image = np.empty(len(rays.photo), dtype=np.int64)
    for j in range(len(problem.photos.ids)):
        sel = order[starts[j]:ends[j]]
        image_of_ray[sel] = j + 1
        index_in_image[sel] = np.arange(len(sel))
        r = FLIP @ m[j]
        image = pycolmap.Image(name=str(problem.photos.ids[j]), keypoints=px[sel], camera_id=1,
                               image_id=j + 1)
        rec.add_image_with_trivial_frame(
            image, pycolmap.Rigid3d(pycolmap.Rotation3d(r), -r @ state.centres[j]))
    by_point = np.argsort(rays.point, kind="stable")
    pstarts = np.searchsorted(rays.point[by_point], np.arange(len(problem.points.ids)))
    pends = np.searchsorted(rays.point[by_point], np.arange(len(problem.points.ids)), side="right")
    config = pycolmap.BundleAdjustmentConfig()
    for j in range(len(problem.photos.ids)):
        config.add_image(j + 1)
    # only full control can be held constant: a vertical control point's horizontal position is
    # only an approximation (holding it would distort the block); the rest stay free
    constant = set(problem.control.point[problem.control.components().all(axis=1)].tolist())
    for p in range(len(problem.points.ids)):
        sel = by_point[pstarts[p]:pends[p]]
        track = pycolmap.Track([pycolmap.TrackElement(int(image_of_ray[a]), int(index_in_image[a]))
                                for a in sel])
        pid = rec.add_point3D(state.points[p], track)
        if p in constant:
            config.add_constant_point(pid)
    t_build = time.perf_counter() - t0
    options = pycolmap.BundleAdjustmentOptions()
    options.refine_focal_length = False
    options.refine_principal_point = False
    options.refine_extra_params = False
    options.print_summary = False
    ceres = options.ceres
    ceres.auto_select_solver_type = False
    # the enum lives in pycolmap._core.pyceres, not exported at the top level
    solver_enum = type(ceres.solver_options.linear_solver_type)
    ceres.solver_options.linear_solver_type = solver_enum.SPARSE_SCHUR
    ceres.solver_options.num_threads = os.cpu_count()
    ceres.solver_options.max_num_iterations = 100
    tolerances = TOLERANCES[os.environ.get("CERES_TOLERANCES", "fair")]
    for name, value in tolerances.items():
        setattr(ceres.solver_options, name, value)
    adjuster = pycolmap.create_default_bundle_adjuster(options, config, rec)
    t1 = time.perf_counter()
    summary = adjuster.solve()
    solve = time.perf_counter() - t1
    # the same minimum? compare the image part of v'Pv with SeqAdjust's adjustment
    res = []
    for j, image in rec.images.items():
        for p2 in image.points2D:
            if p2.has_point3D():
                proj = image.project_point(rec.points3D[p2.point3D_id].xyz)
                res.append(np.asarray(proj) - np.asarray(p2.xy))
    res = np.asarray(res)
    sigma_px = float(sim["measurements"]["sigma"][0]) / ps
    return {"solve_s": solve, "build_s": t_build, "pycolmap": pycolmap.__version__,
            "tolerances": tolerances, "iterations": _iterations(summary),
            "termination": str(summary.termination_type), "brief_report": summary.brief_report(),
            "image_vtpv": float(np.sum(res ** 2) / sigma_px ** 2)}


def _iterations(summary):
    """Ceres' iteration count (successful and unsuccessful steps), None if not exposed."""
    inner = getattr(summary, "ceres_summary", None)
    if inner is not None and hasattr(inner, "num_successful_steps"):
        return int(inner.num_successful_steps + inner.num_unsuccessful_steps)
    return None
