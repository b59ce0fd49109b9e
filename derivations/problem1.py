"""Exam Problem 1: ship path-following control system, solved from the models.

Every answer is computed from the CasADi models of :mod:`gnc_sym.models.ship` through the engine;
nothing is typed in, so the same code answers the exam's numbers and any given by ``--set``.

- 1a steady turning rate and radius: the Nomoto model's steady state (ṙ = 0), R = U / r_ss;
- 1b ψ̇ = r, ẏ_e = U ψ: the 6-DOF kinematics reduced by :func:`gnc_sym.symbolic.small_angle`;
- 1c A, b, c by linearising the cross-track model; LQR with Bryson's weights;
- 1d integral action by :func:`gnc_sym.linear.augment_integral` (ERRATA 4–5);
- 1e the LOS cross-track dynamics f(y_e, U) by SymPy from the composed LOS law and model (ERRATA 6);
- 1f PD pole placement by matching the characteristic polynomial symbolically (ERRATA 7–10);
- 1g the block diagram drawn from the composed CasADi Functions;
- 1h a waypoint mission simulated in generated C (ERRATA 11).

References
----------
[F21] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., Wiley 2021:
Ch. 2 (kinematics), Ch. 7 (Nomoto), Ch. 12 (LOS guidance, waypoints), Ch. 15 (PID pole placement,
bandwidth), Ch. 16 (LQR, integral action).
Bryson & Ho, *Applied Optimal Control*, 1975, §5.4 (Bryson's rule for LQR weights).
"""
from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np
import sympy as sp

from gnc_sym.derivation import (agrees_to_first_order, eq, matrix_eq, record_model,
                                same_as_casadi)
from gnc_sym.design import bandwidth, bryson, lqr, match_coefficients, omega_n_from_bandwidth
from gnc_sym.errors import DesignError, ParameterError
from gnc_sym.guidance import los_proportional
from gnc_sym.io import Result, check_ranges, resolve_params
from gnc_sym.linear import StateSpace, augment_integral, is_detectable
from gnc_sym.model import Model, check_value, interconnect
from gnc_sym.models import ship
from gnc_sym.symbolic import small_angle, sympy_str, to_casadi, to_sympy

__all__ = ["PARAMS", "PRINTED", "solve", "resolve", "turning", "reduced_equations", "lqr_design",
           "lqr_integral_design", "los_cross_track", "bandwidth_factor", "pd_design",
           "loop_blocks", "waypoint_mission"]

#: The ``--set`` parameters: name -> (default, domain, unit, doc). A default of None is chosen
#: by :func:`solve` from the other parameters (and reported in ``result["params"]``).
TITLE = "Problem 1 — Ship path-following control system"

PARAMS = {
    "T": (22.0, "positive", "s", "Nomoto time constant"),
    "K": (0.1, "nonzero", "1/s", "Nomoto gain"),
    "U": (10.0, "positive", "m/s", "forward speed"),
    "delta_deg": (10.0, "nonzero", "deg", "rudder angle of 1a"),
    "zeta": (1.0, "positive", "", "relative damping of the heading loop (1f)"),
    "omega_b": (0.3, "positive", "rad/s", "bandwidth of the heading loop (1f)"),
    "Kp_los": (0.01, "positive", "1/m", "LOS gain of 1e (= 1/lookahead)"),
    "y_e_max": (10.0, "positive", "m", "Bryson: largest acceptable cross-track error (1c, 1d)"),
    "delta_max_deg": (35.0, "positive", "deg", "Bryson: largest rudder angle (1c, 1d); rudder "
                                               "limit of the mission (1h)"),
    "z_max": (500.0, "positive", "m s", "Bryson: largest acceptable integral of y_e (1d)"),
    "Delta": (None, "positive", "m", "lookahead distance of 1h (default: from the turning ability)"),
    "R": (None, "positive", "m", "circle-of-acceptance radius of 1h (default: from the turning "
                                 "ability)"),
}

#: Old spellings still accepted by ``--set`` (one name for one thing: ``R`` as in ship-waypoints).
ALIASES = {"R_accept": "R"}

#: Physically sensible magnitudes, checked up front (gnc_sym.io.check_ranges): beyond them the
#: closed forms overflow or lose every digit, so a value there is refused by name.
RANGES = {
    "T": (1e-3, 1e5, "s", "a ship's Nomoto time constant"),
    "K": (1e-6, 1e3, "1/s", "a ship's Nomoto gain"),
    "U": (1e-4, 1e3, "m/s", "a vessel's forward speed"),
    "delta_deg": (1e-6, 1e9, "deg", "a rudder angle; then within the rudder limit"),
    "zeta": (1e-3, 1e3, "", "a relative damping"),
    "omega_b": (1e-6, 1e3, "rad/s", "a heading-loop bandwidth"),
    "Kp_los": (1e-9, 1e3, "1/m", "a LOS gain"),
    "y_e_max": (1e-6, 1e7, "m", "a cross-track error"),
    "delta_max_deg": (1e-6, 90.0, "deg", "a rudder limit"),
    "z_max": (1e-6, 1e10, "m s", "an integral of the cross-track error"),
    "Delta": (1e-3, 1e7, "m", "a lookahead distance"),
    "R": (1e-3, 1e7, "m", "an acceptance radius"),
}

#: The printed solution's values, shown beside the exact ones (ERRATA 7–10). Not used in any
#: computation except to evaluate the printed design's bandwidth.
PRINTED = {"turning_radius": 573.0, "omega_n": 0.47, "Kp": 48.6, "Kd": 196.8, "zeta": 0.1}

_ZETA = sp.Symbol("Zeta")  # ζ in strings: sympify("zeta") is SymPy's zeta function

_EXAM = {k: v[0] for k, v in PARAMS.items() if v[0] is not None}


# --------------------------------------------------------------------------------------------------
# parameters
# --------------------------------------------------------------------------------------------------

def resolve(params=None):
    """Defaults of :data:`PARAMS` with ``params`` applied, each value checked against its domain.

    Parameters whose default is None (``Delta``, ``R``) stay None unless given; ``R_accept`` is
    accepted as the old spelling of ``R``.

    Raises
    ------
    ParameterError
        For an unknown name, a non-number, or a value outside the domain (e.g. ``T <= 0``).
    """
    params = {ALIASES.get(k, k): v for k, v in (params or {}).items()}
    for k in params:
        if k not in PARAMS:
            raise ParameterError(k, f"unknown parameter (known: {', '.join(PARAMS)})")
    fixed = {k: v for k, v in PARAMS.items() if v[0] is not None}
    out = resolve_params(fixed, {k: v for k, v in params.items() if k in fixed})
    for k, (default, domain, *_r) in PARAMS.items():
        if default is None:
            out[k] = None if params.get(k) is None else check_value(k, params[k], domain)
    return check_ranges(out, RANGES)


def _exact(v):
    """A float parameter as an exact SymPy number (0.1 -> 1/10), for the closed forms."""
    return sp.Rational(repr(float(v)))


def _is_exam(p, names):
    return all(math.isclose(p[n], _EXAM[n], rel_tol=0, abs_tol=1e-15) for n in names)


# --------------------------------------------------------------------------------------------------
# 1a
# --------------------------------------------------------------------------------------------------

def _cached(kind, inputs, compute, check):
    """``compute()`` through the verified result cache (:func:`gnc_sym.resultcache.cached`): a
    SymPy result of an earlier run from the same source is used only when ``check`` accepts it
    (a spot check against the CasADi model at fresh random points)."""
    from gnc_sym.resultcache import cached

    return cached(f"problem1.{kind}", inputs, compute, check)


def _steady_rate_formula(record_rhs=None):
    """r_ss in T, K, delta: ``sympy.solve`` of the Nomoto model's r_dot = 0 (SymPy view)."""
    def compute():
        rhs = ship.nomoto().to_sympy()["r"]
        (r_formula,) = sp.solve(sp.Eq(rhs, 0), sp.Symbol("r"))
        return r_formula

    def check(r_formula):   # the CasADi model's r_dot vanishes at r = r_formula
        m = ship.nomoto()
        r_ca = to_casadi(r_formula, {n: m.sym(n) for n in ("T", "K", "delta")})
        return same_as_casadi(sp.Integer(0), ca.substitute(m.dot("r"), m.sym("r"), r_ca),
                              seed=None)

    return _cached("steady_rate_formula", None, compute, check)


def turning(T, K, U, delta, record=None):
    """Steady turning rate and radius of the Nomoto ship ([F21] §7.2; exam 1a, ERRATA 2).

    r_ss solves ṙ = (K δ − r)/T = 0 (numerically by :meth:`Model.steady_state`, and symbolically
    by ``sympy.solve`` of the translated model): r_ss = K δ; R = U / |r_ss| = U / |K δ|.

    Parameters
    ----------
    T, K, U : float
        Nomoto time constant (s), gain (1/s) and speed (m/s).
    delta : float
        Rudder angle (rad).

    Returns
    -------
    dict
        ``turning_rate`` (rad/s), ``turning_radius`` (m), ``turning_rate_formula`` and
        ``turning_radius_formula`` (SymPy, in T, K, U, delta).
    """
    m = ship.nomoto()
    r_ss = float(m.steady_state([delta], p={"T": T, "K": K})[0])
    r = sp.Symbol("r")
    r_formula = _steady_rate_formula()
    R = U / abs(r_ss) if r_ss != 0 else math.inf
    if record is not None and math.isfinite(R):
        _record_turning(record, m.to_sympy()["r"], r, r_formula,
                        {"T": T, "K": K, "U": U, "delta": delta}, r_ss, R)
    if not (math.isfinite(r_ss) and math.isfinite(R) and R > 0):
        # a zero rudder angle, or a time constant so extreme that r_ss = Kδ is lost in rounding
        name, val = (("delta_deg", math.degrees(delta)) if abs(delta) < 1e-12
                     else ("K", K) if abs(K * delta) < 1e-300 else ("T", T))
        raise ParameterError(name, f"gives no finite steady turn (r_ss = {r_ss:g} rad/s with "
                             f"T = {T:g} s, K = {K:g} 1/s, U = {U:g} m/s)", val)
    return {"turning_rate": r_ss, "turning_radius": R,
            "turning_rate_formula": r_formula,
            "turning_radius_formula": sp.Symbol("U") / sp.Abs(r_formula)}


def _record_turning(record, rhs, r, r_formula, values, r_ss, R):
    """The steps of 1a: the model, its steady state, the circle."""
    Rs, Us, r_dot = sp.Symbol("R"), sp.Symbol("U"), sp.Symbol("r_dot")
    record.set_values(values)
    record.add("The Nomoto model of the ship's yaw rate", sp.Eq(r_dot, rhs),
               "SymPy view of the CasADi model, T r_dot + r = K delta ([F21] §7.2)",
               follows="model", model=ship.nomoto().dot("r"))
    record.add("In a steady turn the yaw rate is constant", sp.Eq(0, rhs), "steady state: r_dot = 0",
               follows="simplify")
    record.add("Solve for the steady yaw rate", sp.Eq(r, r_formula), "linear in r",
               follows="solve", value=r_ss)
    record.add("A circle flown at speed U with yaw rate r has the radius", sp.Eq(Rs, Us / sp.Abs(r)),
               "kinematics of a circle: U = R |r| (a premise)", prose=True)
    record.add("Substitute the steady yaw rate", sp.Eq(Rs, Us / sp.Abs(r_formula)),
               "substitution", follows="substitution", subs={r: r_formula}, value=R)


# --------------------------------------------------------------------------------------------------
# 1b
# --------------------------------------------------------------------------------------------------

def reduced_equations(record=None):
    """ψ̇ = r and ẏ_e = U ψ from the 6-DOF kinematics η̇ = J_Θ(η) ν ([F21] eq. 2.40; exam 1b).

    The path is the North axis (χ_p = 0), so y_e = E and ẏ_e = Ė. Both rows are reduced by
    :func:`gnc_sym.symbolic.small_angle`: small φ, θ, ψ; v = w = 0, u = U for Ė; small φ, θ and
    q = 0 for ψ̇ (ERRATA 1 corrects the printed Ė row).

    Returns
    -------
    dict
        ``psi_dot``, ``y_e_dot`` (SymPy), ``assumptions`` (list of str, without duplicates),
        ``full`` (the unreduced SymPy rows Ė and ψ̇).
    """
    if record is None:
        return _cached("reduced_equations", None, lambda: _reduced_equations(None),
                       _check_reduced_equations)
    return _reduced_equations(record)


def _check_reduced_equations(v):
    """The full rows are the model's E_dot and psi_dot; the reduced rows agree with them to first
    order in the small angles (v = w = q = 0, u = U)."""
    m = ship.kinematics_6dof()
    E_dot, psi_dot = m.dot("E"), m.dot("psi")
    return (same_as_casadi(sp.Matrix([v["full"]["E_dot"], v["full"]["psi_dot"]]),
                           ca.vertcat(E_dot, psi_dot), seed=None)
            and agrees_to_first_order(v["y_e_dot"], E_dot, ["phi", "theta", "psi"],
                                      at={"v": 0.0, "w": 0.0, "u": "U"})
            and agrees_to_first_order(v["psi_dot"], psi_dot, ["phi", "theta"], at={"q": 0.0}))


def _reduced_equations(record=None):
    """The derivation of :func:`reduced_equations`."""
    m = ship.kinematics_6dof()
    E_dot, psi_dot = m.dot("E"), m.dot("psi")
    U = sp.Symbol("U")
    if record is not None:
        record.add("The path is the North axis (chi_p = 0): the cross-track error is the East "
                   "position", sp.Eq(sp.Symbol("y_e_dot"), sp.Symbol("E_dot")),
                   "2-D frame with x North, y East; a straight line along x (a premise)",
                   prose=True)
    y_dot, a1 = small_angle(E_dot, ["phi", "theta", "psi"], zero=["v", "w"], subs={"u": U},
                            record=record, name="E_dot")
    p_dot, a2 = small_angle(psi_dot, ["phi", "theta"], zero=["q"], record=record,
                            name="psi_dot")
    assumptions = []
    for a in ["path along the x (North) axis: chi_p = 0, so y_e = E and y_e_dot = E_dot",
              "straight line at constant speed: U = constant", *a1, *a2,
              "theta != ±90 deg (Euler-angle singularity of T_Theta)"]:
        if a not in assumptions:
            assumptions.append(a)
    return {"assumptions": assumptions, "psi_dot": p_dot, "y_e_dot": y_dot,
            "full": {"E_dot": to_sympy(E_dot), "psi_dot": to_sympy(psi_dot)}}


# --------------------------------------------------------------------------------------------------
# 1c, 1d
# --------------------------------------------------------------------------------------------------

def _cross_track_linear(T, K, U, record=None):
    """Linearisation of the cross-track model at y_e = ψ = r = 0, δ = 0, χ_p = 0."""
    m = ship.cross_track()
    if record is not None:
        record_model(record, m, "The cross-track model",
                     "SymPy view of the CasADi model (ship.cross_track, [F21] Ch. 12)")
    sys = m.linearise(p={"T": T, "K": K, "U": U, "chi_p": 0.0}, record=record)
    c = sys.output("y_e")[0]
    # the same matrices in symbols, from the CasADi Jacobians (for the report)
    A, B, _, _ = m.jacobians()
    z = ca.vertcat(m.x, m.u, m.sym("chi_p"))
    A0, B0 = (ca.substitute(M, z, ca.DM.zeros(z.shape[0])) for M in (A, B))
    sym = {"A": to_sympy(A0), "b": to_sympy(B0)}
    return sys, c, sym


def lqr_design(T, K, U, y_e_max, delta_max, record=None):
    """LQR for the cross-track model with Bryson's weights ([F21] Ch. 16; exam 1c, ERRATA 3).

    ẋ = A x + b δ, y_e = cᵀ x, x = [y_e, ψ, r] (linearised cross-track model); minimise
    ∫ q y_e² + R δ² dt with Bryson's rule q = 1/y_e,max², R = 1/δ_max², i.e. the state weight
    Q = c q cᵀ = diag(q, 0, 0) (PSD; fine because (A, cᵀ) is observable). The law is
    δ = −K x, K = R⁻¹ bᵀ P with P the stabilising solution of
    P A + Aᵀ P − P b R⁻¹ bᵀ P + c q cᵀ = 0.

    Returns
    -------
    dict
        ``states``, ``A``, ``b``, ``c``, ``q``, ``Q``, ``R``, ``K``, ``P``, ``poles``,
        ``observable`` ((A, cᵀ)), ``riccati_residual`` (max |.| of the ARE), ``symbolic``.
    """
    sys, c, sym = _cross_track_linear(T, K, U, record=record)
    w = bryson({"y_e": y_e_max, "delta": delta_max}, record=record)
    q, R = w[0, 0], w[1, 1]
    Q = q * np.outer(c, c)
    if record is not None:
        cm, qs = sp.MatrixSymbol("c", len(c), 1), sp.Symbol("q")
        record.set_values({cm: sp.Matrix(c), qs: q})
        record.add("The state weight weights the output y_e = c^T x only",
                   sp.Eq(sp.MatrixSymbol("Q", len(c), len(c)), qs * cm * cm.T, evaluate=False),
                   "Q = c q c^T with q Bryson's weight on y_e (PSD; (A, c^T) is observable, "
                   "ERRATA 3)", value=Q)
    Kg, P, E = lqr(sys.A, sys.B, Q, [[R]], record=record, cache=True)   # S verified on load
    b = sys.B[:, 0]
    res = P @ sys.A + sys.A.T @ P - np.outer(P @ b, b @ P) / R + Q
    obs = StateSpace(sys.A, sys.B, c).is_observable()
    return {"states": sys.state_names, "A": sys.A, "b": b, "c": c, "q": q, "Q": Q, "R": R,
            "K": Kg[0], "P": P, "poles": E, "observable": bool(obs),
            "riccati_residual": float(np.abs(res).max()), "symbolic": sym}


def lqr_integral_design(T, K, U, y_e_max, delta_max, z_max, record=None):
    """LQR with integral action: x_a = [z, y_e, ψ, r], ż = y_e ([F21] §16; exam 1d, ERRATA 4–5).

    A_a = [[0, cᵀ], [0, A]], b_a = [0; b] (4×1), c_a = [0, 1, 0, 0]ᵀ, by
    :func:`gnc_sym.linear.augment_integral`. Bryson's weights Q_a = diag(1/z_max², 1/y_e,max², 0, 0),
    R = 1/δ_max². Weighting only c_a (Q_a = c_a q c_aᵀ) is refused: the integrator mode at s = 0
    is then not detectable (PBH rank 3 < 4, ERRATA 5), so no stabilising ARE solution exists.

    Returns
    -------
    dict
        ``states``, ``A``, ``b``, ``c``, ``Q``, ``R``, ``K``, ``P``, ``poles``, and
        ``c_a_only`` (``refused``: the DesignError message, ``detectable``: the PBH test of
        :func:`gnc_sym.linear.is_detectable`, ``pbh_rank_at_0``).
    """
    sys, _, _ = _cross_track_linear(T, K, U, record=record)
    aug = augment_integral(sys, "y_e", name="z")
    ca_ = aug.output("y_e")[0]
    w = bryson({"z": z_max, "y_e": y_e_max, "delta": delta_max}, record=record)
    R = w[2, 2]
    Q = np.diag([w[0, 0], w[1, 1], 0.0, 0.0])
    if record is not None:
        n_x = sys.A.shape[0]
        As_, bs_, cs_ = (sp.MatrixSymbol(k, *sh) for k, sh in
                         (("A", (n_x, n_x)), ("b", (n_x, 1)), ("c", (1, n_x))))
        record.set_values({As_: sp.Matrix(sys.A), bs_: sp.Matrix(sys.B),
                           cs_: sp.Matrix(np.atleast_2d(sys.C[sys.output_names.index("y_e")]))})
        just = ("A_a = [[0, c^T], [0, A]], b_a = [0; b] (gnc_sym.linear.augment_integral; "
                "ERRATA 4), c the y_e row of C")
        record.add("Integral action: the state z with z_dot = y_e is added in front: A_a",
                   sp.Eq(sp.MatrixSymbol("A_a", n_x + 1, n_x + 1), sp.BlockMatrix(
                       [[sp.ZeroMatrix(1, 1), cs_], [sp.ZeroMatrix(n_x, 1), As_]]),
                       evaluate=False), just, value=aug.A)
        record.add("and b_a", sp.Eq(sp.MatrixSymbol("b_a", n_x + 1, 1), sp.BlockMatrix(
                       [[sp.ZeroMatrix(1, 1)], [bs_]]), evaluate=False), just, value=aug.B)
        zm, ym = sp.Symbol("z_max", positive=True), sp.Symbol("y_e_max", positive=True)
        record.add("The state weight weights z and y_e (weighting c_a alone is not detectable)",
                   sp.Eq(sp.MatrixSymbol("Q_a", 4, 4), sp.diag(1 / zm ** 2, 1 / ym ** 2, 0, 0),
                         evaluate=False),
                   "Bryson's weights on z and y_e; ERRATA 5: PBH rank 3 < 4 at s = 0 with "
                   "Q_a = c_a q c_a^T", value=Q)
    Kg, P, E = lqr(aug.A, aug.B, Q, [[R]], record=record, cache=True)   # S verified on load
    q = 1.0 / y_e_max**2
    Qbad = q * np.outer(ca_, ca_)
    try:
        lqr(aug.A, aug.B, Qbad, [[R]])
        refused = None
    except DesignError as err:
        refused = str(err)
    Cq = np.sqrt(q) * ca_[None, :]   # Q_a = Cqᵀ Cq
    # the verdict is the engine's PBH test (lqr refuses by the same test); the number behind it
    # is the rank of the PBH matrix [sI − A_a; Cq] at the integrator's s = 0
    detectable = is_detectable(aug.A, Cq)
    rank0 = int(np.linalg.matrix_rank(np.vstack([-aug.A, Cq])))
    return {"states": aug.state_names, "A": aug.A, "b": aug.B[:, 0], "c": ca_, "Q": Q, "R": R,
            "K": Kg[0], "P": P, "poles": E,
            "c_a_only": {"Q": Qbad, "refused": refused, "detectable": detectable,
                         "pbh_rank_at_0": rank0}}


# --------------------------------------------------------------------------------------------------
# 1e
# --------------------------------------------------------------------------------------------------

def los_cross_track(record=None, values=None):
    """Cross-track dynamics under proportional LOS, by SymPy ([F21] Ch. 12; exam 1e, ERRATA 6).

    Compose ψ_d = atan(−K_p y_e) with ẏ_e = U sin(ψ − χ_p) (cross-track model, χ_p = 0) and set
    ψ = ψ_d; translate to SymPy; simplify with sin(atan x) = x/√(1 + x²):

    f(y_e, U) = −U K_p y_e / √(1 + K_p² y_e²),   f = 0 ⇔ y_e = 0,   ẏ_e ≈ −U K_p y_e,

    exponentially stable iff U K_p > 0. The nonlinear system is GAS (V = y_e²/2,
    V̇ = y_e f < 0) and locally ES but not GES, since |f| < U (ERRATA 6).

    Returns
    -------
    dict
        ``f``, ``equilibrium`` (number), ``linearised`` (``a*y_e``), ``exponentially_stable_if``
        (str), ``a`` (∂f/∂y_e at 0), ``V_dot``, ``f_limit`` (lim f as y_e → ∞), ``steps``.
    """
    if record is None:
        return _cached("los_cross_track", None, lambda: _los_cross_track(None),
                       _check_los_cross_track)
    return _los_cross_track(record, values)


def _los_casadi():
    """(cross-track model, Kp, psi_d, f): the LOS law composed with the model in CasADi."""
    m = ship.cross_track()
    Kp = ca.SX.sym("Kp")
    psi_d = los_proportional(m.sym("y_e"), Kp)
    f_ca = ca.substitute(m.dot("y_e"), ca.vertcat(m.sym("psi"), m.sym("chi_p")),
                         ca.vertcat(psi_d, 0))
    return m, Kp, psi_d, f_ca


def _check_los_cross_track(v):
    """Every expression of 1e against the composed CasADi model: f, the law, a = df/dy_e at the
    equilibrium, V_dot = y_e f, the linearisation, f(equilibrium) = 0, f at y_e = 1e12/Kp."""
    m, Kp, psi_d, f_ca = _los_casadi()
    y = m.sym("y_e")
    a_ca = ca.substitute(ca.jacobian(f_ca, y), y, v["equilibrium"])
    pairs = ((v["f"], f_ca), (v["composed"], f_ca), (v["psi_d"], psi_d), (v["a"], a_ca),
             (v["V_dot"], y * f_ca), (v["linearised"], a_ca * (y - v["equilibrium"])),
             (sp.Integer(0), ca.substitute(f_ca, y, v["equilibrium"])),
             (v["f_limit"], ca.substitute(f_ca, y, 1e12 / Kp)))
    return same_as_casadi(sp.Matrix([e for e, _ in pairs]), ca.vertcat(*[c for _, c in pairs]),
                          seed=None)


def _los_cross_track(record=None, values=None):
    """The derivation of :func:`los_cross_track`."""
    m, Kp, psi_d, f_ca = _los_casadi()
    raw = to_sympy(f_ca)
    y, U, Kps = sp.Symbol("y_e"), sp.Symbol("U"), sp.Symbol("Kp")
    x = sp.Wild("x")
    f = raw.replace(sp.sin(sp.atan(x)), x / sp.sqrt(1 + x**2))
    f = sp.simplify(f)
    eq = sp.solve(sp.Eq(f, 0), y)
    if len(eq) != 1:
        raise DesignError(f"1e: expected one equilibrium of f, got {eq}")
    y0 = eq[0]
    a = sp.simplify(sp.diff(f, y).subs(y, y0))
    cond = sp.simplify(-a > 0)  # ẏ_e = a y_e exponentially stable iff a < 0
    cond_str = sympy_str(cond)
    V_dot = sp.simplify(y * f)
    if record is not None:
        _record_los(record, m, raw, f, y0, a, V_dot, psi_d, values)
    lim = sp.limit(f.subs({U: sp.Symbol("U", positive=True), Kps: sp.Symbol("Kp", positive=True)}),
                   y, sp.oo)
    lim = lim.subs({sp.Symbol("U", positive=True): U, sp.Symbol("Kp", positive=True): Kps})
    return {"f": f, "equilibrium": float(y0), "linearised": sp.expand(a * (y - y0)),
            "exponentially_stable_if": cond_str, "a": a, "V_dot": V_dot, "f_limit": lim,
            "composed": raw, "psi_d": to_sympy(psi_d)}


def _record_los(record, m, raw, f, y0, a, V_dot, psi_d, values=None):
    """The steps of 1e: the LOS law in the cross-track model, its equilibrium and linearisation."""
    y, U, Kp = sp.Symbol("y_e"), sp.Symbol("U"), sp.Symbol("Kp")
    if values:
        record.set_values(values)
    yd, psd = sp.Symbol("y_e_dot"), sp.Symbol("psi_d")
    kin = record.add("The cross-track kinematics", sp.Eq(yd, to_sympy(m.dot("y_e"))),
                     "SymPy view of the CasADi model (eq. 6 with chi_p = 0)", follows="model",
                     model=m.dot("y_e"))
    law = record.add("The LOS guidance law", sp.Eq(psd, to_sympy(psi_d)), "eq. (7), K_p > 0 "
                     "(gnc_sym.guidance.los_proportional)", follows="model", model=psi_d)
    first = record.add("Set psi = psi_d (and chi_p = 0)", sp.Eq(yd, raw), "perfect heading control",
                       follows="substitution", subs={"psi": law.equation.rhs, "chi_p": 0},
                       ref=kin)
    record.add("Use sin(atan x) = x / sqrt(1 + x^2)", sp.Eq(yd, f), "trigonometric identity "
               "(the exam's hint)", follows="simplify", ref=first)
    record.add("An equilibrium has y_e_dot = f(y_e, U) = 0", sp.Eq(0, f), "definition",
               follows="simplify")
    record.add("Solve f = 0: the equilibrium", sp.Eq(y, y0), "the numerator U K_p y_e vanishes "
               "only at y_e = 0", follows="solve", value=float(y0))
    fp = record.add("The slope of f", sp.Eq(sp.Symbol("a"), sp.diff(f, y)), "a = df/dy_e",
                    follows="derivative", subs={y: 1}, ref=first)
    lin = record.add("Linearise about y_e = 0: the slope of f there", sp.Eq(sp.Symbol("a"), a),
                     "a = df/dy_e at y_e = 0", follows="substitution", subs={y: y0}, ref=fp)
    record.add("The linearised cross-track dynamics", sp.Eq(yd, a * y),
               "first-order Taylor expansion about the equilibrium", follows="series",
               small=(y,), order=1, ref=first)
    rate = float(a.subs(values)) if values else None
    record.add("Exponentially stable iff the slope is negative", sp.Eq(sp.Symbol("a"), -U * Kp),
               "linear theory: y_e(t) = exp(a t) y_e(0); so U K_p > 0, i.e. U > 0 and K_p > 0",
               follows="simplify", ref=lin, value=rate)
    record.add("The Lyapunov function V = y_e^2/2", sp.Eq(sp.Symbol("V"), y ** 2 / 2),
               "the candidate", prose=True)
    record.add("Lyapunov: V = y_e^2/2 has V_dot = y_e f < 0 for y_e != 0",
               sp.Eq(sp.Symbol("V_dot"), V_dot), "Khalil Thm. 4.2: GAS; not GES since |f| < U "
               "(ERRATA 6); V_dot = dV/dy_e f", follows="derivative", subs={y: f})


# --------------------------------------------------------------------------------------------------
# 1f
# --------------------------------------------------------------------------------------------------

def bandwidth_factor(zeta):
    """ω_b/ω_n of ω_n²/(s² + 2ζω_n s + ω_n²) at |H(jω_b)| = 1/√2, solved by SymPy.

    With x = (ω/ω_n)², |H|² = 1/((1 − x)² + 4ζ²x) = 1/2 gives x² − (2 − 4ζ²) x − 1 = 0, whose
    positive root is x = 1 − 2ζ² + √(4ζ⁴ − 4ζ² + 2); ω_b = ω_n √x ([F21] §15.3; ERRATA 9–10).

    Parameters
    ----------
    zeta : sympy.Expr or number

    Returns
    -------
    sympy.Expr
        √x (exact when ``zeta`` is exact).
    """
    z = sp.Symbol("zeta", positive=True)
    return sp.sqrt(sp.simplify(_bandwidth_root().subs(z, sp.sympify(zeta))))


@functools.lru_cache(maxsize=None)
def _bandwidth_root():
    """The positive root x(ζ) of x² − (2 − 4ζ²) x − 1 = 0 (ζ a positive SymPy symbol), solved once."""
    xs = sp.Symbol("x")
    z = sp.Symbol("zeta", positive=True)
    # the quadratic's closed-form roots (sympy.roots: the same result as sympy.solve, 40x faster)
    roots = list(sp.roots(sp.Poly((1 - xs)**2 + 4 * z**2 * xs - 2, xs)))
    # one positive root for every zeta > 0 (the product of the roots is −1)
    (root,) = [r for r in roots if not r.could_extract_minus_sign()] or roots[:1]
    return root


def _heading_loop():
    """The PD heading loop around ψ̇ = r, T ṙ + r = K δ (exam 1f), as SX for the derivation.

    :func:`gnc_sym.models.ship.heading_loop` (the one PD + Nomoto loop, composed by signal name;
    unsaturated, so the Jacobians are those of δ = −Kp (ψ − ψ_d) − Kd r). Returns
    (x, psi_d, gains, params, xdot, delta) as SX expressions of that Model.
    """
    m = ship.heading_loop()
    return (m.x, m.sym("psi_d"), ca.vertcat(m.sym("Kp"), m.sym("Kd")),
            ca.vertcat(m.sym("T"), m.sym("K")), m.f_expl_expr, m.signal("delta"))


def pd_design(T, K, zeta, omega_b, record=None):
    """PD heading autopilot by pole placement, matched symbolically ([F21] §15.3; exam 1f).

    Closed loop of T ṙ + r = K δ, ψ̇ = r, δ = −K_p (ψ − ψ_d) − K_d r (from the CasADi model,
    translated to SymPy):

    .. math::
        \\frac{\\psi}{\\psi_d} = \\frac{K K_p/T}{s^2 + \\frac{1 + K K_d}{T} s + \\frac{K K_p}{T}}
        \\qquad (\\text{ERRATA 7: numerator } K K_p/T)

    Matching the denominator with s² + 2ζω_n s + ω_n² (``sympy.solve`` of the coefficient
    equations) gives K_p = T ω_n²/K, K_d = (2ζω_n T − 1)/K, with ω_n = ω_b/√x from
    :func:`bandwidth_factor`. The numeric design is :func:`gnc_sym.models.ship.nomoto_pd_gains`
    (the one the simulations use); the exact values derived here must agree with it. The
    designed loop's bandwidth is then found numerically where |H(jω)| = 1/√2
    (:func:`gnc_sym.design.bandwidth`).

    Raises
    ------
    DesignError
        When the design needs a negative gain: K·K_d < 0 ⇔ 2ζω_n T < 1 (e.g. ζ = 0.1 for the
        exam's ship, ERRATA 8), naming zeta (from :func:`~gnc_sym.models.ship.nomoto_pd_gains`).

    Returns
    -------
    dict
        ``omega_n``, ``Kp``, ``Kd``, ``bandwidth`` (floats); ``exact`` (SymPy numbers);
        ``formulas`` (SymPy, in T, K, zeta, omega_n, omega_b); ``char_poly``, ``transfer``.
    """
    # the numeric design refuses an unrealisable one (naming zeta) before the exact algebra
    wn_n = float(omega_n_from_bandwidth(zeta, omega_b))
    Kp_n, Kd_n = ship.nomoto_pd_gains(T, K, zeta, wn_n)
    if record is None:
        return _cached("pd_design", {"T": T, "K": K, "zeta": zeta, "omega_b": omega_b},
                       lambda: _pd_design(T, K, zeta, omega_b),
                       lambda v: _check_pd_design(v, T, K, zeta, omega_b, Kp_n, Kd_n, wn_n))
    return _pd_design(T, K, zeta, omega_b, record)


def _heading_AB():
    """(A, B, gains, params): the heading loop's Jacobians A = d xdot / d x and
    B = d xdot / d psi_d (SX in T, K, Kp, Kd), with its gain and parameter vectors."""
    x, psi_d, g, p, xdot, _ = _heading_loop()
    return ca.jacobian(xdot, x), ca.jacobian(xdot, psi_d), g, p


def _heading_loop_numeric():
    """The heading loop's CasADi Jacobians A(T, K, Kp, Kd), B (d xdot / d psi_d) as a Function."""
    A, B, g, p = _heading_AB()
    return ca.Function("heading_AB", [p, g], [A, B])


def _is_minus_3db(H, bw):
    """|H(j bw)| = |H(0)|/√2 to 1e-9, H a callable of the complex s: bw is the −3.01 dB
    frequency."""
    return math.isclose(abs(H(1j * bw)), abs(H(0.0)) / math.sqrt(2), rel_tol=1e-9)


def _check_pd_design(v, T, K, zeta, omega_b, Kp_n, Kd_n, wn_n):
    """1f against the CasADi heading loop: the numbers are the numeric design's and the exact
    values' floats; with the formulas for Kp, Kd the loop's A has trace -2 zeta omega_n and
    determinant omega_n^2; char_poly = det(sI - A) and transfer = C (sI - A)^-1 B at random
    points; |H(j bandwidth)| = |H(0)|/sqrt(2) with the loop's own A, B."""
    if not (all(float(v["exact"][k]) == v[k] for k in ("omega_n", "Kp", "Kd"))
            and math.isclose(v["omega_n"], wn_n, rel_tol=1e-12)
            and math.isclose(v["Kp"], Kp_n, rel_tol=1e-12)
            and math.isclose(v["Kd"], Kd_n, rel_tol=1e-12,
                             abs_tol=1e-12 * (2 * zeta * wn_n * T + 1) / abs(K))):
        return False
    A, B, g, p = _heading_AB()
    S = {"T": p[0], "K": p[1], **{n: ca.SX.sym(n) for n in ("zeta", "omega_n", "s")}}
    gains = ca.vertcat(*[to_casadi(v["formulas"][k], S) for k in ("Kp", "Kd")])
    A_f = ca.substitute(A, g, gains)
    sI_A = S["s"] * ca.SX.eye(2) - A
    zs, wns = sp.Symbol("zeta"), sp.Symbol("omega_n")
    if not same_as_casadi(sp.Matrix([-2 * zs * wns, wns ** 2, v["char_poly"], v["transfer"]]),
                          ca.vertcat(ca.trace(A_f), ca.det(A_f), ca.det(sI_A),
                                     ca.solve(sI_A, B)[0]), seed=None):
        return False
    rng = np.random.default_rng()
    for z0, wb0 in rng.uniform(0.3, 2.0, size=(5, 2)):   # omega_b is the -3.01 dB frequency
        w0 = float(v["formulas"]["omega_n"].subs({zs: z0, sp.Symbol("omega_b"): wb0}))
        h = w0 ** 2 / abs(complex(-wb0 ** 2, 2 * z0 * w0 * wb0) + w0 ** 2)
        if not math.isclose(h, 1 / math.sqrt(2), rel_tol=1e-9):
            return False
    return _bandwidth_ok(v["bandwidth"], T, K, v["Kp"], v["Kd"])


def _bandwidth_ok(bw, T, K, Kp, Kd):
    """|H(j bw)| = |H(0)|/sqrt(2) for the CasADi heading loop with these numbers."""
    A, B = (np.array(M, dtype=float) for M in _heading_loop_numeric()([T, K], [Kp, Kd]))

    return _is_minus_3db(lambda s: np.linalg.solve(s * np.eye(2) - A, B)[0, 0], bw)


def _pd_design(T, K, zeta, omega_b, record=None):
    """The derivation of :func:`pd_design`."""
    sym = _pd_symbolic()
    s, wn, z = sp.symbols("s omega_n zeta")
    Ts, Ks, Kps, Kds, wb = sp.symbols("T K Kp Kd omega_b")
    Kp_f, Kd_f, wn_f, H = sym["Kp"], sym["Kd"], sym["omega_n"], sym["transfer"]
    # the numeric design refuses an unrealisable one (naming zeta) before the exact algebra
    wn_n = float(omega_n_from_bandwidth(zeta, omega_b))
    Kp_n, Kd_n = ship.nomoto_pd_gains(T, K, zeta, wn_n)
    ex = {Ts: _exact(T), Ks: _exact(K), z: _exact(zeta), wb: _exact(omega_b)}
    wn_e = sp.simplify(wn_f.subs(ex))
    Kp_e = sp.simplify(Kp_f.subs(ex).subs(wn, wn_e))
    Kd_e = sp.simplify(Kd_f.subs(ex).subs(wn, wn_e))
    wn_v, Kp_v, Kd_v = float(wn_e), float(Kp_e), float(Kd_e)
    if not math.isclose(wn_v, wn_n, rel_tol=1e-12):
        raise DesignError("1f: SymPy's bandwidth solution disagrees with design.omega_n_from_bandwidth")
    # K_d = (2ζω_nT − 1)/K cancels near 2ζω_nT = 1: compare on the scale of its two terms
    scale = (2 * zeta * wn_n * T + 1) / abs(K)
    if not (math.isclose(Kp_v, Kp_n, rel_tol=1e-12)
            and math.isclose(Kd_v, Kd_n, rel_tol=1e-12, abs_tol=1e-12 * scale)):
        raise DesignError(f"1f: the symbolic design (Kp = {Kp_v!r}, Kd = {Kd_v!r}) disagrees with "
                          f"ship.nomoto_pd_gains ({Kp_n!r}, {Kd_n!r})")
    bw = _loop_bandwidth(H, {Ts: T, Ks: K, Kps: Kp_v, Kds: Kd_v})
    if record is not None:
        _record_pd(record, {Ts: T, Ks: K, z: zeta, wb: omega_b}, wn_v, Kp_v, Kd_v, bw)
    return {"omega_n": wn_v, "Kp": Kp_v, "Kd": Kd_v, "bandwidth": bw,
            "exact": {"omega_n": wn_e, "Kp": Kp_e, "Kd": Kd_e},
            "formulas": {"omega_n": wn_f, "Kp": Kp_f, "Kd": Kd_f},
            "char_poly": sym["char_poly"], "transfer": H}


@functools.lru_cache(maxsize=None)
def _pd_symbolic():
    """The parameter-free part of :func:`pd_design`, derived once per process.

    From the CasADi heading loop: the characteristic polynomial, ψ/ψ_d(s), K_p and K_d solved
    from the coefficient match (in T, K, ζ, ω_n) and ω_n(ζ, ω_b) from the bandwidth condition.
    """
    A, B = (to_sympy(M) for M in _heading_AB()[:2])
    s, wn, z = sp.symbols("s omega_n zeta")
    Ts, Ks, Kps, Kds, wb = sp.symbols("T K Kp Kd omega_b")
    Cm = sp.Matrix([[1, 0]])  # ψ
    M = s * sp.eye(2) - A
    char = sp.Poly(sp.expand(M.det() * Ts), s)
    char = sp.Poly(sp.expand(char.as_expr() / char.LC()), s)
    H = sp.simplify((Cm * M.adjugate() * B)[0, 0] / M.det())
    target = sp.Poly(s**2 + 2 * z * wn * s + wn**2, s)
    sol = sp.solve([sp.Eq(a, b) for a, b in zip(char.all_coeffs(), target.all_coeffs())],
                   [Kps, Kds], dict=True)
    if len(sol) != 1:
        raise DesignError(f"1f: the coefficient equations have {len(sol)} solutions")
    Kp_f, Kd_f = sp.simplify(sol[0][Kps]), sp.simplify(sol[0][Kds])
    wn_f = wb / bandwidth_factor(z)
    return {"Kp": Kp_f, "Kd": Kd_f, "omega_n": wn_f, "char_poly": char.as_expr(),
            "transfer": H}


def _record_pd(record, values, wn_v, Kp_v, Kd_v, bw):
    """The steps of 1f: the loop from the model, the coefficient match, ω_n from ω_b, the gains."""
    x, psi_d, g, p, xdot, delta = _heading_loop()
    s, wn, z = sp.symbols("s omega_n zeta")
    Ts, Ks, Kps, Kds, wb = sp.symbols("T K Kp Kd omega_b")
    record.set_values({**values, wn: wn_v})
    law = to_sympy(delta)
    wrap = {fl: 0 for fl in law.atoms(sp.floor)}
    dl = sp.Symbol("delta")
    record.add("The PD law in the Nomoto model", sp.Eq(dl, law),
               "delta = -Kp ssa(psi - psi_d) - Kd r, r_d = 0 (set-point control)",
               follows="model", model=delta)
    if wrap:
        record.add("Near the set point (|psi - psi_d| < pi) the angle wrapping ssa is the identity",
                   sp.Eq(dl, law.subs(wrap)), "ssa(x) = x for |x| < pi", follows="substitution",
                   subs=wrap)
    names = [str(v) for v in ca.vertsplit(x)]
    for n, e_ca in zip(names, ca.vertsplit(xdot)):
        e = to_sympy(e_ca)
        record.add(f"The closed loop: {n}_dot", sp.Eq(sp.Symbol(f"{n}_dot"), e.subs(
            {fl: 0 for fl in e.atoms(sp.floor)})),
                   "SymPy view of the composed CasADi loop (ship.heading_loop), |psi - psi_d| < pi"
                   " (checked against it where ssa is the identity)", follows="model", model=e_ca)
    A = to_sympy(ca.jacobian(xdot, x))
    B = to_sympy(ca.jacobian(xdot, psi_d))
    M = s * sp.eye(2) - A
    H = sp.simplify((sp.Matrix([[1, 0]]) * M.adjugate() * B)[0, 0] / M.det())
    s_ca = ca.SX.sym("s")
    A_ca, B_ca = ca.jacobian(xdot, x), ca.jacobian(xdot, psi_d)
    H_ca = ca.mtimes(ca.DM([[1, 0]]), ca.mtimes(ca.inv(s_ca * ca.SX.eye(2) - A_ca), B_ca))
    record.add("The closed-loop transfer function psi/psi_d", sp.Eq(sp.Symbol("H"), H),
               "C (sI - A)^-1 B with A, B the Jacobians of the loop; numerator K Kp / T "
               "(ERRATA 7); checked against CasADi's inverse", follows="model", model=H_ca)
    match_coefficients(sp.expand(M.det()), s ** 2 + 2 * z * wn * s + wn ** 2, [Kps, Kds], s,
                       record=record)
    record.add("omega_n from the bandwidth: |H(j omega_b)| = 1/sqrt(2)",
               sp.Eq(wn, wb / bandwidth_factor(z)),
               "omega_b = omega_n sqrt(1 - 2 zeta^2 + sqrt(4 zeta^4 - 4 zeta^2 + 2)) ([F21] §15.3;"
               " ERRATA 9-10)", value=wn_v)
    record.add("The proportional gain at the parameters", sp.Eq(Kps, Ts * wn ** 2 / Ks),
               "the solution above with omega_n", value=Kp_v)
    record.add("The derivative gain at the parameters", sp.Eq(Kds, (2 * Ts * wn * z - 1) / Ks),
               "K_d > 0 needs 2 zeta omega_n T > 1 (ERRATA 8)", value=Kd_v)
    w3 = sp.Symbol("omega_3dB")
    record.set_values({Kps: Kp_v, Kds: Kd_v, w3: bw})
    record.add(f"Check: the designed loop's -3.01 dB frequency omega_3dB = {bw:.6g} rad/s "
               "(gnc_sym.design.bandwidth): |H(j omega_3dB)| = 1/sqrt(2)",
               sp.Eq(sp.Symbol("|H|"), sp.Abs(H.subs(s, sp.I * w3))),
               "H at the gains, evaluated at the measured bandwidth", value=1 / math.sqrt(2))


def _record_blocks(record, lb):
    """The steps of 1g: each block's law, and the signals that connect them by name."""
    for bl in lb["blocks"]:
        m = bl["model"]
        record_model(record, m, f"Block {bl['name']}",
                     f"inputs {', '.join(bl['inputs']) or '-'}; SymPy view of the block's Model")
    record.add("The signals, connected by name (from block, to block, signal)", None,
               "gnc_sym.model.interconnect", value=[list(x) for x in lb["signals"]], prose=True)
    # the composed loop is the blocks substituted into one another along those signals
    rows = {n: e for bl in lb["blocks"] for n, e in bl["model"].to_sympy().items()}
    loop = lb["loop"].to_sympy()
    dl, pd_ = sp.Symbol("delta"), sp.Symbol("psi_d")
    rd = sp.Symbol("r_dot")
    ship_m = next(bl["model"] for bl in lb["blocks"] if "r" in bl["model"].state_names)
    ship_r = record.add("The ship's yaw rate, with the rudder angle as input", sp.Eq(rd, rows["r"]),
                        "Nomoto block", follows="model", model=ship_m.dot("r"))
    law = rows["delta"].subs(pd_, rows["psi_d"])
    record.add("The autopilot's delta with the guidance's psi_d fed in", sp.Eq(dl, law),
               "substitution along psi_d", follows="substitution", subs={pd_: rows["psi_d"]},
               ref=record.steps[[st.statement for st in record.steps].index(
                   "Block pd_autopilot: delta")])
    record.add("The composed loop's r_dot: delta fed into the ship", sp.Eq(rd, loop["r"]),
               "substitution along delta (interconnect's loop, checked at random points)",
               follows="points", subs={dl: law}, ref=ship_r)


def _record_mission(record, p, f, m):
    """The steps of 1h: the circle of acceptance, the lookahead law, the run."""
    N, E, Nk, Ek, R = sp.symbols("N E N_k1 E_k1 R")
    chi_d, chi_p, y, D = sp.symbols("chi_d chi_p y_e Delta")
    record.set_values({R: m["acceptance_radius"], D: m["lookahead"]})
    record.add("Switch to waypoint k+1 inside its circle of acceptance",
               sp.Le((Nk - N) ** 2 + (Ek - E) ** 2, R ** 2),
               "[F21] §12.4; R from the turning ability unless given (ERRATA 11); the switching "
               "rule (a premise, nothing to check)", value=m["acceptance_radius"], prose=True)
    from gnc_sym.guidance import los_lookahead, path_errors

    Sx = {n: ca.SX.sym(n) for n in ("N", "E", "N_k", "E_k", "N_k1", "E_k1", "Delta", "y_e", "chi_p")}
    _s, ye_x, chip_x = path_errors(Sx["N"], Sx["E"], (Sx["N_k"], Sx["E_k"]), (Sx["N_k1"], Sx["E_k1"]))
    record.add("The path angle of the active leg k -> k+1", sp.Eq(chi_p, to_sympy(chip_x)),
               "atan2 of the leg ([F21] eq. 12.55; gnc_sym.guidance.path_errors, checked "
               "against it)", follows="model", model=chip_x)
    record.add("The cross-track error from the active leg", sp.Eq(y, to_sympy(ye_x)),
               "rotation into the path frame ([F21] eq. 12.55; gnc_sym.guidance.path_errors, "
               "checked against it)", follows="model", model=ye_x)
    law_x = los_lookahead(Sx["y_e"], Sx["chi_p"], Sx["Delta"])
    law = to_sympy(law_x)
    record.add("Lookahead LOS on the active leg", sp.Eq(chi_d, law),
               "chi_d = ssa(chi_p + chi_r(y_e)) ([F21] eqs. 12.64, 12.79; "
               "gnc_sym.guidance.los_lookahead, checked against it)", follows="model", model=law_x)
    wrap = {fl: 0 for fl in law.atoms(sp.floor)}
    record.add("With |chi_p + chi_r| < pi the wrapping is the identity", sp.Eq(chi_d, law.subs(wrap)),
               "chi_d = chi_p + chi_r(y_e), the exam's form", follows="substitution", subs=wrap)
    record.add(f"At y_e = Delta = {m['lookahead']:.4g} m off the path the ship is steered 45 deg "
               "towards it", sp.Eq(sp.Symbol("chi_r"), sp.atan(-y / D)), "the lookahead distance "
               "sets how sharply the ship turns back (chosen from its turning ability, ERRATA 11)",
               value=-math.pi / 4)
    record.steps[-1].values = {y: m["lookahead"], D: m["lookahead"]}
    at = {sp.Symbol("T"): p["T"], sp.Symbol("K"): p["K"], sp.Symbol("zeta"): p["zeta"],
          sp.Symbol("omega_n"): f["omega_n"]}
    for g in ("Kp", "Kd"):
        record.add(f"The heading autopilot of 1f: {g}", sp.Eq(sp.Symbol(g), f["formulas"][g]),
                   "coefficient matching of 1f (its value at the mission's T, K, zeta, omega_n "
                   "checked)", value=f[g])
        record.steps[-1].values = dict(at)
    record.add("The mission, simulated in generated C", None,
               f"{m['waypoints_reached']} of {m['waypoints_total']} waypoints reached (a "
               "simulation result, nothing to check symbolically)",
               value={"waypoints_reached": m["waypoints_reached"],
                      "max_cross_track": m["max_cross_track"]}, prose=True)


def _loop_bandwidth(H, values):
    """−3.01 dB frequency (|H| = |H(0)|/√2) of the SymPy transfer function H(s) at ``values``.

    Through the verified result cache: a stored frequency is used when |H(jω)| = |H(0)|/√2
    holds there again."""
    def check(bw):
        Hv, s = H.subs(values), sp.Symbol("s")
        return _is_minus_3db(lambda sv: complex(Hv.subs(s, sv)), bw)

    return _cached("loop_bandwidth", {"H": H, "values": values},
                   lambda: _loop_bandwidth_of(H, values), check)


def _loop_bandwidth_of(H, values):
    """The computation of :func:`_loop_bandwidth` (coefficients, then design.bandwidth)."""
    s = sp.Symbol("s")
    num, den = sp.fraction(sp.together(H.subs(values)))
    num = [float(c) for c in sp.Poly(num, s).all_coeffs()]
    den = [float(c) for c in sp.Poly(den, s).all_coeffs()]
    return bandwidth(num, den)


def _printed_design(res, T, K):
    """Bandwidth of the printed (rounded) gains, and the gap to the exact ones (ERRATA 9)."""
    Ts, Ks, Kps, Kds = sp.symbols("T K Kp Kd")
    bw = _loop_bandwidth(res["transfer"], {Ts: T, Ks: K, Kps: PRINTED["Kp"], Kds: PRINTED["Kd"]})
    out = {"omega_n": PRINTED["omega_n"], "Kp": PRINTED["Kp"], "Kd": PRINTED["Kd"],
           "bandwidth": bw,
           "Kp_rel_error": PRINTED["Kp"] / res["Kp"] - 1, "Kd_rel_error": PRINTED["Kd"] / res["Kd"] - 1}
    # the printed values follow from rounding omega_n to 0.47 in the exact formulas
    wn = sp.Symbol("omega_n")
    out["from_rounded_omega_n"] = {
        k: float(res["formulas"][k].subs({Ts: _exact(T), Ks: _exact(K), sp.Symbol("zeta"): 1,
                                          wn: sp.Rational(47, 100)})) for k in ("Kp", "Kd")}
    return out


# --------------------------------------------------------------------------------------------------
# 1g
# --------------------------------------------------------------------------------------------------

def loop_blocks(Kp_los=None, waypoints=False):
    """The guidance + autopilot + ship loop of 1g as Models composed by signal name ([F21] Ch. 12).

    Blocks (each a :class:`gnc_sym.model.Model` with named inputs, outputs and parameters):
    LOS guidance ψ_d = atan(−K_p y_e) (1e, :func:`gnc_sym.guidance.los_proportional`), the PD
    autopilot δ = −K_p ssa(ψ − ψ_d) − K_d r (1f, :func:`gnc_sym.models.ship.pd_autopilot`), the
    Nomoto ship T ṙ + r = K δ with ψ̇ = r (:func:`gnc_sym.models.ship.nomoto_yaw`), and the
    cross-track kinematics ẏ_e = U sin(ψ − χ_p) (the y_e row of
    :func:`gnc_sym.models.ship.cross_track`). A dynamic block's states are signals too. The loop
    is :func:`gnc_sym.model.interconnect` of the blocks; the signal list (who feeds whom) is found
    from the names, and :func:`report` draws the diagram from it.

    Returns
    -------
    dict
        ``blocks`` (list of dicts ``name, label, model, inputs, outputs, params, dynamic``),
        ``signals`` (list of ``(from_block, to_block, signal)``), ``loop`` (the composed Model,
        states ``y_e, psi, r``), ``parameters`` (its parameter names).
    """
    ct = ship.cross_track()
    X = Model("cross_track", description="y_e_dot = U sin(psi - chi_p)")
    y_e = X.state("y_e", unit="m")
    psi = X.input("psi", unit="rad")
    U = X.param("U", ct.var("U").default, unit="m/s", domain="positive")
    chi_p = X.param("chi_p", 0.0, unit="rad")
    X.set_dynamics(y_e=ca.substitute(ct.dot("y_e"), ca.vertcat(*[ct.sym(n) for n in
                                                                  ("y_e", "psi", "U", "chi_p")]),
                                     ca.vertcat(y_e, psi, U, chi_p)))
    G = Model("los_guidance", description="psi_d = atan(-Kp_los y_e)")
    G.output("psi_d", los_proportional(G.input("y_e", unit="m"),
                                       G.param("Kp_los", PARAMS["Kp_los"][0], unit="1/m",
                                               domain="positive")), unit="rad")
    C = ship.pd_autopilot(saturation=False)
    S = ship.nomoto_yaw()
    S.name = "nomoto_ship"
    labels = {
        "los_guidance": "LOS guidance\n$\\psi_d=\\tan^{-1}(-K_p y_e)$",
        "pd_autopilot": "PD autopilot\n$\\delta=-K_p\\tilde\\psi-K_d r$",
        "nomoto_ship": "Ship (Nomoto)\n$T\\dot r+r=K\\delta,\\ \\dot\\psi=r$",
        "cross_track": "Cross-track\n$\\dot y_e=U\\sin(\\psi-\\chi_p)$",
    }
    parts = [G, C, S, X]
    blocks = [{"name": m.name, "label": labels[m.name], "model": m, "dynamic": bool(m.states),
               "inputs": m.input_names, "params": m.param_names,
               "outputs": m.output_names + m.state_names} for m in parts]
    signals = [(src["name"], dst["name"], sig) for src in blocks for sig in src["outputs"]
               for dst in blocks if dst is not src and sig in dst["inputs"]]
    loop = interconnect([X, S, G, C], name="p1_loop")
    return {"blocks": blocks, "signals": signals, "loop": loop, "parameters": loop.param_names}


# --------------------------------------------------------------------------------------------------
# 1h
# --------------------------------------------------------------------------------------------------

def waypoint_mission(p):
    """1h: a waypoint mission simulated in generated C ([F21] §12.4; ERRATA 11).

    Runs :func:`gnc_sym.derivations.ship_scenarios.run_mission` for this problem's ship (T, K, U),
    heading loop (ζ, ω_b; the gains of 1f) and rudder limit, with the lookahead Δ and acceptance
    radius R chosen there from the ship's turning ability (R_turn = U/(|K| δ_max), U T) unless
    ``Delta`` / ``R`` are given. Circle of acceptance
    (N_k − N)² + (E_k − E)² ≤ R², with the along-track test as fallback.

    Parameters
    ----------
    p : dict
        Resolved parameters of :data:`PARAMS`.

    Returns
    -------
    dict
        The run's summary and trajectory (``acceptance_radius``, ``lookahead``,
        ``waypoints_reached``, ``max_cross_track``, ``t``, ``N``, ``E``, ``y_e``, ``delta``, ...).

    Raises
    ------
    ParameterError
        Naming ``R`` when the acceptance radius is not shorter than every leg.
    """
    from gnc_sym.derivations.ship_scenarios import run_mission

    q = {k: p[k] for k in ("T", "K", "U", "zeta", "omega_b", "delta_max_deg")}
    if p.get("Delta") is not None:
        q["Delta"] = p["Delta"]
    if p.get("R") is not None:
        q["R"] = p["R"]
    try:
        return run_mission(q)
    except ParameterError as err:
        if err.name in ("R", "acceptance_radius"):
            how = "" if p.get("R") is not None else (
                " (R chosen from the turning ability; give a smaller R)")
            raise ParameterError("R", err.rule + how, err.value) from None
        raise


# --------------------------------------------------------------------------------------------------
def _before_switch(k, y_e):
    """|y_e| on the active leg at the last step before each waypoint switch (m)."""
    k = np.asarray(k)
    last = np.nonzero(np.diff(k))[0]   # the last index of each leg before its switch
    return [float(abs(y_e[i])) for i in last]


# solve / text / report
# --------------------------------------------------------------------------------------------------

def _checked(params=None):
    """:func:`resolve` and the joint refusals of :func:`solve` (rudder angle within the limit)."""
    p = resolve(params)
    if abs(p["delta_deg"]) > p["delta_max_deg"]:
        if "delta_max_deg" in (params or {}) and "delta_deg" not in (params or {}):
            raise ParameterError("delta_max_deg", f"must be at least |delta_deg| = "
                                 f"{abs(p['delta_deg']):g} deg (the rudder angle of 1a)",
                                 p["delta_max_deg"])
        raise ParameterError("delta_deg", f"must be within the rudder limit ±delta_max_deg = "
                             f"±{p['delta_max_deg']:g} deg", p["delta_deg"])
    return p


def _answer_1a(p, record=None):
    T, K, U = p["T"], p["K"], p["U"]
    a = turning(T, K, U, math.radians(p["delta_deg"]), record=record)
    values = {sp.Symbol("U"): _exact(U), sp.Symbol("K"): _exact(K),
              sp.Symbol("delta"): _exact(p["delta_deg"]) * sp.pi / 180}
    Rx = _cached("turning_radius_exact", {"R": a["turning_radius_formula"], "values": values},
                 lambda: sp.simplify(a["turning_radius_formula"].subs(values)),
                 lambda v: math.isclose(float(v), a["turning_radius"], rel_tol=1e-12))
    return {"turning_rate": a["turning_rate"], "turning_radius": a["turning_radius"],
            "turning_rate_formula": a["turning_rate_formula"],
            "turning_radius_formula": a["turning_radius_formula"],
            "turning_radius_exact": sympy_str(sp.Abs(Rx))}


def _answer_1b(p, record=None):
    b = reduced_equations(record=record)
    return {"assumptions": b["assumptions"], "psi_dot": b["psi_dot"],
            "y_e_dot": b["y_e_dot"], "E_dot_full": b["full"]["E_dot"],
            "psi_dot_full": b["full"]["psi_dot"]}


def _answer_1c(p, record=None):
    c = lqr_design(p["T"], p["K"], p["U"], p["y_e_max"], math.radians(p["delta_max_deg"]),
                   record=record)
    out = {k: c[k] for k in ("states", "A", "b", "c", "Q", "R", "K", "P", "poles")}
    out.update({"q": c["q"], "weights": "Bryson: q = 1/y_e_max^2, R = 1/delta_max^2",
                "riccati_residual": c["riccati_residual"],
                "A_symbolic": c["symbolic"]["A"], "b_symbolic": c["symbolic"]["b"]})
    return out


def _answer_1d(p, record=None):
    d = lqr_integral_design(p["T"], p["K"], p["U"], p["y_e_max"],
                            math.radians(p["delta_max_deg"]), p["z_max"], record=record)
    out = {k: d[k] for k in ("states", "A", "b", "c", "Q", "R", "K", "P", "poles")}
    out["c_a_only_refused"] = d["c_a_only"]["refused"]
    out["pbh_rank_at_0_c_a_only"] = d["c_a_only"]["pbh_rank_at_0"]
    return out


def _answer_1e(p, record=None):
    e = los_cross_track(record=record, values={"U": p["U"], "Kp": p["Kp_los"]})
    return {"f": e["f"], "equilibrium": e["equilibrium"], "linearised": e["linearised"],
            "exponentially_stable_if": e["exponentially_stable_if"],
            "V_dot": e["V_dot"], "f_limit": e["f_limit"],
            "nonlinear": "GAS and locally ES, not GES (|y_e_dot| < U)",
            "linearised_rate": float(e["a"].subs({sp.Symbol("U"): p["U"],
                                                  sp.Symbol("Kp"): p["Kp_los"]}))}


def _design_1f(p, record=None):
    T = p["T"]
    try:
        return pd_design(T, p["K"], p["zeta"], p["omega_b"], record=record)
    except DesignError as e:   # a joint condition: name every parameter in it
        raise DesignError(f"{e}; 2*zeta*omega_n*T > 1 involves 'zeta' = {p['zeta']:g}, "
                          f"'omega_b' = {p['omega_b']:g} rad/s and 'T' = {T:g} s") from None


def _answer_1f(p, record=None, f=None):
    T, K = p["T"], p["K"]
    f = f or _design_1f(p, record=record)
    out = {"omega_n": f["omega_n"], "Kp": f["Kp"], "Kd": f["Kd"], "bandwidth": f["bandwidth"],
           "exact": {k: sympy_str(v) for k, v in f["exact"].items()},
           "formulas": {k: sympy_str(v.subs(sp.Symbol("zeta"), _ZETA))
                        for k, v in f["formulas"].items()},
           "note": "Zeta in the formulas is the relative damping ζ (in a string, 'zeta' "
                   "would parse as SymPy's zeta function)",
           "char_poly": f["char_poly"], "transfer": f["transfer"],
           "transfer_numerator": _numerator(f["transfer"], f["char_poly"])}
    if _is_exam(p, ("T", "K", "zeta", "omega_b")):
        out["printed"] = _printed_design(f, T, K)
        try:
            pd_design(T, K, PRINTED["zeta"], p["omega_b"])
            out["printed_zeta_refused"] = None
        except DesignError as err:
            out["printed_zeta_refused"] = str(err)
    return out


def _numerator(H, char):
    """``simplify(H * char)``, the numerator of H over its characteristic polynomial (through
    the verified result cache: a stored one must equal H · char at random points, with s, T, K,
    Kp, Kd of the CasADi heading loop)."""
    def check(num):
        A, B, _, _ = _heading_AB()
        sI_A = ca.SX.sym("s") * ca.SX.eye(2) - A
        return same_as_casadi(num, ca.solve(sI_A, B)[0] * ca.det(sI_A), seed=None)

    return _cached("transfer_numerator", {"H": H, "char": char},
                   lambda: sp.simplify(H * char), check)


def _answer_1g(p, record=None):
    lb = loop_blocks()
    if record is not None:
        _record_blocks(record, lb)
    return {"blocks": [{k: bl[k] for k in ("name", "inputs", "params", "outputs", "dynamic")}
                       for bl in lb["blocks"]],
            "signals": [list(s) for s in lb["signals"]]}


def _answer_1h(p, f=None, record=None, m=None):
    """1h's answer and the mission run behind it (``m``, if already run for ``p``); sets
    ``p["Delta"]``, ``p["R"]`` to those used."""
    f = f or _design_1f(p)
    m = m or waypoint_mission(p)
    if not (math.isclose(m["Kp"], f["Kp"], rel_tol=1e-9) and math.isclose(m["Kd"], f["Kd"],
                                                                         rel_tol=1e-9)):
        raise DesignError(f"1h: the mission's PD gains ({m['Kp']}, {m['Kd']}) differ from 1f's")
    out = {k: m[k] for k in ("acceptance_radius", "lookahead", "waypoints_reached",
                             "max_cross_track", "max_overshoot", "waypoints_total",
                             "finished", "turning_radius", "max_cross_track_all", "time",
                             "backend")}
    out["waypoints"] = m["waypoints"]
    out["max_cross_track_means"] = (
        "largest |y_e| of the whole run, corners included: right after a switch the ship is up "
        "to R off the new leg")
    out["max_overshoot_means"] = (
        "path keeping: largest |y_e| on a leg after the ship has first crossed that leg's line "
        "(0: no leg is crossed, each is approached from one side)")
    out["cross_track_before_switch"] = _before_switch(m["waypoint"], m["y_e"])
    p["Delta"], p["R"] = m["lookahead"], m["acceptance_radius"]
    if record is not None:
        _record_mission(record, p, f, m)
    return out, m


def answer(key, params=None, record=None, data=None):
    """The answer to one sub-question (``"1a"`` … ``"1h"``), as :func:`solve` gives it.

    Runs only what ``key`` needs; with ``record`` (a :class:`gnc_sym.derivation.Derivation`)
    the reasoning writes its steps to it; ``data`` (a solved result's ``data``: ``mission``)
    spares 1h its run. Returns ``(answer, params)`` (the resolved parameters, with ``Delta`` and
    ``R`` as the mission chose them for 1h).
    """
    p = _checked(params)
    if key == "1h":
        ans, _ = _answer_1h(p, record=record, m=(data or {}).get("mission"))
    else:
        ans = _ANSWERS[key](p, record=record)
    return ans, p


_ANSWERS = {"1a": _answer_1a, "1b": _answer_1b, "1c": _answer_1c, "1d": _answer_1d,
            "1e": _answer_1e, "1f": _answer_1f, "1g": _answer_1g}


def solve(params=None):
    """Answer 1a–1h for the exam's parameters or those in ``params`` (see :data:`PARAMS`).

    Returns
    -------
    dict
        Keys ``"1a"`` … ``"1h"`` as in the contract (DESIGN.md) plus ``"params"``.

    Raises
    ------
    ParameterError
        Unknown name, non-number, value outside its domain, acceptance radius longer than a leg.
    DesignError
        A PD design that needs a negative gain (e.g. ``zeta = 0.1``), naming zeta.
    """
    p = _checked(params)
    out = Result()
    for k in ("1a", "1b", "1c", "1d", "1e"):
        out[k] = _ANSWERS[k](p)
    f = _design_1f(p)
    out["1f"] = _answer_1f(p, f=f)
    out["1g"] = _answer_1g(p)
    out["1h"], m = _answer_1h(p, f)
    out["params"] = dict(p)
    out.data["mission"] = m   # the trajectory behind the 1h figure (not serialised)
    return out
