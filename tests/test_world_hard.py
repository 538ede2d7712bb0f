"""The hard world (issue 10, docs/world.md): each error source against its specification,
the switches' input checks, the kind world unchanged with them off, and the budget."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from micronav import budget, cli, scenario, world
from micronav.core.sensor_spec import imu_preset
from micronav.core.types import ImuSamples
from micronav.core.units import DEG
from micronav.simulation import gravity_field as grav
from micronav.simulation import imu as imu_sim
from micronav.simulation import radar as radar_sim
from micronav.simulation import sessions as sess_sim
from micronav.simulation import trajectory as traj_sim

#: a short flight: two sessions from the flight start, the scenario handover (no main filter)
SHORT = ["flight.duration_s=150", "sessions.start_s=0", "handover.source=scenario", "sessions.max_sessions=2"]


def _short(*more):
    return scenario.resolve_scenario("paper-1h", SHORT + list(more))


def _chi2_var_bounds(n, k=5.0):
    """Bounds on a sample variance over its true value for n independent normal samples:
    k standard deviations of the chi-square/n (sd sqrt(2/n)); k = 5 makes a false failure
    of a fixed seed practically impossible while a 20 % error in the model still fails."""
    return 1.0 - k * np.sqrt(2.0 / n), 1.0 + k * np.sqrt(2.0 / n)


# ------------------------------------------------------------------------------------------
# The switches
# ------------------------------------------------------------------------------------------


def test_unknown_switch_is_a_one_line_error():
    with pytest.raises(scenario.ScenarioError) as e:
        _short("world.wind_shear=true")
    msg = str(e.value)
    assert "\n" not in msg and "world.wind_shear" in msg and "unknown key" in msg


def test_out_of_range_value_is_a_one_line_error():
    with pytest.raises(scenario.ScenarioError) as e:
        _short("world.radar_latency_s=3.0")
    msg = str(e.value)
    assert "\n" not in msg and "world.radar_latency_s" in msg


def test_cli_unknown_switch_exit_2_one_line(capsys):
    assert cli.main(["show", "paper-1h", "--set", "world.wind=true"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "world.wind" in err


def test_every_switch_off_by_default_and_on_in_paper_1h_hard():
    kind = scenario.load("paper-1h").world
    hard = scenario.load("paper-1h-hard").world
    assert scenario.WORLD_SOURCES  # one switch per source
    #: switches built on a branch whose line the coordinator adds to the hard tomls at the merge
    #: (h/gust: ``gusts = true``); remove the name here when the toml has it
    pending = {"gusts"}
    for k in scenario.WORLD_SOURCES:
        assert getattr(kind, k) is False
        assert getattr(hard, k) is (k not in pending)


# ------------------------------------------------------------------------------------------
# The kind world unchanged
# ------------------------------------------------------------------------------------------

#: sha256 of (t, dvel, dtheta measured; dvel, dtheta ideal) of the SHORT flight, run 0, taken
#: with the code before the hard world existed (commit fc01549)
KIND_IMU_SHA256 = "e672ee85494c6b1adc0958120a353622e5157c381beb479b3e30ed139945542f"
#: the radar observations of its two sessions, same origin (t, los_b, v_los_mps)
KIND_RADAR = [
    (11.0, [-0.10862004818652359, -0.4944330897893268, 0.8624022291560575], -18.260075055691185),
    (22.0, [-0.10862004818659354, -0.4944330897892722, 0.86240222915608], -18.25992481121669),
]


def _imu_sha(flight):
    h = hashlib.sha256()
    for a in (flight.measured.t, flight.measured.dvel_b, flight.measured.dtheta_b, flight.ideal.dvel_b,
              flight.ideal.dtheta_b):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _radar_obs(scn, flight, run=0):
    out = []
    for s in flight.sessions:
        true_k = traj_sim.trajectory_at(flight.truth, slice(s.k0, s.k1 + 1))
        p, v = sess_sim.apc_trajectory(true_k, flight.antenna, np.array(scn.geometry.imu_lever_m))
        out.append(world.radar_observation(scn, run, flight.truth, flight.antenna, s, p[-1], v[-1], true_k.C_e_b[-1]))
    return out


@pytest.mark.parametrize("params", [[], ["world.imu_time_offset_s=0.01", "world.radar_boresight_sigma_deg=0.5",
                                         "world.gravity_anomaly_rms_mgal=100", "world.radar_noise_tau_s=5"]])
def test_kind_world_bit_for_bit_with_the_switches_off(params):
    """With every switch off (whatever the parameters) the truth side gives exactly what it
    gave before the hard world: the IMU increments and the radar observations."""
    scn = _short(*params)
    f = world.simulate_flight(scn, 0)
    assert _imu_sha(f) == KIND_IMU_SHA256
    assert f.unit == f.spec
    for obs, (t, los, v) in zip(_radar_obs(scn, f), KIND_RADAR, strict=True):
        assert float(obs.t) == t and obs.los_b.tolist() == los and obs.v_los_mps == v


# ------------------------------------------------------------------------------------------
# The IMU unit around its datasheet
# ------------------------------------------------------------------------------------------


def test_imu_unit_spread_is_the_stated_log_normal():
    spec = imu_preset("paper")
    n = 3000
    logs = []
    for i in range(n):
        u = imu_sim.draw_imu_unit(spec, np.random.default_rng([7, i]), noise_log_sigma=0.2,
                                  instability_log_sigma=0.3, tau_log_sigma=0.5)
        logs.append([np.log(u.accel.vrw_mps_rts / spec.accel.vrw_mps_rts), np.log(u.accel.bias_instability_mps2 / spec.accel.bias_instability_mps2),
                     np.log(u.accel.bias_tau_s / spec.accel.bias_tau_s), np.log(u.gyro.arw_rad_rts / spec.gyro.arw_rad_rts),
                     np.log(u.gyro.bias_instability_radps / spec.gyro.bias_instability_radps),
                     np.log(u.gyro.bias_tau_s / spec.gyro.bias_tau_s)])
        assert u.accel.bias_mps2 == spec.accel.bias_mps2 and u.gyro.scale_factor == spec.gyro.scale_factor
    logs = np.array(logs)
    s = np.array([0.2, 0.3, 0.5] * 2)
    lo, hi = _chi2_var_bounds(n)
    ratio = logs.var(axis=0) / s**2
    assert np.all((lo < ratio) & (ratio < hi)), ratio
    assert np.all(np.abs(logs.mean(axis=0)) < 5 * s / np.sqrt(n))  # median = the datasheet


def test_world_measures_with_the_drawn_unit_and_hands_the_datasheet_on():
    """Flight.spec (the filters' input) stays the datasheet; the unit's white noise is the one
    in the measured increments (sample variance against unit.vrw^2 dt, chi-square bound)."""
    scn = _short("world.imu_unit=true", "imu.preset=ideal", "imu.overrides.accel.vrw_mps_sqrth=0.05",
                 "world.imu_unit_noise_log_sigma=0.5")
    f = world.simulate_flight(scn, 0)
    assert f.spec == scenario.build_imu_spec(scn.imu)
    assert f.unit.accel.vrw_mps_rts != f.spec.accel.vrw_mps_rts
    err = (f.measured.dvel_b - f.ideal.dvel_b).ravel()
    ratio = err.var() / (f.unit.accel.vrw_mps_rts**2 / scn.imu.rate_hz)
    lo, hi = _chi2_var_bounds(err.size)
    assert lo < ratio < hi
    assert abs(np.log(f.unit.accel.vrw_mps_rts / f.spec.accel.vrw_mps_rts)) > 5 * np.sqrt(2.0 / err.size)  # told apart


# ------------------------------------------------------------------------------------------
# Quantisation and timing
# ------------------------------------------------------------------------------------------


def test_quantisation_counts_and_carried_remainder():
    r = np.random.default_rng(3)
    lsb = 1.5e-6
    x = r.normal(2e-3, 1e-4, (200000, 3))
    q = imu_sim.quantise_increments(x, lsb)
    counts = q / lsb
    assert np.allclose(counts, np.round(counts), atol=1e-6, rtol=0)  # whole counts
    # the running sum stays within half an LSB; 1e-10 for the rounding of two float running
    # sums of 2e5 terms reaching 400 (sqrt(N) eps 400 = 4e-11)
    assert np.max(np.abs(np.cumsum(q, axis=0) - np.cumsum(x, axis=0))) <= 0.5 * lsb + 1e-10
    # each increment's error: the difference of two independent U(-lsb/2, lsb/2) remainders
    e = (q - x).ravel()
    assert abs(e.var() / (lsb**2 / 6.0) - 1.0) < 0.02  # MA(1) samples: sd of the ratio ~0.004


def test_shift_increments_closed_form():
    n, dt = 50, 0.005
    t = np.arange(n + 1) * dt
    rate = np.arange(n, dtype=float)[:, None] * np.ones(3)  # inc_k = k dt: a linear ramp of the rate
    s = ImuSamples(t, rate * dt, 2.0 * rate * dt)
    shifted = imu_sim.shift_increments(s, 0.3 * dt)
    # the integral of a piecewise-constant ramp over [t_k + 0.3 dt, t_k+1 + 0.3 dt]: (k + 0.3) dt
    np.testing.assert_allclose(shifted.dtheta_b[:-1, 0], (np.arange(n - 1) + 0.3) * dt, rtol=0, atol=1e-15)
    back = imu_sim.shift_increments(s, -1.0 * dt)  # one whole interval late: the previous increment
    np.testing.assert_array_equal(back.dvel_b[1:], s.dvel_b[:-1])


def test_time_offset_in_the_world_is_the_shift_of_the_true_increments():
    """With an error-free unit the measured increments are the true ones taken at tag -
    offset - jitter, the jitter N(0, sigma) from its own stream (a round trip)."""
    scn = _short("imu.preset=ideal", "world.imu_time_offset=true", "world.imu_time_offset_s=2e-3",
                 "world.imu_time_jitter_s=1e-5")
    f = world.simulate_flight(scn, 0)
    jit = world.rng(scn.seed, 0, world.Stream.IMU_TIMING).normal(0.0, 1e-5, len(f.ideal.t) - 1)
    want = imu_sim.shift_increments(f.ideal, -(2e-3 + jit))
    np.testing.assert_array_equal(f.measured.dvel_b, want.dvel_b)
    np.testing.assert_array_equal(f.measured.dtheta_b, want.dtheta_b)
    assert np.any(f.measured.dtheta_b != f.ideal.dtheta_b)  # the turn into the first leg shows it


# ------------------------------------------------------------------------------------------
# Gravity
# ------------------------------------------------------------------------------------------


def test_gravity_field_rms_and_correlation():
    """A 4000-correlation-length track: RMS of each component against its stated value (the
    relative sd of a variance estimate of this process is sqrt(5 D / L) = 3.5 %, bound 4 sd),
    and the correlation at lag D against (1 + 1) e^-1 = 0.736 (within 0.05)."""
    D = 20e3
    dist = np.arange(0.0, 4000 * D, D / 20)
    an, de = 30e-5, 6.0 * DEG / 3600.0
    dg = grav.gravity_disturbance_n(dist, an, de, D, np.random.default_rng(11))
    rel = 4 * np.sqrt(5 * D / dist[-1])
    assert abs(np.mean(dg[:, 1] ** 2) / an**2 - 1) < rel
    for j in (0, 2):
        assert abs(np.mean(dg[:, j] ** 2) / (9.80665 * de) ** 2 - 1) < rel
    x = dg[:, 1]
    rho = np.mean(x[:-20] * x[20:]) / np.mean(x * x)
    assert abs(rho - 2.0 / np.e) < 0.05


def test_gravity_enters_the_true_specific_force():
    """The world's ideal increments with the field minus the kind ones, rotated to n, are
    -dg_n dt at every sample (round trip; 1e-12 m/s: float rounding of 0.05 m/s increments)."""
    kind = world.simulate_flight(_short(), 0)
    scn = _short("world.gravity_field=true")
    hard = world.simulate_flight(scn, 0)
    dg = world.gravity_disturbance_n(scn, hard.truth, 0)
    dt = np.diff(hard.ideal.t)[:, None]
    diff_n = np.einsum("kij,kj->ki", hard.truth.C_n_b[:-1], hard.ideal.dvel_b - kind.ideal.dvel_b)
    np.testing.assert_allclose(diff_n, -dg[:-1] * dt, rtol=0, atol=1e-12)
    assert np.max(np.abs(dg[:, 1])) > 1e-6  # not zero: tens of mGal
    np.testing.assert_array_equal(hard.ideal.dtheta_b, kind.ideal.dtheta_b)


# ------------------------------------------------------------------------------------------
# Radar
# ------------------------------------------------------------------------------------------


def test_boresight_0p003_deg_at_200_mps_is_10_mm_per_s():
    """Side-looking LOS perpendicular to a 200 m/s velocity, a yaw boresight error of 0.003
    deg: the filter's prediction from the reported LOS is off by v sin(delta) = 10.47 mm/s."""
    v = np.array([200.0, 0.0, 0.0])
    scene = np.array([0.0, 0.0, 12000.0])  # starboard (body = ECEF axes here)
    delta = 0.003 * DEG
    obs = radar_sim.hard_radar_los_observation(11.0, 0.0, np.zeros(3), np.eye(3), scene, [0.0, delta, 0.0], 0.0, 0.0,
                                               0.001)
    err = abs(float(v @ obs.los_b) - obs.v_los_mps)
    assert err == pytest.approx(200.0 * np.sin(delta), abs=1e-9)
    assert err == pytest.approx(0.01047, abs=1e-5)  # the "10 mm/s"


def test_boresight_constant_plus_drift_statistics():
    """Over many runs the boresight at a time is N(0, sigma_c^2 + sigma_d^2) per axis; within
    one run the drift's correlation over tau is e^-1 (a long path)."""
    scn = _short("world.radar_boresight=true", "world.radar_boresight_sigma_deg=0.003",
                 "world.radar_boresight_drift_sigma_deg=0.002")
    b = np.array([world.radar_boresight_rad(scn, run, 500.0) for run in range(1500)])
    lo, hi = _chi2_var_bounds(b.size)
    ratio = b.var(axis=0).mean() / ((0.003**2 + 0.002**2) * DEG**2)
    assert lo < ratio < hi
    x = radar_sim.gm1_path(200000, 1.0, 20.0, 1.0, np.random.default_rng(5))[:, 0]
    assert abs(x.var() - 1.0) < 0.1  # relative sd of the variance of 200000/10 independent values: 1.4 %
    assert abs(np.mean(x[:-20] * x[20:]) / x.var() - np.exp(-1.0)) < 0.04


def test_subaperture_mean_closed_form():
    """A straight pass at 200 m/s by a scene 12 km abeam: the mean LOS velocity over [a, b]
    is -(r(b) - r(a)) / (b - a), r(t) = sqrt(R^2 + v^2 t^2) (range rate integrates to range);
    the 200 Hz linear interpolation errs by less than 1e-6 m/s here."""
    v, R = 200.0, 12000.0
    t = np.arange(-2.0, 2.0 + 1e-9, 0.005)
    pos = np.stack([v * t, 0 * t, 0 * t], axis=1)
    vel = np.tile([v, 0.0, 0.0], (len(t), 1))
    scene = np.array([0.0, 0.0, R])
    a, b = 0.1, 0.6
    r = lambda x: np.hypot(R, v * x)  # noqa: E731
    assert radar_sim.los_velocity_mean(t, pos, vel, scene, a, b) == pytest.approx(-(r(b) - r(a)) / (b - a), abs=1e-6)
    # a latency: the instantaneous value at T - dt, -v^2 t / r(t)
    assert radar_sim.los_velocity_mean(t, pos, vel, scene, 0.4, 0.4) == pytest.approx(-v * v * 0.4 / r(0.4), abs=1e-6)


def test_doppler_bias_per_session_round_trip():
    """With the bias alone the observation is the kind one plus a per-session N(0, sigma)
    draw of its own stream (the white noise stream untouched)."""
    kind = _short()
    scn = _short("world.radar_doppler_bias=true", "world.radar_doppler_bias_sigma_mps=0.004")
    f = world.simulate_flight(scn, 0)
    for s, ok, oh in zip(f.sessions, _radar_obs(kind, f), _radar_obs(scn, f), strict=True):
        bias = world.rng(scn.seed, 0, world.Stream.RADAR_DOPPLER, s.index).normal(0.0, 0.004)
        assert oh.v_los_mps - ok.v_los_mps == pytest.approx(bias, abs=1e-12)
        np.testing.assert_allclose(oh.los_b, ok.los_b, rtol=0, atol=1e-15)
        assert oh.sigma_mps == ok.sigma_mps == 0.001  # the filter keeps the datasheet's sigma
    draws = np.array([world.rng(1, 0, world.Stream.RADAR_DOPPLER, i).normal(0.0, 0.004) for i in range(3000)])
    lo, hi = _chi2_var_bounds(draws.size)
    assert lo < draws.var() / 0.004**2 < hi


def test_coloured_radar_noise_sigma_and_correlation():
    """The coloured noise at session ends: sigma = radar.sigma_mps over runs; over a flight its
    lag-tau correlation is e^-1 (from the nearest-grid-point values)."""
    scn = _short("world.radar_coloured_noise=true", "world.radar_noise_tau_s=30")
    x = np.array([world.radar_noise_mps(scn, run, 300.0) for run in range(2000)])
    lo, hi = _chi2_var_bounds(x.size)
    assert lo < x.var() / 0.001**2 < hi
    path = radar_sim.gm1_path(100000, 0.001, 30.0, 1.5, np.random.default_rng(2))[:, 0]
    assert abs(np.mean(path[:-20] * path[20:]) / path.var() - np.exp(-1.0)) < 0.05


def test_hard_radar_runs_in_a_session():
    scn = _short(*[f"world.{k}=true" for k in world.RADAR_SOURCES])
    f = world.simulate_flight(scn, 0)
    obs = _radar_obs(scn, f)
    kind = _radar_obs(_short(), f)
    for o, k in zip(obs, kind, strict=True):
        assert o.t == k.t and 1e-5 < abs(o.v_los_mps - k.v_los_mps) < 0.05  # mm/s-level, not metres


# ------------------------------------------------------------------------------------------
# The budget
# ------------------------------------------------------------------------------------------


def test_budget_rows_and_all_equals_the_plain_run(tmp_path, capsys):
    from micronav import pipeline

    sets = SHORT + ["world.radar_doppler_bias=true", "world.gravity_field=true"]
    assert cli.main(["budget", "paper-1h", "--out", str(tmp_path), "--quiet"] + sum([["--set", s] for s in sets], [])) == 0
    b = json.loads((tmp_path / "budget.json").read_text())
    assert [r["source"] for r in b["rows"]] == ["all", "gravity_field", "radar_doppler_bias", "kind"]
    for r in b["rows"]:
        assert set(budget.BUDGET_KEYS) <= set(r)
    plain = {r["name"]: r["value"] for r in pipeline.execute(scenario.load("paper-1h", sets), 0).requirements}
    for k in budget.BUDGET_KEYS:
        assert b["rows"][0][k] == plain[k]
    kind = {r["name"]: r["value"] for r in pipeline.execute(_short(), 0).requirements}
    assert b["rows"][-1]["apc_position"] == kind["apc_position"]
    assert (tmp_path / "budget.png").stat().st_size > 10000
    assert "radar_doppler_bias" in capsys.readouterr().out


def test_budget_without_sources_is_a_one_line_error(tmp_path, capsys):
    assert cli.main(["budget", "paper-1h", "--out", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no [world] error source" in err
