"""Models written once as CasADi expressions, with named signals and parameters.

A :class:`Model` holds states ``x``, inputs ``u`` and parameters ``p`` as CasADi SX symbols, the
explicit dynamics ``f_expl_expr`` (ẋ = f(x, u, p)) and optional outputs ``y = h(x, u, p)``; the field
names follow acados (``name, x, u, p, f_expl_expr``). Everything else (Jacobians, Lie derivatives,
SymPy views, generated C, simulations) is derived from those expressions.

Every value goes in by name: a dict ``{name: value}`` or a full-length sequence in declared order;
nothing is broadcast, and an unknown name, a missing value or a wrong length is refused by name
(:class:`gnc_sym.errors.ModelError` / :class:`~gnc_sym.errors.ParameterError`).

Models compose by signal name (:func:`interconnect`, in the spirit of python-control's
``interconnect``): an output named ``delta`` feeds every input named ``delta``; the result is a
:class:`Model` again. A model may have a discrete update (``set_update``: x⁺ = g(x, u, p) applied
at the start of every step, e.g. a waypoint index) and is turned into a named discrete-time step by
:meth:`Model.step` (RK4, :mod:`gnc_sym.simulate`).

Example
-------
>>> m = Model("nomoto")
>>> r = m.state("r", unit="rad/s")
>>> delta = m.input("delta", unit="rad")
>>> T = m.param("T", 22.0, unit="s", domain="positive")
>>> K = m.param("K", 0.1, unit="1/s", domain="nonzero")
>>> m.set_dynamics(r=(K * delta - r) / T)
Model('nomoto', x=['r'], u=['delta'], p=['T', 'K'])
>>> float(m.xdot({"r": 0.0}, {"delta": 0.1})[0])  # (K δ - r)/T = 0.01/22
0.00045454545454545455
"""
from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .errors import ModelError, ParameterError

_DOMAINS = {
    "real": ("must be a real number", lambda v: True),
    "positive": ("must be > 0", lambda v: v > 0),
    "nonnegative": ("must be >= 0", lambda v: v >= 0),
    "nonzero": ("must be != 0", lambda v: v != 0),
}

#: The parameter domains a model accepts.
DOMAINS = tuple(_DOMAINS)


@dataclass
class Var:
    """A named scalar variable of a model: its SX symbol, default value, unit and domain."""

    name: str
    sym: ca.SX
    default: float | None = None
    unit: str = ""
    domain: str = "real"
    doc: str = ""

    def check(self, value):
        """Raise :class:`ParameterError` unless ``value`` is a finite number in this domain."""
        return check_value(self.name, value, self.domain)


def check_value(name, value, domain="real"):
    """Parse ``value`` as a float and check it against ``domain``.

    ``domain`` is one of ``real``, ``positive`` (> 0), ``nonnegative`` (>= 0), ``nonzero`` (!= 0).
    Raises :class:`ParameterError` naming the parameter and the rule.
    """
    if isinstance(value, bool):
        raise ParameterError(name, "must be a number", value)
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(name, "must be a number", value) from None
    if not math.isfinite(v):
        raise ParameterError(name, "must be a finite number", value)
    if domain not in _DOMAINS:
        raise ModelError(f"parameter '{name}': domain {domain!r} is not one of "
                         f"{', '.join(DOMAINS)}")
    rule, ok = _DOMAINS[domain]
    if not ok(v):
        raise ParameterError(name, rule, value)
    return v


def _suggest(name, known):
    close = difflib.get_close_matches(str(name), list(known), n=1)
    return f"; did you mean '{close[0]}'?" if close else ""


_MISSING = ("error", "zero", "default")


def named_vector(variables, values, what, owner, missing="error", check=None, fill=None):
    """A numeric vector in the order of ``variables`` from values given by name.

    Parameters
    ----------
    variables : list of Var
        The declared variables (their order is the vector's).
    values : dict, sequence or None
        ``{name: value}`` or a full-length sequence in declared order. ``None`` means "all
        missing". A scalar is never broadcast.
    what : str
        ``"state"``, ``"input"`` or ``"parameter"``, for the messages.
    owner : str
        Model name, for the messages.
    missing : {"error", "zero", "default"}
        What a value not given becomes: refused by name, 0, or the variable's default (refused
        when it has none).
    check : callable, optional
        ``check(var, value) -> float`` (e.g. the parameter domain test).
    fill : float, optional
        The value of every variable a dict leaves out, given explicitly (e.g. ``fill=0``);
        overrides ``missing``.

    Raises
    ------
    ModelError
        Unknown names, a missing value or a sequence of the wrong length, each named; a
        ``missing`` that is not one of its three rules.
    """
    if missing not in _MISSING:
        raise ModelError(f"model '{owner}': missing={missing!r} is not one of "
                         f"{', '.join(_MISSING)}")
    names = [v.name for v in variables]
    n = len(names)
    if values is None:
        values = {}
    if fill is not None:
        fill = _finite(owner, what, "fill", fill)
    if isinstance(values, dict):
        unknown = [k for k in values if k not in names]
        if unknown:
            k = unknown[0]
            raise ModelError(f"model '{owner}': '{k}' is not a {what} (its {what}s: "
                             f"{', '.join(names) or 'none'}){_suggest(k, names)}")
        out = []
        for v in variables:
            if v.name in values:
                val = values[v.name]
            elif fill is not None:
                val = fill
            elif missing == "zero":
                val = 0.0
            elif missing == "default" and v.default is not None:
                val = v.default
            else:
                raise ModelError(f"model '{owner}': no value for {what} '{v.name}'"
                                 + (" (it has no default)" if missing == "default" else
                                    f"; give every {what} by name, or fill=0 to give those "
                                    "left out a value explicitly"))
            out.append(check(v, val) if check else _finite(owner, what, v.name, val))
        return np.array(out, dtype=float)
    arr = values
    if isinstance(arr, (ca.DM,)):
        arr = np.array(arr)
    try:
        arr = np.asarray(arr, dtype=float)
    except (TypeError, ValueError):
        raise ModelError(f"model '{owner}': {what} values must be numbers, by name (a dict) or a "
                         f"sequence of {n} in the order {names}") from None
    if arr.ndim == 0 or arr.size != n or (arr.ndim > 1 and max(arr.shape) != arr.size):
        got = "a scalar" if arr.ndim == 0 else f"{arr.size} values"
        raise ModelError(f"model '{owner}': {n} {what} values needed in the order "
                         f"[{', '.join(names)}] (or a dict by name), got {got}; nothing is broadcast")
    arr = arr.ravel()
    return np.array([check(v, a) if check else _finite(owner, what, v.name, a)
                     for v, a in zip(variables, arr)], dtype=float)


def _finite(owner, what, name, value):
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        raise ModelError(f"model '{owner}': {what} '{name}' must be a number (got {value!r})") \
            from None
    if not math.isfinite(v):
        raise ModelError(f"model '{owner}': {what} '{name}' must be finite (got {value!r})")
    return v


@dataclass
class Model:
    """A continuous-time model ẋ = f(x, u, p), y = h(x, u, p) as CasADi SX expressions.

    Build it with :meth:`state`, :meth:`input`, :meth:`param`, :meth:`set_dynamics` and
    :meth:`output` (and optionally :meth:`set_update` for a discrete update at each step).
    Parameters stay symbolic until :meth:`substitute` or a numeric call fills them with values
    (defaults unless overridden), so one model serves closed forms and numbers.

    ``signals`` holds internal algebraic signals (name -> (symbol, expression)) of a composed
    model (:func:`interconnect`): the connected inputs, defined by the outputs that feed them.
    Every derived form (``f_expl_expr``, Jacobians, SymPy view) has them substituted.
    """

    name: str
    states: list = field(default_factory=list)
    inputs: list = field(default_factory=list)
    params: list = field(default_factory=list)
    _f: dict = field(default_factory=dict)
    outputs: dict = field(default_factory=dict)
    description: str = ""
    signals: dict = field(default_factory=dict)
    updates: dict = field(default_factory=dict)
    output_units: dict = field(default_factory=dict)

    def __post_init__(self):
        if not (isinstance(self.name, str) and self.name.strip()):
            raise ModelError(f"Model: the name must be a non-empty string (got {self.name!r})")

    # ------------------------------------------------------------------ building
    def _new(self, kind, name, default, unit, domain, doc):
        if not (isinstance(name, str) and name.isidentifier()):
            raise ModelError(f"model '{self.name}': variable name {name!r} must be an identifier "
                             "(letters, digits, _)")
        if any(v.name == name for v in self.states + self.inputs + self.params):
            raise ModelError(f"model '{self.name}': variable '{name}' defined twice")
        if name in self.outputs:
            raise ModelError(f"model '{self.name}': variable '{name}' has the name of an output; "
                             "give it its own name")
        if domain not in _DOMAINS:
            raise ModelError(f"model '{self.name}': domain {domain!r} of '{name}' is not one of "
                             f"{', '.join(DOMAINS)}{_suggest(domain, DOMAINS)}")
        var = Var(name, ca.SX.sym(name), default, unit, domain, doc)
        kind.append(var)
        return var.sym

    def state(self, name, unit="", doc=""):
        """Declare a state; returns its SX symbol."""
        return self._new(self.states, name, None, unit, "real", doc)

    def input(self, name, unit="", doc=""):
        """Declare an input; returns its SX symbol."""
        return self._new(self.inputs, name, None, unit, "real", doc)

    def param(self, name, default, unit="", domain="real", doc=""):
        """Declare a parameter with a default value and domain; returns its SX symbol."""
        if domain not in _DOMAINS:
            raise ModelError(f"model '{self.name}': domain {domain!r} of '{name}' is not one of "
                             f"{', '.join(DOMAINS)}{_suggest(domain, DOMAINS)}")
        if default is not None:
            check_value(name, default, domain)
        return self._new(self.params, name, default, unit, domain, doc)

    def _declared(self):
        return ([v.sym for v in self.states + self.inputs + self.params]
                + [s for s, _e in self.signals.values()])

    def _check_expr(self, expr, what):
        """SX of one scalar whose symbols are all declared (names the offender and the fix)."""
        try:
            e = ca.SX(expr)
        except (NotImplementedError, TypeError, RuntimeError):
            raise ModelError(f"model '{self.name}': {what} must be a CasADi SX expression or a "
                             f"number (got {type(expr).__name__})") from None
        if e.numel() != 1:
            raise ModelError(f"model '{self.name}': {what} must be a scalar expression, got shape "
                             f"{e.shape}; give one expression per state/output")
        decl = self._declared()
        f = ca.Function("check", [ca.vertcat(*decl) if decl else ca.SX(0, 1)], [e],
                        {"allow_free": True})
        if f.has_free():
            free = [str(s) for s in f.free_sx()]
            hint = (f"declare it with m.param('{free[0]}', default)" if free else "")
            raise ModelError(f"model '{self.name}': {what} uses symbol '{free[0]}' that is not "
                             f"declared in this model; {hint} (or m.state / m.input)")
        for k in range(f.n_instructions()):
            if f.instruction_id(k) == ca.OP_CONST:
                c = f.instruction_constant(k)
                if not math.isfinite(c):
                    raise ModelError(f"model '{self.name}': {what} has a constant that is not "
                                     f"finite ({c}); a number beyond about 1e308 in it?")
        return e

    def set_dynamics(self, mapping=None, **exprs):
        """Set ẋ for states by name: ``set_dynamics(r=(K*delta - r)/T)``."""
        exprs = {**(mapping or {}), **exprs}
        names = self.state_names
        for k, e in exprs.items():
            if k not in names:
                raise ModelError(f"model '{self.name}': '{k}' is not a state (states: "
                                 f"{', '.join(names) or 'none'}){_suggest(k, names)}")
            self._f[k] = self._check_expr(e, f"the dynamics of '{k}'")
        return self

    def set_update(self, mapping=None, **exprs):
        """Discrete update x⁺ = g(x, u, p) of states by name, applied at the start of every step.

        For logic states of a hybrid loop (e.g. the active waypoint index, switched inside the
        circle of acceptance before the guidance runs; Fossen 2021, §12.4.1). Their continuous
        dynamics should be zero.
        """
        exprs = {**(mapping or {}), **exprs}
        for k, e in exprs.items():
            if k not in self.state_names:
                raise ModelError(f"model '{self.name}': '{k}' is not a state (states: "
                                 f"{', '.join(self.state_names)}){_suggest(k, self.state_names)}")
            self.updates[k] = self._check_expr(e, f"the update of '{k}'")
        return self

    def output(self, name, expr, unit=""):
        """Declare an output y_name = h(x, u, p)."""
        if not (isinstance(name, str) and name.isidentifier()):
            raise ModelError(f"model '{self.name}': output name {name!r} must be an identifier")
        if name in self.outputs:
            raise ModelError(f"model '{self.name}': output '{name}' defined twice")
        clash = next((k for k, vs in (("state", self.states), ("input", self.inputs),
                                      ("parameter", self.params))
                      if any(v.name == name for v in vs)), None)
        if clash:
            raise ModelError(f"model '{self.name}': output '{name}' has the name of "
                             f"{'an' if clash == 'input' else 'a'} {clash}; "
                             f"give it its own name (e.g. '{name}_m')")
        self.outputs[name] = self._check_expr(expr, f"output '{name}'")
        if unit:
            self.output_units[name] = unit
        return self

    # ------------------------------------------------------------------ fields
    @property
    def x(self):
        """State vector (SX column)."""
        return ca.vertcat(*[v.sym for v in self.states]) if self.states else ca.SX(0, 1)

    @property
    def u(self):
        """Input vector (SX column)."""
        return ca.vertcat(*[v.sym for v in self.inputs]) if self.inputs else ca.SX(0, 1)

    @property
    def p(self):
        """Parameter vector (SX column)."""
        return ca.vertcat(*[v.sym for v in self.params]) if self.params else ca.SX(0, 1)

    def resolve(self, expr, keep=()):
        """``expr`` with every internal signal replaced by its definition (in x, u, p only).

        Signals named in ``keep`` stay symbols (e.g. the held control of a sampled loop).
        """
        sig = {k: v for k, v in self.signals.items() if k not in keep}
        if not sig:
            return expr
        syms = ca.vertcat(*[s for s, _e in sig.values()])
        defs = ca.vertcat(*[e for _s, e in sig.values()])
        for _ in range(len(sig)):
            if not ca.depends_on(expr, syms):
                break
            expr = ca.substitute(expr, syms, defs)
        return expr

    @property
    def f_expl_expr(self):
        """ẋ = f(x, u, p) as one SX column, in state order (internal signals substituted)."""
        missing = [n for n in self.state_names if n not in self._f]
        if missing:
            raise ModelError(f"model '{self.name}': no dynamics for states {missing}; "
                             "give them with m.set_dynamics(name=expr)")
        return self.resolve(ca.vertcat(*[self._f[n] for n in self.state_names]))

    @property
    def y(self):
        """Outputs as one SX column (empty when none are declared)."""
        return self.resolve(ca.vertcat(*self.outputs.values())) if self.outputs else ca.SX(0, 1)

    state_names = property(lambda self: [v.name for v in self.states])
    input_names = property(lambda self: [v.name for v in self.inputs])
    param_names = property(lambda self: [v.name for v in self.params])
    output_names = property(lambda self: list(self.outputs))

    def sym(self, name):
        """The SX symbol of a state, input, parameter or internal signal by name."""
        for v in self.states + self.inputs + self.params:
            if v.name == name:
                return v.sym
        if name in self.signals:
            return self.signals[name][0]
        raise ModelError(f"model '{self.name}' has no variable '{name}'"
                         f"{_suggest(name, self.state_names + self.input_names + self.param_names)}")

    def var(self, name):
        """The :class:`Var` of a state, input or parameter by name."""
        for v in self.states + self.inputs + self.params:
            if v.name == name:
                return v
        raise ModelError(f"model '{self.name}' has no variable '{name}'"
                         f"{_suggest(name, self.state_names + self.input_names + self.param_names)}")

    def dot(self, name):
        """ẋ_name as an SX expression (internal signals substituted)."""
        if name not in self.state_names:
            raise ModelError(f"model '{self.name}': '{name}' is not a state"
                             f"{_suggest(name, self.state_names)}")
        return self.resolve(self._f[name])

    def signal(self, name):
        """An output, internal signal, state or input by name, as an SX expression in x, u, p."""
        if name in self.outputs:
            return self.resolve(self.outputs[name])
        if name in self.signals:
            return self.resolve(self.signals[name][1])
        return self.sym(name)

    # ------------------------------------------------------------------ functions
    @property
    def f(self):
        """ẋ = f(x, u, p) as a CasADi Function with inputs ``x, u, p`` and output ``xdot``."""
        return ca.Function(self.name, [self.x, self.u, self.p], [self.f_expl_expr],
                           ["x", "u", "p"], ["xdot"])

    @property
    def h(self):
        """y = h(x, u, p) as a CasADi Function with output ``y``."""
        return ca.Function(self.name + "_h", [self.x, self.u, self.p], [self.y],
                           ["x", "u", "p"], ["y"])

    def state_vector(self, values, missing="error", fill=None):
        """States by name (dict) or full-length sequence -> vector in state order (numpy);
        a state left out of a dict is refused by name unless ``fill`` gives its value."""
        return named_vector(self.states, values, "state", self.name, missing=missing, fill=fill)

    def input_vector(self, values, missing="error", fill=None):
        """Inputs by name (dict) or full-length sequence -> vector in input order (numpy);
        an input left out of a dict is refused by name unless ``fill`` gives its value."""
        return named_vector(self.inputs, values, "input", self.name, missing=missing, fill=fill)

    def param_values(self, overrides=None, strict=True):
        """Numeric parameter vector: defaults with ``overrides`` (dict name -> value) applied.

        ``overrides`` may also be a full-length sequence in declared order. Unknown names raise
        :class:`ParameterError` when ``strict`` (ignored otherwise); each value is checked
        against its parameter's domain.
        """
        if overrides is not None and not isinstance(overrides, dict):
            return named_vector(self.params, overrides, "parameter", self.name,
                                check=lambda v, a: v.check(a))
        overrides = dict(overrides or {})
        for k in list(overrides):
            if k not in self.param_names:
                if strict:
                    raise ParameterError(k, f"unknown parameter of model '{self.name}' "
                                            f"(known: {', '.join(self.param_names)})"
                                            f"{_suggest(k, self.param_names)}")
                overrides.pop(k)
        vals = []
        for v in self.params:
            val = overrides.get(v.name, v.default)
            if val is None:
                raise ParameterError(v.name, "has no default; give a value")
            vals.append(v.check(val))
        return np.array(vals, dtype=float)

    def defaults(self):
        """Parameter defaults as a dict name -> value (``None`` where there is none)."""
        return {v.name: v.default for v in self.params}

    def param_dict(self, overrides=None, strict=True):
        """The parameters by name: :meth:`param_values` as a dict name -> float, in the order of
        ``p`` (``param_dict(o) == dict(zip(param_names, param_values(o)))``): the defaults of
        :meth:`defaults` with ``overrides`` applied, every value checked."""
        return dict(zip(self.param_names, self.param_values(overrides, strict).tolist()))

    def _params(self, params, p):
        if p is not None:
            if params is not None:
                raise ModelError(f"model '{self.name}': give params=, not both params= and p=")
            params = p
        return self.param_values(params)

    def xdot(self, x, u=None, params=None, p=None):
        """Evaluate ẋ = f(x, u, p) numerically.

        ``x`` and ``u`` by name (dict) or as full-length sequences; ``params`` a dict of
        overrides of the defaults or a full vector (``p=`` is the old spelling).
        """
        xv = self.state_vector(x)
        uv = self.input_vector(u, missing="zero" if u is None else "error")
        return np.array(self.f(xv, uv, self._params(params, p))).ravel()

    def substitute(self, values=None, **kw):
        """A new model with the given parameters replaced by numbers (removed from ``p``).

        ``values`` may name any subset of the parameters; the rest stay symbolic.
        """
        values = {**(values or {}), **kw}
        for k in values:
            if k not in self.param_names:
                raise ParameterError(k, f"unknown parameter of model '{self.name}'"
                                        f"{_suggest(k, self.param_names)}")
        keep = [v for v in self.params if v.name not in values]
        old = ca.vertcat(*[self.sym(k) for k in values]) if values else ca.SX(0, 1)
        new = ca.DM([self.var(k).check(val) for k, val in values.items()]) if values else ca.DM(0, 1)
        m = Model(self.name, list(self.states), list(self.inputs), keep, description=self.description)
        sub = (lambda e: ca.substitute(e, old, new))
        m._f = {k: sub(e) for k, e in self._f.items()}
        m.outputs = {k: sub(e) for k, e in self.outputs.items()}
        m.signals = {k: (s, sub(e)) for k, (s, e) in self.signals.items()}
        m.updates = {k: sub(e) for k, e in self.updates.items()}
        m.output_units = dict(self.output_units)
        return m

    # ------------------------------------------------------------------ derived forms
    def jacobians(self):
        """Symbolic Jacobians (A, B, C, D) = (∂f/∂x, ∂f/∂u, ∂h/∂x, ∂h/∂u) as SX, exact (AD)."""
        f, y = self.f_expl_expr, self.y
        return (ca.jacobian(f, self.x), ca.jacobian(f, self.u),
                ca.jacobian(y, self.x), ca.jacobian(y, self.u))

    def linearise(self, x0=None, u0=None, params=None, p=None, fill=None, record=None):
        """Linearise about (x0, u0): exact Jacobians A = ∂f/∂x, B = ∂f/∂u, C = ∂h/∂x, D = ∂h/∂u.

        ``x0``, ``u0`` by name (dict) or as full-length sequences (never broadcast); omitted
        (``None``), the point is the origin x = 0, u = 0. The rule for missing values is that of
        :func:`gnc_sym.simulate.simulate`: a dict that leaves a name out is refused by name,
        unless ``fill`` gives the value of those left out explicitly (``fill=0``). ``params``
        overrides the defaults by name (``p=`` is the old spelling). With no outputs declared,
        C = I and D = 0 (the full state is the output). Returns a
        :class:`gnc_sym.linear.StateSpace` (numpy arrays) with state, input and output names.
        With ``record`` (a :class:`gnc_sym.derivation.Derivation`), every Jacobian entry that is
        not zero is written to it, symbolic and at the operating point
        (:func:`gnc_sym.derivation.record_linearisation`).
        """
        from .linear import StateSpace

        nx, nu = len(self.states), len(self.inputs)
        x0 = self.state_vector({} if x0 is None else x0, fill=0.0 if x0 is None else fill)
        u0 = self.input_vector({} if u0 is None else u0, fill=0.0 if u0 is None else fill)
        pv = self._params(params, p)
        J = A, B, C, D = self.jacobians()
        jac = ca.Function("linearisation", [self.x, self.u, self.p], [A, B, C, D])
        A, B, C, D = (np.array(M, dtype=float).reshape(M.shape) for M in
                      (ca.DM(v) for v in jac(x0, u0, pv)))
        if record is not None:
            from .derivation import record_linearisation

            keys = "ABCD" if self.outputs else "AB"
            record_linearisation(record, self, dict(zip(keys, J)), x0, u0, pv,
                                 dict(zip("ABCD", (A, B, C, D))), self.output_names)
        A, B = A.reshape(nx, nx), B.reshape(nx, nu)
        if self.outputs:
            ny = self.y.shape[0]
            C, D, ynames = C.reshape(ny, nx), D.reshape(ny, nu), self.output_names
        else:
            C, D, ynames = np.eye(nx), np.zeros((nx, nu)), self.state_names
        units = {v.name: v.unit for v in self.states + self.inputs if v.unit}
        units.update({k: u for k, u in self.output_units.items() if u and k in ynames})
        return StateSpace(A, B, C, D, state_names=self.state_names, input_names=self.input_names,
                          output_names=ynames, units=units)

    def to_sympy(self, symbols=None):
        """SymPy view derived from the CasADi expressions: dict state name -> ẋ expression.

        Outputs are included under their names. Nothing is typed twice: the translation walks
        the CasADi graph (:func:`gnc_sym.symbolic.to_sympy`).
        """
        from .symbolic import to_sympy

        out = {}
        for k, e in list(self._f.items()) + list(self.outputs.items()):
            out[k] = to_sympy(self.resolve(e), symbols=symbols)
        return out

    def steady_state(self, u0, params=None, x_guess=None, free=None, p=None):
        """Solve f(x, u0, p) = 0 for x with a Newton root finder (CasADi ``rootfinder``).

        ``u0`` and ``x_guess`` by name or full length; ``free`` lists the state names to solve
        for (default: all); the others are held at ``x_guess``. Raises :class:`ModelError`
        when the root finder does not converge.
        """
        nx = len(self.states)
        uv = self.input_vector(u0)
        xg = self.state_vector(x_guess, missing="zero")
        free = list(free or self.state_names)
        for n in free:
            if n not in self.state_names:
                raise ModelError(f"model '{self.name}': free state '{n}' is not a state"
                                 f"{_suggest(n, self.state_names)}")
        idx = [self.state_names.index(n) for n in free]
        z = ca.SX.sym("z", len(idx))
        xs = ca.vertcat(*[z[idx.index(i)] if i in idx else xg[i] for i in range(nx)])
        pv = self._params(params, p)
        res = ca.substitute(self.f_expl_expr, self.x, xs)
        res = ca.substitute(res, ca.vertcat(self.u, self.p), ca.vertcat(ca.DM(uv), ca.DM(pv)))
        res = res[idx] if len(idx) < nx else res
        g = ca.Function("g", [z], [res])
        rf = ca.rootfinder("rf", "newton", g, {"error_on_fail": True})
        try:
            sol = np.array(rf(xg[idx])).ravel()
        except RuntimeError:
            sol = None
        # CasADi's Newton reports success with NaN where the Jacobian is singular on the way
        # (f = x^2 + 1 has no root): a solution that is not finite is no steady state
        if sol is None or not np.all(np.isfinite(sol)):
            raise ModelError(f"model '{self.name}': no steady state found for {free} at these "
                             "inputs and parameters (Newton did not converge)")
        out = xg.copy()
        out[idx] = sol
        return out

    # ------------------------------------------------------------------ discrete time
    def step(self, h, hold=(), name=None):
        """The model as a named discrete-time RK4 step (see :func:`gnc_sym.simulate.model_step`)."""
        from .simulate import model_step

        return model_step(self, h, hold=hold, name=name)

    def __repr__(self):
        return (f"Model({self.name!r}, x={self.state_names}, u={self.input_names}, "
                f"p={self.param_names})")


def _topo_order(deps, owner):
    """Order signal names so each comes after those it depends on; refuse an algebraic loop."""
    order, state = [], {}

    def visit(n, path):
        if state.get(n) == 2:
            return
        if state.get(n) == 1:
            cyc = path[path.index(n):] + [n]
            raise ModelError(f"interconnect '{owner}': algebraic loop through the signals "
                             f"{' -> '.join(cyc)}; break it with a state (e.g. a filter or a "
                             "sampled value) in one of the parts")
        state[n] = 1
        for d in deps.get(n, ()):
            visit(d, path + [n])
        state[n] = 2
        order.append(n)

    for n in deps:
        visit(n, [])
    return order


def _ident(text):
    return "".join(c if c.isalnum() else "_" for c in str(text)).strip("_") or "u"


def interconnect(parts, name="loop", inputs=None, outputs=None, description="", external=None):
    """Compose models by signal name into one :class:`Model` (python-control ``interconnect``).

    Every input of a part named ``s`` is fed by the signal ``s``: an output ``s`` of another part
    or, when no part has an output of that name, a state ``s`` of another part (full-state
    measurement). Inputs fed by nothing stay inputs of the loop (one input for one name).
    Parameters merge by name (the same name is one parameter; their units and defaults must
    agree). States and outputs keep their names and must be unique across the parts. Discrete
    updates (:meth:`Model.set_update`) are kept.

    Each connection compares the units of its two ends (:func:`gnc_sym.units.compatible`): an
    empty unit is unspecified and accepted; declared units must mean the same number (``rad/s``
    and ``1/s`` do, ``deg`` and ``rad`` do not), else the connection is refused naming the
    signal and both units; convert explicitly with :func:`gnc_sym.units.converter`. The inputs
    left unconnected are the loop's ``input_names``; one whose name is near that of an output
    that feeds nothing (``delta_s`` and ``delta``) is refused as a likely typo unless declared
    with ``external=`` (or listed in ``inputs=``).

    The connected inputs become internal signals of the result (``Model.signals``): every derived
    form has them substituted (so the loop linearises, prints in SymPy and compiles like any
    model), and :meth:`Model.step` can hold chosen ones over a step (a sampled controller).

    Parameters
    ----------
    parts : sequence of Model
        Plant, sensors, guidance, controllers (a controller may have states of its own).
    name : str
        Name of the loop.
    inputs : sequence of str, optional
        External inputs to keep, in this order (default: every unconnected input). Naming a
        connected signal here is refused.
    outputs : sequence of str, optional
        Outputs of the loop (default: every output of every part), each a part's output, state or
        signal name.
    external : sequence of str, optional
        Unconnected inputs that are meant to be external (e.g. a setpoint ``psi_d`` beside an
        unused output ``psi_m``): exempt from the near-name check.

    Returns
    -------
    Model

    Raises
    ------
    ModelError
        Duplicate state or output names, parameters that disagree, an algebraic loop, an unknown
        name in ``inputs``/``outputs``/``external``, incompatible units at a connection, an
        unconnected input near the name of an unused output.
    """
    parts = list(parts)
    if not parts or not all(isinstance(m, Model) for m in parts):
        raise ModelError(f"interconnect '{name}': parts must be a non-empty list of Model")
    loop = Model(name, description=description)
    old, new = [], []          # symbol substitution (part symbol -> loop symbol)

    def rename(sym, target):
        old.append(sym)
        new.append(target)

    # states
    for m in parts:
        for v in m.states:
            if v.name in loop.state_names:
                raise ModelError(f"interconnect '{name}': state '{v.name}' is in two parts; "
                                 "rename one of them")
            loop.states.append(v)
    # parameters by name
    seen = {}
    for m in parts:
        for v in m.params:
            if v.name in seen:
                w = seen[v.name]
                if (w.unit, w.default) != (v.unit, v.default):
                    raise ModelError(
                        f"interconnect '{name}': parameter '{v.name}' is {w.default} {w.unit} in "
                        f"one part and {v.default} {v.unit} in '{m.name}'; one name is one "
                        "parameter, so give both the same unit and default")
                rename(v.sym, w.sym)
            else:
                seen[v.name] = v
                loop.params.append(v)
    # signals available: outputs, then states (with their units)
    producers, units = {}, {}
    for m in parts:
        for k, e in m.outputs.items():
            if k in producers:
                raise ModelError(f"interconnect '{name}': output '{k}' is produced by two parts "
                                 f"('{producers[k][0].name}' and '{m.name}')")
            producers[k] = (m, e)
            units[k] = (m.output_units.get(k, ""), f"output of '{m.name}'")
    for m in parts:
        for v in m.states:
            if v.name not in producers:
                producers[v.name] = (m, v.sym)
                units[v.name] = (v.unit, f"state of '{m.name}'")
    # inputs: connected (signals) or external; the units of the two ends must agree
    from .units import compatible

    def check_units(sig, v, m, src_unit, src_what):
        if not compatible(src_unit, v.unit):
            raise ModelError(f"interconnect '{name}': signal '{sig}' is in '{src_unit}' as the "
                             f"{src_what} and in '{v.unit}' as the input of '{m.name}'; convert "
                             f"it explicitly (gnc_sym.units.converter('{sig}_{_ident(src_unit)}"
                             f"', '{src_unit}', '{sig}', '{v.unit}'))")

    ext, ext_owner, used = {}, {}, set()
    for m in parts:
        for v in m.inputs:
            src = producers.get(v.name)
            if src is not None and src[0] is not m:
                check_units(v.name, v, m, *units[v.name])
                used.add(v.name)
                if v.name in loop.signals:
                    rename(v.sym, loop.signals[v.name][0])
                else:
                    loop.signals[v.name] = (v.sym, src[1])
            elif src is not None and src[0] is m:
                raise ModelError(f"interconnect '{name}': part '{m.name}' feeds its own input "
                                 f"'{v.name}'; close such a loop inside the part")
            elif v.name in ext:
                check_units(v.name, v, m, ext[v.name].unit, f"input of '{ext_owner[v.name]}'")
                rename(v.sym, ext[v.name].sym)
            else:
                ext[v.name] = v
                ext_owner[v.name] = m.name
    # an input fed by nothing whose name is near that of an output fed to nothing (delta_s and
    # delta) is a typo until it is declared external
    declared = set(external or ()) | set(inputs or ())
    for k in external or ():
        if k not in ext:
            raise ModelError(f"interconnect '{name}': external= '{k}' is not an unconnected "
                             f"input of any part (unconnected: {', '.join(ext) or 'none'})"
                             f"{_suggest(k, list(ext))}")
    spare = [k for m in parts for k in m.outputs if k not in used]
    for k in ext:
        if k in declared:
            continue
        near = difflib.get_close_matches(k, spare, n=1, cutoff=0.6)
        if near:
            raise ModelError(f"interconnect '{name}': input '{k}' of '{ext_owner[k]}' is fed by "
                             f"nothing, and output '{near[0]}' feeds nothing; did you mean "
                             f"'{near[0]}'? Rename one, or declare '{k}' external with "
                             f"external=['{k}'] (inputs left unconnected: {', '.join(ext)})")
    if inputs is not None:
        for k in inputs:
            if k in loop.signals:
                raise ModelError(f"interconnect '{name}': '{k}' is connected inside the loop and "
                                 "cannot also be an external input")
            if k not in ext:
                raise ModelError(f"interconnect '{name}': '{k}' is not an input of any part"
                                 f"{_suggest(k, list(ext))}")
        loop.inputs = [ext[k] for k in inputs]
        for k, v in ext.items():
            if k not in inputs:
                raise ModelError(f"interconnect '{name}': input '{k}' of a part is fed by nothing "
                                 "and not listed in inputs=")
    else:
        loop.inputs = list(ext.values())

    O = ca.vertcat(*old) if old else ca.SX(0, 1)
    Nw = ca.vertcat(*new) if new else ca.SX(0, 1)

    def sub(e):
        return ca.substitute(e, O, Nw) if old else e

    loop.signals = {k: (s, sub(e)) for k, (s, e) in loop.signals.items()}
    for m in parts:
        for k, e in m._f.items():
            loop._f[k] = sub(e)
        for k, e in m.updates.items():
            loop.updates[k] = sub(e)
        for k, (s, e) in m.signals.items():
            loop.signals[k] = (s, sub(e))
    # algebraic loops among the signals
    syms = {k: s for k, (s, _e) in loop.signals.items()}
    deps = {k: [j for j, sj in syms.items() if ca.depends_on(e, sj)]
            for k, (_s, e) in loop.signals.items()}
    order = _topo_order(deps, name)
    loop.signals = {k: loop.signals[k] for k in order}
    # outputs
    all_out = {}
    for m in parts:
        for k, e in m.outputs.items():
            all_out[k] = sub(e)
            if k in m.output_units:
                loop.output_units[k] = m.output_units[k]
    if outputs is None:
        loop.outputs = all_out
    else:
        loop.outputs = {}
        for k in outputs:
            if k in all_out:
                loop.outputs[k] = all_out[k]
            elif k in loop.signals:
                loop.outputs[k] = loop.signals[k][0]
            elif k in loop.state_names:
                loop.outputs[k] = loop.sym(k)
            else:
                raise ModelError(f"interconnect '{name}': no output, signal or state named '{k}'"
                                 f"{_suggest(k, list(all_out) + list(loop.signals))}")
    return loop
