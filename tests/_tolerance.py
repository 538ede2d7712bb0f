"""Tolerances for comparing a compiled kernel with its numpy reference (issue 15).

A kernel and its reference do the same arithmetic, but the CPU's floating-point path (FMA
contraction, SIMD width, the BLAS kernel chosen at run time) may round differently, so the
comparisons allow rounding and nothing more. Each bound here is derived, not measured on one
machine:

* Covariance after a sequence of scalar Kalman updates. Every update forms dot products of
  length ``n`` (relative rounding <= n eps each) and subtracts a rank-one term; a relative
  perturbation of the covariance is amplified at most by the condition number of its
  correlation matrix (the covariance normalised by its standard deviations, so that states in
  metres, radians and m/s are compared on one scale). First order:
  ``|dP_ij| / sqrt(P_ii P_jj) <= k n eps cond(Corr)`` for ``k`` updates. The bound is about
  20 times the worst difference seen on AMD EPYC and Intel machines, and a real defect (a
  wrong row, a missing Joseph term) shows as 1e-3 or more.
* The state correction, in units of the posterior standard deviation, by the same argument.
"""

from __future__ import annotations

import numpy as np

EPS = np.finfo(float).eps


def correlation_condition(P: np.ndarray) -> float:
    """Condition number of the correlation matrix of the covariance ``P``."""
    d = np.sqrt(np.diag(P))
    return float(np.linalg.cond(P / np.outer(d, d)))


def covariance_bound(P_ref: np.ndarray, n_updates: int) -> float:
    """First-order rounding bound on ``|dP_ij| / sqrt(P_ii P_jj)`` after ``n_updates``
    scalar updates of the ``n x n`` covariance ``P_ref`` (see the module docstring)."""
    n = P_ref.shape[0]
    return n_updates * n * EPS * correlation_condition(P_ref)


def assert_covariance_close(P: np.ndarray, P_ref: np.ndarray, n_updates: int) -> None:
    """``P`` equals ``P_ref`` to the rounding of ``n_updates`` scalar updates."""
    d = np.sqrt(np.outer(np.diag(P_ref), np.diag(P_ref)))
    err = float(np.max(np.abs(P - P_ref) / d))
    bound = covariance_bound(P_ref, n_updates)
    assert err <= bound, f"covariance differs by {err:.3g} (correlation units), rounding bound {bound:.3g}"


def assert_state_close(dx: np.ndarray, dx_ref: np.ndarray, P_ref: np.ndarray, n_updates: int) -> None:
    """State corrections equal to the rounding bound, in units of the posterior sigma."""
    sig = np.sqrt(np.diag(P_ref))
    err = float(np.max(np.abs(dx - dx_ref) / sig))
    bound = covariance_bound(P_ref, n_updates)
    assert err <= bound, f"state correction differs by {err:.3g} sigma, rounding bound {bound:.3g}"
