"""Every bad input gives its typed error, naming the table, row and field."""
import numpy as np
import pytest

from engine.problem.build import build_problem, tables_from_simulation
from engine.errors import DatumDefectError, DivergenceError, InputError
from engine.simulate import SimulationSpec, simulate_block
from engine.solve.solver import SolverOptions, adjust
from engine.problem.tables import Table


@pytest.fixture
def tables():
    return tables_from_simulation(simulate_block(SimulationSpec(strips=2, photos_per_strip=4,
                                                                points_per_photo=15)))


def _edit(table, key, index, value):
    cols = {k: np.array(v, dtype=object) for k, v in table.columns.items()}
    cols[key][index] = value
    return Table(table.name, cols)


def _build(t, **kw):
    return build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], **kw)


@pytest.mark.parametrize("table,key,value,message", [
    ("measurements", "photo_id", "NOPE", "unknown photo id 'NOPE'"),
    ("measurements", "x", float("nan"), "value is missing"),    # a NaN is a NULL
    ("measurements", "y", "abc", "not a number"),
    ("measurements", "sigma", 0.0, "sigma must be positive"),
    ("measurements", "sigma", -1.0, "sigma must be positive"),
    ("photos", "camera_id", "CAMX", "unknown camera id 'CAMX'"),
    ("photos", "omega", None, "value is missing"),
    ("cameras", "focal_mm", -5.0, "focal length must be positive"),
    ("control", "kind", "sideways", "unknown kind 'sideways'"),
    ("control", "sigma_z", -0.1, "must not be negative"),
    ("control", "X", float("inf"), "not a finite number"),
])
def test_bad_value_is_named(tables, table, key, value, message):
    tables[table] = _edit(tables[table], key, 2 if tables[table].n > 2 else 0, value)
    with pytest.raises(InputError) as err:
        _build(tables)
    text = str(err.value)
    assert message in text
    assert text.startswith(tables[table].name)
    assert f"field '{key}'" in text
    assert f"row {tables[table].rows[2 if tables[table].n > 2 else 0]}" in text


def test_duplicate_measurement(tables):
    m = tables["measurements"]
    cols = {k: np.r_[v, v[:1]] for k, v in m.columns.items()}
    tables["measurements"] = Table(m.name, cols)
    with pytest.raises(InputError, match="measured twice"):
        _build(tables)


def test_point_in_one_photo_is_excluded_with_warning(tables):
    m = tables["measurements"]
    cols = {k: np.r_[v, v[:1]] for k, v in m.columns.items()}
    cols["point_id"] = np.r_[m.columns["point_id"], ["LONELY"]]
    tables["measurements"] = Table(m.name, cols)
    problem = _build(tables)
    assert "LONELY" in problem.excluded_points
    assert any("LONELY" in w and "fewer than 2 photos" in w for w in problem.warnings)
    assert "LONELY" not in set(problem.points.ids)


def test_photo_with_too_few_points(tables):
    m = tables["measurements"]
    photo = m.columns["photo_id"][0]
    keep = np.flatnonzero(m.columns["photo_id"] != photo)
    few = np.flatnonzero(m.columns["photo_id"] == photo)[:2]
    idx = np.sort(np.r_[keep, few])
    tables["measurements"] = Table(m.name, {k: v[idx] for k, v in m.columns.items()})
    with pytest.raises(InputError, match=f"fewer than 3 measured points.*{photo} \\(2\\)"):
        _build(tables)


def test_no_control_is_a_datum_defect(tables):
    c = tables["control"]
    tables["control"] = Table(c.name, {k: v[:0] for k, v in c.columns.items()})
    with pytest.raises(DatumDefectError, match="fixes only 0 of the 7"):
        adjust(_build(tables))


def test_two_full_control_points_leave_a_rotation(tables):
    c = tables["control"]
    full = np.flatnonzero(c.columns["kind"] == "full")[:2]
    tables["control"] = Table(c.name, {k: v[full] for k, v in c.columns.items()})
    with pytest.raises(DatumDefectError) as err:
        adjust(_build(tables))
    assert "rotation" in str(err.value) and "6 of the 7" in str(err.value)


def test_divergence_is_reported(tables):
    p = tables["photos"]
    cols = dict(p.columns)
    cols["omega"] = p.columns["omega"] + 25.0
    tables["photos"] = Table(p.name, cols)
    with pytest.raises(DivergenceError, match="did not converge in 2 iterations"):
        adjust(_build(tables), SolverOptions(max_iterations=2))


def test_pixel_units_need_the_camera_format(tables):
    c = tables["cameras"]
    tables["cameras"] = Table(c.name, {k: v for k, v in c.columns.items() if k != "pixel_size_mm"})
    with pytest.raises(InputError, match="pixel_size_mm"):
        _build(tables, units="px")


def test_cancel_is_honoured_between_iterations(tables):
    from engine.errors import CancelledError
    calls = []

    def cancelled():
        calls.append(1)
        return len(calls) > 2
    with pytest.raises(CancelledError):
        adjust(_build(tables), is_cancelled=cancelled)
    assert len(calls) == 3


def test_progress_is_reported(tables):
    seen = []
    adjust(_build(tables), progress=lambda f, m: seen.append((f, m)))
    assert seen[-1][0] == 1.0 and "Converged" in seen[-1][1]
    assert all(0 <= f <= 1 for f, _ in seen) and len(seen) >= 3
