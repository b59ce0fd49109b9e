"""Models written once as CasADi expressions.

A :class:`Model` holds states ``x``, inputs ``u`` and parameters ``p`` as CasADi SX symbols, the
explicit dynamics ``f_expl_expr`` (ẋ = f(x, u, p)) and optional outputs ``y = h(x, u, p)``; the field
names follow acados (``name, x, u, p, f_expl_expr``). Everything else (Jacobians, Lie derivatives,
SymPy views, generated C, simulations) is derived from those expressions.

Example
-------
>>> m = Model("nomoto")
>>> r = m.state("r", unit="rad/s")
>>> delta = m.input("delta", unit="rad")
>>> T = m.param("T", 22.0, unit="s", domain="positive")
>>> K = m.param("K", 0.1, unit="1/s", domain="nonzero")
>>> m.set_dynamics(r=(K * delta - r) / T)
Model('nomoto', x=['r'], u=['delta'], p=['T', 'K'])
>>> float(m.xdot([0.0], [0.1])[0])  # (K δ - r)/T = 0.01/22
0.00045454545454545455
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .errors import ParameterError

_DOMAINS = {
    "real": ("must be a real number", lambda v: True),
    "positive": ("must be > 0", lambda v: v > 0),
    "nonnegative": ("must be >= 0", lambda v: v >= 0),
    "nonzero": ("must be != 0", lambda v: v != 0),
}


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
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, "must be a number", value) from None
    if not math.isfinite(v):
        raise ParameterError(name, "must be a finite number", value)
    rule, ok = _DOMAINS[domain]
    if not ok(v):
        raise ParameterError(name, rule, value)
    return v


@dataclass
class Model:
    """A continuous-time model ẋ = f(x, u, p), y = h(x, u, p) as CasADi SX expressions.

    Build it with :meth:`state`, :meth:`input`, :meth:`param`, :meth:`set_dynamics` and
    :meth:`output`. Parameters stay symbolic until :meth:`substitute` or a numeric call fills them
    with values (defaults unless overridden), so one model serves closed forms and numbers.
    """

    name: str
    states: list = field(default_factory=list)
    inputs: list = field(default_factory=list)
    params: list = field(default_factory=list)
    _f: dict = field(default_factory=dict)
    outputs: dict = field(default_factory=dict)
    description: str = ""

    # ------------------------------------------------------------------ building
    def _new(self, kind, name, default, unit, domain, doc):
        if any(v.name == name for v in self.states + self.inputs + self.params):
            raise ValueError(f"model '{self.name}': variable '{name}' defined twice")
        if domain not in _DOMAINS:
            raise ValueError(f"domain must be one of {sorted(_DOMAINS)}")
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
        if default is not None:
            check_value(name, default, domain)
        return self._new(self.params, name, default, unit, domain, doc)

    def set_dynamics(self, mapping=None, **exprs):
        """Set ẋ for states by name: ``set_dynamics(r=(K*delta - r)/T)``."""
        exprs = {**(mapping or {}), **exprs}
        names = self.state_names
        for k, e in exprs.items():
            if k not in names:
                raise ValueError(f"model '{self.name}': '{k}' is not a state")
            self._f[k] = ca.SX(e)
        return self

    def output(self, name, expr, unit=""):
        """Declare an output y_name = h(x, u, p)."""
        self.outputs[name] = ca.SX(expr)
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

    @property
    def f_expl_expr(self):
        """ẋ = f(x, u, p) as one SX column, in state order."""
        missing = [n for n in self.state_names if n not in self._f]
        if missing:
            raise ValueError(f"model '{self.name}': no dynamics for states {missing}")
        return ca.vertcat(*[self._f[n] for n in self.state_names])

    @property
    def y(self):
        """Outputs as one SX column (empty when none are declared)."""
        return ca.vertcat(*self.outputs.values()) if self.outputs else ca.SX(0, 1)

    state_names = property(lambda self: [v.name for v in self.states])
    input_names = property(lambda self: [v.name for v in self.inputs])
    param_names = property(lambda self: [v.name for v in self.params])
    output_names = property(lambda self: list(self.outputs))

    def sym(self, name):
        """The SX symbol of a state, input or parameter by name."""
        for v in self.states + self.inputs + self.params:
            if v.name == name:
                return v.sym
        raise KeyError(f"model '{self.name}' has no variable '{name}'")

    def var(self, name):
        """The :class:`Var` of a state, input or parameter by name."""
        for v in self.states + self.inputs + self.params:
            if v.name == name:
                return v
        raise KeyError(f"model '{self.name}' has no variable '{name}'")

    def dot(self, name):
        """ẋ_name as an SX expression."""
        return self._f[name]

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

    def param_values(self, overrides=None, strict=True):
        """Numeric parameter vector: defaults with ``overrides`` (dict name -> value) applied.

        Unknown names raise :class:`ParameterError` when ``strict``; each value is checked against
        its parameter's domain.
        """
        overrides = dict(overrides or {})
        if strict:
            for k in overrides:
                if k not in self.param_names:
                    raise ParameterError(k, f"unknown parameter of model '{self.name}' "
                                            f"(known: {', '.join(self.param_names)})")
        vals = []
        for v in self.params:
            val = overrides.get(v.name, v.default)
            if val is None:
                raise ParameterError(v.name, "has no default; give a value")
            vals.append(v.check(val))
        return np.array(vals, dtype=float)

    def defaults(self):
        """Parameter defaults as a dict name -> value."""
        return {v.name: v.default for v in self.params}

    def xdot(self, x, u=(), p=None):
        """Evaluate ẋ = f(x, u, p) numerically; ``p`` a dict of overrides or a full vector."""
        pv = self.param_values(p) if (p is None or isinstance(p, dict)) else np.asarray(p, float)
        return np.array(self.f(x, u, pv)).ravel()

    def substitute(self, values=None, **kw):
        """A new model with the given parameters replaced by numbers (removed from ``p``).

        ``values`` may name any subset of the parameters; the rest stay symbolic.
        """
        values = {**(values or {}), **kw}
        for k in values:
            if k not in self.param_names:
                raise ParameterError(k, f"unknown parameter of model '{self.name}'")
        keep = [v for v in self.params if v.name not in values]
        old = ca.vertcat(*[self.sym(k) for k in values]) if values else ca.SX(0, 1)
        new = ca.DM([self.var(k).check(val) for k, val in values.items()]) if values else ca.DM(0, 1)
        m = Model(self.name, list(self.states), list(self.inputs), keep, description=self.description)
        m._f = {k: ca.substitute(e, old, new) for k, e in self._f.items()}
        m.outputs = {k: ca.substitute(e, old, new) for k, e in self.outputs.items()}
        return m

    # ------------------------------------------------------------------ derived forms
    def jacobians(self):
        """Symbolic Jacobians (A, B, C, D) = (∂f/∂x, ∂f/∂u, ∂h/∂x, ∂h/∂u) as SX, exact (AD)."""
        f, y = self.f_expl_expr, self.y
        return (ca.jacobian(f, self.x), ca.jacobian(f, self.u),
                ca.jacobian(y, self.x), ca.jacobian(y, self.u))

    def linearise(self, x0=None, u0=None, p=None):
        """Linearise about (x0, u0): exact Jacobians A = ∂f/∂x, B = ∂f/∂u, C = ∂h/∂x, D = ∂h/∂u.

        With no outputs declared, C = I and D = 0 (the full state is the output). Returns a
        :class:`gnc_sym.linear.StateSpace` with state, input and output names.
        """
        from .linear import StateSpace

        nx, nu = len(self.states), len(self.inputs)
        x0 = np.zeros(nx) if x0 is None else np.asarray(x0, float).ravel()
        u0 = np.zeros(nu) if u0 is None else np.asarray(u0, float).ravel()
        pv = self.param_values(p) if (p is None or isinstance(p, dict)) else np.asarray(p, float)
        A, B, C, D = self.jacobians()
        jac = ca.Function("linearisation", [self.x, self.u, self.p], [A, B, C, D])
        A, B, C, D = (np.array(M, dtype=float).reshape(M.shape) for M in
                      (ca.DM(v) for v in jac(x0, u0, pv)))
        A, B = A.reshape(nx, nx), B.reshape(nx, nu)
        if self.outputs:
            ny = self.y.shape[0]
            C, D, ynames = C.reshape(ny, nx), D.reshape(ny, nu), self.output_names
        else:
            C, D, ynames = np.eye(nx), np.zeros((nx, nu)), self.state_names
        return StateSpace(A, B, C, D, state_names=self.state_names, input_names=self.input_names,
                          output_names=ynames)

    def to_sympy(self, symbols=None):
        """SymPy view derived from the CasADi expressions: dict state name -> ẋ expression.

        Outputs are included under their names. Nothing is typed twice: the translation walks
        the CasADi graph (:func:`gnc_sym.symbolic.to_sympy`).
        """
        from .symbolic import to_sympy

        out = {}
        for k, e in list(self._f.items()) + list(self.outputs.items()):
            out[k] = to_sympy(e, symbols=symbols)
        return out

    def steady_state(self, u0, p=None, x_guess=None, free=None):
        """Solve f(x, u0, p) = 0 for x with a Newton root finder (CasADi ``rootfinder``).

        ``free`` lists the state names to solve for (default: all); the others are held at
        ``x_guess``. Raises :class:`ValueError` when the root finder does not converge.
        """
        nx = len(self.states)
        xg = np.zeros(nx) if x_guess is None else np.asarray(x_guess, float)
        idx = [self.state_names.index(n) for n in (free or self.state_names)]
        z = ca.SX.sym("z", len(idx))
        xs = ca.vertcat(*[z[idx.index(i)] if i in idx else xg[i] for i in range(nx)])
        pv = self.param_values(p) if (p is None or isinstance(p, dict)) else np.asarray(p, float)
        res = ca.substitute(self.f_expl_expr, self.x, xs)
        res = ca.substitute(res, ca.vertcat(self.u, self.p), ca.vertcat(ca.DM(u0), ca.DM(pv)))
        res = res[idx] if len(idx) < nx else res
        g = ca.Function("g", [z], [res])
        rf = ca.rootfinder("rf", "newton", g, {"error_on_fail": True})
        sol = np.array(rf(xg[idx])).ravel()
        out = xg.copy()
        out[idx] = sol
        return out

    def __repr__(self):
        return (f"Model({self.name!r}, x={self.state_names}, u={self.input_names}, "
                f"p={self.param_names})")
