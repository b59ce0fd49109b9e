"""Hydrostatics and hydrodynamics for the Problem 4 concept checks, in SI units.

- natural periods T = 2π √((I + A)/C) in roll and pitch, C = ρ g ∇ GM ([F21] Ch. 4, §4.3);
  :func:`otter_load_condition` evaluates them for the Maritime Robotics Otter USV with the
  hydrostatics of Fossen's MSS ``otter.m`` (light ship and with payload);
- :func:`radiation_added_mass`: a causal, passive frequency-dependent added mass A(ω) from a
  second-order fluid-memory (retardation) model ([F21] Ch. 5; [PF08]);
- :func:`Hmtrx` and :func:`transform_mass_matrix`: a 6x6 mass matrix moved to another origin,
  M' = Hᵀ(r) M H(r) ([F21] Ch. 3; MSS ``Hmtrx.m``);
- :func:`slipstream_speed`, :func:`rudder_lift`: rudder lift in a propeller slipstream by
  actuator-disc momentum theory ([Ca19], [MT22]);
- :func:`spheroid_added_mass` (Lamb's k-factors) and :func:`munk_surge_sway_yaw`: a 3-DOF
  surge-sway-yaw model with the rigid-body and added-mass Coriolis terms, whose yaw equation
  carries the Munk moment (X_u̇ − Y_v̇) u v ([F21] Ch. 3 and Ch. 6, linear manoeuvring model).

References
----------
[F21] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., Wiley 2021.
[MSS] T. I. Fossen and T. Perez, Marine Systems Simulator, ``VESSELS/models/otter.m`` and
      ``GNC/Hmtrx.m`` (github.com/cybergalactic/MSS); PythonVehicleSimulator ``otter.py``.
[PF08] T. Perez and T. I. Fossen, "Time- vs. frequency-domain identification of parametric
      radiation force models for marine structures at zero speed", *Modeling, Identification and
      Control* 29(1), 2008.
[Ca19] J. Carlton, *Marine Propellers and Propulsion*, 4th ed., 2019 (actuator-disc momentum theory).
[MT22] A. F. Molland and S. R. Turnock, *Marine Rudders, Hydrofoils and Control Surfaces*, 2nd ed.,
      2022 (rudder-propeller interaction); H. Whicker and L. F. Fehlner, DTMB Report 933, 1958
      (lift slope of low-aspect-ratio foils).
[La32] H. Lamb, *Hydrodynamics*, 6th ed., 1932; F. H. Imlay, DTMB Report 1528, 1961;
      [F21] §8.4.2 and MSS ``LIBRARY/modeling/imlay61.m``.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from gnc_sym.errors import ParameterError
from gnc_sym.kinematics import Hmtrx  # noqa: F401  (re-exported: H(r) lives in the engine)
from gnc_sym.model import Model

__all__ = ["RHO", "G", "OTTER", "natural_period", "otter_load_condition", "roll_pitch_model",
           "radiation_added_mass", "natural_period_fixed_point", "Hmtrx",
           "transform_mass_matrix", "kinetic_energy", "slipstream_speed", "lift_slope",
           "rudder_lift", "spheroid_added_mass", "munk_surge_sway_yaw"]

RHO = 1025.0  #: density of sea water (kg/m^3), as in MSS otter.m
G = 9.81      #: acceleration of gravity (m/s^2), as in MSS otter.m

#: Main data of the Otter USV, from MSS ``otter.m`` (Fossen): length, beam, hull mass, hull CG
#: (from the CO, z down), radii of gyration R44 = 0.4 B, R55 = R66 = 0.25 L, pontoon data,
#: maximum payload and the payload location of PythonVehicleSimulator ``otter.py``.
OTTER = {
    "L": 2.0, "B": 1.08, "m": 55.0, "rg": (0.2, 0.0, -0.2),
    "R44": 0.4 * 1.08, "R55": 0.25 * 2.0, "R66": 0.25 * 2.0,
    "B_pont": 0.25, "y_pont": 0.395, "Cw_pont": 0.75, "Cb_pont": 0.4,
    "mp_max": 45.0, "rp": (0.05, 0.0, -0.35),
    "A44_frac": 0.2, "A55_frac": 0.8,  # K_pdot = -0.2 I_x, M_qdot = -0.8 I_y (MSS "best practice")
}


# ---------------------------------------------------------------------------------- 4a periods
def natural_period(inertia, added, restoring):
    """Undamped natural period T = 2π √((I + A)/C) (s) ([F21] Ch. 4, §4.3).

    Parameters
    ----------
    inertia : float
        Rigid-body moment of inertia I (kg m^2) about the rotation axis.
    added : float
        Added moment of inertia A (kg m^2).
    restoring : float
        Restoring coefficient C = ρ g ∇ GM (N m/rad), > 0.
    """
    if restoring <= 0:
        raise ParameterError("restoring", "must be > 0 (GM > 0: the vessel must be stable)",
                             restoring)
    return 2 * math.pi * math.sqrt((inertia + added) / restoring)


def otter_load_condition(mp=0.0, rp=None, rho=RHO, g=G):
    """Hydrostatics, inertias and natural roll/pitch periods of the Otter USV with payload ``mp``.

    With the hydrostatics of MSS ``otter.m`` ([F21] Ch. 4): ∇ = (m + m_p)/ρ, draught
    T = ∇/(2 C_b B_p L); waterplane area of one pontoon A_w = C_w L B_p;
    I_T = 2·(1/12) L B_p³ · 6C_w³/((1+C_w)(1+2C_w)) + 2 A_w y_p², I_L = 0.8·2·(1/12) B_p L³;
    KB = (1/3)(5T/2 − ∇/(2 L B_p)), BM = I/∇, GM = KB + BM − KG;
    C44 = ρ g ∇ GM_T, C55 = ρ g ∇ GM_L and T = 2π √((I + A)/C) (:func:`natural_period`).

    Two deliberate choices, stated here: the keel is fixed to the hull at the light-ship draught
    T0 below the CO (MSS uses the current draught, which moves the keel with the load), so
    KG = T0 − z_g; and I_x, I_y are taken about the combined CG (hull radii of gyration, payload as
    a point mass, parallel-axis theorem), with A44 = 0.2 I_x and A55 = 0.8 I_y as in MSS.

    Parameters
    ----------
    mp : float
        Payload (kg), 0 <= mp <= 45 (the Otter's maximum).
    rp : sequence of 3 floats, optional
        Payload location from the CO (m, z down); default (0.05, 0, −0.35).

    Returns
    -------
    dict
        ``mass, nabla, draft, KB, BM_T, BM_L, KG, GM_T, GM_L, I_x, I_y, A44, A55, C44, C55,
        T_roll, T_pitch`` (SI units) and the inputs ``mp, rp``.
    """
    o = OTTER
    if not (0.0 <= mp <= o["mp_max"]):
        raise ParameterError("mp", f"must be between 0 and {o['mp_max']} kg "
                                           "(the Otter's payload range)", mp)
    rp = np.asarray(o["rp"] if rp is None else rp, float)
    m, L, Bp, yp, Cw, Cb = o["m"], o["L"], o["B_pont"], o["y_pont"], o["Cw_pont"], o["Cb_pont"]
    rg_h = np.asarray(o["rg"], float)
    mass = m + mp
    nabla = mass / rho
    draft = nabla / (2 * Cb * Bp * L)
    draft0 = (m / rho) / (2 * Cb * Bp * L)
    Aw = Cw * L * Bp
    I_T = 2 * (1 / 12) * L * Bp**3 * (6 * Cw**3 / ((1 + Cw) * (1 + 2 * Cw))) + 2 * Aw * yp**2
    I_L = 0.8 * 2 * (1 / 12) * Bp * L**3
    KB = (1 / 3) * (5 * draft / 2 - 0.5 * nabla / (L * Bp))
    BM_T, BM_L = I_T / nabla, I_L / nabla
    rg = (m * rg_h + mp * rp) / mass
    KG = draft0 - rg[2]
    GM_T, GM_L = KB + BM_T - KG, KB + BM_L - KG
    dh, dp = rg_h - rg, rp - rg
    I_x = m * o["R44"]**2 + m * (dh[1]**2 + dh[2]**2) + mp * (dp[1]**2 + dp[2]**2)
    I_y = m * o["R55"]**2 + m * (dh[0]**2 + dh[2]**2) + mp * (dp[0]**2 + dp[2]**2)
    A44, A55 = o["A44_frac"] * I_x, o["A55_frac"] * I_y
    C44, C55 = rho * g * nabla * GM_T, rho * g * nabla * GM_L
    return {
        "mp": float(mp), "rp": rp.tolist(), "mass": mass, "nabla": nabla, "draft": draft,
        "KB": KB, "BM_T": BM_T, "BM_L": BM_L, "KG": KG, "GM_T": GM_T, "GM_L": GM_L,
        "I_x": I_x, "I_y": I_y, "A44": A44, "A55": A55, "C44": C44, "C55": C55,
        "T_roll": natural_period(I_x, A44, C44), "T_pitch": natural_period(I_y, A55, C55),
    }


def roll_pitch_model():
    """Uncoupled free roll and pitch ([F21] Ch. 4, restoring moments of a surface vessel).

    (I_x + A_44) ṗ = −ρ g ∇ GM_T sin φ,   (I_y + A_55) q̇ = −ρ g ∇ GM_L sin θ,   φ̇ = p, θ̇ = q.

    Linearised at rest (:meth:`gnc_sym.model.Model.linearise`) its eigenvalues are ±iω with
    ω = 2π/T of :func:`natural_period`.

    Returns
    -------
    Model
        states ``phi, p, theta, q`` (rad, rad/s); parameters ``I44 = I_x + A_44``,
        ``I55 = I_y + A_55`` (kg m^2), ``C44``, ``C55`` (N m/rad).
    """
    m = Model("roll_pitch", description="free roll and pitch with metacentric restoring")
    phi, p = m.state("phi", unit="rad"), m.state("p", unit="rad/s")
    theta, q = m.state("theta", unit="rad"), m.state("q", unit="rad/s")
    I44 = m.param("I44", 12.3, unit="kg m^2", domain="positive", doc="I_x + A_44")
    I55 = m.param("I55", 24.7, unit="kg m^2", domain="positive", doc="I_y + A_55")
    C44 = m.param("C44", 1.08e3, unit="N m/rad", domain="positive", doc="rho g nabla GM_T")
    C55 = m.param("C55", 2.55e3, unit="N m/rad", domain="positive", doc="rho g nabla GM_L")
    m.set_dynamics(phi=p, p=-C44 * ca.sin(phi) / I44, theta=q, q=-C55 * ca.sin(theta) / I55)
    return m


def radiation_added_mass(omega, A_inf, A_0, omega_r, zeta_r):
    """Frequency-dependent added mass and potential damping of a 2nd-order retardation model.

    The fluid-memory kernel K(s) = b s/(s² + 2ζ_r ω_r s + ω_r²), b = (A_0 − A_∞) ω_r², satisfies
    K(jω) = B(ω) + jω (A(ω) − A_∞) ([F21] Ch. 5, Cummins equation; [PF08]), so

    A(ω) = A_∞ + b (ω_r² − ω²)/D,   B(ω) = 2 ζ_r ω_r b ω²/D,   D = (ω_r² − ω²)² + (2 ζ_r ω_r ω)²,

    with A(0) = A_0, A(ω → ∞) = A_∞ and B(ω) >= 0 (passive), B(0) = 0.

    Parameters
    ----------
    omega : float or array
        Frequency (rad/s).
    A_inf, A_0 : float
        Infinite- and zero-frequency added inertia (kg m^2).
    omega_r, zeta_r : float
        Corner frequency (rad/s) and relative damping of the kernel.

    Returns
    -------
    (A, B) : added inertia (kg m^2) and potential damping (N m s/rad) at ``omega``.
    """
    w = np.asarray(omega, float)
    b = (A_0 - A_inf) * omega_r**2
    D = (omega_r**2 - w**2) ** 2 + (2 * zeta_r * omega_r * w) ** 2
    A = A_inf + b * (omega_r**2 - w**2) / D
    B = 2 * zeta_r * omega_r * b * w**2 / D
    return (float(A), float(B)) if A.ndim == 0 else (A, B)


def natural_period_fixed_point(inertia, restoring, added_of_omega):
    """Natural period with a frequency-dependent added mass: the root of ω² (I + A(ω)) = C.

    The resonance condition of [F21] Ch. 4/5 with A taken at the frequency of the oscillation
    itself; T = 2π/ω. Solved with Brent's method on (0, 10 √(C/I)).

    Parameters
    ----------
    inertia : float
        I (kg m^2).
    restoring : float
        C = ρ g ∇ GM (N m/rad).
    added_of_omega : callable
        ω -> A(ω) (kg m^2), e.g. from :func:`radiation_added_mass`.

    Returns
    -------
    (T, omega) : natural period (s) and frequency (rad/s).
    """
    from scipy.optimize import brentq   # imported where used: importing the models needs none

    w_hi = 10 * math.sqrt(restoring / inertia)
    w = brentq(lambda w: w**2 * (inertia + added_of_omega(w)) - restoring, 1e-9, w_hi,
               xtol=1e-14, rtol=1e-14)
    return 2 * math.pi / w, w


# ----------------------------------------------------------------------------- 4d added mass
def transform_mass_matrix(M_P, r):
    """A 6x6 (added-)mass matrix given at the point P, expressed at another origin O.

    M_O = Hᵀ(r) M_P H(r), with r = r_OP the vector from the new origin O to P
    ([F21] Ch. 3, system transformation; MSS ``Hmtrx.m``: M_CO = Hᵀ(r_g) M_CG H(r_g)).
    It follows from the kinetic energy ½ ν_Pᵀ M_P ν_P = ½ ν_Oᵀ M_O ν_O with ν_P = H(r) ν_O.

    Parameters
    ----------
    M_P : (6, 6) array
        Mass or added-mass matrix at P (kg, kg m, kg m^2 blocks).
    r : sequence of 3 floats
        r_OP (m), in body axes.
    """
    H = Hmtrx(r)
    return H.T @ np.asarray(M_P, float) @ H


def kinetic_energy(M, nu):
    """Kinetic energy T = ½ νᵀ M ν (J) of the generalised velocity ν = [u, v, w, p, q, r]."""
    nu = np.asarray(nu, float)
    return 0.5 * float(nu @ np.asarray(M, float) @ nu)


# ------------------------------------------------------------------------------- 4b rudders
def slipstream_speed(V_a, thrust, D, rho=RHO):
    """Far-wake slipstream speed of a propeller, V_s = √(V_a² + 8 T/(ρ π D²)) (m/s).

    Actuator-disc momentum theory ([Ca19]): thrust T = ρ A_0 (V_a + u_i)·2u_i with A_0 = πD²/4
    gives the fully developed wake speed V_a + 2u_i = √(V_a² + 2T/(ρ A_0)). At V_a = 0 (zero ship
    speed, bollard pull) the rudder behind the propeller still sees √(8T/(ρπD²)) > 0.

    Parameters
    ----------
    V_a : float
        Advance speed of the water into the propeller (m/s).
    thrust : float
        Propeller thrust T (N), >= 0.
    D : float
        Propeller diameter (m).
    """
    return math.sqrt(V_a**2 + 8 * thrust / (rho * math.pi * D**2))


def lift_slope(aspect_ratio):
    """Lift-curve slope of a low-aspect-ratio foil, C_Lα = 1.8 π Λ/(1.8 + √(Λ² + 4)) (1/rad).

    Whicker & Fehlner (1958) for zero sweep ([MT22]); Λ is the effective aspect ratio.
    """
    Lam = float(aspect_ratio)
    return 1.8 * math.pi * Lam / (1.8 + math.sqrt(Lam**2 + 4))


def rudder_lift(V, delta, area, aspect_ratio, rho=RHO):
    """Rudder lift L = ½ ρ A_R C_L(δ) V², C_L = C_Lα δ (N), pre-stall ([MT22]).

    Parameters
    ----------
    V : float
        Inflow speed at the rudder (m/s), e.g. :func:`slipstream_speed`.
    delta : float
        Rudder angle (rad), below stall.
    area : float
        Rudder area A_R (m^2).
    aspect_ratio : float
        Effective aspect ratio Λ, for :func:`lift_slope`.
    """
    return 0.5 * rho * area * lift_slope(aspect_ratio) * delta * V**2


# ------------------------------------------------------------------------------ 4e Munk moment
def spheroid_added_mass(a, b, rho=RHO):
    """Mass, inertia and added mass of a prolate spheroid (semi-axes a > b) from Lamb's k-factors.

    e = √(1 − (b/a)²), α₀ = 2(1 − e²)/e³ (½ ln((1+e)/(1−e)) − e),
    β₀ = 1/e² − (1 − e²)/(2e³) ln((1+e)/(1−e)),
    k₁ = α₀/(2 − α₀), k₂ = β₀/(2 − β₀), k' = e⁴(β₀ − α₀)/((2 − e²)(2e² − (2 − e²)(β₀ − α₀)));
    m = (4/3) π ρ a b², I_z = m (a² + b²)/5, X_u̇ = −k₁ m, Y_v̇ = −k₂ m, N_ṙ = −k' I_z
    ([La32]; [F21] §8.4.2 and MSS ``imlay61.m``).

    Returns
    -------
    dict
        ``m`` (kg), ``Iz`` (kg m^2), ``k1, k2, k_prime``, ``Xudot`` (kg), ``Yvdot`` (kg),
        ``Nrdot`` (kg m^2).
    """
    if not a > b > 0:
        raise ParameterError("a", "a prolate spheroid needs semi-axes a > b > 0", (a, b))
    e = math.sqrt(1 - (b / a) ** 2)
    lg = math.log((1 + e) / (1 - e))
    alpha0 = 2 * (1 - e**2) / e**3 * (0.5 * lg - e)
    beta0 = 1 / e**2 - (1 - e**2) / (2 * e**3) * lg
    k1, k2 = alpha0 / (2 - alpha0), beta0 / (2 - beta0)
    kp = e**4 * (beta0 - alpha0) / ((2 - e**2) * (2 * e**2 - (2 - e**2) * (beta0 - alpha0)))
    m = 4 / 3 * math.pi * rho * a * b**2
    Iz = m * (a**2 + b**2) / 5
    return {"m": m, "Iz": Iz, "k1": k1, "k2": k2, "k_prime": kp,
            "Xudot": -k1 * m, "Yvdot": -k2 * m, "Nrdot": -kp * Iz}


def munk_surge_sway_yaw(munk=True, a=0.8, b=0.095, T_surge=5.0, T_sway=1.0, T_yaw=1.0, rho=RHO):
    """3-DOF surge-sway-yaw model of a bare prolate-spheroid hull with the Munk moment.

    M ν̇ + C_RB(ν) ν + C_A(ν) ν + D ν = τ, ν = [u, v, r], x_g = 0 ([F21] Ch. 3 and Ch. 6):

    (m − X_u̇) u̇ = (m − Y_v̇) v r + X_u u + τ_X
    (m − Y_v̇) v̇ = −(m − X_u̇) u r + Y_v v
    (I_z − N_ṙ) ṙ = −(X_u̇ − Y_v̇) u v + N_r r + τ_N          (the Munk moment: −(X_u̇ − Y_v̇) u v)

    The rigid-body parts of the yaw Coriolis terms cancel, leaving the Munk moment; since
    −Y_v̇ > −X_u̇ for a slender body it turns the hull broadside to the flow. Linear damping as in
    MSS ``otter.m``: X_u = −(m − X_u̇)/T_surge, Y_v = −(m − Y_v̇)/T_sway, N_r = −(I_z − N_ṙ)/T_yaw.
    Mass and added mass from :func:`spheroid_added_mass`; default a = 0.8 m, b = 0.095 m (a 1.6 m
    long, 0.19 m diameter torpedo hull without fins).

    Parameters
    ----------
    munk : bool
        Keep the Munk moment (True) or cancel it (False; MSS otter.m's ``CA(6,1:2) = 0`` option).

    Returns
    -------
    Model
        states ``u, v`` (m/s), ``r`` (rad/s); inputs ``tau_X`` (N), ``tau_N`` (N m); parameters
        ``m, Iz, Xudot, Yvdot, Nrdot, Xu, Yv, Nr`` (SI).
    """
    s = spheroid_added_mass(a, b, rho)
    mod = Model("munk_surge_sway_yaw" if munk else "surge_sway_yaw_no_munk",
                description="bare spheroid hull, M nu_dot + C(nu) nu + D nu = tau")
    u, v, r = mod.state("u", unit="m/s"), mod.state("v", unit="m/s"), mod.state("r", unit="rad/s")
    tX, tN = mod.input("tau_X", unit="N"), mod.input("tau_N", unit="N m")
    m = mod.param("m", s["m"], unit="kg", domain="positive")
    Iz = mod.param("Iz", s["Iz"], unit="kg m^2", domain="positive")
    Xud = mod.param("Xudot", s["Xudot"], unit="kg")
    Yvd = mod.param("Yvdot", s["Yvdot"], unit="kg")
    Nrd = mod.param("Nrdot", s["Nrdot"], unit="kg m^2")
    Xu = mod.param("Xu", -(s["m"] - s["Xudot"]) / T_surge, unit="kg/s")
    Yv = mod.param("Yv", -(s["m"] - s["Yvdot"]) / T_sway, unit="kg/s")
    Nr = mod.param("Nr", -(s["Iz"] - s["Nrdot"]) / T_yaw, unit="kg m^2/s")
    N_munk = -(Xud - Yvd) * u * v if munk else 0
    mod.set_dynamics(
        u=((m - Yvd) * v * r + Xu * u + tX) / (m - Xud),
        v=(-(m - Xud) * u * r + Yv * v) / (m - Yvd),
        r=(N_munk + Nr * r + tN) / (Iz - Nrd),
    )
    return mod
