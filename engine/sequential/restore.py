"""A sequential block at a saved state: the factorization rebuilt by one Gauss-Newton
confirmation step from the state file's estimates (engine.files.state_file reads the file)."""
import numpy as np

from ..errors import InputError
from ..files.state_file import fingerprint
from ..problem.estimates import BlockState
from ..solve.solver import adjust
from .block import SequentialBlock


def restore(problem, data, options=None, progress=None, is_cancelled=None):
    """A :class:`SequentialBlock` at the saved state, for a problem built from the same inputs
    (the saved active flags are applied to it); ``progress`` and ``is_cancelled`` as for
    :func:`engine.solve.solver.adjust`."""
    if str(data["fingerprint"]) != fingerprint(problem):
        raise InputError("STATE", "the state file does not belong to these inputs (photos, "
                         "points, measurements, control or geodetic observations differ from "
                         "those it was written for; only the active flags may change)")
    problem.rays.active[:] = data["rays_active"]
    problem.control.active[:] = data["control_active"]
    if problem.geodetic is not None:
        problem.geodetic.active[:] = data["geodetic_active"]
    for kind in ("gnss", "imu"):
        if getattr(problem, kind) is not None and f"{kind}_active" in data:
            getattr(problem, kind).active[:] = data[f"{kind}_active"]
    from ..problem.calibration import global_parameters
    params = global_parameters(problem)
    theta = data.get("theta", np.zeros(0))
    if len(theta) != (params.size if params is not None else 0):
        raise InputError("STATE", f"the state holds {len(theta)} values of global unknowns (camera "
                         f"parameters, GNSS corrections); its problem has {params.size if params else 0}")
    start = BlockState(data["centres"].copy(), data["angles"].copy(), data["points"].copy(),
                       data["orient"].copy(), theta.copy())
    return SequentialBlock(problem, adjust(problem, options, progress, is_cancelled, start=start), options)
