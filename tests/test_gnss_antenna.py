"""The GNSS antenna on the aircraft (issue 10; simulation/gnss_antenna.py, docs/model.md
(M-67)-(M-71)): closed forms of each piece, the receiver's hooks, the kind receiver unchanged
with the switches off, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from micronav import scenario, world
from micronav.core.units import DEG
from micronav.simulation import gnss_antenna as ga

SHORT = ["flight.duration_s=700", "sessions.start_s=0", "handover.source=scenario", "sessions.max_sessions=1"]
SWITCHES = ("gnss_antenna_attitude", "gnss_phase_windup", "gnss_antenna_pcv", "gnss_airframe_multipath",
            "gnss_undetected_slips")


def _roll_C_n_b(roll, heading=0.0):
    """C_n_b (n: north, up, east; b: forward, up, starboard) of a bank ``roll`` (starboard
    wing down positive) at ``heading`` (from north toward east)."""
    ch, sh, cr, sr = math.cos(heading), math.sin(heading), math.cos(roll), math.sin(roll)
    fwd = np.array([ch, 0.0, sh])
    stb_level = np.array([-sh, 0.0, ch])
    up = np.array([0.0, 1.0, 0.0])
    up_b = cr * up + sr * stb_level
    stb_b = cr * stb_level - sr * up
    return np.column_stack([fwd, up_b, stb_b])


def _u_n(el, az):
    """Unit line of sight (north, up, east) at elevation ``el``, azimuth ``az`` (from north)."""
    return np.array([math.cos(el) * math.cos(az), math.sin(el), math.cos(el) * math.sin(az)])


def test_bank_masks_a_low_satellite_on_the_high_wing_side_and_level_it_is_visible():
    """Heading north, 25 deg bank to the right (starboard down): the antenna tilts toward
    the east, so a satellite 15 deg above the horizon in the west falls 10 deg below the
    antenna horizon and is shadowed; level it is at 15 deg and clear; one in the east rises."""
    sat_w, sat_e = _u_n(15 * DEG, -90 * DEG), _u_n(15 * DEG, 90 * DEG)
    args = (0.0, (50 * DEG, 130 * DEG), 5 * DEG, 30.0)
    for C, exp_w, exp_e, loss_w in ((np.eye(3), 15.0, 15.0, 0.0), (_roll_C_n_b(25 * DEG), -10.0, 40.0, 30.0)):
        el, az = ga.body_elevation_azimuth(np.stack([C.T @ sat_w, C.T @ sat_e]))
        np.testing.assert_allclose(el / DEG, [exp_w, exp_e], atol=1e-9)
        np.testing.assert_allclose(az / DEG, [-90.0, 90.0], atol=1e-9)
        np.testing.assert_array_equal(ga.shadow_loss_db(el, az, *args), [loss_w, 0.0])
    # behind the wing: above the antenna horizon but under the wing's edge, abeam only
    el, az = np.array([3 * DEG, 3 * DEG]), np.array([90 * DEG, 0.0])
    np.testing.assert_array_equal(ga.shadow_loss_db(el, az, *args), [30.0, 0.0])


def test_windup_of_a_full_turn_is_one_cycle_and_level_north_is_rtklib():
    """A satellite at the zenith, the aircraft turning through 360 deg in heading: the
    unwrapped wind-up changes by exactly one cycle; flying level north the receiver dipoles
    are RTKLIB's (north, west), so the wind-up is its value for the same satellite."""
    pos_rx = np.array([6378137.0, 0.0, 0.0])  # lat 0, lon 0: up = +x, north = +z, east = +y
    C_n_e = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    sat = pos_rx * (26560e3 / 6378137.0)
    v_sat = np.array([0.0, 3000.0, 1000.0])
    x_s, y_s = ga.satellite_axes(sat, v_sat)
    k = (pos_rx - sat) / np.linalg.norm(pos_rx - sat)
    heading = np.linspace(0.0, 2 * math.pi, 721)
    raw = []
    for h in heading:
        C_e_b = C_n_e.T @ _roll_C_n_b(0.0, h)
        raw.append(ga.windup_raw_cycles(k, C_e_b[:, 0], -C_e_b[:, 2], x_s, y_s))
    raw = np.array(raw)[:, None]
    out = np.empty_like(raw)
    ga._unwrap_block(raw, np.zeros(raw.shape, dtype=np.int64), raw.shape[0], np.zeros(1), np.zeros(1),
                     np.full(1, -1, dtype=np.int64), True, out)
    assert abs(abs(out[-1, 0] - out[0, 0]) - 1.0) < 1e-9
    assert np.all(np.abs(np.diff(out[:, 0])) < 0.01)  # 0.5 deg of heading: 1/720 cycle a step
    # RTKLIB's receiver dipoles: x north, y west (flying north, level: forward and port)
    east, north = C_n_e[2], C_n_e[0]
    np.testing.assert_allclose(raw[0, 0], ga.windup_raw_cycles(k, north, -east, x_s, y_s), atol=1e-15)


def test_pcv_at_the_table_nodes_equals_the_table():
    zen = np.arange(len(ga.PCV_L1_M)) * ga.PCV_ZENITH_STEP_DEG * DEG
    np.testing.assert_allclose(ga.pcv_m(0.5 * math.pi - zen, np.zeros(zen.size)), ga.PCV_L1_M, atol=1e-15)
    # halfway between nodes: their mean; the azimuthal term a sin z cos az
    z = 32.5 * DEG
    mid = 0.5 * (ga.PCV_L1_M[6] + ga.PCV_L1_M[7])
    assert ga.pcv_m(0.5 * math.pi - z, 0.0) == pytest.approx(mid, abs=1e-15)
    assert ga.pcv_m(0.5 * math.pi - z, math.pi, az_m=1e-3) == pytest.approx(mid - 1e-3 * math.sin(z), abs=1e-15)


def test_airframe_multipath_weak_reflection_is_the_first_order_closed_form():
    """A weak reflection (alpha = 1e-4): carrier (lambda / 2 pi) alpha sin psi, code alpha
    Delta cos psi, psi = 2 pi Delta / lambda + phi, Delta = |d| - d . u."""
    d = np.array([[1.0, -2.0, 0.5]])
    phi = np.array([0.7])
    lam = 0.1903
    rng = np.random.default_rng(1)
    u = rng.standard_normal((50, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    alpha = np.full(50, 1e-4)
    code, carr = ga.airframe_multipath_m(u, lam, d, phi, alpha)
    delta = np.linalg.norm(d[0]) - u @ d[0]
    psi = 2 * math.pi * delta / lam + phi[0]
    np.testing.assert_allclose(carr, lam / (2 * math.pi) * 1e-4 * np.sin(psi), rtol=0, atol=1e-4**2 * lam)
    np.testing.assert_allclose(code, 1e-4 * delta * np.cos(psi), rtol=0, atol=1e-4**2 * 10)


def _slip_block(p_und, p_half):
    """One channel, 20 epochs in full tracking, the receiver's kernel output with a slip of
    +3 cycles at epoch 8 (lock reset there), through (M-71)."""
    n = 20
    mode = np.zeros((n, 1), dtype=np.int64)
    slip = np.zeros((n, 1), dtype=bool)
    slip[8] = True
    lock = np.r_[np.arange(8), np.arange(12)][:, None].astype(np.int64)
    amb = np.where(np.arange(n) < 8, 100.0, 103.0)[:, None]
    phase = 1000.0 + amb + 0.01 * np.arange(n)[:, None]
    st = ga.SlipModel(p_und, p_half, 0.0, 0.5, np.random.default_rng(0)).start(1, 0.1)
    flag = np.zeros((n, 1), dtype=bool)
    st.apply(0, n, True, mode, slip, lock, phase, amb, flag)
    return lock[:, 0], np.diff(phase[:, 0]) - 0.01, amb[:, 0], flag[:, 0]


def test_half_cycle_slip_moves_the_phase_by_exactly_half_a_cycle():
    lock, dphi, amb, flag = _slip_block(0.0, 1.0)
    assert dphi[7] == pytest.approx(0.5, abs=1e-9)
    np.testing.assert_allclose(np.delete(dphi, 7), 0.0, atol=1e-9)
    assert amb[8] - amb[7] == 0.5
    assert lock[8] == 0  # detected: the lock count restarts
    # the half-cycle flag: 5 epochs after the acquisition and after the detected slip
    np.testing.assert_array_equal(np.flatnonzero(flag), [0, 1, 2, 3, 4, 8, 9, 10, 11, 12])


def test_undetected_slip_keeps_the_lock_count_and_the_integer_jump():
    lock, dphi, amb, flag = _slip_block(1.0, 0.0)
    np.testing.assert_array_equal(lock, np.arange(20))  # never reset
    assert dphi[7] == pytest.approx(3.0, abs=1e-9)
    assert not flag[8:].any()  # an undetected slip raises no flag


def test_receiver_with_slips_reports_them_as_the_model_says():
    """The receiver's own slips with every one undetected and of half a cycle: the truth's
    ambiguity jumps by exactly +-0.5 at each, and the lock count never restarts there."""
    from micronav.simulation import gnss_receiver as gr
    from micronav.gnss.constellation import NominalConstellation

    t = np.arange(0.0, 300.0, 0.1)
    pos = np.tile([4.0e6, 1.0e6, 4.8e6], (t.size, 1)) + np.outer(t, [0.0, 200.0, 0.0])
    vel = np.tile([0.0, 200.0, 0.0], (t.size, 1))
    cfg = gr.GnssReceiverConfig(slip_rate_hz=0.02)
    slips = ga.SlipModel(1.0, 1.0, 0.0, 6.0, np.random.default_rng(3))
    sim = gr.simulate_gnss_with_truth(pos, vel, t, (1590, 7200.0), NominalConstellation(), cfg,
                                      np.random.default_rng(2), slips=slips)
    tr, obs = sim.truth, sim.obs
    k, c = np.nonzero(tr.slip)
    assert k.size >= 5
    np.testing.assert_allclose(np.abs(tr.ambiguity_cyc[k, c] - tr.ambiguity_cyc[k - 1, c]), 0.5, atol=1e-9)
    assert np.all(obs.lock_count[k, c] == obs.lock_count[k - 1, c] + 1)
    assert sim.half_cycle is not None and sim.half_cycle[:10].any()  # unresolved after the acquisition


def _gnss(scn, run=0):
    f = world.simulate_flight(scn, run)
    return world.simulate_main_sensors(scn, f.truth, run, gnss_truth=True)


def test_switches_off_give_the_kind_receiver_and_windup_reaches_the_carrier_only():
    """With the gnss_* switches off (parameters changed) the observations are the kind
    ones bit for bit; with the wind-up on the code is unchanged (to rounding) and the carrier
    of every satellite tracked through the 180 deg turn (150-295 s) moves by half a cycle:
    level again on the reverse heading, the receiver's dipoles are negated (M-68)."""
    short = SHORT + ["flight.leg_s=150", "flight.duration_s=330"]
    kind = _gnss(scenario.resolve_scenario("paper-1h", short))
    off = _gnss(scenario.resolve_scenario("paper-1h", short + [
        "world.gnss_shadow_db=10", "world.gnss_antenna_pco_m=[0.1,0.2,0.0]", "world.gnss_airframe_reflectors=7",
        "world.gnss_half_cycle_fraction=0.9"]))
    for name in ("pseudorange_m", "carrier_phase_cyc", "pseudorange_rate_mps", "cn0_dbhz", "lock_count"):
        np.testing.assert_array_equal(getattr(kind.gnss, name), getattr(off.gnss, name), err_msg=name)
    wu = _gnss(scenario.resolve_scenario("paper-1h", short + ["world.gnss_phase_windup=true"]))
    np.testing.assert_allclose(wu.gnss.pseudorange_m, kind.gnss.pseudorange_m, rtol=0, atol=1e-6, equal_nan=True)
    np.testing.assert_array_equal(wu.gnss.lock_count, kind.gnss.lock_count)
    d = wu.gnss.carrier_phase_cyc - kind.gnss.carrier_phase_cyc
    t = kind.gnss.t
    a, b = np.searchsorted(t, 145.0), np.searchsorted(t, 320.0)
    kept = np.flatnonzero((kind.gnss.prn[a] == kind.gnss.prn[b]) & (kind.gnss.lock_count[b] > b - a))
    assert kept.size >= 5
    np.testing.assert_allclose(np.abs(d[b, kept] - d[a, kept]), 0.5, atol=0.02)


def test_bad_antenna_input_is_one_line():
    for bad, key in (("world.gnss_wing_azimuth_deg=[130.0,50.0]", "gnss_wing_azimuth_deg"),
                     ("world.gnss_antenna_pco_m=[0.0,2.0,0.0]", "gnss_antenna_pco_m"),
                     ("world.gnss_undetected_slip_fraction=1.5", "gnss_undetected_slip_fraction")):
        with pytest.raises(scenario.ScenarioError) as exc:
            scenario.resolve_scenario("paper-1h", SHORT + [bad])
        assert "\n" not in str(exc.value) and key in str(exc.value)
    with pytest.raises(ValueError, match="C_n_b must be"):
        ga.AntennaTruth(C_n_b=np.zeros((4, 3)))
    with pytest.raises(ValueError, match="p_half"):
        ga.SlipModel(0.1, -0.1, 0.0, 6.0, np.random.default_rng(0))


def test_paper_1h_hard_has_every_gnss_antenna_switch_on():
    hard = scenario.load("paper-1h-hard").world
    assert all(getattr(hard, k) for k in SWITCHES)


def test_airframe_code_multipath_is_of_the_do229_airborne_size():
    """Over the world's reflector draws (50 runs) and all azimuths, the code multipath RMS at
    each antenna elevation lies within 0.8-1.5 times the RTCA DO-229 airborne model
    0.13 + 0.53 exp(-el / 10 deg) m, and the carrier RMS within 1-5 mm."""
    lam = 299792458.0 / 1575.42e6
    az = np.linspace(-math.pi, math.pi, 64, endpoint=False)
    for el_deg in (5.0, 15.0, 45.0, 90.0):
        el = np.full(az.size, el_deg * DEG)
        u = np.stack([np.cos(el) * np.cos(az), np.sin(el), np.cos(el) * np.sin(az)], -1)
        alpha = ga.reflector_alpha(el, 0.03, 0.12, 10 * DEG)
        out = [ga.airframe_multipath_m(u, lam, *ga.draw_reflectors(world.rng(20130201, r, world.Stream.GNSS_ANTENNA),
                                                                   3, 1.0, 5.0), alpha) for r in range(50)]
        code = np.sqrt(np.mean(np.concatenate([o[0] for o in out]) ** 2))
        carr = np.sqrt(np.mean(np.concatenate([o[1] for o in out]) ** 2))
        ref = 0.13 + 0.53 * math.exp(-el_deg / 10.0)
        assert 0.8 * ref < code < 1.5 * ref, (el_deg, code, ref)
        assert 1e-3 < carr < 5e-3, (el_deg, carr)


def test_antenna_attitudes_must_cover_the_receiver_times():
    ant = ga.AntennaTruth(C_n_b=np.tile(np.eye(3), (5, 1, 1)))
    with pytest.raises(ValueError, match="one per receiver input time"):
        ant.start(np.array([0, 10]), np.zeros(2), np.zeros(2))
