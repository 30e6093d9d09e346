"""Observation keys name exactly one observation whatever the ids hold, and round-trip through
the residual layer's key field and the DEACTIVATE / ACTIVATE lists."""
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from engine.errors import InputError
from engine.problem.keys import (ActiveFlags, all_keys, apply_keys, escape_id, key_index,
                                     parse_keys, unescape_id)

HOSTILE = ["S1/001", "S1", "001/P13", "P13", "a,b", "semi;colon", "GCP:P13", "100%", "%2F",
           "two\nlines", "x:y/z,w"]


def _problem(photo_ids, point_ids, rays, control=(), geodetic=()):
    """The parts of a BlockProblem that keys read."""
    rays = np.array(rays, dtype=np.int64).reshape(-1, 2)
    return SimpleNamespace(
        photos=SimpleNamespace(ids=np.array(photo_ids, dtype=str)),
        points=SimpleNamespace(ids=np.array(point_ids, dtype=str)),
        rays=SimpleNamespace(photo=rays[:, 0], point=rays[:, 1], active=np.ones(len(rays), bool)),
        control=SimpleNamespace(point=np.array(control, dtype=np.int64),
                                active=np.ones(len(control), bool)),
        geodetic=(SimpleNamespace(ids=np.array(geodetic, dtype=str), active=np.ones(len(geodetic), bool))
                  if len(geodetic) else None))


@given(st.text(min_size=1, max_size=30))
@settings(max_examples=300, deadline=None)
def test_escape_round_trips_and_leaves_no_separator(text):
    e = escape_id(text)
    assert unescape_id(e) == text
    for c in "/:,;\n\r":
        assert c not in e


def test_colliding_ids_get_distinct_keys_and_switch_the_right_ray():
    # photo S1/001 with point P13, and photo S1 with point 001/P13: both were "S1/001/P13"
    p = _problem(["S1/001", "S1"], ["P13", "001/P13"], [(0, 0), (1, 1)])
    keys = all_keys(p)
    assert keys[0] != keys[1]
    assert keys.tolist() == ["S1%2F001/P13", "S1/001%2FP13"]
    flags = ActiveFlags(p.rays.active.copy(), np.zeros(0, bool), np.zeros(0, bool))
    apply_keys(p, flags, [keys[1]], False, "DEACTIVATE")
    assert flags.rays.tolist() == [True, False]


def test_the_unescaped_key_is_refused_naming_both_candidates():
    p = _problem(["S1/001", "S1"], ["P13", "001/P13"], [(0, 0), (1, 1)])
    flags = ActiveFlags(p.rays.active.copy(), np.zeros(0, bool), np.zeros(0, bool))
    with pytest.raises(InputError) as exc:
        apply_keys(p, flags, ["S1/001/P13"], False, "DEACTIVATE")
    msg = str(exc.value)
    assert msg.startswith("DEACTIVATE:") and "S1%2F001/P13" in msg and "S1/001%2FP13" in msg
    assert flags.rays.all()


def test_hostile_ids_round_trip_through_a_key_list():
    n = len(HOSTILE)
    p = _problem(HOSTILE, HOSTILE, [(i, (i + 1) % n) for i in range(n)], control=list(range(n)),
                 geodetic=HOSTILE)
    keys = all_keys(p)
    assert len(set(keys.tolist())) == 3 * n           # rays, control and geodetic all distinct
    text = ", ".join(keys.tolist())                    # as a user pastes them into DEACTIVATE
    assert parse_keys(text) == keys.tolist()
    index = key_index(p)
    kinds = [index[k] for k in parse_keys(text)]
    assert kinds == ([("rays", i) for i in range(n)] + [("control", i) for i in range(n)]
                     + [("geodetic", i) for i in range(n)])


def test_geodetic_id_that_looks_like_a_control_key_stays_apart():
    p = _problem(["A", "B", "C"], ["P13"], [(0, 0), (1, 0), (2, 0)], control=[0], geodetic=["GCP:P13"])
    index = key_index(p)
    assert index["GCP:P13"] == ("control", 0)
    assert index["GCP%3AP13"] == ("geodetic", 0)


def test_already_in_the_wanted_state_is_reported():
    p = _problem(["A", "B"], ["P"], [(0, 0), (1, 0)])
    flags = ActiveFlags(p.rays.active.copy(), np.zeros(0, bool), np.zeros(0, bool))
    assert apply_keys(p, flags, ["A/P"], True, "ACTIVATE") == ["A/P"]
    assert apply_keys(p, flags, ["A/P"], False, "DEACTIVATE") == []
