"""Jamming and the receiver's tracking modes, truth side (docs/model.md §5.5, (M-28)).

The paper (docs/model.md §5.5) models jamming as "a loss of C/N0 with the resulting noise growth, loss of
carrier tracking, and loss of lock", with a jammer direction finder and a controlled-pattern
(phased-array) antenna on board. Here:

* the jammer is a source of given EIRP at an ECEF position (J/S from the free-space path
  loss and the antenna gain toward it), or a J/S profile over time (:class:`JammerConfig`);
* the controlled-pattern antenna's nulling toward the jammer is one number, the anti-jam
  gain (dB) by which it lowers J relative to S;
* the effective C/N0 (P. W. Ward, "GPS receiver RF interference monitoring, mitigation,
  and analysis techniques", NAVIGATION 41(4), 1994; Kaplan & Hegarty 2006, the interference
  chapter) is::

      (C/N0)_eff = -10 log10( 10^(-(C/N0)/10) + (J/S) / (Q R_c) )

  with ``Q`` the spectral separation factor (1 narrowband, 1.5 matched-spectrum, 2 wideband
  Gaussian noise, the default) and ``R_c`` the chip rate (1.023e6 chip/s for C/A: a noise
  jammer at J/S = x dB leaves about 63 - x dB-Hz);
* every channel then runs the tracking state machine :func:`track_channels`.

Receiver modes
--------------
Per channel (and, summarised, per epoch):

====  ===================  ==========================================================
code  name                 what the channel delivers
====  ===================  ==========================================================
0     ``MODE_FULL``        code and carrier tracking: pseudorange, carrier phase, and
                           the PLL (carrier) pseudorange rate
1     ``MODE_NO_CARRIER``  carrier phase lost (C/N0 below the PLL threshold, or the
                           PLL's 3-sigma jitter + dynamic stress above 45 deg):
                           pseudorange and a coarser FLL pseudorange rate; carrier NaN
2     ``MODE_NO_TRACK``    code lost (C/N0 below the DLL threshold) or not yet
                           acquired: nothing (measurements and C/N0 NaN)
====  ===================  ==========================================================

Transitions: a channel in mode 0 drops to 1 as soon as C/N0 < ``pll_threshold_dbhz`` or the
loop is overstressed, and any channel drops to 2 as soon as C/N0 < ``dll_threshold_dbhz``.
A channel in mode 2 returns to 1 once C/N0 >= ``dll_threshold_dbhz + hysteresis_db`` has held
for ``code_reacq_s``; in mode 1 it returns to 0 once C/N0 >= ``pll_threshold_dbhz +
hysteresis_db`` (and the loop is not overstressed) has held for ``carrier_reacq_s``. A
satellite that enters a channel during the run (it rose above the mask) starts in mode 2 and
is acquired the same way. At the first epoch the receiver is assumed to be already tracking:
each channel starts in the best mode its C/N0 allows.

The epoch mode is the best mode held by at least ``min_channels`` (default 4) channels: 0
when at least 4 channels have carrier, 1 when at least 4 have code, else 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from micronav.core.earth import C_n_e, ecef_to_geodetic
from micronav.core.units import C_LIGHT
from micronav.gnss.models import F_L1
from micronav.simulation import _gnss_kernels as _gk

__all__ = [
    "MODE_FULL",
    "MODE_NO_CARRIER",
    "MODE_NO_TRACK",
    "CA_CHIP_RATE",
    "AntennaPattern",
    "JammerConfig",
    "TrackingConfig",
    "free_space_path_loss_db",
    "effective_cn0_dbhz",
    "jammer_to_signal_db",
    "track_channels",
    "ChannelTracker",
    "epoch_mode",
]

MODE_FULL = 0
MODE_NO_CARRIER = 1
MODE_NO_TRACK = 2

#: C/A (and L2C composite) chip rate, chip/s
CA_CHIP_RATE = 1.023e6


def free_space_path_loss_db(distance_m, freq_hz: float):
    """Free-space path loss ``20 log10(4 pi d f / c)``, dB."""
    return 20.0 * np.log10(4.0 * math.pi * np.asarray(distance_m, dtype=float) * freq_hz / C_LIGHT)


def effective_cn0_dbhz(cn0_dbhz, js_db, q_factor: float = 2.0, chip_rate: float = CA_CHIP_RATE):
    """Effective C/N0 under interference, dB-Hz (Ward 1994; module docstring).

    ``-10 log10(10^(-cn0/10) + 10^(js/10) / (Q R_c))``; ``js_db = -inf`` leaves ``cn0``.
    """
    cn0 = np.asarray(cn0_dbhz, dtype=float)
    js = np.asarray(js_db, dtype=float)
    return -10.0 * np.log10(10.0 ** (-cn0 / 10.0) + 10.0 ** (js / 10.0) / (q_factor * chip_rate))


@dataclass(frozen=True)
class AntennaPattern:
    """Gain of the (upward-looking) GNSS antenna versus elevation, dBic.

    Above the horizon ``g = zenith + (horizon - zenith)(1 - sin el)^2`` (a patch-like
    roll-off: +3 dBic at zenith, -1.4 dBic at 15 deg, -5 dBic at the horizon by default);
    below it ``g = horizon + (nadir - horizon) sin(-el)``, reaching ``nadir_dbic`` straight
    down (the airframe shadows the lower hemisphere). The antenna's axis is the local
    vertical: attitude is not modelled.
    """

    zenith_dbic: float = 3.0
    horizon_dbic: float = -5.0
    nadir_dbic: float = -20.0

    def gain_db(self, elevation):
        el = np.asarray(elevation, dtype=float)
        s = np.sin(el)
        above = self.zenith_dbic + (self.horizon_dbic - self.zenith_dbic) * (1.0 - s) ** 2
        below = self.horizon_dbic + (self.nadir_dbic - self.horizon_dbic) * (-s)
        return np.where(el >= 0.0, above, below)


@dataclass(frozen=True)
class JammerConfig:
    """A jammer (docs/model.md §5.5, (M-28)): either a transmitter or a prescribed J/S profile.

    Attributes
    ----------
    pos_e : tuple of 3 floats, optional
        ECEF position of a static transmitter, m.
    eirp_dbw : float
        Its effective isotropic radiated power in the GNSS band, dBW (default 10 dBW = 10 W).
    profile_t_s, profile_js_db : tuple of floats, optional
        Instead of a transmitter: J/S (dB) at the antenna output versus time (s, the time
        base of the simulation's ``t``), linearly interpolated and held beyond its ends. It is referenced to a
        satellite signal received with 0 dBic gain; each channel's J/S is this minus its own
        antenna gain toward the satellite (and minus ``antijam_gain_db``).
    antijam_gain_db : float
        Nulling of the controlled-pattern antenna toward the jammer, dB (default 0: none).
    q_factor : float
        Spectral separation factor Q (default 2: wideband Gaussian noise).
    affects_l2 : bool
        Whether the jammer also covers L2 (default True: a broadband jammer).
    """

    pos_e: tuple[float, float, float] | None = None
    eirp_dbw: float = 10.0
    profile_t_s: tuple[float, ...] | None = None
    profile_js_db: tuple[float, ...] | None = None
    antijam_gain_db: float = 0.0
    q_factor: float = 2.0
    affects_l2: bool = True

    def __post_init__(self) -> None:
        has_tx = self.pos_e is not None
        has_prof = self.profile_t_s is not None or self.profile_js_db is not None
        if has_tx == has_prof:
            raise ValueError(
                "JammerConfig needs exactly one of pos_e (a transmitter) or profile_t_s/profile_js_db (a J/S profile)"
            )
        if has_tx:
            p = tuple(float(v) for v in self.pos_e)
            if len(p) != 3 or not all(math.isfinite(v) for v in p):
                raise ValueError(f"jammer.pos_e must be 3 finite ECEF coordinates, m; got {self.pos_e!r}")
            object.__setattr__(self, "pos_e", p)
        else:
            if self.profile_t_s is None or self.profile_js_db is None:
                raise ValueError("a J/S profile needs both profile_t_s and profile_js_db")
            ts = tuple(float(v) for v in self.profile_t_s)
            js = tuple(float(v) for v in self.profile_js_db)
            if len(ts) != len(js) or len(ts) < 1 or np.any(np.diff(ts) < 0.0):
                raise ValueError("profile_t_s must be non-decreasing and as long as profile_js_db")
            object.__setattr__(self, "profile_t_s", ts)
            object.__setattr__(self, "profile_js_db", js)
        if not self.q_factor > 0.0:
            raise ValueError(f"jammer.q_factor must be > 0, got {self.q_factor!r}")


def jammer_to_signal_db(
    jammer: JammerConfig,
    t,
    antenna_pos_e,
    sat_gain_db,
    signal_power_dbw: float,
    pattern: AntennaPattern,
    freq_hz: float = F_L1,
):
    """J/S per epoch and channel, dB, at the correlator input (after nulling).

    Parameters
    ----------
    jammer : JammerConfig
    t : array_like (M,)
        Epoch times, s, in the time base of the profile.
    antenna_pos_e : array_like (M, 3)
        Receiver antenna ECEF position, m (for a transmitter).
    sat_gain_db : array_like (M, S)
        Receiver antenna gain toward each satellite, dBic.
    signal_power_dbw : float
        Received satellite signal power for a 0 dBic antenna, dBW.
    pattern : AntennaPattern
        For the gain toward the jammer.
    freq_hz : float
        Carrier frequency (path loss).

    Returns
    -------
    ndarray (M, S)
    """
    sat_gain_db = np.asarray(sat_gain_db, dtype=float)
    if jammer.pos_e is None:
        js_ref = np.interp(np.asarray(t, dtype=float), jammer.profile_t_s, jammer.profile_js_db)
        js = js_ref[:, None] - sat_gain_db
    else:
        r = np.asarray(antenna_pos_e, dtype=float)
        d_e = np.asarray(jammer.pos_e) - r
        dist = np.linalg.norm(d_e, axis=-1)
        lat, lon, _ = ecef_to_geodetic(r)
        up = C_n_e(lat, lon)[..., 1, :]
        el_j = np.arcsin(np.clip(np.einsum("ki,ki->k", up, d_e) / np.maximum(dist, 1e-3), -1.0, 1.0))
        j_dbw = jammer.eirp_dbw - free_space_path_loss_db(np.maximum(dist, 1.0), freq_hz) + pattern.gain_db(el_j)
        js = j_dbw[:, None] - (signal_power_dbw + sat_gain_db)
    return js - jammer.antijam_gain_db


@dataclass(frozen=True)
class TrackingConfig:
    """Thresholds of the tracking state machine (module docstring), dB-Hz and s.

    Defaults: PLL threshold 26 dB-Hz (a 15 Hz Costas loop with 20 ms integration reaches the
    15 deg 1-sigma rule of thumb near 25 dB-Hz, Kaplan & Hegarty 5.6), DLL threshold 20 dB-Hz,
    3 dB hysteresis, carrier re-lock after 1 s, code reacquisition after 2 s (a hot start
    aided by the navigation solution).
    """

    pll_threshold_dbhz: float = 26.0
    dll_threshold_dbhz: float = 20.0
    hysteresis_db: float = 3.0
    carrier_reacq_s: float = 1.0
    code_reacq_s: float = 2.0
    min_channels: int = 4

    def __post_init__(self) -> None:
        if not self.pll_threshold_dbhz >= self.dll_threshold_dbhz:
            raise ValueError(
                f"tracking.pll_threshold_dbhz ({self.pll_threshold_dbhz}) must be >= "
                f"dll_threshold_dbhz ({self.dll_threshold_dbhz})"
            )
        for key in ("hysteresis_db", "carrier_reacq_s", "code_reacq_s"):
            if not getattr(self, key) >= 0.0:
                raise ValueError(f"tracking.{key} must be >= 0, got {getattr(self, key)!r}")
        if self.min_channels < 1:
            raise ValueError(f"tracking.min_channels must be >= 1, got {self.min_channels!r}")


def _tracking_thresholds(dt: float, cfg: TrackingConfig):
    """(dll, pll, dll_good, pll_good, n_code, n_carr) of the state machine, as
    the numpy oracle (tests/reference/simulation.py) forms them."""
    n_code = int(math.ceil(cfg.code_reacq_s / dt - 1e-9))
    n_carr = int(math.ceil(cfg.carrier_reacq_s / dt - 1e-9))
    return (float(cfg.dll_threshold_dbhz), float(cfg.pll_threshold_dbhz),
            float(cfg.dll_threshold_dbhz + cfg.hysteresis_db), float(cfg.pll_threshold_dbhz + cfg.hysteresis_db),
            n_code, n_carr)


class ChannelTracker:
    """:func:`track_channels` a block of epochs at a time: ``step(cn0, carrier_ok, new_sat)``
    gives the modes of the next rows, the state machine carried over from the previous call
    (the same modes as one call over the whole run)."""

    def __init__(self, n_ch: int, dt: float, cfg: TrackingConfig):
        self.thresholds = _tracking_thresholds(dt, cfg)
        self.state = np.zeros(n_ch, dtype=np.int64)
        self.run_code = np.zeros(n_ch, dtype=np.int64)
        self.run_carr = np.zeros(n_ch, dtype=np.int64)
        self.first = True

    def step(self, cn0_dbhz, carrier_ok, new_sat, out=None) -> np.ndarray:
        c = np.nan_to_num(np.asarray(cn0_dbhz, dtype=float), nan=-np.inf)
        if out is None:
            out = np.empty(c.shape, dtype=np.int64)
        if c.shape[0] == 0:
            return out
        _gk.track_channels(np.ascontiguousarray(c), np.ascontiguousarray(carrier_ok, dtype=bool),
                           np.ascontiguousarray(new_sat, dtype=bool), *self.thresholds, self.first, self.state,
                           self.run_code, self.run_carr, out)
        self.first = False
        return out


def track_channels(cn0_dbhz, carrier_ok, new_sat, dt: float, cfg: TrackingConfig) -> np.ndarray:
    """Per-channel tracking mode over the run (the state machine of the module docstring).

    A numba kernel (:class:`ChannelTracker`; the operations of
    the numpy oracle (tests/reference/simulation.py), the same modes).

    Parameters
    ----------
    cn0_dbhz : array_like (M, S)
        Effective C/N0; NaN for an empty channel.
    carrier_ok : array_like (M, S) bool
        False where the PLL is overstressed (the 3-sigma rule fails) whatever the C/N0.
    new_sat : array_like (M, S) bool
        True where the channel holds a satellite it did not hold at the previous epoch.
    dt : float
        Epoch interval, s.
    cfg : TrackingConfig

    Returns
    -------
    ndarray (M, S) int
        Mode per channel (2 for an empty channel).
    """
    cn0 = np.asarray(cn0_dbhz, dtype=float)
    m_ep, n_ch = cn0.shape
    out = np.full((m_ep, n_ch), MODE_NO_TRACK, dtype=np.int64)
    if m_ep == 0:
        return out
    return ChannelTracker(n_ch, dt, cfg).step(cn0, carrier_ok, new_sat, out)



def epoch_mode(channel_mode, occupied, min_channels: int = 4) -> np.ndarray:
    """Epoch mode (M,): the best mode held by at least ``min_channels`` occupied channels."""
    channel_mode = np.asarray(channel_mode)
    occupied = np.asarray(occupied, dtype=bool)
    n_full = np.sum(occupied & (channel_mode == MODE_FULL), axis=1)
    n_code = np.sum(occupied & (channel_mode <= MODE_NO_CARRIER), axis=1)
    return np.where(n_full >= min_channels, MODE_FULL, np.where(n_code >= min_channels, MODE_NO_CARRIER, MODE_NO_TRACK))
