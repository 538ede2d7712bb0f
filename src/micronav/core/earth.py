"""WGS-84 Earth model: geodesy, local-level frames, normal gravity, Earth rate (docs/model.md §2.3, (M-2)–(M-5)).

The normal frame ``n`` is the paper's NSK: x north, y up, z east (a right-handed triad).
All functions are pure, vectorised over leading axes, SI and radians.
"""

from __future__ import annotations

import numpy as np

#: WGS-84 semi-major axis, m
A = 6378137.0
#: WGS-84 first eccentricity squared (docs/model.md §2.1, §2.3)
E2 = 6.69437999014e-3
#: WGS-84 flattening
F = 1.0 / 298.257223563
#: semi-minor axis, m
B = A * (1.0 - F)
#: Earth rotation rate, rad/s (the paper's value, docs/model.md §2.3, (M-3); WGS-84 uses 7.292115e-5)
OMEGA_E = 7.292116e-5
#: Earth gravitational constant incl. atmosphere, m^3/s^2 (WGS-84)
GM = 3.986004418e14
#: zonal harmonics of the WGS-84 normal (ellipsoidal) gravity field
J2 = 1.08262982131e-3
J4 = -2.37091222e-6
#: Somigliana constants (normal gravity on the ellipsoid)
GAMMA_E = 9.7803253359
SOMIGLIANA_K = 0.00193185265241

#: Earth rate vector in ECEF, rad/s
OMEGA_IE_E = np.array([0.0, 0.0, OMEGA_E])


def radii_of_curvature(lat):
    """Meridian radius M and prime-vertical radius N (m) at geodetic latitude ``lat`` (rad)."""
    s2 = np.sin(lat) ** 2
    w = np.sqrt(1.0 - E2 * s2)
    n = A / w
    m = A * (1.0 - E2) / w**3
    return m, n


def geodetic_to_ecef(lat, lon, h):
    """ECEF position (..., 3) of geodetic (lat, lon rad, h m); the paper's x0, y0, z0 at t0 (docs/model.md (M-4), (M-40))."""
    lat = np.asarray(lat, dtype=float)
    lon = np.asarray(lon, dtype=float)
    h = np.asarray(h, dtype=float)
    _, n = radii_of_curvature(lat)
    cl = np.cos(lat)
    return np.stack(
        [
            (n + h) * cl * np.cos(lon),
            (n + h) * cl * np.sin(lon),
            (n * (1.0 - E2) + h) * np.sin(lat),
        ],
        axis=-1,
    )


def ecef_to_geodetic(pos_e):
    """Geodetic (lat, lon, h) of ECEF positions ``pos_e`` (..., 3).

    Bowring's parametric start followed by Newton-like refinement of the latitude; three
    iterations give well under 1e-9 m for heights from -10 km to 1000 km.
    """
    pos_e = np.asarray(pos_e, dtype=float)
    x, y, z = pos_e[..., 0], pos_e[..., 1], pos_e[..., 2]
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    ep2 = (A**2 - B**2) / B**2
    beta = np.arctan2(z * A, p * B)
    lat = np.arctan2(z + ep2 * B * np.sin(beta) ** 3, p - E2 * A * np.cos(beta) ** 3)
    for _ in range(3):
        _, n = radii_of_curvature(lat)
        h = np.where(
            np.abs(np.cos(lat)) > 1e-3,
            p / np.maximum(np.abs(np.cos(lat)), 1e-300) - n,
            np.abs(z) / np.maximum(np.abs(np.sin(lat)), 1e-300) - n * (1.0 - E2),
        )
        lat = np.arctan2(z, p * (1.0 - E2 * n / (n + h)))
    _, n = radii_of_curvature(lat)
    cl, sl = np.cos(lat), np.sin(lat)
    # height along the normal, stable at every latitude
    h = p * cl + z * sl - A * np.sqrt(1.0 - E2 * sl**2)
    return lat, lon, h


def C_n_e(lat, lon):
    """ECEF -> normal frame (x north, y up, z east) DCM, shape (..., 3, 3) (docs/model.md §2.3, (M-2)).

    Rows are the north, up and east unit vectors at (lat, lon) in ECEF; this is the product
    R_z(-pi/2)-type rotation chain of the paper written out directly.
    """
    lat = np.asarray(lat, dtype=float)
    lon = np.asarray(lon, dtype=float)
    sl, cl = np.sin(lat), np.cos(lat)
    so, co = np.sin(lon), np.cos(lon)
    zero = np.zeros_like(sl * so)
    north = np.stack([-sl * co, -sl * so, cl + zero], axis=-1)
    up = np.stack([cl * co, cl * so, sl + zero], axis=-1)
    east = np.stack([-so + zero, co + zero, zero], axis=-1)
    return np.stack([north, up, east], axis=-2)


def gravity_e(pos_e):
    """Normal gravity vector (gravitation + centrifugal) in ECEF at ``pos_e`` (..., 3), m/s^2.

    Gradient of the WGS-84 normal potential truncated at J4 plus the centrifugal
    acceleration Omega^2 (x, y, 0). This is the g* of eq. (2), docs/model.md (M-5); at the ellipsoid surface its
    magnitude matches Somigliana's formula to ~1e-6 m/s^2 and its direction is the
    ellipsoid normal to ~1e-7 rad.
    """
    pos_e = np.asarray(pos_e, dtype=float)
    x, y, z = pos_e[..., 0], pos_e[..., 1], pos_e[..., 2]
    r2 = x * x + y * y + z * z
    r = np.sqrt(r2)
    s = z / r
    ar2 = (A / r) ** 2
    p2 = 0.5 * (3.0 * s * s - 1.0)
    p4 = (35.0 * s**4 - 30.0 * s * s + 3.0) / 8.0
    dp2 = 3.0 * s
    dp4 = (140.0 * s**3 - 60.0 * s) / 8.0
    gm_r2 = GM / r2
    dv_dr = gm_r2 * (-1.0 + 3.0 * J2 * ar2 * p2 + 5.0 * J4 * ar2 * ar2 * p4)
    dv_ds = -gm_r2 * (J2 * ar2 * dp2 + J4 * ar2 * ar2 * dp4)  # already divided by r once
    # grad s = (-x z / r^3, -y z / r^3, 1/r - z^2 / r^3); dv_ds carries 1/r^2, times r -> 1/r
    gx = dv_dr * x / r + dv_ds * (-x * z / r2)
    gy = dv_dr * y / r + dv_ds * (-y * z / r2)
    gz = dv_dr * z / r + dv_ds * (1.0 - z * z / r2)
    w2 = OMEGA_E**2
    return np.stack([gx + w2 * x, gy + w2 * y, gz], axis=-1)


def somigliana(lat, h=0.0):
    """Magnitude of normal gravity (m/s^2) by Somigliana's formula with the standard
    second-order free-air height correction (for checks and reports)."""
    s2 = np.sin(lat) ** 2
    g0 = GAMMA_E * (1.0 + SOMIGLIANA_K * s2) / np.sqrt(1.0 - E2 * s2)
    m = OMEGA_E**2 * A**2 * B / GM
    return g0 * (1.0 - 2.0 / A * (1.0 + F + m - 2.0 * F * s2) * h + 3.0 / A**2 * h * h)


def earth_rate_n(lat):
    """Earth rate in the normal frame (north, up, east): Omega_E (cos lat, sin lat, 0) (docs/model.md §2.3, (M-3))."""
    lat = np.asarray(lat, dtype=float)
    return OMEGA_E * np.stack([np.cos(lat), np.sin(lat), np.zeros_like(lat)], axis=-1)


def transport_rate_n(lat, h, vel_n):
    """Rate of the normal frame relative to ECEF, in n (north, up, east), rad/s.

    With lat_dot = v_N / (M + h) and lon_dot = v_E / ((N + h) cos lat):
    omega_en_n = (lon_dot cos lat, lon_dot sin lat, -lat_dot).
    """
    m, n = radii_of_curvature(lat)
    vn, ve = vel_n[..., 0], vel_n[..., 2]
    lat_dot = vn / (m + h)
    lon_dot = ve / ((n + h) * np.cos(lat))
    return np.stack([lon_dot * np.cos(lat), lon_dot * np.sin(lat), -lat_dot], axis=-1)


def geodetic_rates(lat, h, vel_n):
    """(lat_dot, lon_dot, h_dot) from the normal-frame velocity (north, up, east)."""
    m, n = radii_of_curvature(lat)
    return vel_n[..., 0] / (m + h), vel_n[..., 2] / ((n + h) * np.cos(lat)), vel_n[..., 1]


def gravity_n(lat, lon, h):
    """Normal gravity vector in the normal frame at geodetic (lat, lon, h)."""
    return np.einsum("...ij,...j->...i", C_n_e(lat, lon), gravity_e(geodetic_to_ecef(lat, lon, h)))


def gravity_gradient_e(pos_e, step=1.0):
    """Jacobian d g_e / d pos_e (3x3, 1/s^2) by central differences of :func:`gravity_e`.

    The field is smooth at metre scale, so a 1 m step gives ~1e-12 1/s^2 accuracy.
    """
    pos_e = np.asarray(pos_e, dtype=float)
    out = np.empty(pos_e.shape[:-1] + (3, 3))
    for j in range(3):
        d = np.zeros(3)
        d[j] = step
        out[..., :, j] = (gravity_e(pos_e + d) - gravity_e(pos_e - d)) / (2.0 * step)
    return out
