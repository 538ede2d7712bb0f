"""Inter-system-bias states of the main filter (docs/model.md (M-77)-(M-79); issue 13 item 3):
a constant bias of a second system's pseudoranges is recovered, the position is not pulled
by it, one system alone adds no state, and the per-node walk that carries the biases is the
compiled loop's arithmetic (bit for bit on GPS alone)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from micronav.core.sensor_spec import imu_preset
from micronav.estimation import main_filter as mf
from micronav.estimation.main_filter import driver
from micronav.estimation.main_filter.filter import MainFilter

from test_main_filter import CORE, LEVER_GNSS, P0_NAV, _constellation, _line_truth, _nav0, _observations

#: Galileo's inter-system bias of the synthetic receiver, m (a receiver's GPS-Galileo bias is
#: a few to tens of ns)
ISB_E_M = 23.7


def _two_systems(duration=120.0, n_sat=12, isb_m=ISB_E_M, seed=3):
    """The noise-free straight-line case of tests/test_main_filter.py with the second half of
    the satellites Galileo (PRN codes 201...) whose pseudoranges carry ``isb_m``."""
    t, pos, vel, C, imu = _line_truth(duration)
    sats = _constellation(pos[0], n_sat, seed)
    idx = np.arange(0, len(t), 20)  # 10 Hz
    ant = pos[idx] + C @ LEVER_GNSS
    clk_b = 3.0e4 + 2.0 * t[idx]
    obs = _observations(t[idx], ant, vel[idx], clk_b, np.full(len(idx), 2.0), sats, 0.5, 0.02)
    half = n_sat // 2
    prn = obs.prn.copy()
    prn[:, half:] = 200 + np.arange(1, n_sat - half + 1)
    pr = obs.pseudorange_m.copy()
    pr[:, half:] += isb_m
    return t, pos, vel, C, imu, dataclasses.replace(obs, prn=prn, pseudorange_m=pr)


def _cfg(**kw):
    return mf.MainFilterConfig.from_imu_spec(imu_preset("navigation"), lever_gnss_b=tuple(LEVER_GNSS),
                                             **{**CORE, **kw})


def _nav_start(pos, vel, C):
    return _nav0(pos[0], vel[0], C, np.array([2.0, -1.5, 1.0]), np.array([0.05, 0.0, -0.05]), np.full(3, 2e-4))


def test_a_constant_inter_system_bias_is_recovered():
    t, pos, vel, C, imu, obs = _two_systems()
    res = mf.run_main_filter(imu, obs, None, _nav_start(pos, vel, C), P0_NAV, _cfg())
    assert res.isb_systems == (2,) and res.isb_m.shape == (len(res.epoch_t), 1)
    # from the first epoch's medians (M-79), then the updates: the known value to centimetres
    assert abs(res.isb_m[0, 0] - ISB_E_M) < 3.0
    assert abs(res.isb_m[-1, 0] - ISB_E_M) < 0.02, res.isb_m[-1, 0]
    err = np.linalg.norm(res.pos_e - pos[::2], axis=1)
    assert err[res.t >= 10.0].max() < 0.1, err[res.t >= 10.0].max()
    assert abs(res.clock_bias_m[-1] - (3.0e4 + 2.0 * res.epoch_t[-1])) < 0.05
    assert res.rejected_total == 0 and res.pr_used.min() == 12 and res.prr_used[1:].min() == 12


def test_without_the_state_the_bias_pulls_the_position():
    """The same observations with every satellite taken as GPS (no state): the 23.7 m that half
    the satellites carry goes into the position -- what the state is there for."""
    t, pos, vel, C, imu, obs = _two_systems()
    gps = dataclasses.replace(obs, prn=np.tile(np.arange(1, 13), (len(obs.t), 1)))
    res = mf.run_main_filter(imu, gps, None, _nav_start(pos, vel, C), P0_NAV, _cfg(gate_nsigma=np.inf))
    assert res.isb_systems == ()
    err = np.linalg.norm(res.pos_e - pos[::2], axis=1)
    assert err[res.t >= 10.0].mean() > 2.0


def test_one_system_has_no_inter_system_bias_state():
    t, pos, vel, C, imu, obs = _two_systems(isb_m=0.0)
    only_e = dataclasses.replace(obs, prn=np.tile(np.arange(201, 213), (len(obs.t), 1)))  # Galileo alone
    assert driver.inter_system_biases(only_e) == ()
    gps = dataclasses.replace(obs, prn=np.tile(np.arange(1, 13), (len(obs.t), 1)))
    res = mf.run_main_filter(imu, gps, None, _nav_start(pos, vel, C), P0_NAV, _cfg())
    assert res.isb_systems == () and res.isb_m.shape == (len(res.epoch_t), 0)
    # GLONASS, BeiDou and QZSS beside GPS: three states, in the order of the systems
    prn = np.tile(np.arange(1, 13), (len(obs.t), 1))
    prn[:, 3:6] += 100
    prn[:, 6:9] += 300
    prn[:, 9:] += 400
    prn[0, :] = -1  # an empty epoch changes nothing
    assert driver.inter_system_biases(dataclasses.replace(obs, prn=prn)) == (1, 3, 4)
    with pytest.raises(ValueError, match="GnssObservations.prn"):
        driver.inter_system_biases(dataclasses.replace(obs, prn=obs.prn + 800))


@pytest.mark.parametrize("slots", [0, 12])
def test_the_per_node_walk_is_the_compiled_loop_on_gps_alone(slots):
    """:func:`driver.walk_nodes` (what runs with inter-system biases) gives the compiled
    loop's results to the bit on GPS alone, with and without range-bias slots."""
    t, pos, vel, C, imu, obs = _two_systems(duration=60.0, isb_m=0.0)
    gps = dataclasses.replace(obs, prn=np.tile(np.arange(1, 13), (len(obs.t), 1)))
    cfg = _cfg(range_bias_slots=slots)
    P0 = mf.initial_covariance(cfg, P0_NAV)
    nav0 = _nav_start(pos, vel, C)
    a = mf.run_main_filter(imu, gps, None, nav0, P0, cfg, handover_times=[30.0])
    b = driver._run(imu, gps, None, nav0, P0, cfg, [30.0], None, None, None, None, MainFilter, driver.walk_nodes)
    for name in ("pos_e", "vel_e", "C_e_b", "clock_bias_m", "sigma", "nis", "handover_P", "range_bias_m"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
