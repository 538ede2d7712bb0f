"""The simulator's twin of a real static GNSS recording (issue 10, item 4; docs/world.md,
"The simulator against real stations").

:func:`simulate_twin` runs micronav's receiver simulation
(:func:`micronav.simulation.gnss_receiver.simulate_gnss_with_truth`, its default error
sources, and with ``hard`` the hard world's GNSS sources, e.g. those of ``paper-1h-hard``)
on the real recording's terms:

* the antenna static at the header's ``APPROX POSITION XYZ``;
* the satellites of the real broadcast file (the simulator's truth orbit and clock are that
  broadcast plus its smooth errors) and the file's Klobuchar coefficients;
* the real file's epochs: the receiver runs at 1 Hz from the first epoch and is sampled at
  the recorded epochs (whole seconds from the first one: the few epochs a receiver tags a
  millisecond late are written at the whole second);
* the recorded signals where and when the real file has them: per satellite and epoch the
  L1 C/A code, carrier, Doppler and C/N0 of the simulation are kept only where the real file
  holds the same observable (``C1``/``L1``/``D1``/``S1``), and the simulated L2 (an L2C-like
  signal) where it holds ``P2``/``L2`` (written under the real codes' RINEX 3 names,
  ``C2W``/``L2W``, so that software reads the twin as it reads the real file). All satellites
  are tracked (24 channels, horizon mask) so that every recorded one is available.

The loss-of-lock indicator of a kept epoch is set when the carrier's lock count reset at any
1 Hz epoch since the previous kept one (a slip or a loss of lock inside the 30 s is a slip
between the two recorded epochs).
"""

from __future__ import annotations

import numpy as np

from micronav.gnss.ephemeris import BroadcastEphemeris
from micronav.gnss.rinex import NavData, ObsData
from micronav.gnss.rinex_writer import ObsGrid, receiver_observables
from micronav.simulation.gnss_atmosphere import GnssHardWorld
from micronav.simulation.gnss_receiver import GnssReceiverConfig, simulate_gnss_with_truth

__all__ = ["simulate_twin", "TWIN_CODES"]

#: real RINEX 2 observable -> (the simulation's RINEX 3 code, the twin's RINEX 3 code)
TWIN_CODES = {"C1": ("C1C", "C1C"), "L1": ("L1C", "L1C"), "D1": ("D1C", "D1C"), "S1": ("S1C", "S1C"),
              "P2": ("C2L", "C2W"), "L2": ("L2L", "L2W")}


def simulate_twin(obs: ObsData, nav: NavData, rng: np.random.Generator,
                  config: GnssReceiverConfig | None = None, hard: GnssHardWorld | None = None) -> ObsGrid:
    """The twin of the real recording ``obs`` (GPS part) with the broadcast file ``nav``
    (module docstring); ``config`` overrides the receiver (its rate is 1 Hz, its channels 24
    and its mask the horizon unless given); ``hard`` the hard world's GNSS sources
    (:mod:`micronav.simulation.gnss_atmosphere`; None: the receiver's defaults only)."""
    pos = np.asarray(obs.approx_pos_e, dtype=float)
    if not (pos.shape == (3,) and np.all(np.isfinite(pos)) and np.linalg.norm(pos) > 6.0e6):
        raise ValueError(f"{obs.path}: no usable APPROX POSITION XYZ in the header ({pos.tolist()}): the twin "
                         "needs the station position")
    if len(obs) < 2:
        raise ValueError(f"{obs.path}: fewer than two epochs")
    w0, s0 = int(obs.week[0]), float(np.round(obs.sow[0]))
    t_rel = (obs.week - w0) * 604800.0 + obs.sow - s0
    k_ep = np.round(t_rel).astype(np.int64)
    if np.any(np.abs(t_rel - k_ep) > 0.05) or np.any(np.diff(k_ep) <= 0):
        raise ValueError(f"{obs.path}: epochs not on whole seconds (the twin samples a 1 Hz receiver)")
    dual = any(c in obs.obs for c in ("P2", "L2"))
    cfg = config or GnssReceiverConfig(rate_hz=1.0, elevation_mask_rad=0.0, n_channels=24, dual_frequency=dual)
    eph = BroadcastEphemeris.from_nav(nav)
    n = int(k_ep[-1]) + 1
    t = np.arange(n, dtype=float)
    sim = simulate_gnss_with_truth(np.tile(pos, (n, 1)), np.zeros((n, 3)), t, (w0, s0), eph, cfg, rng, hard=hard)
    full = receiver_observables(w0, s0, sim.obs, sim.l2)
    sim_prn = np.array([int(s[1:]) for s in full.sats], dtype=np.int64)
    col = {int(p): j for j, p in enumerate(sim_prn)}
    m, s = len(k_ep), len(obs.prn)
    out_obs, out_lli = {}, {}
    for real, (sim_code, twin_code) in TWIN_CODES.items():
        if real not in obs.obs or sim_code not in full.obs:
            continue
        have = np.isfinite(obs.obs[real])
        g = np.full((m, s), np.nan)
        for j, p in enumerate(obs.prn):
            if int(p) in col:
                g[:, j] = full.obs[sim_code][k_ep, col[int(p)]]
        out_obs[twin_code] = np.where(have, g, np.nan)
        if sim_code in full.lli:
            # a reset anywhere in (k_{i-1}, k_i]: the running count of flags, differenced
            flags = np.asarray(full.lli[sim_code], dtype=np.int64) | ~np.isfinite(full.obs[sim_code])
            csum = np.vstack([np.zeros((1, flags.shape[1]), dtype=np.int64), np.cumsum(flags, axis=0)])
            hit = np.zeros((m, flags.shape[1]), dtype=bool)
            hit[1:] = (csum[k_ep[1:] + 1] - csum[k_ep[:-1] + 1]) > 0
            lli = np.zeros((m, s), dtype=np.int8)
            for j, p in enumerate(obs.prn):
                if int(p) in col:
                    lli[:, j] = hit[:, col[int(p)]]
            # the first epoch the twin has this satellite's carrier after a gap: a new lock
            present = np.isfinite(out_obs[twin_code])
            new = present.copy()
            new[1:] &= ~present[:-1]
            new[0] = False
            out_lli[twin_code] = np.where(present & (lli.astype(bool) | new), 1, 0).astype(np.int8)
    sats = tuple(f"G{int(p):02d}" for p in obs.prn)
    keep = [j for j in range(s) if any(np.any(np.isfinite(v[:, j])) for v in out_obs.values())]
    return ObsGrid(week=np.full(m, w0, dtype=np.int64) + ((s0 + k_ep) // 604800).astype(np.int64),
                   sow=(s0 + k_ep) % 604800.0, sats=tuple(sats[j] for j in keep),
                   obs={c: v[:, keep] for c, v in out_obs.items()}, lli={c: v[:, keep] for c, v in out_lli.items()})
