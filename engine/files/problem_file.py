"""A :class:`BlockProblem` as a flat dict of plain NumPy arrays and back (for the state file).

Only numbers, booleans and fixed-width strings: an archive of these is read with
``allow_pickle=False``. Non-array parts (the frame, the warnings) travel as one JSON string.
"""
import json
from dataclasses import fields

import numpy as np

from ..geometry.frames import frame_from_description
from ..problem.model import GeodeticSet
from ..problem.model import (BlockProblem, Cameras, ControlObservations, ImageObservations, PhotoObservations,
                             Photos, Points)

SECTIONS = {"cameras": Cameras, "photos": Photos, "points": Points, "rays": ImageObservations,
            "control": ControlObservations, "geodetic": GeodeticSet, "gnss": PhotoObservations,
            "imu": PhotoObservations}
PREFIX = "problem/"


def _plain(value):
    a = np.asarray(value)
    return a.astype(str) if a.dtype.kind == "O" else a


def problem_to_arrays(problem):
    """{name: array} describing ``problem`` completely (active flags included)."""
    out = {}
    for section in SECTIONS:
        obj = getattr(problem, section)
        if obj is None:
            continue
        for f in fields(obj):
            value = getattr(obj, f.name)
            if value is None:
                continue
            if f.name == "cov_groups":
                idx = [np.asarray(i, dtype=np.int64) for i, _ in value]
                out[f"{PREFIX}{section}/cov_sizes"] = np.array([len(i) for i in idx], dtype=np.int64)
                out[f"{PREFIX}{section}/cov_index"] = np.concatenate(idx) if idx else np.zeros(0, np.int64)
                out[f"{PREFIX}{section}/cov_values"] = (np.concatenate([np.ravel(c) for _, c in value])
                                                        if value else np.zeros(0))
                continue
            out[f"{PREFIX}{section}/{f.name}"] = _plain(value)
    if problem.geodetic_units is not None:
        out[f"{PREFIX}geodetic_units"] = _plain(problem.geodetic_units)
    out[f"{PREFIX}meta"] = np.array(json.dumps({
        "frame": problem.frame.description(), "warnings": list(problem.warnings),
        "excluded_points": [str(p) for p in problem.excluded_points],
        "gnss_corrections": problem.gnss_corrections}))
    return out


def problem_from_arrays(data):
    """The :class:`BlockProblem` that :func:`problem_to_arrays` wrote (KeyError if incomplete)."""
    meta = json.loads(str(data[f"{PREFIX}meta"]))
    parts = {}
    for section, cls in SECTIONS.items():
        names = [f.name for f in fields(cls)]
        present = {n: data[f"{PREFIX}{section}/{n}"].copy() for n in names
                   if f"{PREFIX}{section}/{n}" in data}
        if not present:
            parts[section] = None
            continue
        if section == "geodetic" and f"{PREFIX}geodetic/cov_sizes" in data:
            sizes = data[f"{PREFIX}geodetic/cov_sizes"]
            index = data[f"{PREFIX}geodetic/cov_index"]
            values = data[f"{PREFIX}geodetic/cov_values"]
            groups, i, v = [], 0, 0
            for d in sizes:
                groups.append((index[i:i + d].copy(), values[v:v + d * d].reshape(d, d).copy()))
                i, v = i + d, v + d * d
            present["cov_groups"] = groups
        parts[section] = cls(**present)
    units = data.get(f"{PREFIX}geodetic_units")
    return BlockProblem(
        cameras=parts["cameras"], photos=parts["photos"], points=parts["points"],
        rays=parts["rays"], control=parts["control"],
        frame=frame_from_description(meta["frame"]), warnings=meta["warnings"],
        excluded_points=meta["excluded_points"], geodetic=parts["geodetic"],
        geodetic_units=None if units is None else units.copy(), gnss=parts["gnss"], imu=parts["imu"],
        gnss_corrections=str(meta.get("gnss_corrections", "none")))
