"""Truth-side fault injection (docs/robustness.md; docs/model.md §4, §5; §11): faulted copies of the receiver's observations and
of the IMU stream, each with a record of what was injected.

Every function is pure: it takes a :class:`~micronav.core.types.GnssObservations` or
:class:`~micronav.core.types.ImuSamples`, returns a new one (the input is not modified) and
a :class:`FaultRecord` saying what, where and when. The faults are those of
docs/robustness.md:

* GNSS: :func:`gnss_outage` (every satellite lost for a time, optionally no epochs at all),
  :func:`partial_sky` (only the n highest satellites kept), :func:`pseudorange_step` and
  :func:`pseudorange_ramp` (one satellite's code range wrong: a satellite clock or signal
  fault), :func:`cycle_slip` (the carrier jumps by whole cycles: the phase, the lock count,
  and the carrier-derived rate across the slip, as a delta-range receiver would report it),
  :func:`gnss_time_glitch` (epoch time tags wrong, duplicated or backwards), and
  :func:`jamming_profile` (a J/S ramp for :class:`~micronav.simulation.jamming.JammerConfig`,
  which takes the simulated receiver through its modes and back);
* IMU: :func:`imu_drop` (samples missing), :func:`imu_duplicate` (a sample delivered twice),
  :func:`imu_nan` (non-finite samples), :func:`imu_time_jump` (the time tags jump forward or
  back by a given amount from a sample on).

The conventions are those of :mod:`micronav.core.types`: increment k spans
``[t[k], t[k+1]]``; a lost IMU sample leaves an increment whose interval spans the gap but
which holds only its own sample's data (the receiver of the stream sees the time tags jump).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from micronav.core.types import GnssObservations, ImuSamples
from micronav.core.units import C_LIGHT
from micronav.gnss.models import F_L1
from micronav.simulation.jamming import JammerConfig, MODE_NO_TRACK

__all__ = [
    "FaultRecord",
    "gnss_outage",
    "partial_sky",
    "pseudorange_step",
    "pseudorange_ramp",
    "cycle_slip",
    "gnss_time_glitch",
    "jamming_profile",
    "imu_drop",
    "imu_duplicate",
    "imu_nan",
    "imu_time_jump",
]

#: L1 carrier wavelength, m
L1_WAVELENGTH_M = C_LIGHT / F_L1


@dataclass(frozen=True)
class FaultRecord:
    """What one injection did: ``kind``; ``t_start``, ``t_end`` (s, the simulation's time
    base; ``t_end`` inf for a fault that lasts); ``prn`` the satellite (-1: all or none);
    ``magnitude`` in the unit of the kind (m, m/s, cycles, s, samples); ``epochs`` the
    receiver epochs or IMU samples touched; ``detail`` a sentence."""

    kind: str
    t_start: float
    t_end: float
    prn: int
    magnitude: float
    epochs: np.ndarray
    detail: str


def _copy(obs: GnssObservations, **arrays) -> GnssObservations:
    return dataclasses.replace(obs, **arrays)


def _epochs(obs: GnssObservations, t0: float, t1: float) -> np.ndarray:
    t = np.asarray(obs.t)
    return np.flatnonzero((t >= t0) & (t < t1))


def _lose(obs: GnssObservations, mask: np.ndarray, mode_lost: bool = True) -> dict:
    """Arrays of ``obs`` with the channels in ``mask`` (M, S) not tracked (measurements NaN,
    lock counts 0)."""
    out = {}
    for name in ("pseudorange_m", "pseudorange_rate_mps", "carrier_phase_cyc", "cn0_dbhz", "sigma_pr_m",
                 "sigma_prr_mps"):
        a = np.array(getattr(obs, name), dtype=float, copy=True)
        a[mask] = np.nan
        out[name] = a
    lock = np.array(obs.lock_count, copy=True)
    lock[mask] = 0
    out["lock_count"] = lock
    if mode_lost:
        mode = np.array(obs.mode, copy=True)
        full_loss = mask[:, :].all(axis=1) | ~(np.asarray(obs.prn) >= 0).any(axis=1)
        mode[full_loss & mask.any(axis=1)] = MODE_NO_TRACK
        out["mode"] = mode
    return out


def gnss_outage(obs: GnssObservations, t_start: float, duration_s: float,
                drop_epochs: bool = False) -> tuple[GnssObservations, FaultRecord]:
    """Every satellite lost for a while (docs/model.md §5.5, loss of lock; docs/robustness.md).

    Parameters
    ----------
    obs : GnssObservations
    t_start, duration_s : float
        Start of the outage and its length, s.
    drop_epochs : bool
        False (default): the channels keep their PRNs, the measurements are NaN, the lock
        counts 0 and the receiver mode 2 (no track). True: the receiver delivers no epoch at
        all over the outage.

    Returns
    -------
    (GnssObservations, FaultRecord)
    """
    k = _epochs(obs, t_start, t_start + duration_s)
    if drop_epochs:
        keep = np.ones(len(obs.t), dtype=bool)
        keep[k] = False
        arrays = {f.name: np.asarray(getattr(obs, f.name))[keep] for f in dataclasses.fields(obs)}
        new = GnssObservations(**arrays)
        how = "no receiver epochs"
    else:
        mask = np.zeros(obs.prn.shape, dtype=bool)
        mask[k] = True
        arrays = _lose(obs, mask)
        arrays["mode"][k] = MODE_NO_TRACK
        new = _copy(obs, **arrays)
        how = "all channels lost"
    return new, FaultRecord("gnss_outage", float(t_start), float(t_start + duration_s), -1, float(duration_s), k,
                            f"GNSS outage of {duration_s:g} s from {t_start:g} s ({how})")


def partial_sky(obs: GnssObservations, t_start: float, duration_s: float, keep: int = 3
                ) -> tuple[GnssObservations, FaultRecord]:
    """Only the ``keep`` highest satellites tracked (a sky masked by terrain or the airframe).

    Parameters
    ----------
    obs : GnssObservations
    t_start, duration_s : float
        Start and length, s.
    keep : int
        Satellites kept per epoch (the highest by elevation); the others are lost (NaN,
        lock count 0).

    Returns
    -------
    (GnssObservations, FaultRecord)
    """
    k = _epochs(obs, t_start, t_start + duration_s)
    mask = np.zeros(obs.prn.shape, dtype=bool)
    el = np.where(np.asarray(obs.prn) >= 0, np.nan_to_num(np.asarray(obs.elevation), nan=-10.0), -np.inf)
    order = np.argsort(-el[k], axis=1)
    for row, kk in enumerate(k):
        mask[kk, order[row, keep:]] = True
    arrays = _lose(obs, mask, mode_lost=False)
    return _copy(obs, **arrays), FaultRecord("partial_sky", float(t_start), float(t_start + duration_s), -1,
                                             float(keep), k, f"only the {keep} highest satellites for {duration_s:g} s "
                                             f"from {t_start:g} s")


def _prn_mask(obs: GnssObservations, prn: int, t_start: float, t_end: float) -> np.ndarray:
    t = np.asarray(obs.t)[:, None]
    return (np.asarray(obs.prn) == prn) & (t >= t_start) & (t < t_end)


def pseudorange_step(obs: GnssObservations, prn: int, t_start: float, size_m: float, duration_s: float = np.inf
                     ) -> tuple[GnssObservations, FaultRecord]:
    """A step on one satellite's pseudorange (docs/robustness.md, satellite faults).

    Parameters
    ----------
    obs : GnssObservations
    prn : int
        The satellite.
    t_start : float
        Onset, s.
    size_m : float
        Step, m (added to the pseudorange).
    duration_s : float
        How long it lasts, s (default: to the end).

    Returns
    -------
    (GnssObservations, FaultRecord)
        The carrier and the rate are untouched (a code fault: signal deformation, a
        code-only clock anomaly).
    """
    m = _prn_mask(obs, prn, t_start, t_start + duration_s)
    pr = np.array(obs.pseudorange_m, copy=True)
    pr[m] += size_m
    return _copy(obs, pseudorange_m=pr), FaultRecord(
        "pseudorange_step", float(t_start), float(t_start + duration_s), int(prn), float(size_m),
        np.flatnonzero(m.any(axis=1)), f"PRN {prn}: pseudorange step {size_m:+g} m from {t_start:g} s")


def pseudorange_ramp(obs: GnssObservations, prn: int, t_start: float, rate_mps: float, duration_s: float = np.inf
                     ) -> tuple[GnssObservations, FaultRecord]:
    """A ramp on one satellite's pseudorange (docs/robustness.md, satellite faults): the error is
    ``rate_mps (t - t_start)``, a slowly drifting satellite clock seen on the code only.

    Parameters
    ----------
    obs : GnssObservations
    prn : int
    t_start : float
        Onset, s.
    rate_mps : float
        Ramp rate, m/s.
    duration_s : float
        How long it lasts, s (default: to the end).

    Returns
    -------
    (GnssObservations, FaultRecord)
    """
    m = _prn_mask(obs, prn, t_start, t_start + duration_s)
    pr = np.array(obs.pseudorange_m, copy=True)
    dt = np.broadcast_to(np.asarray(obs.t)[:, None] - t_start, pr.shape)
    pr[m] += rate_mps * dt[m]
    return _copy(obs, pseudorange_m=pr), FaultRecord(
        "pseudorange_ramp", float(t_start), float(t_start + duration_s), int(prn), float(rate_mps),
        np.flatnonzero(m.any(axis=1)), f"PRN {prn}: pseudorange ramp {rate_mps:+g} m/s from {t_start:g} s")


def cycle_slip(obs: GnssObservations, prn: int, t_slip: float, cycles: int = 1,
               corrupt_rate: bool = True) -> tuple[GnssObservations, FaultRecord]:
    """A cycle slip on one satellite (docs/model.md §5.4, carrier tracking; docs/robustness.md).

    Parameters
    ----------
    obs : GnssObservations
    prn : int
    t_slip : float
        The slip is at the first epoch at or after this time, s.
    cycles : int
        Size, L1 cycles.
    corrupt_rate : bool
        Also corrupt the carrier-derived rate of that epoch (the phase difference over the last
        epoch) by ``cycles lambda / D``, as a delta-range receiver reports it (default True;
        the simulated receiver's rate does not see slips).

    Returns
    -------
    (GnssObservations, FaultRecord)
        The carrier phase is shifted from the slip on and the lock count restarts from 0.
    """
    t = np.asarray(obs.t)
    rows = np.flatnonzero((np.asarray(obs.prn) == prn).any(axis=1) & (t >= t_slip))
    if rows.size == 0:
        raise ValueError(f"cycle_slip: PRN {prn} is not tracked at or after t = {t_slip} s")
    k0 = rows[0]
    c = int(np.flatnonzero(obs.prn[k0] == prn)[0])
    same = obs.prn[k0:, c] == prn
    run_end = k0 + (len(same) if same.all() else int(np.argmin(same)))
    phase = np.array(obs.carrier_phase_cyc, copy=True)
    lock = np.array(obs.lock_count, copy=True)
    prr = np.array(obs.pseudorange_rate_mps, copy=True)
    phase[k0:run_end, c] += cycles
    lock[k0:run_end, c] = np.minimum(lock[k0:run_end, c], np.arange(run_end - k0))
    if corrupt_rate and k0 > 0:
        D = t[k0] - t[k0 - 1]
        prr[k0, c] += cycles * L1_WAVELENGTH_M / D
    return _copy(obs, carrier_phase_cyc=phase, lock_count=lock, pseudorange_rate_mps=prr), FaultRecord(
        "cycle_slip", float(t[k0]), float(t[k0]), int(prn), float(cycles), np.array([k0]),
        f"PRN {prn}: cycle slip of {cycles} cycles at {t[k0]:g} s (channel {c})")


def gnss_time_glitch(obs: GnssObservations, t_at: float, kind: str = "backwards", shift_s: float = 0.05
                     ) -> tuple[GnssObservations, FaultRecord]:
    """A receiver time-tag fault at one epoch (docs/robustness.md).

    Parameters
    ----------
    obs : GnssObservations
    t_at : float
        The first epoch at or after this time is affected, s.
    kind : {"backwards", "duplicate", "jump"}
        ``"backwards"``: its tag moved to ``shift_s`` before the previous epoch's;
        ``"duplicate"``: the previous epoch delivered again, with its tag; ``"jump"``: its tag
        moved forward by ``shift_s``, the data unchanged.
    shift_s : float

    Returns
    -------
    (GnssObservations, FaultRecord)
    """
    t = np.array(obs.t, dtype=float, copy=True)
    k = int(np.searchsorted(t, t_at))
    if not 0 < k < len(t):
        raise ValueError(f"gnss_time_glitch: t_at = {t_at} must be inside the epochs ({t[0]} - {t[-1]} s)")
    if kind == "duplicate":
        idx = np.r_[np.arange(k), k - 1, np.arange(k, len(t))]
        arrays = {f.name: np.asarray(getattr(obs, f.name))[idx] for f in dataclasses.fields(obs)}
        new = GnssObservations(**arrays)
        detail = f"epoch at {t[k - 1]:g} s delivered twice"
    elif kind in ("backwards", "jump"):
        t[k] = t[k - 1] - shift_s if kind == "backwards" else t[k] + shift_s
        new = _copy(obs, t=t)
        detail = f"epoch {k} tagged {t[k]:g} s ({kind})"
    else:
        raise ValueError(f"gnss_time_glitch: kind must be 'backwards', 'duplicate' or 'jump', got {kind!r}")
    return new, FaultRecord("gnss_time_glitch", float(obs.t[k]), float(obs.t[k]), -1, float(shift_s), np.array([k]),
                            detail)


def jamming_profile(t_start: float, ramp_s: float, hold_s: float, peak_js_db: float = 45.0,
                    antijam_gain_db: float = 0.0) -> tuple[JammerConfig, FaultRecord]:
    """A jamming ramp (docs/model.md §5.5, (M-28): loss of C/N0, of the carrier, of lock).

    Parameters
    ----------
    t_start : float
        Start of the ramp, s.
    ramp_s, hold_s : float
        Ramp up (and down) and hold times, s.
    peak_js_db : float
        J/S at the top, dB (45 dB with no anti-jam gain takes the clear-sky C/N0 of
        40-48 dB-Hz to about 15 dB-Hz: the receiver goes through modes 0, 1, 2 and back).
    antijam_gain_db : float

    Returns
    -------
    (JammerConfig, FaultRecord)
        The configuration for :func:`micronav.simulation.gnss_receiver.simulate_gnss`.
    """
    t1 = t_start + ramp_s
    t2 = t1 + hold_s
    t3 = t2 + ramp_s
    cfg = JammerConfig(profile_t_s=(0.0, t_start, t1, t2, t3), profile_js_db=(0.0, 0.0, peak_js_db, peak_js_db, 0.0),
                       antijam_gain_db=antijam_gain_db)
    return cfg, FaultRecord("jamming", float(t_start), float(t3), -1, float(peak_js_db), np.zeros(0, dtype=int),
                            f"J/S ramp 0 -> {peak_js_db:g} dB over {ramp_s:g} s from {t_start:g} s, held {hold_s:g} s, "
                            f"back over {ramp_s:g} s")


# ---------------------------------------------------------------------------------- IMU
def _imu_index(imu: ImuSamples, t_at: float) -> int:
    k = int(np.searchsorted(np.asarray(imu.t)[:-1], t_at))
    if not 0 < k < len(imu):
        raise ValueError(f"IMU fault at t = {t_at} s is outside the samples ({imu.t[0]} - {imu.t[-1]} s)")
    return k


def imu_drop(imu: ImuSamples, t_at: float, count: int = 1) -> tuple[ImuSamples, FaultRecord]:
    """IMU samples lost (docs/robustness.md).

    Parameters
    ----------
    imu : ImuSamples
    t_at : float
        The first increment at or after this time is the first lost, s.
    count : int
        Samples lost.

    Returns
    -------
    (ImuSamples, FaultRecord)
        The lost increments removed; the next one's interval starts where the last kept one
        ended (its values are its own: the data of the lost ones is gone).
    """
    k = _imu_index(imu, t_at)
    count = int(min(count, len(imu) - k - 1))
    keep = np.ones(len(imu), dtype=bool)
    keep[k:k + count] = False
    tb = np.delete(np.asarray(imu.t), np.arange(k + 1, k + count + 1))
    return ImuSamples(tb, imu.dtheta_b[keep], imu.dvel_b[keep]), FaultRecord(
        "imu_drop", float(imu.t[k]), float(imu.t[k + count]), -1, float(count), np.arange(k, k + count),
        f"{count} IMU samples lost from {imu.t[k]:g} s")


def imu_duplicate(imu: ImuSamples, t_at: float) -> tuple[ImuSamples, FaultRecord]:
    """One IMU sample delivered twice (docs/robustness.md).

    Parameters
    ----------
    imu : ImuSamples
    t_at : float
        The increment at or after this time is repeated, s.

    Returns
    -------
    (ImuSamples, FaultRecord)
        The copy follows the increment with a zero interval.
    """
    k = _imu_index(imu, t_at)
    t = np.asarray(imu.t)
    tb = np.r_[t[:k + 2], t[k + 1], t[k + 2:]]
    idx = np.r_[np.arange(k + 1), k, np.arange(k + 1, len(imu))]
    return ImuSamples(tb, imu.dtheta_b[idx], imu.dvel_b[idx]), FaultRecord(
        "imu_duplicate", float(t[k]), float(t[k + 1]), -1, 1.0, np.array([k]), f"IMU sample at {t[k]:g} s repeated")


def imu_nan(imu: ImuSamples, t_at: float, count: int = 1) -> tuple[ImuSamples, FaultRecord]:
    """Non-finite IMU samples (docs/robustness.md).

    Parameters
    ----------
    imu : ImuSamples
    t_at : float
        First affected increment (at or after), s.
    count : int

    Returns
    -------
    (ImuSamples, FaultRecord)
        Angular and velocity increments NaN there.
    """
    k = _imu_index(imu, t_at)
    dth = np.array(imu.dtheta_b, copy=True)
    dv = np.array(imu.dvel_b, copy=True)
    dth[k:k + count] = np.nan
    dv[k:k + count] = np.nan
    return ImuSamples(np.asarray(imu.t).copy(), dth, dv), FaultRecord(
        "imu_nan", float(imu.t[k]), float(imu.t[min(k + count, len(imu))]), -1, float(count), np.arange(k, k + count),
        f"{count} IMU samples NaN from {imu.t[k]:g} s")


def imu_time_jump(imu: ImuSamples, t_at: float, shift_s: float) -> tuple[ImuSamples, FaultRecord]:
    """The IMU clock jumps (docs/robustness.md).

    Parameters
    ----------
    imu : ImuSamples
    t_at : float
        The tags from the first increment boundary after this time are shifted, s.
    shift_s : float
        Forward if positive, back if negative, s.

    Returns
    -------
    (ImuSamples, FaultRecord)
        The data stream itself is continuous: only its time tags jumped.
    """
    k = _imu_index(imu, t_at)
    t = np.array(imu.t, dtype=float, copy=True)
    t[k + 1:] += shift_s
    return ImuSamples(t, np.asarray(imu.dtheta_b).copy(), np.asarray(imu.dvel_b).copy()), FaultRecord(
        "imu_time_jump", float(imu.t[k]), float("inf"), -1, float(shift_s), np.array([k]),
        f"IMU time tags shifted by {shift_s:+g} s from {imu.t[k + 1]:g} s")
