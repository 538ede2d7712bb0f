"""The truth's kinematic state in closed form at any plan times (docs/model.md §3.1, §3.2,
(M-8)-(M-11); docs/world.md for the turbulent flight), split from
:mod:`micronav.simulation.trajectory`, which generates the flight from it: the velocity and
acceleration from the channels, the attitude and body rate from the Euler angles, the Earth
and transport rates, gravity and the specific force; the 4-node Gauss-Lobatto rule of the
increments; and the turbulent truth a chunk of samples at a time."""

from __future__ import annotations

import numpy as np

from micronav.core import earth
from micronav.core.rotations import euler_rates_to_omega_nb_b, euler_to_C_b_n

def _velocity_n(sched, tau, pert=None):
    """vel_n (M,3), acc_n (M,3) and the channel tuples at plan times tau; ``pert`` the
    turbulence's (x, x_dot, x_ddot) of :meth:`Turbulence.evaluate` at tau, whose speed, track
    and flight-path columns are added to the channels."""
    V, Vd, Vdd = sched.speed(tau)
    chi, chid, chidd = sched.track(tau)
    fpa, fpad, fpadd = sched.fpa(tau)
    if pert is not None:
        x, xd, xdd = pert
        V, Vd, Vdd = V + x[:, 0], Vd + xd[:, 0], Vdd + xdd[:, 0]
        chi, chid, chidd = chi + x[:, 1], chid + xd[:, 1], chidd + xdd[:, 1]
        fpa, fpad, fpadd = fpa + x[:, 2], fpad + xd[:, 2], fpadd + xdd[:, 2]
    cf, sf = np.cos(fpa), np.sin(fpa)
    cc, sc = np.cos(chi), np.sin(chi)
    vel_n = np.stack([V * cf * cc, V * sf, V * cf * sc], axis=-1)
    acc_n = np.stack(
        [
            Vd * cf * cc - V * (sf * fpad * cc + cf * sc * chid),
            Vd * sf + V * cf * fpad,
            Vd * cf * sc + V * (-sf * fpad * sc + cf * cc * chid),
        ],
        axis=-1,
    )
    return vel_n, acc_n, (V, Vd, Vdd), (chi, chid, chidd), (fpa, fpad, fpadd)


def _state(sched, pos, plan, tau: np.ndarray, turb=None) -> dict:
    """Every truth quantity at plan times ``tau`` (sorted); ``turb`` the flight's
    :class:`~micronav.simulation.turbulence.Turbulence` (None: the kind flight)."""
    if turb is not None:
        return _state_turbulent(sched, pos, plan, tau, turb)
    vel_n, acc_n, (V, Vd, _), (chi, chid, chidd), (fpa, fpad, _) = _velocity_n(sched, tau)
    g = plan.g_turn
    q = V * chid / g
    bank = np.arctan(q)
    bank_d = (Vd * chid + V * chidd) / g / (1.0 + q * q)
    psi, theta, gamma = -chi, fpa + plan.angle_of_attack, bank
    llh = pos(tau)
    lat, lon, h = llh[:, 0], llh[:, 1], llh[:, 2]
    C_b_n = euler_to_C_b_n(psi, theta, gamma)
    omega_nb_b = euler_rates_to_omega_nb_b(psi, theta, gamma, -chid, fpad, bank_d)
    return _inertial(vel_n, acc_n, lat, lon, h, C_b_n, omega_nb_b, psi, theta, gamma)


def _state_turbulent(sched, pos, plan, tau: np.ndarray, turb, pert=None) -> dict:
    """:func:`_state` in turbulence (docs/world.md, ``world.turbulence``): the channels carry
    the speed, track and flight-path perturbations (so ``vel_n``, ``acc_n`` and the position
    are those of the perturbed path, exactly); the attitude is the nominal one about which the
    aircraft yaws, pitches and rolls: ``psi = -(chi_nom + dpsi)``, ``theta = fpa_nom + aoa +
    dtheta``, ``gamma = atan(V_nom chi_dot_nom / g) + dphi``, their rates from the same closed
    forms, the body rate by the exact Euler-rate relation. ``pert``: the turbulence at ``tau``
    (:meth:`Turbulence.evaluate`), if already known."""
    tau = np.asarray(tau, dtype=float)
    pert = turb.evaluate(tau) if pert is None else pert
    x, xd, _ = pert
    vel_n, acc_n, _, _, _ = _velocity_n(sched, tau, pert)
    V, Vd, _ = sched.speed(tau)  # the nominal channels carry the attitude
    chi, chid, chidd = sched.track(tau)
    fpa, fpad, _ = sched.fpa(tau)
    g = plan.g_turn
    q = V * chid / g
    bank = np.arctan(q)
    bank_d = (Vd * chid + V * chidd) / g / (1.0 + q * q)
    psi, theta, gamma = -(chi + x[:, 3]), fpa + plan.angle_of_attack + x[:, 4], bank + x[:, 5]
    llh = pos.batched(tau)
    lat, lon, h = llh[:, 0], llh[:, 1], llh[:, 2]
    C_b_n = euler_to_C_b_n(psi, theta, gamma)
    omega_nb_b = euler_rates_to_omega_nb_b(psi, theta, gamma, -(chid + xd[:, 3]), fpad + xd[:, 4], bank_d + xd[:, 5])
    return _inertial(vel_n, acc_n, lat, lon, h, C_b_n, omega_nb_b, psi, theta, gamma)


def _inertial(vel_n, acc_n, lat, lon, h, C_b_n, omega_nb_b, psi, theta, gamma) -> dict:
    """The state dict of :func:`_state` from the kinematics: the Earth and transport rates,
    the body rates, gravity and the specific force (M-10)."""
    w_ie_n = earth.earth_rate_n(lat)
    w_en_n = earth.transport_rate_n(lat, h, vel_n)
    omega_eb_b = omega_nb_b + np.einsum("...ij,...j->...i", C_b_n, w_en_n)
    omega_ib_b = omega_eb_b + np.einsum("...ij,...j->...i", C_b_n, w_ie_n)
    g_n = earth.gravity_n(lat, lon, h)
    f_n = acc_n + np.cross(2.0 * w_ie_n + w_en_n, vel_n) - g_n
    f_b = np.einsum("...ij,...j->...i", C_b_n, f_n)
    return dict(
        lat=lat, lon=lon, h=h, vel_n=vel_n, acc_n=acc_n, C_b_n=C_b_n,
        euler=np.stack([psi, theta, gamma], axis=-1),
        omega_nb_b=omega_nb_b, omega_eb_b=omega_eb_b, omega_ib_b=omega_ib_b, f_b=f_b,
    )  # fmt: skip


#: 4-node Gauss-Lobatto rule on [-1, 1]: nodes -1, -1/sqrt5, 1/sqrt5, 1; weights 1/6, 5/6, 5/6, 1/6.
#: Exact for polynomials of degree 5; its end nodes are the samples themselves, so only two
#: extra evaluations per interval are needed (error ~ 7e-7 dt^7 max|f^(6)|: 1e-22 at 200 Hz).
_LOB_X = np.array([-1.0, -1.0 / np.sqrt(5.0), 1.0 / np.sqrt(5.0), 1.0])
_LOB_W = np.array([1.0, 5.0, 5.0, 1.0]) / 6.0

_STATE_KEYS = ("lat", "lon", "h", "vel_n", "acc_n", "C_b_n", "euler", "omega_nb_b", "omega_eb_b", "omega_ib_b", "f_b")
#: the state keys of the LAZY_FIELDS (the same names)
_LAZY_STATE_KEYS = ("acc_n", "euler", "omega_nb_b", "omega_ib_b", "f_b")
_STATE_SHAPES = {"lat": (), "lon": (), "h": (), "C_b_n": (3, 3)}


def _turbulent_truth(sched, pos, plan, turb, tau, chunk, lazy, dtheta, dvel) -> dict:
    """The truth at the samples ``tau`` = k / rate and the increments into ``dtheta``, ``dvel``
    in turbulence (:func:`_state_turbulent`), a chunk of intervals at a time. The phasors
    ``exp(i w t)`` of the samples and of the interior Lobatto nodes are the chunk start's times
    a table of the offsets (``exp(i w (t0 + d)) = exp(i w t0) exp(i w d)``, the same function to
    ~1e-15 relative: the argument ``w t`` of a direct evaluation is itself rounded to ~1e-11
    rad at t = 1 h), so only the chunk starts take cos and sin."""
    n = tau.size - 1
    keys = [k for k in _STATE_KEYS if not (lazy and k in _LAZY_STATE_KEYS)]
    out = {k: np.empty((n + 1,) + _STATE_SHAPES.get(k, (3,))) for k in keys}
    dt = float(tau[1] - tau[0]) if n >= 1 else 0.0
    m_max = min(chunk, n)
    table = turb.phasors(np.arange(m_max + 1) * dt)  # (m_max + 1, N): exp(i w j dt)
    half = 0.5 * dt
    node_rot = turb.phasors(half * (1.0 + _LOB_X[1:3]))  # (2, N): from the sample to its interval's nodes
    for i0 in range(0, n, chunk):
        i1 = min(i0 + chunk, n)  # intervals i0..i1-1 need samples i0..i1 (one shared)
        m = i1 - i0
        E = table[: m + 1] * turb.phasors(tau[i0])  # samples i0..i1
        ts = tau[i0 : i1 + 1]
        st = _state_turbulent(sched, pos, plan, ts, turb, turb.with_gusts(ts, turb.from_phasors(E)))
        for k in keys:
            out[k][i0 : i1 + 1] = st[k]
        a, b = tau[i0:i1], tau[i0 + 1 : i1 + 1]
        h, mid = 0.5 * (b - a), 0.5 * (b + a)
        tau_nodes = (mid[:, None] + h[:, None] * _LOB_X[None, 1:3]).ravel()
        E_nodes = (E[:-1, None, :] * node_rot[None, :, :]).reshape(-1, E.shape[1])
        sn = _state_turbulent(sched, pos, plan, tau_nodes, turb, turb.with_gusts(tau_nodes, turb.from_phasors(E_nodes)))
        w, f = st["omega_ib_b"], st["f_b"]
        w_in = sn["omega_ib_b"].reshape(-1, 2, 3).sum(axis=1)
        f_in = sn["f_b"].reshape(-1, 2, 3).sum(axis=1)
        hw = h[:, None]
        dtheta[i0:i1] = hw * (_LOB_W[0] * (w[:-1] + w[1:]) + _LOB_W[1] * w_in)
        dvel[i0:i1] = hw * (_LOB_W[0] * (f[:-1] + f[1:]) + _LOB_W[1] * f_in)
    _split_at_edges(sched, pos, plan, turb, tau, dtheta, dvel)
    return out


def _split_at_edges(sched, pos, plan, turb, tau, dtheta, dvel):
    """The increments of the intervals that hold a discrete gust's edge (where the rates'
    second derivative jumps, ``turbulence.Turbulence.breakpoints``) again, the 4-node Lobatto
    rule on each piece between the edges, so that they stay exact (docs/world.md ``world.gusts``)."""
    edges = turb.breakpoints()
    edges = edges[(edges > tau[0]) & (edges < tau[-1])]
    if edges.size == 0:
        return
    for i in np.unique(np.searchsorted(tau, edges, side="right") - 1):
        cuts = np.concatenate([[tau[i]], edges[(edges > tau[i]) & (edges < tau[i + 1])], [tau[i + 1]]])
        a, b = cuts[:-1], cuts[1:]
        h, mid = 0.5 * (b - a), 0.5 * (b + a)
        nodes = (mid[:, None] + h[:, None] * _LOB_X[None, :]).ravel()
        st = _state_turbulent(sched, pos, plan, nodes, turb)
        wts = h[:, None] * _LOB_W[None, :]
        dtheta[i] = np.einsum("pj,pjc->c", wts, st["omega_ib_b"].reshape(-1, 4, 3))
        dvel[i] = np.einsum("pj,pjc->c", wts, st["f_b"].reshape(-1, 4, 3))
