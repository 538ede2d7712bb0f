"""What a run keeps (issue 5, peak memory): by default a light record per session and no
truth, with the same values as the full result; ``keep_solutions=True`` keeps the full
session solutions, the GNSS observations and the truth; ``extract`` sees the full record.
No timing and no RSS here: the sizes asserted are those of the arrays kept."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import xarray as xr

from micronav import main_run, pipeline, scenario
from micronav.campaign import engine
from micronav.estimation.micronav import SessionSolution

#: the main filter over 150 s of flight, 2 sessions from t = 120 s
MAIN = ["flight.duration_s=150", "sessions.max_sessions=2"]
#: handover drawn per the scenario (no main filter), 3 sessions
FIG6 = ["flight.duration_s=80", "flight.leg_s=60", "sessions.max_sessions=3"]


def _nbytes(obj, seen=None) -> int:
    """Bytes of the distinct numpy buffers reachable from ``obj`` (dataclasses, lists)."""
    seen = set() if seen is None else seen
    if isinstance(obj, np.ndarray):
        base = obj
        while isinstance(base.base, np.ndarray):
            base = base.base
        if id(base) in seen:
            return 0
        seen.add(id(base))
        return base.nbytes
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return sum(_nbytes(getattr(obj, f.name), seen) for f in dataclasses.fields(obj))
    if isinstance(obj, (list, tuple)):
        return sum(_nbytes(x, seen) for x in obj)
    return 0


def _assert_same(a, b, path="") -> None:
    """Equal bit for bit: arrays (NaN equal), dataclasses field by field, the rest with ==."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        assert a.dtype == b.dtype and a.shape == b.shape, path
        assert np.array_equal(a.view(np.uint8), b.view(np.uint8)), path
    elif dataclasses.is_dataclass(a):
        assert type(a) is type(b), path
        for f in dataclasses.fields(a):
            _assert_same(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    else:
        assert a == b, path


@pytest.fixture(scope="module")
def fig6():
    scn = scenario.load("paper-fig6", FIG6)
    return scn, pipeline.execute(scn, 1), pipeline.execute(scn, 1, keep_solutions=True)


@pytest.fixture(scope="module")
def main_filter_runs():
    scn = scenario.load("paper-1h", MAIN)
    return scn, pipeline.execute(scn), pipeline.execute(scn, keep_solutions=True)


def test_light_records_keep_no_solution_and_the_same_values(fig6):
    _, light, full = fig6
    assert light.truth is None and full.truth is not None
    assert len(light.records) == len(full.records) == 3
    for r, f in zip(light.records, full.records):
        assert isinstance(r.solution, pipeline.SessionOutput) and isinstance(f.solution, SessionSolution)
        assert not hasattr(r.solution, "nav") and not hasattr(r.solution, "propagation")
        _assert_same(r.errors, f.errors)
        _assert_same(r.solution, pipeline.SessionOutput.of(f.solution))
        _assert_same(r.true_pos_apc_e, f.true_pos_apc_e)
        _assert_same(r.session, f.session)
        # the light record is a small part of the full one (0.35 of 1.5 MiB for 11 s)
        assert _nbytes(r) < 0.3 * _nbytes(f), (_nbytes(r), _nbytes(f))
    assert light.requirements == full.requirements and light.table == full.table


def test_outputs_do_not_depend_on_what_is_kept(fig6):
    _, light, full = fig6
    from micronav.io.results import sessions_dataset

    assert sessions_dataset(light).identical(sessions_dataset(full))


def test_extract_sees_the_full_record(fig6):
    scn, _, full = fig6
    res = pipeline.execute(scn, 1, extract=lambda rec: rec.solution.nav.pos_f[-1].copy())
    assert isinstance(res.records[0].solution, pipeline.SessionOutput)
    for r, f in zip(res.records, full.records):
        np.testing.assert_array_equal(r.extra, f.solution.nav.pos_f[-1])


def test_campaign_dataset_from_the_extract_equals_the_one_from_full_solutions(fig6):
    scn, light, full = fig6
    via_extract = pipeline.execute(scn, 1, extract=engine.session_store(scn))
    a = engine.run_dataset(via_extract, 1)
    b = engine.run_dataset(full, 1)
    assert a.identical(b)
    with pytest.raises(ValueError, match="keep_solutions=True"):
        engine.run_dataset(light, 1)


def test_run_one_session_forms_its_configuration_when_not_given(fig6):
    scn, _, full = fig6
    plan, truth, ideal, measured, spec, antenna, sessions = pipeline.simulate_flight(scn, 1)
    s = sessions[1]
    alone = pipeline.run_one_session(scn, truth, ideal, measured, spec, antenna, s, 1)
    given = pipeline.run_one_session(scn, truth, ideal, measured, spec, antenna, s, 1,
                                     config=pipeline.session_config(scn, spec))
    _assert_same(alone.errors, given.errors)
    _assert_same(alone.errors, full.records[1].errors)


def test_main_run_without_its_observations_and_truth_gives_the_same_summary(main_filter_runs, tmp_path):
    scn, light, full = main_filter_runs
    assert light.main.gnss is None and full.main.gnss is not None and light.truth is None
    np.testing.assert_array_equal(light.main.gnss_mode, full.main.gnss.mode)
    # the truth samples kept by the main run give what the whole truth gives
    assert main_run.summary(light.main) == main_run.summary(full.main, full.truth)
    assert main_run.handover_accuracy(full.main) == main_run.handover_accuracy(full.main, full.truth)
    for r, f in zip(light.records, full.records):
        _assert_same(r.errors, f.errors)
    pipeline.write_outputs(light, tmp_path / "light", force=False)
    pipeline.write_outputs(full, tmp_path / "full", force=False)
    assert json.loads((tmp_path / "light" / "summary.json").read_text()) == \
        json.loads((tmp_path / "full" / "summary.json").read_text())
    with xr.open_dataset(tmp_path / "light" / "sessions.nc") as a, xr.open_dataset(tmp_path / "full" / "sessions.nc") as b:
        assert a.identical(b)


def test_attitude_at_some_samples_equals_the_whole_attitude(main_filter_runs):
    _, _, full = main_filter_runs
    truth = full.truth
    k = np.array([0, 7, 7, 1000, len(truth.t) - 1])
    np.testing.assert_array_equal(main_run._attitude_at(truth, k), truth.C_e_b[k])
    np.testing.assert_array_equal(main_run._attitude_at(truth, 3), truth.C_e_b[3])
