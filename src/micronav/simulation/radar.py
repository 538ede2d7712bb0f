"""The radar's own measurement of the APC velocity along the line of sight (the paper's eq. 1,
docs/model.md (M-30)).

Truth side: the Doppler of the centre of the mapped area gives the Earth-relative velocity
of the APC projected on the unit vector from the APC to the scene centre; the radar knows
that direction in its own (body) axes from its beam pointing (the paper's alpha_k, delta_k).
"""

from __future__ import annotations

import numpy as np

from micronav.core.types import RadarLosObservation


def los_angles(los_b):
    """The paper's body-frame angles of eq. (1): azimuth alpha_k and elevation delta_k with
    los_b = (cos a cos d, sin a cos d, sin d) in body axes (x forward, y up, z starboard)."""
    los_b = np.asarray(los_b, dtype=float)
    return np.arctan2(los_b[1], los_b[0]), np.arcsin(np.clip(los_b[2], -1.0, 1.0))


def radar_los_observation(t: float, apc_pos_e, apc_vel_e, C_e_b, scene_e, sigma_mps: float,
                          rng: np.random.Generator) -> RadarLosObservation:
    """V_RLS(T) of eq. (1) with a N(0, sigma^2) error dV_RLS."""
    d = np.asarray(scene_e, dtype=float) - np.asarray(apc_pos_e, dtype=float)
    u_e = d / np.linalg.norm(d)
    v_true = float(u_e @ np.asarray(apc_vel_e, dtype=float))
    los_b = np.asarray(C_e_b).T @ u_e
    return RadarLosObservation(float(t), los_b, v_true + float(rng.normal(0.0, sigma_mps)), float(sigma_mps))


# --------------------------------------------------------------------------------------------
# The hard world's radar (docs/world.md)
# --------------------------------------------------------------------------------------------


def gm1_path(n: int, sigma: float, tau: float, step: float, rng: np.random.Generator, k: int = 1) -> np.ndarray:
    """``k`` stationary first-order Gauss-Markov paths (n, k) at spacing ``step``: exact
    recursion ``x[i+1] = phi x[i] + sqrt(sigma^2 (1 - phi^2)) z``, ``x[0] ~ N(0, sigma^2)``.
    The draws are (n, k) standard normals in order: a longer path begins with a shorter one."""
    phi = float(np.exp(-step / tau))
    z = rng.standard_normal((n, k))
    x = np.empty((n, k))
    x[0] = sigma * z[0]
    q = sigma * np.sqrt(1.0 - phi * phi)
    for i in range(1, n):
        x[i] = phi * x[i - 1] + q * z[i]
    return x


def los_velocity_mean(t, pos_apc_e, vel_apc_e, scene_e, ta: float, tb: float) -> float:
    """The mean over ``[ta, tb]`` of the true LOS velocity ``u(t) . v(t)`` towards the fixed
    scene centre (what a Doppler centroid over that sub-aperture measures), from the APC's
    samples ``t`` (M,), ``pos_apc_e``, ``vel_apc_e`` (M, 3) linearly interpolated between
    samples; ``ta == tb``: the interpolated value at ``ta``."""
    t = np.asarray(t, dtype=float)
    d = np.asarray(scene_e, dtype=float) - np.asarray(pos_apc_e, dtype=float)
    f = np.einsum("ij,ij->i", d / np.linalg.norm(d, axis=1)[:, None], np.asarray(vel_apc_e, dtype=float))
    if not (t[0] - 1e-9 <= ta <= tb <= t[-1] + 1e-9):
        raise ValueError(f"window [{ta}, {tb}] s outside the samples [{t[0]}, {t[-1]}] s")
    if tb - ta <= 0.0:
        return float(np.interp(ta, t, f))
    inside = (t > ta) & (t < tb)
    tt = np.concatenate([[ta], t[inside], [tb]])
    ff = np.interp(tt, t, f)
    return float(np.sum(0.5 * (ff[1:] + ff[:-1]) * np.diff(tt)) / (tb - ta))


def hard_radar_los_observation(t_tag: float, v_los_true_mps: float, apc_pos_e, C_e_b, scene_e,
                               boresight_rad, bias_mps: float, noise_mps: float,
                               sigma_mps: float) -> RadarLosObservation:
    """V_RLS at the tag ``t_tag`` as the hard world's radar delivers it.

    ``v_los_true_mps``: the true LOS velocity it measured (instantaneous, or the mean over
    its sub-aperture, :func:`los_velocity_mean`); ``bias_mps`` the Doppler-centroid bias,
    ``noise_mps`` the noise sample; ``sigma_mps`` what the radar's datasheet states (the
    filter's). ``boresight_rad`` (3,): the rotation vector of the antenna axes a relative to
    the body axes b (``C_b_a = exp([boresight x])``): the radar knows its beam direction in
    its own axes, ``u_a = C_a_b u_b``, and reports it as the body-axis LOS (it assumes a = b).
    """
    from micronav.core.rotations import rotvec_to_dcm

    d = np.asarray(scene_e, dtype=float) - np.asarray(apc_pos_e, dtype=float)
    u_e = d / np.linalg.norm(d)
    u_b = np.asarray(C_e_b).T @ u_e
    C_b_a = rotvec_to_dcm(np.asarray(boresight_rad, dtype=float))
    los_reported = C_b_a.T @ u_b
    return RadarLosObservation(float(t_tag), los_reported, float(v_los_true_mps) + float(bias_mps) + float(noise_mps),
                               float(sigma_mps))
