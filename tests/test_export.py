"""A simulated flight exported as an installation's files (micronav.recording, micronav.io.export;
docs/io.md "A flight exported"): every file reads back, through micronav's readers, to what the
run's sensors measured; micronav run --rinex and --export; bad input."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from micronav import recording, scenario, world
from micronav.cli import main
from micronav.gnss.rinex import read_nav, read_obs_mixed
from micronav.io.imu_log import read_imu_log
from micronav.io.sessions_file import read_sessions

SETS = ["flight.duration_s=200", "sessions.max_sessions=3", "gnss.dual_frequency=true"]


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    scn = scenario.load("paper-1h-hard", SETS)
    out = recording.export_scenario(scn, tmp_path_factory.mktemp("exp") / "flight")
    flight = world.simulate_flight(scn, 0)
    sensors = world.simulate_main_sensors(scn, flight.truth, 0, gnss_truth=True)
    return scn, out, flight, sensors


def test_files_present(exported):
    scn, out, _, _ = exported
    assert sorted(p.name for p in out.iterdir()) == ["config.toml", "gnss_nav.rnx", "gnss_obs.rnx", "imu.csv",
                                                     "sessions.csv"]


def test_imu_log_reads_back_to_the_measured_increments(exported):
    scn, out, flight, _ = exported
    log = read_imu_log(out / "imu.csv", "csv")
    m = flight.measured
    np.testing.assert_array_equal(log.imu.dtheta_b, m.dtheta_b)
    np.testing.assert_array_equal(log.imu.dvel_b, m.dvel_b)
    # GPS seconds of week: the flight time plus the start, to the resolution of a float at 3.5e5 s
    np.testing.assert_allclose(log.imu.t[1:], scn.gnss.gps_sow_s + m.t[1:], rtol=0, atol=1e-10)
    assert log.events == []


def test_rinex_reads_back_to_the_receiver_output(exported):
    scn, out, _, sensors = exported
    obs = sensors.gnss
    mo = read_obs_mixed(out / "gnss_obs.rnx")
    assert len(mo) == len(obs.t) and mo.obs_types["G"][:4] == ("C1C", "L1C", "D1C", "S1C")
    assert "L2L" in mo.obs_types["G"]
    # the epochs at receiver time: GPS time plus the receiver's clock offset (a receiver's tags)
    dt_r = sensors.gnss_truth.rcv_clock_bias_s
    np.testing.assert_allclose(mo.sow, scn.gnss.gps_sow_s + obs.t + dt_r, rtol=0, atol=1e-7)
    assert np.ptp(dt_r) > 1e-7  # the clock moves over the flight: the tags are not GPS time
    prn = np.array([int(s[1:]) for s in mo.sv])
    for k in (0, len(obs.t) // 2, len(obs.t) - 1):
        for ch in range(obs.prn.shape[1]):
            p = obs.prn[k, ch]
            if p < 0:
                continue
            j = int(np.flatnonzero(prn == p)[0])
            assert abs(mo.obs["C1C"][k, j] - obs.pseudorange_m[k, ch]) <= 5e-4
            if np.isfinite(obs.carrier_phase_cyc[k, ch]):
                assert abs(mo.obs["L1C"][k, j] - obs.carrier_phase_cyc[k, ch]) <= 5e-4
            assert abs(mo.obs["S1C"][k, j] - obs.cn0_dbhz[k, ch]) <= 5e-4
    # a lock-count reset is a loss-of-lock flag, and nothing else is
    lock = obs.lock_count
    resets = sum(int(np.sum((lock[k] == 0) & (obs.prn[k] > 0) & np.isfinite(obs.carrier_phase_cyc[k])))
                 for k in range(1, len(obs.t)))
    assert int(np.sum(mo.lli["L1C"] & 1)) == resets
    nav = read_nav(out / "gnss_nav.rnx")
    assert len(nav.ephemeris) == 421 and np.all(np.isfinite(nav.iono_alpha))


def test_sessions_file_holds_the_radar_looks_of_the_run(exported):
    scn, out, flight, _ = exported
    s = read_sessions(out / "sessions.csv")
    assert len(s) == 3 and s.gps_week == 1590
    sow0 = scn.gnss.gps_sow_s
    for i, sess in enumerate(flight.sessions):
        assert s.session[i] == sess.index
        assert s.t_start_gps_s[i] == sow0 + sess.t0 and s.t_end_gps_s[i] == sow0 + sess.T
    # the hard world's radar (boresight, Doppler bias, coloured noise, sub-aperture) as the run forms it
    from micronav.simulation import sessions as sess_sim
    from micronav.simulation import trajectory as traj_sim

    sess = flight.sessions[1]
    tk = traj_sim.trajectory_at(flight.truth, slice(sess.k0, sess.k1 + 1))
    # the true APC: flexed with world.flexure (Flight.true_antenna), as the run forms it
    pos, vel = sess_sim.apc_trajectory(tk, flight.true_antenna, np.array(scn.geometry.imu_lever_m))
    want = world.radar_observation(scn, 0, flight.truth, flight.true_antenna, sess, pos[-1], vel[-1], tk.C_e_b[-1])
    got = s.radar_observation(1)
    assert got.v_los_mps == want.v_los_mps and got.sigma_mps == want.sigma_mps
    assert got.t == pytest.approx(sow0 + want.t, abs=1e-9)
    np.testing.assert_allclose(got.los_b, want.los_b, rtol=0, atol=1e-15)


def test_config_is_the_installation_knowledge(exported):
    scn, out, _, _ = exported
    cfg = tomllib.loads((out / "config.toml").read_text())
    assert cfg["imu"] == {"preset": scn.imu.preset, "overrides": {}}
    imu = np.array(scn.geometry.imu_lever_m)
    np.testing.assert_array_equal(cfg["installation"]["lever_apc_m"], np.array(scn.geometry.apc_lever_m) - imu)
    np.testing.assert_array_equal(cfg["installation"]["lever_gnss_m"], np.array(scn.gnss.antenna_lever_m) - imu)
    assert cfg["radar"]["sigma_mps"] == scn.radar.sigma_mps
    assert set(cfg) == {"imu", "installation", "gnss", "radar", "session", "initial_state"}  # nothing of the truth
    C = np.array(cfg["initial_state"]["C_e_b"])
    np.testing.assert_allclose(C @ C.T, np.eye(3), atol=1e-12)
    pos0, _, C0, _ = world.initial_state(scn, world.simulate_flight(scn, 0).truth, 0)
    np.testing.assert_array_equal(cfg["initial_state"]["position_ecef_m"], pos0)
    np.testing.assert_array_equal(C, C0)
    # micronav process's reader takes it as it is
    from micronav.processing.config import load_config

    pc = load_config(out / "config.toml")
    assert pc.initial_state is not None and pc.initial_state.t_gps_s == scn.gnss.gps_sow_s
    assert pc.session.node_step == scn.correction.node_step


def test_cli_run_rinex_and_export(tmp_path, capsys):
    out, exp = tmp_path / "run", tmp_path / "exp"
    args = ["run", "ideal", "--out", str(out), "--quiet", "--rinex", "--export", str(exp),
            "--set", "flight.duration_s=150", "--set", "sessions.max_sessions=1"]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "RINEX written to" in text and "flight exported to" in text
    assert (out / "gnss_obs.rnx").is_file() and (out / "gnss_nav.rnx").is_file() and (out / "summary.json").is_file()
    assert (exp / "imu.csv").is_file()
    assert read_obs_mixed(out / "gnss_obs.rnx").obs_types["G"] == ("C1C", "L1C", "D1C", "S1C")
    # the export directory exists now: refused before anything runs, one line, exit 2
    assert main(args[:2] + ["--export", str(exp), "--out", str(tmp_path / "run2")]) == 2
    err = capsys.readouterr().err
    assert "export directory" in err and err.count("\n") == 1 and not (tmp_path / "run2").exists()
    # a receiver without a navigation message: refused before the run
    assert main(["run", "ideal", "--out", str(tmp_path / "run3"), "--rinex", "--set", "gnss.constellation=nominal"]) == 2
    assert "no broadcast navigation message" in capsys.readouterr().err and not (tmp_path / "run3").exists()
