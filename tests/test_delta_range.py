"""The delta range (epoch-to-epoch carrier phase) in the main filter (docs/model.md (M-80)–(M-82),
:mod:`micronav.estimation.measurements.delta_range`): its H row against finite differences of
the predicted measurement, a synthetic flight where the velocity sigma falls to the carrier's
level, the switch off by default (and inert without a carrier), no delta range across a slip,
the fused loop bit-identical to the per-node path, bad config in one line."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from micronav.core import earth, rotations
from micronav.core.sensor_spec import imu_preset
from micronav.core.types import GnssObservations, ImuSamples
from micronav.core.units import C_LIGHT
from micronav.estimation import main_filter as mf
from micronav.estimation import measurements
from micronav.estimation import strapdown
from micronav.estimation.measurements.carrier_phase import LAMBDA_L1
from micronav.estimation.measurements.delta_range import DeltaRangeModel

from test_main_filter import CORE, LEVER_GNSS, P0_NAV, _constellation, _line_truth, _observations

L = mf.LAYOUT
D = 0.1


# ----------------------------------------------------------------------------- the row
def _geometry(seed=5):
    """Truth at two epochs D apart: a climbing, turning antenna (lever 5 m) and moving satellites."""
    rng = np.random.default_rng(seed)
    pos1 = earth.geodetic_to_ecef(0.9, 0.6, 5000.0)
    vel = np.array([120.0, -80.0, 60.0])
    acc = np.array([2.0, -1.0, 3.0])
    pos0 = pos1 - vel * D + 0.5 * acc * D**2
    C1 = earth.C_n_e(0.9, 0.6).T @ rotations.euler_to_C_b_n(0.4, 0.1, -0.3).T
    C0 = rotations.rotvec_to_dcm(np.array([0.0, 0.02, 0.05]) * D) @ C1  # turning at ~3 deg/s
    sats = _constellation(pos1, 6, seed=seed)
    lever = LEVER_GNSS * 5.0
    clk0, clk1 = 3.0e4, 3.0e4 + 14.0
    obs = _observations(np.array([0.0, D]), np.stack([pos0 + C0 @ lever, pos1 + C1 @ lever]),
                        np.tile(vel, (2, 1)), np.array([clk0, clk1]), np.zeros(2), sats, 0.5, 0.05)
    rho = np.linalg.norm(np.stack([pos0 + C0 @ lever, pos1 + C1 @ lever])[:, None, :] - obs.sat_pos_e, axis=-1)
    phase_m = rho + np.array([clk0, clk1])[:, None] - C_LIGHT * obs.sat_clk_s - obs.iono_m + obs.tropo_m
    n_amb = rng.integers(-10**6, 10**6, phase_m.shape[1])
    obs = dataclasses.replace(obs, carrier_phase_cyc=phase_m / LAMBDA_L1 + n_amb,
                              lock_count=np.tile(np.array([[10], [11]]), (1, phase_m.shape[1])))
    return dict(pos0=pos0, pos1=pos1, vel=vel, C0=C0, C1=C1, clk0=clk0, clk1=clk1, obs=obs, lever=lever)


def _innovation(g, model, dx):
    """y = h(x_hat) - z with the state at epoch 1 in error by ``dx`` (estimated minus true), the
    previous epoch's estimate in error as the error dynamics carry it back over D:
    position dr - D dv, the same attitude error, clock bias prev in error by its own state."""
    Cerr = rotations.rotvec_to_dcm(-dx[L.att])  # C_hat = (I - [phi x]) C
    nav0 = mf.NavContext(g["pos0"] + dx[L.pos] - D * dx[L.vel], g["vel"], Cerr @ g["C0"], np.zeros(3),
                         g["clk0"], 0.0, 0.0)
    prev = model.record(nav0, g["obs"], 0)
    nav1 = mf.NavContext(g["pos1"] + dx[L.pos], g["vel"] + dx[L.vel], Cerr @ g["C1"], np.zeros(3),
                         g["clk1"] + dx[L.clock_bias][0], 0.0, 0.0, g["clk0"] + dx[L.clock_bias_prev][0], D)
    return model.linearize_epoch(nav1, g["obs"], 1, prev)


_STEP = {"pos": 10.0, "vel": 0.1, "att": 1e-3, "clock_bias": 10.0, "clock_bias_prev": 10.0}


def test_delta_range_row_matches_finite_differences_of_the_prediction():
    g = _geometry()
    model = DeltaRangeModel(L, g["lever"], floor_m=1e-3)
    lin = _innovation(g, model, np.zeros(L.n))
    assert lin is not None and len(lin.y) == 6
    # at the truth the noise-free delta ranges are predicted to the rounding of 2e7 m ranges
    np.testing.assert_allclose(lin.y, 0.0, atol=2e-7)
    H_fd = np.zeros_like(lin.H)
    atol = np.full(L.n, 1e-12)
    for name, step in _STEP.items():
        for i in range(L[name].stop - L[name].start):
            dx = np.zeros(L.n)
            dx[L[name].start + i] = step
            H_fd[:, L[name].start + i] = (_innovation(g, model, dx).y - _innovation(g, model, -dx).y) / (2 * step)
            atol[L[name].start + i] = 1e-8 / step  # two 2e7 m ranges round at ~4e-9 m each
    assert np.all(np.abs(lin.H - H_fd) <= atol + 1e-6 * np.abs(H_fd)), np.max(np.abs(lin.H - H_fd) / atol)
    # what the row is made of: D u on velocity, the change of u on position, the clock change
    np.testing.assert_allclose(np.linalg.norm(lin.H[:, L.vel], axis=1), D, rtol=1e-12)
    assert 1e-7 < np.abs(lin.H[:, L.pos]).max() < 1e-4
    assert np.abs(lin.H[:, L.att]).max() > 1e-3  # the lever turning over the epoch
    np.testing.assert_array_equal(lin.H[:, L.clock_bias.start], 1.0)
    np.testing.assert_array_equal(lin.H[:, L.clock_bias_prev.start], -1.0)
    # noise (M-82): the receiver's rate sigma times D (two phase readings) and the floor
    s = 1.0 / np.sin(np.maximum(g["obs"].elevation[1], 10.0 * np.pi / 180.0))
    np.testing.assert_allclose(lin.R, (0.05 * D) ** 2 + (1e-3 * s) ** 2)
    assert measurements.registered("delta_range").group == measurements.GROUP_AFTER_FDE


def test_no_delta_range_across_a_slip_or_a_new_satellite():
    g = _geometry()
    model = DeltaRangeModel(L, g["lever"])
    obs = g["obs"]
    lock = obs.lock_count.copy()
    lock[1, 2] = 0          # slip: lock count restarted
    lock[1, 4] = 3          # re-acquired between the epochs (count smaller than before)
    prn = obs.prn.copy()
    prn[1, 5] = 31          # another satellite on the channel
    phase = obs.carrier_phase_cyc.copy()
    phase[1, 0] = np.nan    # carrier lost
    g["obs"] = dataclasses.replace(obs, lock_count=lock, prn=prn, carrier_phase_cyc=phase)
    lin = _innovation(g, model, np.zeros(L.n))
    np.testing.assert_array_equal(lin.channel, [1, 3])
    # a new broadcast set between the epochs: the satellite moves by 5 cm, or its clock by 2 cm
    sp, clk = obs.sat_pos_e.copy(), obs.sat_clk_s.copy()
    sp[1, 1] += np.array([0.03, -0.04, 0.0])
    clk[1, 3] += 0.02 / C_LIGHT
    g["obs"] = dataclasses.replace(g["obs"], sat_pos_e=sp, sat_clk_s=clk)
    assert _innovation(g, model, np.zeros(L.n)) is None
    # 5 mm: taken for the same set
    g["obs"] = dataclasses.replace(g["obs"], sat_pos_e=obs.sat_pos_e + (sp - obs.sat_pos_e) * 0.1, sat_clk_s=obs.sat_clk_s)
    np.testing.assert_array_equal(_innovation(g, model, np.zeros(L.n)).channel, [1, 3])


# ----------------------------------------------------------------------------- in the filter
def _carrier_case(duration=90.0, seed=7, sigma_phi_m=5e-4):
    """A straight line at 10 Hz, 8 satellites, white code, rate and carrier noise (the carrier
    noise of sigma_phi per reading: the delta range's is sqrt(2) sigma_phi), an IMU with noise."""
    t, pos, vel, C, imu = _line_truth(duration)
    rng = np.random.default_rng(seed)
    spec = imu_preset("navigation")
    n, dt = len(imu), 1.0 / 200.0
    imu = ImuSamples(t, imu.dtheta_b + spec.gyro.arw_rad_rts * math.sqrt(dt) * rng.standard_normal((n, 3)),
                     imu.dvel_b + spec.accel.vrw_mps_rts * math.sqrt(dt) * rng.standard_normal((n, 3)))
    sats = _constellation(pos[0], 8, seed=seed)
    idx = np.arange(0, len(t), 20)
    clk = 3.0e4 + 2.0 * t[idx]
    ant = pos[idx] + C @ LEVER_GNSS
    sig_prr = math.sqrt(2.0) * sigma_phi_m / D
    obs = _observations(t[idx], ant, vel[idx], clk, np.full(len(idx), 2.0), sats, 0.5, sig_prr, rng)
    rho = np.linalg.norm(ant[:, None, :] - obs.sat_pos_e, axis=-1)
    phase_m = rho + clk[:, None] - C_LIGHT * obs.sat_clk_s - obs.iono_m + obs.tropo_m
    phase_m = phase_m + sigma_phi_m * rng.standard_normal(phase_m.shape)
    amb = rng.integers(-10**6, 10**6, phase_m.shape[1])
    obs = dataclasses.replace(obs, carrier_phase_cyc=phase_m / LAMBDA_L1 + amb,
                              lock_count=np.tile(np.arange(len(idx))[:, None], (1, phase_m.shape[1])))
    cfg = mf.MainFilterConfig.from_imu_spec(spec, lever_gnss_b=tuple(LEVER_GNSS), **CORE)
    nav0 = strapdown.NavState(pos[0] + np.array([1.0, -1.0, 0.5]), vel[0] + 0.02, C)
    return dict(t=t, pos=pos, vel=vel, C=C, imu=imu, obs=obs, cfg=cfg, nav0=nav0, sig_prr=sig_prr)


def _run(c, obs=None, **cfg):
    return mf.run_main_filter(c["imu"], c["obs"] if obs is None else obs, None, c["nav0"], P0_NAV,
                              dataclasses.replace(c["cfg"], **cfg), clock=(3.0e4, 2.0), handover_times=[30.0, 60.0])


@pytest.fixture(scope="module")
def carrier():
    c = _carrier_case()
    return c, _run(c), _run(c, delta_range=True, delta_range_floor_m=0.0)


def test_velocity_sigma_falls_to_the_carriers_level(carrier):
    c, off, on = carrier
    late = off.epoch_t > 30.0
    # the carrier's level: one epoch of eight delta ranges, each sqrt(2) sigma_phi / D = 7.1 mm/s
    # as a rate, fixes the velocity to about 7.1 / sqrt(8) = 2.5 mm/s per axis; the rates with
    # their 2 cm/s floor (21 mm/s each) cannot reach it, the delta ranges go below it by filtering
    level = c["sig_prr"] / math.sqrt(8.0)
    s_off = np.median(off.sigma[late][:, L.vel], axis=0)
    s_on = np.median(on.sigma[late][:, L.vel], axis=0)
    assert np.all(s_off > level) and np.all(s_on < level), (s_off, s_on, level)
    assert np.all(s_on < 0.5 * s_off), (s_off, s_on)
    # and the sigma is honest: the error is not larger than it says (white-noise rows of an
    # MA(1) error are pessimistic, so the ratio is below 1, not above 1.5)
    k = np.rint(on.t * 200.0).astype(int)
    err = on.vel_e - c["vel"][k]
    e_ep = err[on.epoch_node][late]
    ratio = np.sqrt(np.mean((e_ep / on.sigma[late][:, L.vel]) ** 2, axis=0))
    assert np.all(ratio < 1.5), ratio
    e_off = (off.vel_e - c["vel"][k])[off.epoch_node][late]
    assert np.sqrt(np.mean(e_ep**2)) < np.sqrt(np.mean(e_off**2)), (np.sqrt(np.mean(e_ep**2)), np.sqrt(np.mean(e_off**2)))
    # the delta ranges replace the rates (one per channel), and fit their sigma
    assert on.prr_used[late].min() == 8 and on.prr_rejected.sum() == 0
    assert 0.3 < on.nis_prr[late].sum() / on.prr_used[late].sum() < 1.5


def test_off_by_default_and_inert_without_a_carrier(carrier):
    c, off, _ = carrier
    assert mf.MainFilterConfig.from_imu_spec(imu_preset("navigation")).delta_range is False
    nocarrier = dataclasses.replace(c["obs"], carrier_phase_cyc=np.full(c["obs"].prn.shape, np.nan))
    a, b = _run(c, obs=nocarrier), _run(c, obs=nocarrier, delta_range=True)
    for f in ("pos_e", "vel_e", "C_e_b", "sigma", "nis", "handover_P"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
    # with the carrier but the switch off, the carrier does not matter
    assert np.array_equal(off.vel_e, a.vel_e) and np.array_equal(off.sigma, a.sigma)


def test_a_slip_breaks_the_delta_range_of_its_channel_only(carrier):
    c, _, on = carrier
    obs = c["obs"]
    k = int(np.searchsorted(obs.t, 45.0))
    phase, lock = obs.carrier_phase_cyc.copy(), obs.lock_count.copy()
    phase[k:, 3] += 7.0                       # the ambiguity jumps by 7 cycles (1.3 m)
    lock[k:, 3] = np.arange(len(obs.t) - k)   # and the lock count restarts
    res = _run(c, obs=dataclasses.replace(obs, carrier_phase_cyc=phase, lock_count=lock),
               delta_range=True, delta_range_floor_m=0.0)
    e = np.flatnonzero(np.isclose(res.epoch_t, obs.t[k], atol=1e-6))[0]
    # at the slip the channel has neither a delta range nor its (carrier-derived) rate; the next
    # epoch's delta range starts from the new ambiguity; none is rejected (one across the
    # 1.3 m jump would be)
    assert res.prr_used[e] == 7 and res.prr_discarded[e] == 1
    assert res.prr_used[e + 1] == 8
    assert res.prr_rejected.sum() == 0
    assert [ev[1] for ev in res.events.of_kind("cycle_slip")] == ["cycle_slip"]
    kk = np.rint(res.t * 200.0).astype(int)
    assert np.abs(res.vel_e - c["vel"][kk])[res.t > 30.0].max() < 5e-3


def test_fused_loop_is_bit_identical_to_the_per_node_path(carrier):
    from reference import estimation as oracle

    c, _, on = carrier
    cfg = dataclasses.replace(c["cfg"], delta_range=True, delta_range_floor_m=0.0)
    plain = oracle.run_main_filter_reference(c["imu"], c["obs"], None, c["nav0"], P0_NAV, cfg, clock=(3.0e4, 2.0),
                                             handover_times=[30.0, 60.0], filter_cls=mf.MainFilter)
    for f in dataclasses.fields(on):
        x, y = getattr(on, f.name), getattr(plain, f.name)
        if isinstance(x, np.ndarray):
            assert np.array_equal(x, y, equal_nan=True), f.name


def test_bad_delta_range_config_is_one_line():
    with pytest.raises(ValueError, match=r"^MainFilterConfig.delta_range_floor_m must be finite and >= 0, got -1"):
        mf.MainFilterConfig.from_imu_spec(imu_preset("navigation"), delta_range_floor_m=-1.0)
    from micronav import scenario

    with pytest.raises(scenario.ScenarioError) as ei:
        scenario.load("paper-1h", ["main_filter.delta_range_floor_m=-1"])
    msg = str(ei.value)
    assert "delta_range_floor_m" in msg and "\n" not in msg.strip()
