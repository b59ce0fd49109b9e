"""Ship models for path following (exam Problem 1), written once as CasADi expressions.

- :func:`nomoto`: first-order Nomoto yaw model T ṙ + r = K (δ + d) ([F21] Ch. 7, §7.2);
- :func:`path_following`: planar kinematics at constant speed U with the Nomoto yaw dynamics,
  states N, E, ψ, r ([F21] Ch. 12, straight-line path following);
- :func:`cross_track`: cross-track error dynamics ẏ_e = U sin(ψ − χ_p), states y_e, ψ, r
  ([F21] Ch. 12, LOS guidance);
- :func:`kinematics_6dof`: η̇ = J_Θ(η) ν ([F21] Ch. 2, eq. 2.40), from which the reduced equations
  ψ̇ = r and ẏ_e = U ψ of 1b follow by small-angle reduction (:func:`gnc_sym.symbolic.small_angle`);
- :func:`nomoto_pd_gains`: the pole-placement gains of the PD heading law
  (:func:`gnc_sym.control.pd_heading`) for the Nomoto ship ([F21] §15.3; exam 1f, 1h, 4c);
- :func:`pd_autopilot`: that law as a controller Model (inputs ``psi, r, psi_d``, output
  ``delta``), and :func:`heading_loop`: the one PD + Nomoto loop, composed by signal name
  (:func:`gnc_sym.model.interconnect`), that problems 1 and 4 and the waypoint scenarios build on.

The yaw dynamics are written in one place (:func:`nomoto`) and the other models call its CasADi
Function, so nothing is typed twice. Units are SI: s, 1/s, m/s, rad, rad/s.

References
----------
[F21] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., Wiley 2021.
"""
from __future__ import annotations

import math

import casadi as ca

from gnc_sym.control import saturate
from gnc_sym.errors import DesignError
from gnc_sym.kinematics import J
from gnc_sym.model import Model

__all__ = ["nomoto", "path_following", "cross_track", "kinematics_6dof", "rudder_saturation",
           "turning_radius", "nomoto_pd_gains", "pd_autopilot", "heading_loop", "nomoto_yaw",
           "DELTA_MAX"]

#: Default rudder limit, 35 deg in rad (a typical mechanical limit; the ship-waypoints scenario's).
DELTA_MAX = math.radians(35.0)


def rudder_saturation(delta, delta_max=DELTA_MAX):
    """Rudder saturation sat(δ) = max(−δ_max, min(δ, δ_max)) (rad), :func:`gnc_sym.control.saturate`.

    Works for numbers (returns a float/ndarray) and for CasADi values (``if_else``, generated as
    inline C ternaries). [F21] Ch. 15, actuator saturation of the rudder.
    """
    return saturate(delta, delta_max)


def turning_radius(U, K, delta):
    """Steady turning radius R = U / r_ss = U / (K δ) (m) of the Nomoto ship ([F21] Ch. 7, §7.2).

    In steady state ṙ = 0, so r_ss = K δ and the ship turns on a circle of radius U / |K δ|.
    """
    return abs(float(U) / (float(K) * float(delta)))


def nomoto_pd_gains(T, K, zeta, omega_n):
    """PD heading gains for the Nomoto ship by pole placement ([F21] §15.3; exam 1f, 1h, 4c).

    With δ = −K_p (ψ − ψ_d) − K_d r (:func:`gnc_sym.control.pd_heading`) on T ṙ + r = K δ,
    ψ̇ = r, the closed loop is T ψ̈ + (1 + K K_d) ψ̇ + K K_p ψ = K K_p ψ_d; matching
    s² + 2ζω_n s + ω_n² gives

    K_p = T ω_n² / K,   K_d = (2 ζ ω_n T − 1) / K.

    These are the formulas that :func:`gnc_sym.derivations.problem1.pd_design` derives
    symbolically from the model (and checks against this function).

    Parameters
    ----------
    T, K : float
        Nomoto time constant (s, > 0) and gain (1/s, != 0).
    zeta, omega_n : float
        Relative damping and natural frequency (rad/s) of the closed heading loop.

    Returns
    -------
    Kp (rad/rad), Kd (s)

    With CasADi symbols the same formulas come back as expressions, unchecked.

    Raises
    ------
    DesignError
        Naming ``zeta`` when the design needs feedback of the wrong sign: K K_d < 0, i.e.
        2ζω_n T < 1 (the ship alone is more damped than the specification; e.g. ζ = 0.1 for the
        exam's ship, ERRATA 8), or K K_p <= 0.

    Examples
    --------
    >>> Kp, Kd = nomoto_pd_gains(22.0, 0.1, 1.0, 0.1)
    >>> round(Kp, 9), round(Kd, 9)
    (2.2, 34.0)
    """
    Kp = T * omega_n**2 / K
    Kd = (2 * zeta * omega_n * T - 1) / K
    if any(isinstance(v, (ca.SX, ca.MX)) for v in (T, K, zeta, omega_n)):
        return Kp, Kd   # CasADi expressions (a design inside generated code): no check here
    if K * Kd < 0 or K * Kp <= 0:
        raise DesignError(
            f"parameter 'zeta': zeta = {zeta:g} needs the negative PD gain Kd = {Kd:.4g} "
            f"(2*zeta*omega_n*T = {2 * zeta * omega_n * T:.4g} < 1: the ship alone is more damped "
            "than the specification); choose a larger zeta or omega_b")
    return Kp, Kd


def _nomoto_params(m, disturbance, saturation):
    T = m.param("T", 22.0, unit="s", domain="positive", doc="Nomoto time constant")
    K = m.param("K", 0.1, unit="1/s", domain="nonzero", doc="Nomoto gain")
    extra = {}
    if disturbance:
        extra["d"] = m.param("d", 0.0, unit="rad", doc="constant rudder-input disturbance")
    if saturation:
        extra["delta_max"] = m.param("delta_max", DELTA_MAX, unit="rad", domain="positive",
                                     doc="rudder limit |δ| <= delta_max")
    return T, K, extra


def nomoto(disturbance=False, saturation=False):
    """First-order Nomoto yaw model T ṙ + r = K (sat(δ) + d) ([F21] Ch. 7, §7.2, eq. 7.30).

    Parameters
    ----------
    disturbance : bool
        Add the parameter ``d`` (rad, default 0): a constant disturbance entering with the rudder,
        ṙ = (K (δ + d) − r) / T (e.g. a wind or current moment, exam P4 4c).
    saturation : bool
        Add the parameter ``delta_max`` (rad, default 35°) and saturate the rudder inside the
        model, δ -> :func:`rudder_saturation` (δ, δ_max).

    Returns
    -------
    Model
        state ``r`` (rad/s), input ``delta`` (rad), parameters ``T`` (s, > 0), ``K`` (1/s, != 0)
        [, ``d``] [, ``delta_max``].
    """
    m = Model("nomoto", description="T r_dot + r = K (delta + d)")
    r = m.state("r", unit="rad/s", doc="yaw rate")
    delta = m.input("delta", unit="rad", doc="rudder angle")
    T, K, extra = _nomoto_params(m, disturbance, saturation)
    d_eff = rudder_saturation(delta, extra["delta_max"]) if saturation else delta
    if disturbance:
        d_eff = d_eff + extra["d"]
    m.set_dynamics(r=(K * d_eff - r) / T)
    return m


def _yaw_rate_dot(m, r, delta, disturbance, saturation):
    """ṙ for model ``m`` from the Nomoto Function (composition, not a second copy)."""
    nom = nomoto(disturbance=disturbance, saturation=saturation)
    p = ca.vertcat(*[m.sym(n) for n in nom.param_names])
    return nom.f(r, delta, p)


def path_following(disturbance=False, saturation=False):
    """Planar path-following model at constant speed U ([F21] Ch. 12; yaw from :func:`nomoto`).

    Ṅ = U cos ψ,  Ė = U sin ψ,  ψ̇ = r,  ṙ = (K δ − r) / T

    (the 6-DOF kinematics with φ = θ = 0, v = w = 0, u = U; see :func:`kinematics_6dof`).
    Options as in :func:`nomoto`.

    Returns
    -------
    Model
        states ``N, E`` (m), ``psi`` (rad), ``r`` (rad/s); input ``delta`` (rad); parameters
        ``T, K`` [, ``d``] [, ``delta_max``], ``U`` (m/s, > 0).
    """
    m = Model("ship_path_following", description="N,E,psi,r at speed U with Nomoto yaw")
    m.state("N", unit="m", doc="north position")
    m.state("E", unit="m", doc="east position")
    psi = m.state("psi", unit="rad", doc="heading")
    r = m.state("r", unit="rad/s", doc="yaw rate")
    delta = m.input("delta", unit="rad", doc="rudder angle")
    _nomoto_params(m, disturbance, saturation)
    U = m.param("U", 10.0, unit="m/s", domain="positive", doc="forward speed")
    m.set_dynamics(N=U * ca.cos(psi), E=U * ca.sin(psi), psi=r,
                   r=_yaw_rate_dot(m, r, delta, disturbance, saturation))
    return m


def cross_track(disturbance=False, saturation=False):
    """Cross-track error model ẏ_e = U sin(ψ − χ_p) with Nomoto yaw ([F21] Ch. 12, LOS guidance).

    With the path-fixed error y_e = −(N − N_k) sin χ_p + (E − E_k) cos χ_p
    (:func:`gnc_sym.guidance.path_errors`) and Ṅ = U cos ψ, Ė = U sin ψ:

    ẏ_e = U (sin ψ cos χ_p − cos ψ sin χ_p) = U sin(ψ − χ_p),  ψ̇ = r,  ṙ = (K δ − r) / T.

    For χ_p = 0 and small ψ this is the exam's ẏ_e = U ψ (1b) and ẏ_e = U sin ψ (1e).

    Returns
    -------
    Model
        states ``y_e`` (m), ``psi`` (rad), ``r`` (rad/s); input ``delta`` (rad); parameters
        ``T, K`` [, ``d``] [, ``delta_max``], ``U`` (m/s, > 0), ``chi_p`` (rad, default 0).
    """
    m = Model("ship_cross_track", description="y_e_dot = U sin(psi - chi_p) with Nomoto yaw")
    m.state("y_e", unit="m", doc="cross-track error (positive to starboard of the path)")
    psi = m.state("psi", unit="rad", doc="heading")
    r = m.state("r", unit="rad/s", doc="yaw rate")
    delta = m.input("delta", unit="rad", doc="rudder angle")
    _nomoto_params(m, disturbance, saturation)
    U = m.param("U", 10.0, unit="m/s", domain="positive", doc="forward speed")
    chi_p = m.param("chi_p", 0.0, unit="rad", doc="path-tangential angle")
    m.set_dynamics(y_e=U * ca.sin(psi - chi_p), psi=r,
                   r=_yaw_rate_dot(m, r, delta, disturbance, saturation))
    return m


def kinematics_6dof():
    """6-DOF Euler-angle kinematics η̇ = J_Θ(η) ν ([F21] Ch. 2, eq. 2.40; exam P1 with ERRATA 1).

    η = [N, E, D, φ, θ, ψ] (m, rad) are the states, ν = [u, v, w, p, q, r] (m/s, rad/s) the inputs,
    J_Θ = diag(R_b^n(Θ), T_Θ(Θ)) from :func:`gnc_sym.kinematics.J`. For example

    Ė = u sψ cθ + v (cψ cφ + sφ sθ sψ) + w (sθ sψ cφ − cψ sφ),
    ψ̇ = q sφ / cθ + r cφ / cθ   (θ ≠ ±90°),

    which reduce to Ė = U ψ and ψ̇ = r for small φ, θ, ψ, v = w = q = 0 and u = U (exam 1b).

    Returns
    -------
    Model
        states ``N, E, D, phi, theta, psi``; inputs ``u, v, w, p, q, r``; no parameters.
    """
    m = Model("kinematics_6dof", description="eta_dot = J(eta) nu")
    eta = [m.state(n, unit=un) for n, un in
           zip(("N", "E", "D", "phi", "theta", "psi"), ("m", "m", "m", "rad", "rad", "rad"))]
    nu = [m.input(n, unit=un) for n, un in
          zip(("u", "v", "w", "p", "q", "r"), ("m/s",) * 3 + ("rad/s",) * 3)]
    eta_dot = ca.mtimes(J(ca.vertcat(*eta)), ca.vertcat(*nu))
    m.set_dynamics({n: eta_dot[i] for i, n in enumerate(m.state_names)})
    return m


def pd_autopilot(Kp=1.0, Kd=0.0, saturation=True, name="pd_autopilot", output="delta",
                 limit="delta_max", limit_default=DELTA_MAX):
    """PD heading autopilot δ = sat(−K_p ssa(ψ − ψ_d) − K_d r) as a controller Model ([F21] §15.3).

    :func:`gnc_sym.control.pd_heading` with the gains (and the rudder limit ``delta_max`` when
    ``saturation``) as parameters, so one compiled loop runs any gains. Composed with a ship
    model by signal name (:func:`gnc_sym.model.interconnect`): its inputs ``psi``, ``r`` are fed
    by the ship's states and ``psi_d`` by a guidance law (or, unconnected, by an input).

    ``output`` names the command (e.g. ``delta_c`` for a ship whose rudder servo takes a
    command) and ``limit`` its limit parameter (default ``delta_max``, ``limit_default`` rad).

    Returns
    -------
    Model
        inputs ``psi`` (rad), ``r`` (rad/s), ``psi_d`` (rad); parameters ``Kp`` (rad/rad),
        ``Kd`` (s) [, ``delta_max`` (rad, > 0)]; output ``delta`` (rad).
    """
    from gnc_sym.control import pd_heading

    m = Model(name, description="delta = sat(-Kp ssa(psi - psi_d) - Kd r)")
    psi = m.input("psi", unit="rad", doc="measured heading")
    r = m.input("r", unit="rad/s", doc="measured yaw rate")
    psi_d = m.input("psi_d", unit="rad", doc="desired heading")
    kp = m.param("Kp", Kp, unit="rad/rad", doc="proportional heading gain")
    kd = m.param("Kd", Kd, unit="s", doc="derivative heading gain")
    dmax = m.param(limit, limit_default, unit="rad", domain="positive",
                   doc="rudder limit") if saturation else None
    m.output(output, pd_heading(psi, psi_d, r, kp, kd, dmax), unit="rad")
    return m


def heading_loop(saturation=False, disturbance=False):
    """The PD heading loop of the Nomoto ship, composed by signal name ([F21] §15.3; exam 1f, 4c).

    A yaw model ψ̇ = r, T ṙ + r = K (δ + d) (the yaw rate from :func:`nomoto`) and
    :func:`pd_autopilot`, connected where ``delta`` meets ``delta`` and ``psi``, ``r`` meet the
    ship's states; ψ_d stays an input. The closed loop is
    T ψ̈ + (1 + K K_d) ψ̇ + K K_p ψ = K K_p ψ_d (unsaturated, small heading errors).

    Returns
    -------
    Model
        states ``psi, r``; input ``psi_d``; parameters ``T, K`` [, ``d``], ``Kp, Kd``
        [, ``delta_max``]; output ``delta``.
    """
    from gnc_sym.model import interconnect

    return interconnect([nomoto_yaw(disturbance), pd_autopilot(saturation=saturation)],
                        name="nomoto_pd_loop")


def nomoto_yaw(disturbance=False, saturation=False):
    """Heading and yaw rate of the Nomoto ship: ψ̇ = r, T ṙ + r = K (δ + d) ([F21] §7.2).

    The yaw rate is :func:`nomoto`'s Function (composition, not a second copy).

    Returns
    -------
    Model
        states ``psi`` (rad), ``r`` (rad/s); input ``delta`` (rad); parameters ``T, K``
        [, ``d``] [, ``delta_max``].
    """
    yaw = Model("nomoto_yaw", description="psi_dot = r, T r_dot + r = K (delta + d)")
    yaw.state("psi", unit="rad", doc="heading")
    r = yaw.state("r", unit="rad/s", doc="yaw rate")
    delta = yaw.input("delta", unit="rad", doc="rudder angle")
    _nomoto_params(yaw, disturbance, saturation)
    yaw.set_dynamics(psi=r, r=_yaw_rate_dot(yaw, r, delta, disturbance, saturation))
    return yaw
