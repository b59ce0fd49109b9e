r"""Mariner-class cargo vessel: the 3-DOF nonlinear surge-sway-yaw manoeuvring model.

The model of Chislett & Strøm-Tejsen (1965) in the prime (non-dimensional) system, as given in
[F21] and in Fossen's MSS ``mariner.m`` (``shared/reference/mariner.md``). States

=========  =================================================
``u``      surge-speed perturbation Δu about U0 (m/s)
``v``      sway speed (m/s)
``r``      yaw rate (rad/s)
``N, E``   position of the origin (m)
``psi``    heading ψ (rad, not wrapped)
``delta``  actual rudder angle δ (rad)
=========  =================================================

input ``delta_c`` (commanded rudder, rad). With :math:`U = \sqrt{(U_0 + u)^2 + v^2}` and the
primed quantities :math:`u' = u/U,\ v' = v/U,\ r' = r L/U,\ \delta_h = -\delta`:

.. math::
    \begin{aligned}
    \dot u &= X' \frac{U^2/L}{m_{11}},\qquad
    \dot v = -\frac{(-m_{33} Y' + m_{23} N')\, U^2/L}{\det},\qquad
    \dot r = \frac{(-m_{32} Y' + m_{22} N')\, U^2/L^2}{\det} \\
    \dot N &= \big(\cos\psi\,(U_0/U + u') - \sin\psi\, v'\big) U + V_c \cos\beta_c \\
    \dot E &= \big(\sin\psi\,(U_0/U + u') + \cos\psi\, v'\big) U + V_c \sin\beta_c \\
    \dot\psi &= r' U/L = r \\
    \dot\delta &= \operatorname{sat}\big((\operatorname{sat}(\delta_c, \delta_{max}) - \delta)
        / T_\delta,\ \dot\delta_{max}\big)
    \end{aligned}

:math:`\det = m_{22} m_{33} - m_{23} m_{32}`, :math:`m_{11} = m - X_{\dot u}`,
:math:`m_{22} = m - Y_{\dot v}`, :math:`m_{23} = m x_G - Y_{\dot r}`,
:math:`m_{32} = m x_G - N_{\dot v}`, :math:`m_{33} = I_z - N_{\dot r}`, and X', Y', N' the
polynomial force and moment expansions of
:func:`mariner` (all derivatives named as in MSS, e.g. ``Yvvr`` for Y'_vvr).

**Sign convention.** The hydrodynamic coefficients are those of the source, in which a positive
rudder angle gives a negative yaw moment (N_δ < 0). Here the rudder state ``delta`` and the command
``delta_c`` are measured so that a **positive rudder turns the ship to starboard (ψ increasing)**,
as Problem 1's Nomoto model with K > 0: the coefficients see δ_h = −δ (MSS does the same with
``delta_c = -ui``).

The current (V_c, β_c) is constant and irrotational: the kinetics are then those of the velocity
relative to the water, (u, v, r), and the current adds to the kinematics only ([F21] §10.3).

References
----------
[CS65] M. S. Chislett and J. Strøm-Tejsen, *Planar Motion Mechanism Tests and Full-Scale Steering
and Maneuvering Predictions for a Mariner Class Vessel*, Tech. Rep. Hy-5, Hydro- and
Aerodynamics Laboratory, Lyngby, Denmark, 1965.
[F21] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., Wiley
2021 (Ch. 7 manoeuvring models and Nomoto; Ch. 10 currents); MSS ``VESSELS/mariner.m``.
"""
from __future__ import annotations

import math

import casadi as ca

from gnc_sym.control import saturate
from gnc_sym.model import Model

__all__ = ["MARINER", "MAIN_DATA", "STATE_NAMES", "COEFFICIENTS", "SOURCE", "mariner",
           "hydrodynamics"]

SOURCE = ("M. S. Chislett and J. Strøm-Tejsen (1965), Tech. Rep. Hy-5, Lyngby; as in T. I. Fossen, "
          "Handbook of Marine Craft Hydrodynamics and Motion Control, 2nd ed., Wiley 2021, and "
          "MSS mariner.m")

STATE_NAMES = ["u", "v", "r", "N", "E", "psi", "delta"]

#: Main data: name -> (default, unit, domain, doc).
MAIN_DATA = {
    "L": (160.93, "m", "positive", "length between perpendiculars"),
    "U0": (7.7175, "m/s", "positive", "nominal (service) speed, 15 knots"),
    "delta_max": (math.radians(40.0), "rad", "positive", "rudder limit |delta| <= delta_max"),
    "delta_dot_max": (math.radians(5.0), "rad/s", "positive", "rudder rate limit"),
    "T_delta": (1.0, "s", "positive", "rudder servo time constant"),
    "V_c": (0.0, "m/s", "nonnegative", "current speed (constant, irrotational)"),
    "beta_c": (0.0, "rad", "real", "current direction (towards, from North)"),
}

_E5 = 1e-5
#: Prime (non-dimensional) mass, inertia and hydrodynamic derivatives: name -> (value, doc).
#: All are in units of 1e-5 in the source (x_G is not scaled); the values here are the numbers.
COEFFICIENTS = {
    "m": (798 * _E5, "mass m'"), "Iz": (39.2 * _E5, "yaw inertia I_z'"),
    "xG": (-0.023, "longitudinal CG x_G' = x_G/L"),
    "Xudot": (-42 * _E5, "X'_udot"), "Yvdot": (-748 * _E5, "Y'_vdot"),
    "Nvdot": (4.646 * _E5, "N'_vdot"), "Yrdot": (-9.354 * _E5, "Y'_rdot"),
    "Nrdot": (-43.8 * _E5, "N'_rdot"),
    "Xu": (-184 * _E5, "X'_u"), "Xuu": (-110 * _E5, "X'_uu"), "Xuuu": (-215 * _E5, "X'_uuu"),
    "Xvv": (-899 * _E5, "X'_vv"), "Xrr": (18 * _E5, "X'_rr"), "Xdd": (-95 * _E5, "X'_dd"),
    "Xudd": (-190 * _E5, "X'_udd"), "Xrv": (798 * _E5, "X'_rv"), "Xvd": (93 * _E5, "X'_vd"),
    "Xuvd": (93 * _E5, "X'_uvd"),
    "Yv": (-1160 * _E5, "Y'_v"), "Yr": (-499 * _E5, "Y'_r"), "Yvvv": (-8078 * _E5, "Y'_vvv"),
    "Yvvr": (15356 * _E5, "Y'_vvr"), "Yvu": (-1160 * _E5, "Y'_vu"), "Yru": (-499 * _E5, "Y'_ru"),
    "Yd": (278 * _E5, "Y'_d"), "Yddd": (-90 * _E5, "Y'_ddd"), "Yud": (556 * _E5, "Y'_ud"),
    "Yuud": (278 * _E5, "Y'_uud"), "Yvdd": (-4 * _E5, "Y'_vdd"), "Yvvd": (1190 * _E5, "Y'_vvd"),
    "Y0": (-4 * _E5, "Y'_0"), "Y0u": (-8 * _E5, "Y'_0u"), "Y0uu": (-4 * _E5, "Y'_0uu"),
    "Nv": (-264 * _E5, "N'_v"), "Nr": (-166 * _E5, "N'_r"), "Nvvv": (1636 * _E5, "N'_vvv"),
    "Nvvr": (-5483 * _E5, "N'_vvr"), "Nvu": (-264 * _E5, "N'_vu"), "Nru": (-166 * _E5, "N'_ru"),
    "Nd": (-139 * _E5, "N'_d"), "Nddd": (45 * _E5, "N'_ddd"), "Nud": (-278 * _E5, "N'_ud"),
    "Nuud": (-139 * _E5, "N'_uud"), "Nvdd": (13 * _E5, "N'_vdd"), "Nvvd": (-489 * _E5, "N'_vvd"),
    "N0": (3 * _E5, "N'_0"), "N0u": (6 * _E5, "N'_0u"), "N0uu": (3 * _E5, "N'_0uu"),
}

#: Every default by name (main data and prime coefficients).
MARINER = {**{k: v[0] for k, v in MAIN_DATA.items()}, **{k: v[0] for k, v in COEFFICIENTS.items()}}

_POSITIVE = {"m", "Iz"}


def hydrodynamics(c, u, v, r, d):
    """Prime surge force X', sway force Y' and yaw moment N' ([CS65]; [F21] Ch. 7; MSS mariner.m).

    .. math::
        \\begin{aligned}
        X' &= X_u u + X_{uu} u^2 + X_{uuu} u^3 + X_{vv} v^2 + X_{rr} r^2 + X_{rv} r v
            + X_{dd} \\delta^2 + X_{udd} u \\delta^2 + X_{vd} v \\delta + X_{uvd} u v \\delta \\\\
        Y' &= Y_v v + Y_r r + Y_{vvv} v^3 + Y_{vvr} v^2 r + Y_{vu} v u + Y_{ru} r u + Y_d \\delta
            + Y_{ddd} \\delta^3 + Y_{ud} u \\delta + Y_{uud} u^2 \\delta + Y_{vdd} v \\delta^2
            + Y_{vvd} v^2 \\delta + (Y_0 + Y_{0u} u + Y_{0uu} u^2)
        \\end{aligned}

    and :math:`N'` the same terms with N in place of Y.

    Parameters
    ----------
    c : mapping
        Coefficient name -> value or CasADi symbol (the names of :data:`COEFFICIENTS`).
    u, v, r, d : primed surge, sway, yaw rate and rudder angle in the source's sign (δ_h).

    Returns
    -------
    X, Y, N (non-dimensional)
    """
    X = (c["Xu"] * u + c["Xuu"] * u**2 + c["Xuuu"] * u**3 + c["Xvv"] * v**2 + c["Xrr"] * r**2
         + c["Xrv"] * r * v + c["Xdd"] * d**2 + c["Xudd"] * u * d**2 + c["Xvd"] * v * d
         + c["Xuvd"] * u * v * d)

    def lateral(P):
        return (c[P + "v"] * v + c[P + "r"] * r + c[P + "vvv"] * v**3 + c[P + "vvr"] * v**2 * r
                + c[P + "vu"] * v * u + c[P + "ru"] * r * u + c[P + "d"] * d + c[P + "ddd"] * d**3
                + c[P + "ud"] * u * d + c[P + "uud"] * u**2 * d + c[P + "vdd"] * v * d**2
                + c[P + "vvd"] * v**2 * d + (c[P + "0"] + c[P + "0u"] * u + c[P + "0uu"] * u**2))

    return X, lateral("Y"), lateral("N")


def mariner():
    """The Mariner-class vessel as a :class:`gnc_sym.model.Model` (equations in the module doc).

    Returns
    -------
    Model
        states ``u, v, r, N, E, psi, delta`` (m/s, m/s, rad/s, m, m, rad, rad); input ``delta_c``
        (rad, positive to starboard); parameters the main data ``L, U0, delta_max,
        delta_dot_max, T_delta, V_c, beta_c`` and every prime coefficient of
        :data:`COEFFICIENTS` (defaults of [CS65]).

    Examples
    --------
    >>> m = mariner()
    >>> xdot = m.xdot([0, 0, 0, 0, 0, 0, 0], [0.0])
    >>> round(float(xdot[3]), 4)   # N-dot = U0 at rest on course 0
    7.7175
    """
    m = Model("mariner", description="Mariner-class vessel, 3-DOF nonlinear manoeuvring model "
                                     "(Chislett & Strom-Tejsen 1965); positive rudder -> starboard")
    du = m.state("u", unit="m/s", doc="surge-speed perturbation about U0")
    v = m.state("v", unit="m/s", doc="sway speed")
    r = m.state("r", unit="rad/s", doc="yaw rate")
    m.state("N", unit="m", doc="north position")
    m.state("E", unit="m", doc="east position")
    psi = m.state("psi", unit="rad", doc="heading (positive to starboard, not wrapped)")
    delta = m.state("delta", unit="rad", doc="rudder angle (positive turns to starboard)")
    delta_c = m.input("delta_c", unit="rad", doc="commanded rudder angle (positive: starboard)")
    P = {}
    for name, (default, unit, domain, doc) in MAIN_DATA.items():
        P[name] = m.param(name, default, unit=unit, domain=domain, doc=doc)
    for name, (default, doc) in COEFFICIENTS.items():
        P[name] = m.param(name, default, unit="-", domain="positive" if name in _POSITIVE
                          else "real", doc=doc + " (prime system)")
    L, U0 = P["L"], P["U0"]
    U = ca.sqrt((U0 + du) ** 2 + v**2)
    up, vp, rp = du / U, v / U, r * L / U
    X, Y, Nm = hydrodynamics(P, up, vp, rp, -delta)  # the source's rudder sign: δ_h = −δ
    m11 = P["m"] - P["Xudot"]
    m22 = P["m"] - P["Yvdot"]
    m23 = P["m"] * P["xG"] - P["Yrdot"]
    m32 = P["m"] * P["xG"] - P["Nvdot"]
    m33 = P["Iz"] - P["Nrdot"]
    det = m22 * m33 - m23 * m32
    dc = saturate(delta_c, P["delta_max"])
    m.set_dynamics(
        u=X * (U**2 / L) / m11,
        v=-(-m33 * Y + m23 * Nm) * (U**2 / L) / det,
        r=(-m32 * Y + m22 * Nm) * (U**2 / L**2) / det,
        N=(ca.cos(psi) * (U0 / U + up) - ca.sin(psi) * vp) * U + P["V_c"] * ca.cos(P["beta_c"]),
        E=(ca.sin(psi) * (U0 / U + up) + ca.cos(psi) * vp) * U + P["V_c"] * ca.sin(P["beta_c"]),
        psi=rp * U / L,
        delta=saturate((dc - delta) / P["T_delta"], P["delta_dot_max"]),
    )
    m.output("U", U, unit="m/s")
    return m
