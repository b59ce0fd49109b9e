"""Exam Problem 3: estimation and navigation, solved from the models.

Every matrix comes from the CasADi models of :mod:`gnc_sym.models.navigation` through the engine:

- 3a sensors for z₁ (position) and z₂ (specific force) (ERRATA 22: the printed order is swapped);
- 3b eq. (32) *derived*: z₂ = Rᵀ(v̇ⁿ − gⁿ) with v̇ⁿ = d/dt(R(Θ)vᵇ) along Θ̇ = T(Θ)ω by ``jtimes``, and
  checked against v̇ᵇ + S(ω)vᵇ − Rᵀgⁿ at random points (ERRATA 18 for the printed (34));
- 3c A(t), B, C(t), D(t), E as Jacobians of the vehicle model (ERRATA 19, 20);
- 3d the bias-augmented model and its observability from the LTV Gramian over a manoeuvre (ERRATA 21);
- 3e the INS observer (45)-(46): gains K₁, K₂, error poles, and an LMI certificate P that holds for
  every R(t) (the NED error dynamics do not contain R: checked structurally);
- 3f both estimators on one simulated trajectory (time-varying attitude, 1 Hz GNSS with an outage,
  100 Hz IMU with a constant accelerometer bias), all runs folded in generated C.

References
----------
[F21] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., Wiley 2021,
Ch. 2 (kinematics), Ch. 13-14 (Kalman filter, INS, observers).
[BS01] Bar-Shalom, Li, Kirubarajan, *Estimation with Applications to Tracking and Navigation*, Wiley
2001, §5.4 (NEES, chi-square consistency test with Monte Carlo runs).
[P01] T. Prestero, REMUS 100 simulation model, MIT/WHOI MSc thesis 2001 (M, D figures).
"""
from __future__ import annotations

import csv
import json
import math
import time

import casadi as ca
import numpy as np
import sympy as sp

from gnc_sym import codegen
from gnc_sym import estimation as est
from gnc_sym.errors import DesignError, ParameterError
from gnc_sym.io import (Result, atomic_write, check_output_file, check_ranges, prepare_out_dir,
                        resolve_params)
from gnc_sym.derivation import matrix_eq, record_kalman_error, record_model, rhs
from gnc_sym.kinematics import Rzyx, Smtrx
from gnc_sym.lyapunov import lyapunov_certificate
from gnc_sym.models import navigation as nav
from gnc_sym.simulate import compile_run, monte_carlo, rk4_step, simulate

__all__ = ["PARAMS", "SCENARIOS", "solve", "models", "identity_32", "ins_design",
           "run_estimators", "covariance_long_run", "InsKfScenario"]

#: ``--set`` parameters: name -> (default, domain, unit, doc).
TITLE = "Problem 3 — Estimation and navigation"

PARAMS = {
    "phi": (0.1, "real", "rad", "roll angle at which A(t), C(t), D(t) are evaluated"),
    "theta": (-0.05, "real", "rad", "pitch angle (not ±pi/2)"),
    "psi": (0.8, "real", "rad", "yaw angle"),
    "p": (0.02, "real", "rad/s", "roll rate"),
    "q": (-0.01, "real", "rad/s", "pitch rate"),
    "r": (0.05, "real", "rad/s", "yaw rate"),
    "var_gnss": (1.0, "positive", "m^2", "GNSS position-noise variance (w1), 1 Hz"),
    "var_acc": (4e-4, "positive", "(m/s^2)^2", "accelerometer-noise variance (w2), 100 Hz"),
    "q_v": (4e-7, "positive", "(m/s^2)^2 s", "intensity of the process noise v1 on the kinetics"),
    "q_b": (1e-9, "positive", "(m/s^3)^2 s", "intensity of the bias random walk v2 (filter)"),
    "omega_ins": (0.3, "positive", "rad/s", "natural frequency of the INS error dynamics (3e)"),
    "zeta_ins": (0.8, "positive", "", "relative damping of the INS error dynamics (3e)"),
}

#: Physically sensible magnitudes, checked up front (gnc_sym.io.check_ranges).
RANGES = {
    "var_gnss": (1e-12, 1e12, "m^2", "a GNSS noise variance"),
    "var_acc": (1e-16, 1e8, "(m/s^2)^2", "an accelerometer noise variance"),
    "q_v": (1e-20, 1e8, "(m/s^2)^2 s", "a process-noise intensity"),
    "q_b": (1e-24, 1e8, "(m/s^3)^2 s", "a bias random-walk intensity"),
    "omega_ins": (1e-4, 1e2, "rad/s", "an INS error-dynamics frequency below the 100 Hz IMU rate"),
    "zeta_ins": (1e-3, 1e3, "", "a relative damping"),
}
#: Eigenvalues of a mass matrix incl. added mass (kg) and largest |entry| of D (kg/s) admitted.
M_RANGE = (1e-6, 1e12)
D_MAX = 1e12

H_IMU = 0.01          # s, 100 Hz IMU and filter rate
T_GNSS = 1.0          # s, 1 Hz GNSS
DURATION = 300.0      # s, 3f run
OUTAGE = (150.0, 210.0)  # s, GNSS outage in 3f
RUNS = 10             # Monte Carlo runs for the NEES test
BIAS_TRUE = np.array([0.05, -0.03, 0.04])  # m/s², constant accelerometer bias (truth)
U0 = 1.5              # m/s, cruise speed
G_N = np.array([0.0, 0.0, nav.G])
INPUTS = nav.TAU + nav.GRAVITY


# --------------------------------------------------------------------------------------------------
# parameters and models
# --------------------------------------------------------------------------------------------------

MATRIX_PARAMS = {
    "M": "3x3 mass matrix incl. added mass (kg), symmetric positive definite; default REMUS 100",
    "D": "3x3 linear damping matrix (kg/s); default REMUS 100",
}


def _parse_matrix(name, value):
    if isinstance(value, str):
        try:
            value = json.loads(value)
        except ValueError:
            raise ParameterError(name, "must be a 3x3 matrix, e.g. [[1,0,0],[0,1,0],[0,0,1]]",
                                 value) from None

        def numbers_only(v):   # JSON text: "1" or true are not numbers
            if isinstance(v, list):
                return all(numbers_only(e) for e in v)
            return isinstance(v, (int, float)) and not isinstance(v, bool)
        if not numbers_only(value):
            raise ParameterError(name, "must be a 3x3 matrix of numbers", value)
    return value


def resolve(params=None):
    """Parameters with defaults and checks, and the vehicle's (M, D): returns (P, M, D).

    ``M``/``D`` may be given as 3x3 matrices (or their JSON text); they are checked by
    :func:`gnc_sym.models.navigation.check_M_D` (shape, symmetric positive definite M).
    """
    params = dict(params or {})
    M = _parse_matrix("M", params.pop("M")) if "M" in params else None
    D = _parse_matrix("D", params.pop("D")) if "D" in params else None
    P = check_ranges(resolve_params(PARAMS, params), RANGES)
    if abs(math.cos(P["theta"])) < 1e-6:
        raise ParameterError("theta", "must not be ±pi/2 (the Euler-angle singularity of T(Θ))",
                             P["theta"])
    if M is None and D is None:
        M, D = nav.remus100_MD(U0)
    else:
        d_M, d_D = nav.remus100_MD(U0)
        M, D = nav.check_M_D(d_M if M is None else M, d_D if D is None else D)
        _check_mass_damping(M, D)
    return P, M, D


def _check_mass_damping(M, D):
    """M symmetric positive definite (a kinetic energy ½ νᵀMν > 0, [F21] §3.1, property of the
    rigid-body and added-mass matrices), its eigenvalues and D's entries of physical size."""
    scale = max(float(np.abs(M).max()), 1e-300)
    if float(np.abs(M - M.T).max()) > 1e-9 * scale:
        raise ParameterError("M", "must be symmetric (M = M^T: a mass matrix incl. added mass)",
                             np.asarray(M).tolist())
    eig = np.linalg.eigvalsh(0.5 * (M + M.T))
    if eig[0] <= 0:
        raise ParameterError("M", "must be positive definite (the kinetic energy v^T M v / 2 > 0)",
                             f"eigenvalues {eig.tolist()}")
    lo, hi = M_RANGE
    if eig[0] < lo or eig[-1] > hi:
        raise ParameterError("M", f"must have eigenvalues within [{lo:g}, {hi:g}] kg (a vehicle's "
                             "mass and added mass)", f"eigenvalues {eig.tolist()}")
    if float(np.abs(D).max()) > D_MAX:
        raise ParameterError("D", f"must have entries of magnitude <= {D_MAX:g} kg/s (a linear "
                             "damping)", float(np.abs(D).max()))


def models(M=None, D=None):
    """The vehicle model without and with bias and the INS model, with their LTV matrices.

    Returns
    -------
    dict with ``vehicle``, ``vehicle_bias``, ``ins`` (:class:`Model`) and ``ltv``, ``ltv_bias``
    (:class:`gnc_sym.estimation.LTVMatrices`).
    """
    veh, vb = nav.vehicle(M, D), nav.vehicle(M, D, bias=True)
    noise = nav.GNSS_NOISE + nav.ACC_NOISE
    return {"vehicle": veh, "vehicle_bias": vb, "ins": nav.ins(),
            "ltv": est.ltv_matrices(veh, INPUTS, nav.PROCESS_NOISE, noise),
            "ltv_bias": est.ltv_matrices(vb, INPUTS, nav.PROCESS_NOISE + nav.BIAS_NOISE, noise)}


def _attitude(P):
    """The LTV matrices' parameters (Θ, ω) by name from the resolved parameters."""
    return {k: P[k] for k in nav.ATTITUDE + nav.RATES}


# --------------------------------------------------------------------------------------------------
# 3b
# --------------------------------------------------------------------------------------------------

def identity_32(n_points=200, seed=3, record=None):
    """Max |z₂(engine) − z₂(32)| over random Θ, ω, vᵇ, v̇ᵇ (m/s²).

    z₂(engine) = Rᵀ(v̇ⁿ − gⁿ) with v̇ⁿ the ``jtimes`` derivative of R(Θ)vᵇ along Θ̇ = T(Θ)ω
    (:func:`gnc_sym.models.navigation.specific_force`); z₂(32) = v̇ᵇ + S(ω)vᵇ − Rᵀgⁿ, the exam's
    claim, evaluated with numpy. Angles in (−π, π) with |θ| < 1.4 rad, rates in (−1, 1) rad/s.
    """
    Th, om, v, vd, g = (ca.SX.sym(n, 3) for n in ("Theta", "omega", "v", "vdot", "g"))
    f = ca.Function("z2", [Th, om, v, vd, g], [nav.specific_force(Th, om, v, vd, g)])
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(n_points):
        Theta = rng.uniform(-np.pi, np.pi, 3)
        Theta[1] = rng.uniform(-1.4, 1.4)
        omega, vb, vbd = rng.uniform(-1, 1, 3), rng.uniform(-3, 3, 3), rng.uniform(-1, 1, 3)
        R = Rzyx(*Theta)
        claim = vbd + Smtrx(omega) @ vb - R.T @ G_N
        got = np.array(f(Theta, omega, vb, vbd, G_N)).ravel()
        worst = max(worst, float(np.abs(got - claim).max()))
    if record is not None:
        _record_32(record, worst)
    return worst


def _record_32(record, worst):
    """3b: vⁿ = R vᵇ, Θ̇ = T(Θ)ω, v̇ⁿ by jtimes (checked by SymPy differentiation),
    z₂ = Rᵀ(v̇ⁿ − gⁿ) (checked against the engine's specific_force), Ṙ = R S(ω), then eq. (32)
    (checked at random points)."""
    from gnc_sym.backstepping import lie_derivative
    from gnc_sym.kinematics import Tzyx

    Th, om, v, vd, g = (ca.vertcat(*[ca.SX.sym(n) for n in names]) for names in (
        nav.ATTITUDE, nav.RATES, nav.VELOCITY_B, ["u_dot", "v_dot", "w_dot"], nav.GRAVITY))
    sym = lambda x: sp.Matrix(_sx_view(x))   # noqa: E731
    R_sx = Rzyx(Th[0], Th[1], Th[2])
    R, vb, vbd, gn, Sw = sym(R_sx), sym(v), sym(vd), sym(g), sym(Smtrx(om))
    Thd_sx = ca.mtimes(Tzyx(Th[0], Th[1]), om)
    v_n_sx = ca.mtimes(R_sx, v)
    vn = record.add("The velocity in NED", sp.Eq(sp.MatrixSymbol("v_n", 3, 1), sym(v_n_sx),
                                                 evaluate=False),
                    "v^n = R(Theta) v^b, R = Rz(psi) Ry(theta) Rx(phi) ([F21] eq. 2.18); "
                    "checked against the CasADi expression", follows="model", model=v_n_sx)
    thd = record.add("The attitude moves along Theta_dot = T(Theta) omega",
                     sp.Eq(sp.MatrixSymbol("Theta_dot", 3, 1), sym(Thd_sx), evaluate=False),
                     "[F21] eq. 2.29", follows="model", model=Thd_sx)
    vnd_sx = lie_derivative(v_n_sx, ca.vertcat(Th, v), ca.vertcat(Thd_sx, vd))
    flow = {**dict(zip(nav.ATTITUDE, rhs(thd.equation))), **dict(zip(nav.VELOCITY_B, vbd))}
    vnd = record.add("v_n_dot = d/dt (R v_b) along Theta_dot and v_b_dot (CasADi jtimes)",
                     sp.Eq(sp.MatrixSymbol("v_n_dot", 3, 1), sym(vnd_sx), evaluate=False),
                     "chain rule; the jtimes result checked against SymPy's derivative",
                     follows="derivative", subs=flow, ref=vn)
    z2_sx = nav.specific_force(Th, om, v, vd, g)
    first = record.add("z2 = R^T (v_n_dot - g_n): the engine's specific force",
                       sp.Eq(sp.MatrixSymbol("z_2", 3, 1), R.T * (rhs(vnd.equation) - gn), evaluate=False),
                       "eq. (31) without noise; gnc_sym.models.navigation.specific_force "
                       "(checked against it)", follows="model", model=z2_sx)
    Rdot = sp.zeros(3, 3)
    for x, fx in zip(nav.ATTITUDE, rhs(thd.equation)):
        Rdot += sp.diff(R, sp.Symbol(x)) * fx
    record.add("R_dot = R S(omega)", sp.Eq(Rdot, R * Sw, evaluate=False),
               "[F21] eq. 2.53, so R^T R_dot = S(omega) (checked at random points)",
               follows="identity")
    claim = vbd + Sw * vb - R.T * gn
    record.add("which is eq. (32): v_b_dot + S(omega) v_b - R^T g_n (R^T R_dot = S(omega))",
               sp.Eq(sp.MatrixSymbol("z_2", 3, 1), claim, evaluate=False),
               "R^T v_n_dot = v_b_dot + R^T R_dot v_b; ERRATA 18 for the printed (34)",
               follows="points", ref=first, value=worst)


# --------------------------------------------------------------------------------------------------
# 3e
# --------------------------------------------------------------------------------------------------

def ins_design(omega0, zeta, T_fix=T_GNSS, ins_model=None, h=H_IMU, record=None):
    """INS observer (45)-(46) gains, error dynamics, and an LMI certificate of GES.

    K₁ = 2ζω₀ I₃, K₂ = ω₀² I₃ place each axis of x̃̇ = A_e x̃, A_e = [[−K₁, I], [−K₂, 0]] at the
    roots of s² + 2ζω₀ s + ω₀². A_e is the Jacobian of the observer error dynamics of the INS model
    (:func:`gnc_sym.estimation.error_dynamics`); it does not depend on Θ, so one P ≻ 0 with
    A_eᵀP + P A_e ⪯ −2λP (:func:`gnc_sym.lyapunov.lyapunov_certificate`) certifies GES with rate λ
    for every R(t). R(t) enters only the noise channel −R w₂, and ‖R w₂‖ = ‖w₂‖.

    The sampled implementation is :func:`gnc_sym.estimation.sampled_observer_step` at the IMU
    step ``h`` (a correction x̂⁺ = x̂ + T_fix L (z₁ − p̂) at a fix, then RK4 dead reckoning); its
    error transition over one fix interval is the product of that step's Jacobians (the step is
    affine in x̂): M_d = J₀^(n−1) J₁, n = T_fix/h, J₁ (J₀) with (without) the fix.

    Returns
    -------
    dict: K1, K2, L, A_e, depends_on_R, error_poles, P, decay_rate, sampled_spectral_radius
    (of M_d, the 1 Hz impulse-corrected implementation over one fix interval), observer_step
    (the IMU-rate step Function ``(xhat, u, y, p, mask) -> xhat_next``).
    """
    ins_model = ins_model or nav.ins()
    K1, K2 = 2 * zeta * omega0 * np.eye(3), omega0 ** 2 * np.eye(3)
    L = np.vstack([K1, K2])
    noise = nav.ACC_NOISE + nav.GNSS_NOISE
    if record is not None:
        _record_ins_gains(record, ins_model, omega0, zeta)
    Ae_sx, dep = est.error_dynamics(ins_model, L, noise=noise, record=record)
    Ae = np.array(ca.DM(ca.Function("Ae", [ins_model.p], [Ae_sx])(np.zeros(3))))
    poles = np.linalg.eigvals(Ae)
    if record is not None:
        import sympy as sp

        s_, w0, z = sp.symbols("s omega_0 zeta")
        Ae_n = sp.Matrix(Ae)
        chi = record.add("The error dynamics' characteristic polynomial det(sI - A_e)",
                         sp.Eq(sp.Function("chi")(s_), (s_ * sp.eye(Ae.shape[0]) - Ae_n).det()),
                         "A_e at the gains; checked against CasADi's det of sI - A_e",
                         follows="model", model=ca.det(ca.SX.sym("s") * ca.SX.eye(Ae.shape[0])
                                                       - ca.DM(Ae)))
        record.add("= (s^2 + K1 s + K2)^3 with K1 = 2 zeta omega0, K2 = omega0^2: each axis "
                   "has s^2 + 2 zeta omega0 s + omega0^2",
                   sp.Eq(sp.Function("chi")(s_),
                         (s_ ** 2 + 2 * zeta * omega0 * s_ + omega0 ** 2) ** 3),
                   "K1, K2 of (45)-(46) at the parameters", follows="simplify", ref=chi)
        uniq = np.unique(np.round(poles, 9))
        root = sp.sqrt(z ** 2 - 1)
        record.add("The error poles: each axis at the roots of s^2 + 2 zeta omega0 s + omega0^2",
                   sp.Eq(sp.Symbol("s_e"), sp.Matrix([-z * w0 - w0 * root, -z * w0 + w0 * root]),
                         evaluate=False),
                   "eigenvalues of A_e (numpy), each three times; the quadratic formula",
                   value=uniq if uniq.size == 2 else poles)
    cert = lyapunov_certificate(Ae, rate=0.9 * float(-poles.real.max()),  # 90 % of the abscissa
                                record=record)
    # the sampled implementation: the engine's IMU-rate step, its Jacobians in x̂ with and
    # without the fix (inputs, measurements and attitude at 0: they do not enter the Jacobian)
    obs = est.sampled_observer_step(ins_model, L, h, T_fix, noise=noise)
    n_fix = int(round(T_fix / h))
    xs = ca.SX.sym("xhat", 6)
    z3 = np.zeros(3)
    J = ca.Function("J_obs", [xs], [ca.jacobian(obs(xs, z3, z3, z3, m), xs) for m in (0, 1)])
    J0, J1 = (np.array(j) for j in J(np.zeros(6)))
    Md = np.linalg.matrix_power(J0, n_fix - 1) @ J1
    return {"K1": K1, "K2": K2, "L": L, "A_e": Ae, "depends_on_R": dep,
            "error_poles": poles, "P": cert.P, "decay_rate": cert.rate,
            "certificate_margin": cert.margin,
            "sampled_spectral_radius": float(np.abs(np.linalg.eigvals(Md)).max()),
            "observer_step": obs}


def _record_ins_gains(record, ins_model, omega0, zeta):
    """3e: the INS model, u_a from z₂, the observer (45)-(46) and its gains."""
    import sympy as sp

    record_model(record, ins_model, "The INS model",
                 "u_a^n = R z2 + g^n - R w2 solved from eq. (31) (eq. 44); SymPy view of the "
                 "CasADi model (gnc_sym.models.navigation.ins)")
    w0, z, s = sp.symbols("omega_0 zeta s")
    K1, K2 = sp.symbols("K_1 K_2")
    record.set_values({w0: omega0, z: zeta})
    record.add("The observer (45)-(46): p_hat_dot = v_hat + K1 (z1 - p_hat), v_hat_dot = R z2 + "
               "g_n + K2 (z1 - p_hat); per axis the error has s^2 + K1 s + K2",
               sp.Eq(sp.Function("p")(s), s ** 2 + K1 * s + K2), "gnc_sym.estimation.luenberger "
               "(the exam's observer; its error dynamics are derived below)", prose=True)
    record.add("K1 places the damping: s^2 + 2 zeta omega0 s + omega0^2", sp.Eq(K1, 2 * z * w0),
               "coefficient of s; K_1 = k_1 I_3", value=2 * zeta * omega0)
    record.add("K2 places the frequency", sp.Eq(K2, w0 ** 2), "constant coefficient; K_2 = k_2 I_3",
               value=omega0 ** 2)


def _ua_identity(ins_model, n_points=50, seed=5):
    """Max |uₐ(engine) − (R z₂ + gⁿ − R w₂)| (eq. 44) at random points (m/s²)."""
    f = ins_model.f
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(n_points):
        Th = rng.uniform(-1.4, 1.4, 3)
        z2, w2, w1 = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        got = np.array(f(np.zeros(6), np.concatenate([z2, w2, w1]), Th)).ravel()[3:]
        R = Rzyx(*Th)
        worst = max(worst, float(np.abs(got - (R @ z2 + G_N - R @ w2)).max()))
    return worst


# --------------------------------------------------------------------------------------------------
# 3d observability over a trajectory
# --------------------------------------------------------------------------------------------------

def _ltv_of_t(ltv, man, key):
    t = ca.SX.sym("t")
    Th, om, _tau = man(t)
    mats = dict(zip("ABECDFG", ltv.fn(ca.vertcat(Th, om))))
    return ca.Function(f"{key}_of_t", [t], [mats[key]])


def gramian_observability(ltv, man, t1=60.0, steps=1200):
    """LTV observability Gramian of (A(t), C(t)) along the manoeuvre on [0, t1] (3d).

    Observable when W ≻ 0; decided on the Jacobi-scaled Gramian S W S, S = diag(W_ii)^(-1/2), whose
    smallest eigenvalue is unit-free (> 1e-9 required).
    """
    W = est.observability_gramian(_ltv_of_t(ltv, man, "A"), _ltv_of_t(ltv, man, "C"), 0.0, t1,
                                  steps, cache=True)   # segments flown again on load
    s = 1 / np.sqrt(np.diag(W))
    lam = np.linalg.eigvalsh(W * np.outer(s, s))
    return {"W": W, "scaled_min_eig": float(lam.min()), "rank": int(np.linalg.matrix_rank(W)),
            "observable": bool(lam.min() > 1e-9), "interval": [0.0, t1]}


# --------------------------------------------------------------------------------------------------
# 3f: both estimators on one trajectory
# --------------------------------------------------------------------------------------------------

def _truth_step(vb_model, man, h):
    """RK4 step of the truth [t; pⁿ; vᵇ; b] with per-step input v₁; outputs z₂ (clean + b), vⁿ, Θ, ω, τ."""
    n = vb_model.x.shape[0]
    s = ca.SX.sym("s", 1 + n)
    v1 = ca.SX.sym("v1", 3)
    t, x = s[0], s[1:]
    Th, om, tau = man(t)
    zero = ca.DM.zeros(3, 1)
    u = ca.vertcat(tau, ca.DM(G_N), v1, zero, zero, zero)
    xdot = vb_model.f(x, u, ca.vertcat(Th, om))
    f = ca.Function("truth_rhs", [s, v1], [ca.vertcat(1, xdot)], ["x", "u"], ["xdot"])
    step = rk4_step(f, h, "truth_rk4")
    z = vb_model.h(x, u, ca.vertcat(Th, om))
    R = Rzyx(Th[0], Th[1], Th[2])
    v_n = ca.mtimes(R, x[3:6])
    return ca.Function("truth_step", [s, v1], [step(s, v1), z[3:6], v_n, Th, om, tau],
                       ["x", "u"], ["x_next", "z2", "v_n", "Theta", "omega", "tau"])


def _kf_run_step(kf, nx):
    """(s = [x; vec P], per-step [z, u, p, mask, x_true]) -> s_next, x_post, σ_post, NEES."""
    s = ca.SX.sym("s", nx + nx * nx)
    w = ca.SX.sym("w", 6 + 6 + 6 + 6 + nx)
    x, P = s[:nx], ca.reshape(s[nx:], nx, nx)
    z, u, p, mask, xt = w[0:6], w[6:12], w[12:18], w[18:24], w[24:24 + nx]
    xn, Pn, xu, Pu = kf.step(x, P, z, u, p, mask)
    return ca.Function("kf_run_step", [s, w],
                       [ca.vertcat(xn, ca.vec(Pn)), xu, ca.sqrt(ca.diag(Pu)),
                        est.nees(xt - xu, Pu)],
                       ["x", "u"], ["x_next", "x_post", "sigma", "nees"])


def _filters(P, mods):
    ltv = mods["ltv_bias"]
    Qc = np.diag([P["q_v"]] * 3 + [P["q_b"]] * 3)
    # z₂ contains v₁ (F = ∂z₂/∂v₁ = I, ERRATA 20): its white-noise variance q_v/h is added to R,
    # the cross-covariance with the process noise is neglected as in the exam.
    F = ltv.at(dict.fromkeys(ltv.param_names, 0.0))["F"]
    r_acc = P["var_acc"] + P["q_v"] / H_IMU * np.diag(F @ F.T)[3:6]
    r = np.concatenate([[P["var_gnss"]] * 3, r_acc])
    kf = est.ltv_kalman_filter(ltv, H_IMU, Qc, r)
    try:
        ins = ins_design(P["omega_ins"], P["zeta_ins"], ins_model=mods["ins"])
    except DesignError as e:   # the certificate depends on both: name them
        raise DesignError(f"parameters 'omega_ins' = {P['omega_ins']:g} rad/s and 'zeta_ins' = "
                          f"{P['zeta_ins']:g}: {e}") from None
    obs = ins.pop("observer_step")   # the INS observer 3f runs is the one 3e analyses
    return kf, obs, ins


def _P0():
    return np.diag([1.0] * 3 + [0.3 ** 2] * 3 + [0.1 ** 2] * 3)


def _combined_step(mods, kf, obs, man):
    """Truth RK4 + measurements + LTV KF + INS observer as one step Function.

    State s = [t, x_true (9), x̂_KF (9), vec P (81), x̂_INS (6)]; per-step input w = [v₁, w₁, w₂,
    gnss] (noise samples and the 0/1 GNSS flag). Outputs, per step (values at the start of the step
    for the truth, posterior for the KF): nees, x_true, v_n, Theta, kf_x, kf_sigma, ins_x.
    """
    truth = _truth_step(mods["vehicle_bias"], man, H_IMU)
    n = 9
    s = ca.SX.sym("s", 1 + n + n + n * n + 6)
    w = ca.SX.sym("w", 10)
    tx, xh, Pm, xi = s[0:1 + n], s[1 + n:1 + 2 * n], ca.reshape(s[1 + 2 * n:1 + 2 * n + n * n], n, n), \
        s[1 + 2 * n + n * n:]
    v1, w1, w2, fix = w[0:3], w[3:6], w[6:9], w[9]
    tx_next, z2c, v_n, Th, om, tau = truth(tx, v1)
    xt = tx[1:]
    z1 = xt[0:3] + w1
    z2 = z2c + w2
    u = ca.vertcat(tau, ca.DM(G_N))
    mask = ca.vertcat(fix, fix, fix, 1, 1, 1)
    xn, Pn, xu, Pu = kf.step(xh, Pm, ca.vertcat(z1, z2), u, ca.vertcat(Th, om), mask)
    xi_next = obs(xi, z2, z1, Th, fix)
    return ca.Function("p3_step", [s, w],
                       [ca.vertcat(tx_next, xn, ca.vec(Pn), xi_next), est.nees(xt - xu, Pu), xt, v_n,
                        Th, xu, ca.sqrt(ca.diag(Pu)), xi],
                       ["x", "u"], ["x_next", "nees", "x_true", "v_n", "Theta", "kf_x", "kf_sigma",
                                    "ins_x"])


_STEP_FN = {}


def _step_function(P, M, D, mods, kf, obs):
    """The combined step of :func:`_combined_step` for these parameters (kept per process)."""
    key = (tuple(sorted(P.items())), M.tobytes(), D.tobytes())
    if key not in _STEP_FN:
        _STEP_FN.clear()
        _STEP_FN[key] = _combined_step(mods, kf, obs, nav.manoeuvre(D, U0))
    return _STEP_FN[key]


def _estimator_cost(kf, obs, steps=3000, backend="c"):
    """ns per step of the KF step and of the INS observer step alone (one mapaccum, generated C)."""
    rng = np.random.default_rng(7)
    out = {}
    pk = np.tile([0.1, 0.05, 0.8, 0.02, -0.01, 0.05], (steps, 1))
    z = np.hstack([rng.normal(size=(steps, 3)), rng.normal(scale=0.02, size=(steps, 3))])
    mask = np.ones((steps, 6))
    u = np.tile(np.concatenate([[7.3, 0, 0], G_N]), (steps, 1))
    x = ca.SX.sym("x", 9 + 81)
    wk = ca.SX.sym("w", 24)
    xn, Pn, _xu, _Pu = kf.step(x[:9], ca.reshape(x[9:], 9, 9), wk[0:6], wk[6:12], wk[12:18],
                               wk[18:24])
    kf_only = ca.Function("kf_only", [x, wk], [ca.vertcat(xn, ca.vec(Pn))], ["x", "u"], ["x_next"])
    xi, wi = ca.SX.sym("x", 6), ca.SX.sym("w", 10)
    ins_only = ca.Function("ins_only", [xi, wi], [obs(xi, wi[0:3], wi[3:6], wi[6:9], wi[9])],
                           ["x", "u"], ["x_next"])
    cases = {"kf": (kf_only, np.concatenate([np.zeros(9), _P0().ravel(order="F")]),
                    np.hstack([z, u, pk, mask])),
             "ins": (ins_only, np.zeros(6), np.hstack([z[:, 3:6], z[:, 0:3], pk[:, 0:3],
                                                        mask[:, :1]]))}
    for name, (f, x0, W) in cases.items():
        # the step compiled once with the engine's C driver: the time is the steps' alone
        run = None if backend == "vm" else compile_run(f)
        W = np.ascontiguousarray(W, float)
        best = math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            if run is None:
                simulate(f, x0, steps, inputs=W, backend="vm")
            else:
                run.run(steps, x0, [(W, W.shape[1])])
            best = min(best, time.perf_counter() - t0)
        out[name] = 1e9 * best / steps
    out["instructions"] = {"kf": int(kf_only.n_instructions()), "ins": int(ins_only.n_instructions())}
    return out


#: The outputs of run 0 that 3f keeps (its figures and metrics read them).
_RUN0_OUTPUTS = ("x_true", "v_n", "Theta", "kf_x", "kf_sigma", "ins_x", "nees")


def _estimator_runs(step, S, N, noise, backend, inputs):
    """The runs of 3f: run 0 by :func:`gnc_sym.simulate.simulate` (the outputs of
    ``_RUN0_OUTPUTS``), the NEES of every run by :func:`gnc_sym.simulate.monte_carlo` (one OpenMP
    C call; run by run on the VM), and the backend used.

    Deterministic (fixed seed, one compiled step), so it is kept across runs by
    :func:`gnc_sym.resultcache.cached`, keyed on the package source and ``inputs`` (everything
    the runs are drawn from); a loaded entry is used only after run 0 and one other run drawn at
    random are flown again over their first ``N // 10`` steps (the same step from the same state
    with the same inputs: the same bits) and give the same outputs and NEES bit for bit there.
    """
    from gnc_sym.resultcache import cached

    runs = S.shape[0]
    K = max(1, N // 10)

    def run0(n=N):
        res0 = simulate(step, S[0], n, inputs=noise[0][:n], backend=backend)
        return res0, {o: np.array(res0.outputs[o]) for o in _RUN0_OUTPUTS}

    def compute():
        # run 0 is "the" trajectory of the figures (every output, by name); the NEES of every
        # run comes from the engine's Monte Carlo with per-step inputs (one OpenMP C call)
        res0, out0 = run0()
        if backend == "vm":
            nees_runs = np.vstack([res0.outputs["nees"]] + [
                simulate(step, S[r], N, inputs=noise[r], backend="vm").outputs["nees"]
                for r in range(1, runs)])
        elif runs > 1:   # run 0's NEES is res0's (the same bits): the others in one C call
            mc = monte_carlo(step, S[1:], N, None, inputs=noise[1:], store_outputs=["nees"],
                             check_finite=False)
            nees_runs = np.vstack([np.asarray(res0.outputs["nees"]).reshape(1, -1),
                                   np.asarray(mc.outputs["nees"]).reshape(runs - 1, -1)])
        else:
            nees_runs = np.asarray(res0.outputs["nees"]).reshape(1, -1)
        return {"run0": out0, "nees_runs": np.array(nees_runs), "backend": res0.backend}

    def check(v):
        if np.shape(v["nees_runs"])[0] != runs or set(v["run0"]) != set(_RUN0_OUTPUTS):
            return False
        if any(np.shape(v["run0"][n])[:1] != (N,) for n in _RUN0_OUTPUTS):
            return False
        res0, out0 = run0(K)
        if res0.backend != v["backend"] or not all(
                np.array_equal(out0[n], v["run0"][n][:K], equal_nan=True) for n in _RUN0_OUTPUTS):
            return False
        r = int(np.random.default_rng().integers(runs))
        if backend == "vm":
            again = simulate(step, S[r], K, inputs=noise[r][:K], backend="vm").outputs["nees"]
        else:
            again = monte_carlo(step, S[r:r + 1], K, None, inputs=noise[r:r + 1, :K],
                                store_outputs=["nees"], check_finite=False).outputs["nees"][0]
        return np.array_equal(np.asarray(again).ravel(),
                              np.asarray(v["nees_runs"][r]).ravel()[:K], equal_nan=True)

    return cached("problem3.estimator_runs", inputs, compute, check)


def run_estimators(P, M, D, duration=DURATION, outage=OUTAGE, runs=RUNS, seed=0, backend="c",
                   mods=None):
    """Simulate the truth and run the LTV KF (3d) and the INS observer (3e) on it.

    Truth: the bias model (27)-(28) along :func:`gnc_sym.models.navigation.manoeuvre`, RK4 at
    100 Hz with piecewise-constant process noise v₁ (variance q_v/h), a constant accelerometer
    bias ``BIAS_TRUE``; z₂ at 100 Hz (noise var_acc), z₁ at 1 Hz (noise var_gnss) except during
    ``outage``. Initial estimation errors are drawn from the filter's P₀ (the bias estimate starts
    at 0). Run 0 is "the" trajectory of the figures; all ``runs`` give the Monte-Carlo NEES
    ([BS01] §5.4). Run 0 is one :func:`gnc_sym.simulate.simulate` call (every output by name);
    the NEES of all runs is one :func:`gnc_sym.simulate.monte_carlo` call with per-step inputs
    (the noise samples, one sequence per run) and the NEES stored (generated C with OpenMP for
    ``backend="c"``). Only the noise samples come from numpy, drawn in the same order as one run
    after the other.

    Returns
    -------
    dict of arrays (run 0) and metrics.
    """
    mods = mods or models(M, D)
    kf, obs, ins = _filters(P, mods)
    N = int(round(duration / H_IMU))
    t = np.arange(N) * H_IMU
    step = _step_function(P, M, D, mods, kf, obs)
    gnss = (np.arange(N) % int(round(T_GNSS / H_IMU)) == 0) & ~((t >= outage[0]) & (t < outage[1]))
    rng = np.random.default_rng(seed)
    L0 = np.linalg.cholesky(_P0())
    x_true0 = np.concatenate([np.zeros(3), [U0, 0, 0], BIAS_TRUE])
    R0 = Rzyx(0.0, 0.0, 0.3)   # manoeuvre attitude at t = 0
    ns = step.size1_in(0)
    noise = np.empty((runs, N, 10))   # run r, step k: [v1, w1, w2, gnss]
    S = np.empty((runs, ns))          # the state of every run, row r
    for r in range(runs):   # the same draws, in the same order, as one run after the other
        noise[r] = np.hstack([rng.normal(scale=math.sqrt(P["q_v"] / H_IMU), size=(N, 3)),
                              rng.normal(scale=math.sqrt(P["var_gnss"]), size=(N, 3)),
                              rng.normal(scale=math.sqrt(P["var_acc"]), size=(N, 3)),
                              gnss[:, None].astype(float)])
        xhat0 = x_true0 + L0 @ rng.normal(size=9)
        xhat0[6:] = 0.0
        ins0 = np.concatenate([xhat0[0:3], R0 @ xhat0[3:6]])     # the same initial errors
        S[r] = np.concatenate([[0.0], x_true0, xhat0, _P0().ravel(order="F"), ins0])
    runs_out = _estimator_runs(step, S, N, noise, backend,
                               {"P": P, "M": M, "D": D, "duration": duration, "outage": outage,
                                "runs": runs, "seed": seed, "backend": backend})
    nees_runs = runs_out["nees_runs"]
    get = lambda name: np.ascontiguousarray(runs_out["run0"][name])  # noqa: E731
    out = {"t": t, "truth": get("x_true"), "v_n": get("v_n"), "Theta": get("Theta"),
           "gnss": gnss, "kf_x": get("kf_x"), "kf_sigma": get("kf_sigma"), "ins_x": get("ins_x"),
           "backend": runs_out["backend"]}
    if not np.all(np.isfinite(nees_runs)):   # run 0's outputs by name are at hand: no second flight
        _nonfinite_report(nees_runs, runs_out["run0"], t)
    nees_mc = np.mean(nees_runs, axis=0)
    out["nees_mc"] = nees_mc
    out["ns_per_step"] = _estimator_cost(kf, obs, backend=backend)
    out.update(_metrics(out, nees_mc, runs, outage))
    out["ins_design"] = ins
    return out


def _nonfinite_report(nees_runs, outputs, t):
    """Raise SimulationError naming the first step, its time, the runs and (run 0, whose
    ``outputs`` are by name) the states that became NaN/Inf (like the ship's report from
    gnc_sym.simulate)."""
    from gnc_sym.errors import SimulationError

    bad = ~np.isfinite(nees_runs)
    k = int(np.argmax(bad.any(axis=0)))
    runs_bad = np.flatnonzero(bad[:, k])
    names = {"x_true": [f"true_{n}" for n in nav.POSITION + nav.VELOCITY_B + nav.BIAS],
             "kf_x": [f"kf_{n}" for n in nav.POSITION + nav.VELOCITY_B + nav.BIAS],
             "ins_x": [f"ins_{n}" for n in nav.POSITION + nav.VELOCITY_N]}
    detail, first = "", None
    for out, arr in outputs.items():
        a = np.asarray(arr).reshape(len(arr), -1)
        rows_bad = ~np.isfinite(a).all(axis=1)
        if rows_bad.any() and (first is None or int(np.argmax(rows_bad)) < first[0]):
            k0 = int(np.argmax(rows_bad))
            labels = names.get(out, [])
            cols = np.flatnonzero(~np.isfinite(a[k0]))
            first = (k0, [labels[c] if c < len(labels) else f"{out}[{c}]" for c in cols][:6])
    if first is not None:
        detail = f"; run 0 first at step {first[0]} (t = {t[first[0]]:.6g} s) in {', '.join(first[1])}"
    raise SimulationError(
        f"ins-kf: NaN/Inf at step {k} (t = {t[k]:.6g} s) in the NEES of run(s) "
        f"{', '.join(map(str, runs_bad[:5]))}{' ...' if len(runs_bad) > 5 else ''} of "
        f"{nees_runs.shape[0]}{detail}")


def _rmse(e):
    """Root-mean-square of the error norms; None for an empty window (a run too short for it)."""
    return float(np.sqrt(np.mean(np.sum(e ** 2, axis=1)))) if len(e) else None


def _metrics(o, nees_mc, runs, outage):
    t, X = o["t"], o["truth"]
    R = np.moveaxis(Rzyx(o["Theta"][:, 0], o["Theta"][:, 1], o["Theta"][:, 2]), -1, 0)  # (N,3,3)
    kf_vn = np.einsum("kij,kj->ki", R, o["kf_x"][:, 3:6])
    e = {"kf_p": o["kf_x"][:, 0:3] - X[:, 0:3], "ins_p": o["ins_x"][:, 0:3] - X[:, 0:3],
         "kf_v": kf_vn - o["v_n"], "ins_v": o["ins_x"][:, 3:6] - o["v_n"]}
    o["errors"] = e
    after = t >= min(30.0, 0.5 * t[-1])   # after the initial transient (half of a short run)
    during = (t >= outage[0]) & (t < outage[1])
    n = 9
    # chi-square quantile F^-1(q; k) = 2 P^-1(k/2, q): scipy's gammaincinv (what
    # scipy.stats.chi2.ppf computes, bitwise), from the verified result cache when warm
    lo, hi = (est.chi2_quantile(q, runs * n, cache=True) / runs for q in (0.025, 0.975))
    b_err = o["kf_x"][:, 6:9] - BIAS_TRUE
    last = t >= t[-1] - 50.0
    rm = {k: {"all": _rmse(v[after]), "outage": _rmse(v[during])} for k, v in e.items()}
    return {
        "rmse_position": {"kf": rm["kf_p"], "ins": rm["ins_p"]},
        "rmse_velocity": {"kf": rm["kf_v"], "ins": rm["ins_v"]},
        "max_position_error_outage": {
            k: (float(np.linalg.norm(e[f"{k}_p"][during], axis=1).max()) if during.any() else None)
            for k in ("kf", "ins")},
        "nees": {"average": float(nees_mc[after].mean()), "bounds_95": [float(lo), float(hi)],
                 "fraction_inside": float(np.mean((nees_mc[after] >= lo) &
                                                  (nees_mc[after] <= hi))),
                 "runs": runs, "dof": n},
        "bias_error": {"final": (o["kf_x"][-1, 6:9] - BIAS_TRUE).tolist(),
                       "max_last_50s": float(np.abs(b_err[last]).max()),
                       "true_bias": BIAS_TRUE.tolist()},
    }


def _comparison(f):
    kf, ins = f["rmse_position"]["kf"], f["rmse_position"]["ins"]
    ns = f["ns_per_step"]
    out = f["max_position_error_outage"]
    return {
        "conceptual": ["3c/3d: stochastic, model-based LTV Kalman filter (needs M, D and the "
                       "actuator input τ; gives a covariance)",
                       "3e: deterministic, vehicle-independent INS observer with the accelerometer "
                       "in the motion model; stability proved by Lyapunov (LMI)"],
        "kf_advantages": [
            f"dead reckoning with the vehicle model during the GNSS outage: max position error "
            f"{out['kf']:.3g} m vs {out['ins']:.3g} m for the INS observer",
            f"accuracy measure from P: average NEES {f['nees']['average']:.3g} within the 95 % "
            f"bounds {f['nees']['bounds_95'][0]:.3g}-{f['nees']['bounds_95'][1]:.3g}",
            f"estimates the accelerometer bias (final error "
            f"{np.abs(f['bias_error']['final']).max():.2g} m/s^2)",
            "well known, tested, used in industry; works for nonlinear systems in practice (EKF)"],
        "kf_disadvantages": [
            "needs the actuator input τ and the vehicle model M, D (a model error biases it; in "
            "this run truth and filter share M and D, which favours the KF)",
            f"more computation: {ns['kf']:.0f} ns per step vs {ns['ins']:.0f} ns for the observer "
            f"(9 states with a covariance; grows with the state dimension)",
            "optimal only for a linear model with white, uncorrelated noise (ERRATA 20: here z2 "
            "and v1 are correlated)"],
        "observer_advantages": [
            "vehicle independent (no M, D or τ needed)",
            f"computationally cheap: {ns['ins']:.0f} ns per step",
            "global exponential stability proved (LMI certificate, the same P for every R(t))"],
        "observer_disadvantages": [
            f"no bias estimate in (45)-(46): position RMSE {ins['all']:.3g} m vs {kf['all']:.3g} m "
            "for the KF; drift ~ b t^2/2 during outages",
            "no measure of the uncertainty of the estimates",
            "less used in industry; depends more on the initial values"],
    }


def covariance_long_run(steps=10 ** 6, P=None, M=None, D=None, backend="c"):
    """Run the LTV KF covariance recursion for ``steps`` steps in one fold (generated C).

    The attitude follows :func:`gnc_sym.models.navigation.manoeuvre` (time kept in the folded
    state), GNSS every 100 steps, z₂ every step. The fold tracks min over all steps of the LDLᵀ
    pivots of P (P ≻ 0 iff all > 0, :func:`gnc_sym.estimation.ldl_pivots`) and the largest
    variance.

    Returns
    -------
    dict: steps, min_pivot, max_variance, P_final, asymmetry (max |P − Pᵀ|), ns_per_step, backend.
    """
    Pp, M, D = resolve(P) if not isinstance(P, tuple) else P
    mods = models(M, D)
    kf, _obs, _ins = _filters(Pp, mods)
    man = nav.manoeuvre(D, U0)
    n = 9
    s = ca.SX.sym("s", 1 + n * n + 2)
    k, Pm = s[0], ca.reshape(s[1:1 + n * n], n, n)
    mn, mx = s[1 + n * n], s[2 + n * n]
    Th, om, _ = man(k * H_IMU)
    fix = ca.fmod(k, round(T_GNSS / H_IMU)) == 0
    mask = ca.vertcat(fix, fix, fix, 1, 1, 1)
    Pn = kf.cov_step(Pm, ca.vertcat(Th, om), mask)
    _L, d = est.ldl_pivots(Pn)
    piv = d[0]
    for dj in d[1:]:
        piv = ca.fmin(piv, dj)
    step = ca.Function("kf_cov_fold_step", [s],
                       [ca.vertcat(k + 1, ca.vec(Pn), ca.fmin(mn, piv),
                                   ca.fmax(mx, ca.mmax(ca.diag(Pn))))])
    # nested folds: a flat fold of 10^6 steps keeps every intermediate state in its work vector
    inner_n = 1
    while inner_n * inner_n < steps:
        inner_n *= 10
    outer_n, rest = divmod(steps, inner_n)
    x = ca.MX.sym("s0", s.shape[0])
    inner = ca.Function(f"kf_cov_block_{inner_n}", [x], [step.fold(inner_n)(x)])
    y = inner.fold(outer_n)(x) if outer_n else x
    y = step.fold(rest)(y) if rest else y
    run = ca.Function(f"kf_cov_run_{steps}", [x], [y])
    used = "vm"
    if backend == "c":
        g = codegen.compile_function(run)
        used = "vm" if g is run else "c"
        run = g
    s0 = np.concatenate([[0.0], _P0().ravel(order="F"), [np.inf, 0.0]])
    t0 = time.perf_counter()
    sf = np.array(run(s0)).ravel()
    dt = time.perf_counter() - t0
    Pf = sf[1:1 + n * n].reshape(n, n, order="F")
    return {"steps": steps, "min_pivot": float(sf[1 + n * n]), "max_variance": float(sf[2 + n * n]),
            "P_final": Pf, "asymmetry": float(np.abs(Pf - Pf.T).max()),
            "min_eig_final": float(np.linalg.eigvalsh(Pf).min()),
            "ns_per_step": 1e9 * dt / steps, "backend": used}


# --------------------------------------------------------------------------------------------------
# solve
# --------------------------------------------------------------------------------------------------

def _ltv_answer(ltv, p):
    m = ltv.at(p)
    return {"x": ltv.state_names, "u": ltv.input_names, "v": ltv.process_noise,
            "A_t": m["A"], "B": m["B"], "C_t": m["C"], "D_t": m["D"], "E": m["E"],
            "z2_process_noise_coupling": m["F"]}


def _answer_3a(ctx, record=None):
    out = {
        "z1_position": {"underwater_vehicles": ["acoustic positioning (LBL, SBL, USBL)",
                                                "DVL-aided dead reckoning", "GNSS at the surface"],
                        "surface_ships": ["GNSS (GPS, Galileo, GLONASS, BeiDou; DGNSS/RTK)",
                                          "radio navigation systems (e.g. Loran-C/eLoran)"]},
        "z2_specific_force": {"underwater_vehicles": ["IMU (accelerometers)"],
                              "surface_ships": ["IMU (accelerometers)"]},
        "sensors": {"underwater_vehicles": ["acoustic system", "IMU"],
                    "surface_ships": ["GNSS", "radio navigation systems", "IMU"]},
        "errata": [22],
    }
    if record is not None:
        _record_3a(record, ctx["mods"]["vehicle"], out)
    return out


def _record_3a(record, veh, out):
    """3a: z1, z2 read off the vehicle model (each checked against its CasADi output at random
    points), then written as the sensors see them: z1 = pⁿ + w1, z2 = v̇ᵇ + S(ω)vᵇ − Rᵀgⁿ + w2
    with the model's own v̇ᵇ (checked against the model's z2 at random points)."""
    view = veh.to_sympy()
    S = {n: sp.Symbol(n) for n in (nav.POSITION + nav.VELOCITY_B + nav.GRAVITY + nav.ATTITUDE
                                  + nav.RATES + nav.GNSS_NOISE + nav.ACC_NOISE)}
    col = lambda names: sp.Matrix([S[n] for n in names])   # noqa: E731
    vdot = record.add("The kinetics of the vehicle model: v_b_dot = M^-1 (tau - D v_b) + v1",
                      sp.Eq(sp.MatrixSymbol("v_b_dot", 3, 1),
                            sp.Matrix([view[n] for n in nav.VELOCITY_B]), evaluate=False),
                      "SymPy view of the CasADi model, eq. (28); checked against the model",
                      follows="model", model=ca.vertcat(*[veh.dot(n) for n in nav.VELOCITY_B]))
    z1m = record.add("The position measurement z1 of the vehicle model",
                     sp.Eq(sp.MatrixSymbol("z_1", 3, 1), sp.Matrix([view[n] for n in nav.Z1]),
                           evaluate=False),
                     "SymPy view of the model's outputs z1_x, z1_y, z1_z (eq. 30; ERRATA 22)",
                     follows="model", model=ca.vertcat(*[veh.signal(n) for n in nav.Z1]))
    record.add("z1 = p^n + w1: the position in NED plus noise, so a position sensor",
               sp.Eq(sp.MatrixSymbol("z_1", 3, 1), col(nav.POSITION) + col(nav.GNSS_NOISE),
                     evaluate=False), "eq. (30)", follows="simplify", ref=z1m)
    z2m = record.add("The specific-force measurement z2 of the vehicle model",
                     sp.Eq(sp.MatrixSymbol("z_2", 3, 1), sp.Matrix([view[n] for n in nav.Z2]),
                           evaluate=False),
                     "SymPy view of the model's outputs z2_x, z2_y, z2_z (eq. 31, built by "
                     "specific_force with jtimes)",
                     follows="model", model=ca.vertcat(*[veh.signal(n) for n in nav.Z2]))
    R = sp.Matrix(_sx_view(Rzyx(*[ca.SX.sym(n) for n in nav.ATTITUDE])))
    Sw = sp.Matrix(_sx_view(Smtrx(ca.vertcat(*[ca.SX.sym(n) for n in nav.RATES]))))
    claim = _rhs_of(vdot) + Sw * col(nav.VELOCITY_B) - R.T * col(nav.GRAVITY) + col(nav.ACC_NOISE)
    record.add("z2 = v_b_dot + S(omega) v_b - R^T g_n + w2 (with the model's v_b_dot): the "
               "acceleration of the vehicle minus gravity, in BODY, so an accelerometer",
               sp.Eq(sp.MatrixSymbol("z_2", 3, 1), claim, evaluate=False),
               "R_dot = R S(omega) ([F21] eq. 2.53); checked against the model's z2 at random "
               "points", follows="points", ref=z2m)
    record.add("z1 (position): underwater, acoustic positioning (LBL, SBL, USBL); at the "
               "surface, GNSS or radio navigation", None, "[F21] Ch. 14 (a sensor list)",
               value=out["z1_position"], prose=True)
    record.add("z2 (specific force): accelerometers of an IMU", None,
               "[F21] Ch. 14 (a sensor list)", value=out["z2_specific_force"], prose=True)


def _rhs_of(step):
    """The right-hand side of a recorded step's equation."""
    return step.equation.rhs


def _sx_view(sx):
    """The SymPy view of a CasADi expression of named scalar symbols."""
    from gnc_sym.symbolic import to_sympy

    return to_sympy(sx)


def _answer_3b(ctx, record=None):
    out = {"max_identity_error": identity_32(record=record),
           "z2": "vdot_b + S(t)*v_b - R(t)^T*g_n + w2",
           "derivation": "v^n = R(Theta) v^b; vdot^n = jtimes(R v^b, [Theta; v^b], "
                         "[T(Theta) omega; vdot^b]) = R (vdot^b + omega x v^b); "
                         "z2 = R^T (vdot^n - g^n) + w2",
           "errata": [18]}
    return out


def _answer_3c(ctx, record=None):
    P, M, D, mods = ctx["P"], ctx["M"], ctx["D"], ctx["mods"]
    if record is not None:
        _record_ltv(record, mods["vehicle"], _attitude(P))
    c = _ltv_answer(mods["ltv"], _attitude(P))
    c.update({"M": M, "D": D, "errata": [19, 20],
              "noise_model": "process noise v1 only on the kinetics (E = [0; I]); z2 contains "
                             "vdot_b and hence v1: w2 and v1 are correlated (ERRATA 20)"})
    if record is not None:
        veh = mods["vehicle"]
        v1 = ca.vertcat(*[veh.sym(n) for n in veh.input_names if n.startswith("v1_")])
        E_ca = ca.jacobian(veh.f_expl_expr, v1)
        chk = ({"follows": "model", "model": E_ca}
               if (E_ca.shape[0], E_ca.shape[1]) == np.shape(c["E"]) else {})
        record.add("The process noise enters the kinetics only", matrix_eq("E", c["E"]),
                   "E = [0_3; I_3] (ERRATA 19): dv_b/dv1 of the model (checked against CasADi's "
                   "Jacobian)", value=c["E"], **chk)
    return c


def _answer_3d(ctx, record=None):
    P, M, D, mods = ctx["P"], ctx["M"], ctx["D"], ctx["mods"]
    p = _attitude(P)
    if record is not None:
        _record_ltv(record, mods["vehicle_bias"], p)
    d = _ltv_answer(mods["ltv_bias"], p)
    man = nav.manoeuvre(D, U0)
    gram = gramian_observability(mods["ltv_bias"], man)
    from gnc_sym.linear import obsv
    m_b = mods["ltv_bias"].at(p)
    d.update({"M": M, "D": D, "observable": gram["observable"],
              "gramian_scaled_min_eig": gram["scaled_min_eig"], "gramian_interval": gram["interval"],
              "frozen_rank": int(np.linalg.matrix_rank(obsv(m_b["A"], m_b["C"]))),
              "errata": [21]})
    if record is not None:
        import scipy.linalg

        import sympy as sp

        Ob = np.asarray(obsv(m_b["A"], m_b["C"]), dtype=float)
        Nb = scipy.linalg.null_space(Ob)
        n_x = Ob.shape[1]
        if Nb.shape[1]:
            Os, Ns = sp.MatrixSymbol("O", *Ob.shape), sp.MatrixSymbol("N", *Nb.shape)
            record.set_values({Os: sp.Matrix(Ob), Ns: sp.Matrix(Nb)})
            record.add(f"Frozen at one attitude, the observability matrix has rank "
                       f"{d['frozen_rank']} = {n_x} - {Nb.shape[1]}: its null space N "
                       "(unobservable directions) has O N = 0",
                       sp.Eq(sp.MatrixSymbol("ON", Ob.shape[0], Nb.shape[1]), Os * Ns,
                             evaluate=False),
                       "rank [C; C A; ...; C A^8] (the bias is not observable without motion); "
                       "N by scipy.linalg.null_space", value=np.zeros((Ob.shape[0], Nb.shape[1])))
        else:
            G = Ob.T @ Ob
            evo, veco = np.linalg.eigh(G)
            Gs, vs = sp.MatrixSymbol("OtO", n_x, n_x), sp.MatrixSymbol("v_O", n_x, 1)
            record.set_values({Gs: sp.Matrix(G), vs: sp.Matrix(veco[:, 0])})
            record.add(f"Frozen at one attitude, the observability matrix O has full rank "
                       f"{d['frozen_rank']}: the smallest eigenvalue of O^T O is positive",
                       sp.Eq(sp.Symbol("lambda_min"), (vs.T * Gs * vs)[0, 0]),
                       "O = [C; C A; ...; C A^8]; the Rayleigh quotient of its unit eigenvector v_O",
                       value=float(evo[0]))
        sc = 1 / np.sqrt(np.diag(gram["W"]))
        Wsc = gram["W"] * np.outer(sc, sc)
        evw, vecw = np.linalg.eigh((Wsc + Wsc.T) / 2)
        Ws, us = sp.MatrixSymbol("W_s", n_x, n_x), sp.MatrixSymbol("u_W", n_x, 1)
        record.set_values({Ws: sp.Matrix(Wsc), us: sp.Matrix(vecw[:, 0])})
        record.add("Over the manoeuvre the LTV observability Gramian is positive definite: the "
                   "smallest eigenvalue of the scaled W_s = S W S is positive",
                   sp.Eq(sp.Symbol("lambda_min"), (us.T * Ws * us)[0, 0]),
                   "W(t0, t1) = int Phi^T C^T C Phi dt ([Ch70] Thm. 5-9), S = diag(W_ii)^(-1/2); "
                   "the Rayleigh quotient of its unit eigenvector u_W", value=gram["scaled_min_eig"])
    return d


def _answer_3e(ctx, record=None):
    P, mods = ctx["P"], ctx["mods"]
    ins = ctx.get("ins") or ins_design(P["omega_ins"], P["zeta_ins"], ins_model=mods["ins"],
                                       record=record)
    return {"K1": ins["K1"], "K2": ins["K2"], "error_poles": ins["error_poles"],
            "P": ins["P"], "decay_rate": ins["decay_rate"], "A_e": ins["A_e"],
            "error_dynamics_depend_on_R": ins["depends_on_R"],
            "ua_identity_error": _ua_identity(mods["ins"]),
            "sampled_spectral_radius": ins["sampled_spectral_radius"],
            "estimator": ["phat_dot = vhat + K1 (z1 - phat)",
                          "vhat_dot = R(t) z2 + g_n + K2 (z1 - phat)"]}


def _answer_3f(ctx, record=None):
    P, M, D, mods = ctx["P"], ctx["M"], ctx["D"], ctx["mods"]
    f = ctx.get("run") or run_estimators(P, M, D, mods=mods)
    keep = ["rmse_position", "rmse_velocity", "max_position_error_outage", "nees", "bias_error",
            "ns_per_step", "backend"]
    out = {k: f[k] for k in keep}
    out.update({"duration": DURATION, "outage": list(OUTAGE), "imu_rate_hz": 1 / H_IMU,
                "gnss_rate_hz": 1 / T_GNSS})
    out["comparison"] = _comparison(out)
    if record is not None:
        _record_3f(record, ctx, out)
    return out, f


def _context(params):
    P, M, D = resolve(params)
    return {"P": P, "M": M, "D": D, "mods": models(M, D)}


def answer(key, params=None, record=None, data=None):
    """The answer to one sub-question (``"3a"`` … ``"3f"``), as :func:`solve` gives it.

    With ``record`` (a :class:`gnc_sym.derivation.Derivation`) the reasoning writes its steps;
    ``data`` (a solved result's ``data``: ``run``) spares 3f its run. Returns ``(answer, params)``.
    """
    ctx = _context(params)
    if key == "3f" and data and data.get("run") is not None:
        ctx["run"] = data["run"]
    ans = _ANSWERS[key](ctx, record=record)
    return (ans[0] if key == "3f" else ans), {**ctx["P"], "M": ctx["M"], "D": ctx["D"]}


_ANSWERS = {"3a": _answer_3a, "3b": _answer_3b, "3c": _answer_3c, "3d": _answer_3d,
            "3e": _answer_3e, "3f": _answer_3f}


def solve(params=None):
    """Answer 3a-3f at the attitude and rates given (``PARAMS``; ``M``, ``D`` as 3x3 matrices)."""
    ctx = _context(params)
    res = Result(params={**ctx["P"], "M": ctx["M"], "D": ctx["D"]})
    for k in ("3a", "3b", "3c", "3d"):
        res[k] = _ANSWERS[k](ctx)
    f = run_estimators(ctx["P"], ctx["M"], ctx["D"], mods=ctx["mods"])
    ctx.update(run=f, ins=f["ins_design"])
    res["3e"] = _answer_3e(ctx)
    res["3f"], _ = _answer_3f(ctx)
    res.data["run"] = f   # the 3f arrays behind the figures (not serialised)
    return res


def _record_ltv(record, model, p):
    """3c/3d: the model's rows, then each non-zero Jacobian entry (A(t), B, C(t), D(t))."""
    record_model(record, model, "The model", "SymPy view of the CasADi model "
                 "(eqs. 27-28, 30, 32 with v_b_dot from (28))")
    model.linearise(params=p, record=record)


def _record_3f(record, ctx, out):
    """3f: the Kalman filter's discretisation (c2d, Van Loan) at the parameters and the run."""
    from gnc_sym.linear import StateSpace, c2d

    P, mods = ctx["P"], ctx["mods"]
    m = mods["ltv_bias"].at(_attitude(P))
    Qc = np.diag([P["q_v"]] * 3 + [P["q_b"]] * 3)
    dsys, Qd = c2d(StateSpace(m["A"], m["B"]), H_IMU, Qc=Qc, G=m["E"], record=record)
    import sympy as sp

    vg, va = sp.symbols("var_gnss var_acc")
    record.set_values({vg: P["var_gnss"], va: P["var_acc"]})
    record.add("Frozen at this attitude, with both measurements at every IMU step (an "
               "illustration of the LTV filter's error dynamics): the measurement covariance",
               sp.Eq(sp.MatrixSymbol("R", 6, 6), sp.diag(*([vg] * 3 + [va] * 3)), evaluate=False),
               "R = diag(var_gnss I_3, var_acc I_3) at the parameters",
               value=np.diag([P["var_gnss"]] * 3 + [P["var_acc"]] * 3))
    record_kalman_error(record, dsys.A, m["C"], Qd,
                        np.diag([P["var_gnss"]] * 3 + [P["var_acc"]] * 3), Gam=dsys.B)
    record.add("KF (3c-3d): a model-based, stochastic estimator with a covariance", None,
               "[F21] Ch. 13", value={"rmse_position": out["rmse_position"]["kf"]
                                      if isinstance(out["rmse_position"], dict) else
                                      out["rmse_position"], "nees": out["nees"]}, prose=True)
    record.add("INS observer (3e): vehicle independent, deterministic, GES by Lyapunov", None,
               "[F21] Ch. 14", value={"max_position_error_outage": out["max_position_error_outage"]},
               prose=True)
    record.add("Compared", None, "the same trajectory, GNSS outage "
               f"{OUTAGE[0]:g}-{OUTAGE[1]:g} s (run results)", value=out["comparison"],
               prose=True)


# --------------------------------------------------------------------------------------------------
# text and report
# --------------------------------------------------------------------------------------------------


# --------------------------------------------------------------------------------------------------
# scenario
# --------------------------------------------------------------------------------------------------

class InsKfScenario:
    """``ins-kf``: the 3f run (truth, LTV KF, INS observer) with figures; bench of the KF step."""

    #: memory per IMU step (truth, filter state and covariance, observer, their copies), --steps
    bytes_per_step = 8192

    def simulate(self, steps=None, out=None, plots=None, force=False, params=None):
        """Run 3f (``steps`` IMU steps, default 300 s), write CSV ``out`` and figures ``plots``."""
        P, M, D = resolve(params)
        duration = DURATION if steps is None else steps * H_IMU
        if out is not None:   # every refusal before the run
            check_output_file(out, force)
        if plots is not None:
            prepare_out_dir(plots, force, create=False)
        outage = OUTAGE if duration > OUTAGE[1] else (duration / 2, 0.7 * duration)
        run = run_estimators(P, M, D, duration=duration, outage=outage)
        if plots is not None:
            prepare_out_dir(plots, force=True)
        if out is not None:
            with atomic_write(out, force=force, newline="") as fh:   # whole or not at all
                w = csv.writer(fh)
                w.writerow(["t"] + [f"true_{n}" for n in nav.POSITION + nav.VELOCITY_B + nav.BIAS][:9]
                           + [f"kf_{n}" for n in nav.POSITION + nav.VELOCITY_B + nav.BIAS]
                           + [f"ins_{n}" for n in nav.POSITION + nav.VELOCITY_N] + ["gnss"])
                X = np.hstack([run["t"][:, None], run["truth"], run["kf_x"], run["ins_x"],
                               run["gnss"][:, None]])
                w.writerows(X.tolist())
        from gnc_sym.derivations.problem3_report import figures

        figs = figures(run, plots, outage) if plots is not None else []
        keep = ["rmse_position", "rmse_velocity", "max_position_error_outage", "nees",
                "bias_error", "ns_per_step", "backend"]
        return {**{k: run[k] for k in keep}, "steps": len(run["t"]), "figures": figs}

    def bench(self, steps=None):
        """KF step as generated C, CasADi VM and a numpy loop; contract dict."""
        return _bench(steps)


def _numpy_kf(s0, W, h, r, Qc, M, D, order=6):
    """Plain numpy per-step LTV KF (independent of the CasADi graph: the exam's block forms)."""
    n = 9
    x, Pm = s0[:n].copy(), s0[n:].reshape(n, n, order="F").copy()
    Mi = np.linalg.inv(M)
    E = np.zeros((n, 6))
    E[3:6, 0:3] = np.eye(3)
    E[6:9, 3:6] = np.eye(3)
    B = np.zeros((n, 6))
    B[3:6, 0:3] = Mi
    for w in W:
        z, u, p, mask = w[0:6], w[6:12], w[12:18], w[18:24]
        R, S = Rzyx(*p[0:3]), Smtrx(p[3:6])
        A = np.zeros((n, n))
        A[0:3, 3:6], A[3:6, 3:6] = R, -Mi @ D
        C = np.zeros((6, n))
        C[0:3, 0:3], C[3:6, 3:6], C[3:6, 6:9] = np.eye(3), S - Mi @ D, np.eye(3)
        Dm = np.zeros((6, 6))
        Dm[3:6, 0:3], Dm[3:6, 3:6] = Mi, -R.T
        for i in range(6):
            hi = C[i]
            Ph = Pm @ hi
            K = mask[i] * Ph / (hi @ Ph + r[i])
            x = x + K * (z[i] - hi @ x - Dm[i] @ u)
            IKH = np.eye(n) - np.outer(K, hi)
            Pm = IKH @ Pm @ IKH.T + r[i] * np.outer(K, K)
            Pm = 0.5 * (Pm + Pm.T)
        Phi, Gam, Qd = (np.array(m) for m in est.discretise(A, B, E, Qc, h, order))
        x = Phi @ x + Gam @ u
        Pm = Phi @ Pm @ Phi.T + Qd
        Pm = 0.5 * (Pm + Pm.T)
    return x, Pm


def _bench(steps=None):
    steps = 30000 if steps is None else int(steps)
    if steps < 1:
        raise ParameterError("steps", "must be >= 1", steps)
    P, M, D = resolve(None)
    mods = models(M, D)
    kf, _o, _i = _filters(P, mods)
    man = nav.manoeuvre(D, U0)
    rng = np.random.default_rng(1)
    x_true0 = np.concatenate([[0.0], np.zeros(3), [U0, 0, 0], BIAS_TRUE])
    V1 = rng.normal(scale=math.sqrt(P["q_v"] / H_IMU), size=(steps, 3))
    tr = simulate(_truth_step(mods["vehicle_bias"], man, H_IMU), x_true0, steps, inputs=V1)
    X = tr.x[:-1, 1:]
    z = np.hstack([X[:, 0:3] + rng.normal(scale=math.sqrt(P["var_gnss"]), size=(steps, 3)),
                   tr.outputs["z2"] + rng.normal(scale=math.sqrt(P["var_acc"]), size=(steps, 3))])
    Th, om, tau = tr.outputs["Theta"], tr.outputs["omega"], tr.outputs["tau"]
    gnss = (np.arange(steps) % 100 == 0).astype(float)
    W = np.hstack([z, tau, np.tile(G_N, (steps, 1)), Th, om, np.repeat(gnss[:, None], 3, 1),
                   np.ones((steps, 3)), X])
    step = _kf_run_step(kf, 9)
    s0 = np.concatenate([np.zeros(3), [U0, 0, 0], np.zeros(3), _P0().ravel(order="F")])
    ns, fin = {}, {}
    for backend in ("c", "vm"):
        if backend == "c":   # build and compile outside the timing (cached by simulate/codegen)
            simulate(step, s0, steps, inputs=W, backend=backend)
        t0 = time.perf_counter()
        res = simulate(step, s0, steps, inputs=W, backend=backend)
        ns["generated_c" if backend == "c" else "casadi_vm"] = 1e9 * (time.perf_counter() - t0) / steps
        fin[backend] = res.x[-1]
    n_np = min(steps, 2000)
    Qc = np.diag([P["q_v"]] * 3 + [P["q_b"]] * 3)
    t0 = time.perf_counter()
    x_np, P_np = _numpy_kf(s0, W[:n_np], H_IMU, kf.r, Qc, M, D)
    ns["numpy_loop"] = 1e9 * (time.perf_counter() - t0) / n_np
    ref = simulate(step, s0, n_np, inputs=W[:n_np], backend="vm").x[-1]
    if not (np.allclose(fin["c"], fin["vm"], rtol=1e-8, atol=1e-9)
            and np.allclose(ref[:9], x_np, rtol=1e-7, atol=1e-8)
            and np.allclose(ref[9:], P_np.ravel(order="F"), rtol=1e-7, atol=1e-12)):
        from gnc_sym.errors import GncError
        raise GncError("bench ins-kf: generated C, CasADi VM and the numpy loop disagree")
    names = nav.POSITION + nav.VELOCITY_B + nav.BIAS
    return {"steps": steps, "dt": H_IMU,
            "final_state": {n: float(v) for n, v in zip(names, fin["c"][:9])},
            "ns_per_step": ns, "numpy_steps": n_np}


SCENARIOS = {"ins-kf": InsKfScenario()}
