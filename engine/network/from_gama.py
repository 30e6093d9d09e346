"""A network problem from a Gama network (engine.files.gama reads the file)."""
import numpy as np

from ..errors import InputError
from ..geometry.geodetic import KINDS
from ..problem.model import GeodeticSet, NetworkProblem


def problem_from_gama(net, frame):
    """A NetworkProblem from engine.files.gama.GamaNetwork (values already in radians and metres)."""
    p = net.points
    ids = p["point_id"]
    index = {pid: i for i, pid in enumerate(ids)}
    o = net.observations
    for col in ("station", "target"):
        for i, pid in enumerate(o[col]):
            if pid not in index:
                raise InputError("GEODETIC", f"unknown point {pid!r}", row=i + 1, field=col)
    approx = np.stack([p["X"], p["Y"], p["Z"]], -1).astype(float)
    unknown = np.zeros((len(ids), 3), dtype=bool)
    unknown[:, :2] = (p["adj_xy"] & ~p["fix_xy"])[:, None]
    unknown[:, 2] = p["adj_z"] & ~p["fix_z"]
    kinds = np.array([KINDS.index(k) for k in o["kind"]], dtype=int)
    set_ids, set_index = np.unique(np.array([s if s is not None else "" for s in o["set_id"]],
                                            dtype=str), return_inverse=True)
    has = np.array([s is not None for s in o["set_id"]])
    valid = set_ids != ""
    remap = np.cumsum(valid) - 1
    set_index = np.where(has, remap[set_index], -1)
    obs = GeodeticSet(
        ids=o["obs_id"].astype(str), kind=kinds.astype(int),
        station=np.array([index[s] for s in o["station"]], dtype=int),
        target=np.array([index[t] for t in o["target"]], dtype=int),
        backsight=np.array([index[b] if b is not None else -1 for b in o["backsight"]], dtype=int),
        value=o["value"].astype(float), sigma=o["sigma"].astype(float),
        set_index=set_index.astype(int), hi=o["instrument_height"].astype(float),
        ht=o["target_height"].astype(float), active=np.ones(len(kinds), dtype=bool),
        set_ids=set_ids[valid])
    if getattr(net, "covariances", None):
        obs.cov_groups = []
        for idx, cov in net.covariances:
            obs.sigma[idx] = np.sqrt(np.diag(cov))
            obs.cov_groups.append((idx, cov))
    # Gama marks the points of a free network's datum by upper case adj flags ("XY", "Z")
    datum = p["constrained"] if p["constrained"].any() else None
    return NetworkProblem(ids, approx, unknown, np.zeros(approx.shape), obs, frame,
                          datum_points=datum)
