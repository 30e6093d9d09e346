"""Arrays that grow by rows without being copied whole each time (the sequential engine's
additions: a few rays or points appended to arrays of hundreds of thousands of rows).

An array made here is the leading rows of a larger buffer; :func:`appended` writes new rows into
the buffer's spare rows and returns the longer view, copying into a new buffer (a quarter larger)
only when the room is used up: appends cost the rows appended, amortized. A view handed out
earlier keeps its rows and length (rows beyond it are only ever written by the append that
handed out the longer view, and only the latest view of a buffer is extended in place; an
older one is copied), so that snapshots of the arrays before an addition stay what they were.
"""
import weakref

import numpy as np

ROOM = 0.25          # spare rows of a new buffer, as a fraction of its rows in use
MIN_ROOM = 64

_buffers = weakref.WeakValueDictionary()     # id -> buffer made here
_used = {}                                   # id -> rows handed out of it


def _new_buffer(a, rows):
    """A buffer for ``rows`` rows of ``a``'s kind with room for more, registered."""
    rows_total = rows + max(MIN_ROOM, int(ROOM * rows))
    buf = np.empty((rows_total,) + a.shape[1:], dtype=a.dtype)
    key = id(buf)
    _buffers[key] = buf
    weakref.finalize(buf, _used.pop, key, None)
    return buf, key


def with_room(a):
    """A copy of ``a`` (rows along axis 0) with spare rows behind it for :func:`appended`."""
    a = np.asarray(a)
    buf, key = _new_buffer(a, len(a))
    buf[:len(a)] = a
    _used[key] = len(a)
    return buf[:len(a)]


def appended(a, rows):
    """``a`` with ``rows`` appended along axis 0: np.r_[a, rows] (the same promoted dtype), without
    copying ``a`` when it is the latest view of a buffer made here, the buffer has room and
    the rows need no wider dtype."""
    a = np.asarray(a)
    rows = np.asarray(rows)
    dtype = np.result_type(a.dtype, rows.dtype)
    n, k = len(a), len(rows)
    base = a.base
    key = id(base) if base is not None else None
    if dtype != a.dtype:
        a = a.astype(dtype)
        key = None
    if (key is not None and _buffers.get(key) is base and _used.get(key) == n and a.shape[1:] == base.shape[1:]
            and len(base) >= n + k and a.__array_interface__["data"][0] == base.__array_interface__["data"][0]
            and a.strides == base.strides):
        base[n:n + k] = rows
        _used[key] = n + k
        return base[:n + k]
    buf, key = _new_buffer(a, n + k)
    buf[:n] = a
    buf[n:n + k] = rows
    _used[key] = n + k
    return buf[:n + k]
