"""CasADi -> SymPy translation by walking the graph, and small-angle reduction.

The models are written once, in CasADi SX. This module gives the *readable* view of them: the
expression graph of a :class:`casadi.Function` is walked instruction by instruction
(``f.instruction_id(k)``, ``f.instruction_input(k)``, ``f.instruction_output(k)``,
``f.instruction_constant(k)``) and every CasADi operation (``casadi.OP_*``) is mapped to its SymPy
counterpart. No string printing and re-parsing is involved, so the translation is exact: the SymPy
expression evaluates to the CasADi value wherever both are defined.

:func:`small_angle` turns the full 6-DOF kinematics into the reduced equations of an exam answer
(e.g. ``ψ̇ = r``, ``ẏ_e = U ψ``, ``ḣ = u θ − w``) and states the assumptions it used, including the
products it had to neglect.

References
----------
- CasADi 3.8 API, ``casadi.Function`` instruction interface and ``casadi.OP_*`` opcodes.
- [F21] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., Wiley
  2021, Ch. 2 (Euler-angle kinematics) for the small-angle reductions.
"""
from __future__ import annotations

from fractions import Fraction
import math

import casadi as ca
import sympy

__all__ = ["to_sympy", "to_casadi", "small_angle", "latex", "latex_name", "sympy_str", "SSA",
           "fold_ssa"]


# --------------------------------------------------------------------------------------------------
# CasADi -> SymPy
# --------------------------------------------------------------------------------------------------

_BOOL_TYPES = (sympy.core.relational.Relational, sympy.logic.boolalg.BooleanFunction,
               sympy.logic.boolalg.BooleanAtom)


def _is_bool(v):
    # not sympy.logic.boolalg.Boolean: a plain Symbol is one too
    return isinstance(v, _BOOL_TYPES)


def _num(v):
    """A value used arithmetically: a condition becomes 1 where it holds, else 0 (CasADi's rule)."""
    if v is sympy.true:
        return sympy.Integer(1)
    if v is sympy.false:
        return sympy.Integer(0)
    if _is_bool(v):
        return sympy.Piecewise((1, v), (0, True))
    return v


def _cond(v):
    """A value used as a condition: a number is true where it is nonzero (CasADi's rule)."""
    if _is_bool(v):
        return v
    return sympy.Ne(v, 0)


def _if_else_zero(c, x):
    c = _cond(c)
    if c is sympy.true:
        return x
    if c is sympy.false or x == 0:
        return sympy.Integer(0)
    return sympy.Piecewise((x, c), (0, True))


def _add(x, y):
    # casadi.if_else(c, a, b) is built as if_else_zero(c, a) + if_else_zero(!c, b): give it back
    # as one Piecewise((a, c), (b, True)) so that the result reads like the source.
    if (isinstance(x, sympy.Piecewise) and isinstance(y, sympy.Piecewise)
            and len(x.args) == 2 and len(y.args) == 2
            and x.args[1] == (0, True) and y.args[1] == (0, True)):
        (a, c1), (b, c2) = x.args[0], y.args[0]
        if sympy.Not(c1) == c2:
            return sympy.Piecewise((a, c1), (b, True))
        if sympy.Not(c2) == c1:
            return sympy.Piecewise((b, c2), (a, True))
    return x + y


def _mul(x, y):
    # a comparison times a value (CasADi's 0/1 logic) reads better as a Piecewise of the value
    if _is_bool(x) and not _is_bool(y):
        return _if_else_zero(x, y)
    if _is_bool(y) and not _is_bool(x):
        return _if_else_zero(y, x)
    return _num(x) * _num(y)


def _fmod(x, y):
    # C fmod truncates towards zero: fmod(x, y) = x - y trunc(x/y); SymPy's Mod floors instead.
    q = x / y
    return x - y * sympy.sign(q) * sympy.floor(sympy.Abs(q))


def _copysign(x, y):
    return sympy.Piecewise((sympy.Abs(x), y >= 0), (-sympy.Abs(x), True))


def _op_table():
    n = lambda f: (lambda x: f(_num(x)))             # noqa: E731  unary, numeric argument
    b = lambda f: (lambda x, y: f(_num(x), _num(y)))  # noqa: E731  binary, numeric arguments
    table = {
        "OP_ASSIGN": (1, lambda x: x),
        "OP_ADD": (2, b(_add)),
        "OP_SUB": (2, b(lambda x, y: x - y)),
        "OP_MUL": (2, _mul),
        "OP_DIV": (2, b(lambda x, y: x / y)),
        "OP_NEG": (1, n(lambda x: -x)),
        "OP_EXP": (1, n(sympy.exp)),
        "OP_LOG": (1, n(sympy.log)),
        "OP_POW": (2, b(lambda x, y: x ** y)),
        "OP_CONSTPOW": (2, b(lambda x, y: x ** y)),
        "OP_SQRT": (1, n(sympy.sqrt)),
        "OP_SQ": (1, n(lambda x: x ** 2)),
        "OP_TWICE": (1, n(lambda x: 2 * x)),
        "OP_SIN": (1, n(sympy.sin)),
        "OP_COS": (1, n(sympy.cos)),
        "OP_TAN": (1, n(sympy.tan)),
        "OP_ASIN": (1, n(sympy.asin)),
        "OP_ACOS": (1, n(sympy.acos)),
        "OP_ATAN": (1, n(sympy.atan)),
        "OP_LT": (2, b(sympy.Lt)),
        "OP_LE": (2, b(sympy.Le)),
        "OP_EQ": (2, b(sympy.Eq)),
        "OP_NE": (2, b(sympy.Ne)),
        "OP_NOT": (1, lambda x: sympy.Not(_cond(x))),
        "OP_AND": (2, lambda x, y: sympy.And(_cond(x), _cond(y))),
        "OP_OR": (2, lambda x, y: sympy.Or(_cond(x), _cond(y))),
        "OP_FLOOR": (1, n(sympy.floor)),
        "OP_CEIL": (1, n(sympy.ceiling)),
        "OP_FMOD": (2, b(_fmod)),
        "OP_FABS": (1, n(sympy.Abs)),
        "OP_SIGN": (1, n(sympy.sign)),
        "OP_COPYSIGN": (2, b(_copysign)),
        "OP_IF_ELSE_ZERO": (2, lambda c, x: _if_else_zero(c, _num(x))),
        "OP_ERF": (1, n(sympy.erf)),
        "OP_ERFINV": (1, n(sympy.erfinv)),
        "OP_FMIN": (2, b(sympy.Min)),
        "OP_FMAX": (2, b(sympy.Max)),
        "OP_INV": (1, n(lambda x: 1 / x)),
        "OP_SINH": (1, n(sympy.sinh)),
        "OP_COSH": (1, n(sympy.cosh)),
        "OP_TANH": (1, n(sympy.tanh)),
        "OP_ASINH": (1, n(sympy.asinh)),
        "OP_ACOSH": (1, n(sympy.acosh)),
        "OP_ATANH": (1, n(sympy.atanh)),
        "OP_ATAN2": (2, b(sympy.atan2)),  # casadi.atan2(y, x), same argument order as SymPy
        "OP_LOG1P": (1, n(lambda x: sympy.log(1 + x))),
        "OP_EXPM1": (1, n(lambda x: sympy.exp(x) - 1)),
        "OP_HYPOT": (2, b(lambda x, y: sympy.sqrt(x ** 2 + y ** 2))),
    }
    # Only opcodes this CasADi build defines.
    return {getattr(ca, name): (name,) + spec for name, spec in table.items() if hasattr(ca, name)}


_OPS = _op_table()
_OP_NAMES = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}


def _constant(value, rational):
    """CasADi constant -> SymPy number: exact integers become Integer, others Float (or Rational)."""
    v = float(value)
    if math.isnan(v):
        return sympy.nan
    if math.isinf(v):
        return sympy.oo if v > 0 else -sympy.oo
    if v.is_integer():
        return sympy.Integer(int(v))
    if rational:
        fr = Fraction(v).limit_denominator(1000)
        if float(fr) == v:
            return sympy.Rational(fr.numerator, fr.denominator)
    return sympy.Float(v)


def _make_symbol(name, symbols, assumptions):
    if symbols and name in symbols:
        return sympy.sympify(symbols[name])
    return sympy.Symbol(name, **(assumptions or {}))


def _input_symbols(f, symbols, assumptions):
    """SymPy symbol for every input nonzero of ``f``: ``sym[i][k]``, named after the SX symbols."""
    out, seen = [], {}
    for i in range(f.n_in()):
        xi = f.sx_in(i)
        row = []
        for k in range(xi.nnz()):
            el = xi.nz[k]
            name = el.name() if el.is_symbolic() else f"{f.name_in(i)}_{k}"
            if name in seen and seen[name] != (i, k):
                raise ValueError(
                    f"to_sympy: two different CasADi symbols are both named {name!r}; "
                    "rename one so that the SymPy view is unambiguous")
            seen[name] = (i, k)
            row.append(_make_symbol(name, symbols, assumptions))
        out.append(row)
    return out


def _walk(f, symbols, assumptions, rational):
    """Translate an SX Function; returns a list of SymPy outputs (scalar or Matrix)."""
    inputs = _input_symbols(f, symbols, assumptions)
    work = {}
    outs = []
    for i in range(f.n_out()):
        sp_ = f.sparsity_out(i)
        outs.append([sympy.Integer(0)] * (sp_.size1() * sp_.size2()))
    out_nz = [f.sparsity_out(i).find() for i in range(f.n_out())]  # column-major linear indices

    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        if op == ca.OP_INPUT:
            i, nz = f.instruction_input(k)
            work[f.instruction_output(k)[0]] = inputs[i][nz]
        elif op == ca.OP_OUTPUT:
            i, nz = f.instruction_output(k)
            outs[i][out_nz[i][nz]] = _num(work[f.instruction_input(k)[0]])
        elif op == ca.OP_CONST:
            work[f.instruction_output(k)[0]] = _constant(f.instruction_constant(k), rational)
        elif op in _OPS:
            name, nargs, fn = _OPS[op]
            args = [work[j] for j in f.instruction_input(k)[:nargs]]
            work[f.instruction_output(k)[0]] = fn(*args)
        else:
            raise NotImplementedError(
                f"to_sympy: CasADi operation {_OP_NAMES.get(op, op)} has no SymPy translation")

    result = []
    for i, vals in enumerate(outs):
        sp_ = f.sparsity_out(i)
        n1, n2 = sp_.size1(), sp_.size2()
        if (n1, n2) == (1, 1):
            result.append(vals[0])
        else:
            # casadi stores column-major: linear index = col*n1 + row
            result.append(sympy.Matrix(n1, n2, lambda r, c: vals[c * n1 + r]))
    return result


def _finish(e, simplify):
    if not simplify:
        return e
    if isinstance(e, sympy.MatrixBase):
        return e.applyfunc(sympy.simplify)
    return sympy.simplify(e)


def to_sympy(expr_or_function, symbols=None, *, assumptions=None, rational=False, simplify=False):
    """Translate a CasADi expression or Function to SymPy by walking its instructions.

    Each instruction ``k`` of the (SX) Function, ``w[out] = OP(w[in0], w[in1])``, becomes the
    SymPy operation of the same meaning: ``OP_SIN -> sin``, ``OP_ATAN2(y, x) -> atan2(y, x)``,
    ``OP_FABS -> Abs``, ``OP_SIGN -> sign``, comparisons -> relationals, ``OP_IF_ELSE_ZERO(c, x)
    -> Piecewise((x, c), (0, True))`` (and ``casadi.if_else(c, a, b)`` comes back as
    ``Piecewise((a, c), (b, True))``), ``OP_CONSTPOW``/``OP_POW -> x**y``.

    Parameters
    ----------
    expr_or_function : casadi.SX, casadi.MX or casadi.Function
        An SX (or MX) expression, scalar or matrix, or an SX or MX Function. MX is expanded to SX
        first, which fails for operations that have no SX form; the elements of an MX symbol
        ``X`` are named ``X_0, X_1, ...``.
    symbols : dict[str, sympy.Expr], optional
        SymPy object to use for the CasADi symbol of that name, e.g.
        ``{"T": sympy.Symbol("T", positive=True)}``. Other symbols are created by name.
    assumptions : dict, optional
        SymPy assumptions for the symbols created by name, e.g. ``{"real": True}``. Default: none,
        so ``sympy.Symbol("u")`` typed elsewhere is the same symbol.
    rational : bool
        Write non-integer constants that are exactly a fraction with denominator <= 1000 (to double
        precision) as ``sympy.Rational``; otherwise they are ``sympy.Float``. Integer-valued
        constants are always ``sympy.Integer``.
    simplify : bool
        Apply ``sympy.simplify`` to the result (default False: the graph is translated as is).

    Returns
    -------
    sympy.Expr or sympy.Matrix or dict[str, sympy.Expr | sympy.Matrix]
        For an expression: a scalar for a 1x1 expression, otherwise a ``Matrix`` of the same shape
        with structural zeros as ``0``. For a Function: a dict ``{f.name_out(i): output}``, always
        (also for one output), with input symbols named after the SX symbols of ``f.sx_in(i)``
        (for an MX Function, CasADi names the elements ``<input name>_<k>``).

    Examples
    --------
    >>> import casadi as ca
    >>> x, y = ca.SX.sym("x"), ca.SX.sym("y")
    >>> to_sympy(ca.sin(x) * y + x**2)
    x**2 + y*sin(x)
    """
    if isinstance(expr_or_function, ca.Function):
        f = expr_or_function
        if not f.is_a("SXFunction"):
            try:
                f = f.expand()
            except RuntimeError as err:
                raise NotImplementedError(
                    f"to_sympy: Function {f.name()!r} cannot be expanded to SX: {err}") from err
        outs = _walk(f, symbols, assumptions, rational)
        return {f.name_out(i): _finish(o, simplify) for i, o in enumerate(outs)}

    expr = expr_or_function
    if isinstance(expr, (int, float)):
        expr = ca.SX(expr)
    if isinstance(expr, ca.DM):
        expr = ca.SX(expr)
    if isinstance(expr, ca.MX):
        syms = ca.symvar(expr)
        g = ca.Function("to_sympy", syms, [expr], [x.name() for x in syms], ["o0"])
        return to_sympy(g, symbols, assumptions=assumptions, rational=rational,
                        simplify=simplify)["o0"]
    if not isinstance(expr, ca.SX):
        raise TypeError(f"to_sympy: expected casadi.SX or casadi.Function, got {type(expr).__name__}")
    f = ca.Function("to_sympy", ca.symvar(expr), [expr])
    return _finish(_walk(f, symbols, assumptions, rational)[0], simplify)


# --------------------------------------------------------------------------------------------------
# Printing
# --------------------------------------------------------------------------------------------------

def to_casadi(expr, values):
    """A SymPy expression evaluated on CasADi expressions (the inverse of :func:`to_sympy`).

    ``values`` maps the name of each free symbol of ``expr`` to the CasADi expression (or number)
    that replaces it; the expression is evaluated by ``sympy.lambdify`` onto CasADi arithmetic
    (``math`` functions map to CasADi's overloads; ``sign``, ``Piecewise`` and ``And``/``Or``/``Not``
    to ``casadi.sign``, nested ``casadi.if_else`` and ``casadi.logic_*``, so that the Piecewise
    of a translated ``if_else`` comes back), so a law derived in SymPy (e.g. a backstepping
    control) is simulated, differentiated and code-generated as CasADi without being typed twice.

    Parameters
    ----------
    expr : sympy.Expr
    values : dict of str to casadi.SX or float

    Returns
    -------
    casadi.SX

    Raises
    ------
    gnc_sym.errors.ModelError
        A free symbol of ``expr`` has no value (named).

    Examples
    --------
    >>> import casadi as ca, sympy as sp
    >>> x = ca.SX.sym("x")
    >>> e = to_casadi(sp.sin(sp.Symbol("a")) ** 2 + 1, {"a": x})
    >>> float(ca.Function("f", [x], [e])(0.5))  # sin(0.5)^2 + 1
    1.2298488470659301
    """
    from .errors import ModelError

    free = sorted(expr.free_symbols, key=lambda s: s.name)
    missing = [s.name for s in free if s.name not in values]
    if missing:
        raise ModelError(f"to_casadi: no CasADi value for symbol(s) {', '.join(missing)} in {expr}")
    fn = sympy.lambdify(free, expr, modules=[_CASADI_FUNCS, "math"], printer=_casadi_printer())
    return ca.SX(fn(*[values[s.name] for s in free]))


def _casadi_printer():
    """The lambdify printer of :func:`to_casadi`: lambdify's own (the names of ``_CASADI_FUNCS`` as
    calls), but ``sign``, ``Piecewise`` and the
    logic operators as CasADi calls (Python's ``x if c else y``, ``and``, ``copysign`` would ask a
    CasADi symbol for its truth value)."""
    from sympy.printing.lambdarepr import LambdaPrinter    # lambdify's own default printer

    class _CasadiPrinter(LambdaPrinter):
        def _print_sign(self, e):
            return f"sign({self._print(e.args[0])})"

        def _print_Piecewise(self, e):
            out = None
            for val, cond in reversed(e.args):
                if out is None:
                    # the last branch: taken when no earlier condition holds (NaN if none is True)
                    out = self._print(val) if cond == sympy.true else (
                        f"if_else({self._print(cond)}, {self._print(val)}, nan)")
                else:
                    out = f"if_else({self._print(cond)}, {self._print(val)}, {out})"
            return out

        def _print_And(self, e):
            return self._logic("logic_and", e.args)

        def _print_Or(self, e):
            return self._logic("logic_or", e.args)

        def _print_Not(self, e):
            return f"logic_not({self._print(e.args[0])})"

        def _logic(self, fn, args):
            out = self._print(args[0])
            for a in args[1:]:
                out = f"{fn}({out}, {self._print(a)})"
            return out

    return _CasadiPrinter({"fully_qualified_modules": False, "inline": True,
                           "allow_unknown_functions": True,
                           "user_functions": {k: k for k in _CASADI_FUNCS}})


#: SymPy function names -> CasADi functions for :func:`to_casadi` (``math``'s would turn a CasADi
#: symbol into NaN).
_CASADI_FUNCS = {n: getattr(ca, n) for n in (
    "sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "asinh", "acosh",
    "atanh", "exp", "log", "sqrt", "floor", "ceil", "sign", "fmin", "fmax", "erf")}
_CASADI_FUNCS.update({"Abs": ca.fabs, "fabs": ca.fabs, "abs": ca.fabs, "Min": ca.fmin,
                      "Max": ca.fmax, "amin": ca.fmin, "amax": ca.fmax, "if_else": ca.if_else,
                      "logic_and": ca.logic_and, "logic_or": ca.logic_or,
                      "logic_not": ca.logic_not, "nan": float("nan")})


_GREEK = ("alpha", "beta", "gamma", "delta", "epsilon", "zeta", "eta", "theta", "iota", "kappa",
          "lambda", "mu", "nu", "xi", "pi", "rho", "sigma", "tau", "upsilon", "phi", "chi", "psi",
          "omega", "Gamma", "Delta", "Theta", "Lambda", "Xi", "Pi", "Sigma", "Phi", "Psi", "Omega")
_GREEK_SET = set(_GREEK)


def _latex_word(w):
    """(before, after) of one ``_``-separated piece: a subscript that follows goes between them."""
    if w in _GREEK_SET:
        return "\\" + w, ""
    for g in sorted(_GREEK, key=len, reverse=True):       # C_Ddelta -> D with subscript delta
        if len(w) == len(g) + 1 and w.endswith(g) and w[0].isalpha():
            return f"{w[0]}_{{\\{g}", "}"
    head = w.rstrip("0123456789")
    if head and head != w:                                 # k1 -> k_{1}, alpha0 -> alpha_{0}
        b, a = _latex_word(head)
        return f"{b}{a}_{{{w[len(head):]}", "}"
    return w, ""


def latex_name(name):
    """LaTeX of a model name, read as the textbooks write it.

    ``_`` opens a subscript of the piece before it, nested (``C_Ddelta_e`` -> :math:`C_{D_{\\delta_{e}}}`,
    ``C_Lalpha`` -> :math:`C_{L_{\\alpha}}`); a Greek letter's name is the letter
    (``omega_n`` -> :math:`\\omega_{n}`), also after one letter (``Ddelta`` -> :math:`D_{\\delta}`);
    trailing digits are a subscript (``k1`` -> :math:`k_{1}`). SymPy's own printer reads
    ``C_Ddelta_e`` as C with the subscripts "Ddelta" and "e" side by side.

    >>> latex_name("C_Ddelta_e"), latex_name("omega_n"), latex_name("k1"), latex_name("h_ref")
    ('C_{D_{\\\\delta_{e}}}', '\\\\omega_{n}', 'k_{1}', 'h_{ref}')
    """
    parts = name.split("_")
    if not all(parts):                                     # "_x", "a__b": not a textbook name
        return sympy.latex(sympy.Symbol(name))
    out = ""
    for p in reversed(parts):                              # innermost subscript first
        b, a = _latex_word(p)
        out = f"{b}_{{{out}}}{a}" if out else b + a
    return out


class SSA(sympy.Function):
    r"""The smallest signed angle as a SymPy function, for display:
    :math:`\operatorname{ssa}(x) = x - 2\pi \lfloor (x + \pi) / (2\pi) \rfloor`, in [−π, π)
    ([F21] eq. 2.236; :func:`gnc_sym.kinematics.ssa`). Prints as ``ssa(x)`` and
    :math:`\operatorname{ssa}(x)`; evaluates numerically through that floor form."""

    nargs = 1

    def _latex(self, printer):
        return r"\operatorname{ssa}\left(%s\right)" % printer._print(self.args[0])

    def _sympystr(self, printer):
        return "ssa(%s)" % printer._print(self.args[0])

    def _eval_rewrite_as_floor(self, x, **kwargs):
        return x - 2 * sympy.pi * sympy.floor((x + sympy.pi) / (2 * sympy.pi))

    def _eval_evalf(self, prec):
        return self.rewrite(sympy.floor)._eval_evalf(prec)


def _ssa_argument(F):
    """``a`` when ``F`` is ``floor(a/(2π) + 1/2)`` (the floor of :func:`gnc_sym.kinematics.ssa` as
    the graph translation writes it, in floats), with near-integer coefficients made exact."""
    arg = F.args[0]
    if not isinstance(arg, sympy.Add):
        return None
    half = [t for t in arg.args if t.is_Number and abs(float(t) - 0.5) < 1e-12]
    if len(half) != 1:
        return None
    a = sympy.expand((arg - half[0]) * 2 * math.pi)
    coeffs = a.as_coefficients_dict()
    if not coeffs or any(not c.is_Number or abs(float(c) - round(float(c))) > 1e-9
                         or round(float(c)) == 0 for c in coeffs.values()):
        return None
    return sympy.Add(*[int(round(float(c))) * t for t, c in coeffs.items()])


def fold_ssa(expr, n_check=8, seed=0):
    r"""``expr`` with every :math:`a - 2\pi\lfloor a/(2\pi) + 1/2\rfloor` written as
    :class:`SSA` ``(a)``, the smallest signed angle it is (display only: a student reads
    :math:`\operatorname{ssa}(\psi - \psi_d)`, not the floor). The rewrite is checked at
    ``n_check`` random points; where it does not hold, or ``expr`` has no such floor, ``expr`` is
    returned unchanged.

    >>> import casadi as ca
    >>> from gnc_sym.kinematics import ssa
    >>> psi, psi_d, Kp = ca.SX.sym("psi"), ca.SX.sym("psi_d"), ca.SX.sym("Kp")
    >>> fold_ssa(to_sympy(-Kp * ssa(psi - psi_d)))
    -Kp*ssa(psi - psi_d)
    """
    if not isinstance(expr, sympy.Basic) or not expr.has(sympy.floor):
        return expr
    out = expr
    for F in sorted(expr.atoms(sympy.floor), key=sympy.default_sort_key):
        a = _ssa_argument(F)
        if a is not None:
            out = out.subs(F, (a - SSA(a)) / (2 * math.pi))
    if out == expr or out.has(sympy.floor):
        return expr
    # the 2π of the floor over the 2π it was divided by: a float 1.0 that was not in expr
    new = out.atoms(sympy.Float) - expr.atoms(sympy.Float)
    out = out.xreplace({f: sympy.Integer(round(float(f))) for f in new
                        if abs(float(f) - round(float(f))) < 1e-12})
    import random

    rng = random.Random(seed)
    syms = sorted(expr.free_symbols, key=lambda v: v.name)
    try:
        f, g = (sympy.lambdify(syms, e, "math") for e in (expr, out.rewrite(sympy.floor)))
        for _ in range(n_check):
            pt = [rng.uniform(-4.0, 4.0) for _ in syms]
            x, y = complex(f(*pt)), complex(g(*pt))
            if abs(x - y) > 1e-9 * max(1.0, abs(x)):
                return expr
    except (TypeError, ValueError, ZeroDivisionError, OverflowError, NameError):
        return expr    # not checkable at numbers (matrices, special functions): leave it as it is
    return out


def latex(expr, names=None, **kwargs):
    """LaTeX of a SymPy (or CasADi, translated first) expression, its symbols by :func:`latex_name`.

    A thin wrapper of ``sympy.latex`` whose ``symbol_names`` default to :func:`latex_name` of every
    free symbol (so ``C_Ddelta_e`` prints as :math:`C_{D_{\\delta_{e}}}`, where SymPy alone sets the
    subscripts "Ddelta" and "e" side by side); ``names`` ({Symbol: LaTeX}) overrides some of them.

    Parameters
    ----------
    expr : sympy.Basic or casadi.SX
    names : dict, optional
        LaTeX of chosen symbols, taking precedence over :func:`latex_name`.
    **kwargs
        Passed to :func:`sympy.latex`.

    Returns
    -------
    str
    """
    if isinstance(expr, (ca.SX, ca.Function)):
        expr = to_sympy(expr)
    expr = fold_ssa(sympy.sympify(expr))
    symbol_names = {s: latex_name(s.name) for s in getattr(expr, "free_symbols", ())
                    if isinstance(s, sympy.Symbol)}
    symbol_names.update(kwargs.pop("symbol_names", {}) or {})
    symbol_names.update(names or {})
    return sympy.latex(expr, symbol_names=symbol_names, **kwargs)


def sympy_str(expr):
    """String that ``sympy.sympify`` parses back to the same expression (the JSON contract form).

    ``sympify(sympy_str(e)) == e`` for expressions in plain symbols (symbols created with
    assumptions come back without them, as the string cannot carry them).

    Parameters
    ----------
    expr : sympy.Basic or casadi.SX

    Returns
    -------
    str
        ``sympy.sstr(expr)``, e.g. ``"u*theta - w"``.
    """
    if isinstance(expr, ca.SX):
        expr = to_sympy(expr)
    return sympy.sstr(sympy.sympify(expr))


# --------------------------------------------------------------------------------------------------
# Small-angle reduction
# --------------------------------------------------------------------------------------------------

def _resolve(item, free, symbols=None):
    """A user's variable (str, sympy.Symbol, casadi symbol) -> the SymPy symbol in the expression."""
    if isinstance(item, (ca.SX, ca.MX)):
        item = item.name()
    if isinstance(item, str):
        for s in free:
            if s.name == item:
                return s
        if symbols and item in symbols:
            return sympy.sympify(symbols[item])
        return sympy.Symbol(item)
    item = sympy.sympify(item)
    if isinstance(item, sympy.Symbol) and item not in free:
        for s in free:
            if s.name == item.name:
                return s
    return item


def _taylor_eps(e, eps, order):
    """sum_{k<=order} e^(k)(0) eps^k / k!, expanded."""
    terms, d = [], e
    for k in range(order + 1):
        terms.append(sympy.expand(d.subs(eps, 0)) / math.factorial(k) * eps ** k)
        d = sympy.diff(d, eps)
    return sympy.expand(sympy.Add(*terms))


def _leading_dropped(e, eps, order, max_extra=4):
    """The lowest-order nonzero Taylor term above ``order`` (eps set to 1), or 0 if none found."""
    d = e
    for _ in range(order + 1):
        d = sympy.diff(d, eps)
    for k in range(order + 1, order + 1 + max_extra):
        c = sympy.expand(d.subs(eps, 0))
        if c != 0:
            return sympy.expand(c / math.factorial(k))
        d = sympy.diff(d, eps)
    return sympy.Integer(0)


def _small_series(fn, a, order):
    s = sympy.series(fn(a), a, 0, order + 1).removeO()
    return sympy.sstr(s)


def small_angle(expr, angles, zero=(), order=1, *, subs=None, negligible=(), symbols=None,
                return_info=False, record=None, name=None):
    """Reduce an expression to first (or ``order``-th) order in small angles.

    The small angles ``a_i`` are scaled by a bookkeeping parameter, ``a_i -> eps a_i``, and the
    expression is replaced by its Taylor polynomial in ``eps`` up to ``eps**order``: a proper
    multivariate Taylor expansion about ``a = 0``, so e.g. ``sin(phi) cos(theta) -> phi`` and
    ``cos(phi) cos(theta) -> 1`` at first order. Variables in ``zero`` are set to 0 and ``subs`` is
    applied before the expansion; terms of the result that are listed as ``negligible`` are
    dropped afterwards. Every step is reported as a human-readable assumption.

    Examples (exam P1 1b, P2 2a; [F21] Ch. 2 kinematics, ERRATA 15):

    .. math::
        \\begin{aligned}
        \\dot E &= u \\sin\\psi\\cos\\theta + v(\\cos\\psi\\cos\\phi + \\sin\\phi\\sin\\theta\\sin\\psi)
            + w(\\sin\\theta\\sin\\psi\\cos\\phi - \\cos\\psi\\sin\\phi)
            &&\\to U\\psi \\quad (\\text{small } \\phi, \\theta, \\psi;\\ v = w = 0;\\ u = U) \\\\
        \\dot\\psi &= q \\sin\\phi/\\cos\\theta + r \\cos\\phi/\\cos\\theta
            &&\\to r \\quad (\\text{small } \\phi, \\theta;\\ q = 0) \\\\
        \\dot h &= u \\sin\\theta - v \\sin\\phi\\cos\\theta - w \\cos\\phi\\cos\\theta
            &&\\to u\\theta - v\\phi - w \\quad (\\text{small } \\phi, \\theta) \\\\
            & &&\\to u\\theta - w \\quad (\\text{and } v = 0, \\text{ or } \\texttt{negligible=[v]}:
            \\ v\\phi \\approx 0)
        \\end{aligned}

    Parameters
    ----------
    expr : sympy.Expr, sympy.Matrix or casadi.SX
        CasADi expressions are translated with :func:`to_sympy` (with ``symbols``) first.
    angles : sequence of str, sympy.Symbol or casadi.SX
        The small variables (matched by name against the expression's symbols).
    zero : sequence
        Variables set to zero.
    order : int
        Order of the expansion in the small angles (default 1).
    subs : dict, optional
        Further substitutions applied before the expansion, e.g. ``{"u": U}``; keys may be names.
    negligible : sequence
        Terms to neglect in the reduced expression. A symbol ``v`` drops every term that is ``v``
        times a small angle (e.g. ``-v phi``); a product such as ``r*phi`` drops every term divisible
        by it. Each dropped term is reported ("phi*v ≈ 0 (dropped -phi*v)").
    symbols : dict, optional
        Passed to :func:`to_sympy` for CasADi input.
    return_info : bool
        Also return a dict with the structured assumptions.

    Returns
    -------
    reduced : sympy.Expr or sympy.Matrix
        The reduced expression, expanded.
    assumptions : list[str]
        In this order: one ``"v = 0"`` per zeroed variable, one ``"u = U"`` per substitution, one
        ``"phi small: sin(phi) ≈ phi, cos(phi) ≈ 1"`` per small angle, one
        ``"terms of order >= 2 in (phi, theta) dropped, leading: ..."`` if any such term was
        nonzero, and one ``"<product> ≈ 0 (dropped <term>)"`` per negligible term dropped.
    info : dict
        Only if ``return_info``: ``zero``, ``subs``, ``angles`` (SymPy symbols), ``higher_order``
        (the leading dropped Taylor term, summed over entries for a Matrix), ``negligible_dropped``
        (list of dropped terms) and ``first_order`` (the Taylor polynomial before ``negligible``).

    Other Parameters
    ----------------
    record : gnc_sym.derivation.Derivation, optional
        If given, the reduction is written to it: the expression, one step per assumption
        (zeroed variable, substitution), the expansion in the small angles with the leading
        term it drops, and one step per neglected term. The return values are unchanged.
    name : str, optional
        Left-hand side of the recorded equations (e.g. ``"E_dot"``).
    """
    source = expr if isinstance(expr, ca.SX) and symbols is None else None
    if isinstance(expr, (ca.SX, ca.MX)):
        expr = to_sympy(expr, symbols)
    expr = sympy.sympify(expr)
    free = expr.free_symbols
    angs = [_resolve(a, free, symbols) for a in angles]
    zs = [_resolve(z, free, symbols) for z in zero]
    sub = {_resolve(k, free, symbols): sympy.sympify(v) for k, v in (subs or {}).items()}
    negl = [_resolve(n, free, symbols) for n in negligible]
    for a in angs:
        if not isinstance(a, sympy.Symbol):
            raise ValueError(f"small_angle: small variable {a!r} is not a symbol")
    if order < 1:
        raise ValueError(f"small_angle: order must be >= 1 (got {order})")

    eps = sympy.Dummy("eps")
    angset = set(angs)

    def reduce_one(e):
        e = e.subs({z: 0 for z in zs})
        if sub:
            e = e.subs(sub)
        e_eps = e.subs({a: eps * a for a in angs}, simultaneous=True)
        poly = _taylor_eps(e_eps, eps, order)
        first = sympy.expand(poly.subs(eps, 1))
        high = _leading_dropped(e_eps, eps, order).subs(eps, 1)
        kept, dropped = [], []
        for term in sympy.Add.make_args(first):
            drop = False
            if term.free_symbols & angset:
                for n in negl:
                    if isinstance(n, sympy.Symbol):
                        drop = n in term.free_symbols and n not in angset
                    else:
                        drop = sympy.denom(sympy.cancel(term / n)) == 1
                    if drop:
                        break
            (dropped if drop else kept).append(term)
        return sympy.Add(*kept), first, high, dropped

    if isinstance(expr, sympy.MatrixBase):
        parts = [[reduce_one(expr[i, j]) for j in range(expr.cols)] for i in range(expr.rows)]
        reduced = sympy.Matrix([[p[0] for p in row] for row in parts])
        first = sympy.Matrix([[p[1] for p in row] for row in parts])
        highs = [p[2] for row in parts for p in row if p[2] != 0]
        dropped = [t for row in parts for p in row for t in p[3]]
        high = sympy.Add(*highs)
    else:
        reduced, first, high, dropped = reduce_one(expr)

    text = [f"{sympy.sstr(z)} = 0" for z in zs]
    text += [f"{sympy.sstr(k)} = {sympy.sstr(v)}" for k, v in sub.items()]
    for a in angs:
        text.append(f"{a} small: sin({a}) ≈ {_small_series(sympy.sin, a, order)}, "
                    f"cos({a}) ≈ {_small_series(sympy.cos, a, order)}")
    if high != 0:
        names = ", ".join(str(a) for a in angs)
        text.append(f"terms of order >= {order + 1} in ({names}) dropped, "
                    f"leading: {sympy.sstr(high)}")
    for t in dropped:
        _, mono = t.as_coeff_Mul()
        text.append(f"{sympy.sstr(mono)} ≈ 0 (dropped {sympy.sstr(t)})")

    if record is not None:
        _record_small_angle(record, name, expr, zs, sub, angs, order, first, high, dropped,
                            reduced, source)
    if return_info:
        info = {"zero": zs, "subs": sub, "angles": angs, "higher_order": high,
                "negligible_dropped": dropped, "first_order": first}
        return reduced, text, info
    return reduced, text


def _record_small_angle(record, name, expr, zs, sub, angs, order, first, high, dropped, reduced,
                        source=None):
    """The steps of :func:`small_angle` (see its ``record`` argument); ``source`` the CasADi
    expression ``expr`` was read from (the first step is checked against it)."""
    from .derivation import eq

    lhs = name or "f"
    cur = expr
    if source is not None:
        record.add(f"Start from the model's {lhs}", eq(lhs, cur), "SymPy view of the CasADi model",
                   follows="model", model=source)
    else:
        record.add(f"Start from the model's {lhs}", eq(lhs, cur), "SymPy view of the CasADi model")
    for z in zs:
        cur = cur.subs(z, 0)
        record.add(f"Assume {z} = 0", eq(lhs, cur), f"assumption: {z} = 0", follows="substitution",
                   subs={z: 0})
    for k, v in sub.items():
        cur = cur.subs(k, v)
        record.add(f"Assume {k} = {v}", eq(lhs, cur), f"assumption: {k} = {v}",
                   follows="substitution", subs={k: v})
    names = ", ".join(str(a) for a in angs)
    why = "; ".join(f"sin({a}) ≈ {_small_series(sympy.sin, a, order)}, cos({a}) ≈ "
                    f"{_small_series(sympy.cos, a, order)}" for a in angs)
    drop = f"; drops terms of order >= {order + 1}, leading {sympy.sstr(high)}" if high != 0 else ""
    record.add(f"Expand to order {order} in the small angles {names}", eq(lhs, first),
               f"small angles: {why}{drop}", follows="series", small=angs, order=order)
    cur = first
    for t in dropped:
        _, mono = t.as_coeff_Mul()
        cur = cur.subs(mono, 0)
        record.add(f"Neglect the product {sympy.sstr(mono)}", eq(lhs, cur),
                   f"assumption: {sympy.sstr(mono)} ≈ 0 (drops {sympy.sstr(t)})",
                   follows="substitution", subs={mono: 0})
    diff = sympy.simplify(sympy.sympify(cur) - sympy.sympify(reduced))
    if (any(e != 0 for e in diff) if isinstance(diff, sympy.MatrixBase) else diff != 0):
        record.add("Collect the reduced expression", eq(lhs, reduced), "algebra",
                   follows="simplify")
