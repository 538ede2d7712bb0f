"""Broadcast ephemeris, models, readers and broadcast-versus-precise checks (micronav.gnss).

Tiers: closed forms (circular orbit, Klobuchar floor / peak, Saastamoinen zenith), identities
(velocity = d position / dt, week crossover), reader round trips against georinex, real IGS
data (broadcast vs precise with bounds a GPS engineer accepts for 2010), error messages.
The real data live in tests/data/gnss/ (origin and licence in tests/data/README.md); a
real-data test never skips.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from micronav.core.earth import geodetic_to_ecef
from micronav.core.units import C_LIGHT, DEG
from micronav.gnss import models
from micronav.gnss.constellation import NominalConstellation, default_broadcast, visible
from micronav.gnss.ephemeris import MU_GPS, OMEGA_E_GPS, BroadcastEphemeris, kepler_state
from micronav.gnss.precise import compare_broadcast, read_rinex_clock, read_sp3
from micronav.gnss.rinex import EphemerisTable, RinexError, read_nav, read_obs

DATA = Path(__file__).resolve().parent / "data" / "gnss"  # real data carried by the repository (tests/data/README.md)
WEEK_1590 = 1590  # 2010-07-01 is day 4 of GPS week 1590
T0_1590 = 4 * 86400.0  # 2010-07-01 00:00 GPS, seconds of week


def _need_data():
    # the data are part of the repository: a missing directory is a broken checkout, not a skip
    assert DATA.is_dir(), f"real GNSS data directory {DATA} is missing (see tests/data/README.md)"


@pytest.fixture(scope="session")
def brdc():
    return default_broadcast()


@pytest.fixture(scope="session")
def sp3():
    _need_data()
    return read_sp3(DATA / "igs15904.sp3")


@pytest.fixture(scope="session")
def clk():
    _need_data()
    return read_rinex_clock(DATA / "igs15904.clk")


@pytest.fixture(scope="session")
def comparison(brdc, sp3):
    return compare_broadcast(brdc, sp3)


def _table(**over) -> EphemerisTable:
    """One synthetic ephemeris row: a circular orbit with no corrections unless overridden."""
    base = dict(
        prn=7, toc_week=1500, toc=100800.0, toe_week=1500, af0=1e-4, af1=1e-11, af2=0.0, iode=1.0,
        crs=0.0, delta_n=0.0, m0=0.3, cuc=0.0, e=0.0, cus=0.0, sqrt_a=5153.7, toe=100800.0, cic=0.0,
        omega0=1.0, cis=0.0, i0=0.96, crc=0.0, omega=0.5, omega_dot=0.0, idot=0.0, codes_l2=1.0,
        week_field=1500.0, l2p_flag=0.0, sv_accuracy_m=2.0, health=0.0, tgd=-5e-9, iodc=1.0,
        transmit_sow=95000.0, fit_interval_h=4.0,
    )
    base.update(over)
    cols = {k: np.atleast_1d(np.asarray(v)) for k, v in base.items()}
    n = max(len(v) for v in cols.values())
    cols = {k: np.broadcast_to(v, (n,)).copy() for k, v in cols.items()}
    return EphemerisTable.from_columns(cols)


def _to_inertial(pos_e, t_since_toe, toe):
    """Undo the Earth rotation of the IS-GPS-200 node: rotate about z by +OMEGA_E (tk + toe)."""
    th = OMEGA_E_GPS * (t_since_toe + toe)
    c, s = np.cos(th), np.sin(th)
    x, y = pos_e[..., 0], pos_e[..., 1]
    return np.stack([c * x - s * y, s * x + c * y, pos_e[..., 2]], axis=-1)


# -------------------------------------------------------------------------------- closed forms


def test_circular_orbit_radius_period_and_speed():
    tab = _table(fit_interval_h=30.0)  # a 30 h fit interval: evaluate over a whole period
    eph = BroadcastEphemeris(tab)
    a = 5153.7**2
    period = 2 * np.pi * np.sqrt(a**3 / MU_GPS)
    tk = np.array([0.0, 0.25 * period, 0.5 * period, period, -0.3 * period])
    st = eph.sat_state(7, tab.toe[0] + tk, week=1500)
    assert st.valid.all()
    np.testing.assert_allclose(np.linalg.norm(st.pos_e, axis=-1), a, rtol=0, atol=1e-6)
    inert = _to_inertial(st.pos_e, tk, tab.toe[0])
    # one period brings the satellite back (inertially); a quarter period turns it 90 deg
    np.testing.assert_allclose(inert[3], inert[0], atol=1e-5)
    cos_q = inert[0] @ inert[1] / a**2
    assert abs(cos_q) < 1e-12
    # inertial speed = sqrt(mu / a): ECEF velocity + omega x r
    v_in = st.vel_e + np.cross([0.0, 0.0, OMEGA_E_GPS], st.pos_e)
    np.testing.assert_allclose(np.linalg.norm(v_in, axis=-1), np.sqrt(MU_GPS / a), rtol=1e-12)
    # clock: a polynomial only (e = 0: no relativistic term)
    np.testing.assert_allclose(st.clk_s, 1e-4 + 1e-11 * tk, rtol=0, atol=1e-18)


def test_velocity_matches_central_difference_of_position(brdc):
    prns = brdc.prns[None, :]
    t = T0_1590 + np.array([3600.0, 30000.0, 61234.5])[:, None]
    h = 1.0
    st = brdc.sat_state(prns, t, WEEK_1590)
    sp = brdc.sat_state(prns, t + h, WEEK_1590)
    sm = brdc.sat_state(prns, t - h, WEEK_1590)
    assert st.valid.all()
    fd = (sp.pos_e - sm.pos_e) / (2 * h)
    assert np.max(np.abs(fd - st.vel_e)) < 1e-4  # m/s; FD truncation ~2e-5
    fd_clk = (sp.clk_s - sm.clk_s) / (2 * h)
    assert np.max(np.abs(fd_clk - st.clk_drift)) < 1e-15  # s/s


def test_week_crossover_uses_continuous_time():
    tab = _table(toe=603900.0, toc=603900.0, e=0.01, delta_n=4e-9, cuc=1e-6, crs=20.0)
    eph = BroadcastEphemeris(tab)
    # 1500 s after Toe, in the next week
    a = eph.sat_state(7, 600.0, week=1501)
    b = eph.sat_state(7, 1501 * 604800.0 + 600.0)
    p = {k: getattr(tab, k) for k in ("sqrt_a", "e", "delta_n", "m0", "omega", "cus", "cuc", "crs",
                                      "crc", "cis", "cic", "i0", "idot", "omega0", "omega_dot", "toe")}
    ref, *_ = kepler_state(p, np.array([1500.0]))
    assert a.valid and b.valid
    np.testing.assert_allclose(a.pos_e, ref[0], atol=1e-6)
    np.testing.assert_allclose(b.pos_e, ref[0], atol=1e-3)  # float GPS seconds: ~2e-7 s resolution
    # and 1500 s before the next week's start, sow-only users would need the +-302400 wrap
    before = eph.sat_state(7, 603900.0 - 1500.0, week=1500)
    ref_b, *_ = kepler_state(p, np.array([-1500.0]))
    np.testing.assert_allclose(before.pos_e, ref_b[0], atol=1e-6)


def test_relativistic_clock_term_matches_minus_2_r_dot_v_over_c2(brdc):
    prns = brdc.prns
    t = T0_1590 + 7200.0
    with_rel = brdc.sat_state(prns, t, WEEK_1590)
    without = brdc.sat_state(prns, t, WEEK_1590, include_relativity=False)
    v_in = with_rel.vel_e + np.cross([0.0, 0.0, OMEGA_E_GPS], with_rel.pos_e)
    dtr = -2.0 * np.sum(with_rel.pos_e * v_in, axis=-1) / C_LIGHT**2
    # equal up to the harmonic corrections' effect on r.v (Crs ~ 100 m: ~5e-11 s, ~1.5 cm)
    np.testing.assert_allclose(with_rel.clk_s - without.clk_s, dtr, rtol=0, atol=1e-10)
    assert np.max(np.abs(dtr)) > 1e-9  # the term matters (metres)


# -------------------------------------------------------------------------------- selection, health


def test_selection_latest_within_fit_interval_and_health():
    toes = np.array([0.0, 7200.0, 14400.0]) + 86400.0
    tab = _table(toe=toes, toc=toes, m0=np.array([0.1, 0.2, 0.3]), iode=np.array([1.0, 2.0, 3.0]))
    eph = BroadcastEphemeris(tab)
    t = 86400.0 + np.array([-7200.0, 100.0, 7200.0 - 1.0, 7300.0, 14400.0 + 7200.0, 14400.0 + 7201.0])
    idx = eph.select(7, t, week=1500)
    # rows are sorted by toe: 0, 1, 2. "latest": the newest toe whose +-2 h covers t
    assert list(idx) == [0, 1, 1, 2, 2, -1]
    nearest = BroadcastEphemeris(tab, policy="nearest").select(7, t, week=1500)
    assert list(nearest) == [0, 0, 1, 1, 2, -1]
    # an unhealthy set is never used: the others take over, or nothing is valid
    sick = BroadcastEphemeris(dataclasses.replace(tab, health=np.array([0.0, 0.0, 1.0])))
    assert list(sick.select(7, t, week=1500)) == [0, 1, 1, 1, -1, -1]
    st = sick.sat_state(7, t[-2], week=1500)
    assert not st.valid and np.isnan(st.pos_e).all() and np.isnan(st.clk_s)
    with pytest.raises(ValueError, match="policy"):
        BroadcastEphemeris(tab, policy="closest")


def test_real_unhealthy_and_mislabelled_sets_are_excluded(brdc):
    tab = brdc.table
    # G25 broadcast health 63 all day; G01 health 63 except one set that is a copy of G23's
    assert np.all(tab.health[tab.prn == 25] != 0)
    assert 1 not in brdc.prns and 25 not in brdc.prns
    assert len(brdc.rejected) == 1
    (row, why), = brdc.rejected.items()
    assert tab.prn[row] == 1 and tab.health[row] == 0 and "PRN 23" in why
    st = brdc.sat_state([1, 25, 2], T0_1590 + 6 * 3600.0, WEEK_1590)
    assert list(st.valid) == [False, False, True]
    assert np.isnan(st.pos_e[:2]).all() and np.isfinite(st.pos_e[2]).all()


def test_vectorised_grid_shapes(brdc):
    t = T0_1590 + np.arange(0.0, 3600.0, 600.0)
    st = brdc.sat_state(brdc.prns[None, :], t[:, None], WEEK_1590)
    assert st.pos_e.shape == (len(t), len(brdc.prns), 3)
    assert st.clk_s.shape == st.valid.shape == (len(t), len(brdc.prns))
    # one query equals the same query inside the grid
    one = brdc.sat_state(brdc.prns[3], t[2], WEEK_1590)
    np.testing.assert_array_equal(one.pos_e, st.pos_e[2, 3])
    r = np.linalg.norm(st.pos_e, axis=-1)
    assert np.all((r > 2.5e7) & (r < 2.75e7))  # e up to 0.02


# -------------------------------------------------------------------------------- broadcast vs precise


def test_broadcast_orbit_vs_igs_final_within_bounds(comparison):
    c = comparison
    assert len(c.prn) == 30  # 32 minus G01 and G25 (unhealthy)
    assert c.orbit_rms_all_m < 3.0  # measured 1.87 m
    assert np.all(c.orbit_rms_m < 5.0)  # worst satellite measured 3.2 m (G09)
    assert np.all(np.abs(c.radial_mean_m) < 2.5)  # phase centre vs centre of mass
    assert c.sisre_rms_m < 2.0  # measured 1.15 m


def test_broadcast_clock_vs_igs_final_within_bounds(comparison, brdc, sp3):
    c = comparison
    assert c.clock_rms_all_s < 5e-9  # measured 3.8 ns after removing the per-epoch mean
    assert np.all(c.clock_rms_s < 10e-9)  # worst satellite measured 7.5 ns (G27)
    # IGS clocks refer to P1/P2 ionosphere-free, like af0..af2 without TGD: taking the L1
    # clock (af - TGD) instead makes the agreement worse
    P, T = c.prn[None, :], c.t_gps_s[:, None]
    raw = brdc.sat_state(P, T, include_relativity=False).clk_s - sp3.clock(P, T)

    def rms_datum_removed(v):
        return np.sqrt(np.nanmean((v - np.nanmean(v, axis=1, keepdims=True)) ** 2))

    rms_af = rms_datum_removed(raw)
    rms_l1 = rms_datum_removed(raw - brdc.tgd(P, T))  # measured 4.5 ns
    assert rms_af == pytest.approx(c.clock_rms_all_s, rel=1e-9)
    assert rms_l1 > rms_af + 0.3e-9


def test_broadcast_clock_vs_rinex_clock_file(brdc, sp3, clk):
    c = compare_broadcast(brdc, sp3, clk, clk.t_gps_s)
    assert len(c.t_gps_s) == 12  # the clock file holds 00:00-00:55 at 5 min
    assert c.clock_rms_all_s < 5e-9
    # the SP3 and the clock file are one product: same clocks at the common epochs
    common = np.isin(clk.t_gps_s, sp3.t_gps_s)
    P = clk.prn[None, :]
    a = sp3.clock(P, clk.t_gps_s[common][:, None])
    np.testing.assert_allclose(a, clk.clk_s[common], atol=1e-11)


def test_wrong_epoch_fails_the_bounds(brdc, sp3):
    bad = compare_broadcast(brdc, sp3, shift_s=3600.0)
    assert bad.orbit_rms_all_m > 1e3
    assert bad.clock_rms_all_s > 5e-9
    # a mere 1 s error is already visible in the orbit (satellites move ~3.9 km/s)
    assert compare_broadcast(brdc, sp3, shift_s=1.0).orbit_rms_all_m > 1e3


# -------------------------------------------------------------------------------- precise readers


def test_sp3_reader_agrees_with_georinex_and_flags_bad_values(sp3):
    georinex = pytest.importorskip("georinex")
    ds = georinex.load(DATA / "igs15904.sp3")
    assert [int(s[1:]) for s in ds["sv"].values] == list(sp3.prn)
    np.testing.assert_array_equal(ds["position"].values * 1e3, sp3.pos_e)
    assert sp3.pos_e.shape == (96, 32, 3) and sp3.time_system == "GPS"
    j1 = list(sp3.prn).index(1)
    assert np.isnan(sp3.clk_s[:, j1]).all()  # 999999.999999 = no clock
    assert (ds["clock"].values[:, j1] > 9e5).all()  # georinex keeps the marker as a number


def test_lagrange_interpolation_of_precise_orbit(sp3):
    # drop every other node (30 min spacing) and predict the dropped ones
    half = dataclasses.replace(sp3, week=sp3.week[::2], sow=sp3.sow[::2], pos_e=sp3.pos_e[::2], clk_s=sp3.clk_s[::2])
    T = sp3.sow[1::2][5:-5]
    pos, ok = half.position(sp3.prn[None, :], T[:, None], sp3.week[0], n_nodes=11)
    assert ok.all()
    err = np.linalg.norm(pos - sp3.pos_e[1::2][5:-5], axis=-1)
    assert err.max() < 0.3  # m at 30 min spacing (measured 0.14); at 15 min far below 1 cm
    # at a node the interpolant is the node
    at, _ = sp3.position(sp3.prn, sp3.t_gps_s[40])
    np.testing.assert_allclose(at, sp3.pos_e[40], atol=1e-6)
    # outside the table: not valid
    _, ok_out = sp3.position(sp3.prn, sp3.t_gps_s[-1] + 60.0)
    assert not ok_out.any()


# -------------------------------------------------------------------------------- models


def test_klobuchar_night_floor_and_afternoon_peak():
    alpha = np.array([1.118e-08, 1.490e-08, -5.960e-08, -5.960e-08])
    beta = np.array([8.806e04, 1.638e04, -1.966e05, -1.311e05])
    lat, lon, el, az = 0.6, 2.4, np.pi / 2, 0.0
    e_sc = 0.5
    f = 1.0 + 16.0 * (0.53 - e_sc) ** 3
    # ionospheric point ~ the user at zenith; local time = 4.32e4 lon_i + t
    psi = 0.0137 / (e_sc + 0.11) - 0.022
    phi_i = lat / np.pi + psi
    lam_i = lon / np.pi
    t_peak = 50400.0 - 4.32e4 * lam_i
    t_night = t_peak + 43200.0
    night = models.klobuchar_delay_s(alpha, beta, lat, lon, el, az, t_night)
    assert night == pytest.approx(f * 5e-9, rel=1e-12)
    phi_m = phi_i + 0.064 * np.cos((lam_i - 1.617) * np.pi)
    amp = sum(alpha[n] * phi_m**n for n in range(4))
    peak = models.klobuchar_delay_s(alpha, beta, lat, lon, el, az, t_peak)
    assert peak == pytest.approx(f * (5e-9 + amp), rel=1e-9)
    # lower elevation: longer slant -> larger delay; result metres of order 1-30 m on L1
    low = models.klobuchar_delay_s(alpha, beta, lat, lon, 10 * DEG, az, t_peak)
    assert low > peak and 1.0 < low * C_LIGHT < 60.0
    # no coefficients: no model (NaN), not the night-time floor
    assert np.isnan(models.klobuchar_delay_s(np.full(4, np.nan), beta, lat, lon, el, az, t_peak))
    assert models.iono_scale(models.F_L2) == pytest.approx((1575.42 / 1227.60) ** 2)


def test_troposphere_zenith_and_mapping():
    zhd, zwd = models.tropo_zenith_m(45 * DEG, 0.0)
    assert zhd == pytest.approx(0.0022768 * 1013.25, rel=1e-12)  # 2.307 m
    assert 0.05 < zwd < 0.2
    assert models.tropo_mapping(np.pi / 2) == pytest.approx(1.0, abs=1e-6)
    assert models.tropo_mapping(5 * DEG) == pytest.approx(10.2, abs=0.2)
    # decreases with height, finite above the tropopause
    d = models.tropo_delay_m(45 * DEG, np.array([0.0, 3000.0, 11000.0, 20000.0]), np.pi / 2)
    assert np.all(np.diff(d) < 0) and np.all(np.isfinite(d)) and d[-1] > 0


def test_elevation_azimuth_cardinal_directions():
    lat, lon = 35 * DEG, 139 * DEG
    rx = geodetic_to_ecef(lat, lon, 50.0)
    up = geodetic_to_ecef(lat, lon, 2.0e7)
    el, az = models.elevation_azimuth(rx, up)
    assert el == pytest.approx(np.pi / 2, abs=1e-9)
    north = geodetic_to_ecef(lat + 1e-3, lon, 50.0)
    east = geodetic_to_ecef(lat, lon + 1e-3, 50.0)
    _, az_n = models.elevation_azimuth(rx, north)
    _, az_e = models.elevation_azimuth(rx, east)
    assert az_n == pytest.approx(0.0, abs=1e-3) or az_n == pytest.approx(2 * np.pi, abs=1e-3)
    assert az_e == pytest.approx(np.pi / 2, abs=1e-3)


def test_sagnac_rotation_equals_first_order_correction(brdc):
    rx = geodetic_to_ecef(35 * DEG, 139 * DEG, 50.0)
    sat = brdc.sat_state(brdc.prns, T0_1590 + 1000.0, WEEK_1590).pos_e
    tau = np.linalg.norm(sat - rx, axis=-1) / C_LIGHT
    rot = np.linalg.norm(models.earth_rotation(sat, tau) - rx, axis=-1)
    first = np.linalg.norm(sat - rx, axis=-1) + models.sagnac_correction_m(rx, sat)
    np.testing.assert_allclose(rot, first, atol=1e-3)
    assert np.max(np.abs(models.sagnac_correction_m(rx, sat))) > 5.0


# -------------------------------------------------------------------------------- constellation


def test_nominal_constellation_closed_forms():
    c = NominalConstellation()
    prns = c.prns
    st = c.sat_state(prns, 300.0, week=1600)
    np.testing.assert_allclose(np.linalg.norm(st.pos_e, axis=-1), 26_560e3, rtol=1e-13)
    assert c.period_s == pytest.approx(2 * np.pi * np.sqrt(26_560e3**3 / MU_GPS))
    h = 0.5
    fd = (c.sat_state(prns, 300.0 + h, week=1600).pos_e - c.sat_state(prns, 300.0 - h, week=1600).pos_e) / (2 * h)
    assert np.max(np.abs(fd - st.vel_e)) < 1e-4
    # inclination 55 deg: max |z| / r = sin 55 over an orbit
    t = np.linspace(0.0, c.period_s, 400)
    z = c.sat_state(1, t, week=1600).pos_e[:, 2]
    assert np.max(np.abs(z)) / 26_560e3 == pytest.approx(np.sin(55 * DEG), abs=1e-4)
    assert not c.sat_state(25, 0.0, week=1600).valid
    # Tokyo sees 4..12 satellites above 15 deg at all times of a day
    rx = geodetic_to_ecef(35 * DEG, 139 * DEG, 0.0)
    T = np.arange(0.0, 86400.0, 300.0)
    sv = c.sat_state(prns[None, :], T[:, None], week=1600)
    n_vis = visible(rx, sv.pos_e, 15 * DEG).sum(axis=1)
    assert n_vis.min() >= 4 and n_vis.max() <= 12


def test_default_broadcast_is_packaged():
    eph = default_broadcast()
    assert len(eph.table) == 421 and len(eph.prns) == 30
    assert np.isfinite(eph.iono_alpha).all() and np.isfinite(eph.iono_beta).all()
    assert default_broadcast() is eph  # parsed once


# -------------------------------------------------------------------------------- readers, errors


def test_nav_reader_fields():
    _need_data()
    nav = read_nav(DATA / "07590920.05n")
    np.testing.assert_allclose(nav.iono_alpha, [1.118e-08, 1.490e-08, -5.960e-08, -5.960e-08])
    np.testing.assert_allclose(nav.iono_beta, [8.806e04, 1.638e04, -1.966e05, -1.311e05])
    e = nav.ephemeris
    assert nav.leap_seconds == 13 and len(e) == 162
    first = e.take(np.nonzero(e.prn == 1)[0][0:1])  # PRN 1, Toc 2005-04-02 02:00
    assert first.toe[0] == 525600.0 and first.toe_week[0] == 1316 and first.toc[0] == 525600.0
    assert first.af0[0] == pytest.approx(3.966595977540e-04)
    assert first.sqrt_a[0] == pytest.approx(5.153636478420e03)


def test_obs_reader_times_exact_and_agrees_with_georinex():
    _need_data()
    georinex = pytest.importorskip("georinex")
    obs = read_obs(DATA / "07590920.05o")
    assert len(obs) == 120 and obs.obs_types == ("L1", "C1", "L2", "P2")
    assert obs.sow[-1] == pytest.approx(6 * 86400.0 + 3570.005, abs=1e-9)  # 00:59:30.0050000
    assert np.all(obs.lli["L2"][np.isfinite(obs.L2)] & 4)  # anti-spoofing bit on every L2
    assert np.isnan(obs.D1).all()  # no Doppler in this file
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = georinex.load(DATA / "07590920.05o")
    cols = [list(obs.prn).index(int(s[1:])) for s in ds["sv"].values]
    for code in ("C1", "L1", "L2", "P2"):
        np.testing.assert_array_equal(ds[code].values, obs.obs[code][:, cols])
    # georinex truncates epoch times to whole ms (30.005 -> 30.004 at some epochs)
    t_g = (ds["time"].values - np.datetime64("2005-04-02T00:00:00")) / np.timedelta64(1, "ns") * 1e-9
    d = t_g - (obs.sow - 6 * 86400.0)
    assert np.max(np.abs(d)) == pytest.approx(1e-3, abs=1e-6)


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_rinex_errors_name_file_line_and_field(tmp_path):
    from importlib import resources

    src = resources.files("micronav.gnss").joinpath("data", "brdc1820.10n").read_text().splitlines()
    # a garbled number in PRN 1's first record, field Crs (line 10, columns 23-41)
    bad = list(src)
    bad[9] = bad[9][:22] + "  -0.8975ZZ0000D+02" + bad[9][41:]
    p = _write(tmp_path, "bad1.10n", "\n".join(bad) + "\n")
    with pytest.raises(RinexError, match=r"bad1\.10n:10: PRN 1 field crs .*expected a number"):
        read_nav(p)
    # a record cut short at the end of the file
    p = _write(tmp_path, "cut.10n", "\n".join(src[:-3]) + "\n")
    with pytest.raises(RinexError, match=r"cut\.10n:\d+: record of PRN \d+ is truncated: expected 8 lines"):
        read_nav(p)
    # a garbled epoch line
    bad = list(src)
    bad[8] = " X 10  7  1  0  0  0.0" + bad[8][22:]
    p = _write(tmp_path, "epoch.10n", "\n".join(bad) + "\n")
    with pytest.raises(RinexError, match=r"epoch\.10n:9: record epoch line: expected"):
        read_nav(p)
    # no END OF HEADER
    p = _write(tmp_path, "nohdr.10n", "\n".join(src[:7]) + "\n")
    with pytest.raises(RinexError, match="END OF HEADER"):
        read_nav(p)
    # an observation file given as navigation, and a file that is not RINEX
    obs_head = "     2.10           OBSERVATION DATA    G (GPS)             RINEX VERSION / TYPE\n"
    with pytest.raises(RinexError, match=r"file type 'O' in column 21: expected 'N'"):
        read_nav(_write(tmp_path, "o.10n", obs_head))
    with pytest.raises(RinexError, match=r"notrinex\.txt:1: expected 'RINEX VERSION / TYPE'"):
        read_obs(_write(tmp_path, "notrinex.txt", "hello\n"))
    with pytest.raises(RinexError, match="cannot open"):
        read_obs(tmp_path / "missing.05o")
    assert issubclass(RinexError, ValueError)


def test_obs_errors_name_line(tmp_path):
    _need_data()
    src = (DATA / "07590920.05o").read_text().splitlines()
    hdr_end = next(i for i, ln in enumerate(src) if "END OF HEADER" in ln)
    bad = list(src)
    bad[hdr_end + 1] = " 05  4  2  0  0  x.0000000  0  8G 3G 7G 8G11G19G20G24G28"
    with pytest.raises(RinexError, match=rf"bad\.05o:{hdr_end + 2}: epoch line: expected"):
        read_obs(_write(tmp_path, "bad.05o", "\n".join(bad) + "\n"))
    bad = list(src)
    bad[hdr_end + 2] = "  55923622.1X0    24767686.375    43647388.2424   24767684.8224"
    with pytest.raises(RinexError, match=rf":{hdr_end + 3}: satellite G 3 observable L1 .*expected F14.3"):
        read_obs(_write(tmp_path, "bad2.05o", "\n".join(bad) + "\n"))
    # cut in the middle of an epoch
    with pytest.raises(RinexError, match="epoch data end early"):
        read_obs(_write(tmp_path, "cut.05o", "\n".join(src[: hdr_end + 5]) + "\n"))
