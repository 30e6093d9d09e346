"""The vertex element of a PLY file (Turk's polygon file format, as Metashape writes its tie
point projections, points and tracks): ascii or binary (little or big endian), read into a
numpy structured array without a Python loop over the vertices, within a size bound. Other
elements (faces) after the vertices are not read."""
import numpy as np

from ..errors import InputError

TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
         "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
         "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}
MAX_HEADER = 64 * 1024           # bytes
MAX_VERTICES = 200_000_000


def read_vertices(data, where):
    """(structured array of the vertex element, its property names) of the PLY ``data``
    (bytes); ``where`` names the file in messages (InputError)."""
    end = data.find(b"end_header", 0, MAX_HEADER)
    if not data.startswith(b"ply") or end < 0:
        raise InputError(where, "not a PLY file (no 'ply' magic or no end_header in its first 64 kB)")
    body = end + len(b"end_header")
    body += 2 if data[body:body + 2] == b"\r\n" else 1
    fmt, count, props, element = None, None, [], None
    for no, raw in enumerate(data[:end].decode("ascii", "replace").splitlines(), start=1):
        words = raw.split()
        if not words or words[0] in ("comment", "obj_info", "ply"):
            continue
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3:
            if element == "vertex":
                break                    # the vertices come first; later elements are not needed
            element = words[1]
            if element == "vertex":
                count = _count(words[2], where, no)
        elif words[0] == "property" and element == "vertex":
            if len(words) != 3 or words[1] not in TYPES:
                raise InputError(where, f"header line {no}: vertex property {raw.strip()!r} is not a "
                                 f"scalar of a PLY type ({', '.join(sorted(TYPES))})")
            props.append((words[2], TYPES[words[1]]))
        elif element is None:
            raise InputError(where, f"header line {no}: {raw.strip()!r} is not PLY")
    if count is None or not props:
        raise InputError(where, "no vertex element with properties in the header")
    if fmt == "ascii":
        return _ascii(data[body:], props, count, where), [p for p, _ in props]
    order = {"binary_little_endian": "<", "binary_big_endian": ">"}.get(fmt)
    if order is None:
        raise InputError(where, f"format {fmt!r} is not ascii, binary_little_endian or binary_big_endian")
    dtype = np.dtype([(p, order + t) for p, t in props])
    if len(data) - body < count * dtype.itemsize:
        raise InputError(where, f"{count} vertices of {dtype.itemsize} bytes announced, "
                         f"{len(data) - body} bytes present: the file is cut short")
    return np.frombuffer(data, dtype=dtype, count=count, offset=body), [p for p, _ in props]


def _count(text, where, no):
    try:
        count = int(text)
    except ValueError:
        raise InputError(where, f"header line {no}: vertex count {text!r} is not an integer") from None
    if not 0 <= count <= MAX_VERTICES:
        raise InputError(where, f"header line {no}: {count} vertices (at most {MAX_VERTICES:,} are read)")
    return count


def _ascii(body, props, count, where):
    values = np.array(body.split(maxsplit=count * len(props))[:count * len(props)])
    if len(values) < count * len(props):
        raise InputError(where, f"{count} vertices announced, fewer values present")
    out = np.empty(count, dtype=[(p, t) for p, t in props])
    try:
        table = values.astype(float).reshape(count, len(props))
    except ValueError:
        raise InputError(where, "a vertex value is not a number") from None
    for k, (p, _) in enumerate(props):
        out[p] = table[:, k]
    return out
