r"""Wind for fixed-wing aircraft: the wind triangle and Dryden gusts ([BM12] ch. 4).

Vehicle independent (vectors and speeds in, numbers or CasADi expressions out):

- :func:`wind_triangle`: from the ground velocity, the wind and the attitude, the air-relative
  velocity and V_a, α, β, the ground speed V_g, course χ, crab angle χ − ψ and the flight-path
  angles γ (inertial) and γ_a (air-mass referenced) ([BM12] §2.3, §4.4);
- :func:`heading_for_course`: the heading ψ and ground speed V_g that make good the course χ at
  airspeed V_a in a horizontal wind ([BM12] §4.4, eqs. for level flight);
- :func:`dryden`: the Dryden gust filters H_u, H_v, H_w as a named
  :class:`~gnc_sym.linear.StateSpace` driven by unit-intensity white noise, with the book's
  low-altitude figures (``"light"``, ``"moderate"``) ([BM12] §4.4, Table 4.1);
- :func:`dryden_gusts`: a seeded gust sequence sampled exactly from that process (Φ and the
  discrete covariance Q_d of :func:`gnc_sym.linear.c2d`, Van Loan), so the samples have the
  process's own covariance at any step h.

References
----------
[BM12] R. W. Beard & T. W. McLain, *Small Unmanned Aircraft*, Princeton 2012, §4.4 (wind and
Dryden gusts), §2.3 (wind triangle). MIL-F-8785C (Dryden spectra).
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .errors import ParameterError
from .kinematics import Rzyx
from .linear import StateSpace, c2d
from .model import check_value

__all__ = ["GUSTS", "wind_triangle", "heading_for_course", "dryden", "dryden_gusts", "dryden_model"]

#: Dryden figures at low altitude (50 m), [BM12] Table 4.1: L_u, L_v, L_w (m), σ_u, σ_v, σ_w (m/s).
GUSTS = {
    "none": {"L_u": 200.0, "L_v": 200.0, "L_w": 50.0, "sigma_u": 0.0, "sigma_v": 0.0,
             "sigma_w": 0.0},
    "light": {"L_u": 200.0, "L_v": 200.0, "L_w": 50.0, "sigma_u": 1.06, "sigma_v": 1.06,
              "sigma_w": 0.7},
    "moderate": {"L_u": 200.0, "L_v": 200.0, "L_w": 50.0, "sigma_u": 2.12, "sigma_v": 2.12,
                 "sigma_w": 1.4},
}


def _sym(*a):
    return any(isinstance(v, (ca.SX, ca.MX)) for v in a)


def wind_triangle(v_g, wind, Theta):
    r"""Air data and course from the wind triangle V_a = V_g − V_w ([BM12] §2.3, §4.4).

    With ground velocity :math:`v_g` (NED), wind :math:`v_w` (NED) and attitude Θ = (φ, θ, ψ),
    the air-relative velocity in body axes is :math:`(u_r, v_r, w_r) = R_b^n(\Theta)^T
    (v_g - v_w)` and

    .. math::

        V_a = \|v_g - v_w\|,\ \alpha = \operatorname{atan2}(w_r, u_r),\
        \beta = \arcsin(v_r/V_a),\ V_g = \|v_g\|,\ \chi = \operatorname{atan2}(v_{g,e}, v_{g,n}),

        \gamma = \arcsin(-v_{g,d}/V_g),\ \gamma_a = \arcsin(-(v_{g,d} - v_{w,d})/V_a),\
        \chi_c = \chi - \psi\ \text{(crab angle)}.

    Parameters
    ----------
    v_g, wind : sequence of 3 (m/s), NED
    Theta : sequence of 3 (rad), Euler angles φ, θ, ψ

    Returns
    -------
    dict with ``V_a, alpha, beta, V_g, chi, gamma, gamma_a, crab, u_r, v_r, w_r``.
    """
    sym = _sym(*v_g, *wind, *Theta)
    L = ca if sym else math
    var = [v_g[i] - wind[i] for i in range(3)]
    R = Rzyx(*Theta)
    if sym:
        vb = ca.mtimes(R.T, ca.vertcat(*var))
        ur, vr, wr = vb[0], vb[1], vb[2]
    else:
        vb = np.asarray(R, dtype=float).T @ np.array(var, dtype=float)
        ur, vr, wr = (float(v) for v in vb)
    Va = L.sqrt(var[0] ** 2 + var[1] ** 2 + var[2] ** 2)
    Vg = L.sqrt(v_g[0] ** 2 + v_g[1] ** 2 + v_g[2] ** 2)
    chi = L.atan2(v_g[1], v_g[0])
    out = {"V_a": Va, "alpha": L.atan2(wr, ur), "beta": L.asin(vr / Va), "V_g": Vg, "chi": chi,
           "gamma": L.asin(-v_g[2] / Vg), "gamma_a": L.asin(-var[2] / Va),
           "u_r": ur, "v_r": vr, "w_r": wr}
    out["crab"] = chi - Theta[2]
    return out


def heading_for_course(chi, Va, w_n, w_e):
    r"""Heading and ground speed that make good course χ at airspeed V_a in a horizontal wind.

    Level flight (γ = γ_a = 0), [BM12] §4.4: the air velocity
    :math:`V_a(\cos\psi, \sin\psi)` plus the wind must point along χ, so

    .. math::

        \psi = \chi - \arcsin\frac{-w_n\sin\chi + w_e\cos\chi}{V_a},\quad
        V_g = V_a\cos(\chi - \psi) + w_n\cos\chi + w_e\sin\chi .

    Raises
    ------
    ParameterError
        Numeric V_a not positive, or a wind speed at or above the airspeed (the course cannot be
        held in every direction).
    """
    if _sym(chi, Va, w_n, w_e):
        c = ca.asin((-w_n * ca.sin(chi) + w_e * ca.cos(chi)) / Va)
        return chi - c, Va * ca.cos(c) + w_n * ca.cos(chi) + w_e * ca.sin(chi)
    Va = check_value("Va", Va, "positive")
    W = math.hypot(float(w_n), float(w_e))
    if W >= Va:
        raise ParameterError("wind", f"must be below the airspeed Va = {Va:g} m/s (got a wind "
                                     f"speed of {W:g} m/s)")
    c = math.asin((-w_n * math.sin(chi) + w_e * math.cos(chi)) / Va)
    return chi - c, Va * math.cos(c) + w_n * math.cos(chi) + w_e * math.sin(chi)


def _figures(intensity, overrides):
    if intensity not in GUSTS:
        raise ParameterError("gust", f"must be one of {', '.join(GUSTS)}", intensity)
    fig = dict(GUSTS[intensity])
    for k, v in (overrides or {}).items():
        if k not in fig:
            raise ParameterError(k, f"is not a Dryden figure (known: {', '.join(fig)})")
        fig[k] = check_value(k, v, "nonnegative" if k.startswith("sigma") else "positive")
    return fig


def dryden(Va, intensity="light", **figures):
    r"""The Dryden gust filters as one StateSpace driven by unit white noise ([BM12] §4.4).

    .. math::

        H_u(s) = \sigma_u\sqrt{\frac{2V_a}{L_u}}\frac{1}{s + V_a/L_u},\quad
        H_v(s) = \sigma_v\sqrt{\frac{3V_a}{L_v}}\frac{s + V_a/(\sqrt3 L_v)}{(s + V_a/L_v)^2},

    and H_w like H_v with L_w, σ_w. Driven by white noise of unit intensity
    (E[n(t)n(t+τ)] = δ(τ)), each output has variance σ² and the two-sided power spectral
    density :math:`|H(j\omega)|^2`. States ``x_u, x_v1, x_v2, x_w1, x_w2`` (controllable canonical form
    of each filter), inputs ``n_u, n_v, n_w``, outputs ``u_wg, v_wg, w_wg`` (m/s, body axes).

    Parameters
    ----------
    Va : float
        Airspeed (m/s), > 0.
    intensity : {"none", "light", "moderate"}
        The low-altitude figures of :data:`GUSTS`.
    **figures
        Overrides of ``L_u, L_v, L_w`` (m) and ``sigma_u, sigma_v, sigma_w`` (m/s).
    """
    Va = check_value("Va", Va, "positive")
    f = _figures(intensity, figures)
    A = np.zeros((5, 5))
    B = np.zeros((5, 3))
    C = np.zeros((3, 5))
    a = Va / f["L_u"]
    A[0, 0], B[0, 0], C[0, 0] = -a, 1.0, f["sigma_u"] * math.sqrt(2 * Va / f["L_u"])
    for k, (Ln, sn) in enumerate((("L_v", "sigma_v"), ("L_w", "sigma_w"))):
        i = 1 + 2 * k
        a = Va / f[Ln]
        # (s + a/sqrt3) / (s + a)^2 in controllable form: x1' = x2, x2' = -a^2 x1 - 2a x2 + n
        A[i, i + 1] = 1.0
        A[i + 1, i], A[i + 1, i + 1] = -a * a, -2 * a
        B[i + 1, 1 + k] = 1.0
        g = f[sn] * math.sqrt(3 * Va / f[Ln])
        C[1 + k, i], C[1 + k, i + 1] = g * a / math.sqrt(3.0), g
    return StateSpace(A, B, C, np.zeros((3, 3)),
                      state_names=["x_u", "x_v1", "x_v2", "x_w1", "x_w2"],
                      input_names=["n_u", "n_v", "n_w"], output_names=["u_wg", "v_wg", "w_wg"])


def dryden_gusts(Va, N, h, seed, intensity="light", **figures):
    r"""A seeded Dryden gust sequence sampled exactly at steps of h ([BM12] §4.4).

    The filter state is propagated by the exact discretisation of :func:`dryden`,
    :math:`x_{k+1} = \Phi x_k + w_k`, :math:`w_k \sim N(0, Q_d)` with
    :math:`Q_d = \int_0^h e^{As} B B^T e^{A^T s} ds` (:func:`gnc_sym.linear.c2d`, Van Loan),
    started from the stationary covariance P (:math:`A P + P A^T + B B^T = 0`), so every sample
    has the process's own covariance and the sequence its exact autocorrelation.

    Parameters
    ----------
    Va : float
        Airspeed (m/s) of the filters.
    N : int
        Number of samples.
    h : float
        Sample step (s), > 0.
    seed : int
        Seed of numpy's default generator (PCG64).
    intensity, **figures
        As :func:`dryden`.

    Returns
    -------
    numpy.ndarray, shape (N, 3)
        Columns u_wg, v_wg, w_wg (m/s, body axes).
    """
    import scipy.linalg as sla

    h = check_value("h", h, "positive")
    N = int(N)
    if N < 1:
        raise ParameterError("N", "must be a positive integer", N)
    sys = dryden(Va, intensity, **figures)
    dsys, Qd = c2d(sys, h, Qc=np.eye(3), G=sys.B)
    P = sla.solve_continuous_lyapunov(sys.A, -sys.B @ sys.B.T)
    rng = np.random.default_rng(seed)

    def chol(M):
        w, V = np.linalg.eigh(0.5 * (M + M.T))
        return V * np.sqrt(np.clip(w, 0.0, None))
    Lq, Lp = chol(Qd), chol(P)
    x = Lp @ rng.standard_normal(5)
    out = np.empty((N, 3))
    for k in range(N):
        out[k] = sys.C @ x
        x = dsys.A @ x + Lq @ rng.standard_normal(5)
    return out


# ------------------------------------------------------------------------------------------------
# gusts inside a compiled loop: the exact discrete Dryden process driven by MRG32k3a
# ------------------------------------------------------------------------------------------------
_M1, _M2 = 4294967087.0, 4294944443.0          # L'Ecuyer (1999) MRG32k3a moduli
_A12, _A13N, _A21, _A23N = 1403580.0, 810728.0, 527612.0, 1370589.0


def _mrg_step(s):
    """One MRG32k3a step on s = [x1(n-3), x1(n-2), x1(n-1), x2(n-3), x2(n-2), x2(n-1)] (floats
    holding integers; every product stays below 2^53, so double arithmetic is exact, as in
    L'Ecuyer's reference implementation). Returns (s_next, u in (0, 1))."""
    p1 = ca.fmod(_A12 * s[1] - _A13N * s[0], _M1)
    p1 = ca.if_else(p1 < 0, p1 + _M1, p1)
    p2 = ca.fmod(_A21 * s[5] - _A23N * s[3], _M2)
    p2 = ca.if_else(p2 < 0, p2 + _M2, p2)
    d = p1 - p2
    u = ca.if_else(d <= 0, d + _M1, d) / (_M1 + 1.0)
    return [s[1], s[2], p1, s[4], s[5], p2], u


def dryden_model(Va, h, intensity="light", name="dryden", **figures):
    r"""Dryden gusts as a discrete-time :class:`~gnc_sym.model.Model`, seeded by a parameter.

    The filter state follows the exact discretisation of :func:`dryden` at step h,
    :math:`x_{k+1} = \Phi x_k + L\,\xi_k` with :math:`L L^T = Q_d` (:func:`gnc_sym.linear.c2d`,
    Van Loan) and :math:`\xi_k \sim N(0, I_5)` from Box–Muller on MRG32k3a uniforms
    (L'Ecuyer 1999; exact in double arithmetic), so a compiled loop with no inputs carries its
    own gusts and a Monte Carlo varies only the parameter ``seed``. The generator state is
    seeded at the first step from ``seed`` (x = 0 marks "not started"), and the filter starts at
    rest (zero gust), its covariance reaching the stationary σ² within a few L/V_a.

    Returns
    -------
    Model
        states ``x_u, x_v1, x_v2, x_w1, x_w2`` and ``mrg_0`` … ``mrg_5`` (discrete updates, zero
        continuous dynamics); parameter ``seed``; outputs ``u_wg, v_wg, w_wg`` (m/s).
    """
    from .model import Model

    h = check_value("h", h, "positive")
    sys = dryden(Va, intensity, **figures)
    dsys, Qd = c2d(sys, h, Qc=np.eye(3), G=sys.B)
    w, V = np.linalg.eigh(Qd)
    Lq = V * np.sqrt(np.clip(w, 0.0, None))
    m = Model(name, description=f"Dryden gusts ({intensity}, Va = {Va:g} m/s, h = {h:g} s), "
                                "exact c2d driven by MRG32k3a")
    X = [m.state(n, doc="Dryden filter state") for n in sys.state_names]
    S = [m.state(f"mrg_{i}", doc="MRG32k3a generator state") for i in range(6)]
    seed = m.param("seed", 1.0, domain="nonnegative", doc="gust seed")
    started = S[2] > 0
    base = ca.floor(seed)
    init = [1.0 + ca.fmod(base * c + d, (_M1 if i < 3 else _M2) - 1.0)
            for i, (c, d) in enumerate(((69069.0, 12345.0), (1664525.0, 1013904223.0),
                                        (22695477.0, 1.0), (1103515245.0, 12345.0),
                                        (134775813.0, 1.0), (214013.0, 2531011.0)))]
    s = [ca.if_else(started, S[i], init[i]) for i in range(6)]
    us = []
    for _ in range(6):
        s, u = _mrg_step(s)
        us.append(u)
    xi = []
    for j in range(3):
        r = ca.sqrt(-2 * ca.log(us[2 * j]))
        xi += [r * ca.cos(2 * math.pi * us[2 * j + 1]), r * ca.sin(2 * math.pi * us[2 * j + 1])]
    x = ca.vertcat(*X)
    xn = ca.mtimes(ca.DM(dsys.A), x) + ca.mtimes(ca.DM(Lq), ca.vertcat(*xi[:5]))
    m.set_dynamics({n: 0 for n in m.state_names})
    m.set_update({**{n: xn[i] for i, n in enumerate(sys.state_names)},
                  **{f"mrg_{i}": s[i] for i in range(6)}})
    y = ca.mtimes(ca.DM(sys.C), x)
    for i, n in enumerate(sys.output_names):
        m.output(n, y[i], unit="m/s")
    return m
