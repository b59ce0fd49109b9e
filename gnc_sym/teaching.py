"""Teaching: parameter variants drawn from documented ranges, and answers checked with feedback.

Vehicle-independent: nothing here knows an exam. A *key* is the JSON object of the contract
(``{"variant", "params", "answers": {QUESTION: ANSWER}, "points": {QUESTION: N},
"steps": {QUESTION: [...]}}``); an ANSWER is a dict field -> value. An answers file has the same
``"answers"`` shape (a student fills in what they have).

- :func:`draw_parameters`: numbers drawn by a seeded :class:`numpy.random.Generator` from ranges,
  rounded to printable values; a draw the caller's ``accept`` refuses (a
  :class:`~gnc_sym.errors.ParameterError` or :class:`~gnc_sym.errors.DesignError`, the same refusals
  the solver uses) is redrawn.
- :func:`check`: one sub-question against the key. The kind of each field is read from the key's
  value:

  * a number: within :data:`RTOL` relative (|given − key| <= atol + rtol |key|);
  * a matrix or vector (nested / flat list of numbers): entry by entry with the same tolerance,
    each wrong entry named (row, column, 1-based); entries may be written with the variant's
    parameter names (``"[[0, U, 0], ...]"``), which are replaced by their values;
  * an expression (a string such as ``"U*psi"``): SymPy equivalence, and where SymPy cannot decide,
    random points of the symbols' domains; a counterexample point is shown when they differ
    (:func:`gnc_sym.checking.compare`, the comparison of ``gnc-sym check``);
  * ``"YES"``/``"NO"`` or a boolean: the same choice (case-insensitive);
  * a list of names: the same set (order does not matter), missing and extra names named.

  A sub-question scores its points when every field is right, else zero (a missing answer or
  field, or a wrong-shaped one, is zero points with the reason as feedback, never an exception).
- :func:`grade`: every question of the key, weighted by the key's points.
- :func:`load_key`, :func:`load_answers`: read and validate the JSON files (one-line
  :class:`ParameterError` for a malformed file, an unknown question, another variant's key).
"""
from __future__ import annotations

import ast
import json
import math

import numpy as np
import sympy

from .errors import DesignError, ParameterError

__all__ = ["RTOL", "ATOL", "VERDICTS", "draw_parameters", "round_sig", "check", "grade",
           "load_key", "load_answers", "validate_key", "validate_answers"]

#: Stated relative tolerance of numbers and matrix entries (2 %: ERRATA 9 asks a grader to accept
#: the exam's rounded ω_n = 0.47, which puts K_p 1.67 % high).
RTOL = 0.02
#: Absolute tolerance (entries that are zero in the key).
ATOL = 1e-6
#: Verdicts of a graded question.
VERDICTS = ("correct", "wrong", "missing", "invalid")

_YES = {"yes": "YES", "y": "YES", "true": "YES", "no": "NO", "n": "NO", "false": "NO"}


# ------------------------------------------------------------------------------------------------
# variants
# ------------------------------------------------------------------------------------------------

def round_sig(x, digits):
    """``x`` rounded to ``digits`` significant digits (a float that prints as few digits)."""
    if x == 0 or not math.isfinite(x):
        return float(x)
    return float(f"{x:.{digits - 1}e}")


def _draw_one(spec, rng):
    lo, hi = float(spec["range"][0]), float(spec["range"][1])
    step = spec.get("step")
    if step:
        n = int(math.floor((hi - lo) / step + 1e-9))
        v = lo + step * int(rng.integers(0, n + 1))
        return float(round(v, 10)) + 0.0   # + 0.0: no -0.0 in a printed number
    v = float(rng.uniform(lo, hi))
    return min(max(round_sig(v, int(spec.get("digits", 2))), lo), hi)


def draw_parameters(ranges, seed, accept=None, max_draws=200):
    """Draw one parameter set from ``ranges``, redrawing until ``accept`` takes it.

    Parameters
    ----------
    ranges : dict
        name -> ``{"range": (lo, hi), "digits": n}`` (uniform, rounded to n significant digits,
        kept inside [lo, hi]) or ``{"range": (lo, hi), "step": s}`` (uniform on lo, lo + s, ...,
        <= hi). Drawn in the order of the dict.
    seed : int, sequence of int or numpy.random.Generator
        Seed of :func:`numpy.random.default_rng` (or the generator itself); the same seed gives
        the same draw.
    accept : callable, optional
        ``accept(params)`` raises :class:`ParameterError` or :class:`DesignError` for a draw that
        is not well-posed; it is then redrawn (from the same generator).
    max_draws : int
        Give up (a :class:`DesignError`) after this many refused draws.

    Returns
    -------
    (dict, int)
        The accepted parameters (name -> float) and the number of draws that were refused.
    """
    if isinstance(seed, np.random.Generator):
        rng = seed
    else:
        parts = list(seed) if isinstance(seed, (list, tuple)) else [seed]
        if not parts or any(isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0
                            for s in parts):
            raise ParameterError("variant", "must be a non-negative integer", seed)
        rng = np.random.default_rng([int(s) for s in parts])
    last = None
    for refused in range(max_draws):
        params = {name: _draw_one(spec, rng) for name, spec in ranges.items()}
        if accept is None:
            return params, refused
        try:
            accept(params)
        except (ParameterError, DesignError) as e:
            last = e
            continue
        return params, refused
    raise DesignError(f"variant {seed}: no well-posed draw in {max_draws} tries (last: {last})")


# ------------------------------------------------------------------------------------------------
# kinds of answers
# ------------------------------------------------------------------------------------------------

def _is_number(v):
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def _kind(expected):
    """The kind of an answer field from the key's value."""
    if isinstance(expected, bool):
        return "choice"
    if isinstance(expected, str):
        return "choice" if expected.upper() in ("YES", "NO") else "expression"
    if _is_number(expected):
        return "number"
    if isinstance(expected, (list, tuple)):
        if all(isinstance(e, str) for e in expected):
            return "set"
        arr = np.asarray(expected, dtype=float)
        return "matrix" if arr.ndim == 2 else "vector"
    raise ParameterError("key", f"has an answer of unsupported type {type(expected).__name__}")


def _names(text):
    """Identifiers a key's expression uses as symbols (not the functions it calls, not pi)."""
    from .checking import FUNCTIONS

    tree = ast.parse(str(text).replace("^", "**"), mode="eval")
    called = {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call)
              and isinstance(n.func, ast.Name)}
    return sorted({n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
                  - called - set(FUNCTIONS) - {"pi"})


def _text(v):
    """An answer value (number, string, nested list of them) as the text checking.py parses."""
    if isinstance(v, str):
        return v
    if isinstance(v, bool):
        raise ValueError("a boolean is not a number")
    if _is_number(v):
        return repr(float(v))
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_text(e) for e in v) + "]"
    raise ValueError(f"a {type(v).__name__} is not a number, an expression or a list")


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


# ------------------------------------------------------------------------------------------------
# field checks: each returns (ok, feedback)
# ------------------------------------------------------------------------------------------------

def _check_number(field, given, expected, rtol, atol):
    if isinstance(given, bool) or not (_is_number(given) or isinstance(given, str)):
        return False, f"{field}: must be a number (got {type(given).__name__})"
    try:
        g = float(given)
    except ValueError:
        return False, f"{field}: must be a number (got '{given}')"
    if not math.isfinite(g):
        return False, f"{field}: must be a finite number (got {given})"
    e = float(expected)
    if abs(g - e) <= atol + rtol * abs(e):
        return True, f"{field}: correct ({_fmt(g)})"
    return False, (f"{field}: {_fmt(g)} is not within {rtol:.0%} of the expected value "
                   f"{_fmt(e)}")


def _check_matrix(field, given, expected, values, rtol, atol):
    from .checking import compare, parse_matrix

    E = np.asarray(expected, dtype=float)
    vector = E.ndim == 1
    if vector:
        E = E.reshape(-1, 1)
    symbols = {n: sympy.Symbol(n, real=True) for n in values}
    try:
        G = parse_matrix(_text(given), symbols, name=field)
    except (ParameterError, ValueError) as e:
        return False, f"{field}: {e}"
    if vector and G.rows == 1 and G.cols == E.shape[0] and E.shape[0] > 1:
        G = G.T
    if G.shape != E.shape:
        shape = (f"a vector of {E.shape[0]} entries" if vector
                 else f"{E.shape[0]}x{E.shape[1]}")
        return False, f"{field}: must be {shape} (got {G.rows}x{G.cols})"
    G = G.subs({symbols[n]: sympy.Rational(repr(float(v))) for n, v in values.items()})
    try:
        res = compare({field: G}, None, {field: E}, rtol=rtol, atol=atol)
    except ParameterError as e:
        return False, f"{field}: {e}"
    bad = [en for en in res["entries"] if not en["equal"]]
    if not bad:
        return True, f"{field}: correct"

    def where(en):
        if vector:
            return f"entry {en['row'] + 1}"
        return f"entry (row {en['row'] + 1}, column {en['col'] + 1})"
    parts = [f"{where(en)} is {_fmt(en['given'])}, expected {_fmt(en['model'])}" for en in bad[:4]]
    more = f" (and {len(bad) - 4} more)" if len(bad) > 4 else ""
    return False, f"{field}: {'; '.join(parts)}{more}"


def _check_expression(field, given, expected, values, rtol, atol):
    from .checking import compare, parse_expression

    names = _names(expected)
    # a parameter of the variant with a positive value is a positive symbol (U, T, k1, ...): the
    # points at which the answers are compared lie in its domain
    symbols = {n: sympy.Symbol(n, positive=True) if values.get(n, 0) > 0
               else sympy.Symbol(n, real=True) for n in names}
    m = parse_expression(expected, symbols, name=f"key {field}")
    if isinstance(given, bool) or not (isinstance(given, str) or _is_number(given)):
        return False, f"{field}: must be an expression (a string such as '{expected}')"
    try:
        g = parse_expression(_text(given), symbols, name=field)
    except ParameterError as e:
        return False, f"{field}: {e}"
    if m.free_symbols and not g.free_symbols:
        return False, (f"{field}: must be an expression in the symbols "
                       f"{', '.join(sorted(s.name for s in m.free_symbols))} (got the number "
                       f"{given})")
    if not m.free_symbols:   # the key is a number written as an expression
        gv = complex(sympy.N(g.subs({s: 1 for s in g.free_symbols})))
        return _check_number(field, gv.real, float(sympy.N(m)), rtol, atol)
    res = compare({field: sympy.Matrix([[g]])}, lambda *_: m, {field: np.zeros((1, 1))})
    entry = res["entries"][0]
    how = f" ({entry['verdict']})" if entry.get("verdict") else ""
    if entry["equal"]:
        return True, f"{field}: correct{how}"
    msg = f"{field}: {sympy.sstr(g)} is not equivalent to the expected expression"
    ce = res.get("counterexample")
    if ce and ce.get("entries"):
        at = ", ".join(f"{k} = {_fmt(v)}" for k, v in ce["point"].items())
        en = ce["entries"][0]
        msg += f"; at {at} it is {_fmt(en['given'])}, the expected one is {_fmt(en['model'])}"
    return False, msg


def _check_choice(field, given, expected):
    exp = ("YES" if expected else "NO") if isinstance(expected, bool) else expected.upper()
    if isinstance(given, bool):
        g = "YES" if given else "NO"
    elif isinstance(given, str) and given.strip().lower() in _YES:
        g = _YES[given.strip().lower()]
    else:
        return False, f"{field}: must be YES or NO (got {given!r})"
    if g == exp:
        return True, f"{field}: correct ({g})"
    return False, f"{field}: {g} is not the answer"


def _check_set(field, given, expected):
    if isinstance(given, str):
        given = [s for s in (t.strip() for t in given.replace(";", ",").split(",")) if s]
    if not isinstance(given, (list, tuple)) or not all(isinstance(s, str) for s in given):
        return False, f"{field}: must be a list of names"
    g, e = set(given), set(expected)
    if g == e:
        return True, f"{field}: correct"
    parts = []
    if e - g:
        parts.append(f"missing {', '.join(sorted(e - g))}")
    if g - e:
        parts.append(f"not needed: {', '.join(sorted(g - e))}")
    return False, f"{field}: {'; '.join(parts)}"


def _check_field(field, given, expected, values, rtol, atol):
    kind = _kind(expected)
    try:
        if kind == "number":
            return _check_number(field, given, expected, rtol, atol)
        if kind in ("matrix", "vector"):
            return _check_matrix(field, given, expected, values, rtol, atol)
        if kind == "expression":
            return _check_expression(field, given, expected, values, rtol, atol)
        if kind == "choice":
            return _check_choice(field, given, expected)
        return _check_set(field, given, expected)
    except (ParameterError, ValueError, TypeError, ZeroDivisionError, OverflowError) as e:
        return False, f"{field}: cannot be checked ({e})"


# ------------------------------------------------------------------------------------------------
# questions, grades
# ------------------------------------------------------------------------------------------------

def _values(key):
    """The variant's numeric parameters (name -> float): the names a matrix entry may use."""
    return {k: float(v) for k, v in key.get("params", {}).items()
            if _is_number(v) and math.isfinite(float(v))}


def check(question, answer, key, rtol=RTOL, atol=ATOL):
    """Check one sub-question's answer against the key, with feedback.

    Parameters
    ----------
    question : str
        A question of the key (``"1c"``).
    answer : dict or None
        field -> value, as in the key's ``answers[question]``; None (or absent fields) for what
        the student did not answer. A bare value is accepted for a one-field question.
    key : dict
        The key (:func:`load_key`).
    rtol, atol : float
        Tolerance of numbers and numeric matrix entries: :math:`|g - k| \\le a + r |k|`.

    Returns
    -------
    dict
        ``{"question", "points", "max_points", "verdict", "feedback"}``: ``points`` is
        ``max_points`` when every field is right, else 0; ``verdict`` one of :data:`VERDICTS`;
        ``feedback`` names each wrong field (the wrong entry, the counterexample point, the
        missing names).
    """
    if question not in key["answers"]:
        raise ParameterError("question", f"is not in the key (questions: "
                             f"{', '.join(key['answers'])})", question)
    expected = key["answers"][question]
    max_points = key["points"].get(question, 0)
    out = {"question": question, "points": 0, "max_points": max_points}
    if answer is None or answer == {} or answer == "":
        return {**out, "verdict": "missing", "feedback": "no answer (0 points)"}
    if not isinstance(answer, dict):
        if len(expected) == 1:
            answer = {next(iter(expected)): answer}
        else:
            return {**out, "verdict": "invalid",
                    "feedback": f"must be an object with the fields {', '.join(expected)}"}
    values = _values(key)
    msgs, ok_all, missing = [], True, []
    for field, exp in expected.items():
        if field not in answer or answer[field] is None:
            missing.append(field)
            ok_all = False
            continue
        ok, msg = _check_field(field, answer[field], exp, values, rtol, atol)
        ok_all &= ok
        msgs.append(msg)
    extra = sorted(set(answer) - set(expected))
    if extra:
        msgs.append(f"not asked (ignored): {', '.join(extra)}")
    if missing:
        msgs.append(f"missing: {', '.join(missing)}")
    if ok_all:
        verdict, points = "correct", max_points
    else:
        verdict = "missing" if len(missing) == len(expected) else "wrong"
        points = 0
    return {**out, "points": points, "verdict": verdict, "feedback": "; ".join(msgs)}


def grade(key, answers, rtol=RTOL, atol=ATOL):
    """Grade an answers object against the key: every question of the key, in the key's order.

    Returns ``{"variant", "score", "max_score", "questions": [check(...), ...]}`` (the
    ``gnc-sym grade`` contract); ``score`` is the sum of the points, ``max_score`` of the key's.
    """
    given = validate_answers(answers, key)["answers"]
    qs = [check(q, given.get(q), key, rtol=rtol, atol=atol) for q in key["answers"]]
    return {"variant": key["variant"], "score": sum(q["points"] for q in qs),
            "max_score": sum(q["max_points"] for q in qs), "questions": qs}


# ------------------------------------------------------------------------------------------------
# files
# ------------------------------------------------------------------------------------------------

def _read_json(path, what):
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except FileNotFoundError:
        raise ParameterError(what, "file does not exist", str(path)) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ParameterError(what, f"is not valid JSON ({e})", str(path)) from None
    except IsADirectoryError:
        raise ParameterError(what, "must be a JSON file, not a folder", str(path)) from None


def validate_key(key):
    """Check a key object's shape (the contract); returns it. One-line ParameterError naming
    the field otherwise."""
    if not isinstance(key, dict):
        raise ParameterError("key", "must be a JSON object")
    for name, typ in (("variant", int), ("params", dict), ("answers", dict), ("points", dict),
                      ("steps", dict)):
        if name not in key:
            raise ParameterError("key", f"has no '{name}'")
        if not isinstance(key[name], typ) or isinstance(key[name], bool):
            raise ParameterError(f"key {name}", f"must be {'an integer' if typ is int else 'an object'}")
    for q, a in key["answers"].items():
        if not isinstance(a, dict) or not a:
            raise ParameterError(f"key answers {q}", "must be an object field -> value")
        if not _is_number(key["points"].get(q)):
            raise ParameterError(f"key points {q}", "must be a number")
        for f, v in a.items():
            _kind(v)
    return key


def validate_answers(answers, key):
    """Check an answers object against the key: ``{"answers": {QUESTION: ANSWER}}`` with only
    the key's questions, and (when it names one) the key's variant. Returns it."""
    if not isinstance(answers, dict) or not isinstance(answers.get("answers"), dict):
        raise ParameterError("answers", 'must be a JSON object {"answers": {QUESTION: ANSWER}}')
    unknown = [q for q in answers["answers"] if q not in key["answers"]]
    if unknown:
        raise ParameterError("answers", f"question {unknown[0]!r} is not in the key (questions: "
                             f"{', '.join(key['answers'])})")
    v = answers.get("variant")
    if v is not None and v != key["variant"]:
        raise ParameterError("key", f"is the key of variant {key['variant']}, the answers are for "
                             f"variant {v} (use that variant's key.json)")
    return answers


def load_key(path):
    """Read and validate a key.json (:func:`validate_key`)."""
    return validate_key(_read_json(path, "key"))


def load_answers(path, key):
    """Read and validate an answers JSON file against ``key`` (:func:`validate_answers`)."""
    return validate_answers(_read_json(path, "answers"), key)
