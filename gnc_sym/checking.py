"""Linearise a model at a named operating point, and check a hand-worked linearisation against it.

- :func:`operating_point`: x0, u0 by name (unnamed entries zero) or as full vectors, checked.
- :func:`linearisation`: A = ∂f/∂x, B = ∂f/∂u, C = ∂h/∂x, D = ∂h/∂u at (x0, u0) (exact Jacobians,
  CasADi AD), optionally for a subsystem (chosen and ordered states and inputs) and optionally
  *symbolic*: parameters not given a number stay SymPy symbols (the SymPy view is translated from
  the CasADi Jacobian, :func:`gnc_sym.symbolic.to_sympy`, never typed twice).
- :func:`parse_matrix`: a matrix written by hand, ``"[[0,U,0],[0,0,1],[0,0,-1/T]]"``, parsed
  *safely*: the text is read by Python's ``ast`` parser and only numbers, + − * / ** ^, unary signs,
  the model's own symbols, ``pi`` and a whitelist of functions (sin, cos, tan, asin, acos, atan,
  atan2, sinh, cosh, tanh, exp, log, sqrt, Abs/abs, sign) are turned into SymPy; anything else (an
  attribute, a subscript, an unknown name, a keyword argument) is refused by name. Nothing is
  evaluated by ``eval``.
- :func:`check_linearisation`: entry-by-entry comparison. An entry written with symbols is
  compared by SymPy equivalence (``simplify(given − model) == 0``, confirmed at random points of
  the parameters' domains when SymPy cannot simplify); an entry that is a plain number is compared
  with the model's value at the parameter values, |given − model| <= atol + rtol |model|
  (defaults rtol = 1e-6, atol = 1e-9). For a symbolic difference a parameter point where the two
  disagree is searched (small integers and simple fractions first, then random points in the
  domains) and returned as the counterexample.

The operating point is always numeric; symbols of states and inputs written in a hand-worked entry
mean their values at the operating point.
"""
from __future__ import annotations

import ast
import math
import random
import re

import casadi as ca
import numpy as np
import sympy

from .errors import ParameterError
from .model import check_value
from .symbolic import sympy_str, to_sympy

__all__ = ["FUNCTIONS", "param_symbols", "operating_point", "select", "subsystem",
           "linearisation", "parse_expression", "parse_matrix", "fit_shape", "parse_given",
           "compare", "check_linearisation", "LIMITS", "VERDICTS"]

#: Functions a hand-worked matrix may call (name -> SymPy function).
FUNCTIONS = {"sin": sympy.sin, "cos": sympy.cos, "tan": sympy.tan, "asin": sympy.asin,
             "acos": sympy.acos, "atan": sympy.atan, "atan2": sympy.atan2, "sinh": sympy.sinh,
             "cosh": sympy.cosh, "tanh": sympy.tanh, "exp": sympy.exp, "log": sympy.log,
             "sqrt": sympy.sqrt, "Abs": sympy.Abs, "abs": sympy.Abs, "sign": sympy.sign}
_CONSTANTS = {"pi": sympy.pi}
_ASSUME = {"positive": {"positive": True}, "nonnegative": {"nonnegative": True},
           "nonzero": {"nonzero": True, "real": True}, "real": {"real": True}}


# ------------------------------------------------------------------------------------------------
# operating point, subsystem, linearisation
# ------------------------------------------------------------------------------------------------

def param_symbols(model):
    """SymPy symbols of a model's parameters, states and inputs, with the parameters' domains as
    assumptions (``positive``, ``nonnegative``, ``nonzero``, ``real``); dict name -> Symbol."""
    out = {v.name: sympy.Symbol(v.name, real=True) for v in model.states + model.inputs}
    out.update({v.name: sympy.Symbol(v.name, **_ASSUME[v.domain]) for v in model.params})
    return out


def _vector(kind, names, values):
    try:
        v = np.asarray(values, dtype=float).ravel()
    except (TypeError, ValueError):
        raise ParameterError(kind, "must be a list of numbers", values) from None
    if v.size != len(names):
        raise ParameterError(kind, f"must have {len(names)} entries ({', '.join(names)})",
                             f"{v.size} entries")
    if not np.all(np.isfinite(v)):
        raise ParameterError(kind, "must have finite entries")
    return v


def operating_point(model, at=None, x0=None, u0=None):
    """(x0, u0) as full vectors in model order.

    ``at`` (dict name -> value) names states and inputs, the others are zero; ``x0``/``u0`` give
    full vectors (their lengths must be the model's state/input counts), to which ``at`` is then
    applied. Unknown names, wrong lengths and non-numbers raise :class:`ParameterError`.
    """
    xs, us = model.state_names, model.input_names
    x = np.zeros(len(xs)) if x0 is None else _vector("x0", xs, x0)
    u = np.zeros(len(us)) if u0 is None else _vector("u0", us, u0)
    for k, val in (at or {}).items():
        val = check_value(k, val, "real")   # a finite number, or ParameterError naming it
        if k in xs:
            x[xs.index(k)] = val
        elif k in us:
            u[us.index(k)] = val
        else:
            raise ParameterError(k, f"is not a state or input of model '{model.name}' (states: "
                                    f"{', '.join(xs)}; inputs: {', '.join(us) or 'none'})")
    return x, u


def select(model, states=None, inputs=None):
    """Indices of a subsystem: ``states``/``inputs`` (lists of names, in the wanted order).

    Default all, in model order. Unknown or repeated names raise :class:`ParameterError`.
    """
    out = []
    for kind, names, want in (("states", model.state_names, states),
                              ("inputs", model.input_names, inputs)):
        want = list(names) if want is None else list(want)
        for n in want:
            if n not in names:
                article = "an" if kind == "inputs" else "a"
                raise ParameterError(kind, f"'{n}' is not {article} {kind[:-1]} of model "
                                           f"'{model.name}' (known: {', '.join(names) or 'none'})")
        if len(set(want)) != len(want):
            raise ParameterError(kind, "names a variable twice", ",".join(want))
        out.append([names.index(n) for n in want])
    return out


def subsystem(model, states=None, inputs=None, outputs=None):
    """Validated names of a subsystem: (states, inputs, outputs), in the wanted order.

    Defaults: every state and input; every declared output (for a model without declared outputs,
    y = x: the chosen states). Unknown or repeated names raise :class:`ParameterError`.
    """
    ix, iu = select(model, states, inputs)
    _rows, ynames = _out_rows(model, ix, outputs)
    return ([model.state_names[i] for i in ix], [model.input_names[i] for i in iu], ynames)


def _jacobians(model):
    A, B, C, D = model.jacobians()
    if not model.outputs:
        nx, nu = len(model.states), len(model.inputs)
        C, D = ca.SX(ca.DM.eye(nx)), ca.SX(nx, nu)
    return {"A": A, "B": B, "C": C, "D": D}


def _subsystem(M, name, ix, iu, out_rows):
    rows = ix if name in ("A", "B") else out_rows
    cols = ix if name in ("A", "C") else iu
    return M[np.ix_(np.asarray(rows, dtype=int), np.asarray(cols, dtype=int))]


def _out_rows(model, ix, outputs=None):
    """Output rows of the subsystem: the named ``outputs`` (default every declared output; for a
    model without declared outputs, y = x and the default is the chosen states)."""
    names = list(model.output_names) if model.outputs else list(model.state_names)
    if outputs is None:
        if model.outputs:
            return list(range(len(names))), names
        return list(ix), [model.state_names[i] for i in ix]
    outputs = list(outputs)
    for n in outputs:
        if n not in names:
            what = "output" if model.outputs else "output (a state: the model declares none)"
            raise ParameterError("outputs", f"'{n}' is not an {what} of model '{model.name}' "
                                            f"(known: {', '.join(names)})")
    if len(set(outputs)) != len(outputs):
        raise ParameterError("outputs", "names an output twice", ",".join(outputs))
    return [names.index(n) for n in outputs], outputs


def linearisation(model, x0, u0, p=None, states=None, inputs=None, symbolic=False,
                  numeric_params=None, simplify=True, outputs=None, record=None):
    """A, B, C, D of ``model`` at (x0, u0), exact (AD): ẋ ≈ A δx + B δu, y ≈ C δx + D δu.

    Parameters
    ----------
    model : gnc_sym.model.Model
    x0, u0 : array_like
        Full operating point in model order (see :func:`operating_point`).
    p : dict, optional
        Parameter overrides (defaults otherwise), checked against their domains.
    states, inputs : list of str, optional
        Subsystem: rows/columns of A, B, C, D in this order (default: all). Without declared
        outputs, C = I and D = 0 over the chosen states.
    outputs : list of str, optional
        Rows of C and D, in this order (default: all outputs; for a model without declared outputs
        any states, default the chosen ones).
    symbolic : bool
        Return SymPy matrices in which the parameters stay symbols, except those named in
        ``numeric_params`` (dict name -> value), substituted as numbers.
    simplify : bool
        ``sympy.simplify`` each symbolic entry (small entries only).
    record : gnc_sym.derivation.Derivation, optional
        Every Jacobian entry that is not zero is written to it, symbolic and at the operating
        point (:func:`gnc_sym.derivation.record_linearisation`, of the whole model).

    Returns
    -------
    dict
        ``states``, ``inputs``, ``outputs`` (names), ``A``, ``B``, ``C``, ``D`` (numpy arrays, or
        SymPy matrices when symbolic), ``poles`` (eigenvalues of the numeric A, always at the
        parameter values), ``params`` (dict of the values used), ``x0``, ``u0`` (dicts by name).
    """
    ix, iu = select(model, states, inputs)
    x0 = _vector("x0", model.state_names, x0)
    u0 = _vector("u0", model.input_names, u0)
    pv = model.param_values(p)
    rows, ynames = _out_rows(model, ix, outputs)
    J = _jacobians(model)
    fn = ca.Function("lin", [model.x, model.u, model.p], [J[k] for k in "ABCD"])
    num = {k: np.array(ca.DM(v), dtype=float).reshape(J[k].shape)
           for k, v in zip("ABCD", fn(x0, u0, pv))}
    num = {k: _subsystem(num[k], k, ix, iu, rows) for k in num}
    rn = {"A": [model.state_names[i] for i in ix], "C": ynames}
    rn["B"], rn["D"] = rn["A"], ynames
    cn = {"A": rn["A"], "C": rn["A"], "B": [model.input_names[i] for i in iu]}
    cn["D"] = cn["B"]
    for k in "ABCD":
        bad = np.argwhere(~np.isfinite(num[k]))
        if bad.size:
            i, j = bad[0]
            raise ParameterError("operating point", f"model '{model.name}' has no finite "
                                 f"linearisation there: {k}[{rn[k][i]}, {cn[k][j]}] = "
                                 f"{num[k][i, j]} (choose --at values where the model is "
                                 "defined, or --trim)")
    if record is not None:
        from .derivation import record_linearisation

        full = {k: np.array(ca.DM(v), dtype=float).reshape(J[k].shape)
                for k, v in zip("ABCD", fn(x0, u0, pv))}
        keys = "ABCD" if model.outputs else "AB"
        record_linearisation(record, model, {k: J[k] for k in keys}, x0, u0, pv, full,
                             model.output_names)
    out = {"states": [model.state_names[i] for i in ix],
           "inputs": [model.input_names[i] for i in iu], "outputs": ynames,
           "x0": dict(zip(model.state_names, x0.tolist())),
           "u0": dict(zip(model.input_names, u0.tolist())),
           "params": dict(zip(model.param_names, pv.tolist())),
           "poles": np.linalg.eigvals(num["A"]) if num["A"].size else np.zeros(0)}
    if not symbolic:
        out.update(num)
        return out
    syms = param_symbols(model)
    Js = _substituted(model, J, x0, u0, numeric_params or {})
    for k, M in Js.items():
        r = ix if k in "AB" else rows
        c = ix if k in "AC" else iu
        out[k] = sympy.Matrix(len(r), len(c),
                              lambda i, j: _to_sym(M[r[int(i)], c[int(j)]], syms, simplify))
    return out


def _substituted(model, J, x0, u0, numeric_params):
    """SX Jacobians with x0, u0 and the numeric parameters substituted."""
    keys = [model.sym(k) for k in numeric_params]
    vals = [model.var(k).check(v) for k, v in numeric_params.items()]
    old = ca.vertcat(model.x, model.u, *keys)
    new = ca.vertcat(ca.DM(x0), ca.DM(u0), ca.DM(vals) if vals else ca.DM(0, 1))
    return {k: ca.substitute(M, old, new) for k, M in J.items()}


def _to_sym(e, syms, simplify):
    s = to_sympy(e, symbols=syms, rational=True)
    if simplify and sympy.count_ops(s) <= 60:
        s = sympy.simplify(s)
    return s


# ------------------------------------------------------------------------------------------------
# parsing hand-worked matrices
# ------------------------------------------------------------------------------------------------

#: Bounds of a hand-worked entry, checked before SymPy evaluates anything: characters of the
#: whole text, digits of an integer literal, nesting depth (parentheses and calls; a chain
#: a + b + c ... counts once), nodes of one entry, and the magnitude of a numeric exponent of
#: an expression (a number's power, 10**-300, is bounded by the floating-point range instead).
LIMITS = {"length": 20000, "digits": 40, "depth": 40, "nodes": 2000, "exponent": 64}
#: Largest magnitude (bits of a numerator or denominator) a number built while parsing may reach.
_MAX_BITS = 1100


class _Ctx:
    """Where an entry is (for messages) and the symbols it may use."""

    def __init__(self, symbols, name, where=""):
        self.symbols, self.name, self.where = symbols, name, where

    def error(self, rule, value=None):
        return ParameterError(self.name, f"{self.where}: {rule}" if self.where else rule, value)


def _chain(n, ops):
    """Operands and operators of a left-nested chain a ∘ b ∘ c ... (∘ in ``ops``), iteratively:
    a 60-term sum is 60 operands, not 60 levels of recursion."""
    items = []
    while isinstance(n, ast.BinOp) and type(n.op) in ops:
        items.append((type(n.op), n.right))
        n = n.left
    items.reverse()
    return n, items


def _check_number(v, ctx):
    """A number built while parsing must stay representable: finite and within ~1e330."""
    if v.is_Number:
        if v in (sympy.nan, sympy.oo, -sympy.oo, sympy.zoo) or not v.is_finite:
            raise ctx.error("is not a finite number")
        if isinstance(v, sympy.Rational) and \
                max(abs(int(v.p)).bit_length(), int(v.q).bit_length()) > _MAX_BITS:
            raise ctx.error("has a number beyond the floating-point range (about 1e308)")
    elif v.has(sympy.zoo, sympy.nan, sympy.oo):
        raise ctx.error("is not finite (a division by zero or an infinity)")
    return v


def _pow(base, exp, ctx):
    if exp.is_Number:
        # a symbol's power is bounded by LIMITS["exponent"]; a number's by the float range
        lim = LIMITS["exponent"] if not base.is_Number else 4096
        if abs(exp) > lim:
            raise ctx.error(f"has an exponent of magnitude > {lim}", str(exp))
        if base.is_Number and base != 0 and exp.is_Rational:
            # |base|**exp within the float range, decided from logarithms before it is computed
            mag = float(exp) * (math.log(abs(int(base.p))) - math.log(int(base.q))) \
                if isinstance(base, sympy.Rational) else float(exp) * math.log(abs(float(base)))
            if abs(mag) > 760:
                raise ctx.error("has a power beyond the floating-point range (about 1e308)")
    elif exp.is_number:
        raise ctx.error("has a numeric exponent that is not a plain number; write it as one")
    elif base.is_Number and abs(base) > 1e6:
        raise ctx.error("has a large number raised to a symbolic power; use exp(...)")
    return base ** exp


def _node(n, symbols, name, ctx=None):
    """An ast node -> SymPy, refusing everything outside the whitelist (no eval).

    Chains of + − and of * / are folded iteratively; every number built is checked to be finite
    and representable, and every numeric exponent to be at most ``LIMITS["exponent"]`` in
    magnitude, *before* SymPy evaluates the power (``9**9**9`` is refused, not computed).
    """
    ctx = ctx or _Ctx(symbols, name)
    if isinstance(n, ast.BinOp) and isinstance(n.op, (ast.Add, ast.Sub, ast.Mult, ast.Div)):
        ops = (ast.Add, ast.Sub) if isinstance(n.op, (ast.Add, ast.Sub)) else (ast.Mult, ast.Div)
        first, rest = _chain(n, ops)
        acc = _node(first, symbols, name, ctx)
        terms = [acc]
        for op, right in rest:
            r = _node(right, symbols, name, ctx)
            if op is ast.Sub:
                r = -r
            elif op is ast.Div:
                if r == 0:
                    raise ctx.error("divides by zero")
                r = 1 / r
            terms.append(r)
        out = sympy.Add(*terms) if ops[0] is ast.Add else sympy.Mul(*terms)
        return _check_number(out, ctx)
    if isinstance(n, ast.Constant) and isinstance(n.value, (int, float)) \
            and not isinstance(n.value, bool):
        v = n.value
        if isinstance(v, int):
            if len(str(abs(v))) > LIMITS["digits"]:
                raise ctx.error(f"has an integer literal longer than {LIMITS['digits']} digits")
            return sympy.Integer(v)
        if not math.isfinite(v):
            raise ctx.error("is not a finite number (a literal beyond about 1e308)")
        return sympy.Rational(repr(v))
    if isinstance(n, ast.Name):
        if n.id in symbols:
            return symbols[n.id]
        if n.id in _CONSTANTS:
            return _CONSTANTS[n.id]
        raise ctx.error(f"unknown symbol '{n.id}' (the model's symbols: "
                        f"{', '.join(symbols)}; and pi)")
    if isinstance(n, ast.BinOp) and isinstance(n.op, ast.Pow):
        base = _node(n.left, symbols, name, ctx)
        exp = _node(n.right, symbols, name, ctx)
        return _check_number(_pow(base, exp, ctx), ctx)
    if isinstance(n, ast.UnaryOp) and isinstance(n.op, (ast.USub, ast.UAdd)):
        v = _node(n.operand, symbols, name, ctx)
        return -v if isinstance(n.op, ast.USub) else v
    if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and not n.keywords:
        fn = FUNCTIONS.get(n.func.id)
        if fn is None:
            raise ctx.error(f"unknown function '{n.func.id}' (allowed: "
                            f"{', '.join(sorted(FUNCTIONS))})")
        try:
            return _check_number(fn(*[_node(a, symbols, name, ctx) for a in n.args]), ctx)
        except TypeError:
            raise ctx.error(f"wrong number of arguments to '{n.func.id}'") from None
    what = type(n).__name__
    raise ctx.error(f"cannot be parsed: '{what}' is not allowed in a matrix entry "
                    "(numbers, + - * / ^, the model's symbols and "
                    f"{', '.join(sorted(FUNCTIONS))} only)")


def _family(op):
    return 0 if isinstance(op, (ast.Add, ast.Sub)) else 1 if isinstance(op, (ast.Mult, ast.Div)) \
        else id(type(op))


def _measure(tree, name):
    """Nesting depth and node count of the tree, iteratively (no recursion on deep input);
    a chain a + b + c ... or a * b * c ... is one level, as :func:`_node` folds it."""
    stack, nodes = [(tree, 0)], 0
    while stack:
        n, d = stack.pop()
        nodes += 1
        if d > LIMITS["depth"]:
            raise ParameterError(name, f"is nested too deeply (more than {LIMITS['depth']} "
                                       "levels of parentheses or calls)")
        for c in ast.iter_child_nodes(n):
            same = (isinstance(n, ast.BinOp) and isinstance(c, ast.BinOp) and c is n.left
                    and _family(c.op) == _family(n.op))
            stack.append((c, d if same or isinstance(c, (ast.operator, ast.unaryop, ast.expr_context))
                          else d + 1))
    return nodes


def _ast(text, name):
    src = str(text).strip().replace("^", "**")
    if not src:
        raise ParameterError(name, "is empty")
    if len(src) > LIMITS["length"]:
        raise ParameterError(name, f"is too long (more than {LIMITS['length']} characters)")
    if re.search(r",\s*(\]|\)|;|$)", src):
        raise ParameterError(name, "has a trailing comma (an entry is missing)", str(text))
    if ";" in src and src.startswith("[") and src.endswith("]") and "[" not in src[1:-1]:
        # MATLAB style [a, b; c, d]
        src = "[" + ",".join(f"[{row}]" for row in src[1:-1].split(";")) + "]"
    try:
        tree = ast.parse(src, mode="eval").body
    except (SyntaxError, RecursionError, MemoryError) as e:
        msg = getattr(e, "msg", None) or "nested too deeply"
        raise ParameterError(name, f"cannot be parsed ({msg})", str(text)) from None
    _measure(tree, name)
    return tree


def _entry(n, symbols, name, where):
    if _measure(n, name) > LIMITS["nodes"]:
        raise ParameterError(name, f"{where}: is too large (more than {LIMITS['nodes']} terms)")
    return _node(n, symbols, name, _Ctx(symbols, name, where))


def parse_expression(text, symbols, name="expression"):
    """One entry written by hand -> SymPy expression in ``symbols`` (dict name -> Symbol).

    Bounded before anything is evaluated (:data:`LIMITS`): the text's length, integer literals'
    digits, nesting depth, the entry's node count and numeric exponents' magnitude; a number that
    is not finite (``1e999``) or leaves the floating-point range is refused. Every refusal is a
    :class:`ParameterError` naming ``name``.
    """
    return _entry(_ast(text, name), symbols, name, "")


def parse_matrix(text, symbols, name="matrix"):
    """A hand-worked matrix -> :class:`sympy.Matrix`.

    Accepts nested lists ``[[a, b], [c, d]]`` (rows), a flat list ``[a, b, c]`` (a column vector,
    as b = [0; 0; K/T] is written), MATLAB rows ``[a, b; c, d]`` or a single entry. Entries as in
    :func:`parse_expression`. Raises :class:`ParameterError` naming ``name`` (and the entry, as
    ``entry (i, j)``) for text that does not parse, a trailing comma, an unknown symbol or
    function, a number that is not finite, a bound of :data:`LIMITS` exceeded, or rows of
    different lengths.
    """
    tree = _ast(text, name)
    if isinstance(tree, (ast.List, ast.Tuple)):
        items = tree.elts
        if not items:
            raise ParameterError(name, "is an empty matrix")
        nested = [isinstance(e, (ast.List, ast.Tuple)) for e in items]
        if all(nested):
            rows = [[_entry(e, symbols, name, f"entry ({i}, {j})") for j, e in enumerate(r.elts)]
                    for i, r in enumerate(items)]
            lens = {len(r) for r in rows}
            if len(lens) != 1 or 0 in lens:
                raise ParameterError(name, "has rows of different lengths",
                                     [len(r) for r in rows])
            return sympy.Matrix(rows)
        if any(nested):
            raise ParameterError(name, "mixes rows and entries (write [[..],[..]] or [a, b, c])")
        return sympy.Matrix([[_entry(e, symbols, name, f"entry ({i}, 0)")]
                             for i, e in enumerate(items)])
    return sympy.Matrix([[_entry(tree, symbols, name, "entry (0, 0)")]])


def fit_shape(name, G, shape, row_names, col_names):
    """``G`` in the model's ``shape``; a column given for a one-row matrix is transposed.

    Raises :class:`ParameterError` naming the matrix, both shapes and the row/column names.
    """
    r, c = shape
    if G.shape == (r, c):
        return G
    if G.cols == 1 and (1, G.rows) == (r, c):
        return G.T
    raise ParameterError(name, f"must be {r}x{c} (rows {', '.join(row_names) or '-'}; columns "
                               f"{', '.join(col_names) or '-'})", f"{G.rows}x{G.cols}")


# ------------------------------------------------------------------------------------------------
# comparison
# ------------------------------------------------------------------------------------------------

_NICE = {"positive": [2, 3, sympy.Rational(1, 2), 5, 7, sympy.Rational(3, 2), 11],
         "nonnegative": [2, 3, sympy.Rational(1, 2), 5, 0, 7],
         "nonzero": [2, -3, sympy.Rational(1, 2), 5, -7, sympy.Rational(-3, 2)],
         "real": [1, -2, sympy.Rational(1, 2), 3, -sympy.Rational(3, 2), 5, 0]}


def _domain(sym):
    if sym.is_positive:
        return "positive"
    if sym.is_nonnegative:
        return "nonnegative"
    if sym.is_nonzero:
        return "nonzero"
    return "real"


def _random_value(dom, rng):
    mag = math.exp(rng.uniform(math.log(0.1), math.log(10.0)))
    if dom in ("positive", "nonnegative"):
        return mag
    return mag if rng.random() < 0.5 else -mag


def _points(symbols, n_random=200, seed=0):
    """Parameter points: small integers and simple fractions first, then random in the domains."""
    symbols = sorted(symbols, key=lambda s: s.name)
    n_nice = max(len(v) for v in _NICE.values())
    for k in range(n_nice):
        yield {s: _NICE[_domain(s)][(k + 2 * i) % len(_NICE[_domain(s)])]
               for i, s in enumerate(symbols)}
    rng = random.Random(seed)
    for _ in range(n_random):
        yield {s: sympy.Float(_random_value(_domain(s), rng)) for s in symbols}


def _value(e, point):
    try:
        v = complex(sympy.N(e.subs(point)))
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    if not (math.isfinite(v.real) and math.isfinite(v.imag)):
        return None
    return v


def _differs(g, m, point, rtol, atol):
    """|g − m| > atol + rtol |m| at ``point`` (the rule of the verdict); None where one is undefined."""
    a, b = _value(g, point), _value(m, point)
    if a is None or b is None:
        return None
    return abs(a - b) > atol + rtol * abs(b)


def _rel_gap(a, b, atol):
    """|a − b| / max(|b|, atol): the gap relative to the model's value (absolute near zero)."""
    d = abs(a - b)
    return 0.0 if d == 0 else d / max(abs(b), atol, 1e-300)


#: The three verdicts of an entry: identical as expressions (SymPy shows the difference is 0);
#: equal within rtol/atol at the points tried (numbers, or symbols SymPy could not prove equal);
#: different.
VERDICTS = ("identical", "within_tolerance", "different")


def _sym_verdict(g, m, rtol, atol, n_check=20, seed=1):
    """(verdict, largest relative gap, points tried) of a symbolic entry against the model's.

    "identical" when ``simplify(g − m) == 0`` (then gap 0 and no points are needed); otherwise the
    two are evaluated at the parameter points of :func:`_points` and are "within_tolerance" when
    |g − m| <= atol + rtol |m| at every point where both are finite, and both are finite at more
    points than those where only one of them is (an entry undefined wherever the model is defined
    but at one point is not shown equal by that point), else "different".
    """
    d = sympy.simplify(g - m)
    if d == 0:
        return "identical", 0.0, 0
    syms = (g.free_symbols | m.free_symbols)
    gap, n, one_sided = 0.0, 0, 0
    for pt in _points(syms, n_random=n_check, seed=seed):
        a, b = _value(g, pt), _value(m, pt)
        if a is None or b is None:
            one_sided += (a is None) != (b is None)
            continue
        n += 1
        gap = max(gap, _rel_gap(a, b, atol))
        if abs(a - b) > atol + rtol * abs(b):
            return "different", gap, n
    return ("within_tolerance" if n > one_sided else "different"), gap, n


def _jsonable_number(v):
    v = complex(v)
    return v.real if abs(v.imag) <= 1e-12 * (1 + abs(v.real)) else [v.real, v.imag]


def compare(given, model_sym, model_num, rtol=1e-6, atol=1e-9):
    """Entry-by-entry comparison of hand-worked matrices with a model's.

    Parameters
    ----------
    given : dict name -> sympy.Matrix
        The hand-worked matrices, already in the model's shapes, with every number the model
        holds numeric (operating point, set parameters) substituted.
    model_sym : callable (name, row, col) -> sympy.Expr
        The model's symbolic entry (parameters as symbols); called only for symbolic entries.
    model_num : dict name -> numpy.ndarray
        The model's numeric matrices at the parameter values.
    rtol, atol : float
        Tolerance: |given − model| <= atol + rtol |model| (numeric entries at the parameter
        values; symbolic entries SymPy cannot prove identical, at each parameter point tried).

    Returns
    -------
    dict
        ``{"equal", "entries": [{"matrix", "row", "col", "given", "model", "equal", "verdict",
        "max_rel_gap", "points"}], "counterexample", "verdict", "max_rel_gap", "points", "rtol",
        "atol"}`` (the ``check`` contract). ``verdict`` says what was shown: ``"identical"``
        (SymPy equivalence: simplify(given − model) = 0, or the same number), ``"within_tolerance"``
        (equal within rtol/atol at ``points`` points, the largest relative gap
        |given − model| / max(|model|, atol) being ``max_rel_gap``), or ``"different"``; the
        top-level verdict is the weakest of the entries'. ``equal`` is True unless an entry is
        different. Symbolic entries carry SymPy strings, numeric ones numbers;
        ``counterexample`` is ``{"point": {param: value}, "entries": [...]}`` at which every
        differing symbolic entry (or the first ones) disagree, else None.
    """
    entries, sym_bad = [], []
    for name, G in given.items():
        Mn = model_num[name]
        for i in range(G.rows):
            for j in range(G.cols):
                g = G[i, j]
                if not g.free_symbols:
                    gv = _value(g, {})
                    if gv is None or abs(gv.imag) > 0:
                        raise ParameterError(name, f"entry ({i}, {j}) is not a finite real number",
                                             str(g))
                    mv = float(Mn[i, j])
                    ok = bool(abs(gv.real - mv) <= atol + rtol * abs(mv))
                    gap = _rel_gap(gv.real, mv, atol)
                    verdict = "identical" if gv.real == mv else \
                        "within_tolerance" if ok else "different"
                    entries.append({"matrix": name, "row": i, "col": j, "given": gv.real,
                                    "model": mv, "equal": ok, "verdict": verdict,
                                    "max_rel_gap": gap, "points": 1})
                    continue
                m = sympy.sympify(model_sym(name, i, j))
                verdict, gap, npts = _sym_verdict(g, m, rtol, atol)
                ok = verdict != "different"
                entries.append({"matrix": name, "row": i, "col": j, "given": sympy_str(g),
                                "model": sympy_str(m), "equal": ok, "verdict": verdict,
                                "max_rel_gap": gap, "points": npts})
                if not ok:
                    sym_bad.append((name, i, j, g, m))
    counter = _counterexample(sym_bad, rtol, atol) if sym_bad else None
    rank = {v: k for k, v in enumerate(VERDICTS)}
    overall = max((e["verdict"] for e in entries), key=rank.get, default="identical")
    return {"equal": all(e["equal"] for e in entries), "entries": entries,
            "counterexample": counter, "verdict": overall,
            "max_rel_gap": max((e["max_rel_gap"] for e in entries if e["equal"]), default=0.0),
            "points": max((e["points"] for e in entries), default=0),
            "rtol": float(rtol), "atol": float(atol)}


def _counterexample(bad, rtol, atol):
    syms = set()
    for *_ij, g, m in bad:
        syms |= g.free_symbols | m.free_symbols
    first_any = None
    for pt in _points(syms):
        flags = [_differs(g, m, pt, rtol, atol) for *_ij, g, m in bad]
        if all(flags):
            return _counter_dict(bad, pt)
        if first_any is None and flags and flags[0]:
            first_any = pt
    if first_any is not None:
        return _counter_dict(bad, first_any)
    return None


def _counter_dict(bad, pt):
    point = {s.name: float(v) for s, v in sorted(pt.items(), key=lambda kv: kv[0].name)}
    ents = []
    for name, i, j, g, m in bad:
        a, b = _value(g, pt), _value(m, pt)
        ents.append({"matrix": name, "row": i, "col": j,
                     "given": None if a is None else _jsonable_number(a),
                     "model": None if b is None else _jsonable_number(b)})
    return {"point": point, "entries": ents}


def _shapes(model, states=None, inputs=None, outputs=None):
    ix, iu = select(model, states, inputs)
    orows, ynames = _out_rows(model, ix, outputs)
    sx = [model.state_names[i] for i in ix]
    su = [model.input_names[i] for i in iu]
    return {"A": ((len(ix), len(ix)), sx, sx), "B": ((len(ix), len(iu)), sx, su),
            "C": ((len(orows), len(ix)), ynames, sx), "D": ((len(orows), len(iu)), ynames, su)}


def parse_given(model, given, states=None, inputs=None, outputs=None):
    """Parse and shape-check hand-worked matrices before any computation.

    ``given``: dict name -> text (names among A, B, C, D). Returns dict name -> sympy.Matrix in the
    subsystem's shape, in the model's symbols (:func:`param_symbols`). Raises
    :class:`ParameterError` naming the matrix for an unknown matrix name, text that does not parse,
    an unknown symbol or function, or a shape that does not fit (both shapes named).
    """
    given = dict(given)
    for k in given:
        if k not in ("A", "B", "C", "D"):
            raise ParameterError(k, "is not one of the matrices A, B, C, D")
    if not given:
        raise ParameterError("matrices", "give at least one of --A, --B, --C, --D")
    syms = param_symbols(model)
    shapes = _shapes(model, states, inputs, outputs)
    out = {}
    for k in sorted(given):
        G = given[k]
        if not isinstance(G, sympy.MatrixBase):
            G = parse_matrix(G, syms, k)
        shape, rows, cols = shapes[k]
        out[k] = fit_shape(k, G, shape, rows, cols)
    return out


def check_linearisation(model, given, x0, u0, p=None, states=None, inputs=None, symbolic_fixed=None,
                        rtol=1e-6, atol=1e-9, outputs=None):
    """Check hand-worked A, B, C (and D) against the model's linearisation at (x0, u0).

    Parameters
    ----------
    model : gnc_sym.model.Model
    given : dict name -> str or sympy.Matrix
        ``{"A": "[[0,U,0],[0,0,1],[0,0,-1/T]]", "B": "[0,0,K/T]"}``; names among A, B, C, D
        (parsed by :func:`parse_given`). Symbols of states and inputs mean their values at the
        operating point.
    x0, u0 : array_like
        Operating point (full, model order).
    p : dict, optional
        Parameters given numbers: they are numbers in the model's symbolic form and in the given
        entries alike; the others stay symbols for the symbolic entries (numeric entries are
        compared at the parameter values).
    states, inputs, outputs : list of str, optional
        Subsystem, as in :func:`linearisation` (e.g. ``outputs=["y_e"]`` to check the exam's
        c with y_e = cᵀ x).
    symbolic_fixed : dict, optional
        Parameters held at a number in the symbolic view unless in ``p`` (e.g. ``chi_p = 0``).
    rtol, atol : float
        Tolerance of numeric entries, |given − model| <= atol + rtol |model|.

    Returns
    -------
    dict ``{"check": {"equal", "entries", "counterexample"}}`` (see :func:`compare`): the
    ``check`` contract of ``gnc-sym check``.

    Raises
    ------
    ParameterError
        As :func:`parse_given`, decided before the linearisation is computed.
    """
    parsed = parse_given(model, given, states, inputs, outputs)
    p = dict(p or {})
    fixed = {k: v for k, v in (symbolic_fixed or {}).items() if k not in p}
    pnum = {**fixed, **p}
    lin = linearisation(model, x0, u0, p=pnum, states=states, inputs=inputs, outputs=outputs)
    syms = param_symbols(model)
    xs, us = model.state_names, model.input_names
    point = {syms[n]: sympy.Rational(repr(float(v))) for n, v in zip(xs + us, list(x0) + list(u0))}
    point.update({syms[k]: sympy.Rational(repr(float(model.var(k).check(v))))
                  for k, v in pnum.items()})
    parsed = {k: (G.subs(point) if point else G) for k, G in parsed.items()}
    ix, iu = select(model, states, inputs)
    orows, _ = _out_rows(model, ix, outputs)
    J, cache = {}, {}

    def model_sym(name, i, j):
        if not J:
            J.update(_substituted(model, _jacobians(model), np.asarray(x0, float),
                                  np.asarray(u0, float), pnum))
        key = (name, (ix if name in "AB" else orows)[i], (ix if name in "AC" else iu)[j])
        if key not in cache:
            cache[key] = _to_sym(J[name][key[1], key[2]], syms, True)
        return cache[key]

    return {"check": compare(parsed, model_sym, {k: lin[k] for k in parsed}, rtol=rtol,
                             atol=atol)}
