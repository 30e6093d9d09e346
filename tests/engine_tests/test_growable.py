"""Arrays that grow in place (engine.sequential.growable): the same values as np.r_, earlier views
never change, and appends to the latest view of a buffer do not copy it."""
import numpy as np

from engine.sequential.growable import appended, with_room


def test_appends_equal_concatenation_and_earlier_views_stay_as_they_were():
    rng = np.random.default_rng(1)
    first = rng.normal(size=(1000, 6, 3))
    a = with_room(first)
    views, expected = [a], [first]
    for k in (1, 7, 300):      # the last one outgrows the room: a new buffer
        rows = rng.normal(size=(k, 6, 3))
        expected.append(np.r_[expected[-1], rows])
        views.append(appended(views[-1], rows))
    for v, e in zip(views, expected):
        assert v.shape == e.shape and np.array_equal(v, e)
    # within the room the longer view shares the buffer; beyond it, it does not
    assert np.shares_memory(views[0], views[2]) and not np.shares_memory(views[0], views[3])


def test_an_older_view_appended_again_does_not_overwrite_the_newer_one():
    a = with_room(np.arange(10.0))
    b = appended(a, [100.0, 101.0])          # the latest view of the buffer
    c = appended(a, [-1.0])                  # a again (as after a rollback): copied
    assert np.array_equal(b, np.r_[np.arange(10.0), 100.0, 101.0])
    assert np.array_equal(c, np.r_[np.arange(10.0), -1.0])
    assert not np.shares_memory(b, c)


def test_rows_of_a_wider_dtype_promote_as_concatenation_does():
    ids = with_room(np.array(["P1", "P22"]))
    out = appended(ids, np.array(["P10000"]))
    assert out.tolist() == ["P1", "P22", "P10000"] and out.dtype == np.r_[ids, ["P10000"]].dtype
    ints = appended(with_room(np.arange(3)), np.array([0.5]))
    assert ints.dtype == float and ints.tolist() == [0.0, 1.0, 2.0, 0.5]
