r"""Fixed-wing UAV: the 12-state Beard & McLain model with the Aerosonde figures, and its trim.

States x = [p_n, p_e, h, u, v, w, phi, theta, psi, p, q, r] (m, m/s, rad, rad/s; h = -p_d is the
altitude), inputs u = [delta_e, delta_a, delta_r, delta_t] (rad, rad, rad, throttle 0..1). No wind,
so the air-relative velocity is the body velocity:

.. math::
    V_a = \sqrt{u^2 + v^2 + w^2},\qquad \alpha = \operatorname{atan2}(w, u),\qquad
    \beta = \arcsin(v / V_a)

Equations of motion ([BM12] §5.1 summary of the nonlinear equations; exam Problem 2 as corrected by
ERRATA 12-14: the psi-dot and p-dot lines separated, V_a (not V_c) in r-dot, C_Yr, C_pr, C_rr),
with :math:`R_b^n` = ``Rzyx`` ([F21] eq. 2.18) and :math:`T_\Theta` = ``Tzyx`` ([F21] eq. 2.29):

.. math::
    \begin{aligned}
    [\dot p_n, \dot p_e, -\dot h]^\top &= R_b^n(\Theta)\,[u, v, w]^\top \\
    [\dot u, \dot v, \dot w]^\top &= -\omega \times v_b + R_b^n(\Theta)^\top [0, 0, g]^\top
        + F_{aero}/m + F_{prop}/m \\
    [\dot\phi, \dot\theta, \dot\psi]^\top &= T_\Theta(\Theta)\,[p, q, r]^\top \\
    \dot p &= \Gamma_1 p q - \Gamma_2 q r + \tfrac12 \rho V_a^2 S b \Big[C_{p_0} + C_{p_\beta}\beta
        + C_{p_p} \frac{b p}{2V_a} + C_{p_r} \frac{b r}{2V_a} + C_{p_{\delta_a}}\delta_a
        + C_{p_{\delta_r}}\delta_r\Big] \\
    \dot q &= \Gamma_5 p r - \Gamma_6 (p^2 - r^2) + \frac{\rho V_a^2 S c}{2 J_y} \Big[C_{m_0}
        + C_{m_\alpha}\alpha + C_{m_q} \frac{c q}{2V_a} + C_{m_{\delta_e}}\delta_e\Big] \\
    \dot r &= \Gamma_7 p q - \Gamma_1 q r + \tfrac12 \rho V_a^2 S b \big[C_{r_0} + \dots\big]
        \quad (\text{as } \dot p \text{ with the } C_{r_*})
    \end{aligned}

with

.. math::
    \frac{F_{aero}}{m} = \frac{\rho V_a^2 S}{2m} \begin{bmatrix}
    C_X(\alpha) + C_{X_q}(\alpha) \frac{c q}{2V_a} + C_{X_{\delta_e}}(\alpha)\,\delta_e \\
    C_{Y_0} + C_{Y_\beta}\beta + C_{Y_p} \frac{b p}{2V_a} + C_{Y_r} \frac{b r}{2V_a}
    + C_{Y_{\delta_a}}\delta_a + C_{Y_{\delta_r}}\delta_r \\
    C_Z(\alpha) + C_{Z_q}(\alpha) \frac{c q}{2V_a} + C_{Z_{\delta_e}}(\alpha)\,\delta_e
    \end{bmatrix}

and the propeller force
:math:`F_{prop}/m = \rho S_{prop} C_{prop}/(2m)\,[(k_{motor}\delta_t)^2 - V_a^2]` along body x.
The lift/drag model with the stall blend :math:`\sigma(\alpha)` is that of
``docs/reference/aerosonde.md``:

.. math::
    \begin{aligned}
    C_L &= (1 - \sigma)(C_{L_0} + C_{L_\alpha}\alpha)
        + \sigma\, 2 \operatorname{sign}(\alpha) \sin^2\alpha \cos\alpha \\
    C_D &= C_{D_p} + \frac{(C_{L_0} + C_{L_\alpha}\alpha)^2}{\pi e AR},\qquad AR = b^2 / S \\
    C_X &= -C_D \cos\alpha + C_L \sin\alpha,\qquad C_Z = -C_D \sin\alpha - C_L \cos\alpha
    \end{aligned}

and likewise :math:`C_{X_q}, C_{Z_q}` from :math:`(C_{L_q}, C_{D_q})`, :math:`C_{X_{\delta_e}},
C_{Z_{\delta_e}}` from :math:`(C_{L_{\delta_e}}, C_{D_{\delta_e}})`.

Every figure is a :class:`gnc_sym.model.Model` parameter with its Aerosonde default, so the same
model serves as the true plant and, with perturbed parameters, as a controller's internal model.
Note the geometry names: the wing span is ``b_w`` and the chord ``c_w`` (``b`` and ``c`` are
reserved for the control-effectiveness symbols of the backstepping derivation), the Oswald factor
is ``e_os`` and the stall-blend steepness ``M_stall``.

References
----------
[BM12] R. W. Beard & T. W. McLain, *Small Unmanned Aircraft: Theory and Practice*, Princeton
University Press 2012: §3.3 (inertia constants Gamma_i), §4.2-4.3 (aerodynamic and propulsion
model, stall blend), §5.1 (12-state equations), §5.3 (trim), App. E Table E.2 (Aerosonde figures).
[F21] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., 2021, Ch. 2.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from gnc_sym.errors import DesignError
from gnc_sym.fixedwing import inertia_constants  # [BM12] §3.3, re-exported here
from gnc_sym.kinematics import Rzyx, Smtrx, Tzyx
from gnc_sym.model import Model, check_value

__all__ = ["AEROSONDE_SOURCE", "aerosonde_params", "inertia_constants", "air_data",
           "aero_coefficients", "uav_model", "Trim", "trim", "stall_speed",
           "STATE_NAMES", "INPUT_NAMES", "WIND_INPUTS"]

AEROSONDE_SOURCE = ("R. W. Beard & T. W. McLain, Small Unmanned Aircraft, Princeton 2012, "
                    "App. E, Table E.2 (Aerosonde), as given in docs/reference/aerosonde.md")

STATE_NAMES = ["p_n", "p_e", "h", "u", "v", "w", "phi", "theta", "psi", "p", "q", "r"]
INPUT_NAMES = ["delta_e", "delta_a", "delta_r", "delta_t"]
#: The wind inputs of ``uav_model(wind=True)``: steady wind (NED) and gusts (body axes), m/s.
WIND_INPUTS = ["wind_n", "wind_e", "wind_d", "u_wg", "v_wg", "w_wg"]

# name: (value, unit, domain, description). The ONE place of the Aerosonde figures ([BM12] Table E.2).
_AEROSONDE = {
    # mass, inertia
    "m": (13.5, "kg", "positive", "mass"),
    "Jx": (0.8244, "kg m^2", "positive", "roll inertia"),
    "Jy": (1.135, "kg m^2", "positive", "pitch inertia"),
    "Jz": (1.759, "kg m^2", "positive", "yaw inertia"),
    "Jxz": (0.1204, "kg m^2", "real", "roll-yaw product of inertia"),
    # geometry
    "S": (0.55, "m^2", "positive", "wing area"),
    "b_w": (2.8956, "m", "positive", "wing span b"),
    "c_w": (0.18994, "m", "positive", "mean chord c"),
    "S_prop": (0.2027, "m^2", "positive", "propeller disc area"),
    "e_os": (0.9, "", "positive", "Oswald efficiency e"),
    # air, gravity
    "rho": (1.2682, "kg/m^3", "positive", "air density"),
    "g": (9.81, "m/s^2", "positive", "gravity"),
    # propulsion
    "k_motor": (80.0, "m/s", "positive", "motor constant"),
    "k_Tp": (0.0, "", "real", "propeller torque constant (0: no torque term in the model)"),
    "k_Omega": (0.0, "", "real", "propeller speed constant (0: no torque term in the model)"),
    "C_prop": (1.0, "", "positive", "propeller coefficient"),
    # stall blend
    "M_stall": (50.0, "", "positive", "stall blend steepness M"),
    "alpha0": (0.4712, "rad", "positive", "stall angle of attack"),
    "epsilon": (0.1592, "", "real", "(listed in Table E.2; not used by this model)"),
    # longitudinal
    "C_L0": (0.28, "", "real", ""), "C_D0": (0.03, "", "real", "(linear drag model; not used)"),
    "C_m0": (-0.02338, "", "real", ""), "C_Lalpha": (3.45, "1/rad", "real", ""),
    "C_Dalpha": (0.30, "1/rad", "real", "(linear drag model; not used)"),
    "C_malpha": (-0.38, "1/rad", "real", ""),
    "C_Lq": (0.0, "", "real", ""), "C_Dq": (0.0, "", "real", ""), "C_mq": (-3.6, "", "real", ""),
    "C_Ldelta_e": (-0.36, "1/rad", "real", ""), "C_Ddelta_e": (0.0, "1/rad", "real", ""),
    "C_mdelta_e": (-0.5, "1/rad", "real", ""), "C_Dp": (0.0437, "", "real", "parasitic drag"),
    # lateral
    "C_Y0": (0.0, "", "real", ""), "C_l0": (0.0, "", "real", ""), "C_n0": (0.0, "", "real", ""),
    "C_Ybeta": (-0.98, "1/rad", "real", ""), "C_lbeta": (-0.12, "1/rad", "real", ""),
    "C_nbeta": (0.25, "1/rad", "real", ""),
    "C_Yp": (0.0, "", "real", ""), "C_lp": (-0.26, "", "real", ""), "C_np": (0.022, "", "real", ""),
    "C_Yr": (0.0, "", "real", ""), "C_lr": (0.14, "", "real", ""), "C_nr": (-0.35, "", "real", ""),
    "C_Ydelta_a": (0.0, "1/rad", "real", ""), "C_ldelta_a": (0.08, "1/rad", "real", ""),
    "C_ndelta_a": (0.06, "1/rad", "real", ""),
    "C_Ydelta_r": (-0.17, "1/rad", "real", ""), "C_ldelta_r": (0.105, "1/rad", "real", ""),
    "C_ndelta_r": (-0.032, "1/rad", "real", ""),
}

# Figures of Table E.2 the exam's model does not use (kept in the table for completeness).
_UNUSED = ("k_Tp", "k_Omega", "epsilon", "C_D0", "C_Dalpha")


def aerosonde_params(with_units=False):
    """The Aerosonde figures of [BM12] App. E, Table E.2 (SI units, angles in rad).

    Parameters
    ----------
    with_units : bool
        Return ``{name: (value, unit, description)}`` instead of ``{name: value}``.

    Returns
    -------
    dict
        A fresh copy; source :data:`AEROSONDE_SOURCE`. ``k_Tp``, ``k_Omega``, ``epsilon``,
        ``C_D0`` and ``C_Dalpha`` are listed in the table but not used by the exam's model.
    """
    if with_units:
        return {k: (v, u, d) for k, (v, u, _dom, d) in _AEROSONDE.items()}
    return {k: v for k, (v, *_r) in _AEROSONDE.items()}


def air_data(u, v, w):
    """Airspeed, angle of attack and sideslip without wind ([BM12] §2.3, eq. 2.8).

    :math:`V_a = \\sqrt{u^2 + v^2 + w^2}`, :math:`\\alpha = \\operatorname{atan2}(w, u)`,
    :math:`\\beta = \\arcsin(v / V_a)`.
    Accepts CasADi symbols or numbers (numbers give floats).
    """
    L = ca if any(isinstance(a, (ca.SX, ca.MX)) for a in (u, v, w)) else math
    Va = L.sqrt(u ** 2 + v ** 2 + w ** 2)
    return Va, L.atan2(w, u), L.asin(v / Va)


def aero_coefficients(alpha, P):
    """Body-axis longitudinal coefficients of [BM12] §4.2 with the stall blend (aerosonde.md).

    .. math::
        \\begin{aligned}
        \\sigma(\\alpha) &= \\frac{1 + e^{-M(\\alpha-\\alpha_0)} + e^{M(\\alpha+\\alpha_0)}}
            {(1 + e^{-M(\\alpha-\\alpha_0)})(1 + e^{M(\\alpha+\\alpha_0)})} \\\\
        C_L &= (1-\\sigma)(C_{L_0} + C_{L_\\alpha}\\alpha)
            + \\sigma\\, 2 \\operatorname{sign}(\\alpha) \\sin^2\\alpha \\cos\\alpha \\\\
        C_D &= C_{D_p} + \\frac{(C_{L_0} + C_{L_\\alpha}\\alpha)^2}{\\pi e AR},\\qquad AR = b^2/S \\\\
        C_X &= -C_D \\cos\\alpha + C_L \\sin\\alpha,\\qquad C_Z = -C_D \\sin\\alpha - C_L \\cos\\alpha \\\\
        C_{X_q} &= -C_{D_q} \\cos\\alpha + C_{L_q} \\sin\\alpha,\\qquad
        C_{Z_q} = -C_{D_q} \\sin\\alpha - C_{L_q} \\cos\\alpha \\quad (\\text{same for } \\delta_e)
        \\end{aligned}

    Parameters
    ----------
    alpha : casadi.SX or float
        Angle of attack (rad).
    P : dict
        Parameter name -> value or CasADi symbol (names as in :func:`aerosonde_params`).

    Returns
    -------
    dict with ``sigma, C_L, C_D, C_X, C_Z, C_Xq, C_Zq, C_Xdelta_e, C_Zdelta_e``.
    """
    sym = isinstance(alpha, (ca.SX, ca.MX)) or any(isinstance(v, (ca.SX, ca.MX)) for v in P.values())
    L = ca if sym else np
    M, a0 = P["M_stall"], P["alpha0"]
    e1, e2 = L.exp(-M * (alpha - a0)), L.exp(M * (alpha + a0))
    sigma = (1 + e1 + e2) / ((1 + e1) * (1 + e2))
    lin = P["C_L0"] + P["C_Lalpha"] * alpha
    ca_, sa = L.cos(alpha), L.sin(alpha)
    C_L = (1 - sigma) * lin + sigma * 2 * L.sign(alpha) * sa ** 2 * ca_
    AR = P["b_w"] ** 2 / P["S"]
    C_D = P["C_Dp"] + lin ** 2 / (math.pi * P["e_os"] * AR)
    return {
        "sigma": sigma, "C_L": C_L, "C_D": C_D,
        "C_X": -C_D * ca_ + C_L * sa, "C_Z": -C_D * sa - C_L * ca_,
        "C_Xq": -P["C_Dq"] * ca_ + P["C_Lq"] * sa, "C_Zq": -P["C_Dq"] * sa - P["C_Lq"] * ca_,
        "C_Xdelta_e": -P["C_Ddelta_e"] * ca_ + P["C_Ldelta_e"] * sa,
        "C_Zdelta_e": -P["C_Ddelta_e"] * sa - P["C_Ldelta_e"] * ca_,
    }


def uav_model(name="aerosonde", wind=False):
    """The 12-state Beard & McLain fixed-wing model as a :class:`gnc_sym.model.Model`.

    ẋ = f(x, u, p) with x = [p_n, p_e, h, u, v, w, phi, theta, psi, p, q, r],
    u = [delta_e, delta_a, delta_r, delta_t] and p the Aerosonde figures (defaults from
    :func:`aerosonde_params`); the equations are those of the module docstring ([BM12] §5.1,
    corrected per ERRATA 12-14). Outputs ``V_a``, ``alpha``, ``beta`` (no wind).

    With ``wind=True`` ([BM12] §4.4) the model has six more inputs, the steady wind ``wind_n,
    wind_e, wind_d`` (NED, m/s) and the gusts ``u_wg, v_wg, w_wg`` (body axes, m/s); the air data
    come from the air-relative velocity v_r = v_b − (R_b^n(Θ)^T w_s + w_g)
    (:func:`gnc_sym.wind.wind_triangle`), the kinematics and ω × v from the ground velocity v_b,
    and the outputs add the ground speed ``V_g`` and course ``chi`` (zero wind gives the
    wind-free model exactly).

    Returns
    -------
    Model
        Parameters stay symbolic; ``model.xdot(x, u)`` evaluates with the Aerosonde defaults and
        ``model.xdot(x, u, {"m": 12.0})`` with overrides.

    Examples
    --------
    >>> m = uav_model()
    >>> xd = m.xdot([0, 0, 100, 35, 0, 0, 0, 0, 0, 0, 0, 0], [0, 0, 0, 0.5])
    >>> round(float(xd[0]), 12)   # p_n-dot = u at zero attitude
    35.0
    """
    mdl = Model(name, description="Beard & McLain (2012) 12-state fixed-wing UAV, Aerosonde "
                                  "figures (App. E, Table E.2); ERRATA 12-14 applied")
    units = {"p_n": "m", "p_e": "m", "h": "m", "u": "m/s", "v": "m/s", "w": "m/s", "phi": "rad",
             "theta": "rad", "psi": "rad", "p": "rad/s", "q": "rad/s", "r": "rad/s"}
    X = {n: mdl.state(n, unit=units[n]) for n in STATE_NAMES}
    U = {n: mdl.input(n, unit="" if n == "delta_t" else "rad") for n in INPUT_NAMES}
    P = {k: mdl.param(k, v, unit=u, domain=dom, doc=d)
         for k, (v, u, dom, d) in _AEROSONDE.items() if k not in _UNUSED}

    u, v, w = X["u"], X["v"], X["w"]
    phi, theta, psi = X["phi"], X["theta"], X["psi"]
    p, q, r = X["p"], X["q"], X["r"]
    de, da, dr, dt = U["delta_e"], U["delta_a"], U["delta_r"], U["delta_t"]
    if wind:
        W = {n: mdl.input(n, unit="m/s") for n in WIND_INPUTS}
        wb = Rzyx(phi, theta, psi).T @ ca.vertcat(W["wind_n"], W["wind_e"], W["wind_d"])
        Va, alpha, beta = air_data(u - wb[0] - W["u_wg"], v - wb[1] - W["v_wg"],
                                   w - wb[2] - W["w_wg"])
    else:
        Va, alpha, beta = air_data(u, v, w)
    co = aero_coefficients(alpha, P)
    Gm = inertia_constants(P["Jx"], P["Jy"], P["Jz"], P["Jxz"])
    rho, S, b, c, mass, g = P["rho"], P["S"], P["b_w"], P["c_w"], P["m"], P["g"]
    qbar = 0.5 * rho * Va ** 2  # dynamic pressure

    # kinematics: NED position rates, altitude h = -p_d
    vb = ca.vertcat(u, v, w)
    ned = Rzyx(phi, theta, psi) @ vb
    euler = Tzyx(phi, theta) @ ca.vertcat(p, q, r)

    # forces per unit mass in body axes
    Fa = qbar * S / mass * ca.vertcat(
        co["C_X"] + co["C_Xq"] * c * q / (2 * Va) + co["C_Xdelta_e"] * de,
        P["C_Y0"] + P["C_Ybeta"] * beta + P["C_Yp"] * b * p / (2 * Va)
        + P["C_Yr"] * b * r / (2 * Va) + P["C_Ydelta_a"] * da + P["C_Ydelta_r"] * dr,
        co["C_Z"] + co["C_Zq"] * c * q / (2 * Va) + co["C_Zdelta_e"] * de)
    Fp = ca.vertcat(rho * P["S_prop"] * P["C_prop"] / (2 * mass)
                    * ((P["k_motor"] * dt) ** 2 - Va ** 2), 0, 0)
    grav = Rzyx(phi, theta, psi).T @ ca.vertcat(0, 0, g)
    vdot = -Smtrx(ca.vertcat(p, q, r)) @ vb + grav + Fa + Fp

    # moments: C_p* = G3 C_l* + G4 C_n*, C_r* = G4 C_l* + G8 C_n*  ([BM12] §5.1)
    def lat(prefix_l, prefix_n, G_l, G_n):
        cf = {s: G_l * P[prefix_l + s] + G_n * P[prefix_n + s]
              for s in ("0", "beta", "p", "r", "delta_a", "delta_r")}
        return (cf["0"] + cf["beta"] * beta + cf["p"] * b * p / (2 * Va) + cf["r"] * b * r / (2 * Va)
                + cf["delta_a"] * da + cf["delta_r"] * dr)

    pdot = Gm["Gamma1"] * p * q - Gm["Gamma2"] * q * r + qbar * S * b * lat(
        "C_l", "C_n", Gm["Gamma3"], Gm["Gamma4"])
    qdot = (Gm["Gamma5"] * p * r - Gm["Gamma6"] * (p ** 2 - r ** 2)
            + qbar * S * c / P["Jy"] * (P["C_m0"] + P["C_malpha"] * alpha
                                        + P["C_mq"] * c * q / (2 * Va) + P["C_mdelta_e"] * de))
    rdot = Gm["Gamma7"] * p * q - Gm["Gamma1"] * q * r + qbar * S * b * lat(
        "C_l", "C_n", Gm["Gamma4"], Gm["Gamma8"])

    mdl.set_dynamics(p_n=ned[0], p_e=ned[1], h=-ned[2], u=vdot[0], v=vdot[1], w=vdot[2],
                     phi=euler[0], theta=euler[1], psi=euler[2], p=pdot, q=qdot, r=rdot)
    mdl.output("V_a", Va, unit="m/s").output("alpha", alpha, unit="rad").output("beta", beta,
                                                                              unit="rad")
    if wind:
        mdl.output("V_g", ca.sqrt(ned[0] ** 2 + ned[1] ** 2 + ned[2] ** 2), unit="m/s")
        mdl.output("chi", ca.atan2(ned[1], ned[0]), unit="rad")
    return mdl


def stall_speed(params=None):
    """Level-flight stall speed estimate V_s = sqrt(2 m g / (rho S C_L,max)) ([BM12] §4.2).

    C_L,max is the largest C_L(alpha) of the blended lift curve on 0 < alpha < 1 rad (dense grid).
    Used only for error messages and the choice of the default airspeed.
    """
    P = aerosonde_params()
    P.update(params or {})
    a = np.linspace(1e-4, 1.0, 20001)
    cl = aero_coefficients(a, P)["C_L"]
    return float(np.sqrt(2 * P["m"] * P["g"] / (P["rho"] * P["S"] * cl.max())))


@dataclass
class Trim:
    """Wings-level, level-flight trim at airspeed ``Va``: x*, u* and the residual ‖f(x*, u*) − ẋ*‖∞."""

    Va: float
    alpha: float
    theta: float
    delta_e: float
    delta_t: float
    x: np.ndarray
    u: np.ndarray
    residual: float

    def as_dict(self):
        """The contract's 2b trim fields (rad, throttle 0..1) plus residual and airspeed."""
        return {"alpha": self.alpha, "theta": self.theta, "delta_e": self.delta_e,
                "delta_t": self.delta_t, "Va": self.Va, "residual": self.residual}


def trim(Va, model=None, p=None, h=100.0, alpha_max=None, delta_e_max=math.radians(45)):
    """Wings-level, constant-altitude trim at airspeed ``Va`` ([BM12] §5.3, gamma = 0, R = inf).

    With phi = psi = v = p = q = r = 0, theta = alpha (flight-path angle 0), u = V_a cos alpha and
    w = V_a sin alpha, the three unknowns (alpha, delta_e, delta_t) solve u' = w' = q' = 0
    (delta_a = delta_r = 0 keep the lateral rates zero by symmetry). Solved by CasADi's Newton
    ``rootfinder`` on the model's own expressions; the residual ‖f(x*, u*) − ẋ*‖∞ with
    ẋ* = [V_a, 0, ..., 0] over all 12 states is returned (< 1e-10 in practice).

    Parameters
    ----------
    Va : float
        Airspeed (m/s), > 0.
    model : Model, optional
        Default :func:`uav_model`; ``uav_model(wind=True)`` too (inputs by name: every input
        but ``delta_e`` and ``delta_t`` is held at zero, so the trim is in still air).
    p : dict, optional
        Parameter overrides (e.g. a perturbed mass).
    h : float
        Altitude of the trim state (m); the dynamics do not depend on it.
    alpha_max : float, optional
        Largest acceptable |alpha| (rad); default the stall angle alpha0 of the model.
    delta_e_max : float
        Largest acceptable |delta_e| (rad).

    Returns
    -------
    Trim

    Raises
    ------
    ParameterError
        Va <= 0 or not a number.
    DesignError
        No trim in the attached-flow envelope: Newton did not converge, or the solution needs
        alpha beyond stall, |delta_e| > delta_e_max or a throttle outside [0, 1].
    """
    Va = check_value("Va", Va, "positive")
    mdl = model or uav_model()
    pv = mdl.param_values(p)
    pd = dict(zip(mdl.param_names, pv))
    a_max = pd["alpha0"] if alpha_max is None else float(alpha_max)

    z = ca.SX.sym("z", 3)  # alpha, delta_e, delta_t
    al, de, dt = z[0], z[1], z[2]
    x = ca.vertcat(0, 0, h, Va * ca.cos(al), 0, Va * ca.sin(al), 0, al, 0, 0, 0, 0)
    # inputs by name: delta_e, delta_t; every other input (delta_a, delta_r, a wind) is zero
    i_e, i_t = mdl.input_names.index("delta_e"), mdl.input_names.index("delta_t")
    uu = ca.vertcat(*[de if i == i_e else dt if i == i_t else 0
                      for i in range(len(mdl.input_names))])
    xd = mdl.f(x, uu, pv)
    idx = [mdl.state_names.index(n) for n in ("u", "w", "q")]
    g = ca.Function("trim_residual", [z], [xd[idx]])
    rf = ca.rootfinder("trim", "newton", g, {"error_on_fail": False, "max_iter": 100,
                                              "abstol": 1e-13})
    vs = stall_speed(pd)
    below = f" (estimated stall speed {vs:.1f} m/s)"
    sol = None
    for guess in ([0.05, -0.05, 0.5], [0.2, -0.2, 0.8], [0.0, 0.0, 0.3]):
        try:
            cand = np.array(rf(ca.DM(guess))).ravel()
        except RuntimeError:
            continue
        if not np.all(np.isfinite(cand)):
            continue
        if np.abs(np.array(g(cand))).max() < 1e-10:
            sol = cand
            break
    if sol is None:
        raise DesignError(f"no wings-level trim at Va = {Va:g} m/s: the Newton iteration did not "
                          f"converge{below}")
    alpha, delta_e, delta_t = (float(s) for s in sol)
    if abs(alpha) >= a_max:
        raise DesignError(f"no wings-level trim at Va = {Va:g} m/s: level flight would need "
                          f"alpha = {alpha:.3f} rad, beyond the stall angle {a_max:.3f} rad{below}")
    if abs(delta_e) > delta_e_max:
        raise DesignError(f"no wings-level trim at Va = {Va:g} m/s: it needs |delta_e| = "
                          f"{abs(delta_e):.3f} rad > {delta_e_max:.3f} rad{below}")
    if not 0.0 <= delta_t <= 1.0:
        raise DesignError(f"no wings-level trim at Va = {Va:g} m/s: it needs throttle "
                          f"delta_t = {delta_t:.3f} outside [0, 1]")
    xs = np.array([0, 0, h, Va * math.cos(alpha), 0, Va * math.sin(alpha), 0, alpha, 0, 0, 0, 0])
    us = np.zeros(len(mdl.input_names))
    us[i_e], us[i_t] = delta_e, delta_t
    target = np.zeros(12)
    target[0] = Va
    res = float(np.abs(mdl.xdot(xs, us, pv) - target).max())
    if res >= 1e-10:
        raise DesignError(f"trim at Va = {Va:g} m/s: residual {res:.3g} is not below 1e-10")
    return Trim(Va, alpha, alpha, delta_e, delta_t, xs, us, res)
