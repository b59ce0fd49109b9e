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

__all__ = ["saturate", "pd_heading", "state_feedback", "ANTIWINDUP", "pi_antiwindup"]

_CA = (ca.SX, ca.MX, ca.DM)


def saturate(u, lo, hi=None):
    """Saturation sat(u) = max(lo, min(u, hi)); symmetric sat(u) = max(−u_max, min(u, u_max))
    when called as ``saturate(u, u_max)``.

    For CasADi values written as nested ``if_else`` selections, which CasADi generates as inline C
    ternaries (``c ? a : 0``), where ``fmin``/``fmax`` are calls into the generated library's
    wrappers and on into libm. The values equal ``numpy.clip`` for every finite u, and a NaN u
    stays NaN (as with ``numpy.clip``) instead of being clipped to a limit. At u = lo or u = hi
    exactly the CasADi Jacobian is that of the linear branch (d sat/du = 1, both limits alike).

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


#: Anti-windup schemes of :func:`state_feedback` for its integral states.
ANTIWINDUP = ("back-calculation", "conditional")


def state_feedback(sys, K, integral=(), name="state_feedback", setpoints=None, gain_prefix="K",
                   limits=None, outputs=None, antiwindup=None, tracking_time=1.0, inputs=None):
    r"""A state-feedback law u = sat(−K (x_a − x_ref)) as a controller Model, integral states included.

    For a design on ``sys`` (a :class:`gnc_sym.linear.StateSpace`, typically from
    :func:`gnc_sym.linear.augment_integral`, with x_a = [z; x]): the states of ``sys`` named in
    ``integral`` become the controller's own states with ż = A_z (x_a − x_ref) (the rows of A
    of the augmentation, ż = C_sel x, Fossen 2021, §16.2.2 LQR with integral action); every other
    state of ``sys`` is an input of the controller under its name (measured), and the outputs are
    ``sys.input_names`` (renamed by ``outputs``). The gains are parameters
    ``<gain_prefix>_<input>_<state>`` with K's values as defaults, so a compiled loop runs any
    gain without recompiling. Composed with the plant by :func:`gnc_sym.model.interconnect`, the
    integral state needs no hand wiring.

    With actuator ``limits`` the output is the saturated command

    .. math::
        v = -K (x_a - x_{ref}), \qquad u_i = \mathrm{sat}(v_i) = \max(u_{i,\min}, \min(v_i, u_{i,\max}))

    and the integral states are protected against windup (Åström & Murray, *Feedback Systems*,
    2nd ed. 2021, §10.4 "Integrator windup"; Åström & Hägglund, *Advanced PID Control*, 2006,
    §3.5) by

    - ``"back-calculation"``: the integrators are driven back by the saturation error through
      the tracking time constant :math:`T_t` (parameter ``T_t``),

      .. math::
          \dot z = A_z (x_a - x_{ref}) + \frac{1}{T_t} K_z^{+} (v - u)

      with :math:`K_z` the columns of K of the integral states and :math:`K_z^{+}` its
      pseudo-inverse: the integral part of the command is :math:`I = -K_z z`, and the PI form
      :math:`\dot I = K_i e + (u - v)/T_t` of Åström & Hägglund gives this :math:`\dot z` (for
      one input and one integral state :math:`K_z^{+} = 1/K_z`); while saturated high
      (v > u) z grows so that −K_z z falls back towards the limit;
    - ``"conditional"``: integration stops while any input is saturated (conditional
      integration, clamping), :math:`\dot z = A_z (x_a - x_{ref})` if :math:`u = v`, else 0.

    Parameters
    ----------
    sys : StateSpace
        The design model; its state and input names are the signal names.
    K : array_like, shape (nu, nx)
        Gain of u = −K x_a (python-control's convention, :func:`gnc_sym.design.lqr`).
    integral : sequence of str
        Names of the integral states of ``sys`` (e.g. ``["int_psi_m"]``).
    name : str
        Name of the controller model.
    setpoints : dict, optional
        ``{state: parameter name}``: regulate the state to that parameter (default 0), e.g.
        ``{"psi": "psi_ref"}``; the parameters are created with default 0.
    gain_prefix : str
        Prefix of the gain parameters.
    limits : dict, optional
        ``{input: u_max}`` (symmetric, ±u_max) or ``{input: (u_min, u_max)}`` by the input names
        of ``sys``; parameters ``<output>_max`` (and ``<output>_min``) with these defaults.
    outputs : dict, optional
        ``{input of sys: output name}``: the controller's output names (e.g.
        ``{"delta": "delta_c"}`` for a servo's command); default the input names.
    inputs : dict, optional
        ``{state of sys: input name}``: the controller's measured inputs (e.g.
        ``{"psi": "psi_hat", "r": "r_hat"}`` to feed back an observer's estimates,
        :func:`gnc_sym.estimation.luenberger_model`); default the state names.
    antiwindup : {"back-calculation", "conditional"}, optional
        Anti-windup of the integral states (needs ``limits`` and ``integral``).
    tracking_time : float
        Default of the parameter ``T_t`` (s) of back-calculation, > 0.

    Returns
    -------
    gnc_sym.model.Model

    Raises
    ------
    ModelError
        At the call, naming the argument: K of the wrong shape, an ``integral``, ``setpoints``,
        ``limits`` or ``outputs`` name that is not a state/input of ``sys``, a limit with
        u_min > u_max, an unknown anti-windup scheme or one without limits or integral states.
    """
    from .errors import ModelError
    from .model import Model, _suggest, check_value

    who = f"state_feedback '{name}'"
    renamed = inputs
    states, inputs = list(sys.state_names), list(sys.input_names)
    nx, nu = len(states), len(inputs)
    try:
        K = np.atleast_2d(np.asarray(K, dtype=float))
    except (TypeError, ValueError):
        raise ModelError(f"{who}: K must be a {nu}x{nx} array of numbers") from None
    if K.shape != (nu, nx):
        raise ModelError(f"{who}: K must be {nu}x{nx} (inputs {inputs} by states {states}), "
                         f"got shape {K.shape}")
    if not np.all(np.isfinite(K)):
        raise ModelError(f"{who}: K must be finite")
    integral = [integral] if isinstance(integral, str) else list(integral)
    for z in integral:
        if z not in states:
            raise ModelError(f"{who}: integral= '{z}' is not a state of the design (states: "
                             f"{', '.join(states)}){_suggest(z, states)}")
    setpoints = dict(setpoints or {})
    for k, v in setpoints.items():
        if k not in states:
            raise ModelError(f"{who}: setpoints= key '{k}' is not a state of the design "
                             f"(states: {', '.join(states)}){_suggest(k, states)}")
        if k in integral:
            raise ModelError(f"{who}: setpoints= key '{k}' is an integral state; give the "
                             "setpoint of the integrated state instead")
        if not (isinstance(v, str) and v.isidentifier()):
            raise ModelError(f"{who}: setpoints= '{k}' must name a parameter (an identifier), "
                             f"got {v!r}")
    renamed = dict(renamed or {})
    for k, v in renamed.items():
        if k not in states or k in integral:
            raise ModelError(f"{who}: inputs= key '{k}' is not a measured state of the design "
                             f"(measured: {', '.join(x for x in states if x not in integral)})"
                             f"{_suggest(k, states)}")
        if not (isinstance(v, str) and v.isidentifier()):
            raise ModelError(f"{who}: inputs= '{k}' must be renamed to an identifier, got {v!r}")
    outputs = dict(outputs or {})
    for k, v in outputs.items():
        if k not in inputs:
            raise ModelError(f"{who}: outputs= key '{k}' is not an input of the design (inputs: "
                             f"{', '.join(inputs)}){_suggest(k, inputs)}")
        if not (isinstance(v, str) and v.isidentifier()):
            raise ModelError(f"{who}: outputs= '{k}' must be renamed to an identifier, got {v!r}")
    out_names = [outputs.get(u, u) for u in inputs]
    if len(set(out_names)) != nu:
        raise ModelError(f"{who}: outputs= gives two inputs the same name ({out_names})")
    lims = {}
    for k, v in dict(limits or {}).items():
        if k not in inputs:
            raise ModelError(f"{who}: limits= key '{k}' is not an input of the design (inputs: "
                             f"{', '.join(inputs)}){_suggest(k, inputs)}")
        if isinstance(v, (tuple, list)):
            if len(v) != 2:
                raise ModelError(f"{who}: limits= '{k}' must be u_max or (u_min, u_max)")
            lo, hi = (check_value(f"limits['{k}']", x) for x in v)
        else:
            hi = check_value(f"limits['{k}']", v, "positive")
            lo = None
        if lo is not None and lo > hi:
            raise ModelError(f"{who}: limits= '{k}' has u_min {lo:g} > u_max {hi:g}")
        lims[k] = (lo, hi)
    if antiwindup is not None:
        if antiwindup not in ANTIWINDUP:
            raise ModelError(f"{who}: antiwindup= {antiwindup!r} is not one of "
                             f"{', '.join(ANTIWINDUP)}{_suggest(antiwindup, ANTIWINDUP)}")
        if not lims or not integral:
            raise ModelError(f"{who}: antiwindup= needs limits= and integral= states (there is "
                             "nothing to wind up otherwise)")
    c = Model(name)
    un = getattr(sys, "units", {}) or {}            # units of the design's signals, if known

    def gain_unit(u, x):
        return f"{un[u]}/({un[x]})" if un.get(u) and un.get(x) else ""

    sym = {}
    for n in states:
        sym[n] = (c.state(n, unit=un.get(n, ""), doc="integral state") if n in integral
                  else c.input(renamed.get(n, n), unit=un.get(n, ""), doc=f"measured {n}"))
    err = []
    for n in states:
        e = sym[n]
        if n in setpoints:
            e = e - c.param(setpoints[n], 0.0, unit=un.get(n, ""), doc=f"setpoint of {n}")
        err.append(e)
    e = ca.vertcat(*err)
    gains = ca.vertcat(*[ca.horzcat(*[c.param(f"{gain_prefix}_{u}_{x}", float(K[i, j]),
                                              unit=gain_unit(u, x), doc=f"gain from {x} to {u}")
                                      for j, x in enumerate(states)])
                         for i, u in enumerate(inputs)])
    v = -ca.mtimes(gains, e)
    u = []
    for i, n in enumerate(inputs):
        if n in lims:
            lo, hi = lims[n]
            o = out_names[i]
            hi_s = c.param(f"{o}_max", hi, unit=un.get(n, ""), doc=f"upper limit of {o}")
            lo_s = -hi_s if lo is None else c.param(f"{o}_min", lo, unit=un.get(n, ""),
                                                   doc=f"lower limit of {o}")
            u.append(saturate(v[i], lo_s, hi_s))
        else:
            u.append(v[i])
    u = ca.vertcat(*u)
    zdot = {z: ca.mtimes(ca.DM(sys.A[states.index(z):states.index(z) + 1, :]), e)
            for z in integral}
    if antiwindup == "back-calculation":
        Tt = c.param("T_t", tracking_time, unit="s", domain="positive",
                     doc="tracking time constant of the back-calculation anti-windup")
        iz = [states.index(z) for z in integral]
        Kz = ca.horzcat(*[gains[:, j] for j in iz])               # nu x q, symbolic gains
        Kz_pinv = ca.pinv(Kz) if (nu, len(iz)) != (1, 1) else 1 / Kz
        corr = ca.mtimes(Kz_pinv, v - u) / Tt
        zdot = {z: zdot[z] + corr[k] for k, z in enumerate(integral)}
    elif antiwindup == "conditional":
        free = 1
        for i in range(nu):
            free = free * (u[i] == v[i])
        zdot = {z: ca.if_else(free, ez, 0) for z, ez in zdot.items()}
    if zdot:
        c.set_dynamics(zdot)
    for i, n in enumerate(out_names):
        c.output(n, u[i], unit=un.get(inputs[i], ""))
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
