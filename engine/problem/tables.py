"""Input tables as the engine sees them: named columns of numpy arrays plus row labels.

The QGIS algorithms (and tests) fill :class:`Table` from any source; the engine validates it and
names the table, the row (feature id or line) and the user's field in every error.
"""
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError


TRUE_WORDS = ("true", "t", "yes", "y", "1", "on")
FALSE_WORDS = ("false", "f", "no", "n", "0", "off")


@dataclass
class Table:
    name: str                       # e.g. "MEASUREMENTS"
    columns: dict                   # canonical name -> numpy array
    rows: np.ndarray = None         # label of each row for messages (feature id)
    fields: dict = field(default_factory=dict)  # canonical name -> user's field name

    def __post_init__(self):
        n = len(next(iter(self.columns.values()))) if self.columns else 0
        for key, col in self.columns.items():
            if len(col) != n:
                raise ValueError(f"{self.name}: column {key} has {len(col)} rows, expected {n}")
        if self.rows is None:
            self.rows = np.arange(1, n + 1)
        self.n = n

    def has(self, key):
        return key in self.columns and self.columns[key] is not None

    def field_name(self, key):
        return self.fields.get(key, key)

    def error(self, message, index=None, key=None):
        row = None if index is None else self.rows[index]
        return InputError(self.name, message, row=row,
                          field=None if key is None else self.field_name(key))

    def ids(self, key):
        """A column of identifiers as stripped strings; empty or missing ids are errors."""
        if not self.has(key):
            raise InputError(self.name, "required field is missing", field=self.field_name(key))
        raw = np.asarray(self.columns[key])
        if raw.dtype.kind == "U":
            col = np.char.strip(raw)
        else:
            raw = raw.astype(object)
            none = np.equal(raw, None)
            text = np.where(none, "", raw).astype(str) if len(raw) else np.zeros(0, dtype=str)
            col = np.char.strip(text)
        bad = np.flatnonzero(col == "")
        if len(bad):
            raise self.error("empty identifier", bad[0], key)
        return col

    def numbers(self, key, default=None, required=True):
        """A numeric column as float; NULL cells take ``default`` (or are errors)."""
        if not self.has(key):
            if default is not None:
                return np.full(self.n, float(default))  # NaN allowed: "fill in later"
            if required:
                raise InputError(self.name, "required field is missing", field=self.field_name(key))
            return None
        col = self.columns[key]
        try:   # the common case in one pass; the loop below only locates what is wrong
            out = np.asarray(col, dtype=float)
            if out.shape == (self.n,) and np.isfinite(out).all():
                return out
        except (TypeError, ValueError):
            pass
        out = np.empty(self.n)
        given = np.ones(self.n, dtype=bool)
        for i, v in enumerate(col):
            # NULL, an empty cell, or an in-memory NaN float (a NULL from a numpy column)
            if v is None or (isinstance(v, str) and v.strip() == "") or \
                    (isinstance(v, (float, np.floating)) and np.isnan(v)):
                if default is None:
                    raise self.error("value is missing", i, key)
                out[i] = default
                given[i] = False
                continue
            try:
                out[i] = float(v)
            except (TypeError, ValueError):
                raise self.error(f"not a number: {v!r}", i, key) from None
        bad = np.flatnonzero(~np.isfinite(out) & given)
        if len(bad):
            raise self.error("value is not a finite number (NaN or infinite)", bad[0], key)
        return out

    def booleans(self, key, default=True):
        """A boolean column ('true', '1', 'yes', ... ); missing field or NULL: ``default``."""
        if not self.has(key):
            return np.full(self.n, bool(default))
        col = np.asarray(self.columns[key], dtype=object)
        kinds = {type(v) for v in col.tolist()}
        if kinds <= {bool, np.bool_, int, np.int64}:     # the common case in one pass
            return col.astype(bool)
        if kinds <= {str, type(None)}:
            none = np.equal(col, None)
            low = np.char.lower(np.char.strip(np.where(none, "", col).astype(str)))
            true = np.isin(low, TRUE_WORDS)
            false = np.isin(low, FALSE_WORDS)
            empty = low == ""
            bad = np.flatnonzero(~(true | false | empty))
            if len(bad):
                raise self.error(f"not a boolean: {col[bad[0]]!r}", bad[0], key)
            return np.where(empty, bool(default), true)
        out = np.empty(self.n, dtype=bool)
        for i, v in enumerate(col):
            if v is None or (isinstance(v, str) and v.strip() == ""):
                out[i] = default
            elif isinstance(v, (bool, np.bool_)):
                out[i] = bool(v)
            elif isinstance(v, (int, float, np.integer, np.floating)):
                out[i] = bool(v)
            else:
                s = str(v).strip().lower()
                if s in TRUE_WORDS:
                    out[i] = True
                elif s in FALSE_WORDS:
                    out[i] = False
                else:
                    raise self.error(f"not a boolean: {v!r}", i, key)
        return out


def first_duplicate(ids):
    """Index of the second occurrence of the repeated id that occurs first, or None."""
    ids = np.asarray(ids)
    if len(ids) < 2:
        return None
    order = np.argsort(ids, kind="stable")
    srt = ids[order]
    same = np.flatnonzero(srt[1:] == srt[:-1])     # order[same + 1] repeats order[same]
    if not len(same):
        return None
    # the start of each run of equal ids that repeats: its first and second occurrence
    starts = same[np.r_[True, srt[same[1:]] != srt[same[:-1]]]] if len(same) > 1 else same
    firsts = order[starts]
    k = int(np.argmin(firsts))
    return int(order[starts[k] + 1])
