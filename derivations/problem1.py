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
from pathlib import Path

import casadi as ca
import numpy as np
import sympy as sp

from gnc_sym.design import bandwidth, lqr, omega_n_from_bandwidth
from gnc_sym.errors import DesignError, ParameterError
from gnc_sym.guidance import los_proportional
from gnc_sym.io import Result, check_ranges, resolve_params, savefig_atomic
from gnc_sym.linear import StateSpace, augment_integral, c2d, is_detectable
from gnc_sym.model import Model, check_value, interconnect
from gnc_sym.models import ship
from gnc_sym.symbolic import small_angle, sympy_str, to_sympy

__all__ = ["PARAMS", "PRINTED", "solve", "text", "report", "resolve", "turning", "reduced_equations",
           "lqr_design", "lqr_integral_design", "los_cross_track", "bandwidth_factor", "pd_design",
           "loop_blocks", "draw_block_diagram", "waypoint_mission"]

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

def turning(T, K, U, delta):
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
    rhs = m.to_sympy()["r"]
    r = sp.Symbol("r")
    (r_formula,) = sp.solve(sp.Eq(rhs, 0), r)
    R = U / abs(r_ss) if r_ss != 0 else math.inf
    if not (math.isfinite(r_ss) and math.isfinite(R) and R > 0):
        # a zero rudder angle, or a time constant so extreme that r_ss = Kδ is lost in rounding
        name, val = (("delta_deg", math.degrees(delta)) if abs(delta) < 1e-12
                     else ("K", K) if abs(K * delta) < 1e-300 else ("T", T))
        raise ParameterError(name, f"gives no finite steady turn (r_ss = {r_ss:g} rad/s with "
                             f"T = {T:g} s, K = {K:g} 1/s, U = {U:g} m/s)", val)
    return {"turning_rate": r_ss, "turning_radius": R,
            "turning_rate_formula": r_formula,
            "turning_radius_formula": sp.Symbol("U") / sp.Abs(r_formula)}


# --------------------------------------------------------------------------------------------------
# 1b
# --------------------------------------------------------------------------------------------------

def reduced_equations():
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
    m = ship.kinematics_6dof()
    E_dot, psi_dot = m.dot("E"), m.dot("psi")
    U = sp.Symbol("U")
    y_dot, a1 = small_angle(E_dot, ["phi", "theta", "psi"], zero=["v", "w"], subs={"u": U})
    p_dot, a2 = small_angle(psi_dot, ["phi", "theta"], zero=["q"])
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

def _cross_track_linear(T, K, U):
    """Linearisation of the cross-track model at y_e = ψ = r = 0, δ = 0, χ_p = 0."""
    m = ship.cross_track()
    sys = m.linearise(p={"T": T, "K": K, "U": U, "chi_p": 0.0})
    c = sys.output("y_e")[0]
    # the same matrices in symbols, from the CasADi Jacobians (for the report)
    A, B, _, _ = m.jacobians()
    z = ca.vertcat(m.x, m.u, m.sym("chi_p"))
    A0, B0 = (ca.substitute(M, z, ca.DM.zeros(z.shape[0])) for M in (A, B))
    sym = {"A": to_sympy(A0), "b": to_sympy(B0)}
    return sys, c, sym


def lqr_design(T, K, U, y_e_max, delta_max):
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
    sys, c, sym = _cross_track_linear(T, K, U)
    q, R = 1.0 / y_e_max**2, 1.0 / delta_max**2
    Q = q * np.outer(c, c)
    Kg, P, E = lqr(sys.A, sys.B, Q, [[R]])
    b = sys.B[:, 0]
    res = P @ sys.A + sys.A.T @ P - np.outer(P @ b, b @ P) / R + Q
    obs = StateSpace(sys.A, sys.B, c).is_observable()
    return {"states": sys.state_names, "A": sys.A, "b": b, "c": c, "q": q, "Q": Q, "R": R,
            "K": Kg[0], "P": P, "poles": E, "observable": bool(obs),
            "riccati_residual": float(np.abs(res).max()), "symbolic": sym}


def lqr_integral_design(T, K, U, y_e_max, delta_max, z_max):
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
    sys, _, _ = _cross_track_linear(T, K, U)
    aug = augment_integral(sys, "y_e", name="z")
    ca_ = aug.output("y_e")[0]
    R = 1.0 / delta_max**2
    Q = np.diag([1.0 / z_max**2, 1.0 / y_e_max**2, 0.0, 0.0])
    Kg, P, E = lqr(aug.A, aug.B, Q, [[R]])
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

def los_cross_track():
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
    m = ship.cross_track()
    Kp = ca.SX.sym("Kp")
    psi_d = los_proportional(m.sym("y_e"), Kp)
    f_ca = ca.substitute(m.dot("y_e"), ca.vertcat(m.sym("psi"), m.sym("chi_p")),
                         ca.vertcat(psi_d, 0))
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
    lim = sp.limit(f.subs({U: sp.Symbol("U", positive=True), Kps: sp.Symbol("Kp", positive=True)}),
                   y, sp.oo)
    lim = lim.subs({sp.Symbol("U", positive=True): U, sp.Symbol("Kp", positive=True): Kps})
    return {"f": f, "equilibrium": float(y0), "linearised": sp.expand(a * (y - y0)),
            "exponentially_stable_if": cond_str, "a": a, "V_dot": V_dot, "f_limit": lim,
            "composed": raw, "psi_d": to_sympy(psi_d)}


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


def pd_design(T, K, zeta, omega_b):
    """PD heading autopilot by pole placement, matched symbolically ([F21] §15.3; exam 1f).

    Closed loop of T ṙ + r = K δ, ψ̇ = r, δ = −K_p (ψ − ψ_d) − K_d r (from the CasADi model,
    translated to SymPy):

        ψ/ψ_d = (K K_p/T) / (s² + (1 + K K_d)/T s + K K_p/T)    (ERRATA 7: numerator K K_p/T)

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
    x, psi_d, g, p, xdot, _ = _heading_loop()
    A = to_sympy(ca.jacobian(xdot, x))
    B = to_sympy(ca.jacobian(xdot, psi_d))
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


def _loop_bandwidth(H, values):
    """−3.01 dB frequency (|H| = |H(0)|/√2) of the SymPy transfer function H(s) at ``values``."""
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


def draw_block_diagram(lb, path, title=None):
    """Draw the block diagram of :func:`loop_blocks` into the PNG ``path`` (exam 1g).

    One box per Model of the composition, in loop order; an arrow for every signal
    (a block output whose name is an input of another block): forward signals straight,
    feedback signals routed below. Nothing about the loop is typed here. The layout follows the
    guidance-autopilot-vessel loop of [F21] Ch. 12 (exam Figure 2).
    """
    from matplotlib.figure import Figure
    from matplotlib.patches import FancyBboxPatch

    blocks = lb["blocks"]
    names = [b["name"] for b in blocks]
    n = len(blocks)
    w, h, gap = 2.6, 1.2, 1.3
    xs = {b["name"]: i * (w + gap) for i, b in enumerate(blocks)}
    fig = Figure(figsize=(2.9 * n + 1, 4.2))  # no pyplot: the caller's backend is left alone
    ax = fig.subplots()
    for b in blocks:
        x0 = xs[b["name"]]
        ax.add_patch(FancyBboxPatch((x0, 0), w, h, boxstyle="round,pad=0.05",
                                    fc="#e8f0fb" if not b["dynamic"] else "#fdf0e0", ec="k"))
        ax.text(x0 + w / 2, h / 2, b["label"], ha="center", va="center", fontsize=9)
        if b["params"]:
            ax.text(x0 + w / 2, h + 0.12, "param: " + ", ".join(b["params"]), ha="center",
                    va="bottom", fontsize=7, color="0.4")
    below = 0
    for src, dst, sig in lb["signals"]:
        i, j = names.index(src), names.index(dst)
        label = {"psi_d": r"$\psi_d$", "psi": r"$\psi$", "r": "$r$", "delta": r"$\delta$",
                 "y_e": "$y_e$"}.get(sig, sig)
        if j == i + 1:  # forward, straight
            ax.annotate("", xy=(xs[dst], h / 2), xytext=(xs[src] + w, h / 2),
                        arrowprops={"arrowstyle": "->"})
            ax.text(xs[src] + w + gap / 2, h / 2 + 0.08, label, ha="center", va="bottom")
        else:  # feedback or skip: routed below
            below += 1
            yb = -0.35 * below
            x_from = xs[src] + w * (0.35 + 0.1 * below)
            x_to = xs[dst] + w * (0.65 - 0.1 * below)
            ax.plot([x_from, x_from, x_to], [0, yb, yb], "k-", lw=1)
            ax.annotate("", xy=(x_to, 0), xytext=(x_to, yb), arrowprops={"arrowstyle": "->"})
            ax.text((x_from + x_to) / 2, yb + 0.03, label, ha="center", va="bottom", fontsize=9)
    if title:
        ax.set_title(title, fontsize=10)
    ax.set_xlim(-0.5, n * (w + gap) - gap + 0.5)
    ax.set_ylim(-0.4 * (below + 1), h + 0.6)
    ax.axis("off")
    # fixed margins: tight_layout would draw the figure twice
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.03, top=0.92)
    savefig_atomic(fig, path, force=True, dpi=120)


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
# solve / text / report
# --------------------------------------------------------------------------------------------------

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
    p = resolve(params)
    T, K, U = p["T"], p["K"], p["U"]
    delta = math.radians(p["delta_deg"])
    delta_max = math.radians(p["delta_max_deg"])
    if abs(p["delta_deg"]) > p["delta_max_deg"]:
        if "delta_max_deg" in (params or {}) and "delta_deg" not in (params or {}):
            raise ParameterError("delta_max_deg", f"must be at least |delta_deg| = "
                                 f"{abs(p['delta_deg']):g} deg (the rudder angle of 1a)",
                                 p["delta_max_deg"])
        raise ParameterError("delta_deg", f"must be within the rudder limit ±delta_max_deg = "
                             f"±{p['delta_max_deg']:g} deg", p["delta_deg"])
    out = Result()

    a = turning(T, K, U, delta)
    Rx = sp.simplify(a["turning_radius_formula"].subs(
        {sp.Symbol("U"): _exact(U), sp.Symbol("K"): _exact(K),
         sp.Symbol("delta"): _exact(p["delta_deg"]) * sp.pi / 180}))
    out["1a"] = {"turning_rate": a["turning_rate"], "turning_radius": a["turning_radius"],
                 "turning_rate_formula": a["turning_rate_formula"],
                 "turning_radius_formula": a["turning_radius_formula"],
                 "turning_radius_exact": sympy_str(sp.Abs(Rx))}

    b = reduced_equations()
    out["1b"] = {"assumptions": b["assumptions"], "psi_dot": b["psi_dot"],
                 "y_e_dot": b["y_e_dot"], "E_dot_full": b["full"]["E_dot"],
                 "psi_dot_full": b["full"]["psi_dot"]}

    c = lqr_design(T, K, U, p["y_e_max"], delta_max)
    out["1c"] = {k: c[k] for k in ("states", "A", "b", "c", "Q", "R", "K", "P", "poles")}
    out["1c"].update({"q": c["q"], "weights": "Bryson: q = 1/y_e_max^2, R = 1/delta_max^2",
                      "riccati_residual": c["riccati_residual"],
                      "A_symbolic": c["symbolic"]["A"], "b_symbolic": c["symbolic"]["b"]})

    d = lqr_integral_design(T, K, U, p["y_e_max"], delta_max, p["z_max"])
    out["1d"] = {k: d[k] for k in ("states", "A", "b", "c", "Q", "R", "K", "P", "poles")}
    out["1d"]["c_a_only_refused"] = d["c_a_only"]["refused"]
    out["1d"]["pbh_rank_at_0_c_a_only"] = d["c_a_only"]["pbh_rank_at_0"]

    e = los_cross_track()
    out["1e"] = {"f": e["f"], "equilibrium": e["equilibrium"], "linearised": e["linearised"],
                 "exponentially_stable_if": e["exponentially_stable_if"],
                 "V_dot": e["V_dot"], "f_limit": e["f_limit"],
                 "nonlinear": "GAS and locally ES, not GES (|y_e_dot| < U)",
                 "linearised_rate": float(e["a"].subs({sp.Symbol("U"): U,
                                                       sp.Symbol("Kp"): p["Kp_los"]}))}

    try:
        f = pd_design(T, K, p["zeta"], p["omega_b"])
    except DesignError as e:   # a joint condition: name every parameter in it
        raise DesignError(f"{e}; 2*zeta*omega_n*T > 1 involves 'zeta' = {p['zeta']:g}, "
                          f"'omega_b' = {p['omega_b']:g} rad/s and 'T' = {T:g} s") from None
    out["1f"] = {"omega_n": f["omega_n"], "Kp": f["Kp"], "Kd": f["Kd"], "bandwidth": f["bandwidth"],
                 "exact": {k: sympy_str(v) for k, v in f["exact"].items()},
                 "formulas": {k: sympy_str(v.subs(sp.Symbol("zeta"), _ZETA))
                              for k, v in f["formulas"].items()},
                 "note": "Zeta in the formulas is the relative damping ζ (in a string, 'zeta' "
                         "would parse as SymPy's zeta function)",
                 "char_poly": f["char_poly"], "transfer": f["transfer"],
                 "transfer_numerator": sp.simplify(f["transfer"] * f["char_poly"])}
    if _is_exam(p, ("T", "K", "zeta", "omega_b")):
        out["1f"]["printed"] = _printed_design(f, T, K)
        try:
            pd_design(T, K, PRINTED["zeta"], p["omega_b"])
            out["1f"]["printed_zeta_refused"] = None
        except DesignError as err:
            out["1f"]["printed_zeta_refused"] = str(err)

    lb = loop_blocks()
    out["1g"] = {"blocks": [{k: bl[k] for k in ("name", "inputs", "params", "outputs", "dynamic")}
                            for bl in lb["blocks"]],
                 "signals": [list(s) for s in lb["signals"]]}

    m = waypoint_mission(p)
    if not (math.isclose(m["Kp"], f["Kp"], rel_tol=1e-9) and math.isclose(m["Kd"], f["Kd"],
                                                                         rel_tol=1e-9)):
        raise DesignError(f"1h: the mission's PD gains ({m['Kp']}, {m['Kd']}) differ from 1f's")
    out["1h"] = {k: m[k] for k in ("acceptance_radius", "lookahead", "waypoints_reached",
                                   "max_cross_track", "max_overshoot", "waypoints_total",
                                   "finished", "turning_radius", "max_cross_track_all", "time",
                                   "backend")}
    out["1h"]["waypoints"] = m["waypoints"]
    out["1h"]["max_cross_track_means"] = (
        "largest |y_e| of the whole run, corners included: right after a switch the ship is up "
        "to R off the new leg")
    out["1h"]["max_overshoot_means"] = (
        "path keeping: largest |y_e| on a leg after the ship has first crossed that leg's line "
        "(0: no leg is crossed, each is approached from one side)")
    out["1h"]["cross_track_before_switch"] = _before_switch(m["waypoint"], m["y_e"])
    p["Delta"], p["R"] = m["lookahead"], m["acceptance_radius"]
    out["params"] = dict(p)
    out.data["mission"] = m   # the trajectory behind the 1h figure (not serialised)
    return out


def _before_switch(k, y_e):
    """|y_e| on the active leg at the last step before each waypoint switch (m)."""
    k = np.asarray(k)
    last = np.nonzero(np.diff(k))[0]   # the last index of each leg before its switch
    return [float(abs(y_e[i])) for i in last]


def _fmt(v, digits=6):
    """A number (or complex) for text and LaTeX."""
    if isinstance(v, (complex, np.complexfloating)):
        if abs(v.imag) < 1e-14 * max(1.0, abs(v.real)):
            return f"{v.real:.{digits}g}"
        sign = "+" if v.imag >= 0 else "-"
        return f"{v.real:.{digits}g} {sign} {abs(v.imag):.{digits}g}j"
    return f"{float(v):.{digits}g}"


def _vec(v, digits=6):
    return "[" + ", ".join(_fmt(x, digits) for x in np.ravel(v)) + "]"


def _bm(M, digits=4):
    """LaTeX bmatrix of a numeric matrix or vector (a vector is shown as a column)."""
    M = np.asarray(M)
    if M.ndim == 1:
        M = M[:, None]
    rows = [" & ".join(_fmt(x, digits).replace("j", "j") for x in row) for row in M]
    return "\\begin{bmatrix} " + " \\\\ ".join(rows) + " \\end{bmatrix}"


_LATEX_NAMES = {sp.Symbol("Kp"): "K_p", sp.Symbol("Kd"): "K_d"}


def _ltx(expr):
    e = sp.sympify(expr) if isinstance(expr, str) else expr
    return sp.latex(e.subs(_ZETA, sp.Symbol("zeta")), symbol_names=_LATEX_NAMES)


def _poly_ltx(poly_expr, var="s"):
    """LaTeX of a polynomial in ``var``, highest power first, coefficients factored."""
    s_ = sp.Symbol(var)
    P = sp.Poly(sp.sympify(poly_expr), s_)
    terms = []
    for (k,), coef in zip(P.monoms(), P.coeffs()):
        c = _ltx(sp.factor(coef)) if coef != 1 else ""
        mono = "" if k == 0 else (var if k == 1 else f"{var}^{{{k}}}")
        terms.append((c + " " + mono).strip() if c else mono)
    return " + ".join(terms).replace("+ -", "- ")


def text(result):
    """Readable answers for the terminal (one block per sub-question)."""
    r = result
    a, b, c, d, e, f, g, h = (r[k] for k in ("1a", "1b", "1c", "1d", "1e", "1f", "1g", "1h"))
    L = ["Problem 1 — ship path following", ""]
    L += ["1a  steady turning: r = K*delta = %s rad/s, R = U/|K*delta| = %s m (exact %s)"
          % (_fmt(a["turning_rate"]), _fmt(a["turning_radius"]), a["turning_radius_exact"])]
    L += ["1b  psi_dot = %s,  y_e_dot = %s, assuming:" % (b["psi_dot"], b["y_e_dot"])]
    L += ["      - " + s for s in b["assumptions"]]
    L += ["1c  x = %s, A = %s, b = %s, c = %s" % (c["states"], np.asarray(c["A"]).tolist(),
                                                  _vec(c["b"]), _vec(c["c"])),
          "      Bryson: Q = c q c^T, q = 1/y_e_max^2 = %s, R = 1/delta_max^2 = %s (ERRATA 3)"
          % (_fmt(c["q"]), _fmt(c["R"])),
          "      delta = -K x, K = %s; poles %s" % (_vec(c["K"]), _vec(c["poles"], 4))]
    L += ["1d  x_a = %s, b_a = %s (4x1, ERRATA 4), c_a = %s" % (d["states"], _vec(d["b"]),
                                                                _vec(d["c"])),
          "      Q_a = diag%s, R = %s, K = %s; poles %s" % (_vec(np.diag(d["Q"])), _fmt(d["R"]),
                                                          _vec(d["K"]), _vec(d["poles"], 4)),
          "      weighting only c_a is refused (ERRATA 5): %s" % d["c_a_only_refused"]]
    L += ["1e  f(y_e, U) = %s; equilibrium y_e = %s; linearised y_e_dot = %s;"
          % (e["f"], _fmt(e["equilibrium"]), e["linearised"]),
          "      exponentially stable if %s (nonlinear: %s, ERRATA 6)"
          % (e["exponentially_stable_if"], e["nonlinear"])]
    L += ["1f  omega_n = %s, Kp = %s, Kd = %s, bandwidth |H| = 1/sqrt(2) at %s rad/s"
          % (_fmt(f["omega_n"]), _fmt(f["Kp"]), _fmt(f["Kd"]), _fmt(f["bandwidth"], 8)),
          "      exact: omega_n = %s, Kp = %s, Kd = %s"
          % (f["exact"]["omega_n"], f["exact"]["Kp"], f["exact"]["Kd"])]
    if "printed" in f:
        pr = f["printed"]
        L += ["      printed: omega_n = %s, Kp = %s, Kd = %s (bandwidth %s rad/s; ERRATA 7-10)"
              % (pr["omega_n"], pr["Kp"], pr["Kd"], _fmt(pr["bandwidth"], 5))]
    L += ["1g  loop: " + "; ".join(f"{s} -> {t} [{sig}]" for s, t, sig in g["signals"])]
    L += ["1h  lookahead = %s m, acceptance radius = %s m (full-rudder turning radius %s m)"
          % (_fmt(h["lookahead"], 5), _fmt(h["acceptance_radius"], 5),
             _fmt(h["turning_radius"], 5)),
          "      mission in %s: %s of %s waypoints reached; largest |y_e| of the run "
          "(corners included) %s m, largest overshoot after crossing a leg %s m"
          % ("generated C" if h["backend"] == "c" else "the CasADi VM (no C compiler)",
             h["waypoints_reached"], h["waypoints_total"], _fmt(h["max_cross_track"], 4),
             _fmt(h["max_overshoot"], 4))]
    return "\n".join(L)


def _lqr_figure(result, path):
    """y_e(t) of the linear 1c and 1d loops: from y_e(0) = 5 y_e,max, and under a rudder offset."""
    from matplotlib.figure import Figure

    y0 = 5 * result["params"]["y_e_max"]
    dist = math.radians(5.0)
    t = np.linspace(0, 600, 301)
    fig = Figure(figsize=(10, 3.4))
    axes = fig.subplots(1, 2)
    for ax, (yy, dd, title) in zip(axes, ((y0, 0.0, f"$y_e(0)$ = {y0:g} m"),
                                          (0.0, dist, "constant rudder offset d = 5°"))):
        for lab, blk in (("LQR (1c)", result["1c"]), ("LQR + integral (1d)", result["1d"])):
            A, b, K = (np.asarray(blk[k], float) for k in ("A", "b", "K"))
            n, iy = A.shape[0], blk["states"].index("y_e")
            # ẋ = (A − b K) x + b d with d constant: exact under a zero-order hold of d,
            # x_{k+1} = Φ x_k + Γ d (linear.c2d)
            zoh = c2d(StateSpace(A - np.outer(b, K), b[:, None]), t[1] - t[0])
            x0 = np.zeros(n)
            x0[iy] = yy
            xs = [x0]
            for _ in t[1:]:
                xs.append(zoh.A @ xs[-1] + zoh.B[:, 0] * dd)
            ax.plot(t, [x[iy] for x in xs], label=lab)
        ax.axhline(0, color="0.6", lw=0.8)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("$y_e$ (m)")
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=8)
    # fixed margins: tight_layout would draw the figure twice
    fig.subplots_adjust(left=0.08, right=0.985, bottom=0.17, top=0.9, wspace=0.17)
    savefig_atomic(fig, path, force=True, dpi=110)


def report(result, fig_dir):
    """Markdown section for Problem 1 (LaTeX in $…$), figures written into ``fig_dir``.

    Figures are linked as ``figures/<file>.png``; where the printed solution differs from the exact
    result both are shown with the ERRATA item number.
    """
    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    r = result
    p = r["params"]
    a, b, c, d, e, f, g, h = (r[k] for k in ("1a", "1b", "1c", "1d", "1e", "1f", "1g", "1h"))
    L = []
    L += ["Parameters: " + ", ".join(f"`{k}` = {_fmt(v)}" for k, v in p.items()), ""]

    L += ["### 1a Steady-state turning", "",
          "Setting $\\dot r = 0$ in the Nomoto model $T\\dot r + r = K\\delta$ (solved by the model's "
          f"steady state and by SymPy): $r_{{ss}} = {_ltx(a['turning_rate_formula'])}$, so the ship "
          f"turns on a circle of radius $R = U/r_{{ss}} = {_ltx(a['turning_radius_formula'])}$.", "",
          f"For $U$ = {_fmt(p['U'])} m/s, $K$ = {_fmt(p['K'])} 1/s, $\\delta$ = {_fmt(p['delta_deg'])}°: "
          f"$r_{{ss}}$ = {_fmt(a['turning_rate'])} rad/s and "
          f"**$R = {_ltx(a['turning_radius_exact'])}$ = {a['turning_radius']:.2f} m**.", ""]
    if _is_exam(p, ("U", "K", "delta_deg")):
        L += [f"Printed: ≈ {PRINTED['turning_radius']:g} m — correct (ERRATA 2 only fixes the typo "
              "\"Turing\").", ""]

    L += ["### 1b Reduced kinematics", "",
          "From the 6-DOF kinematics $\\dot\\eta = J_\\Theta(\\eta)\\nu$ (with ERRATA 1's corrected "
          "$\\dot E$ row), for a path along the North axis ($y_e = E$):", "",
          f"$$\\dot E = {_ltx(b['E_dot_full'])}$$", "",
          f"$$\\dot\\psi = {_ltx(b['psi_dot_full'])}$$", "",
          "reduced by the small-angle helper to "
          f"**$\\dot\\psi = {_ltx(b['psi_dot'])}$, $\\dot y_e = {_ltx(b['y_e_dot'])}$**, under:", ""]
    L += [f"- {s}" for s in b["assumptions"]] + [""]

    L += ["### 1c LQR for the cross-track error", "",
          "Linearising the cross-track model $\\dot y_e = U\\sin(\\psi-\\chi_p)$, $\\dot\\psi = r$, "
          "$\\dot r = (K\\delta - r)/T$ at $y_e=\\psi=r=\\delta=\\chi_p=0$ (exact Jacobians), "
          "$x = [y_e, \\psi, r]^\\top$:", "",
          f"$$A = {_ltx(c['A_symbolic'])} = {_bm(c['A'])},\\quad b = {_ltx(c['b_symbolic'])} = "
          f"{_bm(c['b'])},\\quad c = {_bm(c['c'])}$$", "",
          "The optimal regulator minimises $J = \\int_0^\\infty (q\\,y_e^2 + R\\,\\delta^2)\\,dt$; "
          "its law is $\\delta = -R^{-1}b^\\top P x = -Kx$ with $P$ the stabilising solution of", "",
          "$$PA + A^\\top P - P b R^{-1} b^\\top P + c\\,q\\,c^\\top = 0.$$", "",
          "The printed $c\\,Q\\,c^\\top$ with $Q = \\mathrm{diag}(q_1,q_2,q_3)$ does not fit "
          "dimensionally (ERRATA 3): the output weight is the scalar $q$, so the state weight is "
          "$c\\,q\\,c^\\top = \\mathrm{diag}(q,0,0)$, only semidefinite but enough because "
          f"$(A, c^\\top)$ is observable.", "",
          "**Weights by Bryson's rule**: $q = 1/y_{e,\\max}^2$, $R = 1/\\delta_{\\max}^2$ — each "
          "term of $J$ is 1 when its signal reaches the largest value we accept. With "
          f"$y_{{e,\\max}}$ = {_fmt(p['y_e_max'])} m and $\\delta_{{\\max}}$ = "
          f"{_fmt(p['delta_max_deg'])}°: $q$ = {_fmt(c['q'])}, $R$ = {_fmt(c['R'])}. "
          "A larger $R$ (or smaller $\\delta_{\\max}$) saves rudder; a larger $q$ tracks tighter.", "",
          f"$$Q = {_bm(c['Q'])},\\quad K = {_bm(np.atleast_2d(c['K']))},\\quad "
          f"P = {_bm(c['P'])}$$", "",
          "closed-loop poles: " + ", ".join(f"${_fmt(z, 4)}$" for z in c["poles"]) +
          f" (Riccati residual {c['riccati_residual']:.1e}).", ""]

    _lqr_figure(r, fig_dir / "p1_lqr_response.png")
    L += ["### 1d LQR with integral action", "",
          "Augment with $\\dot z = y_e$, $x_a = [z, y_e, \\psi, r]^\\top$ "
          "(`augment_integral`):", "",
          f"$$A_a = \\begin{{bmatrix}} 0 & c^\\top \\\\ 0 & A \\end{{bmatrix}} = {_bm(d['A'])},\\quad "
          f"b_a = \\begin{{bmatrix}} 0 \\\\ b \\end{{bmatrix}} = {_bm(d['b'])},\\quad "
          f"c_a = {_bm(d['c'])}$$", "",
          "$b_a$ is 4×1 (ERRATA 4: printed with three rows). $c_a$ is correct, but weighting only "
          "$y_e = c_a^\\top x_a$ ($Q_a = c_a q c_a^\\top$) leaves the integrator mode undetectable: "
          f"the PBH rank at $s = 0$ is {d['pbh_rank_at_0_c_a_only']} < 4 and the design is refused "
          f"(ERRATA 5) — *{d['c_a_only_refused']}*. So the integral state is weighted too, by "
          f"Bryson's rule $q_z = 1/z_{{\\max}}^2$ with $z_{{\\max}}$ = {_fmt(p['z_max'])} m·s:", "",
          f"$$Q_a = {_bm(d['Q'])},\\quad R = {_fmt(d['R'])},\\quad "
          f"K = {_bm(np.atleast_2d(d['K']))}$$", "",
          f"$$P = {_bm(d['P'])}$$", "",
          "closed-loop poles: " + ", ".join(f"${_fmt(z, 4)}$" for z in d["poles"]) + ".", "",
          "![LQR and LQR with integral action](figures/p1_lqr_response.png)", "",
          "*Figure (linear models): both loops bring an initial offset back; under a constant "
          "rudder offset only the integral state removes the steady cross-track error "
          "(plain LQR: y_e → d/K_1).*", ""]

    L += ["### 1e LOS guidance: cross-track dynamics", "",
          "Composing the LOS law $\\psi_d = \\tan^{-1}(-K_p y_e)$ with the cross-track model "
          "($\\chi_p = 0$), setting $\\psi = \\psi_d$ and simplifying with "
          "$\\sin(\\tan^{-1}x) = x/\\sqrt{1+x^2}$ (SymPy):", "",
          f"$$\\dot y_e = f(y_e, U) = {_ltx(e['f'])}$$", "",
          f"Equilibrium ($f = 0$): **$y_e = {_fmt(e['equilibrium'])}$**. Linearised: "
          f"**$\\dot y_e = {_ltx(e['linearised'])}$**, exponentially stable iff "
          f"**${_ltx(e['exponentially_stable_if'])}$**, i.e. $U > 0$ and $K_p > 0$ "
          f"(here $-UK_p$ = {_fmt(e['linearised_rate'])} 1/s with $K_p$ = {_fmt(p['Kp_los'])} 1/m).",
          "",
          f"With $V = y_e^2/2$, $\\dot V = {_ltx(e['V_dot'])} < 0$ for $y_e \\neq 0$: the nonlinear "
          f"equilibrium is GAS and locally ES, but **not GES**, because "
          f"$\\lim_{{y_e\\to\\infty}} f = {_ltx(e['f_limit'])}$: $|\\dot y_e| < U$ (ERRATA 6). "
          "This LOS gain $K_p = 1/\\Delta$ is not the PD gain of 1f.", ""]

    Kp_t, Kd_t = _ltx(f["formulas"]["Kp"]), _ltx(f["formulas"]["Kd"])
    L += ["### 1f PD heading autopilot by pole placement", "",
          "With $\\delta = -K_p(\\psi-\\psi_d) - K_d r$ on $T\\dot r + r = K\\delta$, "
          "$\\dot\\psi = r$ (the CasADi model, translated):", "",
          f"$$\\frac{{\\psi}}{{\\psi_d}}(s) = \\frac{{{_ltx(f['transfer_numerator'])}}}"
          f"{{{_poly_ltx(f['char_poly'])}}}$$", "",
          "— numerator $KK_p/T$, so the DC gain is 1 (ERRATA 7: printed $KK_p$). Matching "
          f"${_poly_ltx(f['char_poly'])}$ with $s^2 + 2\\zeta\\omega_n s + \\omega_n^2$ "
          f"coefficient by coefficient: $K_p = {Kp_t}$, $K_d = {Kd_t}$.", "",
          "The −3 dB bandwidth ($|H| = 1/\\sqrt2$, i.e. −3.0103 dB, ERRATA 10) of the "
          "second-order loop gives, solved by SymPy,", "",
          f"$$\\omega_n = {_ltx(f['formulas']['omega_n'])}.$$", "",
          f"For $\\zeta$ = {_fmt(p['zeta'])}, $\\omega_b$ = {_fmt(p['omega_b'])} rad/s, "
          f"$T$ = {_fmt(p['T'])} s, $K$ = {_fmt(p['K'])} 1/s:", "",
          f"$$\\omega_n = {_ltx(f['exact']['omega_n'])} = {f['omega_n']:.6f},\\quad "
          f"K_p = {_ltx(f['exact']['Kp'])} = {f['Kp']:.4f},\\quad "
          f"K_d = {_ltx(f['exact']['Kd'])} = {f['Kd']:.4f}$$", "",
          f"The designed loop's bandwidth, found where $|H(j\\omega)| = 1/\\sqrt2$: "
          f"**{f['bandwidth']:.6f} rad/s**.", ""]
    if "printed" in f:
        pr = f["printed"]
        L += ["| | printed | exact | ERRATA |", "|---|---|---|---|",
              f"| ζ | {PRINTED['zeta']} | {_fmt(p['zeta'])} | 8 |",
              f"| numerator of ψ/ψ_d | $KK_p$ | $KK_p/T$ | 7 |",
              f"| ω_n (rad/s) | {pr['omega_n']} | {f['omega_n']:.6f} | 9 |",
              f"| K_p | {pr['Kp']} | {f['Kp']:.4f} ({100 * pr['Kp_rel_error']:+.2f} %) | 9 |",
              f"| K_d | {pr['Kd']} | {f['Kd']:.4f} ({100 * pr['Kd_rel_error']:+.2f} %) | 9 |",
              f"| bandwidth (rad/s) | {pr['bandwidth']:.4f} | {f['bandwidth']:.6f} | 9, 10 |", "",
              "The printed gains follow from rounding $\\omega_n$ to 0.47 in the exact formulas "
              f"($K_p$ = {pr['from_rounded_omega_n']['Kp']:.3f}, $K_d$ = "
              f"{pr['from_rounded_omega_n']['Kd']:.3f}). The printed ζ = 0.1 is refused: "
              f"*{f.get('printed_zeta_refused')}*", ""]

    draw_block_diagram(loop_blocks(), fig_dir / "p1_block_diagram.png",
                 "LOS guidance + PD autopilot + ship, drawn from the composed CasADi Functions")
    L += ["### 1g Block diagram", "",
          "The loop is composed from CasADi Functions — each box below is one of them, and the "
          "arrows are found by matching output names to input names:", "",
          "![Block diagram of the path-following loop](figures/p1_block_diagram.png)", ""]
    L += [f"- `{bl['name']}`: inputs {', '.join(bl['inputs'])}; parameters "
          f"{', '.join(bl['params'])}; outputs {', '.join(bl['outputs'])}"
          f"{' (integrated)' if bl['dynamic'] else ''}" for bl in g["blocks"]] + [""]

    L += ["### 1h Several straight-line segments", "",
          "The path is a list of waypoints; the active segment is from waypoint $k$ to $k+1$ with "
          "$\\chi_p = \\mathrm{atan2}(E_{k+1}-E_k, N_{k+1}-N_k)$. The path manager switches to the "
          "next waypoint inside the circle of acceptance", "",
          "$$[N_{k+1} - N(t)]^2 + [E_{k+1} - E(t)]^2 \\le R^2,$$", "",
          "the cross-track error along the segment is "
          "$y_e = -(N-N_k)\\sin\\chi_p + (E-E_k)\\cos\\chi_p$ and the lookahead LOS law gives "
          "$\\chi_d = \\chi_p + \\chi_r(y_e)$, $\\chi_r = \\tan^{-1}(-y_e/\\Delta)$ (with crab-angle "
          "compensation $\\psi_d = \\chi_d - \\beta_c$ under a current); the PD autopilot of 1f "
          "tracks $\\psi_d$ (angles wrapped with `ssa`).", "",
          "**Δ and R from the turning ability** (ERRATA 11: \"2 ship lengths\" is not enough "
          "for a slow-turning ship, whose heading loop with a saturated rudder oscillates past "
          "every circle): the tightest steady turn at full rudder is "
          f"$R_{{turn}} = U/(|K|\\delta_{{\\max}})$ = {h['turning_radius']:.1f} m (1a's formula) "
          f"and the yaw rate builds up over about $UT$ = {p['U'] * p['T']:.0f} m; the mission "
          "scales both with them ($R = R_{turn} + UT$, $\\Delta = 2R$ unless given), and the "
          "along-track test $s \\ge L_k - R$ is the fallback switch. Here "
          f"**Δ = {h['lookahead']:.1f} m, R = {h['acceptance_radius']:.1f} m** "
          f"(legs of {_fmt(min(np.hypot(*np.diff(np.asarray(h['waypoints']), axis=0).T)), 5)} m "
          "or more).", ""]
    m = getattr(r, "data", {}).get("mission")
    if m is None:   # answers without their arrays (e.g. read back from JSON): simulate again
        m = waypoint_mission(p)
    _mission_figure(m, fig_dir / "p1_mission.png")
    where = "generated C" if m["backend"] == "c" else "the CasADi VM (no C compiler found)"
    L += [f"Simulated in {where}, RK4 with h = 0.1 s, rudder saturated at "
          f"±{_fmt(p['delta_max_deg'])}°: **{h['waypoints_reached']} of {h['waypoints_total']} "
          f"waypoints reached** in {h['time']:.0f} s. Largest cross-track error over the whole "
          f"run, corners included: **{h['max_cross_track']:.1f} m** — right after each switch "
          f"inside the circle of acceptance the ship is up to R = {h['acceptance_radius']:.0f} m "
          "off the new leg, so this number measures the corners, not the path keeping. "
          + (f"Path keeping: once the ship has crossed a leg's line it overshoots it by at most "
             f"**{h['max_overshoot']:.1f} m**"
             if h["max_overshoot"] > 0 else
             "Path keeping: the ship never crosses a leg's line (**no overshoot**, 0 m); it "
             "closes on each new leg from one side")
          + "; its distance from the active leg just before each switch is "
          + ", ".join(f"{v:.1f}" for v in h["cross_track_before_switch"]) + " m.", "",
          "![Waypoint mission](figures/p1_mission.png)", ""]
    return "\n".join(L)


def _mission_figure(m, path):
    """Track, cross-track error and rudder of the 1h mission."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    wp = np.asarray(m["waypoints"])
    fig = Figure(figsize=(11, 4.4))
    ax1, ax2 = fig.subplots(1, 2)
    ax1.plot(wp[:, 1], wp[:, 0], "k--", lw=0.8, label="path")
    for j, (n_, e_) in enumerate(wp):
        ax1.add_patch(Circle((e_, n_), m["acceptance_radius"], fill=False, color="0.6",
                                 lw=0.8))
        ax1.annotate(f"wp {j}", (e_, n_), textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax1.plot(m["E"], m["N"], label="ship")
    ax1.set_xlabel("E (m)")
    ax1.set_ylabel("N (m)")
    ax1.set_aspect("equal")
    ax1.legend(loc="best", fontsize=8)
    ax1.set_title(f"Δ = {m['lookahead']:.0f} m, R = {m['acceptance_radius']:.0f} m")
    ax2.plot(m["t"], m["y_e"], label="$y_e$ (m)")
    ax2.set_xlabel("t (s)")
    ax2.set_ylabel("$y_e$ (m)")
    ax3 = ax2.twinx()
    ax3.plot(m["t"][:-1], np.degrees(m["delta"]).ravel()[: len(m["t"]) - 1], color="C1", lw=0.8)
    ax3.set_ylabel("δ (deg)", color="C1")
    ax2.set_title("cross-track error and rudder")
    # fixed margins: tight_layout would draw the figure twice
    fig.subplots_adjust(left=0.06, right=0.925, bottom=0.13, top=0.915, wspace=0.16)
    savefig_atomic(fig, path, force=True, dpi=110)
