"""The installation's configuration for ``micronav process`` (docs/io.md, "Processing
configuration"): a TOML file, validated on load, engineering units in every key, converted to
SI once (:func:`load_config`). Every key is optional; unknown keys are errors naming the key.

What a real installation knows and the estimators may use: the IMU's datasheet, the lever
arms, how the navigation starts (alignment), the GNSS options, the radar's sigma. Nothing
about the truth.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from micronav.core.sensor_spec import ENGINEERING_KEYS, ImuSpec, imu_preset, spec_from_engineering

__all__ = ["ProcessConfig", "ProcessConfigError", "load_config", "build_imu_spec"]


class ProcessConfigError(ValueError):
    """A configuration that cannot be used: one line naming the file, the key and what was expected."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


Vec3 = tuple[float, float, float]


class ImuSection(_Section):
    """The IMU's datasheet: a preset of :mod:`micronav.core.sensor_spec` plus overrides in its
    engineering keys (``"gyro.bias_deg_h" = 0.01``, ...: :data:`~micronav.core.sensor_spec.ENGINEERING_KEYS`)."""

    preset: Literal["paper", "navigation", "tactical", "ideal"] = "navigation"
    overrides: dict[str, float] = Field(default_factory=dict)
    axes: str | None = Field(None, description="the log's axes, three letters (default: the format's)")

    @field_validator("overrides")
    @classmethod
    def _known(cls, v):
        bad = sorted(k for k in v if k not in ENGINEERING_KEYS)
        if bad:
            raise ValueError(f"unknown datasheet key(s) {bad}; expected some of {', '.join(ENGINEERING_KEYS)}")
        return v


class InstallationSection(_Section):
    """Lever arms from the IMU point in micronav's body axes (x forward, y up, z starboard), m."""

    lever_gnss_m: Vec3 = (0.0, 0.0, 0.0)
    lever_apc_m: Vec3 = (0.0, 0.0, 0.0)


class AlignmentSection(_Section):
    """How the navigation starts. ``mode = 'static'``: levelling and gyrocompassing over the
    first ``duration_s`` at rest (processing/alignment.py); ``'given'``: the attitude
    ``psi_deg, theta_deg, gamma_deg`` (the paper's angles, docs/model.md (M-1)) with
    ``attitude_sigma_deg``. Position and receiver clock from SPP at the first epochs; velocity
    zero (``static``) or ``velocity_nue_mps`` (north, up, east) with ``velocity_sigma_mps``;
    ``position_sigma_m`` the SPP position's 1-sigma."""

    mode: Literal["static", "given"] = "static"
    duration_s: float = Field(300.0, gt=0.0, le=7200.0)
    psi_deg: float = 0.0
    theta_deg: float = 0.0
    gamma_deg: float = 0.0
    attitude_sigma_deg: float = Field(1.0, gt=0.0, le=180.0)
    velocity_nue_mps: Vec3 = (0.0, 0.0, 0.0)
    velocity_sigma_mps: float = Field(0.05, gt=0.0, le=100.0)
    position_sigma_m: float = Field(10.0, gt=0.0, le=1e5)


class InitialStateSection(_Section):
    """An external system's initial state at ``t_gps_s`` (the IMU log's time scale; it must be
    the log's first sample to within one increment): ECEF position of the IMU point, its
    Earth-relative velocity, the attitude ``C_e_b`` (body ``fur`` to ECEF, rows) and their
    1-sigma. When given, neither SPP nor the alignment sets the start."""

    t_gps_s: float
    position_ecef_m: Vec3
    velocity_ecef_mps: Vec3 = (0.0, 0.0, 0.0)
    C_e_b: tuple[Vec3, Vec3, Vec3]
    position_sigma_m: float = Field(3.0, gt=0.0, le=1e5)
    velocity_sigma_mps: float = Field(0.1, gt=0.0, le=100.0)
    attitude_sigma_deg: float = Field(0.01, gt=0.0, le=180.0)

    @field_validator("C_e_b")
    @classmethod
    def _rotation(cls, v):
        import numpy as np

        C = np.asarray(v, dtype=float)
        if not (np.allclose(C @ C.T, np.eye(3), atol=1e-6) and np.linalg.det(C) > 0):
            raise ValueError("C_e_b must be a rotation matrix (orthonormal rows, determinant +1)")
        return v


class GnssSection(_Section):
    """GNSS measurements (processing/gnss_observations.py) and their noise in the filter."""

    code: Literal["C1", "P1"] = "C1"
    rate_source: Literal["carrier", "doppler"] = "carrier"
    iono_free_rate: bool = False
    time_tags: Literal["receiver", "gps"] = Field("receiver", description="'gps': the tags are GPS time and the "
                                                 "receiver clock only a term of the pseudorange (micronav's simulator)")
    rate_clock_mean: bool | None = Field(None, description="the rate's clock term is the mean clock rate over the "
                                         "epoch (None: true for carrier-derived rates, false for Doppler)")
    mask_deg: float = Field(10.0, ge=0.0, lt=90.0)
    pr_sigma_m: float = Field(0.3, gt=0.0, le=100.0, description="code sigma where the file has no C/N0")
    dll_bandwidth_hz: float = Field(1.0, gt=0.0, le=100.0)
    dll_spacing_chips: float = Field(0.5, gt=0.0, le=1.0)
    phase_sigma_m: float = Field(0.003, gt=0.0, le=1.0)
    doppler_sigma_mps: float = Field(0.05, gt=0.0, le=100.0)
    doppler_pll_bandwidth_hz: float | None = Field(None, gt=0.0, le=100.0, description="the Doppler rate's sigma "
                                                   "from the C/N0 by the PLL thermal formula with this loop "
                                                   "bandwidth (None: doppler_sigma_mps)")
    pr_floor_m: float = Field(0.3, ge=0.0, le=100.0)
    prr_floor_mps: float = Field(0.005, ge=0.0, le=10.0)
    gf_slip_m: float = Field(0.05, gt=0.0, le=10.0)
    gate_nsigma: float = Field(5.0, gt=0.0, le=1e6)
    spp_mask_deg: float = Field(10.0, ge=0.0, lt=90.0)
    systems: str = Field("G", description="the systems whose satellites the filter uses, letters of GRECJ "
                         "(G GPS, R GLONASS, E Galileo, C BeiDou, J QZSS): one inter-system-bias state per system "
                         "beyond the first (docs/real-data.md)")
    iono_free: bool = Field(False, description="the ionosphere-free combination of each system's two bands "
                            "(code and carrier) instead of its first band")

    @field_validator("systems")
    @classmethod
    def _systems(cls, v):
        from micronav.gnss.spp_multi import parse_systems

        try:
            return parse_systems(v)
        except ValueError:
            raise ValueError(f"{v!r}: expected letters of GRECJ (G GPS, R GLONASS, E Galileo, C BeiDou, J QZSS)") \
                from None

    @property
    def multi(self) -> bool:
        """Whether the multi-GNSS path forms the observations (processing/gnss_multi.py)."""
        return self.systems != "G" or self.iono_free


class RadarSection(_Section):
    """The radar's line-of-sight velocity sigma for sessions whose file gives none, m/s."""

    sigma_mps: float = Field(0.001, gt=0.0, le=10.0)


class SessionSection(_Section):
    """Micronavigation: error-model node spacing (increments) and the a-priori inflation."""

    node_step: int = Field(20, ge=1, le=10000)
    inflation: float = Field(1.0, ge=1.0, le=100.0)


class ProcessConfig(_Section):
    """The whole file: sections ``[imu]``, ``[installation]``, ``[alignment]``, ``[gnss]``,
    ``[radar]``, ``[session]`` and, optionally, ``[initial_state]``."""

    imu: ImuSection = ImuSection()
    installation: InstallationSection = InstallationSection()
    alignment: AlignmentSection = AlignmentSection()
    gnss: GnssSection = GnssSection()
    radar: RadarSection = RadarSection()
    session: SessionSection = SessionSection()
    initial_state: InitialStateSection | None = None


def _format_error(label: str, exc: ValidationError) -> str:
    e = exc.errors()[0]
    key = ".".join(str(x) for x in e.get("loc", ()))
    val = e.get("input")
    msg = e.get("msg", "invalid")
    if e.get("type") == "extra_forbidden":
        return f"{label}: unknown key '{key}'"
    return f"{label}: key '{key}' = {val!r}: {msg}"


def load_config(path: str | Path | None) -> ProcessConfig:
    """The configuration of ``path`` (None: every default), or :class:`ProcessConfigError`."""
    if path is None:
        return ProcessConfig()
    p = Path(path)
    label = f"config {p}"
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise ProcessConfigError(f"{label}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ProcessConfigError(f"{label}: cannot be read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ProcessConfigError(f"{label}: not valid TOML: {exc}") from None
    try:
        return ProcessConfig.model_validate(data)
    except ValidationError as exc:
        raise ProcessConfigError(_format_error(label, exc)) from None


def build_imu_spec(cfg: ProcessConfig, rate_hz: float) -> ImuSpec:
    """The datasheet of ``[imu]`` at the log's rate ``rate_hz``."""
    import dataclasses

    base = imu_preset(cfg.imu.preset)
    spec = spec_from_engineering(dict(cfg.imu.overrides), base=base) if cfg.imu.overrides else base
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ProcessConfigError(f"IMU rate {rate_hz!r} Hz: expected a positive rate")
    return dataclasses.replace(spec, rate_hz=float(rate_hz))
