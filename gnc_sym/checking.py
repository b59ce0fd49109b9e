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

import casadi as ca
import numpy as np
import sympy

from .errors import ParameterError
from .model import check_value
from .symbolic import sympy_str, to_sympy

__all__ = ["FUNCTIONS", "param_symbols", "operating_point", "select", "subsystem",
           "linearisation", "parse_expression", "parse_matrix", "fit_shape", "parse_given",
           "compare", "check_linearisation"]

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
    x0, u0 = np.asarray(x0, float), np.asarray(u0, float)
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

_BINOPS = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b,
           ast.Mult: lambda a, b: a * b, ast.Div: lambda a, b: a / b,
           ast.Pow: lambda a, b: a ** b}


def _node(n, symbols, name):
    """An ast node -> SymPy, refusing everything outside the whitelist (no eval)."""
    if isinstance(n, ast.Constant) and isinstance(n.value, (int, float)) \
            and not isinstance(n.value, bool):
        v = n.value
        return sympy.Integer(v) if isinstance(v, int) else sympy.Rational(repr(v))
    if isinstance(n, ast.Name):
        if n.id in symbols:
            return symbols[n.id]
        if n.id in _CONSTANTS:
            return _CONSTANTS[n.id]
        raise ParameterError(name, f"unknown symbol '{n.id}' (the model's symbols: "
                                   f"{', '.join(symbols)}; and pi)")
    if isinstance(n, ast.BinOp) and type(n.op) in _BINOPS:
        return _BINOPS[type(n.op)](_node(n.left, symbols, name), _node(n.right, symbols, name))
    if isinstance(n, ast.UnaryOp) and isinstance(n.op, (ast.USub, ast.UAdd)):
        v = _node(n.operand, symbols, name)
        return -v if isinstance(n.op, ast.USub) else v
    if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and not n.keywords:
        fn = FUNCTIONS.get(n.func.id)
        if fn is None:
            raise ParameterError(name, f"unknown function '{n.func.id}' (allowed: "
                                       f"{', '.join(sorted(FUNCTIONS))})")
        try:
            return fn(*[_node(a, symbols, name) for a in n.args])
        except TypeError:
            raise ParameterError(name, f"wrong number of arguments to '{n.func.id}'") from None
    what = type(n).__name__
    raise ParameterError(name, f"cannot be parsed: '{what}' is not allowed in a matrix entry "
                               "(numbers, + - * / ^, the model's symbols and "
                               f"{', '.join(sorted(FUNCTIONS))} only)")


def _ast(text, name):
    src = str(text).strip().replace("^", "**")
    if not src:
        raise ParameterError(name, "is empty")
    if len(src) > 20000:
        raise ParameterError(name, "is too long (more than 20000 characters)")
    if ";" in src and src.startswith("[") and src.endswith("]") and "[" not in src[1:-1]:
        # MATLAB style [a, b; c, d]
        src = "[" + ",".join(f"[{row}]" for row in src[1:-1].split(";")) + "]"
    try:
        return ast.parse(src, mode="eval").body
    except SyntaxError as e:
        raise ParameterError(name, f"cannot be parsed ({e.msg})", str(text)) from None


def parse_expression(text, symbols, name="expression"):
    """One entry written by hand -> SymPy expression in ``symbols`` (dict name -> Symbol)."""
    return _node(_ast(text, name), symbols, name)


def parse_matrix(text, symbols, name="matrix"):
    """A hand-worked matrix -> :class:`sympy.Matrix`.

    Accepts nested lists ``[[a, b], [c, d]]`` (rows), a flat list ``[a, b, c]`` (a column vector,
    as b = [0; 0; K/T] is written), MATLAB rows ``[a, b; c, d]`` or a single entry. Entries as in
    :func:`parse_expression`. Raises :class:`ParameterError` naming ``name`` for text that does not
    parse, an unknown symbol or function, or rows of different lengths.
    """
    tree = _ast(text, name)
    if isinstance(tree, (ast.List, ast.Tuple)):
        items = tree.elts
        if not items:
            raise ParameterError(name, "is an empty matrix")
        nested = [isinstance(e, (ast.List, ast.Tuple)) for e in items]
        if all(nested):
            rows = [[_node(e, symbols, name) for e in r.elts] for r in items]
            lens = {len(r) for r in rows}
            if len(lens) != 1 or 0 in lens:
                raise ParameterError(name, "has rows of different lengths",
                                     [len(r) for r in rows])
            return sympy.Matrix(rows)
        if any(nested):
            raise ParameterError(name, "mixes rows and entries (write [[..],[..]] or [a, b, c])")
        return sympy.Matrix([[_node(e, symbols, name)] for e in items])
    return sympy.Matrix([[_node(tree, symbols, name)]])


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


def _differs(g, m, point, tol=1e-9):
    a, b = _value(g, point), _value(m, point)
    if a is None or b is None:
        return None
    return abs(a - b) > tol * (1 + abs(a) + abs(b))


def _sym_equal(g, m, n_check=20, seed=1):
    d = sympy.simplify(g - m)
    if d == 0:
        return True
    # SymPy could not show it is zero: decide at points of the domains
    syms = (g.free_symbols | m.free_symbols)
    for k, pt in enumerate(_points(syms, n_random=n_check, seed=seed)):
        res = _differs(g, m, pt)
        if res:
            return False
    return True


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
        Tolerance of numeric entries: |given − model| <= atol + rtol |model|.

    Returns
    -------
    dict
        ``{"equal", "entries": [{"matrix", "row", "col", "given", "model", "equal"}],
        "counterexample"}`` (the ``check`` contract); symbolic entries carry SymPy strings,
        numeric ones numbers; ``counterexample`` is ``{"point": {param: value}, "entries": [...]}``
        at which every differing symbolic entry (or the first ones) disagree, else None.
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
                    entries.append({"matrix": name, "row": i, "col": j, "given": gv.real,
                                    "model": mv, "equal": ok})
                    continue
                m = sympy.sympify(model_sym(name, i, j))
                ok = bool(_sym_equal(g, m))
                entries.append({"matrix": name, "row": i, "col": j, "given": sympy_str(g),
                                "model": sympy_str(m), "equal": ok})
                if not ok:
                    sym_bad.append((name, i, j, g, m))
    counter = _counterexample(sym_bad) if sym_bad else None
    return {"equal": all(e["equal"] for e in entries), "entries": entries,
            "counterexample": counter}


def _counterexample(bad):
    syms = set()
    for *_ij, g, m in bad:
        syms |= g.free_symbols | m.free_symbols
    first_any = None
    for pt in _points(syms):
        flags = [_differs(g, m, pt) for *_ij, g, m in bad]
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
