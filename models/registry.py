"""The model registry: every model of ``models/`` (and the closed loops the scenarios fly) by CLI name.

Each :class:`Entry` names a factory that builds a :class:`gnc_sym.model.Model`, a one-line
description with its source, and, where the model has one, a :class:`TrimSpec` (the operating point
``gnc-sym linearise NAME --trim`` uses): ships in straight-line motion, the UAV in wings-level level
flight at airspeed ``Va``, a heading loop at its set point. ``fixed`` names parameters that the
*symbolic* view holds at a number (the frame the textbook closed forms are written in, e.g. the
path-fixed frame χ_p = 0 of the cross-track model); ``--set`` changes that number.

``gnc-sym model list`` shows them all; a new model is one :func:`register` call (or one line in
``_ENTRIES``). A model whose module is not installed yet (``lazy`` entries, e.g. ``mariner`` while
``models/mariner.py`` is being written) is listed by :func:`names` only once it imports.

References
----------
[F21] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., 2021.
[BM12] R. W. Beard & T. W. McLain, *Small Unmanned Aircraft*, Princeton 2012.
"""
from __future__ import annotations

import importlib
import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from gnc_sym.errors import ParameterError
from gnc_sym.model import Model
from gnc_sym.models.ship import DELTA_MAX

__all__ = ["Entry", "TrimSpec", "register", "unregister", "names", "entry", "build", "describe",
           "solve_trim", "linearise", "check", "augment_integral_model", "heading_pd_loop",
           "los_loop"]


@dataclass
class TrimSpec:
    """How a registered model is trimmed.

    Either generic (``free`` states/inputs solved so that the derivatives of ``residuals`` vanish,
    :func:`gnc_sym.trim.trim`) or a model's own ``solver(model, p, tparams, at) -> (x, u)``.
    ``params`` are trim parameters given like model parameters (``--set Va=30``):
    {name: (default, unit, domain, doc)}. ``at`` lists the variables ``--at`` may hold fixed
    (None: any state or input); ``guess(p) -> dict`` starting values of the free variables.
    """

    description: str
    free: list = field(default_factory=list)
    residuals: list = field(default_factory=list)
    params: dict = field(default_factory=dict)
    solver: object = None
    at: list | None = None
    guess: object = None


@dataclass
class Entry:
    """A registered model: ``factory() -> Model``, description, source, trim, fixed parameters."""

    name: str
    factory: object
    description: str
    source: str = ""
    trim: TrimSpec | None = None
    fixed: dict = field(default_factory=dict)
    kind: str = "model"          # "model" or "closed loop"
    lazy: str = ""               # "module:function" of a factory imported on first use
    #: the point used when none is given: "zero" (every state and input 0) or "trim" (the trim at
    #: its default parameters: for models whose zero point is not an operating point, e.g. a UAV
    #: at V_a = 0, which has no finite linearisation)
    default_point: str = "zero"

    def available(self):
        """True when the factory can be imported (always for non-lazy entries)."""
        if not self.lazy:
            return True
        try:
            self._resolve()
            return True
        except (ImportError, AttributeError):
            return False

    def _resolve(self):
        if self.factory is None:
            mod, fn = self.lazy.split(":")
            self.factory = getattr(importlib.import_module(mod), fn)
        return self.factory


# ------------------------------------------------------------------------------------------------
# composed models (closed loops and augmented plants), from the models' own Functions
# ------------------------------------------------------------------------------------------------

def augment_integral_model(model, state, name=None, model_name=None):
    """``model`` with an integral state prepended: ż = x_state ([F21] §16, integral action).

    x_a = [z, x], ẋ_a = [x_state, f(x, u, p)]; inputs, parameters and outputs as in ``model``
    (the original dynamics are called as its CasADi Function: composed, not copied). The integral
    state is called ``name``, by default ``int_<state>`` (as
    :func:`gnc_sym.linear.augment_integral`); a name already used by the model is refused.
    """
    if state not in model.state_names:
        raise ParameterError("state", f"is not a state of model '{model.name}' (states: "
                             f"{', '.join(model.state_names)})", state)
    if name is None:
        name, how = f"int_{state}", "the default name (int_<state>); pass name="
    else:
        how = "name="
    used = model.state_names + model.input_names + model.param_names + model.output_names
    if name in used:
        raise ParameterError("name", f"integral state '{name}' of '{state}' clashes with the "
                             f"variable '{name}' of model '{model.name}'; choose another with "
                             f"{how}", name)
    m = Model(model_name or f"{model.name}_integral",
              description=f"{model.description}; integral state {name}_dot = {state}")
    m.state(name, unit=f"{model.var(state).unit} s".strip(), doc=f"integral of {state}")
    X = [m.state(v.name, unit=v.unit, doc=v.doc) for v in model.states]
    U = [m.input(v.name, unit=v.unit, doc=v.doc) for v in model.inputs]
    P = [m.param(v.name, v.default, unit=v.unit, domain=v.domain, doc=v.doc) for v in model.params]
    x, u, p = (ca.vertcat(*s) if s else ca.SX(0, 1) for s in (X, U, P))
    f = model.f(x, u, p)
    dyn = {name: X[model.state_names.index(state)]}
    dyn.update({n: f[i] for i, n in enumerate(model.state_names)})
    m.set_dynamics(dyn)
    if model.outputs:
        y = model.h(x, u, p)
        for i, n in enumerate(model.output_names):
            m.output(n, y[i])
    return m


def _design_gains():
    """PD gains of exam 1f (ζ = 1, ω_b = 0.3 rad/s: ω_n = ω_b/√(√2 − 1)) for T = 22 s, K = 0.1 1/s."""
    from gnc_sym.models.ship import nomoto_pd_gains

    return nomoto_pd_gains(22.0, 0.1, 1.0, 0.3 / math.sqrt(math.sqrt(2.0) - 1.0))


def heading_pd_loop():
    """Nomoto ship under the PD heading autopilot ([F21] §15.3; exam 1f), a closed loop.

    ψ̇ = r,  ṙ = (K sat(δ) − r)/T,  δ = −K_p ssa(ψ − ψ_d) − K_d r
    (:func:`gnc_sym.control.pd_heading`), saturated at ±δ_max. Defaults: T = 22 s, K = 0.1 1/s and the exact 1f gains; ψ_d = 0.
    """
    from gnc_sym.control import pd_heading
    from gnc_sym.models.ship import nomoto

    Kp0, Kd0 = _design_gains()
    nom = nomoto(saturation=True)
    m = Model("ship_heading_pd", description="Nomoto ship + PD heading autopilot (exam 1f)")
    psi = m.state("psi", unit="rad", doc="heading")
    r = m.state("r", unit="rad/s", doc="yaw rate")
    P = {v.name: m.param(v.name, v.default, unit=v.unit, domain=v.domain, doc=v.doc)
         for v in nom.params}
    Kp = m.param("Kp", Kp0, unit="rad/rad", domain="positive", doc="PD proportional gain")
    Kd = m.param("Kd", Kd0, unit="s", domain="nonnegative", doc="PD derivative gain")
    psi_d = m.param("psi_d", 0.0, unit="rad", doc="desired heading")
    delta = pd_heading(psi, psi_d, r, Kp, Kd)
    m.set_dynamics(psi=r, r=nom.f(r, delta, ca.vertcat(*[P[n] for n in nom.param_names])))
    m.output("delta", delta, unit="rad")
    return m


def los_loop():
    """Cross-track model under lookahead LOS guidance and the PD autopilot: one leg of ship-waypoints.

    ẏ_e = U sin(ψ − χ_p), ψ̇ = r, ṙ = (K sat(δ) − r)/T with ψ_d = χ_p + atan(−y_e/Δ)
    (:func:`gnc_sym.guidance.los_lookahead`, [F21] §12.4.2) and δ = −K_p ssa(ψ − ψ_d) − K_d r;
    defaults those of the ``ship-waypoints`` scenario (Δ = 100 m, U = 5 m/s, the exact 1f gains).
    """
    from gnc_sym.control import pd_heading
    from gnc_sym.guidance import los_lookahead
    from gnc_sym.models.ship import cross_track

    Kp0, Kd0 = _design_gains()
    ct = cross_track(saturation=True)
    m = Model("ship_los_loop", description="cross-track + lookahead LOS + PD autopilot")
    X = [m.state(v.name, unit=v.unit, doc=v.doc) for v in ct.states]
    P = {v.name: m.param(v.name, 5.0 if v.name == "U" else v.default, unit=v.unit,
                         domain=v.domain, doc=v.doc) for v in ct.params}
    Kp = m.param("Kp", Kp0, unit="rad/rad", domain="positive", doc="PD proportional gain")
    Kd = m.param("Kd", Kd0, unit="s", domain="nonnegative", doc="PD derivative gain")
    Delta = m.param("Delta", 100.0, unit="m", domain="positive", doc="lookahead distance")
    y_e, psi, r = X
    psi_d = los_lookahead(y_e, P["chi_p"], Delta)
    delta = pd_heading(psi, psi_d, r, Kp, Kd)
    f = ct.f(ca.vertcat(*X), delta, ca.vertcat(*[P[n] for n in ct.param_names]))
    m.set_dynamics({n: f[i] for i, n in enumerate(ct.state_names)})
    m.output("delta", delta, unit="rad").output("psi_d", psi_d, unit="rad")
    return m


def _ship(fn, **kw):
    def make():
        from gnc_sym.models import ship

        return getattr(ship, fn)(**kw)
    return make


def _cross_track_integral():
    from gnc_sym.models.ship import cross_track

    return augment_integral_model(cross_track(), "y_e", "z", "ship_cross_track_integral")


def _uav():
    from gnc_sym.models.uav import uav_model

    return uav_model()


def _uav_trim(model, p, tparams, at):
    from gnc_sym.models.uav import trim

    tr = trim(tparams["Va"], model=model, p=p, h=at.get("h", 100.0))
    return tr.x, tr.u


def _nav(fn, **kw):
    def make():
        from gnc_sym.models import navigation

        return getattr(navigation, fn)(**kw)
    return make


def _hydro(fn, **kw):
    def make():
        from gnc_sym.models import ship_hydro

        return getattr(ship_hydro, fn)(**kw)
    return make


def _straight(description, free, residuals, guess=None):
    return TrimSpec(description, free=free, residuals=residuals, guess=guess)


_F21 = "Fossen (2021)"
_ENTRIES = [
    Entry("nomoto", _ship("nomoto"), "first-order Nomoto yaw model T r_dot + r = K delta",
          f"{_F21} §7.2; exam P1 eq. (1); models/ship.py nomoto()",
          _straight("straight-line motion: r = 0, delta from r_dot = 0", ["delta"], ["r"])),
    Entry("path-following", _ship("path_following"),
          "planar path following at speed U: N, E, psi, r with Nomoto yaw",
          f"{_F21} Ch. 12; models/ship.py path_following()",
          _straight("straight-line motion at the heading --at psi (default 0): r = 0, "
                    "delta from r_dot = 0", ["delta"], ["r"])),
    Entry("cross-track", _ship("cross_track"),
          "cross-track error y_e_dot = U sin(psi - chi_p), psi_dot = r, Nomoto yaw",
          f"{_F21} Ch. 12; exam P1 1c; models/ship.py cross_track()",
          _straight("straight-line motion along the path: y_e_dot = r_dot = 0 for psi, delta",
                    ["psi", "delta"], ["y_e", "r"], guess=lambda p: {"psi": p["chi_p"]}),
          fixed={"chi_p": 0.0}),
    Entry("cross-track-integral", _cross_track_integral,
          "cross-track model with the integral state z_dot = y_e (x_a = [z, y_e, psi, r])",
          f"{_F21} §16; exam P1 1d (ERRATA 4)",
          _straight("straight-line motion along the path: y_e_dot = r_dot = 0 for psi, delta",
                    ["psi", "delta"], ["y_e", "r"], guess=lambda p: {"psi": p["chi_p"]}),
          fixed={"chi_p": 0.0}),
    Entry("kinematics-6dof", _ship("kinematics_6dof"),
          "6-DOF Euler-angle kinematics eta_dot = J(eta) nu (states eta, inputs nu)",
          f"{_F21} Ch. 2 eq. 2.40; exam P1 (ERRATA 1)"),
    Entry("heading-pd", heading_pd_loop, "closed loop: Nomoto ship + PD heading autopilot",
          f"{_F21} §15.3; exam 1f",
          _straight("at the set point: r = 0, psi from r_dot = 0", ["psi"], ["r"],
                    guess=lambda p: {"psi": p["psi_d"]}),
          fixed={"psi_d": 0.0, "delta_max": DELTA_MAX}, kind="closed loop"),
    Entry("ship-los-loop", los_loop,
          "closed loop: cross-track + lookahead LOS + PD (one leg of ship-waypoints)",
          f"{_F21} §12.4.2, §15.3; exam 1h; DESIGN.md ship-waypoints",
          _straight("on the path: r = 0, y_e and psi from y_e_dot = r_dot = 0", ["y_e", "psi"],
                    ["y_e", "r"], guess=lambda p: {"psi": p["chi_p"]}),
          fixed={"chi_p": 0.0, "delta_max": DELTA_MAX}, kind="closed loop"),
    Entry("aerosonde", _uav,
          "12-state fixed-wing UAV (Beard & McLain), Aerosonde figures",
          "[BM12] §5.1, App. E Table E.2; exam P2 (ERRATA 12-14); models/uav.py uav_model()",
          TrimSpec("wings-level, level flight at airspeed Va (alpha, delta_e, delta_t solved; "
                   "[BM12] §5.3)", params={"Va": (35.0, "m/s", "positive", "trim airspeed")},
                   solver=_uav_trim, at=["h"]), default_point="trim"),
    Entry("vehicle", _nav("vehicle"),
          "exam P3 vehicle: p_dot = R(Theta) v, M v_dot + D v = tau; z1, z2 measured",
          "exam P3 eqs. (27)-(31); REMUS 100 M, D; models/navigation.py vehicle()"),
    Entry("vehicle-bias", _nav("vehicle", bias=True),
          "exam P3 vehicle with accelerometer bias states b_dot = v2 (3d)",
          "exam P3 3d; models/navigation.py vehicle(bias=True)"),
    Entry("ins", _nav("ins"), "exam P3 INS kinematics p_dot = v, v_dot = u_a (41)-(43)",
          "exam P3 eqs. (41)-(44); models/navigation.py ins()"),
    Entry("roll-pitch", _hydro("roll_pitch_model"),
          "free roll and pitch with metacentric restoring (exam P4 4a)",
          f"{_F21} Ch. 4; models/ship_hydro.py roll_pitch_model()"),
    Entry("munk-surge-sway-yaw", _hydro("munk_surge_sway_yaw"),
          "3-DOF surge-sway-yaw spheroid hull with the Munk moment (exam P4)",
          f"{_F21} Ch. 3, 6; models/ship_hydro.py munk_surge_sway_yaw()"),
    # the Mariner-class cargo ship (issue 11): listed once models/mariner.py provides mariner()
    Entry("mariner", None, "Mariner-class cargo ship, 3-DOF nonlinear manoeuvring model",
          "Chislett & Strom-Tejsen (1965); models/mariner.py",
          lazy="gnc_sym.models.mariner:mariner"),
]
_REGISTRY = {e.name: e for e in _ENTRIES}
_BUILT = {}


def register(name, factory, description, source="", trim=None, fixed=None, kind="model",
             lazy="", default_point="zero"):
    """Add (or replace) a model under the CLI name ``name``; returns its :class:`Entry`.

    ``default_point``: "zero" or "trim" (needs ``trim``), the point linearise and check use when
    none is given.
    """
    if default_point not in ("zero", "trim") or (default_point == "trim" and trim is None):
        raise ParameterError("default_point", "must be 'zero' or 'trim' (with a trim)",
                             default_point)
    e = Entry(name, factory, description, source, trim, dict(fixed or {}), kind, lazy,
              default_point)
    _REGISTRY[name] = e
    _BUILT.pop(name, None)
    return e


def unregister(name):
    """Remove ``name`` from the registry (no error when it is not registered)."""
    _REGISTRY.pop(name, None)
    _BUILT.pop(name, None)


def names():
    """CLI names of the available models, in registration order."""
    return [n for n, e in _REGISTRY.items() if e.available()]


def entry(name):
    """The :class:`Entry` of ``name``; ParameterError naming ``model`` when unknown/unavailable."""
    e = _REGISTRY.get(name)
    if e is None or not e.available():
        why = "" if e is None else f" (its module {e.lazy.split(':')[0]} is not installed yet)"
        raise ParameterError("model", f"must be one of {', '.join(names())}{why}", name)
    return e


def build(name):
    """The :class:`gnc_sym.model.Model` registered as ``name`` (built once per process)."""
    e = entry(name)
    if name not in _BUILT:
        _BUILT[name] = e._resolve()()
    return _BUILT[name]


def _num(v):
    return None if v is None else float(v)


def describe(name):
    """JSON-ready description of a registered model: states, inputs, outputs, parameters, trim."""
    e, m = entry(name), build(name)
    t = e.trim
    trim = None
    if t is not None:
        trim = {"description": t.description, "free": list(t.free), "residuals": list(t.residuals),
                "params": [{"name": k, "default": _num(d), "unit": u, "domain": dom, "doc": doc}
                           for k, (d, u, dom, doc) in t.params.items()]}
    return {
        "name": name, "kind": e.kind, "model": m.name, "description": e.description,
        "source": e.source,
        "states": [{"name": v.name, "unit": v.unit} for v in m.states],
        "inputs": [{"name": v.name, "unit": v.unit} for v in m.inputs],
        "outputs": list(m.output_names),
        "params": [{"name": v.name, "default": _num(v.default), "unit": v.unit,
                    "domain": v.domain} for v in m.params],
        "trim": trim, "fixed_in_symbolic": dict(e.fixed), "default_point": e.default_point,
    }


def solve_trim(name, p=None, tparams=None, at=None):
    """The trim of registered model ``name``: (x, u) arrays in model order.

    ``p``: model parameter overrides; ``tparams``: trim parameters (e.g. ``{"Va": 30}``);
    ``at``: values of the variables the trim holds fixed, and starting guesses of the free ones
    (dict name -> value). Raises ParameterError for a model without a trim or an ``at`` name the
    trim cannot hold, DesignError when the trim does not exist at these parameters.
    """
    from gnc_sym.model import check_value
    from gnc_sym.trim import trim as generic_trim

    e, m = entry(name), build(name)
    t = e.trim
    if t is None:
        raise ParameterError("trim", f"model '{name}' defines no trim; give the operating point "
                                     f"with --at NAME=VALUE")
    at = dict(at or {})
    if t.at is not None:
        bad = [k for k in at if k not in t.at]
        if bad:
            raise ParameterError(bad[0], f"with --trim, model '{name}' may only hold "
                                         f"{', '.join(t.at) or 'nothing'} fixed")
    tp = {}
    for k, (d, _u, dom, _doc) in t.params.items():
        tp[k] = check_value(k, (tparams or {}).get(k, d), dom)
    pv = m.param_values(p)
    pd = dict(zip(m.param_names, pv.tolist()))
    if t.solver is not None:
        x, u = t.solver(m, dict(p or {}), tp, at)
        return np.asarray(x, float), np.asarray(u, float)
    guess = dict(t.guess(pd)) if t.guess else {}
    guess.update({k: v for k, v in at.items() if k in t.free})
    fixed = {k: v for k, v in at.items() if k not in t.free}
    tr = generic_trim(m, t.free, residuals=t.residuals, fixed=fixed, guess=guess, p=pv,
                      guesses=[{}])
    return tr.x, tr.u


def _point(name, at, p, trim, tparams):
    from gnc_sym.checking import operating_point

    if trim or (not at and entry(name).default_point == "trim"):
        return solve_trim(name, p=p, tparams=tparams, at=at)
    if tparams:
        raise ParameterError(next(iter(tparams)), "is a trim parameter; use it with trim=True")
    return operating_point(build(name), at)


def linearise(name, at=None, p=None, states=None, inputs=None, symbolic=False, trim=False,
              tparams=None, outputs=None):
    """``gnc-sym linearise`` from Python: :func:`gnc_sym.checking.linearisation` of model ``name``
    at ``at`` (dict name -> value, unnamed entries zero) or at its trim (``trim=True``, trim
    parameters in ``tparams``, e.g. ``{"Va": 30}``); symbolic parameters other than ``p`` and the
    entry's ``fixed`` ones stay SymPy symbols."""
    from gnc_sym.checking import linearisation

    e, m = entry(name), build(name)
    p = dict(p or {})
    x0, u0 = _point(name, at, p, trim, tparams)
    numeric = {**{k: v for k, v in e.fixed.items() if k not in p}, **p}
    return linearisation(m, x0, u0, p=numeric, states=states, inputs=inputs, symbolic=symbolic,
                         numeric_params=numeric, outputs=outputs)


def check(name, given, at=None, p=None, states=None, inputs=None, trim=False, tparams=None,
          rtol=1e-6, atol=1e-9, outputs=None):
    """``gnc-sym check`` from Python: hand-worked matrices ``given`` (dict "A"/"B"/"C"/"D" -> text)
    against model ``name``'s linearisation (:func:`gnc_sym.checking.check_linearisation`);
    returns ``{"check": {"equal", "entries", "counterexample", "verdict", "max_rel_gap", "points",
    "rtol", "atol"}}`` (:func:`gnc_sym.checking.compare`). With no ``at``, the point is the
    entry's ``default_point`` (zero, or the trim for the UAV models)."""
    from gnc_sym.checking import check_linearisation, parse_given

    e, m = entry(name), build(name)
    parse_given(m, given, states, inputs, outputs)
    x0, u0 = _point(name, at, p, trim, tparams)
    return check_linearisation(m, given, x0, u0, p=p, states=states, inputs=inputs,
                               symbolic_fixed=e.fixed, rtol=rtol, atol=atol, outputs=outputs)
