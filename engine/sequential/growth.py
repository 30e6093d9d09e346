"""A sequential block that grows: new photos and points with their observations, appended to
the problem (engine.sequential.extend) and to the block's arrays, linearized at the base, then
switched on by the same Woodbury correction as any other change."""
import copy
from dataclasses import replace

import numpy as np

from ..problem.model import KIND_FULL, ControlObservations, ImageObservations
from .factor import Change
from .growable import appended
from .points import CouplingOperator, ObservationIndex


def grow_photos(block, photos, ray_idx):
    """New photos: oriented by resection on the block's current points, appended to the
    ordering as a border with the placeholder block C (the median of the photos' diagonal
    normal blocks: the same scale); returns the :class:`Change` list that removes C again."""
    from ..solve.resection import resect_photos
    prob = block.problem
    t = len(photos)
    cur = block.state()
    n_old = block.n
    # resection on points with a position now (not new, not left)
    known = ray_idx[(prob.rays.point[ray_idx] < block.m) & np.isin(prob.rays.photo[ray_idx], photos)]
    known = known[~block.left[prob.rays.point[known]]]
    cur.centres = np.r_[cur.centres, prob.photos.centre[photos]]
    cur.angles = np.r_[cur.angles, prob.photos.angles[photos]]
    cur.points = np.where(np.isnan(cur.points), 0.0, cur.points)
    centres, angles = resect_photos(prob, cur, photos, known)
    base = block.base.state.copy()
    base.centres = np.r_[base.centres, centres]
    base.angles = np.r_[base.angles, angles]
    level = prob.frame.level_rotations(centres)
    block.lin = replace(block.lin, photo_level=np.r_[block.lin.photo_level, level])
    block.base = replace(block.base, state=base, linearization=block.lin)
    nm = block.normals
    c_block = np.diag(np.median(np.einsum("nii->ni", nm.U[:n_old]), axis=0))
    block.n = n_old + t
    st = copy.copy(block.structure)
    st.n_photos, st.size = block.n, 6 * block.n
    st.pos = np.r_[st.pos, len(st.pos) + np.arange(t)]
    block.structure = st
    block.factor.add_border(c_block, t)
    block.rhs = np.r_[block.rhs, np.zeros(6 * t)]
    block.dx_photo = np.r_[block.dx_photo, np.zeros((t, 6))]
    nm.U = np.r_[nm.U, np.zeros((t, 6, 6))]
    nm.g_photo = np.r_[nm.g_photo, np.zeros((t, 6))]
    cof = block.cofactors
    cof.photo = np.r_[cof.photo, np.broadcast_to(np.linalg.inv(c_block), (t, 6, 6))]
    block.n_unk += 6 * t
    block.grown = True
    return [Change(np.array([j]), -c_block, np.zeros((1, 6))) for j in photos]


def grow(block, m_old, ray_idx, ctrl_idx):
    """The block's arrays extended by appended rays, control rows and points (new points at
    their forward intersection, or on their single ray at the block's median height)."""
    from ..linearize.normals import linearize
    from ..solve.intersection import intersect_points, intersect_with_height
    prob, lin = block.problem, block.lin
    block.m = m = len(prob.points.ids)
    n_new = m - m_old
    base = block.base.state.copy()
    if n_new:
        cur = block.state()
        mask = np.zeros(len(prob.rays.photo), dtype=bool)
        mask[ray_idx] = True
        approx = intersect_points(prob, cur.centres, cur.angles, mask, prob.frame)[m_old:]
        lost = np.flatnonzero(np.isnan(approx).any(axis=1))
        if len(lost):    # seen once: on its ray at the block's median height
            first = np.full(m, -1)
            first[prob.rays.point[ray_idx][::-1]] = ray_idx[::-1]
            up = float(np.nanmedian(base.points[:, 2]))
            approx[lost] = intersect_with_height(prob, cur.centres, cur.angles,
                                                 first[m_old + lost], up, prob.frame)
        ctrl = prob.control
        on_new = ctrl_idx[(ctrl.point[ctrl_idx] >= m_old) & (ctrl.kind[ctrl_idx] == KIND_FULL)]
        approx[ctrl.point[on_new] - m_old] = ctrl.xyz[on_new]
        base.points = appended(base.points, approx)
    r = prob.rays
    sub = replace(prob, rays=ImageObservations(r.photo[ray_idx], r.point[ray_idx], r.xy[ray_idx],
                                               r.sigma[ray_idx], np.ones(len(ray_idx), bool)),
                  control=ControlObservations(np.zeros(0, int), np.zeros(0, int), np.zeros((0, 3)),
                                              np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, bool)))
    new = linearize(sub, base, np.ones((len(ray_idx), 2)), np.zeros((0, 3)), prob.frame)
    point_level = appended(lin.point_level, new.point_level[m_old:])
    c = prob.control
    ctrl_res = np.einsum("gij,gj->gi", point_level[c.point[ctrl_idx]],
                         c.xyz[ctrl_idx] - base.points[c.point[ctrl_idx]])
    block.lin = lin = replace(
        lin, point_level=point_level, predicted=appended(lin.predicted, new.predicted),
        residual=appended(lin.residual, new.residual), jac_photo=appended(lin.jac_photo, new.jac_photo),
        jac_point=appended(lin.jac_point, new.jac_point),
        weight=appended(lin.weight, np.zeros((len(ray_idx), 2))),
        control_residual=appended(lin.control_residual, ctrl_res),
        control_weight=appended(lin.control_weight, np.zeros((len(ctrl_idx), 3))))
    block.base = replace(block.base, state=base, linearization=lin)
    k_new = len(ray_idx)
    block.ray_weight = 1.0 / r.sigma ** 2
    nm = block.normals
    nm.W = appended(nm.W, np.zeros((k_new, 6, 3)))
    block.couplings = appended(block.couplings, np.zeros((k_new, 6, 3)))
    eye = np.broadcast_to(np.eye(3), (n_new, 3, 3))
    nm.V, block.v_inv = appended(nm.V, eye), appended(block.v_inv, eye)
    nm.g_point = appended(nm.g_point, np.zeros((n_new, 3)))
    block.v_inv_g = appended(block.v_inv_g, np.zeros((n_new, 3)))
    block.left = appended(block.left, np.ones(n_new, dtype=bool))
    block.fixed = appended(block.fixed, np.zeros((n_new, 3), dtype=bool))
    block.in_cluster = appended(block.in_cluster, np.zeros(n_new, dtype=bool))
    block.cofactors.point = appended(block.cofactors.point, np.full((n_new, 3, 3), np.nan))
    block.dx_point = appended(block.dx_point, np.zeros((n_new, 3)))
    block.index = ObservationIndex(prob, block.m)
    block.coupling_operator = (
        block.coupling_operator.with_new_points(prob, block.structure, block.index, block.couplings, m_old,
                                                block.m, block.n)
        or CouplingOperator(prob, block.structure, block.index, block.couplings, block.m, block.n))
    block.forget_geodetic_base()
    block.grown = True


def snapshot(block):
    """What :meth:`add` puts back when it fails: the block's attributes (arrays copied, the
    normals, factor chain and cofactors copied) and the problem's observation sets."""
    prob = block.problem
    saved = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in vars(block).items()}
    saved["normals"] = replace(block.normals, U=block.normals.U.copy(), W=block.normals.W.copy(),
                               V=block.normals.V.copy(), g_photo=block.normals.g_photo.copy(),
                               g_point=block.normals.g_point.copy())
    saved["factor"] = block.factor.copy()
    saved["cofactors"] = block.cofactors.copy()
    problem = {name: dict(vars(getattr(prob, name))) for name in ("photos", "points", "rays", "control")}
    return saved, problem, prob.points.kind.copy(), list(prob.excluded_points)


def restore_snapshot(block, taken):
    """Put back what :func:`snapshot` took."""
    saved, problem, kind, excluded = taken
    vars(block).clear()
    vars(block).update(saved)
    for name, fields_ in problem.items():
        vars(getattr(block.problem, name)).update(fields_)
    block.problem.points.kind = kind
    block.problem.excluded_points = excluded
