"""Jamming, effective C/N0 and the receiver's tracking modes (docs/model.md §5.5, (M-28))."""

import math

import numpy as np
import pytest

from micronav.core import earth
from micronav.core.units import C_LIGHT, DEG
from micronav.gnss.constellation import default_broadcast
from micronav.gnss.rinex import calendar_to_gps
from micronav.simulation import jamming as jm
from micronav.simulation.gnss_receiver import GnssReceiverConfig, simulate_gnss_with_truth

GPS0 = calendar_to_gps(2010, 7, 1, 2, 10)


def test_effective_cn0_against_a_hand_computation():
    # 45 dB-Hz, J/S = 40 dB, wideband noise (Q = 2), C/A chip rate
    n0_term = 10.0 ** (-4.5)  # 3.16228e-5
    j_term = 1.0e4 / (2.0 * 1.023e6)  # 4.88759e-3
    expected = -10.0 * math.log10(n0_term + j_term)  # 23.0812 dB-Hz
    assert abs(expected - 23.0812) < 1e-3
    assert abs(jm.effective_cn0_dbhz(45.0, 40.0) - expected) < 1e-9
    # no jamming leaves C/N0; a strong noise jammer leaves ~63.1 - J/S (10 log10(2 * 1.023e6))
    assert jm.effective_cn0_dbhz(45.0, -np.inf) == pytest.approx(45.0, abs=1e-12)
    assert jm.effective_cn0_dbhz(60.0, 50.0) == pytest.approx(63.109 - 50.0, abs=1e-3)
    # a narrowband jammer (Q = 1) is 3 dB worse than wideband noise in the jammer-limited regime
    wide = jm.effective_cn0_dbhz(80.0, 50.0)
    assert jm.effective_cn0_dbhz(80.0, 50.0, q_factor=1.0) == pytest.approx(wide - 10 * math.log10(2), abs=0.01)


def test_free_space_path_loss():
    # 4 pi d f / c at 1 km and L1 = 6.60374e4 -> 96.396 dB
    l1 = 1575.42e6
    by_hand = 20 * math.log10(4 * math.pi * 1e3 * l1 / C_LIGHT)
    assert jm.free_space_path_loss_db(1000.0, l1) == pytest.approx(by_hand, abs=1e-9)
    assert jm.free_space_path_loss_db(1000.0, l1) == pytest.approx(96.396, abs=1e-3)
    assert jm.free_space_path_loss_db(10000.0, l1) - jm.free_space_path_loss_db(1000.0, l1) == pytest.approx(20.0)


def test_transmitter_js_by_hand():
    lat, lon = 50.0 * DEG, 30.0 * DEG
    rx = earth.geodetic_to_ecef(lat, lon, 5000.0)[None, :]
    jam_pos = earth.geodetic_to_ecef(lat, lon, 0.0)  # straight below: 5 km, elevation -90 deg
    pattern = jm.AntennaPattern()
    jammer = jm.JammerConfig(pos_e=tuple(jam_pos), eirp_dbw=20.0, antijam_gain_db=15.0)
    sat_gain = np.array([[3.0, -1.0]])
    js = jm.jammer_to_signal_db(jammer, np.zeros(1), rx, sat_gain, -157.0, pattern)
    fspl = 20 * math.log10(4 * math.pi * 5000.0 * 1575.42e6 / C_LIGHT)
    j_dbw = 20.0 - fspl + (-20.0)  # nadir gain of the default pattern
    np.testing.assert_allclose(js, [[j_dbw - (-157.0 + 3.0) - 15.0, j_dbw - (-157.0 - 1.0) - 15.0]], atol=1e-6)


def test_antenna_pattern_values():
    p = jm.AntennaPattern()
    np.testing.assert_allclose(p.gain_db([90 * DEG, 0.0, -90 * DEG]), [3.0, -5.0, -20.0], atol=1e-12)
    s = math.sin(15 * DEG)
    assert p.gain_db(15 * DEG) == pytest.approx(3.0 - 8.0 * (1 - s) ** 2)


def test_profile_js_and_antijam_gain():
    jammer = jm.JammerConfig(profile_t_s=(0.0, 10.0), profile_js_db=(10.0, 30.0), antijam_gain_db=5.0)
    t = np.array([0.0, 5.0, 20.0])
    js = jm.jammer_to_signal_db(jammer, t, np.zeros((3, 3)), np.full((3, 2), 2.0), -157.0, jm.AntennaPattern())
    np.testing.assert_allclose(js, [[3.0, 3.0], [13.0, 13.0], [23.0, 23.0]])


def test_jammer_config_validation():
    with pytest.raises(ValueError, match="exactly one of"):
        jm.JammerConfig()
    with pytest.raises(ValueError, match="exactly one of"):
        jm.JammerConfig(pos_e=(1.0, 2.0, 3.0), profile_t_s=(0.0,), profile_js_db=(1.0,))
    with pytest.raises(ValueError, match="profile_t_s and profile_js_db"):
        jm.JammerConfig(profile_t_s=(0.0, 1.0))
    with pytest.raises(ValueError, match="pll_threshold_dbhz"):
        jm.TrackingConfig(pll_threshold_dbhz=18.0)


def test_state_machine_thresholds_hysteresis_and_delays():
    cfg = jm.TrackingConfig()  # PLL 26, DLL 20, hysteresis 3, carrier 1 s, code 2 s
    dt = 0.1
    levels = [(50, 40.0), (50, 24.0), (50, 15.0), (50, 22.0), (100, 24.0), (100, 30.0)]
    cn0 = np.concatenate([np.full(n, c) for n, c in levels])
    # a dip below the re-lock level (29) resets the carrier timer
    cn0[305] = 28.0
    expected = np.concatenate(
        [
            np.zeros(50),  # 40 dB-Hz: full
            np.ones(50),  # 24 < 26: carrier lost at once
            np.full(50, 2),  # 15 < 20: code lost at once
            np.full(50, 2),  # 22 >= 20 but < 23 (hysteresis): stays lost
            np.full(20, 2),  # 24 >= 23 from k = 200: code back after 2 s ...
            np.ones(80),  # ... at k = 220; 24 < 29: no carrier
            np.ones(16),  # 30 >= 29 from k = 300, dip at 305, again from 306: carrier at 316
            np.zeros(84),
        ]
    )
    m = jm.track_channels(cn0[:, None], np.ones((400, 1), bool), np.zeros((400, 1), bool), dt, cfg)
    np.testing.assert_array_equal(m[:, 0], expected)
    # overstress loses the carrier whatever the C/N0
    ok = np.ones((400, 1), bool)
    ok[10:20] = False
    m2 = jm.track_channels(np.full((400, 1), 45.0), ok, np.zeros((400, 1), bool), dt, cfg)
    assert np.all(m2[10:30, 0] == 1) and m2[9, 0] == 0 and m2[30, 0] == 0  # re-lock 1 s after k = 20
    # a satellite entering a channel is acquired: 2 s of code search, then 1 s of carrier pull-in
    new = np.zeros((400, 1), bool)
    new[100] = True
    m3 = jm.track_channels(np.full((400, 1), 45.0), np.ones((400, 1), bool), new, dt, cfg)
    assert np.all(m3[100:120, 0] == 2) and np.all(m3[120:130, 0] == 1) and m3[130, 0] == 0


def test_epoch_mode_summary():
    ch = np.array([[0, 0, 0, 0, 1], [0, 0, 0, 1, 1], [1, 1, 2, 2, 0], [2, 2, 2, 1, 0]])
    occ = np.ones_like(ch, dtype=bool)
    np.testing.assert_array_equal(jm.epoch_mode(ch, occ), [0, 1, 2, 2])
    occ[1, 4] = False
    np.testing.assert_array_equal(jm.epoch_mode(ch, occ, min_channels=3), [0, 0, 1, 2])


@pytest.fixture(scope="module")
def ramp_run():
    """Static receiver, J/S ramped 0 -> 50 dB over 150 s, held, then back to 0."""
    t = np.arange(0.0, 400.0, 0.1)
    p0 = earth.geodetic_to_ecef(55.0 * DEG, 37.0 * DEG, 300.0)
    pos, vel = np.tile(p0, (t.size, 1)), np.zeros((t.size, 3))
    jammer = jm.JammerConfig(profile_t_s=(0.0, 30.0, 180.0, 220.0, 370.0), profile_js_db=(0.0, 0.0, 50.0, 50.0, 0.0))
    cfg = GnssReceiverConfig(slip_rate_hz=0.0)
    return simulate_gnss_with_truth(pos, vel, t, GPS0, default_broadcast(), cfg, np.random.default_rng(8), jammer), cfg


def test_ramp_goes_through_modes_and_back(ramp_run):
    sim, cfg = ramp_run
    o, tr = sim.obs, sim.truth
    tc = cfg.tracking
    # run-length sequence of the epoch mode
    seq = [int(o.mode[0])] + [int(m) for a, m in zip(o.mode[:-1], o.mode[1:]) if m != a]
    assert seq == [0, 1, 2, 1, 0]
    occ = o.prn >= 0
    cn0 = tr.cn0_dbhz
    mode = tr.channel_mode
    # the receiver reports C/N0 only while it tracks the code
    assert np.array_equal(np.isfinite(o.cn0_dbhz), occ & (mode <= 1))
    # what is delivered follows the per-channel mode
    assert np.array_equal(np.isfinite(o.carrier_phase_cyc), occ & (mode == 0))
    assert np.array_equal(np.isfinite(o.pseudorange_m), occ & (mode <= 1))
    assert np.array_equal(np.isfinite(o.pseudorange_rate_mps), occ & (mode <= 1))
    # thresholds: below the PLL threshold never a carrier, below the DLL threshold nothing
    assert not np.any(np.isfinite(o.carrier_phase_cyc[cn0 < tc.pll_threshold_dbhz]))
    assert not np.any(np.isfinite(o.pseudorange_m[cn0 < tc.dll_threshold_dbhz]))
    # the minimum C/N0 reached is jammer-limited: 63.1 - 50 dB minus the satellite's antenna gain
    assert np.nanmin(cn0) < tc.dll_threshold_dbhz
    # re-lock: the carrier comes back only after C/N0 >= 29 dB-Hz held for 1 s, with lock 0
    n_carr = round(tc.carrier_reacq_s / 0.1)
    back = 0
    for s in range(o.prn.shape[1]):
        fin = np.isfinite(o.carrier_phase_cyc[:, s])
        for k in np.flatnonzero(fin[1:] & ~fin[:-1]) + 1:
            assert o.lock_count[k, s] == 0
            assert np.all(cn0[k - n_carr : k + 1, s] >= tc.pll_threshold_dbhz + tc.hysteresis_db)
            assert cn0[k - n_carr - 1, s] < tc.pll_threshold_dbhz + tc.hysteresis_db
            back += 1
    assert back >= 5
    # the FLL rate of mode 1 is coarser than the PLL rate of mode 0
    s1 = o.sigma_prr_mps[mode == 1]
    s0 = o.sigma_prr_mps[(mode == 0) & occ]
    assert np.nanmin(s1) > 5.0 * np.nanmedian(s0)


def test_antijam_gain_restores_tracking():
    t = np.arange(0.0, 30.0, 0.1)
    p0 = earth.geodetic_to_ecef(55.0 * DEG, 37.0 * DEG, 300.0)
    pos, vel = np.tile(p0, (t.size, 1)), np.zeros((t.size, 3))
    cfg = GnssReceiverConfig(slip_rate_hz=0.0)
    strong = jm.JammerConfig(profile_t_s=(0.0,), profile_js_db=(50.0,))
    nulled = jm.JammerConfig(profile_t_s=(0.0,), profile_js_db=(50.0,), antijam_gain_db=30.0)
    weak = jm.JammerConfig(profile_t_s=(0.0,), profile_js_db=(20.0,))
    eph = default_broadcast()
    a = simulate_gnss_with_truth(pos, vel, t, GPS0, eph, cfg, np.random.default_rng(1), strong).obs
    b = simulate_gnss_with_truth(pos, vel, t, GPS0, eph, cfg, np.random.default_rng(1), nulled).obs
    c = simulate_gnss_with_truth(pos, vel, t, GPS0, eph, cfg, np.random.default_rng(1), weak).obs
    assert np.all(a.mode == 2) and np.all(b.mode == 0)
    np.testing.assert_allclose(b.cn0_dbhz, c.cn0_dbhz, atol=1e-9)
    assert np.all(np.isnan(a.cn0_dbhz))


def test_slip_hazard_climbs_near_the_pll_threshold():
    from micronav.simulation.gnss_errors import costas_mean_time_to_slip, pll_jitter_rad

    sig = np.sqrt(pll_jitter_rad(np.array([25.0, 27.0, 30.0, 45.0]), 15.0, 0.02) ** 2 + (2 * DEG) ** 2)
    t_slip = costas_mean_time_to_slip(sig, 15.0)
    assert np.all(np.diff(t_slip) > 0) and t_slip[0] < 3600.0 and t_slip[-1] > 1e30
    # in the simulator, with random slips off: forced slips near the threshold, none in clear sky
    t = np.arange(0.0, 120.0, 0.1)
    p0 = earth.geodetic_to_ecef(55.0 * DEG, 37.0 * DEG, 300.0)
    pos, vel = np.tile(p0, (t.size, 1)), np.zeros((t.size, 3))
    cfg = GnssReceiverConfig(slip_rate_hz=0.0, forced_slip_scale=1000.0)
    eph = default_broadcast()
    near = jm.JammerConfig(profile_t_s=(0.0,), profile_js_db=(35.5,))  # C/N0 ~ 26-28 dB-Hz
    tr_near = simulate_gnss_with_truth(pos, vel, t, GPS0, eph, cfg, np.random.default_rng(2), near).truth
    tr_clear = simulate_gnss_with_truth(pos, vel, t, GPS0, eph, cfg, np.random.default_rng(2)).truth
    assert tr_near.slip.sum() >= 3 and tr_clear.slip.sum() == 0
    assert np.nanmax(tr_near.cn0_clear_dbhz) > 45.0


def test_line_of_sight_jerk_overstresses_the_pll():
    """A 10 m, 0.5 Hz vertical oscillation (jerk 310 m/s^3): the third-order PLL's dynamic
    stress error exceeds the 45 deg (3 sigma) rule on high satellites -> carrier lost."""
    t = np.arange(0.0, 60.0, 0.1)
    p0 = earth.geodetic_to_ecef(55.0 * DEG, 37.0 * DEG, 3000.0)
    up = earth.C_n_e(55.0 * DEG, 37.0 * DEG)[1]
    w = 2 * math.pi * 0.5
    eph = default_broadcast()
    cfg = GnssReceiverConfig(slip_rate_hz=0.0)
    rest = np.tile(p0, (t.size, 1))
    still = simulate_gnss_with_truth(rest, np.zeros((t.size, 3)), t, GPS0, eph, cfg, np.random.default_rng(3))
    pos = p0 + 10.0 * np.sin(w * t)[:, None] * up
    vel = 10.0 * w * np.cos(w * t)[:, None] * up
    shaken = simulate_gnss_with_truth(pos, vel, t, GPS0, eph, cfg, np.random.default_rng(3))
    occ = still.obs.prn >= 0
    assert np.all(still.truth.channel_mode[occ] == 0)
    lost = (shaken.truth.channel_mode == 1) & occ
    assert lost.any()
    # the channels that lose the carrier see the larger line-of-sight jerk (high elevation)
    el_lost = np.nanmean(np.where(lost, shaken.obs.elevation, np.nan))
    assert el_lost > np.nanmean(shaken.obs.elevation)
