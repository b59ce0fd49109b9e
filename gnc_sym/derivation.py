"""A derivation record: the steps from a model to an answer, each checked against the one before.

A :class:`Derivation` is an ordered list of :class:`Step` s. Each step has a short statement in
words, the equation as a SymPy object (taken from the SymPy view of the CasADi model, never typed
again), the justification (the rule used, the assumption made, the reference) and its value at the
given parameters. The engine's operations write their own steps when they are passed a record
(the keyword ``record=``): :meth:`gnc_sym.model.Model.linearise`,
:func:`gnc_sym.symbolic.small_angle`, :func:`gnc_sym.design.match_coefficients`,
:func:`gnc_sym.design.lqr`, :func:`gnc_sym.backstepping.integrator_backstepping_step`,
:func:`gnc_sym.backstepping.time_derivative`, :func:`gnc_sym.linear.c2d`,
:func:`gnc_sym.estimation.error_dynamics`, :func:`gnc_sym.lyapunov.lyapunov_certificate`.

A step may say how it follows from the step before (``follows``), or from an earlier step given
as ``ref``:

- ``"simplify"``: its right-hand side equals the previous right-hand side (SymPy simplification
  of the difference, then random points where SymPy cannot decide; for expressions of
  MatrixSymbols, the expanded difference, then random matrices of their shapes);
- ``"substitution"``: the same after applying ``subs`` (a dict) to the previous right-hand side;
- ``"points"``: like ``"substitution"``, checked at random points only (for expressions where
  simplification is slow);
- ``"solve"``: the step's equations (``symbol = value``) solve the previous step's equations;
- ``"numeric"``: its right-hand side is the previous one evaluated at the parameters (and
  ``subs``), to a relative tolerance;
- ``"identity"``: the step's own equation holds identically (left ≡ right);
- ``"series"``: its right-hand side is the previous one to ``order`` in the ``small`` variables
  a (scaled a -> εa, the difference and its first ``order`` derivatives in ε vanish at ε = 0:
  a truncated Taylor expansion, e.g. sin φ ≈ φ);
- ``"derivative"``: its right-hand side is the time derivative of the previous one along
  ẋ = f, with ``subs`` = {x_i: f_i}: Σ_i ∂(previous)/∂x_i · f_i (SymPy differentiation; checks a
  CasADi ``jtimes`` result independently);
- ``"model"``: its right-hand side is the SymPy view of the CasADi expression given as
  ``model=`` (an SX scalar or vector): both are evaluated at random points of the expression's
  symbols (CasADi numerically, SymPy by ``lambdify``), so an equation read off a model is checked
  against the model itself;
- ``"free_symbols"``: its right-hand side is a set (``sympy.FiniteSet``) of symbols equal to
  the free symbols of the previous right-hand side that are among ``among=`` (names or
  symbols), e.g. the signals a control law reads;
- ``"coefficients"``: its equations ``c_j = d_j`` (j = 0 … n−1) are the coefficients of
  s^(n−1−j) of two monic polynomials in the variable ``among=(s,)``: the right-hand side of
  ``ref`` (c) and of the step just before (d), i.e. c(s) − d(s) ≡ Σ_j (c_j − d_j) s^(n−1−j)
  (coefficient matching);
- ``None``: a definition (nothing to check against the step before; a numeric value given beside
  a symbolic right-hand side is still checked).

A step written with ``prose=True`` is a statement in words only (a sensor list, a comparison), with
nothing to check; :meth:`Derivation.unchecked` lists the steps that are neither checked by
``verify`` nor marked prose, and :meth:`Derivation.prose` those marked prose.

:meth:`Derivation.verify` checks every step and raises :class:`DerivationError` naming the first
one that does not follow.

The record renders as LaTeX (:meth:`Derivation.to_latex`, and ``_repr_latex_`` in a notebook),
Markdown with ``$…$`` math (:meth:`Derivation.to_markdown`, ``_repr_markdown_``) and JSON
(:meth:`Derivation.to_json`: ``{"question", "title", "params", "steps": [{"statement", "latex",
"justification", "value"}], "answer"}``).
"""
from __future__ import annotations

import math

import numpy as np
import sympy as sp

from .errors import GncError, ParameterError

__all__ = ["Step", "Derivation", "DerivationError", "FOLLOWS", "rhs", "lhs", "eq", "matrix_eq",
           "same_as_casadi", "agrees_to_first_order",
           "record_step", "record_model", "record_linearisation", "record_lqr", "record_certificate",
           "record_error_dynamics", "record_c2d", "record_kalman_error"]

#: The ways a step may follow from the one before (see the module docstring).
FOLLOWS = (None, "simplify", "substitution", "points", "solve", "numeric", "identity", "series",
           "derivative", "model", "free_symbols", "coefficients")


class DerivationError(GncError):
    """A step of a derivation does not follow from the step before (raised by ``verify``)."""


def _sympify(e):
    if isinstance(e, (list, tuple)):
        return tuple(_sympify(x) for x in e)
    if isinstance(e, np.ndarray):
        return sp.Matrix(e)
    if isinstance(e, (sp.Basic, sp.MatrixBase)):
        return e
    try:
        import casadi as ca
        if isinstance(e, (ca.SX, ca.MX, ca.DM)):
            from .symbolic import to_sympy
            return to_sympy(e)
    except ImportError:  # pragma: no cover
        pass
    return sp.sympify(e)


def rhs(e):
    """The right-hand side of an equation (``sympy.Eq``), or the expression itself."""
    if isinstance(e, sp.Equality):
        return e.rhs
    return e


def lhs(e):
    """The left-hand side of an equation, or None for a bare expression."""
    return e.lhs if isinstance(e, sp.Equality) else None


def eq(name, value):
    """``name = value`` as a ``sympy.Eq`` (``name`` a str becomes a Symbol; a Matrix value keeps
    its shape through an unevaluated equation)."""
    left = sp.Symbol(name) if isinstance(name, str) else name
    value = _sympify(value)
    return sp.Eq(left, value, evaluate=False)


def matrix_eq(name, value):
    """``name = M`` for a matrix value: the left side is a ``MatrixSymbol`` of M's shape."""
    M = sp.Matrix(_sympify(value))
    return sp.Eq(sp.MatrixSymbol(name, *M.shape), M, evaluate=False)


def _auto_names(e, given=None):
    """LaTeX names for symbols SymPy would render oddly: ``x_dot`` -> \\dot{x}, ``h_d`` stays,
    ``k1`` -> k_{1}, ``y_e_max`` -> y_{e,\\max}; ``given`` wins."""
    from sympy.printing.latex import translate

    out = {}
    items = e if isinstance(e, tuple) else (e,)
    free = set()
    for x in items:
        free |= getattr(x, "free_symbols", set())
    for s in free:
        if not isinstance(s, sp.Symbol):
            continue
        n = s.name
        if n.endswith("_dot") or n.endswith("_max"):
            base = n[:-4]
            b, _, sub = base.partition("_")
            stem = b.rstrip("0123456789")
            if stem and stem != b and not sub:
                b, sub = stem, base[len(stem):]
            head = translate(b)
            tail = f"_{{{translate(sub)}}}" if sub else ""
            out[s] = rf"\dot{{{head}}}{tail}" if n.endswith("_dot") else rf"{head}{tail}^{{\max}}"
        elif len(n) in (2, 3) and n[0].isupper() and n[1:].islower() and n[1:].isalpha() \
                and translate(n) == n:
            out[s] = f"{n[0]}_{{{n[1:]}}}"   # Kp -> K_{p}, Kd -> K_{d} (gains as Fossen writes them)
    out.update(given or {})
    return out


def _latex(e, symbol_names=None):
    symbol_names = _auto_names(e, symbol_names)
    kw = {"symbol_names": symbol_names} if symbol_names else {}
    if isinstance(e, tuple):
        return r" ,\quad ".join(_latex(x, symbol_names) for x in e)
    if isinstance(e, sp.Equality):
        return f"{_latex(e.lhs, symbol_names)} = {_latex(e.rhs, symbol_names)}"
    if isinstance(e, sp.Expr):   # ssa(a), not its floor form (gnc_sym.symbolic.fold_ssa)
        from .symbolic import fold_ssa

        e = fold_ssa(e)
    if hasattr(e, "atoms"):   # display floats with 5 significant digits (the value keeps all)
        fl = e.atoms(sp.Float)
        if fl:
            e = e.xreplace({f: sp.Float(f, 5) for f in fl})
    return sp.latex(e, **kw)


def _json_value(v):
    from .io import to_jsonable

    return to_jsonable(v)


class Step:
    """One step of a derivation.

    Parameters
    ----------
    statement : str
        What the step does, in words.
    equation : sympy.Expr, sympy.Eq, sympy.Matrix or tuple of them
        The step's equation (a tuple: a system, e.g. the coefficient equations).
    justification : str
        The rule, the assumption or the reference.
    value : JSON-able, optional
        The step's value at the record's parameters (a number, a list, a matrix).
    follows : str or None
        How it follows from the previous step (one of :data:`FOLLOWS`).
    subs : dict, optional
        The substitution applied to the previous step (``follows="substitution"``/``"points"``/
        ``"numeric"``); keys are symbols or names.
    symbol_names : dict, optional
        LaTeX names of symbols (passed to ``sympy.latex``).
    small, order
        The small variables and the order of a ``follows="series"`` step.
    ref : Step, optional
        The earlier step this one follows from (default: the step before).
    model : casadi.SX, optional
        The CasADi expression a ``follows="model"`` step's right-hand side is checked against.
    among : iterable, optional
        The candidate symbols (or names) of a ``follows="free_symbols"`` step.
    prose : bool
        A statement with nothing to check: words only (a sensor list), or a premise such as a
        design requirement (kept rare; see :meth:`Derivation.prose`).
    """

    def __init__(self, statement, equation=None, justification="", value=None, follows=None,
                 subs=None, symbol_names=None, small=(), order=1, ref=None, model=None,
                 prose=False, among=()):
        if follows not in FOLLOWS:
            raise ValueError(f"follows must be one of {FOLLOWS}, got {follows!r}")
        self.statement = str(statement)
        self.equation = None if equation is None else _sympify(equation)
        self.justification = str(justification)
        self.value = value
        self.follows = follows
        self.subs = dict(subs or {})
        self.symbol_names = symbol_names
        self.small = tuple(small or ())
        self.order = int(order)
        self.ref = ref
        if follows == "model" and model is None:
            raise ValueError("a follows='model' step needs model= (the CasADi expression)")
        self.model = model
        self.prose = bool(prose)
        self.among = tuple(among or ())
        #: checks ``verify`` made on this step (None before ``verify``)
        self.checks = None

    @property
    def latex(self):
        """The equation as LaTeX (``""`` for a step without an equation)."""
        if self.equation is None:
            return ""
        return _latex(self.equation, self.symbol_names)

    def to_json(self):
        """``{"statement", "latex", "justification", "value"}``."""
        return {"statement": self.statement, "latex": self.latex,
                "justification": self.justification, "value": _json_value(self.value)}

    def __repr__(self):
        return f"Step({self.statement!r}, {self.equation!r}, follows={self.follows!r})"


def _resolve_subs(subs, exprs):
    """``subs`` with its names resolved against the free symbols of ``exprs``: a name stands for
    every free symbol of that name (Symbols of one name with other assumptions are other
    symbols; picking one of them would depend on set order), or for a plain Symbol of that
    name if none has it."""
    free = set()
    for e in exprs:
        if e is not None:
            free |= getattr(e, "free_symbols", set())
    out = {}
    for k, v in subs.items():
        v = _sympify(v)
        if isinstance(k, str):
            for s in sorted((s for s in free if s.name == k), key=sp.default_sort_key) \
                    or [sp.Symbol(k)]:
                out[s] = v
        else:
            out[k] = v
    return out


def _sides(e):
    """Equations of a step as a list of (lhs, rhs) (a bare expression: (None, e))."""
    items = e if isinstance(e, tuple) else (e,)
    return [(lhs(x), rhs(x)) for x in items]


def _as_matrix(e):
    if isinstance(e, sp.MatrixBase):
        return sp.Matrix(e)
    return None


def _same(a, b, how, n_points=30, tol=1e-9, seed=0):
    """a ≡ b (entry by entry for matrices) by simplification, or at random points."""
    from .backstepping import _numeric_zero  # noqa: PLC0415 (engine-internal use)

    A, B = _as_matrix(a), _as_matrix(b)
    if A is not None or B is not None:
        if A is None or B is None or A.shape != B.shape:
            return False
        return all(_same(x, y, how, n_points, tol, seed) for x, y in zip(A, B))
    a, b = sp.sympify(a), sp.sympify(b)
    if (isinstance(a, sp.MatrixExpr) or isinstance(b, sp.MatrixExpr)) \
            and getattr(a, "shape", None) != getattr(b, "shape", None):
        return False   # SymPy would raise ShapeError on a - b
    d = a - b
    if d == 0:
        return True
    if isinstance(d, sp.MatrixExpr):
        return _same_matrix_expr(a, b, how, n_points, tol, seed)
    if how != "points":
        try:
            if sp.simplify(d) == 0:
                return True
        except Exception:  # noqa: BLE001 (SymPy may fail to simplify; fall back to points)
            pass
    if not d.free_symbols and not a.free_symbols:   # two numbers (else: a constant d, at points)
        try:
            return abs(complex(d.evalf())) <= tol * (1 + abs(complex(a.evalf())))
        except TypeError:
            return False
    scale = 1 + sp.Abs(a) + sp.Abs(b)
    try:
        return _numeric_zero(d / scale, n_points, tol, seed)
    except (NameError, TypeError):   # an undefined function (f(x)) has no value at any point
        return False


#: ``sympy.lambdify``'s ``modules`` for numpy: the numpy module itself. lambdify then looks names up
#: in numpy's namespace and prints the same code as for ``modules="numpy"``, but skips that
#: string's ``from numpy import *``, which with numpy 2 imports every numpy submodule
#: (numpy.testing, numpy.f2py, numpy.ma, ...: about 0.2 s of CPU in a warm ``solve``).
_NUMPY = [np]


def _lambdify(free, e):
    """``sympy.lambdify(free, e)`` (numpy) with every symbol renamed to a valid Python name first
    (names such as ``v_k+1`` or ``O^T O`` are otherwise replaced by scalar dummies, which
    MatrixSymbols cannot be)."""
    ren = {s: (sp.MatrixSymbol(f"_m{i}", *s.shape) if isinstance(s, sp.MatrixSymbol)
               else sp.Symbol(f"_s{i}")) for i, s in enumerate(free)}
    return sp.lambdify([ren[s] for s in free], e.xreplace(ren), modules=_NUMPY)


def _same_matrix_expr(a, b, how, n_points=30, tol=1e-9, seed=0):
    """a ≡ b for expressions of MatrixSymbols: the expanded difference simplifies to the zero
    matrix, or both agree (entry by entry, relative to their size) with every MatrixSymbol a
    random matrix of its shape (numpy via ``sympy.lambdify``; scalars uniform in (-1, 1))."""
    if a.shape != b.shape:
        return False
    if how != "points":
        try:
            z = sp.simplify(sp.expand(a - b))
            if z == 0 or isinstance(z, sp.ZeroMatrix):
                return True
        except Exception:  # noqa: BLE001 (SymPy may fail to simplify; fall back to points)
            pass
    free = sorted(a.free_symbols | b.free_symbols, key=str)
    fa, fb = _lambdify(free, a), _lambdify(free, b)
    rng = np.random.default_rng(seed)
    for _ in range(max(3, min(n_points, 10))):
        args = [rng.uniform(-1.0, 1.0, size=s.shape) if isinstance(s, sp.MatrixSymbol)
                else rng.uniform(-1.0, 1.0) for s in free]
        va = np.asarray(fa(*args), dtype=complex)
        vb = np.asarray(fb(*args), dtype=complex)
        if va.size != vb.size:
            return False
        scale = 1.0 + max(float(np.abs(va).max(initial=0.0)), float(np.abs(vb).max(initial=0.0)))
        if float(np.abs(va.ravel() - vb.ravel()).max(initial=0.0)) > tol * scale * 10:
            return False
    return True


def same_as_casadi(expr, model, n_points=30, tol=1e-9, seed=0):
    """SymPy ``expr`` equals the CasADi expression ``model`` at random points of its symbols.

    .. math:: |e(x_i) - m(x_i)| \\le 10^{-7} (1 + |m(x_i)|), \\quad i = 1, \\dots, n

    Symbols are matched by name, each drawn uniformly in (0.1, 1) with a random sign; ``expr``
    may use no symbol the model lacks. The check of a ``follows="model"`` step, and of a SymPy
    result loaded from :mod:`gnc_sym.resultcache`. ``seed=None`` draws fresh points.
    """
    import casadi as ca

    sx = ca.SX(model)
    syms = ca.symvar(sx)
    fn = ca.Function("model", syms, [sx])
    E = sp.Matrix(expr) if isinstance(expr, sp.MatrixBase) else sp.Matrix([expr])
    by_name = {s.name: s for s in E.free_symbols}
    names = [s.name() for s in syms]
    extra = set(by_name) - set(names)
    if extra:
        return False
    args = [by_name.get(n, sp.Dummy(n)) for n in names]
    lam = sp.lambdify(args, E, modules=_NUMPY)
    rng = np.random.default_rng(seed)
    for _ in range(n_points):
        x = rng.uniform(0.1, 1.0, len(syms)) * rng.choice([-1.0, 1.0], len(syms))
        want = np.array(fn.call([float(a) for a in x])[0]).ravel()
        got = np.asarray(lam(*x), dtype=float).ravel()
        if got.size != want.size:
            return False
        if not np.all(np.abs(got - want) <= 1e-7 * (1 + np.abs(want))):
            return False
    return True


def agrees_to_first_order(expr, model, small, at=None, eps=1e-4, n_points=10, seed=None):
    """SymPy ``expr`` is the CasADi expression ``model`` to first order in the ``small`` symbols.

    .. math:: |e(x_i) - m(x_i)| \\le 10^{2} \\varepsilon^2 (1 + |m(x_i)|)

    at random points with every symbol named in ``small`` drawn as ε·(0.1 … 1) with a random sign
    and the others in (0.1, 1) with a random sign; ``at`` fixes model symbols before that:
    ``{"v": 0}`` (a number) or ``{"u": "U"}`` (the value drawn for the SymPy symbol ``U``). The
    numeric check of a small-angle reduction (:func:`gnc_sym.symbolic.small_angle`) against the
    model it was read off: the neglected terms are O(ε²). ``seed=None`` draws fresh points.
    """
    import casadi as ca

    at = dict(at or {})
    sx = ca.SX(model)
    syms = ca.symvar(sx)
    fn = ca.Function("model", syms, [sx])
    E = sp.Matrix(expr) if isinstance(expr, sp.MatrixBase) else sp.Matrix([expr])
    free = sorted(E.free_symbols, key=lambda s: s.name)
    names = [s.name() for s in syms]
    if {s.name for s in free} - set(names) - {v for v in at.values() if isinstance(v, str)}:
        return False
    lam = sp.lambdify(free, E, modules=_NUMPY)
    rng = np.random.default_rng(seed)
    every = sorted(set(names) | {s.name for s in free})
    small = set(small)
    for _ in range(n_points):
        val = {n: rng.uniform(0.1, 1.0) * rng.choice([-1.0, 1.0]) * (eps if n in small else 1.0)
               for n in every}
        for n, v in at.items():
            val[n] = val[v] if isinstance(v, str) else float(v)
        want = np.array(fn.call([val[n] for n in names])[0], dtype=float).ravel()
        got = np.asarray(lam(*[val[s.name] for s in free]), dtype=float).ravel()
        if got.size != want.size or not np.all(np.abs(got - want) <= 1e2 * eps ** 2 * (1 + np.abs(want))):
            return False
    return True


def _series_equal(old, new, small, order):
    """old − new = O(ε^(order+1)) when each small variable a is scaled to ε a."""
    eps = sp.Dummy("eps")
    M_old, M_new = _as_matrix(old), _as_matrix(new)
    pairs = zip(M_old, M_new) if M_old is not None else [(old, new)]
    for a, b in pairs:
        d = (sp.sympify(a) - sp.sympify(b)).subs({x: eps * x for x in small}, simultaneous=True)
        for _ in range(order + 1):
            if sp.simplify(d.subs(eps, 0)) != 0:
                return False
            d = sp.diff(d, eps)
    return True


def _numeric(e, values):
    """``e`` at ``values`` as a complex number or array; expressions of MatrixSymbols are
    evaluated with numpy (``sympy.lambdify``), never inverted symbolically."""
    e = sp.sympify(e)
    free = list(e.free_symbols)
    if any(isinstance(s, sp.MatrixSymbol) for s in free):
        missing = [s for s in free if s not in values]
        if missing:
            raise ValueError(f"no value for {missing}")
        fn = _lambdify(free, e)
        args = [np.array(sp.Matrix(values[s]).evalf(), dtype=float)
                if isinstance(s, sp.MatrixSymbol) else complex(values[s]) for s in free]
        return np.asarray(fn(*args), dtype=complex)
    e = e.subs(values)
    if hasattr(e, "doit"):
        e = e.doit()
    if isinstance(e, sp.MatrixBase):
        return np.array(e.evalf(), dtype=complex)
    return complex(e.evalf())


def _close(a, b, rtol=1e-6, atol=1e-12):
    """|a - b| <= rtol * s + atol entrywise, s = max(|a|, |b|) over all entries (relative).

    The scale is the largest magnitude of either side, so a matrix's rounding-level entries
    are judged against its size, while a small value (1e-8 written as 2e-8) is told apart.
    A side that is exactly zero everywhere (a residual: "the Riccati equation's left side is
    0") has no size of its own; it is judged with s = 1, i.e. the other side must be zero to
    rtol in absolute terms, as its rounding is relative to the terms that cancelled.
    """
    a, b = np.asarray(a, dtype=complex), np.asarray(b, dtype=complex)
    if a.shape != b.shape and a.size != b.size:
        return False
    a, b = a.ravel(), b.ravel()
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        return False
    amax, bmax = float(np.abs(a).max(initial=0.0)), float(np.abs(b).max(initial=0.0))
    scale = 1.0 if amax == 0.0 or bmax == 0.0 else max(amax, bmax)
    return bool(np.all(np.abs(a - b) <= rtol * scale + atol))


def _value_array(v):
    if v is None or isinstance(v, (str, bool, dict)):
        return None
    try:
        arr = np.array(v, dtype=complex)
    except (TypeError, ValueError):
        if isinstance(v, (list, tuple)) and v and all(isinstance(x, (list, tuple)) and len(x) == 2
                                                      for x in v):
            return np.array([complex(*x) for x in v])
        return None
    return arr


class Derivation:
    """An ordered record of steps answering one question (see the module docstring).

    Parameters
    ----------
    question : str
        The question's id (e.g. ``"1f"``).
    title : str
        One line saying what is derived.
    params : dict, optional
        The parameters the values are computed at (name -> number).
    """

    def __init__(self, question="", title="", params=None):
        self.question, self.title = str(question), str(title)
        self.params = dict(params or {})
        self.steps: list[Step] = []
        self.answer = None
        #: numeric values of symbols used by ``verify`` for values (SymPy symbol -> number)
        self.values = {}

    # -- building ----------------------------------------------------------------------------
    def add(self, statement, equation=None, justification="", value=None, follows=None,
            subs=None, symbol_names=None, small=(), order=1, ref=None, model=None, prose=False,
            among=()):
        """Append a :class:`Step` (same arguments) and return it."""
        st = Step(statement, equation, justification, value, follows, subs, symbol_names,
                  small, order, ref, model, prose, among)
        st.values = dict(self.values)   # the values in force when the step was written
        self.steps.append(st)
        return st

    def extend(self, other):
        """Append the steps of another Derivation (its values dict merged)."""
        for st in other.steps:
            st.values = {**self.values, **getattr(st, "values", {})}
        self.steps.extend(other.steps)
        self.values.update(other.values)
        return self

    def set_values(self, mapping):
        """Numeric values of symbols (names or symbols) at which step values are checked."""
        for k, v in mapping.items():
            self.values[sp.Symbol(k) if isinstance(k, str) else k] = v
        return self

    def __len__(self):
        return len(self.steps)

    def __iter__(self):
        return iter(self.steps)

    # -- checking ----------------------------------------------------------------------------
    def _fail(self, i, why):
        st = self.steps[i]
        raise DerivationError(f"{self.question or 'derivation'} step {i + 1} "
                              f"({st.statement!r}) does not follow: {why}")

    def _values_for(self, exprs, values=None):
        values = self.values if values is None else values
        vals = {}
        names = {str(k): v for k, v in values.items()}
        for e in exprs:
            for s in getattr(e, "free_symbols", set()):
                if s in values:
                    vals[s] = values[s]
                elif s.name in names:
                    vals[s] = names[s.name]
        return vals

    def verify(self, n_points=30, tol=1e-9, seed=0):
        """Check every step; raise :class:`DerivationError` naming the first that fails.

        A step with ``follows`` is checked against the step before it (see the module
        docstring); a step whose right-hand side is symbolic and whose ``value`` is numeric is
        checked to give that value at :attr:`values` (where every symbol has a value).

        Returns
        -------
        int
            The number of checks made.
        """
        checks = 0
        prev = None
        for i, st in enumerate(self.steps):
            before = checks
            e = st.equation
            how = st.follows
            if st.ref is not None:
                prev = st.ref
            if how is not None and e is None:
                self._fail(i, "it has no equation")
            if how in ("simplify", "substitution", "points", "numeric"):
                if prev is None or prev.equation is None:
                    self._fail(i, "there is no previous equation")
                cur, old = _sides(e), _sides(prev.equation)
                if len(cur) != len(old):
                    self._fail(i, f"{len(cur)} equations follow {len(old)}")
                for (_, r_new), (_, r_old) in zip(cur, old):
                    subs = _resolve_subs(st.subs, [r_old, r_new])
                    r_sub = r_old.subs(subs) if subs else r_old
                    if how == "numeric":
                        vals = self._values_for([r_sub], getattr(st, "values", None))
                        try:
                            a, b = _numeric(r_new, vals), _numeric(r_sub, vals)
                        except Exception as err:   # noqa: BLE001 - reported, never passed
                            self._fail(i, f"not numeric at the parameters ({err})")
                        if not _close(a, b, rtol=1e-6):
                            self._fail(i, f"{sp.sstr(r_new)} != {sp.sstr(r_sub)} at the parameters")
                    elif not _same(r_new, r_sub, how, n_points, tol, seed):
                        self._fail(i, f"{sp.sstr(r_new)} is not {sp.sstr(r_sub)}"
                                   + (f" after {sp.sstr(subs)}" if subs else ""))
                checks += 1
            elif how == "derivative":
                if prev is None or prev.equation is None:
                    self._fail(i, "there is no previous equation to differentiate")
                for (_, r_new), (_, r_old) in zip(_sides(e), _sides(prev.equation)):
                    flow = _resolve_subs(st.subs, [r_old])
                    terms = [sp.diff(r_old, x) * fx for x, fx in flow.items()]
                    want = terms[0]
                    for t in terms[1:]:   # matrices too (sp.Add does not take matrices)
                        want = want + t
                    if not _same(r_new, want, "simplify", n_points, tol, seed):
                        self._fail(i, f"{sp.sstr(r_new)} is not the derivative "
                                   f"{sp.sstr(sp.expand(want))}")
                checks += 1
            elif how == "series":
                if prev is None or prev.equation is None:
                    self._fail(i, "there is no previous equation to expand")
                for (_, r_new), (_, r_old) in zip(_sides(e), _sides(prev.equation)):
                    small = list(_resolve_subs({a: 0 for a in st.small}, [r_old, r_new]))
                    if not _series_equal(r_old, r_new, small, st.order):
                        self._fail(i, f"{sp.sstr(r_new)} is not {sp.sstr(r_old)} to order "
                                   f"{st.order} in {', '.join(map(str, small))}")
                checks += 1
            elif how == "solve":
                if prev is None or prev.equation is None:
                    self._fail(i, "there is no previous equation to solve")
                sol = {}
                for left, right in _sides(e):
                    if left is None:
                        self._fail(i, "a solution must be written as symbol = value")
                    sol[left] = right
                for left, right in _sides(prev.equation):
                    if left is None:
                        left = 0
                    if not _same(sp.sympify(left).subs(sol), sp.sympify(right).subs(sol), "simplify",
                                 n_points, tol, seed):
                        self._fail(i, f"{sp.sstr(left)} = {sp.sstr(right)} does not hold at "
                                   f"{sp.sstr(sol)}")
                checks += 1
            elif how == "identity":
                for left, right in _sides(e):
                    if left is None:
                        self._fail(i, "an identity needs two sides")
                    if not _same(left, right, "simplify", n_points, tol, seed):
                        self._fail(i, f"{sp.sstr(left)} is not {sp.sstr(right)}")
                checks += 1
            elif how == "free_symbols":
                if prev is None or prev.equation is None:
                    self._fail(i, "there is no previous equation to read symbols from")
                names = {str(a) for a in st.among}
                old = set()
                for _, r_old in _sides(prev.equation):
                    old |= {s.name for s in getattr(r_old, "free_symbols", set())}
                want = old & names if names else old
                got = {str(x) for x in rhs(e)} if isinstance(rhs(e), (sp.Set, tuple, list)) \
                    else None
                if got != want:
                    self._fail(i, f"{sorted(got or [])} are not the free symbols "
                               f"{sorted(want)} of the previous step")
                checks += 1
            elif how == "coefficients":
                last_st = self.steps[i - 1] if i > 0 else None
                if prev is None or last_st is None or prev.equation is None \
                        or last_st.equation is None or len(st.among) != 1:
                    self._fail(i, "coefficient matching needs ref=, the step before and among=(s,)")
                c_poly, d_poly = rhs(prev.equation), rhs(last_st.equation)
                var = list(_resolve_subs({st.among[0]: 0}, [c_poly, d_poly]))[0]
                sides = _sides(e)
                n = len(sides)
                total = sum(((sp.sympify(l_) - sp.sympify(r_)) * var ** (n - 1 - j)
                             for j, (l_, r_) in enumerate(sides)), sp.S.Zero)
                if not _same(sp.expand(c_poly - d_poly), total, "simplify", n_points, tol, seed):
                    self._fail(i, "its equations are not the coefficients of equal powers of "
                               f"{var} of {sp.sstr(c_poly)} and {sp.sstr(d_poly)}")
                checks += 1
            elif how == "model":
                if not same_as_casadi(rhs(e) if not isinstance(e, tuple) else e[0].rhs,
                                       st.model, n_points, tol, seed):
                    self._fail(i, f"{sp.sstr(rhs(e))} is not the model's expression at random "
                               "points")
                checks += 1
            checks += self._check_value(i, st)
            st.checks = checks - before
            prev = st
        return checks

    def unchecked(self):
        """The steps ``verify`` checked nothing of and that are not marked prose (runs
        ``verify`` first if it has not run). A derivation whose every step follows has none."""
        if any(st.checks is None for st in self.steps):
            self.verify()
        return [st for st in self.steps if not st.checks and not st.prose]

    def prose(self):
        """The steps marked ``prose=True`` (statements in words only)."""
        return [st for st in self.steps if st.prose]

    def _check_value(self, i, st):
        """A numeric ``value`` beside a symbolic right-hand side: equal at :attr:`values`.

        Returns 1 when checked, 0 when there is nothing to check (no numeric value, or a symbol
        without a value: the step then counts as unchecked unless it follows); a right-hand side
        that cannot be evaluated raises :class:`DerivationError` naming the step."""
        if st.equation is None or st.value is None or isinstance(st.equation, tuple):
            return 0
        r = rhs(st.equation)
        if not getattr(r, "free_symbols", None):
            return 0   # a number or numeric matrix: the value restates it
        want = _value_array(st.value)
        if want is None:
            return 0
        vals = self._values_for([r], getattr(st, "values", None))
        if any(s not in vals for s in getattr(r, "free_symbols", set())):
            return 0   # no value to check at: nothing counted (unchecked unless it follows)
        try:
            got = _numeric(r, vals)
        except Exception as err:   # noqa: BLE001 - any failure is reported, never a pass
            self._fail(i, f"its equation cannot be evaluated at the parameters to check its value "
                       f"({type(err).__name__}: {err})")
        got = np.asarray(got)
        if got.size != want.size:
            if want.ndim == 2 and want.shape[-1] == 2 and got.size * 2 == want.size:
                want = want[:, 0] + 1j * want[:, 1]
            else:
                self._fail(i, f"its value has {want.size} entries, its equation {got.size}")
        if not _close(got, want, rtol=1e-6):
            self._fail(i, f"its value {st.value!r} is not its equation at the parameters "
                       f"({np.real_if_close(got).tolist()!r})")
        return 1

    # -- rendering ---------------------------------------------------------------------------
    def _value_text(self, v, limit=240):
        text = self._value_text_full(v)
        return text if len(text) <= limit else text[:limit] + " …"

    def _value_text_full(self, v):
        v = _json_value(v)
        if v is None:
            return ""
        if isinstance(v, float):
            return f"{v:.6g}"
        if isinstance(v, list):
            def fmt(x):
                if isinstance(x, float):
                    return f"{x:.4g}"
                if isinstance(x, list):
                    return "[" + ", ".join(fmt(y) for y in x) + "]"
                return str(x)
            return fmt(v)
        return str(v)

    def to_latex(self):
        """The record as a LaTeX fragment: title, numbered steps (statement, displayed equation,
        justification, value) and the answer."""
        out = [rf"\textbf{{{_tex_text(self.question)}: {_tex_text(self.title)}}}", r"\begin{enumerate}"]
        for st in self.steps:
            item = [rf"\item {_tex_text(st.statement)}"]
            if st.latex:
                item.append(rf"\[ {st.latex} \]")
            if st.justification:
                item.append(rf"\emph{{{_tex_text(st.justification)}}}")
            val = self._value_text(st.value)
            if val:
                item.append(rf"(value: \texttt{{{_tex_text(val)}}})")
            out.append(" ".join(item))
        out.append(r"\end{enumerate}")
        return "\n".join(out)

    def to_markdown(self):
        """The record as Markdown: numbered steps, each equation as display math (between double
        dollar signs, as MyST and Jupyter read it)."""
        out = [f"**{self.question}: {self.title}**", ""]
        if self.params:
            out += ["Parameters: " + ", ".join(f"`{k}` = {_short(v)}" for k, v in self.params.items()),
                    ""]
        for n, st in enumerate(self.steps, 1):
            out.append(f"{n}. {st.statement}")
            if st.latex:
                out += ["", f"   $$ {st.latex} $$", ""]
            tail = []
            if st.justification:
                tail.append(f"*{st.justification}*")
            val = self._value_text(st.value)
            if val:
                tail.append(f"(value: `{val}`)")
            if tail:
                out.append("   " + " ".join(tail))
            out.append("")
        return "\n".join(out)

    def _repr_latex_(self):
        # MathJax typesets math only: one aligned display of the equations, text as \text
        rows = [rf"\textbf{{{_tex_text(self.question)}: {_tex_text(self.title)}}}"]
        for n, st in enumerate(self.steps, 1):
            rows.append(rf"\text{{{n}. {_tex_text(st.statement)}}}")
            if st.latex:
                rows.append(rf"\quad {st.latex}")
        return "$$\\begin{array}{l}" + r" \\ ".join(rows) + r"\end{array}$$"

    def _repr_markdown_(self):
        return self.to_markdown()

    def to_json(self):
        """``{"question", "title", "params", "steps": [...], "answer"}`` (JSON types only)."""
        return {"question": self.question, "title": self.title,
                "params": _json_value(self.params),
                "steps": [st.to_json() for st in self.steps],
                "answer": _json_value(self.answer)}

    def __repr__(self):
        return f"Derivation({self.question!r}, {len(self.steps)} steps)"


def _short(v):
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _tex_text(s):
    """Plain text safe inside LaTeX text mode (specials escaped)."""
    rep = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#",
           "_": r"\_", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\^{}"}
    return "".join(rep.get(c, c) for c in str(s))


def record_step(record, *args, **kwargs):
    """``record.add(*args, **kwargs)`` if ``record`` is a :class:`Derivation`, else nothing.

    The engine's operations call this with their optional ``record=`` argument, so that an
    operation without a record does no extra work beyond building its arguments.
    """
    if record is None:
        return None
    return record.add(*args, **kwargs)


def _dot_latex(name):
    from sympy.printing.latex import translate

    base, _, sub = name.partition("_")
    b = translate(base)
    return rf"\dot{{{b}}}" + (f"_{{{translate(sub)}}}" if sub else "")


def record_model(record, model, what="The model", justification="SymPy view of the CasADi model",
                 names=None):
    """Write a model's equations to ``record``, each checked against its CasADi expression.

    One step per state (ẋ_n = f_n) and per output (y_n = h_n), in the model's order, with
    ``follows="model"``: :meth:`Derivation.verify` evaluates the SymPy view and the CasADi
    expression at random points, so an equation read off the model is checked, not stated.

    Parameters
    ----------
    model : gnc_sym.model.Model
    what : str
        The statement's head (``"<what>: <lhs>"``).
    names : list of str, optional
        The states and outputs to write (default: all).
    """
    view = model.to_sympy()
    steps = []
    for n, e in view.items():
        if names is not None and n not in names:
            continue
        is_state = n in model.state_names
        left = sp.Symbol(f"{n}_dot") if is_state else sp.Symbol(n)
        sx = model.dot(n) if is_state else model.signal(n)
        steps.append(record.add(f"{what}: {left}", sp.Eq(left, e), justification,
                                follows="model", model=sx))
    return steps


def record_linearisation(record, model, mats, x0, u0, pv, numeric, output_names=None):
    """Write the steps of a linearisation to ``record`` (used by ``Model.linearise(record=)``).

    For every Jacobian entry that is not identically zero: the entry ∂f_i/∂x_j in the model's
    symbols (SymPy view of the CasADi AD Jacobian), then the same at the operating point (its
    value there, from CasADi), and finally each matrix A, B (C, D if the model has outputs).
    The record's :attr:`Derivation.values` get the operating point and the parameters.

    Parameters
    ----------
    mats : dict
        ``"A"``, ``"B"`` (and ``"C"``, ``"D"``): the SX Jacobians.
    numeric : dict
        The same matrices as numpy arrays at (x0, u0, pv).
    """
    from sympy.printing.latex import translate

    from .symbolic import to_sympy

    x0, u0, pv = (np.asarray(v, dtype=float).ravel() for v in (x0, u0, pv))
    point = {**dict(zip(model.state_names, x0)), **dict(zip(model.input_names, u0))}
    record.set_values({**dict(zip(model.param_names, pv)), **point})
    rows = {"A": model.state_names, "B": model.state_names,
            "C": output_names or [], "D": output_names or []}
    cols = {"A": model.state_names, "B": model.input_names, "C": model.state_names,
            "D": model.input_names}
    for key in ("A", "B", "C", "D"):
        if key not in mats:
            continue
        Ms = to_sympy(mats[key])   # a 1x1 Jacobian comes back as a scalar
        Ms = sp.Matrix(Ms) if isinstance(Ms, sp.MatrixBase) else sp.Matrix([[Ms]])
        for i, r in enumerate(rows[key]):
            for j, c in enumerate(cols[key]):
                e = Ms[i, j]
                if e == 0:
                    continue
                f = _dot_latex(r) if key in "AB" else translate(r)
                name = sp.Symbol(f"{key}[{r},{c}]")
                tex = {name: rf"\frac{{\partial {f}}}{{\partial {translate(c)}}}"}
                free = {s.name: s for s in e.free_symbols}
                at = {free[n]: v for n, v in point.items() if n in free}
                sx = mats[key]
                chk = ({"follows": "model", "model": sx[i, j]}
                       if (sx.shape[0], sx.shape[1]) == numeric[key].shape else {})
                record.add(f"{key}[{r}, {c}]: the derivative of {r}{'_dot' if key in 'AB' else ''} "
                           f"by {c}", sp.Eq(name, e, evaluate=False),
                           "exact Jacobian of the model (CasADi AD, SymPy view; checked against "
                           "it at random points)", symbol_names=tex, **chk)
                e0 = e.subs(at) if at else e
                record.add(f"{key}[{r}, {c}] at the operating point", sp.Eq(name, e0, evaluate=False),
                           ("operating point " + ", ".join(f"{n} = {_short(v)}" for n, v in
                                                           point.items() if n in free))
                           if at else "the entry does not depend on the states or inputs",
                           value=float(numeric[key][i, j]), follows="substitution", subs=at,
                           symbol_names=tex)
        if numeric[key].size:
            sx = mats[key]
            whole = ({"follows": "model", "model": sx}
                     if (sx.shape[0], sx.shape[1]) == numeric[key].shape else {})
            record.add(f"The matrix {key}", matrix_eq(key, Ms),
                       "entries above; every other entry is identically zero (the whole matrix "
                       "checked against the CasADi Jacobian, its value at the operating point)",
                       value=numeric[key], **whole)


def record_lqr(record, A, B, Q, R, S, K, E):
    """Write the LQR steps (used by ``design.lqr(record=)``): the cost, the Riccati equation and
    its residual at the solution S, K = R⁻¹BᵀS, A − BK and its eigenvalues. The matrices are
    MatrixSymbols whose numeric values go into :attr:`Derivation.values`, so each step's value is
    checked against its equation."""
    n, m = B.shape
    As, Bs, Qs, Rs, Ss, Ks = (sp.MatrixSymbol(k, *sh) for k, sh in
                              (("A", (n, n)), ("B", (n, m)), ("Q", (n, n)), ("R", (m, m)),
                               ("S", (n, n)), ("K", (m, n))))
    record.set_values({As: sp.Matrix(A), Bs: sp.Matrix(B), Qs: sp.Matrix(Q), Rs: sp.Matrix(R),
                       Ss: sp.Matrix(S), Ks: sp.Matrix(K)})
    J = sp.Symbol("J")
    L = sp.Symbol("L")
    record.add("The cost to minimise along x_dot = A x + B u",
               sp.Eq(J, sp.Integral(L, (sp.Symbol("t"), 0, sp.oo)), evaluate=False),
               "linear quadratic regulator, [F21] §16.1 (the problem posed)", prose=True,
               value={"Q": Q, "R": R},
               symbol_names={L: r"\left(x^{\top} Q x + u^{\top} R u\right)"})
    res = As.T * Ss + Ss * As - Ss * Bs * Rs.I * Bs.T * Ss + Qs
    record.add("S solves the algebraic Riccati equation (its residual at the solution is zero)",
               sp.Eq(sp.ZeroMatrix(n, n), res, evaluate=False),
               "stabilising solution (scipy solve_continuous_are); Anderson & Moore (1990)",
               value=np.zeros((n, n)))
    record.add("The Riccati solution", sp.Eq(Ss, sp.Matrix(S), evaluate=False),
               "symmetric positive definite (the numbers scipy returns; the residual above "
               "checks them)", value=S, prose=True)
    record.add("The optimal gain, u = -K x", sp.Eq(Ks, Rs.I * Bs.T * Ss, evaluate=False),
               "K = R^-1 B^T S", value=K)
    Acl = sp.MatrixSymbol("A_cl", n, n)
    record.add("The closed-loop matrix", sp.Eq(Acl, As - Bs * Ks, evaluate=False), "u = -K x",
               value=np.asarray(A) - np.asarray(B) @ np.asarray(K))
    E = np.asarray(E)
    lam = sp.Symbol("lambda")
    Acl_n = sp.Matrix(np.asarray(A) - np.asarray(B) @ np.asarray(K))
    chi = Acl_n.charpoly(lam).as_expr()   # det(lambda I - A_cl), SymPy's Berkowitz algorithm
    lams = sp.symbols(f"lambda_1:{len(E) + 1}")
    record.set_values({lm: complex(e) for lm, e in zip(lams, E)})
    record.add("The closed-loop characteristic polynomial det(lambda I - A_cl)",
               sp.Eq(sp.Function("p")(lam), chi), "SymPy's charpoly of A - B K at the numbers",
               follows="model", model=_charpoly_casadi(np.asarray(Acl_n, dtype=float), "lambda"))
    record.add("The closed-loop poles: the eigenvalues of A_cl (all with negative real part) "
               f"{', '.join(f'{complex(e):.4g}' for e in E)}: each a root of p",
               sp.Eq(sp.Symbol("p(lambda_i)"), sp.Matrix([chi.subs(lam, lm) for lm in lams]),
                     evaluate=False),
               "eigenvalues of A - B K (numpy)", value=np.zeros(len(E)))


def _charpoly_casadi(M, name):
    """det(λI − M) as a CasADi expression in the SX symbol ``name`` (an independent check)."""
    import casadi as ca

    lam = ca.SX.sym(name)
    return ca.det(lam * ca.SX.eye(M.shape[0]) - ca.DM(M))


def record_certificate(record, As, P, rate):
    """Write a Lyapunov certificate (used by ``lyapunov_certificate(record=)``): the LMI, P, and
    the largest eigenvalue of AᵀP + PA + 2λP (≤ 0) and the smallest of P (> 0), both checked
    against their equations at the numeric matrices."""
    n = P.shape[0]
    Ps, lam = sp.MatrixSymbol("P", n, n), sp.Symbol("lambda")
    record.set_values({Ps: sp.Matrix(P), lam: rate})
    V, Vd = sp.Symbol("V"), sp.Symbol("V_dot")
    xs = sp.MatrixSymbol("x", n, 1)
    record.add("A quadratic Lyapunov function V = x^T P x", sp.Eq(V, (xs.T * Ps * xs)[0, 0]),
               "Khalil (2002) Thm. 4.10 (the candidate; P is found below)", prose=True)
    for k, A in enumerate(As):
        name = "A" if len(As) == 1 else f"A_{k + 1}"
        Am = sp.MatrixSymbol(name, n, n)
        record.set_values({Am: sp.Matrix(A)})
        N = np.asarray(A).T @ P + P @ np.asarray(A) + 2 * rate * P
        Ns = sp.MatrixSymbol(f"N_{k + 1}" if len(As) > 1 else "N", n, n)
        record.add(f"The decay-rate LMI for {name}: A^T P + P A + 2 lambda P <= 0, P > 0",
                   sp.Eq(Ns, Am.T * Ps + Ps * Am + 2 * lam * Ps, evaluate=False),
                   "V_dot <= -2 lambda V (Boyd et al. 1994 §5.1; cvxpy + Clarabel)", value=N)
        ev, vecs = np.linalg.eigh((N + N.T) / 2)
        vs = sp.MatrixSymbol(f"v_{k + 1}" if len(As) > 1 else "v", n, 1)
        record.set_values({Ns: sp.Matrix(N), vs: sp.Matrix(vecs[:, -1])})
        record.add(f"Its largest eigenvalue is <= 0 (numpy): the rate {rate:.6g} 1/s is certified",
                   sp.Eq(sp.Symbol("lambda_max"), (vs.T * Ns * vs)[0, 0]),
                   "eigenvalues of the symmetric LMI matrix; the Rayleigh quotient of its unit "
                   "eigenvector v gives the eigenvalue", value=float(ev[-1]))
    evp, vecp = np.linalg.eigh(P)
    us = sp.MatrixSymbol("u_P", n, 1)
    record.set_values({us: sp.Matrix(vecp[:, 0])})
    record.add("P (in the answer), normalised so that its smallest eigenvalue is 1",
               sp.Eq(sp.Symbol("lambda_min"), (us.T * Ps * us)[0, 0]),
               "P = P^T > 0: ||x(t)|| <= sqrt(cond P) exp(-lambda t) ||x(0)||; the Rayleigh "
               "quotient of P's unit eigenvector u_P", value=float(evp[0]))


def record_error_dynamics(record, A, C, L, Ae, depends, f=None, h=None, x=None, p=None):
    """Write observer error dynamics (used by ``estimation.error_dynamics(record=)``):
    x̃̇ = (A − L C) x̃ with A = ∂f/∂x, C = ∂h/∂x of the model (SymPy view) and the gain L.

    A and C are checked against their CasADi Jacobians; with the model's ``f``, ``h``, states
    ``x`` and parameters ``p`` (CasADi), the error dynamics
    :math:`\\dot e = f(x) - f(\\hat x) - L (h(x) - h(\\hat x)) = (A - L C)(x - \\hat x)` are checked
    against the model at random points, and the parameters A_e depends on are read off it."""
    import casadi as ca

    from .symbolic import to_sympy

    As, Cs = sp.Matrix(to_sympy(A)), sp.Matrix(to_sympy(C))
    Ls = sp.Matrix(L)
    n, m = As.shape[0], Cs.shape[0]
    Am, Cm, Lm = (sp.MatrixSymbol(k, *sh) for k, sh in (("A", (n, n)), ("C", (m, n)),
                                                          ("L", (n, m))))
    record.set_values({Am: As, Cm: Cs, Lm: Ls})
    record.add("A = df/dx of the model", sp.Eq(Am, As, evaluate=False),
               "exact Jacobian (CasADi AD)", follows="model", model=ca.SX(A))
    record.add("C = dh/dx of the measurement", sp.Eq(Cm, Cs, evaluate=False), "exact Jacobian",
               follows="model", model=ca.SX(C))
    what = "The observer x_hat_dot = f(x_hat) + L (y - h(x_hat)): the error e = x - x_hat has"
    why = "the model is linear in x; noise-free ([F21] Ch. 14)"
    if f is not None and h is not None and x is not None:
        names = [str(ca.SX(x)[i]) for i in range(ca.SX(x).shape[0])]   # in the order of x
        xh = ca.vertcat(*[ca.SX.sym(nm + "_hat") for nm in names])
        Ld = ca.DM(np.atleast_2d(np.asarray(L, float)))
        e_ca = (f - ca.substitute(f, x, xh)) - ca.mtimes(Ld, h - ca.substitute(h, x, xh))
        X = sp.Matrix([sp.Symbol(nm) for nm in names])
        Xh = sp.Matrix([sp.Symbol(nm + "_hat") for nm in names])
        record.add(what + " e_dot = f(x) - f(x_hat) - L (h(x) - h(x_hat)) = (A - L C) e",
                   sp.Eq(sp.MatrixSymbol("e_dot", n, 1), (As - Ls * Cs) * (X - Xh),
                         evaluate=False), why + "; checked against the model's f and h",
                   follows="model", model=e_ca)
    else:
        xt = sp.MatrixSymbol("e", n, 1)
        record.add(what, sp.Eq(sp.MatrixSymbol("e_dot", n, 1), (Am - Lm * Cm) * xt,
                               evaluate=False), why)
    Ae_s = sp.Matrix(to_sympy(Ae))
    record.add("A_e = A - L C", sp.Eq(sp.MatrixSymbol("A_e", n, n), Am - Lm * Cm, evaluate=False),
               "Luenberger observer", value=np.array(Ae_s.evalf(), dtype=float)
               if not Ae_s.free_symbols else None)
    if p is not None:
        record.add("A_e of the model", sp.Eq(sp.MatrixSymbol("A_e", n, n), Ae_s, evaluate=False),
                   "the SymPy view of CasADi's A_e", follows="model", model=ca.SX(Ae))
        pn = [str(v) for v in ca.symvar(ca.SX(p))]
        dep = sorted(str(s_) for s_ in Ae_s.free_symbols if str(s_) in pn)
        record.add("A_e does not depend on the time-varying parameters" if not dep else
                   "A_e depends on the time-varying parameters",
                   sp.Eq(sp.Symbol("p_in_A_e"), sp.FiniteSet(*[sp.Symbol(d_) for d_ in dep])
                         if dep else sp.S.EmptySet, evaluate=False),
                   "the free symbols of A_e among the parameters (casadi.depends_on(A_e, p))",
                   follows="free_symbols", among=pn, value=bool(depends))
    else:
        record.add("A_e does not depend on the time-varying parameters" if not depends else
                   "A_e depends on the time-varying parameters", None,
                   "casadi.depends_on(A_e, p)", value=bool(depends))


def record_c2d(record, A, B, h, Phi, Gam, GQG=None, F=None, Qd=None):
    """Write a zero-order-hold discretisation (used by ``linear.c2d(record=)``): Φ and Γ from the
    block exponential of [[A, B], [0, 0]] h, and with process noise Van Loan's
    M = [[−A, G Qc Gᵀ], [0, Aᵀ]] h, e^M = [[·, F12], [0, F22]], Φ = F22ᵀ, Q_d = Φ F12. The
    matrices are MatrixSymbols whose values are checked against each step's value.

    Φ and Γ are checked against their Taylor series (to the first term below 1e-16): for
    :math:`\\|A\\|_\\infty h \\ge 2` the step is first scaled by :math:`2^{-s}` (the smallest s with
    :math:`\\|A\\|_\\infty h / 2^s < 2`) and squared back (Moler & Van Loan 2003, scaling and
    squaring):

    .. math:: \\Phi(2t) = \\Phi(t)^2, \\qquad \\Gamma(2t) = (I + \\Phi(t))\\,\\Gamma(t)."""
    A, B = np.asarray(A, float), np.asarray(B, float)
    n, m = B.shape
    As, Bs = sp.MatrixSymbol("A", n, n), sp.MatrixSymbol("B", n, m)
    hs, t = sp.Symbol("h"), sp.Symbol("s")
    record.set_values({As: sp.Matrix(A), Bs: sp.Matrix(B), hs: h})
    Ph, Ga = sp.MatrixSymbol("Phi", n, n), sp.MatrixSymbol("Gamma", n, m)
    # the exponential's Taylor series to the term below 1e-16 (checks scipy's expm independently);
    # a step with ||A||_inf h >= 2 is scaled by 2^-s first and squared back (scaling and
    # squaring): Phi(2t) = Phi(t)^2, Gamma(2t) = (I + Phi(t)) Gamma(t)
    nrm = float(np.abs(A).sum(axis=1).max()) * float(h)
    sq = 0
    while nrm / 2 ** sq >= 2.0:
        sq += 1
    r = nrm / 2 ** sq
    N = 1
    while r ** N / math.factorial(N) > 1e-16 and N < 60:
        N += 1
    ts = hs / 2 ** sq
    phi_s = sp.MatAdd(sp.Identity(n), *[(ts ** k / sp.factorial(k)) * As ** k
                                        for k in range(1, N + 1)])
    gam_s = sp.MatAdd(*[(ts ** (k + 1) / sp.factorial(k + 1)) * As ** k
                        for k in range(0, N + 1)]) * Bs
    if sq:
        gam_s = sp.MatMul(*[sp.MatAdd(sp.Identity(n), sp.MatPow(phi_s, 2 ** j))
                            for j in reversed(range(sq))], gam_s)
        phi_s = sp.MatPow(phi_s, 2 ** sq)
    how = f"the series to {N} terms" + (f" of e^(A h / 2^{sq}), squared {sq} times" if sq else "")
    record.add("Zero-order hold over one step h: Phi = e^(A h) = sum_k (A h)^k / k!, from the "
               "block exponential e^([[A, B], [0, 0]] h) = [[Phi, Gamma], [0, I]]",
               sp.Eq(Ph, phi_s, evaluate=False),
               f"[F21] Ch. 13; scipy.linalg.expm, its value checked against {how}", value=Phi)
    record.add("Gamma = int_0^h e^(A s) ds B = sum_k A^k h^(k+1) / (k+1)! B",
               sp.Eq(Ga, gam_s, evaluate=False),
               "the same block exponential; its value checked against the series"
               + (f" (Gamma(2t) = (I + Phi(t)) Gamma(t), {sq} times)" if sq else ""), value=Gam)
    if GQG is None:
        return
    Ws = sp.MatrixSymbol("W", n, n)
    Qs = sp.MatrixSymbol("Q_d", n, n)
    F12 = sp.MatrixSymbol("F_12", n, n)
    record.set_values({Ws: sp.Matrix(GQG), Ph: sp.Matrix(Phi), Qs: sp.Matrix(Qd),
                       F12: sp.Matrix(np.asarray(F)[:n, n:])})
    record.add("Van Loan: M = [[-A, W], [0, A^T]] h; e^M = [[., F12], [0, F22]]; Phi = F22^T, "
               "Q_d = Phi F12", sp.Eq(Qs, Ph * F12, evaluate=False),
               "W = G Q_c G^T; Van Loan (1978); F22^T equals the Phi above "
               f"(difference {float(np.abs(F[n:, n:].T - Phi).max()):.2g})", value=Qd)
    record.add("Q_d = int_0^h e^(A s) W e^(A^T s) ds, so A Q_d + Q_d A^T = Phi W Phi^T - W",
               sp.Eq(sp.ZeroMatrix(n, n), As * Qs + Qs * As.T - Ph * Ws * Ph.T + Ws,
                     evaluate=False),
               "d/ds of the integrand integrated over [0, h] (checks Van Loan's Q_d)",
               value=np.zeros((n, n)))


def record_kalman_error(record, Phi, H, Qd, Rd, Gam=None, seed=0):
    r"""Write the error dynamics of a discrete Kalman filter at its steady state, with their
    Lyapunov certificate.

    The a-priori covariance P solves the discrete Riccati equation
    P = Φ P Φᵀ − Φ P Hᵀ (H P Hᵀ + R)⁻¹ H P Φᵀ + Q_d (scipy ``solve_discrete_are`` of the dual
    problem), K = P Hᵀ (H P Hᵀ + R)⁻¹, and the a-posteriori error evolves as
    :math:`e_{k+1} = (I - K H) \Phi e_k` (+ noise). X ≻ 0 with A_eᵀ X A_e − X = −I (scipy
    ``solve_discrete_lyapunov``) certifies that the noise-free error decays ([BS01] §5.2;
    Anderson & Moore, *Optimal Filtering*, 1979, §4.4). Every matrix is a MatrixSymbol whose value
    is checked against its step's equation.

    The error recursion is derived from the plant and the filter:

    .. math::

        x_{k+1} = \Phi x_k + \Gamma u_k + w_k,\quad z_{k+1} = H x_{k+1} + v_{k+1},\quad
        \hat x^-_{k+1} = \Phi \hat x_k + \Gamma u_k,\quad
        \hat x_{k+1} = \hat x^-_{k+1} + K (z_{k+1} - H \hat x^-_{k+1}),

    so :math:`e_{k+1} = x_{k+1} - \hat x_{k+1} = (I - K H)\Phi e_k + (I - K H) w_k - K v_{k+1}`.
    Its first form is checked at random x_k, x̂_k, u_k, w_k, :math:`v_{k+1}` (``seed``) against one
    predict and update of the engine's :func:`gnc_sym.estimation.discrete_kalman_filter` (CasADi,
    sequential scalar updates at the steady-state prior P; R diagonal), the others by SymPy
    simplification and substitution of the MatrixSymbols.

    ``Gam`` is the input matrix Γ (default: no input).

    Returns
    -------
    dict
        ``P``, ``K``, ``A_e``, ``spectral_radius``, ``X``.
    """
    import scipy.linalg as sla

    Phi, H, Qd, Rd = (np.atleast_2d(np.asarray(M, float)) for M in (Phi, H, Qd, Rd))
    if Phi.ndim != 2 or Phi.shape[0] != Phi.shape[1]:
        raise ParameterError("Phi", "must be a square matrix", Phi.shape)
    n, m = Phi.shape[0], H.shape[0]
    Gam = np.zeros((n, 1)) if Gam is None or np.size(Gam) == 0 else \
        np.asarray(Gam, float).reshape(n, -1)
    P = sla.solve_discrete_are(Phi.T, H.T, Qd, Rd)
    P = 0.5 * (P + P.T)
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + Rd)
    Ae = (np.eye(n) - K @ H) @ Phi
    rho = float(np.abs(np.linalg.eigvals(Ae)).max())
    X = sla.solve_discrete_lyapunov(Ae.T, np.eye(n))
    S = {k: sp.MatrixSymbol(k, *sh) for k, sh in (("Phi", (n, n)), ("H", (m, n)), ("Q_d", (n, n)),
                                                 ("R", (m, m)), ("P", (n, n)), ("K", (n, m)),
                                                 ("A_e", (n, n)), ("X", (n, n)))}
    record.set_values({S["Phi"]: sp.Matrix(Phi), S["H"]: sp.Matrix(H), S["Q_d"]: sp.Matrix(Qd),
                       S["R"]: sp.Matrix(Rd), S["P"]: sp.Matrix(P), S["K"]: sp.Matrix(K),
                       S["A_e"]: sp.Matrix(Ae), S["X"]: sp.Matrix(X)})
    Ph, Hs, Q, R, Ps, Ks, A, Xs = (S[k] for k in ("Phi", "H", "Q_d", "R", "P", "K", "A_e", "X"))
    inn = (Hs * Ps * Hs.T + R).I
    record.add("The steady-state a-priori covariance solves the discrete Riccati equation",
               sp.Eq(sp.ZeroMatrix(n, n), Ph * Ps * Ph.T - Ph * Ps * Hs.T * inn * Hs * Ps * Ph.T + Q - Ps,
                     evaluate=False),
               "scipy solve_discrete_are (dual problem)", value=np.zeros((n, n)))
    record.add("The Kalman gain", sp.Eq(Ks, Ps * Hs.T * inn, evaluate=False),
               "K = P H^T (H P H^T + R)^-1", value=K)
    _record_error_recursion(record, Phi, Gam, H, P, K, Rd, Ph, Hs, Ps, Ks, seed)
    record.add("so the error transition matrix is A_e = (I - K H) Phi: e_{k+1} = A_e e_k",
               sp.Eq(A, (sp.Identity(n) - Ks * Hs) * Ph, evaluate=False),
               "A_e = (I - K H) Phi", value=Ae)
    ev = np.linalg.eigvals(Ae)
    top = complex(ev[int(np.argmax(np.abs(ev)))])
    lam, lt = sp.Symbol("lambda"), sp.Symbol("lambda_max")
    chi = sp.Matrix(Ae).charpoly(lam).as_expr()   # det(lambda I - A_e), SymPy's Berkowitz
    record.set_values({lt: top})
    record.add(f"Its spectral radius is {rho:.6g} < 1: the error decays",
               sp.Eq(sp.Symbol("(p(lambda_max), |lambda_max|)"),
                     sp.Matrix([chi.subs(lam, lt), sp.Abs(lt)]), evaluate=False),
               "eigenvalues of A_e (numpy); the largest, lambda_max, is a root of "
               "p = det(lambda I - A_e) (SymPy's charpoly) of modulus rho", value=[0.0, rho])
    record.add("Lyapunov certificate: X > 0 with A_e^T X A_e - X = -I",
               sp.Eq(sp.ZeroMatrix(n, n), A.T * Xs * A - Xs + sp.Identity(n), evaluate=False),
               "V = e^T X e decreases by e^T e per step (scipy solve_discrete_lyapunov)",
               value=np.zeros((n, n)))
    evx, vecx = np.linalg.eigh(0.5 * (X + X.T))
    ux = sp.MatrixSymbol("u_X", n, 1)
    record.set_values({ux: sp.Matrix(vecx[:, 0])})
    record.add("The smallest eigenvalue of X is positive", sp.Eq(sp.Symbol("lambda_min"),
                                                                 (ux.T * Xs * ux)[0, 0]),
               "X = X^T > 0; the Rayleigh quotient of its unit eigenvector u_X",
               value=float(evx[0]))
    return {"P": P, "K": K, "A_e": Ae, "spectral_radius": rho, "X": X}


def _record_error_recursion(record, Phi, Gam, H, P, K, Rd, Ph, Hs, Ps, Ks, seed=0):
    r"""The steps :math:`e_{k+1} = x_{k+1} - \hat x_{k+1} \to (I - K H) \Phi e_k + (I - K H) w_k
    - K v_{k+1}` and its noise-free part (see :func:`record_kalman_error`)."""
    from .estimation import discrete_kalman_filter

    n, m, p = Phi.shape[0], H.shape[0], Gam.shape[1]
    rng = np.random.default_rng(seed)
    xk, xh, uk, wk, vk = (rng.uniform(-1.0, 1.0, k) for k in (n, n, p, n, m))
    x1 = Phi @ xk + Gam @ uk + wk                       # the plant one step on
    z1 = H @ x1 + vk
    if np.allclose(Rd, np.diag(np.diag(Rd))):           # the engine's filter (diagonal R)
        kf = discrete_kalman_filter(Phi, Gam, H, np.eye(n), np.diag(Rd))
        none = np.zeros((0, 1))
        xp = np.array(kf.predict(xh, P, uk, none)[0]).ravel()
        xh1 = np.array(kf.update(xp, P, z1, uk, none, np.ones(m))[0]).ravel()
        how = "one predict and update of the engine's discrete_kalman_filter (CasADi)"
    else:                                               # a full R: the batch update by numpy
        xp = Phi @ xh + Gam @ uk
        xh1 = xp + K @ (z1 - H @ xp)
        how = "the batch update by numpy (R not diagonal)"
    G = sp.MatrixSymbol("Gamma", n, p)
    x, xs = sp.MatrixSymbol("x_k", n, 1), sp.MatrixSymbol("xhat_k", n, 1)
    u, w, v = sp.MatrixSymbol("u_k", p, 1), sp.MatrixSymbol("w_k", n, 1), \
        sp.MatrixSymbol("v_k+1", m, 1)
    e, e1 = sp.MatrixSymbol("e_k", n, 1), sp.MatrixSymbol("e_k+1", n, 1)
    record.set_values({G: sp.Matrix(Gam), x: sp.Matrix(xk), xs: sp.Matrix(xh), u: sp.Matrix(uk),
                       w: sp.Matrix(wk), v: sp.Matrix(vk)})
    x_next, x_prior = Ph * x + G * u + w, Ph * xs + G * u
    I_KH = sp.Identity(n) - Ks * Hs
    record.add("The error after the update, e_{k+1} = x_{k+1} - xhat_{k+1}: the plant "
               "x_{k+1} = Phi x_k + Gamma u_k + w_k, z_{k+1} = H x_{k+1} + v_{k+1}, less the filter "
               "xhat^- = Phi xhat_k + Gamma u_k, xhat_{k+1} = xhat^- + K (z_{k+1} - H xhat^-)",
               sp.Eq(e1, x_next - (x_prior + Ks * (Hs * x_next + v - Hs * x_prior)),
                     evaluate=False),
               f"[BS01] §5.2; its value at random x_k, xhat_k, u_k, w_k, v_k+1 is {how} at the "
               "steady-state prior P", value=x1 - xh1)
    record.add("Collected: the input cancels",
               sp.Eq(e1, I_KH * Ph * (x - xs) + I_KH * w - Ks * v, evaluate=False),
               "expand and collect (SymPy, MatrixSymbols)", follows="simplify")
    record.add("With e_k = x_k - xhat_k", sp.Eq(e1, I_KH * Ph * e + I_KH * w - Ks * v,
                                                evaluate=False),
               "x_k = e_k + xhat_k", follows="substitution", subs={x: e + xs})
    record.add("Without the noise (w_k = 0, v_k+1 = 0): the error evolves by (I - K H) Phi",
               sp.Eq(e1, I_KH * Ph * e, evaluate=False),
               "the noise terms (I - K H) w_k - K v_k+1 drive it, zero-mean", follows="substitution",
               subs={w: sp.ZeroMatrix(n, 1), v: sp.ZeroMatrix(m, 1)})
