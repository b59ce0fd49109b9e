"""A real ship: the Mariner-class vessel, its Nomoto model derived and identified, IMO manoeuvres,
and Problem 1's autopilot run on the nonlinear hull.

- :func:`nomoto`: linearise :func:`gnc_sym.models.mariner.mariner` at straight motion
  (:meth:`gnc_sym.model.Model.linearise`, exact Jacobians), take the sway-yaw subsystem
  ẋ = A x + b δ, x = [v, r], and read the second-order Nomoto model off it ([F21] §7.2):

  .. math::
      \\frac{r}{\\delta}(s) = c (sI - A)^{-1} b = \\frac{K (1 + T_3 s)}{(1 + T_1 s)(1 + T_2 s)},
      \\qquad T = T_1 + T_2 - T_3,

  with the transfer function worked in SymPy from the model's SymPy view (symbolic in the
  hydrodynamic derivatives, L and U0), then evaluated;
- :func:`turning_circle`, :func:`zigzag`: the standard manoeuvres in generated C (RK4), crossing
  instants located inside the step (a root of the RK4 step of variable length, never a rounded
  heading), with the IMO MSC.137(76) criteria ([IMO02]);
- :func:`identify`: first-order Nomoto T ṙ + r = K (δ + δ0) with a rudder offset, fitted to a
  simulated zig-zag by least squares on the heading (a CasADi NLP solved by IPOPT), with the
  Gauss–Newton covariance;
- :func:`mission`: Problem 1's LOS + PD waypoint autopilot (:mod:`gnc_sym.derivations.ship_scenarios`)
  designed on the Nomoto model and run on the nonlinear ship in generated C, beside the linear
  prediction (:func:`gnc_sym.derivations.ship_scenarios.run_mission`).

Both manoeuvres execute the rudder at t = 0 from u = v = r = ψ = δ = 0 at U0 (no approach run:
the hull's asymmetry terms Y0, N0 would turn the ship during it).

References
----------
[F21] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., Wiley
2021 (§7.2 Nomoto models; the Mariner example; Ch. 12 guidance; Ch. 15 autopilots).
[IMO02] IMO Resolution MSC.137(76), *Standards for Ship Manoeuvrability*, 2002, and MSC/Circ.1053
(explanatory notes: advance, tactical diameter, initial turning, zig-zag overshoots).
"""
from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np
import sympy

from gnc_sym import simulate as sim
from gnc_sym.errors import GncError, ParameterError
from gnc_sym.guidance import WaypointManager, path_errors
from gnc_sym.io import Result, check_ranges, resolve_params
from gnc_sym.model import interconnect
from gnc_sym.models import mariner as mariner_model
from gnc_sym.models import ship

__all__ = ["VESSELS", "PUBLISHED", "nomoto", "nomoto_symbolic", "turning_circle", "zigzag",
           "identify", "mission", "imo_zigzag_limits", "check_params", "fit_nomoto",
           "simulate_waypoints", "SCENARIOS", "MISSION_WAYPOINTS_L", "STATE_NAMES"]

VESSELS = {"mariner": mariner_model.mariner}
STATE_NAMES = list(mariner_model.STATE_NAMES)

#: Fossen's published second-order Nomoto data of the Mariner at U0 = 7.7175 m/s ([F21] §7.2).
PUBLISHED = {"K": 0.185, "T1": 118.0, "T2": 7.8, "T3": 18.5, "T": 118.0 + 7.8 - 18.5,
             "source": "T. I. Fossen, Handbook of Marine Craft Hydrodynamics and Motion Control, "
                       "2nd ed., Wiley 2021, Nomoto models of the Mariner class vessel"}

#: Manoeuvre parameters {name: (default, domain, unit, doc)}; model parameters may be set too.
MANOEUVRE_PARAMS = {
    "rudder_deg": (35.0, "positive", "deg", "rudder angle of the manoeuvre, in (0, delta_max]"),
    "heading_deg": (10.0, "positive", "deg", "zig-zag heading change that reverses the rudder"),
    "h": (0.1, "positive", "s", "RK4 step"),
}
IDENTIFY_PARAMS = {
    **MANOEUVRE_PARAMS,
    "rudder_deg": (10.0, "positive", "deg", "rudder angle of the zig-zag trial"),
    "noise_deg": (0.0, "nonnegative", "deg", "standard deviation of the heading measurement noise"),
    "seed": (0.0, "nonnegative", "", "seed of the noise generator (integer)"),
    "sample": (1.0, "positive", "s", "sampling interval of the trial data"),
    "reversals": (4.0, "positive", "", "rudder reversals in each trial (integer >= 2); the "
                                        "record ends at the heading extremum after the last"),
    "sides": (2.0, "positive", "", "2: a starboard-first and a port-first trial, 1: starboard only"),
}
MISSION_PARAMS = {
    "zeta": (1.0, "positive", "", "heading-loop relative damping"),
    "omega_b": (0.05, "positive", "rad/s", "heading-loop bandwidth (-3.01 dB)"),
    "delta_max_deg": (35.0, "positive", "deg", "autopilot rudder command limit"),
    "h": (0.1, "positive", "s", "RK4 step"),
    "Delta": (None, "positive", "m", "LOS lookahead (default: Problem 1's rule from T, K)"),
    "R": (None, "positive", "m", "circle of acceptance (default: Problem 1's rule, at most half "
                                 "the shortest leg)"),
    "V_c": (0.0, "nonnegative", "m/s", "current speed"),
    "beta_c_deg": (0.0, "real", "deg", "current direction (towards, from North)"),
    "identified": (0.0, "nonnegative", "", "1: also fly the design made on the Nomoto model "
                                           "identified from zig-zag trials"),
}
#: Mission waypoints in ship lengths (N, E): legs of 15-20 L, a starboard and two port turns.
MISSION_WAYPOINTS_L = ((0.0, 0.0), (20.0, 0.0), (20.0, 15.0), (35.0, 15.0), (35.0, 0.0))

#: Physical ranges of the vessel's parameters and of the commands' own numbers
#: {name: (lo, hi, unit, why)}, checked (|v| in [lo, hi]) before any computation
#: (:func:`gnc_sym.io.check_ranges`); outside them the derivation breaks down numerically
#: (U0 = 1e-300 makes the linearisation singular) or the run's size explodes (h = 1e-6).
RANGES = {
    "U0": (0.5, 15.0, "m/s", "a cargo ship's speed through the water"),
    "L": (20.0, 400.0, "m", "a ship's length between perpendiculars"),
    "m": (1e-4, 1.0, "", "the Mariner's non-dimensional mass m' (about 0.0080)"),
    "Iz": (1e-5, 1.0, "", "the Mariner's non-dimensional yaw inertia Iz' (about 0.00039)"),
    "h": (1e-2, 1.0, "s", "RK4 step of the manoeuvring model (servo time constant ~1 s)"),
    "sample": (5e-2, 60.0, "s", "sampling interval of a zig-zag trial's record"),
    "reversals": (2.0, 20.0, "", "rudder reversals of a zig-zag trial"),
}
#: Longest time the rudder may take to reach the commanded angle in a manoeuvre (s): IMO
#: A.601 asks 35 deg to 30 deg the other side in 28 s; a rudder that takes minutes turns the
#: ship by its asymmetry, not by the manoeuvre.
RUDDER_REACH_MAX_S = 120.0

_CHUNK = 2000           # RK4 steps per call of the compiled run (one library for every run)
_T_MAX = 20000.0        # longest manoeuvre leg simulated (s)
_NO_CURRENT = ("V_c", "beta_c")


# ------------------------------------------------------------------------------------ parameters
def vessel(name):
    """The model of a named vessel (``--vessel``); only ``mariner`` is known."""
    if name not in VESSELS:
        raise ParameterError("vessel", f"must be one of: {', '.join(sorted(VESSELS))}", name)
    return VESSELS[name]()


@functools.lru_cache(maxsize=None)
def _model():
    return mariner_model.mariner()


def split_params(params, spec, allow_model=True, exclude=(), why_excluded=None):
    """Split ``params`` into the command's own (``spec``, checked) and the model's parameters.

    A name known to neither, or a model parameter in ``exclude``, raises :class:`ParameterError`
    naming it; model values are checked against their domains (e.g. ``U0 > 0``).

    Returns
    -------
    own (dict, defaults filled in; ``None`` defaults stay None), model overrides (dict)
    """
    params = dict(params or {})
    model = _model()
    own, mp = {}, {}
    for k, v in params.items():
        if k in spec:
            own[k] = v
        elif allow_model and k in model.param_names and k not in exclude:
            mp[k] = model.var(k).check(v)
        else:
            known = list(spec) + ([n for n in model.param_names if n not in exclude]
                                  if allow_model else [])
            why = why_excluded or "the manoeuvres are run in calm water"
            rule = (f"not available here ({', '.join(exclude)}: {why})" if k in exclude
                    else f"unknown parameter (known: {', '.join(known)})")
            raise ParameterError(k, rule)
    spec_set = {k: s for k, s in spec.items() if s[0] is not None or k in own}
    out = resolve_params(spec_set, own)
    out.update({k: None for k in spec if k not in out})
    check_ranges({**mp, **{k: v for k, v in out.items() if v is not None}}, RANGES)
    return out, mp


def _pvec(overrides):
    return _model().param_values(overrides)


def _check_rudder(rudder_deg, mp):
    dmax = math.degrees(mp.get("delta_max", _model().var("delta_max").default))
    if not 0 < rudder_deg <= dmax * (1 + 1e-12):
        raise ParameterError("rudder_deg", f"must be in (0, {dmax:g}] deg (the rudder limit)",
                             rudder_deg)
    # the rudder must reach the command: rate-limited travel plus ~4 servo time constants
    rate = mp.get("delta_dot_max", _model().var("delta_dot_max").default)
    tau = mp.get("T_delta", _model().var("T_delta").default)
    reach = math.radians(rudder_deg) / rate + 4.0 * tau
    if not reach <= RUDDER_REACH_MAX_S:
        raise ParameterError("delta_dot_max, T_delta",
                             f"the rudder would need about {reach:.3g} s to reach "
                             f"{rudder_deg:g} deg (rudder_deg/delta_dot_max + 4 T_delta); a "
                             f"manoeuvre needs it within {RUDDER_REACH_MAX_S:g} s, else the turn "
                             "is the hull's asymmetry, not the rudder's")


def check_params(kind, params=None):
    """Every refusal of a command, decided before any computation: (own, model overrides).

    ``kind`` is ``"nomoto"``, ``"turning-circle"``, ``"zigzag"``, ``"identify"`` or
    ``"mission"``. Unknown names, values outside their domains (``U0 <= 0``, ...), ``rudder_deg``
    outside (0, δ_max], ``heading_deg <= 0``, a non-integer ``seed`` or ``reversals`` raise
    :class:`ParameterError` naming the parameter.
    """
    if kind == "nomoto":
        return split_params(params, {}, exclude=_NO_CURRENT,
                            why_excluded="a current has no place in the Nomoto derivation, "
                                         "a linearisation in calm water")
    if kind == "turning-circle":
        own, mp = split_params(params, {k: MANOEUVRE_PARAMS[k] for k in ("rudder_deg", "h")},
                               exclude=_NO_CURRENT)
    elif kind == "zigzag":
        spec = dict(MANOEUVRE_PARAMS, rudder_deg=(10.0,) + MANOEUVRE_PARAMS["rudder_deg"][1:])
        own, mp = split_params(params, spec, exclude=_NO_CURRENT)
    elif kind == "identify":
        own, mp = split_params(params, IDENTIFY_PARAMS, exclude=_NO_CURRENT)
        _check_int("seed", own["seed"], 0)
        _check_int("reversals", own["reversals"], 2)
        if _check_int("sides", own["sides"], 1) > 2:
            raise ParameterError("sides", "must be 1 (starboard first) or 2 (both trials)",
                                 own["sides"])
    elif kind == "mission":
        return split_params(params, MISSION_PARAMS, exclude=_NO_CURRENT)
    else:
        raise ValueError(f"unknown kind {kind!r}")
    _check_rudder(own["rudder_deg"], mp)
    if "heading_deg" in own:
        _check_heading(own["heading_deg"])
    return own, mp


# ------------------------------------------------------------------------------------ Nomoto
@functools.lru_cache(maxsize=None)
def nomoto_symbolic():
    """The sway-yaw linearisation and r/δ in SymPy, symbolic in the derivatives, L and U0.

    The model's SymPy view (:meth:`gnc_sym.model.Model.to_sympy`, translated from the CasADi
    graph) is differentiated by SymPy at straight motion u = v = r = δ = 0:
    A = ∂(v̇, ṙ)/∂(v, r), b = ∂(v̇, ṙ)/∂δ — a differentiation independent of CasADi's, which
    :func:`nomoto` compares with :meth:`Model.linearise`. Then
    :math:`G(s) = [0\\ 1] (sI - A)^{-1} b = (b_r s + a_{rv} b_v - a_{vv} b_r) / (s^2 - \\operatorname{tr} A\\, s + \\det A)`
    and ([F21] §7.2)

    .. math::
        K = \\frac{a_{rv} b_v - a_{vv} b_r}{\\det A},\\quad T_3 = \\frac{b_r}{a_{rv} b_v - a_{vv} b_r},
        \\quad T_1 T_2 = \\frac{1}{\\det A},\\quad T_1 + T_2 = -\\frac{\\operatorname{tr} A}{\\det A}.

    Returns
    -------
    dict with SymPy ``A``, ``b``, ``G`` (in ``s``), ``K``, ``T3``, ``T1T2``, ``T1_plus_T2``,
    ``T1``, ``T2`` (the larger and the smaller root), and ``symbols`` (name -> Symbol).
    """
    m = _model()
    syms = {n: sympy.Symbol(n, positive=True) for n in ("L", "U0", "m", "Iz", "T_delta")}
    syms.update({n: sympy.Symbol(n, real=True) for n in m.param_names + m.state_names
                 + m.input_names if n not in syms})
    view = m.to_sympy(symbols=syms)
    at0 = {syms[n]: 0 for n in m.state_names + m.input_names}
    A = sympy.Matrix(2, 2, lambda i, j: sympy.factor(
        sympy.diff(view[("v", "r")[i]], syms[("v", "r")[j]]).subs(at0)))
    b = sympy.Matrix(2, 1, lambda i, j: sympy.factor(
        sympy.diff(view[("v", "r")[i]], syms["delta"]).subs(at0)))
    s = sympy.Symbol("s")
    M = s * sympy.eye(2) - A
    # c (sI - A)^-1 b with c = [0 1]: the adjugate over the determinant
    G = sympy.factor(sympy.cancel((M.adjugate()[1, :] * b)[0])) / sympy.factor(M.det())
    det, tr = A.det(), A.trace()
    num0 = A[1, 0] * b[0] - A[0, 0] * b[1]
    K = sympy.factor(sympy.cancel(num0 / det))
    T3 = sympy.factor(sympy.cancel(b[1] / num0))
    T1T2 = sympy.factor(sympy.cancel(1 / det))
    S = sympy.factor(sympy.cancel(-tr / det))
    disc = sympy.sqrt(S**2 - 4 * T1T2)
    num_G, den_G = sympy.fraction(sympy.together(G))
    coeffs = sympy.Poly(num_G, s).all_coeffs() + [sympy.Integer(0)] + \
        sympy.Poly(den_G, s).all_coeffs()
    args = [syms[n] for n in m.param_names]
    numeric = sympy.lambdify(args, [K, T3, (S + disc) / 2, (S - disc) / 2], "math")
    tf = sympy.lambdify(args, coeffs, "math")
    n_num = len(sympy.Poly(num_G, s).all_coeffs())
    return {"A": A, "b": b, "G": G, "s": s, "K": K, "T3": T3, "T1T2": T1T2, "T1_plus_T2": S,
            "T1": (S + disc) / 2, "T2": (S - disc) / 2, "symbols": syms,
            "numeric": numeric, "tf_coefficients": tf, "n_num": n_num}


def nomoto(params=None):
    """Second-order Nomoto model of the Mariner derived from its linearisation ([F21] §7.2).

    The numbers come from :meth:`Model.linearise` (exact CasADi Jacobians; A, b in SI units,
    states [v, r], input δ the rudder state) and, independently, from the SymPy differentiation
    of the model's SymPy view (:func:`nomoto_symbolic`) evaluated at the same parameters
    (``check`` holds the largest relative difference of K, T1, T2, T3 between the two). K (1/s), T1, T2, T3, T = T1 + T2 − T3 (s).

    Parameters
    ----------
    params : dict, optional
        Model parameters by name (e.g. ``{"U0": 5.0}``).

    Returns
    -------
    Result with ``K, T1, T2, T3, T, A, b, published, rel_diff`` (derived/published − 1; only
    meaningful at the default U0), ``poles``, ``transfer_function`` (SymPy in s, numbers),
    ``symbolic`` (K and T3 as expressions), ``params`` (the model parameters set), ``check``.
    """
    _own, mp = check_params("nomoto", params)
    m = _model()
    sys = m.linearise(x0=np.zeros(len(m.states)), u0=np.zeros(1), p=mp)
    iv, ir, idl = (m.state_names.index(n) for n in ("v", "r", "delta"))
    A = sys.A[np.ix_([iv, ir], [iv, ir])]
    b = sys.A[[iv, ir], idl]
    (a11, a12), (a21, a22) = A
    det, tr = a11 * a22 - a12 * a21, a11 + a22
    num0 = a21 * b[0] - a11 * b[1]
    poles = np.roots([1.0, -tr, det])
    if np.any(np.abs(poles.imag) > 0) or np.any(poles.real >= 0):
        raise GncError(f"nomoto: the sway-yaw poles {poles} are not real and stable; no "
                       "second-order Nomoto form with real time constants")
    T1, T2 = sorted((-1.0 / poles.real).tolist(), reverse=True)
    K, T3 = num0 / det, b[1] / num0
    out = {"K": float(K), "T1": T1, "T2": T2, "T3": float(T3), "T": T1 + T2 - float(T3)}

    symb = nomoto_symbolic()
    pvals = [float(v) for v in m.param_values(mp)]
    num = dict(zip(("K", "T3", "T1", "T2"), symb["numeric"](*pvals)))
    check = max(abs(num[k] / out[k] - 1) for k in num)
    c = symb["tf_coefficients"](*pvals)
    nn = symb["n_num"]
    s_ = symb["s"]
    num_p, den_p = c[:nn], c[nn + 1:]
    num_p, den_p = ([a / den_p[-1] for a in v] for v in (num_p, den_p))  # den(0) = 1
    G_num = (sum(sympy.Float(a, 8) * s_**(nn - 1 - i) for i, a in enumerate(num_p))
             / sum(sympy.Float(a, 8) * s_**(len(den_p) - 1 - i) for i, a in enumerate(den_p)))
    res = Result(out)
    res.update({
        "A": A, "b": b, "states": ["v", "r"], "input": "delta", "poles": poles.real,
        "published": {k: PUBLISHED[k] for k in ("K", "T1", "T2", "T3", "T")},
        "published_source": PUBLISHED["source"],
        "rel_diff": {k: out[k] / PUBLISHED[k] - 1 for k in ("K", "T1", "T2", "T3", "T")},
        "transfer_function": G_num,
        "symbolic": {"K": symb["K"], "T3": symb["T3"], "A": symb["A"], "b": symb["b"]},
        "check": check, "params": mp,
    })
    return res


# ------------------------------------------------------------------------------------ simulation
@functools.lru_cache(maxsize=None)
def _step():
    """RK4 step of the Mariner with δ_c and h at run time: (x, [p; δ_c; h]) -> x_next (SX)."""
    m = _model()
    n_p = len(m.params)
    x = ca.SX.sym("x", len(m.states))
    q = ca.SX.sym("p", n_p + 2)
    pm, dc, h = q[:n_p], q[n_p], q[n_p + 1]
    x_next = sim.rk4(lambda xx: m.f(xx, dc, pm), x, h)
    return ca.Function("mariner_rk4", [x, q], [x_next], ["x", "p"], ["x_next"])


def _q(pv, dc, h):
    return np.r_[pv, dc, h]


def _partial(x, pv, dc, tau):
    """The state after an RK4 step of length tau from x (the run's own integrator, by the VM)."""
    if tau == 0:
        return np.asarray(x, float)
    return np.array(_step()(x, _q(pv, dc, tau))).ravel()


class _Traj:
    """Stored samples (t, X) with the rudder command of each segment."""

    def __init__(self):
        self.t, self.X, self.dc = [], [], []

    def add(self, t, X, dc):
        self.t.append(np.asarray(t, float))
        self.X.append(np.asarray(X, float))
        self.dc.append(np.full(len(t), dc))

    def arrays(self):
        return np.concatenate(self.t), np.vstack(self.X), np.concatenate(self.dc)


def _run_until(x0, t0, pv, dc, h, g, t_max, backend="c"):
    """Run from (t0, x0) with δ_c held until g(x) first crosses zero upwards (g(x0) < 0).

    The run goes in compiled chunks (:func:`gnc_sym.simulate.simulate`); the crossing between
    samples k and k+1 is the root τ ∈ (0, h] of g(RK4_τ(x_k)) (Brent), so the event time and state
    are those of the integrator, not of the sampling grid.

    Returns
    -------
    t (samples up to and including the event), X, t_event, x_event, or None when no crossing
    occurs before t0 + t_max.
    """
    from scipy.optimize import brentq

    q = _q(pv, dc, h)
    ts, Xs = [], []
    x, t = np.asarray(x0, float), float(t0)
    while t - t0 < t_max:
        res = sim.simulate(_step(), x, _CHUNK, params=q, backend=backend,
                           state_names=STATE_NAMES, dt=h)
        X = res.x
        gv = np.asarray(g(X))  # g works on rows of X (x[..., i])
        idx = np.nonzero((gv[:-1] < 0) & (gv[1:] >= 0))[0]
        if idx.size:
            k = int(idx[0])
            tau = brentq(lambda s: g(_partial(X[k], pv, dc, s)), 0.0, h, xtol=1e-12, rtol=1e-14)
            xe = _partial(X[k], pv, dc, tau)
            te = t + k * h + tau
            ts.append(t + res.t[:k + 1])
            Xs.append(X[:k + 1])
            ts.append(np.array([te]))
            Xs.append(xe[None, :])
            return np.concatenate(ts), np.vstack(Xs), te, xe
        ts.append(t + res.t[:-1])
        Xs.append(X[:-1])
        x, t = X[-1], t + _CHUNK * h
    return None


def _refine_extremum(t, X, pv, dc, h, i_state, sign):
    """Extremum of state ``i_state`` of a stored leg: where its derivative (the yaw rate for ψ)
    changes sign; located inside the step by Brent on the RK4 step of variable length.

    ``sign`` = +1 for a maximum (rate from > 0 to <= 0), −1 for a minimum. Returns (t*, x*).
    """
    from scipy.optimize import brentq

    ir = STATE_NAMES.index("r")
    rate = sign * X[:, ir]
    idx = np.nonzero((rate[:-1] > 0) & (rate[1:] <= 0))[0]
    if not idx.size:
        return None
    k = int(idx[0])
    dt = t[k + 1] - t[k]
    tau = brentq(lambda s: -sign * _partial(X[k], pv, dc, s)[ir], 0.0, dt, xtol=1e-12,
                 rtol=1e-14)
    return t[k] + tau, _partial(X[k], pv, dc, tau)


# ------------------------------------------------------------------------------------ IMO
def imo_zigzag_limits(L, U):
    """IMO MSC.137(76) 10°/10° zig-zag overshoot limits (deg) for L/U (s) ([IMO02] 5.3.3.1).

    first:  10° if L/U < 10 s, 20° if L/U >= 30 s, else 5 + ½ (L/U);
    second: 25° if L/U < 10 s, 40° if L/U >= 30 s, else 17.5 + 0.75 (L/U).
    """
    lu = L / U
    if lu < 10:
        return 10.0, 25.0
    if lu >= 30:
        return 20.0, 40.0
    return 5.0 + 0.5 * lu, 17.5 + 0.75 * lu


def _criterion(value, limit, applies=True, unit="m", what=""):
    return {"value": float(value), "limit": float(limit), "unit": unit,
            "pass": bool(value <= limit), "margin": float(limit - value), "applies": bool(applies),
            "rule": what}


def _speed(X, U0):
    """Speed through the water U = sqrt((U0 + u)^2 + v^2) (m/s) of states ``X`` (one per row)."""
    iu, iv = STATE_NAMES.index("u"), STATE_NAMES.index("v")
    return np.hypot(U0 + X[:, iu], X[:, iv])


# ------------------------------------------------------------------------------------ turning circle
def turning_circle(params=None, backend="c"):
    """Turning circle to starboard in generated C; advance, transfer, tactical diameter, radius.

    Rudder command ``rudder_deg`` executed at t = 0 from u = v = r = ψ = δ = 0 at U0 (position
    (0, 0), the execute point, course North). With the heading change ψ(t):

    - advance: N at ψ = 90°, transfer: E at ψ = 90°, tactical diameter: E at ψ = 180°;
    - steady turning radius: R = U/r at the end of the run (two full turns, ψ = 720°), with U the
      speed through the water (the manoeuvre runs in calm water: no current is accepted, so it
      is also the speed over ground), and a least-squares circle fitted to the last turn beside it.

    The instants ψ = 90°, 180° are located inside the RK4 step (:func:`_run_until`). IMO
    MSC.137(76): advance <= 4.5 L, tactical diameter <= 5 L (the standard's rudder is 35°).

    Parameters
    ----------
    params : dict, optional
        ``rudder_deg`` (35, in (0, δ_max]), ``h`` (0.1 s), and model parameters (``U0``, ...;
        not the current).

    Returns
    -------
    Result with ``advance, transfer, tactical_diameter, steady_radius`` (m), ``imo``,
    ``times`` (s), ``steady_radius_fit``, ``steady_yaw_rate``, ``steady_speed``, ``params``;
    ``data`` holds the track.
    """
    own, mp = check_params("turning-circle", params)
    pv = _pvec(mp)
    P = dict(zip(_model().param_names, pv))
    h, dc = own["h"], math.radians(own["rudder_deg"])
    ipsi = STATE_NAMES.index("psi")
    x0 = np.zeros(len(STATE_NAMES))
    events, traj = {}, _Traj()
    t0, x = 0.0, x0
    for deg in (90.0, 180.0, 720.0):
        target = math.radians(deg)
        got = _run_until(x, t0, pv, dc, h, lambda xx, a=target: xx[..., ipsi] - a, _T_MAX)
        if got is None:
            raise ParameterError("rudder_deg", f"the turn never reaches a {deg:g} deg heading "
                                 f"change within {_T_MAX:g} s (rudder {own['rudder_deg']:g} deg)",
                                 own["rudder_deg"])
        t, X, t0, x = got
        traj.add(t[:-1] if deg != 720.0 else t, X[:-1] if deg != 720.0 else X, dc)
        events[deg] = (t0, x.copy())
    iN, iE, ir = (STATE_NAMES.index(n) for n in ("N", "E", "r"))
    tt, XX, _ = traj.arrays()
    U_end = float(_speed(x[None, :], P["U0"])[0])
    R_steady = U_end / abs(x[ir])
    last = tt >= events[180.0][0] + (events[720.0][0] - events[180.0][0]) * 0.5
    Rfit = _circle_fit(XX[last, iN], XX[last, iE])[2]
    L = P["L"]
    adv, tra = events[90.0][1][iN], events[90.0][1][iE]
    tac = events[180.0][1][iE]
    applies = abs(own["rudder_deg"] - 35.0) < 1e-9
    imo = {
        "advance": _criterion(adv, 4.5 * L, applies, "m", "advance <= 4.5 L (35 deg rudder)"),
        "tactical_diameter": _criterion(tac, 5.0 * L, applies, "m",
                                        "tactical diameter <= 5 L (35 deg rudder)"),
        "L": L, "U": P["U0"],
    }
    res = Result({
        "advance": float(adv), "transfer": float(tra), "tactical_diameter": float(tac),
        "steady_radius": float(R_steady), "imo": imo,
        "steady_radius_fit": float(Rfit), "steady_yaw_rate": float(x[ir]),
        "steady_speed": U_end,
        "times": {"heading_90": events[90.0][0], "heading_180": events[180.0][0],
                  "end": events[720.0][0]},
        "rudder_deg": own["rudder_deg"], "h": h, "backend": backend,
        "params": {**own, **mp},
    }, data={"t": tt, "X": XX, "L": L, "events": events})
    return res


def _circle_fit(x, y):
    """Least-squares circle (x0, y0, R) through points: Kåsa's linear fit
    x² + y² = 2 a x + 2 b y + c, R = sqrt(c + a² + b²)."""
    A = np.column_stack([2 * x, 2 * y, np.ones_like(x)])
    a, b, c = np.linalg.lstsq(A, x**2 + y**2, rcond=None)[0]
    return a, b, math.sqrt(c + a * a + b * b)


# ------------------------------------------------------------------------------------ zig-zag
def _zigzag_run(pv, rudder, heading, h, reversals, backend="c", name="heading_deg", first=1.0):
    """Zig-zag from rest: starboard first (``first`` = −1: port first), rudder reversed at
    ±heading (instants inside the step).

    Returns the trajectory, the reversal events [(t, x)], the extrema [(t, x)] after each
    reversal (the overshoot peaks), with the rudder command of each leg.
    """
    ipsi = STATE_NAMES.index("psi")
    x, t0 = np.zeros(len(STATE_NAMES)), 0.0
    traj, revs, peaks = _Traj(), [], []
    sign = float(first)
    ir = STATE_NAMES.index("r")
    for i in range(reversals + 1):
        dc = sign * rudder
        if i < reversals:  # to the next reversal, at psi = sign * heading
            g = (lambda xx, s=sign: s * xx[..., ipsi] - heading)
        else:  # after the last reversal: on to the overshoot extremum (r = 0)
            g = (lambda xx, s=sign: s * xx[..., ir])
        got = _run_until(x, t0, pv, dc, h, g, _T_MAX, backend)
        if got is None:
            raise ParameterError(name, f"the zig-zag heading {math.degrees(heading):g} deg is never "
                                 f"reached within {_T_MAX:g} s with {math.degrees(rudder):g} deg of "
                                 "rudder", math.degrees(heading))
        t, X, te, xe = got
        if 0 < i < reversals:  # the overshoot extremum of the previous reversal is on this leg
            pk = _refine_extremum(t, X, pv, dc, h, ipsi, -sign)
            if pk is None:
                raise GncError("zigzag: no heading extremum between two reversals")
            peaks.append(pk)
        elif i == reversals:
            peaks.append((te, xe.copy()))
        last = i == reversals
        traj.add(t if last else t[:-1], X if last else X[:-1], dc)
        if not last:
            revs.append((te, xe.copy()))
        x, t0 = xe, te
        sign = -sign
    return traj, revs, peaks


def _check_heading(heading_deg):
    if heading_deg <= 0:
        raise ParameterError("heading_deg", "must be > 0", heading_deg)


def zigzag(params=None, backend="c"):
    """Z-manoeuvre (zig-zag) rudder/heading, starboard first, in generated C ([IMO02]).

    Rudder +δ at t = 0 from rest at U0; reversed to −δ when ψ = +ψ_s, to +δ when ψ = −ψ_s, ...
    The reversal instants and the heading extrema (r = 0) are located inside the RK4 step. The
    first overshoot is ψ_max − ψ_s after the first reversal, the second −ψ_s − ψ_min after the
    second. IMO MSC.137(76): for 10°/10°, first overshoot and second overshoot limits by L/U
    (:func:`imo_zigzag_limits`) and the initial turning ability (distance run when the heading
    has changed by 10° with 10° rudder, i.e. at the first reversal, <= 2.5 L); for 20°/20°,
    first overshoot <= 25°.

    Parameters
    ----------
    params : dict, optional
        ``rudder_deg`` (10), ``heading_deg`` (10), ``h`` (0.1 s), model parameters.

    Returns
    -------
    Result with ``first_overshoot_deg``, ``second_overshoot_deg``, ``imo``, the times
    (``reversal_times``, ``first_overshoot_time``, ``second_overshoot_time``, s),
    ``initial_turning_distance`` (m), ``params``; ``data`` holds the trajectory.
    """
    own, mp = check_params("zigzag", params)
    pv = _pvec(mp)
    P = dict(zip(_model().param_names, pv))
    rudder, heading, h = math.radians(own["rudder_deg"]), math.radians(own["heading_deg"]), own["h"]
    traj, revs, peaks = _zigzag_run(pv, rudder, heading, h, 2, backend)
    ipsi = STATE_NAMES.index("psi")
    ov1 = math.degrees(peaks[0][1][ipsi] - heading)
    ov2 = math.degrees(-heading - peaks[1][1][ipsi])
    t, X, dc = traj.arrays()
    L, U0 = P["L"], P["U0"]
    # distance run to the first reversal (trapezoid on the samples, the last interval partial)
    first = t <= revs[0][0]
    sp = _speed(X, U0)
    dist1 = float(np.sum(np.diff(t[first]) * (sp[first][1:] + sp[first][:-1]) / 2))
    lim1, lim2 = imo_zigzag_limits(L, U0)
    pair = (round(own["rudder_deg"], 9), round(own["heading_deg"], 9))
    imo = {"L": L, "U": U0, "L_over_U": L / U0}
    if pair == (10.0, 10.0):
        imo["first_overshoot"] = _criterion(ov1, lim1, True, "deg",
                                            "10/10 first overshoot (limit by L/U)")
        imo["second_overshoot"] = _criterion(ov2, lim2, True, "deg",
                                             "10/10 second overshoot (limit by L/U)")
        imo["initial_turning"] = _criterion(dist1, 2.5 * L, True, "m",
                                            "distance run by 10 deg heading change <= 2.5 L")
    elif pair == (20.0, 20.0):
        imo["first_overshoot"] = _criterion(ov1, 25.0, True, "deg", "20/20 first overshoot <= 25")
    else:
        imo["note"] = "IMO MSC.137(76) sets limits for the 10/10 and 20/20 zig-zags only"
    return Result({
        "first_overshoot_deg": ov1, "second_overshoot_deg": ov2, "imo": imo,
        "reversal_times": [r[0] for r in revs],
        "first_overshoot_time": peaks[0][0], "second_overshoot_time": peaks[1][0],
        "initial_turning_distance": dist1,
        "rudder_deg": own["rudder_deg"], "heading_deg": own["heading_deg"], "h": h,
        "backend": backend, "params": {**own, **mp},
    }, data={"t": t, "X": X, "delta_c": dc, "reversals": revs, "peaks": peaks,
             "heading": heading})


# ------------------------------------------------------------------------------------ identification
def _check_int(name, value, lo):
    if value != int(value) or value < lo:
        raise ParameterError(name, f"must be an integer >= {lo}", value)
    return int(value)


@functools.lru_cache(maxsize=None)
def _nomoto_fit_step(dt):
    """RK4 step of the first-order Nomoto model with offset, δ linear over the step.

    ψ̇ = r, ṙ = (K (δ + δ0) − r)/T from :func:`gnc_sym.models.ship.nomoto` (``disturbance=True``:
    the offset is its ``d``); k1 at δ_k, k2 and k3 at (δ_k + δ_{k+1})/2, k4 at δ_{k+1}.
    (z = [ψ, r], [δ_k, δ_{k+1}], θ = [K, T, δ0]) -> z_next.
    """
    nom = ship.nomoto(disturbance=True)
    assert nom.param_names == ["T", "K", "d"]
    z, dd, th = ca.SX.sym("z", 2), ca.SX.sym("dd", 2), ca.SX.sym("theta", 3)
    pn = ca.vertcat(th[1], th[0], th[2])

    def f(zz, de):
        return ca.vertcat(zz[1], nom.f(zz[1], de, pn))

    dm = (dd[0] + dd[1]) / 2
    k1 = f(z, dd[0])
    k2 = f(z + dt / 2 * k1, dm)
    k3 = f(z + dt / 2 * k2, dm)
    k4 = f(z + dt * k3, dd[1])
    z_next = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("nomoto_fit_step", [z, dd, th], [z_next], ["z", "dd", "theta"], ["z_next"])


def fit_nomoto(records, theta0=(0.1, 50.0, 0.0)):
    """Least-squares fit of T ṙ + r = K (δ + δ0), ψ̇ = r to heading records (CasADi NLP, IPOPT).

    min over θ = (K, T, δ0) of ½ Σ_j Σ_k (ψ_jk − ψ̂_jk(θ))², with ψ̂_j the RK4 solution of record
    j from ψ̂_j0 = ψ_j0, r̂_j0 = 0 driven by its measured rudder δ_j (linear between samples), a
    ``mapaccum`` of :func:`_nomoto_fit_step` (exact derivatives for IPOPT). The covariance is
    Gauss–Newton, Cov = σ² (JᵀJ)⁻¹ with J = ∂(ψ − ψ̂)/∂θ and σ² = RSS/(n − 3) (Ljung, *System
    Identification*, 2nd ed., 1999, §9.3).

    Parameters
    ----------
    records : list of (t, psi, delta)
        Uniform sample times (s, the same interval in every record), heading (rad) and rudder
        angle (rad), each of shape (n_j,), starting from straight motion (r = 0).
    theta0 : initial guess (K, T, δ0).

    Returns
    -------
    dict with ``K`` (1/s), ``T`` (s), ``offset`` (rad), ``residual_rms``, ``residual_max`` (rad),
    ``cov`` (3x3, order K, T, offset), ``std`` (3,), ``corr`` (3x3), ``JtJ``, ``success``, ``n``
    and ``prediction`` (the fitted heading of each record).
    """
    recs = [tuple(np.asarray(a, float) for a in rec) for rec in records]
    dt = float(recs[0][0][1] - recs[0][0][0])
    for t, psi, delta in recs:
        if (t.size < 5 or psi.shape != t.shape or delta.shape != t.shape
                or not np.allclose(np.diff(t), dt, rtol=1e-9, atol=1e-12)):
            raise GncError("fit_nomoto: every record needs at least 5 samples of (t, psi, delta) "
                           "at the same uniform interval")
    step = _nomoto_fit_step(dt)
    scale = np.array([0.1, 100.0, 0.01])  # K, T, offset in units of their expected size
    thp = ca.MX.sym("theta", 3)
    res = []
    for t, psi, delta in recs:
        n = t.size
        Z = step.mapaccum(n - 1)(ca.DM([psi[0], 0.0]), ca.DM(np.vstack([delta[:-1], delta[1:]])),
                                 ca.repmat(thp, 1, n - 1))
        res.append(ca.DM(psi[1:]) - Z[0, :].T)
    e = ca.vertcat(*res)
    w = ca.MX.sym("w", 3)
    e_w = ca.substitute(e, thp, w * ca.DM(scale)) * (180.0 / math.pi)  # in deg
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.tol": 1e-12, "ipopt.max_iter": 500}
    solver = ca.nlpsol("nomoto_fit", "ipopt", {"x": w, "f": 0.5 * ca.sumsqr(e_w)}, opts)
    lbw, ubw = np.array([1e-4, 1.0, -0.3]) / scale, np.array([10.0, 5000.0, 0.3]) / scale
    sol = solver(x0=np.asarray(theta0, float) / scale, lbx=lbw, ubx=ubw)
    theta = np.array(sol["x"]).ravel() * scale
    # Gauss-Newton covariance in the physical parameters (residual in rad)
    ef = ca.Function("res", [thp], [e, ca.jacobian(e, thp)])
    r, Jr = (np.array(v) for v in ef(theta))
    r = r.ravel()
    n_res = r.size
    rss = float(r @ r)
    cov = rss / max(n_res - 3, 1) * np.linalg.inv(Jr.T @ Jr)
    std = np.sqrt(np.diag(cov))
    preds, off = [], 0
    for t, psi, _d in recs:
        m = t.size - 1
        preds.append(np.r_[psi[0], psi[1:] - r[off:off + m]])
        off += m
    return {"K": float(theta[0]), "T": float(theta[1]), "offset": float(theta[2]),
            "residual_rms": math.sqrt(rss / n_res), "residual_max": float(np.max(np.abs(r))),
            "cov": cov, "std": std, "corr": cov / np.outer(std, std), "JtJ": Jr.T @ Jr,
            "success": bool(solver.stats()["success"]), "n": n_res, "prediction": preds,
            "residual": lambda th: np.array(ef(th)[0]).ravel()}


def identify(params=None, backend="c"):
    """Identify the first-order Nomoto model with rudder offset from a simulated zig-zag trial.

    The trials are :func:`zigzag`'s manoeuvre, starboard first and (``sides`` = 2, default) port
    first, each run on for ``reversals`` rudder reversals (default 4, i.e. five rudder executes)
    up to the heading extremum after the last one (generated C), sampled every ``sample`` seconds
    (heading and rudder angle, linear interpolation of the stored run), with Gaussian heading
    noise of ``noise_deg`` (seed ``seed``) if asked; one (K, T, δ0) is fitted to both records by
    :func:`fit_nomoto`. The comparison with the derived model (:func:`nomoto`, T = T1 + T2 − T3)
    is made for K, T and for K/T, the high-frequency gain a zig-zag excites (it sets the PD
    gain K_p = T ω_n²/K); the correlation of the K and T estimates and their relative standard
    deviations show how poorly K and T are identifiable separately from one zig-zag.

    Returns
    -------
    Result with ``K`` (1/s), ``T`` (s), ``offset_deg``, ``residual_deg`` (RMS heading residual),
    ``residual_max_deg``, ``std`` (of K, T, offset_deg), ``K_over_T`` and its std,
    ``derived``, ``rel_diff``, ``identifiability`` (correlation, relative std devs, condition
    number of the scaled JᵀJ, a sentence with the numbers), ``params``.
    """
    own, mp = check_params("identify", params)
    seed, reversals, sides = (int(own[k]) for k in ("seed", "reversals", "sides"))
    pv = _pvec(mp)
    rudder, heading = math.radians(own["rudder_deg"]), math.radians(own["heading_deg"])
    ipsi, idl = STATE_NAMES.index("psi"), STATE_NAMES.index("delta")
    rng = np.random.default_rng(seed)
    records, trials = [], []
    for first in ((1.0, -1.0) if sides == 2 else (1.0,)):
        traj, _revs, _peaks = _zigzag_run(pv, rudder, heading, own["h"], reversals, backend,
                                          first=first)
        t, X, _dc = traj.arrays()
        ts = np.arange(0.0, t[-1] + 1e-9, own["sample"])
        if ts.size < 10:
            raise ParameterError("sample", f"too long for a trial of {t[-1]:.0f} s",
                                 own["sample"])
        psi = np.interp(ts, t, X[:, ipsi])
        delta = np.interp(ts, t, X[:, idl])
        psi_m = psi + math.radians(own["noise_deg"]) * rng.standard_normal(ts.size)
        psi_m[0] = psi[0]  # the execute point: heading known
        records.append((ts, psi_m, delta))
        trials.append({"first": "starboard" if first > 0 else "port", "t": ts, "psi": psi,
                       "psi_meas": psi_m, "delta": delta})
    fit = fit_nomoto(records)
    for tr, pred in zip(trials, fit["prediction"]):
        tr["psi_fit"] = pred
    der = nomoto(mp)
    K, T = fit["K"], fit["T"]
    g = np.array([1.0 / T, -K / T**2, 0.0])  # d(K/T)/dθ
    kt_std = float(math.sqrt(g @ fit["cov"] @ g))
    std = fit["std"]
    scale = np.array([K, T, 1.0])  # relative conditioning of K, T (offset in rad)
    JtJs = fit["JtJ"] * np.outer(scale, scale)
    ev = np.linalg.eigvalsh(JtJs[:2, :2])
    rho = float(fit["corr"][0, 1])
    idf = {
        "corr_K_T": rho, "rel_std_K": float(std[0] / K), "rel_std_T": float(std[1] / T),
        "rel_std_K_over_T": kt_std / (K / T),
        "condition_number_K_T": float(ev.max() / ev.min()),
        "K_rel_error": K / der["K"] - 1, "T_rel_error": T / der["T"] - 1,
    }
    # along the valley: K and T scaled together to the derived T, K/T and the offset kept
    th_v = np.array([K * der["T"] / T, der["T"], fit["offset"]])
    rv = fit["residual"](th_v)
    idf["residual_deg_at_derived_T"] = math.degrees(math.sqrt(float(rv @ rv) / rv.size))
    idf["statement"] = (
        f"K and T are poorly identifiable separately from one {own['rudder_deg']:g}/"
        f"{own['heading_deg']:g} zig-zag: their estimates are correlated with rho = {rho:.4f} "
        f"(relative std devs {100 * idf['rel_std_K']:.2g} % and {100 * idf['rel_std_T']:.2g} % "
        f"against {100 * idf['rel_std_K_over_T']:.2g} % for K/T; condition number of the "
        f"relative K-T information {idf['condition_number_K_T']:.3g}), and they miss the derived "
        f"K, T by {100 * idf['K_rel_error']:+.1f} % and {100 * idf['T_rel_error']:+.1f} % while "
        f"K/T is within {100 * abs((K / T) / (der['K'] / der['T']) - 1):.1f} %; moving T to the "
        f"derived {der['T']:.1f} s with K/T kept raises the heading residual from "
        f"{math.degrees(fit['residual_rms']):.2f} deg to {idf['residual_deg_at_derived_T']:.2f} "
        "deg.")
    res = Result({
        "K": K, "T": T, "offset_deg": math.degrees(fit["offset"]),
        "residual_deg": math.degrees(fit["residual_rms"]),
        "residual_max_deg": math.degrees(fit["residual_max"]),
        "std": {"K": float(std[0]), "T": float(std[1]), "offset_deg": math.degrees(std[2])},
        "K_over_T": K / T, "K_over_T_std": kt_std,
        "derived": {"K": der["K"], "T": der["T"], "K_over_T": der["K"] / der["T"]},
        "rel_diff": {"K": K / der["K"] - 1, "T": T / der["T"] - 1,
                     "K_over_T": (K / T) / (der["K"] / der["T"]) - 1},
        "identifiability": idf, "samples": int(fit["n"]),
        "trials": [{"first": tr["first"], "duration": float(tr["t"][-1])} for tr in trials],
        "success": fit["success"], "backend": backend,
        "params": {**own, **mp},
    }, data={"trials": trials})
    return res


# ------------------------------------------------------------------------------------ mission
MISSION_STATES = STATE_NAMES + ["waypoint"]


@functools.lru_cache(maxsize=8)
def _mission_step(waypoints, R, h):
    """One RK4 step of the mission loop on the nonlinear Mariner, a named Step.

    The loop is composed by signal name (:func:`gnc_sym.model.interconnect`): the Mariner model
    (input ``delta_c``), the waypoint switching and lookahead LOS of
    :meth:`gnc_sym.guidance.WaypointManager.los_model` (the active waypoint k as a state, switched
    at the start of the step in the circle of acceptance or by the along-track test) and
    Problem 1's PD autopilot (:func:`gnc_sym.models.ship.pd_autopilot`, its command ``delta_c``
    limited by ``delta_c_max``), held over the step. States [u, v, r, N, E, ψ, δ, waypoint];
    parameters the model's and ``Delta, R, Kp, Kd, delta_c_max`` by name (``R`` here is the
    default, checked against the legs).
    """
    wpm = WaypointManager(np.asarray(waypoints), R, cyclic=False, switching="both", name="R")
    loop = interconnect([_model(), wpm.los_model(),
                         ship.pd_autopilot(output="delta_c", limit="delta_c_max")],
                        name="mariner_waypoints", outputs=["delta_c"])
    return loop.step(h, hold=["delta_c"], name="mariner_waypoints_step")


def _leg_errors(wps, N, E, k):
    """Cross-track error of each sample to its active leg, and the largest |y_e| on the legs
    after the ship has first crossed each leg's line (the corner approach excluded)."""
    n = len(wps)
    act = np.clip(np.rint(k).astype(int), 1, n - 1)
    a, b = wps[act - 1], wps[act]
    y_e = path_errors(N, E, a.T, b.T)[1]
    worst = 0.0
    starts = np.r_[0, np.nonzero(np.diff(act))[0] + 1]
    ends = np.r_[starts[1:], len(act)]
    for s0, s1 in zip(starts, ends):
        y = y_e[s0:s1]
        cross = np.nonzero(np.sign(y[1:]) != np.sign(y[:-1]))[0]
        if cross.size and cross[0] + 1 < y.size:
            worst = max(worst, float(np.max(np.abs(y[cross[0] + 1:]))))
    return y_e, worst


def _design(T, K, U, P, legs):
    from gnc_sym.derivations.ship_scenarios import mission_design, pd_gains

    wn, Kp, Kd = pd_gains(T, K, P["zeta"], P["omega_b"])
    d = mission_design(T, K, U, math.radians(P["delta_max_deg"]))
    Delta = P["Delta"] if P["Delta"] is not None else d["lookahead"]
    R = P["R"] if P["R"] is not None else min(d["acceptance_radius"], 0.5 * float(legs.min()))
    return {"T": T, "K": K, "omega_n": wn, "Kp": Kp, "Kd": Kd, "Delta": Delta, "R": R}


def _summary(t, N, E, k, dc, wps, h):
    n = len(wps)
    done = np.nonzero(k >= n)[0]
    end = int(done[0]) if done.size else len(k) - 1
    y_e, on_legs = _leg_errors(wps, N[:end + 1], E[:end + 1], k[:end + 1])
    d = np.asarray(dc[:end])
    return {"waypoints_reached": int(np.count_nonzero(np.diff(k[:end + 1]))),
            "waypoints_total": n - 1, "finished": bool(done.size),
            "max_cross_track": float(np.max(np.abs(y_e))), "max_overshoot": on_legs,
            "rms_cross_track": float(np.sqrt(np.mean(y_e**2))),
            "max_abs_rudder_deg": math.degrees(float(np.max(np.abs(d)))) if d.size else 0.0,
            "mean_abs_rudder_deg": math.degrees(float(np.mean(np.abs(d)))) if d.size else 0.0,
            "time": float(t[end])}, end, y_e


def mission(params=None, steps=None, identified=False, backend="c"):
    """Problem 1's LOS + PD waypoint autopilot on the nonlinear Mariner, beside its linear prediction.

    Design (Problem 1's code, :mod:`gnc_sym.derivations.ship_scenarios`): the Nomoto model of
    :func:`nomoto` (first order, T = T1 + T2 − T3, K), PD gains K_p = T ω_n²/K,
    K_d = (2ζω_n T − 1)/K with ω_n from the bandwidth ω_b (``pd_gains``), lookahead Δ and circle
    of acceptance R from the turning ability (``mission_design``; R at most half the shortest
    leg), δ_c = sat(−K_p ssa(ψ − ψ_d) − K_d r) with ψ_d = χ_p + atan(−y_e/Δ) (``autopilot_law``).
    The loop runs on the nonlinear model (rudder servo, limits and the hull's asymmetry
    included), optionally in a current, in generated C (RK4, h); the linear prediction is
    ``run_mission`` on the Nomoto ship at U0 with the same design. With ``identified`` the
    design is also made from the Nomoto model of :func:`identify` (10/10 zig-zags) and run.

    Parameters
    ----------
    params : dict, optional
        :data:`MISSION_PARAMS` (``zeta``, ``omega_b``, ``delta_max_deg``, ``h``, ``Delta``, ``R``,
        ``V_c``, ``beta_c_deg``) and model parameters (``U0``, ...).
    steps : int, optional
        RK4 steps (default: three times the sailing time of the path).

    Returns
    -------
    Result with ``waypoints`` (m), ``design``, ``nonlinear`` and ``linear`` summaries
    (``waypoints_reached``, ``waypoints_total``, ``finished``, ``max_cross_track`` (m, largest
    |y_e| to the active leg over the run, corners included: right after a switch |y_e| starts at
    up to R, as in Problem 1's ``run_mission``), ``max_overshoot`` (m, largest |y_e| on a leg
    after the ship first crossed its line), ``rms_cross_track``, ``max_abs_rudder_deg``,
    ``mean_abs_rudder_deg`` (command), ``time`` (s)) and, with
    ``identified``, ``identified`` (design and nonlinear summary); ``data`` holds the runs.
    """
    from gnc_sym.derivations.ship_scenarios import run_mission

    own, mp = check_params("mission", params)
    identified = bool(identified or own["identified"])
    mp = dict(mp, V_c=own["V_c"], beta_c=math.radians(own["beta_c_deg"]))
    pv = _pvec(mp)
    P = dict(zip(_model().param_names, pv))
    L, U0, h = P["L"], P["U0"], own["h"]
    wps = np.asarray(MISSION_WAYPOINTS_L, float) * L
    legs = np.hypot(*np.diff(wps, axis=0).T)
    if steps is None:
        steps = int(math.ceil(3.0 * legs.sum() / U0 / h)) + 1
    if isinstance(steps, bool) or int(steps) != steps or steps < 1:
        raise ParameterError("steps", "must be an integer >= 1", steps)
    steps = int(steps)
    nom = nomoto({k: v for k, v in mp.items() if k not in ("V_c", "beta_c")})
    designs = {"derived": _design(nom["T"], nom["K"], U0, own, legs)}
    ident = None
    if identified:
        ident = identify({k: v for k, v in mp.items() if k not in ("V_c", "beta_c")})
        designs["identified"] = _design(ident["T"], ident["K"], U0, own, legs)
    for d in designs.values():  # refuse before any run
        WaypointManager(wps, d["R"], cyclic=False, switching="both", name="R")
    out = Result({"waypoints": wps, "L": L, "U0": U0, "current": {"V_c": own["V_c"],
                  "beta_c_deg": own["beta_c_deg"]}, "steps": steps, "h": h,
                  "design": designs["derived"]})
    data = {}
    x0 = np.zeros(len(MISSION_STATES))
    x0[-1] = 1.0
    for name, d in designs.items():
        step = _mission_step(tuple(map(tuple, wps)), float(d["R"]), h)
        q = {**P, "Kp": d["Kp"], "Kd": d["Kd"], "Delta": d["Delta"], "R": d["R"],
             "delta_c_max": math.radians(own["delta_max_deg"])}
        res = sim.simulate(step, dict(zip(MISSION_STATES, x0)), steps, params=q,
                           backend=backend)
        summ, end, y_e = _summary(res.t, res["N"], res["E"], res["waypoint"],
                                  res.outputs["delta_c"], wps, h)
        summ["backend"] = res.backend
        data[name] = {"res": res, "end": end, "y_e": y_e}
        if name == "derived":
            out["nonlinear"] = summ
        else:
            out["identified"] = {"design": d, "nonlinear": summ,
                                 "K": ident["K"], "T": ident["T"]}
    d = designs["derived"]
    lin = run_mission({"T": d["T"], "K": d["K"], "U": U0, "zeta": own["zeta"],
                       "omega_b": own["omega_b"], "delta_max_deg": own["delta_max_deg"],
                       "Delta": d["Delta"], "R": d["R"], "waypoints": wps.tolist(),
                       "switching": "both", "h": h})
    lsum, lend, ly = _summary(lin["t"], lin["N"], lin["E"], lin["waypoint"], lin["delta"], wps, h)
    out["linear"] = lsum
    data["linear"] = {"t": lin["t"], "N": lin["N"], "E": lin["E"], "delta": lin["delta"],
                      "y_e": ly, "end": lend}
    out["params"] = {**own, **mp}
    out.data = data
    return out


# ------------------------------------------------------------------------------------ scenario
def simulate_waypoints(steps=None, out=None, plots=None, force=False, params=None):
    """The ``mariner-waypoints`` scenario (``gnc-sym simulate``): :func:`mission` in generated C.

    Parameters as docs/PROTOCOL.md: ``steps`` (RK4 steps, default three times the sailing time),
    ``out`` (CSV of t and the eight states of the nonlinear run, written whole, refused if it
    exists unless ``force``), ``plots`` (folder for ``mission_track.png`` and
    ``mission_cross_track_rudder.png``, refused if not empty unless ``force``), ``params``
    (:data:`MISSION_PARAMS` and model parameters).

    Returns
    -------
    dict: ``steps``, ``dt``, ``final_state``, the design, the ``nonlinear`` and ``linear``
    summaries, ``files``.
    """
    from gnc_sym.io import prepare_out_dir, refuse_existing_file

    check_params("mission", params)  # refusals before any work
    if steps is not None and (isinstance(steps, bool) or int(steps) != steps or steps < 1):
        raise ParameterError("steps", "must be an integer >= 1", steps)
    if out is not None:
        refuse_existing_file(out, force)
    folder = prepare_out_dir(plots, force) if plots is not None else None
    res = mission(params, steps=steps)
    run = res.data["derived"]["res"]
    final = run.final()
    final["waypoint"] = int(round(final["waypoint"]))
    summary = {"steps": res["steps"], "dt": res["h"], "final_state": final,
               "design": res["design"], "nonlinear": res["nonlinear"], "linear": res["linear"],
               **({"identified": res["identified"]} if "identified" in res else {}),
               "backend": res["nonlinear"]["backend"], "files": []}
    if out is not None:
        summary["files"].append(str(run.to_csv(out, force=force)))
    if folder is not None:
        from gnc_sym.derivations.mariner_report import plot_mission

        summary["files"] += plot_mission(res, folder)
    return summary


def _scenario():
    from types import SimpleNamespace

    return SimpleNamespace(simulate=simulate_waypoints, params=MISSION_PARAMS,
                           doc="Problem 1's LOS + PD autopilot on the nonlinear Mariner")


SCENARIOS = {"mariner-waypoints": _scenario()}
