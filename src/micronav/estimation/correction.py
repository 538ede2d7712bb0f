"""Correction of a session by the radar velocity: recursive least squares through the
transition of the error model over [t0, T] (docs/model.md §10.3–§10.5, (M-45)–(M-50); the paper's eq. 6-10, Fig. 3).

Each measurement j at t_j observes dX(t_j) = Phi(t_j, t0) dX(t0) + w_j; the estimate is of
dX(t0): ``y_j = H_j Phi_j dX0 + (H_j w_j + v_j)``, processed as sequential scalar updates in
Joseph form (numerically safe). The paper's three empirical procedures:

1. the initial covariance ``P0`` is chosen (inflated) so that the initial conditions are
   corrected at once (``inflation`` multiplies the a-priori sigmas);
2. the first correction step with it gives the a-posteriori estimate at t0;
3. the corrected errors are propagated over the session: dX(t) = Phi(t, t0) dX0_hat.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from micronav.estimation.measurements.base import Linearized


@dataclass(frozen=True)
class RlsResult:
    """``dx0`` (n,) the estimated error at t0; ``P0_prior`` and ``P0_post`` (n, n);
    ``innovations`` (J,) standardized innovations (y - H0 dx0_prior) / sqrt(S)."""

    dx0: np.ndarray
    P0_prior: np.ndarray
    P0_post: np.ndarray
    innovations: np.ndarray


def scalar_update(x, P, h, y, r):
    """One scalar Kalman/RLS update in Joseph form (pure). Returns (x, P, nu/sqrt(S))."""
    Ph = P @ h
    s = float(h @ Ph + r)
    if not (s > 0.0):
        raise ValueError(f"innovation variance must be positive, got {s}")
    k = Ph / s
    nu = y - float(h @ x)
    x = x + k * nu
    A = np.eye(len(x)) - np.outer(k, h)
    P = A @ P @ A.T + r * np.outer(k, k)
    return x, 0.5 * (P + P.T), nu / np.sqrt(s)


def rls_initial_error(P0, measurements: list[tuple[Linearized, np.ndarray, np.ndarray]],
                      inflation: float = 1.0) -> RlsResult:
    """Estimate dX(t0) from measurements ``(lin, Phi_j, Qd_j)`` (procedures 1-2).

    ``Phi_j = Phi(t_j, t0)``, ``Qd_j`` the process noise accumulated to t_j; its projection
    ``H Qd H^T`` is added to the measurement variance (exact for one measurement; for several
    it neglects the correlation of their process noise, which a smoother would keep).
    """
    P = np.asarray(P0, dtype=float) * inflation**2
    x = np.zeros(P.shape[0])
    prior = P.copy()
    nus = []
    for lin, Phi_j, Qd_j in measurements:
        h0 = lin.H @ Phi_j
        r = lin.R + float(lin.H @ Qd_j @ lin.H)
        x, P, nu = scalar_update(x, P, h0, lin.y, r)
        nus.append(nu)
    return RlsResult(x, prior, P, np.asarray(nus))


def propagate_errors(Phi, dx0):
    """Procedure 3: dX(t_k) = Phi(t_k, t0) dX0 for every node k, shape (K, n)."""
    return np.einsum("kij,j->ki", Phi, dx0)
