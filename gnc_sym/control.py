"""Vehicle-independent feedback laws: actuator saturation and the PD heading law.

Each function accepts numbers (returns floats or arrays) or CasADi symbols (returns CasADi
expressions), so one law is derived symbolically, linearised by exact Jacobians, evaluated in a
Python loop and compiled into generated C. The gains are designed elsewhere, for the vehicle at
hand (e.g. :func:`gnc_sym.models.ship.nomoto_pd_gains` for a Nomoto ship).

- :func:`saturate`: sat(u) = max(lo, min(u, hi)), symmetric sat(u) = max(−u_max, min(u, u_max));
- :func:`state_feedback`: an LQR (or placed) law u = −K (x − x_ref) as a controller
  :class:`~gnc_sym.model.Model` with the integral states of an ``augment_integral`` design as its
  own states and the gains as run-time parameters, ready for
  :func:`gnc_sym.model.interconnect`;
- :func:`pi_antiwindup`: u = sat(u_ff + k_p e + k_i z − d) with ż = e stopped while saturated in
  the direction e drives (conditional integration, [BM12] §6.5);
- :func:`pd_heading`: δ = sat(−K_p ssa(ψ − ψ_d) − K_d r), the PD heading autopilot
  ([F21] §15.3; exam 1f, 1h; its K_i = 0 special case of the PID law of §15.3 in 4c).

Angles in rad, rates in rad/s; the heading error is wrapped with :func:`gnc_sym.kinematics.ssa`
to [−π, π), so a heading just across the ±π cut gives a small error, not one of almost 2π. The
wrap has zero derivative almost everywhere, so the law's Jacobian is that of the unwrapped PD.

Reference
---------
[F21] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., Wiley
2021, Ch. 15 (PID autopilots, actuator saturation).
[BM12] R. W. Beard & T. W. McLain, *Small Unmanned Aircraft*, Princeton 2012, §6.5 (integrator
anti-windup).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .kinematics import ssa

__all__ = ["saturate", "pd_heading", "state_feedback", "pi_antiwindup"]

_CA = (ca.SX, ca.MX, ca.DM)


def saturate(u, lo, hi=None):
    """Saturation sat(u) = max(lo, min(u, hi)); symmetric sat(u) = max(−u_max, min(u, u_max))
    when called as ``saturate(u, u_max)``.

    For CasADi values written as nested ``if_else`` selections, which CasADi generates as inline C
    ternaries (``c ? a : 0``), where ``fmin``/``fmax`` are calls into the generated library's
    wrappers and on into libm. The values equal ``numpy.clip`` for every finite u, and a NaN u
    stays NaN (as with ``numpy.clip``) instead of being clipped to a limit.

    Parameters
    ----------
    u : float, numpy array or casadi SX/MX/DM
    lo : float or casadi symbol
        The lower limit, or with ``hi`` omitted the symmetric limit u_max > 0.
    hi : float or casadi symbol, optional
        The upper limit (>= lo), e.g. a throttle's [0, 1].

    Returns
    -------
    float, ndarray or casadi expression

    Examples
    --------
    >>> saturate(2.0, 0.5), saturate(-0.2, 0.5)
    (0.5, -0.2)
    >>> saturate(1.5, 0.0, 1.0), saturate(-0.3, 0.0, 1.0)
    (1.0, 0.0)
    """
    if hi is None:
        lo, hi = -lo, lo
    if isinstance(u, _CA) or isinstance(lo, _CA) or isinstance(hi, _CA):
        return ca.if_else(u > hi, hi, ca.if_else(u < lo, lo, u))
    if float(lo) > float(hi):
        raise ValueError(f"saturate: lower limit {lo} is above the upper limit {hi}")
    out = np.clip(np.asarray(u, dtype=float), float(lo), float(hi))
    return float(out) if out.ndim == 0 else out


def pd_heading(psi, psi_d, r, Kp, Kd, delta_max=None):
    """PD heading law δ = −K_p ssa(ψ − ψ_d) − K_d r, saturated at ±δ_max when given.

    Parameters
    ----------
    psi, psi_d : float, array or casadi symbol
        Heading and desired heading (rad).
    r : float, array or casadi symbol
        Yaw rate (rad/s), the derivative term (no derivative of ψ_d: a constant or slowly
        varying command).
    Kp, Kd : float or casadi symbol
        Proportional (rad/rad) and derivative (s) gains.
    delta_max : float or casadi symbol, optional
        Actuator limit (rad); None for the unsaturated (linear) law.

    Returns
    -------
    delta : actuator command (rad)

    Examples
    --------
    >>> round(pd_heading(-3.13, 3.13, 0.0, 1.0, 0.0), 6)   # across the ±π cut: a small error
    -0.023185
    """
    delta = -Kp * ssa(psi - psi_d) - Kd * r
    return delta if delta_max is None else saturate(delta, delta_max)


def state_feedback(sys, K, integral=(), name="state_feedback", setpoints=None, gain_prefix="K"):
    """A state-feedback law u = −K (x_a − x_ref) as a controller Model, integral states included.

    For a design on ``sys`` (a :class:`gnc_sym.linear.StateSpace`, typically from
    :func:`gnc_sym.linear.augment_integral`, with x_a = [z; x]): the states of ``sys`` named in
    ``integral`` become the controller's own states with ż = A_z (x_a − x_ref) (the rows of A
    of the augmentation, ż = C_sel x, Fossen 2021, §16.2.2 LQR with integral action); every other
    state of ``sys`` is an input of the controller under its name (measured), and the outputs are
    ``sys.input_names``. The gains are parameters ``<gain_prefix>_<input>_<state>`` with K's values
    as defaults, so a compiled loop runs any gain without recompiling. Composed with the plant by
    :func:`gnc_sym.model.interconnect`, the integral state needs no hand wiring.

    Parameters
    ----------
    sys : StateSpace
        The design model; its state and input names are the signal names.
    K : array_like, shape (nu, nx)
        Gain of u = −K x_a (python-control's convention, :func:`gnc_sym.design.lqr`).
    integral : sequence of str
        Names of the integral states of ``sys`` (e.g. ``["z"]``).
    name : str
        Name of the controller model.
    setpoints : dict, optional
        ``{state: parameter name}``: regulate the state to that parameter (default 0), e.g.
        ``{"psi": "psi_ref"}``; the parameters are created with default 0.

    Returns
    -------
    gnc_sym.model.Model
    """
    from .errors import ModelError
    from .model import Model

    K = np.atleast_2d(np.asarray(K, dtype=float))
    nx, nu = len(sys.state_names), len(sys.input_names)
    if K.shape != (nu, nx):
        raise ModelError(f"state_feedback '{name}': K must be {nu}x{nx} (inputs {sys.input_names} "
                         f"by states {sys.state_names}), got {K.shape}")
    for z in integral:
        if z not in sys.state_names:
            raise ModelError(f"state_feedback '{name}': '{z}' is not a state of the design "
                             f"(states: {', '.join(sys.state_names)})")
    setpoints = dict(setpoints or {})
    c = Model(name)
    sym = {}
    for n in sys.state_names:
        sym[n] = c.state(n, doc="integral state") if n in integral else c.input(n)
    err = []
    for n in sys.state_names:
        e = sym[n]
        if n in setpoints:
            e = e - c.param(setpoints[n], 0.0, doc=f"setpoint of {n}")
        err.append(e)
    e = ca.vertcat(*err)
    gains = ca.vertcat(*[ca.horzcat(*[c.param(f"{gain_prefix}_{u}_{x}", float(K[i, j]),
                                              doc=f"gain from {x} to {u}")
                                      for j, x in enumerate(sys.state_names)])
                         for i, u in enumerate(sys.input_names)])
    for z in integral:
        i = sys.state_names.index(z)
        c.set_dynamics({z: ca.mtimes(ca.DM(sys.A[i:i + 1, :]), e)})
    u = -ca.mtimes(gains, e)
    for i, n in enumerate(sys.input_names):
        c.output(n, u[i])
    return c


def pi_antiwindup(e, z, kp, ki, lo, hi, ff=0.0, d=0.0):
    r"""Saturated PI law with conditional-integration anti-windup ([BM12] §6.5; [F21] §15.3).

    .. math::

        v = u_{ff} + k_p e + k_i z - d,\quad u = \operatorname{sat}_{[lo, hi]}(v),\quad
        \dot z = \begin{cases} 0 & v > hi \text{ and } k_i e > 0,\ \text{or } v < lo
        \text{ and } k_i e < 0\\ e & \text{otherwise} \end{cases}

    so the integrator stops only while it would drive the output further into the limit (it
    unwinds as soon as the error changes sign). Works for numbers and CasADi expressions (the
    switch is an ``if_else``, generated as inline C).

    Parameters
    ----------
    e : float or casadi expression
        Error (command − measurement).
    z : float or casadi symbol
        Integrator state (the integral of e).
    kp, ki : float or casadi symbol
        Proportional and integral gains (either sign).
    lo, hi : float or casadi symbol
        Output limits.
    ff : float or casadi expression
        Feed-forward (e.g. the trim value of the actuator).
    d : float or casadi expression
        A derivative (damping) term subtracted before the limit, e.g. k_d q.

    Returns
    -------
    (u, zdot)

    Examples
    --------
    >>> pi_antiwindup(1.0, 0.0, 2.0, 1.0, -1.0, 1.0)     # saturated, e pushes further: frozen
    (1.0, 0.0)
    >>> pi_antiwindup(-1.0, 3.0, 2.0, 1.0, -1.0, 1.0)    # saturated, e unwinds: integrates
    (1.0, -1.0)
    """
    v = ff + kp * e + ki * z - d
    u = saturate(v, lo, hi)
    if any(isinstance(a, _CA) for a in (e, z, kp, ki, lo, hi, ff, d)):
        wind = ca.logic_or(ca.logic_and(v > hi, ki * e > 0), ca.logic_and(v < lo, ki * e < 0))
        return u, ca.if_else(wind, 0, e)
    wind = (v > hi and ki * e > 0) or (v < lo and ki * e < 0)
    return u, (0.0 if wind else float(e))
