"""The hard world's GNSS sources (docs/world.md "GNSS"; docs/model.md (M-72)-(M-76), (M-86)-(M-87)), truth side.

Five sources, each its own ``[world]`` switch, each off by default (then the receiver
simulation takes its old path, bit for bit):

* ``gnss_rate_from_phase`` -- the receiver's pseudorange rate is the mean over the epoch of
  the whole carrier, the geometric range included (M-72): ``(rho_k - rho_{k-1}) / dt``
  instead of the instantaneous ``rho_dot(t_k)``; the difference is ``-rho_ddot dt / 2``
  (a constant line-of-sight acceleration), mm/s from the satellites' motion, cm/s to dm/s in
  an aircraft's turns and gusts.
* ``ionosphere_daytime`` -- a daytime, solar-maximum ionosphere (M-73): a vertical TEC with a
  Klobuchar-shaped diurnal cosine at the pierce point's local time, a horizontal gradient and
  a medium-scale travelling ionospheric disturbance (a plane wave), mapped with the
  thin-shell obliquity; the existing relative residual field of the receiver simulation stays
  on top as the day-to-day variability. The receiver keeps correcting with broadcast
  Klobuchar.
* ``troposphere_altitude`` -- the truth troposphere at the antenna's height (M-74): the
  hydrostatic delay of a column ``dT`` warmer than the standard atmosphere with a surface
  pressure off by ``dP`` (the receiver's Saastamoinen takes the standard atmosphere), a wet
  delay decaying with its own scale height from a surface value off the model's, the smooth
  residual field scaled with the wet profile, and a horizontal (wet) gradient with the Chen &
  Herring (1997) gradient mapping (M-75).
* ``gnss_sat_clock_short_term`` -- each satellite clock's short-term instability (M-76):
  white frequency noise, Allan deviation ``sigma_y(tau) = sigma_1 / sqrt(tau / 1 s)``, on top
  of the smooth broadcast clock error.
* ``gnss_oscillator_g_sensitivity`` -- the receiver oscillator's acceleration sensitivity
  (M-86)-(M-87): its fractional frequency gains ``Gamma . f_b / g0`` (``f_b`` the specific
  force in body axes), its bias the integral; common to every channel (code, carrier, rate).

Pure functions of explicit arrays and generators; :class:`GnssHardWorld` carries the values
the world drew (``micronav.world`` builds it from ``[world]``, with its own random streams).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from micronav.core.units import C_LIGHT, G0
from micronav.gnss.models import F_L1, tropo_zenith_m

__all__ = [
    "TECU_L1_M",
    "IonoDayParams",
    "TropoAltitudeParams",
    "SatClockParams",
    "GnssHardWorld",
    "epoch_mean_rate",
    "vtec_daytime_tecu",
    "tid_tecu",
    "pierce_point",
    "thin_shell_mapping",
    "iono_daytime_m",
    "hydrostatic_zenith_m",
    "tropo_zenith_residual_m",
    "gradient_mapping",
    "sat_clock_white_fm",
    "draw_iono_day",
    "draw_tropo_altitude",
]

#: L1 group delay of one TEC unit (1e16 el/m^2): 40.3 / f1^2 * 1e16, m
TECU_L1_M = 40.3e16 / F_L1**2
_R_EARTH_MEAN = 6371e3
_G0 = 9.80665
_R_DRY = 287.054
_LAPSE_K_PER_M = 0.0065


# ----------------------------------------------------------------------------- (M-72) epoch mean
def epoch_mean_rate(rho, rho_dot, same_prev, dt, rho_prev=None):
    """The carrier's geometric rate as a receiver forms it (M-72): ``(rho_k - rho_{k-1}) / dt``
    where the channel kept its satellite since the previous epoch (``same_prev`` (M, S));
    at a new satellite the next epoch's difference (as the simulation forms the carrier's
    other terms), else the instantaneous ``rho_dot``. ``rho_prev`` (S,): the ranges of the
    epoch before row 0 (the previous block's last row; None: row 0 has none)."""
    rho = np.asarray(rho, dtype=float)
    out = np.array(rho_dot, dtype=float, copy=True)
    if rho.shape[0] == 0:
        return out
    prev = np.empty_like(rho)
    prev[1:] = rho[:-1]
    prev[0] = np.nan if rho_prev is None else rho_prev
    back = (rho - prev) / dt
    fwd = np.full_like(rho, np.nan)
    fwd[:-1] = (rho[1:] - rho[:-1]) / dt
    nxt = np.zeros_like(same_prev)
    nxt[:-1] = same_prev[1:]
    out = np.where(nxt & ~same_prev, fwd, out)
    return np.where(same_prev & np.isfinite(back), back, out)


# --------------------------------------------------------------------------------- (M-73) iono
@dataclass(frozen=True)
class IonoDayParams:
    """The daytime ionosphere's parameters (docs/world.md): ``vtec_day_tecu`` the vertical TEC
    at the diurnal maximum (14:00 local time), ``vtec_night_tecu`` the night floor,
    ``period_s`` the width of the diurnal cosine (Klobuchar's period), ``gradient_tecu_per_m``
    the horizontal gradient (TECU per metre, east and north, drawn), ``tid_amplitude_tecu``,
    ``tid_wavelength_m``, ``tid_speed_mps`` the travelling disturbance, ``tid_k_en`` its unit
    propagation direction (east, north, drawn), ``tid_phase`` (drawn), ``origin_lat_lon`` the
    reference pierce point of the gradient and the wave (the receiver's first zenith)."""

    vtec_day_tecu: float
    vtec_night_tecu: float
    period_s: float
    gradient_tecu_per_m: tuple[float, float]
    tid_amplitude_tecu: float
    tid_wavelength_m: float
    tid_speed_mps: float
    tid_k_en: tuple[float, float]
    tid_phase: float
    origin_lat_lon: tuple[float, float]


def vtec_daytime_tecu(local_time_s, vtec_day_tecu, vtec_night_tecu, period_s):
    """Vertical TEC with the Klobuchar diurnal shape (M-73): ``N + (D - N) cos x`` for ``|x| <
    pi/2``, ``x = 2 pi (LT - 50400 s) / P``, else the night floor ``N``."""
    x = 2.0 * math.pi * (np.mod(np.asarray(local_time_s, dtype=float), 86400.0) - 50400.0) / period_s
    return np.where(np.abs(x) < 0.5 * math.pi, vtec_night_tecu + (vtec_day_tecu - vtec_night_tecu) * np.cos(x),
                    vtec_night_tecu)


def tid_tecu(d_east_m, d_north_m, t_s, amplitude_tecu, wavelength_m, speed_mps, k_en, phase):
    """A medium-scale travelling ionospheric disturbance as a plane wave of vertical TEC (M-73):
    ``A sin(2 pi (k . d - v t) / lambda + phase)``; period ``lambda / v``."""
    arg = (k_en[0] * np.asarray(d_east_m) + k_en[1] * np.asarray(d_north_m) - speed_mps * np.asarray(t_s))
    return amplitude_tecu * np.sin(2.0 * math.pi * arg / wavelength_m + phase)


def pierce_point(lat, lon, el, az, shell_m=350e3):
    """Geodetic latitude and longitude (rad) of the ionospheric pierce point on the thin shell
    of height ``shell_m`` (spherical Earth), from the receiver's ``lat``, ``lon`` and the
    satellite's elevation ``el`` and azimuth ``az`` (rad)."""
    r = _R_EARTH_MEAN / (_R_EARTH_MEAN + shell_m)
    psi = 0.5 * math.pi - el - np.arcsin(r * np.cos(el))
    lat_i = np.arcsin(np.sin(lat) * np.cos(psi) + np.cos(lat) * np.sin(psi) * np.cos(az))
    lon_i = lon + np.arcsin(np.clip(np.sin(psi) * np.sin(az) / np.cos(lat_i), -1.0, 1.0))
    return lat_i, lon_i


def thin_shell_mapping(el, shell_m=350e3):
    """Slant over vertical TEC of the thin shell: ``1 / sqrt(1 - (R cos el / (R + H))^2)``."""
    x = _R_EARTH_MEAN * np.cos(el) / (_R_EARTH_MEAN + shell_m)
    return 1.0 / np.sqrt(1.0 - x * x)


def iono_daytime_m(p: IonoDayParams, lat, lon, el, az, sow_s, t_s, scale):
    """The L1 group delay of the daytime ionosphere (M-73), m: ``TECU_L1 M(el) [VTEC(LT_ipp)
    scale + g . d_ipp + TID(d_ipp, t)]``; ``scale`` the relative day-to-day factor (``1 +
    eps`` of the receiver simulation's residual field), ``sow_s`` GPS seconds of week (the
    local time), ``t_s`` the time since the start (the wave's travel)."""
    lat_i, lon_i = pierce_point(lat, lon, el, az)
    lt = sow_s + lon_i * 43200.0 / math.pi
    lat0, lon0 = p.origin_lat_lon
    d_n = (lat_i - lat0) * _R_EARTH_MEAN
    d_e = (lon_i - lon0) * _R_EARTH_MEAN * math.cos(lat0)
    vtec = vtec_daytime_tecu(lt, p.vtec_day_tecu, p.vtec_night_tecu, p.period_s) * scale
    vtec = vtec + p.gradient_tecu_per_m[0] * d_e + p.gradient_tecu_per_m[1] * d_n
    vtec = vtec + tid_tecu(d_e, d_n, t_s, p.tid_amplitude_tecu, p.tid_wavelength_m, p.tid_speed_mps, p.tid_k_en,
                           p.tid_phase)
    return TECU_L1_M * thin_shell_mapping(el) * np.maximum(vtec, 0.0)


def draw_iono_day(rng: np.random.Generator, *, vtec_day_tecu, vtec_night_tecu, period_s, gradient_mm_per_km,
                  tid_amplitude_tecu, tid_wavelength_m, tid_speed_mps, origin_lat_lon) -> IonoDayParams:
    """The drawn values of the daytime ionosphere: the gradient's direction (equatorward, i.e.
    TEC rising towards the equator, turned by N(0, 30 deg)) and the wave's direction
    (equatorward, turned uniformly within +-45 deg: daytime MSTIDs travel equatorward) and
    phase. ``gradient_mm_per_km`` is the gradient of the L1 vertical delay."""
    south = -1.0 if origin_lat_lon[0] >= 0.0 else 1.0  # equatorward, as a north component
    a_g = math.radians(30.0) * rng.standard_normal()
    g = gradient_mm_per_km * 1e-6 / TECU_L1_M  # TECU per metre
    a_w = rng.uniform(-0.25 * math.pi, 0.25 * math.pi)
    phase = rng.uniform(0.0, 2.0 * math.pi)
    return IonoDayParams(vtec_day_tecu, vtec_night_tecu, period_s,
                         (g * math.sin(a_g), south * g * math.cos(a_g)), tid_amplitude_tecu, tid_wavelength_m,
                         tid_speed_mps, (math.sin(a_w), south * math.cos(a_w)), phase, tuple(origin_lat_lon))


# ------------------------------------------------------------------------------- (M-74) tropo
@dataclass(frozen=True)
class TropoAltitudeParams:
    """The truth troposphere's drawn values (docs/world.md): the column's temperature offset
    from the standard atmosphere ``dT_k``, the surface pressure offset ``dP_hpa``, the
    relative error of the model's surface wet delay ``wet_rel``, the wet scale height
    ``wet_scale_height_m`` and the wet gradient at the surface ``gradient_m`` (north, east)."""

    dT_k: float
    dP_hpa: float
    wet_rel: float
    wet_scale_height_m: float
    gradient_m: tuple[float, float]


def hydrostatic_zenith_m(lat, h, dT_k=0.0, dP_hpa=0.0):
    """Saastamoinen's zenith hydrostatic delay (m) of a column with surface temperature
    288.15 K + ``dT_k`` and surface pressure 1013.25 hPa + ``dP_hpa``, the standard lapse rate
    and hydrostatic equilibrium: ``P(h) = P0 (1 - beta h / T0)^(g / (R beta))`` (M-74), below
    11 km. With zero offsets it is the receiver's model (:func:`micronav.gnss.models.tropo_zenith_m`)."""
    h = np.minimum(np.maximum(np.asarray(h, dtype=float), -500.0), 11000.0)
    t0 = 288.15 + dT_k
    p = (1013.25 + dP_hpa) * (1.0 - _LAPSE_K_PER_M * h / t0) ** (_G0 / (_R_DRY * _LAPSE_K_PER_M))
    return 0.0022768 * p / (1.0 - 0.00266 * np.cos(2.0 * np.asarray(lat, dtype=float)) - 0.00028 * h * 1e-3)


def tropo_zenith_residual_m(p: TropoAltitudeParams, lat, h, field_m):
    """Truth minus the receiver's zenith delay at height ``h`` (M-74), m: the hydrostatic
    difference of the real column, the wet difference (truth ``ZWD_0 (1 + wet_rel)
    exp(-h / H_w)`` against the model's standard-atmosphere humidity) and the smooth residual
    field ``field_m`` (its sea-level value) scaled by ``exp(-h / H_w)``."""
    h = np.maximum(np.asarray(h, dtype=float), 0.0)
    zhd_m, zwd_m = tropo_zenith_m(lat, h)
    _, zwd0 = tropo_zenith_m(lat, 0.0 * h)
    wet = np.exp(-h / p.wet_scale_height_m)
    zhd_t = hydrostatic_zenith_m(lat, h, p.dT_k, p.dP_hpa)
    return (zhd_t - zhd_m) + (zwd0 * (1.0 + p.wet_rel) * wet - zwd_m) + np.asarray(field_m) * wet


def gradient_mapping(el):
    """Chen & Herring (1997) gradient mapping ``1 / (sin el tan el + 0.0032)`` (M-75)."""
    s = np.sin(el)
    return 1.0 / (s * np.tan(el) + 0.0032)


def draw_tropo_altitude(rng: np.random.Generator, *, dT_k, dP_sigma_hpa, wet_rel_sigma, wet_scale_height_m,
                        gradient_sigma_m) -> TropoAltitudeParams:
    """The drawn values of the troposphere: ``dP ~ N(0, dP_sigma)``, ``wet_rel ~ N(0,
    sigma)`` (kept above -0.9), the gradient N(0, sigma) per component; ``dT_k`` and the wet
    scale height as given."""
    dP = dP_sigma_hpa * rng.standard_normal()
    wr = max(wet_rel_sigma * rng.standard_normal(), -0.9)
    g = gradient_sigma_m * rng.standard_normal(2)
    return TropoAltitudeParams(float(dT_k), float(dP), float(wr), float(wet_scale_height_m), (float(g[0]), float(g[1])))


# --------------------------------------------------------------------------- (M-76) sat clocks
@dataclass(frozen=True)
class SatClockParams:
    """White frequency noise of the satellite clocks: ``adev_1s`` the Allan deviation at 1 s."""

    adev_1s: float


def sat_clock_white_fm(rng: np.random.Generator, n_epochs: int, n_sat: int, dt: float, adev_1s: float):
    """Phase (s) of white-frequency-noise clocks at ``n_epochs`` epochs ``dt`` apart (M-76): a
    random walk with increments N(0, adev_1s^2 * 1 s * dt), zero at the first epoch, so that
    the Allan deviation is ``adev_1s / sqrt(tau / 1 s)`` at every tau that is a multiple of
    ``dt``. Returns (n_epochs, n_sat)."""
    x = np.zeros((n_epochs, n_sat))
    if n_epochs > 1:
        steps = adev_1s * math.sqrt(dt) * rng.standard_normal((n_epochs - 1, n_sat))
        np.cumsum(steps, axis=0, out=x[1:])
    return x


# ------------------------------------------------------- the oscillator's g-sensitivity (M-86)
def oscillator_g_shift(t_s: np.ndarray, f_b: np.ndarray, gamma_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The receiver oscillator's acceleration-induced fractional frequency and clock bias on
    the samples ``t_s`` (N,) of the specific force ``f_b`` (N, 3), m/s^2, body axes, for the
    sensitivity vector ``gamma_b`` (3,), per g (body axes; ``|gamma_b|`` the datasheet's
    figure): ``y = gamma_b . f_b / g0`` (M-86) and ``x = int_t0^t y dt`` (M-87), the
    trapezoid on the samples, ``x[0] = 0``. Returns ``(x_s, y)``, both (N,)."""
    t_s = np.asarray(t_s, dtype=float)
    f_b = np.asarray(f_b, dtype=float)
    gamma_b = np.asarray(gamma_b, dtype=float)
    if t_s.ndim != 1 or f_b.shape != (t_s.size, 3) or gamma_b.shape != (3,):
        raise ValueError(f"oscillator_g_shift: t_s (N,), f_b (N, 3), gamma_b (3,) expected, got {t_s.shape}, "
                         f"{f_b.shape}, {gamma_b.shape}")
    y = f_b @ gamma_b / G0
    x = np.zeros(t_s.size)
    if t_s.size > 1:
        np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t_s), out=x[1:])
    return x, y


def random_unit_vector(rng: np.random.Generator) -> np.ndarray:
    """A direction uniform on the sphere (a normalised isotropic Gaussian)."""
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


# ------------------------------------------------------------------------------ the carrier
@dataclass(frozen=True)
class GnssHardWorld:
    """What the world hands the receiver simulation (None: the source is off). ``tropo_rng``
    draws nothing more here (the tropo values are drawn); ``clock_rng`` the clocks' walk;
    ``osc_g`` the receiver oscillator's g-sensitivity ``(x_s, y)`` of :func:`oscillator_g_shift`
    on the receiver's input grid ``t`` (M-86)-(M-87)."""

    rate_from_phase: bool = False
    iono_day: IonoDayParams | None = None
    tropo: TropoAltitudeParams | None = None
    sat_clock: SatClockParams | None = None
    clock_rng: np.random.Generator | None = None
    osc_g: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def any(self) -> bool:
        return self.rate_from_phase or self.iono_day is not None or self.tropo is not None or self.sat_clock is not None
