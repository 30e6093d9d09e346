"""How far a linear sequential update stands from the nonlinear solution: the first
Gauss-Newton step that a relinearization would take from it, measured in standard deviations,
so that the relinearization runs only where it would change something (the issue-15 RELINEARIZE
"auto")."""
import numpy as np

from ..linearize.normals import form_normals, linearize
from ..reduced.schur import back_substitute, eliminated_inverses, reduced_rhs
from ..reduced.network_border import scatter_networks
from ..solve.solver import GeodeticPart, weights_without

# a relinearization is skipped when its first step moves no unknown by more than this many of
# its standard deviations
AUTO_TOLERANCE = 0.05


def relinearization_step(block):
    """max_i |delta_i| / sigma_i over the photos' and points' unknowns, delta the Gauss-Newton
    step from the block's current (linearly updated) solution x: N delta = A(x)' P v(x), the
    observations relinearized at x (their residuals v and Jacobians A; the points eliminated by
    the Schur complement, delta_p = V_p^-1 (g_p - W_p' delta_c); networks numbered apart through
    their arrowhead), N the block's current normal matrix through its factorization and
    corrections (the step of a modified Newton iteration,
    equal to the Gauss-Newton step to first order in the update); sigma_i the current standard
    deviations. None where that cannot be had without a new factorization: with global unknowns,
    or observations added since the base."""
    if block.border is not None or block.grown:
        return None
    prob = block.problem
    state = block.state()
    left = block.left
    state.points[left] = block.base.state.points[left]      # no unknowns: held, not NaN
    ray_w, ctrl_w, fixed = weights_without(prob, left)
    lin = linearize(prob, state, ray_w, ctrl_w, prob.frame)
    glin = GeodeticPart(prob).linearize(state, lin.point_level)
    st = block.structure
    normals = form_normals(prob, lin, fixed, st, glin)
    normals.V[left] = np.eye(3)
    inverses = eliminated_inverses(st, normals)
    rhs = reduced_rhs(st, normals, inverses, prob.rays.point, st.singles)
    if block.network_border is not None:      # the networks' arrowhead (its current chain)
        x, d_theta = block.network_border.step(block, rhs, normals)
        d_photo = st.from_ordered(x)
        d_point, d_sets = back_substitute(normals, inverses, d_photo, prob.rays.photo, st, prob.n_sets)
        scatter_networks(block.network_border.columns, d_theta, d_point, d_sets)
    else:
        d_photo = st.from_ordered(block.solve(rhs))
        d_point, _ = back_substitute(normals, inverses, d_photo, prob.rays.photo, st, prob.n_sets)
    result = block.result()
    with np.errstate(invalid="ignore", divide="ignore"):
        photo = np.abs(d_photo) / np.sqrt(np.einsum("nii->ni", result.photo_cov))
        point = np.abs(d_point[~left]) / np.sqrt(np.einsum("mii->mi", result.point_cov[~left]))
    ratios = np.r_[photo.ravel(), point.ravel()]
    ratios = ratios[np.isfinite(ratios)]
    return float(ratios.max(initial=0.0))
