"""End to end: a small scenario run writes the documented outputs; the radar measurement
model's H against finite differences; the correction reduces the line-of-sight error."""

import json

import numpy as np
import pytest
import xarray as xr

from micronav import pipeline, scenario
from micronav.core.rotations import rotvec_to_dcm
from micronav.core.types import RadarLosObservation
from micronav.estimation.layout import MICRONAV15 as L
from micronav.estimation.measurements.radar_los import RadarLosContext, RadarLosVelocity

SMALL = ["flight.duration_s=80", "flight.leg_s=60", "sessions.max_sessions=4"]


@pytest.fixture(scope="module")
def fig6_small(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "fig6"
    scn = scenario.load("paper-fig6", SMALL)
    return out, pipeline.run_scenario(scn, out, progress=False)


def test_outputs_are_written_as_documented(fig6_small):
    out, result = fig6_small
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"] == "paper-fig6" and summary["n_sessions"] == 4
    names = [r["name"] for r in summary["requirements"]]
    assert names == ["apc_position", "apc_position_los", "velocity", "acceleration", "attitude", "velocity_sar",
                     "acceleration_sar"]
    for r in summary["requirements"]:
        assert set(r) >= {"name", "limit", "value", "unit", "met"} and r["met"] == (r["value"] <= r["limit"])
    for png in ["apc_position.png", "apc_velocity.png", "sessions.png"]:
        assert (out / png).stat().st_size > 10_000
    ds = xr.open_dataset(out / "sessions.nc")
    assert ds.apc_pos_ksk.dims == ("session", "time", "axis") and ds.sizes["time"] == 2201
    assert ds.apc_pos_err_ksk.attrs["units"] == "m"
    assert not (out.parent / "fig6.partial").exists()


def test_existing_output_is_not_overwritten(fig6_small):
    out, _ = fig6_small
    before = (out / "summary.json").read_bytes()
    with pytest.raises(FileExistsError, match="exists"):
        pipeline.run_scenario(scenario.load("ideal", SMALL), out, progress=False)
    assert (out / "summary.json").read_bytes() == before


def test_same_seed_same_result():
    scn = scenario.load("paper-fig6", SMALL[:2] + ["sessions.max_sessions=2"])
    a = pipeline.execute(scn, run=3)
    b = pipeline.execute(scn, run=3)
    c = pipeline.execute(scn, run=4)
    assert np.array_equal(a.records[1].errors.apc_pos_ksk, b.records[1].errors.apc_pos_ksk)
    assert not np.array_equal(a.records[1].errors.apc_pos_ksk, c.records[1].errors.apc_pos_ksk)


def test_radar_correction_pins_the_los_velocity_when_attitude_is_known():
    """With no attitude error the one scalar at T fixes the LOS velocity to ~ its sigma."""
    scn = scenario.load("paper-fig6", SMALL + ["handover.attitude_sigma_deg=0.0"])
    res = pipeline.execute(scn)
    off = scenario.load("paper-fig6", SMALL + ["handover.attitude_sigma_deg=0.0", "radar.enabled=false"])
    raw = pipeline.execute(off)
    for r, r0 in zip(res.records, raw.records):
        u = r.session.scene_e - r.true_pos_apc_e[-1]
        u_k = r.solution.frame.C_f_e @ (u / np.linalg.norm(u))
        assert abs(r.errors.vel_ksk[-1] @ u_k) < 5e-3
    los_corr = np.sqrt(np.mean([r.errors.apc_pos_los[-1] ** 2 for r in res.records]))
    los_raw = np.sqrt(np.mean([r.errors.apc_pos_los[-1] ** 2 for r in raw.records]))
    assert los_corr < 0.2 * los_raw


def test_radar_measurement_jacobian_against_finite_differences():
    rng = np.random.default_rng(9)
    C = rotvec_to_dcm(rng.normal(size=3) * 0.5)
    vel = np.array([150.0, 3.0, -120.0])
    u_b = rng.normal(size=3)
    u_b /= np.linalg.norm(u_b)
    w = np.array([0.01, -0.02, 0.005])
    lever, lever_rate = np.array([2.0, -0.8, 0.4]), np.array([0.0, 0.0, 0.03])
    model = RadarLosVelocity(RadarLosObservation(0.0, u_b, 0.0, 1e-3))
    ctx = RadarLosContext(vel, C, w, lever, lever_rate)
    H = model.linearize(ctx).H
    h0 = model.predict(ctx)
    eps = 1e-6
    for i in range(3):  # velocity slots
        d = np.zeros(3)
        d[i] = eps
        num = (model.predict(RadarLosContext(vel + d, C, w, lever, lever_rate)) - h0) / eps
        assert num == pytest.approx(H[L.vel][i], abs=1e-6)
    for i in range(3):  # attitude slots: C_hat = (I - [phi x]) C
        d = np.zeros(3)
        d[i] = eps
        num = (model.predict(RadarLosContext(vel, rotvec_to_dcm(-d) @ C, w, lever, lever_rate)) - h0) / eps
        assert num == pytest.approx(H[L.att][i], rel=2e-3, abs=1e-3)
