"""Metashape / PhotoScan projects (engine.files.metashape): DBAT's SXB PhotoScan project imported
and adjusted reproduces DBAT's published adjustment of that very project (sigma0, redundancy,
exterior orientations and control points to the printed digits); simulated blocks written by an
independent writer (metashape_writer: .psz and .psx, local and Earth-centred chunks) read back
equal to the tables they were written from; what Metashape does not count as an observation is
left out and said; malformed, unsupported and hostile files are refused with the file, element
and field named."""
import os
import zipfile

import numpy as np
import pytest
from pyproj import CRS

from engine.errors import InputError
from engine.files import metashape
from engine.files.metashape import read_metashape
from engine.problem.build import build_problem
from engine.solve.solver import adjust
from metashape_writer import project_files, write_psx, write_psz, write_psz_of_psx
from pixel_tables import simulated_tables
from refdata import assert_photos_printed, assert_printed, dbat_report, ref_path

SXB_PS = ("dbat", "data", "prague2016", "sxb", "psprojects")


def test_sxb_photoscan_project_reproduces_dbat():
    """DBAT 0.9.2 loaded sxb.psz (PhotoScan 1.2) and adjusted it (prague2016_ps.m): markers at
    the projection accuracy 0.1 px, tie points at 1 px, the markers' references as weighted
    control (0.02 / 0.04 m), the sensor's loaded calibration. The same file through the importer
    and the engine: the same observations and unknowns, sigma0, EO and their deviations, and the
    adjusted control points with their deviations, to the digits DBAT printed."""
    path = ref_path(*SXB_PS, "sxb.psz")
    if not os.path.exists(path):
        pytest.skip("reference data not found")
    project = read_metashape(path)
    t = project.tables
    assert project.crs is None and project.calibration == {"unknown": "initial"}
    p = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], units="px")
    r = adjust(p)
    ref = dbat_report(ref_path(*SXB_PS, "sxb-dbatreport.txt"))
    assert (r.n_observations, r.n_unknowns, r.dof) == (8180, 3576, ref["dof"])
    assert_printed(r.sigma0, ref["sigma0"], "sigma0")
    centres = p.frame.from_frame(r.state.centres)
    sd = np.sqrt(np.einsum("nii->ni", r.photo_cov))
    assert list(p.photos.ids) == ["8811.jpg", "8936.jpg", "8937.jpg", "8938.jpg", "9111.jpg"]
    assert_photos_printed(ref["photos"], ["1", "2", "3", "4", "5"], centres, np.degrees(r.state.angles), sd)
    xyz = p.frame.from_frame(r.state.points)
    psd = np.sqrt(np.einsum("mii->mi", r.point_cov))
    ids = list(p.points.ids)
    assert len(ref["ctrl"]) == 16
    for number, vals in ref["ctrl"].items():
        i = ids.index(ref["label"][number])
        for k in range(3):
            assert_printed(xyz[i, k], vals[k], f"control {ref['label'][number]} coordinate {k}")
            assert_printed(psd[i, k], vals[3 + k], f"control {ref['label'][number]} sigma {k}")


def _check_round_trip(t, project, tol_xyz):
    cam, ph, meas, ctrl = t["cameras"], t["photos"], t["measurements"], t["control"]
    got = project.tables
    gc = got["cameras"].columns
    for k in ("focal_mm", "x0_mm", "y0_mm", "k1", "k2", "k3", "p1", "p2", "b1", "b2"):
        np.testing.assert_allclose(gc[k], cam[k], rtol=1e-12, atol=1e-15, err_msg=k)
    assert list(gc["distortion_model"]) == ["opencv"]
    gp = got["photos"].columns
    assert list(gp["photo_id"]) == list(ph["photo_id"])
    for k in "XYZ":
        np.testing.assert_allclose(gp[k], ph[k], rtol=0, atol=tol_xyz, err_msg=k)
    for k in ("omega", "phi", "kappa"):
        np.testing.assert_allclose(gp[k], ph[k], rtol=0, atol=1e-8, err_msg=k)
    control = set(ctrl["point_id"])
    tracks = {p: f"t{i}" for i, p in enumerate(sorted(set(meas["point_id"]) - control))}
    want = {(a, b if b in control else tracks[b]): (x, y) for a, b, x, y in
            zip(meas["photo_id"], meas["point_id"], meas["x"], meas["y"])}
    gm = got["measurements"].columns
    have = {(a, b): (x, y) for a, b, x, y in zip(gm["photo_id"], gm["point_id"], gm["x"], gm["y"])}
    assert have.keys() == want.keys()
    diff = np.array([np.subtract(have[k], want[k]) for k in want])
    assert np.abs(diff).max() < 2e-3          # tie points as PLY floats: float32 of about 2e4 px
    marker = np.isin(gm["point_id"], list(control))
    assert np.all(gm["sigma"][marker] == 0.1) and np.all(gm["sigma"][~marker] == 1.0)
    gk = got["control"].columns
    assert list(gk["point_id"]) == list(ctrl["point_id"]) and list(gk["kind"]) == list(ctrl["kind"])
    for k in ("X", "Y", "Z", "sigma_xy", "sigma_z"):
        np.testing.assert_array_equal(gk[k], ctrl[k], err_msg=k)


def _similarity(seed):
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    return 37.5, q * np.sign(np.linalg.det(q)), rng.normal(0, 1000, 3)


def test_psz_of_a_local_block_reads_back_its_tables(tmp_path):
    """A simulated block in a local frame, written as a .psz with a chunk transform (scale 37.5,
    a random rotation and shift), the lens as Metashape's (f, cx, cy, B1, B2 in pixels, P1 and
    P2 swapped): read back, every table equals the one written (tie point ids as track ids)."""
    t = simulated_tables()
    files = project_files(t, chunk_transform=_similarity(1))
    project = read_metashape(str(write_psz(tmp_path / "block.psz", files)))
    assert project.crs is None and project.notes == []
    _check_round_trip(t, project, 1e-6)
    unpacked = tmp_path / "unpacked"
    unpacked.mkdir()
    for name, data in files.items():
        (unpacked / name).write_bytes(data)
    _check_round_trip(t, read_metashape(str(unpacked / "doc.xml")), 1e-6)


def test_psx_of_a_block_in_a_crs_reads_back_its_tables(tmp_path):
    """A simulated block in UTM 32N written as a .psx project (the .files folder of zips) whose
    chunk transform maps to Earth-centred coordinates (Metashape's convention for a chunk in a
    CRS): read back, the centres are in the CRS again (pyproj both ways) and the attitudes in
    the local level frame at each centre, as the engine's geodetic frame takes them."""
    t = simulated_tables("EPSG:32632")
    centre = np.array([4.2e6, 0.75e6, 4.7e6])
    files = project_files(t, crs="EPSG:32632", chunk_transform=(12.0, _similarity(2)[1], centre))
    project = read_metashape(str(write_psx(str(tmp_path / "block.psx"), files)))
    assert CRS.from_wkt(project.crs) == CRS("EPSG:32632")
    _check_round_trip(t, project, 2e-6)


def test_a_psz_that_archives_the_psx_layout_reads_back_its_tables(tmp_path):
    """Metashape 1.5 and later archive a whole .psx layout in a .psz (the project's doc.xml at
    the top, the chunk, frame and point cloud archives as members): read through the nested
    archives, the same tables; an archive path out of the .psz is refused."""
    t = simulated_tables("EPSG:32632")
    files = project_files(t, crs="EPSG:32632", chunk_transform=(12.0, _similarity(3)[1], np.array([4.2e6, 0.75e6, 4.7e6])))
    path = write_psz_of_psx(str(tmp_path / "new.psz"), files)
    _check_round_trip(t, read_metashape(path), 2e-6)
    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    members["doc.xml"] = members["doc.xml"].replace(b'path="0/chunk.zip"', b'path="../../chunk.zip"')
    bad = tmp_path / "bad.psz"
    with zipfile.ZipFile(bad, "w") as z:
        for n, d in members.items():
            z.writestr(n, d)
    _refused(str(bad), "outside the archive")


def test_camera_references_become_gnss_observations(tmp_path):
    """Camera reference positions (GNSS) with their accuracies: the PHOTOS table's gnss fields,
    gnss_active from the reference's check box; the block adjusts with them as GNSS observations
    of the centres (one switched off)."""
    from pixel_tables import simulated_tables as tables
    t = tables("EPSG:32632", affinity=False, gnss_sigma=(0.05, 0.08))
    off = t["photos"]["photo_id"][2]
    files = project_files(t, crs="EPSG:32632", chunk_transform=(10.0, np.eye(3), np.array([4.2e6, 0.75e6, 4.7e6])),
                          extra={"gnss_off": [off], "tie_sigma": 0.005 / 0.012, "marker_sigma": 0.005 / 0.012})
    out = read_metashape(str(write_psz(tmp_path / "gnss.psz", files)))
    ph = out.tables["photos"].columns
    for k in ("gnss_X", "gnss_Y", "gnss_Z", "sigma_gnss_xy", "sigma_gnss_z"):
        np.testing.assert_array_equal(ph[k], t["photos"][k], err_msg=k)
    assert list(ph["gnss_active"]) == [p != off for p in ph["photo_id"]]
    tab = out.tables
    p = build_problem(tab["cameras"], tab["photos"], tab["measurements"], tab["control"], frame="geodetic",
                      crs=out.crs, units="px")
    assert p.gnss is not None and int(p.gnss.active.sum()) == len(ph["photo_id"]) - 1
    r = adjust(p)
    assert r.converged and 0.8 < r.sigma0 < 1.25


def test_what_metashape_does_not_count_is_left_out_and_said(tmp_path):
    """An unpinned marker position (projected, not measured), a disabled camera, a tie point
    filtered from the cloud, a tie point left with one ray: none is an observation, each is
    counted in the notes; the initial calibration is used only when asked for."""
    t = simulated_tables()
    meas = t["measurements"]
    ctrl0 = t["control"]["point_id"][0]
    loc = (meas["photo_id"][meas["point_id"] == ctrl0][0], ctrl0)
    disabled = t["photos"]["photo_id"][-1]
    tie = sorted(set(meas["point_id"]) - set(t["control"]["point_id"]))
    counts = {p: np.count_nonzero((meas["point_id"] == p) & (meas["photo_id"] != disabled)) for p in tie}
    filtered = next(p for p in tie if counts[p] >= 3)
    files = project_files(t, extra={"unpinned": [loc], "disabled": [disabled], "filtered": [filtered],
                                    "initial": {"focal_mm": 150.0}})
    path = str(write_psz(tmp_path / "block.psz", files))
    project = read_metashape(path)
    m = project.tables["measurements"].columns
    assert disabled not in set(project.tables["photos"].columns["photo_id"]) and disabled not in set(m["photo_id"])
    assert not np.any((m["photo_id"] == loc[0]) & (m["point_id"] == loc[1]))
    track = {p: f"t{i}" for i, p in enumerate(tie)}
    assert track[filtered] not in set(m["point_id"])
    singles = [p for p in tie if counts[p] == 1 and p != filtered]
    assert not set(track[p] for p in singles) & set(m["point_id"])
    notes = " | ".join(project.notes)
    assert "1 unpinned marker position" in notes and "1 camera(s) disabled or not aligned" in notes
    removed = int(np.count_nonzero((meas["point_id"] == filtered) & (meas["photo_id"] != disabled)))
    assert f"{removed} tie point projection(s) of points no longer in the tie point cloud" in notes
    if singles:
        assert f"{len(singles)} tie point(s) seen in one aligned camera only" in notes
    assert project.tables["cameras"].columns["focal_mm"][0] == t["cameras"]["focal_mm"][0]
    initial = read_metashape(path, calibration="initial")
    assert initial.tables["cameras"].columns["focal_mm"][0] == 150.0


def test_a_label_of_two_cameras_gets_their_camera_ids(tmp_path):
    """Two flights with files of the same name: the label of two cameras is told apart by their
    camera ids, each keeps its own measurements, and the note says so."""
    t = simulated_tables()
    files = project_files(t)
    a, b = t["photos"]["photo_id"][0], t["photos"]["photo_id"][1]
    files["doc.xml"] = files["doc.xml"].replace(f'label="{b}"'.encode(), f'label="{a}"'.encode())
    out = read_metashape(str(write_psz(tmp_path / "twice.psz", files)))
    ids = list(out.tables["photos"].columns["photo_id"])
    assert ids[:2] == [f"{a} (0)", f"{a} (1)"] and len(set(ids)) == len(ids)
    m = out.tables["measurements"].columns
    for k, old in enumerate((a, b)):
        want = int(np.sum(t["measurements"]["photo_id"] == old))
        assert int(np.sum(m["photo_id"] == ids[k])) == want
    assert any("told apart by their camera id" in n for n in out.notes)


def _rewrite(path, files, **changes):
    files = dict(files)
    files.update(changes)
    return str(write_psz(path, files))


@pytest.fixture(scope="module")
def block_files():
    return project_files(simulated_tables())


def _refused(path, *words, **kw):
    with pytest.raises(InputError) as exc:
        read_metashape(path, **kw)
    text = str(exc.value)
    for w in words:
        assert w in text, (w, text)
    return text


def test_malformed_and_unsupported_projects_are_refused_by_name(tmp_path, block_files):
    doc = block_files["doc.xml"].decode()
    _refused(_rewrite(tmp_path / "a.psz", block_files, **{"doc.xml": doc[: len(doc) // 2].encode()}),
             "a.psz: doc.xml", "not well-formed XML", "line")
    _refused(_rewrite(tmp_path / "b.psz", block_files, **{"doc.xml": doc.replace(
        'type="frame" id', 'type="fisheye" id').replace('label="CAM1" type="frame"', 'label="CAM1" type="fisheye"').encode()}),
        "<sensor id=0>", "fisheye")
    head, _, tail = doc.rpartition("<k1>")                       # in the adjusted calibration, the one used
    k4 = (head + "<k4>0.001</k4><k1>" + tail).encode()
    _refused(_rewrite(tmp_path / "c.psz", block_files, **{"doc.xml": k4}), "<calibration class=adjusted>",
             "K4", "field 'k4'")
    bad = doc.replace("<transform>", "<transform>1 2 x ", 1).encode()
    _refused(_rewrite(tmp_path / "d.psz", block_files, **{"doc.xml": bad}), "<camera id=0>", "field 'transform'")
    files = {k: v for k, v in block_files.items() if k != "projections1.ply"}
    _refused(str(write_psz(tmp_path / "e.psz", files)), "e.psz: projections1.ply", "missing")
    (tmp_path / "f.psz").write_bytes(b"not a zip at all")
    _refused(str(tmp_path / "f.psz"), "f.psz", "zip archive")
    _refused(str(write_psz(tmp_path / "g.psz", block_files)), "no chunk 'Chunk 9'", "Chunk 1", chunk="Chunk 9")
    laughs = ('<?xml version="1.0"?><!DOCTYPE d [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;">]>'
              + doc.split("?>", 1)[1].replace('label="Chunk 1"', 'label="&b;"'))
    _refused(_rewrite(tmp_path / "h.psz", block_files, **{"doc.xml": laughs.encode()}), "h.psz: doc.xml",
             "DTD or entities")


def test_hostile_ply_and_oversized_members_are_refused(tmp_path, block_files, monkeypatch):
    ply = block_files["projections0.ply"]
    head, body = ply.split(b"end_header\n", 1)
    n = int(head.split(b"element vertex ")[1].split(b"\n")[0])
    short = head.replace(f"element vertex {n}".encode(), f"element vertex {n + 1000}".encode()) + b"end_header\n" + body
    _refused(_rewrite(tmp_path / "a.psz", block_files, **{"projections0.ply": short}), "projections0.ply", "cut short")
    huge = head.replace(f"element vertex {n}".encode(), b"element vertex 99999999999") + b"end_header\n" + body
    _refused(_rewrite(tmp_path / "b.psz", block_files, **{"projections0.ply": huge}), "projections0.ply",
             "at most 200,000,000")
    _refused(_rewrite(tmp_path / "c.psz", block_files, **{"projections0.ply": b"\x00" * 200}), "not a PLY file")
    monkeypatch.setattr(metashape, "MAX_PLY", 1024)
    _refused(str(write_psz(tmp_path / "d.psz", block_files)), "larger than", "refused")


def test_a_psx_that_names_files_outside_its_folder_is_refused(tmp_path, block_files):
    path = write_psx(str(tmp_path / "p.psx"), block_files)
    chunk_zip = tmp_path / "p.files" / "0" / "chunk.zip"
    with zipfile.ZipFile(chunk_zip) as z:
        doc = z.read("doc.xml").decode()
    with zipfile.ZipFile(chunk_zip, "w") as z:
        z.writestr("doc.xml", doc.replace('path="0/frame.zip"', 'path="../../../outside.zip"'))
    _refused(path, "outside the project folder")
    os.remove(tmp_path / "p.files" / "project.zip")
    _refused(path, "project.zip", "zip archive")
