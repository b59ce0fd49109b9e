"""Exam Problem 2: UAV altitude control by integrator backstepping, solved from the model.

Everything is computed from the 12-state Beard & McLain model of :mod:`gnc_sym.models.uav`
(Aerosonde figures, ERRATA 12-14) through the engine; nothing of the model is typed again here.

- 2a ḣ = uθ − w and θ̇ = q: the model's ḣ and θ̇ reduced by :func:`gnc_sym.symbolic.small_angle`,
  with the dropped first-order products (vφ, rφ) listed as assumptions (ERRATA 15);
- 2b the virtual control chosen from the model (the candidate among u, θ, w whose derivative
  contains δ_e, given u̇ = 0), z1 = h − h_d (ERRATA 16), α1, z2, f(·) and b(·) taken from the
  model's ẇ, the law by :func:`gnc_sym.backstepping.integrator_backstepping_step`, and
  V̇ = −k1 z1² − k2 z2² verified along the reduced closed loop (CasADi ``jtimes`` + SymPy); the trim;
- 2c α̇1 = ∂α1/∂x · ẋ along the reduced dynamics by :func:`gnc_sym.backstepping.time_derivative`;
- 2d the equilibrium, ż = (−K + S) z, an LMI certificate (cvxpy + Clarabel) and what the proof
  does not cover: the pitch internal dynamics of the full model, with its eigenvalues (ERRATA 17);
- 2e the signals the law reads, found from the free symbols of the law written with the model's
  f and b, mapped to sensors;
- 2f Monte-Carlo runs of the full nonlinear closed loop in generated C (``map(M, "openmp")``) with
  the controller's model parameters perturbed ±20 % against the true plant.

The closed loop used for 2d, 2f and the ``uav-altitude`` scenario: the backstepping law on δ_e
(continuous-time: evaluated at every RK4 stage), a PI throttle loop holding V_a ([BM12] §6.4,
airspeed hold with throttle), ailerons and rudder holding the wings level (roll PD, yaw damper),
and a rate-limited altitude reference (the law assumes a constant h_d; a 50 m step fed directly
would ask for a climb rate of k1·50 m/s).

References
----------
[BM12] R. W. Beard & T. W. McLain, *Small Unmanned Aircraft*, Princeton 2012, §5.1, §5.3, §6.4, App. E.
[F21] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., Wiley 2021,
Ch. 16 (integrator backstepping).
H. K. Khalil, *Nonlinear Systems*, 3rd ed., 2002, Thm. 4.10 (exponential stability), §13.2 (zero
dynamics), §14.3 (backstepping).
"""
from __future__ import annotations

import functools
import math
import os
import time

import casadi as ca
import numpy as np
import sympy as sp

from gnc_sym import codegen
from gnc_sym.backstepping import (check_identity, integrator_backstepping_step, lie_derivative,
                                  time_derivative, vdot_check)
from gnc_sym.errors import DesignError
from gnc_sym.control import saturate
from gnc_sym.derivation import matrix_eq
from gnc_sym.io import (Result, atomic_path, check_output_file, check_ranges, prepare_out_dir,
                        resolve_params)
from gnc_sym.linear import StateSpace, c2d
from gnc_sym.lyapunov import lyapunov_certificate
from gnc_sym.model import Model, interconnect
from gnc_sym.models import uav
from gnc_sym.simulate import monte_carlo, rk4, simulate
from gnc_sym.symbolic import small_angle, to_casadi, to_sympy

__all__ = ["PARAMS", "PRINTED", "LOOP", "MC", "solve", "reduced_kinematics",
           "virtual_control_choice", "backstepping_design", "alpha1_dot", "error_dynamics",
           "signals_and_sensors", "f_and_b", "display_expr", "closed_loop", "run_altitude_step",
           "monte_carlo_robustness", "internal_dynamics", "export_law", "sweep_problem",
           "SCENARIOS", "CODEGEN"]

#: The ``--set`` parameters: name -> (default, domain, unit, doc).
#: Va = 35 m/s: about 2.3 times the model's stall speed (≈ 15.3 m/s, :func:`uav.stall_speed`), so
#: the trim (alpha ≈ 0.2°, delta_e ≈ −2.8°, throttle ≈ 0.46) is deep in attached flow with the
#: throttle mid-range, leaving margin both ways for the climb and for ±20 % model errors.
TITLE = "Problem 2 — UAV altitude control system"

PARAMS = {
    "Va": (35.0, "positive", "m/s", "airspeed of the trim and of the throttle loop"),
    "h_d": (150.0, "positive", "m", "desired altitude (the loop starts level at 100 m)"),
    "k1": (0.5, "positive", "1/s", "backstepping gain of z1 = h - h_d"),
    "k2": (2.0, "positive", "1/s", "backstepping gain of z2 = -w - alpha1"),
}

#: Physically sensible magnitudes, checked up front (gnc_sym.io.check_ranges).
RANGES = {
    "Va": (1.0, 340.0, "m/s", "a subsonic airspeed"),
    "h_d": (0.0, 5e3, "m", "a small UAV's altitude (the run lasts the rate-limited climb)"),
    "k1": (1e-3, 1e3, "1/s", "a backstepping gain"),
    "k2": (1e-3, 1e3, "1/s", "a backstepping gain"),
}

#: The printed solution's forms, shown beside the exact ones (ERRATA 16).
PRINTED = {"z1": "h", "equilibrium_h": "0"}

#: Fixed settings of the closed loop (not exam parameters): start altitude, reference filter,
#: throttle PI, lateral hold, elevator limit, step length and horizon.
LOOP = {
    "h0": 100.0,        # m, start altitude (level trim)
    "k_ref": 0.5,       # 1/s, reference filter: h_ref' = sat(k_ref (h_d - h_ref), ±hdot_max)
    "hdot_max": 2.5,    # m/s, largest climb rate asked of the loop
    "kV_p": 0.05,       # 1/(m/s), throttle PI on the airspeed error
    "kV_i": 0.02,       # 1/m
    "k_phi": 0.5,       # rad/rad, roll hold: delta_a = -k_phi phi - k_p p
    "k_p": 0.05,        # rad/(rad/s)
    "k_r": 0.2,         # rad/(rad/s), yaw damper: delta_r = -k_r r
    "delta_e_max": 0.5,  # rad, elevator limit
    "dt": 0.02,         # s, RK4 step
    "T": 60.0,          # s, shortest horizon of uav-altitude (longer for big steps: _horizon)
    "T_settle": 10.0,   # s, settling allowed after the rate-limited climb (_horizon)
}

#: Monte-Carlo settings of 2f: runs, shortest horizon, relative spread of the controller's parameters.
MC = {"runs": 1000, "T": 30.0, "spread": 0.20, "seed": 2,
      "perturbed": ("m", "C_L0", "C_Lalpha", "C_Ldelta_e", "C_Dp"), "tolerance": 1.0}

EXTRA_STATES = ["xi_V", "h_ref"]
LOOP_P = ["k1", "k2", "h_d", "V_ref", "delta_t0", "kV_p", "kV_i", "hdot_max", "k_ref",
          "k_phi", "k_p", "k_r", "delta_e_max"]

# contract symbols
h, h_d, u, w, theta, q, k1, k2, z1, z2, alpha1, a1dot, f, b = sp.symbols(
    "h h_d u w theta q k1 k2 z1 z2 alpha1 alpha1_dot f b")

#: LaTeX of the contract symbols whose names SymPy would render oddly (alpha1_dot -> \alpha_{1 dot})
LATEX_NAMES = {a1dot: r"\dot\alpha_1", alpha1: r"\alpha_1"}


def _latex(expr):
    """``sympy.latex`` with :data:`LATEX_NAMES`."""
    return sp.latex(expr, symbol_names=LATEX_NAMES)


@functools.lru_cache(maxsize=None)
def _model():
    return uav.uav_model()


def _resolve(params):
    return check_ranges(resolve_params(PARAMS, params), RANGES)


# --------------------------------------------------------------------------------------------------
# 2a
# --------------------------------------------------------------------------------------------------

def reduced_kinematics(record=None):
    """ḣ ≈ uθ − w and θ̇ ≈ q from the model's full kinematics ([BM12] §5.1; exam eqs. 10-11).

    ḣ = u sinθ − v sinφ cosθ − w cosφ cosθ and θ̇ = q cosφ − r sinφ are expanded to first order
    in the small angles φ, θ (:func:`small_angle`): ḣ ≈ uθ − vφ − w, θ̇ ≈ q − rφ; the products
    vφ and rφ are then neglected (ERRATA 15: the minimal conditions are vφ ≈ 0 and rφ ≈ 0, which
    v = 0 and r = 0 imply).

    Returns
    -------
    dict
        ``h_dot``, ``theta_dot`` (SymPy), ``first_order`` (before neglecting vφ, rφ) and
        ``assumptions`` (list of str).
    """
    r = _reduced_kinematics() if record is None else _derive_reduced_kinematics(record)
    return {"h_dot": r["h_dot"], "theta_dot": r["theta_dot"],
            "assumptions": list(r["assumptions"]), "first_order": dict(r["first_order"])}


@functools.lru_cache(maxsize=None)
def _reduced_kinematics(record=None):
    """:func:`reduced_kinematics`, derived once per process (SymPy results are immutable).

    Without ``record`` through the verified result cache: a stored reduction is used only when
    its rows agree with the model's h_dot and theta_dot to first order in phi, theta (v = r = 0
    for the final rows) at fresh random points (:func:`gnc_sym.derivation.agrees_to_first_order`)."""
    if record is not None:
        return _derive_reduced_kinematics(record)
    from gnc_sym.derivation import agrees_to_first_order
    from gnc_sym.resultcache import cached

    def check(v):
        m = _model()
        hd, td = m.dot("h"), m.dot("theta")
        rows, fo = ca.vertcat(hd, td), v["first_order"]
        return (agrees_to_first_order(sp.Matrix([v["h_dot"], v["theta_dot"]]), rows,
                                      ["phi", "theta"], at={"v": 0.0, "r": 0.0})
                and agrees_to_first_order(sp.Matrix([fo["h_dot"], fo["theta_dot"]]), rows,
                                          ["phi", "theta"]))

    return cached("problem2.reduced_kinematics", None, lambda: _derive_reduced_kinematics(None),
                  check)


def _derive_reduced_kinematics(record=None):
    """The derivation of :func:`reduced_kinematics` (every step to ``record`` when given)."""
    m = _model()
    hd, ah, ih = small_angle(m.dot("h"), ["phi", "theta"], negligible=["v"], return_info=True,
                             record=record, name="h_dot")
    td, at, it = small_angle(m.dot("theta"), ["phi", "theta"], negligible=["r"],
                             return_info=True, record=record, name="theta_dot")
    assumptions = []
    for a in ah + at:
        if a not in assumptions:
            assumptions.append(a)
    assumptions.append("no wind: V_a, alpha, beta from u, v, w (the kinematics hold for the "
                       "ground-relative velocity)")
    return {"h_dot": hd, "theta_dot": td, "assumptions": assumptions,
            "first_order": {"h_dot": ih["first_order"], "theta_dot": it["first_order"]}}


# --------------------------------------------------------------------------------------------------
# 2b
# --------------------------------------------------------------------------------------------------

def virtual_control_choice():
    """Which of u, θ, w is the virtual control: the one whose model derivative contains δ_e.

    ḣ = uθ − w contains u, θ and w. From the model: u̇ contains δ_e (through C_Xδe(α)), but u̇ = 0
    by assumption (the throttle holds V_a), so u is not a control; θ̇ = q cosφ − r sinφ does not
    contain δ_e (δ_e reaches θ only through q̇: relative degree 2); ẇ contains δ_e through
    C_Zδe(α). So −w (ḣ's coefficient of w is −1) is the virtual control: −w = α1 + z2.

    Returns
    -------
    dict
        ``virtual_control`` ("w"), ``contains_delta_e`` {name: bool}, ``reason`` (str).
    """
    m = _model()
    de = m.sym("delta_e")
    contains = {n: bool(ca.depends_on(m.dot(n), de)) for n in ("u", "theta", "w")}
    held = {"u": "u_dot = 0 (throttle holds V_a)"}
    choice = [n for n in ("u", "theta", "w") if contains[n] and n not in held]
    if len(choice) != 1:
        raise DesignError(f"virtual control not unique among u, theta, w: {choice}")
    reason = (f"{choice[0]}_dot contains delta_e ({'; '.join(f'{n}_dot: {contains[n]}' for n in contains)}); "
              "u is excluded since u_dot = 0 is assumed (V_a held by the throttle), theta_dot = q "
              "does not contain delta_e; so -w = alpha1 + z2 is the virtual control")
    return {"virtual_control": choice[0], "contains_delta_e": contains, "reason": reason}


def f_and_b():
    """f(·) and b(·) from the model's ẇ = f + b δ_e (exam eqs. 16-17): f = ẇ|δe=0, b = ∂ẇ/∂δe.

    ẇ is affine in δ_e (checked: ∂ẇ/∂δe does not depend on δe), so these are exact.

    Returns
    -------
    f, b : casadi.SX
        In the model's states and parameters (V_a, α through u, v, w).
    """
    m = _model()
    de = m.sym("delta_e")
    wd = m.dot("w")
    b_ = ca.jacobian(wd, de)
    if ca.depends_on(b_, de):
        raise DesignError("the model's w_dot is not affine in delta_e")
    return ca.substitute(wd, de, ca.SX(0)), b_


def display_expr(expr):
    """SymPy view of a model expression with V_a = sqrt(u²+v²+w²) written as V_a (readability)."""
    e = to_sympy(expr)
    uu, vv, ww, Va = sp.symbols("u v w V_a")
    e = e.subs(sp.sqrt(uu ** 2 + vv ** 2 + ww ** 2), Va).subs(uu ** 2 + vv ** 2 + ww ** 2, Va ** 2)
    return e


#: The reduced states of 2b/2c, in the order of :func:`_reduced_casadi`'s x.
REDUCED_STATES = ("h", "theta", "u", "w", "q")


@functools.lru_cache(maxsize=None)
def _reduced_casadi():
    """CasADi states and reduced dynamics of 2b/2c: x = [h, θ, u, w, q] with f, b, h_d, gains symbolic.

    ḣ and θ̇ are the 2a results (SymPy, converted back to CasADi by :func:`gnc_sym.symbolic.to_casadi`);
    u̇ = 0 (assumption of 2b); ẇ = f + b δ_e; q̇ an arbitrary symbol (no step uses it).
    """
    S = {n: ca.SX.sym(n) for n in (*REDUCED_STATES, "h_d", "k1", "k2", "f", "b", "delta_e",
                                   "q_dot")}
    red = reduced_kinematics()
    x = ca.vertcat(*[S[n] for n in REDUCED_STATES])
    fx = ca.vertcat(to_casadi(red["h_dot"], S), to_casadi(red["theta_dot"], S), 0,
                    S["f"] + S["b"] * S["delta_e"], S["q_dot"])
    return S, x, fx


def alpha1_dot(k1_val=None, record=None):
    """α̇1 along the reduced dynamics, in states only (exam 2c, eq. 22; ERRATA 17).

    α1 = −k1 (h − h_d) − uθ and α̇1 = (∂α1/∂x) ẋ = ``casadi.jtimes(alpha1, x, f_red)`` with
    ḣ = uθ − w, θ̇ = q, u̇ = 0: α̇1 = −k1 (uθ − w) − u q. ([F21] Ch. 16.)

    Returns
    -------
    dict
        ``casadi`` (SX in the reduced states and k1), ``sympy`` (expanded), ``x`` (the states).
    """
    S, x, fx = _reduced_casadi()
    a1 = -S["k1"] * (S["h"] - S["h_d"]) - S["u"] * S["theta"]
    d_ca, d_sp = time_derivative(a1, x, fx, record=record, name="alpha1")
    d_sp = sp.expand(d_sp)
    c = d_sp.coeff(k1)                     # group the k1 terms: -k1 (u theta - w) - u q
    d_sp = -k1 * sp.expand(-c) + sp.expand(d_sp - k1 * c)
    if record is not None:
        record.add("In closed form (k1 terms grouped): states only, no time derivatives",
                   sp.Eq(a1dot, d_sp), "algebra; u_dot = 0", follows="simplify",
                   symbol_names=LATEX_NAMES)
    return {"casadi": d_ca, "sympy": d_sp, "x": x, "alpha1": a1}


def backstepping_design():
    """Integrator backstepping on δ_e for ḣ = uθ − w, ẇ = f + b δ_e (exam 2b; [F21] Ch. 16).

    Step 1: z1 = h − h_d (ERRATA 16), ż1 = uθ + v with the virtual control v = −w = α1 + z2;
    α1 = −k1 z1 − uθ makes ż1 = −k1 z1 + z2. Step 2: ż2 = −ẇ − α̇1 = −f − b δ_e − α̇1; with the
    coupling term z1, δ_e = (z1 + k2 z2 − α̇1 − f)/b gives ż2 = −z1 − k2 z2 and
    V = ½(z1² + z2²), V̇ = −k1 z1² − k2 z2².

    V̇ is verified twice: in the error coordinates (:func:`vdot_check`), and along the reduced
    closed loop in the states, V̇(x) = ``jtimes(V(x), x, f_cl(x))`` with α̇1 from
    :func:`alpha1_dot`, which must equal −k1 z1(x)² − k2 z2(x)² identically.

    The law is derived once, in SymPy (what 2b reports); its CasADi form ``delta_e_casadi`` is that
    expression evaluated on the reduced CasADi states (:func:`gnc_sym.symbolic.to_casadi`, with z1 = h − h_d,
    z2 = −w − α1(x), α̇1 from :func:`alpha1_dot` and f, b, k2 symbolic). The V̇ check above runs
    on it, and :func:`closed_loop` substitutes the model's f, b and states into it: the law
    reported, checked, simulated, Monte-Carlo'd and exported is one expression.

    Returns
    -------
    dict
        Contract fields ``z1, alpha1, delta_e, V_dot`` (SymPy in the contract symbols), and
        ``z2``, ``V``, ``z1_dot``, ``z2_dot``, ``V_dot_verified`` (bool), ``V_dot_verified_states``,
        ``delta_e_casadi`` (SX in the symbols of :func:`_reduced_casadi`).
    """
    return dict(_backstepping_design())


@functools.lru_cache(maxsize=None)
def _backstepping_design(record=None):
    """:func:`backstepping_design`, derived once per process (SymPy and SX results are immutable).

    With ``record`` (uncached: :func:`_backstepping_design_record`) every step is written to it.
    Without, the SymPy results come from the verified result cache when an earlier run derived
    them from the same source (:func:`gnc_sym.resultcache.cached`): a loaded law is used only
    when, in CasADi on the reduced states, V_dot(x) = -k1 z1(x)^2 - k2 z2(x)^2 at random points
    (:func:`gnc_sym.derivation.same_as_casadi`); its CasADi form is rebuilt from it."""
    if record is not None:
        return _backstepping_derive(record)
    from gnc_sym.derivation import same_as_casadi
    from gnc_sym.resultcache import cached

    def compute():
        d = _backstepping_derive(None)
        return {k: v for k, v in d.items() if k != "delta_e_casadi"}

    def check(d):
        _, Vdot_x, target_x = _law_in_states(d["delta_e"])
        return same_as_casadi(sp.Integer(0), Vdot_x - target_x, seed=None)

    d = cached("problem2.backstepping_design", None, compute, check)
    return {**d, "delta_e_casadi": _law_in_states(d["delta_e"])[0]}


def _law_in_states(law):
    """The 2b law on the reduced CasADi states: (law(x), V_dot(x) along the reduced closed loop,
    -k1 z1(x)^2 - k2 z2(x)^2), z1 = h - h_d, z2 = -w - alpha1(x), alpha1_dot from
    :func:`alpha1_dot`."""
    S, x, fx = _reduced_casadi()
    ad = alpha1_dot()
    a1_x = ad["alpha1"]
    z1x = S["h"] - S["h_d"]
    z2x = -S["w"] - a1_x
    law_x = to_casadi(law, {"z1": z1x, "z2": z2x, "alpha1_dot": ad["casadi"], "f": S["f"],
                             "b": S["b"], "k2": S["k2"]})
    if ca.depends_on(law_x, ca.vertcat(S["delta_e"], S["q_dot"])):
        raise DesignError("the backstepping law depends on delta_e or q_dot")
    f_cl = ca.substitute(fx, S["delta_e"], law_x)
    Vx = 0.5 * (z1x ** 2 + z2x ** 2)
    return law_x, lie_derivative(Vx, x, f_cl), -S["k1"] * z1x ** 2 - S["k2"] * z2x ** 2


def _backstepping_derive(record=None):
    """The derivation of :func:`backstepping_design` (every step to ``record`` when given)."""
    R = record
    v = sp.Symbol("v")
    red = reduced_kinematics()
    z1_x = h - h_d
    zd1 = sp.Symbol("z1_dot")
    if R is not None:
        R.add("Step 1: the altitude error", sp.Eq(z1, z1_x),
              "definition; h_d constant (ERRATA 16: z1 = h regulates h to 0)", prose=True)
        kin = R.add("z1_dot = h_dot, the reduced kinematics of 2a", sp.Eq(zd1, red["h_dot"]),
                    "eq. (10): d(h - h_d)/dt along h_dot of 2a", follows="derivative",
                    subs={h: red["h_dot"]})
        zv = R.add("-w is the virtual control v", sp.Eq(zd1, red["h_dot"].subs(w, -v)),
              "w_dot carries delta_e (u_dot = 0 by assumption)", follows="substitution",
              subs={w: -v})
    z1_dot_v = red["h_dot"].subs(w, -v)                       # uθ + v
    a1 = integrator_backstepping_step(z1_dot_v, v, z1_x, k1, record=R, name="z1")
    a1_z = sp.expand(a1.subs(h, z1 + h_d))                    # −k1 z1 − uθ
    de = sp.Symbol("delta_e")
    z2_dot = -(f + b * de) - a1dot                        # −ẇ − α̇1
    if R is not None:
        choose1 = [st for st in R.steps if st.statement.startswith("Choose v")][-1]
        R.add("alpha1 in the error coordinates (eq. 13)", sp.Eq(alpha1, a1_z), "h = z1 + h_d",
              follows="substitution", subs={h: z1 + h_d}, ref=choose1, symbol_names=LATEX_NAMES)
        z2_def = R.add("The second error: -w = alpha1 + z2", sp.Eq(z2, -w - alpha1),
                       "definition", symbol_names=LATEX_NAMES, prose=True)
        R.add("z1_dot in the errors (eq. 14)", sp.Eq(zd1, sp.expand(z1_dot_v.subs(v, a1_z + z2))),
              "v = alpha1 + z2", follows="substitution", subs={v: a1_z + z2}, ref=zv)
        w_dot, a1_dot_s = sp.Symbol("w_dot"), sp.Symbol("alpha1_dot")
        R.add("Step 2: z2_dot = -w_dot - alpha1_dot", sp.Eq(sp.Symbol("z2_dot"), -w_dot - a1_dot_s),
              "time derivative of z2 = -w - alpha1", follows="derivative",
              subs={w: w_dot, alpha1: a1_dot_s}, ref=z2_def, symbol_names=LATEX_NAMES)
        R.add("with w_dot = f + b delta_e (eq. 15)",
              sp.Eq(sp.Symbol("z2_dot"), z2_dot), "the model's w_dot is affine in delta_e",
              follows="substitution", subs={w_dot: f + b * de, a1_dot_s: a1dot},
              symbol_names=LATEX_NAMES)
    law = integrator_backstepping_step(z2_dot, de, z2, k2, coupling=z1, record=R, name="z2")
    law = sp.together(law)
    if R is not None:
        choose2 = [st for st in R.steps if st.statement.startswith("Choose delta_e")][-1]
        R.add("The control law (eq. 19)", sp.Eq(de, law), "z1 + k2 z2 - alpha1_dot - f over b",
              follows="simplify", ref=choose2, symbol_names=LATEX_NAMES)
    # error dynamics: ż1 with w = −(α1 + z2), ż2 with the law
    z1_dot = sp.expand(z1_dot_v.subs(v, a1_z + z2))
    z2_dot_cl = sp.simplify(z2_dot.subs(de, law))
    V = (z1 ** 2 + z2 ** 2) / 2
    target = -k1 * z1 ** 2 - k2 * z2 ** 2
    ok_z = vdot_check(V, [z1, z2], [z1_dot, z2_dot_cl], target)
    if R is not None:
        Vd = sp.Symbol("V_dot")
        R.add("The Lyapunov function", sp.Eq(sp.Symbol("V"), V), "V = (z1^2 + z2^2)/2 (a choice)",
              prose=True)
        R.add("Its derivative along the closed loop", sp.Eq(Vd, z1 * z1_dot + z2 * z2_dot_cl),
              "V_dot = z1 z1_dot + z2 z2_dot with eq. (14) and the law", follows="derivative",
              subs={z1: z1_dot, z2: z2_dot_cl})
        R.add("The cross terms z1 z2 cancel (eq. 20)", sp.Eq(Vd, target),
              "the coupling term z1 in step 2", follows="simplify")

    # the same along the reduced closed loop, in the states (CasADi jtimes, then SymPy)
    law_x, Vdot_x, target_x = _law_in_states(law)
    ok_x = check_identity(Vdot_x, target_x)
    if R is not None:
        R.add("Checked again in the states: V_dot(x) = jtimes(V(x), x, f_cl(x)) equals "
              "-k1 z1(x)^2 - k2 z2(x)^2",
              sp.Eq(Vd, to_sympy(target_x)),
              "CasADi jtimes along the reduced closed loop (the model check evaluates it), "
              "then gnc_sym.backstepping.check_identity", follows="model", model=Vdot_x)
    return {"z1": z1_x, "alpha1": a1_z, "z2": -w - alpha1, "delta_e": law, "V": V,
            "V_dot": target, "z1_dot": z1_dot, "z2_dot": z2_dot_cl, "V_dot_verified": bool(ok_z),
            "V_dot_verified_states": bool(ok_x), "delta_e_casadi": law_x}


def _backstepping_design_record(record):
    """:func:`backstepping_design` writing its steps to ``record`` (not cached)."""
    return dict(_backstepping_derive(record))


def _record_choice(record, vc):
    """2b: which of u, θ, w is the virtual control (the one whose derivative carries δ_e)."""
    m = _model()
    for n in ("u", "theta", "w"):
        record.add(f"The model's {n}_dot", sp.Eq(sp.Symbol(f"{n}_dot"), to_sympy(m.dot(n))),
                   "SymPy view of the CasADi model", follows="model", model=m.dot(n))
        has = vc["contains_delta_e"][n]
        record.add(f"Does {n}_dot contain delta_e? {'yes' if has else 'no'}",
                   sp.Eq(sp.Symbol(f"delta_e in {n}_dot"),
                         sp.FiniteSet(sp.Symbol("delta_e")) if has else sp.S.EmptySet, evaluate=False),
                   "its free symbols among delta_e (casadi.depends_on(model.dot(n), delta_e))"
                   + ("; but u_dot = 0 by assumption (V_a held by the throttle)" if n == "u" else "")
                   + (". " + vc["reason"] if n == "w" else ""),
                   value=has, follows="free_symbols", among=("delta_e",))


# --------------------------------------------------------------------------------------------------
# 2d
# --------------------------------------------------------------------------------------------------

def error_dynamics(k1_val, k2_val, design=None, record=None):
    """ż = (−K + S) z with K = diag(k1, k2), S = [[0, 1], [−1, 0]] (exam eqs. 23-24).

    A_z = ∂(ż1, ż2)/∂(z1, z2) of the closed-loop error dynamics of :func:`backstepping_design`
    (SymPy Jacobian), evaluated at the given gains; the certificate P ≻ 0, AᵀP + PA ⪯ −2λP comes
    from :func:`gnc_sym.lyapunov.lyapunov_certificate` (cvxpy + Clarabel, verified with numpy).

    Returns
    -------
    dict
        ``A_z_symbolic`` (SymPy Matrix), ``A_z`` (2x2 ndarray), ``eigenvalues``, ``P``,
        ``decay_rate``, ``certificate_verified``.
    """
    d = design or backstepping_design()
    F = sp.Matrix([d["z1_dot"], d["z2_dot"]])
    Az_s = F.jacobian([z1, z2])
    if any(sp.simplify(e) != 0 for e in (F - Az_s * sp.Matrix([z1, z2]))):
        raise DesignError("the error dynamics are not linear in z")
    Az = np.array(Az_s.subs({k1: k1_val, k2: k2_val}), dtype=float)
    if record is not None:
        _record_error_dynamics(record, d, F, Az_s, Az, k1_val, k2_val)
    # certify (almost) the best rate, -max Re eig(A_z): one LMI solve instead of a bisection
    rate = 0.999 * float(-np.linalg.eigvals(Az).real.max())
    cert = lyapunov_certificate(Az, rate=rate, record=record)
    return {"A_z_symbolic": Az_s, "A_z": Az, "eigenvalues": np.linalg.eigvals(Az),
            "P": cert.P, "decay_rate": cert.rate, "certificate_verified": cert.verified}


def _record_error_dynamics(record, d, F, Az_s, Az, k1_val, k2_val):
    """The steps of 2d: the equilibrium, ż = (−K + S) z, V and V̇ = −zᵀKz."""
    Z = sp.Matrix([z1, z2])
    zd = sp.MatrixSymbol("z_dot", 2, 1)
    record.set_values({k1: k1_val, k2: k2_val})
    de = sp.Symbol("delta_e")
    record.add("The error dynamics of 2b before the law: z1_dot (eq. 14), z2_dot (eq. 15)",
               sp.Eq(zd, sp.Matrix([d["z1_dot"], -(f + b * de) - a1dot]), evaluate=False),
               "from 2b", prose=True)
    first = record.add("The closed-loop error dynamics of 2b", sp.Eq(zd, F, evaluate=False),
                       "the law (eq. 19) substituted: z1_dot = -k1 z1 + z2, z2_dot = -z1 - k2 z2",
                       follows="substitution", subs={de: d["delta_e"]})
    record.add("At (z1, z2) = (0, 0), i.e. h = h_d, w = u theta: z_dot = 0, the equilibrium",
               sp.Eq(zd, sp.zeros(2, 1), evaluate=False),
               "z_dot = A_z z with A_z invertible: the only one", follows="substitution",
               subs={z1: 0, z2: 0}, ref=first)
    Km, Sm = sp.diag(k1, k2), sp.Matrix([[0, 1], [-1, 0]])
    record.add("In matrix-vector form: z_dot = (-K + S) z", sp.Eq(zd, (-Km + Sm) * Z, evaluate=False),
               "K = diag(k1, k2) > 0, S = -S^T (eqs. 23-24)", follows="simplify", ref=first)
    record.add("A_z = -K + S at the gains", matrix_eq("A_z", Az_s), "Jacobian of z_dot in z",
               value=Az)
    V = (Z.T * Z)[0] / 2
    Vd = sp.Symbol("V_dot")
    v0 = record.add("The Lyapunov function V = z^T z / 2", sp.Eq(sp.Symbol("V"), V),
                    "eq. (25) (the candidate)", prose=True)
    v1 = record.add("V = z^T z / 2 along the error dynamics", sp.Eq(Vd, (Z.T * F)[0]),
                    "V_dot = z^T z_dot (eqs. 25-26)", follows="derivative",
                    subs={z1: F[0], z2: F[1]}, ref=v0)
    record.add("z^T S z = 0, so V_dot = -z^T K z", sp.Eq(Vd, -(Z.T * Km * Z)[0]),
               "S skew-symmetric; K > 0: V_dot negative definite, GES (Khalil Thm. 4.10)",
               follows="simplify", ref=v1)


# --------------------------------------------------------------------------------------------------
# The closed loop on the full model
# --------------------------------------------------------------------------------------------------

@functools.lru_cache(maxsize=None)
def closed_loop():
    """The full 12-state closed loop as a Model composed by signal name, and its Functions.

    The Aerosonde model (:func:`gnc_sym.models.uav.uav_model`, parameters ``p_true`` by their
    names) and the autopilot, a controller Model with states ``xi_V``, ``h_ref``, inputs the
    measured states (by name), parameters its internal model (every model parameter as
    ``<name>_ctrl``: equal to the plant's for the nominal loop, perturbed in 2f) and
    :data:`LOOP_P`, outputs ``delta_e, delta_a, delta_r, delta_t`` (and ``delta_e_raw``), are
    connected by :func:`gnc_sym.model.interconnect`. Control laws:

    - δ_e = sat((z1 + k2 z2 − α̇1 − f_c)/b_c, ±δ_e,max), z1 = h − h_ref, z2 = −w − α1,
      α1 = −k1 z1 − uθ: the law of :func:`backstepping_design` (its ``delta_e_casadi``) with the
      model's states, h_ref for h_d, and f_c, b_c = the model's f, b with the ``_ctrl`` parameters;
    - δ_t = sat(δ_t0 + kV_p (V_ref − V_a) + kV_i xi_V, 0, 1), xi_V' = V_ref − V_a ([BM12] §6.4);
    - δ_a = −k_φ φ − k_p p, δ_r = −k_r r (wings level, yaw damper);
    - h_ref' = sat(k_ref (h_d − h_ref), ±hdot_max).

    Returns
    -------
    dict
        ``model`` (the loop Model: states ``names``, parameters [p_true, p_ctrl, LOOP_P] by name),
        ``rhs`` (x, p) -> xdot, ``control`` (x, p) -> u, ``law`` (x12, h_d, p_ctrl, k1, k2) ->
        delta_e (unsaturated), ``names``, ``n_p`` (model parameter count).
    """
    return _closed_loop()


@functools.lru_cache(maxsize=None)
def _closed_loop():
    m = _model()
    n_p = m.p.shape[0]
    ctrl = Model("uav_altitude_autopilot",
                 description="backstepping on elevator, throttle PI, wings level, reference filter")
    X = {n: ctrl.input(n, unit=m.var(n).unit, doc="measured state") for n in m.state_names}
    pcv = [ctrl.param(f"{v.name}_ctrl", v.default, unit=v.unit, domain=v.domain,
                      doc=f"the controller's internal model: {v.name}") for v in m.params]
    pc = ca.vertcat(*pcv)
    dflt = {"k1": PARAMS["k1"][0], "k2": PARAMS["k2"][0], "h_d": PARAMS["h_d"][0],
            "V_ref": PARAMS["Va"][0], "delta_t0": 0.5, **LOOP}
    L = {n: ctrl.param(n, float(dflt[n])) for n in LOOP_P}
    xi, href = ctrl.state("xi_V", unit="m"), ctrl.state("h_ref", unit="m")
    xm = ca.vertcat(*[X[n] for n in m.state_names])

    f_m, b_m = f_and_b()
    S, xr, _ = _reduced_casadi()
    law_red = _backstepping_design()["delta_e_casadi"]   # the one law of 2b
    # its symbols, in the order they are replaced by the model's below
    law_syms = ca.vertcat(xr, S["h_d"], S["k1"], S["k2"], S["f"], S["b"])

    def law(x12, hd_sym, p_sym, k1s, k2s):
        """2b's law on the model: reduced states -> model states, f, b -> the model's (p_sym)."""
        fc = ca.substitute(ca.substitute(f_m, m.p, p_sym), m.x, x12)
        bc = ca.substitute(ca.substitute(b_m, m.p, p_sym), m.x, x12)
        red = ca.vertcat(*[x12[m.state_names.index(n)] for n in REDUCED_STATES])
        return ca.substitute(law_red, law_syms, ca.vertcat(red, hd_sym, k1s, k2s, fc, bc))

    de_raw = law(xm, href, pc, L["k1"], L["k2"])
    Va, _al, _be = uav.air_data(X["u"], X["v"], X["w"])
    ctrl.set_dynamics(xi_V=L["V_ref"] - Va,
                      h_ref=saturate(L["k_ref"] * (L["h_d"] - href), L["hdot_max"]))
    ctrl.output("delta_e", saturate(de_raw, L["delta_e_max"]), unit="rad")
    ctrl.output("delta_a", -L["k_phi"] * X["phi"] - L["k_p"] * X["p"], unit="rad")
    ctrl.output("delta_r", -L["k_r"] * X["r"], unit="rad")
    ctrl.output("delta_t", saturate(L["delta_t0"] + L["kV_p"] * (L["V_ref"] - Va)
                                    + L["kV_i"] * xi, 0.0, 1.0))
    ctrl.output("delta_e_raw", de_raw, unit="rad")
    loop = interconnect([m, ctrl], name="uav_altitude")
    xcl, P = loop.x, loop.p
    ucl = ca.vertcat(*[loop.signal(n) for n in m.input_names])
    rhs = ca.Function("uav_cl_rhs", [xcl, P], [loop.f_expl_expr], ["x", "p"], ["xdot"])
    control = ca.Function("uav_cl_u", [xcl, P], [ucl, loop.signal("delta_e_raw")], ["x", "p"],
                          ["u", "delta_e_raw"])
    xs = ca.SX.sym("x", m.x.shape[0])
    hd_in, k1_in, k2_in, pc_in = (ca.SX.sym("h_d"), ca.SX.sym("k1"), ca.SX.sym("k2"),
                                  ca.SX.sym("p_ctrl", n_p))
    law_fn = ca.Function("uav_backstepping", [xs, hd_in, pc_in, k1_in, k2_in],
                         [law(xs, hd_in, pc_in, k1_in, k2_in)], ["x", "h_d", "p_ctrl", "k1", "k2"],
                         ["delta_e"])
    assert loop.state_names == m.state_names + EXTRA_STATES
    return {"model": loop, "rhs": rhs, "control": control, "law": law_fn, "n_p": n_p,
            "names": loop.state_names, "law_expr": law, "X": {n: loop.sym(n) for n in m.state_names}}


def _loop_values(p, tr):
    """The loop's settings by name (:data:`LOOP_P`) for the resolved parameters and trim."""
    return {"k1": p["k1"], "k2": p["k2"], "h_d": p["h_d"], "V_ref": p["Va"],
            "delta_t0": tr.delta_t, **{n: LOOP[n] for n in LOOP_P if n in LOOP}}


def _trim(p):
    """The wings-level trim at ``p['Va']``; no trim is a refusal naming ``Va``."""
    try:
        return uav.trim(p["Va"], model=_model(), h=LOOP["h0"])
    except DesignError as e:
        raise DesignError(f"parameter 'Va': {e}") from None


def _climb_time(p):
    """Duration (s) of the rate-limited part of the reference, LOOP['h0'] -> h_d at
    LOOP['hdot_max']: |h_d - h0| / hdot_max (the exam's 50 m step: 20 s)."""
    return abs(p["h_d"] - LOOP["h0"]) / LOOP["hdot_max"]


def _horizon(p, T_min):
    """Horizon covering any step: max(T_min, climb + LOOP['T_settle']) with the climb of
    :func:`_climb_time`, so a run ends settled rather than mid-climb (the exam's defaults keep
    T_min: LOOP['T'] = 60 s nominal, MC['T'] = 30 s Monte Carlo)."""
    return max(float(T_min), _climb_time(p) + LOOP["T_settle"])


def _prepare(params, steps=None, T=None):
    """The nominal closed-loop run's setup, shared by every run of the loop.

    Returns
    -------
    p (resolved parameters), tr (trim at Va, level at LOOP['h0']), pv (model parameter values),
    x0 (closed-loop start state: the trim, xi_V = 0, h_ref = h0), dt, N (``steps``, else
    T / dt, else T = :func:`_horizon` (p, LOOP['T'])), P (the nominal parameter vector
    [p_true, p_ctrl, loop]).
    """
    p = _resolve(params)
    tr = _trim(p)
    pv = _model().param_values()
    x0 = np.concatenate([tr.x, [0.0, LOOP["h0"]]])
    dt = LOOP["dt"]
    if T is None:
        T = _horizon(p, LOOP["T"])
    N = int(steps) if steps else int(round(T / dt))
    P = closed_loop()["model"].param_values(_loop_values(p, tr))
    return p, tr, pv, x0, dt, N, P


@functools.lru_cache(maxsize=None)
def _named_step(dt):
    """The loop Model's RK4 step (named: parameters by name), the law evaluated in every stage."""
    return closed_loop()["model"].step(dt, name=f"uav_cl_step_{int(round(dt * 1e6))}us")


def _step(dt):
    """The same step as ``(x, p) -> (x_next, y)`` with p in the loop's parameter order: one step
    (and one compiled library) for the nominal run, its benchmark, 2f's Monte Carlo and the sweep."""
    return _named_step(dt).autonomous()


def run_altitude_step(params=None, steps=None, backend="c"):
    """Simulate the altitude step LOOP['h0'] -> h_d on the full model (RK4, generated C), for
    ``steps`` steps, else over :func:`_horizon` (60 s for the exam's 50 m step; a 200 m step
    climbs 80 s at hdot_max and gets 90 s).

    Returns
    -------
    dict
        ``result`` (:class:`gnc_sym.simulate.SimResult`), ``u`` (controls per stored step),
        ``trim``, ``params``, ``summary`` (final altitude error, airspeed error, settling time,
        largest |δ_e|, elevator saturated or not).
    """
    p, tr, _pv, x0, dt, N, P = _prepare(params, steps)
    cl = closed_loop()
    res = simulate(_step(dt), x0, N, params=P, backend=backend, state_names=cl["names"], dt=dt)
    ctrl = cl["control"].map(N + 1)
    U, de_raw = ctrl(res.x.T, P)
    U = np.array(U).T
    de_raw = np.array(de_raw).ravel()
    Va = np.sqrt(res["u"] ** 2 + res["v"] ** 2 + res["w"] ** 2)
    err = res["h"] - p["h_d"]
    outside = np.flatnonzero(np.abs(err) > MC["tolerance"])
    t_settle = float(res.t[outside[-1] + 1]) if outside.size and outside[-1] + 1 < len(res.t) else (
        0.0 if not outside.size else math.inf)
    summary = {"h_final": float(res["h"][-1]), "h_error_final": float(err[-1]),
               "Va_error_final": float(Va[-1] - p["Va"]),
               "Va_error_max_last_10s": float(np.abs(Va[-int(10 / dt):] - p["Va"]).max()),
               "settling_time_1m": t_settle, **({} if math.isfinite(t_settle) else {
                   "settling_time_1m_reason": "the altitude error is still above 1 m at the "
                                              "end of the run"}),
               "delta_e_max_abs": float(np.abs(de_raw).max()),
               "elevator_saturated": bool(np.abs(de_raw).max() > LOOP["delta_e_max"]),
               "steps": N, "dt": dt, "backend": res.backend}
    return {"result": res, "u": U, "Va": Va, "trim": tr, "params": p, "summary": summary}


def internal_dynamics(params=None):
    """Eigenvalues of the full closed loop linearised at the trim, sorted into the z-modes,
    the pitch internal dynamics and the rest (ERRATA 17; Khalil §13.2 zero dynamics).

    The exact Jacobian of the closed-loop right-hand side (AD, no saturation active at trim) is
    evaluated at the trim. The two eigenvalues equal to eig(A_z) are the backstepping error
    system; the lightly damped complex pair is the short-period-like pitch mode that V does not
    contain. Also returned: the spectral radius of the same loop with the controller sampled and
    held (ZOH) at Ts = 2, 5, 10 ms: a sampled implementation of this law needs a fast rate.

    Returns
    -------
    dict
        ``eigenvalues`` (all), ``pitch_mode`` (complex pair), ``pitch_damping``,
        ``pitch_frequency`` (rad/s), ``sampled_spectral_radius`` {Ts: rho}.
    """
    p, tr, pv, x0, _dt, _N, P = _prepare(params)
    cl = closed_loop()
    x0 = x0.copy()
    x0[2] = x0[13] = p["h_d"]          # the equilibrium: h = h_ref = h_d (no reference motion)
    xs = ca.SX.sym("x", len(x0))
    J = ca.Function("J", [xs], [ca.jacobian(cl["rhs"](xs, P), xs)])
    A = np.array(J(x0))
    ev = np.linalg.eigvals(A)
    cplx = ev[ev.imag > 1e-9]
    pitch = cplx[np.argmax(np.abs(cplx.imag))]
    # sampled-data loop: plant with u held, u = kappa(x_k)
    m = _model()
    us = ca.SX.sym("u", 4)
    fa = ca.vertcat(ca.substitute(m.f_expl_expr, ca.vertcat(m.u, m.p), ca.vertcat(us, pv)),
                    ca.SX.zeros(2))
    fa = ca.substitute(fa, m.x, xs[:12])
    Au = np.array(ca.Function("Au", [xs, us], [ca.jacobian(fa, xs), ca.jacobian(fa, us)])(
        x0, tr.u)[0])
    Bu = np.array(ca.Function("Bu", [xs, us], [ca.jacobian(fa, us)])(x0, tr.u))
    K = np.array(ca.Function("K", [xs], [ca.jacobian(cl["control"](xs, P)[0], xs)])(x0))
    # the two reference/integrator states keep their continuous dynamics in A (rows 12, 13)
    Ar = A.copy()
    Ar[:12, :] = Au[:12, :]
    rho = {}
    n = A.shape[0]
    for Ts in (0.002, 0.005, 0.01):
        zoh = c2d(StateSpace(Ar, Bu), Ts, cache=True)  # zero-order hold: Φ = e^{A Ts}, Γ = ∫ e^{A s} ds B
        Phi, Gam = zoh.A, zoh.B
        # p_n, p_e, psi are pure integrators that nothing feeds back (eigenvalue 1): left out
        keep = [i for i in range(n) if cl["names"][i] not in ("p_n", "p_e", "psi")]
        Acl = (Phi + Gam @ K)[np.ix_(keep, keep)]
        rho[Ts] = float(np.abs(np.linalg.eigvals(Acl)).max())
    return {"eigenvalues": ev, "pitch_mode": pitch,
            "pitch_damping": float(-pitch.real / abs(pitch)),
            "pitch_frequency": float(abs(pitch)), "sampled_spectral_radius": rho}


def _sampling_bound(rho):
    """The largest checked sample time Ts such that every checked Ts' <= Ts gives a stable
    sampled loop (spectral radius < 1), from ``internal_dynamics()['sampled_spectral_radius']``;
    None when even the fastest checked rate is unstable."""
    bound = None
    for Ts in sorted(rho):
        if rho[Ts] >= 1.0:
            break
        bound = Ts
    return bound


def _sampling_sentence(rho):
    """One sentence on the sample rate an implementation of the law needs (2d, example.c)."""
    bound = _sampling_bound(rho)
    head = ("the simulations here evaluate the law continuously (at every RK4 stage); a sampled "
            "implementation ")
    if bound is None:
        return head + (f"is unstable at every rate checked (down to Ts = {min(rho) * 1e3:g} ms): "
                       "run it faster than that or redesign it in discrete time")
    return head + f"must run at Ts <= {bound * 1e3:g} ms (the exported C states this in example.c)"


# --------------------------------------------------------------------------------------------------
# 2e
# --------------------------------------------------------------------------------------------------

_SENSORS = {
    "h": "altimeter (barometric) or GNSS/INS altitude",
    "h_d": "reference from the guidance / autopilot (not measured)",
    "u": "INS/GNSS body velocity; with no wind V_a cos(alpha) cos(beta) from air data",
    "v": "INS/GNSS body velocity; with no wind V_a sin(beta) from air data (pitot + vanes)",
    "w": "INS/GNSS body velocity; with no wind V_a sin(alpha) cos(beta) from air data",
    "phi": "attitude from the INS/AHRS (IMU + GNSS/magnetometer aiding)",
    "theta": "attitude from the INS/AHRS (IMU + GNSS/magnetometer aiding)",
    "p": "IMU rate gyro",
    "q": "IMU rate gyro",
    "r": "IMU rate gyro",
}


def signals_and_sensors():
    """The signals δ_e reads, found from the free symbols of the law with the model's f and b.

    The law δ_e = (z1 + k2 z2 − α̇1 − f)/b written out in the model's symbols (f, b from ẇ,
    α̇1 from 2c) is a CasADi expression; ``casadi.symvar`` lists its symbols, and those that are
    states or the reference (not parameters or gains) are the signals. V_a and α enter through
    u, v, w; with wind they must come from air data (pitot tube, α/β vanes).

    Returns
    -------
    dict
        ``signals`` (list of names), ``sensors`` {signal: sensor}, ``air_data`` (str).
    """
    cl = closed_loop()
    m = _model()
    hd_s = ca.SX.sym("h_d")
    expr = cl["law_expr"](m.x, hd_s, m.p, ca.SX.sym("k1"), ca.SX.sym("k2"))
    names = {s.name() for s in ca.symvar(expr)}
    signals = [n for n in m.state_names + ["h_d"] if n in names]
    sensors = {s: _SENSORS.get(s, "?") for s in signals}
    sensors["V_a, alpha (in f, b through u, v, w)"] = ("air-data system: pitot-static airspeed, "
                                                       "alpha/beta vanes (required with wind)")
    return {"signals": signals, "sensors": sensors,
            "not_read": [n for n in m.state_names if n not in signals]}


# --------------------------------------------------------------------------------------------------
# 2f
# --------------------------------------------------------------------------------------------------

def _mc_params(p, tr, pv, M, seed):
    """Per-run parameters by name: the controller's ``<name>_ctrl`` of MC['perturbed'] times
    independent uniform factors in 1 ± MC['spread'] (the true plant at its defaults)."""
    m = _model()
    rng = np.random.default_rng(seed)
    factors = 1 + rng.uniform(-MC["spread"], MC["spread"], size=(M, len(MC["perturbed"])))
    named = {f"{n}_ctrl": pv[m.param_names.index(n)] * factors[:, i]
             for i, n in enumerate(MC["perturbed"])}
    return {**_loop_values(p, tr), **named}, factors


def _some_runs(P, M, which):
    """The Monte Carlo parameters ``P`` (by name) of the runs ``which`` (indices or a slice):
    per-run arrays (one value for each of the M runs) indexed, shared values kept."""
    return {k: (np.asarray(v)[which] if np.ndim(v) == 1 and len(v) == M else v)
            for k, v in P.items()}


#: The final states 2f's statistics read (and that a cached Monte Carlo is checked on).
_MC_FINAL = ("h", "u", "v", "w")


def _mc_runs(dt, x0, N, P, M, openmp, backend):
    """The M runs of 2f's Monte Carlo in generated C: the final ``h, u, v, w`` of every run, the
    run's ``parallel`` and ``backend`` and its ``wall_time_s``.

    Deterministic (fixed inputs, one compiled step), so it is kept across runs by
    :func:`gnc_sym.resultcache.cached`, keyed on the package source and every input; a loaded
    entry is used only after two of its runs (the worst and one drawn at random) are flown again
    and give the same final states bit for bit. ``wall_time_s`` is then the wall time of the run
    that produced the numbers.
    """
    from gnc_sym.resultcache import cached

    step = _named_step(dt)

    def compute():
        t0 = time.perf_counter()
        res = monte_carlo(step, x0, N, P, openmp=openmp, backend=backend, check_finite=False)
        wall = time.perf_counter() - t0
        fin = res.final_dict()
        return {"final": {n: np.array(fin[n]) for n in _MC_FINAL}, "parallel": res.parallel,
                "backend": res.backend, "wall_time_s": wall}

    def check(v):
        fin = v["final"]
        if any(np.shape(fin[n]) != (M,) for n in _MC_FINAL):
            return False
        err = np.abs(fin["h"] - np.asarray(P["h_d"]))
        rows = sorted({int(np.nanargmax(np.where(np.isfinite(err), err, np.inf))),
                       int(np.random.default_rng().integers(M))})
        sub = _some_runs(P, M, rows)
        again = monte_carlo(step, x0, N, sub, openmp=False, backend=backend,
                            check_finite=False).final_dict()
        return all(np.array_equal(np.asarray(again[n]), fin[n][rows], equal_nan=True)
                   for n in _MC_FINAL)

    return cached("problem2.monte_carlo", {"dt": dt, "x0": np.asarray(x0, float), "N": int(N),
                                           "P": P, "M": M, "openmp": bool(openmp),
                                           "backend": backend}, compute, check)


def monte_carlo_robustness(params=None, runs=None, T=None, openmp=True, backend="c", seed=None):
    """2f: the nominal law against a true plant, with the controller's parameters perturbed.

    Each run j flies the altitude step of :func:`run_altitude_step` on the full nonlinear model
    with the true (nominal Aerosonde) parameters, while the controller's internal model (its f
    and b) uses parameters MC['perturbed'] multiplied by independent uniform factors in
    1 ± MC['spread']. ``step.fold(N).map(M, "openmp")`` in generated C (:func:`monte_carlo`).

    Returns
    -------
    dict
        ``runs``, ``T``, ``perturbed``, ``spread``, altitude-error statistics at T
        (``h_error_mean``, ``h_error_std``, ``h_error_abs_max``, ``h_error_abs_p95``,
        ``fraction_within_1m``), ``Va_error_abs_max``, ``diverged``, ``wall_time_s``,
        ``parallel``, ``backend``, ``worst_factors`` ({name: factor} of the worst run),
        ``robust`` (all runs within the nominal tolerance), and per run ``errors`` (h(T) − h_d)
        and ``factors`` (M × len(perturbed)) as arrays.
    """
    if T is None:
        # long enough for any step (the exam's 50 m step: 20 + 10 = MC['T'] = 30 s), so the
        # statistics measure the model error, not a transient still under way
        T = _horizon(_resolve(params), MC["T"])
    T = float(T)
    p, tr, pv, x0, dt, N, _P = _prepare(params, T=T)
    M = int(runs or MC["runs"])
    P, factors = _mc_params(p, tr, pv, M, MC["seed"] if seed is None else seed)
    runs_out = _mc_runs(dt, x0, N, P, M, openmp, backend)
    wall = runs_out["wall_time_s"]
    fin = runs_out["final"]
    err = fin["h"] - p["h_d"]
    Va = np.sqrt(fin["u"] ** 2 + fin["v"] ** 2 + fin["w"] ** 2)
    ok = np.isfinite(err) & np.isfinite(Va)
    e = err[ok]
    worst = int(np.nanargmax(np.where(ok, np.abs(err), np.inf)))
    within = np.abs(err) <= MC["tolerance"]
    out = {"runs": M, "T": T, "dt": dt, "perturbed": list(MC["perturbed"]), "spread": MC["spread"],
           "h_error_mean": float(e.mean()) if e.size else math.nan,
           "h_error_std": float(e.std()) if e.size else math.nan,
           "h_error_abs_max": float(np.abs(e).max()) if e.size else math.nan,
           "h_error_abs_p95": float(np.percentile(np.abs(e), 95)) if e.size else math.nan,
           "fraction_within_1m": float(within.mean()),
           "Va_error_abs_max": float(np.abs(Va[ok] - p["Va"]).max()) if e.size else math.nan,
           "diverged": int((~ok).sum()),
           "worst_factors": {n: float(factors[worst, i]) for i, n in enumerate(MC["perturbed"])},
           "wall_time_s": wall, "parallel": runs_out["parallel"], "backend": runs_out["backend"]}
    out["robust"] = bool(out["diverged"] == 0 and out["fraction_within_1m"] == 1.0)
    out["errors"] = err
    out["factors"] = factors
    return out


#: Domains of the loop parameters LOOP_P (the --set ranges of ``gnc-sym montecarlo uav-altitude``).
LOOP_DOMAINS = {"k1": "positive", "k2": "positive", "h_d": "positive", "V_ref": "positive",
                "delta_t0": "nonnegative", "kV_p": "nonnegative", "kV_i": "nonnegative",
                "hdot_max": "positive", "k_ref": "positive", "k_phi": "nonnegative",
                "k_p": "nonnegative", "k_r": "nonnegative", "delta_e_max": "positive"}


def sweep_problem(params=None, T=None, steps=None):
    """2f's study as a :class:`gnc_sym.sweep.SweepProblem`: every element of the loop's parameter
    vector by name, the controller model's MC['perturbed'] parameters drawn uniformly in
    1 ± MC['spread'] of their nominal values by default.

    Parameter names: the true plant's model parameters by their model names (``m``, ``C_L0``,
    ...), the controller's internal model as ``<name>_ctrl`` (``m_ctrl``, ...), and LOOP_P
    (``k1``, ``k2``, ``h_d``, ``V_ref``, ...). Metrics at the end of the horizon T (the 2f
    horizon of :func:`_horizon` by default), computed in the compiled code:
    ``h_error_abs`` = |h(T) − h_d| (m, the worst run's), ``h_error`` = h(T) − h_d (m) and
    ``Va_error_abs`` = |√(u² + v² + w²) − V_ref| (m/s).
    """
    from gnc_sym.sweep import SweepProblem, Uniform

    if T is None and not steps:
        T = _horizon(_resolve(params), MC["T"])
    p, tr, pv, x0, dt, N, P = _prepare(params, steps=steps, T=T)
    m = _model()
    cl = closed_loop()
    named = _named_step(dt)
    names = named.param_names   # [p_true, p_ctrl (<name>_ctrl), LOOP_P]: the loop's, by name

    def metrics(x, q):
        err = x["h"] - q["h_d"]
        Va = ca.sqrt(x["u"] ** 2 + x["v"] ** 2 + x["w"] ** 2)
        return {"h_error_abs": ca.fabs(err), "h_error": err,
                "Va_error_abs": ca.fabs(Va - q["V_ref"])}

    s = MC["spread"]
    vary = {}
    for n in MC["perturbed"]:
        v = float(pv[m.param_names.index(n)])
        lo, hi = sorted((v * (1 - s), v * (1 + s)))
        vary[f"{n}_ctrl"] = Uniform(lo, hi)
    return SweepProblem(name="uav_altitude", step=named, x0=dict(zip(cl["names"], x0)), N=N,
                        params=dict(zip(names, map(float, P))), domains=LOOP_DOMAINS,
                        metrics=metrics, vary=vary, worst="h_error_abs",
                        units={"h_error_abs": "m", "h_error": "m", "Va_error_abs": "m/s"})


# --------------------------------------------------------------------------------------------------
# solve, text, report
# --------------------------------------------------------------------------------------------------

def _answer_2a(p, record=None):
    red = reduced_kinematics(record=record)
    return {"assumptions": red["assumptions"], "h_dot": red["h_dot"],
            "theta_dot": red["theta_dot"], "first_order": red["first_order"]}


def _answer_2b(p, record=None):
    tr = _trim(p)
    vc = virtual_control_choice()
    if record is not None:
        _record_choice(record, vc)
    d = backstepping_design() if record is None else _backstepping_design_record(record)
    f_m, b_m = f_and_b()
    if record is not None:
        record.add("f from the model's w_dot = f + b delta_e", sp.Eq(f, to_sympy(f_m)),
                   "f = w_dot at delta_e = 0 (eq. 16)", follows="model", model=f_m)
        record.add("b from the model's w_dot = f + b delta_e", sp.Eq(b, to_sympy(b_m)),
                   "b = d(w_dot)/d(delta_e) (eq. 17; affine: checked)", follows="model",
                   model=b_m)
        m = _model()
        fb = ca.Function("fb", [m.x, m.u, m.p], [f_m, b_m])
        f_t, b_t = (float(v) for v in fb(tr.x, tr.u, m.param_values()))
        record.set_values({f: f_t, b: b_t})
        record.add("The trim the loop flies about: w_dot = 0 there, so delta_e = -f/b at the "
                   "trim state", sp.Eq(sp.Symbol("delta_e"), -f / b),
                   "gnc_sym.models.uav.trim, wings level (alpha, theta, delta_t: "
                   f"{tr.alpha:.6g}, {tr.theta:.6g}, {tr.delta_t:.6g}); f, b at the trim "
                   "state", value=tr.delta_e)
    return {"virtual_control": vc["virtual_control"], "virtual_control_reason": vc["reason"],
            "contains_delta_e": vc["contains_delta_e"],
            "z1": d["z1"], "z1_printed": PRINTED["z1"], "alpha1": d["alpha1"], "z2": d["z2"],
            "delta_e": d["delta_e"], "V": d["V"], "V_dot": d["V_dot"],
            "V_dot_verified": d["V_dot_verified"] and d["V_dot_verified_states"],
            "f": display_expr(f_m), "b": display_expr(b_m),
            "trim": {"alpha": tr.alpha, "theta": tr.theta, "delta_e": tr.delta_e,
                     "delta_t": tr.delta_t, "Va": tr.Va, "residual": tr.residual}}


def _answer_2c(p, record=None):
    ad = alpha1_dot(record=record)
    hand = -k1 * (u * theta - w) - u * q
    if record is not None:
        record.add("The hand result of the exam (eq. 22)", sp.Eq(a1dot, hand),
                   "u_dot = 0, theta_dot = q, h_dot = u theta - w", follows="simplify",
                   symbol_names=LATEX_NAMES)
    return {"alpha1_dot": ad["sympy"], "equals_hand_result": bool(check_identity(ad["sympy"], hand)),
            "hand_result": hand}


def _answer_2d(p, record=None):
    ez = error_dynamics(p["k1"], p["k2"], backstepping_design(), record=record)
    internal = internal_dynamics(p)
    ev = ez["eigenvalues"]
    stab = (f"(z1, z2) = (0, 0) is globally exponentially stable for k1, k2 > 0: V = (z1^2 + z2^2)/2 "
            f"gives V_dot = -k1 z1^2 - k2 z2^2 <= -2 min(k1, k2) V (z^T S z = 0), so "
            f"|z(t)| <= exp(-{min(p['k1'], p['k2']):.3g} t)|z(0)|; the LMI certificate P proves the "
            f"rate {ez['decay_rate']:.4g} 1/s (eig(A_z) = {', '.join(f'{x:.4g}' for x in ev)}). "
            "This holds for the reduced error system (z1, z2) only (ERRATA 17).")
    pm = internal["pitch_mode"]
    not_covered = [
        "theta and q are internal dynamics: delta_e also drives q_dot through C_mdelta_e, and V "
        "does not contain them (ERRATA 17)",
        f"linearised at the trim, the full closed loop has the lightly damped pitch mode "
        f"{pm.real:.3f} ± {abs(pm.imag):.3f}j rad/s (damping ratio {internal['pitch_damping']:.3f}): "
        "stable, but it is not part of the proof",
        "sampled and held (ZOH), the same law destabilises that mode unless fast: spectral radius "
        + ", ".join(f"{r:.4f} at Ts = {Ts * 1e3:g} ms" for Ts, r in
                    internal["sampled_spectral_radius"].items())
        + "; " + _sampling_sentence(internal["sampled_spectral_radius"]),
        "the reduced model: small phi, theta; v phi ≈ 0, r phi ≈ 0; u_dot = 0 (V_a held); no wind; "
        "exact knowledge of f and b (see 2f)",
        "h_d constant: a moving reference adds -h_d_dot to z1_dot (the loop uses a rate-limited "
        "reference and accepts the lag h_d_dot/k1 during the climb)",
    ]
    if record is not None:
        sr, si = sp.symbols("sigma_p omega_p")
        record.set_values({sr: float(pm.real), si: float(abs(pm.imag))})
        record.add("What the proof does not cover: the pitch internal dynamics, the mode "
                   f"{pm.real:.3f} ± {abs(pm.imag):.3f}j rad/s and its damping ratio",
                   sp.Eq(sp.Symbol("zeta_p"), -sr / sp.sqrt(sr ** 2 + si ** 2)),
                   not_covered[1] + " (zeta = -sigma/|s| of the mode s = sigma ± j omega)",
                   value=internal["pitch_damping"])
    return {"equilibrium": [0.0, 0.0], "equilibrium_states": {"h": h_d, "w": u * theta},
            "A_z_symbolic": ez["A_z_symbolic"], "A_z": ez["A_z"], "eigenvalues": ev,
            "stability": stab, "P": ez["P"], "decay_rate": ez["decay_rate"],
            "certificate_verified": ez["certificate_verified"], "not_covered": not_covered,
            "pitch_mode": pm, "pitch_damping": internal["pitch_damping"],
            "sampled_spectral_radius": {f"{Ts:g}": r for Ts, r in
                                        internal["sampled_spectral_radius"].items()}}


def _answer_2e(p, record=None):
    sig = signals_and_sensors()
    if record is not None:
        d = backstepping_design()
        f_m, b_m = f_and_b()
        ad = alpha1_dot()
        law = d["delta_e"]
        de = sp.Symbol("delta_e")
        m = _model()
        fm, bm = to_sympy(f_m), to_sympy(b_m)
        record.add("The model's w_dot is affine in delta_e: w_dot = f + b delta_e, with f and b "
                   "read off the model", sp.Eq(to_sympy(m.dot("w")), fm + bm * de,
                                               evaluate=False),
                   "f = w_dot at delta_e = 0, b = d w_dot / d delta_e (eqs. 16-17)",
                   follows="identity")
        record.add("2b asks z2_dot = -z1 - k2 z2, with z2 = -w - alpha1 so "
                   "z2_dot = -(f + b delta_e) - alpha1_dot",
                   sp.Eq(-(f + b * de) - a1dot, -z1 - k2 * z2),
                   "eq. (19) of 2b: the design requirement (a premise, nothing to check)",
                   symbol_names=LATEX_NAMES, prose=True)
        record.add("The law of 2b solves it for delta_e", sp.Eq(de, law), "eq. (19)",
                   follows="solve", symbol_names=LATEX_NAMES)
        subs = {z1: h - h_d, z2: -w - d["alpha1"].subs(z1, h - h_d), a1dot: ad["sympy"]}
        full = law.subs({alpha1: d["alpha1"]}).subs(subs)
        record.add("Written in the states: z1 = h - h_d, z2 = -w - alpha1, alpha1_dot of 2c",
                   sp.Eq(de, full), "substitution", follows="substitution", subs=subs,
                   symbol_names=LATEX_NAMES)
        cl = closed_loop()
        law_sx = cl["law_expr"](m.x, ca.SX.sym("h_d"), m.p, ca.SX.sym("k1"), ca.SX.sym("k2"))
        on_model = to_sympy(law_sx)
        record.add("With the model's f and b: the law on the model (its CasADi expression)",
                   sp.Eq(de, on_model), "f, b of the model's w_dot substituted (checked at "
                   "random points)", follows="points", subs={f: fm, b: bm})
        record.add("The same, checked against the CasADi law the simulations fly",
                   sp.Eq(de, on_model), "closed_loop()['law_expr']", follows="model",
                   model=law_sx)
        record.add("The signals the law reads: its free symbols that are states or the "
                   "reference", sp.Eq(sp.Symbol("signals"), sp.FiniteSet(
                       *[sp.Symbol(n) for n in sig["signals"]]), evaluate=False),
                   "free symbols of the law on the model (parameters and gains are known)",
                   follows="free_symbols", among=m.state_names + ["h_d"], value=sig["signals"])
        record.add("The sensors for them", None, "INS/GNSS, IMU, altimeter, air data",
                   value=sig["sensors"], prose=True)
    return {"signals": sig["signals"], "sensors": sig["sensors"], "not_read": sig["not_read"]}


def _answer_2f(p, record=None, data=None):
    data = data or {}
    mc = data.get("mc") or monte_carlo_robustness(p)
    step = data.get("step") or run_altitude_step(p)   # the nominal loop: 2f's reference
    out = {k: v for k, v in mc.items() if k not in ("errors", "factors")}
    ns = step["summary"]
    out["nominal_step"] = {k: ns[k] for k in (
        "h_error_final", "Va_error_final", "settling_time_1m", "delta_e_max_abs",
        "elevator_saturated")}
    out["nominal_step"]["T"] = float(step["result"].t[-1])
    out["reason"] = (
        f"with the controller's {', '.join(MC['perturbed'])} off by up to ±{MC['spread']:.0%}, "
        f"{(1 - mc['fraction_within_1m']) * 100:.1f} % of {mc['runs']} runs end more than "
        f"{MC['tolerance']:g} m from h_d (largest |h - h_d| = {mc['h_error_abs_max']:.3g} m, "
        f"{mc['diverged']} diverged): the law cancels f and divides by b, so a model error "
        "becomes a persistent disturbance in z_dot, and without integral action the altitude "
        "keeps a steady offset. Backstepping needs an accurate model (the exam's answer: No).")
    if record is not None:
        d = backstepping_design()
        fh, bh = sp.symbols("f_hat b_hat")
        de = sp.Symbol("delta_e")
        law_hat = d["delta_e"].subs({f: fh, b: bh})
        record.add("2b's error variable", sp.Eq(z2, -w - alpha1),
                   "the definition of z2 in 2b (nothing to check)", prose=True)
        first = record.add("2b asks its derivative along w_dot = f + b delta_e (the true plant) "
                           "to be -z1 - k2 z2", sp.Eq(-z1 - k2 * z2, -(f + b * de) - a1dot),
                           "chain rule (checked); the left side is the target of eq. (19)",
                           follows="derivative", subs={w: f + b * de, alpha1: a1dot},
                           symbol_names=LATEX_NAMES)
        record.add("The law of 2b solves it for delta_e", sp.Eq(de, d["delta_e"]), "eq. (19)",
                   follows="solve", symbol_names=LATEX_NAMES)
        record.add("The law uses the controller's model f_hat, b_hat", sp.Eq(de, law_hat),
                   "eq. (19) with the internal model", follows="substitution",
                   subs={f: fh, b: bh}, symbol_names=LATEX_NAMES)
        z2d = -(f + b * de) - a1dot
        true = record.add("The true error dynamics with that law",
                          sp.Eq(sp.Symbol("z2_dot"), z2d.subs(de, law_hat)), "substitution",
                          follows="substitution", subs={de: law_hat}, ref=first,
                          symbol_names=LATEX_NAMES)
        record.add("With b_hat = b: the target dynamics plus the model error f_hat - f, a "
                   "persistent disturbance", sp.Eq(sp.Symbol("z2_dot"), -z1 - k2 * z2 + fh - f),
                   "substitution (checked)", follows="substitution", subs={bh: b}, ref=true,
                   symbol_names=LATEX_NAMES)
        record.add("Monte Carlo on the full nonlinear loop", None,
                   f"{mc['runs']} runs, controller parameters {', '.join(MC['perturbed'])} "
                   f"x U(1 ± {MC['spread']:g}) (generated C)",
                   value={"fraction_within_1m": mc["fraction_within_1m"],
                          "h_error_abs_max": mc["h_error_abs_max"], "diverged": mc["diverged"]},
                   prose=True)
        record.add("So the law is not robust", None, out["reason"], value=out["robust"],
                   prose=True)
    return out, {"step": step, "mc": mc}


def answer(key, params=None, record=None, data=None):
    """The answer to one sub-question (``"2a"`` … ``"2f"``), as :func:`solve` gives it.

    With ``record`` (a :class:`gnc_sym.derivation.Derivation`) the reasoning writes its steps;
    ``data`` (a solved result's ``data``: ``step``, ``mc``) spares 2f its runs. Returns
    ``(answer, params)``.
    """
    p = _resolve(params)
    _trim(p)   # the refusal of solve for a Va without a trim, before any work
    ans = (_answer_2f(p, record=record, data=data) if key == "2f"
           else _ANSWERS[key](p, record=record))
    return (ans[0] if key == "2f" else ans), dict(p)


_ANSWERS = {"2a": _answer_2a, "2b": _answer_2b, "2c": _answer_2c, "2d": _answer_2d,
            "2e": _answer_2e, "2f": _answer_2f}


def solve(params=None):
    """Answer 2a-2f from the model for the given Va, h_d, k1, k2 (contract keys of DESIGN.md).

    Raises
    ------
    ParameterError
        Unknown parameter, not a number, k1 <= 0, k2 <= 0, Va <= 0, h_d <= 0.
    DesignError
        No wings-level trim at Va (e.g. far below stall, or throttle > 1).
    """
    p = _resolve(params)
    _trim(p)
    result = Result({k: _ANSWERS[k](p) for k in ("2a", "2b", "2c", "2d", "2e")})
    result["2f"], data = _answer_2f(p)
    result["params"] = dict(p)
    # the arrays behind the report's figures (not serialised): the nominal step and the runs
    result.data.update(data)
    return result


# --------------------------------------------------------------------------------------------------
# Scenarios and code generation
# --------------------------------------------------------------------------------------------------

def _numpy_rhs():
    """Plain-numpy closed-loop right-hand side, translated from the CasADi graph (SymPy lambdify)."""
    rhs = closed_loop()["rhs"]
    xs, ps = ca.SX.sym("x", rhs.size1_in(0)), ca.SX.sym("p", rhs.size1_in(1))
    e = rhs(xs, ps)
    xsy = sp.symbols(f"x0:{xs.shape[0]}")
    psy = sp.symbols(f"p0:{ps.shape[0]}")
    syms = {f"x_{i}": xsy[i] for i in range(xs.shape[0])}
    syms.update({f"p_{i}": psy[i] for i in range(ps.shape[0])})
    ex = to_sympy(e, symbols=syms)
    fn = sp.lambdify([xsy, psy], list(ex), modules="numpy", cse=True)
    return lambda x, p: np.array(fn(x, p), float)


class _AltitudeScenario:
    """``uav-altitude``: altitude step on the full model, generated C."""

    #: memory of a run per step (trajectory, step outputs and their work copies), for --steps
    bytes_per_step = 1024

    def simulate(self, steps=None, out=None, plots=None, force=False, params=None):
        if out is not None:   # every refusal before the run
            check_output_file(out, force)
        if plots is not None:
            prepare_out_dir(plots, force, create=False)
        sim = run_altitude_step(params, steps=steps)
        summary = dict(sim["summary"])
        if plots is not None:
            fig = prepare_out_dir(plots, force=True) / "uav_altitude.png"   # checked above
            from gnc_sym.derivations.problem2_report import _plot_step

            _plot_step(sim, fig)
            summary["figure"] = str(fig)
        if out is not None:
            sim["result"].to_csv(out, force=force)
        summary["params"] = sim["params"]
        summary["settled"] = bool(abs(summary["h_error_final"]) <= 1.0
                                  and abs(summary["Va_error_final"]) <= 1.0)
        return summary

    def bench(self, steps=None):
        _p, _tr, _pv, x0, dt, N, P = _prepare(None, steps)
        cl = closed_loop()
        step = _step(dt)
        simulate(step, x0, N, params=P, backend="c", state_names=cl["names"], dt=dt)  # compile
        t0 = time.perf_counter()
        rc = simulate(step, x0, N, params=P, backend="c", state_names=cl["names"], dt=dt)
        t_c = (time.perf_counter() - t0) / N
        Nv = min(N, 500)
        t0 = time.perf_counter()
        rv = simulate(step, x0, Nv, params=P, backend="vm", state_names=cl["names"], dt=dt)
        t_vm = (time.perf_counter() - t0) / Nv
        fnp = _numpy_rhs()
        Nn = min(N, 200)
        x = x0.copy()
        t0 = time.perf_counter()
        for _ in range(Nn):   # the plain per-step numpy loop of the contract
            x = rk4(lambda xx: fnp(xx, P), x, dt)
        t_np = (time.perf_counter() - t0) / Nn
        agree_vm = float(np.abs(rv.x[-1] - rc.x[Nv]).max())
        agree_np = float(np.abs(x - rc.x[Nn]).max())
        if agree_vm > 1e-8 or agree_np > 1e-6:
            raise DesignError(f"uav-altitude: backends disagree (vm {agree_vm:.2e}, numpy {agree_np:.2e})")
        return {"steps": N, "dt": dt, "final_state": rc.final(),
                "ns_per_step": {"generated_c": t_c * 1e9, "casadi_vm": t_vm * 1e9,
                                "numpy_loop": t_np * 1e9}}


class _MonteCarloScenario:
    """``uav-montecarlo``: the 2f Monte Carlo, serial against OpenMP (generated C)."""

    bytes_per_step = 64   # final states only (fold): memory is not what bounds --steps here...
    max_steps = 2 * 10 ** 9 // MC["runs"]   # ...the work is: runs x steps <= 2e9 RK4 steps
    max_steps_why = (f"{MC['runs']} runs x steps must stay <= 2e9 RK4 steps, about an hour on "
                     "one core")

    def simulate(self, steps=None, out=None, plots=None, force=False, params=None):
        if out is not None:   # every refusal before the run
            check_output_file(out, force)
        if plots is not None:
            prepare_out_dir(plots, force, create=False)
        T = steps * LOOP["dt"] if steps else None
        mc = monte_carlo_robustness(params, T=T)
        if plots is not None:
            fig = prepare_out_dir(plots, force=True) / "uav_montecarlo.png"   # checked above
            from gnc_sym.derivations.problem2_report import _plot_mc

            _plot_mc(mc, fig)
        if out is not None:
            with atomic_path(out, force=force) as tmp:
                np.savetxt(tmp, np.column_stack([mc["factors"], mc["errors"]]), delimiter=",",
                           header=",".join([*MC["perturbed"], "h_error"]), comments="",
                           fmt="%.17g")
        return {k: v for k, v in mc.items() if k not in ("errors", "factors")}

    #: Repetitions of each of the serial and the OpenMP run in the benchmark (alternated).
    REPS = 5

    def bench(self, steps=None):
        """Serial C against OpenMP C on the same 2f Monte Carlo, alternated REPS times.

        One long serial run followed by one OpenMP run measured whatever the machine was doing
        in those two seconds (1.03x, 1.29x and 1.76x in three runs, issue 13). Here the two
        alternate (S, P, S, P, ...) so that a slow phase of a shared machine hits both, and the
        medians, their spread (min, max) and the median of the per-pair speedups are reported,
        with the CPU seconds per wall second of each run (the cores the process really got) and
        the load average.
        """
        dt = LOOP["dt"]
        T = steps * dt if steps else MC["T"]
        stats = monte_carlo_robustness(None, T=T)   # the statistics (a verified cache entry)
        p, tr, pv, x0, dt, N, _P = _prepare(None, T=T)
        M = stats["runs"]
        P, _factors = _mc_params(p, tr, pv, M, MC["seed"])
        step = _named_step(dt)

        def fly(par, P=P):
            return monte_carlo(step, x0, N, P, openmp=par, backend="c", check_finite=False)

        few = _some_runs(P, M, slice(0, 8))
        for par in (False, True):
            fly(par, few)   # compile (or load) both libraries before any timing
        # each repetition flies the M runs again (not the result cache, whose wall time would be
        # the one of the run that made the entry, the same number REPS times)
        times = {False: [], True: []}
        cores = {False: [], True: []}   # CPU seconds per wall second: the cores we really got
        last = {}
        load0 = os.getloadavg()[0]
        for _ in range(self.REPS):
            for par in (False, True):
                c0, w0 = time.process_time(), time.perf_counter()
                last[par] = fly(par)
                w1 = time.perf_counter()
                cores[par].append((time.process_time() - c0) / (w1 - w0))
                times[par].append(w1 - w0)
        h = {par: np.asarray(last[par].final_dict()["h"]) for par in (False, True)}
        if not (np.array_equal(h[False], h[True], equal_nan=True)
                and np.array_equal(h[True] - p["h_d"], stats["errors"], equal_nan=True)):
            raise DesignError("uav-montecarlo: serial and OpenMP runs disagree")
        ser, omp = np.array(times[False]), np.array(times[True])
        pair = ser / omp
        vm = monte_carlo_robustness(None, T=T, openmp=False, runs=2, backend="vm")
        base = _AltitudeScenario().bench(steps=N)
        med_s, med_p = float(np.median(ser)), float(np.median(omp))
        return {"steps": N, "dt": dt, "final_state": base["final_state"],
                # like for like: one thread each (serial C, VM, numpy); OpenMP throughput beside
                "ns_per_step": {"generated_c": med_s / (M * N) * 1e9,
                                "casadi_vm": vm["wall_time_s"] / (2 * N) * 1e9,
                                "numpy_loop": base["ns_per_step"]["numpy_loop"]},
                "openmp_ns_per_run_step": med_p / (M * N) * 1e9,
                "runs": M, "repetitions": self.REPS,
                "wall_time_s": {"serial": med_s, "openmp": med_p,
                                "serial_min_max": [float(ser.min()), float(ser.max())],
                                "openmp_min_max": [float(omp.min()), float(omp.max())],
                                "serial_all": ser.tolist(), "openmp_all": omp.tolist()},
                "speedup": med_s / med_p if med_p > 0 else math.nan,
                "speedup_per_pair": {"median": float(np.median(pair)),
                                     "min": float(pair.min()), "max": float(pair.max())},
                "threads": os.cpu_count(), "backend": last[True].backend,
                # < 1 serial or < threads with OpenMP: the machine was shared, the speedup is
                # bounded by the cores we got, not by the code
                "cores_used_median": {"serial": float(np.median(cores[False])),
                                      "openmp": float(np.median(cores[True]))},
                "load_average_1min": [load0, os.getloadavg()[0]],
                "bitwise_identical": True,
                "h_error_abs_max": stats["h_error_abs_max"],
                "numba_peer": _numba_peer(N)}


def _numba_peer(N, runs=(200, 2000), threads=(1, 2), rounds=5):
    """The Monte Carlo kernel against numba's ``prange`` loop of the same step, or ``None``
    without numba (the ``bench`` extra).

    Both run M runs of N steps of :func:`_step` from the nominal start with the nominal
    parameters: the engine's compiled driver (``CompiledRun.mc``, OpenMP over the runs) and
    :func:`gnc_sym.numba_peer.numba_monte_carlo` (the same SX instructions as numba code),
    alternated ``rounds`` times for each number of threads; reported are the median per-pair
    ratios of process CPU time and of wall time (engine / numba: < 1 means the engine is
    faster) and whether the final states agree bit for bit.
    """
    from gnc_sym import numba_peer
    from gnc_sym.simulate import compile_run

    if not numba_peer.available():
        return None
    import numba

    f = _step(LOOP["dt"])
    run = compile_run(f, openmp=True)
    if run is None:
        return None
    _p, _tr, _pv, x0, _dt, _N, P = _prepare(None, N)
    t0 = time.perf_counter()
    nb = numba_peer.numba_monte_carlo(f)
    X1 = np.array([x0], dtype=float)
    nb(X1, np.array([P], dtype=float), 2, np.empty_like(X1))
    out = {"numba_compile_s": time.perf_counter() - t0, "steps": N, "rounds": rounds}
    for M in runs:
        X0, Ps = np.tile(x0, (M, 1)), np.tile(P, (M, 1))
        for t in threads:
            numba.set_num_threads(min(t, numba.config.NUMBA_NUM_THREADS))
            cpu, wall, same = [], [], True
            for _ in range(rounds):
                c0, w0 = time.process_time(), time.perf_counter()
                XF_c = run.mc(M, N, X0, [(Ps, 0, Ps.shape[1]), (None, 0, 0)], threads=t)[0]
                c1, w1 = time.process_time(), time.perf_counter()
                XF_n = np.empty_like(X0)
                nb(X0, Ps, N, XF_n)
                c2, w2 = time.process_time(), time.perf_counter()
                cpu.append((c1 - c0) / max(c2 - c1, 1e-9))
                wall.append((w1 - w0) / max(w2 - w1, 1e-9))
                same = same and np.array_equal(XF_c, XF_n)
            out[f"runs_{M}_threads_{t}"] = {"cpu_ratio_engine_vs_numba": float(np.median(cpu)),
                                            "wall_ratio_engine_vs_numba": float(np.median(wall)),
                                            "bitwise_identical": bool(same)}
    return out


SCENARIOS = {"uav-altitude": _AltitudeScenario(), "uav-montecarlo": _MonteCarloScenario()}


def _example_header(p, internal):
    """The comment block heading the exported example.c: gains, and the sample rate the law
    needs, from the 2d sampled-control analysis (:func:`internal_dynamics`) at the same p."""
    rho = internal["sampled_spectral_radius"]
    bound = _sampling_bound(rho)
    pm = internal["pitch_mode"]
    rows = [f"     Ts = {Ts * 1e3:>3g} ms: spectral radius {r:.4f}  "
            f"{'stable' if r < 1.0 else 'UNSTABLE'}" for Ts, r in sorted(rho.items())]
    if bound is None:
        need = (f"   Every sample time checked is unstable: do not run this law sampled at\n"
                f"   Ts >= {min(rho) * 1e3:g} ms; evaluate it faster or redesign it in discrete time.")
    else:
        slower = [Ts for Ts in rho if Ts > bound]
        need = (f"   REQUIRED: call delta_e at Ts <= {bound * 1e3:g} ms with fresh measurements each call"
                + (f"\n   (checked slower rates, from {min(slower) * 1e3:g} ms, are unstable)."
                   if slower else "."))
    return "\n".join([
        "/* uav_backstepping: backstepping elevator law delta_e(x, h_d) of gnc_sym Problem 2,",
        f"   exported with k1 = {p['k1']:g} 1/s, k2 = {p['k2']:g} 1/s and the nominal Aerosonde",
        "   parameters (gnc-sym codegen uav-altitude; gnc_sym.derivations.problem2.export_law).",
        "",
        "   SAMPLE RATE. The law is designed and verified in continuous time, and gnc_sym",
        "   simulates it continuously (evaluated at every RK4 stage). Sampled with a zero-order",
        "   hold it destabilises the lightly damped pitch mode, which the backstepping proof does",
        f"   not cover ({pm.real:.3f} +/- {abs(pm.imag):.3f}j rad/s, damping ratio "
        f"{internal['pitch_damping']:.3f}).",
        "   Sampled closed loop linearised at the trim (Va = "
        f"{p['Va']:g} m/s, h = h_d = {p['h_d']:g} m):",
        *rows,
        need,
        "",
        "   Also: delta_e is returned unsaturated (the simulated loop limits it to +/-"
        f"{LOOP['delta_e_max']:g} rad),",
        "   and the law assumes a constant h_d (the simulated loop rate-limits its reference to",
        f"   {LOOP['hdot_max']:g} m/s). */",
        "",
    ])


def export_law(out_dir, force=False, params=None):
    """Standalone C of the backstepping law δ_e(x, h_d) with the nominal Aerosonde parameters
    (``gnc-sym codegen uav-altitude``).

    ``make -C DIR`` builds ``DIR/example`` with ``cc -std=c99 -Wall -Wextra -Werror``;
    ``DIR/example p_n p_e h u v w phi theta psi p q r h_d`` prints δ_e (rad, unsaturated).
    ``example.c`` opens with a comment stating the sample rate the law needs, from the 2d
    sampled-control analysis (:func:`internal_dynamics`) at the same parameters: the law is
    continuous-time, and sampled too slowly (ZOH) it destabilises the pitch mode.

    Parameters
    ----------
    out_dir : str or os.PathLike
        Destination folder (refused if not empty unless ``force``).
    force : bool
        Replace the four files in a non-empty ``out_dir``.
    params : dict, optional
        :data:`PARAMS` overrides. ``k1`` (default 0.5 1/s) and ``k2`` (default 2.0 1/s) are
        compiled into the law; ``Va`` (default 35 m/s) and ``h_d`` (default 150 m) only set the
        trim at which the sample-rate analysis of the header is made (h_d is an input of the
        exported function). ``gnc-sym codegen`` calls ``export_law(out_dir, force=...)``, i.e.
        with these defaults.

    Returns
    -------
    list of str
        The files written.
    """
    p = _resolve(params)
    prepare_out_dir(out_dir, force, create=False)   # refused before the analysis
    header = _example_header(p, internal_dynamics(p))
    cl = closed_loop()
    m = _model()
    xs, hd = ca.SX.sym("x", 12), ca.SX.sym("h_d")
    pv = m.param_values()
    de = cl["law"](xs, hd, pv, p["k1"], p["k2"])
    fn = ca.Function("uav_backstepping", [xs, hd], [de], ["x", "h_d"], ["delta_e"])
    example = header + codegen.example_main_source(fn, "uav_backstepping", m.state_names + ["h_d"])
    out = codegen.export_standalone([fn], out_dir, "uav_backstepping", example, force=force)
    return [str(out / n) for n in ("uav_backstepping.c", "uav_backstepping.h", "Makefile",
                                   "example.c")]


CODEGEN = {"uav-altitude": export_law}
