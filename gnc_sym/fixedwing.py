"""Fixed-wing design from a model: chapter-5 transfer functions and successive loop closure.

Vehicle independent: any :class:`gnc_sym.model.Model` of a fixed-wing aircraft whose states carry
Beard & McLain's names (body velocities ``u, v, w``, Euler angles ``phi, theta, psi``, body rates
``p, q, r``) and whose inputs are ``delta_e, delta_a, delta_r, delta_t``. Its parameters may be
named as in the book's coefficient lists (``C_lp``, ``C_malpha``, ...) for the book's formulas.

- :func:`inertia_constants`: the Γ's of [BM12] §3.3;
- :func:`tf_coefficients_book`: a_φ1, a_φ2, a_θ1–3, a_V1–3, a_β1, a_β2 by the book's formulas
  ([BM12] §5.4, eqs. 5.26–5.43);
- :func:`tf_coefficients_exact`: the same numbers read off the model's exact Jacobian at a trim,
  in air-data coordinates (V_a, α, β) ([BM12] §5.4 linearises in these);
- :func:`transfer_function_coefficients`: both side by side, with the difference explained (the
  book's linear drag C_D0 + C_Dα α and its thrust along V_a instead of along body x);
- :func:`successive_loop_closure`: the gains of the ch. 6 autopilot (roll, course, sideslip, pitch,
  altitude, airspeed from pitch and from throttle) from the coefficients and named design
  parameters, with the predicted closed-loop poles of each loop;
- :func:`autopilot`: that autopilot as a controller :class:`~gnc_sym.model.Model` (PD/PI laws as
  CasADi expressions, saturated, integrators with anti-windup), composed with a plant by name
  (:func:`gnc_sym.model.interconnect`).

References
----------
[BM12] R. W. Beard & T. W. McLain, *Small Unmanned Aircraft: Theory and Practice*, Princeton
University Press 2012: §3.3 (Γ's), §5.4 (transfer functions), ch. 6 (successive loop closure),
and the book's published errata.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .control import pi_antiwindup, saturate
from .errors import DesignError, ParameterError
from .kinematics import ssa
from .model import Model, check_value

__all__ = ["COEFFICIENTS", "EXACT_IN_BOOK", "inertia_constants", "tf_coefficients_book",
           "tf_coefficients_exact", "transfer_function_coefficients", "DESIGN_PARAMS",
           "LoopDesign", "successive_loop_closure", "autopilot", "check_fixed_wing"]

#: The chapter-5 coefficients, in the book's order.
COEFFICIENTS = ("a_phi1", "a_phi2", "a_theta1", "a_theta2", "a_theta3", "a_V1", "a_V2", "a_V3",
                "a_beta1", "a_beta2")
#: Coefficients whose book formula is the exact partial derivative at a wings-level trim.
EXACT_IN_BOOK = ("a_phi1", "a_phi2", "a_theta1", "a_theta2", "a_theta3", "a_V3", "a_beta1",
                 "a_beta2")

_STATES = ("u", "v", "w", "phi", "theta", "psi", "p", "q", "r")
_INPUTS = ("delta_e", "delta_a", "delta_r", "delta_t")


def inertia_constants(Jx, Jy, Jz, Jxz):
    r"""Inertia constants Γ, Γ_1 … Γ_8 of [BM12] §3.3 (numbers or CasADi symbols).

    .. math::

        \Gamma = J_x J_z - J_{xz}^2,\quad \Gamma_1 = J_{xz}(J_x - J_y + J_z)/\Gamma,\quad
        \Gamma_2 = (J_z(J_z - J_y) + J_{xz}^2)/\Gamma,\quad \Gamma_3 = J_z/\Gamma,\quad
        \Gamma_4 = J_{xz}/\Gamma,

        \Gamma_5 = (J_z - J_x)/J_y,\quad \Gamma_6 = J_{xz}/J_y,\quad
        \Gamma_7 = ((J_x - J_y)J_x + J_{xz}^2)/\Gamma,\quad \Gamma_8 = J_x/\Gamma.

    Returns
    -------
    dict with keys ``Gamma``, ``Gamma1`` … ``Gamma8``.
    """
    G = Jx * Jz - Jxz ** 2
    return {"Gamma": G, "Gamma1": Jxz * (Jx - Jy + Jz) / G, "Gamma2": (Jz * (Jz - Jy) + Jxz ** 2) / G,
            "Gamma3": Jz / G, "Gamma4": Jxz / G, "Gamma5": (Jz - Jx) / Jy, "Gamma6": Jxz / Jy,
            "Gamma7": ((Jx - Jy) * Jx + Jxz ** 2) / G, "Gamma8": Jx / G}


def check_fixed_wing(model, what="model"):
    """Refuse (one line, naming the missing signals) a model without the fixed-wing names."""
    miss = [n for n in _STATES if n not in model.state_names]
    miss += [n for n in _INPUTS if n not in model.input_names]
    if miss:
        raise ParameterError(what, f"must be a fixed-wing model with states {', '.join(_STATES)} "
                                   f"and inputs {', '.join(_INPUTS)} ([BM12] names); model "
                                   f"'{model.name}' lacks {', '.join(miss)}")


_BOOK_NAMES = ("rho", "S", "m", "Jx", "Jy", "Jz", "Jxz", "g", "S_prop", "C_prop", "k_motor",
               "C_lp", "C_np", "C_ldelta_a", "C_ndelta_a", "C_Ybeta", "C_Ydelta_r", "C_mq",
               "C_malpha", "C_mdelta_e", "C_D0", "C_Dalpha", "C_Ddelta_e")


def tf_coefficients_book(P, Va, alpha, theta, delta_e, delta_t, span="b_w", chord="c_w"):
    r"""The chapter-5 coefficients by Beard & McLain's formulas ([BM12] §5.4).

    With :math:`C_{p_*} = \Gamma_3 C_{l_*} + \Gamma_4 C_{n_*}` (eq. 5.15) and trim values
    :math:`V_a^*, \alpha^*, \theta^*, \delta_e^*, \delta_t^*`:

    .. math::

        a_{\phi_1} = -\tfrac12 \rho V_a^2 S b\, C_{p_p} \frac{b}{2V_a},\quad
        a_{\phi_2} = \tfrac12 \rho V_a^2 S b\, C_{p_{\delta_a}},

        a_{\theta_1} = -\frac{\rho V_a^2 c S}{2J_y} C_{m_q} \frac{c}{2V_a},\quad
        a_{\theta_2} = -\frac{\rho V_a^2 c S}{2J_y} C_{m_\alpha},\quad
        a_{\theta_3} = \frac{\rho V_a^2 c S}{2J_y} C_{m_{\delta_e}},

        a_{V_1} = \frac{\rho V_a S}{m}\left(C_{D_0} + C_{D_\alpha}\alpha^* + C_{D_{\delta_e}}
        \delta_e^*\right) + \frac{\rho S_{prop} C_{prop}}{m} V_a,\quad
        a_{V_2} = \frac{\rho S_{prop} C_{prop}}{m} k^2 \delta_t^*,\quad
        a_{V_3} = g \cos(\theta^* - \alpha^*),

        a_{\beta_1} = -\frac{\rho V_a S}{2m} C_{Y_\beta},\quad
        a_{\beta_2} = \frac{\rho V_a S}{2m} C_{Y_{\delta_r}}

    (the errata's :math:`1/\cos\beta^*` factor of a_β1, a_β2 is 1 at a wings-level trim).

    Parameters
    ----------
    P : dict
        The figures by name (``rho, S, m, Jx, Jy, Jz, Jxz, g, S_prop, C_prop, k_motor``, the
        stability derivatives ``C_lp, C_np, C_ldelta_a, C_ndelta_a, C_Ybeta, C_Ydelta_r, C_mq,
        C_malpha, C_mdelta_e`` and the book's linear drag ``C_D0, C_Dalpha, C_Ddelta_e``), with
        the span and chord under ``span`` and ``chord``.
    Va, alpha, theta, delta_e, delta_t : float
        The trim (m/s, rad, rad, rad, throttle 0..1).

    Returns
    -------
    dict name -> float, the keys of :data:`COEFFICIENTS`.

    Raises
    ------
    ParameterError
        A figure the formulas need is missing from ``P``.
    """
    need = [n for n in _BOOK_NAMES + (span, chord) if n not in P]
    if need:
        raise ParameterError(need[0], "is needed by the book's chapter-5 formulas and was not "
                                      "given (a model parameter or a book figure)")
    p = {k: float(P[k]) for k in _BOOK_NAMES}
    b, c = float(P[span]), float(P[chord])
    G = inertia_constants(p["Jx"], p["Jy"], p["Jz"], p["Jxz"])
    C_pp = G["Gamma3"] * p["C_lp"] + G["Gamma4"] * p["C_np"]
    C_pda = G["Gamma3"] * p["C_ldelta_a"] + G["Gamma4"] * p["C_ndelta_a"]
    rho, S, m, Jy = p["rho"], p["S"], p["m"], p["Jy"]
    qlat = 0.5 * rho * Va ** 2 * S * b
    qlon = rho * Va ** 2 * c * S / (2 * Jy)
    prop = rho * p["S_prop"] * p["C_prop"] / m
    return {
        "a_phi1": -qlat * C_pp * b / (2 * Va),
        "a_phi2": qlat * C_pda,
        "a_theta1": -qlon * p["C_mq"] * c / (2 * Va),
        "a_theta2": -qlon * p["C_malpha"],
        "a_theta3": qlon * p["C_mdelta_e"],
        "a_V1": rho * Va * S / m * (p["C_D0"] + p["C_Dalpha"] * alpha + p["C_Ddelta_e"] * delta_e)
        + prop * Va,
        "a_V2": prop * p["k_motor"] ** 2 * delta_t,
        "a_V3": p["g"] * math.cos(theta - alpha),
        "a_beta1": -rho * Va * S / (2 * m) * p["C_Ybeta"],
        "a_beta2": rho * Va * S / (2 * m) * p["C_Ydelta_r"],
    }


def _air_data_rates(model):
    """(z, zdot) by name in air-data coordinates z = (V_a, α, β, φ, θ, ψ, p, q, r) (no wind).

    u = V_a cos α cos β, v = V_a sin β, w = V_a sin α cos β ([BM12] eq. 2.7), and

    V̇_a = (u u̇ + v v̇ + w ẇ)/V_a, α̇ = (u ẇ − w u̇)/(u² + w²), β̇ = (V_a v̇ − v V̇_a)/(V_a² cos β).
    """
    Va, al, be = ca.SX.sym("V_a"), ca.SX.sym("alpha"), ca.SX.sym("beta")
    rest = {n: ca.SX.sym(n) for n in _STATES[3:]}
    body = {"u": Va * ca.cos(al) * ca.cos(be), "v": Va * ca.sin(be),
            "w": Va * ca.sin(al) * ca.cos(be)}
    others = {n: ca.SX.sym(n) for n in model.state_names if n not in _STATES}
    x = ca.vertcat(*[body[n] if n in body else rest[n] if n in rest else others[n]
                     for n in model.state_names])
    f = model.f(x, model.u, model.p)
    d = {n: f[model.state_names.index(n)] for n in _STATES}
    u, v, w = body["u"], body["v"], body["w"]
    Vad = (u * d["u"] + v * d["v"] + w * d["w"]) / Va
    ald = (u * d["w"] - w * d["u"]) / (u ** 2 + w ** 2)
    bed = (Va * d["v"] - v * Vad) / (Va ** 2 * ca.cos(be))
    z = {"V_a": Va, "alpha": al, "beta": be, **rest, **others}
    zdot = {"V_a": Vad, "alpha": ald, "beta": bed, **{n: d[n] for n in _STATES[3:]}}
    return z, zdot


def tf_coefficients_exact(model, x, u, p=None):
    r"""The chapter-5 coefficients read off the model's exact Jacobian at (x, u).

    The model is written in air-data coordinates (V_a, α, β) ([BM12] eq. 2.7) and differentiated
    exactly (CasADi AD); each coefficient is the partial derivative its transfer function keeps:

    .. math::

        a_{\phi_1} = -\frac{\partial \dot p}{\partial p},\ a_{\phi_2} = \frac{\partial \dot p}
        {\partial \delta_a},\ a_{\theta_1} = -\frac{\partial \dot q}{\partial q},\
        a_{\theta_2} = -\frac{\partial \dot q}{\partial \alpha},\ a_{\theta_3} =
        \frac{\partial \dot q}{\partial \delta_e},

        a_{V_1} = -\frac{\partial \dot V_a}{\partial V_a},\ a_{V_2} = \frac{\partial \dot V_a}
        {\partial \delta_t},\ a_{V_3} = -\frac{\partial \dot V_a}{\partial \theta},\
        a_{\beta_1} = -\frac{\partial \dot\beta}{\partial \beta},\ a_{\beta_2} =
        \frac{\partial \dot\beta}{\partial \delta_r}

    (α and V_a held when θ moves: the book's γ = θ − α).

    Parameters
    ----------
    model : Model
        A fixed-wing model (:func:`check_fixed_wing`).
    x, u : dict or sequence
        The trim, by name or in model order.
    p : dict, optional
        Parameter overrides.

    Returns
    -------
    dict name -> float, the keys of :data:`COEFFICIENTS`.
    """
    check_fixed_wing(model)
    xv = model.state_vector(x)
    uv = model.input_vector(u)
    pv = model.param_values(p)
    xd = dict(zip(model.state_names, xv))
    Va0 = math.sqrt(xd["u"] ** 2 + xd["v"] ** 2 + xd["w"] ** 2)
    point = {"V_a": Va0, "alpha": math.atan2(xd["w"], xd["u"]), "beta": math.asin(xd["v"] / Va0)}
    z, zdot = _air_data_rates(model)
    wrt = [("p", "p"), ("delta_a", "p"), ("q", "q"), ("alpha", "q"), ("delta_e", "q"),
           ("V_a", "V_a"), ("delta_t", "V_a"), ("theta", "V_a"), ("beta", "beta"),
           ("delta_r", "beta")]
    sgn = [-1, 1, -1, -1, 1, -1, 1, -1, -1, 1]
    zs = ca.vertcat(*z.values())
    U = {n: model.sym(n) for n in model.input_names}
    J = []
    for (var, rate), s in zip(wrt, sgn):
        sym = z[var] if var in z else U[var]
        J.append(s * ca.jacobian(zdot[rate], sym))
    fn = ca.Function("tf_coefficients", [zs, model.u, model.p], [ca.vertcat(*J)])
    zv = [point[n] if n in point else xd[n] for n in z]
    vals = np.array(fn(zv, uv, pv)).ravel()
    return dict(zip(COEFFICIENTS, (float(v) for v in vals)))


def transfer_function_coefficients(model, x, u, p=None, book=None, span="b_w", chord="c_w"):
    r"""The chapter-5 coefficients by the book's formulas and by the exact Jacobian, side by side.

    a_φ1, a_φ2, a_θ1–3, a_V3, a_β1, a_β2 of the book are the exact partial derivatives at a
    wings-level trim (they agree to rounding). a_V1 and a_V2 differ because the book

    - writes the drag as :math:`C_{D_0} + C_{D_\alpha}\alpha` (a linear fit), where the model has
      its own drag polar :math:`C_D(\alpha)`: the exact drag part of a_V1 is
      :math:`\rho V_a S\,(C_D(\alpha^*) + C_{D_{\delta_e}}\delta_e^*)/m` — from
      :math:`\dot V_a = \cos\alpha\,\dot u + \sin\alpha\,\dot w` and
      :math:`\cos\alpha\, C_X + \sin\alpha\, C_Z = -C_D`;
    - takes the thrust along V_a, where it acts along body x: the exact propeller parts carry
      :math:`\cos\alpha^*`, :math:`\rho S_{prop}C_{prop}V_a\cos\alpha^*/m` in a_V1 and
      :math:`\rho S_{prop}C_{prop}k^2\delta_t^*\cos\alpha^*/m = a_{V_2}^{book}\cos\alpha^*`.

    The entry ``"explained"`` splits a_V1's difference into these two parts and gives the drag
    coefficient C_D(α*) the linearisation implies.

    Parameters
    ----------
    model : Model
        A fixed-wing model (states ``u, v, w, phi, theta, psi, p, q, r``; inputs
        ``delta_e, delta_a, delta_r, delta_t``).
    x, u : dict or sequence
        The trim (wings level, β = 0, p = q = r = 0 for the book's formulas to apply).
    p : dict, optional
        Parameter overrides of the model.
    book : dict, optional
        Figures the book's formulas need that are not model parameters (e.g. the linear drag
        ``C_D0, C_Dalpha`` of a model with a drag polar).

    Returns
    -------
    dict
        ``{"trim": {...}, "coefficients": {name: {"book", "linearisation", "difference",
        "book_is_exact"}}, "explained": {...}}``.
    """
    check_fixed_wing(model)
    ex = tf_coefficients_exact(model, x, u, p)
    P = dict(zip(model.param_names, model.param_values(p).tolist()))
    P = {**{k: float(v) for k, v in dict(book or {}).items()}, **P}
    xd = dict(zip(model.state_names, model.state_vector(x)))
    ud = dict(zip(model.input_names, model.input_vector(u)))
    Va = math.sqrt(xd["u"] ** 2 + xd["v"] ** 2 + xd["w"] ** 2)
    alpha = math.atan2(xd["w"], xd["u"])
    bk = tf_coefficients_book(P, Va, alpha, xd["theta"], ud["delta_e"], ud["delta_t"],
                              span=span, chord=chord)
    coeffs = {n: {"book": bk[n], "linearisation": ex[n], "difference": ex[n] - bk[n],
                  "book_is_exact": n in EXACT_IN_BOOK} for n in COEFFICIENTS}
    rho, S, m = P["rho"], P["S"], P["m"]
    prop = rho * P["S_prop"] * P["C_prop"] / m
    thrust = prop * Va * (math.cos(alpha) - 1.0)       # exact minus book propeller part of a_V1
    drag = ex["a_V1"] - bk["a_V1"] - thrust
    C_D_exact = (ex["a_V1"] - prop * Va * math.cos(alpha)) * m / (rho * Va * S) \
        - P["C_Ddelta_e"] * ud["delta_e"]
    explained = {
        "a_V1": {"thrust_along_body_x": thrust, "drag_model": drag,
                 "C_D_book": P["C_D0"] + P["C_Dalpha"] * alpha, "C_D_model": C_D_exact,
                 "note": "book: linear drag C_D0 + C_Dalpha alpha and thrust along V_a; exact: "
                         "the model's drag C_D(alpha*) and thrust along body x (cos alpha*)"},
        "a_V2": {"ratio": ex["a_V2"] / bk["a_V2"] if bk["a_V2"] else float("nan"),
                 "cos_alpha": math.cos(alpha),
                 "note": "thrust along body x: exact a_V2 = book a_V2 * cos(alpha*)"},
    }
    return {"trim": {"Va": Va, "alpha": alpha, "theta": xd["theta"],
                     "delta_e": ud["delta_e"], "delta_t": ud["delta_t"]},
            "coefficients": coeffs, "explained": explained}


# ------------------------------------------------------------------------------------------------
# successive loop closure ([BM12] ch. 6)
# ------------------------------------------------------------------------------------------------

_DEG = math.pi / 180.0
#: Design parameters of :func:`successive_loop_closure`: name -> (default, unit, domain, doc).
DESIGN_PARAMS = {
    "delta_a_max": (45 * _DEG, "rad", "positive", "aileron limit"),
    "e_phi_max": (15 * _DEG, "rad", "positive", "roll error that saturates the aileron"),
    "zeta_phi": (0.707, "", "positive", "roll-loop damping"),
    "W_chi": (8.0, "", "positive", "bandwidth separation roll / course"),
    "zeta_chi": (1.0, "", "positive", "course-loop damping"),
    "delta_r_max": (30 * _DEG, "rad", "positive", "rudder limit"),
    "e_beta_max": (10 * _DEG, "rad", "positive", "sideslip error that saturates the rudder"),
    "zeta_beta": (0.707, "", "positive", "sideslip-loop damping"),
    "delta_e_max": (45 * _DEG, "rad", "positive", "elevator limit"),
    "e_theta_max": (10 * _DEG, "rad", "positive", "pitch error that saturates the elevator"),
    "zeta_theta": (0.707, "", "positive", "pitch-loop damping"),
    "W_h": (15.0, "", "positive", "bandwidth separation pitch / altitude"),
    "zeta_h": (0.9, "", "positive", "altitude-loop damping"),
    "W_V2": (10.0, "", "positive", "bandwidth separation pitch / airspeed-from-pitch"),
    "zeta_V2": (0.9, "", "positive", "airspeed-from-pitch damping"),
    "omega_n_V": (1.0, "rad/s", "positive", "airspeed-from-throttle natural frequency"),
    "zeta_V": (0.9, "", "positive", "airspeed-from-throttle damping"),
    "phi_max": (30 * _DEG, "rad", "positive", "roll-command limit (course loop output)"),
    "k_r": (0.2, "rad/(rad/s)", "positive", "yaw-damper gain (rudder from washed-out yaw rate)"),
    "p_wo": (0.45, "rad/s", "positive", "yaw-damper washout corner frequency"),
    "theta_max": (20 * _DEG, "rad", "positive", "pitch-command limit (altitude loop output)"),
}


def _roots2(a1, a0):
    """Roots of s² + a1 s + a0 (complex, the one with Im ≥ 0 first)."""
    r = np.roots([1.0, a1, a0]).astype(complex)
    return sorted(r.tolist(), key=lambda z: (-z.imag, z.real))


@dataclass
class LoopDesign:
    """A successive-loop-closure design: gains, natural frequencies and predicted poles by loop.

    ``gains`` by the book's names (``k_p_phi``, ``k_d_phi``, ``k_p_chi``, ``k_i_chi``,
    ``k_p_beta``, ``k_i_beta``, ``k_p_theta``, ``k_d_theta``, ``k_p_h``, ``k_i_h``, ``k_p_V2``,
    ``k_i_V2``, ``k_p_V``, ``k_i_V``); ``poles`` loop -> the two roots of its closed-loop
    characteristic polynomial (built from the gains and the coefficients, [BM12] ch. 6);
    ``params`` the design parameters used; ``coefficients`` the chapter-5 coefficients.
    """

    gains: dict
    omega_n: dict
    poles: dict
    params: dict
    coefficients: dict
    Va: float
    Vg: float
    g: float
    K_theta_DC: float
    notes: list = field(default_factory=list)

    def as_dict(self):
        """JSON-ready: gains, omega_n, poles (complex), params, K_theta_DC, Va, Vg."""
        return {"gains": dict(self.gains), "omega_n": dict(self.omega_n),
                "poles": {k: list(v) for k, v in self.poles.items()},
                "params": dict(self.params), "K_theta_DC": self.K_theta_DC,
                "Va": self.Va, "Vg": self.Vg}


def successive_loop_closure(coefficients, Va, Vg=None, g=9.81, **design):
    r"""Autopilot gains by successive loop closure ([BM12] ch. 6) from the chapter-5 coefficients.

    Each loop is a second-order system whose gains put its poles at
    :math:`s^2 + 2\zeta\omega_n s + \omega_n^2`; inner loops saturate the actuator at the largest
    expected error, outer loops are W times slower ([BM12] §6.1–6.5):

    .. math::

        k_{p_\phi} = \frac{\delta_{a}^{max}}{e_\phi^{max}}\operatorname{sign} a_{\phi_2},\
        \omega_{n_\phi} = \sqrt{|a_{\phi_2}|\frac{\delta_a^{max}}{e_\phi^{max}}},\
        k_{d_\phi} = \frac{2\zeta_\phi\omega_{n_\phi} - a_{\phi_1}}{a_{\phi_2}};

        \omega_{n_\chi} = \omega_{n_\phi}/W_\chi,\ k_{p_\chi} = 2\zeta_\chi\omega_{n_\chi}V_g/g,\
        k_{i_\chi} = \omega_{n_\chi}^2 V_g/g;

        k_{p_\beta} = \frac{\delta_r^{max}}{e_\beta^{max}}\operatorname{sign} a_{\beta_2},\
        k_{i_\beta} = \frac{1}{a_{\beta_2}}\left(\frac{a_{\beta_1} + a_{\beta_2}k_{p_\beta}}
        {2\zeta_\beta}\right)^2;

        k_{p_\theta} = \frac{\delta_e^{max}}{e_\theta^{max}}\operatorname{sign} a_{\theta_3},\
        \omega_{n_\theta} = \sqrt{a_{\theta_2} + |a_{\theta_3}|\frac{\delta_e^{max}}
        {e_\theta^{max}}},\ k_{d_\theta} = \frac{2\zeta_\theta\omega_{n_\theta} - a_{\theta_1}}
        {a_{\theta_3}},\ K_{\theta_{DC}} = \frac{k_{p_\theta}a_{\theta_3}}{a_{\theta_2} +
        k_{p_\theta}a_{\theta_3}};

        \omega_{n_h} = \omega_{n_\theta}/W_h,\ k_{i_h} = \frac{\omega_{n_h}^2}{K_{\theta_{DC}}V_a},\
        k_{p_h} = \frac{2\zeta_h\omega_{n_h}}{K_{\theta_{DC}}V_a};

        \omega_{n_{V_2}} = \omega_{n_\theta}/W_{V_2},\ k_{i_{V_2}} = -\frac{\omega_{n_{V_2}}^2}
        {K_{\theta_{DC}}g},\ k_{p_{V_2}} = \frac{a_{V_1} - 2\zeta_{V_2}\omega_{n_{V_2}}}
        {K_{\theta_{DC}}g};\quad
        k_{i_V} = \frac{\omega_{n_V}^2}{a_{V_2}},\ k_{p_V} = \frac{2\zeta_V\omega_{n_V} - a_{V_1}}
        {a_{V_2}}.

    The predicted poles are the roots of each loop's characteristic polynomial written with
    these gains: roll :math:`s^2 + (a_{\phi_1} + a_{\phi_2}k_{d_\phi})s + a_{\phi_2}k_{p_\phi}`,
    course :math:`s^2 + (g/V_g)k_{p_\chi}s + (g/V_g)k_{i_\chi}`, sideslip
    :math:`s^2 + (a_{\beta_1} + a_{\beta_2}k_{p_\beta})s + a_{\beta_2}k_{i_\beta}`, pitch
    :math:`s^2 + (a_{\theta_1} + a_{\theta_3}k_{d_\theta})s + a_{\theta_2} +
    a_{\theta_3}k_{p_\theta}`, altitude :math:`s^2 + K_{\theta_{DC}}V_a k_{p_h}s +
    K_{\theta_{DC}}V_a k_{i_h}`, airspeed from pitch :math:`s^2 + (a_{V_1} - K_{\theta_{DC}}g
    k_{p_{V_2}})s - K_{\theta_{DC}}g k_{i_{V_2}}`, from throttle
    :math:`s^2 + (a_{V_1} + a_{V_2}k_{p_V})s + a_{V_2}k_{i_V}`.

    Parameters
    ----------
    coefficients : dict
        a_phi1 … a_beta2 (e.g. the ``linearisation`` column of
        :func:`transfer_function_coefficients`, or :func:`tf_coefficients_exact`).
    Va : float
        Trim airspeed (m/s).
    Vg : float, optional
        Ground speed for the course loop (default Va: calm air).
    g : float
        Gravity (m/s²).
    **design
        Any of :data:`DESIGN_PARAMS` (radians); the others take their defaults.

    Returns
    -------
    LoopDesign

    Raises
    ------
    ParameterError
        An unknown design parameter or one outside its domain; a missing coefficient.
    DesignError
        A pitch loop whose ω_n² = a_θ2 + |a_θ3| δe_max/e_θmax is not positive, or a zero
        control effectiveness (a_φ2, a_θ3, a_β2 or a_V2).
    """
    for k in design:
        if k not in DESIGN_PARAMS:
            raise ParameterError(k, "is not a design parameter of successive loop closure "
                                    f"(known: {', '.join(DESIGN_PARAMS)})")
    P = {k: check_value(k, design.get(k, d), dom) for k, (d, _u, dom, _doc) in
         DESIGN_PARAMS.items()}
    for n in COEFFICIENTS:
        if n not in coefficients:
            raise ParameterError(n, "is a chapter-5 coefficient the design needs (missing)")
    a = {n: float(coefficients[n]) for n in COEFFICIENTS}
    for n in ("a_phi2", "a_theta3", "a_beta2", "a_V2"):
        if a[n] == 0:
            raise DesignError(f"successive loop closure: {n} = 0, the actuator has no effect on "
                              "its loop")
    Va = check_value("Va", Va, "positive")
    Vg = Va if Vg is None else check_value("Vg", Vg, "positive")
    g = check_value("g", g, "positive")
    sgn = (lambda v: 1.0 if v > 0 else -1.0)
    k, wn = {}, {}
    # roll from aileron
    k["k_p_phi"] = P["delta_a_max"] / P["e_phi_max"] * sgn(a["a_phi2"])
    wn["phi"] = math.sqrt(abs(a["a_phi2"]) * P["delta_a_max"] / P["e_phi_max"])
    k["k_d_phi"] = (2 * P["zeta_phi"] * wn["phi"] - a["a_phi1"]) / a["a_phi2"]
    # course from roll
    wn["chi"] = wn["phi"] / P["W_chi"]
    k["k_p_chi"] = 2 * P["zeta_chi"] * wn["chi"] * Vg / g
    k["k_i_chi"] = wn["chi"] ** 2 * Vg / g
    # sideslip from rudder
    k["k_p_beta"] = P["delta_r_max"] / P["e_beta_max"] * sgn(a["a_beta2"])
    wn["beta"] = (a["a_beta1"] + a["a_beta2"] * k["k_p_beta"]) / (2 * P["zeta_beta"])
    k["k_i_beta"] = wn["beta"] ** 2 / a["a_beta2"]
    # pitch from elevator
    k["k_p_theta"] = P["delta_e_max"] / P["e_theta_max"] * sgn(a["a_theta3"])
    w2 = a["a_theta2"] + abs(a["a_theta3"]) * P["delta_e_max"] / P["e_theta_max"]
    if w2 <= 0:
        raise DesignError(f"successive loop closure: pitch loop omega_n^2 = a_theta2 + |a_theta3| "
                          f"delta_e_max/e_theta_max = {w2:.6g} is not > 0; raise delta_e_max or "
                          "lower e_theta_max")
    wn["theta"] = math.sqrt(w2)
    k["k_d_theta"] = (2 * P["zeta_theta"] * wn["theta"] - a["a_theta1"]) / a["a_theta3"]
    KDC = k["k_p_theta"] * a["a_theta3"] / (a["a_theta2"] + k["k_p_theta"] * a["a_theta3"])
    # altitude from pitch
    wn["h"] = wn["theta"] / P["W_h"]
    k["k_i_h"] = wn["h"] ** 2 / (KDC * Va)
    k["k_p_h"] = 2 * P["zeta_h"] * wn["h"] / (KDC * Va)
    # airspeed from pitch
    wn["V2"] = wn["theta"] / P["W_V2"]
    k["k_i_V2"] = -wn["V2"] ** 2 / (KDC * g)
    k["k_p_V2"] = (a["a_V1"] - 2 * P["zeta_V2"] * wn["V2"]) / (KDC * g)
    # airspeed from throttle
    wn["V"] = P["omega_n_V"]
    k["k_i_V"] = wn["V"] ** 2 / a["a_V2"]
    k["k_p_V"] = (2 * P["zeta_V"] * wn["V"] - a["a_V1"]) / a["a_V2"]
    poles = {
        "roll": _roots2(a["a_phi1"] + a["a_phi2"] * k["k_d_phi"], a["a_phi2"] * k["k_p_phi"]),
        "course": _roots2(g / Vg * k["k_p_chi"], g / Vg * k["k_i_chi"]),
        "sideslip": _roots2(a["a_beta1"] + a["a_beta2"] * k["k_p_beta"],
                            a["a_beta2"] * k["k_i_beta"]),
        "pitch": _roots2(a["a_theta1"] + a["a_theta3"] * k["k_d_theta"],
                         a["a_theta2"] + a["a_theta3"] * k["k_p_theta"]),
        "altitude": _roots2(KDC * Va * k["k_p_h"], KDC * Va * k["k_i_h"]),
        "airspeed_pitch": _roots2(a["a_V1"] - KDC * g * k["k_p_V2"], -KDC * g * k["k_i_V2"]),
        "airspeed_throttle": _roots2(a["a_V1"] + a["a_V2"] * k["k_p_V"], a["a_V2"] * k["k_i_V"]),
    }
    notes = []
    if wn["beta"] <= 0:
        notes.append("sideslip loop: a_beta1 + a_beta2 k_p_beta <= 0, its poles are not stable")
    return LoopDesign(k, wn, poles, P, a, Va, Vg, g, KDC, notes)


def autopilot(design, trim=None, name="autopilot", pitch_holds="altitude", yaw="sideslip"):
    r"""The successive-loop-closure autopilot as a controller :class:`~gnc_sym.model.Model`.

    Laws ([BM12] ch. 6; PD/PI with saturation, integrators with conditional-integration
    anti-windup, :func:`gnc_sym.control.pi_antiwindup`; errors e = command − measurement, the
    course error wrapped with :func:`~gnc_sym.kinematics.ssa`):

    .. math::

        \phi_c = \operatorname{sat}_{\phi_{max}}(k_{p_\chi} e_\chi + k_{i_\chi} z_\chi),\quad
        \delta_a = \operatorname{sat}_{\delta_a^{max}}(k_{p_\phi}(\phi_c - \phi) - k_{d_\phi} p),

        \delta_r = \operatorname{sat}_{\delta_r^{max}}(-k_{p_\beta}\beta + k_{i_\beta} z_\beta),
        \quad \dot z_\beta = -\beta,

        \theta_c = \operatorname{sat}_{\theta_{max}}(\theta^* + k_{p_h} e_h + k_{i_h} z_h),\quad
        \delta_e = \operatorname{sat}_{\delta_e^{max}}(\delta_e^* + k_{p_\theta}(\theta_c - \theta)
        - k_{d_\theta} q),

        \delta_t = \operatorname{sat}_{[0,1]}(\delta_t^* + k_{p_V} e_V + k_{i_V} z_V),

    With ``yaw="damper"`` the rudder is a yaw damper on the washed-out yaw rate instead
    (Beard & McLain's second edition and mavsim, ch. 6):
    :math:`\delta_r = \operatorname{sat}(k_r (r - x_{wo}))`, :math:`\dot x_{wo} = p_{wo}(r - x_{wo})`
    — the book's first-order sideslip model keeps only the side force C_Yδr, whose sign is the
    opposite of the yawing moment's effect on β for the Aerosonde (C_nδr < 0), so the sideslip
    loop designed on it drives the full model's rudder into its limit.

    (with ``pitch_holds="airspeed"`` the pitch command holds the airspeed instead,
    :math:`\theta_c = \operatorname{sat}(\theta^* + k_{p_{V_2}} e_V + k_{i_{V_2}} z_{V_2})`, and
    the throttle is held at δ_t*: the book's climb zone).

    Parameters
    ----------
    design : LoopDesign
        From :func:`successive_loop_closure`; its gains and limits are the defaults of the
        model's parameters (named as the gains), so a compiled loop runs any gain.
    trim : dict, optional
        ``theta``, ``delta_e``, ``delta_t`` of the trim (feed-forward; default 0, 0, 0.5).
    pitch_holds : {"altitude", "airspeed"}
    yaw : {"sideslip", "damper"}

    Returns
    -------
    Model
        inputs ``chi_c, h_c, Va_c`` (commands) and ``chi, phi, p, beta, theta, q, h, V_a``
        (measured; ``r`` instead of ``beta`` with the yaw damper); states ``z_chi, z_beta, z_h,
        z_V`` (``z_V2`` when the pitch holds the airspeed, ``x_wo`` for the damper); outputs ``delta_e,
        delta_a, delta_r, delta_t, phi_c, theta_c``.
    """
    if pitch_holds not in ("altitude", "airspeed"):
        raise ParameterError("pitch_holds", "must be 'altitude' or 'airspeed'", pitch_holds)
    if yaw not in ("sideslip", "damper"):
        raise ParameterError("yaw", "must be 'sideslip' or 'damper'", yaw)
    tr = {"theta": 0.0, "delta_e": 0.0, "delta_t": 0.5, **dict(trim or {})}
    m = Model(name, description="successive loop closure autopilot (Beard & McLain ch. 6)")
    cmd = {n: m.input(n, unit=un) for n, un in (("chi_c", "rad"), ("h_c", "m"), ("Va_c", "m/s"))}
    meas = {n: m.input(n, unit=un) for n, un in
            (("chi", "rad"), ("phi", "rad"), ("p", "rad/s"),
             ("beta", "rad") if yaw == "sideslip" else ("r", "rad/s"), ("theta", "rad"),
             ("q", "rad/s"), ("h", "m"), ("V_a", "m/s"))}
    K = {n: m.param(n, v, doc="successive-loop-closure gain") for n, v in design.gains.items()}
    L = {n: m.param(n, design.params[n], unit="rad", domain="positive", doc=DESIGN_PARAMS[n][3])
         for n in ("delta_a_max", "delta_r_max", "delta_e_max", "phi_max", "theta_max")}
    T = {n: m.param(f"{n}_trim", float(tr[n]), unit="" if n == "delta_t" else "rad",
                    doc=f"trim {n} (feed-forward)") for n in ("theta", "delta_e", "delta_t")}
    # lateral: course -> roll -> aileron; sideslip -> rudder
    z_chi = m.state("z_chi", unit="rad s", doc="integral of the course error")
    e_chi = ssa(cmd["chi_c"] - meas["chi"])
    phi_c, zd_chi = pi_antiwindup(e_chi, z_chi, K["k_p_chi"], K["k_i_chi"], -L["phi_max"],
                                  L["phi_max"])
    delta_a = saturate(K["k_p_phi"] * (phi_c - meas["phi"]) - K["k_d_phi"] * meas["p"],
                       L["delta_a_max"])
    dyn = {"z_chi": zd_chi}
    if yaw == "sideslip":
        z_beta = m.state("z_beta", unit="rad s", doc="integral of the sideslip error")
        delta_r, dyn["z_beta"] = pi_antiwindup(-meas["beta"], z_beta, K["k_p_beta"],
                                               K["k_i_beta"], -L["delta_r_max"],
                                               L["delta_r_max"])
    else:
        x_wo = m.state("x_wo", unit="rad/s", doc="washout filter state (low-passed r)")
        k_r = m.param("k_r", design.params["k_r"], unit="rad/(rad/s)", domain="positive",
                      doc=DESIGN_PARAMS["k_r"][3])
        p_wo = m.param("p_wo", design.params["p_wo"], unit="rad/s", domain="positive",
                       doc=DESIGN_PARAMS["p_wo"][3])
        dyn["x_wo"] = p_wo * (meas["r"] - x_wo)
        delta_r = saturate(k_r * (meas["r"] - x_wo), L["delta_r_max"])
    # longitudinal: altitude (or airspeed) -> pitch -> elevator; airspeed -> throttle
    e_V = cmd["Va_c"] - meas["V_a"]
    if pitch_holds == "altitude":
        z_h = m.state("z_h", unit="m s", doc="integral of the altitude error")
        theta_c, dyn["z_h"] = pi_antiwindup(cmd["h_c"] - meas["h"], z_h, K["k_p_h"], K["k_i_h"],
                                            -L["theta_max"], L["theta_max"], ff=T["theta"])
        z_V = m.state("z_V", unit="m", doc="integral of the airspeed error (throttle)")
        delta_t, dyn["z_V"] = pi_antiwindup(e_V, z_V, K["k_p_V"], K["k_i_V"], 0.0, 1.0,
                                            ff=T["delta_t"])
    else:
        z_V2 = m.state("z_V2", unit="m", doc="integral of the airspeed error (pitch)")
        theta_c, dyn["z_V2"] = pi_antiwindup(e_V, z_V2, K["k_p_V2"], K["k_i_V2"],
                                             -L["theta_max"], L["theta_max"], ff=T["theta"])
        delta_t = saturate(T["delta_t"], 0.0, 1.0)
    delta_e = saturate(T["delta_e"] + K["k_p_theta"] * (theta_c - meas["theta"])
                       - K["k_d_theta"] * meas["q"], L["delta_e_max"])
    m.set_dynamics(dyn)
    for n, e, un in (("delta_e", delta_e, "rad"), ("delta_a", delta_a, "rad"),
                     ("delta_r", delta_r, "rad"), ("delta_t", delta_t, ""),
                     ("phi_c", phi_c, "rad"), ("theta_c", theta_c, "rad")):
        m.output(n, e, unit=un)
    return m
