"""The state file is untrusted input: truncated, flipped, swapped, oversized or foreign files are
refused with a STATE message, never another exception, and never by reading more than the
problem needs."""
import io
import os
import tracemalloc
import zipfile

import numpy as np
import pytest

from engine.problem.build import build_problem, tables_from_simulation
from engine.errors import InputError
from engine.simulate import SimulationSpec, simulate_block
from engine.solve.solver import adjust
from engine.files.state_file import load_state, save_state, state_problem, state_settings
from engine.sequential.restore import restore

SPEC = SimulationSpec(strips=2, photos_per_strip=5, points_per_photo=40, approx_position_error=2.0,
                      approx_angle_error=0.5, seed=5, crs="EPSG:32632", centre=(600000.0, 5100000.0),
                      geodetic={"slope_distance": 10, "zenith": 10, "height_difference": 6},
                      geodetic_points=0.15)


@pytest.fixture(scope="module")
def state_bytes(tmp_path_factory):
    t = tables_from_simulation(simulate_block(SPEC))
    problem = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                            crs="EPSG:32632", geodetic=t["geodetic"])
    result = adjust(problem)
    path = tmp_path_factory.mktemp("state") / "good.seqstate"
    save_state(str(path), problem, result.state, {"max_iterations": 20, "confidence": 0.95})
    return path.read_bytes()


def _load_all(path):
    """What updateadjustment does with a state file before its own work."""
    data = load_state(path)
    state_settings(data)
    return restore(state_problem(data), data)


def _refused(tmp_path, blob, name="x.seqstate"):
    path = tmp_path / name
    path.write_bytes(blob)
    with pytest.raises(InputError) as exc:
        _load_all(str(path))
    assert str(exc.value).startswith("STATE: "), exc.value
    return str(exc.value)


def _members(blob):
    with zipfile.ZipFile(io.BytesIO(blob)) as zf:
        return [(i.filename, zf.read(i)) for i in zf.infolist()]


def _archive(members, compression=zipfile.ZIP_STORED):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression) as zf:
        for name, data in members:
            zf.writestr(name, data)
    return buf.getvalue()


def _npy(array):
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    return buf.getvalue()


def _with_checksum(members):
    """``members`` with the checksum recomputed, as a deliberate forger would."""
    from engine.files.state_check import checksum
    arrays = {n[:-4]: np.load(io.BytesIO(d), allow_pickle=False) for n, d in members}
    return [(n, d) if n != "checksum.npy" else (n, _npy(np.array(checksum(arrays)))) for n, d in members]


def test_the_good_file_loads(state_bytes, tmp_path):
    path = tmp_path / "good.seqstate"
    path.write_bytes(state_bytes)
    seq = _load_all(str(path))
    assert seq.problem.geodetic is not None and len(seq.problem.rays.photo) > 100


def test_truncations_at_many_offsets_are_refused(state_bytes, tmp_path):
    size = len(state_bytes)
    offsets = sorted(set(np.linspace(0, size - 1, 60).astype(int).tolist() + [1, 4, 22, size - 22, size - 1]))
    for cut in offsets:
        _refused(tmp_path, state_bytes[:cut])


def test_flipped_bytes_are_refused(state_bytes, tmp_path):
    rng = np.random.default_rng(7)
    for pos in rng.choice(len(state_bytes), 80, replace=False):
        blob = bytearray(state_bytes)
        blob[pos] ^= 0xFF
        path = tmp_path / "f.seqstate"
        path.write_bytes(bytes(blob))
        try:
            _load_all(str(path))
        except InputError as exc:
            assert str(exc).startswith("STATE: ")
        # a flip that leaves a valid file (in zip padding or an unused header field) may load:
        # what matters is that nothing but a STATE refusal escapes


def test_swapped_members_are_refused(state_bytes, tmp_path):
    members = dict(_members(state_bytes))
    for a, b in (("problem/rays/photo.npy", "problem/rays/point.npy"),
                 ("centres.npy", "angles.npy"),
                 ("problem/geodetic/station.npy", "problem/geodetic/target.npy"),
                 ("problem/rays/xy.npy", "problem/rays/sigma.npy")):
        swapped = dict(members)
        swapped[a], swapped[b] = members[b], members[a]
        assert "checksum" in _refused(tmp_path, _archive(swapped.items()))
        # forged with a matching checksum: the observations no longer match the fingerprint, or
        # the values are out of their ranges; swapped estimates start Gauss-Newton somewhere else
        forged = _archive(_with_checksum(list(swapped.items())))
        if a.startswith("problem/"):
            msg = _refused(tmp_path, forged)
            assert "fingerprint" in msg or "out of range" in msg or "positive" in msg, msg


def test_unknown_repeated_and_missing_members_are_refused(state_bytes, tmp_path):
    members = _members(state_bytes)
    assert "unexpected member" in _refused(tmp_path, _archive(members + [("evil.pkl", b"cos\nsystem\n")]))
    assert "twice" in _refused(tmp_path, _archive(members + [members[5]]))
    assert "incomplete" in _refused(tmp_path, _archive([m for m in members if m[0] != "problem/rays/xy.npy"]))
    # np.save of an object array needs pickle: it is written here with allow_pickle=True
    buf = io.BytesIO()
    np.save(buf, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    pickled = [(n, d) if n != "settings.npy" else (n, buf.getvalue()) for n, d in members]
    assert "type object" in _refused(tmp_path, _archive(pickled))


@pytest.mark.parametrize("member,value,words", [
    ("problem/rays/photo.npy", "index", "out of range"),
    ("problem/rays/sigma.npy", "negative", "positive"),
    ("centres.npy", "nan", "finite"),
    ("problem/photos/ids.npy", "repeat", "repeated ids"),
    ("problem/meta.npy", "badcrs", "CRS"),
    ("settings.npy", "notjson", "JSON"),
    ("settings.npy", "badtype", "max_iterations"),
    ("problem/rays/xy.npy", "shape", "shape"),
])
def test_broken_arrays_are_refused(state_bytes, tmp_path, member, value, words):
    members = _members(state_bytes)
    out = []
    for name, data in members:
        if name == member:
            a = np.load(io.BytesIO(data), allow_pickle=False)
            if value == "index":
                a = a.copy()
                a[3] = 10 ** 6
            elif value == "negative":
                a = -a
            elif value == "nan":
                a = a.copy()
                a[1, 2] = np.nan
            elif value == "repeat":
                a = a.copy()
                a[1] = a[0]
            elif value == "badcrs":
                import json
                meta = json.loads(str(a))
                meta["frame"]["crs"] = "EPSG:999999"
                a = np.array(json.dumps(meta))
            elif value == "notjson":
                a = np.array("{not json")
            elif value == "badtype":
                a = np.array('{"max_iterations": "many"}')
            elif value == "shape":
                a = a[:-1]
            data = _npy(a)
        out.append((name, data))
    # as it comes, the edit breaks the checksum (a wrong shape is refused before reading)
    assert ("checksum" if value != "shape" else "shape") in _refused(tmp_path, _archive(out))
    # a file crafted with a matching checksum meets the value checks
    assert words in _refused(tmp_path, _archive(_with_checksum(out)))


def test_oversized_members_are_refused_without_reading_them(state_bytes, tmp_path):
    members = _members(state_bytes)
    # a member whose array is far larger than the problem needs, deflated to a small file
    huge = np.zeros((50_000_000, 2))       # 800 MB of zeros: about 1 MB deflated
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, np.lib.format.header_data_from_array_1_0(huge))
    path = tmp_path / "bomb.seqstate"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members:
            if name != "problem/rays/xy.npy":
                zf.writestr(name, data)
        with zf.open("problem/rays/xy.npy", "w", force_zip64=True) as fh:
            fh.write(header.getvalue())
            chunk = bytes(2 ** 24)
            for _ in range(huge.nbytes // len(chunk)):
                fh.write(chunk)
    assert os.path.getsize(path) < 5 * 2 ** 20
    tracemalloc.start()
    with pytest.raises(InputError) as exc:
        _load_all(str(path))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert str(exc.value).startswith("STATE: ") and "inflate" in str(exc.value)
    assert peak < 50 * 2 ** 20, peak
    # and one that declares a consistent but wrong size is refused on its header
    wrong = [(n, d + (bytes(1000) if n == "problem/rays/xy.npy" else b"")) for n, d in members]
    assert "declares" in _refused(tmp_path, _archive(wrong))


def test_foreign_files_are_refused(tmp_path):
    for blob in (b"", b"not a state", b"PK\x03\x04junk", _archive([("format.npy", _npy(np.array("other")))])):
        _refused(tmp_path, blob)
    with pytest.raises(InputError, match="STATE: .*does not exist"):
        load_state(str(tmp_path / "missing.seqstate"))
    with pytest.raises(InputError, match="STATE: .*not a file"):
        load_state(str(tmp_path))
