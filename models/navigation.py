"""Navigation models of exam Problem 3, written once as CasADi expressions.

- :func:`vehicle`: the vehicle model (27)-(28), ṗⁿ = R(Θ) vᵇ, M v̇ᵇ + D vᵇ = τᵇ, with the position
  and specific-force measurements (30)-(31), optionally with an accelerometer bias b, ḃ = v₂ (3d).
  The attitude Θ = [φ, θ, ψ] and the angular rate ω = [p, q, r] are measured perfectly (29), so they
  enter as (time-varying) *parameters*: R(t) = R(Θ(t)), S(t) = S(ω(t)).
- :func:`specific_force`: z₂ = Rᵀ(Θ)(v̇ⁿ − gⁿ) (31) with v̇ⁿ = d/dt (R(Θ) vᵇ) taken along Θ̇ = T(Θ) ω
  by a forward-mode derivative (``jtimes``); eq. (32) is therefore *derived*, not typed.
- :func:`ins`: the INS kinematics (41)-(43), ṗⁿ = vⁿ, v̇ⁿ = uₐⁿ, with uₐⁿ obtained by solving (31)
  for v̇ⁿ (which gives (44), uₐⁿ = R z₂ + gⁿ − R w₂).
- :func:`remus100_MD`: example M and D for the REMUS 100 AUV (surge, sway, heave).
- :func:`manoeuvre`: a smooth time-varying attitude and control-force history for simulations.

Noise enters the models as extra inputs with reserved names (``v1_*``, ``v2_*`` process noise,
``w1_*``, ``w2_*`` measurement noise), so that E = ∂f/∂v and the noise coupling of the outputs are
Jacobians of the same expressions (:func:`gnc_sym.estimation.ltv_matrices`).

Units: m, m/s, m/s², rad, rad/s, N, kg, kg/s. Frames: NED (n) and BODY (b), zyx Euler angles.

References
----------
- Exam Problem 3, eqs. (27)-(46); ERRATA items 18-22.
- [F21] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., Wiley
  2021: Ch. 2 (R(Θ), T(Θ), Ṙ = R S(ω)), Ch. 6 (M, D), Ch. 14 (INS, Kalman filter).
- [P01] T. Prestero, *Verification of a Six-Degree of Freedom Simulation Model for the REMUS
  Autonomous Underwater Vehicle*, MSc thesis, MIT/WHOI 2001, Tables 4.x (mass, added mass, drag).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from gnc_sym.backstepping import lie_derivative
from gnc_sym.errors import ParameterError
from gnc_sym.kinematics import Rzyx, Tzyx
from gnc_sym.model import Model, check_value

__all__ = ["POSITION", "VELOCITY_B", "VELOCITY_N", "BIAS", "TAU", "GRAVITY", "ATTITUDE", "RATES",
           "PROCESS_NOISE", "BIAS_NOISE", "GNSS_NOISE", "ACC_NOISE", "Z1", "Z2", "SPECIFIC_FORCE",
           "G", "remus100_MD", "check_M_D", "specific_force", "vehicle", "ins", "manoeuvre"]

POSITION = ["x", "y", "z"]                 # pⁿ (m), NED
VELOCITY_B = ["u", "v", "w"]               # vᵇ (m/s), BODY
VELOCITY_N = ["v_N", "v_E", "v_D"]         # vⁿ (m/s), NED
BIAS = ["b_x", "b_y", "b_z"]               # accelerometer bias b (m/s²), BODY
TAU = ["tau_X", "tau_Y", "tau_Z"]          # τᵇ (N)
GRAVITY = ["g_N", "g_E", "g_D"]            # gⁿ (m/s²), an input as in the exam's u = [τ; gⁿ]
ATTITUDE = ["phi", "theta", "psi"]         # Θ (rad), measured
RATES = ["p", "q", "r"]                    # ω_b/nᵇ (rad/s), measured
PROCESS_NOISE = ["v1_u", "v1_v", "v1_w"]   # v₁ (m/s²) on v̇ᵇ
BIAS_NOISE = ["v2_x", "v2_y", "v2_z"]      # v₂ (m/s³), ḃ = v₂
GNSS_NOISE = ["w1_x", "w1_y", "w1_z"]      # w₁ (m)
ACC_NOISE = ["w2_x", "w2_y", "w2_z"]       # w₂ (m/s²)
Z1 = ["z1_x", "z1_y", "z1_z"]              # position measurement (m)
Z2 = ["z2_x", "z2_y", "z2_z"]              # specific-force measurement (m/s²)
SPECIFIC_FORCE = ["f_x", "f_y", "f_z"]     # measured specific force fed to the INS (m/s²)

#: Gravity in NED used by the exam, gⁿ = [0, 0, 9.81] m/s².
G = 9.81


def remus100_MD(u0=1.5):
    """Mass and damping matrices of the REMUS 100 AUV in surge, sway and heave.

    :math:`M = \\operatorname{diag}(m - X_{\\dot u}, m - Y_{\\dot v}, m - Z_{\\dot w})`,
    :math:`D = \\operatorname{diag}(-X_{u|u|} u_0, -Y_{uv} u_0, -Z_{uw} u_0)`: rigid-body
    mass plus added mass, and the damping of a linear model :math:`D v^b` that reproduces the
    quadratic axial drag :math:`X_{u|u|} u|u|` and the body-and-fin lift :math:`Y_{uv} u v`,
    :math:`Z_{uw} u w` at the cruise speed :math:`u_0` (the equivalent, secant linear damping).
    Figures from [P01]: m = W/g = 299 N / 9.81 m/s² = 30.48 kg, :math:`X_{\\dot u} = -0.930` kg,
    :math:`Y_{\\dot v} = Z_{\\dot w} = -35.5` kg, :math:`X_{u|u|} = -1.62` kg/m,
    :math:`Y_{uv} = Z_{uw} = -28.6` kg/m. Rotational coupling (m z_g terms, Coriolis) is outside the exam's model (28).

    Parameters
    ----------
    u0 : float
        Cruise surge speed (m/s), > 0. REMUS 100 cruises at about 1.5 m/s.

    Returns
    -------
    M, D : numpy.ndarray, shape (3, 3)
        M in kg (symmetric positive definite), D in kg/s.
    """
    u0 = check_value("u0", u0, "positive")
    m = 299.0 / 9.81
    X_udot, Y_vdot, Z_wdot = -0.930, -35.5, -35.5
    X_uu, Y_uv, Z_uw = -1.62, -28.6, -28.6
    M = np.diag([m - X_udot, m - Y_vdot, m - Z_wdot])
    D = np.diag([-X_uu * u0, -Y_uv * u0, -Z_uw * u0])
    return M, D


def check_M_D(M, D):
    """Validate M and D of (28): real 3x3 matrices, M nonsingular.

    Returns them as float arrays; raises :class:`ParameterError` naming ``M`` or ``D`` otherwise.
    """
    out = []
    for name, A in (("M", M), ("D", D)):
        try:
            A = np.asarray(A, dtype=float)
        except (TypeError, ValueError):
            raise ParameterError(name, "must be a 3x3 matrix of numbers", A) from None
        if A.shape != (3, 3):
            raise ParameterError(name, "must be a 3x3 matrix", f"shape {A.shape}")
        if not np.all(np.isfinite(A)):
            raise ParameterError(name, "must have finite entries")
        out.append(A)
    M, D = out
    s = np.linalg.svd(M, compute_uv=False)
    if s[-1] <= 1e-12 * max(s[0], 1e-300):
        raise ParameterError("M", "must be nonsingular (the mass matrix is invertible)",
                             f"singular values {s.tolist()}")
    return M, D


def specific_force(Theta, omega, v_b, v_b_dot, g_n):
    """Specific force in BODY, eq. (31) without noise: f = Rᵀ(Θ)(v̇ⁿ − gⁿ).

    v̇ⁿ = d/dt (R(Θ) vᵇ) is the derivative along Θ̇ = T(Θ) ω ([F21] eq. 2.29) and the given v̇ᵇ,
    computed exactly in forward mode (:func:`gnc_sym.backstepping.lie_derivative`, ``jtimes``).
    Simplified by hand this is eq. (32), v̇ᵇ + S(ω) vᵇ − Rᵀ gⁿ (ERRATA 18 for the printed (34)).

    Parameters
    ----------
    Theta, omega, v_b, v_b_dot, g_n : casadi.SX (3x1)
        Attitude (rad), angular rate (rad/s), body velocity (m/s), its derivative (m/s²), gravity
        in NED (m/s²).

    Returns
    -------
    casadi.SX (3x1), m/s².
    """
    R = Rzyx(Theta[0], Theta[1], Theta[2])
    T = Tzyx(Theta[0], Theta[1])
    v_n = ca.mtimes(R, v_b)
    v_n_dot = lie_derivative(v_n, ca.vertcat(Theta, v_b), ca.vertcat(ca.mtimes(T, omega), v_b_dot))
    return ca.mtimes(R.T, v_n_dot - g_n)


def _vec(m, names, kind, unit, doc=""):
    make = {"state": m.state, "input": m.input}[kind]
    return ca.vertcat(*[make(n, unit=unit, doc=doc) for n in names])


def _attitude_params(m, Theta0=(0.0, 0.0, 0.0), omega0=(0.0, 0.0, 0.0), rates=True):
    Theta = ca.vertcat(*[m.param(n, float(d), unit="rad", doc="measured attitude (29)")
                         for n, d in zip(ATTITUDE, Theta0)])
    if not rates:
        return Theta, None
    omega = ca.vertcat(*[m.param(n, float(d), unit="rad/s", doc="measured angular rate (33)")
                         for n, d in zip(RATES, omega0)])
    return Theta, omega


def vehicle(M=None, D=None, bias=False, name=None):
    """The vehicle model (27)-(28) with the measurements (30)-(31) as a :class:`Model`.

    .. math::
        \\dot p^n = R(\\Theta) v^b, \\qquad \\dot v^b = M^{-1}(\\tau^b - D v^b) + v_1,
        \\qquad [\\dot b = v_2]

        z_1 = p^n + w_1, \\qquad z_2 = R^\\top(\\Theta)(\\dot v^n - g^n) [+ b] + w_2

    (exam eqs. (27)-(31); 3d for the bias). States x = [pⁿ; vᵇ (; b)], inputs u = [τᵇ; gⁿ] then the
    noise inputs v₁ (, v₂), w₁, w₂; parameters Θ and ω (measured, time-varying). z₂ is built by
    :func:`specific_force` from the model's own v̇ᵇ, so it contains v₁ (ERRATA 20: z₂ and the
    process noise are correlated).

    Parameters
    ----------
    M, D : array_like (3, 3), optional
        Mass (kg) and damping (kg/s) matrices; default :func:`remus100_MD`. M must be nonsingular.
    bias : bool
        Add the accelerometer bias states b (m/s²) with ḃ = v₂ (exam 3d).
    name : str, optional

    Returns
    -------
    Model
    """
    if M is None and D is None:
        M, D = remus100_MD()
    elif M is None or D is None:
        raise ParameterError("M" if M is None else "D", "give both M and D or neither")
    M, D = check_M_D(M, D)
    m = Model(name or ("vehicle_bias" if bias else "vehicle"),
              description="vehicle model (27)-(28), measurements (30)-(31)")
    p_n = _vec(m, POSITION, "state", "m")
    v_b = _vec(m, VELOCITY_B, "state", "m/s")
    b = _vec(m, BIAS, "state", "m/s^2") if bias else None
    tau = _vec(m, TAU, "input", "N")
    g_n = _vec(m, GRAVITY, "input", "m/s^2")
    v1 = _vec(m, PROCESS_NOISE, "input", "m/s^2", "process noise v1")
    v2 = _vec(m, BIAS_NOISE, "input", "m/s^3", "bias noise v2") if bias else None
    w1 = _vec(m, GNSS_NOISE, "input", "m", "position noise w1")
    w2 = _vec(m, ACC_NOISE, "input", "m/s^2", "accelerometer noise w2")
    Theta, omega = _attitude_params(m)
    R = Rzyx(Theta[0], Theta[1], Theta[2])
    v_b_dot = ca.solve(ca.DM(M), tau - ca.mtimes(ca.DM(D), v_b)) + v1
    dyn = dict(zip(POSITION, ca.vertsplit(ca.mtimes(R, v_b))))
    dyn.update(zip(VELOCITY_B, ca.vertsplit(v_b_dot)))
    if bias:
        dyn.update(zip(BIAS, ca.vertsplit(v2)))
    m.set_dynamics(dyn)
    z1 = p_n + w1
    z2 = specific_force(Theta, omega, v_b, v_b_dot, g_n) + w2 + (b if bias else 0)
    for n, e in zip(Z1, ca.vertsplit(z1)):
        m.output(n, e, "m")
    for n, e in zip(Z2, ca.vertsplit(z2)):
        m.output(n, e, "m/s^2")
    m.M, m.D = M, D
    return m


def ins(g=G):
    """INS kinematics (41)-(43): ṗⁿ = vⁿ, v̇ⁿ = uₐⁿ, z₁ = pⁿ + w₁ as a :class:`Model`.

    uₐⁿ is v̇ⁿ solved from the specific-force measurement (31), z₂ = Rᵀ(Θ)(v̇ⁿ − gⁿ) + w₂, which is
    linear in v̇ⁿ: v̇ⁿ = −J⁻¹ r₀ with J = ∂r/∂v̇ⁿ, r₀ = r|_{v̇ⁿ=0} of the residual r = Rᵀ(v̇ⁿ − gⁿ) + w₂
    − z₂. The result equals (44), uₐⁿ = R z₂ + gⁿ − R w₂ (exam 3e). The vehicle model (27)-(28) is
    not used: the INS is vehicle independent.

    Parameters
    ----------
    g : float
        Gravity (m/s²), gⁿ = [0, 0, g].

    Returns
    -------
    Model with states pⁿ, vⁿ; inputs f = z₂ (measured specific force), w₂, w₁; parameters Θ.
    """
    m = Model("ins", description="INS kinematics (41)-(43)")
    p_n = _vec(m, POSITION, "state", "m")
    v_n = _vec(m, VELOCITY_N, "state", "m/s")
    z2 = _vec(m, SPECIFIC_FORCE, "input", "m/s^2", "measured specific force z2")
    w2 = _vec(m, ACC_NOISE, "input", "m/s^2", "accelerometer noise w2")
    w1 = _vec(m, GNSS_NOISE, "input", "m", "position noise w1")
    Theta, _ = _attitude_params(m, rates=False)
    g_n = ca.DM([0.0, 0.0, check_value("g", g, "positive")])
    a = ca.SX.sym("vdot_n", 3)
    R = Rzyx(Theta[0], Theta[1], Theta[2])
    resid = ca.mtimes(R.T, a - g_n) + w2 - z2
    J = ca.jacobian(resid, a)
    r0 = ca.substitute(resid, a, ca.DM.zeros(3, 1))
    u_a = ca.simplify(-ca.solve(J, r0))
    dyn = dict(zip(POSITION, ca.vertsplit(v_n)))
    dyn.update(zip(VELOCITY_N, ca.vertsplit(u_a)))
    m.set_dynamics(dyn)
    for n, e in zip(Z1, ca.vertsplit(p_n + w1)):
        m.output(n, e, "m")
    return m


def manoeuvre(D=None, u0=1.5):
    """A smooth manoeuvre: attitude Θ(t), rates ω(t) and control force τ(t) as a CasADi Function.

    Θ(t) = [0.15 sin(2π t/40), 0.08 sin(2π t/65), 0.3 + 0.01 t + 0.4 sin(2π t/120)] rad and
    ω = T(Θ)⁻¹ Θ̇ ([F21] eq. 2.29, Θ̇ = T(Θ) ω, solved exactly; Θ̇ by forward AD), and
    τ(t) = D [u₀, 0.3 sin(2π t/50), 0.2 sin(2π t/70)] N, so that the vehicle cruises at about u₀.

    Parameters
    ----------
    D : array_like (3, 3), optional
        Damping matrix used for τ; default REMUS 100.
    u0 : float
        Cruise speed (m/s).

    Returns
    -------
    casadi.Function ``manoeuvre(t) -> (Theta, omega, tau)``.
    """
    D = remus100_MD(u0)[1] if D is None else np.asarray(D, float)
    t = ca.SX.sym("t")
    w = lambda T: 2 * np.pi / T  # noqa: E731
    Theta = ca.vertcat(0.15 * ca.sin(w(40) * t), 0.08 * ca.sin(w(65) * t),
                       0.3 + 0.01 * t + 0.4 * ca.sin(w(120) * t))
    Theta_dot = ca.jacobian(Theta, t)
    omega = ca.solve(Tzyx(Theta[0], Theta[1]), Theta_dot)
    v_ref = ca.vertcat(u0, 0.3 * ca.sin(w(50) * t), 0.2 * ca.sin(w(70) * t))
    tau = ca.mtimes(ca.DM(D), v_ref)
    return ca.Function("manoeuvre", [t], [Theta, omega, tau], ["t"], ["Theta", "omega", "tau"])
