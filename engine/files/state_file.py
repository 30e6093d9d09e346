"""The adjustment state file: what the engine needs to continue sequentially.

A NumPy ``.npz`` archive of plain arrays, read with ``allow_pickle=False`` (no pickled
objects, ever): format name and version, the problem itself (:mod:`engine.files.problem_file`: every
observation, switched on or off, so that an update needs nothing else), a fingerprint of the
observations (ids, values and sigmas of every image measurement, control point and geodetic
observation, the cameras and the frame, not the active flags) against which edited input
layers are checked, the active flags, the estimates and the settings of the run (JSON). The
factorization is not stored: :func:`engine.sequential.restore.restore` rebuilds it from the estimates by a Gauss-Newton
confirmation step (one formation and factorization of the normal equations instead of the
iterations from the approximations). Written atomically: a temporary file in the same folder,
then ``os.replace``.
"""
import hashlib
import json
import os

import numpy as np

from ..errors import InputError
from ..geometry.distortion import COEFFICIENTS, G0, GRUEN
from ..files.problem_file import problem_from_arrays, problem_to_arrays

FORMAT = "seqadjust-state"
VERSION = 4     # 3: lens coefficients with DBAT's aspect and Ebner's parameters (20), global unknowns;
#                4: Grün's 44 parameters (64 coefficients; files of format 3 are read and upgraded)


def fingerprint(problem):
    """SHA-256 of everything that defines the observations except their active flags."""
    h = hashlib.sha256()

    def add(*arrays):
        for a in arrays:
            a = np.asarray(a)
            if a.dtype.kind == "O":
                a = a.astype(str)
            h.update(str(a.dtype.kind).encode() + str(a.shape).encode())
            h.update(a.astype(str).tobytes() if a.dtype.kind in "OUS" else np.ascontiguousarray(a).tobytes())

    c, ph, pt, r, g = problem.cameras, problem.photos, problem.points, problem.rays, problem.control
    add(c.ids, c.focal, c.x0, c.y0, ph.ids, ph.camera, pt.ids, r.photo, r.point, r.xy, r.sigma,
        g.point, g.kind, g.xyz, g.sigma)
    # Grün's columns only when used: files written before them (format 3) keep their fingerprint
    gruen = c.distortion is not None and np.any(c.distortion[:, G0:])
    gruen |= c.calibrate is not None and bool(np.any(c.calibrate[:, 3 + G0:3 + G0 + len(GRUEN)])
                                             or np.any(c.prior_sigma[:, 3 + G0:3 + G0 + len(GRUEN)]))
    held = np.r_[0:3 + G0, 3 + G0 + len(GRUEN):3 + len(COEFFICIENTS) + 6]
    if c.distortion is not None:      # only then: files written before lenses keep their fingerprint
        add(c.model, c.distortion if gruen else c.distortion[:, :G0])
    if c.lever is not None:
        add(c.lever)
    if c.calibrate is not None:
        add(*((c.calibrate, c.prior_sigma) if gruen else (c.calibrate[:, held], c.prior_sigma[:, held])))
    if c.boresight is not None:
        add(c.boresight)
    if c.ap_base is not None:
        add(c.ap_base)
    if problem.gnss_corrections != "none":
        h.update(problem.gnss_corrections.encode())
    for obs in (problem.gnss, problem.imu):
        if obs is not None:
            add(obs.photo, obs.value, obs.sigma)
    geo = problem.geodetic
    if geo is not None:
        add(geo.ids, geo.kind, geo.station, geo.target, geo.backsight, geo.value, geo.sigma,
            geo.set_index, geo.hi, geo.ht)
    h.update(str(problem.frame.name).encode())
    return h.hexdigest()


def save_state(path, problem, state, settings=None):
    """Write ``problem`` (with its active flags) at ``state`` (BlockState) to ``path``;
    ``settings``: a JSON-serializable dict of the run's options, given back by
    :func:`state_settings`."""
    geo = problem.geodetic
    arrays = {
        "format": np.array(FORMAT), "version": np.array(VERSION),
        "fingerprint": np.array(fingerprint(problem)),
        "settings": np.array(json.dumps(settings or {})),
        **problem_to_arrays(problem),
        "rays_active": problem.rays.active, "control_active": problem.control.active,
        "geodetic_active": geo.active if geo is not None else np.zeros(0, dtype=bool),
        **{f"{kind}_active": getattr(problem, kind).active for kind in ("gnss", "imu")
           if getattr(problem, kind) is not None},
        "centres": state.centres, "angles": state.angles, "points": state.points,
        "orient": state.orient, "theta": state.theta,
    }
    from ..files.state_check import checksum
    arrays["checksum"] = np.array(checksum({k: np.asarray(v) for k, v in arrays.items()}))
    folder = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(folder, f".{os.path.basename(path)}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def load_state(path):
    """The arrays of a state file, validated as untrusted input (engine.files.state_check) and checked
    for format and version; every refusal is an InputError of 'STATE'."""
    import zipfile
    from ..files.state_check import read_state_arrays
    if not os.path.isfile(path):
        raise InputError("STATE", f"{path} does not exist or is not a file")
    if not zipfile.is_zipfile(path):
        raise InputError("STATE", f"{path} is not a SeqAdjust state file")
    data = read_state_arrays(path)
    if str(data.get("format", "")) != FORMAT:
        raise InputError("STATE", f"{path} is not a SeqAdjust state file")
    if int(data.get("version", -1)) != VERSION:
        raise InputError("STATE", f"{path} has state format version {int(data.get('version', -1))}; "
                         f"this SeqAdjust reads version {VERSION}")
    return data


def state_settings(data):
    """The settings dict saved with the state."""
    return json.loads(str(data["settings"]))


def state_problem(data):
    """The problem saved in the state file, with its saved active flags; its observations must
    match the file's fingerprint (a swapped or altered array does not)."""
    try:
        problem = problem_from_arrays(data)
    except (KeyError, ValueError, TypeError, IndexError, AttributeError) as exc:
        raise InputError("STATE", f"the state file is incomplete or damaged ({exc})") from None
    except Exception as exc:   # noqa: BLE001 - pyproj's CRSError and kin: the frame cannot be rebuilt
        raise InputError("STATE", f"the frame of the state cannot be rebuilt (its CRS is not valid "
                         f"here: {exc})") from None
    if str(data["fingerprint"]) != fingerprint(problem):
        raise InputError("STATE", "the state file is damaged: its observations do not match its "
                         "fingerprint")
    return problem
