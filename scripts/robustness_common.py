"""Shared set-up of the robustness scripts (docs/robustness.md): a realistic flight of the
scenario's truth side (trajectory, IMU with its full error model, the GNSS receiver
simulator, the radar altimeter), the main filter's configuration, and the NEES of its
position, velocity and attitude against the truth.

Used by ``scripts/fde_table.py``, ``scripts/filter_consistency.py`` and
``benchmarks/bench_main_filter.py``; the same seed gives the same arrays.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from micronav import pipeline
from micronav import scenario as scn_mod
from micronav.core import earth
from micronav.core.rotations import rotvec_to_dcm, small_angle_error
from micronav.core.types import GnssObservations, ImuSamples
from micronav.core.units import DEG
from micronav.estimation import main_filter as mf
from micronav.estimation import strapdown
from micronav.gnss.constellation import NominalConstellation, default_broadcast
from micronav.simulation import altimeter as alt_sim
from micronav.simulation import gnss_receiver as gnss_sim
from micronav.simulation import trajectory as traj_sim
from micronav.simulation.gnss_errors import oscillator_preset
from micronav.simulation.jamming import JammerConfig
from micronav.simulation.terrain import FlatTerrain
from micronav.estimation.terrain_grid import TerrainGrid

L = mf.LAYOUT


@dataclass
class Flight:
    """One simulated flight: the filter's inputs and the truth."""

    scenario: object
    imu: ImuSamples
    gnss: GnssObservations
    alt: object
    nav0: strapdown.NavState
    P0: np.ndarray
    terrain: FlatTerrain
    truth: object
    spec: object
    lever_gnss_b: np.ndarray
    mask_rad: float
    sim_s: float


def _rng(seed: int, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


def simulate(duration_s: float = 600.0, seed: int = 1, scenario: str = "paper-1h", mask_deg: float | None = None,
             jammer: JammerConfig | None = None, overrides: tuple[str, ...] = ()) -> Flight:
    """A flight of ``scenario`` shortened to ``duration_s`` with ``seed`` (truth side as
    :func:`micronav.main_run.run_main_algorithm` builds it; ``mask_deg`` overrides the
    receiver's elevation mask, ``jammer`` adds a jammer)."""
    t0 = time.perf_counter()
    scn = scn_mod.load(scenario, [f"flight.duration_s={duration_s}", f"seed={seed}", *overrides])
    plan, truth, ideal, measured, spec, antenna, sessions = pipeline.simulate_flight(scn)
    g = scn.gnss
    lever_imu = np.array(scn.geometry.imu_lever_m)
    terrain = FlatTerrain(scn.altimeter.terrain_height_m)
    lever_gnss_b = np.array(g.antenna_lever_m) - lever_imu
    ant_pos_e, ant_vel_e = traj_sim.lever_point(truth, lever_gnss_b)
    constellation = default_broadcast() if g.constellation == "broadcast" else NominalConstellation()
    mask = (g.mask_deg if mask_deg is None else mask_deg) * DEG
    rcfg = gnss_sim.GnssReceiverConfig(rate_hz=g.rate_hz, elevation_mask_rad=mask, dual_frequency=g.dual_frequency,
                                       oscillator=oscillator_preset(g.oscillator))
    if jammer is None and scn.jammer.enabled:
        jammer = JammerConfig(profile_t_s=tuple(scn.jammer.profile_t_s), profile_js_db=tuple(scn.jammer.profile_js_db),
                              antijam_gain_db=scn.jammer.antijam_gain_db)
    obs = gnss_sim.simulate_gnss(ant_pos_e, ant_vel_e, truth.t, (g.gps_week, g.gps_sow_s), constellation, rcfg,
                                 _rng(scn.seed, 0, 10), jammer)
    a = scn.altimeter
    acfg = alt_sim.AltimeterConfig(rate_hz=a.rate_hz, bias_m=a.bias_m, k_h=a.height_error_ppm * 1e-6,
                                   k_v=a.speed_error_s, noise_m=a.noise_m)
    alt = alt_sim.simulate_altimeter(truth.pos_e, truth.vel_e, truth.t, acfg, _rng(scn.seed, 0, 11), terrain)
    m = scn.main_filter
    rng0 = _rng(scn.seed, 0, 12)
    C_e_n0 = earth.C_n_e(truth.lat[0], truth.lon[0]).T
    dpos_e = C_e_n0 @ rng0.normal(0.0, m.initial_position_sigma_m, 3)
    dvel_e = C_e_n0 @ rng0.normal(0.0, m.initial_velocity_sigma_mps, 3)
    phi_e = C_e_n0 @ rng0.normal(0.0, m.alignment_sigma_deg * DEG, 3)
    nav0 = strapdown.NavState(truth.pos_e[0] + dpos_e, truth.vel_e[0] + dvel_e, rotvec_to_dcm(-phi_e) @ truth.C_e_b[0])
    P0 = np.diag(np.r_[np.full(3, m.initial_position_sigma_m**2), np.full(3, m.initial_velocity_sigma_mps**2),
                       np.full(3, (m.alignment_sigma_deg * DEG) ** 2)])
    return Flight(scn, measured, obs, alt, nav0, P0, terrain, truth, spec, lever_gnss_b, mask,
                  time.perf_counter() - t0)


def config(flight: Flight, variant: str = "new", **overrides) -> mf.MainFilterConfig:
    """The main filter's configuration for ``flight``:

    * ``"new"``: the filter's defaults (per-channel range-bias states, FDE, pseudorange floor
      0.3 m, rate floor 2 cm/s, DLL-correlation inflation);
    * ``"new_scenario"``: the same with the scenario's floors (``main_filter.pr_floor_m``,
      ``prr_floor_mps``: 2 m and 5 cm/s), what :func:`micronav.main_run.run_main_algorithm`
      passes today;
    * ``"old"``: the configuration before issue 5: the scenario's floors, no range-bias
      states, no FDE, white code noise.
    """
    m = flight.scenario.main_filter
    base = dict(lever_gnss_b=tuple(flight.lever_gnss_b), gate_sigma=m.gate_sigma, elevation_mask_rad=flight.mask_rad)
    if variant == "old":
        base.update(pr_floor_m=m.pr_floor_m, prr_floor_mps=m.prr_floor_mps, range_bias_slots=0, fde=None,
                    pr_noise_corr_s=0.0)
    elif variant == "new_scenario":
        base.update(pr_floor_m=m.pr_floor_m, prr_floor_mps=m.prr_floor_mps)
    elif variant != "new":
        raise ValueError(f"variant must be 'new', 'new_scenario' or 'old', got {variant!r}")
    base.update(overrides)
    return mf.MainFilterConfig.from_imu_spec(flight.spec, **base)


def run(flight: Flight, cfg: mf.MainFilterConfig, gnss: GnssObservations | None = None, imu: ImuSamples | None = None,
        handover_every_s: float | None = 1.0) -> mf.MainFilterResult:
    """Run the filter on the flight (or on faulted copies of its GNSS / IMU)."""
    imu = flight.imu if imu is None else imu
    hand = None
    if handover_every_s:
        hand = np.arange(imu.t[0] + handover_every_s, imu.t[-1] - 1e-6, handover_every_s)
    return mf.run_main_filter(imu, flight.gnss if gnss is None else gnss, flight.alt, flight.nav0, flight.P0, cfg,
                              handover_times=hand, terrain=TerrainGrid.constant(flight.terrain.height_m))


def nees(flight: Flight, res: mf.MainFilterResult) -> dict:
    """NEES of position, velocity and attitude at the handover times (3 dof each), with the
    errors and sigmas in the local normal frame (north, up, east)."""
    tr = flight.truth
    k = np.searchsorted(tr.t, res.handover_t - 1e-9)
    C_n_e = earth.C_n_e(tr.lat[k], tr.lon[k])
    errs = {
        "pos": res.handover_pos_e - tr.pos_e[k],
        "vel": res.handover_vel_e - tr.vel_e[k],
        "att": small_angle_error(res.handover_C_e_b, tr.C_e_b[k]),
    }
    out = {"t": res.handover_t}
    for name, e_e in errs.items():
        blk = L[name]
        P = res.handover_P[:, blk, blk]
        e = np.einsum("kij,kj->ki", C_n_e, e_e)
        Pn = np.einsum("kij,kjl,kml->kim", C_n_e, P, C_n_e)
        out[name] = {"nees": np.einsum("ki,ki->k", e, np.linalg.solve(Pn, e[..., None])[..., 0]),
                     "err": e, "sigma": np.sqrt(np.einsum("kii->ki", Pn))}
    return out


def with_mask(obs: GnssObservations, **arrays) -> GnssObservations:
    """A copy of ``obs`` with some arrays replaced."""
    return dataclasses.replace(obs, **arrays)
