"""GNSS receiver truth simulation (docs/model.md §5; §11 item 6): closed forms, exact geometry,
oscillator statistics, slips, reproducibility. Fixed seeds; tolerances in physical units."""

import math

import numpy as np
import pytest

from micronav.core import earth
from micronav.core.units import C_LIGHT, DEG
from micronav.gnss.constellation import NominalConstellation, default_broadcast
from micronav.gnss.models import F_L1, F_L2, earth_rotation
from micronav.gnss.rinex import calendar_to_gps
from micronav.simulation import gnss_errors as ge
from micronav.simulation.gnss_receiver import GnssReceiverConfig, simulate_gnss, simulate_gnss_with_truth
from reference import gnss as gnss_ref

GPS0 = calendar_to_gps(2010, 7, 1, 2, 10)  # inside the shipped broadcast file's day, off a set change
LAM1 = C_LIGHT / F_L1
CHIP_M = C_LIGHT / 1.023e6

#: every slow truth error off, ideal oscillator: only thermal noise (and the models) remain
QUIET = dict(
    orbit_error_rac_m=(0.0, 0.0, 0.0),
    sat_clock_error_s=0.0,
    iono_residual=0.0,
    tropo_residual_m=0.0,
    shapiro=False,
    multipath_code_floor_m=0.0,
    multipath_code_amp_m=0.0,
    multipath_carrier_floor_m=0.0,
    multipath_carrier_amp_m=0.0,
    slip_rate_hz=0.0,
)
IDEAL_CLOCK = dict(oscillator=ge.OscillatorConfig(0.0, 0.0, 0.0), clock_bias0_sigma_s=0.0, clock_drift0_sigma=0.0)


@pytest.fixture(scope="module")
def eph():
    return default_broadcast()


def _static(duration, rate, lat=55.0 * DEG, lon=37.0 * DEG, h=200.0):
    t = np.arange(0.0, duration, 1.0 / rate)
    p0 = earth.geodetic_to_ecef(lat, lon, h)
    return np.tile(p0, (t.size, 1)), np.zeros((t.size, 3)), t


def _dll_sigma_m(cn0_dbhz, b_n=1.0, d=0.5, t_int=0.02):
    # Kaplan & Hegarty (2006) noncoherent early-minus-late power DLL, written out by hand
    c = 10.0 ** (cn0_dbhz / 10.0)
    return np.sqrt(b_n * d / (2.0 * c) * (1.0 + 2.0 / (t_int * c * (2.0 - d)))) * CHIP_M


def test_pseudorange_residual_has_the_dll_sigma(eph):
    pos, vel, t = _static(600.0, 10.0)
    sim = simulate_gnss_with_truth(pos, vel, t, GPS0, eph, GnssReceiverConfig(**QUIET), np.random.default_rng(11))
    o, tr = sim.obs, sim.truth
    geo = np.linalg.norm(o.sat_pos_e - pos[:, None, :], axis=-1)  # broadcast = truth here
    res = o.pseudorange_m - geo - C_LIGHT * (tr.rcv_clock_bias_s[:, None] - o.sat_clk_s) - o.iono_m - o.tropo_m
    sig = _dll_sigma_m(o.cn0_dbhz)
    np.testing.assert_allclose(o.sigma_pr_m, sig, rtol=1e-12)
    tracked = np.all(np.isfinite(res), axis=0)
    assert tracked.sum() >= 6
    for s in np.flatnonzero(tracked):
        ratio = np.std(res[:, s]) / np.mean(sig[:, s])
        assert 0.9 < ratio < 1.1, (o.prn[0, s], ratio)
        # mean: thermal noise only (GM with 0.25 s correlation: ~1200 independent samples)
        assert abs(np.mean(res[:, s])) < 4.0 * np.mean(sig[:, s]) / math.sqrt(1200), o.prn[0, s]
    assert 40.0 < np.nanmedian(o.cn0_dbhz) < 50.0


def test_code_minus_carrier_diverges_by_twice_the_ionosphere(eph):
    pos, vel, t = _static(3600.0, 1.0)
    cfg = GnssReceiverConfig(rate_hz=1.0, **QUIET)  # Klobuchar delay on, its residual off
    noon = calendar_to_gps(2010, 7, 1, 10)  # local early afternoon at 37 E: a large, changing delay
    sim = simulate_gnss_with_truth(pos, vel, t, noon, eph, cfg, np.random.default_rng(3))
    o, tr = sim.obs, sim.truth
    np.testing.assert_allclose(tr.iono_m, o.iono_m, rtol=1e-12)
    cmc = LAM1 * o.carrier_phase_cyc - o.pseudorange_m  # = -2 I + lambda N - noise
    checked = 0
    for s in range(o.prn.shape[1]):
        ok = np.isfinite(cmc[:, s]) & (o.prn[:, s] == o.prn[0, s])
        if ok.sum() < 1800 or np.ptp(o.iono_m[ok, s]) < 1.0:
            continue
        slope = np.polyfit(o.iono_m[ok, s], cmc[ok, s], 1)[0]
        assert abs(slope + 2.0) < 0.05, (o.prn[0, s], slope)
        checked += 1
    assert checked >= 3


def test_pseudorange_rate_equals_the_exact_range_rate(eph):
    """A receiver flying 200 m/s: the rate minus the exact range rate (finite differences of
    independently solved light-time ranges) minus the satellite clock drift is thermal noise."""
    rate, duration = 10.0, 300.0
    t = np.arange(0.0, duration, 1.0 / rate)
    p0 = earth.geodetic_to_ecef(55.0 * DEG, 37.0 * DEG, 6000.0)
    v = earth.C_n_e(55.0 * DEG, 37.0 * DEG).T @ np.array([120.0, 5.0, 160.0])
    pos, vel = p0 + t[:, None] * v, np.tile(v, (t.size, 1))
    cfg = GnssReceiverConfig(**QUIET, **IDEAL_CLOCK)
    o = simulate_gnss(pos, vel, t, GPS0, eph, cfg, np.random.default_rng(5))
    week, sow0 = GPS0

    def ranges(tq, prn):  # light-time equation solved here, with the ephemeris itself
        rr = p0 + tq[:, None] * v
        tau = np.full(tq.shape, 0.07)
        for _ in range(4):
            st = eph.sat_state(prn, sow0 + tq - tau, week)
            rho = np.linalg.norm(earth_rotation(st.pos_e, tau) - rr, axis=-1)
            tau = rho / C_LIGHT
        return rho

    h = 0.05
    checked = 0
    for s in range(o.prn.shape[1]):
        ok = np.isfinite(o.pseudorange_rate_mps[:, s]) & (o.prn[:, s] == o.prn[0, s])
        if ok.sum() < 2000:
            continue
        prn = int(o.prn[0, s])
        exact = (ranges(o.t[ok] + h, prn) - ranges(o.t[ok] - h, prn)) / (2.0 * h)
        # the carrier also sees the mean rate of the (modelled) atmosphere: -dI/dt + dT/dt
        atmo = np.gradient(o.tropo_m[:, s] - o.iono_m[:, s], 1.0 / rate)[ok]
        res = o.pseudorange_rate_mps[ok, s] - exact + C_LIGHT * o.sat_clk_drift[ok, s] - atmo
        # the carrier-derived rate's noise is a difference of phase noise: its mean telescopes
        assert abs(np.mean(res)) < 1e-4, (prn, np.mean(res))
        ratio = np.std(res) / np.mean(o.sigma_prr_mps[ok, s])
        assert 0.85 < ratio < 1.15, (prn, ratio)
        checked += 1
    assert checked >= 5


#: the flight start of the paper scenarios: 02:00 GPS, where every satellite switches to its
#: 04:00 broadcast set (Toe - 2 h, the edge of its fit interval): the receiver's second epoch
SET_CHANGE = (1590, 352800.0)


def _rate_residual(o, tr, rate):
    """Pseudorange rate minus what the receiver can model: the true geometric range rate,
    the true receiver clock's mean rate, the *broadcast* satellite clock drift and the mean
    rate of the modelled atmosphere (QUIET: no residual errors)."""
    d = lambda x: np.concatenate([np.full((1,) + x.shape[1:], np.nan), np.diff(x, axis=0) * rate])  # noqa: E731
    return (o.pseudorange_rate_mps - tr.range_rate_mps - C_LIGHT * d(tr.rcv_clock_bias_s)[:, None]
            + C_LIGHT * o.sat_clk_drift - d(o.tropo_m - o.iono_m))


@pytest.mark.parametrize("sow0", [SET_CHANGE[1], SET_CHANGE[1] - 10.0], ids=["at-k1", "mid-run"])
def test_pseudorange_rate_is_noise_through_a_broadcast_set_change(eph, sow0):
    """The broadcast orbit and clock jump when the receiver switches sets (cm of clock, dm of
    orbit); the true satellite does not. The rate at the epoch after the switch (k = 1 for the
    paper's 02:00 start) must be at the noise level, not jump / dt (up to 2 m/s)."""
    rate = 10.0
    t = np.arange(0.0, 30.0, 1.0 / rate)
    p0 = earth.geodetic_to_ecef(55.0 * DEG, 37.0 * DEG, 6000.0)
    v = earth.C_n_e(55.0 * DEG, 37.0 * DEG).T @ np.array([120.0, 5.0, 160.0])
    pos, vel = p0 + t[:, None] * v, np.tile(v, (t.size, 1))
    sim = simulate_gnss_with_truth(pos, vel, t, (SET_CHANGE[0], sow0), eph, GnssReceiverConfig(**QUIET),
                                   np.random.default_rng(8))
    o, tr = sim.obs, sim.truth
    k_sw = int(round((SET_CHANGE[1] - sow0) * rate)) + 1  # first epoch on the new sets
    jump = np.abs(o.sat_clk_s[k_sw] - o.sat_clk_s[k_sw - 1]) * C_LIGHT
    assert np.nanmax(jump) > 0.05  # the broadcast really changes here (several cm)
    res = _rate_residual(o, tr, rate)
    z = res / o.sigma_prr_mps
    ok = np.isfinite(z[1:])
    assert ok[k_sw - 1].sum() >= 6
    assert np.nanmax(np.abs(z[k_sw])) < 5.0, res[k_sw]
    assert np.nanmax(np.abs(z[1:][ok])) < 6.0
    # the true satellite is continuous through the switch: its clock's mean rate is the
    # broadcast drift, its range the integral of its range rate
    clk_rate = np.diff(tr.sat_clk_s, axis=0) * rate * C_LIGHT
    drift = 0.5 * (o.sat_clk_drift[1:] + o.sat_clk_drift[:-1]) * C_LIGHT
    assert np.nanmax(np.abs(clk_rate - drift)) < 1e-3  # m/s
    rng_rate = np.diff(tr.range_m, axis=0) * rate - 0.5 * (tr.range_rate_mps[1:] + tr.range_rate_mps[:-1])
    assert np.nanmax(np.abs(rng_rate)) < 1e-3  # m/s


@pytest.mark.parametrize(
    "osc",
    [ge.oscillator_preset("tcxo"), ge.oscillator_preset("ocxo"), ge.OscillatorConfig(0.0, 1e-20, 0.0, "flicker only")],
    ids=lambda o: o.name,
)
def test_oscillator_allan_deviation(osc):
    rng = np.random.default_rng(7)
    dt, n, records = 0.1, 72_000, 8  # 8 records of 2 h
    x = np.array([ge.simulate_oscillator(n, dt, osc, rng).bias_s for _ in range(records)])
    taus = np.array([1.0, 10.0, 100.0])
    ratio = ge.overlapping_allan_deviation(x, dt, taus) / ge.allan_deviation_theory(taus, osc)
    np.testing.assert_allclose(ratio, 1.0, atol=0.15)


def test_flicker_bank_allan_variance_is_flat():
    """Analytic Allan variance of the Gauss-Markov bank vs 2 ln2 h_-1 (no sampling noise)."""
    taus_c, var = ge.flicker_bank(1.0, 0.1, 3600.0)

    def d(tau):  # E[(x(t+tau) - x(t))^2] of one bank member, summed
        return np.sum(2.0 * var * taus_c**2 * (tau / taus_c - 1.0 + np.exp(-tau / taus_c)))

    for tau in (1.0, 10.0, 100.0, 1000.0):
        avar = (4.0 * d(tau) - d(2.0 * tau)) / (2.0 * tau**2)
        assert abs(avar / (2.0 * math.log(2.0)) - 1.0) < 0.02, tau


def test_cycle_slips_reset_lock_count_and_change_the_ambiguity_by_an_integer(eph):
    pos, vel, t = _static(300.0, 10.0)
    cfg = GnssReceiverConfig(slip_rate_hz=0.02)
    sim = simulate_gnss_with_truth(pos, vel, t, GPS0, eph, cfg, np.random.default_rng(2))
    o, tr = sim.obs, sim.truth
    slip = tr.slip
    assert 10 <= slip.sum() <= 100
    assert np.all(o.lock_count[slip] == 0)
    # the carrier phase minus its truth model is the ambiguity, an integer
    model = (
        tr.range_m
        + C_LIGHT * (tr.rcv_clock_bias_s[:, None] - tr.sat_clk_s)
        - tr.iono_m
        + tr.tropo_m
        + tr.shapiro_m
        + tr.multipath_carrier_m
        + tr.noise_carrier_m
    ) / LAM1
    amb = o.carrier_phase_cyc - model
    fin = np.isfinite(amb)
    np.testing.assert_allclose(amb[fin], np.round(amb[fin]), atol=1e-4)
    np.testing.assert_allclose(amb[fin], tr.ambiguity_cyc[fin], atol=1e-4)
    d_amb = np.diff(tr.ambiguity_cyc, axis=0)
    cont = np.isfinite(o.carrier_phase_cyc[1:]) & np.isfinite(o.carrier_phase_cyc[:-1])
    s1 = slip[1:] & cont
    assert np.all(d_amb[s1] != 0) and np.all(d_amb[s1] == np.round(d_amb[s1]))
    assert np.all(d_amb[cont & ~slip[1:]] == 0)
    # between slips the lock count grows by one per epoch
    grow = cont & ~slip[1:]
    assert np.all(o.lock_count[1:][grow] == o.lock_count[:-1][grow] + 1)


def test_broadcast_differs_from_truth_by_broadcast_sized_errors(eph):
    pos, vel, t = _static(120.0, 10.0)
    sim = simulate_gnss_with_truth(pos, vel, t, GPS0, eph, GnssReceiverConfig(), np.random.default_rng(4))
    o, tr = sim.obs, sim.truth
    d_orbit = np.linalg.norm(o.sat_pos_e - tr.sat_pos_e, axis=-1)
    d_clk = np.abs(o.sat_clk_s - tr.sat_clk_s)
    assert 0.2 < np.sqrt(np.nanmean(d_orbit**2)) < 3.0
    assert 0.2e-9 < np.sqrt(np.nanmean(d_clk**2)) < 5e-9
    empty = o.prn < 0
    assert np.all(np.isnan(o.pseudorange_m[empty])) and np.all(np.isnan(o.sat_pos_e[empty]))
    assert np.nanmin(o.elevation) >= 10.0 * DEG
    # truth iono departs from the Klobuchar model by a fraction of it
    rel = (tr.iono_m - o.iono_m) / o.iono_m
    assert 0.03 < np.nanstd(rel) < 0.8
    assert o.mode.shape == o.t.shape and o.mode.dtype.kind == "i"


def test_same_seed_same_arrays_and_other_seed_differs():
    const = NominalConstellation(epoch=GPS0)
    pos, vel, t = _static(60.0, 10.0)
    cfg = GnssReceiverConfig(dual_frequency=True)
    a = simulate_gnss_with_truth(pos, vel, t, GPS0, const, cfg, np.random.default_rng(9))
    b = simulate_gnss_with_truth(pos, vel, t, GPS0, const, cfg, np.random.default_rng(9))
    c = simulate_gnss(pos, vel, t, GPS0, const, cfg, np.random.default_rng(10))
    for name in ("pseudorange_m", "carrier_phase_cyc", "pseudorange_rate_mps", "sat_pos_e", "lock_count", "mode"):
        np.testing.assert_array_equal(getattr(a.obs, name), getattr(b.obs, name))
    np.testing.assert_array_equal(a.l2.pseudorange_m, b.l2.pseudorange_m)
    assert not np.allclose(np.nan_to_num(a.obs.pseudorange_m), np.nan_to_num(c.pseudorange_m))


def test_dual_frequency_ionosphere_scales_with_frequency(eph):
    pos, vel, t = _static(120.0, 10.0)
    cfg = GnssReceiverConfig(dual_frequency=True, **QUIET)
    sim = simulate_gnss_with_truth(pos, vel, t, GPS0, eph, cfg, np.random.default_rng(6))
    o, l2, tr = sim.obs, sim.l2, sim.truth
    gamma = (F_L1 / F_L2) ** 2
    # P2 - P1 = (gamma - 1) (I1 + c TGD) + noise
    d = (l2.pseudorange_m - o.pseudorange_m) / (gamma - 1.0) - C_LIGHT * l2.tgd_s
    ok = np.all(np.isfinite(d), axis=0)
    assert ok.sum() >= 6
    err = np.mean(d[:, ok] - tr.iono_m[:, ok], axis=0)
    noise = np.sqrt(np.mean(o.sigma_pr_m[:, ok] ** 2 + l2.sigma_pr_m[:, ok] ** 2, axis=0)) / (gamma - 1.0)
    assert np.all(np.abs(err) < 4.0 * noise / math.sqrt(240))  # ~240 independent code-noise samples
    assert np.all(np.median(l2.cn0_dbhz[:, ok], axis=0) < np.median(o.cn0_dbhz[:, ok], axis=0))


def test_input_at_a_multiple_of_the_rate_is_decimated():
    const = NominalConstellation(epoch=GPS0)
    pos, vel, t = _static(20.0, 100.0)
    o = simulate_gnss(pos, vel, t, GPS0, const, GnssReceiverConfig(rate_hz=20.0), np.random.default_rng(0))
    np.testing.assert_allclose(np.diff(o.t), 0.05, atol=1e-9)
    assert o.t.size == 400
    with pytest.raises(ValueError, match="1/rate_hz"):
        cfg = GnssReceiverConfig(rate_hz=20.0)
        simulate_gnss(pos[::3], vel[::3], t[::3], GPS0, const, cfg, np.random.default_rng(0))


def test_config_validation():
    with pytest.raises(ValueError, match="rate_hz"):
        GnssReceiverConfig(rate_hz=50.0)
    with pytest.raises(ValueError, match="orbit_error_rac_m"):
        GnssReceiverConfig(orbit_error_rac_m=(1.0, 2.0))
    with pytest.raises(ValueError, match="oscillator.h0"):
        ge.OscillatorConfig(-1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="unknown oscillator preset"):
        ge.oscillator_preset("rubidium-ish")


# ------------------------------------------------------------------ the blocked simulation
def _all_arrays(sim):
    import dataclasses

    out = {}
    for pre, part in (("obs", sim.obs), ("truth", sim.truth), ("l2", sim.l2)):
        if part is not None:
            out.update({f"{pre}.{f.name}": np.asarray(getattr(part, f.name)) for f in dataclasses.fields(part)})
    return out


def _assert_same_arrays(a, b):
    """Equal: integers and flags exactly, floats to a few ulps (bit for bit on the machines we
    use; elsewhere numpy's SIMD functions may round differently, see tests/test_kernels.py)."""
    assert a.keys() == b.keys()
    for k in b:
        x, y = a[k], b[k]
        assert x.shape == y.shape and x.dtype == y.dtype, k
        if x.dtype.kind in "biu":
            np.testing.assert_array_equal(x, y, err_msg=k)
        else:
            np.testing.assert_array_equal(np.isnan(x), np.isnan(y), err_msg=k)
            np.testing.assert_allclose(np.nan_to_num(x, posinf=0, neginf=0), np.nan_to_num(y, posinf=0, neginf=0),
                                       rtol=1e-13, atol=0.0, err_msg=k)


def _manoeuvring(duration, rate, lat=55.0 * DEG, lon=37.0 * DEG, h=6000.0):
    """A 200 m/s flight with a turn and a climb (a nonzero line-of-sight jerk)."""
    t = np.arange(0.0, duration, 1.0 / rate)
    C = earth.C_n_e(lat, lon).T
    psi = 0.6 + 0.02 * np.maximum(t - 40.0, 0.0)
    v_n = np.stack([200.0 * np.cos(psi), 3.0 * np.sin(t / 20.0), 200.0 * np.sin(psi)], axis=-1)
    p_n = np.cumsum(v_n, axis=0) / rate
    pos = earth.geodetic_to_ecef(lat, lon, h) + p_n @ C.T
    return pos, v_n @ C.T, t


class _PlainSource:
    """default_broadcast() behind plain methods (no kernel fast path in the receiver)."""

    def __init__(self, eph):
        self._e = eph
        self.prns, self.iono_alpha, self.iono_beta = eph.prns, eph.iono_alpha, eph.iono_beta

    def sat_state(self, prns, t, week=None):
        return gnss_ref.sat_state(self._e, prns, t, week)

    def select(self, prns, t, week=None):
        return gnss_ref.select(self._e, prns, t, week)

    def tgd(self, prns, t, week=None):
        return self._e.tgd(prns, t, week)


_BLOCK_CASES = {
    # the paper's start on a broadcast set change, a J/S ramp, L1 + L2, a manoeuvre
    "set-change-jammed-dual": dict(gps=SET_CHANGE, dur=240.0, rate=10.0, cfg=dict(dual_frequency=True),
                                   jammer=dict(profile_t_s=(0.0, 60.0, 120.0, 200.0),
                                               profile_js_db=(0.0, 0.0, 45.0, 0.0))),
    # a transmitter that leaves L2 alone (L1 carrier lost and regained), 20 Hz from 100 Hz
    "transmitter-20hz": dict(gps=GPS0, dur=90.0, rate=20.0, input_rate=100.0, cfg=dict(dual_frequency=True),
                             jammer=dict(pos_e=tuple(earth.geodetic_to_ecef(55.3 * DEG, 37.4 * DEG, 100.0)),
                                         eirp_dbw=15.0, affects_l2=False)),
    # circular orbits, 1 Hz, no mask, white multipath, no Shapiro delay
    "nominal-1hz": dict(gps=GPS0, dur=900.0, rate=1.0, nominal=True,
                        cfg=dict(elevation_mask_rad=0.0, multipath_tau_s=0.0, shapiro=False)),
    # a source without the receiver's fast path; a fast-slipping receiver
    "plain-source": dict(gps=SET_CHANGE, dur=120.0, rate=5.0, plain=True, cfg=dict(slip_rate_hz=0.5)),
}


@pytest.mark.parametrize("case", list(_BLOCK_CASES))
def test_blocked_simulation_equals_the_whole_run_reference(eph, monkeypatch, case):
    """simulate_gnss runs in blocks of epochs with numba kernels (candidate nodes only for the
    smooth errors); tests/reference/gnss_receiver.simulate is the whole-run numpy simulation. Small blocks and
    chunks here: many block boundaries, the carried state crosses each."""
    from micronav.simulation import gnss_receiver as gr
    from micronav.simulation.jamming import JammerConfig
    from reference import gnss_receiver as gnss_oracle

    c = _BLOCK_CASES[case]
    monkeypatch.setattr(gr, "_BLOCK_EPOCHS", 97)
    monkeypatch.setattr(gr, "_CHUNK_ROWS", 131)
    pos, vel, t = _manoeuvring(c["dur"], c.get("input_rate", c["rate"]))
    src = NominalConstellation(epoch=c["gps"]) if c.get("nominal") else (_PlainSource(eph) if c.get("plain") else eph)
    cfg = GnssReceiverConfig(rate_hz=c["rate"], **c["cfg"])
    jam = JammerConfig(**c["jammer"]) if "jammer" in c else None
    a = gr._simulate(pos, vel, t, c["gps"], src, cfg, np.random.default_rng(21), jam, True)
    b = gnss_oracle.simulate(pos, vel, t, c["gps"], src, cfg, np.random.default_rng(21), jam, True)
    assert np.sum(b.obs.prn >= 0) > 3 * b.obs.t.size
    _assert_same_arrays(_all_arrays(a), _all_arrays(b))
    # the observations alone (no truth kept) are the same arrays
    o = simulate_gnss(pos, vel, t, c["gps"], src, cfg, np.random.default_rng(21), jam)
    _assert_same_arrays(_all_arrays(type(a)(o, None, None)), _all_arrays(type(a)(b.obs, None, None)))


def test_candidate_nodes_leave_the_arrays_unchanged(eph, monkeypatch):
    """The smooth errors are evaluated only near satellites that may be above the mask; with
    every node a candidate the arrays are the same (a low mask: many rise and set)."""
    from micronav.simulation import gnss_receiver as gr

    pos, vel, t = _manoeuvring(600.0, 10.0)
    cfg = GnssReceiverConfig(elevation_mask_rad=5.0 * DEG, dual_frequency=True)
    gps = (1590, SET_CHANGE[1] + 5 * 3600.0)
    a = _all_arrays(simulate_gnss_with_truth(pos, vel, t, gps, eph, cfg, np.random.default_rng(3)))
    monkeypatch.setattr(gr, "_candidate_nodes", lambda pos_b, *args: np.ones(pos_b.shape[:2], dtype=bool))
    b = _all_arrays(simulate_gnss_with_truth(pos, vel, t, gps, eph, cfg, np.random.default_rng(3)))
    for k in b:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_a_run_shorter_than_two_receiver_epochs_is_refused_with_the_reason(eph):
    pos, vel, t = _manoeuvring(0.05, 200.0)  # 10 samples: one 10 Hz epoch
    with pytest.raises(ValueError, match="at least two epochs"):
        simulate_gnss(pos, vel, t, GPS0, eph, GnssReceiverConfig(rate_hz=10.0), np.random.default_rng(1), None)
